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
use crate::sim::yrc_peer::{Controller, ALARM_OUT_OF_RANGE};
use crate::sim::{layout, SharedWorld, World, ALARM_UNREACHABLE};
use crate::swap::{Contract, Want};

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

/// When each fault window's recovery settled: the first command after the window's end.
#[derive(Debug, Default)]
struct Recovery {
    /// First window whose recovery is not settled.
    next_window: usize,
    /// Commands sent before this tick, over every segment.
    commands: u64,
    /// Largest number of ticks from a window's end to the next command, by fault.
    ticks: BTreeMap<&'static str, u64>,
    /// Windows that began before the previous one's recovery.
    unrecovered: u64,
}

impl Recovery {
    /// At tick `t` with `total` commands sent so far.
    fn observe(&mut self, plan: &Plan, t: u64, total: u64) {
        // A command this tick settles every window that has ended.
        if total > self.commands {
            while let Some(win) = plan.windows.get(self.next_window).filter(|w| w.end <= t) {
                let r = self.ticks.entry(win.fault.name()).or_default();
                *r = (*r).max(t - win.end);
                self.next_window += 1;
            }
            self.commands = total;
        }
        // A window that began before the previous one's recovery: that one never recovered.
        while plan.windows.get(self.next_window + 1).is_some_and(|w| w.start <= t) {
            self.unrecovered += 1;
            self.next_window += 1;
        }
    }
}

/// What opens a fault on the simulated arm or the bundle directory (the camera, port and
/// model faults act by themselves through the plan).
struct Injector {
    world: SharedWorld,
    /// The MotoMini's controller; None for the Magician.
    controller: Option<Arc<Mutex<Controller>>>,
    /// A corrupt copy of the bundle, offered as a swap.
    bad_bundle: PathBuf,
    contract: Contract,
    kernel: Kernel,
    /// Swaps refused so far.
    refused: Arc<Mutex<u64>>,
}

impl Injector {
    /// For `peer`'s arm, with a corrupt copy of `opts.bundle` in the temporary directory.
    fn new(
        opts: &SoakOptions,
        world: SharedWorld,
        peer: &SimPeer,
        contract: Contract,
        kernel: Kernel,
    ) -> Result<Injector, CliError> {
        let bad_bundle = std::env::temp_dir().join(format!("mial-soak-bad-{}", std::process::id()));
        corrupt_copy(&opts.bundle, &bad_bundle)?;
        let controller = match peer {
            SimPeer::MotoMini(p) => Some(p.controller()),
            SimPeer::Magician(_) => None,
        };
        if let Some(c) = &controller {
            // The fast clock skips idle time; the simulated motion must keep up with it, as the
            // simulated Magician's instantaneous moves do.
            c.lock().expect("controller lock").time_scale = f32::INFINITY;
        }
        Ok(Injector { world, controller, bad_bundle, contract, kernel, refused: Arc::new(Mutex::new(0)) })
    }

    /// The network faults of the open window, if any (they last as long as it does).
    fn network(&self, plan: &Plan, reply_timeout: Duration) {
        if let Some(c) = &self.controller {
            let udp = plan.active().map(|f| f.udp(reply_timeout)).unwrap_or_default();
            c.lock().expect("controller lock").faults = udp;
        }
    }

    /// A window of `f` opens.
    fn enter(&self, f: Fault) {
        match (f, &self.controller) {
            (Fault::ArmAlarm, Some(c)) => c.lock().expect("controller lock").alarm = Some(ALARM_OUT_OF_RANGE),
            (Fault::ServoDropout, Some(c)) => c.lock().expect("controller lock").servo = false,
            (Fault::RemoteLeft, Some(c)) => c.lock().expect("controller lock").remote = false,
            (Fault::ArmAlarm, None) => self.world.lock().expect("world lock").alarms.raise(ALARM_UNREACHABLE),
            (Fault::BadSwap, _) => {
                let (dir, c, n, kernel) =
                    (self.bad_bundle.clone(), self.contract.clone(), self.refused.clone(), self.kernel);
                std::thread::spawn(move || {
                    if crate::swap::prepare(&dir, &c, kernel, Instant::now()).is_err() {
                        *n.lock().expect("counter lock") += 1;
                    }
                });
            }
            _ => {}
        }
    }

    /// After a segment the loop ended on an alarm: the operator clears it (and puts the
    /// controller back in remote mode). Whether the stop left the gripper open.
    fn clear_alarm(&self) -> bool {
        let mut w = self.world.lock().expect("world lock");
        let open = w.gripper == Gripper::Open;
        w.alarms.clear();
        if let Some(c) = &self.controller {
            let mut c = c.lock().expect("controller lock");
            (c.alarm, c.remote, c.faults) = (None, true, Default::default());
        }
        open
    }
}

/// Adds one segment's counters and its end to the report.
fn absorb(report: &mut SoakReport, stats: &Stats, result: Result<(), PipelineError>, base: u64, inject: &Injector) {
    report.commands += stats.counters.commands;
    report.misses += stats.counters.misses;
    report.queue_full += stats.counters.queue_full;
    report.cut_late += stats.counters.cut_late;
    report.link_faults += stats.counters.link_faults;
    report.recoveries += stats.counters.recoveries;
    match result {
        Ok(()) => {}
        Err(PipelineError::Robot(
            RobotError::Alarm(_) | RobotError::ControllerAlarm { .. } | RobotError::NotReady { .. },
        )) => {
            report.alarm_stops += 1;
            // The loop stopped the arm with the gripper open.
            if !inject.clear_alarm() {
                report.errors.push(format!("tick {base}: alarm stop left the gripper closed"));
            }
        }
        Err(PipelineError::Panicked(what)) => {
            report.panics += 1;
            report.errors.push(format!("tick {base}: {what} thread panicked"));
        }
        Err(e) => report.errors.push(format!("tick {base}: {e}")),
    }
}

