//! Bad bundles are refused with an error that names the bundle, the file and the field.

use mial::bundle::{Bundle, BundleError};

use crate::util::Scratch;

fn open_err(s: &Scratch) -> BundleError {
    let err = Bundle::open(&s.dir).expect_err("a broken bundle must be refused");
    let text = err.to_string();
    assert!(text.contains(&s.dir.display().to_string()), "error does not name the bundle: {text}");
    err
}

#[test]
fn the_committed_parity_bundle_opens() {
    Bundle::open(crate::util::model("parity-score")).unwrap();
}

#[test]
fn missing_file_is_named() {
    let s = Scratch::of("parity-score");
    std::fs::remove_file(s.path("policy.onnx")).unwrap();
    match open_err(&s) {
        BundleError::MissingFile { file, .. } => assert_eq!(file, "policy.onnx"),
        e => panic!("wrong error: {e}"),
    }
}

#[test]
fn checksum_mismatch_names_the_file_and_both_digests() {
    let s = Scratch::of("parity-score");
    let p = s.path("golden/01/g.npy");
    let mut bytes = std::fs::read(&p).unwrap();
    *bytes.last_mut().unwrap() ^= 1;
    std::fs::write(&p, &bytes).unwrap();
    match open_err(&s) {
        BundleError::Checksum { file, expected, got, .. } => {
            assert_eq!(file, "golden/01/g.npy");
            assert_eq!(got, crate::util::hex(&bytes));
            assert_ne!(expected, got);
        }
        e => panic!("wrong error: {e}"),
    }
}

#[test]
fn truncated_onnx_is_a_tract_error_on_that_file() {
    let s = Scratch::of("parity-score");
    let bytes = std::fs::read(s.path("vision.onnx")).unwrap();
    s.replace_rehashed("vision.onnx", &bytes[..bytes.len() / 2]);
    match open_err(&s) {
        BundleError::Onnx { file, .. } => assert_eq!(file, "vision.onnx"),
        e => panic!("wrong error: {e}"),
    }
}

#[test]
fn wrong_input_shape_is_refused_before_running() {
    let s = Scratch::of("parity-score");
    s.edit_manifest("width = 48", "width = 52");
    match open_err(&s) {
        BundleError::Shape { file, role, name, expected, got, .. } => {
            assert_eq!((file.as_str(), role, name.as_str()), ("vision.onnx", "input", "x"));
            assert!(expected.contains("[1, 3, 32, 52]") && got.contains("[1, 3, 32, 48]"), "{expected} / {got}");
        }
        e => panic!("wrong error: {e}"),
    }
}

#[test]
fn wrong_output_rank_is_refused() {
    let s = Scratch::of("parity-score");
    let flat = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/policy-rank1.onnx")).unwrap();
    s.replace_rehashed("policy.onnx", &flat);
    match open_err(&s) {
        BundleError::Shape { file, role, name, expected, got, .. } => {
            assert_eq!((file.as_str(), role, name.as_str()), ("policy.onnx", "output rank", "logits"));
            assert_eq!((expected.as_str(), got.as_str()), ("2", "1"));
        }
        e => panic!("wrong error: {e}"),
    }
}

#[test]
fn feature_map_size_disagreeing_with_the_manifest_is_refused() {
    let s = Scratch::of("parity-score");
    s.edit_manifest("height = 8", "height = 9");
    match open_err(&s) {
        // localization.height is checked against what vision.onnx really produces.
        BundleError::Shape { file, name, .. } => assert_eq!((file.as_str(), name.as_str()), ("vision.onnx", "g")),
        e => panic!("wrong error: {e}"),
    }
}

#[test]
fn unknown_prior_kind_names_the_field_and_the_allowed_values() {
    let s = Scratch::of("parity-score");
    s.edit_manifest("prior = \"score\"", "prior = \"gaussian\"");
    match open_err(&s) {
        BundleError::InvalidValue { field, found, allowed, .. } => {
            assert_eq!((field, found.as_str()), ("localization.prior", "gaussian"));
            assert_eq!(allowed, ["none", "one-hot", "coord", "score"]);
        }
        e => panic!("wrong error: {e}"),
    }
}

#[test]
fn schema_too_new_says_so_before_anything_else() {
    let s = Scratch::of("parity-score");
    s.edit_manifest("schema = 1", "schema = 2\nfuture_field = true");
    match open_err(&s) {
        BundleError::SchemaTooNew { found, supported, .. } => assert_eq!((found, supported), (2, 1)),
        e => panic!("wrong error: {e}"),
    }
}

#[test]
fn unknown_manifest_key_is_reported_with_its_name() {
    let s = Scratch::of("parity-score");
    s.edit_manifest("[input]", "[input]\nwidht = 3");
    let text = open_err(&s).to_string();
    assert!(text.contains("widht"), "{text}");
}

#[test]
fn one_hot_table_of_the_wrong_length_is_refused() {
    let s = Scratch::of("parity-one-hot");
    s.edit_manifest("table = [", "table = [0.5, ");
    match open_err(&s) {
        BundleError::Invalid { field, why, .. } => {
            assert_eq!(field, "localization.table");
            assert!(why.contains("97 values for a 8×12 map"), "{why}");
        }
        e => panic!("wrong error: {e}"),
    }
}

#[test]
fn an_unlisted_graph_is_refused() {
    let s = Scratch::of("parity-score");
    let text = std::fs::read_to_string(s.path("manifest.toml")).unwrap();
    let kept: Vec<&str> = text.lines().filter(|l| !l.starts_with("\"localize.onnx\"")).collect();
    std::fs::write(s.path("manifest.toml"), kept.join("\n")).unwrap();
    match open_err(&s) {
        BundleError::Invalid { field, why, .. } => {
            assert_eq!((field, why.as_str()), ("files", "does not list localize.onnx"))
        }
        e => panic!("wrong error: {e}"),
    }
}

#[test]
fn an_action_head_wider_than_the_fixed_capacity_is_refused() {
    let s = Scratch::of("parity-score");
    s.edit_manifest("values = [-1, 0, 1]", "values = [-2, -1, 0, 1, 2]");
    match open_err(&s) {
        BundleError::Invalid { field, .. } => assert_eq!(field, "actions.head"),
        e => panic!("wrong error: {e}"),
    }
}
