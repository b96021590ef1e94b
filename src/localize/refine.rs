//! `[localization] refine_radius` (beyond the paper): f moved to the centroid of a second
//! softmax, `Σ_k r_k·g_k` with no prior, over the (2R+1)² cells around the cell f falls in,
//! or (`refine_centre = "peak"`) around the first softmax's most probable cell.
//!
//! Why: the raster score map's row step (one row is `Wg` raster positions) puts nearly all of
//! an instance's mass on its first row, so f moves by whole rows as the object moves within
//! one; the first softmax has already chosen the instance, and inside its window no order is
//! needed. Where two instances share the first softmax's mass f lies between them, and a
//! window there holds parts of both; the most probable cell always lies on one of them. The
//! trainer's graph (`localize.onnx`, `Localizer.refine` in models/train) is the reference
//! this is tested against. Scalar on purpose: at most 17×17 cells once a frame (and one
//! pass over the map for the peak), next to the full-map pass the SIMD kernels do.

use super::{CellTables, Grid};

/// The largest window radius a manifest may ask for (cells each way).
pub const MAX_RADIUS: usize = 8;

/// Where the refinement's window sits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Centre {
    /// On the cell f falls in (the manifest's default).
    #[default]
    F,
    /// On the cell with the first softmax's largest logit, the first such cell in raster
    /// layout on a tie (as ONNX ArgMax).
    Peak,
}

impl Centre {
    /// Manifest names, in declaration order.
    pub const NAMES: &'static [&'static str] = &["f", "peak"];

    /// Parses a manifest name.
    pub fn from_name(name: &str) -> Option<Centre> {
        match name {
            "f" => Some(Centre::F),
            "peak" => Some(Centre::Peak),
            _ => None,
        }
    }

    /// The manifest name.
    pub fn name(self) -> &'static str {
        Centre::NAMES[self as usize]
    }
}

/// The refinement a bundle asks for.
#[derive(Debug, Clone, PartialEq)]
pub struct Refine {
    /// Window radius R, in cells: the window is (2R+1)² cells, clipped at the map's edge.
    pub radius: usize,
    /// Per-channel weight r_k of the second softmax's logits.
    pub weights: Vec<f32>,
    /// Where the window sits.
    pub centre: Centre,
}

/// The cell index a finite unit coordinate falls in, as the graph computes it: floor(f·n),
/// clamped to the map (a float cast to usize saturates below at 0).
fn cell(f: f32, n: usize) -> usize {
    ((f * n as f32).floor() as usize).min(n - 1)
}

/// The first softmax's most probable cell as (row, column): the first largest logit
/// `Σ_k w_k·g_k + P` in raster layout (the bias moves every logit alike). From the logits,
/// not the kernel's ĝ: its vector exp may swap two near-equal cells that the graph's ArgMax
/// orders by logit, and the window would then move by a cell.
fn peak(grid: &Grid, tables: &CellTables, weights: &[f32], g: &[f32]) -> (usize, usize) {
    let cells = grid.cells();
    let (mut best, mut at) = (f32::NEG_INFINITY, 0);
    for (n, p) in tables.prior.iter().enumerate() {
        let z = weights.iter().enumerate().map(|(k, w)| w * g[k * cells + n]).sum::<f32>() + p;
        if z > best {
            (best, at) = (z, n);
        }
    }
    (at / grid.width, at % grid.width)
}

