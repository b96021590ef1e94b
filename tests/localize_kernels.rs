//! Every vector kernel this CPU supports agrees with the scalar reference, and the kernel
//! agrees with `localize.onnx` (the paper's formulation, run by tract).

use mial::bundle::{Bundle, LocalizationSpec};
use mial::localize::{reference, CellTables, Grid, Kernel, Localizer, Order, Prior};
use proptest::prelude::*;

fn supported_vector_kernels() -> Vec<Kernel> {
    let v: Vec<Kernel> = Kernel::ALL.into_iter().filter(|k| *k != Kernel::Scalar && k.is_supported()).collect();
    if v.is_empty() {
        eprintln!("no vector kernel on this CPU: only the scalar path is tested");
    }
    v
}

/// Runs every supported kernel on one problem and compares f and ĝ with the reference.
fn check_all(h: usize, w: usize, g: &[f32], weights: &[f32], prior: &Prior, order: Order) -> Result<(), TestCaseError> {
    let grid = Grid::new(h, w);
    let tables = CellTables::new(&grid, prior, order);
    let mut want = vec![0.0; h * w];
    let f_ref = reference::localize(&grid, g, weights, &tables.prior, &mut want);
    prop_assert!(f_ref.0.is_finite() && f_ref.1.is_finite());
    // The vector kernels fuse multiply-adds, the reference does not, so the logits differ
    // by a rounding of their own magnitude; exp turns that into a relative error of the
    // same size. The bounds are a few ulps of the largest logit on top of 1e-5.
    let logit_max = (0..h * w)
        .map(|n| {
            tables.prior[n].abs() + weights.iter().enumerate().map(|(k, wk)| (wk * g[k * h * w + n]).abs()).sum::<f32>()
        })
        .fold(0.0f32, f32::max);
    let rel = 1e-5 + 8.0 * f32::EPSILON * logit_max;
    for kernel in supported_vector_kernels() {
        let mut got = vec![f32::NAN; h * w];
        let f = kernel.run(&grid, &tables, g, weights, &mut got);
        prop_assert!(
            (f.0 - f_ref.0).abs() <= 2e-6 + rel && (f.1 - f_ref.1).abs() <= 2e-6 + rel,
            "{kernel:?} {h}×{w}: f {f:?} vs {f_ref:?}"
        );
        for (n, (a, b)) in got.iter().zip(&want).enumerate() {
            prop_assert!((a - b).abs() <= 1e-6 + rel * b.abs(), "{kernel:?} {h}×{w} cell {n}: {a} vs {b}");
        }
    }
    Ok(())
}

fn prior_strategy(cells: usize) -> impl Strategy<Value = Prior> {
    prop_oneof![
        Just(Prior::None),
        prop::collection::vec(-5.0f32..5.0, cells).prop_map(Prior::OneHot),
        (-10.0f32..10.0, -10.0f32..10.0).prop_map(|(a, b)| Prior::Coord { a, b }),
        (-30.0f32..30.0).prop_map(|weight| Prior::Score { weight }),
    ]
}

fn order_strategy() -> impl Strategy<Value = Order> {
    prop_oneof![Just(Order::Raster), Just(Order::ColumnMajor), Just(Order::ReverseRaster)]
}

/// Sizes the issue names plus random ones, so tails of every length are hit for 4, 8 and 16 lanes.
fn size_strategy() -> impl Strategy<Value = (usize, usize)> {
    prop_oneof![Just((1, 1)), Just((7, 13)), Just((30, 30)), Just((64, 64)), Just((8, 12)), (1usize..40, 1usize..40)]
}

