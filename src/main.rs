//! `vobench`: fly indoor scenes with visual odometry in the loop and measure how far the drone
//! really drifts. See the README for the workflow and DESIGN.md for the contract.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use vobench::cmd;

#[derive(Parser)]
#[command(
    name = "vobench",
    version,
    about = "Simulation-in-the-loop test bench for indoor drone visual odometry",
    long_about = "Simulation-in-the-loop test bench for indoor drone visual odometry.\n\n\
        A headless wgpu renderer draws the camera frames, MuJoCo flies the drone, the VO under \
        test estimates motion, and the flight controller (ArduPilot SITL or the stand-in) holds \
        position with it over MAVLink. The bench knows the truth, so it measures the drift.",
    after_help = "Start with: vobench check scenes/*.toml, then vobench run scenes/office_hover.toml"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fly a scene with VO in the loop and write metrics, trajectories and a plot.
    Run(cmd::run::RunArgs),
    /// Fly many scenes in parallel; table, Markdown report, JUnit XML, baseline comparison.
    Suite(cmd::suite::SuiteArgs),
    /// Render a scene's camera frames along its mission: one PNG or a EuRoC sequence.
    Render(cmd::render::RenderArgs),
    /// Run the VO on a recorded sequence (EuRoC, TUM RGB-D, KITTI, or a video) and score it.
    Vo(cmd::vo::VoArgs),
    /// Measure render, VO (beside the OpenCV peer), physics and closed-loop speed here.
    Bench(cmd::bench::BenchArgs),
    /// Check scene files: prints `ok` per file or every error with file, line and key.
    Check(cmd::check::CheckArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Run(a) => cmd::run::run(a),
        Command::Suite(a) => cmd::suite::run(a),
        Command::Render(a) => cmd::render::run(a).map(|()| ExitCode::SUCCESS),
        Command::Vo(a) => cmd::vo::run(a).map(|()| ExitCode::SUCCESS),
        Command::Check(a) => cmd::check::run(a),
        Command::Bench(a) => cmd::bench::run(a).map(|()| ExitCode::SUCCESS),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
