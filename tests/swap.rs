//! Swapping models under the running loop; refusing bundles that do not fit.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use mial::bundle::Bundle;
use mial::clock::MockClock;
use mial::engine::Engine;
use mial::localize::Kernel;
use mial::pipeline::{self, EngineBrain, LoopConfig};
use mial::policy::Sampling;
use mial::safety::Limits;
use mial::sim::arms::SimArm;
use mial::sim::camera::{SimCamera, View};
use mial::sim::{layout, World};
use mial::swap::{prepare, Contract, SwapError, Watcher};

use crate::util::{model, Scratch};

const MS: Duration = Duration::from_millis(1);

fn contract() -> Contract {
    let b = Bundle::open(model("parity-score")).unwrap();
    Contract::of(&b.manifest, (48, 32), None, mial::bundle::Precision::F32)
}

fn kernel() -> Kernel {
    Kernel::detect().unwrap()
}

/// The swap's mechanism, not its speed (`mial run --watch`'s summary reports the longest swap on
/// the real clock): a bundle prepared on another thread while the loop runs is taken in between
/// two ticks, no tick lost and none late. The mock clock moves only when the loop waits for its next tick, so a loaded machine
/// cannot make a tick late; the loader sends only when the loop is at tick 20, and the loop
/// waits there (status is called after every tick) until it has, so the swap lands mid-run
/// however fast or slow preparing is.
#[test]
fn a_bundle_prepared_while_the_loop_runs_is_swapped_in_between_ticks() {
    let view = View::default();
    let world = World::new([220.0, 0.0, 60.0], layout(4, 2, 1, &view)).shared();
    let (mut arm, peer) = SimArm::Magician.spawn(world.clone(), None, 200 * MS).unwrap();
    let first = EngineBrain::new(Engine::new(Bundle::open(model("parity-score")).unwrap(), kernel(), Sampling::Greedy))
        .unwrap();
    let (tx, rx) = crossbeam_channel::bounded(1);
    let (go_tx, go_rx) = crossbeam_channel::bounded::<()>(1);
    let (sent_tx, sent_rx) = crossbeam_channel::bounded::<()>(1);
    // Prepared on another thread while the loop runs, as the watcher does, and sent once the
    // loop is at tick 20.
    let loader = std::thread::spawn(move || {
        let p = prepare(&model("parity-one-hot"), &contract(), kernel(), Instant::now()).unwrap();
        go_rx.recv().unwrap();
        tx.send(p).unwrap();
        sent_tx.send(()).unwrap();
    });
    let limits = Limits { min: [150.0, -75.0, 5.0], max: [290.0, 75.0, 120.0], step_mm: [10.0; 3], reach_mm: 320.0 };
    let cfg = LoopConfig::builder(200 * MS, limits).max_consecutive_errors(3).ticks(Some(80)).warmup_ticks(2).build();
    let camera = SimCamera::new(world, view, 48, 32);
    let mut generation_at_handover = None;
    let (stats, result) = pipeline::run(
        &cfg,
        Arc::new(MockClock::new()),
        Box::new(camera),
        Box::new(first),
        rx,
        &mut *arm,
        &AtomicBool::new(false),
        &mut |st| {
            if st.counters.ticks == 20 {
                generation_at_handover = Some(st.generation);
                go_tx.send(()).unwrap();
                sent_rx.recv().unwrap();
            }
        },
    );
    result.unwrap();
    loader.join().unwrap();
    peer.stop().unwrap();
    assert_eq!(generation_at_handover, Some(0), "the first model ran the first 20 ticks");
    assert_eq!(
        (stats.counters.ticks, stats.counters.misses, stats.counters.swaps, stats.generation),
        (80, 0, 1, 1),
        "{stats:?}"
    );
    assert!(stats.swap_time.max() > Duration::ZERO);
}

#[test]
fn a_corrupt_bundle_is_refused() {
    let s = Scratch::of("parity-one-hot");
    let mut bytes = std::fs::read(s.path("vision.onnx")).unwrap();
    bytes[100] ^= 1;
    std::fs::write(s.path("vision.onnx"), bytes).unwrap();
    let e = prepare(&s.dir, &contract(), kernel(), Instant::now()).unwrap_err();
    assert!(matches!(e, SwapError::Bundle(_)) && e.to_string().contains("vision.onnx"), "{e}");
}

#[test]
fn a_bundle_with_another_action_space_is_refused() {
    let e = prepare(&model("loc-score-n32"), &contract(), kernel(), Instant::now()).unwrap_err();
    assert!(matches!(e, SwapError::Contract { what: "the action space", .. }), "{e}");
    let s = Scratch::of("parity-one-hot");
    s.edit_manifest("name = \"gripper\"\nvalues = [0, 1]", "name = \"gripper\"\nvalues = [0, 2]");
    let e = prepare(&s.dir, &contract(), kernel(), Instant::now()).unwrap_err();
    assert!(e.to_string().contains("action space") && e.to_string().contains("gripper[0, 2]"), "{e}");
}

