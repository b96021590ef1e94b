//! Fixed-size latency histograms and a counting allocator.
//!
//! [`Histogram`] holds log-spaced buckets in an array (no heap, constant-time record), so
//! recording on the hot path never allocates; percentiles are read off the buckets with
//! a relative error under 1.6 % ([`BUCKETS_PER_OCTAVE`]), and the maximum is exact.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

/// Buckets per doubling of latency: 44 gives a bucket width of 2^(1/44) − 1 ≈ 1.59 %.
pub const BUCKETS_PER_OCTAVE: usize = 44;
/// Octaves covered from [`Histogram::FLOOR_NS`] (1 µs) up: 1 µs · 2^24 ≈ 16.8 s.
pub const OCTAVES: usize = 24;
const BUCKETS: usize = BUCKETS_PER_OCTAVE * OCTAVES;

/// A latency histogram.
#[derive(Clone)]
pub struct Histogram {
    counts: [u32; BUCKETS],
    below_floor: u32,
    total: u64,
    max_ns: u64,
    sum_ns: u128,
}

impl std::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Histogram").field("count", &self.total).field("max_ns", &self.max_ns).finish()
    }
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram { counts: [0; BUCKETS], below_floor: 0, total: 0, max_ns: 0, sum_ns: 0 }
    }
}

impl Histogram {
    /// Latencies below this land in one floor bucket.
    pub const FLOOR_NS: u64 = 1_000;

    /// An empty histogram.
    pub fn new() -> Histogram {
        Histogram::default()
    }

    /// Records one latency.
    pub fn record(&mut self, d: Duration) {
        let ns = d.as_nanos().min(u64::MAX as u128) as u64;
        self.total += 1;
        self.sum_ns += ns as u128;
        self.max_ns = self.max_ns.max(ns);
        if ns < Self::FLOOR_NS {
            self.below_floor += 1;
            return;
        }
        let octaves = (ns as f64 / Self::FLOOR_NS as f64).log2();
        let i = ((octaves * BUCKETS_PER_OCTAVE as f64) as usize).min(BUCKETS - 1);
        self.counts[i] += 1;
    }

    /// Number of latencies recorded.
    pub fn count(&self) -> u64 {
        self.total
    }

    /// Largest latency recorded (exact).
    pub fn max(&self) -> Duration {
        Duration::from_nanos(self.max_ns)
    }

    /// Mean latency (exact).
    pub fn mean(&self) -> Duration {
        if self.total == 0 {
            return Duration::ZERO;
        }
        Duration::from_nanos((self.sum_ns / self.total as u128) as u64)
    }

    /// The `q`-quantile (0 ≤ q ≤ 1): the geometric centre of the bucket holding it, never
    /// more than the exact maximum. Zero when empty.
    pub fn quantile(&self, q: f64) -> Duration {
        if self.total == 0 {
            return Duration::ZERO;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.total as f64).ceil() as u64).max(1);
        let mut seen = self.below_floor as u64;
        if seen >= rank {
            return Duration::from_nanos(Self::FLOOR_NS.min(self.max_ns));
        }
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c as u64;
            if seen >= rank {
                let centre = Self::FLOOR_NS as f64 * 2f64.powf((i as f64 + 0.5) / BUCKETS_PER_OCTAVE as f64);
                return Duration::from_nanos((centre as u64).min(self.max_ns));
            }
        }
        self.max()
    }

    /// Median.
    pub fn p50(&self) -> Duration {
        self.quantile(0.5)
    }

    /// 99th percentile.
    pub fn p99(&self) -> Duration {
        self.quantile(0.99)
    }
}

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// A global allocator that counts allocations per thread, around the system allocator.
///
/// `mial`'s binary installs it so `mial run` can report what each pipeline thread allocates
/// per frame; tests install it to prove the hand-written stages allocate nothing.
#[derive(Debug, Default)]
pub struct CountingAlloc;

/// Allocations made so far by the calling thread (0 unless [`CountingAlloc`] is installed).
pub fn thread_allocations() -> u64 {
    ALLOCATIONS.try_with(Cell::get).unwrap_or(0)
}

fn count_one() {
    // try_with: the counter may already be gone while a thread's destructors run.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged, so the
// GlobalAlloc contract is exactly System's; the counter is a const-initialised thread-local
// Cell, whose access cannot allocate or re-enter the allocator.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: forwarded unchanged; the caller upholds `alloc`'s contract.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: forwarded unchanged; the caller upholds `alloc_zeroed`'s contract.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged; `ptr` came from `System` through this allocator.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        // SAFETY: forwarded unchanged; `ptr` came from `System` through this allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}
