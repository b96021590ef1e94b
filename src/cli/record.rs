//! `mial record`: demonstrations driven through the real pipeline (camera → model stage →
//! safety → Dobot protocol → simulated arm, at the control rate), by the scripted expert or
//! by an operator at the keyboard, written in the data contract (docs/bundles.md, "The data contract"):
//!
//! ```text
//! DIR/meta.json                 task, camera, grid, rate, step, layouts, per-episode outcome
//! DIR/ep-000/images.npy         uint8 [T, H, W, 3]  what the camera saw at each tick
//! DIR/ep-000/states.npy         f32   [T, 4]        x, y, z (cm), gripper (0 open, 1 closed)
//! DIR/ep-000/actions.npy        i64   [T, 4]        dx, dy, dz in {-1, 0, 1}, gripper in {0, 1}
//! DIR/ep-000/executed.npy       i64   [T, 4]        what the arm was sent (differs only under --noise)
//! DIR/ep-000/timestamps.npy     f64   [T]           seconds since the episode's first frame
//! DIR/ep-000/targets.npy        f32   [T, 2]        the target's centre, unit image coordinates
//! ```
//!
//! `targets.npy` is privileged (the simulator's truth, what the expert acted on); a deployed
//! model never sees it. The trainer may use it as an auxiliary loss on f.
//!
//! `--noise P` (scripted expert only) perturbs the demonstrator, as DART does (Laskey et al.,
//! 2017): at each tick, with probability P, while the tip is clear of the objects (25 mm up),
//! the arm is sent a random dx and dy instead of the expert's, while `actions.npy` keeps what
//! the expert wanted there. The demonstrations then show how to recover from the small errors
//! a learnt policy makes, as a person's do; a perfect script only ever shows the one ideal path.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use super::teleop::{RawMode, TeleopBrain, KEYS};
use super::CliError;
use crate::capture::Frame;
use crate::clock::{Clock, FastClock, RealClock};
use crate::config::Profile;
use crate::engine::StepError;
use crate::pipeline::{Brain, Decision};
use crate::progress::Progress;
use crate::sim::episode::{self, EpisodeOutcome, EpisodeSpec, ExpertBrain};
use crate::sim::task::{Task, TASK_VIEW};
use crate::sim::{SharedWorld, OBJECT_HEIGHT_MM};
use crate::synth::write::npy;

/// Options of `mial record`.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// The task.
    pub task: Task,
    /// Successful episodes wanted.
    pub episodes: usize,
    /// Seed of the first layout (episode i uses seed + i).
    pub seed: u64,
    /// Choose the layouts from the seeds `seed .. seed + POOL` so that their targets spread
    /// over the table ([`crate::sim::spread::spread_seeds`]); `None`: consecutive layouts.
    pub spread: Option<u64>,
    /// Output directory.
    pub out: PathBuf,
    /// Keyboard instead of the scripted expert.
    pub teleop: bool,
    /// Camera size (width, height); the feature grid is a quarter of it (the Fig. 2 trunk).
    pub camera: (usize, usize),
    /// Probability per tick of sending a random dx, dy instead of the expert's (0: never).
    pub noise: f64,
    /// Reach and pick-and-place: how close to the target on both table axes the expert starts
    /// down, mm (still correcting on the way); `mial record` defaults to
    /// [`Task::default_descent_mm`].
    pub descend_within_mm: f32,
    /// Add episodes to the recording already in `out` (its settings must match these).
    pub append: bool,
    /// The simulated arm recorded on.
    pub arm: crate::sim::arms::SimArm,
    /// A Rerun recording of every episode (`--rerun`; with `--teleop`, `--rerun-connect`
    /// shows the operator the camera and the arm live).
    pub rerun: Option<crate::pipeline::watch::RerunTarget>,
}

/// One tick as the model stage saw it.
#[derive(Debug, Clone)]
struct Sample {
    rgb: Vec<u8>,
    state: [f32; 4],
    action: [i64; 4],
    executed: [i64; 4],
    seconds: f64,
    target: [f32; 2],
}

/// Passes decisions through and keeps what was seen and decided.
struct Recorder {
    inner: Box<dyn Brain>,
    log: Arc<Mutex<Vec<Sample>>>,
    world: SharedWorld,
    target: usize,
    noise: f64,
    rng: fastrand::Rng,
}

