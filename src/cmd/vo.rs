//! `vobench vo SEQUENCE_DIR [--groundtruth FILE] [--out DIR]`: runs the VO offline on a recorded
//! sequence (EuRoC, TUM RGB-D or KITTI odometry layout, detected automatically) and scores it
//! against ground truth: `vo.tum`, `gt.tum`, `metrics.json`, `plot.png` in `--out`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use serde_json::json;
use vo::{FrameInput, ImageView, ScaleStatus, Vo, VoConfig};

use crate::dataset;
use crate::traj::{self, Alignment, Trajectory};

#[derive(clap::Args, Debug, Clone)]
pub struct VoArgs {
    /// Sequence directory: EuRoC (`[mav0/]cam0/data/`), TUM RGB-D (`rgb.txt`) or KITTI odometry
    /// (`image_0/` + `calib.txt`); or a video file (decoded by `ffmpeg`, needs `--calib`).
    pub sequence: PathBuf,
    /// Camera of a video: KITTI `calib.txt` (`P0:`) or `fx fy cx cy [k1 k2 p1 p2 k3]`.
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Ground truth to score against instead of the sequence's own: TUM (8 columns) or KITTI
    /// poses (12 columns, timed by the sequence's frames).
    #[arg(long)]
    pub groundtruth: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out/vo")]
    pub out: PathBuf,
    /// Seed of the VO's RANSAC (default: the flight's, for a sequence `vobench run
    /// --record-sequence` wrote; else 0).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Process at most this many frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// The VO's feature frontend (default: the flight's, for a recorded flight; else klt).
    #[arg(long, value_enum)]
    pub frontend: Option<FrontendArg>,
    /// Give the VO the sequence's IMU (EuRoC `imu0/`, as `vobench render` writes it): the
    /// gyro aids tracking and the accelerometer gives the metric scale, so poses are claimed
    /// only in metres, once the scale is known.
    #[arg(long)]
    pub imu: bool,
    /// Give the VO the sequence's downward rangefinder (`range0/`, as `vobench render` writes
    /// it for scenes with one): its distance to the floor gives the metric scale, so poses
    /// are claimed only in metres, once the scale is known.
    #[arg(long)]
    pub rangefinder: bool,
}

/// `--frontend`: the VO's feature frontend (`vo::Frontend`, which knows no clap).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum FrontendArg {
    /// FAST corners tracked by pyramidal Lucas–Kanade.
    #[default]
    Klt,
    /// ORB: oriented FAST + rotated BRIEF, matched by Hamming distance.
    Orb,
}

impl From<FrontendArg> for vo::Frontend {
    fn from(f: FrontendArg) -> Self {
        match f {
            FrontendArg::Klt => vo::Frontend::Klt,
            FrontendArg::Orb => vo::Frontend::Orb,
        }
    }
}

/// `vobench vo` on the command line: the run, and where to record it for Rerun.
#[derive(clap::Args, Debug, Clone)]
pub struct VoCommand {
    #[command(flatten)]
    pub args: VoArgs,
    #[command(flatten)]
    pub rerun: crate::rerun_log::RerunArgs,
}

/// What one offline run produced (also written to `metrics.json`).
#[derive(Clone, Debug)]
pub struct VoRun {
    pub estimate: Trajectory,
    pub groundtruth: Option<Trajectory>,
    pub metrics: serde_json::Value,
}

pub fn run(cmd: &VoCommand) -> Result<()> {
    let args = &cmd.args;
    let rec = crate::rerun_log::Recorder::open(
        &cmd.rerun,
        &format!("vo {}", args.sequence.display()),
        &format!("{}/camera", crate::rerun_log::VO),
    )?;
    let r = evaluate_recorded(args, rec.as_ref())?;
    if let Some(rec) = &rec {
        rec.finish()?;
        println!("recording in {}", cmd.rerun.target());
    }
    let m = &r.metrics["vo"];
    println!(
        "vo: {} frames, tracked {:.0} %, resets {}, ATE {} m (Sim(3) {} m), drift {} %, {:.2} ms/frame -> {}",
        m["frames"],
        m["tracked_fraction"].as_f64().unwrap_or(0.0) * 100.0,
        m["resets"],
        fmt(&m["ate_rmse_m"]),
        fmt(&m["ate_sim3_rmse_m"]),
        fmt(&m["drift_pct"]),
        r.metrics["timing"]["vo_ms_per_frame_mean"]
            .as_f64()
            .unwrap_or(f64::NAN),
        args.out.display()
    );
    Ok(())
}

