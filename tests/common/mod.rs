//! Helpers shared by the CLI tests: shortened copies of committed scenes, and a command's output
//! as one text for assertion messages.

use std::path::{Path, PathBuf};
use std::process::Output;

/// A committed scene (`scenes/FROM`) as a table, shortened to `hold_s` of hold.
pub fn shortened(from: &str, hold_s: f64) -> toml::Table {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("scenes").join(from)).unwrap();
    let mut t: toml::Table = text.parse().unwrap();
    t.insert("duration".into(), (hold_s + 8.0).into());
    for step in t["mission"].as_array_mut().unwrap() {
        let s = step.as_table_mut().unwrap();
        if s["action"].as_str() == Some("hold") {
            s.insert("duration".into(), hold_s.into());
        }
    }
    t
}

/// Write a scene table to `dir/file`.
pub fn write_scene(dir: &Path, file: &str, t: &toml::Table) -> PathBuf {
    let p = dir.join(file);
    std::fs::write(&p, toml::to_string(t).unwrap()).unwrap();
    p
}

/// Stdout and stderr together.
pub fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}
