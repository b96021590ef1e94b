//! Arbitrary camera buffers through the YUYV and MJPEG conversions at sizes taken from the
//! input: an error or a frame, never a panic or a write past the buffer.
#![no_main]
use libfuzzer_sys::fuzz_target;
use mial::capture::convert::{mjpeg_to_rgb, yuyv_to_rgb};

fuzz_target!(|data: &[u8]| {
    let Some((&[a, b], rest)) = data.split_first_chunk::<2>().map(|(h, r)| (h, r)) else { return };
    let (w, h) = (a as usize % 65, b as usize % 49);
    let mut rgb = vec![0u8; w * h * 3];
    let _ = yuyv_to_rgb(rest, w, h, &mut rgb);
    let _ = mjpeg_to_rgb(rest, w, h, &mut rgb);
});
