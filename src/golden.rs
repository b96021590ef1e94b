//! Golden pairs written by PyTorch at export time, and the parity check that runs them
//! through mial's real path (preprocess → vision → SIMD localizer → policy).

use std::path::Path;

use crate::bundle::{read_verified, Bundle, BundleError, Manifest, Precision};
use crate::engine::{Engine, StepError};
use crate::localize::Kernel;
use crate::policy::Sampling;

/// Tolerances of the parity check, per stage, as max absolute difference.
///
/// Measured on the committed bundles (x86_64, AVX-512): |Δx| 1.2e-7, |Δg| ≤ 1.8e-6,
/// |Δf| ≤ 1.2e-7, |Δlogits| ≤ 1.5e-5. The bounds leave about 10× margin for other CPUs and
/// tract's other kernels while staying far below any real error:
/// `x` is one f32 rounding of `p·scale + offset` against PyTorch's `(p/255 − mean)/std`;
/// `g` differs because tract and PyTorch sum the 3×3 convolutions in different orders
/// (a layout or weight mistake moves g by ~1e-1); `f` is in unit image coordinates, where
/// 1e-5 is 0.001 px on a 120 px image. `logits` is relative, |Δ| / max(1, |logit|): a policy
/// fitted to its demonstrations (`--policy-steps`) has logits of ±200, where one f32 rounding
/// of a 16-wide sum is already ~1e-5 and tract's and PyTorch's summation orders differ by 1e-4;
/// they are the policy's on PyTorch's f (see `policy_on_golden_f`).
pub const TOLERANCE: Tolerance = Tolerance { x: 1e-6, g: 2e-5, f: 1e-5, logits: 1e-4 };

/// Tolerances of an int8 vision graph against its golden outputs (`[int8] golden`), which
/// onnxruntime computes running the quantized graph node by node as the ONNX spec defines each
/// operator. tract computes the same QuantizeLinear / Conv / DequantizeLinear chain but may
/// round one value to the neighbouring quantization step, which moves g by one step of the
/// last layer's scale (measured on the committed int8 bundles, x86_64: |Δg| ≤ 1.8e-2, |Δf| ≤
/// 1e-6, logits ≤ 1.6e-5; docs/bundles.md "int8"). A wrong scale or zero point moves g by 1e-1
/// and more; `x` is the f32 input, as for [`TOLERANCE`].
pub const INT8_TOLERANCE: Tolerance = Tolerance { x: 1e-6, g: 0.05, f: 1e-3, logits: 1e-3 };

/// Maximum absolute differences allowed (or measured) per stage.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Tolerance {
    /// Preprocessed input.
    pub x: f32,
    /// Feature map.
    pub g: f32,
    /// Keypoint.
    pub f: f32,
    /// Policy logits, relative to their magnitude where it exceeds 1.
    pub logits: f32,
}

/// One golden case.
#[derive(Debug, Clone)]
pub struct GoldenCase {
    /// RGB8 pixels of `image.png`.
    pub rgb: Vec<u8>,
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// PyTorch's preprocessed input.
    pub x: Vec<f32>,
    /// PyTorch's g (spatial-softmax bundles).
    pub g: Option<Vec<f32>>,
    /// PyTorch's f.
    pub f: Vec<f32>,
    /// Robot state fed to the policy.
    pub state: Option<Vec<f32>>,
    /// PyTorch's logits of every head under greedy feedback.
    pub logits: Option<Vec<f32>>,
    /// PyTorch's greedy actions (class indices).
    pub actions: Option<Vec<i64>>,
}

fn npy<T: npyz::Deserialize>(bundle: &Path, m: &Manifest, file: &str) -> Result<Vec<T>, BundleError> {
    let bytes = read_verified(bundle, m, file)?;
    let bad = |why: String| BundleError::Golden { bundle: bundle.to_path_buf(), file: file.to_string(), why };
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| bad(e.to_string()))?;
    npy.into_vec::<T>().map_err(|e| bad(e.to_string()))
}

fn optional<T: npyz::Deserialize>(bundle: &Path, file: &str, m: &Manifest) -> Result<Option<Vec<T>>, BundleError> {
    if m.files.contains_key(file) {
        npy(bundle, m, file).map(Some)
    } else {
        Ok(None)
    }
}

/// Loads every golden case the manifest lists.
pub fn load_cases(bundle: &Path, m: &Manifest) -> Result<Vec<GoldenCase>, BundleError> {
    load_cases_for(bundle, m, Precision::F32)
}

