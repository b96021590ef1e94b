//! The simulator's camera: a top-down view of the table, the far edge at the top of the
//! image (so the raster order of the image is "farthest from the robot first", as with
//! the paper's camera looking down the table), the robot's left on the image's left.
//!
//! Rendering writes straight into the caller's frame: sprites are scaled once at start.

use std::time::Duration;

use image::RgbaImage;

use super::{ObjectKind, SharedWorld};
use crate::capture::{CaptureError, Frame, FrameSource};
use crate::robot::Gripper;

/// The patch of table the camera sees, mm in the arm's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Nearest x (bottom edge of the image).
    pub x_near: f32,
    /// Farthest x (top edge).
    pub x_far: f32,
    /// y at the image's left edge (the robot's left, +y).
    pub y_left: f32,
    /// y at the image's right edge.
    pub y_right: f32,
    /// Object size on the table, mm.
    pub object_mm: f32,
}

impl Default for View {
    /// 160 × 160 mm in front of the base, 24 mm objects.
    fn default() -> Self {
        View { x_near: 140.0, x_far: 300.0, y_left: 80.0, y_right: -80.0, object_mm: 24.0 }
    }
}

impl View {
    /// Pixel (column, row) of table point (x, y) in a `w × h` image (fractional).
    pub fn to_pixel(&self, x: f32, y: f32, w: usize, h: usize) -> (f32, f32) {
        let col = (y - self.y_left) / (self.y_right - self.y_left) * w as f32;
        let row = (x - self.x_far) / (self.x_near - self.x_far) * h as f32;
        (col, row)
    }

    /// Side of an object's sprite in an image `h` rows high, px (the object's size on the table
    /// at the image's scale, at least 2).
    pub fn sprite_side(&self, h: usize) -> u32 {
        (self.object_mm / (self.x_near - self.x_far).abs() * h as f32).round().max(2.0) as u32
    }

    /// Pixel (column, row) of the centre a `w × h` image draws an object at (x, y) with: the
    /// sprite is placed on whole pixels (its corner rounded), so this is up to half a pixel
    /// from [`View::to_pixel`]'s point. It is what the image shows, and so what a task names
    /// its target by (a centre a fraction of a pixel above a cell boundary, drawn below it, is
    /// in the lower cell for anyone who reads the image).
    pub fn drawn_centre(&self, x: f32, y: f32, w: usize, h: usize) -> (f32, f32) {
        let (c, r) = self.to_pixel(x, y, w, h);
        let half = self.sprite_side(h) as f32 / 2.0;
        ((c - half).round() + half, (r - half).round() + half)
    }

    /// Table point (x, y) of unit image coordinates (u right, v down), the convention of f.
    pub fn to_table(&self, u: f32, v: f32) -> (f32, f32) {
        (self.x_far + v * (self.x_near - self.x_far), self.y_left + u * (self.y_right - self.y_left))
    }
}

/// The camera.
#[derive(Debug)]
pub struct SimCamera {
    world: SharedWorld,
    view: View,
    width: usize,
    height: usize,
    sprites: Vec<RgbaImage>,
    seq: u64,
}

const TABLE: [u8; 3] = [255, 255, 255];
const TIP: [u8; 3] = [60, 60, 70];
const TIP_SUCKING: [u8; 3] = [30, 90, 200];

impl SimCamera {
    /// A `width × height` camera over `view` of `world`.
    pub fn new(world: SharedWorld, view: View, width: usize, height: usize) -> SimCamera {
        SimCamera { world, view, width, height, sprites: crate::synth::sprites(view.sprite_side(height)), seq: 0 }
    }

    /// The patch of table seen.
    pub fn view(&self) -> View {
        self.view
    }

    /// Renders the current world into `rgb` (`width · height · 3`).
    pub fn render(&self, rgb: &mut [u8]) {
        let (w, h) = (self.width, self.height);
        for px in rgb.chunks_exact_mut(3) {
            px.copy_from_slice(&TABLE);
        }
        let world = self.world.lock().expect("world lock");
        for o in &world.objects {
            let sprite = match o.kind {
                ObjectKind::Target => &self.sprites[0],
                ObjectKind::Distractor(k) => &self.sprites[(k as usize).clamp(1, self.sprites.len() - 1)],
            };
            // Placed where `drawn_centre` says, the point the task names its target by.
            let (c, r) = self.view.drawn_centre(o.x, o.y, w, h);
            let half = sprite.width() as f32 / 2.0;
            blit(rgb, w, h, sprite, (c - half) as i64, (r - half) as i64);
        }
        // The tip: a disc that grows with height, as a down-looking camera sees it.
        let [x, y, z] = world.tip;
        let (c, r) = self.view.to_pixel(x, y, w, h);
        let radius = (w as f32 / 60.0) * (1.0 + z.max(0.0) / 100.0);
        let colour = if world.gripper == Gripper::Closed { TIP_SUCKING } else { TIP };
        disc(rgb, w, h, c, r, radius, colour);
    }
}

fn blit(rgb: &mut [u8], w: usize, h: usize, sprite: &RgbaImage, left: i64, top: i64) {
    for (sx, sy, p) in sprite.enumerate_pixels() {
        let (x, y) = (left + sx as i64, top + sy as i64);
        if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
            continue;
        }
        let a = p[3] as u32;
        let dst = &mut rgb[(y as usize * w + x as usize) * 3..][..3];
        for k in 0..3 {
            dst[k] = ((p[k] as u32 * a + dst[k] as u32 * (255 - a) + 127) / 255) as u8;
        }
    }
}

fn disc(rgb: &mut [u8], w: usize, h: usize, cx: f32, cy: f32, radius: f32, colour: [u8; 3]) {
    let (x0, x1) = ((cx - radius).floor().max(0.0) as usize, ((cx + radius).ceil() as usize).min(w));
    let (y0, y1) = ((cy - radius).floor().max(0.0) as usize, ((cy + radius).ceil() as usize).min(h));
    for y in y0..y1 {
        for x in x0..x1 {
            let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
            if dx * dx + dy * dy <= radius * radius {
                rgb[(y * w + x) * 3..][..3].copy_from_slice(&colour);
            }
        }
    }
}

impl FrameSource for SimCamera {
    fn describe(&self) -> String {
        format!("simulated camera {}×{}", self.width, self.height)
    }

    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    fn is_live(&self) -> bool {
        false
    }

    fn grab(&mut self, out: &mut Frame, now: Duration) -> Result<(), CaptureError> {
        self.render(&mut out.rgb);
        (out.width, out.height, out.seq, out.captured_at) = (self.width, self.height, self.seq, now);
        self.seq += 1;
        Ok(())
    }
}
