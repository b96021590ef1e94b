//! Hostile and careless input: every class is refused with the file, key or flag named,
//! before anything moves. One test per class; docs/robustness.md ("Bad inputs") lists them.

use std::path::{Path, PathBuf};
use std::process::Command;

use mial::bundle::{Bundle, BundleError, LocalizationSpec, Manifest};
use mial::config::Profile;
use mial::localize::RefineCentre;
use mial::rig::{Rig, RigError};
use mial::swap::SwapError;

use crate::util::{edit_onnx, fill_tensor, initializer, Scratch};

/// The sim profile driving `bundle` with a `w`×`h` camera, written beside nothing: every
/// path in it is absolute.
fn sim_profile(bundle: &Path, (w, h): (usize, usize)) -> Profile {
    let sim = Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware-config/sim.toml");
    let text = std::fs::read_to_string(&sim)
        .unwrap()
        .replacen("bundle = \"../models/paper-score-120\"", &format!("bundle = {:?}", bundle.display().to_string()), 1)
        .replacen("width = 120", &format!("width = {w}"), 1)
        .replacen("height = 120", &format!("height = {h}"), 1);
    Profile::parse(&text, &sim).unwrap()
}

fn start_up_error(bundle: &Path) -> RigError {
    Rig::open(&sim_profile(bundle, (48, 32)), Some(1)).map(|_| ()).expect_err("the bundle must be refused")
}

fn mial() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mial"))
}

#[test]
fn a_bundle_whose_weights_compute_nan_or_inf_is_refused_at_start_up() {
    for value in [f32::NAN, f32::INFINITY] {
        let s = Scratch::of("parity-score");
        edit_onnx(&s, "vision.onnx", |m| fill_tensor(initializer(m, "body.0.bias"), value));
        // Bundle::open alone cannot see it (every check of the files passes) ...
        Bundle::open(&s.dir).unwrap();
        // ... but start-up runs the golden pairs, as a swap does. Where tract's tanh turns the
        // NaN into a constant map (x86) the pairs disagree; where it passes the NaN on (its
        // aarch64 kernels) the first golden step fails on a non-finite g. Refused either way.
        let e = start_up_error(&s.dir);
        assert!(matches!(e, RigError::Model(SwapError::ParityMismatch { .. } | SwapError::Parity(_))), "{value}: {e}");
        let text = e.to_string();
        assert!(text.contains("golden parity fails") || text.contains("non-finite"), "{text}");
    }
}

#[test]
fn a_policy_that_ignores_its_input_is_refused_at_start_up() {
    let s = Scratch::of("parity-score");
    edit_onnx(&s, "policy.onnx", |m| fill_tensor(initializer(m, "trunk.0.weight"), 0.0));
    let e = start_up_error(&s.dir);
    assert!(matches!(e, RigError::Model(SwapError::ParityMismatch { .. })), "{e}");
}

/// A scratch parity bundle whose first golden f is NaN (rehashed: only the content is wrong).
fn nan_golden() -> Scratch {
    let s = Scratch::of("parity-score");
    let f = std::fs::read(s.path("golden/00/f.npy")).unwrap();
    // The two f32 at the end of the .npy are f; NaN them.
    let mut nan = f.clone();
    let n = nan.len();
    for k in 0..2 {
        nan[n - 8 + 4 * k..n - 4 + 4 * k].copy_from_slice(&f32::NAN.to_le_bytes());
    }
    s.replace_rehashed("golden/00/f.npy", &nan);
    s
}

#[test]
fn golden_files_full_of_nan_fail_parity() {
    let s = nan_golden();
    let parity = mial::golden::check(&s.dir, mial::localize::Kernel::Scalar).unwrap();
    assert!(parity.max_diff.f.is_infinite(), "{parity:?}");
    assert!(!parity.passes());
    assert!(mial::golden::max_abs(&[1.0], &[f32::NAN]).is_infinite());
    assert!(mial::golden::max_abs(&[f32::INFINITY], &[f32::INFINITY]).is_infinite());
}

#[test]
fn inspect_exits_non_zero_on_a_parity_failure() {
    let s = nan_golden();
    let out = mial().arg("inspect").arg(&s.dir).output().unwrap();
    assert!(!out.status.success(), "inspect must fail on parity FAIL");
    assert!(String::from_utf8_lossy(&out.stdout).contains("FAIL"));
    assert!(String::from_utf8_lossy(&out.stderr).contains("golden parity fails"));
}

