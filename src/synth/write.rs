//! The data contract with the trainer: `images.npy` (uint8 NHWC), `labels.npy` (f32 N×2,
//! pixels), `apples.npy` (uint8 N), `objects.npy` (f32 N×5×3: every placed sprite's kind and
//! centre, for the failure reports) and `meta.json` (split, seed, geometry, the kinds' names).

use std::fs::File;
use std::io::{self, BufWriter};
use std::path::Path;

use npyz::WriterBuilder;

use super::{Renderer, Scene, Split, KIND_NAMES};

/// Rows of `objects.npy` per scene: at most three apples and two distractors are placed.
pub const MAX_OBJECTS: usize = 5;

/// A scene's `objects.npy` rows: (kind, centre x, centre y) in pixels, kind 0 the apple and
/// 1.. the distractors in `meta.json`'s `kinds` order, unused rows (-1, -1, -1).
fn object_rows(scene: &Scene, sprite: u32) -> [f32; MAX_OBJECTS * 3] {
    let mut rows = [-1.0; MAX_OBJECTS * 3];
    let half = sprite as f32 / 2.0;
    for (row, o) in rows.chunks_exact_mut(3).zip(&scene.objects) {
        row.copy_from_slice(&[o.kind as f32, o.x as f32 + half, o.y as f32 + half]);
    }
    rows
}

pub(crate) fn npy<T: npyz::AutoSerialize + npyz::Serialize>(
    path: &Path,
    shape: &[u64],
    data: impl IntoIterator<Item = T>,
) -> io::Result<()> {
    let file = BufWriter::new(File::create(path)?);
    let mut w = npyz::WriteOptions::new().default_dtype().shape(shape).writer(file).begin_nd()?;
    for v in data {
        w.push(&v)?;
    }
    w.finish()
}

/// Renders scenes `0..n` of `seed` and writes them to `out` (the first `pngs` also as
/// `scene-NNNN.png`, to look at or feed to `mial infer`), reporting progress on `progress`.
pub fn dataset(
    renderer: &Renderer,
    split: Split,
    n: usize,
    seed: u64,
    out: &Path,
    pngs: usize,
    progress: &crate::progress::Progress,
) -> io::Result<()> {
    std::fs::create_dir_all(out)?;
    let spec = renderer.spec();
    let side = spec.size as usize;
    let mut pixels = Vec::with_capacity(n * side * side * 3);
    let mut labels = Vec::with_capacity(n * 2);
    let mut apples = Vec::with_capacity(n);
    let mut objects = Vec::with_capacity(n * MAX_OBJECTS * 3);
    for i in 0..n {
        let scene = renderer.scene(split, seed, i as u64, None);
        pixels.extend_from_slice(&scene.rgb);
        labels.extend_from_slice(&scene.label);
        apples.push(scene.apples as u8);
        objects.extend_from_slice(&object_rows(&scene, spec.sprite));
        if i < pngs {
            let side = side as u32;
            image::RgbImage::from_raw(side, side, scene.rgb.clone())
                .expect("scene buffer is side × side × 3")
                .save(out.join(format!("scene-{i:04}.png")))
                .map_err(io::Error::other)?;
        }
        if i % 256 == 0 || i + 1 == n {
            progress.set_position(i as u64 + 1);
        }
    }
    progress.finish();
    let (n64, s64) = (n as u64, side as u64);
    npy(&out.join("images.npy"), &[n64, s64, s64, 3], pixels)?;
    npy(&out.join("labels.npy"), &[n64, 2], labels)?;
    npy(&out.join("apples.npy"), &[n64], apples)?;
    npy(&out.join("objects.npy"), &[n64, MAX_OBJECTS as u64, 3], objects)?;
    let meta = serde_json::json!({
        "task": "localization", "split": split.name(), "n": n, "seed": seed,
        "size": spec.size, "sprite": spec.sprite, "grid": spec.grid,
        "label": "centre (x, y) in pixels of the first apple in raster order of grid cells",
        "objects": "per scene, rows of (kind, centre x, centre y) in pixels; unused rows -1",
        "kinds": KIND_NAMES,
        "generator": concat!("mial ", env!("CARGO_PKG_VERSION")),
    });
    std::fs::write(out.join("meta.json"), serde_json::to_string_pretty(&meta)? + "\n")
}
