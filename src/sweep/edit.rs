//! Setting one value of a parsed scene by its key path, before it is deserialised.
//!
//! Paths are written the way `vobench check` prints keys: `world.ambient.intensity`,
//! `world.lights[0].intensity`, and `[*]` for every entry of a list
//! (`world.lights[*].intensity`). Editing the TOML rather than the typed scene means a wrong
//! key or value is caught by the strict loader, with the same message `check` gives. Missing
//! tables are created (a scene may leave `[camera]` out and still sweep `camera.gain`); a
//! missing list cannot be indexed.
//!
//! One convenience key is not a scene key: `light_scale = F` multiplies the ambient intensity
//! and every light's intensity by F — the room's whole light, camera unchanged.

use std::fmt;

/// The convenience key that scales all light in the scene.
pub const LIGHT_SCALE: &str = "light_scale";

/// One step of a key path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Step {
    Key(String),
    Index(usize),
    /// `[*]`: every entry of a list.
    All,
}

/// A parsed key path such as `world.lights[*].intensity`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyPath(pub Vec<Step>);

impl fmt::Display for KeyPath {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        for (i, s) in self.0.iter().enumerate() {
            match s {
                Step::Key(k) if i == 0 => write!(f, "{k}")?,
                Step::Key(k) => write!(f, ".{k}")?,
                Step::Index(n) => write!(f, "[{n}]")?,
                Step::All => write!(f, "[*]")?,
            }
        }
        Ok(())
    }
}

impl KeyPath {
    /// Parse `a.b[2].c` / `a.b[*].c`.
    pub fn parse(s: &str) -> Result<KeyPath, String> {
        let bad = |why: &str| {
            format!(
                "`{s}`: {why}; a key is a dotted path as `vobench check` prints it, \
                 e.g. `world.ambient.intensity`, `world.lights[0].intensity`, \
                 `world.lights[*].intensity`, or `{LIGHT_SCALE}`"
            )
        };
        let mut steps = Vec::new();
        for part in s.split('.') {
            let (name, mut rest) = part.split_at(part.find('[').unwrap_or(part.len()));
            let name_ok = !name.is_empty()
                && name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
            if !name_ok {
                return Err(bad(&format!("`{part}` is not a key name")));
            }
            steps.push(Step::Key(name.to_owned()));
            while !rest.is_empty() {
                let Some(close) = rest.find(']') else {
                    return Err(bad("an index is `[N]` or `[*]`"));
                };
                let inner = &rest[1..close];
                steps.push(if inner == "*" {
                    Step::All
                } else {
                    Step::Index(
                        inner
                            .parse()
                            .map_err(|_| bad(&format!("`[{inner}]` is not an index")))?,
                    )
                });
                rest = &rest[close + 1..];
                if !rest.is_empty() && !rest.starts_with('[') {
                    return Err(bad("an index is `[N]` or `[*]`"));
                }
            }
        }
        Ok(KeyPath(steps))
    }

    /// Whether this is the `light_scale` convenience key.
    pub fn is_light_scale(&self) -> bool {
        self.0 == [Step::Key(LIGHT_SCALE.into())]
    }
}

/// Set `path` to `value` in `doc` (or, for `light_scale`, scale the light by it).
pub fn apply(doc: &mut toml::Table, path: &KeyPath, value: &toml::Value) -> Result<(), String> {
    if path.is_light_scale() {
        return scale_light(doc, value);
    }
    let (first, rest) = match path.0.split_first() {
        Some((Step::Key(k), rest)) => (k, rest),
        _ => return Err(format!("`{path}`: a key path starts with a key name")),
    };
    set_in_table(doc, first, rest, value, &mut first.clone())
}

