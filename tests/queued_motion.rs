//! Queued relative moves stay in the box whatever the arm's speed, queue depth and reply
//! timing: each step is planned from where the moves already queued will end. The simulated
//! Magician at the far end counts every move whose target leaves the box, where the bytes
//! arrive, independently of the planner.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use mial::robot::arm::{Effector, StepSent};
use mial::robot::driver::Origin;
use mial::robot::{Arm, DobotProtocol, Gripper, Link};
use mial::safety::Limits;
use mial::sim::dobot_peer::{Loopback, Motion, PeerCore};
use mial::sim::World;
use proptest::prelude::*;

const PERIOD: Duration = Duration::from_millis(200);

fn limits() -> Limits {
    Limits { min: [150.0, -75.0, 5.0], max: [280.0, 75.0, 120.0], step_mm: [10.0, 10.0, 10.0], reach_mm: 320.0 }
}

struct Rig {
    arm: Arm,
    core: Arc<Mutex<PeerCore>>,
    now: Arc<AtomicU64>,
    world: mial::sim::SharedWorld,
}

/// An arm on an in-memory link to a simulated Magician whose clock is `now` (ns); every
/// request advances it by `latency` (the time a reply takes).
fn rig(max_pending: u64, motion: Motion, latency: Duration, home: [f32; 3]) -> Rig {
    let world = World::new(home, Vec::new()).shared();
    let now = Arc::new(AtomicU64::new(0));
    let clock = now.clone();
    let core = Arc::new(Mutex::new(PeerCore::new(
        world.clone(),
        Some(limits()),
        motion,
        Box::new(move || Duration::from_nanos(clock.load(Ordering::Acquire))),
    )));
    let tick = now.clone();
    let port = Loopback::new(
        core.clone(),
        Box::new(move || {
            tick.fetch_add(latency.as_nanos() as u64, Ordering::AcqRel);
        }),
    );
    let link = Link::new(Box::new(port), Box::new(DobotProtocol::default()), Duration::from_millis(50));
    Rig { arm: Arm::new(link, Effector::Suction, max_pending), core, now, world }
}

/// Runs `actions` one per tick as the control loop does (state → plan → step) and returns
/// (moves outside the box the arm saw, worst reported pose beyond the box in mm, motions).
fn drive(r: &mut Rig, actions: &[[i32; 3]]) -> (u64, f32, u64) {
    let l = limits();
    r.arm.start(Gripper::Open).unwrap();
    let (mut beyond, mut motions) = (0.0f32, 0);
    for (k, a) in actions.iter().enumerate() {
        let t = PERIOD.as_nanos() as u64 * k as u64;
        r.now.fetch_max(t, Ordering::AcqRel);
        let s = r.arm.state().unwrap();
        beyond = beyond.max(past_the_box(&l, s.pose.xyz()));
        let delta = l.plan(s.plan_from, *a).unwrap();
        if let StepSent::Sent { moved: true } = r.arm.step(delta, Gripper::Open, None).unwrap() {
            motions += 1;
        }
    }
    // Let the queue run out and look where the arm ended.
    r.now.fetch_add(60_000_000_000, Ordering::AcqRel);
    beyond = beyond.max(past_the_box(&l, r.arm.state().unwrap().pose.xyz()));
    (r.core.lock().unwrap().stats().outside_box, beyond, motions)
}

/// How far `p` lies outside the box (mm, the worst axis; ≤ 0 inside).
fn past_the_box(l: &Limits, p: [f32; 3]) -> f32 {
    (0..3).map(|k| (l.min[k] - p[k]).max(p[k] - l.max[k])).fold(f32::NEG_INFINITY, f32::max)
}

