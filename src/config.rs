//! Deployment profiles (`firmware-config/*.toml`): which arm and how to talk to it, which
//! camera, which bundle, the control rate, and the safety box. Validated once at start;
//! every error names the file, the key, and what is allowed.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::capture::PixelFormat;
use crate::robot::arm::Effector;
use crate::robot::Gripper;
use crate::safety::{Envelope, Limits, MAX_CUSTOM_REACH_MM, MAX_STEP_MM};

/// A profile that cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The profile.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not TOML, an unknown key, a missing key, or a value of the wrong type or variant
    /// (the message names the key and the allowed values).
    #[error("{path}: {message}")]
    Parse {
        /// The profile.
        path: PathBuf,
        /// toml's message, with line, column and key.
        message: String,
    },
    /// A value that parses but cannot be used.
    #[error("{path}: `{key}` {why}")]
    Invalid {
        /// The profile.
        path: PathBuf,
        /// Dotted key.
        key: &'static str,
        /// What is wrong and what is allowed.
        why: String,
    },
}

/// How mial talks to the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProtocolKind {
    /// The Dobot Magician's binary protocol.
    Dobot,
    /// The documented line protocol (a microcontroller bridge).
    Line,
    /// Yaskawa's High-Speed Ethernet Server (UDP), for the MotoMini's YRC1000micro.
    Hses,
}

/// Which arm is at the far end, for the reach its workspace box must stay inside.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ArmKind {
    /// Dobot Magician (320 mm reach).
    Magician,
    /// Yaskawa MotoMini (350 mm reach).
    Motomini,
    /// Another arm: its reach is given in `[robot.reach]`.
    Custom,
}

/// `[robot.reach]`: the envelope of a `custom` arm.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReachConfig {
    /// Largest horizontal distance of the tip from the base axis, mm.
    pub radius_mm: f32,
    /// Lowest tip height, mm.
    pub z_min_mm: f32,
    /// Highest tip height, mm.
    pub z_max_mm: f32,
}

/// What the gripper does when the loop stops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OnStop {
    /// Open it (drop what is held).
    Open,
    /// Close it (keep holding).
    Closed,
    /// Leave it as it is.
    Keep,
}

impl OnStop {
    /// The gripper command to send on stop, if any.
    pub fn gripper(self) -> Option<Gripper> {
        match self {
            OnStop::Open => Some(Gripper::Open),
            OnStop::Closed => Some(Gripper::Closed),
            OnStop::Keep => None,
        }
    }
}

/// `[robot]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// `dobot` or `line`.
    pub protocol: ProtocolKind,
    /// `magician`, `motomini` or `custom`; default magician with the Dobot protocol,
    /// required with the line protocol (mial cannot guess what is behind a bridge).
    pub arm: Option<ArmKind>,
    /// The envelope of a `custom` arm (required then, refused otherwise).
    pub reach: Option<ReachConfig>,
    /// Serial device, or `sim` for the simulated Dobot on a pseudo-terminal.
    pub port: String,
    /// Baud rate (8N1); default 115200.
    #[serde(default = "default_baud")]
    pub baud: u32,
    /// Longest wait for one reply, ms; default 50.
    #[serde(default = "default_reply_timeout")]
    pub reply_timeout_ms: u64,
    /// `suction` or `gripper`; default suction.
    #[serde(default = "default_effector")]
    pub effector: EffectorKind,
    /// Queued commands allowed to wait on the arm; default 1.
    #[serde(default = "default_max_pending")]
    pub max_pending: u64,
    /// Gripper on exit, error or Ctrl-C: `open`, `closed` or `keep`; default open.
    #[serde(default = "default_on_stop")]
    pub on_stop: OnStop,
    /// HSES only: the controller I/O group the gripper (or suction valve) is wired to,
    /// written 1 for closed and 0 for open. Required with `protocol = "hses"` on a real arm.
    pub gripper_io: Option<u16>,
}

