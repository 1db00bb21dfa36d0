//! `vobench sweep`: one scene flown over a grid of one or two parameters (and seeds), to find
//! where the VO breaks.
//!
//! Each grid cell is the scene with its values set in the parsed TOML ([`edit`]) and loaded by
//! the strict loader, so a wrong key or value is caught before anything flies. The cells fly
//! through the suite's runner ([`crate::suite::fly_loaded`]) and are scored by `outcome`, as
//! `run` would score them; seeds are averaged per cell. [`chart`] draws the result.

pub mod chart;
pub mod edit;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use crate::suite::SceneResult;
use edit::KeyPath;

/// One swept parameter: a key path and its values, in the order given.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    pub key: KeyPath,
    pub values: Vec<toml::Value>,
}

impl Param {
    /// Parse `KEY=V1,V2,...` or `KEY=A..B:N` (N values evenly spaced from A to B, both included).
    /// A value is read as TOML (`0.5`, `2`, `true`, `[1, 2]`, `"orb"`); a bare word is a string.
    pub fn parse(s: &str) -> Result<Param, String> {
        let (key, values) = s.split_once('=').ok_or_else(|| {
            format!(
                "`{s}`: a parameter is KEY=V1,V2,... or KEY=A..B:N, e.g. light_scale=1,0.5,0.25"
            )
        })?;
        let key = KeyPath::parse(key.trim())?;
        let values = if let Some((range, n)) = values.split_once(':')
            && let Some((a, b)) = range.split_once("..")
        {
            let num = |v: &str| {
                v.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| format!("`{s}`: `{v}` in A..B:N is not a number"))
            };
            let (a, b) = (num(a)?, num(b)?);
            let n: usize =
                n.trim().parse().ok().filter(|n| *n >= 2).ok_or_else(|| {
                    format!("`{s}`: N in A..B:N is a count of values, at least 2")
                })?;
            (0..n)
                .map(|i| {
                    let v = a + (b - a) * i as f64 / (n - 1) as f64;
                    // Rounded, so labels and folder names stay short (0.1 + 0.2 is 0.3 here).
                    toml::Value::Float((v * 1e9).round() / 1e9)
                })
                .collect()
        } else {
            split_values(values)
                .into_iter()
                .map(|v| parse_value(&v))
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| format!("`{s}`: {e}"))?
        };
        if values.is_empty() {
            return Err(format!("`{s}`: no values"));
        }
        Ok(Param { key, values })
    }
}

/// Split on commas outside brackets and quotes, so `[1, 2],[3, 4]` is two values.
fn split_values(s: &str) -> Vec<String> {
    let (mut out, mut cur, mut depth, mut quote) = (Vec::new(), String::new(), 0i32, false);
    for c in s.chars() {
        match c {
            '"' => quote = !quote,
            '[' | '{' if !quote => depth += 1,
            ']' | '}' if !quote => depth -= 1,
            ',' if depth == 0 && !quote => {
                out.push(std::mem::take(&mut cur));
                continue;
            }
            _ => {}
        }
        cur.push(c);
    }
    out.push(cur);
    out.into_iter()
        .map(|v| v.trim().to_owned())
        .filter(|v| !v.is_empty())
        .collect()
}

fn parse_value(v: &str) -> Result<toml::Value, String> {
    match format!("v = {v}").parse::<toml::Table>() {
        Ok(mut t) => Ok(t.remove("v").expect("the key just written")),
        Err(_)
            if v.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') =>
        {
            Ok(toml::Value::String(v.to_owned()))
        }
        Err(_) => Err(format!("`{v}` is not a TOML value")),
    }
}

