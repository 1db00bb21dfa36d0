//! `vobench run`: fly one scene.
//!
//! The closed loop (render → VO → bridge → flight controller → physics) is assembled here as
//! its parts land; until then the command checks the scene, builds its world and says plainly
//! which stages are not there yet.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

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
    /// Record the run to a Rerun file.
    #[arg(long)]
    pub rerun: Option<PathBuf>,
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

pub fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let scene = scenes::load_file(&args.scene)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("loading {}", args.scene.display()))?;
    let world = sim::world::World::from_scenario(&scene);
    println!(
        "scene `{}`: {} solids, {} materials, {} lights, {} mission steps, {} faults, {:.0} s",
        scene.name,
        world.solids.len(),
        world.materials.len(),
        world.lights.len(),
        scene.mission.len(),
        scene.faults.len(),
        scene.duration
    );
    anyhow::bail!(
        "the closed loop is not assembled yet: the scene loads and its world builds, but \
         rendering, VO, physics and the flight controller are not yet joined into `vobench run`"
    )
}