/// `at` is the path walked so far, for messages.
fn set_in_table(
    table: &mut toml::Table,
    key: &str,
    rest: &[Step],
    value: &toml::Value,
    at: &mut String,
) -> Result<(), String> {
    let Some(next) = rest.first() else {
        table.insert(key.to_owned(), value.clone());
        return Ok(());
    };
    if !table.contains_key(key) {
        if matches!(next, Step::Key(_)) {
            table.insert(key.to_owned(), toml::Value::Table(toml::Table::new()));
        } else {
            return Err(format!(
                "`{at}` is not in the scene, so it has no entries to index"
            ));
        }
    }
    set_in(table.get_mut(key).expect("present"), rest, value, at)
}

fn set_in(
    v: &mut toml::Value,
    steps: &[Step],
    value: &toml::Value,
    at: &mut String,
) -> Result<(), String> {
    let (step, rest) = steps.split_first().expect("a step");
    match (step, v) {
        (Step::Key(k), toml::Value::Table(t)) => {
            at.push('.');
            at.push_str(k);
            set_in_table(t, k, rest, value, at)
        }
        (Step::Key(k), other) => Err(format!(
            "`{at}` is {}, not a table, so it has no key `{k}`",
            kind(other)
        )),
        (Step::Index(i), toml::Value::Array(a)) => {
            let n = a.len();
            let Some(entry) = a.get_mut(*i) else {
                return Err(format!(
                    "`{at}` has {n} entries ([0] to [{}]), so there is no [{i}]",
                    n.saturating_sub(1)
                ));
            };
            at.push_str(&format!("[{i}]"));
            finish(entry, rest, value, at)
        }
        (Step::All, toml::Value::Array(a)) => {
            if a.is_empty() {
                return Err(format!("`{at}` has no entries, so `[*]` sets nothing"));
            }
            let base = at.clone();
            for (i, entry) in a.iter_mut().enumerate() {
                *at = format!("{base}[{i}]");
                finish(entry, rest, value, at)?;
            }
            Ok(())
        }
        (_, other) => Err(format!(
            "`{at}` is {}, not a list, so it cannot be indexed",
            kind(other)
        )),
    }
}

/// After an index: replace the entry itself, or go on into it.
fn finish(
    entry: &mut toml::Value,
    rest: &[Step],
    value: &toml::Value,
    at: &mut String,
) -> Result<(), String> {
    if rest.is_empty() {
        *entry = value.clone();
        Ok(())
    } else {
        set_in(entry, rest, value, at)
    }
}

fn kind(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "a string",
        toml::Value::Integer(_) | toml::Value::Float(_) => "a number",
        toml::Value::Boolean(_) => "a boolean",
        toml::Value::Datetime(_) => "a date",
        toml::Value::Array(_) => "a list",
        toml::Value::Table(_) => "a table",
    }
}

fn number(v: &toml::Value) -> Option<f64> {
    v.as_float().or_else(|| v.as_integer().map(|i| i as f64))
}

