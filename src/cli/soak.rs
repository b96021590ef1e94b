//! `mial soak`: the loop on the simulated arm for many ticks while the plan in
//! [`crate::sim::faults`] breaks the camera, the cable, the replies, the arm and the model,
//! counting what must never happen (commands outside the box, late commands, panics) and
//! how many ticks the loop needs to command again after each fault clears.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::CliError;
use crate::bundle::Precision;
use crate::clock::FastClock;
use crate::config::Profile;
use crate::localize::Kernel;
use crate::pipeline::{self, LoopConfig, PipelineError, SharedBrain, Stats};
use crate::progress::Progress;
use crate::robot::arm::Effector;
use crate::robot::{Arm, ArmDriver, DobotProtocol, Gripper, Link, RobotError};
use crate::safety::Limits;
use crate::sim::arms::{SimArm, SimPeer};
use crate::sim::camera::{SimCamera, View};
use crate::sim::dobot_peer::DobotPeer;
use crate::sim::faults::{Fault, FaultyBrain, FaultyCamera, FaultyPort, Plan};
use crate::sim::yrc_peer::ALARM_OUT_OF_RANGE;
use crate::sim::{layout, SharedWorld, World, ALARM_UNREACHABLE};
use crate::swap::Want;

/// Options of `mial soak`.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    /// Ticks to run.
    pub ticks: u64,
    /// Faults to inject.
    pub faults: Vec<Fault>,
    /// Which simulated arm.
    pub arm: SimArm,
    /// Seed of the layout and the fault plan.
    pub seed: u64,
    /// Bundle driving the arm (a small one, so the soak runs far faster than real time).
    pub bundle: PathBuf,
    /// Tick rate (default: the sim profile's, 5 Hz).
    pub rate_hz: Option<f64>,
    /// Print one JSON object.
    pub json: bool,
}

/// What a soak measured.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct SoakReport {
    /// The simulated arm.
    pub arm: &'static str,
    /// Ticks run.
    pub ticks: u64,
    /// Fault windows opened, by fault.
    pub windows: BTreeMap<&'static str, u64>,
    /// Commands sent.
    pub commands: u64,
    /// Deadline misses (holds).
    pub misses: u64,
    /// Holds because the arm could not take another motion yet (its queue full, or a move
    /// still running).
    pub queue_full: u64,
    /// Moves whose target left the workspace box, counted by the simulated arm (must be 0).
    pub outside_box: u64,
    /// Steps whose last packets were not sent because their tick had ended (a late command is
    /// never written: this counts the times that rule had to act).
    pub cut_late: u64,
    /// Pipeline threads that panicked (must be 0).
    pub panics: u64,
    /// Times an alarm stopped the loop (each then cleared, as an operator would).
    pub alarm_stops: u64,
    /// Corrupt bundles offered and refused.
    pub swaps_refused: u64,
    /// Link faults and reconnects.
    pub link_faults: u64,
    /// Reconnects.
    pub recoveries: u64,
    /// Largest number of ticks from a fault's end to the next command, by fault.
    pub recovery_ticks_max: BTreeMap<&'static str, u64>,
    /// Windows after which no command came before the next fault (must be 0).
    pub unrecovered: u64,
    /// Whether the run ended with the arm stopped, the gripper open and the tip in the box.
    pub safe_end: bool,
    /// Other errors that ended a segment early.
    pub errors: Vec<String>,
    /// Wall time, s.
    pub wall_s: f64,
}

/// The simulated arm under test and the driver talking to it: the Magician's serial port
/// wrapped in the plan's faults, the MotoMini's controller (its faults are switched by the
/// soak as windows open).
fn soak_arm(
    opts: &SoakOptions,
    plan: &Plan,
    world: SharedWorld,
    limits: Limits,
    reply_timeout: Duration,
) -> Result<(Box<dyn ArmDriver>, SimPeer), CliError> {
    match opts.arm {
        SimArm::Magician => {
            let (ours, theirs) =
                serialport::TTYPort::pair().map_err(|e| CliError::SimArm { arm: "magician", source: e.into() })?;
            let peer = DobotPeer::spawn_watching(Box::new(theirs), world, Some(limits));
            let rng = fastrand::Rng::with_seed(opts.seed);
            let port = FaultyPort { inner: ours, plan: plan.clone(), rng, reply_timeout };
            let link = Link::new(Box::new(port), Box::new(DobotProtocol::default()), reply_timeout);
            Ok((Box::new(Arm::new(link, Effector::Suction, 1)), SimPeer::Magician(peer)))
        }
        SimArm::MotoMini => SimArm::MotoMini
            .spawn(world, Some(limits), reply_timeout)
            .map_err(|source| CliError::SimArm { arm: "motomini", source }),
    }
}

