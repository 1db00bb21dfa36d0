//! The VO in the closed loop, as the closed-loop issue's acceptance states it: the default scene
//! holds within 0.10 m RMS for 60 s on VO; a VO gone blind mid-flight ends with the drone landed
//! by the failsafe; a rerun is byte-identical; and the CI gate catches a VO made worse on
//! purpose, naming the metric.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::{shortened, text, write_scene};

/// office_hover, shortened to `hold_s` of hold, with `max_features` for the VO.
fn hover(dir: &Path, file: &str, hold_s: f64, max_features: Option<i64>) -> PathBuf {
    let mut t = shortened("office_hover.toml", hold_s);
    if let Some(n) = max_features {
        let mut vo = toml::Table::new();
        vo.insert("max_features".into(), n.into());
        t.insert("vo".into(), vo.into());
    }
    write_scene(dir, file, &t)
}

fn vobench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vobench"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn a_vo_run_repeats_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    let scene = hover(dir.path(), "hover.toml", 2.0, None);
    let outs: Vec<PathBuf> = ["a", "b"].iter().map(|n| dir.path().join(n)).collect();
    for o in &outs {
        vobench(&["run", scene.to_str().unwrap(), "--out", o.to_str().unwrap()]);
    }
    let metrics = |d: &Path| {
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("metrics.json")).unwrap())
                .unwrap();
        v.as_object_mut().unwrap().remove("timing");
        v
    };
    // Where the loop's CPU went: the renderer's threads and the MuJoCo child are counted, not
    // hidden as "the rest" (where /proc has scheduler statistics).
    let full: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(outs[0].join("metrics.json")).unwrap())
            .unwrap();
    let cpu = &full["timing"]["cpu_ms_per_sim_s"];
    if Path::new("/proc/self/schedstat").exists() {
        for role in ["loop", "render", "physics", "flight_controller"] {
            assert!(cpu[role].as_f64().unwrap() > 0.0, "{role}: {cpu:#}");
        }
    }
    let m = metrics(&outs[0]);
    assert!(m["vo"]["frames"].as_u64().unwrap() > 60, "{m:#}");
    assert_eq!(m["vo_frontend"], "klt", "the default frontend");
    assert_eq!(
        m,
        metrics(&outs[1]),
        "metrics differ between identical runs"
    );
    for f in ["gt.tum", "vo.tum", "ekf.tum"] {
        assert_eq!(
            std::fs::read(outs[0].join(f)).unwrap(),
            std::fs::read(outs[1].join(f)).unwrap(),
            "{f} differs between identical runs"
        );
    }
}

#[test]
fn a_degraded_vo_fails_the_suite_naming_the_metric() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = d.join("baseline.json");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    // The baseline: the scene as committed (the VO's default feature budget). Both variants
    // keep the name office_hover, so the second is compared with the first.
    for sub in ["good_dir", "bad_dir"] {
        std::fs::create_dir_all(d.join(sub)).unwrap();
    }
    let good = hover(&d.join("good_dir"), "hover.toml", 6.0, None);
    let o = vobench(&[
        "suite",
        &s(&good),
        "--baseline",
        &s(&base),
        "--update-baseline",
        "--out",
        &s(&d.join("good")),
    ]);
    assert!(base.is_file(), "{}", text(&o));
    // The same scene with the VO starved of features: 12 instead of the default.
    let bad = hover(&d.join("bad_dir"), "hover.toml", 6.0, Some(12));
    let o = vobench(&[
        "suite",
        &s(&bad),
        "--baseline",
        &s(&base),
        "--out",
        &s(&d.join("bad")),
    ]);
    let t = text(&o);
    assert!(!o.status.success(), "a degraded VO passed the gate:\n{t}");
    let regressions: Vec<&str> = t
        .lines()
        .filter(|l| l.starts_with("regression: office_hover: "))
        .collect();
    assert!(
        regressions.iter().any(|l| l.contains(" → ")),
        "no regression naming a metric with its old and new value:\n{t}"
    );
}

