//! `mial run`: the deployed loop. With no arguments it drives the simulated arm from
//! `firmware-config/sim.toml` on the bundled model.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Instant;

use super::CliError;
use crate::capture::Frame;
use crate::config::Profile;
use crossbeam_channel::Receiver;

use crate::pipeline::watch::{Tap, Watched};
use crate::pipeline::{self, Brain, Prepared, Stage, Stats};
use crate::rig::Rig;

/// The profile `mial run` uses without `--config`.
pub const DEFAULT_PROFILE: &str = "firmware-config/sim.toml";

/// Options of `mial run`.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Profile path (default [`DEFAULT_PROFILE`], then the copy beside the crate's sources).
    pub config: Option<PathBuf>,
    /// Stop after this many ticks.
    pub ticks: Option<u64>,
    /// Print one JSON object at the end.
    pub json: bool,
    /// Override `control.clock` with `fast` (simulation only).
    pub fast: bool,
    /// Swap models when the bundle directory changes (SIGHUP always re-reads the profile).
    pub watch: bool,
    /// A Rerun recording of the run (`--rerun`, `--rerun-connect`).
    pub rerun: Option<crate::pipeline::watch::RerunTarget>,
}

/// Finds the profile: the given path, or the default one in the working directory, or the
/// one in the source tree this binary was built from (so `cargo run` works from anywhere).
pub fn find_profile(config: Option<&Path>) -> PathBuf {
    match config {
        Some(p) => p.to_path_buf(),
        None if Path::new(DEFAULT_PROFILE).exists() => PathBuf::from(DEFAULT_PROFILE),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_PROFILE),
    }
}

/// Runs the loop for the options' profile.
pub fn run(opts: &RunOptions, out: &mut impl Write) -> Result<(), CliError> {
    let started = Instant::now();
    let path = find_profile(opts.config.as_deref());
    let mut profile = Profile::load(&path)?;
    if opts.fast {
        profile.control.clock = crate::config::ClockKind::Fast;
        // Re-validated: `fast` is only allowed in simulation.
        profile.validate()?;
    }
    crate::realtime::configure(profile.control.realtime);
    let mut rig = Rig::open(&profile, opts.ticks)?;
    // One step off the clock so tract's first-run allocations and caches are not tick 0's.
    let (w, h) = rig.source.size();
    // Its result is no test of the model (a blank frame): the ticks judge it.
    let _ = rig.brain.decide(&Frame::new(w, h), &[0.0; 4]);
    let ready = started.elapsed();

    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone())?;
    }
    let hup = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGHUP, hup.clone())?;
    let (swap_tx, mut swap_rx) = crossbeam_channel::bounded(1);
    let (tap, rerun) = super::rerun::start(opts.rerun.as_ref(), "run")?.unzip();
    let counts = tap.as_ref().map(crate::pipeline::watch::Tap::count_tap);
    let tap = tap.map(|t| Arc::new(std::sync::Mutex::new(t)));
    let order = profile.model.order.as_deref().and_then(crate::localize::Order::from_name);
    let contract = crate::swap::Contract::of(rig.brain.engine_mut().manifest(), (w, h), order, profile.model.precision)
        .drawn(profile.model.draw());
    let profile_path = path.clone();
    // SIGHUP re-reads the profile, so a new `model.bundle` path takes effect.
    let bundle_source: crate::swap::BundleSource = Box::new(move || {
        let p = Profile::load(&profile_path).map_err(|e| e.to_string())?;
        Ok(p.resolve(&p.model.bundle))
    });
    let _watcher = crate::swap::Watcher::spawn(
        bundle_source,
        contract,
        crate::localize::Kernel::detect()?,
        hup,
        opts.watch,
        swap_tx,
        Box::new(|line| eprintln!("\nmial: {line}")),
    );
    if !opts.json {
        announce(&path, &profile, &mut rig, ready);
    }
    let mut last_print = Instant::now();
    let json = opts.json;
    let mut first_command = None;
    let mut status = |s: &Stats| {
        if let Some(c) = &counts {
            c.counts(&s.counters);
        }
        if s.counters.commands > 0 && first_command.is_none() {
            first_command = Some(started.elapsed());
        }
        if !json && last_print.elapsed().as_millis() >= 250 {
            last_print = Instant::now();
            let e2e = s.histogram(Stage::EndToEnd);
            eprint!(
                "\rtick {:>6}  sent {:>6}  misses {:>4}  drops {:>4}  errors {:>3}  end-to-end p50 {:6.1} ms  p99 {:6.1} ms ",
                s.counters.ticks,
                s.counters.commands,
                s.counters.misses,
                s.counters.drops,
                s.counters.errors,
                e2e.p50().as_secs_f64() * 1e3,
                e2e.p99().as_secs_f64() * 1e3
            );
        }
    };
    let Rig { config, clock, source, brain, mut arm, sim } = rig;
    let mut brain: Box<dyn crate::pipeline::Brain> = Box::new(brain);
    if let Some(tap) = &tap {
        brain = Box::new(Watched { inner: brain, tap: tap.clone() });
        swap_rx = watch_swaps(swap_rx, tap.clone());
    }
    let (stats, result) = pipeline::run(&config, clock, source, brain, swap_rx, &mut *arm, &stop, &mut status);
    drop((tap, counts));
    let rerun = rerun.map(super::rerun::Session::finish);
    let by_signal = stop.load(std::sync::atomic::Ordering::Acquire);
    let end = RunEnd { report: stats.report(config.warmup_ticks), ready, first_command, by_signal, sim, rerun };
    print_report(end, &result, json, out)?;
    result?;
    Ok(())
}

