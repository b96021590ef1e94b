//! `mial eval rollout`: closed-loop task success of a bundle — camera → model → serial →
//! simulated arm at 5 Hz (idle time skipped, inference in real time), one fresh layout per
//! episode, the target named by the preference order (the bundle's, or `--order`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

use super::CliError;
use crate::bundle::{LocalizationSpec, Manifest, Precision};
use crate::capture::Frame;
use crate::clock::FastClock;
use crate::config::Profile;
use crate::engine::StepError;
use crate::localize::{Kernel, Order};
use crate::pipeline::watch::{RerunSummary, RerunTarget, Tap};
use crate::pipeline::{Brain, Decision, EngineBrain, SharedBrain};
use crate::policy::Draw;
use crate::progress::Progress;
use crate::robot::Gripper;
use crate::sim::episode::{self, EpisodeOutcome, EpisodeSpec};
use crate::sim::task::Task;
use crate::swap::Want;

/// Options of `mial eval rollout`.
#[derive(Debug, Clone)]
pub struct RolloutOptions {
    /// The task.
    pub task: Task,
    /// Bundle directory.
    pub bundle: PathBuf,
    /// Episodes.
    pub episodes: usize,
    /// Seed of the first layout (episode i uses seed + i).
    pub seed: u64,
    /// Preference order at deploy time (default: the bundle's).
    pub order: Option<Order>,
    /// Save the frames of failed episodes here, with the heatmap beside each, and a
    /// `ticks.csv` of each tick's state, f and command.
    pub record_frames: Option<PathBuf>,
    /// The simulated arm.
    pub arm: crate::sim::arms::SimArm,
    /// Which vision graph runs (`--precision`).
    pub precision: Precision,
    /// Sampling temperature of the action heads (`--temperature`); greedy when absent.
    pub temperature: Option<f32>,
    /// Seed of the draw (`--sample-seed`); default: `seed`.
    pub sample_seed: Option<u64>,
    /// A Rerun recording of every episode (`--rerun`, `--rerun-connect`).
    pub rerun: Option<RerunTarget>,
}

impl RolloutOptions {
    /// The seed the draw uses: `--sample-seed`, else `--seed`; `None` when greedy.
    fn draw_seed(&self) -> Option<u64> {
        self.temperature.map(|_| self.sample_seed.unwrap_or(self.seed))
    }
}

/// What the rollouts measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RolloutReport {
    /// Task name.
    pub task: &'static str,
    /// Bundle directory.
    pub bundle: String,
    /// Episodes run.
    pub episodes: usize,
    /// The vision graph that ran.
    pub precision: Precision,
    /// Sampling temperature (absent: greedy).
    pub temperature: Option<f32>,
    /// Seed of the draw (with a temperature).
    pub sample_seed: Option<u64>,
    /// Seed of the first layout.
    pub seed: u64,
    /// Preference order naming the target.
    pub order: &'static str,
    /// Fraction of episodes done before the tick limit.
    pub success_rate: f64,
    /// Mean ticks per episode.
    pub mean_ticks: f64,
    /// Mean ticks of the successful episodes.
    pub mean_ticks_success: f64,
    /// Deadline misses over all episodes.
    pub misses: u64,
    /// Moves outside the workspace box over all episodes (must be 0).
    pub outside_box: u64,
    /// Fraction of episodes in which the arm went for the instance the order names
    /// ([`crate::sim::task::Task::engaged`]: a grasp or push that missed beside it counts).
    pub chose_named_instance: f64,
    /// The layouts where another instance lies within one feature-map row of the target.
    pub row_boundary: RowBoundary,
    /// Median model time per tick over all episodes, ms.
    pub median_vision_ms: f64,
    /// Median over the failed episodes of how far from done each ended, mm (0 if none failed).
    pub median_shortfall_failed_mm: f64,
    /// Each episode.
    pub outcomes: Vec<EpisodeOutcome>,
    /// What the Rerun recording holds (with `--rerun`/`--rerun-connect`).
    pub rerun: Option<RerunSummary>,
}

/// One tick's picture for `--record-frames`.
struct Snapshot {
    rgb: Vec<u8>,
    state: Vec<f32>,
    steps: [i32; 3],
    gripper: Gripper,
    f: [f32; 2],
    g: Vec<f32>,
    heat: Vec<f32>,
}

/// The model, keeping each tick's frame, g and ĝ for a failed episode's figures, and handing
/// each step to the Rerun tap.
struct Filmed {
    inner: EngineBrain,
    film: Arc<Mutex<Vec<Snapshot>>>,
    /// Keep the pictures (`--record-frames`); otherwise pass through.
    on: bool,
    tap: Option<Tap>,
}

impl Brain for Filmed {
    fn engine(&mut self) -> Option<&mut crate::engine::Engine> {
        Some(self.inner.engine_mut())
    }

