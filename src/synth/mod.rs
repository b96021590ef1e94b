//! Synthetic scenes for the localization experiment (paper §IV-A): apple emoji and
//! distractor emoji at non-overlapping positions on a blank background.
//!
//! mial renders every synthetic image, for training and for evaluation, so the two can
//! never drift apart (docs/bundles.md). A scene depends only on (seed, index), never on how many
//! scenes are drawn, so `--n 32` is a prefix of `--n 4096`.

pub mod write;

use image::{imageops, Rgba, RgbaImage};

/// Sprite PNGs compiled into the binary (licences beside them in `src/synth/emoji/`).
const APPLE: &[u8] = include_bytes!("emoji/1f34e.png");
const DISTRACTORS: [&[u8]; 5] = [
    include_bytes!("emoji/1f34c.png"),
    include_bytes!("emoji/1f347.png"),
    include_bytes!("emoji/1f34b.png"),
    include_bytes!("emoji/1f955.png"),
    include_bytes!("emoji/1f36a.png"),
];

/// The sprites' names by kind (0 the apple, then `DISTRACTORS` in order), for `meta.json`.
pub const KIND_NAMES: [&str; 6] = ["apple", "banana", "grapes", "lemon", "carrot", "cookie"];

/// Which of the paper's two distributions a scene is drawn from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    /// One or two apples, zero to two distractors, never touching the bottom-right quadrant.
    Train,
    /// One to three apples, zero to two distractors, anywhere.
    Test,
}

impl Split {
    /// CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
        }
    }
}

/// Scene geometry: image side, sprite side, and the feature-map grid the label is ordered on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SceneSpec {
    /// Square image side in pixels.
    pub size: u32,
    /// Sprite side in pixels.
    pub sprite: u32,
    /// Feature-map cells per side (the label's raster order is taken on this grid).
    pub grid: u32,
}

impl SceneSpec {
    /// Largest image side rendered.
    pub const MAX_SIZE: u32 = 1024;

    /// Why this geometry cannot be rendered, if it cannot: the side must be a multiple of 4
    /// from 16 to [`SceneSpec::MAX_SIZE`], a sprite from 2 px to a quarter of the side (so
    /// that five never-overlapping sprites always fit), and the grid from 1 to the side.
    pub fn problem(&self) -> Option<String> {
        let size = self.size;
        if !(16..=Self::MAX_SIZE).contains(&size) || !size.is_multiple_of(4) {
            return Some(format!("image side {size}: allowed multiples of 4 from 16 to {}", Self::MAX_SIZE));
        }
        if !(2..=size / 4).contains(&self.sprite) {
            return Some(format!("sprite {} px on a {size} px image: allowed 2 to {}", self.sprite, size / 4));
        }
        if !(1..=size).contains(&self.grid) {
            return Some(format!("grid {}: allowed 1 to {size}", self.grid));
        }
        None
    }
}

impl Default for SceneSpec {
    /// 64 px images with 12 px sprites on a 16×16 grid (the trunk pools by 4).
    fn default() -> Self {
        SceneSpec { size: 64, sprite: 12, grid: 16 }
    }
}

/// One placed sprite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placed {
    /// Top-left corner.
    pub x: u32,
    /// Top-left corner.
    pub y: u32,
    /// 0 for the apple, 1.. for distractors.
    pub kind: usize,
}

/// A rendered scene and its label.
#[derive(Debug, Clone)]
pub struct Scene {
    /// RGB8 pixels, `size × size × 3`.
    pub rgb: Vec<u8>,
    /// Centre of the first apple in raster order on the grid, in pixels (x, y).
    pub label: [f32; 2],
    /// Number of apples.
    pub apples: usize,
    /// Everything placed, apples first.
    pub objects: Vec<Placed>,
}