/// Multiply `world.ambient.intensity` (its default when left out) and every
/// `world.lights[*].intensity` by `value`.
fn scale_light(doc: &mut toml::Table, value: &toml::Value) -> Result<(), String> {
    let s = number(value)
        .filter(|s| s.is_finite() && *s >= 0.0)
        .ok_or_else(|| format!("`{LIGHT_SCALE}` is a factor ≥ 0 on all light, not `{value}`"))?;
    let world = doc
        .entry("world")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .ok_or("`world` is not a table")?;
    let ambient = world
        .entry("ambient")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .ok_or("`world.ambient` is not a table")?;
    let was = match ambient.get("intensity") {
        Some(v) => number(v).ok_or("`world.ambient.intensity` is not a number")?,
        None => f64::from(scenes::Ambient::default().intensity),
    };
    ambient.insert("intensity".into(), (was * s).into());
    if let Some(lights) = world.get_mut("lights").and_then(|l| l.as_array_mut()) {
        for (i, l) in lights.iter_mut().enumerate() {
            let Some(t) = l.as_table_mut() else { continue };
            if let Some(v) = t.get("intensity") {
                let was = number(v)
                    .ok_or_else(|| format!("`world.lights[{i}].intensity` is not a number"))?;
                t.insert("intensity".into(), (was * s).into());
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc() -> toml::Table {
        r#"
name = "x"
[world.ambient]
intensity = 0.4
[[world.lights]]
intensity = 1.0
[[world.lights]]
intensity = 2.0
"#
        .parse()
        .unwrap()
    }

    #[test]
    fn paths_parse_as_check_prints_them() {
        let p = KeyPath::parse("world.lights[*].intensity").unwrap();
        assert_eq!(
            p.0,
            [
                Step::Key("world".into()),
                Step::Key("lights".into()),
                Step::All,
                Step::Key("intensity".into())
            ]
        );
        assert_eq!(p.to_string(), "world.lights[*].intensity");
        assert_eq!(
            KeyPath::parse("a.b[2]").unwrap().to_string(),
            "a.b[2]".to_string()
        );
        for bad in ["", "a..b", "a[x]", "a[1", "a[1]b", "a b"] {
            let e = KeyPath::parse(bad).unwrap_err();
            assert!(e.contains("world.ambient.intensity"), "{bad}: {e}");
        }
    }

    #[test]
    fn values_are_set_by_index_by_star_and_in_new_tables() {
        let mut d = doc();
        let v = toml::Value::Float(0.5);
        apply(
            &mut d,
            &KeyPath::parse("world.lights[1].intensity").unwrap(),
            &v,
        )
        .unwrap();
        assert_eq!(d["world"]["lights"][0]["intensity"].as_float(), Some(1.0));
        assert_eq!(d["world"]["lights"][1]["intensity"].as_float(), Some(0.5));
        apply(
            &mut d,
            &KeyPath::parse("world.lights[*].intensity").unwrap(),
            &v,
        )
        .unwrap();
        assert_eq!(d["world"]["lights"][0]["intensity"].as_float(), Some(0.5));
        apply(&mut d, &KeyPath::parse("camera.gain").unwrap(), &v).unwrap();
        assert_eq!(d["camera"]["gain"].as_float(), Some(0.5));
    }

    #[test]
    fn impossible_paths_say_what_is_there() {
        let mut d = doc();
        let v = toml::Value::Float(0.5);
        let e = apply(
            &mut d,
            &KeyPath::parse("world.lights[5].intensity").unwrap(),
            &v,
        )
        .unwrap_err();
        assert!(
            e.contains("`world.lights` has 2 entries ([0] to [1])"),
            "{e}"
        );
        let e = apply(&mut d, &KeyPath::parse("name.x").unwrap(), &v).unwrap_err();
        assert!(e.contains("`name` is a string, not a table"), "{e}");
        let e = apply(&mut d, &KeyPath::parse("world.ambient[0]").unwrap(), &v).unwrap_err();
        assert!(e.contains("not a list"), "{e}");
        let e = apply(&mut d, &KeyPath::parse("faults[*].at").unwrap(), &v).unwrap_err();
        assert!(e.contains("`faults` is not in the scene"), "{e}");
    }

    #[test]
    fn light_scale_scales_ambient_and_every_light() {
        let mut d = doc();
        let p = KeyPath::parse(LIGHT_SCALE).unwrap();
        apply(&mut d, &p, &toml::Value::Float(0.25)).unwrap();
        assert_eq!(d["world"]["ambient"]["intensity"].as_float(), Some(0.1));
        assert_eq!(d["world"]["lights"][1]["intensity"].as_float(), Some(0.5));
        // Left out, the ambient light is its default, scaled.
        let mut d: toml::Table = "name = \"x\"".parse().unwrap();
        apply(&mut d, &p, &toml::Value::Integer(2)).unwrap();
        let want = 2.0 * f64::from(scenes::Ambient::default().intensity);
        assert_eq!(d["world"]["ambient"]["intensity"].as_float(), Some(want));
        let e = apply(&mut d, &p, &toml::Value::Float(-1.0)).unwrap_err();
        assert!(e.contains("factor ≥ 0"), "{e}");
    }
}
