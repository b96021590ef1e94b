//! The real-time loop: capture → model → safety → arm, on three threads joined by bounded
//! crossbeam channels, with the control thread owning the tick.
//!
//! ```text
//!  capture thread ──frames (cap. 1, newest wins)──▶ inference thread ──outcome──▶ control thread
//!        ▲  └──────────── free frames (pool of 3) ◀──────────┘   ▲                   │
//!        └── "want a frame" (on-demand sources) ◀────────────────┘◀── job (tick, state)┘
//! ```
//!
//! Tick k starts at k·period. The control thread reads the arm's state, hands the model a
//! job, and waits for its decision until `period − write_margin` after the tick. A decision
//! in time is planned against the workspace and sent; otherwise the tick is a **miss**: the
//! arm is told to hold and the decision, when it comes, is thrown away — a late command is
//! never sent. While the model is still busy with a missed tick, later ticks are misses too
//! and get no job, so work never queues up. Frames travel in a pool of preallocated buffers,
//! and a live camera's unread frame is replaced by the newer one (a counted drop).

pub mod brain;
mod config;
mod control;
mod stages;
mod stats;
pub mod watch;

pub use brain::{Brain, Decision, EngineBrain, SharedBrain};
pub use config::{LoopConfig, LoopConfigBuilder};
pub use stats::{Report, Stage, Stats};

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crossbeam_channel::{bounded, Receiver};

use crate::capture::{CaptureError, Frame, FrameSource};
use crate::clock::Clock;
use crate::engine::StepError;
use crate::robot::{ArmDriver, RobotError};

/// Why the loop stopped with an error (the arm has been stopped).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// The arm or its link failed.
    #[error("arm: {0}")]
    Robot(#[from] RobotError),
    /// The camera is gone.
    #[error("camera: {0}")]
    Capture(CaptureError),
    /// Too many inference errors in a row; the last one.
    #[error("{count} model errors in a row, the last: {last}")]
    Model {
        /// How many.
        count: u32,
        /// The last error.
        last: StepError,
    },
    /// A pipeline thread panicked.
    #[error("the {0} thread panicked")]
    Panicked(&'static str),
}

/// A checked model ready to drive the arm.
pub struct Prepared {
    /// The model.
    pub brain: Box<dyn Brain>,
    /// Its bundle's name.
    pub name: String,
    /// When the swap was asked for (swap time is measured from here to its first command).
    pub requested_at: std::time::Instant,
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prepared").field("name", &self.name).finish()
    }
}

struct Job {
    tick: u64,
    state: [f32; 4],
}

struct Outcome {
    tick: u64,
    /// Which model decided: 0 the first, +1 per swap; with the swap's request time the
    /// first time a new one decides.
    generation: u64,
    swapped: Option<std::time::Instant>,
    result: Result<Decision, OutcomeError>,
    capture_time: Duration,
    turn: Duration,
    inference_allocs: u64,
}

enum OutcomeError {
    Step(StepError),
    Capture(CaptureError),
}

/// Runs the loop until `ticks` are done, `stop` is set (Ctrl-C), or an error; the arm is
/// stopped in every case. `status` sees the statistics after every tick; models sent on
/// `swaps` replace the running one at the next frame boundary.
// Eight parts with eight owners (clock, camera, model, swap feed, arm, stop flag, status);
// a struct around them would only rename the arguments.
#[allow(clippy::too_many_arguments)]
pub fn run(
    config: &LoopConfig,
    clock: Arc<dyn Clock>,
    source: Box<dyn FrameSource>,
    brain: Box<dyn Brain>,
    swaps: Receiver<Prepared>,
    arm: &mut dyn ArmDriver,
    stop: &AtomicBool,
    status: &mut dyn FnMut(&Stats),
) -> (Stats, Result<(), PipelineError>) {
    let mut stats = Stats::new(config.period);
    if let Err(e) = arm.start(config.start_gripper) {
        // Best effort: the start's own error is what the caller must see.
        let _ = arm.stop(config.on_stop);
        return (stats, Err(e.into()));
    }
    let (w, h) = source.size();
    let (free_tx, free_rx) = bounded::<Frame>(3);
    for _ in 0..3 {
        free_tx.send(Frame::new(w, h)).expect("pool has room");
    }
    let (frame_tx, frame_rx) = bounded::<Result<Frame, CaptureError>>(1);
    let (want_tx, want_rx) = bounded::<()>(1);
    let (job_tx, job_rx) = bounded::<Job>(1);
    let (outcome_tx, outcome_rx) = bounded::<Outcome>(1);
    let quit = Arc::new(AtomicBool::new(false));
    let drops = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let live = source.is_live();

    let capture = stages::Capture {
        source,
        clock: clock.clone(),
        live,
        free_rx,
        free_tx: free_tx.clone(),
        frame_tx,
        frame_rx: frame_rx.clone(),
        want_rx,
        quit: quit.clone(),
        drops: drops.clone(),
    };
    let inference = stages::Inference {
        brain,
        swaps,
        live,
        job_rx,
        frame_rx,
        want_tx,
        free_tx,
        outcome_tx,
        frame_timeout: config.frame_timeout,
        warmup: config.warmup_ticks,
        last_seq: None,
        generation: 0,
        swapped: None,
    };
    let capture = std::thread::Builder::new()
        .name("mial-capture".into())
        .spawn(move || {
            crate::realtime::enter(crate::realtime::Role::Capture);
            capture.run()
        })
        .expect("spawning a thread");
    let inference = std::thread::Builder::new()
        .name("mial-inference".into())
        .spawn(move || {
            crate::realtime::enter(crate::realtime::Role::Inference);
            inference.run()
        })
        .expect("spawning a thread");

    crate::realtime::enter(crate::realtime::Role::Control);
    let wires = control::Wires { job_tx: &job_tx, outcome_rx: &outcome_rx, drops: &drops };
    let result = control::Control::new(config, &*clock, arm, wires).run(stop, &mut stats, status);
    let stopped = arm.stop(config.on_stop);
    quit.store(true, Ordering::Release);
    drop(job_tx);
    drop(outcome_rx);
    let mut result = result.and(stopped.map_err(PipelineError::from));
    if inference.join().is_err() {
        result = result.and(Err(PipelineError::Panicked("inference")));
    }
    if capture.join().is_err() {
        result = result.and(Err(PipelineError::Panicked("capture")));
    }
    stats.counters.drops = drops.load(Ordering::Acquire);
    (stats, result)
}
