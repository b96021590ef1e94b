//! From a parsed command line to the subcommand that runs it: one call per subcommand, no
//! validation and no printing of its own (those live in `args` and in each subcommand).

use std::io::Write;
use std::path::PathBuf;

use clap::CommandFactory;

use super::args::{Args, Command, EvalCommand, SynthCommand};
use super::{infer::InferOptions, CliError};
use crate::synth::Split;

/// Runs what `args` asks for; without a subcommand, `mial run` on the simulated arm.
pub fn run(args: Args, out: &mut impl Write) -> Result<(), CliError> {
    let command = args.command.unwrap_or(Command::Run {
        config: None,
        ticks: None,
        fast: false,
        json: false,
        watch: false,
        rerun: None,
        rerun_connect: None,
    });
    match command {
        Command::Inspect { bundle, json } => super::inspect::run(&bundle, json, out),
        Command::Infer { bundle, image, state, json, heatmap, order, temperature, seed } => {
            let opts = InferOptions { state, json, heatmap, order, temperature, seed };
            super::infer::run(&bundle, &image, &opts, out)
        }
        Command::Run { config, ticks, fast, json, watch, rerun, rerun_connect } => {
            let rerun = super::rerun::target(rerun, rerun_connect);
            super::run::run(&super::run::RunOptions { config, ticks, json, fast, watch, rerun }, out)
        }
        Command::Soak { ticks, faults, arm, seed, bundle, rate, json } => {
            let faults = super::soak::parse_faults(&faults, arm)?;
            let bundle =
                bundle.unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/parity-score"));
            super::soak::command(
                &super::soak::SoakOptions { ticks, faults, arm, seed, bundle, rate_hz: rate, json },
                out,
            )
        }
        Command::Bench { bundle, runs, precision, json } => super::bench::run(&bundle, runs, precision, json, out),
        Command::Synth(SynthCommand::Localization { split, n, seed, out: dir, size, png }) => {
            let split = if split == "train" { Split::Train } else { Split::Test };
            super::synth::command(&super::synth::SynthOptions { split, n, seed, out: &dir, size, png }, out)
        }
        Command::Record {
            task,
            episodes,
            seed,
            spread,
            out: dir,
            teleop,
            size,
            noise,
            descend_within,
            append,
            arm,
            rerun,
            rerun_connect,
        } => {
            let rerun = super::rerun::target(rerun, rerun_connect);
            let opts = super::record::RecordOptions {
                task,
                episodes,
                seed,
                spread,
                out: dir,
                teleop,
                camera: size,
                noise,
                descend_within_mm: descend_within.unwrap_or(task.default_descent_mm()),
                append,
                arm,
                rerun,
            };
            super::record::command(&opts, out)
        }
        Command::Eval(EvalCommand::Rollout {
            task,
            bundle,
            episodes,
            seed,
            order,
            record_frames,
            arm,
            precision,
            temperature,
            sample_seed,
            json,
            rerun,
            rerun_connect,
        }) => {
            let rerun = super::rerun::target(rerun, rerun_connect);
            let opts = super::rollout::RolloutOptions {
                task,
                bundle,
                episodes,
                seed,
                order,
                record_frames,
                arm,
                precision,
                temperature,
                sample_seed,
                rerun,
            };
            super::rollout::command(&opts, json, out)
        }
        Command::Eval(EvalCommand::Localization { bundle, n, seed, apples, precision, json }) => {
            super::eval::command(&bundle, n, seed, apples, precision, json, out)
        }
        Command::Completions { shell } => {
            clap_complete::generate(shell, &mut Args::command(), "mial", out);
            Ok(())
        }
        Command::Man => Ok(clap_mangen::Man::new(Args::command()).render(out)?),
    }?;
    out.flush()?;
    Ok(())
}
