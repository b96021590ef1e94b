//! Demonstration layouts spread over the table, as an operator arranges them.
//!
//! The target of a layout is the apple its order names first, so under raster order it is
//! nearly always one of the far apples: the reach targets of layouts 0–14 all lie 165 mm or
//! more from the base, and a policy fitted on them has never seen one beside the robot, where
//! held-out layouts put some (docs/experiments/table2.md). A person recording demonstrations
//! places the objects so that the targets cover the table; [`spread_seeds`] does that from a
//! pool of random layouts, by farthest-point sampling on the target's table position. Only the
//! layout is chosen; what the demonstrations show is still the expert acting on it. Random
//! layouts rarely put the target near the base, so the spread widens the targets mostly
//! sideways: fifteen from a pool of 1000 reach y −127 … 127 mm against −98 … 130 for layouts
//! 0–14, but x only down to 157 mm against 165.

use super::task::{target_index, Raster, Task};
use crate::localize::Order;

/// The first `count` seeds of `first .. first + pool` in spread order: the first is `first`;
/// each next one is the layout whose target lies farthest (in mm on the table) from every
/// target chosen before it, ties to the lower seed. The order is the same for the same
/// arguments and never repeats a seed, so a recorder that skips a failed layout takes the
/// next-farthest one; `count >= pool` gives the whole pool. Costs `count × pool` distances,
/// which is why it stops at `count` rather than ordering a pool of 100 000 completely.
pub fn spread_seeds(task: Task, first: u64, pool: u64, count: usize, raster: Raster, order: Order) -> Vec<u64> {
    let targets: Vec<(u64, [f32; 2])> = (first..first.saturating_add(pool))
        .map(|seed| {
            let objects = task.layout(seed, raster, order);
            let t = objects[target_index(&objects, raster, order)];
            (seed, [t.x, t.y])
        })
        .collect();
    let Some(&(seed0, p0)) = targets.first().filter(|_| count > 0) else { return Vec::new() };
    let dist = |a: [f32; 2], b: [f32; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    // Nearest distance from each remaining layout's target to the chosen ones, in seed order
    // (`remove`, not `swap_remove`, keeps it so that ties go to the lower seed).
    let mut rest: Vec<(u64, [f32; 2], f32)> = targets[1..].iter().map(|&(s, p)| (s, p, dist(p, p0))).collect();
    let mut chosen = vec![seed0];
    while chosen.len() < count && !rest.is_empty() {
        let far = (0..rest.len())
            .reduce(|best, i| if rest[i].2 > rest[best].2 { i } else { best })
            .expect("rest is not empty");
        let (seed, p, _) = rest.remove(far);
        chosen.push(seed);
        rest.iter_mut().for_each(|r| r.2 = r.2.min(dist(r.1, p)));
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    const RASTER: Raster = Raster { camera: (96, 96), grid: (24, 24) };

    fn target(seed: u64) -> [f32; 2] {
        let objects = Task::Reach.layout(seed, RASTER, Order::Raster);
        let t = objects[target_index(&objects, RASTER, Order::Raster)];
        [t.x, t.y]
    }

    fn span_y(seeds: &[u64]) -> f32 {
        let y: Vec<f32> = seeds.iter().map(|&s| target(s)[1]).collect();
        y.iter().copied().fold(f32::NEG_INFINITY, f32::max) - y.iter().copied().fold(f32::INFINITY, f32::min)
    }

    fn nearest_x(seeds: &[u64]) -> f32 {
        seeds.iter().map(|&s| target(s)[0]).fold(f32::INFINITY, f32::min)
    }

    /// The smallest distance between two targets of `seeds`: what spreading raises.
    fn closest_pair(seeds: &[u64]) -> f32 {
        let p: Vec<[f32; 2]> = seeds.iter().map(|&s| target(s)).collect();
        let mut best = f32::INFINITY;
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                best = best.min((p[i][0] - p[j][0]).hypot(p[i][1] - p[j][1]));
            }
        }
        best
    }

    #[test]
    fn a_spread_is_a_permutation_of_the_pool_starting_at_its_first_seed_and_stops_at_count() {
        let s = spread_seeds(Task::Reach, 100, 60, 60, RASTER, Order::Raster);
        assert_eq!(s[0], 100);
        let mut sorted = s.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (100..160).collect::<Vec<_>>());
        assert_eq!(s, spread_seeds(Task::Reach, 100, 60, 60, RASTER, Order::Raster), "deterministic");
        // Stopping early gives the same first seeds: what --append relies on.
        assert_eq!(spread_seeds(Task::Reach, 100, 60, 7, RASTER, Order::Raster), s[..7]);
        assert_eq!(spread_seeds(Task::Reach, 100, 60, 500, RASTER, Order::Raster), s, "count beyond the pool");
        assert!(spread_seeds(Task::Reach, 0, 0, 5, RASTER, Order::Raster).is_empty());
    }

    #[test]
    fn fifteen_spread_layouts_cover_more_of_the_table_than_consecutive_ones() {
        let consecutive: Vec<u64> = (0..15).collect();
        let spread = &spread_seeds(Task::Reach, 0, 500, 15, RASTER, Order::Raster)[..];
        assert_eq!(spread.len(), 15);
        // Consecutive layouts' targets keep away from each other only by chance; spread ones
        // by construction. On this table the spread goes mostly sideways (y), and only a few
        // mm nearer the base: the pool's nearest targets lie in a narrow strip.
        assert!(
            closest_pair(spread) > 2.0 * closest_pair(&consecutive),
            "{} vs {}",
            closest_pair(spread),
            closest_pair(&consecutive)
        );
        assert!(span_y(spread) > span_y(&consecutive) + 20.0, "{} vs {}", span_y(spread), span_y(&consecutive));
        assert!(
            nearest_x(spread) < nearest_x(&consecutive) - 3.0,
            "{} vs {}",
            nearest_x(spread),
            nearest_x(&consecutive)
        );
    }

    #[test]
    fn each_next_layout_is_the_one_farthest_from_those_before() {
        let s = spread_seeds(Task::Reach, 0, 80, 80, RASTER, Order::Raster);
        let p: Vec<[f32; 2]> = s.iter().map(|&seed| target(seed)).collect();
        let gap = |k: usize, chosen: usize| {
            p[..chosen].iter().map(|q| (p[k][0] - q[0]).hypot(p[k][1] - q[1])).fold(f32::INFINITY, f32::min)
        };
        // Brute force over what was left at each step: none was farther from the chosen set.
        for k in 1..s.len() {
            for later in k + 1..s.len() {
                assert!(gap(k, k) >= gap(later, k), "step {k}: seed {} was farther than {}", s[later], s[k]);
            }
        }
    }
}
