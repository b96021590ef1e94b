//! `mial inspect BUNDLE`: what a bundle contains, verified, with its golden parity.

use std::io::Write;
use std::path::Path;

use tract_onnx::prelude::*;

use super::CliError;
use crate::bundle::{Bundle, LocalizationSpec, Precision};
use crate::golden;
use crate::graph::Graph;
use crate::localize::{Kernel, Prior, RefineCentre};

fn facts(g: &Graph) -> (Vec<String>, Vec<String>) {
    let m = g.model();
    let show = |outlets: &[OutletId]| -> Vec<String> {
        outlets
            .iter()
            .map(|o| {
                let name = m.outlet_label(*o).unwrap_or(&m.node(o.node).name);
                let fact = m.outlet_fact(*o).map(|f| format!("{f:?}")).unwrap_or_default();
                format!("{name}: {fact}")
            })
            .collect()
    };
    (show(m.input_outlets().unwrap_or(&[])), show(m.output_outlets().unwrap_or(&[])))
}

/// Prints the report for `dir` (human text, or one JSON object with `json`).
pub fn run(dir: &Path, json: bool, out: &mut impl Write) -> Result<(), CliError> {
    let kernel = Kernel::detect()?;
    let bundle = Bundle::open(dir)?;
    let parity = golden::check(dir, kernel)?;
    // The int8 graph, when there is one, is checked as strictly as the f32 one: it is what
    // `precision = "int8"` would put on the arm.
    let int8 = match bundle.manifest.int8 {
        Some(_) => {
            let b = Bundle::open_with(dir, Precision::Int8)?;
            Some(golden::check_bundle(dir, b, kernel)?.0)
        }
        None => None,
    };
    let m = &bundle.manifest;
    let graphs: Vec<&Graph> =
        [Some(&bundle.vision), bundle.localize.as_ref(), bundle.policy.as_ref()].into_iter().flatten().collect();
    if json {
        let doc = serde_json::json!({
            "bundle": dir.display().to_string(),
            "name": m.name,
            "input": { "width": m.input.width, "height": m.input.height },
            "localization": localization_json(&m.localization),
            "heads": m.heads.iter().map(|h| serde_json::json!({"name": h.name, "values": h.values})).collect::<Vec<_>>(),
            "state_layout": m.state_layout,
            "graphs": graphs.iter().map(|g| { let (i, o) = facts(g); serde_json::json!({"file": g.file(), "nodes": g.model().nodes().len(), "inputs": i, "outputs": o}) }).collect::<Vec<_>>(),
            "files": m.files,
            "checksums": "ok",
            "kernel": kernel.name(),
            "parity": parity,
            "tolerance": parity.tolerance,
            "parity_ok": parity.passes(),
            "int8": m.int8.as_ref().map(|q| serde_json::json!({
                "vision": q.vision, "golden": q.golden, "provenance": q.provenance,
                "parity": int8, "parity_ok": int8.as_ref().map(golden::Parity::passes),
            })),
        });
        writeln!(out, "{doc}")?;
        return verdict(dir, &parity, int8.as_ref());
    }
    writeln!(out, "bundle    {} ({})", m.name, dir.display())?;
    for (k, v) in &m.source {
        writeln!(out, "source    {k} = {v}")?;
    }
    writeln!(
        out,
        "input     x: f32 [1, 3, {}, {}], {:?}, resize {:?}, mean {:?}, std {:?}",
        m.input.height, m.input.width, m.input.channel_order, m.input.resize, m.input.mean, m.input.std
    )?;
    print_localization(out, &m.localization, kernel)?;
    for h in &m.heads {
        writeln!(out, "action    {} ∈ {:?}", h.name, h.values)?;
    }
    if !m.state_layout.is_empty() {
        writeln!(out, "state     c = {:?}", m.state_layout)?;
    }
    for g in &graphs {
        let (i, o) = facts(g);
        writeln!(out, "graph     {} ({} nodes after optimisation)", g.file(), g.model().nodes().len())?;
        writeln!(out, "            in  {}", i.join(", "))?;
        writeln!(out, "            out {}", o.join(", "))?;
    }
    writeln!(out, "checksums {} files, all sha256 match", m.files.len())?;
    print_parity(out, "parity   ", &parity)?;
    if let (Some(q), Some(p)) = (&m.int8, &int8) {
        let prov: Vec<String> = q.provenance.iter().map(|(k, v)| format!("{k} = {v}")).collect();
        writeln!(out, "int8      {} (golden {}): {}", q.vision, q.golden, prov.join(", "))?;
        print_parity(out, "          ", p)?;
    }
    verdict(dir, &parity, int8.as_ref())
}

