//! The paper's tasks in the simulator: the target the preference order names, the push and
//! suction physics, success criteria, the scripted expert through the real loop and serial
//! link, the demonstrations it writes, and the keyboard mapping of teleoperation.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use mial::cli::record::{self, RecordOptions};
use mial::cli::rollout::{self, RolloutOptions};
use mial::cli::teleop::{command, Command, TeleopBrain};
use mial::clock::MockClock;
use mial::config::Profile;
use mial::localize::Order;
use mial::robot::Gripper;
use mial::sim::arms::SimArm;
use mial::sim::camera::SimCamera;
use mial::sim::episode::{self, EpisodeSpec, ExpertBrain};
use mial::sim::spread::spread_seeds;
use mial::sim::task::{target_index, Raster, Task, REACH_DESCEND_MM, TASK_VIEW};
use mial::sim::{Object, ObjectKind, World};

const GRID: (usize, usize) = (24, 24);
const RASTER: Raster = Raster { camera: (96, 96), grid: GRID };

fn apple(x: f32, y: f32) -> Object {
    Object { kind: ObjectKind::Target, x, y, held: false }
}

/// The raster rule read off the camera's own pixels, apart from the naming code: each apple
/// drawn alone, the box of pixels it changes placed against the same box of an apple drawn at
/// a known place, so the 8 px square the sprite was blitted into; its centre's cell on the 4 px
/// grid of the 96 x 96 image (cells half open: a centre on a boundary is in the cell it opens);
/// the first apple in (row, column) order of those cells.
fn first_apple_in_the_image(layout: &[Object]) -> usize {
    let changed = |o: Object| -> (usize, usize) {
        let world = Arc::new(std::sync::Mutex::new(World::new([2000.0, 0.0, 60.0], vec![o])));
        let mut rgb = vec![0u8; 96 * 96 * 3];
        SimCamera::new(world, TASK_VIEW, 96, 96).render(&mut rgb);
        let ink: Vec<usize> = (0..96 * 96).filter(|&p| rgb[p * 3..p * 3 + 3] != [255, 255, 255]).collect();
        assert!(!ink.is_empty(), "{o:?} drawn");
        (ink.iter().map(|p| p / 96).min().unwrap(), ink.iter().map(|p| p % 96).min().unwrap())
    };
    // Pixel (50, 50) of the table: the square's corner at (46, 46), its centre at (50, 50).
    let (x, y) = TASK_VIEW.to_table(50.0 / 96.0, 50.0 / 96.0);
    let known = changed(apple(x, y));
    let cell = |o: &Object| {
        let (top, left) = changed(*o);
        let centre = |ink: usize, ink0: usize| 50 + ink - ink0;
        (centre(top, known.0) / 4, centre(left, known.1) / 4)
    };
    (0..layout.len()).filter(|&i| layout[i].kind == ObjectKind::Target).min_by_key(|&i| cell(&layout[i])).unwrap()
}

fn profile() -> Profile {
    Profile::load(&mial::cli::run::find_profile(None)).unwrap()
}

#[test]
fn the_target_is_the_first_apple_in_the_named_order_on_the_feature_grid() {
    // Independent of the scoring code: sort the apples' (row, column) cells by hand.
    for seed in 0..40 {
        let objects = Task::Reach.layout(seed, RASTER, Order::Raster);
        let apples: Vec<usize> = (0..objects.len()).filter(|&i| objects[i].kind == ObjectKind::Target).collect();
        assert!((2..=3).contains(&apples.len()), "several instances of the object of interest");
        let cells: Vec<(usize, usize)> = apples.iter().map(|&i| RASTER.cell(objects[i].x, objects[i].y)).collect();
        let by = |key: &dyn Fn((usize, usize)) -> (usize, usize)| {
            apples[(0..apples.len()).min_by_key(|&k| key(cells[k])).unwrap()]
        };
        assert_eq!(target_index(&objects, RASTER, Order::Raster), by(&|(r, c)| (r, c)));
        assert_eq!(target_index(&objects, RASTER, Order::ColumnMajor), by(&|(r, c)| (c, r)));
        // Raster order is "farthest from the base first" for this camera.
        let t = objects[target_index(&objects, RASTER, Order::Raster)];
        assert!(apples.iter().all(|&i| RASTER.cell(objects[i].x, 0.0).0 >= RASTER.cell(t.x, 0.0).0));
    }
}

