//! Localizer: scalar reference vs every vector kernel this CPU runs vs the dispatched one.
//!
//!     cargo bench --bench localize

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use mial::localize::{reference, CellTables, Grid, Kernel, Order, Prior};

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("localize");
    for (h, w, ch) in [(30, 30, 1), (30, 30, 8), (64, 64, 1)] {
        let grid = Grid::new(h, w);
        let tables = CellTables::new(&grid, &Prior::Score { weight: -8.0 }, Order::Raster);
        let mut rng = fastrand::Rng::with_seed(1);
        let g: Vec<f32> = (0..ch * h * w).map(|_| rng.f32() * 2.0 - 1.0).collect();
        let weights: Vec<f32> = (0..ch).map(|_| rng.f32() * 4.0 - 2.0).collect();
        let mut heat = vec![0.0; h * w];
        let size = format!("{h}x{w}x{ch}");
        group.throughput(Throughput::Elements((h * w * ch) as u64));
        group.bench_function(BenchmarkId::new("reference", &size), |b| {
            b.iter(|| reference::localize(&grid, std::hint::black_box(&g), &weights, &tables.prior, &mut heat))
        });
        for k in Kernel::ALL.into_iter().filter(|k| *k != Kernel::Scalar && k.is_supported()) {
            group.bench_function(BenchmarkId::new(k.name(), &size), |b| {
                b.iter(|| k.run(&grid, &tables, std::hint::black_box(&g), &weights, &mut heat))
            });
        }
        let best = Kernel::detect().unwrap();
        group.bench_function(BenchmarkId::new(format!("dispatched-{}", best.name()), &size), |b| {
            b.iter(|| best.run(&grid, &tables, std::hint::black_box(&g), &weights, &mut heat))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
