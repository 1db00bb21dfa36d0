//! `vobench suite`: many scenes flown in parallel, scored against a committed baseline.
//!
//! Each scene is an independent lockstep run (its own MuJoCo child, stand-in and renderer), so
//! results do not depend on `--jobs` or on the order runs finish in. A shard (`--shard I/N`)
//! flies every N-th scene of the sorted list and writes `suite.json`; shards' files merge into
//! one report and one baseline comparison.

pub mod baseline;
pub mod report;

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use crate::closed_loop::{LoopOptions, NavSource, ProgressFn};
use crate::outcome;

/// One scene's result, as `suite.json` keeps it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SceneResult {
    /// The scene's `name` (or, when it failed to load, its file stem).
    pub scene: String,
    pub file: PathBuf,
    /// Where its outputs are (`metrics.json`, `plot.png`, …); `None` when it did not load.
    pub out_dir: Option<PathBuf>,
    pub passed: bool,
    pub failures: Vec<String>,
    /// The run's whole `metrics.json` (`null` when it did not load); over several seeds, each
    /// number is the median of the seeds' and `passed` the verdict of the majority.
    pub metrics: serde_json::Value,
    /// Each seed flown and whether it met the pass criteria (empty when it did not load).
    #[serde(default)]
    pub seeds: Vec<SeedOutcome>,
}

/// One seed's verdict in a [`SceneResult`].
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub struct SeedOutcome {
    pub seed: u64,
    pub passed: bool,
}

impl SceneResult {
    /// A metric by its dotted key (`hold.drift_rms_m`); `None` when absent or null.
    pub fn metric(&self, key: &str) -> Option<f64> {
        metric(&self.metrics, key)
    }
}

/// A number in a JSON tree by its dotted key; booleans read as 1 or 0.
pub fn metric(v: &serde_json::Value, key: &str) -> Option<f64> {
    let mut at = v;
    for part in key.split('.') {
        at = at.get(part)?;
    }
    at.as_f64()
        .or_else(|| at.as_bool().map(|b| f64::from(u8::from(b))))
}

/// What `suite.json` holds: one shard's (or a merged suite's) results.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SuiteResults {
    pub nav: String,
    /// `debug` or `release`: the build that flew, since speed figures depend on it.
    pub build: String,
    /// `I/N` when this is one shard.
    pub shard: Option<String>,
    pub interrupted: bool,
    /// Seeds each scene flew at (`--seeds`).
    #[serde(default = "one")]
    pub seeds: usize,
    pub scenes: Vec<SceneResult>,
}

fn one() -> usize {
    1
}

impl SuiteResults {
    pub fn read(path: &Path) -> Result<SuiteResults> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| {
            format!(
                "{}: not a suite.json written by vobench suite",
                path.display()
            )
        })
    }

    /// Shards' results as one suite. They must have flown with the same nav and build, and no
    /// scene may appear twice.
    pub fn merge(parts: Vec<SuiteResults>) -> Result<SuiteResults> {
        let mut it = parts.into_iter();
        let Some(mut all) = it.next() else {
            bail!("nothing to merge");
        };
        all.shard = None;
        for p in it {
            if p.nav != all.nav || p.build != all.build || p.seeds != all.seeds {
                bail!(
                    "cannot merge shards flown differently: nav {} / {} build / {} seeds against nav {} / {} build / {} seeds",
                    all.nav,
                    all.build,
                    all.seeds,
                    p.nav,
                    p.build,
                    p.seeds
                );
            }
            all.interrupted |= p.interrupted;
            all.scenes.extend(p.scenes);
        }
        all.scenes.sort_by(|a, b| a.file.cmp(&b.file));
        for w in all.scenes.windows(2) {
            if w[0].scene == w[1].scene {
                bail!(
                    "scene `{}` appears in more than one shard ({} and {})",
                    w[0].scene,
                    w[0].file.display(),
                    w[1].file.display()
                );
            }
        }
        Ok(all)
    }
}

/// The build profile of this binary.
pub fn build_profile() -> &'static str {
    if cfg!(debug_assertions) {
        "debug"
    } else {
        "release"
    }
}