#[test]
fn the_target_is_the_apple_the_image_shows_first_not_the_one_its_unseen_fraction_of_a_pixel_names() {
    // Each task's layouts against the rule read off the rendered pixels. The sprite is drawn on
    // whole pixels, up to half a pixel from the apple's centre; by that centre, which the image
    // cannot show, a few layouts in a hundred name an apple the image shows second.
    let mut unseen = 0;
    for task in [Task::Reach, Task::Push, Task::PickPlace] {
        for seed in 0..600 {
            let objects = task.layout(seed, RASTER, Order::Raster);
            let shown_first = first_apple_in_the_image(&objects);
            assert_eq!(target_index(&objects, RASTER, Order::Raster), shown_first, "{task:?} {seed}");
            let by_centre = |o: &Object| {
                let (u, v) = TASK_VIEW.to_pixel(o.x, o.y, 1, 1);
                ((v * 24.0) as usize, (u * 24.0) as usize)
            };
            let first = (0..objects.len()).filter(|&i| objects[i].kind == ObjectKind::Target);
            unseen += (first.min_by_key(|&i| by_centre(&objects[i])).unwrap() != shown_first) as usize;
        }
    }
    assert!(unseen >= 10, "the test meets layouts the two rules name differently ({unseen} of 1800)");
}

#[test]
fn a_low_tip_pushes_what_it_runs_into_and_a_high_one_passes_over() {
    let mut w = World::new([200.0, 60.0, 10.0], vec![apple(200.0, 30.0)]);
    for _ in 0..5 {
        w.move_by([0.0, -10.0, 0.0]);
    }
    let o = w.objects[0];
    assert!((o.y - (10.0 - mial::sim::CONTACT_MM)).abs() < 1e-3, "pushed ahead of the tip: {o:?}");
    assert!((o.x - 200.0).abs() < 1e-3, "straight on");
    let mut w = World::new([200.0, 60.0, 40.0], vec![apple(200.0, 30.0)]);
    for _ in 0..5 {
        w.move_by([0.0, -10.0, 0.0]);
    }
    assert_eq!(w.objects[0].y, 30.0, "the tip passed above");
    // Off centre by 6 mm: the normal is asin(6/18) = 19.5° off the motion, inside the
    // friction cone (atan 0.5 = 26.6°), so the object goes straight ahead, 6 mm to the side.
    let mut w = World::new([200.0, 60.0, 10.0], vec![apple(206.0, 30.0)]);
    for _ in 0..10 {
        w.move_by([0.0, -10.0, 0.0]);
    }
    let o = w.objects[0];
    assert!((o.x - 206.0).abs() < 1e-3, "kept its offset: {o:?}");
    let ahead = -(18.0f32 * 18.0 - 36.0).sqrt();
    assert!((o.y - (-40.0 + ahead)).abs() < 1e-2, "at contact distance ahead of the tip: {o:?}");
    // Off by 10 mm (33.7°): the contact slips and the object is thrown off sideways, out of
    // the tip's path.
    let mut w = World::new([200.0, 60.0, 10.0], vec![apple(210.0, 30.0)]);
    for _ in 0..10 {
        w.move_by([0.0, -10.0, 0.0]);
    }
    let o = w.objects[0];
    assert!(o.x > 210.0 + 5.0 && o.y > -40.0, "slipped aside and left behind: {o:?}");
}

#[test]
fn success_criteria_follow_the_paper() {
    let start = vec![apple(200.0, 100.0)];
    // Reach: within 2 cm of the object's top.
    let mut w = World::new([205.0, 105.0, 25.0], start.clone());
    assert!(Task::Reach.succeeded(&w, &start, 0));
    assert_eq!(Task::Reach.shortfall_mm(&w, &start, 0), 0.0);
    w.tip = [225.0, 100.0, 25.0];
    assert!(!Task::Reach.succeeded(&w, &start, 0), "25 mm off");
    // sqrt(25² + 10²) = 26.93 mm from the top, 6.93 beyond the tolerance.
    assert!((Task::Reach.shortfall_mm(&w, &start, 0) - 6.926).abs() < 1e-2);
    // Push: 30 cm of horizontal travel.
    w.objects[0].y = 100.0 - 299.0;
    assert!(!Task::Push.succeeded(&w, &start, 0));
    assert!((Task::Push.shortfall_mm(&w, &start, 0) - 1.0).abs() < 1e-3, "1 mm still to push");
    w.objects[0].y = 100.0 - 300.5;
    assert!(Task::Push.succeeded(&w, &start, 0));
    // Pick-and-place: released at the edge, not merely carried there.
    w.objects[0] = Object { y: -160.0, held: true, ..start[0] };
    w.gripper = Gripper::Closed;
    assert!(!Task::PickPlace.succeeded(&w, &start, 0));
    assert_eq!(Task::PickPlace.shortfall_mm(&w, &start, 0), 0.0, "at the edge, only not released");
    let far = vec![Object { y: -100.0, ..start[0] }];
    assert_eq!(Task::PickPlace.shortfall_mm(&World::new([0.0; 3], far.clone()), &far, 0), 50.0);
    w.set_gripper(Gripper::Open);
    assert!(Task::PickPlace.succeeded(&w, &start, 0));
}