#[test]
fn graph_data_outside_the_graph_file_is_refused_even_when_listed() {
    let s = Scratch::of("parity-score");
    let mut weights = Vec::new();
    edit_onnx(&s, "vision.onnx", |m| {
        let t = initializer(m, "body.0.weight");
        weights = std::mem::take(&mut t.raw_data);
        t.data_location = Some(1);
        for (key, value) in [("location", "w.bin".to_string()), ("length", weights.len().to_string())] {
            t.external_data.push(tract_onnx::pb::StringStringEntryProto { key: key.into(), value });
        }
    });
    std::fs::write(s.path("w.bin"), &weights).unwrap();
    let e = Bundle::open(&s.dir).unwrap_err();
    assert!(matches!(e, BundleError::ExternalData { ref location, .. } if location == "w.bin"), "{e}");
    // Listing it does not help: tract would read it outside the checked bytes.
    s.edit_manifest("[files]", &format!("[files]\n\"w.bin\" = \"{}\"", crate::util::hex(&weights)));
    let e = Bundle::open(&s.dir).unwrap_err().to_string();
    assert!(e.contains("vision.onnx") && e.contains("body.0.weight") && e.contains("inline"), "{e}");
}

#[test]
fn paths_that_leave_the_bundle_or_are_not_regular_files_are_refused_by_name() {
    let listed = |s: &Scratch, path: &str| {
        s.edit_manifest("[files]", &format!("[files]\n{path:?} = \"{}\"", "0".repeat(64)));
        Manifest::load(&s.dir).and_then(|m| m.verify_checksums(&s.dir).map(|_| ())).unwrap_err()
    };
    for path in ["../../etc/passwd", "/etc/passwd", "./vision.onnx", "golden/../../x"] {
        let s = Scratch::of("parity-score");
        let e = listed(&s, path);
        assert!(matches!(e, BundleError::NotInBundle { .. }), "{path}: {e}");
        assert!(e.to_string().contains(path), "{e}");
    }
    // A symlink (to a file inside or outside), a device behind a symlink, a FIFO, a directory.
    let s = Scratch::of("parity-score");
    std::os::unix::fs::symlink(s.path("vision.onnx"), s.path("link.onnx")).unwrap();
    std::os::unix::fs::symlink("/dev/zero", s.path("zero")).unwrap();
    std::fs::create_dir(s.path("dir")).unwrap();
    let fifo = s.path("pipe");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    for (name, why) in
        [("link.onnx", "symbolic link"), ("zero", "symbolic link"), ("pipe", "regular file"), ("dir", "regular file")]
    {
        let t = Scratch::of("parity-score");
        for n in ["link.onnx", "zero", "pipe", "dir"] {
            let _ = std::fs::rename(s.path(n), t.path(n));
        }
        let e = listed(&t, name).to_string();
        assert!(e.contains(name) && e.contains(why), "{name}: {e}");
        for n in ["link.onnx", "zero", "pipe", "dir"] {
            let _ = std::fs::rename(t.path(n), s.path(n));
        }
    }
    // A golden folder outside the bundle.
    let s = Scratch::of("parity-score");
    s.edit_manifest("dir = \"golden\"", "dir = \"../golden\"");
    let e = Manifest::load(&s.dir).unwrap_err().to_string();
    assert!(e.contains("golden.dir"), "{e}");
}

#[test]
fn files_larger_than_mial_reads_are_refused_before_reading() {
    let s = Scratch::of("parity-score");
    // Sparse: no disk is used, and the size check refuses before a byte is read.
    let f = std::fs::OpenOptions::new().append(true).open(s.path("manifest.toml")).unwrap();
    f.set_len(mial::bundle::MAX_MANIFEST_BYTES + 1).unwrap();
    let e = Manifest::load(&s.dir).unwrap_err();
    assert!(matches!(e, BundleError::TooLarge { ref file, .. } if file == "manifest.toml"), "{e}");
    let s = Scratch::of("parity-score");
    let f = std::fs::OpenOptions::new().append(true).open(s.path("vision.onnx")).unwrap();
    f.set_len(mial::bundle::MAX_FILE_BYTES + 1).unwrap();
    let e = Bundle::open(&s.dir).unwrap_err();
    assert!(matches!(e, BundleError::TooLarge { ref file, .. } if file == "vision.onnx"), "{e}");
}

