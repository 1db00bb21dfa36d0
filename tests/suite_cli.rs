//! `vobench suite`: table, reports, JUnit, baseline gate, shards and their merge — on short
//! truth-nav flights (the loop without the VO), so the gate itself is tested cheaply.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::{shortened, text, write_scene};

/// A copy of a committed scene, shortened to `hold_s` of hold, under a new name.
fn short_scene(dir: &Path, from: &str, name: &str, hold_s: f64) -> PathBuf {
    let mut t = shortened(from, hold_s);
    t.insert("name".into(), name.into());
    write_scene(dir, &format!("{name}.toml"), &t)
}

fn suite(args: &[&str], extra: &[&Path]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_vobench"));
    c.arg("suite").args(args);
    for p in extra {
        c.arg(p);
    }
    c.output().unwrap()
}

#[test]
fn the_suite_reports_gates_on_the_baseline_and_merges_shards() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let a = short_scene(d, "office_hover.toml", "hover_a", 6.0);
    let b = short_scene(d, "white_room.toml", "white_b", 4.0);
    let base = d.join("baseline.json");
    let full = d.join("full");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let common = ["--nav", "truth", "--jobs", "2", "--baseline"];

    // First run takes the baseline.
    let o = suite(
        &[
            &common[..],
            &[&s(&base), "--out", &s(&full), "--update-baseline"],
        ]
        .concat(),
        &[&a, &b],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(base.is_file());
    for f in [
        "suite.json",
        "report.md",
        "junit.xml",
        "hover_a/plot.png",
        "white_b/metrics.json",
    ] {
        assert!(full.join(f).is_file(), "{f} missing: {}", text(&o));
    }
    let report = std::fs::read_to_string(full.join("report.md")).unwrap();
    assert!(report.contains("| hover_a | PASS |"), "{report}");
    assert!(report.contains("](hover_a/plot.png)"), "{report}");
    let junit = std::fs::read_to_string(full.join("junit.xml")).unwrap();
    assert!(junit.contains("tests=\"2\" failures=\"0\""), "{junit}");

    // The same flights against it: OK.
    let again = d.join("again");
    let o = suite(
        &[&common[..], &[&s(&base), "--out", &s(&again)]].concat(),
        &[&a, &b],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("suite OK: 2 scenes"), "{}", text(&o));

    // A baseline that says hover_a once held ten times tighter (and allows no absolute slack):
    // the same flight now regresses, and
    // the message names the scene, the metric, and the old and new values.
    let mut bl: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&base).unwrap()).unwrap();
    let was = bl["scenes"]["hover_a"]["metrics"]["hold.drift_rms_m"]
        .as_f64()
        .unwrap();
    bl["scenes"]["hover_a"]["metrics"]["hold.drift_rms_m"] = serde_json::json!(was / 10.0);
    bl["tolerances"]["hold.drift_rms_m"]["abs"] = serde_json::json!(0.0);
    let tight = d.join("tight.json");
    std::fs::write(&tight, bl.to_string()).unwrap();
    let o = suite(
        &[&common[..], &[&s(&tight), "--out", &s(&d.join("tight"))]].concat(),
        &[&a, &b],
    );
    assert!(!o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("regression: hover_a: hold.drift_rms_m"),
        "no regression named: {t}"
    );
    let junit = std::fs::read_to_string(d.join("tight/junit.xml")).unwrap();
    assert!(
        junit.contains("failures=\"1\"") && junit.contains("hold.drift_rms_m"),
        "{junit}"
    );

    // Two shards, merged, give the full run's results.
    let mut parts = Vec::new();
    for i in 1..=2 {
        let out = d.join(format!("shard{i}"));
        let shard = format!("{i}/2");
        let o = suite(
            &[
                &common[..],
                &[&s(&base), "--out", &s(&out), "--shard", &shard],
            ]
            .concat(),
            &[&a, &b],
        );
        assert!(o.status.success(), "{}", text(&o));
        parts.push(out.join("suite.json"));
    }
    let merged = d.join("merged");
    let o = suite(
        &[
            &common[..2],
            &["--baseline", &s(&base), "--out", &s(&merged), "--merge"],
        ]
        .concat(),
        &[&parts[0], &parts[1]],
    );
    assert!(o.status.success(), "{}", text(&o));
    let read = |p: &Path| -> serde_json::Value {
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
        for sc in v["scenes"].as_array_mut().unwrap() {
            sc["metrics"].as_object_mut().unwrap().remove("timing");
            sc.as_object_mut().unwrap().remove("out_dir");
        }
        v
    };
    assert_eq!(
        read(&merged.join("suite.json")),
        read(&full.join("suite.json")),
        "merged shards differ from the full suite"
    );
}

