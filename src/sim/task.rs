//! The paper's three manipulation tasks (Section IV-B) on the simulated table: reach, push
//! and pick-and-place, each with several instances of the object of interest among
//! distractors. The instance to act on is the one the preference order picks on the
//! camera's feature grid (raster order: the farthest from the robot first, as in the paper),
//! so a policy that localizes with the score map knows which one without being told.
//!
//! Geometry is in the arm's frame, mm: x away from the base, y to the robot's left. The
//! camera sees [`TASK_VIEW`], 370 × 370 mm, wider than the default profile's patch because
//! the push task moves its object 30 cm.

use super::camera::View;
use super::{Object, ObjectKind, World, PICK_HEIGHT_MM};
use crate::localize::Order;
use crate::robot::Gripper;
use crate::safety::Limits;

/// The patch of table the task camera sees (the far edge at the top of the image).
pub const TASK_VIEW: View = View { x_near: 0.0, x_far: 370.0, y_left: 185.0, y_right: -185.0, object_mm: 30.0 };

/// How far from the base axis the tasks command the tip, mm: 1 mm inside the simulated
/// Magician's reach ([`super::Reach`], the datasheet's 320 mm, the smaller of the two arms),
/// so that a float round trip through the protocol never lands a commanded point beyond it.
pub const TASK_REACH_MM: f32 = 319.0;

/// Where every episode starts: above the middle of the table.
pub const HOME: [f32; 3] = [220.0, 0.0, 60.0];

/// Height the arm travels at between objects (over them, without touching).
pub const TRAVEL_Z_MM: f32 = 60.0;

/// Reach succeeds when the tip is this close (3-D) to the top of the target (the paper's 2 cm).
pub const REACH_TOLERANCE_MM: f32 = 20.0;

/// How close to the target, on both table axes, the reach expert starts down (`mial record
/// --descend-within`): 1.5 steps of 10 mm, inside the 2 cm the task asks for.
pub const REACH_DESCEND_MM: f32 = 15.0;

/// Push succeeds when the target has moved this far horizontally (the paper's 30 cm).
pub const PUSH_DISTANCE_MM: f32 = 300.0;

/// Pick-and-place succeeds when the target lies beyond this y (the table's right edge in the
/// image), released.
pub const PLACE_Y_MM: f32 = -150.0;

/// Heights (mm) the expert lowers the tip to for each task.
const REACH_Z: f32 = 20.0;
const PUSH_Z: f32 = 10.0;
/// How far behind the target (+y) the push starts.
const PUSH_OFFSET_MM: f32 = 35.0;
/// Where the expert releases a picked object.
const DROP_Y_MM: f32 = -160.0;

/// A task of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Task {
    /// Put the tip within 2 cm of the target.
    Reach,
    /// Push the target at least 30 cm sideways.
    Push,
    /// Pick the target by suction and put it at the table's edge.
    PickPlace,
}

