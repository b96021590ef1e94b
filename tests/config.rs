//! Profiles: the committed ones load; bad ones are refused naming the key and what is allowed.

use std::path::{Path, PathBuf};

use mial::config::Profile;
use mial::rig::Rig;

fn profile_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware-config").join(name)
}

fn sim_text() -> String {
    std::fs::read_to_string(profile_path("sim.toml")).unwrap()
}

/// The sim profile with `from` replaced by `to` (which must occur).
fn edited(from: &str, to: &str) -> String {
    let t = sim_text();
    assert!(t.contains(from), "sim.toml has no `{from}`");
    t.replacen(from, to, 1)
}

fn error_of(text: &str) -> String {
    Profile::parse(text, &profile_path("sim.toml")).unwrap_err().to_string()
}

#[test]
fn every_committed_profile_validates() {
    for entry in std::fs::read_dir(profile_path("")).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "toml") {
            Profile::load(&p).unwrap_or_else(|e| panic!("{e}"));
        }
    }
}

#[test]
fn bad_values_name_the_key_and_the_allowed_values() {
    let cases = [
        (edited("protocol = \"dobot\"", "protocol = \"modbus\""), vec!["protocol", "dobot", "line"]),
        (edited("rate_hz = 5.0", "rate_hz = 0.0"), vec!["control.rate_hz", "0 < rate"]),
        (edited("write_margin_ms = 10", "write_margin_ms = 250"), vec!["control.write_margin_ms"]),
        (edited("workspace_max = [290.0", "workspace_max = [100.0"), vec!["safety.workspace_min", "min < max"]),
        (edited("step_mm = [10.0", "step_mm = [-1.0"), vec!["safety.step_mm"]),
        (edited("on_stop = \"open\"", "on_stop = \"ajar\""), vec!["on_stop", "open", "closed", "keep"]),
        (edited("[sim]", "[sim]\nspeed = 3"), vec!["speed"]),
        (edited("home = [220.0, 0.0, 60.0]", "home = [100.0, 0.0, 60.0]"), vec!["sim.home"]),
        (edited("reply_timeout_ms = 50", "reply_timeout_ms = 0"), vec!["robot.reply_timeout_ms"]),
        (edited("source = \"sim\"", "source = \"recorded\""), vec!["camera.path", "required"]),
        (edited("state_scale = 0.1", "state_scale = 0.1\norder = \"spiral\""), vec!["model.order", "column-major"]),
        (edited("port = \"sim\"", "port = \"/dev/ttyUSB0\""), vec!["camera.source", "simulated arm"]),
        (edited("state_scale = 0.1", "state_scale = 0.1\ntemperature = 0.0"), vec!["model.temperature", "positive"]),
        (edited("state_scale = 0.1", "state_scale = 0.1\ntemperature = nan"), vec!["model.temperature", "positive"]),
    ];
    for (text, needles) in cases {
        let e = error_of(&text);
        assert!(e.contains("sim.toml"), "names the file: {e}");
        for n in needles {
            assert!(e.contains(n), "`{n}` missing from: {e}");
        }
    }
}

#[test]
fn the_fast_clock_is_refused_for_a_real_arm() {
    let text = std::fs::read_to_string(profile_path("dobot-magician.toml")).unwrap().replacen(
        "clock = \"real\"",
        "clock = \"fast\"",
        1,
    );
    let e = error_of(&text);
    assert!(e.contains("control.clock") && e.contains("real"), "{e}");
}

#[test]
fn a_camera_the_bundle_cannot_take_is_refused_before_anything_moves() {
    let text = edited("width = 120", "width = 160");
    let p = Profile::parse(&text, &profile_path("sim.toml")).unwrap();
    let e = Rig::open(&p, Some(1)).unwrap_err().to_string();
    assert!(e.contains("camera.width") && e.contains("160×120") && e.contains("120×120"), "{e}");
}

#[test]
fn a_missing_serial_port_is_named() {
    let mut p = Profile::load(&profile_path("dobot-magician.toml")).unwrap();
    p.robot.port = "/dev/ttyMIAL-does-not-exist".into();
    p.camera.source = mial::config::SourceKind::Recorded;
    p.camera.path = Some(PathBuf::from("."));
    let e = Rig::open(&p, Some(1)).unwrap_err().to_string();
    assert!(e.contains("/dev/ttyMIAL-does-not-exist"), "{e}");
}