#[test]
fn with_two_pending_a_slow_arm_is_planned_from_the_end_of_its_queue() {
    // The case a fake Magician found: an arm slower than a tick, two moves allowed to wait,
    // the tip 5 mm from the box's +x wall. Planned from the pose reported mid-move, the
    // second +x step would have targeted 285 mm against a wall at 280.
    let motion = Motion { speed_mm_s: Some(20.0), index_is_running: true };
    let mut r = rig(2, motion, Duration::from_millis(2), [265.0, 0.0, 60.0]);
    let (outside, beyond, motions) = drive(&mut r, &[[1, 0, 0]; 6]);
    assert_eq!(outside, 0, "no move may target a point outside the box");
    assert!(beyond <= 0.0, "the arm went {beyond} mm past the box");
    assert!(motions >= 2, "it did move: {motions}");
    let tip = r.world.lock().unwrap().tip;
    assert!((tip[0] - 280.0).abs() < 0.01, "it reached the wall exactly: {tip:?}");

    // The same situation, planned the old way, leaves the box: the property below can fail.
    let mut r = rig(2, motion, Duration::from_millis(2), [265.0, 0.0, 60.0]);
    r.arm.start(Gripper::Open).unwrap();
    let l = limits();
    for k in 0..6u64 {
        r.now.fetch_max(PERIOD.as_nanos() as u64 * k, Ordering::AcqRel);
        let s = r.arm.state().unwrap();
        // Planning refuses once the arm is reported outside: it already went too far.
        let Ok(delta) = l.plan(s.pose.xyz(), [1, 0, 0]) else { break };
        r.arm.step(delta, Gripper::Open, None).unwrap();
    }
    assert!(r.core.lock().unwrap().stats().outside_box > 0, "planning from the reported pose must overshoot");
}

#[test]
fn an_arm_passing_the_same_point_twice_is_not_taken_for_settled() {
    // The case the property below found (index counting the running command, 60 mm/s, 38 ms
    // replies): -10 then +10 mm in y queued at the +y wall, the pose read on the way down and
    // again on the way back up 0.02 mm apart, the second read with nothing pending. Planned
    // from that pose instead of the queued end, the next +y step would end 4 mm past the wall.
    let mut o = Origin::default();
    assert_eq!(o.observe([280.0, 75.0, 120.0], 0), [280.0, 75.0, 120.0]);
    o.sent([0.0, -10.0, 0.0]);
    o.observe([280.0, 75.0, 120.0], 1);
    o.sent([0.0, 10.0, 0.0]);
    assert_eq!(o.observe([280.0, 71.04, 120.0], 1), [280.0, 75.0, 120.0]);
    assert_eq!(o.observe([280.0, 71.02, 120.0], 0), [280.0, 75.0, 120.0], "still on its way to the end");
    // Two reads with nothing pending and nothing sent between them: now it has stopped.
    assert_eq!(o.observe([280.0, 71.02, 120.0], 0), [280.0, 71.02, 120.0], "a move cut short is settled");
}

fn actions() -> impl Strategy<Value = Vec<[i32; 3]>> {
    // Mostly pushing toward a corner, so that the walls are hit while moves are queued.
    let step = prop_oneof![
        3 => Just([1, 1, 1]),
        1 => Just([-1, -1, -1]),
        2 => (-1i32..=1, -1i32..=1, -1i32..=1).prop_map(|(a, b, c)| [a, b, c]),
    ];
    prop::collection::vec(step, 20..60)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn queued_moves_never_target_outside_the_box(
        max_pending in 1u64..=4,
        speed in prop_oneof![Just(None), (5.0f32..300.0).prop_map(Some)],
        index_is_running in any::<bool>(),
        latency_ms in 0u64..60,
        home in (150.0f32..280.0, -75.0f32..75.0, 5.0f32..120.0),
        acts in actions(),
    ) {
        let motion = Motion { speed_mm_s: speed, index_is_running };
        let mut r = rig(max_pending, motion, Duration::from_millis(latency_ms), [home.0, home.1, home.2]);
        let (outside, beyond, _) = drive(&mut r, &acts);
        prop_assert_eq!(outside, 0);
        prop_assert!(beyond <= 1e-3, "the arm went {} mm past the box", beyond);
    }
}