impl Task {
    /// CLI names.
    pub const NAMES: &'static [&'static str] = &["reach", "push", "pick-place"];

    /// Parses a CLI name.
    pub fn from_name(name: &str) -> Option<Task> {
        match name {
            "reach" => Some(Task::Reach),
            "push" => Some(Task::Push),
            "pick-place" | "pick-and-place" => Some(Task::PickPlace),
            _ => None,
        }
    }

    /// The CLI name.
    pub fn name(self) -> &'static str {
        Task::NAMES[self as usize]
    }

    /// Ticks an episode may take before it counts as failed (about twice the expert's).
    pub fn max_ticks(self) -> u64 {
        match self {
            Task::Reach => 50,
            Task::Push => 90,
            Task::PickPlace => 90,
        }
    }

    /// The workspace of the task: a box over the table (push sweeps to y = −180 mm, the far
    /// row lies at x 290 mm) less what lies beyond [`TASK_REACH_MM`], since two of the box's
    /// corners lie beyond the arm's reach.
    pub fn limits(self, step_mm: [f32; 3]) -> Limits {
        Limits { min: [120.0, -195.0, 5.0], max: [300.0, 165.0, 120.0], step_mm, reach_mm: TASK_REACH_MM }
    }

    /// A random layout for episode `seed`: two or three targets, one or two distractors,
    /// placed so that the expert can finish the task on the target the order picks.
    pub fn layout(self, seed: u64, raster: Raster, order: Order) -> Vec<Object> {
        let mut rng = fastrand::Rng::with_seed(seed ^ 0x7a5c_0000 ^ (self as u64) << 40);
        loop {
            let targets = rng.usize(2..=3);
            let distractors = rng.usize(1..=2);
            let mut objects: Vec<Object> = Vec::new();
            let mut tries = 0;
            while objects.len() < targets + distractors && tries < 200 {
                tries += 1;
                let kind =
                    if objects.len() < targets { ObjectKind::Target } else { ObjectKind::Distractor(rng.u8(1..=5)) };
                let (x, y) = (rng.f32() * 150.0 + 140.0, rng.f32() * 260.0 - 130.0);
                if objects.iter().all(|o| (o.x - x).hypot(o.y - y) > 1.6 * TASK_VIEW.object_mm) {
                    objects.push(Object { kind, x, y, held: false });
                }
            }
            if objects.len() == targets + distractors && self.feasible(&objects, target_index(&objects, raster, order))
            {
                return objects;
            }
        }
    }

    /// Whether the expert can do the task on `objects[target]`.
    fn feasible(self, objects: &[Object], target: usize) -> bool {
        let t = objects[target];
        let reachable = |x: f32, y: f32| (125.0..=315.0).contains(&x.hypot(y));
        match self {
            Task::Reach => reachable(t.x, t.y),
            Task::Push => {
                // Room behind it to start, 30 cm of clear table in front, the tip within reach
                // and the box to the end (it stops at contact distance behind the object).
                let (start, end) = (t.y + PUSH_OFFSET_MM, t.y - PUSH_DISTANCE_MM + super::CONTACT_MM);
                let clear = objects
                    .iter()
                    .enumerate()
                    .all(|(i, o)| i == target || (o.x - t.x).abs() > 1.6 * TASK_VIEW.object_mm || o.y > start + 20.0);
                // The last step may overshoot the contact point by up to one step.
                start <= 160.0 && end >= -180.0 && reachable(t.x, start) && reachable(t.x, end - 12.0) && clear
            }
            Task::PickPlace => reachable(t.x, t.y) && reachable(t.x, DROP_Y_MM) && t.y > PLACE_Y_MM + 40.0,
        }
    }

    /// The expert's action in `world` for the target `objects[target]`: dx, dy, dz steps in
    /// {−1, 0, +1} of `step_mm`, and the gripper. Moves across the table at travel height,
    /// then down, so that it never sweeps other objects away. Reach and pick-and-place lower
    /// once the tip is within `descend_within_mm` of the target on both table axes, still
    /// correcting as they go down (a person at the keys presses "down" once roughly above the
    /// apple; reach asks for 2 cm, and the grasp closes only once centred at pick height);
    /// push, and a value under half a step, lower only once centred to half a step.
    pub fn expert(
        self,
        world: &World,
        target: usize,
        step_mm: [f32; 3],
        descend_within_mm: f32,
    ) -> ([i32; 3], Gripper) {
        let o = world.objects[target];
        let tip = world.tip;
        let toward = |goal: f32, axis: usize| {
            let d = goal - tip[axis];
            if d > step_mm[axis] / 2.0 {
                1
            } else if d < -step_mm[axis] / 2.0 {
                -1
            } else {
                0
            }
        };
        let centred = [step_mm[0] / 2.0, step_mm[1] / 2.0];
        let go_within = |x: f32, y: f32, z: f32, band: [f32; 2]| {
            let (sx, sy) = (toward(x, 0), toward(y, 1));
            // Lower only once above the goal; climb first if the tip is low and far off.
            let above = (x - tip[0]).abs() <= band[0] && (y - tip[1]).abs() <= band[1];
            let sz = if above { toward(z, 2) } else { toward(z.max(TRAVEL_Z_MM), 2) };
            if sz > 0 && tip[2] < TRAVEL_Z_MM - step_mm[2] / 2.0 {
                [0, 0, 1]
            } else {
                [sx, sy, sz]
            }
        };
        let go = |x: f32, y: f32, z: f32| go_within(x, y, z, centred);
        match self {
            Task::Reach => {
                let band = [descend_within_mm.max(centred[0]), descend_within_mm.max(centred[1])];
                (go_within(o.x, o.y, REACH_Z, band), Gripper::Open)
            }
            Task::Push => {
                let low = tip[2] <= PUSH_Z + step_mm[2] / 2.0;
                let behind = tip[1] > o.y;
                if low && behind {
                    // In contact: sweep −y, steering to stay on the object's line.
                    ([toward(o.x, 0), -1, 0], Gripper::Open)
                } else {
                    (go(o.x, o.y + PUSH_OFFSET_MM, PUSH_Z), Gripper::Open)
                }
            }
            Task::PickPlace => {
                if o.held {
                    if tip[2] < TRAVEL_Z_MM - step_mm[2] / 2.0 {
                        ([0, 0, 1], Gripper::Closed)
                    } else if tip[1] > DROP_Y_MM + step_mm[1] / 2.0 {
                        ([0, -1, 0], Gripper::Closed)
                    } else {
                        ([0, 0, 0], Gripper::Open)
                    }
                } else {
                    // It lowers within the band and closes only once centred at pick height.
                    let band = [descend_within_mm.max(centred[0]), descend_within_mm.max(centred[1])];
                    let steps = go_within(o.x, o.y, PICK_HEIGHT_MM, band);
                    let above = steps == [0, 0, 0] && tip[2] <= PICK_HEIGHT_MM + step_mm[2] / 2.0;
                    (steps, if above { Gripper::Closed } else { Gripper::Open })
                }
            }
        }
    }

    /// Whether the task is done, given the layout the episode started from.
    pub fn succeeded(self, world: &World, start: &[Object], target: usize) -> bool {
        let (o, s) = (world.objects[target], start[target]);
        match self {
            Task::Reach => {
                let [x, y, z] = world.tip;
                let top = super::OBJECT_HEIGHT_MM;
                ((x - o.x).powi(2) + (y - o.y).powi(2) + (z - top).powi(2)).sqrt() <= REACH_TOLERANCE_MM
            }
            Task::Push => (o.x - s.x).hypot(o.y - s.y) >= PUSH_DISTANCE_MM,
            Task::PickPlace => !o.held && o.y <= PLACE_Y_MM && world.gripper == Gripper::Open,
        }
    }

    /// How far the episode ended from done, mm (0 once done): reach, the tip's distance
    /// beyond the tolerance; push, the distance still to push; pick-and-place, how far the
    /// target still lies from the table edge (0 there, released or not). Tells a near miss
    /// from a wrong move when a rollout fails.
    pub fn shortfall_mm(self, world: &World, start: &[Object], target: usize) -> f32 {
        let (o, s) = (world.objects[target], start[target]);
        match self {
            Task::Reach => {
                let [x, y, z] = world.tip;
                let d = ((x - o.x).powi(2) + (y - o.y).powi(2) + (z - super::OBJECT_HEIGHT_MM).powi(2)).sqrt();
                (d - REACH_TOLERANCE_MM).max(0.0)
            }
            Task::Push => (PUSH_DISTANCE_MM - (o.x - s.x).hypot(o.y - s.y)).max(0.0),
            Task::PickPlace => (o.y - PLACE_Y_MM).max(0.0),
        }
    }

    /// The expert's descent band `mial record` uses unless told ([`Task::expert`]): reach
    /// starts down within [`REACH_DESCEND_MM`]; push and pick-and-place only once centred.
    pub fn default_descent_mm(self) -> f32 {
        if self == Task::Reach {
            REACH_DESCEND_MM
        } else {
            0.0
        }
    }

    /// Whether the arm is at work on whatever lies under the tip: the gripper closed
    /// (pick-and-place) or the tip at pushing height (push); reach never (its choice is read
    /// at the end). The episode keeps the tip's position at the first such tick.
    pub fn engaging(self, world: &World, step_mm: [f32; 3]) -> bool {
        match self {
            Task::Reach => false,
            Task::Push => world.tip[2] <= PUSH_Z + step_mm[2] / 2.0,
            Task::PickPlace => world.gripper == Gripper::Closed,
        }
    }

    /// Which instance the arm went for: reach, the instance nearest the tip at the end; push
    /// and pick-and-place, the object the episode moved most, or when none moved, the one
    /// nearest where the tip first engaged ([`Task::engaging`]: a grasp or push that missed
    /// beside the named apple still went for it). None: nothing moved and it never engaged.
    /// Used to check preference.
    pub fn engaged(self, world: &World, start: &[Object], first_engaged: Option<[f32; 3]>) -> Option<usize> {
        let nearest = |p: [f32; 3]| {
            let d = |i: usize| (world.objects[i].x - p[0]).hypot(world.objects[i].y - p[1]);
            (0..start.len()).min_by(|&a, &b| d(a).total_cmp(&d(b)))
        };
        if self == Task::Reach {
            return nearest(world.tip);
        }
        let moved = |i: usize| (world.objects[i].x - start[i].x).hypot(world.objects[i].y - start[i].y);
        let most = (0..start.len()).max_by(|&a, &b| moved(a).total_cmp(&moved(b)));
        // Under a millimetre is no move: the suction's release settles an object by less.
        match most {
            Some(i) if moved(i) >= 1.0 => Some(i),
            _ => first_engaged.and_then(nearest),
        }
    }
}