/// A value as the table, chart and CSV print it (strings without quotes).
pub fn label(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// A label made safe for a folder and scene name: lowercase letters, digits, `_` and `-`.
fn slug(s: &str) -> String {
    s.chars()
        .map(|c| match c {
            'a'..='z' | '0'..='9' | '-' | '_' => c,
            'A'..='Z' => c.to_ascii_lowercase(),
            '.' => 'p',
            _ => '_',
        })
        .collect()
}

/// One run of the grid: which values (one index per parameter) and which seed.
#[derive(Debug, Clone)]
pub struct Run {
    pub cell: Vec<usize>,
    pub seed: u64,
    /// The scene file it flies, written into its output folder.
    pub file: PathBuf,
    pub scene: scenes::Scenario,
}

/// Every run of the grid over `base` (the scene `scene_file` holds, already loaded), each
/// loaded strictly. Each run's scene is written to `out/<run name>/scene.toml` — the exact
/// file it flies, which a load error points into.
pub fn plan(
    scene_file: &Path,
    base: &scenes::Scenario,
    params: &[Param],
    seeds: usize,
    out: &Path,
) -> Result<Vec<Run>> {
    if params.is_empty() || params.len() > 2 {
        bail!("a sweep takes one or two parameters (a heat map has two axes)");
    }
    if params.len() == 2 && params[0].key == params[1].key {
        bail!("`{}` is swept twice", params[0].key);
    }
    if seeds == 0 {
        bail!("--seeds is at least 1");
    }
    let text = std::fs::read_to_string(scene_file)
        .with_context(|| format!("reading {}", scene_file.display()))?;
    let doc: toml::Table = text
        .parse()
        .context("the scene loaded but did not re-parse")?;

    let cells: Vec<Vec<usize>> = match params {
        [a] => (0..a.values.len()).map(|i| vec![i]).collect(),
        [a, b] => (0..a.values.len())
            .flat_map(|i| (0..b.values.len()).map(move |j| vec![i, j]))
            .collect(),
        _ => unreachable!(),
    };
    let mut runs = Vec::new();
    for cell in cells {
        let mut d = doc.clone();
        let mut what = Vec::new();
        for (p, &i) in params.iter().zip(&cell) {
            let v = &p.values[i];
            edit::apply(&mut d, &p.key, v)
                .map_err(|e| anyhow::anyhow!("--param {}={}: {e}", p.key, label(v)))?;
            what.push(format!("{} = {}", p.key, label(v)));
        }
        for k in 0..seeds as u64 {
            let seed = base.seed + k;
            let mut name = base.name.clone();
            for (p, &i) in params.iter().zip(&cell) {
                name.push('-');
                name.push_str(&slug(&label(&p.values[i])));
            }
            if seeds > 1 {
                write!(name, "-s{seed}").unwrap();
            }
            let dir = out.join(&name);
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            let file = dir.join("scene.toml");
            // The scene keeps its own `seed` (its world: materials, textures); the run seed is
            // the run's, as with `run --seed` and `suite --seeds`, so a cell's seed-23 run is
            // the suite's seed-23 flight with the swept value changed.
            let text = format!(
                "# {} with {}, flown at seed {seed} (written by vobench sweep; to fly it again: \
                 vobench run scene.toml --seed {seed})\n{}",
                base.name,
                what.join(", "),
                toml::to_string(&d).context("writing the swept scene")?
            );
            std::fs::write(&file, &text).with_context(|| format!("writing {}", file.display()))?;
            // Loaded against the original file's folder, so its assets resolve as they did;
            // errors point at the written file, whose lines they count.
            let mut scene = scenes::load_str(&text, scene_file).map_err(|mut e| {
                for err in &mut e.0 {
                    err.file = file.clone();
                }
                anyhow::anyhow!("the scene with {} does not load:\n{e}", what.join(", "))
            })?;
            scene.source = Some(scene_file.to_owned());
            // Runs are told apart by name: it names their output folders.
            scene.name = name;
            runs.push(Run {
                cell: cell.clone(),
                seed,
                file,
                scene,
            });
        }
    }
    Ok(runs)
}

/// One parameter as `sweep.json` keeps it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Axis {
    pub key: String,
    pub values: Vec<String>,
}