#[test]
fn a_bundle_that_cannot_take_the_cameras_frames_is_refused() {
    let b = Bundle::open(model("parity-score")).unwrap();
    let other_camera = Contract::of(&b.manifest, (120, 120), None, mial::bundle::Precision::F32);
    let e = prepare(&model("parity-one-hot"), &other_camera, kernel(), Instant::now()).unwrap_err();
    assert!(matches!(e, SwapError::Input { .. }) && e.to_string().contains("120×120"), "{e}");
}

#[test]
fn a_bundle_failing_its_golden_pairs_is_refused() {
    let s = Scratch::of("parity-one-hot");
    let mut f = std::fs::read(s.path("golden/00/f.npy")).unwrap();
    let n = f.len();
    // The last f32 of f (little-endian): flip its exponent's low bit, a large change.
    f[n - 1] ^= 0x01;
    f[n - 2] ^= 0x80;
    s.replace_rehashed("golden/00/f.npy", &f);
    let e = prepare(&s.dir, &contract(), kernel(), Instant::now()).unwrap_err();
    assert!(matches!(e, SwapError::ParityMismatch { .. }), "{e}");
}

#[test]
fn the_watcher_refuses_a_broken_change_and_swaps_in_the_repaired_bundle() {
    let s = Scratch::of("parity-one-hot");
    let (tx, rx) = crossbeam_channel::bounded(1);
    let (log_tx, log_rx) = crossbeam_channel::unbounded();
    let dir = s.dir.clone();
    let _w = Watcher::spawn(
        Box::new(move || Ok(dir.clone())),
        contract(),
        kernel(),
        Arc::new(AtomicBool::new(false)),
        true,
        tx,
        Box::new(move |line| log_tx.send(line).unwrap()),
    );
    std::thread::sleep(300 * MS);
    let good = std::fs::read(s.path("vision.onnx")).unwrap();
    std::fs::write(s.path("vision.onnx"), b"not onnx").unwrap();
    let line = log_rx.recv_timeout(Duration::from_secs(10)).unwrap();
    assert!(line.contains("swap refused") && line.contains("vision.onnx"), "{line}");
    assert!(rx.try_recv().is_err(), "nothing was swapped in");
    std::fs::write(s.path("vision.onnx"), good).unwrap();
    let p = rx.recv_timeout(Duration::from_secs(20)).unwrap();
    assert_eq!(p.name, Bundle::open(&s.dir).unwrap().manifest.name);
    assert!(log_rx.recv_timeout(Duration::from_secs(1)).unwrap().starts_with("swap: "));
}

#[test]
fn a_swapped_in_model_draws_as_the_profile_says_and_repeats_with_its_seed() {
    // The parity bundle's policy is untrained, its heads' probabilities spread: over 40 steps
    // on one frame, greedy gives one command and a draw at T = 1 several.
    let frame = mial::capture::Frame::new(48, 32);
    let commands = |contract: &Contract| -> Vec<([i32; 3], mial::robot::Gripper)> {
        let mut p = prepare(&model("parity-score"), contract, kernel(), Instant::now()).unwrap();
        (0..40)
            .map(|_| {
                let d = p.brain.decide(&frame, &[0.0; 4]).unwrap();
                (d.steps, d.gripper)
            })
            .collect()
    };
    let distinct = |c: &[([i32; 3], mial::robot::Gripper)]| {
        let mut v = c.to_vec();
        v.sort_by_key(|(s, g)| (*s, *g as u8));
        v.dedup();
        v.len()
    };
    let greedy = commands(&contract());
    assert_eq!(distinct(&greedy), 1, "{greedy:?}");
    let draw = mial::policy::Draw::new(1.0, 7).unwrap();
    let drawn = commands(&contract().drawn(Some(draw)));
    assert!(distinct(&drawn) >= 3, "{drawn:?}");
    assert_eq!(drawn, commands(&contract().drawn(Some(draw))), "the same seed draws the same commands");
    assert_ne!(drawn, commands(&contract().drawn(Some(mial::policy::Draw::new(1.0, 8).unwrap()))));
}

#[test]
fn a_temperature_that_is_not_a_positive_number_is_refused() {
    for t in [0.0, -1.0, f32::NAN, f32::INFINITY] {
        let why = mial::policy::Draw::new(t, 0).unwrap_err();
        assert!(why.contains("positive"), "{t}: {why}");
    }
}
