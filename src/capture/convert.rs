//! Camera pixel formats → RGB8, into a caller's buffer.
//!
//! YUYV (YUV 4:2:2, `Y0 U Y1 V` per two pixels) is converted with the BT.601 limited-range
//! matrix that V4L2 webcams use, in 16.16 fixed point; MJPEG frames are decoded by
//! `zune-jpeg`, which also supplies the default Huffman tables MJPEG streams leave out.

use zune_jpeg::zune_core::colorspace::ColorSpace;
use zune_jpeg::zune_core::options::DecoderOptions;

/// A frame buffer that does not match the negotiated format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ConvertError {
    /// A raw buffer of the wrong length (a truncated or oversized frame).
    #[error("{format} frame of {got} bytes, {width}×{height} needs {expected}")]
    Length {
        /// Pixel format.
        format: &'static str,
        /// Width.
        width: usize,
        /// Height.
        height: usize,
        /// Bytes needed.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// YUYV needs an even width.
    #[error("YUYV needs an even width, got {0}")]
    OddWidth(usize),
    /// The JPEG did not decode (truncated, corrupt).
    #[error("MJPEG frame does not decode ({0})")]
    Jpeg(&'static str),
    /// The JPEG decoded to another size than negotiated.
    #[error("MJPEG frame is {got_width}×{got_height}, the stream was negotiated at {width}×{height}")]
    JpegSize {
        /// Negotiated width.
        width: usize,
        /// Negotiated height.
        height: usize,
        /// Decoded width.
        got_width: usize,
        /// Decoded height.
        got_height: usize,
    },
}

fn clamp_u8(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// YUYV → RGB8. `rgb` must hold `width · height · 3` bytes.
pub fn yuyv_to_rgb(yuyv: &[u8], width: usize, height: usize, rgb: &mut [u8]) -> Result<(), ConvertError> {
    if !width.is_multiple_of(2) {
        return Err(ConvertError::OddWidth(width));
    }
    let expected = width * height * 2;
    if yuyv.len() != expected {
        return Err(ConvertError::Length { format: "YUYV", width, height, expected, got: yuyv.len() });
    }
    assert_eq!(rgb.len(), width * height * 3, "rgb holds the frame");
    // BT.601 limited range: R = 1.164(Y−16) + 1.596(V−128), G = 1.164(Y−16) − 0.392(U−128)
    // − 0.813(V−128), B = 1.164(Y−16) + 2.017(U−128); coefficients × 65536, rounded.
    const Y: i32 = 76284;
    const RV: i32 = 104595;
    const GU: i32 = 25690;
    const GV: i32 = 53281;
    const BU: i32 = 132186;
    const HALF: i32 = 1 << 15;
    for (src, dst) in yuyv.chunks_exact(4).zip(rgb.chunks_exact_mut(6)) {
        let u = src[1] as i32 - 128;
        let v = src[3] as i32 - 128;
        for (k, y) in [src[0], src[2]].into_iter().enumerate() {
            let y = (y as i32 - 16) * Y;
            dst[3 * k] = clamp_u8((y + RV * v + HALF) >> 16);
            dst[3 * k + 1] = clamp_u8((y - GU * u - GV * v + HALF) >> 16);
            dst[3 * k + 2] = clamp_u8((y + BU * u + HALF) >> 16);
        }
    }
    Ok(())
}

/// One JPEG (an MJPEG frame) → RGB8 of exactly `width × height`.
pub fn mjpeg_to_rgb(jpeg: &[u8], width: usize, height: usize, rgb: &mut [u8]) -> Result<(), ConvertError> {
    assert_eq!(rgb.len(), width * height * 3, "rgb holds the frame");
    // A truncated transfer loses the end-of-image marker; decoders tend to pad the missing
    // scan with grey rather than fail, so check for it first (drivers may pad with zeros).
    let end = jpeg.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
    if !jpeg.starts_with(&[0xFF, 0xD8]) || !jpeg[..end].ends_with(&[0xFF, 0xD9]) {
        return Err(ConvertError::Jpeg("missing start or end-of-image marker (truncated frame)"));
    }
    let options = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::RGB)
        .set_max_width(width.max(1) * 2)
        .set_max_height(height.max(1) * 2);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(std::io::Cursor::new(jpeg), options);
    decoder.decode_headers().map_err(|_| ConvertError::Jpeg("bad headers"))?;
    let info = decoder.info().ok_or(ConvertError::Jpeg("no frame header"))?;
    let (got_width, got_height) = (info.width as usize, info.height as usize);
    if (got_width, got_height) != (width, height) {
        return Err(ConvertError::JpegSize { width, height, got_width, got_height });
    }
    decoder.decode_into(rgb).map_err(|_| ConvertError::Jpeg("corrupt or truncated scan"))
}