/// Scene files from the command line: files as given, folders expanded to their `*.toml`,
/// the whole list sorted and without duplicates.
pub fn collect_scene_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for p in paths {
        if p.is_dir() {
            files.extend(
                scenes::scene_files_in(p).with_context(|| format!("listing {}", p.display()))?,
            );
        } else if p.is_file() {
            files.push(p.clone());
        } else {
            bail!("{}: no such scene file or folder", p.display());
        }
    }
    files.sort();
    files.dedup();
    if files.is_empty() {
        bail!("no scene files (*.toml) in {paths:?}");
    }
    Ok(files)
}

/// Parse `I/N` (1-based).
pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("`{s}`: a shard is I/N, e.g. 2/4"))?;
    let (i, n): (usize, usize) = (
        i.trim()
            .parse()
            .map_err(|_| format!("`{s}`: I must be a number"))?,
        n.trim()
            .parse()
            .map_err(|_| format!("`{s}`: N must be a number"))?,
    );
    if n == 0 || i == 0 || i > n {
        return Err(format!("`{s}`: need 1 ≤ I ≤ N"));
    }
    Ok((i, n))
}

/// The files of shard `i` of `n`: every n-th of the sorted list, starting at the i-th.
pub fn shard_of(files: &[PathBuf], (i, n): (usize, usize)) -> Vec<PathBuf> {
    files
        .iter()
        .enumerate()
        .filter(|(k, _)| k % n == i - 1)
        .map(|(_, f)| f.clone())
        .collect()
}

/// Starts a scene's progress display: (scene name, sim duration) → the loop's callback and
/// what to call when the scene is done.
pub type StartProgress = Box<dyn Fn(&str, f64) -> (ProgressFn, Box<dyn FnOnce() + Send>) + Sync>;
/// Told of each scene as it finishes.
pub type OnDone = Box<dyn Fn(&SceneResult) + Sync>;

/// How the suite flies.
pub struct SuiteOptions {
    pub nav: NavSource,
    pub jobs: usize,
    /// Each scene writes into `out/<scene name>/`.
    pub out: PathBuf,
    pub cancel: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    pub progress: Option<StartProgress>,
    /// Called as each scene finishes, in finishing order (for a line on the terminal).
    pub on_done: Option<OnDone>,
    /// Seeds per scene: its own, then the next ones (≥ 1). With more than one, each seed
    /// writes into `out/<scene name>/seed-<seed>/`.
    pub seeds: usize,
    /// The run seed of each scene, by position, in place of the scene's own (a sweep's grid:
    /// each run flies the one world the scene's `seed` makes, at its own run seed, as `run
    /// --seed` does). With it, `seeds` is 1.
    pub run_seeds: Option<Vec<u64>>,
}

/// Fly `files` with up to `jobs` at once. Results come in the order of `files`. A scene that
/// does not load is a failed result naming the file, line and key; the others still fly.
pub fn fly_all(files: &[PathBuf], opts: &SuiteOptions) -> Result<Vec<SceneResult>> {
    let loaded: Vec<(PathBuf, Result<scenes::Scenario, String>)> = files
        .iter()
        .map(|f| (f.clone(), scenes::load_file(f).map_err(|e| e.to_string())))
        .collect();
    fly_loaded(&loaded, opts)
}

