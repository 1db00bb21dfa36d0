//! `vobench new NAME --from TEMPLATE`: write a commented scene to start a failure case from.
//!
//! Templates are the built-in ones below (a hover, a traverse, a fault case — each commented
//! for the keys a failure case usually changes) and the shipped scenes in `scenes/`, by name.
//! The written file is loaded strictly before it is written, so it always passes `check`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

/// The built-in templates: name, what it is, text (`NAME` and `FILE` are filled in).
const BUILT_IN: &[(&str, &str, &str)] = &[
    (
        "hover",
        "take off and hold 30 s in a small lit, textured room (the default)",
        include_str!("new/hover.toml"),
    ),
    (
        "traverse",
        "fly the length of a room and back, camera facing one way",
        include_str!("new/traverse.toml"),
    ),
    (
        "fault",
        "a hover whose lights go out, passing on the safe outcome; lists every fault kind",
        include_str!("new/fault.toml"),
    ),
];

#[derive(clap::Args)]
pub struct NewArgs {
    /// The new scene's name (lowercase letters, digits, `_` and `-`); the file is NAME.toml.
    pub name: String,
    /// What to start from: a built-in template or a shipped scene (listed below).
    #[arg(long = "from", default_value = "hover", value_name = "TEMPLATE")]
    pub from: String,
    /// The folder to write NAME.toml into.
    #[arg(long, default_value = "scenes")]
    pub out: PathBuf,
    /// Overwrite NAME.toml if it exists.
    #[arg(long)]
    pub force: bool,
}

/// The shipped scenes' folder: `scenes/` here when there is one (a checkout, where `new`
/// writes by default), else the scenes crate's folder this binary was built from.
fn shipped_dir() -> PathBuf {
    let here = PathBuf::from("scenes");
    if here.is_dir() {
        return here;
    }
    scenes::assets_dir()
        .parent()
        .map_or(here, Path::to_path_buf)
}

/// Shipped scenes as (name, description, file), sorted by name.
fn shipped() -> Vec<(String, String, PathBuf)> {
    let files = scenes::scene_files_in(&shipped_dir()).unwrap_or_default();
    files
        .into_iter()
        .filter_map(|f| {
            let stem = f.file_stem()?.to_string_lossy().into_owned();
            let s = scenes::load_file(&f).ok()?;
            Some((stem, s.description, f))
        })
        .collect()
}

/// The list of templates for `vobench new --help`.
pub fn templates_help() -> String {
    let mut s = String::from("Templates (--from):\n");
    for (name, what, _) in BUILT_IN {
        s += &format!("  {name:<16} {what}\n");
    }
    let shipped = shipped();
    if !shipped.is_empty() {
        s += &format!(
            "Shipped scenes (--from NAME, from {}):\n",
            shipped_dir().display()
        );
        for (name, what, _) in shipped {
            s += &format!("  {name:<16} {what}\n");
        }
    }
    s + "\nExample: vobench new lights_flicker_hover --from fault, then vobench check \
         scenes/lights_flicker_hover.toml and vobench run scenes/lights_flicker_hover.toml"
}

fn valid_name(n: &str) -> bool {
    !n.is_empty()
        && n.chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-')
}

/// The text of scene `name` from template `from`, to be written at `dest`.
pub fn render(name: &str, from: &str, dest: &Path) -> Result<String> {
    if let Some((_, _, text)) = BUILT_IN.iter().find(|(n, _, _)| *n == from) {
        return Ok(text
            .replace("NAME", name)
            .replace("FILE", &dest.display().to_string()));
    }
    let stem = from.strip_suffix(".toml").unwrap_or(from);
    if let Some((_, _, file)) = shipped().into_iter().find(|(n, _, _)| n == stem) {
        let text = std::fs::read_to_string(&file)
            .with_context(|| format!("reading {}", file.display()))?;
        return from_shipped(name, stem, &text);
    }
    let mut valid: Vec<String> = BUILT_IN.iter().map(|(n, _, _)| n.to_string()).collect();
    valid.extend(shipped().into_iter().map(|(n, _, _)| n));
    bail!(
        "no template `{from}`; templates are: {} (see vobench new --help)",
        valid.join(", ")
    );
}

