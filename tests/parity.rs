//! Every committed bundle reproduces its PyTorch golden outputs through the runtime path
//! (preprocess → vision → localizer → policy), with each kernel this CPU supports.

use mial::golden::{self, TOLERANCE};
use mial::localize::Kernel;

#[test]
fn every_committed_bundle_matches_its_pytorch_golden_outputs() {
    for dir in crate::util::committed_bundles() {
        for kernel in Kernel::ALL.into_iter().filter(|k| k.is_supported()) {
            let p = golden::check(&dir, kernel).unwrap();
            assert!(p.cases >= 2, "{}: too few golden cases", dir.display());
            assert!(p.passes(), "{} with {kernel:?}: {p:?} exceeds {TOLERANCE:?}", dir.display());
        }
    }
}