#[test]
fn a_missed_grasp_went_for_the_object_beside_it_and_a_move_names_what_moved() {
    let banana = Object { kind: ObjectKind::Distractor(1), ..apple(200.0, -60.0) };
    let start = vec![apple(200.0, 100.0), apple(260.0, 0.0), banana];
    // The gripper closes 25 mm beside apple 0, too far for the suction: nothing moves.
    let mut w = World::new([200.0, 75.0, 5.0], start.clone());
    w.set_gripper(Gripper::Closed);
    assert!(w.objects.iter().all(|o| !o.held), "{:?}", w.objects);
    assert!(Task::PickPlace.engaging(&w, [10.0; 3]));
    assert_eq!(Task::PickPlace.engaged(&w, &start, Some(w.tip)), Some(0), "the miss beside apple 0");
    assert_eq!(Task::PickPlace.engaged(&w, &start, Some([205.0, -40.0, 5.0])), Some(2), "beside the banana");
    assert_eq!(Task::PickPlace.engaged(&w, &start, None), None, "never closed, nothing moved");
    // An object moved 30 cm is the one it went for, wherever the tip first engaged.
    w.objects[1].y = -300.0;
    assert_eq!(Task::Push.engaged(&w, &start, Some([200.0, 75.0, 5.0])), Some(1));
    // Reach reads the instance nearest the tip at the end.
    assert_eq!(Task::Reach.engaged(&World::new([250.0, 5.0, 30.0], start.clone()), &start, None), Some(1));
    assert!(!Task::Reach.engaging(&w, [10.0; 3]) && Task::Push.engaging(&w, [10.0; 3]), "tip at 5 mm");
}

#[test]
fn the_expert_does_every_task_through_the_loop_and_the_serial_link() {
    let profile = profile();
    let never = AtomicBool::new(false);
    // Reach and pick-and-place twice: starting down within 15 mm and only once centred (0).
    let runs = [
        (Task::Reach, REACH_DESCEND_MM),
        (Task::Reach, 0.0),
        (Task::Push, 0.0),
        (Task::PickPlace, 0.0),
        (Task::PickPlace, 15.0),
    ];
    for (task, descend_within_mm) in runs {
        for seed in 100..103 {
            let spec = EpisodeSpec::new(task, seed, (96, 96), GRID);
            let step_mm = profile.safety.step_mm;
            let out = episode::run(
                &profile,
                &spec,
                Arc::new(MockClock::new()),
                |world, target| Box::new(ExpertBrain { task, world, target, step_mm, descend_within_mm }),
                &never,
            )
            .unwrap();
            assert!(out.success, "{task:?} seed {seed} descent {descend_within_mm}: {out:?}");
            assert_eq!(out.shortfall_mm, 0.0, "{task:?} seed {seed}");
            assert_eq!((out.misses, out.outside_box), (0, 0), "{task:?} seed {seed}");
            assert_eq!(out.engaged, Some(out.target), "{task:?} seed {seed}: went for the named instance");
            assert_eq!(
                out.layout,
                task.layout(seed, RASTER, Order::Raster),
                "{task:?} seed {seed}: reports its layout"
            );
            assert_eq!(out.target, first_apple_in_the_image(&out.layout), "{task:?} seed {seed}: {:?}", out.layout);
            assert!(out.ticks < task.max_ticks() / 2 + 10, "{task:?}: {} ticks", out.ticks);
        }
    }
}

#[test]
fn recording_writes_episodes_at_the_control_rate_in_the_data_contract() {
    let (dir, report, meta) = record_expert(Task::PickPlace, 2, 7, (64, 48), 0.0);
    assert_eq!(report.episodes, 2);
    assert_eq!(meta["task"], "pick-place");
    assert_eq!(meta["grid"]["height"], 12);
    let ep = dir.path().join("ep-001");
    let read = |f: &str| npyz::NpyFile::new(std::fs::File::open(ep.join(f)).unwrap()).unwrap();
    let images = read("images.npy");
    let t = images.shape()[0];
    assert_eq!(images.shape(), &[t, 48, 64, 3]);
    let states: Vec<f32> = read("states.npy").into_vec().unwrap();
    let actions: Vec<i64> = read("actions.npy").into_vec().unwrap();
    let stamps: Vec<f64> = read("timestamps.npy").into_vec().unwrap();
    assert_eq!((states.len(), actions.len(), stamps.len()), (4 * t as usize, 4 * t as usize, t as usize));
    // The first state is the home pose in the bundle's units (cm), gripper open.
    assert_eq!(&states[..4], &[22.0, 0.0, 6.0, 0.0]);
    // One frame per 5 Hz tick: no tick skipped or doubled, and no drift. Frames are stamped when
    // captured, a few ms into their tick (more on a loaded machine), so a single interval may be
    // off by that delay, but never by half a tick, and the capture delay cannot accumulate.
    for pair in stamps.windows(2) {
        assert!((pair[1] - pair[0] - 0.2).abs() < 0.1, "{pair:?}");
    }
    let span = stamps[stamps.len() - 1] - stamps[0];
    assert!((span - 0.2 * (t - 1) as f64).abs() < 0.1, "{t} frames over {span} s");
    for a in actions.chunks(4) {
        assert!(a[..3].iter().all(|v| (-1..=1).contains(v)) && (0..=1).contains(&a[3]), "{a:?}");
    }
    // The suction went on, then off at the edge: the episode picked and placed.
    let grip: Vec<i64> = actions.chunks(4).map(|a| a[3]).collect();
    assert!(grip.contains(&1) && grip.last() == Some(&0), "{grip:?}");
    // Each state is the one before plus the step it commanded (10 mm = 1 cm per unit): the
    // actions recorded are the ones the arm executed.
    let pairs: Vec<_> = states.chunks(4).zip(actions.chunks(4)).collect();
    for w in pairs.windows(2) {
        let ((s0, a0), (s1, _)) = (w[0], w[1]);
        for k in 0..3 {
            assert!((s1[k] - s0[k] - a0[k] as f32).abs() < 1e-3, "axis {k}: {s0:?} + {a0:?} -> {s1:?}");
        }
    }
}

