//! `vobench check` as a scene author uses it: `ok` per good file, located errors and a
//! non-zero exit for bad ones, and a JSON Schema for editors.

use std::process::Command;

fn vobench() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_vobench"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

#[test]
fn committed_scenes_are_ok() {
    let files = scenes::scene_files_in(std::path::Path::new("scenes")).unwrap();
    let out = vobench().arg("check").args(&files).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        stdout.lines().filter(|l| l.ends_with(": ok")).count(),
        files.len(),
        "{stdout}"
    );
}

#[test]
fn a_bad_scene_fails_with_file_line_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let text = std::fs::read_to_string("scenes/office_hover.toml")
        .unwrap()
        .replacen("fov_deg = 90.0", "fov_deg = 185.0", 1);
    std::fs::write(&bad, &text).unwrap();
    let line = text.lines().position(|l| l.contains("185.0")).unwrap() + 1;
    let out = vobench()
        .arg("check")
        .arg("scenes/office_hover.toml")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("office_hover.toml: ok"), "{stdout}");
    let want = format!("{}:{line}:", bad.display());
    assert!(
        stdout.contains(&want) && stdout.contains("`camera.fov_deg`"),
        "wanted `{want}` and the key in:\n{stdout}"
    );
}

#[test]
fn schema_is_json_for_editors() {
    let out = vobench().args(["check", "--schema"]).output().unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["properties"]["camera"].is_object(), "{v}");
}
