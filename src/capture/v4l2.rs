//! V4L2 cameras through the `v4l` crate: negotiate YUYV or MJPEG at the profile's size,
//! stream from four mmap'd buffers, and convert each frame into the caller's RGB buffer.
//!
//! Built only with `--features v4l2` (the crate's bindings need libclang at build time).

use std::io;
use std::path::{Path, PathBuf};
use std::time::Duration;

use v4l::buffer::Type;
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::capture::Parameters;
use v4l::video::Capture;
use v4l::{Device, FourCC};

use super::convert::{mjpeg_to_rgb, yuyv_to_rgb};
use super::{CaptureError, Frame, FrameSource, PixelFormat};

fn fourcc(format: PixelFormat) -> FourCC {
    match format {
        PixelFormat::Yuyv => FourCC::new(b"YUYV"),
        PixelFormat::Mjpeg => FourCC::new(b"MJPG"),
    }
}

/// A V4L2 capture device.
pub struct V4l2Camera {
    device: PathBuf,
    stream: Stream<'static>,
    _dev: Device,
    width: usize,
    height: usize,
    format: PixelFormat,
    timeout: Duration,
    seq: u64,
}

impl V4l2Camera {
    /// Opens `device` at `width × height` in `format` (the driver must accept exactly that),
    /// asking for `fps`; a frame not delivered within `timeout` is a [`CaptureError::Timeout`].
    pub fn open(
        device: &Path,
        width: usize,
        height: usize,
        format: PixelFormat,
        fps: u32,
        timeout: Duration,
    ) -> Result<V4l2Camera, CaptureError> {
        let lost = |e: io::Error| CaptureError::Lost { device: device.to_path_buf(), why: e.to_string() };
        let dev = Device::with_path(device).map_err(lost)?;
        let mut fmt = dev.format().map_err(lost)?;
        (fmt.width, fmt.height, fmt.fourcc) = (width as u32, height as u32, fourcc(format));
        let got = dev.set_format(&fmt).map_err(lost)?;
        if got.fourcc != fourcc(format) || (got.width as usize, got.height as usize) != (width, height) {
            let offered: Vec<String> =
                dev.enum_formats().map(|fs| fs.iter().map(|f| f.fourcc.to_string()).collect()).unwrap_or_default();
            return Err(CaptureError::Format {
                device: device.to_path_buf(),
                why: format!(
                    "asked for {} {width}×{height}, the driver set {} {}×{} (it offers: {})",
                    fourcc(format),
                    got.fourcc,
                    got.width,
                    got.height,
                    offered.join(", ")
                ),
            });
        }
        // A camera that ignores the rate still works: the newest frame wins.
        let _ = dev.set_params(&Parameters::with_fps(fps));
        let mut stream = Stream::with_buffers(&dev, Type::VideoCapture, 4).map_err(lost)?;
        stream.set_timeout(timeout);
        Ok(V4l2Camera { device: device.to_path_buf(), stream, _dev: dev, width, height, format, timeout, seq: 0 })
    }
}

impl FrameSource for V4l2Camera {
    fn describe(&self) -> String {
        format!("v4l2 {} {}×{} {:?}", self.device.display(), self.width, self.height, self.format)
    }

    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    fn grab(&mut self, out: &mut Frame, now: Duration) -> Result<(), CaptureError> {
        let (buf, meta) = match self.stream.next() {
            Ok(x) => x,
            Err(e) if e.kind() == io::ErrorKind::TimedOut => {
                return Err(CaptureError::Timeout { source_name: "v4l2", timeout_ms: self.timeout.as_millis() as u64 })
            }
            Err(e) => return Err(CaptureError::Lost { device: self.device.clone(), why: e.to_string() }),
        };
        let used = (meta.bytesused as usize).min(buf.len());
        match self.format {
            PixelFormat::Yuyv => yuyv_to_rgb(&buf[..used], self.width, self.height, &mut out.rgb)?,
            PixelFormat::Mjpeg => mjpeg_to_rgb(&buf[..used], self.width, self.height, &mut out.rgb)?,
        }
        (out.width, out.height, out.seq, out.captured_at) = (self.width, self.height, self.seq, now);
        self.seq += 1;
        Ok(())
    }
}