/// The start-up line: profile, model, camera, arm, rate and clock, time to ready.
fn announce(path: &Path, profile: &Profile, rig: &mut Rig, ready: std::time::Duration) {
    eprintln!(
        "mial run: {} | {} | {} on {} | {:.1} Hz, {} clock | ready in {:.0} ms (Ctrl-C stops the arm)",
        path.display(),
        rig.brain.engine_mut().manifest().name,
        rig.source.describe(),
        match (profile.is_sim(), profile.robot.protocol) {
            (true, crate::config::ProtocolKind::Hses) => "the simulated MotoMini (HSES on 127.0.0.1)",
            (true, _) => "the simulated Dobot (pseudo-terminal)",
            _ => &profile.robot.port,
        },
        profile.control.rate_hz,
        match profile.control.clock {
            crate::config::ClockKind::Real => "real",
            crate::config::ClockKind::Fast => "fast",
        },
        ready.as_secs_f64() * 1e3,
    );
}

/// What the summary reports of a finished run.
struct RunEnd {
    report: crate::pipeline::Report,
    ready: std::time::Duration,
    first_command: Option<std::time::Duration>,
    /// Stopped by SIGINT/SIGTERM rather than by `--ticks`.
    by_signal: bool,
    sim: Option<crate::rig::SimRig>,
    rerun: Option<crate::pipeline::watch::RerunSummary>,
}

/// Every model swapped in is wrapped around the run's Rerun tap, on its way to the loop.
fn watch_swaps(swaps: Receiver<Prepared>, tap: Arc<std::sync::Mutex<Tap>>) -> Receiver<Prepared> {
    let (tx, rx) = crossbeam_channel::bounded(1);
    std::thread::spawn(move || {
        for p in swaps {
            let p = Prepared { brain: Box::new(Watched { inner: p.brain, tap: tap.clone() }), ..p };
            if tx.send(p).is_err() {
                return; // the loop has ended
            }
        }
    });
    rx
}

/// The end-of-run summary: one JSON object, or the table.
fn print_report(
    end: RunEnd,
    result: &Result<(), crate::pipeline::PipelineError>,
    json: bool,
    out: &mut impl Write,
) -> Result<(), CliError> {
    let RunEnd { report, ready, first_command, by_signal, sim, rerun } = end;
    let peer = sim.map(|(peer, world, _)| (peer.stop(), world));
    if json {
        let mut doc = serde_json::to_value(&report).expect("a report serialises");
        doc["startup_ms"] = (ready.as_secs_f64() * 1e3).into();
        doc["first_command_ms"] = first_command.map(|d| d.as_secs_f64() * 1e3).into();
        doc["stopped_by"] = match &result {
            Ok(()) if by_signal => "signal".into(),
            Ok(()) => "ticks".into(),
            Err(e) => e.to_string().into(),
        };
        doc["rerun"] = serde_json::to_value(rerun).expect("a summary serialises");
        if let Some((peer, world)) = &peer {
            let w = world.lock().expect("world lock");
            let outside = peer.as_ref().map(|s| s.outside_box).ok();
            doc["sim"] = serde_json::json!({
                "tip_mm": w.tip, "moves": w.moves, "alarms": w.alarms.ids().collect::<Vec<_>>(),
                "outside_box": outside,
            });
        }
        writeln!(out, "{doc}")?;
    } else {
        eprintln!();
        writeln!(
            out,
            "ticks {}  commands {}  motions {}  misses {}  queue-full holds {}  drops {}  late decisions discarded {}  errors {}  swaps {}",
            report.counters.ticks,
            report.counters.commands,
            report.counters.motions,
            report.counters.misses,
            report.counters.queue_full,
            report.counters.drops,
            report.counters.late_discarded,
            report.counters.errors,
            report.counters.swaps
        )?;
        writeln!(out, "{:<11} {:>7} {:>10} {:>10} {:>10}", "stage", "count", "p50 ms", "p99 ms", "max ms")?;
        for s in &report.stages {
            writeln!(out, "{:<11} {:>7} {:>10.3} {:>10.3} {:>10.3}", s.stage, s.count, s.p50_ms, s.p99_ms, s.max_ms)?;
        }
        writeln!(
            out,
            "allocations per tick after warm-up: control thread {:.2}, inference thread {:.1} (tract)",
            report.control_allocs_per_tick, report.inference_allocs_per_tick
        )?;
        if let Some(r) = rerun {
            writeln!(
                out,
                "rerun: {} steps recorded, {} dropped (the logger behind; no deadline waited)",
                r.logged, r.dropped
            )?;
        }
    }
    Ok(())
}