/// The golden cases of `precision`: for int8, the images, inputs and states of `[golden]`
/// with the outputs onnxruntime computed on the int8 graph (`[int8] golden`).
pub fn load_cases_for(bundle: &Path, m: &Manifest, precision: Precision) -> Result<Vec<GoldenCase>, BundleError> {
    let Some((cases, dir)) = &m.golden else { return Ok(Vec::new()) };
    let out_dir = match (precision, &m.int8) {
        (Precision::Int8, Some(q)) => q.golden.as_str(),
        _ => dir.as_str(),
    };
    (0..*cases)
        .map(|i| {
            let case = format!("{dir}/{i:02}");
            let out = format!("{out_dir}/{i:02}");
            let png = format!("{case}/image.png");
            let img = image::load_from_memory(&read_verified(bundle, m, &png)?)
                .map_err(|e| BundleError::Golden {
                    bundle: bundle.to_path_buf(),
                    file: png.clone(),
                    why: e.to_string(),
                })?
                .to_rgb8();
            Ok(GoldenCase {
                width: img.width() as usize,
                height: img.height() as usize,
                rgb: img.into_raw(),
                x: npy(bundle, m, &format!("{case}/x.npy"))?,
                g: optional(bundle, &format!("{out}/g.npy"), m)?,
                f: npy(bundle, m, &format!("{out}/f.npy"))?,
                state: optional(bundle, &format!("{case}/state.npy"), m)?,
                logits: optional(bundle, &format!("{out}/logits.npy"), m)?,
                actions: optional(bundle, &format!("{out}/actions.npy"), m)?,
            })
        })
        .collect()
}

/// What a parity run measured.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Parity {
    /// Golden cases run.
    pub cases: usize,
    /// Largest difference per stage over all cases.
    pub max_diff: Tolerance,
    /// Largest |f_kernel − f_localize.onnx| (tract running the reference graph).
    pub kernel_vs_graph: f32,
    /// Largest relative logit difference with the policy fed the runtime's own f rather than
    /// PyTorch's (reported, not judged: see [`run_cases`]).
    pub logits_chained: f32,
    /// Cases whose sampled actions all equal PyTorch's.
    pub actions_equal: usize,
    /// The vision graph that ran.
    pub precision: Precision,
    /// The bounds it was held to: [`TOLERANCE`], or [`INT8_TOLERANCE`] for the int8 graph.
    pub tolerance: Tolerance,
}

impl Parity {
    /// Whether every figure is within [`Parity::tolerance`] and every action matched.
    pub fn passes(&self) -> bool {
        let (m, t) = (&self.max_diff, &self.tolerance);
        self.cases > 0
            && m.x <= t.x
            && m.g <= t.g
            && m.f <= t.f
            && self.kernel_vs_graph <= t.f
            && m.logits <= t.logits
            && self.actions_equal == self.cases
    }
}

/// Errors of a parity run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ParityError {
    /// The bundle or its golden files are bad.
    #[error(transparent)]
    Bundle(#[from] BundleError),
    /// The runtime failed on a golden case.
    #[error("golden case {case}: {source}")]
    Step {
        /// Case index.
        case: usize,
        /// The step's error.
        source: StepError,
    },
    /// localize.onnx failed.
    #[error("localize.onnx failed: {0:#}")]
    Graph(tract_onnx::prelude::TractError),
}

/// Largest |a − b|; infinite when the lengths differ or any value on either side is not
/// finite (`f32::max` would drop a NaN and let a broken side pass).
pub fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    max_diff(a, b, |_| 1.0)
}

/// Largest |a − b| / max(1, |b|): absolute below 1, relative above; infinite as [`max_abs`].
pub fn max_relative(a: &[f32], b: &[f32]) -> f32 {
    max_diff(a, b, |y| y.abs().max(1.0))
}

fn max_diff(a: &[f32], b: &[f32], scale: impl Fn(f32) -> f32) -> f32 {
    if a.len() != b.len() || a.is_empty() {
        return f32::INFINITY;
    }
    let mut worst = 0.0f32;
    for (x, y) in a.iter().zip(b) {
        if !x.is_finite() || !y.is_finite() {
            return f32::INFINITY;
        }
        worst = worst.max((x - y).abs() / scale(*y));
    }
    worst
}

/// Runs every golden case of the bundle in `dir` through the runtime with `kernel`.
pub fn check(dir: &Path, kernel: Kernel) -> Result<Parity, ParityError> {
    Ok(check_bundle(dir, Bundle::open(dir)?, kernel)?.0)
}

