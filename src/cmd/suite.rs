//! `vobench suite`: fly many scenes in parallel, print one table, write the Markdown report,
//! JUnit XML and `suite.json`, and compare against the drift baseline. Exits non-zero on a
//! scene failing its pass criteria (unless the baseline knows it fails), on any regression,
//! or when interrupted.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use indicatif::MultiProgress;

use super::run::Nav;
use crate::suite::baseline::Baseline;
use crate::suite::{self, SuiteOptions, SuiteResults, report};

/// The committed baseline CI compares against.
pub const DEFAULT_BASELINE: &str = "ci/drift-baseline.json";

#[derive(clap::Args)]
pub struct SuiteArgs {
    /// Scene files or folders of them [default: scenes/].
    pub scenes: Vec<PathBuf>,
    /// The drift baseline to compare against (and to rewrite with --update-baseline).
    #[arg(long, default_value = DEFAULT_BASELINE)]
    pub baseline: PathBuf,
    /// Accept this run's figures as the new baseline for the scenes flown.
    #[arg(long)]
    pub update_baseline: bool,
    /// Scenes flown at once [default: the number of cores].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Fly each scene at N seeds: its own, then the next N−1. A scene passes when most of its
    /// seeds do, and every metric is the median over the seeds, so one chaotic run (a
    /// rounding change can flip a marginal scene) cannot move the baseline gate. The
    /// baseline must have been taken with the same N [default: the baseline's N, else 1].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=100), value_name = "N")]
    pub seeds: Option<u32>,
    /// Fly only shard I of N (every N-th scene of the sorted list, from the I-th), for a CI
    /// matrix; merge the shards' suite.json files afterwards with --merge.
    #[arg(long, value_parser = suite::parse_shard, value_name = "I/N")]
    pub shard: Option<(usize, usize)>,
    /// Output folder: one folder per scene, plus suite.json, report.md and junit.xml.
    #[arg(long, default_value = "out/suite")]
    pub out: PathBuf,
    /// Markdown report [default: OUT/report.md].
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// JUnit XML [default: OUT/junit.xml].
    #[arg(long)]
    pub junit: Option<PathBuf>,
    /// External navigation for every scene: the VO under test, or ground truth.
    #[arg(long, value_enum, default_value = "vo")]
    pub nav: Nav,
    /// Fly nothing: merge these shards' suite.json files into one report and comparison.
    #[arg(long, num_args = 1.., value_name = "SUITE.json", conflicts_with_all = ["scenes", "shard"])]
    pub merge: Vec<PathBuf>,
}

