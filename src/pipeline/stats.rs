//! What the loop counts and times: per-stage histograms (fixed-size, see
//! [`crate::telemetry::Histogram`]) and the tick outcomes.

use std::time::Duration;

use crate::engine::Timings;
use crate::telemetry::Histogram;

/// A timed stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Reading pose and queue index from the arm at the start of a tick.
    ArmState,
    /// Grabbing and converting a frame.
    Capture,
    /// Frame → x.
    Preprocess,
    /// vision.onnx.
    Vision,
    /// SIMD localizer.
    Localize,
    /// The inference thread's whole turn (wait for a frame, model), for every decision
    /// including those that came too late — where to look when misses appear.
    Inference,
    /// policy.onnx, all heads.
    Policy,
    /// Safety planning, encoding and the serial exchange of the command.
    Command,
    /// Tick start → command bytes written and acknowledged.
    EndToEnd,
}

impl Stage {
    /// Every stage, in pipeline order.
    pub const ALL: [Stage; 9] = [
        Stage::ArmState,
        Stage::Capture,
        Stage::Preprocess,
        Stage::Vision,
        Stage::Localize,
        Stage::Policy,
        Stage::Inference,
        Stage::Command,
        Stage::EndToEnd,
    ];

    /// Name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Stage::ArmState => "arm_state",
            Stage::Capture => "capture",
            Stage::Preprocess => "preprocess",
            Stage::Vision => "vision",
            Stage::Localize => "localize",
            Stage::Policy => "policy",
            Stage::Inference => "inference_turn",
            Stage::Command => "command",
            Stage::EndToEnd => "end_to_end",
        }
    }
}

/// The counts of one run: what `Stats` accumulates and `Report` prints, written once.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counters {
    /// Ticks run (including skipped ones).
    pub ticks: u64,
    /// Ticks whose command was sent (a zero move included: the decision was to stay).
    pub commands: u64,
    /// Motions queued on the arm (commands with a non-zero move).
    pub motions: u64,
    /// Ticks with no command in time (the arm was told to hold).
    pub misses: u64,
    /// Ticks whose decision came in time but the arm's queue was full (a hold, not a miss).
    pub queue_full: u64,
    /// Live-camera frames replaced by a newer one before the model read them.
    pub drops: u64,
    /// Decisions that arrived after their tick's deadline and were thrown away.
    pub late_discarded: u64,
    /// Ticks whose model step or capture failed (held).
    pub errors: u64,
    /// Steps cut short because the tick ended before all their packets were written (after
    /// a slow reply): the rest was not sent, as it would have been late.
    pub cut_late: u64,
    /// Models swapped in (counted at the new model's first command).
    pub swaps: u64,
    /// Link faults (with `reconnect`): port errors, missing or garbled replies.
    pub link_faults: u64,
    /// Ticks spent with the link down, after the faulting tick.
    pub link_down_ticks: u64,
    /// Successful reconnects.
    pub recoveries: u64,
    /// Most ticks from a link fault to its reconnect.
    pub recovery_ticks_max: u64,
}

/// Counters and histograms of one run.
#[derive(Debug, Clone)]
pub struct Stats {
    /// Tick period.
    pub period: Duration,
    /// The run's counts.
    pub counters: Counters,
    /// Allocations on the control thread after warm-up (hand-written stages: safety,
    /// encoding, serial I/O, histograms).
    pub control_allocs: u64,
    /// Allocations on the inference thread after warm-up (tract, plus preprocess and localizer).
    pub inference_allocs: u64,
    /// Generation of the model that decided last (0 = the first).
    pub generation: u64,
    /// Swap request → first command from the new model.
    pub swap_time: Histogram,
    histograms: [Histogram; Stage::ALL.len()],
}

impl Stats {
    /// Empty statistics for a loop with this period.
    pub fn new(period: Duration) -> Stats {
        Stats {
            period,
            counters: Counters::default(),
            control_allocs: 0,
            inference_allocs: 0,
            generation: 0,
            swap_time: Histogram::new(),
            histograms: std::array::from_fn(|_| Histogram::new()),
        }
    }

    /// Records one latency of `stage`.
    pub fn record(&mut self, stage: Stage, d: Duration) {
        self.histograms[stage as usize].record(d);
    }

    /// Records the model's stage timings.
    pub fn record_timings(&mut self, t: &Timings) {
        self.record(Stage::Preprocess, t.preprocess);
        self.record(Stage::Vision, t.vision);
        self.record(Stage::Localize, t.localize);
        self.record(Stage::Policy, t.policy);
    }

    /// The histogram of `stage`.
    pub fn histogram(&self, stage: Stage) -> &Histogram {
        &self.histograms[stage as usize]
    }

    /// A summary for printing.
    pub fn report(&self, warmup_ticks: u64) -> Report {
        let counted = self.counters.ticks.saturating_sub(warmup_ticks).max(1) as f64;
        Report {
            counters: self.counters,
            period_ms: ms(self.period),
            swap_ms_max: ms(self.swap_time.max()),
            control_allocs_per_tick: self.control_allocs as f64 / counted,
            inference_allocs_per_tick: self.inference_allocs as f64 / counted,
            stages: Stage::ALL
                .iter()
                .map(|&s| {
                    let h = self.histogram(s);
                    StageReport {
                        stage: s.name(),
                        count: h.count(),
                        p50_ms: ms(h.p50()),
                        p99_ms: ms(h.p99()),
                        max_ms: ms(h.max()),
                    }
                })
                .collect(),
        }
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Latency summary of one stage.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StageReport {
    /// Stage name.
    pub stage: &'static str,
    /// Samples.
    pub count: u64,
    /// Median, ms.
    pub p50_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// Maximum, ms.
    pub max_ms: f64,
}

/// The end-of-run summary (`mial run --json` prints it).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    /// The run's counts (flattened: the JSON keeps one level).
    #[serde(flatten)]
    pub counters: Counters,
    /// Tick period, ms.
    pub period_ms: f64,
    /// Longest swap (request → first command of the new model), ms.
    pub swap_ms_max: f64,
    /// Mean allocations per tick on the control thread after warm-up.
    pub control_allocs_per_tick: f64,
    /// Mean allocations per tick on the inference thread after warm-up.
    pub inference_allocs_per_tick: f64,
    /// Per-stage latencies.
    pub stages: Vec<StageReport>,
}