fn run_scene(scene: &str, out: &Path) -> (Output, serde_json::Value) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let o = vobench(&[
        "run",
        root.join("scenes").join(scene).to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let m =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    (o, m)
}

#[test]
fn office_hover_holds_within_ten_centimetres_on_vo() {
    let dir = tempfile::tempdir().unwrap();
    let (o, m) = run_scene("office_hover.toml", dir.path());
    assert!(o.status.success(), "{}\n{m:#}", text(&o));
    let hold = &m["hold"];
    let rms = hold["drift_rms_m"].as_f64().unwrap();
    assert!(
        rms <= 0.10,
        "hold drift {rms} m RMS with VO in the loop: {m:#}"
    );
    assert!(hold["duration_s"].as_f64().unwrap() >= 59.0, "{m:#}");
    assert_eq!(m["nav"], "vo");
    assert!(m["collision"].is_null(), "{m:#}");
    // Honest: where the VO claims a pose, its 3σ bound covers the true error.
    let within = m["vo"]["within_3sigma_fraction"].as_f64().unwrap();
    assert!(
        within >= 0.95,
        "only {within} of claimed poses inside 3σ: {m:#}"
    );
}

#[test]
fn a_vo_gone_blind_mid_flight_lands_safely() {
    let dir = tempfile::tempdir().unwrap();
    let (o, m) = run_scene("blind_hover.toml", dir.path());
    assert!(o.status.success(), "{}\n{m:#}", text(&o));
    // The VO said so at once, the flight controller's failsafe landed, nothing was hit.
    let f = &m["faults"][0];
    assert_eq!(f["kind"], "camera_blackout");
    assert!(f["detect_s"].as_f64().unwrap() <= 0.5, "{m:#}");
    assert!(m["fc"]["failsafes"].as_u64().unwrap() >= 1, "{m:#}");
    assert!(m["landed_at_s"].as_f64().unwrap() > 20.0, "{m:#}");
    assert!(m["collision"].is_null(), "{m:#}");
    let log = std::fs::read_to_string(dir.path().join("run.log")).unwrap();
    assert!(log.contains("Failsafe"), "{log}");
}

#[test]
fn vo_frontend_orb_in_a_scene_runs_orb_and_ends_safely() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = shortened("office_hover.toml", 2.0);
    let mut vo = toml::Table::new();
    vo.insert("frontend".into(), "orb".into());
    t.insert("vo".into(), vo.into());
    let scene = write_scene(dir.path(), "hover_orb.toml", &t);
    let out = dir.path().join("out");
    let o = vobench(&[
        "run",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let m: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("metrics.json"))
            .unwrap_or_else(|e| panic!("no metrics.json ({e}): {}", text(&o))),
    )
    .unwrap();
    // The key comes from the VO's own configuration, so it says what really ran.
    assert_eq!(m["vo_frontend"], "orb", "{m:#}");
    assert!(m["vo"]["frames"].as_u64().unwrap() > 60, "{m:#}");
    let tracked = m["vo"]["tracked_fraction"].as_f64().unwrap();
    eprintln!(
        "ORB in the loop: tracked fraction {tracked}, frames {}",
        m["vo"]["frames"]
    );
    // This checks that the scene's key selects ORB and that ORB's outcome in the loop is a
    // safe one, not that it flies well. Measured: on the parked drone ORB's tracks do not
    // survive the 5 frames a "not moved" claim needs (its track count falls below the reference
    // minimum and the reference is retaken every few frames), so it claims nothing, the flight controller refuses to arm, and
    // nothing is hit. (Before the still claim needed a 5-frame-old reference, ORB claimed
    // stillness over tracks a frame old, took off and hit the ceiling 3.3 s later.)
    assert!(m["collision"].is_null(), "ORB flew into something: {m:#}");
    assert!(
        tracked == 0.0 || m["vo"]["within_3sigma_fraction"].as_f64().unwrap() > 0.9,
        "ORB claimed poses its covariance does not cover: {m:#}"
    );
}

/// TUM rows (t, x, y, z) of a trajectory file.
fn tum_positions(p: &Path) -> Vec<[f64; 4]> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2], v[3]]
        })
        .collect()
}

#[test]
fn a_recorded_flight_replays_offline_to_the_estimates_it_flew_on() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A feature budget other than `vobench vo`'s own: the replay must take the flight's.
    let scene = hover(d, "hover.toml", 2.0, Some(150));
    let (flight, seq, replay) = (d.join("flight"), d.join("seq"), d.join("replay"));
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let o = vobench(&[
        "run",
        &s(&scene),
        "--out",
        &s(&flight),
        "--record-sequence",
        &s(&seq),
    ]);
    assert!(flight.join("vo.tum").is_file(), "{}", text(&o));
    let settings = std::fs::read_to_string(seq.join("vo.toml")).unwrap();
    assert!(settings.contains("max_features = 150"), "{settings}");
    let o = vobench(&[
        "vo",
        &s(&seq),
        "--imu",
        "--rangefinder",
        "--out",
        &s(&replay),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let flown = tum_positions(&flight.join("vo.tum"));
    let replayed = tum_positions(&replay.join("vo.tum"));
    // The loop's trajectory holds the estimates it delivered (at the link's rate); each must
    // be the replay's estimate for the same frame, to the micrometre (the sensors are written
    // unrounded; what is left is T_BS re-orthonormalised when read).
    let mut matched = 0;
    for f in &flown {
        let r = replayed
            .iter()
            .find(|r| (r[0] - f[0]).abs() < 1e-4)
            .unwrap_or_else(|| panic!("no replayed frame at {} s", f[0]));
        let err = ((1..4).map(|k| (r[k] - f[k]).powi(2)).sum::<f64>()).sqrt();
        assert!(
            err < 1e-5,
            "at {} s the replay is {err} m from the flight",
            f[0]
        );
        matched += 1;
    }
    assert!(matched > 30, "only {matched} estimates compared");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(replay.join("metrics.json")).unwrap())
            .unwrap();
    let scene_seed = toml::from_str::<toml::Table>(&std::fs::read_to_string(&scene).unwrap())
        .unwrap()["seed"]
        .as_integer()
        .unwrap();
    assert_eq!(m["seed"].as_i64(), Some(scene_seed), "the flight's seed");
}
