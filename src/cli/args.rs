//! The command line: every subcommand and flag, each flag's own validation (clap value parsers
//! below), and the help that teaches them. Checks that involve two flags live with their
//! subcommand (`super::soak`, `super::synth`); nothing here runs anything.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

use crate::bundle::Precision;
use crate::localize::Order;

/// mial runs multi-instance-aware imitation-learning policies (a CNN, a spatial softmax
/// with a score map, an autoregressive MLP) exported from PyTorch to ONNX, with tract.
#[derive(Parser)]
#[command(version, about, long_about = None, after_help = "Environment:\n  MIAL_LOCALIZE_KERNEL=scalar|avx2|avx512|neon|auto   force a localization kernel (default: auto, the best this CPU runs)\n  MIAL_THREADS=N   threads for tract's matrix products (needs the `multithread` feature; default: every core but one with it, 1 without)\n  MIAL_KEEP_HEAP=0   return freed memory to the system each frame (glibc default; slower, see docs/performance.md)\n  MIAL_FUSED_ELU=0   run ONNX Elu as tract expands it instead of mial's fused kernel (for comparisons)")]
pub struct Args {
    /// What to do; without one, `mial` runs the simulated arm (`mial run`).
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The subcommands.
#[derive(Subcommand)]
pub enum Command {
    /// Verify a model bundle and show its graphs, shapes, localization parameters and golden parity.
    ///
    /// Every file's sha256 is checked, every graph is loaded by tract and checked against the
    /// manifest, and the PyTorch golden pairs are run through the full runtime path.
    Inspect {
        /// Bundle directory (holds manifest.toml).
        bundle: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Run one image through the model: keypoint, action probabilities, sampled actions, timings.
    ///
    /// Example: mial infer models/paper-score-120 models/paper-score-120/golden/00/image.png --heatmap fig.png
    Infer {
        /// Bundle directory.
        bundle: PathBuf,
        /// PNG or JPEG image; resized only if the bundle's resize rule allows it.
        image: PathBuf,
        /// Robot state c as comma-separated numbers in the bundle's layout (default: zeros).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        state: Option<Vec<f32>>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Write the input | g | ĝ figure (as in the paper's figures) to this PNG.
        #[arg(long, value_name = "OUT.png")]
        heatmap: Option<PathBuf>,
        /// Preference order of the score map (score-prior bundles only; default: the bundle's).
        #[arg(long, value_parser = parse_order)]
        order: Option<Order>,
        /// Sample with this temperature instead of taking the most probable action.
        #[arg(long)]
        temperature: Option<f32>,
        /// Seed of temperature sampling.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Time the model path on this machine: p50/p99 per stage over RUNS steps of a golden case.
    ///
    /// Example: mial bench models/paper-score-120 --runs 200
    Bench {
        /// Bundle directory.
        bundle: PathBuf,
        /// Timed steps (a tenth more run first as warm-up).
        #[arg(long, default_value_t = 100)]
        runs: usize,
        /// Vision graph: f32 (vision.onnx) or int8 (the bundle's quantized graph).
        #[arg(long, default_value = "f32", value_parser = parse_precision)]
        precision: Precision,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Drive the arm: camera → model → safety → serial at the profile's rate (default 5 Hz).
    ///
    /// With no arguments, runs the simulated Dobot of firmware-config/sim.toml on the bundled
    /// model. Ctrl-C stops the arm and leaves the gripper as the profile's robot.on_stop says.
    /// A tick whose command is not ready before the next tick is a miss: the arm holds and the
    /// late command is never sent. SIGHUP re-reads the profile and swaps in its bundle.
    ///
    /// Examples:
    ///   mial run                                   # simulated arm, live status, summary
    ///   mial run --ticks 10000 --fast --json       # faster than real time, one JSON object
    ///   mial run --config firmware-config/dobot-magician.toml
    #[command(verbatim_doc_comment)]
    Run {
        /// Deployment profile (default: firmware-config/sim.toml).
        #[arg(long, value_name = "PROFILE.toml")]
        config: Option<PathBuf>,
        /// Stop after N ticks (default: until Ctrl-C).
        #[arg(long, value_name = "N")]
        ticks: Option<u64>,
        /// Skip idle time between ticks (simulation only): faster than real time, same deadlines.
        #[arg(long)]
        fast: bool,
        /// Print one JSON object at the end (ticks, misses, drops, per-stage latencies).
        #[arg(long)]
        json: bool,
        /// Swap in the bundle whenever its directory changes (checked, golden-tested and warmed
        /// up off the hot threads; a failing bundle is refused and the running model keeps
        /// the arm). SIGHUP does the same on demand, re-reading the profile's model.bundle.
        #[arg(long)]
        watch: bool,
        /// Record every step to this Rerun file (camera, g, ĝ, f, arm, actions and their
        /// probabilities, stage latencies, misses and holds, model swaps; needs the `rerun`
        /// cargo feature).
        #[arg(long, value_name = "FILE.rrd", conflicts_with = "rerun_connect")]
        rerun: Option<PathBuf>,
        /// Stream the same to a live Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy.
        #[arg(long, value_name = "ADDR")]
        rerun_connect: Option<String>,
    },
    /// Soak the loop on the simulated arm while faults are injected, and count what must not happen.
    ///
    /// Faults (windows of 3–12 ticks, seeded): camera stall, garbage frames, camera lost and
    /// back; for the Magician serial unplugged and back, garbage bytes, partial packets, late
    /// and missing replies; for the MotoMini lost, duplicated, late and reordered UDP replies,
    /// another request id, truncated datagrams, the servo dropping out and remote mode left;
    /// an arm alarm; inference spikes past the deadline; a corrupt bundle offered for swapping. Reports commands outside the box (counted by the simulated arm), steps cut
    /// at the tick's end (never sent late), panics, ticks to recover after each fault, and
    /// whether it ended safe.
    /// Runs faster than real time on a small bundle (default models/parity-score).
    Soak {
        /// Ticks to run.
        #[arg(long, default_value_t = 10_000)]
        ticks: u64,
        /// Comma-separated faults, or `all` (every fault of the arm).
        #[arg(long, default_value = "all")]
        faults: String,
        /// The simulated arm: magician (serial) or motomini (HSES over UDP).
        #[arg(long, default_value = "magician", value_parser = parse_arm)]
        arm: crate::sim::arms::SimArm,
        /// Seed of the layout and the fault plan.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Bundle driving the arm.
        #[arg(long)]
        bundle: Option<PathBuf>,
        /// Tick rate in Hz, above 0 and at most 1000 (default: the sim profile's).
        #[arg(long, value_parser = parse_rate)]
        rate: Option<f64>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Record task demonstrations on the simulated arm, through the real loop and serial link.
    ///
    /// Tasks (the paper's Section IV-B), each with 2–3 apples and 1–2 distractors; the target is
    /// the apple first in raster order of the camera image (the farthest from the base):
    ///
    ///   reach       put the tip within 2 cm of the target
    ///   push        push the target at least 30 cm sideways (toward −y, the image's right)
    ///   pick-place  pick it by suction and put it down at the table's right edge (y ≤ −150 mm)
    ///
    /// The scripted expert acts on the simulator's true state; `--teleop` hands the keyboard to
    /// you instead (real time). Only successful episodes are written, in the data contract:
    /// DIR/meta.json and DIR/ep-NNN/{images,states,actions,timestamps,targets}.npy.
    #[command(verbatim_doc_comment, after_help = format!("Teleop keys: {}", super::teleop::KEYS))]
    Record {
        /// reach, push or pick-place.
        #[arg(long, value_parser = parse_task)]
        task: crate::sim::task::Task,
        /// Successful episodes to write.
        #[arg(long, default_value_t = 15)]
        episodes: usize,
        /// Seed of the first layout (episode i uses seed + i).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Choose the layouts from the POOL seeds from --seed on so that their targets spread
        /// over the table, as an operator arranges demonstrations (farthest-point order on the
        /// target's position; a failed layout gives way to the next-farthest). Without it the
        /// layouts are consecutive, and under raster order their targets are nearly always the
        /// far apples. Keep the pool clear of the layouts you evaluate on (`mial eval
        /// rollout` starts at 1000). Scripted expert only.
        #[arg(long, value_name = "POOL", conflicts_with = "teleop", value_parser = clap::value_parser!(u64).range(1..=100_000))]
        spread: Option<u64>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Drive the arm from the keyboard (needs a terminal) instead of the scripted expert.
        #[arg(long)]
        teleop: bool,
        /// Camera size WxH (multiples of 4: the Fig. 2 trunk quarters it).
        #[arg(long, default_value = "96x96", value_parser = parse_size)]
        size: (usize, usize),
        /// Probability per tick of sending the arm a random dx, dy instead of the expert's, while
        /// recording the expert's (DART): the demonstrations then show recoveries. Applies while
        /// the tip is clear of the objects (25 mm up). 0 to 1.
        #[arg(long, default_value_t = 0.0, value_parser = parse_probability)]
        noise: f64,
        /// Reach and pick-and-place: the expert starts down once the tip is this close to the
        /// target on both table axes, in mm, still correcting on the way down (as a person at
        /// the keys does; reach asks for 2 cm, and the grasp closes only once centred). 5 or
        /// less: only once centred to half a 10 mm step. 0 to 20. Default: 15 for reach, 0 for
        /// pick-and-place; push always lowers behind its object once centred.
        #[arg(long, value_name = "MM", value_parser = parse_descent)]
        descend_within: Option<f32>,
        /// Add episodes to the recording already in --out (numbering continues; its task,
        /// camera, rate, step, noise and descent must match, and --seed must not repeat its layouts).
        /// Without it a non-empty --out is refused.
        #[arg(long)]
        append: bool,
        /// The simulated arm: magician (serial) or motomini (HSES over UDP).
        #[arg(long, default_value = "magician", value_parser = parse_arm)]
        arm: crate::sim::arms::SimArm,
        /// Record every step to this Rerun file (camera, arm, actions, the loop's counters;
        /// needs the `rerun` cargo feature).
        #[arg(long, value_name = "FILE.rrd", conflicts_with = "rerun_connect")]
        rerun: Option<PathBuf>,
        /// Stream the same to a live Rerun viewer (with --teleop: the camera and the arm live).
        #[arg(long, value_name = "ADDR")]
        rerun_connect: Option<String>,
    },
    /// Render synthetic data sets (mial owns all synthetic data; the trainer reads what it writes).
    #[command(subcommand)]
    Synth(SynthCommand),
    /// Evaluate a bundle through the runtime on freshly rendered data.
    #[command(subcommand)]
    Eval(EvalCommand),
    /// Print a shell completion script, e.g. `mial completions bash > /etc/bash_completion.d/mial`.
    Completions {
        /// bash, zsh, fish, elvish or powershell.
        shell: clap_complete::Shell,
    },
    /// Print the man page (roff), e.g. `mial man > /usr/local/share/man/man1/mial.1`.
    Man,
}

/// `mial synth` data sets.
#[derive(Subcommand)]
pub enum SynthCommand {
    /// Apple/distractor emoji scenes of the paper's Table I: images.npy, labels.npy, apples.npy, meta.json.
    ///
    /// train: 1–2 apples, 0–2 distractors, never in the bottom-right quadrant.
    /// test: 1–3 apples, 0–2 distractors, anywhere. Scene i depends only on (seed, i).
    Localization {
        /// train or test.
        #[arg(long, value_parser = ["train", "test"])]
        split: String,
        /// Number of scenes.
        #[arg(long)]
        n: usize,
        /// Stream seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Image side in pixels (a multiple of 4; sprites are 3/16 of it).
        #[arg(long, default_value_t = 64)]
        size: u32,
        /// Also write the first K scenes as scene-NNNN.png.
        #[arg(long, value_name = "K", default_value_t = 0)]
        png: usize,
    },
}

/// `mial eval` evaluations.
#[derive(Subcommand)]
pub enum EvalCommand {
    /// Localization accuracy (hit: |dx| < 8 px and |dy| < 8 px) on N fresh test scenes.
    Localization {
        /// Bundle directory.
        #[arg(long)]
        bundle: PathBuf,
        /// Number of test scenes.
        #[arg(long, default_value_t = 4096)]
        n: usize,
        /// Test-stream seed (use seeds the training data did not).
        #[arg(long, default_value_t = 1000)]
        seed: u64,
        /// Only scenes with exactly K apples (3: the paper's Fig. 7 generalisation).
        #[arg(long, value_name = "K")]
        apples: Option<usize>,
        /// Vision graph: f32 (vision.onnx) or int8 (the bundle's quantized graph).
        #[arg(long, default_value = "f32", value_parser = parse_precision)]
        precision: Precision,
        /// Print one JSON object (accuracy as a fraction).
        #[arg(long)]
        json: bool,
    },
    /// Closed-loop task success: camera → model → serial → simulated arm, one layout per episode.
    ///
    /// Each episode ends at success or at the task's tick limit (reach 50, push 90,
    /// pick-place 90 ticks at 5 Hz). Idle time between ticks is skipped; the model runs in
    /// real time, so deadline misses are real. Reports the success rate, ticks per episode,
    /// misses, and how often the arm went for the instance the preference order names.
    Rollout {
        /// reach, push or pick-place.
        #[arg(long, value_parser = parse_task)]
        task: crate::sim::task::Task,
        /// Bundle directory.
        #[arg(long)]
        bundle: PathBuf,
        /// Episodes.
        #[arg(long, default_value_t = 20)]
        episodes: usize,
        /// Seed of the first layout (use seeds the demonstrations did not).
        #[arg(long, default_value_t = 1000)]
        seed: u64,
        /// Deploy-time preference order (raster, column-major, reverse-raster); the target
        /// becomes the instance this order names. Default: the bundle's.
        #[arg(long, value_parser = parse_order)]
        order: Option<Order>,
        /// Write every tick of each failed episode as DIR/TASK-seed-S/tick-NNN.png (frame, g, ĝ),
        /// with DIR/TASK-seed-S/ticks.csv: each tick's state, f and command.
        #[arg(long, value_name = "DIR")]
        record_frames: Option<PathBuf>,
        /// The simulated arm: magician (serial) or motomini (HSES over UDP).
        #[arg(long, default_value = "magician", value_parser = parse_arm)]
        arm: crate::sim::arms::SimArm,
        /// Vision graph: f32 (vision.onnx) or int8 (the bundle's quantized graph, held to
        /// its own golden parity first).
        #[arg(long, default_value = "f32", value_parser = parse_precision)]
        precision: Precision,
        /// Draw each action from softmax(logits / T) instead of taking the most probable one
        /// (paper eq. 1 is a distribution). A greedy policy can lock into a 2-3 tick cycle
        /// when its own arm moves f; a draw breaks it. Reruns repeat (see --sample-seed).
        #[arg(long, value_name = "T")]
        temperature: Option<f32>,
        /// Seed of the --temperature draw, one generator over the episodes in order; default:
        /// --seed. Another value draws again on the same layouts.
        #[arg(long, value_name = "S", requires = "temperature")]
        sample_seed: Option<u64>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
        /// Record every step to this Rerun file (camera, g, ĝ, f, arm, actions and their
        /// probabilities, stage latencies, misses and holds; needs the `rerun` cargo feature).
        #[arg(long, value_name = "FILE.rrd", conflicts_with = "rerun_connect")]
        rerun: Option<PathBuf>,
        /// Stream the same to a live Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy.
        #[arg(long, value_name = "ADDR")]
        rerun_connect: Option<String>,
    },
}

/// `--precision`: f32 or int8.
pub fn parse_precision(s: &str) -> Result<Precision, String> {
    Precision::from_name(s).ok_or_else(|| format!("expected one of {}", Precision::NAMES.join(", ")))
}

/// `--arm`: a simulated arm by name.
pub fn parse_arm(s: &str) -> Result<crate::sim::arms::SimArm, String> {
    use crate::sim::arms::SimArm;
    SimArm::from_name(s).ok_or_else(|| format!("expected one of {}", SimArm::NAMES.join(", ")))
}

/// `--task`: a task by name.
pub fn parse_task(s: &str) -> Result<crate::sim::task::Task, String> {
    use crate::sim::task::Task;
    Task::from_name(s).ok_or_else(|| format!("expected one of {}", Task::NAMES.join(", ")))
}

/// `--size WxH` of a camera: multiples of 4 from 16 to 512.
pub fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("`{s}`: expected WxH, multiples of 4 from 16 to 512, e.g. 96x96");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (w, h): (usize, usize) = (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?);
    let ok = |v: usize| (16..=512).contains(&v) && v.is_multiple_of(4);
    if ok(w) && ok(h) {
        Ok((w, h))
    } else {
        Err(bad())
    }
}

/// A probability from 0 to 1.
pub fn parse_probability(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(p) if (0.0..=1.0).contains(&p) => Ok(p),
        _ => Err(format!("`{s}`: expected a probability from 0 to 1, e.g. 0.2")),
    }
}

/// `--descend-within`: mm in [0, 20] (beyond the reach tolerance the expert would start down
/// where reaching straight down cannot succeed).
pub fn parse_descent(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(mm) if (0.0..=crate::sim::task::REACH_TOLERANCE_MM).contains(&mm) => Ok(mm),
        _ => Err(format!("`{s}`: expected a distance in mm from 0 to 20, e.g. 15")),
    }
}

/// `--rate`: Hz in (0, 1000].
pub fn parse_rate(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(r) if r > 0.0 && r <= 1000.0 => Ok(r),
        _ => Err(format!("`{s}`: expected a rate in Hz above 0 and at most 1000, e.g. 5")),
    }
}

/// `--order`: a preference order by name.
pub fn parse_order(s: &str) -> Result<Order, String> {
    Order::from_name(s).ok_or_else(|| format!("expected one of {}", Order::NAMES.join(", ")))
}
