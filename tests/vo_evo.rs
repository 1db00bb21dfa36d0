//! Our ATE and RPE agree with evo's `evo_ape` / `evo_rpe` (from the project venv) within 1 mm
//! on the same TUM files: the VO's own KITTI-snippet output against its ground truth.

use std::path::{Path, PathBuf};
use std::process::Command;

use vobench::cmd::vo::{VoArgs, evaluate};

fn evo_tool(name: &str) -> PathBuf {
    let p = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/.venv/bin")).join(name);
    assert!(
        p.is_file(),
        "{} missing: run ci/setup.sh to create the venv with evo",
        p.display()
    );
    p
}

/// Runs an evo command and returns the `rmse` statistic it prints.
fn evo_rmse(tool: &str, args: &[&str], dir: &Path) -> f64 {
    let out = Command::new(evo_tool(tool))
        .args(args)
        .current_dir(dir)
        .env("MPLBACKEND", "Agg")
        .output()
        .unwrap_or_else(|e| panic!("cannot run {tool}: {e}"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{tool} {args:?} failed: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
        .lines()
        .find_map(|l| {
            l.trim()
                .strip_prefix("rmse")
                .map(|v| v.trim().parse::<f64>().unwrap())
        })
        .unwrap_or_else(|| panic!("no rmse in {tool} output: {stdout}"))
}

#[test]
fn ate_and_rpe_agree_with_evo_within_a_millimetre() {
    let seq = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/data/kitti-snippet"
    ));
    assert!(
        seq.join("image_0").is_dir(),
        "the KITTI snippet is missing: expected {}",
        seq.display()
    );
    let out = tempfile::tempdir().unwrap();
    let run = evaluate(&VoArgs {
        sequence: seq,
        groundtruth: None,
        out: out.path().to_path_buf(),
        seed: None,
        max_frames: None,
        frontend: Default::default(),
        imu: false,
        rangefinder: false,
        calib: None,
    })
    .unwrap();
    let vo = &run.metrics["vo"];
    let ours = |k: &str| vo[k].as_f64().unwrap_or_else(|| panic!("vo.{k} missing"));
    let d = out.path();
    let ape_se3 = evo_rmse("evo_ape", &["tum", "gt.tum", "vo.tum", "-a"], d);
    let ape_sim3 = evo_rmse("evo_ape", &["tum", "gt.tum", "vo.tum", "-as"], d);
    let rpe = evo_rmse(
        "evo_rpe",
        &[
            "tum",
            "gt.tum",
            "vo.tum",
            "-as",
            "--delta",
            "1",
            "--delta_unit",
            "m",
            "--pairs_from_reference",
        ],
        d,
    );
    for (name, evo, us) in [
        ("ATE SE(3)", ape_se3, ours("ate_rmse_m")),
        ("ATE Sim(3)", ape_sim3, ours("ate_sim3_rmse_m")),
        ("RPE (1 m, Sim(3))", rpe, ours("rpe_m_per_m")),
    ] {
        assert!((evo - us).abs() < 1e-3, "{name}: evo {evo} vs ours {us}");
    }
}
