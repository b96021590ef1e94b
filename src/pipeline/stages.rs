//! The capture and inference threads as stages: a struct owning its ends of the channels,
//! and a `tick` that does one unit of work (one frame; one job) with the buffers it was
//! given. `run` ticks until the stage's inputs close.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError};

use super::{Brain, Job, Outcome, OutcomeError, Prepared};
use crate::capture::{CaptureError, Frame, FrameSource};
use crate::clock::Clock;
use crate::telemetry::thread_allocations;

/// A frame, or why there is none.
pub(super) type FrameItem = Result<Frame, CaptureError>;

/// The capture stage: fills free frames from the source and hands them on, newest first.
pub(super) struct Capture {
    pub source: Box<dyn FrameSource>,
    pub clock: Arc<dyn Clock>,
    /// A live camera runs ahead; recordings and the simulator render on request.
    pub live: bool,
    pub free_rx: Receiver<Frame>,
    /// Buffers go back to the pool on this: its receiver lives as long as the loop, so a send
    /// fails only while the loop is shutting down, when the buffer may be dropped.
    pub free_tx: Sender<Frame>,
    pub frame_tx: Sender<FrameItem>,
    /// The model's end too: an unread frame is taken back when a newer one is ready.
    pub frame_rx: Receiver<FrameItem>,
    pub want_rx: Receiver<()>,
    pub quit: Arc<AtomicBool>,
    pub drops: Arc<AtomicU64>,
}

impl Capture {
    /// Ticks until told to quit or the model's side is gone.
    pub fn run(mut self) {
        while !self.quit.load(Ordering::Acquire) {
            if !self.tick() {
                return;
            }
        }
    }

    /// One frame; false when the model's side is gone.
    fn tick(&mut self) -> bool {
        if !self.live && self.want_rx.recv().is_err() {
            return false;
        }
        let Ok(mut frame) = self.free_rx.recv_timeout(Duration::from_millis(100)) else { return true };
        let t0 = self.clock.now();
        let item = match self.source.grab(&mut frame, t0) {
            Ok(()) => {
                frame.capture_time = self.clock.now().saturating_sub(t0);
                Ok(frame)
            }
            Err(e) => {
                let _ = self.free_tx.send(frame);
                Err(e)
            }
        };
        let fatal = matches!(&item, Err(e) if !e.is_transient());
        if !self.hand_on(item) {
            return false;
        }
        if fatal {
            // A lost camera may come back (a replugged USB device, a recovered driver);
            // keep asking, slowly. The control loop stops the arm if it stays gone.
            std::thread::sleep(Duration::from_millis(100));
        }
        true
    }

    /// Newest wins: an unread frame goes back into the pool, counted as a drop.
    fn hand_on(&mut self, mut item: FrameItem) -> bool {
        loop {
            match self.frame_tx.try_send(item) {
                Ok(()) => return true,
                Err(TrySendError::Full(back)) => {
                    if let Ok(stale) = self.frame_rx.try_recv() {
                        if let Ok(f) = stale {
                            let _ = self.free_tx.send(f);
                        }
                        self.drops.fetch_add(1, Ordering::AcqRel);
                    }
                    item = back;
                }
                Err(TrySendError::Disconnected(_)) => return false,
            }
        }
    }
}

/// The inference stage: one job at a time, on the newest frame, with the model swapped in
/// at frame boundaries.
pub(super) struct Inference {
    pub brain: Box<dyn Brain>,
    pub swaps: Receiver<Prepared>,
    pub live: bool,
    pub job_rx: Receiver<Job>,
    pub frame_rx: Receiver<FrameItem>,
    pub want_tx: Sender<()>,
    /// As the capture stage's: a failed send is the loop shutting down.
    pub free_tx: Sender<Frame>,
    pub outcome_tx: Sender<Outcome>,
    pub frame_timeout: Duration,
    /// Jobs before allocations are counted.
    pub warmup: u64,
    pub last_seq: Option<u64>,
    pub generation: u64,
    pub swapped: Option<std::time::Instant>,
}

impl Inference {
    /// Ticks until the control side closes its channels.
    pub fn run(mut self) {
        while let Ok(job) = self.job_rx.recv() {
            let Some(outcome) = self.tick(job) else { return };
            if self.outcome_tx.send(outcome).is_err() {
                return;
            }
        }
    }

    /// One job; `None` when the frame side is gone.
    fn tick(&mut self, job: Job) -> Option<Outcome> {
        // A frame boundary: the place to switch models. The old one is dropped on another
        // thread so freeing its graphs costs this one nothing.
        if let Ok(next) = self.swaps.try_recv() {
            let old = std::mem::replace(&mut self.brain, next.brain);
            let _ = std::thread::Builder::new().name("mial-drop".into()).spawn(move || drop(old));
            self.generation += 1;
            self.swapped = Some(next.requested_at);
        }
        let allocs0 = thread_allocations();
        let began = std::time::Instant::now();
        if !self.live {
            let _ = self.want_tx.try_send(());
        }
        let frame = self.newest_frame()?;
        let (result, capture_time) = match frame {
            Ok(frame) => {
                self.last_seq = Some(frame.seq);
                let r = self.brain.decide(&frame, &job.state).map_err(OutcomeError::Step);
                let t = frame.capture_time;
                let _ = self.free_tx.send(frame);
                (r, t)
            }
            Err(e) => (Err(OutcomeError::Capture(e)), Duration::ZERO),
        };
        let inference_allocs = if job.tick >= self.warmup { thread_allocations() - allocs0 } else { 0 };
        Some(Outcome {
            tick: job.tick,
            generation: self.generation,
            swapped: self.swapped.take(),
            result,
            capture_time,
            turn: began.elapsed(),
            inference_allocs,
        })
    }

    /// A live camera's frame may predate the last decision: wait for a newer one.
    fn newest_frame(&mut self) -> Option<FrameItem> {
        loop {
            match self.frame_rx.recv_timeout(self.frame_timeout) {
                Ok(Ok(f)) if self.live && Some(f.seq) == self.last_seq => {
                    let _ = self.free_tx.send(f);
                }
                Ok(other) => return Some(other),
                Err(RecvTimeoutError::Timeout) => {
                    return Some(Err(CaptureError::Timeout {
                        source_name: "pipeline",
                        timeout_ms: self.frame_timeout.as_millis() as u64,
                    }))
                }
                Err(RecvTimeoutError::Disconnected) => return None,
            }
        }
    }
}
