//! Safety limits between the policy and the arm: every motion is one bounded step, planned
//! against the last known pose and clamped into the configured workspace box. An arm found
//! outside the box gets no motion at all (a person has to look at it).

use crate::robot::RobotError;

/// How far outside the box (mm) a reported pose may be before it counts as outside:
/// the arm's own position noise and float round trips through the protocol.
pub const POSE_TOLERANCE_MM: f32 = 0.5;

/// The workspace box and the step per action unit, from the profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Lower corner (x, y, z), mm.
    pub min: [f32; 3],
    /// Upper corner (x, y, z), mm.
    pub max: [f32; 3],
    /// Millimetres moved per action unit on each axis (action −1/0/+1 → −step/0/+step).
    pub step_mm: [f32; 3],
}

impl Limits {
    /// Whether `p` lies in the box (with [`POSE_TOLERANCE_MM`]).
    pub fn contains(&self, p: [f32; 3]) -> bool {
        (0..3).all(|k| p[k] >= self.min[k] - POSE_TOLERANCE_MM && p[k] <= self.max[k] + POSE_TOLERANCE_MM)
    }

    /// The relative move for `actions` (each −1, 0 or +1; anything else is taken by its sign)
    /// from `pose`: the target is clamped into the box, so the move may be shorter than a
    /// step, or zero on an axis that is at its limit.
    pub fn plan(&self, pose: [f32; 3], actions: [i32; 3]) -> Result<[f32; 3], RobotError> {
        if !self.contains(pose) || pose.iter().any(|v| !v.is_finite()) {
            return Err(RobotError::OutsideWorkspace { x: pose[0], y: pose[1], z: pose[2] });
        }
        let mut delta = [0.0; 3];
        for k in 0..3 {
            let target = pose[k] + self.step_mm[k] * actions[k].signum() as f32;
            // Clamping the target, not the delta, keeps the commanded point inside the box
            // even when the arm sits a little outside it within the tolerance.
            delta[k] = target.clamp(self.min[k], self.max[k]) - pose[k];
            if actions[k] == 0 {
                delta[k] = 0.0;
            }
        }
        Ok(delta)
    }
}
