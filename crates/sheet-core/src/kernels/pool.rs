//! Worker threads that persist across velocity evaluations. A rayon fork/join per
//! evaluation cost 0.06-0.1 ms on this machine, comparable to the whole fast kernel, so the
//! workers here spin briefly after each job and only then park on a condition variable.
//! Every worker, the caller among them (index 0), runs the job; the engine's job hands
//! out its tasks from a counter. A task that panics on a worker is counted done and its
//! panic is re-raised in the caller, so a panic can never leave the caller waiting.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, RwLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long an idle worker spins before parking.
const SPIN: Duration = Duration::from_micros(200);

struct Control {
    generation: AtomicU64,
    done: AtomicUsize,
    /// Set by a worker whose run of the job panicked (cleared by the next run).
    panicked: AtomicBool,
    quit: AtomicBool,
    lock: Mutex<()>,
    wake: Condvar,
}

/// A job the workers run: `run(job, worker_index, scratch)`.
pub trait Job: Send + Sync + 'static {
    /// Per-worker scratch, kept across jobs.
    type Scratch: Default + Send + 'static;
    /// Runs the job on worker `w` (0 is the caller).
    fn run(&self, w: usize, scratch: &mut Self::Scratch);
}

/// `workers` threads sharing one job object.
pub struct Pool<J: Job> {
    ctl: Arc<Control>,
    job: Arc<RwLock<J>>,
    handles: Vec<JoinHandle<()>>,
}

impl<J: Job> Pool<J> {
    /// Starts `workers` threads (worker indices 1..=workers; index 0 is the caller).
    pub fn new(job: J, workers: usize) -> Pool<J> {
        let ctl = Arc::new(Control {
            generation: AtomicU64::new(0),
            done: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            quit: AtomicBool::new(false),
            lock: Mutex::new(()),
            wake: Condvar::new(),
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
    pub fn job_mut(&self) -> std::sync::RwLockWriteGuard<'_, J> {
        self.job.write().unwrap_or_else(|e| e.into_inner())
    }

    /// Shared access to the job.
    pub fn job(&self) -> std::sync::RwLockReadGuard<'_, J> {
        self.job.read().unwrap_or_else(|e| e.into_inner())
    }

    /// Runs the job on every worker and on the caller (index 0), and waits for all.
    ///
    /// # Panics
    ///
    /// If the job panicked on the caller or on any worker (after every worker is done).
    pub fn run(&self, scratch: &mut J::Scratch) {
        let workers = self.handles.len();
        self.ctl.done.store(0, Ordering::SeqCst);
        self.ctl.panicked.store(false, Ordering::SeqCst);
        self.ctl.generation.fetch_add(1, Ordering::SeqCst);
        {
            let _g = self.ctl.lock.lock().unwrap_or_else(|e| e.into_inner());
            self.ctl.wake.notify_all();
        }
        let own = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.job().run(0, scratch)));
        let start = Instant::now();
        while self.ctl.done.load(Ordering::Acquire) < workers {
            if start.elapsed() < SPIN {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
        if let Err(payload) = own {
            std::panic::resume_unwind(payload);
        }
        assert!(
            !self.ctl.panicked.load(Ordering::Acquire),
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
        let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            job.read().unwrap_or_else(|e| e.into_inner()).run(w, &mut scratch)
        }));
        if ran.is_err() {
            // the scratch may be half-updated: start the next job from a fresh one
            scratch = J::Scratch::default();
            ctl.panicked.store(true, Ordering::Release);
        }
        ctl.done.fetch_add(1, Ordering::Release);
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

    /// Panics on worker `bad` when `armed`; otherwise counts its runs.
    struct Flaky {
        bad: usize,
        armed: AtomicBool,
        runs: AtomicUsize,
    }

    impl Job for Flaky {
        type Scratch = ();
        fn run(&self, w: usize, _: &mut ()) {
            if w == self.bad && self.armed.load(Ordering::SeqCst) {
                panic!("task failed on worker {w}");
            }
            self.runs.fetch_add(1, Ordering::SeqCst);
        }
    }

    fn pool(bad: usize) -> Pool<Flaky> {
        Pool::new(Flaky { bad, armed: AtomicBool::new(true), runs: AtomicUsize::new(0) }, 2)
    }

    #[test]
    fn a_panicking_worker_task_reaches_the_caller_instead_of_hanging() {
        let p = pool(2);
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| p.run(&mut ())));
        assert!(r.is_err(), "the worker's panic must reach the caller");
        // the pool is still usable once the cause is gone
        p.job().armed.store(false, Ordering::SeqCst);
        p.run(&mut ());
        assert_eq!(p.job().runs.load(Ordering::SeqCst), 2 + 3);
    }

    #[test]
    fn a_panic_on_the_caller_waits_for_the_workers_and_propagates() {
        let p = pool(0);
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| p.run(&mut ())));
        assert!(r.is_err());
        assert_eq!(p.job().runs.load(Ordering::SeqCst), 2, "both workers ran before the panic was raised");
    }
}
