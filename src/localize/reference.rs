//! The scalar reference: the formula written out over (row, column), with `f32::exp`.
//! It shares no code with the vector kernel, which is tested against it.

use super::Grid;

/// Localizes `g` (channel-major, `channels × Hg × Wg`): writes ĝ into `heat`, returns f.
pub fn localize(grid: &Grid, g: &[f32], weights: &[f32], prior: &[f32], heat: &mut [f32]) -> (f32, f32) {
    let (h, w) = (grid.height, grid.width);
    let cells = h * w;
    let mut max = f32::NEG_INFINITY;
    for i in 0..h {
        for j in 0..w {
            let n = i * w + j;
            let mut z = prior[n];
            for (k, wk) in weights.iter().enumerate() {
                z += wk * g[k * cells + n];
            }
            heat[n] = z;
            max = max.max(z);
        }
    }
    let (mut total, mut fx, mut fy) = (0.0f32, 0.0f32, 0.0f32);
    for i in 0..h {
        for j in 0..w {
            let e = (heat[i * w + j] - max).exp();
            heat[i * w + j] = e;
            total += e;
            fx += e * grid.xs[j];
            fy += e * grid.ys[i];
        }
    }
    for v in heat.iter_mut() {
        *v /= total;
    }
    (fx / total, fy / total)
}

/// ELU as ONNX defines it: `x` for `x >= 0`, `alpha · (exp(x) − 1)` below.
pub fn elu(x: &mut [f32], alpha: f32) {
    for v in x.iter_mut() {
        if *v < 0.0 {
            *v = alpha * (v.exp() - 1.0);
        }
    }
}