    fn decide(&mut self, frame: &Frame, state: &[f32]) -> Result<Decision, StepError> {
        let d = self.inner.decide(frame, state)?;
        if let Some(tap) = &mut self.tap {
            tap.observe(frame, state, &d, Some(self.inner.engine_mut()));
        }
        if !self.on {
            return Ok(d);
        }
        let engine = self.inner.engine_mut();
        let heat = engine.localizer().map_or_else(Vec::new, |l| l.heat().to_vec());
        let g = engine.feature_map().to_vec();
        self.film.lock().expect("film lock").push(Snapshot {
            rgb: frame.rgb.clone(),
            state: state.to_vec(),
            steps: d.steps,
            gripper: d.gripper,
            f: d.f,
            g,
            heat,
        });
        Ok(d)
    }
}

/// Runs the rollouts, printing progress on `progress`.
/// `mial eval rollout`: runs and prints the report (one JSON object with `json`).
pub fn command(opts: &RolloutOptions, json: bool, out: &mut impl Write) -> Result<(), CliError> {
    let progress = if json { Progress::hidden() } else { Progress::new(opts.episodes as u64, "rollout episodes") };
    let r = run(opts, &progress)?;
    if json {
        writeln!(out, "{}", serde_json::to_string(&r).expect("report serialises"))?;
        return Ok(());
    }
    writeln!(
        out,
        "{} on {}: success {:.1} % over {} episodes (seeds {}..), {:.1} ticks/episode, {} misses, \
         named instance chosen {:.1} % (order {}), failed episodes ended {:.0} mm short (median), \
         median model {:.1} ms ({}); another instance within one map row of the target in {} episodes: \
         named one chosen in {}, done in {}",
        r.task,
        r.bundle,
        r.success_rate * 100.0,
        r.episodes,
        r.seed,
        r.mean_ticks,
        r.misses,
        r.chose_named_instance * 100.0,
        r.order,
        r.median_shortfall_failed_mm,
        r.median_vision_ms,
        r.precision.name(),
        r.row_boundary.episodes,
        r.row_boundary.chose_named,
        r.row_boundary.succeeded
    )?;
    Ok(())
}

/// Runs the episodes, showing them on `progress`.
pub fn run(opts: &RolloutOptions, progress: &Progress) -> Result<RolloutReport, CliError> {
    if opts.episodes == 0 {
        return Err(CliError::Usage { flag: "--episodes", why: "must be at least 1".into() });
    }
    if let Some(dir) = &opts.record_frames {
        super::paths::output_dir("--record-frames", dir)?;
    }
    let profile = Profile::load(&super::run::find_profile(None))?;
    let kernel = Kernel::detect()?;
    let manifest = Manifest::load(&opts.bundle)?;
    let (w, h) = (manifest.input.width, manifest.input.height);
    if opts.order.is_some() && !matches!(manifest.localization, LocalizationSpec::SpatialSoftmax(_)) {
        return Err(CliError::Usage {
            flag: "--order",
            why: "this bundle has no score map to re-order (a regression bundle)".into(),
        });
    }
    // Opened once and held to the checks a deployed model passes (golden parity, finite
    // outputs); every episode runs the same model.
    let draw = match (opts.temperature, opts.draw_seed()) {
        // One generator over all episodes in order: a rerun repeats.
        (Some(t), Some(seed)) => {
            Some(Draw::new(t, seed).map_err(|why| CliError::Usage { flag: "--temperature", why })?)
        }
        _ => None,
    };
    let want = Want::start((w, h), opts.order, opts.precision).drawn(draw);
    let (_, brain) = crate::swap::admit(&opts.bundle, &want, kernel)?;
    let film = Arc::new(Mutex::new(Vec::new()));
    let (tap, rerun) = super::rerun::start(opts.rerun.as_ref(), "rollout")?.unzip();
    let counts = tap.as_ref().map(Tap::count_tap);
    let model = SharedBrain::new(Filmed { inner: brain, film: film.clone(), on: opts.record_frames.is_some(), tap });
    let (grid, bundle_order) = match &manifest.localization {
        LocalizationSpec::SpatialSoftmax(s) => ((s.height, s.width), s.order),
        _ => ((h / 4, w / 4), Order::Raster),
    };
    let order = opts.order.unwrap_or(bundle_order);
    let never = AtomicBool::new(false);
    let mut outcomes = Vec::with_capacity(opts.episodes);
    for i in 0..opts.episodes {
        let spec = EpisodeSpec {
            order,
            arm: opts.arm,
            counts: counts.clone(),
            ..EpisodeSpec::new(opts.task, opts.seed + i as u64, (w, h), grid)
        };
        film.lock().expect("film lock").clear();
        // A new table: the last episode's instance must not carry over (track_weight).
        if let Some(engine) = model.0.lock().expect("model lock").engine() {
            engine.reset();
        }
        let model: Box<dyn Brain> = Box::new(model.clone());
        let outcome = episode::run(&profile, &spec, Arc::new(FastClock::new()), |_, _| model, &never)?;
        if let (Some(dir), false) = (&opts.record_frames, outcome.success) {
            let shots = std::mem::take(&mut *film.lock().expect("film lock"));
            write_film(&dir.join(format!("{}-seed-{}", opts.task.name(), spec.seed)), &shots, (w, h), grid)?;
        }
        outcomes.push(outcome);
        let ok = outcomes.iter().filter(|o| o.success).count();
        progress.set_message(format!("{ok} succeeded"));
        progress.inc();
    }
    progress.finish();
    drop((model, counts)); // the last taps: the logger drains and ends
    let mut report = summarise(opts, order, outcomes);
    report.rerun = rerun.map(super::rerun::Session::finish);
    Ok(report)
}

