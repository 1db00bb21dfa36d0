//! `vobench sweep`: fly one scene over a grid of one or two parameters (optionally several
//! seeds per cell), in parallel, and write `sweep.json`, `sweep.csv` and `heatmap.png` of a
//! chosen metric, with a table on the terminal. Cells that fail the scene's pass criteria are
//! findings, not errors: the sweep exits 0 unless something stopped it.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use indicatif::MultiProgress;

use super::run::Nav;
use crate::suite::{self, SceneResult, SuiteOptions};
use crate::sweep::{self, Axis, Param, SweepResults};

#[derive(clap::Args)]
#[command(
    after_help = "KEY is a dotted path into the scene, as `vobench check` prints keys: \
    world.ambient.intensity, world.lights[0].intensity, world.lights[*].intensity (every \
    light), materials.carpet.contrast, camera.noise.read, vo.frontend, ... The key light_scale \
    multiplies the ambient and every light's intensity. Values are TOML (0.5, 2, true, \
    [320, 240], orb); A..B:N is N values from A to B.\n\n\
    Example: vobench sweep scenes/office_hover.toml --param light_scale=1.5,1.25,1,0.9,0.85,0.8 \
    --param camera.noise.read=1.5,4,8"
)]
pub struct SweepArgs {
    /// The scene file to sweep.
    pub scene: PathBuf,
    /// A swept parameter, KEY=V1,V2,... or KEY=A..B:N; give one or two.
    #[arg(long = "param", visible_alias = "set", short = 'p', required = true,
          value_name = "KEY=VALUES", value_parser = Param::parse)]
    pub params: Vec<Param>,
    /// Seeds per cell (the scene's seed, +1, +2, ...); the metric is their mean.
    #[arg(long, default_value_t = 1)]
    pub seeds: usize,
    /// Runs flown at once [default: the number of cores].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output folder: one folder per run, plus sweep.json, sweep.csv and heatmap.png
    /// [default: out/sweep/<scene name>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The metrics.json key to map (`hold.drift_rms_m`, `vo.ate_rmse_m`, `vo.tracked_fraction`, ...).
    #[arg(long, default_value = "hold.drift_rms_m")]
    pub metric: String,
    /// External navigation: the VO under test, or ground truth.
    #[arg(long, value_enum, default_value = "vo")]
    pub nav: Nav,
}

pub fn run(args: &SweepArgs) -> Result<ExitCode> {
    let base = scenes::load_file(&args.scene).map_err(|e| anyhow::anyhow!("{e}"))?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("out/sweep").join(&base.name));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let runs = sweep::plan(&args.scene, &base, &args.params, args.seeds, &out)?;
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let (nav, nav_name) = args.nav.source();
    eprintln!(
        "sweep `{}`: {} runs ({} cells × {} seeds), {jobs} at a time, nav {nav_name}",
        base.name,
        runs.len(),
        runs.len() / args.seeds,
        args.seeds
    );

    let bars = Arc::new(MultiProgress::new());
    let total = crate::progress::batch_bar(&bars, "sweep", runs.len());
    let cancel = crate::progress::interrupt_flag();
    let b1 = Arc::clone(&bars);
    let b2 = Arc::clone(&bars);
    let t2 = total.clone();
    let opts = SuiteOptions {
        nav,
        jobs,
        seeds: 1, // the grid's runs carry their own seeds
        run_seeds: Some(runs.iter().map(|r| r.seed).collect()),
        out: out.clone(),
        cancel: Some(Arc::clone(&cancel)),
        progress: Some(Box::new(move |name, duration| {
            let (bar, cb) = crate::progress::flight_bar(&b1, name, duration);
            let finish: Box<dyn FnOnce() + Send> = Box::new(move || bar.finish_and_clear());
            (cb, finish)
        })),
        on_done: Some(Box::new(move |r| {
            t2.inc(1);
            let line = format!(
                "{:>28}: {}",
                r.scene,
                if r.passed { "PASS" } else { "FAIL" }
            );
            if b2.is_hidden() {
                eprintln!("{line}");
            } else {
                let _ = b2.println(line);
            }
        })),
    };
    let loaded: Vec<_> = runs
        .iter()
        .map(|r| (r.file.clone(), Ok(r.scene.clone())))
        .collect();
    let results = suite::fly_loaded(&loaded, &opts)?;
    total.finish_and_clear();
    let interrupted = cancel.load(std::sync::atomic::Ordering::Relaxed);

    // Pair each run with its result (an interrupted sweep has fewer results than runs).
    let by_name: HashMap<&str, &SceneResult> =
        results.iter().map(|r| (r.scene.as_str(), r)).collect();
    let pairs: Vec<_> = runs
        .iter()
        .filter_map(|run| by_name.get(run.scene.name.as_str()).map(|r| (run, *r)))
        .collect();
    if !pairs.is_empty()
        && pairs
            .iter()
            .all(|(_, r)| !has_key(&r.metrics, &args.metric))
    {
        bail!(
            "no run's metrics.json has `{}`; its numbers are: {}\n\
             (the runs' outputs are in {})",
            args.metric,
            numeric_keys(&pairs[0].1.metrics).join(", "),
            out.display()
        );
    }
    let results = SweepResults {
        scene: base.name.clone(),
        file: args.scene.clone(),
        metric: args.metric.clone(),
        nav: nav_name.into(),
        build: suite::build_profile().into(),
        seeds: (0..args.seeds as u64).map(|k| base.seed + k).collect(),
        axes: args
            .params
            .iter()
            .map(|p| Axis {
                key: p.key.to_string(),
                values: p.values.iter().map(sweep::label).collect(),
            })
            .collect(),
        cells: sweep::cells(&pairs, &args.metric),
        interrupted,
    };
    let json = out.join("sweep.json");
    let csv = out.join("sweep.csv");
    let png = out.join("heatmap.png");
    std::fs::write(&json, serde_json::to_string_pretty(&results)? + "\n")
        .with_context(|| format!("writing {}", json.display()))?;
    std::fs::write(&csv, sweep::csv(&results, &pairs))
        .with_context(|| format!("writing {}", csv.display()))?;
    sweep::chart::draw(&results, &png)?;
    print!("{}", results.table());
    println!(
        "heat map: {}  table: {}  results: {}  runs: {}/<run>/",
        png.display(),
        csv.display(),
        json.display(),
        out.display()
    );
    if interrupted {
        eprintln!("interrupted: {} of {} runs flown", pairs.len(), runs.len());
        return Ok(ExitCode::FAILURE);
    }
    Ok(ExitCode::SUCCESS)
}

/// Whether a dotted key is in a metrics tree (with any value, `null` included).
fn has_key(v: &serde_json::Value, key: &str) -> bool {
    key.split('.')
        .try_fold(v, |at, part| at.get(part))
        .is_some()
}

/// The dotted keys of every number in a metrics tree, for a message.
fn numeric_keys(v: &serde_json::Value) -> Vec<String> {
    fn walk(v: &serde_json::Value, at: &str, out: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, v) in m {
                    let key = if at.is_empty() {
                        k.clone()
                    } else {
                        format!("{at}.{k}")
                    };
                    walk(v, &key, out);
                }
            }
            serde_json::Value::Number(_) | serde_json::Value::Bool(_) => {
                out.push(at.to_owned());
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk(v, "", &mut out);
    out
}