#[test]
fn a_refine_window_out_of_bounds_or_half_given_is_refused_naming_its_field() {
    let cases = [
        ("refine_radius = 0\nrefine_weights = [3.0]", "localization.refine_radius"),
        ("refine_radius = 99\nrefine_weights = [3.0]", "localization.refine_radius"),
        ("refine_radius = 2\nrefine_weights = [nan]", "localization.refine_weights"),
        ("refine_radius = 2\nrefine_weights = [3.0, 1.0]", "localization.refine_weights"),
        ("refine_radius = 2", "localization.refine_weights"),
        ("refine_weights = [3.0]", "localization.refine_radius"),
        ("refine_radius = 2\nrefine_weights = [3.0]\nrefine_centre = \"argmax\"", "localization.refine_centre"),
        ("refine_centre = \"peak\"", "localization.refine_weights"),
    ];
    for (extra, field) in cases {
        let e = Manifest::load(&score_bundle_with(extra).dir).unwrap_err().to_string();
        assert!(e.contains(field), "{extra}: {e}");
    }
    // Well formed, the same bundle loads with the window.
    let spec = softmax_of(&score_bundle_with("refine_radius = 2\nrefine_weights = [3.0]"));
    assert_eq!(spec.refine.map(|r| (r.radius, r.centre)), Some((2, RefineCentre::F)));
    let spec = softmax_of(&score_bundle_with("refine_radius = 2\nrefine_weights = [3.0]\nrefine_centre = \"peak\""));
    assert_eq!(spec.refine.map(|r| r.centre), Some(RefineCentre::Peak));
}

/// A copy of the parity-score bundle with `extra` added to its `[localization]` table.
fn score_bundle_with(extra: &str) -> Scratch {
    let score = "score_weight = -8.0";
    let s = Scratch::of("parity-score");
    s.edit_manifest(score, &format!("{score}\n{extra}"));
    s
}

fn softmax_of(s: &Scratch) -> mial::bundle::SoftmaxSpec {
    let LocalizationSpec::SpatialSoftmax(spec) = Manifest::load(&s.dir).unwrap().localization else {
        panic!("parity-score is a spatial softmax")
    };
    spec
}

#[test]
fn a_tracking_bump_out_of_bounds_or_half_given_is_refused_naming_its_field() {
    let cases = [
        ("track_weight = 0.0\ntrack_sigma = 2.0", "localization.track_weight"),
        ("track_weight = -5.0\ntrack_sigma = 2.0", "localization.track_weight"),
        ("track_weight = nan\ntrack_sigma = 2.0", "localization.track_weight"),
        ("track_weight = 1e9\ntrack_sigma = 2.0", "localization.track_weight"),
        ("track_weight = 20.0\ntrack_sigma = 0.0", "localization.track_sigma"),
        ("track_weight = 20.0\ntrack_sigma = inf", "localization.track_sigma"),
        ("track_weight = 20.0\ntrack_sigma = 1000.0", "localization.track_sigma"),
        ("track_weight = 20.0", "localization.track_sigma"),
        ("track_sigma = 2.0", "localization.track_weight"),
    ];
    for (extra, field) in cases {
        let e = Manifest::load(&score_bundle_with(extra).dir).unwrap_err().to_string();
        assert!(e.contains(field), "{extra}: {e}");
    }
    let spec = softmax_of(&score_bundle_with("track_weight = 20.0\ntrack_sigma = 2.0"));
    assert_eq!(spec.track.map(|t| (t.weight, t.sigma)), Some((20.0, 2.0)));
}

