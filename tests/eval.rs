//! `mial eval localization` against PyTorch's own accuracy on the same scenes.

use mial::bundle::Manifest;
use mial::cli::eval;

/// Trained Table I bundles that carry PyTorch's validation score, limited to one softmax and
/// one regression model to keep the suite quick.
fn scored_bundles() -> Vec<(std::path::PathBuf, Manifest)> {
    ["loc-score-n4096", "loc-fc-n32"]
        .iter()
        .map(|name| crate::util::model(name))
        .filter(|dir| dir.exists())
        .map(|dir| {
            let m = Manifest::load(&dir).unwrap();
            (dir, m)
        })
        .filter(|(_, m)| m.source.contains_key("val_accuracy"))
        .collect()
}

#[test]
fn runtime_accuracy_equals_pytorch_accuracy_on_the_same_scenes() {
    let bundles = scored_bundles();
    assert!(!bundles.is_empty(), "no trained bundle with a PyTorch validation score is committed");
    for (dir, m) in bundles {
        let want = m.source["val_accuracy"].as_float().unwrap();
        let n = m.source["val_n"].as_integer().unwrap() as usize;
        let seed = m.source["val_seed"].as_integer().unwrap() as u64;
        let r =
            eval::localization(&dir, n, seed, None, mial::bundle::Precision::F32, &mial::progress::Progress::hidden())
                .unwrap();
        // Both score the same rendered scenes; only a scene whose error sits within float
        // noise of the 8 px edge may flip.
        assert!(
            (r.accuracy - want).abs() <= 2.0 / n as f64,
            "{}: mial {} vs PyTorch {want}",
            dir.display(),
            r.accuracy
        );
        assert!(r.mean_px_error > 0.0 && r.mean_px_error < 64.0);
    }
}

#[test]
fn three_apple_scenes_only_and_bad_counts_are_refused() {
    let Some((dir, _)) = scored_bundles().into_iter().next() else { panic!("no scored bundle") };
    let r = eval::localization(&dir, 8, 5, Some(3), mial::bundle::Precision::F32, &mial::progress::Progress::hidden())
        .unwrap();
    assert_eq!((r.n, r.apples), (8, Some(3)));
    let err =
        eval::localization(&dir, 8, 5, Some(4), mial::bundle::Precision::F32, &mial::progress::Progress::hidden())
            .unwrap_err();
    assert!(err.to_string().contains("--apples"), "{err}");
}