fn corrupt_copy(bundle: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for e in std::fs::read_dir(bundle)? {
        let e = e?;
        if e.file_type()?.is_file() {
            std::fs::copy(e.path(), to.join(e.file_name()))?;
        }
    }
    let onnx = to.join("vision.onnx");
    let mut bytes = std::fs::read(&onnx)?;
    bytes.truncate(bytes.len() / 2);
    std::fs::write(onnx, bytes)
}

/// `--faults` for `arm`: `all`, or comma-separated names of faults that arm has.
pub fn parse_faults(s: &str, arm: SimArm) -> Result<Vec<Fault>, CliError> {
    let known: &[Fault] = match arm {
        SimArm::Magician => &Fault::ALL,
        SimArm::MotoMini => &Fault::MOTOMINI,
    };
    if s == "all" {
        return Ok(known.to_vec());
    }
    s.split(',')
        .map(|n| {
            Fault::from_name(n).filter(|f| known.contains(f)).ok_or_else(|| {
                let names: Vec<&str> = known.iter().map(|f| f.name()).collect();
                CliError::Usage {
                    flag: "--faults",
                    why: format!(
                        "`{n}` is not a fault of the {}; expected `all` or some of {}",
                        arm.name(),
                        names.join(", ")
                    ),
                }
            })
        })
        .collect()
}

/// `mial soak`: runs, prints the report, and fails when a safety invariant broke.
pub fn command(opts: &SoakOptions, out: &mut impl Write) -> Result<(), CliError> {
    let report = run(opts, out)?;
    let bad = report.outside_box + report.panics + report.unrecovered;
    if bad > 0 || !report.safe_end || !report.errors.is_empty() {
        return Err(CliError::Invariant { run: "soak", what: "a safety invariant failed".into() });
    }
    Ok(())
}

