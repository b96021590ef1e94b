//! The loop against the simulated Dobot on a real pseudo-terminal, with a mock clock and a
//! scripted model, so deadlines and outcomes are deterministic.

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use mial::capture::{CaptureError, Frame, FrameSource};
use mial::clock::MockClock;
use mial::pipeline::brain::ScriptedBrain;
use mial::pipeline::{self, Brain, LoopConfig, PipelineError, Stats};
use mial::robot::arm::Effector;
use mial::robot::{Arm, ArmDriver, DobotProtocol, Gripper, Link};
use mial::safety::Limits;
use mial::sim::arms::{SimArm, SimPeer};
use mial::sim::camera::{SimCamera, View};
use mial::sim::dobot_peer::DobotPeer;
use mial::sim::{layout, SharedWorld, World};

const MS: Duration = Duration::from_millis(1);

fn config(ticks: u64, on_stop: Option<Gripper>) -> LoopConfig {
    let limits =
        Limits { min: [150.0, -75.0, 5.0], max: [290.0, 75.0, 120.0], step_mm: [10.0, 10.0, 10.0], reach_mm: 320.0 };
    LoopConfig::builder(200 * MS, limits)
        .max_consecutive_errors(3)
        .on_stop(on_stop)
        .ticks(Some(ticks))
        .warmup_ticks(2)
        .build()
}

struct Sim {
    world: SharedWorld,
    peer: SimPeer,
    arm: Box<dyn ArmDriver>,
    camera: SimCamera,
}

fn sim() -> Sim {
    let view = View::default();
    let world = World::new([220.0, 0.0, 60.0], layout(3, 2, 1, &view)).shared();
    let (arm, peer) = SimArm::Magician.spawn(world.clone(), None, 200 * MS).expect("the simulated Magician");
    let camera = SimCamera::new(world.clone(), view, 32, 32);
    Sim { world, peer, arm, camera }
}

/// Runs the loop with `brain` on `clock`, no swaps, no stop request.
fn run_with(
    cfg: &LoopConfig,
    clock: Arc<MockClock>,
    camera: impl FrameSource + 'static,
    brain: impl Brain + 'static,
    arm: &mut dyn ArmDriver,
) -> (Stats, Result<(), PipelineError>) {
    let never = crossbeam_channel::never();
    pipeline::run(cfg, clock, Box::new(camera), Box::new(brain), never, arm, &AtomicBool::new(false), &mut |_| {})
}

type Script = Box<dyn FnMut(u64, &[f32]) -> (Duration, [i32; 3], Gripper) + Send>;

fn run(script: Script, cfg: &LoopConfig, stop: &AtomicBool) -> (Stats, Result<(), PipelineError>, World) {
    let mut s = sim();
    let clock = Arc::new(MockClock::new());
    let brain = ScriptedBrain::new(clock.clone(), script);
    let (stats, result) = pipeline::run(
        cfg,
        clock,
        Box::new(s.camera),
        Box::new(brain),
        crossbeam_channel::never(),
        &mut *s.arm,
        stop,
        &mut |_| {},
    );
    s.peer.stop().unwrap();
    let world = s.world.lock().unwrap().clone();
    (stats, result, world)
}

/// +x every tick; tick 3 takes 250 ms (past its deadline), tick 7 takes 450 ms (it also
/// swallows tick 8), the rest 40 ms.
fn slow_ticks() -> Script {
    Box::new(|call, _| {
        let took = match call {
            3 => 250 * MS,
            7 => 450 * MS,
            _ => 40 * MS,
        };
        (took, [1, 0, 0], Gripper::Open)
    })
}

#[test]
fn late_decisions_are_misses_and_are_never_sent() {
    let (stats, result, world) = run(slow_ticks(), &config(12, Some(Gripper::Open)), &AtomicBool::new(false));
    result.unwrap();
    assert_eq!(stats.counters.ticks, 12);
    // Ticks 3 and 7 were late; tick 8 began while 7 was still being decided.
    assert_eq!(stats.counters.misses, 3, "{stats:?}");
    assert_eq!(stats.counters.commands, 9);
    assert_eq!(stats.counters.late_discarded, 2);
    // Every sent command moved +10 mm in x, from 220 (capped at the box's 290).
    assert_eq!(world.moves, 7);
    assert_eq!(world.tip, [290.0, 0.0, 60.0]);
}

