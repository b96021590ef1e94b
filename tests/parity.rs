//! Every committed bundle reproduces its PyTorch golden outputs through the runtime path
//! (preprocess → vision → localizer → policy), with each kernel this CPU supports. Each
//! bundle is opened once and its cases run through every kernel. `MIAL_PARITY_BUNDLES`
//! (comma-separated names under models/) restricts the set: the ARM tier under emulation
//! runs one bundle of every prior and size (.ci/aarch64.sh). A bundle with an int8 vision
//! graph is run a second time on it, against onnxruntime's int8 outputs.

use mial::bundle::{Manifest, Precision};
use mial::golden;
use mial::localize::Kernel;

#[test]
fn every_committed_bundle_matches_its_pytorch_golden_outputs() {
    let only: Option<Vec<String>> =
        std::env::var("MIAL_PARITY_BUNDLES").ok().map(|v| v.split(',').map(str::to_string).collect());
    let kernels: Vec<Kernel> = Kernel::ALL.into_iter().filter(|k| k.is_supported()).collect();
    let mut checked = 0;
    for dir in crate::util::committed_bundles() {
        let name = dir.file_name().unwrap().to_string_lossy().to_string();
        if only.as_ref().is_some_and(|o| !o.contains(&name)) {
            continue;
        }
        let mut precisions = vec![Precision::F32];
        if Manifest::load(&dir).unwrap().int8.is_some() {
            precisions.push(Precision::Int8);
        }
        for precision in precisions {
            for (kernel, p) in golden::check_kernels(&dir, precision, &kernels).unwrap() {
                assert!(p.cases >= 2, "{}: too few golden cases", dir.display());
                assert!(p.passes(), "{} {precision:?} with {kernel:?}: {p:?} exceeds its tolerance", dir.display());
                eprintln!(
                    "parity {name} {} {}: |Δg| {:.1e} |Δf| {:.1e} logits {:.1e} (on mial's f {:.1e})",
                    precision.name(),
                    kernel.name(),
                    p.max_diff.g,
                    p.max_diff.f,
                    p.max_diff.logits,
                    p.logits_chained
                );
            }
        }
        checked += 1;
    }
    assert!(checked > 0 && only.as_ref().is_none_or(|o| o.len() == checked), "bundles checked: {checked} of {only:?}");
}

/// A reach policy fitted with the table moved by up to 120 mm is steep in f: fed mial's own f
/// (|Δf| 3.6e-7 from PyTorch's on x86-64) its logits moved 1.2e-4 relative, beyond the 1e-4
/// bound, and the bundle was refused although every graph computes what PyTorch exported. The
/// logits are judged on PyTorch's f (the chain by the greedy actions); a wrong logit still fails.
#[test]
fn a_steep_policy_is_judged_on_pytorchs_f_and_a_wrong_logit_still_fails() {
    let dir = crate::util::model("parity-steep-policy");
    let p = golden::check(&dir, Kernel::Scalar).unwrap();
    assert!(p.passes(), "{p:?}");
    assert!(p.max_diff.logits <= golden::TOLERANCE.logits && p.logits_chained.is_finite(), "{p:?}");

    let s = crate::util::Scratch::of("parity-steep-policy");
    let file = "golden/01/logits.npy";
    let mut bytes = std::fs::read(s.path(file)).unwrap();
    // The last f32 of the .npy is the gripper head's second logit: move it by 5e-4 relative.
    let n = bytes.len();
    let v = f32::from_le_bytes(bytes[n - 4..].try_into().unwrap());
    bytes[n - 4..].copy_from_slice(&(v + 5e-4 * v.abs().max(1.0)).to_le_bytes());
    s.replace_rehashed(file, &bytes);
    let bad = golden::check(&s.dir, Kernel::Scalar).unwrap();
    assert!(!bad.passes() && bad.max_diff.logits > 4e-4, "{bad:?}");
}
