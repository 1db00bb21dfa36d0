//! Every scene the project ships loads, and so does the commented example in the README.

use std::path::Path;

fn scene_files() -> Vec<std::path::PathBuf> {
    scenes::scene_files_in(Path::new(env!("CARGO_MANIFEST_DIR"))).unwrap()
}

#[test]
fn every_committed_scene_loads() {
    let files = scene_files();
    let names: Vec<String> = files
        .iter()
        .map(|f| f.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    for required in ["office_hover", "office_tour", "white_room", "dark_corridor"] {
        assert!(
            names.iter().any(|n| n == required),
            "scenes/{required}.toml missing"
        );
    }
    for f in &files {
        let s = scenes::load_file(f).unwrap_or_else(|e| panic!("{e}"));
        // The file name is the scene name, so output folders are easy to find.
        assert_eq!(
            s.name,
            f.file_stem().unwrap().to_string_lossy(),
            "{}",
            f.display()
        );
        assert!(
            !s.description.is_empty(),
            "{} has no description",
            f.display()
        );
        let header = std::fs::read_to_string(f).unwrap();
        assert!(
            header.starts_with("# ") && header.contains("Right outcome"),
            "{} needs a header comment saying what it reproduces and the right outcome",
            f.display()
        );
    }
}

#[test]
fn the_readme_example_loads() {
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    let start = readme
        .find("```toml\n")
        .expect("README has a ```toml example")
        + 8;
    let end = start + readme[start..].find("```").unwrap();
    let s = scenes::load_str(&readme[start..end], Path::new("README.md"))
        .unwrap_or_else(|e| panic!("README example: {e}"));
    assert!(!s.faults.is_empty() && !s.mission.is_empty());
}

#[test]
fn the_json_schema_names_every_section() {
    let schema: serde_json::Value = serde_json::from_str(&scenes::schema_json()).unwrap();
    let props = schema["properties"].as_object().unwrap();
    for k in [
        "world",
        "camera",
        "vehicle",
        "imu",
        "mission",
        "faults",
        "pass",
        "materials",
    ] {
        assert!(props.contains_key(k), "schema lacks `{k}`");
    }
}
