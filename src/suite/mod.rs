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
    /// The run's whole `metrics.json` (`null` when it did not load).
    pub metrics: serde_json::Value,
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
    pub scenes: Vec<SceneResult>,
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
            if p.nav != all.nav || p.build != all.build {
                bail!(
                    "cannot merge shards flown differently: nav {} / {} build against nav {} / {} build",
                    all.nav,
                    all.build,
                    p.nav,
                    p.build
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

    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<SceneResult>>> = Mutex::new(vec![None; loaded.len()]);
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|s| {
        for _ in 0..opts.jobs.max(1).min(loaded.len()) {
            s.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    let Some((file, scene)) = loaded.get(k) else {
                        break;
                    };
                    if opts
                        .cancel
                        .as_ref()
                        .is_some_and(|c| c.load(Ordering::Relaxed))
                    {
                        break;
                    }
                    match fly_one(file, scene, opts) {
                        Ok(r) => {
                            if let Some(f) = &opts.on_done {
                                f(&r);
                            }
                            results.lock().unwrap()[k] = Some(r);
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
    Ok(results
        .into_inner()
        .unwrap()
        .into_iter()
        .flatten()
        .collect())
}

fn fly_one(
    file: &Path,
    scene: &Result<scenes::Scenario, String>,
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
            });
        }
    };
    let out = opts.out.join(&scene.name);
    let mut lo = LoopOptions::new(opts.nav, scene.seed, scene.duration);
    lo.cancel = opts.cancel.clone();
    let finish = opts.progress.as_ref().map(|p| {
        let (cb, finish) = p(&scene.name, scene.duration);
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

    #[test]
    fn metrics_are_read_by_dotted_key() {
        let v = serde_json::json!({"hold": {"drift_rms_m": 0.5}, "passed": true, "vo": {"ate_rmse_m": null}});
        assert_eq!(metric(&v, "hold.drift_rms_m"), Some(0.5));
        assert_eq!(metric(&v, "passed"), Some(1.0));
        assert_eq!(metric(&v, "vo.ate_rmse_m"), None);
        assert_eq!(metric(&v, "nope.x"), None);
    }
}
