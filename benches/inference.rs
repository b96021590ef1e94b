//! Vision inference of the paper-sized bundle (120×120 → 30×30) and one whole `infer` step.
//!
//!     cargo bench --bench inference

use criterion::{criterion_group, criterion_main, Criterion};
use mial::bundle::Bundle;
use mial::engine::Engine;
use mial::golden::load_cases;
use mial::localize::Kernel;
use mial::policy::Sampling;

fn bench(c: &mut Criterion) {
    // As the binary runs (src/heap.rs).
    mial::heap::keep_freed_memory();
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/models/paper-score-120");
    let mut bundle = Bundle::open(dir).unwrap();
    let case = load_cases(dir.as_ref(), &bundle.manifest).unwrap().remove(0);
    bundle.vision.input_mut(0).copy_from_slice(&case.x);
    let mut group = c.benchmark_group("paper-score-120");
    group.sample_size(30);
    group.bench_function("vision", |b| b.iter(|| bundle.vision.run().unwrap()));
    let mut engine = Engine::new(Bundle::open(dir).unwrap(), Kernel::detect().unwrap(), Sampling::Greedy);
    let state = case.state.clone().unwrap();
    group.bench_function("infer-step", |b| b.iter(|| engine.step(&case.rgb, case.width, case.height, &state).unwrap()));
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