#[test]
fn teleop_keys_move_the_tip_the_way_it_moves_on_screen() {
    let key = |c| KeyEvent::new(c, KeyModifiers::NONE);
    assert_eq!(command(key(KeyCode::Up)), Some(Command::Step([1, 0, 0])), "up the image is away from the base");
    assert_eq!(command(key(KeyCode::Char('d'))), Some(Command::Step([0, -1, 0])), "right is −y");
    assert_eq!(command(key(KeyCode::Char('f'))), Some(Command::Step([0, 0, -1])));
    assert_eq!(command(KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL)), Some(Command::Quit));
    assert_eq!(command(key(KeyCode::Char('x'))), None);
    let (end, quit) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicBool::new(false)));
    let mut op = TeleopBrain::new(end.clone(), quit.clone());
    // The last motion key of the tick wins; space toggles the suction cup.
    assert_eq!(op.apply([Command::Step([1, 0, 0]), Command::Step([0, 1, 0]), Command::ToggleGripper]), [0, 1, 0]);
    assert_eq!(op.apply([]), [0, 0, 0], "no key, no motion");
    op.apply([Command::EndEpisode]);
    assert!(end.load(std::sync::atomic::Ordering::Acquire) && !quit.load(std::sync::atomic::Ordering::Acquire));
}

#[test]
fn a_spread_recording_takes_the_layouts_whose_targets_lie_apart_and_keeps_to_them_on_append() {
    let dir = tempfile::tempdir().unwrap();
    let quit = Arc::new(AtomicBool::new(false));
    let opts = RecordOptions { episodes: 2, spread: Some(40), ..record_opts(Task::Reach, dir.path(), 0, false) };
    let r = record::run(&opts, &mut Vec::new(), &mial::progress::Progress::hidden(), &quit).unwrap();
    assert_eq!(r.episodes, 2);
    let seeds: Vec<u64> = r.outcomes.iter().map(|o| o.seed).collect();
    assert_eq!(seeds, spread_seeds(Task::Reach, 0, 40, 2, RASTER, Order::Raster)[..]);
    // What the episodes show: the second target, as the recorder wrote it (unit image
    // coordinates), is farther from the first than any consecutive layout's from layout 0.
    let first_target = |ep: &str| -> Vec<f32> {
        let f = std::fs::File::open(dir.path().join(ep).join("targets.npy")).unwrap();
        npyz::NpyFile::new(f).unwrap().into_vec::<f32>().unwrap()[..2].to_vec()
    };
    let (a, b) = (first_target("ep-000"), first_target("ep-001"));
    let apart = (a[0] - b[0]).hypot(a[1] - b[1]);
    let consecutive_max = (1..40)
        .map(|s| {
            let o = Task::Reach.layout(s, RASTER, Order::Raster);
            let t = o[target_index(&o, RASTER, Order::Raster)];
            let (u, v) = mial::sim::task::TASK_VIEW.to_pixel(t.x, t.y, 1, 1);
            (u - a[0]).hypot(v - a[1])
        })
        .fold(0.0f32, f32::max);
    assert!((apart - consecutive_max).abs() < 1e-4, "{apart} vs the farthest of the pool {consecutive_max}");
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["spread_pool"], 40);
    // Appending consecutive layouts to a spread recording would mix two kinds: refused.
    let plain = RecordOptions { seed: 500, ..record_opts(Task::Reach, dir.path(), 0, true) };
    let e = record::run(&plain, &mut Vec::new(), &mial::progress::Progress::hidden(), &quit).unwrap_err().to_string();
    assert!(e.contains("spread_pool") && e.contains("meta.json"), "{e}");
}

/// `mial record`'s defaults for one expert episode of `task` at 96×96 into `out`.
fn record_opts(task: Task, out: &std::path::Path, seed: u64, append: bool) -> RecordOptions {
    RecordOptions {
        task,
        episodes: 1,
        seed,
        spread: None,
        out: out.to_path_buf(),
        teleop: false,
        camera: (96, 96),
        noise: 0.0,
        descend_within_mm: task.default_descent_mm(),
        append,
        arm: SimArm::Magician,
        rerun: None,
    }
}