pub fn run(args: &SuiteArgs) -> Result<ExitCode> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    // Read the baseline first: a mismatch should stop the suite before it flies for minutes.
    let baseline = if args.baseline.exists() {
        Some(Baseline::read(&args.baseline)?)
    } else if args.update_baseline || args.baseline == Path::new(DEFAULT_BASELINE) {
        None
    } else {
        bail!("{}: no such baseline file", args.baseline.display());
    };
    // Unless told otherwise, fly as many seeds as the baseline's medians are over.
    let seeds = args
        .seeds
        .map_or_else(|| baseline.as_ref().map_or(1, |b| b.seeds), |n| n as usize);
    if let Some(b) = &baseline
        && args.merge.is_empty()
        && !args.update_baseline
    {
        b.admits(args.nav.source().1, seeds)
            .with_context(|| args.baseline.display().to_string())?;
    }
    let results = if args.merge.is_empty() {
        fly(args, seeds)?
    } else {
        SuiteResults::merge(
            args.merge
                .iter()
                .map(|p| SuiteResults::read(p))
                .collect::<Result<_>>()?,
        )?
    };
    std::fs::write(
        args.out.join("suite.json"),
        serde_json::to_string_pretty(&results)? + "\n",
    )?;

    let findings = match &baseline {
        // Retaking a baseline over another number of seeds: nothing comparable to report.
        Some(b) if args.update_baseline && b.seeds != results.seeds => Vec::new(),
        Some(b) => b.compare(&results)?,
        None if args.update_baseline => Vec::new(),
        None => {
            eprintln!(
                "note: no baseline at {}: nothing compared (write one with --update-baseline)",
                args.baseline.display()
            );
            Vec::new()
        }
    };

    print!("{}", report::table(&results, &findings));
    let report_path = args
        .report
        .clone()
        .unwrap_or_else(|| args.out.join("report.md"));
    let junit_path = args
        .junit
        .clone()
        .unwrap_or_else(|| args.out.join("junit.xml"));
    std::fs::write(
        &report_path,
        report::markdown(&results, &findings, &report_path),
    )
    .with_context(|| format!("writing {}", report_path.display()))?;
    std::fs::write(&junit_path, report::junit(&results, &findings))
        .with_context(|| format!("writing {}", junit_path.display()))?;
    println!(
        "report: {}  junit: {}  results: {}",
        report_path.display(),
        junit_path.display(),
        args.out.join("suite.json").display()
    );

    if results.interrupted {
        eprintln!("interrupted: the baseline was left as it was");
        return Ok(ExitCode::FAILURE);
    }
    if args.update_baseline {
        let mut b = baseline.unwrap_or_else(|| Baseline::empty(&results.nav, &results.build));
        b.update(&results);
        b.write(&args.baseline)?;
        let unloaded = results
            .scenes
            .iter()
            .filter(|r| r.metrics.is_null())
            .count();
        println!(
            "baseline {} updated for {} scenes",
            args.baseline.display(),
            results.scenes.len() - unloaded
        );
        if unloaded > 0 {
            eprintln!("error: {unloaded} scenes did not load, so they have no baseline");
            return Ok(ExitCode::FAILURE);
        }
        return Ok(ExitCode::SUCCESS);
    }
    Ok(if report::Verdict::of(&results, &findings).ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn fly(args: &SuiteArgs, seeds: usize) -> Result<SuiteResults> {
    let paths = if args.scenes.is_empty() {
        vec![PathBuf::from("scenes")]
    } else {
        args.scenes.clone()
    };
    let mut files = suite::collect_scene_files(&paths)?;
    if let Some(s) = args.shard {
        files = suite::shard_of(&files, s);
    }
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let (nav, nav_name) = args.nav.source();
    eprintln!(
        "suite: {} scenes{}, {jobs} at a time, nav {nav_name}{}",
        files.len(),
        if seeds > 1 {
            format!(" × {seeds} seeds")
        } else {
            String::new()
        },
        args.shard
            .map_or(String::new(), |(i, n)| format!(", shard {i}/{n}"))
    );
    let bars = Arc::new(MultiProgress::new());
    let cancel = crate::progress::interrupt_flag();
    let b1 = Arc::clone(&bars);
    let b2 = Arc::clone(&bars);
    let opts = SuiteOptions {
        run_seeds: None,
        nav,
        jobs,
        seeds,
        out: args.out.clone(),
        cancel: Some(Arc::clone(&cancel)),
        progress: Some(Box::new(move |name, duration| {
            let (bar, cb) = crate::progress::flight_bar(&b1, name, duration);
            let finish: Box<dyn FnOnce() + Send> = Box::new(move || bar.finish_and_clear());
            (cb, finish)
        })),
        on_done: Some(Box::new(move |r| {
            let seed = match (seeds, r.seeds.first()) {
                (2.., Some(s)) => format!(" seed {}", s.seed),
                _ => String::new(),
            };
            let line = format!(
                "{:>16}{seed}: {}{}",
                r.scene,
                if r.passed { "PASS" } else { "FAIL" },
                r.metric("timing.wall_s")
                    .map_or(String::new(), |w| format!(" ({w:.0} s)"))
            );
            if b2.is_hidden() {
                eprintln!("{line}");
            } else {
                let _ = b2.println(line);
            }
        })),
    };
    let scenes = suite::fly_all(&files, &opts)?;
    Ok(SuiteResults {
        nav: nav_name.into(),
        build: suite::build_profile().into(),
        shard: args.shard.map(|(i, n)| format!("{i}/{n}")),
        interrupted: cancel.load(std::sync::atomic::Ordering::Relaxed),
        seeds,
        scenes,
    })
}
