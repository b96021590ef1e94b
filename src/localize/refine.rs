//! `[localization] refine_radius` (beyond the paper): f moved to the centroid of a second
//! softmax, `Σ_k r_k·g_k` with no prior, over the (2R+1)² cells around the cell f falls in.
//!
//! Why: the raster score map's row step (one row is `Wg` raster positions) puts nearly all of
//! an instance's mass on its first row, so f moves by whole rows as the object moves within
//! one; the first softmax has already chosen the instance, and inside its window no order is
//! needed. The trainer's graph (`localize.onnx`, `Localizer.refine` in models/train) is the
//! reference this is tested against. Scalar on purpose: at most 17×17 cells once a frame, next
//! to the full-map pass the SIMD kernels do.

use super::Grid;

/// The largest window radius a manifest may ask for (cells each way).
pub const MAX_RADIUS: usize = 8;

/// The refinement a bundle asks for.
#[derive(Debug, Clone, PartialEq)]
pub struct Refine {
    /// Window radius R, in cells: the window is (2R+1)² cells, clipped at the map's edge.
    pub radius: usize,
    /// Per-channel weight r_k of the second softmax's logits.
    pub weights: Vec<f32>,
}

/// The cell index a finite unit coordinate falls in, as the graph computes it: floor(f·n),
/// clamped to the map (a float cast to usize saturates below at 0).
fn cell(f: f32, n: usize) -> usize {
    ((f * n as f32).floor() as usize).min(n - 1)
}

impl Refine {
    /// f refined on `g` (`channels × Hg × Wg`, channel-major; its length checked by the
    /// caller). Allocates nothing.
    pub fn apply(&self, grid: &Grid, g: &[f32], f: (f32, f32)) -> (f32, f32) {
        // A non-finite g anywhere has made f non-finite: it must stay so (the policy stage
        // holds the arm on it), whatever the cells of a window placed by it hold.
        if !(f.0.is_finite() && f.1.is_finite()) {
            return f;
        }
        let (h, w, cells) = (grid.height, grid.width, grid.cells());
        let (row, col) = (cell(f.1, h), cell(f.0, w));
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
        let r = Refine { radius: 2, weights: vec![40.0] };
        // f on the blob's first row, as the raster score map leaves it.
        let (x, y) = r.apply(&grid, &g, (grid.xs[6], grid.ys[10]));
        assert!((x - grid.xs[6]).abs() < 1e-4, "x {x}");
        assert!((y - (grid.ys[10] + grid.ys[11]) / 2.0).abs() < 1e-4, "y {y}");
    }

    /// The window is clipped at the map's edge and f outside [0, 1] clamps to the edge cell.
    #[test]
    fn the_window_clips_at_the_edge() {
        let grid = Grid::new(6, 6);
        let mut g = vec![0.0f32; 36];
        g[0] = 1.0;
        let r = Refine { radius: 1, weights: vec![1000.0] };
        let (x, y) = r.apply(&grid, &g, (-0.3, 1.7));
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
        let r = Refine { radius: 1, weights: vec![3.0] };
        let (x, y) = r.apply(&grid, &g, (0.3, 0.3));
        assert!(x.is_nan() && y.is_nan());
    }

    /// A NaN far from the window has made the softmax's f NaN; refining must not hide it.
    #[test]
    fn a_non_finite_f_stays_non_finite() {
        let grid = Grid::new(8, 8);
        let mut g = vec![0.0f32; 64];
        g[63] = f32::NAN;
        let r = Refine { radius: 1, weights: vec![3.0] };
        for f in [(f32::NAN, f32::NAN), (0.2, f32::NAN), (f32::INFINITY, 0.2)] {
            let (x, y) = r.apply(&grid, &g, f);
            assert!(!(x.is_finite() && y.is_finite()), "{f:?} refined to ({x}, {y})");
        }
    }
}
