//! `vobench run`: fly one scene in the closed loop and write `metrics.json`, the trajectories
//! (`gt.tum`, `vo.tum`, `ekf.tum`), `plot.png` and `run.log` into the output folder (see
//! [`outcome`]). The exit status is the scene's verdict; a run that fails part-way, or is
//! stopped with Ctrl-C, still writes what it measured.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};

use crate::closed_loop::{self, LoopOptions, NavSource};
use crate::outcome;

#[derive(clap::Args)]
pub struct RunArgs {
    /// The scene file to fly.
    pub scene: PathBuf,
    /// Which flight controller flies: the stand-in, or ArduPilot SITL (`--sitl`).
    #[arg(long, value_enum, default_value = "standin")]
    pub autopilot: Autopilot,
    /// Path to ArduPilot's `arducopter` binary (or set ARDUPILOT_SITL).
    #[arg(long, env = "ARDUPILOT_SITL")]
    pub sitl: Option<PathBuf>,
    /// External navigation source: the VO under test, or ground truth (a perfect VO).
    #[arg(long, value_enum, default_value = "vo")]
    pub nav: Nav,
    /// Override the scene's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override the scene's duration, s.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Output folder (default: out/<scene name>/).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write what the VO flew on (frames, IMU, rangefinder, the camera's true poses) as a
    /// EuRoC sequence in DIR: `vobench vo DIR --imu --rangefinder` replays it with the flight's
    /// VO settings and seed, open loop, so a VO change can be compared on the very flight that
    /// went wrong. Lossless frames take room: ~170 KB each, ~5 MB per sim second at 30 fps
    /// (office_tour: 267 MB).
    #[arg(long, value_name = "DIR")]
    pub record_sequence: Option<PathBuf>,
    #[command(flatten)]
    pub rerun: crate::rerun_log::RerunArgs,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Autopilot {
    Standin,
    Ardupilot,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Nav {
    Vo,
    Truth,
}

impl Nav {
    /// The loop's nav source, and the name `metrics.json` and the reports give it.
    pub fn source(self) -> (NavSource, &'static str) {
        match self {
            Nav::Vo => (NavSource::Vo, "vo"),
            Nav::Truth => (NavSource::Truth, "truth"),
        }
    }
}

pub fn run(args: &RunArgs) -> Result<ExitCode> {
    let scene = scenes::load_file(&args.scene)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("loading {}", args.scene.display()))?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("out").join(&scene.name));
    let autopilot = match args.autopilot {
        Autopilot::Standin => closed_loop::Autopilot::Standin,
        Autopilot::Ardupilot => closed_loop::Autopilot::ArduPilot {
            binary: args.sitl.clone().ok_or_else(|| {
                anyhow::anyhow!(
                    "--autopilot ardupilot needs the path of ArduPilot's `arducopter` SITL binary: --sitl PATH or ARDUPILOT_SITL=PATH"
                )
            })?,
            workdir: out.join("sitl"),
        },
    };
    let mut opts = LoopOptions::new(
        args.nav.source().0,
        args.seed.unwrap_or(scene.seed),
        args.duration.unwrap_or(scene.duration),
    );
    opts.autopilot = autopilot;
    if args.record_sequence.is_some() && args.nav == Nav::Truth {
        anyhow::bail!(
            "--record-sequence records what the VO flew on; with --nav truth no camera or VO \
             flies (use --nav vo, the default)"
        );
    }
    opts.record_sequence = args.record_sequence.clone();
    eprintln!(
        "flying `{}` for {:.0} s of sim time with {}, nav {} …",
        scene.name,
        opts.duration,
        match args.autopilot {
            Autopilot::Standin => "the stand-in flight controller",
            Autopilot::Ardupilot => "ArduPilot SITL",
        },
        match args.nav {
            Nav::Vo => "vo (the VO under test)",
            Nav::Truth => "truth (a perfect VO)",
        }
    );
    let bars = indicatif::MultiProgress::new();
    let (bar, progress) = crate::progress::flight_bar(&bars, &scene.name, opts.duration);
    opts.progress = Some(progress);
    opts.cancel = Some(crate::progress::interrupt_flag());
    opts.rerun = crate::rerun_log::Recorder::for_scene(&args.rerun, &scene)?;
    let outcome = outcome::fly_and_report(&scene, &opts, &out)?;
    bar.finish_and_clear();
    if let Some(r) = &opts.rerun {
        r.finish()?;
        println!("recording in {}", args.rerun.target());
    }
    println!("{}", outcome.summary);
    for f in &outcome.failures {
        println!("  failed: {f}");
    }
    println!(
        "outputs in {}/ (metrics.json, gt.tum, vo.tum, ekf.tum, vo.csv, plot.png, run.log)",
        out.display()
    );
    Ok(if outcome.passed {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
