//! One control tick end to end on the paper-sized bundle (120×120 → 30×30): the simulated
//! camera renders a frame, the model decides, the safety box plans the step, and the Dobot
//! packet goes over a pseudo-terminal to the simulated arm and its reply comes back —
//! everything `mial run` does in a tick, minus the thread hand-offs. Beside it, the model
//! alone and the arm exchange alone, measured in the same run.
//!
//!     cargo bench --bench pipeline

use std::path::Path;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use mial::capture::Frame;
use mial::config::Profile;
use mial::pipeline::Brain;
use mial::rig::Rig;

fn bench(c: &mut Criterion) {
    // As the binary runs (src/heap.rs).
    mial::heap::keep_freed_memory();
    let profile = Profile::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware-config/sim.toml")).unwrap();
    let mut rig = Rig::open(&profile, None).unwrap();
    rig.arm.start(mial::robot::Gripper::Open).unwrap();
    let (w, h) = rig.source.size();
    let mut frame = Frame::new(w, h);
    let limits = rig.config.limits;
    let mut group = c.benchmark_group("tick");
    group.sample_size(30);
    group.bench_function("end-to-end", |b| {
        b.iter(|| {
            let state = rig.arm.state().unwrap();
            rig.source.grab(&mut frame, Duration::ZERO).unwrap();
            let p = state.pose;
            let d = rig.brain.decide(&frame, &[p.x * 0.1, p.y * 0.1, p.z * 0.1, 0.0]).unwrap();
            // Alternate the direction so the arm stays inside the box however long this runs.
            let sign = if p.x > 230.0 { -1 } else { 1 };
            let delta = limits.plan(p.xyz(), [sign * d.steps[0].abs().max(1), 0, 0]).unwrap();
            rig.arm.step(delta, d.gripper, None).unwrap()
        })
    });
    group.bench_function("model-only", |b| b.iter(|| rig.brain.decide(&frame, &[22.0, 0.0, 6.0, 0.0]).unwrap()));
    group.bench_function("arm-state-and-step", |b| {
        b.iter(|| {
            let p = rig.arm.state().unwrap().pose;
            let sign = if p.x > 230.0 { -1 } else { 1 };
            let delta = limits.plan(p.xyz(), [sign, 0, 0]).unwrap();
            rig.arm.step(delta, mial::robot::Gripper::Open, None).unwrap()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