/// End effector (serde form).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EffectorKind {
    /// Suction cup.
    Suction,
    /// Gripper.
    Gripper,
}

impl EffectorKind {
    /// As the arm driver's type.
    pub fn effector(self) -> Effector {
        match self {
            EffectorKind::Suction => Effector::Suction,
            EffectorKind::Gripper => Effector::Gripper,
        }
    }
}

/// Camera source kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SourceKind {
    /// The simulator's camera.
    Sim,
    /// A V4L2 device.
    V4l2,
    /// A directory of frames.
    Recorded,
}

/// Pixel format (serde form).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FormatKind {
    /// YUYV 4:2:2.
    Yuyv,
    /// MJPEG.
    Mjpeg,
}

/// `[camera]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// `sim`, `v4l2` or `recorded`.
    pub source: SourceKind,
    /// Frame width.
    pub width: usize,
    /// Frame height.
    pub height: usize,
    /// V4L2 device; default /dev/video0.
    #[serde(default = "default_device")]
    pub device: PathBuf,
    /// V4L2 pixel format; default mjpeg.
    #[serde(default = "default_format")]
    pub format: FormatKind,
    /// Frames per second asked of the camera; default 30.
    #[serde(default = "default_fps")]
    pub fps: u32,
    /// Longest wait for a frame, ms; default 500.
    #[serde(default = "default_frame_timeout")]
    pub timeout_ms: u64,
    /// Directory of recorded frames (relative to the profile).
    pub path: Option<PathBuf>,
    /// Loop the recording; default true.
    #[serde(default = "yes", rename = "loop")]
    pub looped: bool,
}

impl CameraConfig {
    /// The pixel format as the capture layer's type.
    pub fn pixel_format(&self) -> PixelFormat {
        match self.format {
            FormatKind::Yuyv => PixelFormat::Yuyv,
            FormatKind::Mjpeg => PixelFormat::Mjpeg,
        }
    }
}

/// `[model]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Bundle directory (relative to the profile).
    pub bundle: PathBuf,
    /// Preference order override: `raster`, `column-major`, `reverse-raster`.
    pub order: Option<String>,
    /// Factor from the arm's millimetres to the bundle's state units; default 0.1 (cm).
    #[serde(default = "default_state_scale")]
    pub state_scale: f32,
    /// Which vision graph runs: `f32` (default, `vision.onnx`) or `int8` (the bundle's
    /// `[int8]` graph, refused at start-up if the bundle has none; docs/bundles.md "int8").
    #[serde(default)]
    pub precision: crate::bundle::Precision,
    /// Draw each action from softmax(logits / T) instead of taking the most probable one;
    /// default: the most probable (greedy). A greedy policy can lock into a cycle of 2-3
    /// ticks where its own arm moves f; a draw breaks it (docs/experiments/table2.md).
    pub temperature: Option<f32>,
    /// Seed of the draw's generator (with `temperature`); default 0. A swapped-in model
    /// starts its own generator from the same seed.
    #[serde(default)]
    pub sample_seed: u64,
}

impl ModelConfig {
    /// The sampling rule of `temperature` and `sample_seed`; `None`: greedy.
    pub fn draw(&self) -> Option<Draw> {
        self.temperature.map(|t| Draw::new(t, self.sample_seed).expect("validated: model.temperature"))
    }
}

/// A sampling rule as configured (`--temperature`, `model.temperature`): plain data, so it
/// travels with an admission and a hot swap, each model starting its own generator from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Draw {
    // Private: only [`Draw::new`] makes one, so a temperature is always positive and finite.
    temperature: f32,
    seed: u64,
}

impl Draw {
    /// A draw at `temperature`, or why not: it must be a positive, finite number.
    pub fn new(temperature: f32, seed: u64) -> Result<Draw, String> {
        if temperature > 0.0 && temperature.is_finite() {
            Ok(Draw { temperature, seed })
        } else {
            Err(format!("is {temperature}; must be a positive number (a draw from softmax(logits / T))"))
        }
    }

