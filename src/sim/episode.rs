//! One task episode through the whole runtime: the task's layout on the simulated table,
//! its camera, the Dobot protocol over a pseudo-terminal to the simulated arm, the 5 Hz
//! loop and its safety limits. `mial record` plugs in the expert (or the keyboard),
//! `mial eval rollout` a bundle; both see the same loop a deployed arm runs.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crate::capture::Frame;
use crate::clock::Clock;
use crate::config::Profile;
use crate::engine::{StepError, Timings};
use crate::localize::Order;
use crate::pipeline::{self, Brain, Decision, LoopConfig, Stats};
use crate::robot::Gripper;
use crate::sim::arms::{SimArm, SimPeer};
use crate::sim::camera::SimCamera;
use crate::sim::task::{target_index, Raster, Task, HOME, TASK_VIEW};
use crate::sim::{Object, SharedWorld, World};

/// Why an episode could not run (its outcome, failed or not, is an [`EpisodeOutcome`]).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EpisodeError {
    /// The simulated arm could not be started (no pseudo-terminal, no UDP socket).
    #[error("cannot start the simulated {arm}: {source}")]
    Arm {
        /// Which arm.
        arm: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// The simulated arm's thread failed.
    #[error("the simulated arm failed: {0}")]
    Peer(std::io::Error),
}

/// What one episode is.
#[derive(Debug, Clone)]
pub struct EpisodeSpec {
    /// The task.
    pub task: Task,
    /// Layout seed.
    pub seed: u64,
    /// Camera size (the bundle's input).
    pub camera: (usize, usize),
    /// Feature grid the preference order is defined on (rows, columns).
    pub grid: (usize, usize),
    /// The preference order naming the target.
    pub order: Order,
    /// Ticks before the episode counts as failed (usually [`Task::max_ticks`]).
    pub max_ticks: u64,
    /// The simulated arm (default: the Magician).
    pub arm: SimArm,
    /// Where the loop's counters go after each tick (a Rerun recording), if anywhere.
    pub counts: Option<crate::pipeline::watch::CountTap>,
}

impl EpisodeSpec {
    /// Episode `seed` of `task` for a camera of `camera` pixels over a `grid` feature map,
    /// the target named by raster order.
    pub fn new(task: Task, seed: u64, camera: (usize, usize), grid: (usize, usize)) -> EpisodeSpec {
        EpisodeSpec {
            task,
            seed,
            camera,
            grid,
            order: Order::Raster,
            max_ticks: task.max_ticks(),
            arm: SimArm::Magician,
            counts: None,
        }
    }

    /// The camera image and grid that name the target.
    pub fn raster(&self) -> Raster {
        Raster { camera: self.camera, grid: self.grid }
    }
}

/// How it went.
#[derive(Debug, Clone, serde::Serialize)]
pub struct EpisodeOutcome {
    /// Layout seed.
    pub seed: u64,
    /// Whether the task was done before the tick limit.
    pub success: bool,
    /// Ticks run.
    pub ticks: u64,
    /// Commands sent.
    pub commands: u64,
    /// Deadline misses.
    pub misses: u64,
    /// Moves the simulated arm saw leave the workspace box (must be 0).
    pub outside_box: u64,
    /// Index of the target (the instance the order names) among the objects.
    pub target: usize,
    /// Index of the instance the arm went for (see [`Task::engaged`]); None when it moved
    /// nothing and never closed the gripper or came down to push.
    pub engaged: Option<usize>,
    /// Other instances of the target's kind within one feature-map row of it
    /// ([`crate::sim::task::rivals_within_a_row`]).
    pub rivals_within_a_row: usize,
    /// How far from done it ended, mm (see [`Task::shortfall_mm`]).
    pub shortfall_mm: f32,
    /// Why the loop ended early, if it did (an alarm, a lost link).
    pub error: Option<String>,
    /// Median model time per tick, ms.
    pub median_vision_ms: f64,
    /// The objects as the episode started, in the order `target` and `engaged` index: what
    /// a failure can be read against (which instance lay where, and in which feature cell).
    pub layout: Vec<Object>,
}

/// The layout and target of `spec`.
pub fn setup(spec: &EpisodeSpec) -> (Vec<Object>, usize) {
    let objects = spec.task.layout(spec.seed, spec.raster(), spec.order);
    let target = target_index(&objects, spec.raster(), spec.order);
    (objects, target)
}