/// Like [`check`] for a bundle already opened from `dir`, handing back the engine it built
/// (warmed up by the golden cases) so a checked model can go straight into service.
pub fn check_bundle(dir: &Path, mut bundle: Bundle, kernel: Kernel) -> Result<(Parity, Engine), ParityError> {
    let cases = load_cases_for(dir, &bundle.manifest, bundle.precision)?;
    let mut localize_graph = bundle.localize.take();
    let mut engine = Engine::new(bundle, kernel, Sampling::Greedy);
    let p = run_cases(&mut engine, &cases, localize_graph.as_mut())?;
    Ok((p, engine))
}

/// [`check`] with each of `kernels` on one opening of the bundle (the graphs are loaded and
/// optimised once: what makes parity affordable under emulation).
pub fn check_kernels(
    dir: &Path,
    precision: Precision,
    kernels: &[Kernel],
) -> Result<Vec<(Kernel, Parity)>, ParityError> {
    let mut bundle = Bundle::open_with(dir, precision)?;
    let cases = load_cases_for(dir, &bundle.manifest, precision)?;
    let mut localize_graph = bundle.localize.take();
    let Some(&first) = kernels.first() else { return Ok(Vec::new()) };
    let mut engine = Engine::new(bundle, first, Sampling::Greedy);
    let mut out = Vec::with_capacity(kernels.len());
    for &k in kernels {
        if let Some(loc) = engine.localizer_mut() {
            loc.set_kernel(k);
        }
        out.push((k, run_cases(&mut engine, &cases, localize_graph.as_mut())?));
    }
    Ok(out)
}

/// The policy's logits on PyTorch's own f and state against PyTorch's logits. The policy is
/// judged on its golden input: fed the runtime's f, a policy fitted to its demonstrations
/// amplifies f's last-bit differences (|Δf| 3.6e-7 moved one reach policy's logits by 1.2e-4
/// relative, and 12 ulps of PyTorch's own f by 3.7e-4 under onnxruntime), which says how steep
/// the model is, not whether mial computes it. The chain is still held to PyTorch's greedy
/// actions. A non-finite golden f or a failing policy is an infinite difference.
fn policy_on_golden_f(
    engine: &mut Engine,
    case: &GoldenCase,
    state: &[f32],
    out: &mut crate::policy::Logits,
    want: &[f32],
) -> f32 {
    let (Some(policy), [x, y]) = (engine.policy_mut(), case.f.as_slice()) else { return f32::INFINITY };
    match policy.act([*x, *y], state, out) {
        Ok(_) => max_relative(out, want),
        Err(_) => f32::INFINITY,
    }
}

fn run_cases(
    engine: &mut Engine,
    cases: &[GoldenCase],
    mut localize_graph: Option<&mut crate::graph::Graph>,
) -> Result<Parity, ParityError> {
    let precision = engine.precision();
    let tolerance = if precision == Precision::Int8 { INT8_TOLERANCE } else { TOLERANCE };
    let mut p = Parity { cases: cases.len(), precision, tolerance, ..Parity::default() };
    let mut on_golden_f = crate::policy::Logits::new();
    for (i, case) in cases.iter().enumerate() {
        let state = case.state.clone().unwrap_or_default();
        // Each case is a frame on its own, as PyTorch located it (a tracking bundle's bump
        // would carry one case's f into the next).
        engine.reset();
        let out = engine
            .step(&case.rgb, case.width, case.height, &state)
            .map_err(|source| ParityError::Step { case: i, source })?;
        let d = &mut p.max_diff;
        d.x = d.x.max(max_abs(engine.input(), &case.x));
        if let Some(g) = &case.g {
            d.g = d.g.max(max_abs(engine.feature_map(), g));
        }
        d.f = d.f.max(max_abs(&out.f, &case.f));
        if let Some(logits) = &case.logits {
            d.logits = d.logits.max(policy_on_golden_f(engine, case, &state, &mut on_golden_f, logits));
            p.logits_chained = p.logits_chained.max(max_relative(engine.logits(), logits));
        }
        let ours: Vec<i64> = out.actions.iter().map(|a| a.index as i64).collect();
        if case.actions.as_deref().is_none_or(|a| a == ours.as_slice()) {
            p.actions_equal += 1;
        }
        if let Some(graph) = localize_graph.as_deref_mut() {
            graph.input_mut(0).copy_from_slice(engine.feature_map());
            let res = graph.run().map_err(ParityError::Graph)?;
            let f_graph = crate::graph::f32_values(&res[0]).map_err(ParityError::Graph)?;
            p.kernel_vs_graph = p.kernel_vs_graph.max(max_abs(&out.f, f_graph));
        }
    }
    engine.reset(); // an admitted engine's first real frame must not inherit the last case's f
    Ok(p)
}
