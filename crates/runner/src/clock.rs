//! The clock, injected: every time the runner writes (leases, heartbeats, attempts) and
//! every checkpoint interval it measures comes from a [`Clock`], so the lease, checkpoint
//! and resume logic can be tested in-process with time under the test's control.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{SystemTime, UNIX_EPOCH};

/// Seconds since the Unix epoch, or a test's stand-in.
pub trait Clock: Send + Sync {
    /// Now, in seconds.
    fn now(&self) -> f64;
}

/// A clock shared by the worker's tasks.
pub type SharedClock = Arc<dyn Clock>;

/// The system's wall clock.
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn now(&self) -> f64 {
        SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
    }
}

/// A clock that moves only when told to, and optionally by `tick` at every reading (so a
/// run that reads the clock once per sample sees time pass deterministically).
#[derive(Debug, Default)]
pub struct ManualClock {
    bits: AtomicU64,
    tick_bits: AtomicU64,
}

impl ManualClock {
    /// A clock at `t` that advances by `tick` at every reading.
    pub fn new(t: f64, tick: f64) -> ManualClock {
        ManualClock { bits: AtomicU64::new(t.to_bits()), tick_bits: AtomicU64::new(tick.to_bits()) }
    }

    /// Moves the clock by `dt`.
    pub fn advance(&self, dt: f64) {
        let _ = self
            .bits
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |b| Some((f64::from_bits(b) + dt).to_bits()));
    }

    /// The time without advancing it.
    pub fn peek(&self) -> f64 {
        f64::from_bits(self.bits.load(Ordering::SeqCst))
    }
}

impl Clock for ManualClock {
    fn now(&self) -> f64 {
        let tick = f64::from_bits(self.tick_bits.load(Ordering::SeqCst));
        let before = self
            .bits
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |b| Some((f64::from_bits(b) + tick).to_bits()));
        f64::from_bits(before.unwrap_or(0))
    }
}