impl Refine {
    /// f refined on `g` (`channels × Hg × Wg`, channel-major; its length checked by the
    /// caller); `tables` and `weights` are the first softmax's, which [`Centre::Peak`] reads.
    /// Allocates nothing.
    pub fn apply(&self, grid: &Grid, tables: &CellTables, weights: &[f32], g: &[f32], f: (f32, f32)) -> (f32, f32) {
        // A non-finite g anywhere has made f non-finite: it must stay so (the policy stage
        // holds the arm on it), whatever the cells of a window placed by it hold.
        if !(f.0.is_finite() && f.1.is_finite()) {
            return f;
        }
        let (h, w, cells) = (grid.height, grid.width, grid.cells());
        let (row, col) = match self.centre {
            Centre::F => (cell(f.1, h), cell(f.0, w)),
            Centre::Peak => peak(grid, tables, weights, g),
        };
        let rows = row.saturating_sub(self.radius)..(row + self.radius + 1).min(h);
        let cols = col.saturating_sub(self.radius)..(col + self.radius + 1).min(w);
        let logit = |i: usize, j: usize| -> f32 {
            self.weights.iter().enumerate().map(|(k, r)| r * g[k * cells + i * w + j]).sum()
        };
        let mut max = f32::NEG_INFINITY;
        for i in rows.clone() {
            for j in cols.clone() {
                max = max.max(logit(i, j));
            }
        }
        let (mut total, mut x, mut y) = (0.0f32, 0.0f32, 0.0f32);
        for i in rows.clone() {
            for j in cols.clone() {
                let p = (logit(i, j) - max).exp();
                total += p;
                x += p * grid.xs[j];
                y += p * grid.ys[i];
            }
        }
        // A non-finite g makes every sum NaN: f stays NaN, and the policy stage holds the arm.
        (x / total, y / total)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localize::{Order, Prior};

    /// The first softmax of the paper's score-map bundles: g weight 80, score weight −120.
    fn first(grid: &Grid) -> (CellTables, Vec<f32>) {
        (CellTables::new(grid, &Prior::Score { weight: -120.0 }, Order::Raster), vec![80.0])
    }

    fn at_f(radius: usize, weight: f32) -> Refine {
        Refine { radius, weights: vec![weight], centre: Centre::F }
    }

    fn apply(r: &Refine, grid: &Grid, g: &[f32], f: (f32, f32)) -> (f32, f32) {
        let (tables, weights) = first(grid);
        r.apply(grid, &tables, &weights, g, f)
    }

    /// A blob of equal g over a 2×3 block: the centroid of its cells, whatever the order.
    #[test]
    fn a_flat_blob_refines_to_its_centre() {
        let grid = Grid::new(24, 24);
        let mut g = vec![-1.0f32; grid.cells()];
        for i in 10..12 {
            for j in 5..8 {
                g[i * 24 + j] = 1.0;
            }
        }
        let r = at_f(2, 40.0);
        // f on the blob's first row, as the raster score map leaves it.
        let (x, y) = apply(&r, &grid, &g, (grid.xs[6], grid.ys[10]));
        assert!((x - grid.xs[6]).abs() < 1e-4, "x {x}");
        assert!((y - (grid.ys[10] + grid.ys[11]) / 2.0).abs() < 1e-4, "y {y}");
    }

    /// The window is clipped at the map's edge and f outside [0, 1] clamps to the edge cell.
    #[test]
    fn the_window_clips_at_the_edge() {
        let grid = Grid::new(6, 6);
        let mut g = vec![0.0f32; 36];
        g[0] = 1.0;
        let r = at_f(1, 1000.0);
        let (x, y) = apply(&r, &grid, &g, (-0.3, 1.7));
        // f clamps to row 5, column 0: the window (rows 4-5, columns 0-1) misses cell 0,
        // so its mass is uniform there.
        assert!((x - (grid.xs[0] + grid.xs[1]) / 2.0).abs() < 1e-6, "x {x}");
        assert!((y - (grid.ys[4] + grid.ys[5]) / 2.0).abs() < 1e-6, "y {y}");
    }

    #[test]
    fn a_non_finite_g_gives_a_non_finite_f() {
        let grid = Grid::new(4, 4);
        let mut g = vec![0.0f32; 16];
        g[5] = f32::NAN;
        let r = at_f(1, 3.0);
        let (x, y) = apply(&r, &grid, &g, (0.3, 0.3));
        assert!(x.is_nan() && y.is_nan());
    }

    /// A NaN far from the window has made the softmax's f NaN; refining must not hide it.
    #[test]
    fn a_non_finite_f_stays_non_finite() {
        let grid = Grid::new(8, 8);
        let mut g = vec![0.0f32; 64];
        g[63] = f32::NAN;
        let r = at_f(1, 3.0);
        for f in [(f32::NAN, f32::NAN), (0.2, f32::NAN), (f32::INFINITY, 0.2)] {
            let (x, y) = apply(&r, &grid, &g, f);
            assert!(!(x.is_finite() && y.is_finite()), "{f:?} refined to ({x}, {y})");
        }
    }

    /// Two equal blobs sharing the first softmax's mass leave f between them: a window there
    /// averages both, the peak's window lies on the first in raster order.
    #[test]
    fn the_peak_window_sits_on_one_instance_where_f_lies_between_two() {
        let grid = Grid::new(24, 24);
        let mut g = vec![-1.0f32; grid.cells()];
        for (i0, j0) in [(10, 4), (11, 8)] {
            for i in i0..i0 + 2 {
                for j in j0..j0 + 2 {
                    g[i * 24 + j] = 1.0;
                }
            }
        }
        let between = ((grid.xs[5] + grid.xs[8]) / 2.0, (grid.ys[10] + grid.ys[12]) / 2.0);
        let centred = apply(&at_f(2, 3.0), &grid, &g, between);
        assert!(centred.0 > grid.xs[5] + 0.02, "the f window holds both blobs: {centred:?}");
        let peak = Refine { centre: Centre::Peak, ..at_f(2, 3.0) };
        let (x, y) = apply(&peak, &grid, &g, between);
        // The window rows 8-12, columns 2-6: the first blob whole, the second's edge outside.
        let want = ((grid.xs[4] + grid.xs[5]) / 2.0, (grid.ys[10] + grid.ys[11]) / 2.0);
        assert!((x - want.0).abs() < 1e-3 && (y - want.1).abs() < 1e-3, "({x}, {y}) against {want:?}");
    }

    #[test]
    fn centre_names_round_trip() {
        for name in Centre::NAMES {
            assert_eq!(Centre::from_name(name).map(Centre::name), Some(*name));
        }
        assert_eq!(Centre::from_name("argmax"), None);
    }
}
