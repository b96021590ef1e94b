//! `mial infer BUNDLE IMAGE`: one image through the whole model path.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::CliError;
use crate::bundle::Bundle;
use crate::engine::Engine;
use crate::heatmap;
use crate::localize::{Kernel, Order};
use crate::policy::{Draw, Sampling};

/// Options of `mial infer`.
#[derive(Debug, Clone, Default)]
pub struct InferOptions {
    /// Robot state c (defaults to zeros of the bundle's layout).
    pub state: Option<Vec<f32>>,
    /// Print one JSON object instead of text.
    pub json: bool,
    /// Write the input | g | ĝ figure here.
    pub heatmap: Option<PathBuf>,
    /// Deploy-time preference order (score-map bundles).
    pub order: Option<Order>,
    /// Sampling temperature; greedy when absent.
    pub temperature: Option<f32>,
    /// Seed of temperature sampling.
    pub seed: u64,
}

/// Runs `image` through the bundle in `dir` and reports.
pub fn run(dir: &Path, image: &Path, opts: &InferOptions, out: &mut impl Write) -> Result<(), CliError> {
    let kernel = Kernel::detect()?;
    if let Some(path) = &opts.heatmap {
        super::paths::output_file("--heatmap", path, &["png"])?;
    }
    let img = super::paths::read_image(image)?;
    let bundle = Bundle::open(dir)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let layout = bundle.manifest.state_layout.clone();
    let state = opts.state.clone().unwrap_or_else(|| vec![0.0; layout.len()]);
    if state.len() != layout.len() {
        return Err(CliError::Usage {
            flag: "--state",
            why: format!("has {} values; this bundle's state is {:?}", state.len(), layout),
        });
    }
    let sampling = match opts.temperature {
        Some(t) => Draw::new(t, opts.seed).map_err(|why| CliError::Usage { flag: "--temperature", why })?.sampling(),
        None => Sampling::Greedy,
    };
    let mut engine = Engine::new(bundle, kernel, sampling);
    if let Some(order) = opts.order {
        let loc = engine
            .localizer_mut()
            .ok_or(CliError::Usage { flag: "--order", why: "this bundle has no spatial-softmax layer".into() })?;
        loc.set_order(order).map_err(|e| CliError::Usage { flag: "--order", why: e.to_string() })?;
    }
    // One untimed step first: tract's first run pays for lazy initialisation.
    engine.step(img.as_raw(), w, h, &state)?;
    engine.reset(); // the measured step locates the image on its own, as the first did
    let step = engine.step(img.as_raw(), w, h, &state)?;
    let (px, py) = (step.f[0] * w as f32, step.f[1] * h as f32);
    let heads = &engine.manifest().heads;
    if let Some(path) = &opts.heatmap {
        let loc = engine
            .localizer()
            .ok_or(CliError::Usage { flag: "--heatmap", why: "regression bundles have no feature map".into() })?;
        let grid = loc.grid();
        heatmap::write(path, img.as_raw(), w, h, step.f, engine.feature_map(), loc.heat(), grid.height, grid.width)
            .map_err(|source| CliError::Image { path: path.clone(), source })?;
    }
    let t = step.timings;
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    if opts.json {
        let actions: Vec<_> = step
            .actions
            .iter()
            .zip(heads)
            .map(|(a, h)| serde_json::json!({"name": h.name, "value": a.value, "index": a.index, "probs": &a.probs[..a.classes]}))
            .collect();
        let doc = serde_json::json!({
            "image": image.display().to_string(), "width": w, "height": h,
            "keypoint_px": [px, py], "f": step.f, "actions": actions,
            "kernel": kernel.name(),
            "order": engine.localizer().map(|l| l.order().name()),
            "timings_ms": {"preprocess": ms(t.preprocess), "vision": ms(t.vision), "localize": ms(t.localize), "policy": ms(t.policy), "total": ms(t.total())},
        });
        writeln!(out, "{doc}")?;
        return Ok(());
    }
    writeln!(out, "keypoint  ({px:.1}, {py:.1}) px in {w}×{h}   f = ({:.4}, {:.4})", step.f[0], step.f[1])?;
    for (a, h) in step.actions.iter().zip(heads) {
        let probs: Vec<String> = h.values.iter().zip(&a.probs).map(|(v, p)| format!("{v:+}: {p:.3}")).collect();
        writeln!(out, "action    {:<8} = {:+}   p = [{}]", h.name, a.value, probs.join(", "))?;
    }
    writeln!(
        out,
        "timings   preprocess {:.3} ms, vision {:.3} ms, localize {:.4} ms ({}), policy {:.3} ms, total {:.3} ms",
        ms(t.preprocess),
        ms(t.vision),
        ms(t.localize),
        kernel.name(),
        ms(t.policy),
        ms(t.total())
    )?;
    if let Some(path) = &opts.heatmap {
        writeln!(out, "heatmap   {}", path.display())?;
    }
    Ok(())
}
