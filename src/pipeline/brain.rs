//! What the pipeline asks of the model: a frame and the robot state in, three motion steps
//! and a gripper state out. [`EngineBrain`] is the real one (the bundle through tract and
//! the SIMD localizer); tests plug in scripted ones.

use std::time::Duration;

use crate::capture::Frame;
use crate::engine::{Engine, StepError, Timings};
use crate::robot::Gripper;

/// One decision of the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// dx, dy, dz in {−1, 0, +1}.
    pub steps: [i32; 3],
    /// Gripper state asked for.
    pub gripper: Gripper,
    /// The keypoint f (unit image coordinates).
    pub f: [f32; 2],
    /// Stage timings.
    pub timings: Timings,
}

/// The model stage of the pipeline.
pub trait Brain: Send {
    /// Decides on one frame; `state` is in the bundle's layout and units.
    fn decide(&mut self, frame: &Frame, state: &[f32]) -> Result<Decision, StepError>;

    /// The engine behind the last decision, for observers (g, ĝ, logits); `None` for models
    /// that are not a bundle (scripted, teleoperated).
    fn engine(&mut self) -> Option<&mut crate::engine::Engine> {
        None
    }
}

/// One model shared by runs that follow each other (episodes, soak segments): the bundle is
/// opened, checked and optimised once. Each run locks it per frame; runs never overlap, so
/// the lock is never contended.
#[derive(Clone)]
pub struct SharedBrain(pub std::sync::Arc<std::sync::Mutex<dyn Brain>>);

impl SharedBrain {
    /// Shares `brain`.
    pub fn new(brain: impl Brain + 'static) -> SharedBrain {
        SharedBrain(std::sync::Arc::new(std::sync::Mutex::new(brain)))
    }
}

impl Brain for SharedBrain {
    fn decide(&mut self, frame: &Frame, state: &[f32]) -> Result<Decision, StepError> {
        // A panic in an earlier run poisoned the lock; the model itself is still whole.
        let mut brain = self.0.lock().unwrap_or_else(|p| p.into_inner());
        brain.decide(frame, state)
    }
}

/// A bundle whose heads are not the four the pipeline drives.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("bundle `{bundle}` has action heads [{heads}]; the arm pipeline needs dx, dy, dz and gripper")]
pub struct HeadsMismatch {
    /// Bundle name.
    pub bundle: String,
    /// Its heads.
    pub heads: String,
}

/// The real model path.
#[derive(Debug)]
pub struct EngineBrain {
    engine: Engine,
    /// Index of dx, dy, dz and gripper among the heads.
    index: [usize; 4],
}

impl EngineBrain {
    /// Wraps an engine whose bundle has heads named dx, dy, dz and gripper (any order).
    pub fn new(engine: Engine) -> Result<EngineBrain, HeadsMismatch> {
        let heads = &engine.manifest().heads;
        let find = |name: &str| heads.iter().position(|h| h.name == name);
        match (find("dx"), find("dy"), find("dz"), find("gripper")) {
            (Some(a), Some(b), Some(c), Some(d)) => Ok(EngineBrain { engine, index: [a, b, c, d] }),
            _ => Err(HeadsMismatch {
                bundle: engine.manifest().name.clone(),
                heads: heads.iter().map(|h| h.name.as_str()).collect::<Vec<_>>().join(", "),
            }),
        }
    }

    /// The engine.
    pub fn engine_mut(&mut self) -> &mut Engine {
        &mut self.engine
    }
}

impl Brain for EngineBrain {
    fn decide(&mut self, frame: &Frame, state: &[f32]) -> Result<Decision, StepError> {
        let out = self.engine.step(&frame.rgb, frame.width, frame.height, state)?;
        let value = |i: usize| out.actions[self.index[i]].value;
        Ok(Decision {
            steps: [value(0), value(1), value(2)],
            gripper: Gripper::from_action(value(3)),
            f: out.f,
            timings: out.timings,
        })
    }

    fn engine(&mut self) -> Option<&mut crate::engine::Engine> {
        Some(self.engine_mut())
    }
}

/// A brain that always answers the same after a fixed compute time on a clock; for tests
/// and for benches of everything but the model.
#[derive(Debug)]
pub struct ScriptedBrain<F: FnMut(u64, &[f32]) -> (Duration, [i32; 3], Gripper) + Send> {
    calls: u64,
    script: F,
    clock: std::sync::Arc<crate::clock::MockClock>,
}

impl<F: FnMut(u64, &[f32]) -> (Duration, [i32; 3], Gripper) + Send> ScriptedBrain<F> {
    /// `script(call, state)` gives the compute time (advanced on `clock`) and the decision.
    pub fn new(clock: std::sync::Arc<crate::clock::MockClock>, script: F) -> Self {
        ScriptedBrain { calls: 0, script, clock }
    }
}

impl<F: FnMut(u64, &[f32]) -> (Duration, [i32; 3], Gripper) + Send> Brain for ScriptedBrain<F> {
    fn decide(&mut self, _frame: &Frame, state: &[f32]) -> Result<Decision, StepError> {
        let (took, steps, gripper) = (self.script)(self.calls, state);
        self.calls += 1;
        self.clock.advance(took);
        Ok(Decision { steps, gripper, f: [0.5, 0.5], timings: Timings { vision: took, ..Timings::default() } })
    }
}