/// What names a task's target: the image the task camera draws over [`TASK_VIEW`] and the
/// feature grid the preference order is defined on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Raster {
    /// Camera size, pixels (width, height).
    pub camera: (usize, usize),
    /// Feature grid (rows, columns).
    pub grid: (usize, usize),
}

impl Raster {
    /// The cell (row, column) of the grid that holds the centre the camera draws an object at
    /// table point (x, y) with ([`View::drawn_centre`]): by the image, not by the fraction of
    /// a pixel the image cannot show, so the instance named is the one the image shows first.
    /// Cells are half open, as everywhere: a centre drawn on a boundary is in the later cell,
    /// so an apple's cell is one row and one column past the first cell its square covers.
    pub fn cell(self, x: f32, y: f32) -> (usize, usize) {
        let (w, h) = self.camera;
        let (c, r) = TASK_VIEW.drawn_centre(x, y, w, h);
        // Multiplied before dividing: whole pixels times whole cells divide exactly, so a
        // centre drawn on a boundary lands in the cell it opens.
        let cell = |t: f32, n: usize, px: usize| ((t * n as f32 / px as f32).floor().max(0.0) as usize).min(n - 1);
        (cell(r, self.grid.0, h), cell(c, self.grid.1, w))
    }
}

/// How many other instances of the target's kind lie within one feature-map row of it (cell
/// rows differing by at most 1): the layouts where raster order turns on a row boundary, so a
/// keypoint off by one row picks another instance.
pub fn rivals_within_a_row(objects: &[Object], target: usize, raster: Raster) -> usize {
    let row = |o: &Object| raster.cell(o.x, o.y).0;
    let t = &objects[target];
    (0..objects.len())
        .filter(|&i| i != target && objects[i].kind == t.kind && row(&objects[i]).abs_diff(row(t)) <= 1)
        .count()
}

