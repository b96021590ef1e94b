//! Frame sources: V4L2 cameras ([`v4l2`], behind the `v4l2` feature), recorded frames
//! ([`recorded`]), and the simulator's camera (`crate::sim::camera`). Each fills a
//! caller's preallocated [`Frame`]; none allocates per frame once started.

pub mod convert;
pub mod recorded;
#[cfg(all(feature = "v4l2", target_os = "linux"))]
pub mod v4l2;

use std::path::PathBuf;
use std::time::Duration;

pub use convert::ConvertError;

/// Pixel formats mial negotiates with a camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    /// YUV 4:2:2 (`YUYV`).
    Yuyv,
    /// Motion JPEG (`MJPG`).
    Mjpeg,
}

/// One RGB8 frame (HWC) with its capture time on the pipeline's clock.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Pixels, `width · height · 3` bytes.
    pub rgb: Vec<u8>,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Sequence number from the source (counts every frame it produced).
    pub seq: u64,
    /// When it was captured, on the pipeline's clock.
    pub captured_at: Duration,
    /// How long grabbing and converting it took.
    pub capture_time: Duration,
}

impl Frame {
    /// A black frame of `width × height`.
    pub fn new(width: usize, height: usize) -> Frame {
        Frame {
            rgb: vec![0; width * height * 3],
            width,
            height,
            seq: 0,
            captured_at: Duration::ZERO,
            capture_time: Duration::ZERO,
        }
    }
}

/// Why a source produced no frame.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CaptureError {
    /// No frame within the timeout (a stalled camera).
    #[error("{source_name}: no frame within {timeout_ms} ms")]
    Timeout {
        /// The source.
        source_name: &'static str,
        /// The timeout.
        timeout_ms: u64,
    },
    /// The device went away.
    #[error("{device}: camera lost ({why})")]
    Lost {
        /// Device path.
        device: PathBuf,
        /// The OS's reason.
        why: String,
    },
    /// The device cannot deliver a format mial decodes.
    #[error("{device}: {why}")]
    Format {
        /// Device path.
        device: PathBuf,
        /// What was offered and what is needed.
        why: String,
    },
    /// A frame arrived but could not be converted (a garbage frame; the next may be fine).
    #[error(transparent)]
    Convert(#[from] ConvertError),
    /// A recorded file could not be read.
    #[error("{path}: {why}")]
    File {
        /// The file or directory.
        path: PathBuf,
        /// What went wrong.
        why: String,
    },
    /// A source played once has no more frames.
    #[error("end of recording")]
    End,
}

impl CaptureError {
    /// Whether the next grab may succeed (the loop holds and retries) or the source is gone.
    pub fn is_transient(&self) -> bool {
        matches!(self, CaptureError::Timeout { .. } | CaptureError::Convert(_))
    }
}

/// Something that produces camera frames.
pub trait FrameSource: Send {
    /// A one-line description for logs (`v4l2 /dev/video0 640×480 MJPEG`).
    fn describe(&self) -> String;
    /// The size of every frame it produces.
    fn size(&self) -> (usize, usize);
    /// Blocks until the next frame and writes it into `out` (sized by [`FrameSource::size`]).
    /// `now` is the pipeline clock's time, stamped on the frame.
    fn grab(&mut self, out: &mut Frame, now: Duration) -> Result<(), CaptureError>;
    /// Whether frames arrive on their own (a camera: drain it, newest wins) or are made on
    /// request (recordings, the simulator: grab one when the model wants one).
    fn is_live(&self) -> bool {
        true
    }
}
