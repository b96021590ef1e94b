//! Camera frame (RGB8, HWC) → the vision graph's `x` (f32, NCHW), as the manifest says:
//! resize rule, channel order, `(pixel/255 − mean)/std`. Writes into a caller's buffer.

use crate::bundle::{ChannelOrder, InputSpec, Resize};

/// A frame whose size the manifest's crop and resize rule cannot accept.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("frame is {got_width}×{got_height}; the model takes {width}×{height}{}", describe(*crop, *resize))]
pub struct FrameSize {
    /// Width the model takes.
    pub width: usize,
    /// Height the model takes.
    pub height: usize,
    /// Width of the frame.
    pub got_width: usize,
    /// Height of the frame.
    pub got_height: usize,
    /// The manifest's crop.
    pub crop: Option<[usize; 4]>,
    /// The manifest's resize rule.
    pub resize: Resize,
}

fn describe(crop: Option<[usize; 4]>, resize: Resize) -> String {
    let rule = match resize {
        Resize::None => "none",
        Resize::Nearest => "nearest",
    };
    match crop {
        Some([x, y, w, h]) => format!(" from the crop {w}×{h} at ({x}, {y}), resize rule `{rule}`"),
        None => format!(", resize rule `{rule}`"),
    }
}

/// The preprocessing stage; `scale`/`offset` fold mean and std into one multiply-add.
#[derive(Debug, Clone)]
pub struct Preprocess {
    spec: InputSpec,
    scale: [f32; 3],
    offset: [f32; 3],
}

impl Preprocess {
    /// A stage for the manifest's input spec.
    pub fn new(spec: &InputSpec) -> Preprocess {
        let scale = [0, 1, 2].map(|c| 1.0 / (255.0 * spec.std[c]));
        let offset = [0, 1, 2].map(|c| -spec.mean[c] / spec.std[c]);
        Preprocess { spec: spec.clone(), scale, offset }
    }

    /// Fills `x` (3·H·W) from an RGB8 frame of `width × height` pixels.
    pub fn run(&self, rgb: &[u8], width: usize, height: usize, x: &mut [f32]) -> Result<(), FrameSize> {
        let (w, h) = (self.spec.width, self.spec.height);
        let err = FrameSize {
            width: w,
            height: h,
            got_width: width,
            got_height: height,
            crop: self.spec.crop,
            resize: self.spec.resize,
        };
        if rgb.len() != width * height * 3 || width == 0 || height == 0 {
            return Err(err);
        }
        let [cx, cy, cw, ch] = self.spec.crop.unwrap_or([0, 0, width, height]);
        if cx + cw > width || cy + ch > height {
            return Err(err);
        }
        if (cw, ch) != (w, h) && self.spec.resize == Resize::None {
            return Err(err);
        }
        assert_eq!(x.len(), 3 * w * h, "x is the model's input tensor");
        let plane = w * h;
        let channels = match self.spec.channel_order {
            ChannelOrder::Rgb => [0, 1, 2],
            ChannelOrder::Bgr => [2, 1, 0],
        };
        for oy in 0..h {
            let sy = cy + (oy * 2 + 1) * ch / (2 * h);
            for ox in 0..w {
                let sx = cx + (ox * 2 + 1) * cw / (2 * w);
                let px = &rgb[(sy * width + sx) * 3..][..3];
                for (c, &src) in channels.iter().enumerate() {
                    // Written as the trainer computes it ((p/255 − mean)/std) up to rounding.
                    x[c * plane + oy * w + ox] = px[src] as f32 * self.scale[c] + self.offset[c];
                }
            }
        }
        Ok(())
    }
}