impl Brain for Recorder {
    fn decide(&mut self, frame: &Frame, state: &[f32]) -> Result<Decision, StepError> {
        let d = self.inner.decide(frame, state)?;
        let (tip, o) = {
            let w = self.world.lock().expect("world lock");
            (w.tip, w.objects[self.target])
        };
        let mut sent = d;
        // Only while the tip is clear of every object: a 10 mm kick in contact is as wide as a
        // push's friction cone and would end the demonstration rather than show a recovery.
        let clear = tip[2] >= OBJECT_HEIGHT_MM + 10.0;
        if self.noise > 0.0 && clear && self.rng.f64() < self.noise {
            sent.steps[0] = self.rng.i32(-1..=1);
            sent.steps[1] = self.rng.i32(-1..=1);
        }
        let as_row =
            |d: &Decision| [d.steps[0] as i64, d.steps[1] as i64, d.steps[2] as i64, d.gripper.as_state() as i64];
        let (u, v) = TASK_VIEW.to_pixel(o.x, o.y, 1, 1);
        let mut log = self.log.lock().expect("log lock");
        let mut s = [0.0; 4];
        s.iter_mut().zip(state).for_each(|(a, b)| *a = *b);
        log.push(Sample {
            rgb: frame.rgb.clone(),
            state: s,
            action: as_row(&d),
            executed: as_row(&sent),
            seconds: frame.captured_at.as_secs_f64(),
            target: [u, v],
        });
        Ok(sent)
    }
}

/// Makes the episode's model from its world and target index.
type MakeBrain = Box<dyn FnOnce(SharedWorld, usize) -> Box<dyn Brain>>;

/// What was recorded.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RecordReport {
    /// Task name.
    pub task: &'static str,
    /// Episodes written (successful ones).
    pub episodes: usize,
    /// Episodes tried (failed ones are not written).
    pub tried: usize,
    /// Frames written.
    pub frames: usize,
    /// Every tried episode's outcome.
    pub outcomes: Vec<EpisodeOutcome>,
    /// What the Rerun recording holds (with `--rerun`/`--rerun-connect`).
    pub rerun: Option<crate::pipeline::watch::RerunSummary>,
}

/// `mial record`: records until the episodes are written or SIGINT/SIGTERM, prints a summary,
/// and fails when fewer episodes succeeded than asked for.
pub fn command(opts: &RecordOptions, out: &mut impl Write) -> Result<(), CliError> {
    let quit = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, quit.clone())?;
    }
    let progress =
        if opts.teleop { Progress::hidden() } else { Progress::new(opts.episodes as u64, "record episodes") };
    let report = run(opts, &mut std::io::stderr(), &progress, &quit)?;
    writeln!(
        out,
        "wrote {} {} episodes ({} frames, {} tried) to {}",
        report.episodes,
        report.task,
        report.frames,
        report.tried,
        opts.out.display()
    )?;
    if report.episodes < opts.episodes {
        return Err(CliError::Invariant {
            run: "record",
            what: format!("only {} of the {} episodes asked for succeeded", report.episodes, opts.episodes),
        });
    }
    Ok(())
}