fn problem() -> impl Strategy<Value = (usize, usize, Vec<f32>, Vec<f32>, Prior, Order)> {
    (size_strategy(), 1usize..=8, -4.0f32..4.0).prop_flat_map(|((h, w), c, scale)| {
        let cells = h * w;
        (
            Just(h),
            Just(w),
            prop::collection::vec(-1.0f32..1.0, c * cells),
            prop::collection::vec(-1.0f32..1.0, c).prop_map(move |v| v.into_iter().map(|x| x * scale.exp()).collect()),
            prior_strategy(cells),
            order_strategy(),
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn vector_kernels_match_the_scalar_reference((h, w, g, weights, prior, order) in problem()) {
        check_all(h, w, &g, &weights, &prior, order)?;
    }

    #[test]
    fn large_logits_stay_finite_and_agree((h, w) in size_strategy(), seed in 0u64..1000, big in 50.0f32..5e4) {
        // exp(50) already overflows f32 without the max subtraction.
        let mut rng = fastrand::Rng::with_seed(seed);
        let g: Vec<f32> = (0..h * w).map(|_| rng.f32() * 2.0 - 1.0).collect();
        check_all(h, w, &g, &[big], &Prior::Score { weight: -big }, Order::Raster)?;
    }
}

#[test]
fn edge_maps_constant_zero_and_one_hot_peak() {
    for (h, w) in [(1, 1), (7, 13), (30, 30), (64, 64), (3, 5)] {
        let cells = h * w;
        check_all(h, w, &vec![0.0; cells], &[1.0], &Prior::None, Order::Raster).unwrap();
        let mut peak = vec![-1.0; cells];
        peak[cells / 2] = 1.0;
        check_all(h, w, &peak, &[1e4], &Prior::None, Order::Raster).unwrap();
        // A single dominant cell must be located at exactly its centre.
        let mut loc = Localizer::new(1, h, w, vec![1e4], Prior::None, Order::Raster, Kernel::detect().unwrap());
        let (x, y) = loc.locate(&peak).unwrap();
        let (i, j) = (cells / 2 / w, cells / 2 % w);
        assert!((x - (j as f32 + 0.5) / w as f32).abs() < 1e-6 && (y - (i as f32 + 0.5) / h as f32).abs() < 1e-6);
    }
}

#[test]
fn score_map_picks_the_first_instance_in_the_chosen_order() {
    // Two equal peaks: top-right (0, 9) and bottom-left (9, 0) on a 10×10 map.
    let (h, w) = (10, 10);
    let mut g = vec![-1.0; h * w];
    g[9] = 1.0;
    g[9 * w] = 1.0;
    let mut loc =
        Localizer::new(1, h, w, vec![20.0], Prior::Score { weight: -20.0 }, Order::Raster, Kernel::detect().unwrap());
    let raster = loc.locate(&g).unwrap();
    assert!(raster.1 < 0.1 && raster.0 > 0.9, "raster prefers the top row: {raster:?}");
    loc.set_order(Order::ColumnMajor).unwrap();
    let column = loc.locate(&g).unwrap();
    assert!(column.0 < 0.1 && column.1 > 0.9, "column-major prefers the left column: {column:?}");
    loc.set_order(Order::ReverseRaster).unwrap();
    let reverse = loc.locate(&g).unwrap();
    assert!(reverse.0 < 0.1 && reverse.1 > 0.9, "reverse raster prefers the bottom row: {reverse:?}");
}

#[test]
fn order_is_refused_for_priors_that_learned_it() {
    let mut loc = Localizer::new(1, 2, 2, vec![1.0], Prior::Coord { a: 1.0, b: 1.0 }, Order::Raster, Kernel::Scalar);
    assert!(loc.set_order(Order::ColumnMajor).is_err());
    assert_eq!(loc.order(), Order::Raster);
}

#[test]
fn wrong_feature_map_length_is_an_error_not_a_read_past_the_end() {
    let mut loc = Localizer::new(2, 3, 3, vec![1.0, 1.0], Prior::None, Order::Raster, Kernel::detect().unwrap());
    let err = loc.locate(&[0.0; 9]).unwrap_err();
    assert_eq!((err.expected, err.got), (18, 9));
}

#[test]
fn kernel_agrees_with_localize_onnx_on_random_maps() {
    for dir in crate::util::committed_bundles() {
        let mut bundle = Bundle::open(&dir).unwrap();
        let LocalizationSpec::SpatialSoftmax(spec) = bundle.manifest.localization.clone() else { continue };
        let graph = bundle.localize.as_mut().unwrap();
        let mut rng = fastrand::Rng::with_seed(7);
        for kernel in Kernel::ALL.into_iter().filter(|k| k.is_supported()) {
            let mut loc = spec.localizer(kernel);
            for _ in 0..20 {
                // g comes out of tanh: random values in (-1, 1).
                let g: Vec<f32> =
                    (0..spec.channels * spec.height * spec.width).map(|_| rng.f32() * 2.0 - 1.0).collect();
                graph.input_mut(0).copy_from_slice(&g);
                let out = graph.run().unwrap();
                let f = mial::graph::f32_values(&out[0]).unwrap();
                let heat = mial::graph::f32_values(&out[1]).unwrap();
                // Each map on its own, as localize.onnx locates one (a tracking bundle's bump
                // would carry the last map's f into this one).
                loc.reset_track();
                let (x, y) = loc.locate(&g).unwrap();
                assert!(
                    (x - f[0]).abs() < 1e-5 && (y - f[1]).abs() < 1e-5,
                    "{}: {kernel:?} ({x}, {y}) vs {f:?}",
                    dir.display()
                );
                let worst = loc.heat().iter().zip(heat).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
                assert!(worst < 1e-5, "{}: {kernel:?} heat differs by {worst}", dir.display());
            }
        }
    }
}