    /// The temperature (positive, finite).
    pub fn temperature(self) -> f32 {
        self.temperature
    }

    /// The generator's seed.
    pub fn seed(self) -> u64 {
        self.seed
    }

    /// A fresh generator for one model.
    #[cfg(feature = "inference")]
    pub fn sampling(self) -> crate::policy::Sampling {
        crate::policy::Sampling::temperature(self.temperature, self.seed)
    }
}

/// Clock kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClockKind {
    /// Wall time: ticks are slept to.
    Real,
    /// Idle waits skipped (simulation only): faster than real time, same deadlines.
    Fast,
}

/// `[control]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    /// Ticks per second; default 5.
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// `real` or `fast`; default real.
    #[serde(default = "default_clock")]
    pub clock: ClockKind,
    /// A command must be ready this long before the next tick to be sent, ms; default 10.
    #[serde(default = "default_margin")]
    pub write_margin_ms: u64,
    /// Inference errors in a row before the loop stops the arm; default 5.
    #[serde(default = "default_max_errors")]
    pub max_consecutive_errors: u32,
    /// On a serial link fault, stop the arm, hold and reconnect instead of exiting; default false.
    #[serde(default)]
    pub reconnect: bool,
    /// SCHED_FIFO priorities and cores for the pipeline's threads (docs/arm.md); default false.
    #[serde(default)]
    pub realtime: bool,
}

/// `[safety]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// Lower corner of the workspace box, mm.
    pub workspace_min: [f32; 3],
    /// Upper corner, mm.
    pub workspace_max: [f32; 3],
    /// Step per action unit on x, y, z, mm.
    pub step_mm: [f32; 3],
}

/// `[sim]`: the simulated arm's scene.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Layout seed; default 1.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Instances of the object of interest; default 2.
    #[serde(default = "default_targets")]
    pub targets: usize,
    /// Distractors; default 2.
    #[serde(default = "default_distractors")]
    pub distractors: usize,
    /// Where the tip starts, mm; default (220, 0, 60).
    #[serde(default = "default_home")]
    pub home: [f32; 3],
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig { seed: 1, targets: 2, distractors: 2, home: default_home() }
    }
}

/// A whole profile.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// `[robot]`.
    pub robot: RobotConfig,
    /// `[camera]`.
    pub camera: CameraConfig,
    /// `[model]`.
    pub model: ModelConfig,
    /// `[control]`.
    #[serde(default = "default_control")]
    pub control: ControlConfig,
    /// `[safety]`.
    pub safety: SafetyConfig,
    /// `[sim]`.
    #[serde(default)]
    pub sim: SimConfig,
    /// Where it was read from (paths in it are relative to its directory).
    #[serde(skip)]
    pub path: PathBuf,
}

fn default_baud() -> u32 {
    115_200
}
fn default_reply_timeout() -> u64 {
    50
}
fn default_effector() -> EffectorKind {
    EffectorKind::Suction
}
fn default_max_pending() -> u64 {
    1
}
fn default_on_stop() -> OnStop {
    OnStop::Open
}
fn default_device() -> PathBuf {
    PathBuf::from("/dev/video0")
}
fn default_format() -> FormatKind {
    FormatKind::Mjpeg
}
fn default_fps() -> u32 {
    30
}
fn default_frame_timeout() -> u64 {
    500
}
fn yes() -> bool {
    true
}
fn default_state_scale() -> f32 {
    0.1
}
fn default_rate() -> f64 {
    5.0
}
fn default_clock() -> ClockKind {
    ClockKind::Real
}
fn default_margin() -> u64 {
    10
}
fn default_max_errors() -> u32 {
    5
}
fn default_control() -> ControlConfig {
    ControlConfig {
        rate_hz: default_rate(),
        clock: default_clock(),
        write_margin_ms: default_margin(),
        max_consecutive_errors: default_max_errors(),
        reconnect: false,
        realtime: false,
    }
}
fn default_seed() -> u64 {
    1
}
fn default_targets() -> usize {
    2
}
fn default_distractors() -> usize {
    2
}
fn default_home() -> [f32; 3] {
    [220.0, 0.0, 60.0]
}