/// Records `opts.episodes` successful demonstrations into `opts.out`: the scripted expert's
/// episodes are shown on `progress`, a person's (`--teleop`) on `out`, line by line.
pub fn run(
    opts: &RecordOptions,
    out: &mut impl Write,
    progress: &Progress,
    quit: &Arc<AtomicBool>,
) -> Result<RecordReport, CliError> {
    let profile = Profile::load(&super::run::find_profile(None))?;
    let grid = (opts.camera.1 / 4, opts.camera.0 / 4);
    let earlier = existing(opts, &profile, grid)?;
    let _raw = if opts.teleop {
        writeln!(out, "teleop: {KEYS}\r")?;
        Some(RawMode::enter().map_err(CliError::Terminal)?)
    } else {
        None
    };
    // The camera, in colour half-blocks above the keys (clear the screen once first).
    let view = opts.teleop.then(|| {
        print!("\x1b[2J");
        Arc::new(super::term_view::TermView::start(48, format!("teleop: {KEYS}")))
    });
    let (tap, rerun) = super::rerun::start(opts.rerun.as_ref(), "record")?.unzip();
    let counts = tap.as_ref().map(crate::pipeline::watch::Tap::count_tap);
    let tap = tap.map(|t| Arc::new(Mutex::new(t)));
    let mut report =
        RecordReport { task: opts.task.name(), episodes: 0, tried: 0, frames: 0, outcomes: Vec::new(), rerun: None };
    for seed in layout_seeds(opts, grid) {
        if report.episodes >= opts.episodes || quit.load(Ordering::Acquire) {
            break;
        }
        let mut spec = EpisodeSpec {
            arm: opts.arm,
            counts: counts.clone(),
            ..EpisodeSpec::new(opts.task, seed, opts.camera, grid)
        };
        report.tried += 1;
        let log = Arc::new(Mutex::new(Vec::new()));
        let end = Arc::new(AtomicBool::new(false));
        if opts.teleop {
            spec.max_ticks *= 4; // a person is slower than the script
        }
        let (clock, brain) = demonstrator(opts, &profile, &end, quit, view.as_ref());
        let log_in = log.clone();
        let (noise, rng) = (if opts.teleop { 0.0 } else { opts.noise }, fastrand::Rng::with_seed(spec.seed ^ 0xda27));
        let outcome = episode::run(
            &profile,
            &spec,
            clock,
            |world, target| {
                let mut inner = brain(world.clone(), target);
                if let Some(tap) = &tap {
                    inner = Box::new(crate::pipeline::watch::Watched { inner, tap: tap.clone() });
                }
                Box::new(Recorder { inner, log: log_in, world, target, noise, rng })
            },
            &end,
        )?;
        let samples = std::mem::take(&mut *log.lock().expect("log lock"));
        let success = outcome.success;
        report.outcomes.push(outcome.clone());
        if success {
            let dir = opts.out.join(format!("ep-{:03}", earlier.episodes + report.episodes));
            write_episode(&dir, &samples, opts.camera)?;
            report.episodes += 1;
            report.frames += samples.len();
            // After every episode: an interrupted recording lists exactly its whole episodes.
            write_meta(opts, &profile, grid, &earlier, &report)?;
        }
        tell(opts, &report, &outcome, progress, out)?;
    }
    progress.finish();
    drop((tap, counts));
    report.rerun = rerun.map(super::rerun::Session::finish);
    write_meta(opts, &profile, grid, &earlier, &report)?;
    Ok(report)
}

/// Who acts in an episode and on which clock: the person at the keys in real time
/// (`--teleop`, ending the episode through `end`, the recording through `quit`), else the
/// scripted expert on the fast clock.
fn demonstrator(
    opts: &RecordOptions,
    profile: &Profile,
    end: &Arc<AtomicBool>,
    quit: &Arc<AtomicBool>,
    view: Option<&Arc<super::term_view::TermView>>,
) -> (Arc<dyn Clock>, MakeBrain) {
    if opts.teleop {
        let mut teleop = TeleopBrain::new(end.clone(), quit.clone());
        teleop.view = view.cloned();
        return (Arc::new(RealClock::new()), Box::new(move |_, _| Box::new(teleop) as Box<dyn Brain>));
    }
    let (task, step_mm, descend_within_mm) = (opts.task, profile.safety.step_mm, opts.descend_within_mm);
    (
        Arc::new(FastClock::new()),
        Box::new(move |world, target| {
            Box::new(ExpertBrain { task, world, target, step_mm, descend_within_mm }) as Box<dyn Brain>
        }),
    )
}

/// The recording's progress after an episode: on the progress line, and under the camera for
/// a person at the keys.
fn tell(
    opts: &RecordOptions,
    report: &RecordReport,
    outcome: &EpisodeOutcome,
    progress: &Progress,
    out: &mut impl Write,
) -> Result<(), CliError> {
    let last = if outcome.success { "done" } else { "failed" };
    progress.set_position(report.episodes as u64);
    progress.set_message(format!(
        "{} tried, {} frames; last: {last} in {} ticks",
        report.tried, report.frames, outcome.ticks
    ));
    if opts.teleop {
        write!(
            out,
            "record {}: {}/{} episodes ({} tried, {} frames; last: {last} in {} ticks)\r\n",
            opts.task.name(),
            report.episodes,
            opts.episodes,
            report.tried,
            report.frames,
            outcome.ticks,
        )?;
        out.flush()?;
    }
    Ok(())
}

