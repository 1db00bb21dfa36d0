//! `vobench run --autopilot ardupilot`: the real flight controller in the loop.
//!
//! The flights need ArduCopter SITL (`ARDUPILOT_SITL=/path/to/arducopter`); where it is not
//! installed (CI) they say so on stderr and pass without flying — the stand-in tests cover the
//! loop there. The argument checks run everywhere.

mod common;

use std::path::PathBuf;
use std::process::Command;

fn vobench() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_vobench"));
    c.env_remove("ARDUPILOT_SITL");
    c
}

fn sitl() -> Option<PathBuf> {
    let p = PathBuf::from(std::env::var_os("ARDUPILOT_SITL")?);
    p.is_file().then_some(p)
}

#[test]
fn ardupilot_without_a_binary_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let o = vobench()
        .args([
            "run",
            "scenes/office_hover.toml",
            "--autopilot",
            "ardupilot",
        ])
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(!o.status.success());
    let t = common::text(&o);
    assert!(t.contains("--sitl PATH or ARDUPILOT_SITL"), "{t}");

    let o = vobench()
        .args([
            "run",
            "scenes/office_hover.toml",
            "--autopilot",
            "ardupilot",
        ])
        .args(["--sitl", "/nonexistent/arducopter", "--nav", "truth"])
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(!o.status.success());
    let t = common::text(&o);
    assert!(
        t.contains("/nonexistent/arducopter not found") && t.contains("./waf copter"),
        "{t}"
    );
    // The failed run still wrote its record, naming the autopilot.
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("metrics.json")).unwrap())
            .unwrap();
    assert_eq!(m["autopilot"], "ardupilot");
}

#[test]
fn arducopter_sitl_holds_the_office_with_perfect_nav() {
    let Some(bin) = sitl() else {
        eprintln!(
            "SKIPPED: ArduPilot SITL not installed (set ARDUPILOT_SITL to an arducopter binary)"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let scene = common::write_scene(
        dir.path(),
        "hover.toml",
        &common::shortened("office_hover.toml", 20.0),
    );
    let out = dir.path().join("out");
    let o = vobench()
        .arg("run")
        .arg(&scene)
        .args(["--autopilot", "ardupilot", "--nav", "truth"])
        .arg("--sitl")
        .arg(&bin)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let t = common::text(&o);
    assert!(o.status.success(), "{t}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["autopilot"], "ardupilot");
    let fc = m["flight_controller"].as_str().unwrap();
    assert!(fc.starts_with("ArduPilot SITL: ArduCopter V"), "{fc}");
    assert_eq!(m["fc"]["armed"], true);
    let rms = m["hold"]["drift_rms_m"].as_f64().unwrap();
    assert!(rms <= 0.05, "ArduPilot hold with perfect nav: {rms} m RMS");
    assert!(m["hold"]["duration_s"].as_f64().unwrap() >= 19.0);
    // Its belief is streamed back (LOCAL_POSITION_NED) and matches the truth.
    assert!(m["ekf"]["samples"].as_u64().unwrap() > 100);
    assert!(m["ekf"]["error_rms_m"].as_f64().unwrap() < 0.05);
    // SITL ran in its own folder, and was killed at the end (no orphan holding its port).
    let workdir = std::fs::canonicalize(out.join("sitl")).unwrap();
    assert!(workdir.join("eeprom.bin").is_file());
    let orphans: Vec<_> = std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter(|e| std::fs::read_link(e.path().join("cwd")).is_ok_and(|c| c == workdir))
        .collect();
    assert!(orphans.is_empty(), "SITL still running: {orphans:?}");
}