/// Smallest `model.state_scale` (mm → m is 0.001).
pub const STATE_SCALE_MIN: f32 = 1e-6;
/// Largest `model.state_scale`.
pub const STATE_SCALE_MAX: f32 = 1e3;
/// Slowest baud rate accepted.
pub const BAUD_MIN: u32 = 1200;
/// Fastest baud rate accepted (USB-serial bridges top out around here).
pub const BAUD_MAX: u32 = 4_000_000;
/// Most queued motions allowed to wait on the arm.
pub const MAX_PENDING: u64 = 16;

/// The simulated port's name in `robot.port`.
pub const SIM_PORT: &str = "sim";

impl Profile {
    /// Reads and validates a profile file.
    pub fn load(path: &Path) -> Result<Profile, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io { path: path.into(), source })?;
        Profile::parse(&text, path)
    }

    /// Parses and validates profile text; relative paths resolve against `path`'s directory.
    pub fn parse(text: &str, path: &Path) -> Result<Profile, ConfigError> {
        let mut p: Profile =
            toml::from_str(text).map_err(|e| ConfigError::Parse { path: path.into(), message: e.to_string() })?;
        p.path = path.to_path_buf();
        p.validate()?;
        Ok(p)
    }

    /// The arm's reach envelope (after [`Profile::validate`]: the arm kind is known).
    pub fn envelope(&self) -> Envelope {
        match (self.robot.arm, self.robot.reach) {
            (Some(ArmKind::Motomini), _) => Envelope::MOTOMINI,
            (None, _) if self.robot.protocol == ProtocolKind::Hses => Envelope::MOTOMINI,
            (Some(ArmKind::Custom), Some(r)) => {
                Envelope { radius_mm: r.radius_mm, z_min_mm: r.z_min_mm, z_max_mm: r.z_max_mm }
            }
            _ => Envelope::MAGICIAN,
        }
    }

    /// The serial device: `robot.port` resolved against the profile's directory when it is a
    /// relative path (as every path in a profile is).
    pub fn port_path(&self) -> PathBuf {
        self.resolve(Path::new(&self.robot.port))
    }

    /// Resolves a path from the profile against the profile's directory.
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            return p.to_path_buf();
        }
        self.path.parent().unwrap_or(Path::new(".")).join(p)
    }

    /// Whether the arm is the simulated one.
    pub fn is_sim(&self) -> bool {
        self.robot.port == SIM_PORT
    }

    /// The safety limits.
    pub fn limits(&self) -> Limits {
        Limits {
            min: self.safety.workspace_min,
            max: self.safety.workspace_max,
            step_mm: self.safety.step_mm,
            reach_mm: self.envelope().radius_mm,
        }
    }

    fn invalid(&self, key: &'static str, why: impl Into<String>) -> ConfigError {
        ConfigError::Invalid { path: self.path.clone(), key, why: why.into() }
    }

    /// Checks every value (done by [`Profile::parse`]; again after changing a field).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let c = &self.control;
        if !(c.rate_hz.is_finite() && c.rate_hz > 0.0 && c.rate_hz <= 1000.0) {
            return Err(self.invalid("control.rate_hz", format!("is {}; allowed: 0 < rate ≤ 1000", c.rate_hz)));
        }
        let period_ms = 1000.0 / c.rate_hz;
        if c.write_margin_ms as f64 >= period_ms {
            return Err(self.invalid(
                "control.write_margin_ms",
                format!("is {} ms, which leaves no time in a {period_ms:.1} ms tick", c.write_margin_ms),
            ));
        }
        if c.clock == ClockKind::Fast && !(self.is_sim() && self.camera.source != SourceKind::V4l2) {
            return Err(self.invalid(
                "control.clock",
                "is `fast`, which only a simulated arm with a simulated or recorded camera may use; allowed: real",
            ));
        }
        if self.robot.port.is_empty() {
            return Err(self.invalid("robot.port", "is empty; allowed: a serial device path or `sim`"));
        }
        if self.is_sim() && self.robot.protocol == ProtocolKind::Line {
            return Err(self.invalid(
                "robot.protocol",
                "must be `dobot` (the simulated Magician) or `hses` (the simulated MotoMini) with port = \"sim\"",
            ));
        }
        if self.robot.reply_timeout_ms == 0 || self.robot.reply_timeout_ms as f64 >= period_ms {
            return Err(self.invalid(
                "robot.reply_timeout_ms",
                format!("is {}; allowed: 1 ≤ timeout < the tick ({period_ms:.1} ms)", self.robot.reply_timeout_ms),
            ));
        }
        self.validate_robot()?;
        self.validate_safety()?;
        if self.is_sim() && !self.limits().contains(self.sim.home) {
            return Err(self.invalid("sim.home", "is outside the safety workspace box"));
        }
        let cam = &self.camera;
        if cam.width == 0 || cam.height == 0 || cam.width > 4096 || cam.height > 4096 {
            return Err(self.invalid("camera.width", format!("{}×{}; allowed: 1..=4096 each", cam.width, cam.height)));
        }
        if cam.source == SourceKind::Recorded && cam.path.is_none() {
            return Err(self.invalid("camera.path", "is required when camera.source = \"recorded\""));
        }
        if cam.source == SourceKind::Sim && !self.is_sim() {
            return Err(self.invalid(
                "camera.source",
                "is `sim` but robot.port is a real port; the simulated camera needs the simulated arm",
            ));
        }
        let scale = self.model.state_scale;
        if !(scale.is_finite() && (STATE_SCALE_MIN..=STATE_SCALE_MAX).contains(&scale)) {
            return Err(self.invalid(
                "model.state_scale",
                format!("is {scale}; allowed: {STATE_SCALE_MIN} to {STATE_SCALE_MAX} (mm to the bundle's state units)"),
            ));
        }
        if !(1..=240).contains(&cam.fps) {
            return Err(self.invalid("camera.fps", format!("is {}; allowed: 1 to 240", cam.fps)));
        }
        if !(1..=10_000).contains(&cam.timeout_ms) {
            return Err(self.invalid("camera.timeout_ms", format!("is {}; allowed: 1 to 10000", cam.timeout_ms)));
        }
        if !(1..=10_000).contains(&c.max_consecutive_errors) {
            return Err(self.invalid(
                "control.max_consecutive_errors",
                format!("is {}; allowed: 1 to 10000", c.max_consecutive_errors),
            ));
        }
        if let Some(o) = &self.model.order {
            if crate::localize::Order::from_name(o).is_none() {
                return Err(
                    self.invalid("model.order", format!("is `{o}`; allowed: raster, column-major, reverse-raster"))
                );
            }
        }
        if let Some(t) = self.model.temperature {
            Draw::new(t, self.model.sample_seed).map_err(|why| self.invalid("model.temperature", why))?;
        }
        if self.sim.home.iter().any(|v| !v.is_finite()) {
            return Err(self.invalid("sim.home", "must be finite"));
        }
        if self.sim.targets == 0 || self.sim.targets + self.sim.distractors > 8 {
            return Err(self.invalid("sim.targets", "allowed: at least one target, at most 8 objects in all"));
        }
        Ok(())
    }

    fn validate_robot(&self) -> Result<(), ConfigError> {
        let r = &self.robot;
        if !(BAUD_MIN..=BAUD_MAX).contains(&r.baud) {
            return Err(self.invalid("robot.baud", format!("is {}; allowed: {BAUD_MIN} to {BAUD_MAX}", r.baud)));
        }
        if !(1..=MAX_PENDING).contains(&r.max_pending) {
            return Err(self.invalid("robot.max_pending", format!("is {}; allowed: 1 to {MAX_PENDING}", r.max_pending)));
        }
        if r.protocol == ProtocolKind::Hses {
            self.validate_hses()?;
        }
        match (r.protocol, r.arm) {
            (ProtocolKind::Hses, Some(a)) if a != ArmKind::Motomini => {
                return Err(self.invalid("robot.arm", "must be `motomini` with protocol = \"hses\""))
            }
            (ProtocolKind::Line, None) => {
                return Err(self.invalid(
                    "robot.arm",
                    "is required with protocol = \"line\"; allowed: magician, motomini, custom (with [robot.reach])",
                ))
            }
            (ProtocolKind::Dobot, Some(a)) if a != ArmKind::Magician => {
                return Err(self.invalid("robot.arm", "must be `magician` with protocol = \"dobot\""))
            }
            _ => {}
        }
        match (r.arm, r.reach) {
            (Some(ArmKind::Custom), None) => {
                return Err(
                    self.invalid("robot.reach", "is required with arm = \"custom\": radius_mm, z_min_mm, z_max_mm")
                )
            }
            (Some(ArmKind::Custom), Some(reach)) => {
                let ok = |v: f32| v.is_finite() && v.abs() <= MAX_CUSTOM_REACH_MM;
                if !(ok(reach.radius_mm) && reach.radius_mm > 0.0 && ok(reach.z_min_mm) && ok(reach.z_max_mm))
                    || reach.z_min_mm >= reach.z_max_mm
                {
                    return Err(self.invalid(
                        "robot.reach",
                        format!("needs 0 < radius_mm and z_min_mm < z_max_mm, each at most {MAX_CUSTOM_REACH_MM} mm"),
                    ));
                }
            }
            (_, Some(_)) => {
                return Err(self.invalid("robot.reach", "is only for arm = \"custom\"; the other arms know their reach"))
            }
            _ => {}
        }
        Ok(())
    }

    fn validate_hses(&self) -> Result<(), ConfigError> {
        let r = &self.robot;
        if r.max_pending != 1 {
            return Err(self.invalid(
                "robot.max_pending",
                "must be 1 with protocol = \"hses\": the controller runs one move at a time",
            ));
        }
        if !self.is_sim() {
            if self.hses_address().is_none() {
                return Err(self.invalid(
                    "robot.port",
                    format!("is `{}`; with protocol = \"hses\" it is the controller's IP address, optionally with :port (10040)", r.port),
                ));
            }
            if r.gripper_io.is_none() {
                return Err(self.invalid(
                    "robot.gripper_io",
                    "is required with protocol = \"hses\": the I/O group wired to the gripper",
                ));
            }
        }
        Ok(())
    }

    /// The controller's UDP address (`robot.port` with protocol = "hses"; port 10040 unless given).
    pub fn hses_address(&self) -> Option<std::net::SocketAddr> {
        let p = &self.robot.port;
        p.parse().ok().or_else(|| {
            p.parse::<std::net::IpAddr>().ok().map(|ip| std::net::SocketAddr::new(ip, crate::robot::hses::PORT))
        })
    }

    fn validate_safety(&self) -> Result<(), ConfigError> {
        let s = &self.safety;
        for k in 0..3 {
            let (lo, hi, step) = (s.workspace_min[k], s.workspace_max[k], s.step_mm[k]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(
                    self.invalid("safety.workspace_min", format!("axis {k}: need finite min < max, got {lo} and {hi}"))
                );
            }
            if !(step.is_finite() && step > 0.0 && step <= MAX_STEP_MM && step <= hi - lo) {
                return Err(self.invalid(
                    "safety.step_mm",
                    format!("axis {k}: {step}; allowed: 0 < step ≤ {MAX_STEP_MM} mm and ≤ the box's side"),
                ));
            }
        }
        if let Some(why) = self.envelope().excludes(s.workspace_min, s.workspace_max) {
            return Err(self.invalid("safety.workspace_max", format!("leaves the arm's reach: {why}")));
        }
        Ok(())
    }
}