/// Runs the soak.
pub fn run(opts: &SoakOptions, out: &mut impl Write) -> Result<SoakReport, CliError> {
    let started = Instant::now();
    let progress = if opts.json { Progress::hidden() } else { Progress::new(opts.ticks, "soak ticks") };
    let profile = Profile::load(&super::run::find_profile(None))?;
    let limits = profile.limits();
    let manifest = crate::bundle::Manifest::load(&opts.bundle)?;
    let (w, h) = (manifest.input.width, manifest.input.height);
    let contract = crate::swap::Contract::of(&manifest, (w, h), None, Precision::F32);
    let kernel = Kernel::detect()?;
    // Opened once and checked as a deployed model is; every segment runs the same model.
    let (_, model) = crate::swap::admit(&opts.bundle, &Want::start((w, h), None, Precision::F32), kernel)?;
    let model = SharedBrain::new(model);
    let plan = Plan::random(opts.seed, opts.ticks, &opts.faults);
    let mut report = SoakReport { arm: opts.arm.name(), ..SoakReport::default() };
    for win in &plan.windows {
        *report.windows.entry(win.fault.name()).or_default() += 1;
    }
    let bad_bundle = std::env::temp_dir().join(format!("mial-soak-bad-{}", std::process::id()));
    corrupt_copy(&opts.bundle, &bad_bundle)?;

    let view = View::default();
    let world = World::new(profile.sim.home, layout(opts.seed, 2, 2, &view)).shared();
    let reply_timeout = Duration::from_millis(profile.robot.reply_timeout_ms);
    let (mut arm, peer) = soak_arm(opts, &plan, world.clone(), limits, reply_timeout)?;
    let controller = match &peer {
        SimPeer::MotoMini(p) => Some(p.controller()),
        SimPeer::Magician(_) => None,
    };
    if let Some(c) = &controller {
        // The fast clock skips idle time; the simulated motion must keep up with it, as the
        // simulated Magician's instantaneous moves do.
        c.lock().expect("controller lock").time_scale = f32::INFINITY;
    }
    let mut config = LoopConfig::for_profile(&profile)
        // Hold through camera and model faults instead of ending the run: the soak is about
        // what the loop does while they last.
        .max_consecutive_errors(u32::MAX)
        .on_stop(Some(Gripper::Open))
        .reconnect(true)
        .build();
    config.period = Duration::from_secs_f64(1.0 / opts.rate_hz.unwrap_or(profile.control.rate_hz));
    let tick = plan.tick();
    let refused = Arc::new(Mutex::new(0u64));
    let mut base = 0u64;
    let mut recovery: BTreeMap<&'static str, u64> = BTreeMap::new();
    let mut next_window = 0usize; // first window whose recovery is not settled
    let mut last_commands_total = 0u64;
    while base < opts.ticks {
        let brain =
            FaultyBrain { inner: model.clone(), plan: plan.clone(), spike: config.period + Duration::from_millis(20) };
        let camera = FaultyCamera { inner: SimCamera::new(world.clone(), view, w, h), plan: plan.clone() };
        let cfg = LoopConfig { ticks: Some(opts.ticks - base), ..config.clone() };
        let stop = AtomicBool::new(false);
        let mut entered = None;
        let commands_before = last_commands_total;
        let mut status = |s: &Stats| {
            let t = base + s.counters.ticks;
            tick.store(t, Ordering::Release);
            let total = commands_before + s.counters.commands;
            // A command this tick settles every window that has ended.
            if total > last_commands_total {
                while let Some(win) = plan.windows.get(next_window).filter(|w| w.end <= t) {
                    let r = recovery.entry(win.fault.name()).or_default();
                    *r = (*r).max(t - win.end);
                    next_window += 1;
                }
                last_commands_total = total;
            }
            // A window that began before the previous one's recovery: that one never recovered.
            while plan.windows.get(next_window + 1).is_some_and(|w| w.start <= t) {
                report.unrecovered += 1;
                next_window += 1;
            }
            if let Some(c) = &controller {
                // The network faults last as long as their window.
                let udp = plan.active().map(|f| f.udp(reply_timeout)).unwrap_or_default();
                c.lock().expect("controller lock").faults = udp;
            }
            if let Some(f) = plan.active() {
                if entered != Some(t) && plan.windows.iter().any(|w| w.start == t) {
                    entered = Some(t);
                    match (f, &controller) {
                        (Fault::ArmAlarm, Some(c)) => {
                            c.lock().expect("controller lock").alarm = Some(ALARM_OUT_OF_RANGE)
                        }
                        (Fault::ServoDropout, Some(c)) => c.lock().expect("controller lock").servo = false,
                        (Fault::RemoteLeft, Some(c)) => c.lock().expect("controller lock").remote = false,
                        (Fault::ArmAlarm, None) => world.lock().expect("world lock").alarms.raise(ALARM_UNREACHABLE),
                        (Fault::BadSwap, _) => {
                            let (dir, c, n) = (bad_bundle.clone(), contract.clone(), refused.clone());
                            std::thread::spawn(move || {
                                if crate::swap::prepare(&dir, &c, kernel, Instant::now()).is_err() {
                                    *n.lock().expect("counter lock") += 1;
                                }
                            });
                        }
                        _ => {}
                    }
                }
            }
            if s.counters.ticks.is_multiple_of(200) {
                progress.set_position(t);
                progress.set_message(format!(
                    "commands {total}  misses {}  faults open: {}",
                    s.counters.misses,
                    plan.active().map_or("none", Fault::name)
                ));
            }
        };
        let (stats, result) = pipeline::run(
            &cfg,
            Arc::new(FastClock::new()),
            Box::new(camera),
            Box::new(brain),
            crossbeam_channel::never(),
            &mut *arm,
            &stop,
            &mut status,
        );
        report.commands += stats.counters.commands;
        report.misses += stats.counters.misses;
        report.queue_full += stats.counters.queue_full;
        report.cut_late += stats.counters.cut_late;
        report.link_faults += stats.counters.link_faults;
        report.recoveries += stats.counters.recoveries;
        base += stats.counters.ticks.max(1);
        match result {
            Ok(()) => {}
            Err(PipelineError::Robot(
                RobotError::Alarm(_) | RobotError::ControllerAlarm { .. } | RobotError::NotReady { .. },
            )) => {
                report.alarm_stops += 1;
                // The loop stopped the arm with the gripper open; the operator clears the
                // alarm (and puts the controller back in remote mode).
                let mut w = world.lock().expect("world lock");
                if w.gripper != Gripper::Open {
                    report.errors.push(format!("tick {base}: alarm stop left the gripper closed"));
                }
                w.alarms.clear();
                if let Some(c) = &controller {
                    let mut c = c.lock().expect("controller lock");
                    (c.alarm, c.remote, c.faults) = (None, true, Default::default());
                }
            }
            Err(PipelineError::Panicked(what)) => {
                report.panics += 1;
                report.errors.push(format!("tick {base}: {what} thread panicked"));
            }
            Err(e) => report.errors.push(format!("tick {base}: {e}")),
        }
    }
    progress.finish();
    std::thread::sleep(Duration::from_millis(300)); // let a last swap check finish
    let peer_stats = peer.stop()?;
    report.outside_box = peer_stats.outside_box;
    report.swaps_refused = *refused.lock().expect("counter lock");
    report.recovery_ticks_max = recovery;
    report.ticks = base.min(opts.ticks);
    {
        let w = world.lock().expect("world lock");
        report.safe_end = w.gripper == Gripper::Open && limits.contains(w.tip);
    }
    let _ = std::fs::remove_dir_all(&bad_bundle);
    report.wall_s = started.elapsed().as_secs_f64();
    if opts.json {
        writeln!(out, "{}", serde_json::to_string(&report).expect("a report serialises"))?;
    } else {
        writeln!(out, "{}", serde_json::to_string_pretty(&report).expect("a report serialises"))?;
    }
    Ok(report)
}
