//! `vobench bench`: the speed figures of DESIGN.md's performance budget, measured on this
//! machine in one run, each beside a peer measured in the same run where there is one — the
//! renderer at two sizes, our VO against the tutorial's OpenCV pipeline on the very same frames
//! (rendered office frames and the real KITTI snippet), MuJoCo physics, and the closed loop.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

use super::render::RenderArgs;
use super::vo::{FrontendArg, VoArgs, evaluate, score};
use crate::closed_loop::{LoopOptions, NavSource};
use crate::outcome;
use crate::traj::Trajectory;

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Write the figures here as JSON.
    #[arg(long, default_value = "out/bench.json")]
    pub out: PathBuf,
    /// Frames rendered per renderer figure.
    #[arg(long, default_value_t = 120)]
    pub render_frames: u32,
    /// Frames of office_tour rendered for the VO comparison.
    #[arg(long, default_value_t = 300)]
    pub vo_frames: u32,
    /// Sim seconds of office_hover flown for the loop's real-time factor.
    #[arg(long, default_value_t = 10.0)]
    pub loop_seconds: f64,
    /// The real KITTI snippet [default: ../shared/data/kitti-snippet beside the project].
    #[arg(long)]
    pub kitti: Option<PathBuf>,
}

fn scene(name: &str) -> Result<scenes::Scenario> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(format!("{name}.toml"));
    scenes::load_file(&p).map_err(|e| anyhow::anyhow!("{e}"))
}

fn python() -> Result<PathBuf> {
    sim::physics::find_python().map_err(|e| anyhow::anyhow!("{e}"))
}

