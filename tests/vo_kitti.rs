//! `vobench vo` on the 51 real KITTI frames of ../shared/data/kitti-snippet: reads the KITTI
//! layout, writes the four outputs, and stays within a measured Sim(3) ATE bound.

use std::path::PathBuf;

use vobench::cmd::vo::{VoArgs, evaluate};

pub fn kitti_dir() -> PathBuf {
    let d = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/data/kitti-snippet"
    ));
    assert!(
        d.join("image_0").is_dir() && d.join("poses.txt").is_file(),
        "the KITTI snippet is missing: expected {} with image_0/, calib.txt, times.txt, poses.txt \
         (see its README; it lives outside the repository because of its licence)",
        d.display()
    );
    d
}

#[test]
fn vo_on_kitti_snippet_writes_outputs_and_meets_the_sim3_ate_bound() {
    let out = tempfile::tempdir().unwrap();
    let args = VoArgs {
        sequence: kitti_dir(),
        groundtruth: None,
        out: out.path().to_path_buf(),
        seed: None,
        max_frames: None,
        frontend: Default::default(),
        imu: false,
        rangefinder: false,
        calib: None,
    };
    let run = evaluate(&args).unwrap();
    for f in ["vo.tum", "gt.tum", "metrics.json", "plot.png"] {
        assert!(out.path().join(f).is_file(), "{f} missing");
    }
    let text = std::fs::read_to_string(out.path().join("metrics.json")).unwrap();
    assert_eq!(
        text,
        serde_json::to_string_pretty(&run.metrics).unwrap() + "\n"
    );
    let m: serde_json::Value = serde_json::from_str(&text).unwrap();
    let vo = &m["vo"];
    for k in [
        "ate_rmse_m",
        "ate_sim3_rmse_m",
        "rpe_m_per_m",
        "drift_pct",
        "frames",
        "tracked_fraction",
        "resets",
    ] {
        assert!(
            vo[k].is_number(),
            "vo.{k} missing or not a number: {}",
            vo[k]
        );
    }
    for k in ["vo_ms_per_frame_mean", "vo_ms_per_frame_p99"] {
        assert!(m["timing"][k].is_number(), "timing.{k} missing");
    }
    assert_eq!(vo["frames"], 51);
    assert_eq!(vo["scale"], "unknown");
    assert_eq!(m["passed"], true);
    let ate = vo["ate_sim3_rmse_m"].as_f64().unwrap();
    let tracked = vo["tracked_fraction"].as_f64().unwrap();
    // Measured with seed 0 (400 features, as `vobench vo` configures a 1241×376 camera): 44 of
    // 51 frames tracked (the first frames wait for parallax: the car turns 2.5°/frame, so the
    // rotation-compensated parallax needed to initialise builds slowly), Sim(3) ATE 0.079 m over
    // the ~44 m driven while tracking, with the local bundle adjustment (0.30 m without it).
    // Bound: 0.12 m, 1.5× the measured error — tight enough to catch a broken bundle adjustment,
    // frontend or geometry (an untracked or scale-drifting run scores metres), loose enough for
    // float differences across machines.
    assert!(tracked >= 0.7, "tracked fraction {tracked}");
    assert!(ate < 0.12, "Sim(3) ATE {ate} m exceeds the 0.12 m bound");
    // Determinism: the same seed gives byte-identical trajectory and non-timing metrics.
    let out2 = tempfile::tempdir().unwrap();
    let run2 = evaluate(&VoArgs {
        out: out2.path().to_path_buf(),
        ..args
    })
    .unwrap();
    assert_eq!(
        std::fs::read(out.path().join("vo.tum")).unwrap(),
        std::fs::read(out2.path().join("vo.tum")).unwrap()
    );
    assert_eq!(run.metrics["vo"], run2.metrics["vo"]);
}

#[test]
fn vo_rejects_a_directory_that_is_no_sequence() {
    let d = tempfile::tempdir().unwrap();
    let args = VoArgs {
        sequence: d.path().to_path_buf(),
        groundtruth: None,
        out: d.path().join("out"),
        seed: None,
        max_frames: None,
        frontend: Default::default(),
        imu: false,
        rangefinder: false,
        calib: None,
    };
    let e = format!("{:#}", evaluate(&args).unwrap_err());
    assert!(
        e.contains("not a known sequence layout") && e.contains("KITTI"),
        "{e}"
    );
}

#[test]
fn vo_on_a_video_of_the_snippet_matches_the_image_directory() {
    let dir = kitti_dir();
    let tmp = tempfile::tempdir().unwrap();
    let video = tmp.path().join("snippet.mkv");
    // Lossless (FFV1) so that the decoded frames are the PNGs, bit for bit.
    let st = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-nostdin", "-framerate", "10", "-i"])
        .arg(dir.join("image_0/%06d.png"))
        .args(["-c:v", "ffv1", "-pix_fmt", "gray"])
        .arg(&video)
        .status()
        .expect(
            "ffmpeg (Debian package `ffmpeg`, installed by ci/setup.sh) is needed for this test",
        );
    assert!(st.success(), "ffmpeg could not encode the snippet");
    let base = VoArgs {
        sequence: video.clone(),
        groundtruth: Some(dir.join("poses.txt")),
        out: tmp.path().join("video"),
        seed: None,
        max_frames: None,
        frontend: Default::default(),
        imu: false,
        rangefinder: false,
        calib: None,
    };
    let e = format!("{:#}", evaluate(&base).unwrap_err());
    assert!(e.contains("--calib"), "{e}");
    let from_video = evaluate(&VoArgs {
        calib: Some(dir.join("calib.txt")),
        ..base.clone()
    })
    .unwrap();
    let from_dir = evaluate(&VoArgs {
        sequence: dir.clone(),
        groundtruth: None,
        out: tmp.path().join("dir"),
        ..base
    })
    .unwrap();
    assert_eq!(from_video.metrics["layout"], "video");
    assert_eq!(from_video.metrics["vo"], from_dir.metrics["vo"]);
}

#[test]
fn vo_frontend_flag_selects_the_frontend_and_metrics_say_which() {
    let dir = tempfile::tempdir().unwrap();
    for (flag, want) in [(None, "klt"), (Some("orb"), "orb"), (Some("klt"), "klt")] {
        let out = dir.path().join(want).join(flag.unwrap_or("default"));
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_vobench"));
        cmd.arg("vo").arg(kitti_dir()).arg("--out").arg(&out);
        cmd.args(["--max-frames", "8"]);
        if let Some(f) = flag {
            cmd.args(["--frontend", f]);
        }
        let o = cmd.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap())
                .unwrap();
        assert_eq!(m["vo_frontend"], want, "--frontend {flag:?}");
        assert_eq!(m["vo"]["frames"], 8);
    }
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_vobench"))
        .arg("vo")
        .arg(kitti_dir())
        .args(["--frontend", "sift"])
        .output()
        .unwrap();
    assert!(!o.status.success(), "an unknown frontend must be refused");
}
