//! `vobench sweep`: the acceptance sweep of light on the office hover (drift rises as light
//! falls, in the picture), and bad keys caught before anything flies.

use std::path::Path;
use std::process::{Command, Output};

mod common;
use common::{shortened, text, write_scene};

fn sweep(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vobench"))
        .arg("sweep")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn dimmer_light_makes_the_office_hover_drift_more() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(
        dir.path(),
        "office.toml",
        &shortened("office_hover.toml", 10.0),
    );
    let out = dir.path().join("sweep");
    let o = sweep(&[
        scene.to_str().unwrap(),
        "--param",
        // A 10 % dimmer office is within the seed-to-seed spread of a 10 s hover (drift
        // 0.016 → 0.018 m over 3 seeds); at 70 % the VO cannot hold it at all.
        "light_scale=1,0.7",
        "--jobs",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    let cell = |i: usize| {
        let c = &s["cells"][i];
        assert_eq!(c["index"][0], i, "{}", text(&o));
        (c["mean"].as_f64(), c["failed"].as_u64().unwrap())
    };
    let (full, dim) = (cell(0), cell(1));
    let full = full
        .0
        .unwrap_or_else(|| panic!("no drift at full light: {}", text(&o)));
    match dim {
        // Worse drift, or worse still: it never held at all (the VO never got going).
        (Some(dim), _) => assert!(
            dim > full,
            "drift {dim} m at 0.7 light is not worse than {full} m at full light"
        ),
        (None, failed) => assert!(failed > 0, "{}", text(&o)),
    }
    let img = image::open(out.join("heatmap.png")).unwrap();
    assert_eq!((img.width(), img.height()), (1100, 720));
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(
        csv.starts_with("light_scale,seed,passed,hold.drift_rms_m"),
        "{csv}"
    );
    // Each run keeps the exact scene it flew, with the light scaled.
    let flown = std::fs::read_to_string(out.join("office_hover-0p7/scene.toml")).unwrap();
    assert!(flown.contains("intensity = 0.84"), "{flown}");
    assert!(text(&o).contains("light_scale"), "{}", text(&o));
}

#[test]
fn a_bad_key_or_value_is_reported_like_check_before_anything_flies() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scene = root.join("scenes/office_hover.toml");
    let out = dir.path().join("sweep");
    let run = |p: &str| {
        let o = sweep(&[
            scene.to_str().unwrap(),
            "--param",
            p,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(!o.status.success(), "{p}: {}", text(&o));
        text(&o)
    };
    let t = run("world.ambient.intensty=0.1,0.2");
    assert!(
        t.contains("scene.toml:") && t.contains("`world.ambient.intensty`: unknown field"),
        "{t}"
    );
    assert!(t.contains("expected `intensity` or `color`"), "{t}");
    let t = run("world.lights[*].intensity=-1");
    assert!(
        t.contains("`world.lights[0].intensity`: must be zero or positive"),
        "{t}"
    );
    let t = run("world.lights[7].intensity=1");
    assert!(
        t.contains("`world.lights` has 2 entries ([0] to [1])"),
        "{t}"
    );
    let t = run("world..x=1");
    assert!(t.contains("world.lights[*].intensity"), "{t}");
    // Nothing flew.
    assert!(!out.join("sweep.json").exists());
}