/// One grid cell: its seeds' runs, averaged.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Cell {
    /// Index into each axis's values.
    pub index: Vec<usize>,
    /// The metric's mean over the runs that have it; `None` when none has (e.g. hold drift of
    /// a drone that never took off).
    pub mean: Option<f64>,
    pub runs: usize,
    /// Runs that failed the scene's pass criteria.
    pub failed: usize,
    /// The first failure of each failed run, as `run` prints it.
    pub failures: Vec<String>,
    /// Each run's output folder.
    pub out_dirs: Vec<PathBuf>,
}

/// What `sweep.json` holds.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SweepResults {
    pub scene: String,
    pub file: PathBuf,
    pub metric: String,
    pub nav: String,
    pub build: String,
    pub seeds: Vec<u64>,
    pub axes: Vec<Axis>,
    pub cells: Vec<Cell>,
    pub interrupted: bool,
}

/// The metric of one run, or `None` where it means nothing: hold figures of a run that never
/// held (the loop reports them as 0, which a chart would read as perfect).
pub fn run_metric(r: &SceneResult, metric: &str) -> Option<f64> {
    if metric.starts_with("hold.") && metric != "hold.duration_s" {
        r.metric("hold.duration_s").filter(|d| *d > 0.0)?;
    }
    r.metric(metric)
}

