//! `vobench new`: the scene it writes checks and flies; it never overwrites by accident, and
//! an unknown template is an error listing the valid ones.

use std::path::Path;
use std::process::{Command, Output};

/// Stdout and stderr together.
fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn vobench(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vobench"))
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap()
}

#[test]
fn new_writes_a_scene_that_checks_and_flies() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = vobench(
        &["new", "lights_out", "--from", "fault", "--out", "cases"],
        d,
    );
    assert!(o.status.success(), "{}", text(&o));
    let file = d.join("cases/lights_out.toml");
    let written = std::fs::read_to_string(&file).unwrap();
    assert!(written.starts_with("# lights_out"), "{written}");
    assert!(written.contains("kind = \"lights_off\""), "{written}");
    // Its right outcome is the failsafe landing, which a scene must allow.
    assert!(written.contains("allow_failsafe = true"), "{written}");

    let o = vobench(&["check", "cases/lights_out.toml"], d);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("cases/lights_out.toml: ok"),
        "{}",
        text(&o)
    );

    // It flies: a few seconds, rendered for the VO, and its metrics name it.
    let o = vobench(
        &[
            "run",
            "cases/lights_out.toml",
            "--duration",
            "3",
            "--out",
            "run",
        ],
        d,
    );
    let metrics = std::fs::read_to_string(d.join("run/metrics.json"))
        .unwrap_or_else(|e| panic!("no metrics.json ({e}): {}", text(&o)));
    let m: serde_json::Value = serde_json::from_str(&metrics).unwrap();
    assert_eq!(m["scene"], "lights_out");
    assert!(m["sim_duration_s"].as_f64().unwrap() >= 2.9, "{metrics}");
    assert!(m["vo"]["frames"].as_u64().unwrap() > 60, "{metrics}");

    // Again: refused, and the file is left as it was.
    std::fs::write(&file, written.replace("at = 15.0", "at = 16.0")).unwrap();
    let o = vobench(&["new", "lights_out", "--out", "cases"], d);
    assert!(!o.status.success());
    assert!(text(&o).contains("exists; pass --force"), "{}", text(&o));
    assert!(
        std::fs::read_to_string(&file)
            .unwrap()
            .contains("at = 16.0")
    );
    // With --force it is rewritten, here from the hover template.
    let o = vobench(&["new", "lights_out", "--out", "cases", "--force"], d);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        !std::fs::read_to_string(&file)
            .unwrap()
            .contains("[[faults]]\nkind")
    );
}

#[test]
fn shipped_scenes_are_templates_and_unknown_ones_are_named() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let o = vobench(&["new", "--help"], root);
    let help = text(&o);
    for t in ["hover", "traverse", "fault", "office_hover", "white_room"] {
        assert!(help.contains(&format!("  {t} ")), "{t} not listed:\n{help}");
    }

    let o = vobench(
        &["new", "my_office", "--from", "office_hover", "--out", out],
        root,
    );
    assert!(o.status.success(), "{}", text(&o));
    let o = vobench(&["check", &format!("{out}/my_office.toml")], root);
    assert!(o.status.success(), "{}", text(&o));

    let o = vobench(&["new", "x", "--from", "offce_hover", "--out", out], root);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(t.contains("no template `offce_hover`"), "{t}");
    assert!(
        t.contains("hover, traverse, fault") && t.contains("office_hover"),
        "{t}"
    );
    assert!(!dir.path().join("x.toml").exists());

    let o = vobench(&["new", "My Case", "--out", out], root);
    assert!(!o.status.success());
    assert!(text(&o).contains("lowercase letters"), "{}", text(&o));
}