#[test]
fn the_same_script_gives_the_same_run() {
    let a = run(slow_ticks(), &config(12, None), &AtomicBool::new(false));
    let b = run(slow_ticks(), &config(12, None), &AtomicBool::new(false));
    assert_eq!(
        (a.0.counters.commands, a.0.counters.misses, a.2.tip, a.2.moves),
        (b.0.counters.commands, b.0.counters.misses, b.2.tip, b.2.moves)
    );
}

#[test]
fn a_random_walk_policy_never_takes_the_arm_out_of_the_box() {
    let mut rng = fastrand::Rng::with_seed(11);
    let poses = Arc::new(Mutex::new(Vec::new()));
    let seen = poses.clone();
    let script: Script = Box::new(move |_, state| {
        seen.lock().unwrap().push([state[0] * 10.0, state[1] * 10.0, state[2] * 10.0]);
        (5 * MS, [rng.i32(-1..=1), rng.i32(-1..=1), rng.i32(-1..=1)], Gripper::Open)
    });
    let cfg = config(300, None);
    let (stats, result, world) = run(script, &cfg, &AtomicBool::new(false));
    result.unwrap();
    assert_eq!(stats.counters.misses, 0);
    let poses = poses.lock().unwrap();
    assert_eq!(poses.len(), 300);
    assert!(poses.iter().chain([&world.tip]).all(|p| cfg.limits.contains(*p)), "left the box");
    assert!(world.alarms.is_clear());
}

#[test]
fn a_stop_request_stops_the_arm_and_leaves_the_gripper_as_configured() {
    for (on_stop, want) in [(Some(Gripper::Open), Gripper::Open), (None, Gripper::Closed)] {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let script: Script = Box::new(move |call, _| {
            if call == 4 {
                // What Ctrl-C does (signal-hook sets this flag).
                flag.store(true, std::sync::atomic::Ordering::Release);
            }
            (5 * MS, [0, 0, -1], Gripper::Closed)
        });
        let (stats, result, world) = run(script, &config(1000, on_stop), &stop);
        result.unwrap();
        assert_eq!(stats.counters.ticks, 5, "stopped at the tick the flag was seen");
        assert_eq!(world.gripper, want);
    }
}

#[derive(Debug)]
struct BrokenCamera;

impl FrameSource for BrokenCamera {
    fn describe(&self) -> String {
        "broken".into()
    }
    fn size(&self) -> (usize, usize) {
        (32, 32)
    }
    fn is_live(&self) -> bool {
        false
    }
    fn grab(&mut self, _: &mut Frame, _: Duration) -> Result<(), CaptureError> {
        Err(CaptureError::Timeout { source_name: "broken", timeout_ms: 1 })
    }
}

#[test]
fn repeated_camera_failures_stop_the_arm_with_the_gripper_open() {
    let mut s = sim();
    let clock = Arc::new(MockClock::new());
    let brain = ScriptedBrain::new(clock.clone(), Box::new(|_, _: &[f32]| (MS, [1, 1, 1], Gripper::Closed)));
    let (stats, result) = run_with(&config(50, Some(Gripper::Open)), clock, BrokenCamera, brain, &mut *s.arm);
    let e = result.unwrap_err();
    assert!(matches!(e, PipelineError::Capture(CaptureError::Timeout { .. })), "{e}");
    assert_eq!((stats.counters.commands, stats.counters.errors), (0, 3));
    s.peer.stop().unwrap();
    let w = s.world.lock().unwrap();
    assert_eq!((w.moves, w.gripper), (0, Gripper::Open));
}

/// A camera that produces frames faster than the model reads them.
struct FastCamera(u64);

