//! `vobench run --nav truth`: the whole loop — MuJoCo physics, the JSON SITL backend, the
//! stand-in flight controller over real MAVLink, the mission — with ground truth as a perfect
//! VO. The drone must take off and hold still, fly a tour on its planned path, and a rerun must
//! be byte-identical.

use std::path::Path;
use std::process::Command;

fn fly(out: &Path) -> serde_json::Value {
    fly_scene("scenes/office_hover.toml", "25", out)
}

fn fly_scene(scene: &str, duration: &str, out: &Path) -> serde_json::Value {
    let status = Command::new(env!("CARGO_BIN_EXE_vobench"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["run", scene, "--nav", "truth", "--duration", duration])
        .arg("--out")
        .arg(out)
        .status()
        .unwrap();
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert!(status.success(), "run failed: {m:#}");
    m
}

#[test]
fn the_stand_in_holds_the_default_scene_on_perfect_nav_repeatably() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let m = fly(&a);
    assert_eq!(m["passed"], true, "{m:#}");
    assert_eq!(m["autopilot"], "standin");
    assert!(
        m["flight_controller"]
            .as_str()
            .unwrap()
            .contains("stand-in")
    );
    let hold = &m["hold"];
    let rms = hold["drift_rms_m"].as_f64().unwrap();
    assert!(rms < 0.05, "hold drift {rms} m RMS on perfect nav: {m:#}");
    assert!(hold["duration_s"].as_f64().unwrap() > 20.0, "{m:#}");
    assert!(hold["vertical_rms_m"].as_f64().unwrap() < 0.10, "{m:#}");
    assert!(m["ekf"]["error_rms_m"].as_f64().unwrap() < 0.10, "{m:#}");
    for f in ["gt.tum", "vo.tum", "ekf.tum", "plot.png", "run.log"] {
        assert!(a.join(f).is_file(), "{f} missing");
    }

    // Determinism: everything but wall-clock figures is identical on a rerun.
    let mut n = fly(&b);
    let mut m = m;
    m.as_object_mut().unwrap().remove("timing");
    n.as_object_mut().unwrap().remove("timing");
    assert_eq!(m, n, "metrics differ between identical runs");
    for f in ["gt.tum", "vo.tum", "ekf.tum"] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f} differs between identical runs"
        );
    }
}

#[test]
fn the_stand_in_flies_the_tour_on_its_planned_path_on_perfect_nav() {
    // office_tour's first two legs and the turn between them: (0, 0) → (2.6, 1.0), yaw −90°,
    // → (2.6, −2.0), past a pillar of radius 0.2 m at (1.8, −1.0), 0.8 m off the path.
    let dir = tempfile::tempdir().unwrap();
    let m = fly_scene("scenes/office_tour.toml", "30", dir.path());
    assert_eq!(m["passed"], true, "{m:#}");
    // The flight controller's own estimate, fed perfect positions, is right to a centimetre
    // (its tilt correction once took the thrust axis for gravity: 7 cm RMS here, and a swing
    // of half a metre past each waypoint).
    let ekf = m["ekf"]["error_rms_m"].as_f64().unwrap();
    assert!(ekf < 0.02, "stand-in EKF error {ekf} m RMS on perfect nav");
    let gt = std::fs::read_to_string(dir.path().join("gt.tum")).unwrap();
    let closest = gt
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            (v[1] - 1.8).hypot(v[2] + 1.0)
        })
        .fold(f64::INFINITY, f64::min);
    assert!(
        closest > 0.7,
        "passed {closest:.2} m from the pillar's axis; the path keeps 0.8 m"
    );
}

#[test]
fn recording_a_sequence_without_a_camera_in_the_loop_is_refused_before_it_flies() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    let o = Command::new(env!("CARGO_BIN_EXE_vobench"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["run", "scenes/office_hover.toml", "--nav", "truth"])
        .arg("--out")
        .arg(dir.path().join("out"))
        .arg("--record-sequence")
        .arg(&seq)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("--nav vo"), "{err}");
    assert!(!seq.exists(), "nothing is written");
    assert!(!dir.path().join("out").exists(), "nothing is flown");
}
