//! The workspace box holds whatever the policy says.

use mial::robot::RobotError;
use mial::safety::Limits;
use proptest::prelude::*;

fn limits() -> Limits {
    Limits { min: [150.0, -75.0, 5.0], max: [290.0, 75.0, 120.0], step_mm: [10.0, 7.5, 25.0] }
}

proptest! {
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
fn steps_at_a_wall_are_shortened_not_refused() {
    let l = limits();
    assert_eq!(l.plan([286.0, 0.0, 50.0], [1, -1, 0]).unwrap(), [4.0, -7.5, 0.0]);
    assert_eq!(l.plan([290.0, 75.0, 5.0], [1, 1, -1]).unwrap(), [0.0, 0.0, 0.0]);
}
