//! The `mial` binary: parse the command line, call the library, map errors to exit codes.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use mial::cli::{self, infer::InferOptions, CliError};
use mial::localize::Order;

/// mial runs multi-instance-aware imitation-learning policies (a CNN, a spatial softmax
/// with a score map, an autoregressive MLP) exported from PyTorch to ONNX, with tract.
#[derive(Parser)]
#[command(version, about, long_about = None, after_help = "Environment:\n  MIAL_LOCALIZE_KERNEL=scalar|avx2|avx512|neon|auto   force a localization kernel (default: auto, the best this CPU runs)")]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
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
}

fn parse_order(s: &str) -> Result<Order, String> {
    Order::from_name(s).ok_or_else(|| format!("expected one of {}", Order::NAMES.join(", ")))
}

fn run(args: Args) -> Result<(), CliError> {
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    match args.command {
        Command::Inspect { bundle, json } => cli::inspect::run(&bundle, json, &mut out),
        Command::Infer { bundle, image, state, json, heatmap, order, temperature, seed } => {
            let opts = InferOptions { state, json, heatmap, order, temperature, seed };
            cli::infer::run(&bundle, &image, &opts, &mut out)
        }
    }?;
    out.flush()?;
    Ok(())
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        // A closed pipe (`mial inspect … | head`) is not an error.
        Err(CliError::Io(e)) if e.kind() == std::io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("mial: {e}");
            ExitCode::FAILURE
        }
    }
}
