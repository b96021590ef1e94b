//! After warm-up the hand-written stages allocate nothing per frame. The test binary runs
//! on mial's counting allocator (installed in tests.rs); counts are per thread.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use mial::bundle::Bundle;
use mial::capture::convert::yuyv_to_rgb;
use mial::capture::{Frame, FrameSource};
use mial::clock::MockClock;
use mial::localize::Kernel;
use mial::preprocess::Preprocess;
use mial::robot::dobot::{self, Parser};
use mial::robot::{line, Gripper, Request};
use mial::telemetry::{thread_allocations, Histogram};

use crate::util::model;

fn allocations_of(mut f: impl FnMut()) -> u64 {
    f(); // warm-up
    let before = thread_allocations();
    for _ in 0..50 {
        f();
    }
    thread_allocations() - before
}

#[test]
fn the_counting_allocator_counts() {
    assert!(allocations_of(|| drop(std::hint::black_box(vec![1u8; 64]))) >= 50);
}

#[test]
fn hand_written_frame_stages_allocate_nothing() {
    let bundle = Bundle::open(model("paper-score-120")).unwrap();
    let spec = match &bundle.manifest.localization {
        mial::bundle::LocalizationSpec::SpatialSoftmax(s) => s.clone(),
        _ => unreachable!(),
    };
    let pre = Preprocess::new(&bundle.manifest.input);
    let (w, h) = (bundle.manifest.input.width, bundle.manifest.input.height);
    let rgb = vec![128u8; w * h * 3];
    let mut x = vec![0f32; w * h * 3];
    assert_eq!(allocations_of(|| pre.run(&rgb, w, h, &mut x).unwrap()), 0, "preprocess");

    let g: Vec<f32> = (0..spec.channels * spec.height * spec.width).map(|i| (i as f32 * 0.37).sin()).collect();
    for kernel in Kernel::ALL.into_iter().filter(|k| k.is_supported()) {
        let mut loc = spec.localizer(kernel);
        assert_eq!(
            allocations_of(|| {
                std::hint::black_box(loc.locate(&g).unwrap());
            }),
            0,
            "localizer {}",
            kernel.name()
        );
        // Tracking (track_weight) rewrites its own copy of the prior each frame, in place.
        loc.set_track(Some(mial::localize::Track { weight: 20.0, sigma: 2.0 }));
        assert_eq!(
            allocations_of(|| {
                for _ in 0..2 {
                    std::hint::black_box(loc.locate(&g).unwrap());
                }
            }),
            0,
            "tracked localizer {}",
            kernel.name()
        );
    }

    let yuyv = vec![100u8; 64 * 48 * 2];
    let mut out = vec![0u8; 64 * 48 * 3];
    assert_eq!(allocations_of(|| yuyv_to_rgb(&yuyv, 64, 48, &mut out).unwrap()), 0, "yuyv");

    let limits = mial::safety::Limits { min: [0.0; 3], max: [100.0; 3], step_mm: [5.0; 3], reach_mm: 320.0 };
    assert_eq!(
        allocations_of(|| {
            std::hint::black_box(limits.plan([50.0; 3], [1, -1, 0]).unwrap());
        }),
        0,
        "safety"
    );

    let mv = Request::MoveBy { dx: 1.0, dy: 2.0, dz: 3.0 };
    let mut parser = Parser::new();
    let reply = dobot::frame(84, 3, &7u64.to_le_bytes());
    assert_eq!(
        allocations_of(|| {
            drop(std::hint::black_box(dobot::encode(&mv)));
            drop(std::hint::black_box(line::encode(&Request::Gripper(Gripper::Closed))));
            parser.feed(&reply);
            drop(parser.next_frame().unwrap());
        }),
        0,
        "protocol encode and parse"
    );

    let mut hist = Histogram::new();
    assert_eq!(allocations_of(|| hist.record(Duration::from_micros(1234))), 0, "histogram");
}

#[test]
fn the_sim_camera_renders_without_allocating() {
    let view = mial::sim::camera::View::default();
    let world = mial::sim::World::new([220.0, 0.0, 60.0], mial::sim::layout(1, 2, 2, &view)).shared();
    let mut cam = mial::sim::camera::SimCamera::new(world, view, 120, 120);
    let mut frame = Frame::new(120, 120);
    assert_eq!(allocations_of(|| cam.grab(&mut frame, Duration::ZERO).unwrap()), 0);
}

#[test]
fn the_control_thread_allocates_nothing_per_tick_over_the_serial_link() {
    let view = mial::sim::camera::View::default();
    let world = mial::sim::World::new([220.0, 0.0, 60.0], mial::sim::layout(1, 2, 2, &view)).shared();
    let (mut arm, peer) =
        // A reply timeout no loaded machine reaches: a late reply is a link fault, whose
        // error report allocates (by design: it is not a per-tick path).
        mial::sim::arms::SimArm::Magician.spawn(world.clone(), None, Duration::from_millis(2000)).unwrap();
    let clock = Arc::new(MockClock::new());
    let mut rng = fastrand::Rng::with_seed(5);
    let brain = mial::pipeline::brain::ScriptedBrain::new(clock.clone(), move |_, _: &[f32]| {
        (Duration::from_millis(20), [rng.i32(-1..=1), rng.i32(-1..=1), 0], Gripper::from_action(rng.i32(0..=1)))
    });
    let limits = mial::safety::Limits {
        min: [150.0, -75.0, 5.0],
        max: [290.0, 75.0, 120.0],
        step_mm: [10.0; 3],
        reach_mm: 320.0,
    };
    let cfg = mial::pipeline::LoopConfig::builder(Duration::from_millis(200), limits)
        .max_consecutive_errors(3)
        .ticks(Some(60))
        .build();
    let cam = mial::sim::camera::SimCamera::new(world, view, 32, 32);
    let (stats, result) = mial::pipeline::run(
        &cfg,
        clock,
        Box::new(cam),
        Box::new(brain),
        crossbeam_channel::never(),
        &mut *arm,
        &AtomicBool::new(false),
        &mut |_| {},
    );
    result.unwrap();
    peer.stop().unwrap();
    assert_eq!(stats.counters.commands, 60);
    assert_eq!(stats.control_allocs, 0, "allocations on the control thread after warm-up; {:?}", stats.counters);
    // The scripted model allocates nothing, so the inference thread's count is the pipeline's
    // own hand-offs. crossbeam may grow a waker list the first time a channel blocks, which
    // can fall after warm-up; what must not happen is an allocation per frame.
    assert!(stats.inference_allocs <= 2, "{} allocations over 55 ticks", stats.inference_allocs);
}