/// The VO settings a recorded flight left beside its sequence (`vo.toml`), if any.
fn replay_settings(dir: &Path) -> Result<Option<crate::closed_loop::ReplaySettings>> {
    let file = dir.join(crate::closed_loop::REPLAY_SETTINGS);
    if !file.is_file() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(&file).with_context(|| format!("reading {}", file.display()))?;
    toml::from_str(&text)
        .map(Some)
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))
}

fn fmt(v: &serde_json::Value) -> String {
    v.as_f64()
        .map(|x| format!("{x:.3}"))
        .unwrap_or_else(|| "n/a".into())
}

/// Runs the VO on the sequence and writes the outputs; returns them.
pub fn evaluate(args: &VoArgs) -> Result<VoRun> {
    evaluate_recorded(args, None)
}

/// [`evaluate`], recording each frame, the VO's answer and the trajectories to `rec`.
pub fn evaluate_recorded(args: &VoArgs, rec: Option<&crate::rerun_log::Recorder>) -> Result<VoRun> {
    enum Source {
        Dir(Box<dataset::Sequence>),
        Video(dataset::video::VideoFrames),
    }
    let (mut source, camera, body_from_camera, layout) = if args.sequence.is_file() {
        let calib = args.calib.as_ref().with_context(|| {
            format!(
                "{} is a video: pass --calib FILE with its camera",
                args.sequence.display()
            )
        })?;
        let v = dataset::video::VideoFrames::open(&args.sequence)?;
        let cam = dataset::video::read_calib(calib, v.width, v.height)?;
        (
            Source::Video(v),
            cam,
            nalgebra::Isometry3::identity(),
            "video",
        )
    } else {
        let seq = dataset::open(&args.sequence)?;
        let (c, b, l) = (seq.camera, seq.body_from_camera, seq.layout.name());
        (Source::Dir(Box::new(seq)), c, b, l)
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let imu: Vec<vo::ImuSample> = match (&source, args.imu) {
        (Source::Dir(seq), true) if !seq.imu.is_empty() => seq.imu.clone(),
        (_, true) => bail!(
            "--imu: {} has no IMU (EuRoC's mav0/imu0/data.csv)",
            args.sequence.display()
        ),
        (_, false) => Vec::new(),
    };
    let range: Vec<vo::RangeReading> = match (&source, args.rangefinder) {
        (Source::Dir(seq), true) if !seq.range.is_empty() => seq.range.clone(),
        (_, true) => bail!(
            "--rangefinder: {} has no rangefinder readings (mav0/range0/data.csv, which \
             `vobench render` writes for a scene with a [rangefinder])",
            args.sequence.display()
        ),
        (_, false) => Vec::new(),
    };
    let (mut imu_at, mut range_at) = (0usize, 0usize);
    let mut cfg = VoConfig::new(camera);
    cfg.require_metric_scale = args.imu || args.rangefinder;
    cfg.body_from_camera = body_from_camera;
    let flight = replay_settings(&args.sequence)?;
    if let Some(f) = &flight {
        // A recorded flight: the VO it flew with, so the replay repeats its estimates.
        crate::closed_loop::apply_vo_settings(&mut cfg, &f.vo);
        eprintln!(
            "vo: the flight's VO settings and seed ({}) from {}",
            f.seed,
            args.sequence
                .join(crate::closed_loop::REPLAY_SETTINGS)
                .display()
        );
    } else {
        // Keep about one feature per 1000 px² and 200–400 features in all.
        let area = (camera.width * camera.height) as f64;
        cfg.max_features = ((area / 1000.0) as usize).clamp(200, 400);
        cfg.cell_size = ((area / cfg.max_features as f64).sqrt() * 0.9) as usize;
    }
    let seed = args.seed.or(flight.as_ref().map(|f| f.seed)).unwrap_or(0);
    cfg.seed = seed;
    if let Some(f) = args.frontend {
        cfg.frontend = f.into();
    }
    let mut vo = Vo::new(cfg).context("VO configuration")?;
    let mut frame_log = rec
        .map(|r| {
            crate::rerun_log::FrameLog::new(
                r,
                crate::rerun_log::VO,
                &crate::rerun_log::frame::CameraInfo {
                    width: camera.width as u32,
                    height: camera.height as u32,
                    focal: [camera.fx, camera.fy],
                    principal: [camera.cx, camera.cy],
                    body_from_camera,
                },
            )
        })
        .transpose()?;

    let max = args.max_frames.unwrap_or(usize::MAX);
    let mut est = Trajectory::default();
    let mut ms = Vec::new();
    let mut stamps = Vec::new();
    let (mut tracked, mut resets, mut metric) = (0usize, 0u32, false);
    let mut buf: Vec<u8> = Vec::new();
    let mut n = 0usize;
    while n < max {
        let (t_us, what) = match &mut source {
            Source::Dir(seq) => {
                let Some(f) = seq.frames.get(n) else { break };
                let img = dataset::load_gray(&f.path)?;
                if (img.width() as usize, img.height() as usize) != (camera.width, camera.height) {
                    bail!(
                        "{} is {}x{}, but the sequence's camera is {}x{}",
                        f.path.display(),
                        img.width(),
                        img.height(),
                        camera.width,
                        camera.height
                    );
                }
                buf = img.into_raw();
                (f.t_us, f.path.display().to_string())
            }
            Source::Video(v) => {
                if !v.next_frame(&mut buf)? {
                    break;
                }
                (
                    (n as f64 / v.fps * 1e6).round() as u64,
                    format!("frame {n} of {}", args.sequence.display()),
                )
            }
        };
        let view = ImageView::new(&buf, camera.width, camera.height, camera.width)?;
        // The IMU samples up to this frame's capture, not yet given.
        let from = imu_at;
        while imu_at < imu.len() && imu[imu_at].t_us <= t_us {
            imu_at += 1;
        }
        // The rangefinder's latest reading by this frame's capture (the VO takes it only if
        // it is newer than the previous frame's).
        while range_at < range.len() && range[range_at].t_us <= t_us {
            range_at += 1;
        }
        let t0 = Instant::now();
        let e = vo
            .process(&FrameInput {
                t_us,
                image: view,
                range: range_at.checked_sub(1).map(|i| range[i]),
                imu: &imu[from..imu_at],
            })
            .with_context(|| format!("VO failed on {what}"))?;
        ms.push(t0.elapsed().as_secs_f64() * 1e3);
        if let Some(log) = frame_log.as_mut() {
            log.image(t_us, &buf)?;
            log.estimate(&e, None, *ms.last().unwrap())?;
        }
        stamps.push(t_us as f64 * 1e-6);
        resets = e.reset_counter;
        metric = matches!(e.scale, ScaleStatus::Metric { .. });
        // Only poses the VO claims (quality > 0) go into the trajectory, as evo expects.
        if e.quality > 0 {
            tracked += 1;
            est.push(t_us as f64 * 1e-6, e.pose);
        }
        n += 1;
    }
    let gt = match (&args.groundtruth, &source) {
        (Some(p), _) => Some(dataset::read_groundtruth(p, &stamps)?),
        (None, Source::Dir(seq)) => seq.groundtruth.clone(),
        (None, Source::Video(_)) => None,
    };
    est.write_tum(&args.out.join("vo.tum"))?;
    if let Some(g) = &gt {
        g.write_tum(&args.out.join("gt.tum"))?;
    }

    let mut failures: Vec<String> = Vec::new();
    let mut vo_m = json!({
        "frames": n,
        "tracked_fraction": if n > 0 { tracked as f64 / n as f64 } else { 0.0 },
        "resets": resets,
        "scale": if metric { "metric" } else { "unknown" },
        "ate_rmse_m": null, "ate_sim3_rmse_m": null, "rpe_m_per_m": null, "drift_pct": null,
        "sim3_scale": null,
    });
    let mut plot_data = None;
    match &gt {
        None => failures
            .push("no ground truth: pass --groundtruth or use a sequence that has one".into()),
        Some(g) => match score(g, &est, metric) {
            Ok(s) => {
                vo_m["ate_rmse_m"] = json!(s.ate_se3);
                vo_m["ate_sim3_rmse_m"] = json!(s.ate_sim3);
                vo_m["rpe_m_per_m"] = json!(s.rpe);
                vo_m["drift_pct"] = json!(s.drift);
                vo_m["sim3_scale"] = json!(s.scale);
                vo_m["matched_poses"] = json!(s.matched);
                plot_data = Some((g.positions(), s.aligned));
            }
            Err(e) => failures.push(format!("cannot score the estimate: {e:#}")),
        },
    }
    let mut sorted = ms.clone();
    sorted.sort_by(f64::total_cmp);
    let mean = if ms.is_empty() {
        0.0
    } else {
        ms.iter().sum::<f64>() / ms.len() as f64
    };
    let p99 = sorted
        .get(((sorted.len() as f64 * 0.99).ceil() as usize).saturating_sub(1))
        .copied()
        .unwrap_or(0.0);
    let metrics = json!({
        "sequence": args.sequence.display().to_string(),
        "layout": layout,
        "seed": seed,
        "vo_frontend": vo.config().frontend.name(),
        "passed": failures.is_empty(),
        "failures": failures,
        "vo": vo_m,
        "timing": { "vo_ms_per_frame_mean": mean, "vo_ms_per_frame_p99": p99 },
    });
    std::fs::write(
        args.out.join("metrics.json"),
        serde_json::to_string_pretty(&metrics)? + "\n",
    )
    .with_context(|| format!("cannot write {}", args.out.join("metrics.json").display()))?;
    if let Some(r) = rec {
        crate::rerun_log::offline::log_trajectories(r, &est, plot_data.as_ref())?;
    }
    if let Some((g, e)) = &plot_data {
        // KITTI's world is its first camera frame (y down): top-down is x–z; EuRoC, TUM and the
        // bench are z-up worlds: x–y.
        let axes = if layout == "kitti" { (0, 2) } else { (0, 1) };
        plot_top_down(&args.out.join("plot.png"), g, e, axes)?;
    }
    Ok(VoRun {
        estimate: est,
        groundtruth: gt,
        metrics,
    })
}

/// An estimate scored against ground truth (associated by time stamp within 10 ms).
pub struct Scores {
    pub ate_se3: f64,
    pub ate_sim3: f64,
    pub rpe: f64,
    pub drift: f64,
    pub scale: f64,
    pub matched: usize,
    aligned: Vec<Vector3<f64>>,
}

/// Score `est` against `gt`; `metric`: the estimate claims metric scale.
pub fn score(gt: &Trajectory, est: &Trajectory, metric: bool) -> Result<Scores> {
    let pairs = traj::associate(gt, est, 0.01);
    if pairs.len() < 3 {
        bail!(
            "only {} estimated poses match ground-truth timestamps (within 10 ms)",
            pairs.len()
        );
    }
    let g: Vec<_> = pairs.iter().map(|&(i, _)| gt.poses[i]).collect();
    let e: Vec<_> = pairs.iter().map(|&(_, j)| est.poses[j]).collect();
    let gp: Vec<_> = g.iter().map(|p| p.translation.vector).collect();
    let ep: Vec<_> = e.iter().map(|p| p.translation.vector).collect();
    let se3 = traj::ate(&gp, &ep, Alignment::Se3)?;
    let sim3 = traj::ate(&gp, &ep, Alignment::Sim3)?;
    // Without a metric scale source, relative errors are only meaningful after Sim(3) scaling.
    let scale = if metric { 1.0 } else { sim3.scale };
    let rpe_pairs = traj::pairs_by_path(&gp, 1.0);
    let rpe = if rpe_pairs.is_empty() {
        f64::NAN
    } else {
        traj::rpe_rmse(&g, &e, &rpe_pairs, scale)?
    };
    let drift = traj::drift_pct(&g, &e, scale)?;
    let aligned = if metric {
        se3.aligned
    } else {
        sim3.aligned.clone()
    };
    Ok(Scores {
        ate_se3: se3.rmse,
        ate_sim3: sim3.rmse,
        rpe,
        drift,
        scale: sim3.scale,
        matched: pairs.len(),
        aligned,
    })
}

/// Top-down plot of the estimate (red) over ground truth (black) on the horizontal axes `ax`,
/// `ay` of the ground-truth world.
fn plot_top_down(
    path: &Path,
    gt: &[Vector3<f64>],
    est: &[Vector3<f64>],
    (ax, ay): (usize, usize),
) -> Result<()> {
    use plotters::prelude::*;
    let all: Vec<(f64, f64)> = gt.iter().chain(est).map(|p| (p[ax], p[ay])).collect();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in &all {
        (x0, x1, y0, y1) = (x0.min(*x), x1.max(*x), y0.min(*y), y1.max(*y));
    }
    let span = (x1 - x0).max(y1 - y0).max(1e-3) * 1.1;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let size = 800i32;
    let to_px = |x: f64, y: f64| -> (i32, i32) {
        (
            ((x - cx) / span * size as f64 + size as f64 / 2.0) as i32,
            (size as f64 / 2.0 - (y - cy) / span * size as f64) as i32,
        )
    };
    let root = BitMapBackend::new(path, (size as u32, size as u32)).into_drawing_area();
    root.fill(&WHITE)
        .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    let draw = |pts: &[Vector3<f64>], color: RGBColor| -> Result<()> {
        let line: Vec<(i32, i32)> = pts.iter().map(|p| to_px(p[ax], p[ay])).collect();
        root.draw(&PathElement::new(line, color.stroke_width(2)))
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
        Ok(())
    };
    draw(gt, BLACK)?;
    draw(est, RED)?;
    if let Some(p) = gt.first() {
        let s = to_px(p[ax], p[ay]);
        root.draw(&Circle::new(s, 6, BLUE.filled()))
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    }
    // Text needs a system font; a plot without its caption is still a plot.
    let caption = format!(
        "top-down ({}{}): ground truth black, VO red, start blue",
        ["x", "y", "z"][ax],
        ["x", "y", "z"][ay]
    );
    let _ = root.draw(&Text::new(
        caption,
        (10, 10),
        ("sans-serif", 18).into_font(),
    ));
    root.present()
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    Ok(())
}