/// Records `episodes` expert demonstrations into a fresh directory; returns it, the report
/// and the parsed meta.json.
fn record_expert(
    task: Task,
    episodes: usize,
    seed: u64,
    camera: (usize, usize),
    noise: f64,
) -> (tempfile::TempDir, record::RecordReport, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let opts = RecordOptions { episodes, camera, noise, ..record_opts(task, dir.path(), seed, false) };
    let report =
        record::run(&opts, &mut Vec::new(), &mial::progress::Progress::hidden(), &Arc::new(AtomicBool::new(false)))
            .unwrap();
    let meta = serde_json::from_slice(&std::fs::read(dir.path().join("meta.json")).unwrap()).unwrap();
    (dir, report, meta)
}

fn rollout_opts(task: Task, bundle: &str, episodes: usize, order: Option<Order>) -> RolloutOptions {
    RolloutOptions {
        task,
        bundle: crate::util::model(bundle),
        episodes,
        seed: 1000,
        order,
        record_frames: None,
        arm: SimArm::Magician,
        precision: mial::bundle::Precision::F32,
        temperature: None,
        sample_seed: None,
        rerun: None,
    }
}

#[test]
fn a_rollout_refuses_a_bundle_that_cannot_drive_the_arm() {
    let e = rollout::run(&rollout_opts(Task::Reach, "loc-score-n32", 1, None), &mial::progress::Progress::hidden())
        .unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("loc-score-n32") && msg.contains("dx, dy, dz and gripper"), "{msg}");
    let e = rollout::run(
        &rollout_opts(Task::Reach, "loc-fc-n32", 1, Some(Order::ColumnMajor)),
        &mial::progress::Progress::hidden(),
    )
    .unwrap_err();
    assert!(e.to_string().starts_with("--order"), "{e}");
}

