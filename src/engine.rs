//! One frame through the whole model path: preprocess → vision (tract) → SIMD localizer
//! → autoregressive policy (tract), with per-stage timings. Every buffer is allocated in
//! [`Engine::new`]; a step reuses them.

use std::time::{Duration, Instant};

use tract_onnx::prelude::TractError;

use crate::bundle::{Bundle, LocalizationSpec, Manifest, Precision};
use crate::graph::Graph;
use crate::localize::{FeatureMapSize, Kernel, Localizer};
use crate::policy::{Actions, Logits, Policy, PolicyError, Sampling};
use crate::preprocess::{FrameSize, Preprocess};

/// Errors of one step; none of them moves the arm.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StepError {
    /// The frame cannot be turned into the model's input.
    #[error(transparent)]
    Frame(#[from] FrameSize),
    /// tract failed while running `vision.onnx`.
    #[error("vision.onnx failed: {0:#}")]
    Vision(TractError),
    /// `vision.onnx` produced a feature map of the wrong size or with non-finite values.
    #[error(transparent)]
    FeatureMap(#[from] FeatureMapSize),
    /// The localization is not finite.
    #[error("localization produced a non-finite keypoint")]
    NonFinite,
    /// `vision.onnx` produced a NaN or infinite value in g: the tick holds.
    #[error("vision.onnx produced a non-finite value in the feature map g")]
    NonFiniteFeatureMap,
    /// The policy failed.
    #[error(transparent)]
    Policy(#[from] PolicyError),
}

/// A NaN or infinity anywhere in g is an error of the step (a held tick): the localizer's
/// softmax would turn it into a keypoint that looks like any other.
fn finite_feature_map(g: &[f32]) -> Result<(), StepError> {
    if g.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(StepError::NonFiniteFeatureMap)
    }
}

/// Wall time of each stage of the last step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Timings {
    /// Frame → `x`.
    pub preprocess: Duration,
    /// `vision.onnx`.
    pub vision: Duration,
    /// SIMD localizer (zero for regression bundles, whose f comes out of the vision graph).
    pub localize: Duration,
    /// All policy calls.
    pub policy: Duration,
}

impl Timings {
    /// Sum of the stages.
    pub fn total(&self) -> Duration {
        self.preprocess + self.vision + self.localize + self.policy
    }
}

/// What one step produced.
#[derive(Debug, Clone)]
pub struct StepOutput {
    /// Keypoint f in unit image coordinates (x right, y down).
    pub f: [f32; 2],
    /// Sampled actions, in head order (empty for localization-only bundles).
    pub actions: Actions,
    /// Stage timings.
    pub timings: Timings,
}

/// The model path of one bundle.
#[derive(Debug)]
pub struct Engine {
    manifest: Manifest,
    precision: Precision,
    preprocess: Preprocess,
    vision: Graph,
    localizer: Option<Localizer>,
    policy: Option<Policy>,
    g: Vec<f32>,
    logits: Logits,
}

impl Engine {
    /// Builds the path for a loaded bundle with the given localizer kernel and sampling.
    pub fn new(bundle: Bundle, kernel: Kernel, sampling: Sampling) -> Engine {
        let Bundle { manifest, precision, vision, policy, .. } = bundle;
        // g's length is channels × cells for spatial-softmax bundles; regression bundles keep none.
        let (localizer, g_len) = match &manifest.localization {
            LocalizationSpec::SpatialSoftmax(s) => (Some(s.localizer(kernel)), s.channels * s.height * s.width),
            LocalizationSpec::Regression { .. } => (None, 0),
        };
        let policy = policy.map(|graph| Policy::new(graph, &manifest.heads, manifest.state_layout.len(), sampling));
        Engine {
            preprocess: Preprocess::new(&manifest.input),
            manifest,
            precision,
            vision,
            localizer,
            policy,
            g: vec![0.0; g_len],
            logits: Logits::new(),
        }
    }

    /// The bundle's manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The vision graph this engine runs.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// The localizer (spatial-softmax bundles).
    pub fn localizer_mut(&mut self) -> Option<&mut Localizer> {
        self.localizer.as_mut()
    }

    /// Starts a new episode: the next frame is located on its own, without the last one's
    /// instance ahead (a bundle with `track_weight`; a no-op otherwise).
    pub fn reset(&mut self) {
        if let Some(loc) = &mut self.localizer {
            loc.reset_track();
        }
    }

    /// The localizer (spatial-softmax bundles).
    pub fn localizer(&self) -> Option<&Localizer> {
        self.localizer.as_ref()
    }

    /// The policy (bundles with actions).
    pub fn policy_mut(&mut self) -> Option<&mut Policy> {
        self.policy.as_mut()
    }

    /// The preprocessed input of the last step (or the one being prepared).
    pub fn input(&mut self) -> &[f32] {
        self.vision.input_mut(0)
    }

    /// g of the last step.
    pub fn feature_map(&self) -> &[f32] {
        &self.g
    }

    /// Raw logits of the last step's heads, flat in head order.
    pub fn logits(&self) -> &[f32] {
        &self.logits
    }

    /// Runs one RGB8 frame with robot state `state` through the model path.
    pub fn step(&mut self, rgb: &[u8], width: usize, height: usize, state: &[f32]) -> Result<StepOutput, StepError> {
        let t0 = Instant::now();
        self.preprocess.run(rgb, width, height, self.vision.input_mut(0))?;
        let t1 = Instant::now();
        let out = self.vision.run().map_err(StepError::Vision)?;
        let first = crate::graph::f32_values(&out[0]).map_err(StepError::Vision)?;
        let t2 = Instant::now();
        let f = match &mut self.localizer {
            Some(loc) => {
                if first.len() != self.g.len() {
                    return Err(FeatureMapSize { expected: self.g.len(), got: first.len() }.into());
                }
                self.g.copy_from_slice(first);
                finite_feature_map(&self.g)?;
                let (x, y) = loc.locate(&self.g)?;
                [x, y]
            }
            None => [first[0], first[1]],
        };
        drop(out);
        if !f.iter().all(|v| v.is_finite()) {
            return Err(StepError::NonFinite);
        }
        let t3 = Instant::now();
        let actions = match &mut self.policy {
            Some(p) => p.act(f, state, &mut self.logits)?,
            None => Actions::new(),
        };
        let t4 = Instant::now();
        Ok(StepOutput {
            f,
            actions,
            timings: Timings { preprocess: t1 - t0, vision: t2 - t1, localize: t3 - t2, policy: t4 - t3 },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_non_finite_value_anywhere_in_g_fails_the_step() {
        for n in [1, 7, 900] {
            let mut g = vec![0.5f32; n];
            assert!(finite_feature_map(&g).is_ok());
            for at in [0, n / 2, n - 1] {
                for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
                    g[at] = bad;
                    assert!(matches!(finite_feature_map(&g), Err(StepError::NonFiniteFeatureMap)), "{n} {at} {bad}");
                    g[at] = 0.5;
                }
            }
        }
    }
}
