//! The test plan: scenario files.
//!
//! On a real drone programme this is the flight-test card: which room, what light, what the
//! drone flies, what goes wrong when, and what counts as a pass. A scene is a small TOML file
//! (see `scenes/README.md`); [`load_file`] reads it strictly — an unknown key, a wrong type or
//! an impossible value is an error naming the file, line, column and key — and
//! [`schema_json`] gives editors a JSON Schema of the format. This crate depends on no other
//! crate of ours.

mod geometry;
pub mod load;
pub mod schema;
mod validate;

use std::path::{Path, PathBuf};

pub use geometry::Space;
pub use load::{KeyPath, SceneError, SceneErrors, load_file, load_str};
pub use schema::*;

/// The JSON Schema of the scenario format, for editors (`vobench check --schema`).
pub fn schema_json() -> String {
    let schema = schemars::schema_for!(Scenario);
    serde_json::to_string_pretty(&schema).expect("schema serialises")
}

/// Whether `path` names a scene file: a `.toml` other than a Cargo manifest (the scenes crate's
/// own `Cargo.toml` sits beside the shipped scenes, so `scenes/*.toml` matches it too).
pub fn is_scene_file(path: &Path) -> bool {
    path.extension().is_some_and(|e| e == "toml")
        && path.file_name().is_some_and(|n| n != "Cargo.toml")
}

/// The scene files in `dir`, sorted by name.
pub fn scene_files_in(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for e in std::fs::read_dir(dir)? {
        let p = e?.path();
        if p.is_file() && is_scene_file(&p) {
            files.push(p);
        }
    }
    files.sort();
    Ok(files)
}

/// The folder of shipped assets (`scenes/assets/`).
pub fn assets_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets")
}

/// Where an asset named in a scene lives: next to the scene file, else in `scenes/assets/`.
pub fn resolve_asset(scene_dir: &Path, name: &str) -> Option<PathBuf> {
    [scene_dir.join(name), assets_dir().join(name)]
        .into_iter()
        .find(|p| p.is_file())
}