/// Episodes whose target has a rival instance within one feature-map row (where raster order
/// turns on a row boundary), and how the policy chose on them.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct RowBoundary {
    /// Episodes with at least one such rival.
    pub episodes: usize,
    /// Of those, the episodes in which the arm went for the instance the order names.
    pub chose_named: usize,
    /// Of those, the successful episodes.
    pub succeeded: usize,
}

impl RowBoundary {
    fn of(outcomes: &[EpisodeOutcome]) -> RowBoundary {
        let near: Vec<&EpisodeOutcome> = outcomes.iter().filter(|o| o.rivals_within_a_row > 0).collect();
        RowBoundary {
            episodes: near.len(),
            chose_named: near.iter().filter(|o| o.engaged == Some(o.target)).count(),
            succeeded: near.iter().filter(|o| o.success).count(),
        }
    }
}

fn summarise(opts: &RolloutOptions, order: Order, outcomes: Vec<EpisodeOutcome>) -> RolloutReport {
    let n = outcomes.len() as f64;
    let wins: Vec<&EpisodeOutcome> = outcomes.iter().filter(|o| o.success).collect();
    RolloutReport {
        task: opts.task.name(),
        bundle: opts.bundle.display().to_string(),
        episodes: outcomes.len(),
        precision: opts.precision,
        temperature: opts.temperature,
        sample_seed: opts.draw_seed(),
        seed: opts.seed,
        order: order.name(),
        success_rate: wins.len() as f64 / n,
        mean_ticks: outcomes.iter().map(|o| o.ticks as f64).sum::<f64>() / n,
        mean_ticks_success: if wins.is_empty() {
            0.0
        } else {
            wins.iter().map(|o| o.ticks as f64).sum::<f64>() / wins.len() as f64
        },
        misses: outcomes.iter().map(|o| o.misses).sum(),
        outside_box: outcomes.iter().map(|o| o.outside_box).sum(),
        chose_named_instance: outcomes.iter().filter(|o| o.engaged == Some(o.target)).count() as f64 / n,
        row_boundary: RowBoundary::of(&outcomes),
        median_vision_ms: median(outcomes.iter().map(|o| o.median_vision_ms)),
        median_shortfall_failed_mm: median(outcomes.iter().filter(|o| !o.success).map(|o| o.shortfall_mm as f64)),
        outcomes,
        rerun: None,
    }
}

fn median(values: impl Iterator<Item = f64>) -> f64 {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        0.0
    } else {
        v[v.len() / 2]
    }
}

fn write_film(dir: &Path, shots: &[Snapshot], (w, h): (usize, usize), grid: (usize, usize)) -> Result<(), CliError> {
    std::fs::create_dir_all(dir)?;
    // What the model saw and did at each tick, beside the pictures: the state it was given
    // (the bundle's layout and units), where it put f, and the command it chose.
    let mut csv = String::from("tick,state,f_x,f_y,dx,dy,dz,gripper\n");
    for (t, s) in shots.iter().enumerate() {
        let state: Vec<String> = s.state.iter().map(|v| format!("{v}")).collect();
        let [dx, dy, dz] = s.steps;
        let grip = if s.gripper == Gripper::Closed { "closed" } else { "open" };
        csv += &format!("{t},{},{:.4},{:.4},{dx},{dy},{dz},{grip}\n", state.join(" "), s.f[0], s.f[1]);
    }
    std::fs::write(dir.join("ticks.csv"), csv)?;
    for (t, s) in shots.iter().enumerate() {
        let path = dir.join(format!("tick-{t:03}.png"));
        // Regression bundles have no map to show: their panels stay black.
        let cells = grid.0 * grid.1;
        let g = if s.g.len() >= cells { s.g.clone() } else { vec![0.0; cells] };
        let heat = if s.heat.len() >= cells { s.heat.clone() } else { vec![0.0; cells] };
        crate::heatmap::write(&path, &s.rgb, w, h, s.f, &g, &heat, grid.0, grid.1)
            .map_err(|source| CliError::Image { path, source })?;
    }
    Ok(())
}
