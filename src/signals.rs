//! The one signal handler: a stop flag that the first SIGINT, SIGTERM or SIGUSR1 (a batch
//! system's warning before the walltime, SLURM's `--signal=USR1@M`) sets; the second
//! exits at once (status 130). Every write to the store is a committed transaction or
//! none, so exiting then loses at most the work since the last checkpoint.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, LazyLock, OnceLock};

/// Which signal stopped this process first, in words (the attempts it released record it).
static CAUSE: LazyLock<Arc<OnceLock<&'static str>>> = LazyLock::new(Default::default);

/// The cause of the stop, once a signal set it (shared with the workers' context).
pub fn cause() -> Arc<OnceLock<&'static str>> {
    CAUSE.clone()
}

/// A stop flag set by the first signal; `note` is printed on stderr when it is set. The
/// handlers are registered before this returns (on a thread of their own, with a runtime of
/// its own, so it works from sync and async code alike).
pub fn stop_on_signals(note: Option<&'static str>) -> Arc<AtomicBool> {
    use tokio::signal::unix::{signal, SignalKind};
    let stop = Arc::new(AtomicBool::new(false));
    let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else {
        return stop;
    };
    let streams = {
        let _in = rt.enter();
        (
            signal(SignalKind::interrupt()),
            signal(SignalKind::terminate()),
            signal(SignalKind::user_defined1()),
        )
    };
    let flag = stop.clone();
    // the runtime moves to the thread: it is never dropped inside the caller's async code
    std::thread::spawn(move || {
        let (Ok(mut int), Ok(mut term), Ok(mut usr1)) = streams else { return };
        rt.block_on(async move {
            for count in 0.. {
                let why = tokio::select! {
                    _ = int.recv() => "SIGINT (interrupted)",
                    _ = term.recv() => "SIGTERM (preempted, cancelled or shut down)",
                    _ = usr1.recv() => "SIGUSR1 (the batch system's warning before the walltime)",
                };
                let _ = CAUSE.set(why);
                if count > 0 {
                    std::process::exit(130);
                }
                if let Some(n) = note {
                    eprintln!("{n}");
                }
                flag.store(true, Ordering::SeqCst);
            }
        });
    });
    stop
}
