//! Safety limits between the policy and the arm: every motion is one bounded step, planned
//! against the last known pose and clamped into the configured workspace box and the arm's
//! reach. An arm found outside the box gets no motion at all (a person has to look at it).

use crate::robot::RobotError;

/// How far outside the box (mm) a reported pose may be before it counts as outside:
/// the arm's own position noise and float round trips through the protocol.
pub const POSE_TOLERANCE_MM: f32 = 0.5;

/// Longest step per action unit on any axis, mm: 125 mm/s at 5 Hz, about half the
/// Magician's rated Cartesian speed. A profile asking for more is refused.
pub const MAX_STEP_MM: f32 = 25.0;

/// Largest reach a `custom` arm may declare, mm: a workspace of 2 m radius is already past
/// any arm this runtime is meant for, and a typo (1e7) must not become a box.
pub const MAX_CUSTOM_REACH_MM: f32 = 2000.0;

/// Where an arm can put its tool tip, in its base frame: a cylinder about the base axis.
/// The workspace box of a profile must lie inside it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Largest horizontal distance from the base axis, mm.
    pub radius_mm: f32,
    /// Lowest tip height, mm.
    pub z_min_mm: f32,
    /// Highest tip height, mm.
    pub z_max_mm: f32,
}

impl Envelope {
    /// Dobot Magician: 320 mm maximum reach (Dobot's datasheet); the heights are a generous
    /// bound of its two 135/147 mm links about the shoulder, where the base frame's origin is.
    pub const MAGICIAN: Envelope = Envelope { radius_mm: 320.0, z_min_mm: -150.0, z_max_mm: 160.0 };
    /// Yaskawa MotoMini: about 350 mm reach (Yaskawa's datasheet), about the base.
    pub const MOTOMINI: Envelope = Envelope { radius_mm: 350.0, z_min_mm: -350.0, z_max_mm: 350.0 };

    /// Why the box `min..max` is not inside the envelope, if it is not (every corner is
    /// checked: the farthest point of a box from the axis is a corner).
    pub fn excludes(&self, min: [f32; 3], max: [f32; 3]) -> Option<String> {
        for x in [min[0], max[0]] {
            for y in [min[1], max[1]] {
                let r = x.hypot(y);
                if r > self.radius_mm {
                    return Some(format!(
                        "corner ({x}, {y}) is {r:.0} mm from the base axis; the arm reaches {} mm",
                        self.radius_mm
                    ));
                }
            }
        }
        if min[2] < self.z_min_mm || max[2] > self.z_max_mm {
            return Some(format!(
                "z {}..{} mm leaves the arm's {}..{} mm",
                min[2], max[2], self.z_min_mm, self.z_max_mm
            ));
        }
        None
    }
}

/// The workspace box and the step per action unit, from the profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Lower corner (x, y, z), mm.
    pub min: [f32; 3],
    /// Upper corner (x, y, z), mm.
    pub max: [f32; 3],
    /// Millimetres moved per action unit on each axis (action −1/0/+1 → −step/0/+step).
    pub step_mm: [f32; 3],
    /// Largest horizontal distance from the base axis a commanded point may have, mm: the
    /// arm's reach ([`Envelope::radius_mm`]). A profile's box lies inside it (checked when the
    /// profile loads); a box whose corners lie beyond it, as the simulated tasks' table does,
    /// is the box less what the arm cannot reach.
    pub reach_mm: f32,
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
        // A step that would carry the tip past the arm's reach is dropped as one at a wall is:
        // first on the axis moving outward the more, then on the other (the arm itself would
        // raise an alarm and stop for such a point).
        let beyond = |d: &[f32; 3]| (pose[0] + d[0]).hypot(pose[1] + d[1]) > self.reach_mm;
        if beyond(&delta) {
            let first = if pose[0] * delta[0] >= pose[1] * delta[1] { 0 } else { 1 };
            delta[first] = 0.0;
            if beyond(&delta) {
                delta[1 - first] = 0.0;
            }
        }
        Ok(delta)
    }
}