#[test]
fn a_scene_that_does_not_load_fails_the_suite_and_names_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "name = \"bad\"\nseed = 1\nduration = 10.0\nwheels = 4\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let base = dir.path().join("b.json");
    let o = suite(
        &[
            "--nav",
            "truth",
            "--out",
            out.to_str().unwrap(),
            "--baseline",
            base.to_str().unwrap(),
            "--update-baseline",
        ],
        &[&bad],
    );
    // Not even --update-baseline accepts a scene that does not load.
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains("bad.toml:4") && t.contains("wheels"), "{t}");
    assert!(t.contains("ERROR"), "{t}");
    let junit = std::fs::read_to_string(out.join("junit.xml")).unwrap();
    assert!(junit.contains("failures=\"1\""), "{junit}");
}

#[test]
fn several_seeds_fly_into_their_own_folders_and_the_baseline_sets_how_many() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let a = short_scene(d, "office_hover.toml", "hover_a", 3.0);
    let base = d.join("baseline.json");
    let out = d.join("out");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let args = [
        "--nav",
        "truth",
        "--jobs",
        "2",
        "--seeds",
        "2",
        "--baseline",
        &s(&base),
        "--out",
        &s(&out),
        "--update-baseline",
    ];
    let o = suite(&args, &[&a]);
    assert!(o.status.success(), "{}", text(&o));
    let seed: u64 = scenes::load_file(&a).unwrap().seed;
    let drift = |p: PathBuf| -> f64 {
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
        m["hold"]["drift_rms_m"].as_f64().unwrap()
    };
    let per_seed: Vec<f64> = [seed, seed + 1]
        .iter()
        .map(|k| drift(out.join(format!("hover_a/seed-{k}/metrics.json"))))
        .collect();
    let suite_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("suite.json")).unwrap()).unwrap();
    assert_eq!(suite_json["seeds"], 2);
    let joined = &suite_json["scenes"][0];
    assert_eq!(joined["seeds"].as_array().unwrap().len(), 2, "{joined}");
    let median = joined["metrics"]["hold"]["drift_rms_m"].as_f64().unwrap();
    assert!(
        (median - 0.5 * (per_seed[0] + per_seed[1])).abs() < 1e-12,
        "{median} against {per_seed:?}"
    );
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("| hover_a | PASS 2/2 |"), "{report}");

    // Without --seeds, the suite flies as many as the baseline's medians are over.
    let o = suite(
        &[
            "--nav",
            "truth",
            "--baseline",
            &s(&base),
            "--out",
            &s(&d.join("default")),
        ],
        &[&a],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        d.join(format!("default/hover_a/seed-{}", seed + 1))
            .is_dir()
    );

    // One seed against a two-seed baseline: refused before anything flies.
    let o = suite(
        &[
            "--nav",
            "truth",
            "--seeds",
            "1",
            "--baseline",
            &s(&base),
            "--out",
            &s(&d.join("one")),
        ],
        &[&a],
    );
    assert!(!o.status.success());
    let t = text(&o);
    assert!(
        t.contains("medians over 2 seed(s)") && t.contains("--seeds 2"),
        "{t}"
    );
    assert!(!d.join("one/hover_a").exists(), "it flew anyway: {t}");
}