/// The layouts a run may try, in order: `3 × episodes` of them (a scripted expert that fails
/// a third of its layouts is a bug, not bad luck), consecutive from `--seed` or, with
/// `--spread POOL`, the pool's seeds in spread order.
fn layout_seeds(opts: &RecordOptions, grid: (usize, usize)) -> Vec<u64> {
    let tries = 3 * opts.episodes as u64;
    match opts.spread {
        None => (opts.seed..opts.seed.saturating_add(tries)).collect(),
        Some(pool) => {
            let spec = EpisodeSpec::new(opts.task, opts.seed, opts.camera, grid);
            // A prefix of the spread order, so an --append run sees the same first seeds.
            crate::sim::spread::spread_seeds(opts.task, opts.seed, pool, tries as usize, spec.raster(), spec.order)
        }
    }
}

/// What an output directory already holds.
#[derive(Debug, Default)]
struct Earlier {
    /// Whole episodes (ep-000 … ep-{n−1}).
    episodes: usize,
    /// Their meta.json outcomes (failed tries included).
    outcomes: Vec<serde_json::Value>,
    /// The recording's first layout seed.
    first_seed: Option<u64>,
}

fn refuse(path: &Path, why: impl Into<String>) -> CliError {
    CliError::Path { path: path.to_path_buf(), why: why.into() }
}

/// Checks `opts.out` before anything runs: a fresh directory, or, with `--append`, a
/// recording made with the same settings whose episodes are all whole.
fn existing(opts: &RecordOptions, profile: &Profile, grid: (usize, usize)) -> Result<Earlier, CliError> {
    let dir = &opts.out;
    match super::paths::output_dir("--out", dir)? {
        super::paths::OutDir::Fresh => return Ok(Earlier::default()),
        super::paths::OutDir::Occupied if !opts.append => {
            return Err(refuse(
                dir,
                "--out is not empty; pass --append to add episodes to the recording there, or choose a new directory",
            ))
        }
        super::paths::OutDir::Occupied => {}
    }
    let meta_path = dir.join("meta.json");
    let text = std::fs::read_to_string(&meta_path)
        .map_err(|e| refuse(&meta_path, format!("--append needs the recording's meta.json: {e}")))?;
    let meta: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| refuse(&meta_path, format!("is not valid JSON: {e}")))?;
    let ours = meta_json(opts, profile, grid, opts.seed, 0, &[]);
    for key in [
        "kind",
        "task",
        "source",
        "noise",
        "descend_within_mm",
        "spread_pool",
        "camera",
        "grid",
        "view_mm",
        "rate_hz",
        "step_mm",
        "state",
        "actions",
    ] {
        // A key a recording predates reads as null: push and pick-and-place recorded before the
        // reach expert's descent was recorded still take more episodes; reach does not.
        let (theirs, want) = (meta.get(key).unwrap_or(&serde_json::Value::Null), &ours[key]);
        if theirs != want {
            return Err(refuse(
                &meta_path,
                format!(
                    "`{key}` is {} there but {} for this run; --append only adds episodes recorded the same way",
                    meta.get(key).map_or("absent".into(), |v| v.to_string()),
                    want
                ),
            ));
        }
    }
    let episodes = meta.get("episodes").and_then(|v| v.as_u64()).unwrap_or(0) as usize;
    let whole = (0..).take_while(|i| dir.join(format!("ep-{i:03}")).is_dir()).count();
    if whole != episodes {
        return Err(refuse(
            dir,
            format!("meta.json lists {episodes} episodes but {whole} ep-NNN directories are there"),
        ));
    }
    let outcomes = meta.get("outcomes").and_then(|v| v.as_array()).cloned().unwrap_or_default();
    let seeds: Vec<u64> = outcomes.iter().filter_map(|o| o.get("seed").and_then(|s| s.as_u64())).collect();
    let ours = layout_seeds(opts, grid);
    if let Some(clash) = seeds.iter().find(|&s| ours.contains(s)) {
        let next = seeds.iter().max().map_or(0, |m| m + 1);
        return Err(CliError::Usage {
            flag: "--seed",
            why: format!("layout {clash} is already in {}; append from --seed {next} on", dir.display()),
        });
    }
    let first_seed = meta.get("first_seed").and_then(|v| v.as_u64());
    Ok(Earlier { episodes, outcomes, first_seed })
}

