//! `vobench`: fly indoor scenes with visual odometry in the loop and measure how far the drone
//! really drifts. See the README for the workflow and DESIGN.md for the contract.

use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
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
    Render(cmd::render::RenderCommand),
    /// Run the VO on a recorded sequence (EuRoC, TUM RGB-D, KITTI, or a video) and score it.
    Vo(cmd::vo::VoCommand),
    /// Measure render, VO (beside the OpenCV peer), physics and closed-loop speed here.
    Bench(cmd::bench::BenchArgs),
    /// Check scene files: prints `ok` per file or every error with file, line and key.
    Check(cmd::check::CheckArgs),
    /// Write a commented scene to start a failure case from (a template or a shipped scene).
    New(cmd::new::NewArgs),
    /// Fly one scene over a grid of 1–2 parameters; table, CSV and a heat map of a metric.
    Sweep(cmd::sweep::SweepArgs),
}

/// Mesa's software Vulkan prints "XDG_RUNTIME_DIR is invalid or not set" on machines without a
/// login session (CI, containers). Give it a private runtime folder, as a session would.
fn ensure_runtime_dir() {
    use std::os::unix::fs::PermissionsExt;
    let ok = std::env::var_os("XDG_RUNTIME_DIR")
        .map(std::path::PathBuf::from)
        .and_then(|d| std::fs::metadata(d).ok())
        .is_some_and(|m| m.is_dir() && m.permissions().mode() & 0o077 == 0);
    if ok {
        return;
    }
    use std::os::unix::fs::MetadataExt;
    let uid = std::fs::metadata("/proc/self").map_or(0, |m| m.uid());
    let dir = std::env::temp_dir().join(format!("vobench-runtime-{uid}"));
    if std::fs::create_dir_all(&dir).is_ok()
        && std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).is_ok()
    {
        // SAFETY: called first thing in main, before any thread exists.
        unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
    }
}

fn main() -> ExitCode {
    ensure_runtime_dir();
    // `new --help` lists the shipped scenes, which are known only at run time.
    let matches = Cli::command()
        .mut_subcommand("new", |c| c.after_help(cmd::new::templates_help()))
        .get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    let result = match &cli.command {
        Command::Run(a) => cmd::run::run(a),
        Command::Suite(a) => cmd::suite::run(a),
        Command::Render(a) => cmd::render::run_command(a).map(|()| ExitCode::SUCCESS),
        Command::Vo(a) => cmd::vo::run(a).map(|()| ExitCode::SUCCESS),
        Command::Check(a) => cmd::check::run(a),
        Command::Bench(a) => cmd::bench::run(a).map(|()| ExitCode::SUCCESS),
        Command::Sweep(a) => cmd::sweep::run(a),
        Command::New(a) => cmd::new::run(a).map(|()| ExitCode::SUCCESS),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