/// The localization lines of `mial inspect`: the layer, its prior, the refinement and the
/// tracking the manifest asks for.
fn print_localization(out: &mut impl Write, loc: &LocalizationSpec, kernel: Kernel) -> Result<(), CliError> {
    match loc {
        LocalizationSpec::SpatialSoftmax(s) => {
            writeln!(
                out,
                "localize  spatial softmax on {}×{} cells, {} channel(s), weights {:?}",
                s.height, s.width, s.channels, s.weights
            )?;
            let prior = match &s.prior {
                Prior::None => "none".to_string(),
                Prior::OneHot(t) => format!("one-hot ({} learned cell values)", t.len()),
                Prior::Coord { a, b } => format!("coord (a = {a}, b = {b})"),
                Prior::Score { weight } => format!("score (weight {weight}, order {})", s.order.name()),
            };
            writeln!(out, "          prior {prior}; kernel {}", kernel.name())?;
            if let Some(r) = &s.refine {
                let side = 2 * r.radius + 1;
                let at = match r.centre {
                    RefineCentre::F => "f",
                    RefineCentre::Peak => "the most probable cell",
                };
                writeln!(out, "          f refined in the {side}×{side} cells around {at}, weights {:?}", r.weights)?;
            }
            if let Some(t) = &s.track {
                let (a, sigma) = (t.weight, t.sigma);
                writeln!(out, "          the last frame's instance kept ahead: +{a}·exp(−d²/2σ²), σ {sigma} cells")?;
            }
        }
        LocalizationSpec::Regression { method } => writeln!(out, "localize  regression inside vision.onnx ({method})")?,
    }
    Ok(())
}

fn print_parity(out: &mut impl Write, lead: &str, p: &golden::Parity) -> Result<(), CliError> {
    let d = &p.max_diff;
    writeln!(
        out,
        "{lead} {} golden case(s) at {}: max |Δx| {:.1e}, |Δg| {:.1e}, |Δf| {:.1e}, Δlogits (relative, on PyTorch's f) {:.1e} ({:.1e} on mial's f), kernel vs localize.onnx {:.1e}, actions equal {}/{} → {}",
        p.cases, p.precision.name(), d.x, d.g, d.f, d.logits, p.logits_chained, p.kernel_vs_graph, p.actions_equal, p.cases,
        if p.passes() { "OK" } else { "FAIL" }
    )?;
    Ok(())
}

/// A failed parity is a failed inspection: the exit status says so, not only the text.
fn verdict(dir: &Path, parity: &golden::Parity, int8: Option<&golden::Parity>) -> Result<(), CliError> {
    crate::swap::SwapError::from_parity(dir, parity)?;
    Ok(int8.map(|p| crate::swap::SwapError::from_parity(dir, p)).transpose().map(|_| ())?)
}

fn localization_json(l: &LocalizationSpec) -> serde_json::Value {
    match l {
        LocalizationSpec::SpatialSoftmax(s) => serde_json::json!({
            "kind": "spatial-softmax", "prior": s.prior.name(), "order": s.order.name(),
            "channels": s.channels, "height": s.height, "width": s.width, "weights": s.weights,
        }),
        LocalizationSpec::Regression { method } => serde_json::json!({ "kind": "regression", "method": method }),
    }
}
