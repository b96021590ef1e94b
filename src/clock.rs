//! The pipeline's clock. Time is a [`Duration`] since the clock started; the control loop
//! asks the clock to sleep to each tick and to bound each wait.
//!
//! - [`RealClock`]: wall time; ticks are slept to (the deployed robot).
//! - [`FastClock`]: wall time while work happens, but a sleep returns at once and moves the
//!   clock forward, so a simulation runs faster than real time while every deadline still
//!   measures real compute time.
//! - [`MockClock`]: time moves only when a test says so; waits do not time out, so the
//!   same inputs give the same commands (copper-rs's determinism test).

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A time source for the pipeline.
pub trait Clock: Send + Sync + std::fmt::Debug {
    /// Time since the clock started.
    fn now(&self) -> Duration;
    /// Returns once `now() ≥ t`.
    fn sleep_until(&self, t: Duration);
    /// The wall-clock instant at which a wait for `t` must give up, or `None` for "wait
    /// until something arrives" (the mock clock, whose time does not pass while waiting).
    fn wall_deadline(&self, t: Duration) -> Option<Instant>;
}

/// Wall time.
#[derive(Debug)]
pub struct RealClock {
    start: Instant,
}

impl RealClock {
    /// Starts now.
    pub fn new() -> RealClock {
        RealClock { start: Instant::now() }
    }
}

impl Default for RealClock {
    fn default() -> Self {
        RealClock::new()
    }
}

impl Clock for RealClock {
    fn now(&self) -> Duration {
        self.start.elapsed()
    }
    fn sleep_until(&self, t: Duration) {
        let now = self.now();
        if t > now {
            std::thread::sleep(t - now);
        }
    }
    fn wall_deadline(&self, t: Duration) -> Option<Instant> {
        Some(self.start + t)
    }
}

/// Wall time that skips idle waits.
#[derive(Debug)]
pub struct FastClock {
    start: Instant,
    skipped_ns: AtomicU64,
}

impl FastClock {
    /// Starts now.
    pub fn new() -> FastClock {
        FastClock { start: Instant::now(), skipped_ns: AtomicU64::new(0) }
    }

    /// Total time skipped by sleeps so far.
    pub fn skipped(&self) -> Duration {
        Duration::from_nanos(self.skipped_ns.load(Ordering::Acquire))
    }
}

impl Default for FastClock {
    fn default() -> Self {
        FastClock::new()
    }
}

impl Clock for FastClock {
    fn now(&self) -> Duration {
        self.start.elapsed() + self.skipped()
    }
    fn sleep_until(&self, t: Duration) {
        let now = self.now();
        if t > now {
            self.skipped_ns.fetch_add((t - now).as_nanos() as u64, Ordering::AcqRel);
        }
    }
    fn wall_deadline(&self, t: Duration) -> Option<Instant> {
        Some(self.start + t.saturating_sub(self.skipped()))
    }
}

/// Time that moves only when told.
#[derive(Debug, Default)]
pub struct MockClock {
    ns: AtomicU64,
}

impl MockClock {
    /// At time zero.
    pub fn new() -> MockClock {
        MockClock::default()
    }

    /// Moves time forward by `d`.
    pub fn advance(&self, d: Duration) {
        self.ns.fetch_add(d.as_nanos() as u64, Ordering::AcqRel);
    }
}

impl Clock for MockClock {
    fn now(&self) -> Duration {
        Duration::from_nanos(self.ns.load(Ordering::Acquire))
    }
    fn sleep_until(&self, t: Duration) {
        self.ns.fetch_max(t.as_nanos() as u64, Ordering::AcqRel);
    }
    fn wall_deadline(&self, _t: Duration) -> Option<Instant> {
        None
    }
}
