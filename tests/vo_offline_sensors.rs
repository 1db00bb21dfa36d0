//! A rendered sequence carries the scene's IMU and rangefinder (`vobench render`), and
//! `vobench vo --imu --rangefinder` flies the VO on them offline as the closed loop does: in
//! metres, where without them the scale is unknown.

use std::path::PathBuf;

use vobench::cmd::render::{RenderArgs, run as render};
use vobench::cmd::vo::{VoArgs, evaluate};

fn vo_args(seq: &std::path::Path, out: PathBuf, sensors: bool) -> VoArgs {
    VoArgs {
        sequence: seq.to_path_buf(),
        groundtruth: None,
        out,
        seed: None,
        max_frames: None,
        frontend: Default::default(),
        imu: sensors,
        rangefinder: sensors,
        calib: None,
    }
}

/// `frames` frames of `scenes/NAME.toml` from `start` s, written as a sequence to `out`.
fn render_scene(name: &str, frames: u32, start: f64, out: &std::path::Path) {
    render(&RenderArgs {
        scene: PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("scenes/{name}.toml")),
        out: out.to_path_buf(),
        frames: Some(frames),
        at: None,
        start,
        quiet: true,
    })
    .unwrap();
}

#[test]
fn a_rendered_take_off_is_placed_in_metres_with_its_imu_and_rangefinder() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    // office_hover's take-off: 4 s, climbing to 1.2 m.
    render_scene("office_hover", 120, 0.0, &seq);

    let with = evaluate(&vo_args(&seq, dir.path().join("with"), true)).unwrap();
    let vo = &with.metrics["vo"];
    assert_eq!(vo["scale"], "metric", "{vo}");
    // Not aligned in scale: the metres are the VO's own. Measured 0.009 m over the 1.2 m
    // climb (and 0.30 m without the sensors, whose unit is the first map's depth).
    let ate = vo["ate_rmse_m"].as_f64().unwrap();
    assert!(ate < 0.05, "SE(3) ATE {ate} m with the IMU and rangefinder");

    let without = evaluate(&vo_args(&seq, dir.path().join("without"), false)).unwrap();
    assert_eq!(without.metrics["vo"]["scale"], "unknown");
    let ate0 = without.metrics["vo"]["ate_rmse_m"].as_f64().unwrap();
    assert!(
        ate0 > 4.0 * ate,
        "without a scale source {ate0} m, with {ate} m"
    );
}

#[test]
fn asking_for_sensors_a_sequence_lacks_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    render_scene("office_hover", 3, 2.0, &seq);
    std::fs::remove_dir_all(seq.join("mav0/range0")).unwrap();
    let mut args = vo_args(&seq, dir.path().join("out"), false);
    args.rangefinder = true;
    let e = format!("{:#}", evaluate(&args).unwrap_err());
    assert!(e.contains("--rangefinder") && e.contains("range0"), "{e}");
    // A garbled reading names its file and line, and what a row holds.
    std::fs::create_dir_all(seq.join("mav0/range0")).unwrap();
    std::fs::write(
        seq.join("mav0/range0/data.csv"),
        "#timestamp [ns],range [m]\n2000000000,1.2\n2050000000\n",
    )
    .unwrap();
    let e = format!("{:#}", evaluate(&args).unwrap_err());
    assert!(
        e.contains("range0/data.csv:3") && e.contains("timestamp [ns], range [m]"),
        "{e}"
    );
    // A negative time is refused, not wrapped to 0.
    std::fs::write(
        seq.join("mav0/range0/data.csv"),
        "#timestamp [ns],range [m]\n-5000000,1.2\n",
    )
    .unwrap();
    let e = format!("{:#}", evaluate(&args).unwrap_err());
    assert!(
        e.contains("range0/data.csv:2") && e.contains("not a time"),
        "{e}"
    );
}

/// The accuracy target, on the benchmark's own flight: office_tour's 21 m loop with
/// four corners turned on the spot, flown offline with the scene's IMU and rangefinder,
/// lands within 1 % of the distance flown. Measured 0.68 % (ATE 0.080 m) at this VO seed,
/// 0.49–0.98 % at seeds 0–5, and 0.19–0.92 % on the same loop rendered at scene seeds 5 and
/// 7; 1.2–2.9 % before the scale filter corrected its past steps (session 16).
#[test]
fn office_tour_flown_offline_lands_within_one_percent_of_its_distance() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    render_scene("office_tour", 2250, 0.0, &seq);
    let run = evaluate(&vo_args(&seq, dir.path().join("vo"), true)).unwrap();
    let vo = &run.metrics["vo"];
    assert_eq!(vo["scale"], "metric", "{vo}");
    assert_eq!(vo["resets"], 0, "{vo}");
    let drift = vo["drift_pct"].as_f64().unwrap();
    let ate = vo["ate_rmse_m"].as_f64().unwrap();
    assert!(drift <= 1.0, "drift {drift} % of distance (ATE {ate} m)");
    assert!(ate < 0.15, "SE(3) ATE {ate} m");
}
