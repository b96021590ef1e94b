//! The binary as a user runs it.

use std::process::Command;

fn mial() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mial"))
}

fn model(name: &str) -> String {
    crate::util::model(name).display().to_string()
}

#[test]
fn inspect_reports_parity_ok_and_the_forced_scalar_kernel() {
    let out = mial().args(["inspect", &model("parity-score")]).env("MIAL_LOCALIZE_KERNEL", "scalar").output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("kernel scalar"), "{text}");
    assert!(text.contains("→ OK"), "{text}");
    assert!(text.contains("score (weight -8, order raster)"), "{text}");
}

#[test]
fn an_unknown_kernel_name_is_an_error() {
    let out = mial().args(["inspect", &model("parity-score")]).env("MIAL_LOCALIZE_KERNEL", "sse9").output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("MIAL_LOCALIZE_KERNEL"));
}

#[test]
fn infer_json_reports_pixels_actions_and_timings_and_writes_the_heatmap() {
    let tmp = tempfile::tempdir().unwrap();
    let fig = tmp.path().join("fig.png");
    let image = format!("{}/golden/00/image.png", model("parity-score"));
    let out = mial()
        .args(["infer", &model("parity-score"), &image, "--state", "-3,4,5,0", "--json", "--heatmap"])
        .arg(&fig)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let golden_f: Vec<f32> =
        npyz::NpyFile::new(&std::fs::read(format!("{}/golden/00/f.npy", model("parity-score"))).unwrap()[..])
            .unwrap()
            .into_vec()
            .unwrap();
    let px = v["keypoint_px"][0].as_f64().unwrap() as f32;
    assert!((px - golden_f[0] * 48.0).abs() < 1e-3, "{px}");
    assert_eq!(v["actions"].as_array().unwrap().len(), 4);
    assert!(v["timings_ms"]["vision"].as_f64().unwrap() > 0.0);
    let img = image::open(&fig).unwrap();
    assert_eq!(img.height(), 32 * 7); // scaled up ×7 to be readable, three panels wide
    assert!(img.width() > 3 * 48 * 7);
}

#[test]
fn infer_refuses_a_state_of_the_wrong_length_naming_the_flag() {
    let image = format!("{}/golden/00/image.png", model("parity-score"));
    let out = mial().args(["infer", &model("parity-score"), &image, "--state", "1,2"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--state") && err.contains("[\"x\", \"y\", \"z\", \"gripper\"]"), "{err}");
}

#[test]
fn infer_on_a_missing_image_names_it() {
    let out = mial().args(["infer", &model("parity-score"), "/nonexistent/frame.png"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/frame.png"));
}

#[test]
fn run_drives_the_simulated_arm_and_reports_json() {
    let out = mial().args(["run", "--ticks", "4", "--fast", "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["ticks"], 4);
    assert_eq!(v["commands"].as_u64().unwrap() + v["misses"].as_u64().unwrap(), 4);
    assert_eq!(v["stopped_by"], "ticks");
    let stages: Vec<&str> = v["stages"].as_array().unwrap().iter().map(|s| s["stage"].as_str().unwrap()).collect();
    for want in ["capture", "vision", "localize", "policy", "command", "end_to_end"] {
        assert!(stages.contains(&want), "{stages:?}");
    }
    assert!(v["sim"]["tip_mm"].is_array());
}

#[test]
fn run_refuses_a_profile_naming_its_file_and_key() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bad.toml");
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/firmware-config/sim.toml")).unwrap();
    std::fs::write(&bad, text.replace("rate_hz = 5.0", "rate_hz = -5.0")).unwrap();
    let out = mial().args(["run", "--ticks", "1", "--config"]).arg(&bad).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml") && err.contains("control.rate_hz"), "{err}");
    let real = concat!(env!("CARGO_MANIFEST_DIR"), "/firmware-config/dobot-magician.toml");
    let out = mial().args(["run", "--fast", "--config", real]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("control.clock"), "{err}");
}

#[test]
fn completions_are_valid_bash_and_the_man_page_renders_every_subcommand() {
    let bash = mial().args(["completions", "bash"]).output().unwrap();
    assert!(bash.status.success());
    let script = std::env::temp_dir().join(format!("mial-completion-{}.bash", std::process::id()));
    std::fs::write(&script, &bash.stdout).unwrap();
    // bash itself judges the script (syntax only: -n).
    let check = std::process::Command::new("bash").arg("-n").arg(&script).output().unwrap();
    std::fs::remove_file(&script).unwrap();
    assert!(check.status.success(), "{}", String::from_utf8_lossy(&check.stderr));
    assert!(String::from_utf8_lossy(&bash.stdout).contains("rollout"), "subcommands are completed");

    let man = mial().arg("man").output().unwrap();
    assert!(man.status.success());
    let roff = String::from_utf8(man.stdout).unwrap();
    assert!(roff.starts_with(".ie") && roff.contains(".TH mial 1"), "{}", &roff[..roff.len().min(200)]);
    for sub in ["inspect", "infer", "bench", "run", "soak", "record", "synth", "eval", "completions"] {
        assert!(roff.contains(&format!("mial\\-{sub}")) || roff.contains(sub), "man page lacks {sub}");
    }
    // Where groff is installed, it renders the page without a warning.
    if let Ok(mut groff) = std::process::Command::new("groff")
        .args(["-k", "-man", "-Tutf8", "-ww", "-z"]) // -k: preconv, as man(1) runs it for UTF-8 text
        .stdin(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
    {
        use std::io::Write;
        groff.stdin.take().unwrap().write_all(roff.as_bytes()).unwrap();
        let done = groff.wait_with_output().unwrap();
        assert!(done.status.success() && done.stderr.is_empty(), "groff: {}", String::from_utf8_lossy(&done.stderr));
    } else {
        eprintln!("groff not installed: the man page was checked for its sections only");
    }
}
