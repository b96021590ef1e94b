//! Rerun recordings of a run (`--rerun FILE.rrd`, `--rerun-connect ADDR`; cargo feature
//! `rerun`): a logger thread drains a [`crate::pipeline::watch::Observer`] and writes, on one
//! `tick` timeline,
//!
//! - `camera` the frame, `camera/f` the keypoint on it, `g` and `g_hat` as grey images,
//! - `arm/tip` the arm's position in 3D (cm), `actions/{dx,dy,dz,gripper}` the actions sent and
//!   `actions/p/HEAD/VALUE` each head's probabilities,
//! - `latency_ms/{preprocess,vision,localize,policy}`, and from the control loop
//!   `loop/{misses,holds,errors,swaps}`, with `events` a text line at each model swap.
//!
//! The timeline is `time` (since the run started; both sides stamp it), with `step` (model
//! steps) and `tick` (control ticks) beside it. The hot threads only fill pooled buffers
//! (`watch`); everything rerun does happens here.

use std::thread::JoinHandle;

use crossbeam_channel::select;

use crate::pipeline::watch::{Observation, Observer, RerunSummary, RerunTarget, TickCounts};

/// Errors of the recording.
#[derive(Debug, thiserror::Error)]
pub enum RerunError {
    /// The recording could not be opened.
    #[error("rerun {what}: {source}")]
    Open {
        /// The file or address.
        what: String,
        /// Rerun's error.
        source: rerun::RecordingStreamError,
    },
}

/// The running logger; [`Logger::finish`] flushes and reports what was dropped.
pub struct Logger {
    handle: JoinHandle<u64>,
}

impl Logger {
    /// Opens the sink and starts the logger thread on `observer`.
    pub fn start(sink: &RerunTarget, observer: Observer, app: &str) -> Result<Logger, RerunError> {
        let builder = rerun::RecordingStreamBuilder::new(format!("mial_{app}"));
        let rec = match sink {
            RerunTarget::File(path) => builder.save(path),
            RerunTarget::Connect(url) => builder.connect_grpc_opts(url.clone()),
        }
        .map_err(|source| RerunError::Open { what: format!("{sink:?}"), source })?;
        let handle = std::thread::Builder::new()
            .name("mial-rerun".into())
            .spawn(move || drain(&rec, observer))
            .expect("spawning the rerun logger thread");
        Ok(Logger { handle })
    }

    /// Waits for the logger to drain (the taps must be dropped first) and summarises.
    pub fn finish(self, dropped: u64) -> RerunSummary {
        let logged = self.handle.join().unwrap_or(0);
        RerunSummary { logged, dropped }
    }
}

fn drain(rec: &rerun::RecordingStream, observer: Observer) -> u64 {
    let mut logged = 0;
    let mut last_swaps = 0;
    // A closed channel is always ready: it leaves the select as `never()`.
    let mut counts = observer.counts.clone();
    loop {
        select! {
            recv(observer.observations) -> o => {
                let Ok(o) = o else { break };
                log_step(rec, &o);
                logged += 1;
                // The buffer goes back to the pool; after the run the pool is gone, which is fine.
                if observer.free.send(o).is_err() {
                    continue;
                }
            }
            recv(counts) -> c => match c {
                Ok(c) => log_counts(rec, &c, &mut last_swaps),
                Err(_) => counts = crossbeam_channel::never(),
            },
        }
    }
    for c in observer.counts.try_iter() {
        log_counts(rec, &c, &mut last_swaps);
    }
    if let Err(e) = rec.flush_blocking() {
        eprintln!("mial: rerun: the recording may be incomplete: {e}");
    }
    logged
}

/// Logs one archetype; a failure is Rerun's own (its logger reports it) and the run goes on.
fn put(rec: &rerun::RecordingStream, path: impl Into<rerun::EntityPath>, what: &impl rerun::AsComponents) {
    if let Err(e) = rec.log(path, what) {
        eprintln!("mial: rerun: {e}");
    }
}

fn grey(values: &[f32], lo: f32, hi: f32) -> Vec<u8> {
    values.iter().map(|v| (((v - lo) / (hi - lo)).clamp(0.0, 1.0) * 255.0).round() as u8).collect()
}

fn log_step(rec: &rerun::RecordingStream, o: &Observation) {
    rec.set_time("time", o.at);
    rec.set_time_sequence("step", o.index as i64);
    let (w, h) = o.size;
    put(rec, "camera", &rerun::Image::from_rgb24(o.rgb.clone(), [w as u32, h as u32]));
    put(rec, "camera/f", &rerun::Points2D::new([(o.f[0] * w as f32, o.f[1] * h as f32)]).with_radii([2.0]));
    let (gh, gw) = o.grid;
    if gh * gw > 0 && o.g.len() >= gh * gw {
        put(rec, "g", &rerun::Image::from_l8(grey(&o.g[..gh * gw], -1.0, 1.0), [gw as u32, gh as u32]));
        let max = o.heat.iter().copied().fold(f32::MIN_POSITIVE, f32::max);
        put(rec, "g_hat", &rerun::Image::from_l8(grey(&o.heat, 0.0, max), [gw as u32, gh as u32]));
    }
    if o.state.len() >= 3 {
        put(rec, "arm/tip", &rerun::Points3D::new([(o.state[0], o.state[1], o.state[2])]));
    }
    let names = ["dx", "dy", "dz"];
    for (name, v) in names.iter().zip(o.steps) {
        put(rec, format!("actions/{name}"), &rerun::Scalars::single(f64::from(v)));
    }
    put(rec, "actions/gripper", &rerun::Scalars::single(o.gripper as u8 as f64));
    log_probabilities(rec, &o.logits);
    let t = &o.timings;
    for (name, d) in
        [("preprocess", t.preprocess), ("vision", t.vision), ("localize", t.localize), ("policy", t.policy)]
    {
        put(rec, format!("latency_ms/{name}"), &rerun::Scalars::single(d.as_secs_f64() * 1e3));
    }
}

/// The paper's four heads: dx, dy, dz over {-1, 0, 1} (no `+`: entity paths would escape it),
/// the gripper over {open, closed}.
fn log_probabilities(rec: &rerun::RecordingStream, logits: &[f32]) {
    let heads: [(&str, &[&str]); 4] = [
        ("dx", &["-1", "0", "1"]),
        ("dy", &["-1", "0", "1"]),
        ("dz", &["-1", "0", "1"]),
        ("gripper", &["open", "closed"]),
    ];
    let mut at = 0;
    for (head, values) in heads {
        let Some(z) = logits.get(at..at + values.len()) else { return };
        at += values.len();
        let max = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let total: f32 = z.iter().map(|v| (v - max).exp()).sum();
        for (value, zi) in values.iter().zip(z) {
            let p = f64::from((zi - max).exp() / total);
            put(rec, format!("actions/p/{head}/{value}"), &rerun::Scalars::single(p));
        }
    }
}

fn log_counts(rec: &rerun::RecordingStream, c: &TickCounts, last_swaps: &mut u64) {
    let n = &c.counters;
    rec.set_time("time", c.at);
    rec.set_time_sequence("tick", n.ticks as i64);
    for (name, v) in [("misses", n.misses), ("holds", n.queue_full), ("errors", n.errors), ("swaps", n.swaps)] {
        put(rec, format!("loop/{name}"), &rerun::Scalars::single(v as f64));
    }
    if n.swaps > *last_swaps {
        *last_swaps = n.swaps;
        put(rec, "events", &rerun::TextLog::new(format!("model swap {} at tick {}", n.swaps, n.ticks)));
    }
}