/// The apple (index 0) and the distractors, scaled to `side` pixels.
pub fn sprites(side: u32) -> Vec<RgbaImage> {
    std::iter::once(APPLE)
        .chain(DISTRACTORS)
        .map(|png| {
            let img = image::load_from_memory(png).expect("bundled sprite decodes").to_rgba8();
            imageops::resize(&img, side, side, imageops::FilterType::Triangle)
        })
        .collect()
}

/// Renders scenes; holds the sprites scaled once.
#[derive(Debug, Clone)]
pub struct Renderer {
    spec: SceneSpec,
    sprites: Vec<RgbaImage>,
}

/// splitmix64: turns (seed, index) into independent generator seeds.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Renderer {
    /// Decodes and scales the sprites for `spec`.
    pub fn new(spec: SceneSpec) -> Renderer {
        Renderer { spec, sprites: sprites(spec.sprite) }
    }

    /// The geometry.
    pub fn spec(&self) -> SceneSpec {
        self.spec
    }

    /// Scene `index` of the stream `seed` from `split`; `apples` forces the apple count.
    pub fn scene(&self, split: Split, seed: u64, index: u64, apples: Option<usize>) -> Scene {
        let mut rng = fastrand::Rng::with_seed(mix(mix(seed) ^ index));
        let n_apples = apples.unwrap_or(match split {
            Split::Train => rng.usize(1..=2),
            Split::Test => rng.usize(1..=3),
        });
        let n_distractors = rng.usize(0..=2);
        let objects = loop {
            if let Some(objs) = self.place(split, n_apples, n_distractors, &mut rng) {
                break objs;
            }
        };
        Scene { rgb: self.draw(&objects), label: self.label(&objects), apples: n_apples, objects }
    }

    /// Rejection-samples non-overlapping positions; `None` if this attempt got stuck.
    fn place(&self, split: Split, apples: usize, distractors: usize, rng: &mut fastrand::Rng) -> Option<Vec<Placed>> {
        let (size, s) = (self.spec.size, self.spec.sprite);
        let half = size / 2;
        let mut objs: Vec<Placed> = Vec::new();
        for i in 0..apples + distractors {
            let kind = if i < apples { 0 } else { rng.usize(1..self.sprites.len()) };
            let mut tries = 0;
            loop {
                tries += 1;
                if tries > 200 {
                    return None;
                }
                let (x, y) = (rng.u32(0..=size - s), rng.u32(0..=size - s));
                // Training scenes keep every sprite wholly out of the bottom-right quadrant.
                if split == Split::Train && x + s > half && y + s > half {
                    continue;
                }
                let overlaps = objs.iter().any(|o| x < o.x + s && o.x < x + s && y < o.y + s && o.y < y + s);
                if !overlaps {
                    objs.push(Placed { x, y, kind });
                    break;
                }
            }
        }
        Some(objs)
    }

    /// The first apple in raster order of the feature-map cells of the centres (docs/bundles.md),
    /// ties inside a cell broken by exact position.
    fn label(&self, objs: &[Placed]) -> [f32; 2] {
        let half = self.spec.sprite as f32 / 2.0;
        let cell = self.spec.size as f32 / self.spec.grid as f32;
        let key = |o: &&Placed| {
            let (cx, cy) = (o.x as f32 + half, o.y as f32 + half);
            ((cy / cell) as u32, (cx / cell) as u32, o.y, o.x)
        };
        let first = objs.iter().filter(|o| o.kind == 0).min_by_key(key).expect("every scene has an apple");
        [first.x as f32 + half, first.y as f32 + half]
    }

    fn draw(&self, objs: &[Placed]) -> Vec<u8> {
        let size = self.spec.size;
        let mut canvas = RgbaImage::from_pixel(size, size, Rgba([255, 255, 255, 255]));
        for o in objs {
            imageops::overlay(&mut canvas, &self.sprites[o.kind], o.x as i64, o.y as i64);
        }
        image::DynamicImage::ImageRgba8(canvas).to_rgb8().into_raw()
    }
}
