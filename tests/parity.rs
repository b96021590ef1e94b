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
                    "parity {name} {} {}: |Δg| {:.1e} |Δf| {:.1e} logits {:.1e}",
                    precision.name(),
                    kernel.name(),
                    p.max_diff.g,
                    p.max_diff.f,
                    p.max_diff.logits
                );
            }
        }
        checked += 1;
    }
    assert!(checked > 0 && only.as_ref().is_none_or(|o| o.len() == checked), "bundles checked: {checked} of {only:?}");
}
