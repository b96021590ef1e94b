//! The workspace box and the arm's reach hold whatever the policy says.

use mial::robot::RobotError;
use mial::safety::Limits;
use proptest::prelude::*;

fn limits() -> Limits {
    Limits { min: [150.0, -75.0, 5.0], max: [290.0, 75.0, 120.0], step_mm: [10.0, 7.5, 25.0], reach_mm: 320.0 }
}

/// A box two of whose corners lie beyond the reach, as the simulated tasks' table.
fn table() -> Limits {
    Limits { min: [120.0, -195.0, 5.0], max: [300.0, 165.0, 120.0], step_mm: [10.0, 10.0, 10.0], reach_mm: 319.0 }
}

proptest! {
    #[test]
    fn random_action_sequences_never_pass_the_reach(
        start in (120.0f32..300.0, -195.0f32..165.0, 5.0f32..120.0),
        actions in prop::collection::vec((-1i32..=1, -1i32..=1, -1i32..=1), 1..400),
    ) {
        let l = table();
        let mut pose = [start.0, start.1, start.2];
        // Start on the reachable part of the box (pulled toward the base if the draw was not).
        let r = pose[0].hypot(pose[1]);
        if r > l.reach_mm {
            pose[0] *= l.reach_mm / r;
            pose[1] *= l.reach_mm / r;
            pose[0] = pose[0].max(l.min[0]);
        }
        for a in &actions {
            let delta = l.plan(pose, [a.0, a.1, a.2]).unwrap();
            let target = [pose[0] + delta[0], pose[1] + delta[1], pose[2] + delta[2]];
            if delta[0] != 0.0 || delta[1] != 0.0 {
                prop_assert!(target[0].hypot(target[1]) <= l.reach_mm + 1e-3, "target {:?} from {:?}", target, pose);
            }
            // Height is never what the reach takes away: z moves as in the box alone.
            let z_alone = (pose[2] + 10.0 * a.2 as f32).clamp(l.min[2], l.max[2]) - pose[2];
            prop_assert_eq!(delta[2], if a.2 == 0 { 0.0 } else { z_alone });
            pose = target;
        }
    }

    #[test]
    fn random_action_sequences_never_leave_the_box(
        start in (150.0f32..290.0, -75.0f32..75.0, 5.0f32..120.0),
        actions in prop::collection::vec((-1i32..=1, -1i32..=1, -1i32..=1), 1..400),
        noise in prop::collection::vec(-0.4f32..0.4, 400),
    ) {
        let l = limits();
        let mut pose = [start.0, start.1, start.2];
        for (i, a) in actions.iter().enumerate() {
            let delta = l.plan(pose, [a.0, a.1, a.2]).unwrap();
            for k in 0..3 {
                prop_assert!(delta[k].abs() <= l.step_mm[k] + 1e-3);
                let target = pose[k] + delta[k];
                // A moved axis lands inside the box; an axis left alone stays where the arm is,
                // which is inside up to the pose tolerance.
                let slack = if delta[k] != 0.0 { 1e-3 } else { mial::safety::POSE_TOLERANCE_MM };
                prop_assert!(target >= l.min[k] - slack && target <= l.max[k] + slack, "axis {} target {}", k, target);
                // The arm lands near, not exactly on, the target (within the pose tolerance).
                pose[k] = (target + noise[i]).clamp(l.min[k] - 0.4, l.max[k] + 0.4);
            }
        }
    }
}

#[test]
fn an_arm_outside_the_box_gets_no_motion() {
    let l = limits();
    let e = l.plan([100.0, 0.0, 50.0], [1, 0, 0]).unwrap_err();
    assert_eq!(e, RobotError::OutsideWorkspace { x: 100.0, y: 0.0, z: 50.0 });
    assert!(l.plan([f32::NAN, 0.0, 50.0], [0, 0, 0]).is_err());
}

#[test]
fn a_step_past_the_reach_is_dropped_on_the_outward_axis_first() {
    let l = table();
    // (290, 130) is 317.8 mm out; (300, 120) would be 323.1, (290, 120) is 313.8.
    assert_eq!(l.plan([290.0, 130.0, 60.0], [1, -1, 0]).unwrap(), [0.0, -10.0, 0.0]);
    // (290, 140) 322.0 and (300, 130) 327.0 are both beyond: only the height moves.
    assert_eq!(l.plan([290.0, 130.0, 60.0], [1, 1, 1]).unwrap(), [0.0, 0.0, 10.0]);
    // Inward steps are never touched.
    assert_eq!(l.plan([290.0, 130.0, 60.0], [-1, -1, 0]).unwrap(), [-10.0, -10.0, 0.0]);
}

#[test]
fn steps_at_a_wall_are_shortened_not_refused() {
    let l = limits();
    assert_eq!(l.plan([286.0, 0.0, 50.0], [1, -1, 0]).unwrap(), [4.0, -7.5, 0.0]);
    assert_eq!(l.plan([290.0, 75.0, 5.0], [1, 1, -1]).unwrap(), [0.0, 0.0, 0.0]);
}
