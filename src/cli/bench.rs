//! `mial bench BUNDLE`: medians of the model path on this machine, stage by stage.
//!
//! Criterion (`cargo bench`) is the tool for comparing code changes; this command is for a
//! deployment target: it needs only the binary and a bundle, and its JSON is what
//! `models/train/compare_vision.sh` divides by onnxruntime's figure.

use std::io::Write;
use std::path::Path;
use std::time::Duration;

use super::CliError;
use crate::bundle::{Bundle, Precision};
use crate::engine::Engine;
use crate::golden::load_cases;
use crate::localize::Kernel;
use crate::policy::Sampling;
use crate::progress::Progress;

fn percentile(sorted: &[Duration], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize].as_secs_f64() * 1e3
}

/// Runs the bundle's first golden case `runs` times after `runs / 10` warm-up steps.
pub fn run(dir: &Path, runs: usize, precision: Precision, json: bool, out: &mut impl Write) -> Result<(), CliError> {
    if runs == 0 {
        return Err(CliError::Usage { flag: "--runs", why: "must be at least 1".into() });
    }
    let kernel = Kernel::detect()?;
    let bundle = Bundle::open_with(dir, precision)?;
    let case = load_cases(dir, &bundle.manifest)?
        .into_iter()
        .next()
        .ok_or(CliError::Usage { flag: "BUNDLE", why: "has no golden case to time".into() })?;
    let state = case.state.clone().unwrap_or_else(|| vec![0.0; bundle.manifest.state_layout.len()]);
    let mut engine = Engine::new(bundle, kernel, Sampling::Greedy);
    let mut stages: [Vec<Duration>; 5] = Default::default();
    let total = (runs + runs / 10) as u64;
    let progress = if json { Progress::hidden() } else { Progress::new(total, "bench steps") };
    for i in 0..runs + runs / 10 {
        let t = engine.step(&case.rgb, case.width, case.height, &state)?.timings;
        if i >= runs / 10 {
            for (v, d) in stages.iter_mut().zip([t.preprocess, t.vision, t.localize, t.policy, t.total()]) {
                v.push(d);
            }
        }
        progress.inc();
    }
    progress.finish();
    let names = ["preprocess", "vision", "localize", "policy", "total"];
    let mut doc = serde_json::Map::new();
    for (name, v) in names.iter().zip(stages.iter_mut()) {
        v.sort();
        let (p50, p99) = (percentile(v, 0.5), percentile(v, 0.99));
        doc.insert(format!("{name}_ms"), serde_json::json!({"p50": p50, "p99": p99, "max": percentile(v, 1.0)}));
        if !json {
            writeln!(out, "{name:<10} p50 {p50:9.4} ms   p99 {p99:9.4} ms")?;
        }
    }
    let share = {
        let v = |i: usize| percentile(&stages[i], 0.5);
        (v(0) + v(2) + v(3)) / v(1)
    };
    if json {
        doc.insert("runs".into(), runs.into());
        doc.insert("kernel".into(), kernel.name().into());
        doc.insert("hand_written_share_of_vision".into(), share.into());
        writeln!(out, "{}", serde_json::Value::Object(doc))?;
    } else {
        writeln!(
            out,
            "kernel {}; preprocess + localize + policy = {:.2} % of vision (medians)",
            kernel.name(),
            share * 100.0
        )?;
    }
    Ok(())
}
