//! `vobench check`: load scene files strictly and report every problem, or print the JSON
//! Schema of the format for editors.

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct CheckArgs {
    /// Scene files to check.
    #[arg(required_unless_present = "schema")]
    pub files: Vec<PathBuf>,
    /// Print the JSON Schema of the scenario format (for editor completion) and exit.
    #[arg(long)]
    pub schema: bool,
}

pub fn run(args: &CheckArgs) -> anyhow::Result<ExitCode> {
    if args.schema {
        println!("{}", scenes::schema_json());
        return Ok(ExitCode::SUCCESS);
    }
    let mut failed = 0;
    for f in &args.files {
        if !scenes::is_scene_file(f) && f.file_name().is_some_and(|n| n == "Cargo.toml") {
            println!("{}: skipped (a Cargo manifest, not a scene)", f.display());
            continue;
        }
        match scenes::load_file(f) {
            Ok(_) => println!("{}: ok", f.display()),
            Err(errors) => {
                failed += 1;
                println!("{errors}");
            }
        }
    }
    if failed > 0 {
        eprintln!("{failed} of {} scene files have errors", args.files.len());
        return Ok(ExitCode::FAILURE);
    }
    Ok(ExitCode::SUCCESS)
}
