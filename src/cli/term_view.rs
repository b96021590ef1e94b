//! The camera in the terminal for a person teleoperating the simulated arm: each character
//! cell is two pixels stacked, the upper as the foreground of `▀` and the lower as its
//! background (24-bit colour), redrawn in place every tick above the key help. Drawing runs on
//! a thread of its own, fed the newest frame; a frame it is still busy with is skipped.

use std::fmt::Write as _;
use std::io::Write;
use std::thread::JoinHandle;

use crossbeam_channel::{bounded, Sender, TrySendError};

/// The frame as colour half-blocks, `cols` characters wide (the image scaled by nearest
/// pixel), one line per two scaled rows, each line ending in a colour reset and `\r\n` (the
/// terminal is in raw mode).
pub fn half_blocks(rgb: &[u8], width: usize, height: usize, cols: usize) -> String {
    let cols = cols.clamp(1, width.max(1));
    let rows = (height * cols).div_ceil(width.max(1)).max(1);
    let px = |x: usize, y: usize| {
        let (sx, sy) = ((x * width / cols).min(width - 1), (y * height / rows).min(height - 1));
        let i = (sy * width + sx) * 3;
        (rgb[i], rgb[i + 1], rgb[i + 2])
    };
    let mut out = String::with_capacity(rows * cols * 40);
    for y in (0..rows).step_by(2) {
        for x in 0..cols {
            let (r, g, b) = px(x, y);
            let (r2, g2, b2) = if y + 1 < rows { px(x, y + 1) } else { (0, 0, 0) };
            // Writing to a String cannot fail.
            write!(out, "\x1b[38;2;{r};{g};{b}m\x1b[48;2;{r2};{g2};{b2}m▀").expect("a String takes any write");
        }
        out.push_str("\x1b[0m\r\n");
    }
    out
}

/// A drawing thread; dropping the view ends it.
pub struct TermView {
    frames: Option<Sender<(Vec<u8>, usize, usize)>>,
    handle: Option<JoinHandle<()>>,
}

impl TermView {
    /// Starts drawing at the top of the terminal, `cols` wide, with `footer` below the image.
    pub fn start(cols: usize, footer: String) -> TermView {
        let (tx, rx) = bounded::<(Vec<u8>, usize, usize)>(1);
        let handle = std::thread::spawn(move || {
            let mut stdout = std::io::stdout();
            for (rgb, w, h) in rx {
                let picture = half_blocks(&rgb, w, h, cols);
                // Home, the picture, the help; a closed terminal just stops the pictures.
                if write!(stdout, "\x1b[H{picture}{footer}\x1b[0K\r\n").and_then(|()| stdout.flush()).is_err() {
                    return;
                }
            }
        });
        TermView { frames: Some(tx), handle: Some(handle) }
    }

    /// Shows this frame unless the previous one is still being drawn.
    pub fn show(&self, rgb: &[u8], width: usize, height: usize) {
        let Some(tx) = &self.frames else { return };
        match tx.try_send((rgb.to_vec(), width, height)) {
            // Busy: this frame is skipped, the next tick brings a newer one.
            Ok(()) | Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {}
        }
    }
}

impl Drop for TermView {
    fn drop(&mut self) {
        self.frames = None;
        if let Some(h) = self.handle.take() {
            if h.join().is_err() {
                eprintln!("mial: the terminal view thread panicked");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::half_blocks;

    #[test]
    fn each_cell_is_the_upper_pixel_over_the_lower_one() {
        // 2×4: red, green / blue, white / black, grey / yellow, cyan.
        let px: [[u8; 3]; 8] = [
            [255, 0, 0],
            [0, 255, 0],
            [0, 0, 255],
            [255, 255, 255],
            [0, 0, 0],
            [9, 9, 9],
            [255, 255, 0],
            [0, 255, 255],
        ];
        let rgb: Vec<u8> = px.iter().flatten().copied().collect();
        let s = half_blocks(&rgb, 2, 4, 2);
        let lines: Vec<&str> = s.split("\r\n").filter(|l| !l.is_empty()).collect();
        assert_eq!(lines.len(), 2, "{s:?}");
        assert_eq!(lines[0], "\x1b[38;2;255;0;0m\x1b[48;2;0;0;255m▀\x1b[38;2;0;255;0m\x1b[48;2;255;255;255m▀\x1b[0m");
        assert_eq!(lines[1], "\x1b[38;2;0;0;0m\x1b[48;2;255;255;0m▀\x1b[38;2;9;9;9m\x1b[48;2;0;255;255m▀\x1b[0m");
    }

    #[test]
    fn a_wide_frame_is_scaled_to_the_columns_asked_for() {
        let rgb = vec![7u8; 96 * 96 * 3];
        let s = half_blocks(&rgb, 96, 96, 48);
        assert_eq!(s.matches('▀').count(), 48 * 24);
        assert_eq!(s.matches("\r\n").count(), 24);
    }
}
