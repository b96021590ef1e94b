//! The optional int8 vision graph (`[int8]`, `model.precision = "int8"`): it is held to its own
//! golden outputs (onnxruntime's, computed independently of tract) before it may drive an arm,
//! and a profile that asks for it gets it or a refusal, never the f32 graph silently. The
//! parity of every committed int8 graph is in `parity.rs`.

use std::path::Path;

use mial::bundle::{Bundle, BundleError, Manifest, Precision};
use mial::config::Profile;
use mial::golden;
use mial::localize::Kernel;
use mial::rig::{Rig, RigError};
use mial::swap::SwapError;

use crate::util::{edit_onnx, fill_tensor, initializer, Scratch};

/// The sim profile driving `bundle` (96×96, as the Table II bundles take) at `precision`.
fn profile(bundle: &Path, precision: &str) -> Result<Profile, mial::config::ConfigError> {
    let sim = Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware-config/sim.toml");
    let text = std::fs::read_to_string(&sim)
        .unwrap()
        .replacen(
            "bundle = \"../models/paper-score-120\"",
            &format!("bundle = {:?}\nprecision = {precision:?}", bundle.display().to_string()),
            1,
        )
        .replacen("width = 120", "width = 96", 1)
        .replacen("height = 120", "height = 96", 1);
    Profile::parse(&text, &sim)
}

fn start_up(bundle: &Path, precision: &str) -> Result<(), RigError> {
    Rig::open(&profile(bundle, precision).unwrap(), Some(1)).map(|_| ())
}

#[test]
fn an_int8_graph_with_a_wrong_scale_is_refused_and_the_f32_graph_still_starts() {
    let s = Scratch::of("il-reach-score");
    // The input's quantization step ten times too coarse: every file still matches its sha256.
    edit_onnx(&s, "vision-int8.onnx", |m| fill_tensor(initializer(m, "x_scale"), 0.08));
    let p =
        golden::check_bundle(&s.dir, Bundle::open_with(&s.dir, Precision::Int8).unwrap(), Kernel::Scalar).unwrap().0;
    assert!(!p.passes() && p.max_diff.g > golden::INT8_TOLERANCE.g, "{p:?}");
    assert_eq!(p.tolerance, golden::INT8_TOLERANCE);
    let e = start_up(&s.dir, "int8").expect_err("a wrong int8 graph must not drive the arm");
    assert!(matches!(e, RigError::Model(SwapError::ParityMismatch { .. })), "{e}");
    // The f32 path reads nothing of [int8]'s graph, so the same bundle starts at f32.
    start_up(&s.dir, "f32").unwrap();
}

#[test]
fn asking_for_int8_from_a_bundle_without_one_is_refused_by_name() {
    let dir = crate::util::model("il-push-score");
    let e = start_up(&dir, "int8").expect_err("no int8 graph, no start");
    assert!(matches!(e, RigError::Model(SwapError::Bundle(BundleError::Invalid { field: "int8", .. }))), "{e}");
    let text = e.to_string();
    assert!(text.contains("il-push-score") && text.contains("mial_train.quantize"), "{text}");
    let e = profile(&dir, "fp16").unwrap_err().to_string();
    assert!(e.contains("fp16") && e.contains("precision"), "{e}");
}

#[test]
fn an_int8_table_naming_what_the_bundle_does_not_list_is_refused_by_field() {
    let cases = [
        ("vision = \"vision-int8.onnx\"", "vision = \"vision-int4.onnx\"", "int8.vision"),
        ("golden = \"golden-int8\"", "golden = \"../golden-int8\"", "int8.golden"),
    ];
    for (from, to, field) in cases {
        let s = Scratch::of("il-reach-score");
        s.edit_manifest(from, to);
        let e = Manifest::load(&s.dir).unwrap_err();
        assert!(e.to_string().contains(&format!("`{field}`")), "{to}: {e}");
    }
}

#[test]
fn the_int8_graph_runs_in_the_evaluation_and_reports_its_precision() {
    let dir = crate::util::model("loc-score-n8");
    let hidden = mial::progress::Progress::hidden();
    let r = mial::cli::eval::localization(&dir, 8, 1000, None, Precision::Int8, &hidden).unwrap();
    let f = mial::cli::eval::localization(&dir, 8, 1000, None, Precision::F32, &hidden).unwrap();
    assert_eq!((r.precision, f.precision), (Precision::Int8, Precision::F32));
    // Same scenes, different graphs: the errors differ (a run that silently used the f32
    // graph would give identical ones), and both stay finite.
    assert!(r.mean_px_error.is_finite() && f.mean_px_error.is_finite());
    assert_ne!(r.mean_px_error, f.mean_px_error, "int8 and f32 evaluations computed the same thing");
}