#[test]
fn a_failed_rollout_leaves_its_frames_and_a_tick_log_that_replays_the_arm() {
    // The parity bundle's policy is untrained: it drives the arm into the box's edge and fails.
    let dir = tempfile::tempdir().unwrap();
    let opts = RolloutOptions {
        record_frames: Some(dir.path().to_path_buf()),
        ..rollout_opts(Task::Reach, "parity-score", 1, None)
    };
    let report = rollout::run(&opts, &mial::progress::Progress::hidden()).unwrap();
    let out = &report.outcomes[0];
    assert!(!out.success && out.ticks == Task::Reach.max_ticks(), "{out:?}");
    let film = dir.path().join("reach-seed-1000");
    let csv = std::fs::read_to_string(film.join("ticks.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len() as u64, out.ticks);
    assert!(film.join(format!("tick-{:03}.png", out.ticks - 1)).exists());
    // Replay: each state is the one before plus its command, held inside the task's box (cm).
    let limits = Task::Reach.limits([10.0; 3]);
    let parse = |r: &Vec<&str>| -> ([f32; 3], [f32; 3]) {
        let s: Vec<f32> = r[1].split(' ').map(|v| v.parse().unwrap()).collect();
        let a: Vec<f32> = r[4..7].iter().map(|v| v.parse().unwrap()).collect();
        ([s[0], s[1], s[2]], [a[0], a[1], a[2]])
    };
    let step = |(s, a): ([f32; 3], [f32; 3])| -> [f32; 3] {
        std::array::from_fn(|k| (s[k] + a[k]).clamp(limits.min[k] / 10.0, limits.max[k] / 10.0))
    };
    for w in rows.windows(2) {
        assert_eq!(step(parse(&w[0])), parse(&w[1]).0, "{:?} -> {:?}", w[0], w[1]);
    }
    // The shortfall is the last position's distance to the target's top (15 mm) beyond 2 cm.
    let (objects, target) = episode::setup(&EpisodeSpec::new(Task::Reach, 1000, (96, 96), GRID));
    let tip = step(parse(rows.last().unwrap())).map(|v| v * 10.0);
    let o = objects[target];
    let d = ((tip[0] - o.x).powi(2) + (tip[1] - o.y).powi(2) + (tip[2] - 15.0).powi(2)).sqrt();
    assert!((out.shortfall_mm - (d - 20.0)).abs() < 0.5, "{} vs {}", out.shortfall_mm, d - 20.0);
}

#[test]
fn noisy_demonstrations_send_perturbed_steps_and_label_what_the_expert_wanted() {
    let (dir, report, meta) = record_expert(Task::Reach, 3, 20, (96, 96), 0.3);
    assert_eq!(report.episodes, 3, "the expert recovers from the noise");
    assert_eq!(meta["noise"], 0.3);
    let view = |k: &str| meta["view_mm"][k].as_f64().unwrap() as f32;
    assert_eq!(meta["descend_within_mm"], 15.0);
    let (mut perturbed, mut ticks, mut climbs, mut descents_correcting) = (0, 0, 0, 0);
    for ep in 0..3 {
        let ep = dir.path().join(format!("ep-{ep:03}"));
        let read = |f: &str| npyz::NpyFile::new(std::fs::File::open(ep.join(f)).unwrap()).unwrap();
        let states: Vec<f32> = read("states.npy").into_vec().unwrap();
        let labels: Vec<i64> = read("actions.npy").into_vec().unwrap();
        let sent: Vec<i64> = read("executed.npy").into_vec().unwrap();
        let targets: Vec<f32> = read("targets.npy").into_vec().unwrap();
        let t = states.len() / 4;
        for i in 0..t {
            let (s, a, e) = (&states[4 * i..4 * i + 4], &labels[4 * i..4 * i + 4], &sent[4 * i..4 * i + 4]);
            ticks += 1;
            perturbed += usize::from(a[..2] != e[..2]);
            assert_eq!((a[2], a[3]), (e[2], e[3]), "only dx, dy are perturbed");
            // The label is the reach expert's rule, from the target's table position (unit
            // image coordinates -> mm through the view) and the tip: toward it, 5 mm dead band;
            // down to 20 mm once within 15 mm on both axes, else at travel height (60 mm), and
            // a tip the noise caught below travel height outside those 15 mm climbs first.
            let (u, v) = (targets[2 * i], targets[2 * i + 1]);
            let goal = [
                view("x_far") + v * (view("x_near") - view("x_far")),
                view("y_left") + u * (view("y_right") - view("y_left")),
            ];
            let toward = |k: usize| {
                let d = goal[k] - s[k] * 10.0;
                (d > 5.0) as i64 - (d < -5.0) as i64
            };
            let above = (0..2).all(|k| (goal[k] - s[k] * 10.0).abs() <= 15.0);
            let z_goal = if above { 20.0 } else { 60.0 };
            let dz = |z: f32| (z_goal - z > 5.0) as i64 - (z_goal - z < -5.0) as i64;
            let want = if !above && s[2] * 10.0 < 55.0 { [0, 0, 1] } else { [toward(0), toward(1), dz(s[2] * 10.0)] };
            assert_eq!(&a[..3], &want, "tick {i}: goal {goal:?}, tip {s:?}");
            climbs += usize::from(want == [0, 0, 1]);
            descents_correcting += usize::from(want[2] == -1 && want[..2] != [0, 0]);
            // What was sent is what moved the arm.
            if i + 1 < t {
                for k in 0..3 {
                    assert!((states[4 * (i + 1) + k] - s[k] - e[k] as f32).abs() < 1e-3, "tick {i} axis {k}");
                }
            }
        }
    }
    // 30 % of ticks draw a random (dx, dy), 8 in 9 of which differ from the expert's.
    assert!(perturbed * 10 > ticks, "{perturbed} of {ticks} ticks perturbed");
    assert!(climbs > 0, "no tick shows a recovery");
    assert!(descents_correcting > 0, "no tick goes down while still centring");
}

#[test]
fn pick_and_place_demonstrations_start_down_within_the_band_and_close_only_once_centred() {
    let dir = tempfile::tempdir().unwrap();
    let opts =
        RecordOptions { episodes: 3, descend_within_mm: 15.0, ..record_opts(Task::PickPlace, dir.path(), 30, false) };
    let never = Arc::new(AtomicBool::new(false));
    let report = record::run(&opts, &mut Vec::new(), &mial::progress::Progress::hidden(), &never).unwrap();
    assert_eq!((report.episodes, report.tried), (3, 3), "every episode placed its apple");
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("meta.json")).unwrap()).unwrap();
    assert_eq!(meta["descend_within_mm"], 15.0);
    let (mut descents_correcting, mut closes) = (0, 0);
    for ep in 0..3 {
        let ep = dir.path().join(format!("ep-{ep:03}"));
        let read = |f: &str| npyz::NpyFile::new(std::fs::File::open(ep.join(f)).unwrap()).unwrap();
        let states: Vec<f32> = read("states.npy").into_vec().unwrap();
        let labels: Vec<i64> = read("actions.npy").into_vec().unwrap();
        let targets: Vec<f32> = read("targets.npy").into_vec().unwrap();
        for i in 0..states.len() / 4 {
            let (s, a) = (&states[4 * i..4 * i + 4], &labels[4 * i..4 * i + 4]);
            if s[3] > 0.5 {
                break; // holding: the carry to the edge does not depend on the band
            }
            // Before the grasp, the rule written out: toward the apple (5 mm dead band), down
            // to 20 mm once within 15 mm on both axes, else at travel height (60 mm); the
            // gripper closes (label 1) only at 20 mm with both axes inside the dead band.
            let (u, v) = (targets[2 * i], targets[2 * i + 1]);
            let goal = [370.0 - v * 370.0, 185.0 - u * 370.0];
            let d = [goal[0] - s[0] * 10.0, goal[1] - s[1] * 10.0];
            let toward = |k: usize| (d[k] > 5.0) as i64 - (d[k] < -5.0) as i64;
            let z_goal = if d.iter().all(|e| e.abs() <= 15.0) { 20.0 } else { 60.0 };
            let dz = (z_goal - s[2] * 10.0 > 5.0) as i64 - (z_goal - s[2] * 10.0 < -5.0) as i64;
            let want = [toward(0), toward(1), dz];
            let close = want == [0, 0, 0] && s[2] * 10.0 <= 25.0;
            assert_eq!((&a[..3], a[3]), (&want[..], close as i64), "tick {i}: goal {goal:?}, tip {s:?}");
            descents_correcting += usize::from(dz == -1 && want[..2] != [0, 0]);
            closes += usize::from(close);
        }
    }
    assert!(descents_correcting > 0, "no tick goes down while still centring");
    assert_eq!(closes, 3, "one grasp per episode");
    // Without the band (the default) pick-and-place records as every earlier recording did.
    let (_dir, _, meta) = record_expert(Task::PickPlace, 1, 30, (96, 96), 0.0);
    assert!(meta["descend_within_mm"].is_null(), "{meta}");
}

