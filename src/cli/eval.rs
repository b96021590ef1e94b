//! `mial eval localization`: accuracy of a bundle on freshly rendered test scenes, through
//! the real runtime path (tract + SIMD localizer, or the in-graph regression).

use std::io::Write;
use std::path::Path;
use std::time::Duration;

use super::CliError;
use crate::bundle::{Bundle, Precision};
use crate::engine::Engine;
use crate::localize::Kernel;
use crate::policy::Sampling;
use crate::progress::Progress;
use crate::synth::{Renderer, SceneSpec, Split};

/// (dx, dy) in pixels and the model-path time of one scene.
type SceneError = (f32, f32, Duration);

/// Most scenes one evaluation renders (the paper's test set is 4096).
pub const MAX_SCENES: usize = 1_000_000;

/// The paper's hit criterion: both axes within 8 px.
pub const HIT_PX: f32 = 8.0;

/// What an evaluation measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LocalizationReport {
    /// Bundle directory.
    pub bundle: String,
    /// Scenes evaluated.
    pub n: usize,
    /// Test-stream seed.
    pub seed: u64,
    /// Forced apple count, if any.
    pub apples: Option<usize>,
    /// The vision graph that ran.
    pub precision: Precision,
    /// Fraction of hits.
    pub accuracy: f64,
    /// Mean Euclidean error in pixels.
    pub mean_px_error: f64,
    /// Median time of one scene through the model path (ms), with all cores busy evaluating.
    pub median_ms: f64,
}

/// `mial eval localization`: scores and prints the report (one JSON object with `json`).
pub fn command(
    bundle: &Path,
    n: usize,
    seed: u64,
    apples: Option<usize>,
    precision: Precision,
    json: bool,
    out: &mut impl Write,
) -> Result<(), CliError> {
    let progress = if json { Progress::hidden() } else { Progress::new(n as u64, "eval scenes") };
    let r = localization(bundle, n, seed, apples, precision, &progress)?;
    if json {
        writeln!(out, "{}", serde_json::to_string(&r).expect("report serialises"))?;
    } else {
        writeln!(
            out,
            "{} ({}): accuracy {:.2} % over {} scenes (seed {}), mean error {:.2} px, median {:.2} ms/scene",
            r.bundle,
            r.precision.name(),
            r.accuracy * 100.0,
            r.n,
            r.seed,
            r.mean_px_error,
            r.median_ms
        )?;
    }
    Ok(())
}

/// The scene renderer for a bundle's input: square scenes at its size, the sprite size its
/// provenance names (the default scenes' 3/16 of the side otherwise).
fn scene_renderer(dir: &Path, precision: Precision) -> Result<(Renderer, u32), CliError> {
    let bundle = Bundle::open_with(dir, precision)?;
    let input = bundle.manifest.input.clone();
    if input.width != input.height {
        return Err(CliError::Usage {
            flag: "--bundle",
            why: "localization scenes are square; this bundle is not".into(),
        });
    }
    let size = input.width as u32;
    // The sprite size the bundle was trained on travels in its provenance.
    let sprite = match bundle.manifest.source.get("sprite") {
        None => size * 3 / 16,
        Some(v) => v.as_integer().and_then(|v| u32::try_from(v).ok()).unwrap_or(0),
    };
    let spec = SceneSpec { size, sprite, grid: size / 4 };
    if let Some(why) = spec.problem() {
        return Err(
            crate::bundle::BundleError::Invalid { bundle: dir.to_path_buf(), field: "source.sprite", why }.into()
        );
    }
    Ok((Renderer::new(spec), size))
}

/// Each test scene's f error (x, y, pixels) and model time, in scene order: `n` scenes of
/// `seed` (with `apples` apples each, if given), over as many threads as there are cores.
fn locate_scenes(
    dir: &Path,
    precision: Precision,
    kernel: Kernel,
    (renderer, size): (&Renderer, u32),
    (n, seed, apples): (usize, u64, Option<usize>),
    progress: &Progress,
) -> Result<Vec<SceneError>, CliError> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(n);
    // Each thread owns an engine and a contiguous slice of the scene indices; results are
    // per-scene, so the report does not depend on the thread count.
    let done = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<Result<Vec<SceneError>, CliError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let done = &done;
                scope.spawn(move || -> Result<Vec<SceneError>, CliError> {
                    let mut engine = Engine::new(Bundle::open_with(dir, precision)?, kernel, Sampling::Greedy);
                    let (lo, hi) = (n * t / threads, n * (t + 1) / threads);
                    let mut out = Vec::with_capacity(hi - lo);
                    for i in lo..hi {
                        let scene = renderer.scene(Split::Test, seed, i as u64, apples);
                        engine.reset(); // scenes are unrelated: no instance carries over
                        let step = engine.step(&scene.rgb, size as usize, size as usize, &[])?;
                        let (dx, dy) =
                            (step.f[0] * size as f32 - scene.label[0], step.f[1] * size as f32 - scene.label[1]);
                        out.push((dx, dy, step.timings.total()));
                        done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                    Ok(out)
                })
            })
            .collect();
        while handles.iter().any(|h| !h.is_finished()) {
            let d = done.load(std::sync::atomic::Ordering::Relaxed);
            progress.set_position(d as u64);
            std::thread::sleep(Duration::from_millis(200));
        }
        handles.into_iter().map(|h| h.join().expect("eval thread panicked")).collect()
    });
    let mut all = Vec::with_capacity(n);
    for r in results {
        all.extend(r?);
    }
    Ok(all)
}

/// Renders `n` test scenes of `seed` and scores the bundle in `dir` on them.
pub fn localization(
    dir: &Path,
    n: usize,
    seed: u64,
    apples: Option<usize>,
    precision: Precision,
    progress: &Progress,
) -> Result<LocalizationReport, CliError> {
    if !(1..=MAX_SCENES).contains(&n) {
        return Err(CliError::Usage { flag: "--n", why: format!("is {n}; allowed 1 to {MAX_SCENES}") });
    }
    if apples.is_some_and(|k| !(1..=3).contains(&k)) {
        return Err(CliError::Usage { flag: "--apples", why: "must be 1, 2 or 3".into() });
    }
    let (renderer, size) = scene_renderer(dir, precision)?;
    let kernel = Kernel::detect()?;
    let errors = locate_scenes(dir, precision, kernel, (&renderer, size), (n, seed, apples), progress)?;
    let (mut hits, mut err_sum) = (0usize, 0.0f64);
    let mut times = Vec::with_capacity(n);
    for (dx, dy, t) in errors {
        if dx.abs() < HIT_PX && dy.abs() < HIT_PX {
            hits += 1;
        }
        err_sum += f64::from((dx * dx + dy * dy).sqrt());
        times.push(t);
    }
    progress.set_position(n as u64);
    progress.finish();
    times.sort();
    Ok(LocalizationReport {
        bundle: dir.display().to_string(),
        n,
        seed,
        apples,
        precision,
        accuracy: hits as f64 / n as f64,
        mean_px_error: err_sum / n as f64,
        median_ms: times[n / 2].as_secs_f64() * 1e3,
    })
}