impl FrameSource for FastCamera {
    fn describe(&self) -> String {
        "fast".into()
    }
    fn size(&self) -> (usize, usize) {
        (8, 8)
    }
    fn grab(&mut self, out: &mut Frame, now: Duration) -> Result<(), CaptureError> {
        std::thread::sleep(Duration::from_micros(200));
        (out.seq, out.captured_at) = (self.0, now);
        self.0 += 1;
        Ok(())
    }
}

#[test]
fn a_live_camera_faster_than_the_model_drops_stale_frames_and_counts_them() {
    let mut s = sim();
    let clock = Arc::new(MockClock::new());
    let brain = ScriptedBrain::new(
        clock.clone(),
        Box::new(|_, _: &[f32]| {
            std::thread::sleep(Duration::from_millis(3));
            (MS, [0, 0, 0], Gripper::Open)
        }),
    );
    let (stats, result) = run_with(&config(20, None), clock, FastCamera(0), brain, &mut *s.arm);
    result.unwrap();
    assert_eq!(stats.counters.commands, 20);
    assert!(stats.counters.drops > 20, "drops {}", stats.counters.drops);
    s.peer.stop().unwrap();
}

#[test]
fn an_arm_alarm_stops_the_loop_within_a_second() {
    let mut s = sim();
    let world = s.world.clone();
    let clock = Arc::new(MockClock::new());
    let brain = ScriptedBrain::new(clock.clone(), move |call, _: &[f32]| {
        if call == 6 {
            // What the Magician does when a joint hits its limit.
            world.lock().unwrap().alarms.raise(mial::sim::ALARM_UNREACHABLE);
        }
        (MS, [0, 0, 0], Gripper::Closed)
    });
    let (stats, result) = run_with(&config(100, Some(Gripper::Open)), clock, s.camera, brain, &mut *s.arm);
    let e = result.unwrap_err();
    assert!(
        matches!(e, PipelineError::Robot(mial::robot::RobotError::Alarm(a)) if a.ids().eq([mial::sim::ALARM_UNREACHABLE])),
        "{e}"
    );
    // Raised during tick 6's decision, seen by tick 7's alarm read, before its motion:
    // alarms are read every tick.
    assert_eq!(stats.counters.ticks, 7);
    s.peer.stop().unwrap();
    assert_eq!(s.world.lock().unwrap().gripper, Gripper::Open);
}

/// The far end of the serial line answers every request with noise.
fn garbage_peer(mut port: serialport::TTYPort) -> std::thread::JoinHandle<()> {
    use std::io::{Read, Write};
    std::thread::spawn(move || {
        let _ = serialport::SerialPort::set_timeout(&mut port, 50 * MS);
        let mut buf = [0u8; 64];
        let mut rng = fastrand::Rng::with_seed(9);
        for _ in 0..40 {
            if let Ok(n) = port.read(&mut buf) {
                let noise: Vec<u8> = (0..n * 2).map(|_| rng.u8(..)).collect();
                let _ = port.write_all(&noise);
            }
        }
    })
}

#[test]
fn an_arm_that_answers_garbage_times_out_and_nothing_moves() {
    let (ours, theirs) = serialport::TTYPort::pair().unwrap();
    let peer = garbage_peer(theirs);
    let mut arm =
        Arm::new(Link::new(Box::new(ours), Box::new(DobotProtocol::default()), 30 * MS), Effector::Suction, 1);
    let clock = Arc::new(MockClock::new());
    let brain = ScriptedBrain::new(clock.clone(), |_, _: &[f32]| (MS, [1, 1, 1], Gripper::Closed));
    let view = View::default();
    let world = World::new([220.0, 0.0, 60.0], layout(3, 2, 1, &view)).shared();
    let camera = SimCamera::new(world.clone(), view, 32, 32);
    let (stats, result) = run_with(&config(10, Some(Gripper::Open)), clock, camera, brain, &mut arm);
    let e = result.unwrap_err();
    assert!(matches!(e, PipelineError::Robot(mial::robot::RobotError::Timeout { .. })), "{e}");
    assert_eq!((stats.counters.ticks, stats.counters.commands), (0, 0));
    peer.join().unwrap();
}