#[test]
fn a_recording_is_never_mixed_refused_unless_appending_and_append_continues_it() {
    let (dir, _, meta) = record_expert(Task::Reach, 1, 0, (96, 96), 0.0);
    let opts = |append: bool, seed: u64, camera: (usize, usize)| RecordOptions {
        camera,
        ..record_opts(Task::Reach, dir.path(), seed, append)
    };
    let quit = Arc::new(AtomicBool::new(false));
    let before = std::fs::read(dir.path().join("ep-000/states.npy")).unwrap();
    // Without --append: refused before any episode runs, nothing touched.
    let e = record::run(&opts(false, 5, (96, 96)), &mut Vec::new(), &mial::progress::Progress::hidden(), &quit)
        .unwrap_err()
        .to_string();
    assert!(e.contains("--append") && e.contains(&dir.path().display().to_string()), "{e}");
    assert_eq!(std::fs::read(dir.path().join("ep-000/states.npy")).unwrap(), before);
    // Another camera, or a layout already there: refused.
    let e = record::run(&opts(true, 5, (64, 64)), &mut Vec::new(), &mial::progress::Progress::hidden(), &quit)
        .unwrap_err()
        .to_string();
    assert!(e.contains("camera") && e.contains("meta.json"), "{e}");
    let e = record::run(&opts(true, 0, (96, 96)), &mut Vec::new(), &mial::progress::Progress::hidden(), &quit)
        .unwrap_err()
        .to_string();
    assert!(e.contains("--seed") && e.contains("layout 0"), "{e}");
    // Another expert: refused.
    let other = RecordOptions { descend_within_mm: 0.0, ..opts(true, 5, (96, 96)) };
    let e = record::run(&other, &mut Vec::new(), &mial::progress::Progress::hidden(), &quit).unwrap_err().to_string();
    assert!(e.contains("descend_within_mm") && e.contains("meta.json"), "{e}");
    // A half-written episode left by an interruption is not an episode.
    std::fs::create_dir(dir.path().join("ep-001.partial")).unwrap();
    let r = record::run(&opts(true, 5, (96, 96)), &mut Vec::new(), &mial::progress::Progress::hidden(), &quit).unwrap();
    assert_eq!(r.episodes, 1);
    let after: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("meta.json")).unwrap()).unwrap();
    assert_eq!(after["episodes"], 2);
    assert_eq!(after["first_seed"], meta["first_seed"]);
    let seeds: Vec<u64> = after["outcomes"].as_array().unwrap().iter().map(|o| o["seed"].as_u64().unwrap()).collect();
    assert_eq!(seeds.first(), Some(&0));
    assert!(seeds.contains(&5), "{seeds:?}");
    assert_eq!(std::fs::read(dir.path().join("ep-000/states.npy")).unwrap(), before, "episode 0 untouched");
    assert!(dir.path().join("ep-001/states.npy").is_file());
    assert!(!dir.path().join("ep-001.partial").exists());
}

#[test]
fn a_push_recording_made_before_the_reach_descent_was_recorded_takes_more_episodes() {
    let (dir, _, _) = record_expert(Task::Push, 1, 0, (96, 96), 0.0);
    let meta_path = dir.path().join("meta.json");
    let mut meta: serde_json::Value = serde_json::from_slice(&std::fs::read(&meta_path).unwrap()).unwrap();
    assert!(meta["descend_within_mm"].is_null(), "push records no descent");
    meta.as_object_mut().unwrap().remove("descend_within_mm");
    std::fs::write(&meta_path, serde_json::to_vec(&meta).unwrap()).unwrap();
    let opts = record_opts(Task::Push, dir.path(), 5, true);
    let quit = Arc::new(AtomicBool::new(false));
    let r = record::run(&opts, &mut Vec::new(), &mial::progress::Progress::hidden(), &quit).unwrap();
    assert_eq!(r.episodes, 1);
    assert!(dir.path().join("ep-001/states.npy").is_file());
}