/// A shipped scene renamed, with a header to fill in above its own notes, and the fault kinds
/// listed at the end when it has none.
fn from_shipped(name: &str, from: &str, text: &str) -> Result<String> {
    // `name` is a top-level key, so it comes before the first table header.
    let (mut renamed, mut in_tables) = (false, false);
    let mut body = String::new();
    for line in text.lines() {
        let t = line.trim_start();
        in_tables |= t.starts_with('[');
        let is_name = !renamed
            && !in_tables
            && t.strip_prefix("name")
                .is_some_and(|r| r.trim_start().starts_with('='));
        if is_name {
            body += &format!("name = \"{name}\"\n");
            renamed = true;
        } else {
            body += line;
            body.push('\n');
        }
    }
    if !renamed {
        bail!("scene `{from}` has no top-level `name = ...` line to rename");
    }
    let mut s = format!(
        "# {name} — started from `{from}` by `vobench new`.\n#\n\
         # Reproduces: (say what goes wrong, and when)\n\
         # Right outcome: (say what the drone must do) — and write the same in [pass].\n#\n\
         # {from}'s own notes follow.\n#\n{body}"
    );
    if !text.contains("[[faults]]") {
        s += "\n# Add a fault as a [[faults]] table: kind, at (s), duration (s; left out = until \
              the end),\n# then its own keys (`vobench new CASE --from fault` lists them). Kinds:\n";
        let mut line = String::from("#");
        for k in scenes::FAULT_KINDS {
            if line.len() + k.len() > 92 {
                s += &(line + "\n");
                line = String::from("#");
            }
            line += &format!(" {k}");
        }
        s += &(line + "\n");
    }
    Ok(s)
}

pub fn run(args: &NewArgs) -> Result<()> {
    if !valid_name(&args.name) {
        bail!(
            "`{}` is not a scene name: use lowercase letters, digits, `_` and `-` (e.g. lights_out_hover)",
            args.name
        );
    }
    let dest = args.out.join(format!("{}.toml", args.name));
    if dest.exists() && !args.force {
        bail!(
            "{} exists; pass --force to overwrite it, or choose another name",
            dest.display()
        );
    }
    let text = render(&args.name, &args.from, &dest)?;
    scenes::load_str(&text, &dest).map_err(|e| {
        anyhow::anyhow!(
            "the scene from template `{}` would not load at its new place:\n{e}",
            args.from
        )
    })?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    std::fs::write(&dest, text).with_context(|| format!("writing {}", dest.display()))?;
    println!(
        "wrote {} (from {}). Fill in its header, then:\n  vobench check {0}\n  vobench run {0}",
        dest.display(),
        args.from
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_template_loads_under_a_new_name() {
        let dest = Path::new("scenes/my_case.toml");
        for (t, _, _) in BUILT_IN {
            let text = render("my_case", t, dest).unwrap();
            let s = scenes::load_str(&text, dest).unwrap_or_else(|e| panic!("{t}: {e}"));
            assert_eq!(s.name, "my_case");
            assert!(text.contains("vobench check scenes/my_case.toml"), "{t}");
        }
        for (t, _, _) in shipped() {
            let text = render("my_case", &t, dest).unwrap();
            let s = scenes::load_str(&text, dest).unwrap_or_else(|e| panic!("{t}: {e}"));
            assert_eq!(s.name, "my_case");
            assert!(text.starts_with("# my_case — started from"), "{t}");
        }
    }

    #[test]
    fn unknown_templates_list_the_valid_ones() {
        let e = render("x", "hoover", Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no template `hoover`"), "{e}");
        assert!(
            e.contains("hover, traverse, fault") && e.contains("office_hover"),
            "{e}"
        );
    }
}