#[test]
fn sizes_are_bounded_before_tract_or_an_allocation_sees_them() {
    let cases = [
        ("width = 48", "width = 100000", "input.width"),
        ("channels = 1", "channels = 100000000", "localization.channels"),
        ("height = 8", "height = 100000", "localization.height"),
        ("cases = 3", "cases = 1000000", "golden.cases"),
    ];
    for (from, to, field) in cases {
        let s = Scratch::of("parity-score");
        s.edit_manifest(from, to);
        let e = Manifest::load(&s.dir).unwrap_err().to_string();
        assert!(e.contains(field), "{to}: {e}");
    }
    // A sprite size the scene renderer cannot lay out: refused naming the field.
    for sprite in ["40", "1000", "-1"] {
        let s = Scratch::of("loc-score-n32");
        s.edit_manifest("sprite = 12", &format!("sprite = {sprite}"));
        let e = mial::cli::eval::localization(
            &s.dir,
            4,
            0,
            None,
            mial::bundle::Precision::F32,
            &mial::progress::Progress::hidden(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("source.sprite"), "sprite {sprite}: {e}");
    }
    let e = mial::cli::eval::localization(
        &crate::util::model("loc-score-n32"),
        99_999_999_999,
        0,
        None,
        mial::bundle::Precision::F32,
        &mial::progress::Progress::hidden(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("--n"), "{e}");
}

#[test]
fn a_crop_outside_the_camera_frame_is_refused_before_the_arm_starts() {
    let s = Scratch::of("parity-score");
    s.edit_manifest("resize = \"none\"", "resize = \"nearest\"\ncrop = [40, 20, 48, 32]");
    let e = start_up_error(&s.dir);
    assert!(matches!(e, RigError::Model(SwapError::Input { .. })), "{e}");
    assert!(e.to_string().contains("48×32"), "{e}");
}

/// Each (from, to, key): the committed profile `name` with `from` replaced by `to` is refused,
/// the error naming `key` and the file.
fn assert_refused(name: &str, cases: &[(&str, &str, &str)]) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware-config").join(name);
    let text = std::fs::read_to_string(&path).unwrap();
    for (from, to, key) in cases {
        assert!(text.contains(from), "{name} has no {from:?}");
        let e = Profile::parse(&text.replacen(from, to, 1), &path).unwrap_err().to_string();
        assert!(e.contains(key) && e.contains(name), "{to}: {e}");
    }
}

#[test]
fn a_workspace_beyond_the_arms_reach_or_a_huge_step_is_refused() {
    let cases = [
        ("workspace_min = [150.0, -75.0, 5.0]", "workspace_min = [-1e7, -1e7, -1e7]", "safety.workspace_max"),
        ("workspace_max = [290.0, 75.0, 120.0]", "workspace_max = [1e7, 1e7, 1e7]", "reach"),
        ("workspace_max = [290.0, 75.0, 120.0]", "workspace_max = [330.0, 75.0, 120.0]", "320"),
        ("step_mm = [10.0, 10.0, 10.0]", "step_mm = [1e6, 10.0, 10.0]", "safety.step_mm"),
        ("baud = 115200", "baud = 0", "robot.baud"),
        ("baud = 115200", "baud = 4294967295", "robot.baud"),
        ("state_scale = 0.1", "state_scale = 1e30", "model.state_scale"),
        ("max_pending = 1", "max_pending = 18446744073709551615", "robot.max_pending"),
        ("protocol = \"dobot\"", "protocol = \"dobot\"\narm = \"custom\"", "robot.arm"),
    ];
    assert_refused("sim.toml", &cases);
    // A custom arm declares its reach, bounded too.
    assert_refused(
        "line-bridge.toml",
        &[("radius_mm = 300.0", "radius_mm = 1e9", "robot.reach"), ("arm = \"custom\"", "", "robot.arm")],
    );
}

#[test]
fn a_relative_serial_port_resolves_against_the_profile_directory() {
    let dir = tempfile::tempdir().unwrap();
    let magician = Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware-config/dobot-magician.toml");
    let text = std::fs::read_to_string(magician).unwrap().replacen("\"/dev/ttyUSB0\"", "\"dev/arm\"", 1);
    let p = Profile::parse(&text, &dir.path().join("arm.toml")).unwrap();
    assert_eq!(p.port_path(), dir.path().join("dev/arm"));
}

#[test]
fn a_recording_is_size_checked_from_its_headers_before_any_frame_is_decoded() {
    use mial::capture::recorded::Recorded;
    let dir = tempfile::tempdir().unwrap();
    image::RgbImage::new(120, 120).save(dir.path().join("000.png")).unwrap();
    // A PNG whose header says 4000×4000 and whose data is missing: decoding it would fail
    // (or, were it whole, take 48 MB); the size check names it first.
    let mut png = Vec::new();
    image::RgbImage::new(4000, 4000).write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
    std::fs::write(dir.path().join("001.png"), &png[..64]).unwrap();
    let e = Recorded::open(dir.path(), true, Some((120, 120))).unwrap_err().to_string();
    assert!(e.contains("001.png") && e.contains("4000×4000"), "{e}");
    let e = Recorded::open(dir.path(), true, Some((96, 96))).unwrap_err().to_string();
    assert!(e.contains("000.png") && e.contains("profile's camera"), "{e}");
}

#[test]
fn command_line_paths_are_checked_before_the_work_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let bundle = crate::util::model("parity-score");
    let image = bundle.join("golden/00/image.png");
    let fifo = tmp.path().join("frame.png");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let file = tmp.path().join("file");
    std::fs::write(&file, b"x").unwrap();
    let cases: Vec<(Vec<PathBuf>, &str)> = vec![
        (vec!["infer".into(), bundle.clone(), fifo.clone()], "not a regular file"),
        (vec!["infer".into(), bundle.clone(), image.clone(), "--heatmap".into(), tmp.path().into()], "directory"),
        (vec!["infer".into(), bundle.clone(), image.clone(), "--heatmap".into(), "out.bmp".into()], ".png"),
        (
            vec![
                "synth".into(),
                "localization".into(),
                "--split".into(),
                "test".into(),
                "--n".into(),
                "4".into(),
                "--out".into(),
                file.clone(),
            ],
            "not a directory",
        ),
        (
            vec![
                "synth".into(),
                "localization".into(),
                "--split".into(),
                "test".into(),
                "--n".into(),
                "4".into(),
                "--size".into(),
                "100000".into(),
                "--out".into(),
                tmp.path().join("s"),
            ],
            "--size",
        ),
        (
            vec![
                "record".into(),
                "--task".into(),
                "reach".into(),
                "--episodes".into(),
                "1".into(),
                "--out".into(),
                file.clone(),
            ],
            "not a directory",
        ),
        (
            vec![
                "eval".into(),
                "rollout".into(),
                "--task".into(),
                "reach".into(),
                "--bundle".into(),
                crate::util::model("il-reach-score"),
                "--record-frames".into(),
                file.clone(),
            ],
            "not a directory",
        ),
    ];
    for (args, needle) in cases {
        let started = std::time::Instant::now();
        let out = mial().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} must fail");
        assert!(err.contains(needle), "{args:?}: {err}");
        // Refused up front: no episode, no scene, no model ran (generous for a loaded CI).
        assert!(started.elapsed().as_secs() < 60, "{args:?} took {:?}", started.elapsed());
    }
    assert_eq!(std::fs::read(&file).unwrap(), b"x", "nothing was written over the file");
}

