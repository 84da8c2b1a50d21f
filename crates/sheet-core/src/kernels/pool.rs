//! Worker threads that persist across velocity evaluations. A rayon fork/join per
//! evaluation cost 0.06-0.1 ms on this machine, comparable to the whole fast kernel, so the
//! workers here spin briefly after each job and only then park on a condition variable.
//! Every worker, the caller among them (index 0), may run the job; the engine's job hands
//! out its tasks from a counter, so the caller alone can finish it.
//!
//! On a loaded machine a worker may not get a core for milliseconds. The caller therefore
//! never waits for a worker that has not started: once the caller's own run has taken the
//! last task it closes the job, a worker that arrives later skips it, and the caller waits
//! only for the workers inside the job (spinning briefly, then parked on a condition
//! variable, so a wait costs no CPU). A task that panics on a worker is reported to the
//! caller, whose run then panics, so a panic can never leave the caller waiting.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, RwLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long an idle worker spins before parking, and the caller before it parks.
const SPIN: Duration = Duration::from_micros(200);

struct Control {
    /// Bumped by the caller for each job.
    generation: AtomicU64,
    /// The generation that workers may still join; 0 once the caller has closed it.
    open: AtomicU64,
    /// Workers inside a job (joined, not yet left).
    active: AtomicUsize,
    /// Set by a worker whose run of the job panicked (cleared by the next run).
    panicked: AtomicBool,
    quit: AtomicBool,
    lock: Mutex<()>,
    /// Workers wait here for a new generation.
    wake: Condvar,
    /// The caller waits here for the active workers to leave.
    left: Condvar,
}

/// A job the workers run: `run(job, worker_index, scratch)`.
pub(super) trait Job: Send + Sync + 'static {
    /// Per-worker scratch, kept across jobs.
    type Scratch: Default + Send + 'static;
    /// Runs the job on worker `w` (0 is the caller). The caller's run alone must complete
    /// the job: a worker may join late, or not at all.
    fn run(&self, w: usize, scratch: &mut Self::Scratch);
}

/// `workers` threads sharing one job object.
pub(super) struct Pool<J: Job> {
    ctl: Arc<Control>,
    job: Arc<RwLock<J>>,
    handles: Vec<JoinHandle<()>>,
}

impl<J: Job> Pool<J> {
    /// Starts `workers` threads (worker indices 1..=workers; index 0 is the caller).
    pub(super) fn new(job: J, workers: usize) -> Pool<J> {
        let ctl = Arc::new(Control {
            generation: AtomicU64::new(0),
            open: AtomicU64::new(0),
            active: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            quit: AtomicBool::new(false),
            lock: Mutex::new(()),
            wake: Condvar::new(),
            left: Condvar::new(),
        });
        let job = Arc::new(RwLock::new(job));
        let handles = (1..=workers)
            .map(|w| {
                let (ctl, job) = (ctl.clone(), job.clone());
                std::thread::Builder::new()
                    .name(format!("settle-kernel-{w}"))
                    .spawn(move || worker(w, &ctl, &job))
                    .expect("cannot start a kernel worker thread")
            })
            .collect();
        Pool { ctl, job, handles }
    }

    /// Exclusive access to the job between runs.
    pub(super) fn job_mut(&self) -> std::sync::RwLockWriteGuard<'_, J> {
        self.job.write().unwrap_or_else(|e| e.into_inner())
    }

    /// Shared access to the job.
    pub(super) fn job(&self) -> std::sync::RwLockReadGuard<'_, J> {
        self.job.read().unwrap_or_else(|e| e.into_inner())
    }

    /// Runs the job on the caller (index 0) and on every worker that joins before the
    /// caller's run is over, and waits for the workers that joined.
    ///
    /// # Panics
    ///
    /// If the job panicked on the caller or on any worker (after every worker is done).
    pub(super) fn run(&self, scratch: &mut J::Scratch) {
        let ctl = &*self.ctl;
        ctl.panicked.store(false, Ordering::SeqCst);
        let g = ctl.generation.load(Ordering::SeqCst) + 1;
        ctl.open.store(g, Ordering::SeqCst);
        ctl.generation.store(g, Ordering::SeqCst);
        {
            let _g = ctl.lock.lock().unwrap_or_else(|e| e.into_inner());
            ctl.wake.notify_all();
        }
        let own = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.job().run(0, scratch)));
        // close: a worker that has not joined yet skips this job
        ctl.open.store(0, Ordering::SeqCst);
        let start = Instant::now();
        while ctl.active.load(Ordering::SeqCst) > 0 {
            if start.elapsed() < SPIN {
                std::hint::spin_loop();
            } else {
                let guard = ctl.lock.lock().unwrap_or_else(|e| e.into_inner());
                let _guard = ctl
                    .left
                    .wait_while(guard, |_| ctl.active.load(Ordering::SeqCst) > 0)
                    .unwrap_or_else(|e| e.into_inner());
            }
        }
        if let Err(payload) = own {
            std::panic::resume_unwind(payload);
        }
        assert!(
            !ctl.panicked.load(Ordering::SeqCst),
            "a kernel worker thread panicked (see its message above)"
        );
    }
}

