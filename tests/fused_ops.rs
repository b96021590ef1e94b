//! mial's fused ELU: every vector kernel agrees with the scalar ONNX definition (tails and odd
//! lengths included), and each bundled vision graph computes the same with the fused op as
//! with tract's own expansion of `Elu`, on random inputs.

use mial::bundle::fused;
use mial::localize::{reference, Kernel};
use proptest::prelude::*;
use tract_onnx::prelude::*;

fn vector_kernels() -> Vec<Kernel> {
    Kernel::ALL.into_iter().filter(|k| *k != Kernel::Scalar && k.is_supported()).collect()
}

fn values() -> impl Strategy<Value = Vec<f32>> {
    // Lengths around every vector width (1, 4, 8, 16 lanes) and far tails of both signs.
    prop::collection::vec(prop_oneof![-3.0f32..3.0, -100.0f32..100.0, Just(0.0), Just(-0.0)], 0..200)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn vector_elu_kernels_match_the_scalar_reference(x in values(), alpha in 0.01f32..3.0) {
        let mut want = x.clone();
        reference::elu(&mut want, alpha);
        for kernel in vector_kernels() {
            let mut got = x.clone();
            kernel.elu(&mut got, alpha);
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                // exp is within a few ulp of 1 (the result's scale on the negative side).
                let bound = 4e-7 * alpha.max(1.0) + 2e-7 * w.abs();
                prop_assert!((g - w).abs() <= bound, "{} at {i} (x = {}): {g} vs {w}", kernel.name(), x[i]);
            }
        }
    }
}

#[test]
fn a_non_finite_value_stays_non_finite_in_every_elu_kernel() {
    // x86's max returns its second operand for a NaN: a kernel built on max alone would turn a
    // NaN activation into 0 and let a bundle computing NaN look finite downstream.
    for kernel in vector_kernels().into_iter().chain([Kernel::Scalar]) {
        let mut x = vec![0.5f32; 37];
        x[3] = f32::NAN;
        x[20] = f32::INFINITY;
        x[36] = f32::NAN; // in the tail of every vector width
        kernel.elu(&mut x, 1.0);
        assert!(x[3].is_nan() && x[36].is_nan() && !x[20].is_finite(), "{}: {:?}", kernel.name(), x);
        assert_eq!(x.iter().filter(|v| !v.is_finite()).count(), 3, "{}", kernel.name());
    }
}

fn run(fuse: bool, path: &std::path::Path, shape: &[usize], input: &Tensor) -> (usize, Vec<f32>) {
    let model = fused::onnx_with(fuse)
        .model_for_path(path)
        .unwrap()
        .with_input_fact(0, f32::fact(shape).into())
        .unwrap()
        .into_optimized()
        .unwrap();
    let nodes = model.nodes().len();
    let out = model.into_runnable().unwrap().run(tvec!(input.clone().into())).unwrap();
    (nodes, out[0].try_as_plain_ram().unwrap().as_slice::<f32>().unwrap().to_vec())
}

#[test]
fn fused_vision_graphs_compute_what_tracts_expansion_computes() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    for (bundle, shape) in [
        ("paper-score-120", [1, 3, 120, 120]),
        ("parity-score", [1, 3, 32, 48]),
        ("il-reach-fc", [1, 3, 96, 96]),
        ("loc-conv-n32", [1, 3, 64, 64]),
    ] {
        let path = root.join(bundle).join("vision.onnx");
        let mut rng = fastrand::Rng::with_seed(7);
        for scale in [1.0f32, 4.0] {
            let x: Vec<f32> = (0..shape.iter().product()).map(|_| (rng.f32() * 2.0 - 1.0) * scale).collect();
            let x = Tensor::from_shape(&shape, &x).unwrap();
            let (plain_nodes, want) = run(false, &path, &shape, &x);
            let (fused_nodes, got) = run(true, &path, &shape, &x);
            assert!(fused_nodes < plain_nodes, "{bundle}: {fused_nodes} nodes fused, {plain_nodes} plain");
            assert_eq!(got.len(), want.len());
            let worst = mial::golden::max_abs(&got, &want);
            let scale_out = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            assert!(
                worst <= 1e-5 * scale_out.max(1.0),
                "{bundle} ×{scale}: max |Δ| {worst} (outputs up to {scale_out})"
            );
        }
    }
}