#[test]
fn a_reply_to_another_command_is_reported_as_that_not_as_silence() {
    use mial::robot::{dobot, DobotProtocol, Link, Request, RobotError};
    /// Answers every request with a well-formed GetPose reply.
    struct WrongAnswers(Vec<u8>);
    impl std::io::Read for WrongAnswers {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            if self.0.is_empty() {
                return Err(std::io::ErrorKind::TimedOut.into());
            }
            let n = buf.len().min(self.0.len());
            buf[..n].copy_from_slice(&self.0[..n]);
            self.0.drain(..n);
            Ok(n)
        }
    }
    impl std::io::Write for WrongAnswers {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.extend_from_slice(&dobot::frame(dobot::id::GET_POSE, 0, &[0; 32]));
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    impl mial::robot::Port for WrongAnswers {
        fn set_read_timeout(&mut self, _: std::time::Duration) -> std::io::Result<()> {
            Ok(())
        }
    }
    let mut link = Link::new(
        Box::new(WrongAnswers(Vec::new())),
        Box::new(DobotProtocol::default()),
        std::time::Duration::from_millis(20),
    );
    let e = link.call(Request::QueueIndex).unwrap_err();
    assert!(matches!(e, RobotError::WrongReply { got: 10, .. }), "{e}");
    assert!(e.to_string().contains("command 10 instead"), "{e}");
}

#[test]
fn an_hses_profile_without_an_address_or_gripper_io_or_with_a_queue_is_refused() {
    let cases = [
        ("port = \"192.168.255.1\"", "port = \"/dev/ttyUSB0\"", "robot.port"),
        ("gripper_io = 10010", "", "robot.gripper_io"),
        ("max_pending = 1", "max_pending = 2", "robot.max_pending"),
        ("arm = \"motomini\"", "arm = \"magician\"", "robot.arm"),
        ("workspace_max = [300.0, 100.0, 150.0]", "workspace_max = [360.0, 100.0, 150.0]", "350"),
    ];
    assert_refused("motomini.toml", &cases);
    let real = Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware-config/motomini.toml");
    let text = std::fs::read_to_string(&real).unwrap();
    let p = Profile::parse(&text.replacen("\"192.168.255.1\"", "\"10.0.0.7:10050\"", 1), &real).unwrap();
    assert_eq!(p.hses_address(), Some("10.0.0.7:10050".parse().unwrap()));
    let p = Profile::parse(&text, &real).unwrap();
    assert_eq!(p.hses_address(), Some("192.168.255.1:10040".parse().unwrap()));
}