/// Runs one episode: `brain(world, target)` makes the model for it. Ends at success, at the
/// task's tick limit, or when `interrupt` is set.
pub fn run(
    profile: &Profile,
    spec: &EpisodeSpec,
    clock: Arc<dyn Clock>,
    brain: impl FnOnce(SharedWorld, usize) -> Box<dyn Brain>,
    interrupt: &AtomicBool,
) -> Result<EpisodeOutcome, EpisodeError> {
    let (objects, target) = setup(spec);
    let world = World::new(HOME, objects.clone()).shared();
    let step_mm = profile.safety.step_mm;
    let limits = spec.task.limits(step_mm);
    let timeout = Duration::from_millis(profile.robot.reply_timeout_ms);
    let (mut arm, peer) = spec
        .arm
        .spawn(world.clone(), Some(limits), timeout)
        .map_err(|source| EpisodeError::Arm { arm: spec.arm.name(), source })?;
    if let SimPeer::MotoMini(p) = &peer {
        // The fast clock skips idle time; the simulated motion keeps up (see yrc_peer).
        p.controller().lock().expect("controller lock").time_scale = f32::INFINITY;
    }
    let config = LoopConfig {
        limits,
        ..LoopConfig::for_profile(profile).on_stop(Some(Gripper::Open)).ticks(Some(spec.max_ticks)).build()
    };
    let camera = SimCamera::new(world.clone(), TASK_VIEW, spec.camera.0, spec.camera.1);
    let stop = AtomicBool::new(false);
    let mut success = false;
    let mut first_engaged = None;
    let mut status = |s: &Stats| {
        if let Some(tap) = &spec.counts {
            tap.counts(&s.counters);
        }
        let w = world.lock().expect("world lock");
        if first_engaged.is_none() && spec.task.engaging(&w, step_mm) {
            first_engaged = Some(w.tip);
        }
        if spec.task.succeeded(&w, &objects, target) {
            success = true;
            stop.store(true, Ordering::Release);
        }
        if interrupt.load(Ordering::Acquire) {
            stop.store(true, Ordering::Release);
        }
    };
    let model = brain(world.clone(), target);
    let (stats, result) = pipeline::run(
        &config,
        clock,
        Box::new(camera),
        model,
        crossbeam_channel::never(),
        &mut *arm,
        &stop,
        &mut status,
    );
    let peer_stats = peer.stop().map_err(EpisodeError::Peer)?;
    let w = world.lock().expect("world lock");
    Ok(EpisodeOutcome {
        seed: spec.seed,
        success,
        ticks: stats.counters.ticks,
        commands: stats.counters.commands,
        misses: stats.counters.misses,
        outside_box: peer_stats.outside_box,
        target,
        engaged: spec.task.engaged(&w, &objects, first_engaged),
        rivals_within_a_row: crate::sim::task::rivals_within_a_row(&objects, target, spec.raster()),
        shortfall_mm: spec.task.shortfall_mm(&w, &objects, target),
        error: result.err().map(|e| e.to_string()),
        median_vision_ms: stats.histogram(pipeline::Stage::Vision).quantile(0.5).as_secs_f64() * 1e3,
        layout: objects,
    })
}

/// The scripted expert: acts on the simulator's true state (what a human demonstrator sees).
#[derive(Debug)]
pub struct ExpertBrain {
    /// The task.
    pub task: Task,
    /// The world it looks at.
    pub world: SharedWorld,
    /// Index of the target.
    pub target: usize,
    /// Step per action unit, mm.
    pub step_mm: [f32; 3],
    /// Reach: how close on both table axes the tip starts down, mm ([`Task::expert`]).
    pub descend_within_mm: f32,
}

impl Brain for ExpertBrain {
    fn decide(&mut self, _frame: &Frame, _state: &[f32]) -> Result<Decision, StepError> {
        let w = self.world.lock().expect("world lock");
        let (steps, gripper) = self.task.expert(&w, self.target, self.step_mm, self.descend_within_mm);
        let o = w.objects[self.target];
        let (u, v) = TASK_VIEW.to_pixel(o.x, o.y, 1, 1);
        Ok(Decision { steps, gripper, f: [u, v], timings: Timings::default() })
    }
}