/// Writes the episode into `DIR.partial` and renames it to `dir` once whole, so that an
/// interrupted write never leaves a directory that looks like an episode.
fn write_episode(dir: &Path, samples: &[Sample], camera: (usize, usize)) -> std::io::Result<()> {
    let partial = super::paths::with_suffix(dir, ".partial");
    if partial.exists() {
        std::fs::remove_dir_all(&partial)?;
    }
    write_episode_files(&partial, samples, camera)?;
    std::fs::rename(&partial, dir)
}

fn write_episode_files(dir: &Path, samples: &[Sample], (w, h): (usize, usize)) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let t = samples.len() as u64;
    npy(&dir.join("images.npy"), &[t, h as u64, w as u64, 3], samples.iter().flat_map(|s| s.rgb.iter().copied()))?;
    npy(&dir.join("states.npy"), &[t, 4], samples.iter().flat_map(|s| s.state))?;
    npy(&dir.join("actions.npy"), &[t, 4], samples.iter().flat_map(|s| s.action))?;
    npy(&dir.join("executed.npy"), &[t, 4], samples.iter().flat_map(|s| s.executed))?;
    npy(&dir.join("targets.npy"), &[t, 2], samples.iter().flat_map(|s| s.target))?;
    let t0 = samples.first().map_or(0.0, |s| s.seconds);
    npy(&dir.join("timestamps.npy"), &[t], samples.iter().map(|s| s.seconds - t0))
}

fn write_meta(
    opts: &RecordOptions,
    profile: &Profile,
    grid: (usize, usize),
    earlier: &Earlier,
    report: &RecordReport,
) -> std::io::Result<()> {
    let mut outcomes = earlier.outcomes.clone();
    outcomes.extend(report.outcomes.iter().map(|o| serde_json::to_value(o).expect("outcomes serialise")));
    let first = earlier.first_seed.unwrap_or(opts.seed);
    let meta = meta_json(opts, profile, grid, first, earlier.episodes + report.episodes, &outcomes);
    let text = serde_json::to_string_pretty(&meta).expect("meta serialises");
    super::paths::write_atomically(&opts.out.join("meta.json"), text.as_bytes())
}

/// The expert's descent band as recorded (null where it does not apply: a person at the keys,
/// push, or pick-and-place lowering only once centred, as every pick-and-place recording did
/// before the band applied to it, so those still take more episodes).
fn expert_descent(opts: &RecordOptions, step_mm: [f32; 3]) -> Option<f32> {
    // Within half a step on both axes is "centred": the expert's own band ([`Task::expert`]).
    let centred = opts.descend_within_mm <= step_mm[0].max(step_mm[1]) / 2.0;
    let applies = match opts.task {
        Task::Reach => true,
        Task::PickPlace => !centred,
        Task::Push => false,
    };
    (!opts.teleop && applies).then_some(opts.descend_within_mm)
}

fn meta_json(
    opts: &RecordOptions,
    profile: &Profile,
    grid: (usize, usize),
    first_seed: u64,
    episodes: usize,
    outcomes: &[serde_json::Value],
) -> serde_json::Value {
    let v = TASK_VIEW;
    serde_json::json!({
        "kind": "demonstrations",
        "task": opts.task.name(),
        "source": if opts.teleop { "teleop" } else { "expert" },
        "arm": opts.arm.name(),
        "noise": if opts.teleop { 0.0 } else { opts.noise },
        "descend_within_mm": expert_descent(opts, profile.safety.step_mm),
        "first_seed": first_seed,
        "spread_pool": opts.spread,
        "camera": { "width": opts.camera.0, "height": opts.camera.1 },
        "grid": { "height": grid.0, "width": grid.1 },
        "view_mm": { "x_near": v.x_near, "x_far": v.x_far, "y_left": v.y_left, "y_right": v.y_right },
        "rate_hz": profile.control.rate_hz,
        "step_mm": profile.safety.step_mm,
        "state": ["x", "y", "z", "gripper"],
        "state_units": "cm, gripper 0=open 1=closed",
        "actions": ["dx", "dy", "dz", "gripper"],
        "episodes": episodes,
        "outcomes": outcomes,
    })
}