fn worker<J: Job>(w: usize, ctl: &Control, job: &RwLock<J>) {
    let mut seen = 0u64;
    let mut scratch = J::Scratch::default();
    loop {
        let idle = Instant::now();
        loop {
            if ctl.quit.load(Ordering::Acquire) {
                return;
            }
            let g = ctl.generation.load(Ordering::Acquire);
            if g != seen {
                seen = g;
                break;
            }
            if idle.elapsed() < SPIN {
                std::hint::spin_loop();
            } else {
                let guard = ctl.lock.lock().unwrap_or_else(|e| e.into_inner());
                let _guard = ctl
                    .wake
                    .wait_while(guard, |_| {
                        ctl.generation.load(Ordering::Acquire) == seen && !ctl.quit.load(Ordering::Acquire)
                    })
                    .unwrap_or_else(|e| e.into_inner());
            }
        }
        // join, then check the job is still open: the caller either sees this worker
        // active before it returns, or has closed the job and this worker skips it
        ctl.active.fetch_add(1, Ordering::SeqCst);
        if ctl.open.load(Ordering::SeqCst) == seen {
            let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                job.read().unwrap_or_else(|e| e.into_inner()).run(w, &mut scratch)
            }));
            if ran.is_err() {
                // the scratch may be half-updated: start the next job from a fresh one
                scratch = J::Scratch::default();
                ctl.panicked.store(true, Ordering::SeqCst);
            }
        }
        if ctl.active.fetch_sub(1, Ordering::SeqCst) == 1 {
            let _g = ctl.lock.lock().unwrap_or_else(|e| e.into_inner());
            ctl.left.notify_all();
        }
    }
}

impl<J: Job> Drop for Pool<J> {
    fn drop(&mut self) {
        self.ctl.quit.store(true, Ordering::SeqCst);
        {
            let _g = self.ctl.lock.lock().unwrap_or_else(|e| e.into_inner());
            self.ctl.wake.notify_all();
        }
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Barrier;

    /// Every run meets the other two at a barrier first (so every worker joins), then
    /// panics on worker `bad` when `armed`, sleeps on worker `slow`, and counts its runs.
    struct Flaky {
        bad: usize,
        slow: usize,
        armed: AtomicBool,
        runs: AtomicUsize,
        gate: Barrier,
    }

    impl Job for Flaky {
        type Scratch = ();
        fn run(&self, w: usize, _: &mut ()) {
            self.gate.wait();
            if w == self.bad && self.armed.load(Ordering::SeqCst) {
                panic!("task failed on worker {w}");
            }
            if w == self.slow {
                std::thread::sleep(Duration::from_millis(150));
            }
            self.runs.fetch_add(1, Ordering::SeqCst);
        }
    }

    fn pool(bad: usize, slow: usize) -> Pool<Flaky> {
        let job = Flaky {
            bad,
            slow,
            armed: AtomicBool::new(true),
            runs: AtomicUsize::new(0),
            gate: Barrier::new(3),
        };
        Pool::new(job, 2)
    }

    #[test]
    fn a_panicking_worker_task_reaches_the_caller_instead_of_hanging() {
        let p = pool(2, usize::MAX);
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| p.run(&mut ())));
        assert!(r.is_err(), "the worker's panic must reach the caller");
        // the pool is still usable once the cause is gone
        p.job().armed.store(false, Ordering::SeqCst);
        p.run(&mut ());
        assert_eq!(p.job().runs.load(Ordering::SeqCst), 2 + 3);
    }

    #[test]
    fn a_panic_on_the_caller_waits_for_the_workers_and_propagates() {
        let p = pool(0, usize::MAX);
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| p.run(&mut ())));
        assert!(r.is_err());
        assert_eq!(p.job().runs.load(Ordering::SeqCst), 2, "both workers ran before the panic was raised");
    }

    /// CPU time of the calling thread so far, from Linux's schedstat (nanoseconds).
    #[cfg(target_os = "linux")]
    fn thread_cpu() -> Duration {
        let s = std::fs::read_to_string("/proc/thread-self/schedstat").expect("schedstat");
        Duration::from_nanos(
            s.split_whitespace().next().and_then(|v| v.parse().ok()).expect("schedstat field"),
        )
    }

    /// A caller waiting for a slow worker parks: it used to spin (yield in a loop) for the
    /// whole wait, which on a loaded machine took the core the slow worker needed.
    #[cfg(target_os = "linux")]
    #[test]
    fn the_caller_waiting_for_a_slow_worker_uses_no_cpu() {
        let p = pool(usize::MAX, 1);
        let (cpu0, wall0) = (thread_cpu(), Instant::now());
        p.run(&mut ());
        let (cpu, wall) = (thread_cpu() - cpu0, wall0.elapsed());
        assert!(wall >= Duration::from_millis(150), "the run waited for the slow worker ({wall:?})");
        assert!(cpu < Duration::from_millis(30), "the caller burned {cpu:?} of CPU in a {wall:?} wait");
        assert_eq!(p.job().runs.load(Ordering::SeqCst), 3);
    }
}
