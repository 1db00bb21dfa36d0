//! `vobench render` writes a EuRoC sequence any VO tool can read, and a single PNG.

use std::path::PathBuf;

use vobench::cmd::render::{RenderArgs, run};

fn office() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scenes/office_hover.toml")
}

#[test]
fn a_sequence_is_written_in_the_euroc_layout() {
    let dir = tempfile::tempdir().unwrap();
    let args = RenderArgs {
        scene: office(),
        out: dir.path().to_path_buf(),
        frames: Some(5),
        at: None,
        start: 2.0,
        quiet: true,
    };
    run(&args).unwrap();
    let mav = dir.path().join("mav0");
    let mut pngs: Vec<_> = std::fs::read_dir(mav.join("cam0/data"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    pngs.sort();
    assert_eq!(pngs.len(), 5);
    // Named by sim time in ns: 2 s, then every 1/30 s.
    assert_eq!(pngs[0], "2000000000.png");
    let img = image::open(mav.join("cam0/data").join(&pngs[0])).unwrap();
    assert_eq!((img.width(), img.height()), (640, 480));
    assert!(img.as_luma8().is_some(), "frames are 8-bit gray");

    let yaml = std::fs::read_to_string(mav.join("cam0/sensor.yaml")).unwrap();
    for key in [
        "T_BS:",
        "intrinsics: [320, 320, 320, 240]",
        "resolution: [640, 480]",
        "distortion_model: radial-tangential",
        "rate_hz: 30",
    ] {
        assert!(yaml.contains(key), "sensor.yaml lacks `{key}`:\n{yaml}");
    }
    let gt = std::fs::read_to_string(mav.join("state_groundtruth_estimate0/data.csv")).unwrap();
    let rows: Vec<&str> = gt.lines().skip(1).collect();
    assert_eq!(rows.len(), 5);
    let first: Vec<f64> = rows[0].split(',').map(|v| v.parse().unwrap()).collect();
    assert_eq!(first.len(), 17);
    assert_eq!(first[0], 2e9);
    // Forward camera 8 cm ahead of the body at the origin, climbing during take-off.
    assert!(
        (first[1] - 0.08).abs() < 1e-6 && first[3] > 0.5,
        "{first:?}"
    );
    let csv = std::fs::read_to_string(mav.join("cam0/data.csv")).unwrap();
    assert_eq!(csv.lines().count(), 6);

    // The IMU at 200 Hz over the frames (2 s to 2.133 s), the body climbing: the
    // accelerometer reads about g up, the gyro about nothing.
    let imu = std::fs::read_to_string(mav.join("imu0/data.csv")).unwrap();
    let rows: Vec<Vec<f64>> = imu
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 27);
    assert_eq!(rows[0][0], 2e9);
    for r in &rows {
        assert!(
            (r[6] - 9.81).abs() < 1.5 && r[1..4].iter().all(|w| w.abs() < 0.05),
            "{r:?}"
        );
    }
    // The rangefinder, at its own rate, reads the body's height over the floor (the ground
    // truth's camera sits at the body's height), within its noise.
    let range = std::fs::read_to_string(mav.join("range0/data.csv")).unwrap();
    let ranges: Vec<Vec<f64>> = range
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert!(ranges.len() >= 2, "{range}");
    let height = |ns: f64| {
        let r = rows_at(&gt, ns);
        r[3]
    };
    for r in &ranges {
        assert!(
            (r[1] - height(r[0])).abs() < 0.05,
            "{r:?} against {}",
            height(r[0])
        );
    }
}

/// The ground-truth row (camera pose) at or just before `ns`.
fn rows_at(gt: &str, ns: f64) -> Vec<f64> {
    gt.lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|v| v.parse::<f64>().unwrap())
                .collect::<Vec<_>>()
        })
        .take_while(|r| r[0] <= ns + 1.0)
        .last()
        .expect("a ground-truth row at the reading's time")
}

#[test]
fn one_frame_at_a_time_is_a_png() {
    let dir = tempfile::tempdir().unwrap();
    let args = RenderArgs {
        scene: office(),
        out: dir.path().to_path_buf(),
        frames: None,
        at: Some(5.0),
        start: 0.0,
        quiet: true,
    };
    run(&args).unwrap();
    let f = dir.path().join("office_hover_5000000000ns.png");
    let img = image::open(&f).unwrap().into_luma8();
    let mean = img.iter().map(|&v| v as f64).sum::<f64>() / img.len() as f64;
    assert!(mean > 30.0, "lit office frame mean {mean}");
}

#[test]
fn neither_frames_nor_at_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let args = RenderArgs {
        scene: office(),
        out: dir.path().to_path_buf(),
        frames: None,
        at: None,
        start: 0.0,
        quiet: true,
    };
    let e = run(&args).unwrap_err().to_string();
    assert!(e.contains("--frames") && e.contains("--at"), "{e}");
}
