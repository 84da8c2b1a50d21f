//! Worker threads that persist across velocity evaluations. A rayon fork/join per
//! evaluation cost 0.06-0.1 ms on this machine, comparable to the whole fast kernel, so the
//! workers here spin briefly after each job and only then park on a condition variable.
//! Every worker, the caller among them (index 0), runs the job; the engine's job hands
//! out its tasks from a counter.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, RwLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How long an idle worker spins before parking.
const SPIN: Duration = Duration::from_micros(200);

struct Control {
    generation: AtomicU64,
    done: AtomicUsize,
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
    pub fn run(&self, scratch: &mut J::Scratch) {
        let workers = self.handles.len();
        self.ctl.done.store(0, Ordering::SeqCst);
        self.ctl.generation.fetch_add(1, Ordering::SeqCst);
        {
            let _g = self.ctl.lock.lock().unwrap_or_else(|e| e.into_inner());
            self.ctl.wake.notify_all();
        }
        self.job().run(0, scratch);
        let start = Instant::now();
        while self.ctl.done.load(Ordering::Acquire) < workers {
            if start.elapsed() < SPIN {
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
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
        job.read().unwrap_or_else(|e| e.into_inner()).run(w, &mut scratch);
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
