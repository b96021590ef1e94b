//! Everything a profile names, opened and checked before the arm moves: the bundle and its
//! engine, the camera, the serial link and protocol, the clock, and — for `port = "sim"` —
//! the simulated Dobot on a pseudo-terminal with its world.

use std::sync::Arc;
use std::time::Duration;

use crate::bundle::{BundleError, Manifest, Resize};
use crate::capture::recorded::Recorded;
use crate::capture::{CaptureError, FrameSource};
use crate::clock::{Clock, FastClock, RealClock};
use crate::config::{ClockKind, ConfigError, Profile, ProtocolKind, SourceKind};
use crate::localize::{Kernel, KernelError, Order};
use crate::pipeline::brain::HeadsMismatch;
use crate::pipeline::{EngineBrain, LoopConfig};
use crate::robot::line::LineProtocol;
use crate::robot::motomini::{MotoMini, UdpLink};
use crate::robot::{Arm, ArmDriver, DobotProtocol, Link, Protocol};
use crate::sim::arms::{SimArm, SimPeer};
use crate::sim::camera::{SimCamera, View};
use crate::sim::{layout, SharedWorld, World};
use crate::swap::{admit, SwapError, Want};

/// A profile that cannot be brought up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RigError {
    /// The profile is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The bundle failed to load or verify.
    #[error(transparent)]
    Bundle(#[from] BundleError),
    /// The model was refused (golden parity, non-finite outputs, the camera's frames).
    #[error("model refused before the arm started: {0}")]
    Model(#[from] SwapError),
    /// No localization kernel.
    #[error(transparent)]
    Kernel(#[from] KernelError),
    /// The bundle cannot drive an arm.
    #[error(transparent)]
    Heads(#[from] HeadsMismatch),
    /// The camera cannot be opened.
    #[error(transparent)]
    Capture(#[from] CaptureError),
    /// The serial port (or the controller's UDP socket) cannot be opened.
    #[error("{port}: cannot open the link to the arm: {source}")]
    Serial {
        /// The port.
        port: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The profile and the bundle disagree.
    #[error("{profile}: `{key}` {why}")]
    Mismatch {
        /// The profile.
        profile: std::path::PathBuf,
        /// Key.
        key: &'static str,
        /// What disagrees.
        why: String,
    },
}

/// The parts of a deployment.
pub struct Rig {
    /// Loop settings.
    pub config: LoopConfig,
    /// The clock.
    pub clock: Arc<dyn Clock>,
    /// The camera.
    pub source: Box<dyn FrameSource>,
    /// The model.
    pub brain: EngineBrain,
    /// The arm.
    pub arm: Box<dyn ArmDriver>,
    /// The simulated arm and its world, when `robot.port = "sim"`.
    pub sim: Option<SimRig>,
}

/// A simulated arm, the world it acts on, and the camera's view of it.
pub type SimRig = (SimPeer, SharedWorld, View);

/// The arm a profile names, and the simulated one behind it for `port = "sim"`.
fn open_arm(profile: &Profile, view: View) -> Result<(Box<dyn ArmDriver>, Option<SimRig>), RigError> {
    let timeout = Duration::from_millis(profile.robot.reply_timeout_ms);
    let r = &profile.robot;
    if profile.is_sim() {
        let s = &profile.sim;
        let world = World::new(s.home, layout(s.seed, s.targets, s.distractors, &view)).shared();
        let kind = if r.protocol == ProtocolKind::Hses { SimArm::MotoMini } else { SimArm::Magician };
        let (arm, peer) = kind
            .spawn(world.clone(), Some(profile.limits()), timeout)
            .map_err(|source| RigError::Serial { port: format!("sim ({})", kind.name()), source })?;
        return Ok((arm, Some((peer, world, view))));
    }
    let arm: Box<dyn ArmDriver> = match r.protocol {
        ProtocolKind::Hses => {
            let addr = profile.hses_address().expect("validated");
            let link = UdpLink::connect(addr, timeout)
                .map_err(|source| RigError::Serial { port: addr.to_string(), source })?;
            Box::new(MotoMini::new(link, r.gripper_io.expect("validated")))
        }
        ProtocolKind::Dobot | ProtocolKind::Line => {
            let path = profile.port_path();
            let port = crate::robot::open_serial(&path.to_string_lossy(), r.baud, timeout)
                .map_err(|source| RigError::Serial { port: path.display().to_string(), source })?;
            let protocol: Box<dyn Protocol> = match r.protocol {
                ProtocolKind::Line => Box::new(LineProtocol::default()),
                _ => Box::new(DobotProtocol::default()),
            };
            Box::new(Arm::new(Link::new(Box::new(port), protocol, timeout), r.effector.effector(), r.max_pending))
        }
    };
    Ok((arm, None))
}

impl std::fmt::Debug for Rig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Rig").field("config", &self.config).field("source", &self.source.describe()).finish()
    }
}

impl Rig {
    /// Opens everything `profile` names. `ticks` bounds the run.
    pub fn open(profile: &Profile, ticks: Option<u64>) -> Result<Rig, RigError> {
        let bundle_dir = profile.resolve(&profile.model.bundle);
        let cam = &profile.camera;
        let manifest = Manifest::load(&bundle_dir)?;
        let input = &manifest.input;
        if input.resize == Resize::None && (cam.width, cam.height) != (input.width, input.height) {
            return Err(RigError::Mismatch {
                profile: profile.path.clone(),
                key: "camera.width",
                why: format!(
                    "{}×{}: bundle `{}` takes {}×{} and does not resize",
                    cam.width, cam.height, manifest.name, input.width, input.height
                ),
            });
        }
        // The same checks a hot swap makes (golden parity with every value finite, the
        // camera's frames through the crop and resize rule), before anything moves.
        let order = profile.model.order.as_deref().map(|o| Order::from_name(o).expect("validated"));
        let want = Want::start((cam.width, cam.height), order, profile.model.precision).drawn(profile.model.draw());
        let (_, brain) = admit(&bundle_dir, &want, Kernel::detect()?)?;

        let view = View::default();
        let (arm, sim) = open_arm(profile, view)?;

        let source: Box<dyn FrameSource> = match cam.source {
            SourceKind::Sim => {
                let world = sim.as_ref().map(|(_, w, _)| w.clone()).expect("validated: sim camera needs the sim arm");
                Box::new(SimCamera::new(world, view, cam.width, cam.height))
            }
            SourceKind::Recorded => {
                let dir = profile.resolve(cam.path.as_deref().expect("validated"));
                let rec = Recorded::open(&dir, cam.looped, Some((cam.width, cam.height)))?;
                if rec.size() != (cam.width, cam.height) {
                    return Err(RigError::Mismatch {
                        profile: profile.path.clone(),
                        key: "camera.width",
                        why: format!(
                            "{}×{} but the recording is {}×{}",
                            cam.width,
                            cam.height,
                            rec.size().0,
                            rec.size().1
                        ),
                    });
                }
                Box::new(rec)
            }
            SourceKind::V4l2 => open_v4l2(profile)?,
        };

        let clock: Arc<dyn Clock> = match profile.control.clock {
            ClockKind::Real => Arc::new(RealClock::new()),
            ClockKind::Fast => Arc::new(FastClock::new()),
        };
        let config = LoopConfig::for_profile(profile).ticks(ticks).reconnect(profile.control.reconnect).build();
        Ok(Rig { config, clock, source, brain, arm, sim })
    }
}

#[cfg(all(feature = "v4l2", target_os = "linux"))]
fn open_v4l2(profile: &Profile) -> Result<Box<dyn FrameSource>, RigError> {
    let c = &profile.camera;
    let cam = crate::capture::v4l2::V4l2Camera::open(
        &c.device,
        c.width,
        c.height,
        c.pixel_format(),
        c.fps,
        Duration::from_millis(c.timeout_ms),
    )?;
    Ok(Box::new(cam))
}

#[cfg(not(all(feature = "v4l2", target_os = "linux")))]
fn open_v4l2(profile: &Profile) -> Result<Box<dyn FrameSource>, RigError> {
    Err(RigError::Mismatch {
        profile: profile.path.clone(),
        key: "camera.source",
        why: "is `v4l2`, but this mial was built without V4L2 support; rebuild with `cargo build --release --features v4l2` (needs libclang-dev) or use `sim`/`recorded`".into(),
    })
}
