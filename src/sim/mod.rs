//! The simulated arm and its camera: a table top seen from above, objects on it, and a
//! Dobot-like end effector that moves kinematically within the arm's reach.
//!
//! The runtime never calls into the simulator directly. [`dobot_peer`] answers the Dobot
//! binary protocol on the far end of a pseudo-terminal, so mial drives it through the same
//! serial code as a real arm, and [`camera`] is a frame source rendering the [`World`].

pub mod arms;
pub mod camera;
pub mod dobot_peer;
pub mod episode;
pub mod faults;
pub mod spread;
pub mod task;
pub mod yrc_peer;

use std::sync::{Arc, Mutex};

use crate::robot::{Alarms, Gripper};

/// Reach of a Dobot Magician with its suction cup, mm: radius from the base axis and height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reach {
    /// Smallest horizontal radius.
    pub r_min: f32,
    /// Largest horizontal radius.
    pub r_max: f32,
    /// Lowest tip height (the table is at 0).
    pub z_min: f32,
    /// Highest tip height.
    pub z_max: f32,
}

impl Default for Reach {
    /// The Magician's datasheet working range (radius 320 mm), less the base's own footprint.
    fn default() -> Self {
        Reach { r_min: 120.0, r_max: 320.0, z_min: 0.0, z_max: 150.0 }
    }
}

impl Reach {
    /// Whether the arm can put its tip at `p`.
    pub fn contains(&self, p: [f32; 3]) -> bool {
        let r = p[0].hypot(p[1]);
        r >= self.r_min && r <= self.r_max && p[2] >= self.z_min && p[2] <= self.z_max
    }
}

/// What kind of object, as drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectKind {
    /// The object of interest (an apple).
    Target,
    /// A distractor (sprite 1..=5 of the synthetic set).
    Distractor(u8),
}

/// An object lying on the table (or held by suction).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Object {
    /// What it is.
    pub kind: ObjectKind,
    /// Centre, mm.
    pub x: f32,
    /// Centre, mm.
    pub y: f32,
    /// Whether the suction cup holds it.
    pub held: bool,
}

/// Alarm id the simulated arm raises for a move it cannot reach (the Magician's
/// "inverse kinematics: no solution" alarm, 0x10 in its alarm table).
pub const ALARM_UNREACHABLE: usize = 0x10;

/// Bytes of the simulated arm's alarm bitmap (what current Magician firmware sends).
pub const ALARM_BYTES: usize = 32;

/// The simulated world.
#[derive(Debug, Clone)]
pub struct World {
    /// Tip position, mm.
    pub tip: [f32; 3],
    /// Suction cup / gripper.
    pub gripper: Gripper,
    /// Objects on the table.
    pub objects: Vec<Object>,
    /// The arm's reach.
    pub reach: Reach,
    /// Raised alarms.
    pub alarms: Alarms,
    /// Motions executed.
    pub moves: u64,
}

/// The world, shared between the arm's peer thread and the camera.
pub type SharedWorld = Arc<Mutex<World>>;

/// How close (mm, horizontally) the tip must be to pick an object, and how low.
pub const PICK_RADIUS_MM: f32 = 15.0;
/// Highest tip at which the suction cup grabs.
pub const PICK_HEIGHT_MM: f32 = 20.0;
/// Height of an object: a tip below it that runs into one pushes it along.
pub const OBJECT_HEIGHT_MM: f32 = 15.0;
/// Horizontal distance of tip and object centre at contact (object radius + tip radius).
pub const CONTACT_MM: f32 = 18.0;
/// Friction coefficient of the tip on an object: the contact sticks while the normal is
/// within atan(0.5) = 26.6° of the motion, i.e. a push at most 8 mm off the object's centre.
pub const PUSH_FRICTION: f32 = 0.5;

impl World {
    /// A world with the tip at `tip` and these objects.
    pub fn new(tip: [f32; 3], objects: Vec<Object>) -> World {
        World {
            tip,
            gripper: Gripper::Open,
            objects,
            reach: Reach::default(),
            alarms: Alarms::from_bytes(&[0; ALARM_BYTES]),
            moves: 0,
        }
    }

