//! The paper's figure layout: input with the keypoint | g | ĝ, side by side in one PNG.

use std::path::Path;

use image::{Rgb, RgbImage};

/// A heat colour for v in [0, 1]: black → red → yellow → white.
fn heat_colour(v: f32) -> Rgb<u8> {
    let v = v.clamp(0.0, 1.0) * 3.0;
    let c = |t: f32| (t.clamp(0.0, 1.0) * 255.0) as u8;
    Rgb([c(v), c(v - 1.0), c(v - 2.0)])
}

/// Draws `panel` (h×w values, normalised by `lo..hi`) scaled to `out_w × out_h` at `x0`.
fn paint_map(img: &mut RgbImage, x0: u32, out_w: u32, out_h: u32, map: &[f32], h: usize, w: usize) {
    let (lo, hi) = map.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), v| (lo.min(*v), hi.max(*v)));
    let span = if hi > lo { hi - lo } else { 1.0 };
    for y in 0..out_h {
        for x in 0..out_w {
            let (i, j) = (y as usize * h / out_h as usize, x as usize * w / out_w as usize);
            img.put_pixel(x0 + x, y, heat_colour((map[i * w + j] - lo) / span));
        }
    }
}

/// Writes the figure: `rgb` (width×height) with a cross at `f` (unit coordinates), then
/// the first channel of `g` and the normalised map ĝ (both `hg × wg`), each min–max scaled.
#[allow(clippy::too_many_arguments)]
pub fn write(
    path: &Path,
    rgb: &[u8],
    width: usize,
    height: usize,
    f: [f32; 2],
    g: &[f32],
    heat: &[f32],
    hg: usize,
    wg: usize,
) -> image::ImageResult<()> {
    // Small model inputs are scaled up so the figure is readable.
    let scale = (240 / height.max(1)).max(1) as u32;
    let (pw, ph) = (width as u32 * scale, height as u32 * scale);
    let gap = 4;
    let mut img = RgbImage::from_pixel(3 * pw + 2 * gap, ph, Rgb([255, 255, 255]));
    for y in 0..ph {
        for x in 0..pw {
            let (sx, sy) = ((x / scale) as usize, (y / scale) as usize);
            let p = &rgb[(sy * width + sx) * 3..][..3];
            img.put_pixel(x, y, Rgb([p[0], p[1], p[2]]));
        }
    }
    let (cx, cy) = ((f[0] * pw as f32) as i64, (f[1] * ph as f32) as i64);
    for d in -6i64..=6 {
        for (x, y) in [(cx + d, cy), (cx, cy + d)] {
            if (0..pw as i64).contains(&x) && (0..ph as i64).contains(&y) {
                img.put_pixel(x as u32, y as u32, Rgb([0, 200, 255]));
            }
        }
    }
    paint_map(&mut img, pw + gap, pw, ph, &g[..hg * wg], hg, wg);
    paint_map(&mut img, 2 * (pw + gap), pw, ph, heat, hg, wg);
    img.save(path)
}