/// The loop's configuration for the soak: the profile's, holding through faults.
fn soak_config(profile: &Profile, rate_hz: Option<f64>) -> LoopConfig {
    let mut config = LoopConfig::for_profile(profile)
        // Hold through camera and model faults instead of ending the run: the soak is about
        // what the loop does while they last.
        .max_consecutive_errors(u32::MAX)
        .on_stop(Some(Gripper::Open))
        .reconnect(true)
        .build();
    config.period = Duration::from_secs_f64(1.0 / rate_hz.unwrap_or(profile.control.rate_hz));
    config
}

/// Runs the soak.
pub fn run(opts: &SoakOptions, out: &mut impl Write) -> Result<SoakReport, CliError> {
    let started = Instant::now();
    let progress = if opts.json { Progress::hidden() } else { Progress::new(opts.ticks, "soak ticks") };
    let profile = Profile::load(&super::run::find_profile(None))?;
    let limits = profile.limits();
    let manifest = crate::bundle::Manifest::load(&opts.bundle)?;
    let (w, h) = (manifest.input.width, manifest.input.height);
    let kernel = Kernel::detect()?;
    // Opened once and checked as a deployed model is; every segment runs the same model.
    let (_, model) = crate::swap::admit(&opts.bundle, &Want::start((w, h), None, Precision::F32), kernel)?;
    let model = SharedBrain::new(model);
    let plan = Plan::random(opts.seed, opts.ticks, &opts.faults);
    let mut report = SoakReport { arm: opts.arm.name(), ..SoakReport::default() };
    for win in &plan.windows {
        *report.windows.entry(win.fault.name()).or_default() += 1;
    }
    let view = View::default();
    let world = World::new(profile.sim.home, layout(opts.seed, 2, 2, &view)).shared();
    let reply_timeout = Duration::from_millis(profile.robot.reply_timeout_ms);
    let (mut arm, peer) = soak_arm(opts, &plan, world.clone(), limits, reply_timeout)?;
    let contract = Contract::of(&manifest, (w, h), None, Precision::F32);
    let inject = Injector::new(opts, world.clone(), &peer, contract, kernel)?;
    let config = soak_config(&profile, opts.rate_hz);
    let tick = plan.tick();
    let (mut base, mut recovery) = (0u64, Recovery::default());
    while base < opts.ticks {
        let brain =
            FaultyBrain { inner: model.clone(), plan: plan.clone(), spike: config.period + Duration::from_millis(20) };
        let camera = FaultyCamera { inner: SimCamera::new(world.clone(), view, w, h), plan: plan.clone() };
        let cfg = LoopConfig { ticks: Some(opts.ticks - base), ..config.clone() };
        let (stop, mut entered) = (AtomicBool::new(false), None);
        let commands_before = recovery.commands;
        let mut status = |s: &Stats| {
            let t = base + s.counters.ticks;
            tick.store(t, Ordering::Release);
            let total = commands_before + s.counters.commands;
            recovery.observe(&plan, t, total);
            inject.network(&plan, reply_timeout);
            if let Some(f) = plan.active() {
                if entered != Some(t) && plan.windows.iter().any(|w| w.start == t) {
                    entered = Some(t);
                    inject.enter(f);
                }
            }
            if s.counters.ticks.is_multiple_of(200) {
                progress.set_position(t);
                let open = plan.active().map_or("none", Fault::name);
                progress.set_message(format!("commands {total}  misses {}  faults open: {open}", s.counters.misses));
            }
        };
        let clock = Arc::new(FastClock::new());
        let (stats, result) = pipeline::run(
            &cfg,
            clock,
            Box::new(camera),
            Box::new(brain),
            crossbeam_channel::never(),
            &mut *arm,
            &stop,
            &mut status,
        );
        absorb(&mut report, &stats, result, base, &inject);
        base += stats.counters.ticks.max(1);
    }
    progress.finish();
    std::thread::sleep(Duration::from_millis(300)); // let a last swap check finish
    let peer_stats = peer.stop()?;
    report.outside_box = peer_stats.outside_box;
    report.swaps_refused = *inject.refused.lock().expect("counter lock");
    (report.recovery_ticks_max, report.unrecovered) = (recovery.ticks, recovery.unrecovered);
    report.ticks = base.min(opts.ticks);
    {
        let w = world.lock().expect("world lock");
        report.safe_end = w.gripper == Gripper::Open && limits.contains(w.tip);
    }
    // A temporary directory of our own; one left behind is harmless, so its removal may fail.
    std::fs::remove_dir_all(&inject.bad_bundle).ok();
    report.wall_s = started.elapsed().as_secs_f64();
    let text = if opts.json { serde_json::to_string(&report) } else { serde_json::to_string_pretty(&report) };
    writeln!(out, "{}", text.expect("a report serialises"))?;
    Ok(report)
}