#[test]
fn an_arm_reported_outside_the_workspace_gets_no_motion() {
    let mut s = sim();
    s.world.lock().unwrap().tip = [300.0, 0.0, 60.0];
    let clock = Arc::new(MockClock::new());
    let brain = ScriptedBrain::new(clock.clone(), |_, _: &[f32]| (MS, [-1, 0, 0], Gripper::Open));
    let (stats, result) = run_with(&config(10, Some(Gripper::Open)), clock, s.camera, brain, &mut *s.arm);
    let e = result.unwrap_err();
    assert!(matches!(e, PipelineError::Robot(mial::robot::RobotError::OutsideWorkspace { .. })), "{e}");
    assert_eq!(stats.counters.commands, 0);
    s.peer.stop().unwrap();
    assert_eq!(s.world.lock().unwrap().moves, 0);
}

/// A serial port that can be "unplugged": every read and write fails while the flag is set.
struct Unpluggable {
    inner: serialport::TTYPort,
    unplugged: Arc<AtomicBool>,
}

impl Unpluggable {
    fn check(&self) -> std::io::Result<()> {
        if self.unplugged.load(std::sync::atomic::Ordering::Acquire) {
            return Err(std::io::Error::new(std::io::ErrorKind::BrokenPipe, "unplugged"));
        }
        Ok(())
    }
}

impl std::io::Read for Unpluggable {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.check()?;
        self.inner.read(buf)
    }
}

impl std::io::Write for Unpluggable {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.check()?;
        self.inner.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl mial::robot::Port for Unpluggable {
    fn set_read_timeout(&mut self, t: Duration) -> std::io::Result<()> {
        mial::robot::Port::set_read_timeout(&mut self.inner, t)
    }
}

#[test]
fn with_reconnect_a_pulled_cable_holds_the_arm_and_the_loop_resumes_when_it_is_back() {
    let view = View::default();
    let world = World::new([220.0, 0.0, 60.0], layout(3, 2, 1, &view)).shared();
    let (ours, theirs) = serialport::TTYPort::pair().unwrap();
    let peer = DobotPeer::spawn(Box::new(theirs), world.clone());
    let unplugged = Arc::new(AtomicBool::new(false));
    let port = Unpluggable { inner: ours, unplugged: unplugged.clone() };
    let mut arm =
        Arm::new(Link::new(Box::new(port), Box::new(DobotProtocol::default()), 50 * MS), Effector::Suction, 1);
    let clock = Arc::new(MockClock::new());
    let brain = ScriptedBrain::new(clock.clone(), |call, _: &[f32]| {
        (MS, [if call % 2 == 0 { 1 } else { -1 }, 0, 0], Gripper::Open)
    });
    let mut cfg = config(30, Some(Gripper::Open));
    cfg.reconnect = true;
    let moves_at_unplug = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let (w, at) = (world.clone(), moves_at_unplug.clone());
    let mut status = |s: &Stats| match s.counters.ticks {
        8 => {
            unplugged.store(true, std::sync::atomic::Ordering::Release);
            at.store(w.lock().unwrap().moves, std::sync::atomic::Ordering::Release);
        }
        // Nothing reaches the arm while the cable is out.
        9..=14 => assert_eq!(w.lock().unwrap().moves, at.load(std::sync::atomic::Ordering::Acquire)),
        15 => unplugged.store(false, std::sync::atomic::Ordering::Release),
        _ => {}
    };
    let camera = SimCamera::new(world.clone(), view, 32, 32);
    let (stats, result) = pipeline::run(
        &cfg,
        clock,
        Box::new(camera),
        Box::new(brain),
        crossbeam_channel::never(),
        &mut arm,
        &AtomicBool::new(false),
        &mut status,
    );
    result.unwrap();
    peer.stop().unwrap();
    assert_eq!((stats.counters.link_faults, stats.counters.recoveries), (1, 1), "{stats:?}");
    // Unplugged after tick 7, back after tick 14: tick 8 faults, 9..=14 stay down, 15 reconnects.
    assert_eq!(stats.counters.recovery_ticks_max, 7);
    assert_eq!(stats.counters.commands, 30 - 7);
    assert!(cfg.limits.contains(world.lock().unwrap().tip));
}