/// The target instance the preference `order` picks: the first in that order of cells on the
/// feature grid (docs/bundles.md: raster order is defined on the feature-map grid), each
/// instance in the cell of its centre as the camera draws it.
pub fn target_index(objects: &[Object], raster: Raster, order: Order) -> usize {
    let score = |o: &Object| {
        let (i, j) = raster.cell(o.x, o.y);
        order.score(i, j, raster.grid.0, raster.grid.1)
    };
    (0..objects.len())
        .filter(|&i| objects[i].kind == ObjectKind::Target)
        .min_by(|&a, &b| score(&objects[a]).total_cmp(&score(&objects[b])))
        .expect("a task layout has targets")
}

#[cfg(test)]
mod tests {
    use super::*;

    const RASTER: Raster = Raster { camera: (96, 96), grid: (24, 24) };

    /// An object of `kind` at pixel (column, row) of the 96 × 96 task image, placed through
    /// the camera's own inverse mapping.
    fn at_pixel(col: f32, row: f32, kind: ObjectKind) -> Object {
        let (x, y) = TASK_VIEW.to_table(col / 96.0, row / 96.0);
        Object { kind, x, y, held: false }
    }

    /// An object of `kind` at the centre of map cell (row, col) of the 24 × 24 grid.
    fn at(row: usize, col: usize, kind: ObjectKind) -> Object {
        at_pixel(col as f32 * 4.0 + 2.0, row as f32 * 4.0 + 2.0, kind)
    }

    #[test]
    fn rivals_are_the_same_kind_within_one_map_row_of_the_target() {
        let objects = [
            at(10, 3, ObjectKind::Target),
            at(11, 20, ObjectKind::Target),       // one row below: a rival
            at(9, 12, ObjectKind::Target),        // one row above: a rival
            at(12, 3, ObjectKind::Target),        // two rows below: not
            at(10, 6, ObjectKind::Distractor(1)), // same row, another kind: not
        ];
        assert_eq!(RASTER.cell(objects[1].x, objects[1].y), (11, 20));
        assert_eq!(rivals_within_a_row(&objects, 0, RASTER), 2);
        assert_eq!(rivals_within_a_row(&objects, 3, RASTER), 1);
    }

    #[test]
    fn an_apple_drawn_below_a_row_boundary_is_named_by_the_row_it_is_drawn_in() {
        // Apple 0's centre lies 0.3 px above the boundary between rows 9 and 10 (pixel row 40);
        // its 8 px sprite's corner rounds from 35.7 to 36, so the image shows it centred on 40,
        // in row 10, the row of apple 1, which lies to its left: the image shows apple 1 first.
        let objects = [at_pixel(60.0, 39.7, ObjectKind::Target), at_pixel(20.0, 41.9, ObjectKind::Target)];
        assert_eq!(TASK_VIEW.sprite_side(96), 8);
        let (c, r) = TASK_VIEW.drawn_centre(objects[0].x, objects[0].y, 96, 96);
        assert!((r - 40.0).abs() < 1e-4 && (c - 60.0).abs() < 1e-4, "drawn at ({c}, {r})");
        assert_eq!(RASTER.cell(objects[0].x, objects[0].y), (10, 15));
        assert_eq!(RASTER.cell(objects[1].x, objects[1].y), (10, 5));
        assert_eq!(target_index(&objects, RASTER, Order::Raster), 1);
        // By the fraction of a pixel the image does not show, apple 0 would come first.
        let (_, v) = TASK_VIEW.to_pixel(objects[0].x, objects[0].y, 1, 1);
        assert_eq!((v * 24.0).floor(), 9.0);
    }
}
