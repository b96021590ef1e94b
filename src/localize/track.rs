//! `[localization] track_weight`, `track_sigma` (beyond the paper): the instance chosen on
//! the last frame keeps an advantage on this one. The softmax's logits get
//! `A·exp(−d²/(2σ²))` added, d the distance in cells from each cell's centre to the last
//! frame's f of that softmax (before any refinement: the refined f lies inside the object,
//! below its first row, and a bump there would pull the next frame's peak, window and f
//! further down it, tick after tick; measured: 73.0 against 85.5 % pick-and-place);
//! the first frame of a run (and after [`super::Localizer::reset_track`]) has none, so it is
//! the paper's choice.
//!
//! Why: the arm is in the picture. Above its target the gripper hides part of it, the
//! instance's first row dims, and an apple a row lower but further left wins the raster
//! order: f jumps there, the arm turns to it, the target comes back into view and f jumps
//! back, every tick to the tick limit (9 of the 26 pick-and-place failures on 200 validation
//! layouts; docs/experiments/table2.md, "The instance kept from tick to tick"). The trainer's
//! `track_bias` (models/train, `Localizer`) is the reference this is tested against. The
//! policy is fitted on each demonstration frame's f on its own: fitted on f tracked through
//! the demonstrations it rolled out worse (the same record).
//! A bump well below g's contrast (the pick-and-place bundle: A = 20 against 2 × 80 logits
//! between an apple's cells and the table's) only breaks near-ties: where the object has gone
//! (picked, carried away) any instance in view wins again.
//! Scalar on purpose: one pass over the map's cells a frame.

use super::Grid;

/// The tracking a bundle asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// A: the logit added at the last f itself.
    pub weight: f32,
    /// σ in cells (a cell is 1/Wg of the image across, 1/Hg down).
    pub sigma: f32,
}

/// The largest A a manifest may ask for: beyond it the bump outweighs any g (|w·g| is at
/// most a few hundred logits in every bundle) and f could not leave a spot even when its
/// object is gone.
pub const MAX_WEIGHT: f32 = 1000.0;

impl Track {
    /// Writes `prior` plus the bump around `last` (unit image coordinates) into `out`.
    /// A non-finite `last` adds nothing (the step that made it was held).
    pub fn add_bump(&self, grid: &Grid, prior: &[f32], last: (f32, f32), out: &mut [f32]) {
        let (h, w) = (grid.height, grid.width);
        out.copy_from_slice(prior);
        if !(last.0.is_finite() && last.1.is_finite()) {
            return;
        }
        let k = -0.5 / (self.sigma * self.sigma);
        for i in 0..h {
            let dy = (grid.ys[i] - last.1) * h as f32;
            for j in 0..w {
                let dx = (grid.xs[j] - last.0) * w as f32;
                out[i * w + j] += self.weight * (k * (dx * dx + dy * dy)).exp();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localize::{Kernel, Localizer, Order, Prior};

    /// Two apples on a 24×24 map as the paper's score-map bundles see them (g weight 80,
    /// score weight −120): A at rows 8–10, columns 16–18, B a row lower and to the left.
    /// `hide_top` puts the gripper over A's first row.
    fn frame(hide_top: bool) -> Vec<f32> {
        let mut g = vec![-1.0f32; 24 * 24];
        for i in 8..11 {
            for j in 16..19 {
                g[i * 24 + j] = if hide_top && i == 8 { -1.0 } else { 1.0 };
            }
        }
        for i in 9..12 {
            for j in 3..6 {
                g[i * 24 + j] = 1.0;
            }
        }
        g
    }

    fn localizer(track: Option<Track>) -> Localizer {
        let mut loc =
            Localizer::new(1, 24, 24, vec![80.0], Prior::Score { weight: -120.0 }, Order::Raster, Kernel::Scalar);
        loc.set_track(track);
        loc
    }

    /// A's first row hidden, B leads the raster order: each frame on its own, f jumps to B;
    /// tracked, it stays on A; after a reset the hidden frame is located on its own again.
    #[test]
    fn the_tracked_instance_survives_its_first_row_hidden() {
        let on_a = |f: (f32, f32)| f.0 > 0.6;
        let mut plain = localizer(None);
        assert!(on_a(plain.locate(&frame(false)).unwrap()));
        assert!(!on_a(plain.locate(&frame(true)).unwrap()), "the paper's f goes to B");
        let mut tracked = localizer(Some(Track { weight: 20.0, sigma: 2.0 }));
        let first = tracked.locate(&frame(false)).unwrap();
        assert_eq!(first, plain.locate(&frame(false)).unwrap(), "the first frame is the paper's");
        let kept = tracked.locate(&frame(true)).unwrap();
        assert!(on_a(kept) && kept.0.is_finite() && kept.1.is_finite(), "{kept:?}");
        tracked.reset_track();
        assert!(!on_a(tracked.locate(&frame(true)).unwrap()), "a reset forgets A");
    }

    #[test]
    fn the_bump_peaks_at_the_last_f_and_falls_by_the_gaussian() {
        let grid = Grid::new(4, 6);
        let prior = vec![-1.0f32; 24];
        let mut out = vec![0.0; 24];
        let t = Track { weight: 10.0, sigma: 1.0 };
        // The last f on the centre of cell (1, 2): that cell gets A, its neighbours A·e^(-1/2).
        let last = (grid.xs[2], grid.ys[1]);
        t.add_bump(&grid, &prior, last, &mut out);
        assert!((out[6 + 2] - 9.0).abs() < 1e-5, "{}", out[8]);
        let side = -1.0 + 10.0 * (-0.5f32).exp();
        assert!((out[6 + 3] - side).abs() < 1e-5 && (out[12 + 2] - side).abs() < 1e-5);
        // A held step's NaN f adds nothing.
        t.add_bump(&grid, &prior, (f32::NAN, 0.5), &mut out);
        assert_eq!(out, prior);
    }
}