/// Fly scenes already loaded (each with the file it names in results, or its load error), up
/// to `jobs` at once; results come in their order. `vobench sweep` flies its grid through this.
pub fn fly_loaded(
    loaded: &[(PathBuf, Result<scenes::Scenario, String>)],
    opts: &SuiteOptions,
) -> Result<Vec<SceneResult>> {
    // Names must be unique, since they name the output folders and the baseline entries.
    let mut names: Vec<(&str, &Path)> = loaded
        .iter()
        .filter_map(|(f, s)| s.as_ref().ok().map(|s| (s.name.as_str(), f.as_path())))
        .collect();
    names.sort();
    for w in names.windows(2) {
        if w[0].0 == w[1].0 {
            bail!(
                "two scenes are named `{}` ({} and {}): names must be unique in a suite",
                w[0].0,
                w[0].1.display(),
                w[1].1.display()
            );
        }
    }

    // One job per scene and seed; a scene's runs are joined once all have flown.
    let seeds = opts.seeds.max(1);
    let jobs: Vec<(usize, u64)> = loaded
        .iter()
        .enumerate()
        .flat_map(|(k, (_, s))| {
            let own = s.as_ref().map_or(0, |s| s.seed);
            let first = opts
                .run_seeds
                .as_ref()
                .and_then(|v| v.get(k).copied())
                .unwrap_or(own);
            // A scene that did not load is reported once, whatever the seeds.
            let n = if s.is_ok() { seeds } else { 1 };
            (0..n as u64).map(move |i| (k, first.wrapping_add(i)))
        })
        .collect();
    let next = AtomicUsize::new(0);
    let runs: Mutex<Vec<Vec<SceneResult>>> = Mutex::new(vec![Vec::new(); loaded.len()]);
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|s| {
        for _ in 0..opts.jobs.max(1).min(jobs.len()) {
            s.spawn(|| {
                loop {
                    let j = next.fetch_add(1, Ordering::SeqCst);
                    let Some(&(k, seed)) = jobs.get(j) else {
                        break;
                    };
                    if opts
                        .cancel
                        .as_ref()
                        .is_some_and(|c| c.load(Ordering::Relaxed))
                    {
                        break;
                    }
                    let (file, scene) = &loaded[k];
                    match fly_one(file, scene, seed, seeds > 1, opts) {
                        Ok(r) => {
                            if let Some(f) = &opts.on_done {
                                f(&r);
                            }
                            runs.lock().unwrap()[k].push(r);
                        }
                        Err(e) => {
                            first_error.lock().unwrap().get_or_insert(e);
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = first_error.into_inner().unwrap() {
        return Err(e);
    }
    Ok(runs
        .into_inner()
        .unwrap()
        .into_iter()
        .filter(|r| !r.is_empty())
        .map(join_seeds)
        .collect())
}

/// One scene's runs at several seeds as one result: the majority's verdict, each metric the
/// median of the seeds' (so one chaotic run cannot move the baseline gate), the failures of
/// every failing seed, and the first seed's folder for the plot.
fn join_seeds(mut runs: Vec<SceneResult>) -> SceneResult {
    runs.sort_by_key(|r| r.seeds.first().map(|s| s.seed));
    if runs.len() == 1 {
        return runs.pop().expect("one run");
    }
    let seeds: Vec<SeedOutcome> = runs.iter().flat_map(|r| r.seeds.clone()).collect();
    let passed = 2 * seeds.iter().filter(|s| s.passed).count() > seeds.len();
    let failures = runs
        .iter()
        .flat_map(|r| {
            let seed = r.seeds.first().map_or(0, |s| s.seed);
            r.failures.iter().map(move |f| format!("seed {seed}: {f}"))
        })
        .collect();
    let trees: Vec<&serde_json::Value> = runs.iter().map(|r| &r.metrics).collect();
    let mut metrics = median_tree(&trees);
    if let Some(m) = metrics.as_object_mut() {
        m.insert("passed".into(), passed.into());
        m.insert(
            "seed".into(),
            seeds.iter().map(|s| s.seed).collect::<Vec<_>>().into(),
        );
    }
    SceneResult {
        scene: runs[0].scene.clone(),
        file: runs[0].file.clone(),
        out_dir: runs[0].out_dir.clone(),
        passed,
        failures,
        metrics,
        seeds,
    }
}

/// The element-wise median of JSON trees of the same shape: numbers where every tree has
/// one become their median (mean of the middle two for an even count), anything else is the
/// first tree's.
fn median_tree(trees: &[&serde_json::Value]) -> serde_json::Value {
    use serde_json::Value;
    match trees[0] {
        Value::Object(first) => Value::Object(
            first
                .iter()
                .map(|(k, v)| {
                    let same: Vec<&Value> = trees.iter().filter_map(|t| t.get(k)).collect();
                    let joined = if same.len() == trees.len() {
                        median_tree(&same)
                    } else {
                        v.clone()
                    };
                    (k.clone(), joined)
                })
                .collect(),
        ),
        Value::Number(_) => {
            let mut x: Vec<f64> = trees.iter().filter_map(|t| t.as_f64()).collect();
            if x.len() != trees.len() {
                return trees[0].clone();
            }
            x.sort_by(f64::total_cmp);
            let n = x.len();
            let m = if n % 2 == 1 {
                x[n / 2]
            } else {
                0.5 * (x[n / 2 - 1] + x[n / 2])
            };
            serde_json::Number::from_f64(m).map_or(Value::Null, Value::Number)
        }
        other => other.clone(),
    }
}

fn fly_one(
    file: &Path,
    scene: &Result<scenes::Scenario, String>,
    seed: u64,
    per_seed_folder: bool,
    opts: &SuiteOptions,
) -> Result<SceneResult> {
    let scene = match scene {
        Ok(s) => s,
        Err(e) => {
            return Ok(SceneResult {
                scene: file
                    .file_stem()
                    .map_or("?".into(), |s| s.to_string_lossy().into_owned()),
                file: file.to_owned(),
                out_dir: None,
                passed: false,
                failures: vec![format!("the scene did not load:\n{e}")],
                metrics: serde_json::Value::Null,
                seeds: Vec::new(),
            });
        }
    };
    let mut out = opts.out.join(&scene.name);
    if per_seed_folder {
        out = out.join(format!("seed-{seed}"));
    }
    let mut lo = LoopOptions::new(opts.nav, seed, scene.duration);
    lo.cancel = opts.cancel.clone();
    let label = if per_seed_folder {
        format!("{} seed {seed}", scene.name)
    } else {
        scene.name.clone()
    };
    let finish = opts.progress.as_ref().map(|p| {
        let (cb, finish) = p(&label, scene.duration);
        lo.progress = Some(cb);
        finish
    });
    let o = outcome::fly_and_report(scene, &lo, &out)?;
    if let Some(f) = finish {
        f();
    }
    Ok(SceneResult {
        scene: scene.name.clone(),
        file: file.to_owned(),
        out_dir: Some(out),
        passed: o.passed,
        failures: o.failures,
        metrics: o.metrics,
        seeds: vec![SeedOutcome {
            seed,
            passed: o.passed,
        }],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_every_scene_once() {
        let files: Vec<PathBuf> = (0..7)
            .map(|i| PathBuf::from(format!("s{i}.toml")))
            .collect();
        let mut all: Vec<PathBuf> = (1..=3).flat_map(|i| shard_of(&files, (i, 3))).collect();
        all.sort();
        assert_eq!(all, files);
        assert_eq!(shard_of(&files, (2, 3)).len(), 2);
    }

    #[test]
    fn shard_syntax_is_checked() {
        assert_eq!(parse_shard("2/4"), Ok((2, 4)));
        assert!(parse_shard("0/4").is_err());
        assert!(parse_shard("5/4").is_err());
        assert!(parse_shard("2").unwrap_err().contains("I/N"));
    }

    fn run_at(seed: u64, passed: bool, drift: f64) -> SceneResult {
        SceneResult {
            scene: "s".into(),
            file: "s.toml".into(),
            out_dir: Some(format!("out/s/seed-{seed}").into()),
            passed,
            failures: if passed {
                vec![]
            } else {
                vec!["too far".into()]
            },
            metrics: serde_json::json!({"seed": seed, "passed": passed,
                "hold": {"drift_rms_m": drift, "note": format!("n{seed}")}}),
            seeds: vec![SeedOutcome { seed, passed }],
        }
    }

    #[test]
    fn several_seeds_join_into_the_majority_verdict_and_median_metrics() {
        let r = join_seeds(vec![
            run_at(8, true, 0.5),
            run_at(7, false, 0.9),
            run_at(9, true, 0.1),
        ]);
        assert!(r.passed, "two of three passed");
        assert_eq!(r.metric("passed"), Some(1.0));
        assert_eq!(r.metric("hold.drift_rms_m"), Some(0.5));
        assert_eq!(
            r.metrics["hold"]["note"], "n7",
            "non-numbers come from the first seed"
        );
        assert_eq!(r.metrics["seed"], serde_json::json!([7, 8, 9]));
        assert_eq!(r.failures, vec!["seed 7: too far".to_string()]);
        assert_eq!(r.out_dir, Some("out/s/seed-7".into()));
        let seeds: Vec<u64> = r.seeds.iter().map(|s| s.seed).collect();
        assert_eq!(seeds, [7, 8, 9]);

        let r = join_seeds(vec![run_at(1, true, 0.2), run_at(2, false, 0.4)]);
        assert!(!r.passed, "one of two is no majority");
        assert!((r.metric("hold.drift_rms_m").unwrap() - 0.3).abs() < 1e-12);
    }

    #[test]
    fn metrics_are_read_by_dotted_key() {
        let v = serde_json::json!({"hold": {"drift_rms_m": 0.5}, "passed": true, "vo": {"ate_rmse_m": null}});
        assert_eq!(metric(&v, "hold.drift_rms_m"), Some(0.5));
        assert_eq!(metric(&v, "passed"), Some(1.0));
        assert_eq!(metric(&v, "vo.ate_rmse_m"), None);
        assert_eq!(metric(&v, "nope.x"), None);
    }
}