/// Group each run with its result (in plan order, seeds of a cell together) into cells.
pub fn cells(pairs: &[(&Run, &SceneResult)], metric: &str) -> Vec<Cell> {
    let mut out: Vec<(Cell, Vec<f64>)> = Vec::new();
    for (run, r) in pairs {
        if out.last().is_none_or(|(c, _)| c.index != run.cell) {
            let cell = Cell {
                index: run.cell.clone(),
                mean: None,
                runs: 0,
                failed: 0,
                failures: Vec::new(),
                out_dirs: Vec::new(),
            };
            out.push((cell, Vec::new()));
        }
        let (c, values) = out.last_mut().expect("just pushed");
        c.runs += 1;
        if !r.passed {
            c.failed += 1;
            if let Some(f) = r.failures.first() {
                c.failures.push(format!("seed {}: {f}", run.seed));
            }
        }
        c.out_dirs.extend(r.out_dir.clone());
        values.extend(run_metric(r, metric));
    }
    out.into_iter()
        .map(|(mut c, v)| {
            c.mean = (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
            c
        })
        .collect()
}

impl SweepResults {
    pub fn cell(&self, index: &[usize]) -> Option<&Cell> {
        self.cells.iter().find(|c| c.index == index)
    }

    /// The table printed on the terminal: rows are the first parameter's values, columns the
    /// second's (or the metric); `✗` marks a cell with a failed run, `—` one without the metric.
    pub fn table(&self) -> String {
        let fmt = |c: Option<&Cell>| match c {
            None => "not flown".to_string(),
            Some(c) => {
                let v = c.mean.map_or("—".to_string(), |m| format!("{m:.4}"));
                let mark = match c.failed {
                    0 => String::new(),
                    n if n == c.runs => " ✗".into(),
                    n => format!(" ✗{n}/{}", c.runs),
                };
                format!("{v}{mark}")
            }
        };
        let a = &self.axes[0];
        let mut rows: Vec<Vec<String>> = Vec::new();
        match self.axes.get(1) {
            None => {
                rows.push(vec![a.key.clone(), self.metric.clone()]);
                for (i, v) in a.values.iter().enumerate() {
                    rows.push(vec![v.clone(), fmt(self.cell(&[i]))]);
                }
            }
            Some(b) => {
                let mut head = vec![format!("{} \\ {}", a.key, b.key)];
                head.extend(b.values.iter().cloned());
                rows.push(head);
                for (i, v) in a.values.iter().enumerate() {
                    let mut row = vec![v.clone()];
                    row.extend((0..b.values.len()).map(|j| fmt(self.cell(&[i, j]))));
                    rows.push(row);
                }
            }
        }
        let widths: Vec<usize> = (0..rows[0].len())
            .map(|k| rows.iter().map(|r| r[k].chars().count()).max().unwrap_or(0))
            .collect();
        let mut s = format!(
            "{} over {}{}\n",
            self.metric,
            self.axes
                .iter()
                .map(|a| a.key.as_str())
                .collect::<Vec<_>>()
                .join(" × "),
            if self.seeds.len() > 1 {
                format!(", mean of {} seeds", self.seeds.len())
            } else {
                String::new()
            }
        );
        for (n, r) in rows.iter().enumerate() {
            let cells: Vec<String> = r
                .iter()
                .zip(&widths)
                .map(|(c, w)| format!("{c:>w$}", w = *w))
                .collect();
            writeln!(s, "  {}", cells.join("  ")).unwrap();
            if n == 0 {
                writeln!(
                    s,
                    "  {}",
                    "-".repeat(widths.iter().sum::<usize>() + 2 * (widths.len() - 1))
                )
                .unwrap();
            }
        }
        s.push_str(
            "  ✗: failed the scene's pass criteria;  —: no value (e.g. it never took off)\n",
        );
        s
    }
}

/// `sweep.csv`: one row per run — the parameters' values, seed, verdict, and the usual metrics
/// (plus the swept metric), for a spreadsheet or pandas.
pub fn csv(sweep: &SweepResults, pairs: &[(&Run, &SceneResult)]) -> String {
    const KEYS: [&str; 7] = [
        "hold.drift_rms_m",
        "hold.drift_max_m",
        "hold.duration_s",
        "vo.ate_rmse_m",
        "vo.drift_pct",
        "vo.tracked_fraction",
        "vo.resets",
    ];
    let mut keys: Vec<&str> = KEYS.to_vec();
    if !keys.contains(&sweep.metric.as_str()) {
        keys.push(&sweep.metric);
    }
    let quote = |s: &str| {
        if s.contains([',', '"', '\n']) {
            format!("\"{}\"", s.replace('"', "\"\""))
        } else {
            s.to_owned()
        }
    };
    let mut head: Vec<String> = sweep.axes.iter().map(|a| quote(&a.key)).collect();
    head.extend(["seed".into(), "passed".into()]);
    head.extend(keys.iter().map(|k| k.to_string()));
    let mut s = head.join(",") + "\n";
    for (run, r) in pairs {
        let mut row: Vec<String> = sweep
            .axes
            .iter()
            .zip(&run.cell)
            .map(|(a, &i)| quote(&a.values[i]))
            .collect();
        row.push(run.seed.to_string());
        row.push(r.passed.to_string());
        row.extend(
            keys.iter()
                .map(|k| run_metric(r, k).map_or(String::new(), |v| format!("{v}"))),
        );
        s += &(row.join(",") + "\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_and_ranges_parse() {
        let p = Param::parse("world.lights[*].intensity=1, 0.5,2").unwrap();
        assert_eq!(p.key.to_string(), "world.lights[*].intensity");
        assert_eq!(
            p.values.iter().map(label).collect::<Vec<_>>(),
            ["1", "0.5", "2"]
        );
        let p = Param::parse("light_scale=1..0.5:3").unwrap();
        assert_eq!(
            p.values.iter().map(label).collect::<Vec<_>>(),
            ["1.0", "0.75", "0.5"]
        );
        let p = Param::parse("vo.frontend=klt,orb").unwrap();
        assert_eq!(p.values[1], toml::Value::String("orb".into()));
        let p = Param::parse("camera.resolution=[320, 240],[640, 480]").unwrap();
        assert_eq!(p.values.len(), 2);
        assert!(
            Param::parse("light_scale")
                .unwrap_err()
                .contains("KEY=V1,V2")
        );
        assert!(
            Param::parse("light_scale=1..x:3")
                .unwrap_err()
                .contains("not a number")
        );
        assert!(
            Param::parse("light_scale=1..2:1")
                .unwrap_err()
                .contains("at least 2")
        );
        assert!(
            Param::parse("light_scale=")
                .unwrap_err()
                .contains("no values")
        );
    }

    #[test]
    fn the_plan_has_a_run_per_cell_and_seed_each_with_the_scene_it_flies() {
        let dir = tempfile::tempdir().unwrap();
        let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/office_hover.toml");
        let params = [
            Param::parse("light_scale=1,0.5").unwrap(),
            Param::parse("camera.noise.read=1.5,4,8").unwrap(),
        ];
        let base = scenes::load_file(&scene).unwrap();
        let runs = plan(&scene, &base, &params, 2, dir.path()).unwrap();
        assert_eq!(runs.len(), 2 * 3 * 2);
        let r = &runs[3 * 2 + 2 + 1]; // light 0.5, noise 4, second seed
        assert_eq!((r.cell.clone(), r.seed), (vec![1, 1], base.seed + 1));
        assert_eq!(
            r.scene.name,
            format!("office_hover-0p5-4-s{}", base.seed + 1)
        );
        assert_eq!(r.scene.camera.noise.read, 4.0);
        let halved = base.world.ambient.intensity * 0.5;
        assert!((r.scene.world.ambient.intensity - halved).abs() < 1e-6);
        // The file written is the scene flown; it keeps the scene's own seed (its world), and
        // says the run seed to fly it at, as `run --seed` and `suite --seeds` fly seeds.
        let again = scenes::load_file(&r.file).unwrap();
        assert_eq!(again.seed, base.seed);
        assert_eq!(r.scene.seed, base.seed);
        assert_eq!(again.camera.noise.read, 4.0);
        let text = std::fs::read_to_string(&r.file).unwrap();
        assert!(text.contains(&format!("--seed {}", r.seed)), "{text}");

        let twice = [params[0].clone(), params[0].clone()];
        assert!(plan(&scene, &base, &twice, 1, dir.path()).is_err());
    }

    #[test]
    fn seeds_average_into_cells_and_a_run_that_never_held_has_no_drift() {
        let scene = scenes::load_file(
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/office_hover.toml"),
        )
        .unwrap();
        let run = |cell: usize, seed: u64| Run {
            cell: vec![cell],
            seed,
            file: PathBuf::from("scene.toml"),
            scene: scene.clone(),
        };
        let result = |drift: f64, held: f64, passed: bool| SceneResult {
            scene: "x".into(),
            file: PathBuf::from("scene.toml"),
            out_dir: None,
            passed,
            failures: if passed {
                vec![]
            } else {
                vec!["never armed".into()]
            },
            metrics: serde_json::json!({"hold": {"drift_rms_m": drift, "duration_s": held}}),
            seeds: vec![],
        };
        let runs = [run(0, 1), run(0, 2), run(1, 1), run(1, 2)];
        let results = [
            result(0.02, 60.0, true),
            result(0.04, 60.0, true),
            result(0.3, 60.0, false),
            result(0.0, 0.0, false),
        ];
        let pairs: Vec<_> = runs.iter().zip(&results).collect();
        let c = cells(&pairs, "hold.drift_rms_m");
        assert_eq!(c.len(), 2);
        assert!((c[0].mean.unwrap() - 0.03).abs() < 1e-12);
        assert_eq!((c[0].runs, c[0].failed), (2, 0));
        // The run that never held counts as failed but not as perfect hold.
        assert_eq!(c[1].mean, Some(0.3));
        assert_eq!((c[1].runs, c[1].failed), (2, 2));
        assert_eq!(c[1].failures[1], "seed 2: never armed");
    }

    #[test]
    fn slugs_are_valid_scene_names() {
        assert_eq!(slug("0.25"), "0p25");
        assert_eq!(slug("[320, 240]"), "_320__240_");
        assert_eq!(slug("ORB"), "orb");
    }
}