#[test]
fn the_expert_does_every_task_on_the_simulated_motomini_over_hses() {
    let mut profile =
        Profile::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware-config/sim.toml")).unwrap();
    // Room for a loaded test machine: a reply later than the timeout would end the episode.
    profile.robot.reply_timeout_ms = 150;
    for task in [Task::Reach, Task::Push, Task::PickPlace] {
        let spec = EpisodeSpec { arm: SimArm::MotoMini, ..EpisodeSpec::new(task, 3, (96, 96), GRID) };
        let step_mm = profile.safety.step_mm;
        let out = episode::run(
            &profile,
            &spec,
            Arc::new(MockClock::new()),
            |world, target| {
                Box::new(ExpertBrain { task, world, target, step_mm, descend_within_mm: task.default_descent_mm() })
            },
            &AtomicBool::new(false),
        )
        .unwrap();
        assert!(out.success, "{task:?}: {out:?}");
        assert_eq!(out.outside_box, 0);
        assert!(out.error.is_none(), "{out:?}");
    }
}

#[cfg(not(feature = "rerun"))]
#[test]
fn a_rerun_recording_is_refused_up_front_by_a_build_without_rerun() {
    let target = Some(mial::pipeline::watch::RerunTarget::File(std::env::temp_dir().join("never.rrd")));
    let opts = RolloutOptions { rerun: target, ..rollout_opts(Task::Reach, "il-reach-score", 1, None) };
    let e = rollout::run(&opts, &mial::progress::Progress::hidden()).unwrap_err().to_string();
    assert!(e.contains("--rerun") && e.contains("--features rerun"), "{e}");
}

/// Rerun's own reader (the `rerun-sdk` Python package, `models/train/tests/rerun_reader.py`)
/// opens the recording of a rollout and finds every stream, one row per model step. Needs a
/// Python with rerun-sdk as MIAL_RERUN_PYTHON (e.g. the LeRobot venv, which brings it).
#[cfg(feature = "rerun")]
#[test]
fn a_rollout_recording_opens_in_rerun_with_every_stream() {
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("rollout.rrd");
    let target = Some(mial::pipeline::watch::RerunTarget::File(rrd.clone()));
    let opts = RolloutOptions { rerun: target, ..rollout_opts(Task::Reach, "il-reach-score", 2, None) };
    let report = rollout::run(&opts, &mial::progress::Progress::hidden()).unwrap();
    let summary = report.rerun.expect("a recording was asked for");
    let steps: u64 = report.outcomes.iter().map(|o| o.commands + o.misses).sum();
    assert!(summary.logged > 0 && summary.logged + summary.dropped >= steps, "{summary:?}, {steps} steps");
    let python = std::env::var("MIAL_RERUN_PYTHON").expect("MIAL_RERUN_PYTHON: a Python with rerun-sdk");
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/train/tests/rerun_reader.py");
    let out =
        std::process::Command::new(python).arg(script).arg(&rrd).arg(summary.logged.to_string()).output().unwrap();
    assert!(out.status.success(), "{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
}

#[test]
fn a_sampled_rollout_repeats_with_its_seed_and_refuses_a_bad_temperature() {
    // The parity bundle's untrained heads are spread: a draw takes another path than greedy.
    let film = |temperature: Option<f32>, sample_seed: Option<u64>| -> String {
        let dir = tempfile::tempdir().unwrap();
        let opts = RolloutOptions {
            record_frames: Some(dir.path().to_path_buf()),
            temperature,
            sample_seed,
            ..rollout_opts(Task::Reach, "parity-score", 1, None)
        };
        let report = rollout::run(&opts, &mial::progress::Progress::hidden()).unwrap();
        assert_eq!(report.temperature, temperature);
        assert_eq!(report.sample_seed, temperature.map(|_| sample_seed.unwrap_or(1000)));
        std::fs::read_to_string(dir.path().join("reach-seed-1000/ticks.csv")).unwrap()
    };
    let drawn = film(Some(1.0), None);
    assert_eq!(drawn, film(Some(1.0), Some(1000)), "the layout seed seeds the draw");
    assert_ne!(drawn, film(None, None));
    assert_ne!(drawn, film(Some(1.0), Some(1)), "another sample seed draws again on the same layout");
    let opts = RolloutOptions { temperature: Some(0.0), ..rollout_opts(Task::Reach, "parity-score", 1, None) };
    let e = rollout::run(&opts, &mial::progress::Progress::hidden()).unwrap_err();
    assert!(e.to_string().starts_with("--temperature"), "{e}");
}