/// Our VO (KLT and ORB frontends) and the OpenCV peer on one sequence: ms per frame and
/// Sim(3)-aligned ATE for each.
fn vo_pair(seq: &Path, work: &Path) -> Result<Value> {
    let ours_with = |frontend: FrontendArg, dir: &str| {
        evaluate(&VoArgs {
            sequence: seq.to_owned(),
            calib: None,
            groundtruth: None,
            out: work.join(dir),
            seed: None,
            max_frames: None,
            frontend: Some(frontend),
            imu: false,
            rangefinder: false,
        })
    };
    let ours = ours_with(FrontendArg::Klt, "ours")?;
    let orb = ours_with(FrontendArg::Orb, "ours_orb")?;
    let gt = ours
        .groundtruth
        .clone()
        .context("the sequence has no ground truth")?;
    let peer_tum = work.join("opencv.tum");
    let peer_json = work.join("opencv.json");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/opencv_vo.py");
    let out = Command::new(python()?)
        .arg(&script)
        .arg(seq)
        .arg("--out")
        .arg(&peer_tum)
        .args(["--scale", "gt", "--json"])
        .arg(&peer_json)
        .output()
        .with_context(|| format!("running {}", script.display()))?;
    if !out.status.success() {
        bail!(
            "the OpenCV peer failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let peer: Value = serde_json::from_str(&std::fs::read_to_string(&peer_json)?)?;
    let peer_est = Trajectory::read_tum(&peer_tum)?;
    let peer_score = score(&gt, &peer_est, false)?;
    let ours_ms = ours.metrics["timing"]["vo_ms_per_frame_mean"]
        .as_f64()
        .unwrap_or(f64::NAN);
    let ours_ate = ours.metrics["vo"]["ate_sim3_rmse_m"]
        .as_f64()
        .unwrap_or(f64::NAN);
    let peer_ms = peer["ms_per_frame_mean"].as_f64().unwrap_or(f64::NAN);
    Ok(json!({
        "frames": ours.metrics["vo"]["frames"],
        "vo_klt_ms": ours_ms,
        "vo_klt_ate_m": ours_ate,
        "vo_klt_tracked_fraction": ours.metrics["vo"]["tracked_fraction"],
        "vo_orb_ms": orb.metrics["timing"]["vo_ms_per_frame_mean"],
        "vo_orb_ate_m": orb.metrics["vo"]["ate_sim3_rmse_m"],
        "vo_orb_tracked_fraction": orb.metrics["vo"]["tracked_fraction"],
        "opencv_seed_ms": peer_ms,
        "opencv_seed_ate_m": peer_score.ate_sim3,
        "speed_ratio": peer_ms / ours_ms,
        "ate_ratio": ours_ate / peer_score.ate_sim3,
    }))
}

pub fn run(args: &BenchArgs) -> Result<()> {
    let work = tempfile::tempdir()?;
    let mut m = serde_json::Map::new();
    let gpu = Arc::new(sim::render::Gpu::new()?);
    m.insert("adapter".into(), json!(gpu.adapter_info()));
    m.insert(
        "cores".into(),
        json!(std::thread::available_parallelism().map_or(1, |n| n.get())),
    );
    m.insert("build".into(), json!(crate::suite::build_profile()));

    eprintln!(
        "bench: renderer ({} frames at each size) …",
        args.render_frames
    );
    let r = sim::render::bench_render(
        Arc::clone(&gpu),
        &scene("office_hover")?,
        args.render_frames,
    )?;
    m.insert("render_ms_640x480".into(), json!(r.render_ms_640x480));
    m.insert("render_ms_320x240".into(), json!(r.render_ms_320x240));
    m.insert(
        "render_ms_640x480_blocking".into(),
        json!(r.render_ms_640x480_blocking),
    );

    eprintln!(
        "bench: rendering {} office_tour frames for the VO …",
        args.vo_frames
    );
    let seq = work.path().join("office_tour");
    super::render::run(&RenderArgs {
        scene: Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/office_tour.toml"),
        out: seq.clone(),
        frames: Some(args.vo_frames),
        at: None,
        // From take-off on: the first seconds on the ground show no motion to estimate.
        start: 3.0,
        quiet: true,
    })?;
    eprintln!("bench: our VO and the OpenCV peer on the rendered frames …");
    let rendered = vo_pair(&seq, &work.path().join("vo_rendered"))?;
    for k in [
        "vo_klt_ms",
        "vo_klt_ate_m",
        "vo_orb_ms",
        "vo_orb_ate_m",
        "opencv_seed_ms",
        "opencv_seed_ate_m",
    ] {
        m.insert(k.into(), rendered[k].clone());
    }
    m.insert("vo_rendered_office_tour".into(), rendered);
    let kitti = args.kitti.clone().unwrap_or_else(|| {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/kitti-snippet")
    });
    if kitti.is_dir() {
        eprintln!("bench: our VO and the OpenCV peer on the real KITTI snippet …");
        m.insert(
            "vo_kitti_snippet".into(),
            vo_pair(&kitti, &work.path().join("vo_kitti"))?,
        );
    } else {
        eprintln!("bench: no KITTI snippet at {}: skipped", kitti.display());
    }

    eprintln!("bench: MuJoCo physics …");
    let p = sim::physics::bench_physics(
        &scene("office_hover")?,
        60_000,
        1,
        &sim::physics::ChildOptions::default(),
    )?;
    m.insert("physics_steps_per_s".into(), json!(p.steps_per_s));

    eprintln!(
        "bench: the closed loop, office_hover with VO, {} s …",
        args.loop_seconds
    );
    let hover = scene("office_hover")?;
    let opts = LoopOptions::new(NavSource::Vo, hover.seed, args.loop_seconds);
    let o = outcome::fly_and_report(&hover, &opts, &work.path().join("loop"))?;
    let t = &o.metrics["timing"];
    let rtf = t["loop_realtime_factor"].as_f64().unwrap_or(0.0);
    let sim_time = t["sim_s"].as_f64().unwrap_or(0.0);
    let frames = o.metrics["vo"]["frames"].as_f64().unwrap_or(0.0);
    let vo = t["vo_ms_per_frame_mean"].as_f64().unwrap_or(0.0);
    m.insert("loop_realtime_factor".into(), json!(rtf));
    // The loop's critical path per camera frame, in wall time: from the capture to the VO's
    // start (the image rendering on every core, the lockstep stepping to the estimate's due
    // time beside it), the VO, then the lockstep from the VO's end to the next capture, which
    // depends on the estimate the flight controller got. 10× real time at 30 frames per
    // second is 3.33 ms for all three.
    let period = t["frame_period_wall_ms"].as_f64();
    let to_vo = t["capture_to_vo_ms_mean"].as_f64();
    if let (Some(period), Some(to_vo)) = (period, to_vo) {
        m.insert(
            "loop_frame_wall_ms".into(),
            json!({
                "period": period,
                "capture_to_vo": to_vo,
                "vo": vo,
                "vo_to_next_capture": (period - to_vo - vo).max(0.0),
            }),
        );
    }
    // Where a loop second goes, in CPU: lavapipe's threads shade beside the loop on the same
    // two cores, so per-frame wall timers would hide the renderer's cost. The VO runs on the
    // loop thread: its timed share is taken out of that thread's time (the KLT tracking's
    // helper thread lives for one frame's tracking only, so its CPU is under `other`).
    if let Some(cpu) = t["cpu_ms_per_sim_s"].as_object() {
        let vo_ms = if sim_time > 0.0 {
            vo * frames / sim_time
        } else {
            0.0
        };
        let get = |k: &str| cpu.get(k).and_then(Value::as_f64).unwrap_or(0.0);
        let split = json!({
            "render": get("render"),
            "vo": vo_ms.min(get("loop")),
            "lockstep_and_bookkeeping": (get("loop") - vo_ms).max(0.0),
            "physics": get("physics"),
            "flight_controller": get("flight_controller"),
            "mavlink": get("mavlink"),
            "other": get("other"),
        });
        let total: f64 = split
            .as_object()
            .expect("object")
            .values()
            .filter_map(Value::as_f64)
            .sum();
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        m.insert("loop_cpu_ms_per_sim_s".into(), split);
        m.insert("loop_cpu_ms_per_sim_s_total".into(), json!(total));
        m.insert("cores".into(), json!(cores));
        // With every core busy and nothing waiting, the loop could run this fast here.
        m.insert(
            "loop_realtime_factor_cpu_bound".into(),
            json!(if total > 0.0 {
                cores as f64 * 1e3 / total
            } else {
                0.0
            }),
        );
    }

    let v = Value::Object(m);
    if let Some(dir) = args.out.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(&args.out, serde_json::to_string_pretty(&v)? + "\n")
        .with_context(|| format!("writing {}", args.out.display()))?;
    print!("{}", table(&v));
    println!("figures: {}", args.out.display());
    Ok(())
}

/// The closed loop's CPU parts, in the order the table prints them (largest first, as measured).
const LOOP_CPU_PARTS: [&str; 7] = [
    "render",
    "vo",
    "lockstep_and_bookkeeping",
    "physics",
    "flight_controller",
    "mavlink",
    "other",
];

fn table(v: &Value) -> String {
    let f = |k: &str| v[k].as_f64().map_or("–".into(), |x| format!("{x:.2}"));
    let mut s = format!(
        "adapter: {}   cores: {}   build: {}\n",
        v["adapter"].as_str().unwrap_or("?"),
        v["cores"],
        v["build"].as_str().unwrap_or("?")
    );
    s += &format!(
        "render 640×480        {:>8} ms/frame (blocking {} ms)\n",
        f("render_ms_640x480"),
        f("render_ms_640x480_blocking")
    );
    s += &format!(
        "render 320×240        {:>8} ms/frame\n",
        f("render_ms_320x240")
    );
    for (name, key) in [
        ("rendered office_tour", "vo_rendered_office_tour"),
        ("KITTI snippet", "vo_kitti_snippet"),
    ] {
        let p = &v[key];
        if p.is_null() {
            continue;
        }
        let g = |k: &str| p[k].as_f64().map_or("–".into(), |x| format!("{x:.3}"));
        s += &format!(
            "VO on {name} ({} frames): ours (KLT) {} ms/frame, ATE {} m | OpenCV peer {} ms/frame, ATE {} m | speed ×{}, ATE ×{}\n",
            p["frames"],
            g("vo_klt_ms"),
            g("vo_klt_ate_m"),
            g("opencv_seed_ms"),
            g("opencv_seed_ate_m"),
            g("speed_ratio"),
            g("ate_ratio"),
        );
        s += &format!(
            "      ours with ORB: {} ms/frame, ATE {} m, tracked {}\n",
            g("vo_orb_ms"),
            g("vo_orb_ate_m"),
            g("vo_orb_tracked_fraction"),
        );
    }
    s += &format!(
        "physics               {:>8} steps/s\n",
        f("physics_steps_per_s")
    );
    s += &format!(
        "closed loop           {:>8} × real time (office_hover, set-up left out)\n",
        f("loop_realtime_factor"),
    );
    let w = &v["loop_frame_wall_ms"];
    if let Some(period) = w["period"].as_f64() {
        let g = |k: &str| w[k].as_f64().unwrap_or(0.0);
        s += &format!(
            "      wall per frame {period:.2} ms: capture to VO start {:.2} (the image renders \
             beside the lockstep), VO {:.2}, lockstep to the next capture {:.2}\n",
            g("capture_to_vo"),
            g("vo"),
            g("vo_to_next_capture"),
        );
    }
    if let Some(cpu) = v["loop_cpu_ms_per_sim_s"].as_object() {
        let parts: Vec<String> = LOOP_CPU_PARTS
            .iter()
            .filter_map(|k| cpu.get(*k).and_then(Value::as_f64).map(|x| (k, x)))
            .map(|(k, x)| format!("{} {x:.0}", k.replace('_', " ")))
            .collect();
        s += &format!(
            "      CPU per sim second: {} = {:.0} ms; on {} cores at most {} × real time\n",
            parts.join(", "),
            v["loop_cpu_ms_per_sim_s_total"].as_f64().unwrap_or(0.0),
            v["cores"],
            f("loop_realtime_factor_cpu_bound"),
        );
    }
    s += "ATE: Sim(3)-aligned for both; the peer takes each step's length from ground truth (the tutorial's scale source), ours has none.\n";
    s
}
