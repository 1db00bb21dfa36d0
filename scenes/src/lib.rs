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
