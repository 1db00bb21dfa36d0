//! `--rerun FILE.rrd`, as the Rerun issue's acceptance states it: a short closed-loop run is
//! recorded, and the file, read back with the rerun-sdk the set-up installs, holds the scene's
//! meshes, the three poses and trajectories, the camera with its image and features, the
//! plots and the events, on the `sim_time` timeline, with a default layout; and recording
//! does not change what the run measured.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

mod common;
use common::{shortened, text, write_scene};

fn vobench(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vobench"))
        .args(args)
        .output()
        .unwrap()
}

/// The recording's contents, read by `tests/rrd_contents.py` with the venv's rerun-sdk.
fn contents(rrd: &Path) -> Value {
    let python = sim::physics::find_python().expect("a Python with rerun-sdk (ci/setup.sh)");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/rrd_contents.py");
    let o = Command::new(&python).arg(script).arg(rrd).output().unwrap();
    assert!(
        o.status.success(),
        "reading {} with {} failed — is rerun-sdk==0.36.3 installed (ci/setup.sh)?\n{}",
        rrd.display(),
        python.display(),
        text(&o)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

fn metrics_outside_timing(dir: &Path) -> Value {
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("timing");
    v
}

#[test]
fn a_recorded_run_holds_scene_poses_camera_features_plots_and_events() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // office_hover with a short hold and a link fault, so the fault's start and end are events.
    let mut t = shortened("office_hover.toml", 2.0);
    let fault: toml::Table =
        toml::from_str("kind = \"link_latency\"\nat = 6.0\nduration = 1.0\nlatency = 0.01")
            .unwrap();
    t.insert("faults".into(), vec![toml::Value::Table(fault)].into());
    let scene = write_scene(d, "hover.toml", &t);
    let scene = scene.to_str().unwrap();
    let rrd = d.join("rec/hover.rrd");
    let (on, off) = (d.join("on"), d.join("off"));

    let o = vobench(&[
        "run",
        scene,
        "--out",
        on.to_str().unwrap(),
        "--rerun",
        rrd.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "recorded run failed:\n{}", text(&o));
    assert!(text(&o).contains("recording in"), "{}", text(&o));
    let o = vobench(&["run", scene, "--out", off.to_str().unwrap()]);
    assert!(o.status.success(), "run failed:\n{}", text(&o));
    assert_eq!(
        metrics_outside_timing(&on),
        metrics_outside_timing(&off),
        "recording changed what the run measured"
    );

    let c = contents(&rrd);
    assert_eq!(c["recordings"], 1, "{c:#}");
    let entities = c["entities"].as_object().unwrap();
    let has = |path: &str, component: &str, on_sim_time: bool| {
        let e = entities
            .get(path)
            .unwrap_or_else(|| panic!("no entity {path}; entities: {:?}", entities.keys()));
        assert!(
            e["components"]
                .as_array()
                .unwrap()
                .iter()
                .any(|x| x == component),
            "{path} has no {component}: {e}"
        );
        if on_sim_time {
            assert!(
                e["timelines"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|x| x == "sim_time"),
                "{path} is not on the sim_time timeline: {e}"
            );
            assert!(e["rows"].as_u64().unwrap() >= 2, "{path}: {e}");
        }
    };
    // The scene as meshes: the office's walls, floor, the desk; the lights.
    has(
        "/world/scene/walls/office/brick",
        "Mesh3D:vertex_positions",
        false,
    );
    has(
        "/world/scene/floor/office/carpet",
        "Mesh3D:triangle_indices",
        false,
    );
    has(
        "/world/scene/obstacles/desk/oak",
        "Mesh3D:vertex_positions",
        false,
    );
    has("/world/lights", "Points3D:positions", false);
    // The drone: truth, VO and flight controller as transforms, and their trajectories.
    for body in ["truth", "vo", "fc"] {
        has(&format!("/world/{body}"), "Transform3D:translation", true);
        has(
            &format!("/world/trajectory/{body}"),
            "LineStrips3D:strips",
            false,
        );
    }
    has("/world/truth", "Transform3D:quaternion", true);
    // The camera with its image; features apart by inlier, coloured; flow.
    has("/world/truth/camera", "Pinhole:image_from_camera", false);
    has("/world/truth/camera/image", "Image:buffer", true);
    has(
        "/world/truth/camera/features/inliers",
        "Points2D:positions",
        true,
    );
    has(
        "/world/truth/camera/features/inliers",
        "Points2D:colors",
        true,
    );
    has(
        "/world/truth/camera/features/outliers",
        "Points2D:positions",
        true,
    );
    has(
        "/world/truth/camera/features/flow",
        "Arrows2D:vectors",
        true,
    );
    // The figures.
    for plot in [
        "metres/hold_drift",
        "metres/vo_error",
        "nees/vo",
        "vo/quality",
        "vo/features",
        "vo/inliers",
        "ms/vo",
        "ms/render",
    ] {
        has(&format!("/plots/{plot}"), "Scalars:scalars", true);
    }
    // The events: the fault starting and ending, mission commands, the verdict.
    has("/events", "TextLog:text", true);
    let texts: Vec<&str> = c["texts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    for want in [
        "fault starts: link_latency",
        "fault ends: link_latency",
        "Arm",
        "PASSED: office_hover",
    ] {
        assert!(
            texts.iter().any(|t| t.contains(want)),
            "no event {want:?} in {texts:?}"
        );
    }
    // The layout the file opens with: 3D, camera, plots and the event log.
    assert_eq!(c["blueprints"], 1, "no default layout in the recording");
    let views: Vec<&str> = c["views"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    for v in ["3D", "2D", "TimeSeries", "TextLog"] {
        assert!(views.contains(&v), "layout has no {v} view: {views:?}");
    }
}

#[test]
fn an_unwritable_recording_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(
        dir.path(),
        "hover.toml",
        &shortened("office_hover.toml", 1.0),
    );
    let o = vobench(&[
        "run",
        scene.to_str().unwrap(),
        "--out",
        dir.path().join("out").to_str().unwrap(),
        "--rerun",
        dir.path().to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("--rerun") && text(&o).contains("is a folder"),
        "{}",
        text(&o)
    );
}
