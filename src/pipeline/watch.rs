//! Taps that copy what the loop saw and decided to an observer (the Rerun logger,
//! `crate::rerun_log`) without ever making a hot thread wait or allocate.
//!
//! Every observation travels in a buffer from a fixed pool: the hot thread takes a free one
//! (`try_recv`), fills it in place and hands it over (`try_send`); the observer returns it
//! when done. With no free buffer the observation is dropped and counted, never waited for,
//! so an observer that falls behind costs frames of the recording, never a deadline.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, Receiver, Sender};

use super::brain::Decision;
use super::stats::Counters;
use crate::capture::Frame;
use crate::engine::{Engine, Timings};
use crate::robot::Gripper;

/// Buffers in flight between a hot thread and the observer.
pub const POOL: usize = 4;

/// One model step as the observer sees it.
#[derive(Debug, Clone, Default)]
pub struct Observation {
    /// Decisions made before this one (0 = the first).
    pub index: u64,
    /// When the step finished, since the tap was made (the recording's one timeline).
    pub at: Duration,
    /// The camera frame, RGB8.
    pub rgb: Vec<u8>,
    /// Frame width and height.
    pub size: (usize, usize),
    /// The feature map g, channel-major.
    pub g: Vec<f32>,
    /// The localizer's ĝ (empty for regression bundles).
    pub heat: Vec<f32>,
    /// Rows and columns of g.
    pub grid: (usize, usize),
    /// The keypoint f, unit image coordinates.
    pub f: [f32; 2],
    /// The robot state the model saw (the bundle's layout: x, y, z cm, gripper).
    pub state: Vec<f32>,
    /// dx, dy, dz sent.
    pub steps: [i32; 3],
    /// Gripper asked for.
    pub gripper: Gripper,
    /// Every head's logits, concatenated (softmax per head gives its probabilities).
    pub logits: Vec<f32>,
    /// Stage timings of this step.
    pub timings: Timings,
}

/// What the control thread reports per tick.
#[derive(Debug, Clone, Copy)]
pub struct TickCounts {
    /// When, since the tap was made.
    pub at: Duration,
    /// The run's counters after this tick.
    pub counters: Counters,
}

/// Where a recording of the run goes (`--rerun FILE.rrd`, `--rerun-connect ADDR`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RerunTarget {
    /// An `.rrd` file.
    File(std::path::PathBuf),
    /// A live viewer at this gRPC URL (e.g. `rerun+http://127.0.0.1:9876/proxy`).
    Connect(String),
}

/// What a recording holds, for the run's summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RerunSummary {
    /// Model steps written to the recording.
    pub logged: u64,
    /// Model steps the hot side dropped because the logger was behind (never a deadline).
    pub dropped: u64,
}

/// The control thread's side of a tap: sends the counters after each tick.
#[derive(Debug, Clone)]
pub struct CountTap {
    tx: Sender<TickCounts>,
    start: Instant,
}

impl CountTap {
    /// The counters after a tick (a snapshot: dropped when the observer lags).
    pub fn counts(&self, counters: &Counters) {
        match self.tx.try_send(TickCounts { at: self.start.elapsed(), counters: *counters }) {
            // A full queue hands the snapshot back: the next tick's supersedes it (counters
            // only grow), and a gone observer needs none.
            Ok(())
            | Err(crossbeam_channel::TrySendError::Full(_) | crossbeam_channel::TrySendError::Disconnected(_)) => {}
        }
    }
}

/// The hot side: owned by the inference stage (observations) and the control loop (counts).
pub struct Tap {
    free: Receiver<Box<Observation>>,
    out: Sender<Box<Observation>>,
    counts: Sender<TickCounts>,
    dropped: Arc<AtomicU64>,
    index: u64,
    start: Instant,
}

/// The observer's side.
pub struct Observer {
    /// Filled observations, in order.
    pub observations: Receiver<Box<Observation>>,
    /// Return a buffer here when done with it.
    pub free: Sender<Box<Observation>>,
    /// The control thread's per-tick counts.
    pub counts: Receiver<TickCounts>,
    /// Observations the hot side dropped for want of a free buffer.
    pub dropped: Arc<AtomicU64>,
}

/// A tap and its observer, with [`POOL`] buffers allocated now (never on a hot thread).
pub fn tap() -> (Tap, Observer) {
    let (free_tx, free_rx) = bounded(POOL);
    let (out_tx, out_rx) = bounded(POOL);
    let (counts_tx, counts_rx) = bounded(256);
    for _ in 0..POOL {
        free_tx.try_send(Box::default()).expect("the pool's channel holds POOL buffers");
    }
    let dropped = Arc::new(AtomicU64::new(0));
    let tap = Tap {
        free: free_rx,
        out: out_tx,
        counts: counts_tx,
        dropped: dropped.clone(),
        index: 0,
        start: Instant::now(),
    };
    (tap, Observer { observations: out_rx, free: free_tx, counts: counts_rx, dropped })
}

impl Tap {
    /// Copies one step into a free buffer and hands it to the observer; drops it (counted)
    /// when every buffer is still with the observer. The buffers grow to the frame's size on
    /// the first steps (warm-up) and are reused after.
    pub fn observe(&mut self, frame: &Frame, state: &[f32], d: &Decision, engine: Option<&Engine>) {
        let index = self.index;
        self.index += 1;
        let Ok(mut o) = self.free.try_recv() else {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        };
        o.index = index;
        o.at = self.start.elapsed();
        copy(&mut o.rgb, &frame.rgb);
        o.size = (frame.width, frame.height);
        let localizer = engine.and_then(Engine::localizer);
        copy(&mut o.g, engine.map_or(&[][..], Engine::feature_map));
        copy(&mut o.heat, localizer.map_or(&[][..], |l| l.heat()));
        o.grid = localizer.map_or((0, 0), |l| (l.grid().height, l.grid().width));
        o.f = d.f;
        copy(&mut o.state, state);
        (o.steps, o.gripper, o.timings) = (d.steps, d.gripper, d.timings);
        copy(&mut o.logits, engine.map_or(&[][..], Engine::logits));
        if let Err(e) = self.out.try_send(o) {
            // Only when the observer is gone: the buffer goes with the error.
            drop(e.into_inner());
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// The control thread's side, on the same timeline.
    pub fn count_tap(&self) -> CountTap {
        CountTap { tx: self.counts.clone(), start: self.start }
    }
}

/// `dst` ← `src`, reusing `dst`'s allocation once it is large enough.
fn copy<T: Copy>(dst: &mut Vec<T>, src: &[T]) {
    dst.clear();
    dst.extend_from_slice(src);
}

/// A model whose every step goes to a shared tap: the tap outlives model swaps, each new model
/// wrapped around the same one (`mial run --rerun`). The lock is only ever taken by the
/// inference thread, one model at a time.
pub struct Watched {
    /// The model.
    pub inner: Box<dyn super::Brain>,
    /// The run's tap.
    pub tap: Arc<std::sync::Mutex<Tap>>,
}

impl super::Brain for Watched {
    fn decide(&mut self, frame: &Frame, state: &[f32]) -> Result<Decision, crate::engine::StepError> {
        let d = self.inner.decide(frame, state)?;
        let mut tap = self.tap.lock().unwrap_or_else(|p| p.into_inner());
        let engine = self.inner.engine().map(|e| &*e);
        tap.observe(frame, state, &d, engine);
        Ok(d)
    }
}