    /// Moves the tip by `delta` in a straight line if the target is reachable; otherwise
    /// raises [`ALARM_UNREACHABLE`] and stays (as the real arm does).
    pub fn move_by(&mut self, delta: [f32; 3]) {
        let target = [self.tip[0] + delta[0], self.tip[1] + delta[1], self.tip[2] + delta[2]];
        if !self.reach.contains(target) || target.iter().any(|v| !v.is_finite()) {
            self.alarms.raise(ALARM_UNREACHABLE);
            return;
        }
        self.tip = target;
        self.moves += 1;
        for o in self.objects.iter_mut().filter(|o| o.held) {
            (o.x, o.y) = (target[0], target[1]);
        }
        if target[2] < OBJECT_HEIGHT_MM {
            self.push_objects(delta);
        }
    }

    /// A low tip shoves every object it overlaps back out to contact distance. Inside the
    /// friction cone (the contact normal within [`PUSH_FRICTION`]'s angle of the motion) the
    /// contact sticks and the object slides straight ahead of the tip, keeping its offset;
    /// outside it the contact slips and the object is thrown off along the normal, as a
    /// frictionless one always would be (which made any push that started more than a few
    /// mm off centre spiral away: each 10 mm step doubled the offset). Objects do not push
    /// each other.
    fn push_objects(&mut self, delta: [f32; 3]) {
        let [tx, ty, _] = self.tip;
        let m = delta[0].hypot(delta[1]);
        let (mx, my) = if m > 1e-6 { (delta[0] / m, delta[1] / m) } else { (0.0, 0.0) };
        for o in self.objects.iter_mut().filter(|o| !o.held) {
            let (rx, ry) = (o.x - tx, o.y - ty);
            let d = rx.hypot(ry);
            if d >= CONTACT_MM {
                continue;
            }
            let (ux, uy) = if d > 1e-3 { (rx / d, ry / d) } else { (mx, my) };
            if m > 1e-6 {
                // Where along this step the tip first touched it, and the normal there (a
                // step of 10 mm goes well inside an 18 mm contact: the normal at the end of
                // the step is not the one the contact had).
                let r_along = rx * mx + ry * my;
                let back = -r_along + (r_along * r_along - d * d + CONTACT_MM * CONTACT_MM).sqrt();
                let (nx, ny) = ((rx + back * mx) / CONTACT_MM, (ry + back * my) / CONTACT_MM);
                if nx * mx + ny * my >= 1.0 / PUSH_FRICTION.hypot(1.0) {
                    // Sticks: the object slides ahead by what the tip advanced past contact.
                    (o.x, o.y) = (o.x + back * mx, o.y + back * my);
                    continue;
                }
            }
            // Slips (or the tip came straight down on it): out along the normal.
            (o.x, o.y) = (tx + ux * CONTACT_MM, ty + uy * CONTACT_MM);
        }
    }

    /// Switches suction: on picks the nearest object under the tip; off drops what is held.
    pub fn set_gripper(&mut self, g: Gripper) {
        self.gripper = g;
        match g {
            Gripper::Closed => {
                let tip = self.tip;
                let near = self
                    .objects
                    .iter_mut()
                    .filter(|o| tip[2] <= PICK_HEIGHT_MM && (o.x - tip[0]).hypot(o.y - tip[1]) <= PICK_RADIUS_MM)
                    .min_by(|a, b| (a.x - tip[0]).hypot(a.y - tip[1]).total_cmp(&(b.x - tip[0]).hypot(b.y - tip[1])));
                if let Some(o) = near {
                    o.held = true;
                }
            }
            Gripper::Open => self.objects.iter_mut().for_each(|o| o.held = false),
        }
    }

    /// Wraps the world for sharing.
    pub fn shared(self) -> SharedWorld {
        Arc::new(Mutex::new(self))
    }
}

/// A random non-overlapping layout of `targets` target instances and `distractors` others
/// inside `view` (a margin of one object size from its edges), the same for the same seed.
pub fn layout(seed: u64, targets: usize, distractors: usize, view: &camera::View) -> Vec<Object> {
    let mut rng = fastrand::Rng::with_seed(seed);
    let m = view.object_mm;
    let (x0, x1) = (view.x_near.min(view.x_far) + m, view.x_near.max(view.x_far) - m);
    let (y0, y1) = (view.y_left.min(view.y_right) + m, view.y_left.max(view.y_right) - m);
    let mut objects: Vec<Object> = Vec::new();
    while objects.len() < targets + distractors {
        let kind = if objects.len() < targets { ObjectKind::Target } else { ObjectKind::Distractor(rng.u8(1..=5)) };
        let (x, y) = (x0 + rng.f32() * (x1 - x0), y0 + rng.f32() * (y1 - y0));
        if objects.iter().all(|o| (o.x - x).hypot(o.y - y) > 1.5 * m) {
            objects.push(Object { kind, x, y, held: false });
        }
    }
    objects
}
