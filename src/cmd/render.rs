//! `vobench render`: frames of a scene without physics, along the mission flown kinematically.
//!
//! `--at S` writes one PNG; `--frames N` writes a sequence in the EuRoC layout
//! ([`crate::dataset::euroc_writer`]) so that any VO tool can run on it, with the body's IMU
//! (`imu0`, 200 Hz, body FLU, tilting as it accelerates) and the downward rangefinder
//! (`range0`, scenes with one).
//!
//! The IMU and rangefinder go through the scene's own sensor models (noise, rates, range
//! limits, bias and dropout faults), seeded as the closed loop seeds them, so `vobench vo
//! --imu --rangefinder` runs the VO on the sensors it flies with.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, bail};
use sim::flight_path::FlightPath;
use sim::render::{Conditions, FrameRequest, Gpu, RenderOptions, Renderer, save_gray_png};
use sim::world::World;

use crate::dataset::euroc_writer::{CameraSheet, EurocWriter};

#[derive(clap::Args, Debug, Clone)]
pub struct RenderArgs {
    /// The scene file.
    pub scene: PathBuf,
    /// Output folder (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Write a sequence of N frames at the camera's rate, in the EuRoC layout, with the body's
    /// IMU (imu0) and the scene's rangefinder (range0) along the same path.
    #[arg(long, conflicts_with = "at")]
    pub frames: Option<u32>,
    /// Write one frame at this sim time, s, as a PNG.
    #[arg(long)]
    pub at: Option<f64>,
    /// Sim time of the first frame of a sequence, s.
    #[arg(long, default_value_t = 0.0)]
    pub start: f64,
    /// No progress bar (also off when stderr is not a terminal).
    #[arg(long)]
    pub quiet: bool,
}

/// `vobench render` on the command line: what to render, and where to record it for Rerun.
#[derive(clap::Args, Debug, Clone)]
pub struct RenderCommand {
    #[command(flatten)]
    pub args: RenderArgs,
    #[command(flatten)]
    pub rerun: crate::rerun_log::RerunArgs,
}

/// One frame's capture time in µs (sim time, the run's only clock).
fn frame_time_us(start_s: f64, rate: f32, i: u32) -> u64 {
    ((start_s + i as f64 / rate as f64) * 1e6).round() as u64
}

pub fn run(args: &RenderArgs) -> anyhow::Result<()> {
    render(args, None)
}

/// `vobench render`, recording each frame (image and depth) at its true pose when asked.
pub fn run_command(cmd: &RenderCommand) -> anyhow::Result<()> {
    let rec = crate::rerun_log::Recorder::open(
        &cmd.rerun,
        &format!("render {}", cmd.args.scene.display()),
        &format!("{}/camera", crate::rerun_log::TRUTH),
    )?;
    render(&cmd.args, rec.as_ref())?;
    if let Some(rec) = &rec {
        rec.finish()?;
        println!("recording in {}", cmd.rerun.target());
    }
    Ok(())
}

fn render(args: &RenderArgs, rec: Option<&crate::rerun_log::Recorder>) -> anyhow::Result<()> {
    let scene = scenes::load_file(&args.scene).map_err(|e| anyhow::anyhow!("{e}"))?;
    let world = World::from_scenario(&scene);
    let gpu = Arc::new(Gpu::new()?);
    eprintln!("render: adapter {}", gpu.adapter_info());
    let options = RenderOptions {
        depth: rec.is_some(),
        ..RenderOptions::default()
    };
    let mut renderer = Renderer::new(gpu, &world, &scene.camera, options)
        .with_context(|| format!("building the renderer for {}", args.scene.display()))?;
    let mut log = rec
        .map(|r| -> anyhow::Result<_> {
            crate::rerun_log::world::log_world(r, &world)?;
            Ok(Recorded {
                frames: crate::rerun_log::FrameLog::new(
                    r,
                    crate::rerun_log::TRUTH,
                    &renderer.camera().into(),
                )?,
                rec: r.clone(),
                depth: Vec::new(),
            })
        })
        .transpose()?;
    let path = FlightPath::from_scenario(&scene);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;

    match (args.at, args.frames) {
        (Some(t), None) => {
            let t_us = (t * 1e6).round() as u64;
            let mut last = None;
            let depth = log.as_mut().map(|l| &mut l.depth);
            let gray = render_at(
                &mut renderer,
                &scene,
                &world,
                &path,
                t_us,
                0,
                &mut last,
                depth,
            )?;
            if let Some(l) = log.as_mut() {
                l.frame(&path, t_us, &gray)?;
            }
            let file = args
                .out
                .join(format!("{}_{}ns.png", scene.name, t_us * 1000));
            let (w, h) = (scene.camera.resolution[0], scene.camera.resolution[1]);
            save_gray_png(&file, w, h, &gray)?;
            println!("{}", file.display());
            Ok(())
        }
        (None, Some(n)) => write_euroc(args, &scene, &world, &path, &mut renderer, n, log),
        (None, None) => bail!("say what to render: --frames N (a sequence) or --at SECONDS"),
        (Some(_), Some(_)) => bail!("--frames and --at exclude each other"),
    }
}

/// A render being recorded for Rerun.
struct Recorded {
    rec: crate::rerun_log::Recorder,
    frames: crate::rerun_log::FrameLog,
    /// The last rendered frame's depth ([`render_at`] fills it; a frozen camera keeps it).
    depth: Vec<f32>,
}

impl Recorded {
    /// The frame at `t_us`: the camera's true pose, its image, and the renderer's depth.
    fn frame(&mut self, path: &FlightPath, t_us: u64, gray: &[u8]) -> anyhow::Result<()> {
        let t = t_us as f64 * 1e-6;
        self.rec
            .pose(t, crate::rerun_log::TRUTH, &path.state(t).pose())?;
        self.frames.image(t_us, gray)?;
        if !self.depth.is_empty() {
            self.frames.depth(t_us, &self.depth)?;
        }
        Ok(())
    }
}

/// Render the frame captured at `t_us`, applying the scene's faults (blackout, freeze,
/// lights, exposure, plain surfaces, motion blur); its depth goes into `depth` when given
/// (and the renderer makes depth).
#[allow(clippy::too_many_arguments)]
fn render_at(
    r: &mut Renderer,
    scene: &scenes::Scenario,
    world: &World,
    path: &FlightPath,
    t_us: u64,
    frame_index: u64,
    last: &mut Option<Vec<u8>>,
    depth: Option<&mut Vec<f32>>,
) -> anyhow::Result<Vec<u8>> {
    let t = t_us as f64 * 1e-6;
    let c = Conditions::at(scene, world, t);
    if c.freeze
        && let Some(prev) = last
    {
        return Ok(prev.clone());
    }
    let gray = if c.blackout {
        vec![0u8; (scene.camera.resolution[0] * scene.camera.resolution[1]) as usize]
    } else {
        let poses: Vec<_> = c
            .subframe_times(t, scene.camera.blur_samples)
            .into_iter()
            .map(|ts| r.camera().world_from_camera(&path.state(ts).pose()))
            .collect();
        let req = FrameRequest {
            poses: &poses,
            lights: &c.lights,
            exposure_scale: c.exposure_scale,
            plain_surfaces: &c.plain_surfaces,
            frame_index,
        };
        let frame = r.render(&req)?;
        if let (Some(out), Some(d)) = (depth, frame.depth) {
            out.clear();
            out.extend_from_slice(d);
        }
        frame.gray.to_vec()
    };
    *last = Some(gray.clone());
    Ok(gray)
}

fn write_euroc(
    args: &RenderArgs,
    scene: &scenes::Scenario,
    world: &World,
    path: &FlightPath,
    r: &mut Renderer,
    n: u32,
    mut log: Option<Recorded>,
) -> anyhow::Result<()> {
    let sheet = CameraSheet {
        source: &format!("vobench render from {}", scene.name),
        rate_hz: scene.camera.rate,
        intrinsics: crate::faults::told_camera(r.camera(), &[], 0.0),
        body_from_camera: r.camera().body_from_camera,
    };
    let mut out = EurocWriter::create(&args.out, &sheet, scene.rangefinder.is_some())?;

    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(n as u64)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "render {bar:40} {pos}/{len} frames  {per_sec}  eta {eta}",
        )
        .expect("valid template"),
    );
    let size = (scene.camera.resolution[0], scene.camera.resolution[1]);
    let mut last = None;
    let started = std::time::Instant::now();
    for i in 0..n {
        let t_us = frame_time_us(args.start, scene.camera.rate, i);
        let depth = log.as_mut().map(|l| &mut l.depth);
        let gray = render_at(r, scene, world, path, t_us, i as u64, &mut last, depth)?;
        if let Some(l) = log.as_mut() {
            l.frame(path, t_us, &gray)?;
        }
        let st = path.state(t_us as f64 * 1e-6);
        let cam = r.camera().world_from_camera(&st.pose());
        // Velocity of the optical centre: body velocity plus the body's rotation × lever arm.
        let lever = cam.translation.vector - st.pose().translation.vector;
        let v = nalgebra::Vector3::from(st.velocity)
            + path.angular_velocity(t_us as f64 * 1e-6).cross(&lever);
        out.frame(t_us, size, &gray, &cam, &v)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let last_us = frame_time_us(args.start, scene.camera.rate, n.saturating_sub(1));
    write_sensors(
        &mut out,
        scene,
        world,
        path,
        (frame_time_us(args.start, scene.camera.rate, 0), last_us),
    );
    let mav0 = out.finish(
        &scene.imu,
        "vobench simulated IMU of the body on the kinematic path (FLU)",
        scene.rangefinder.as_ref(),
    )?;
    let secs = started.elapsed().as_secs_f64();
    eprintln!(
        "render: {n} frames in {secs:.1} s ({:.1} ms/frame incl. PNG) → {}",
        secs * 1e3 / n.max(1) as f64,
        mav0.display()
    );
    Ok(())
}

/// The kinematic path's IMU sample period: EuRoC's 200 Hz.
const IMU_PERIOD_US: u64 = 5_000;

/// The IMU at 200 Hz over [`from_us`, `to_us`], and the rangefinder's readings (where the
/// scene has one): what the body's sensors read flying the kinematic path (tilting with its
/// acceleration, see `sim::flight_path`). The rangefinder's truth is the world's solids cast
/// along the body's down axis, as MuJoCo casts it in the loop.
fn write_sensors(
    out: &mut EurocWriter,
    scene: &scenes::Scenario,
    world: &World,
    path: &FlightPath,
    (from_us, to_us): (u64, u64),
) {
    let mut imu = sim::sensors::Imu::new(&scene.imu, &scene.faults, scene.seed);
    let mut rangefinder = scene
        .rangefinder
        .as_ref()
        .map(|r| sim::sensors::Rangefinder::new(r, &scene.faults, scene.seed));
    let mut prev: Option<u64> = None;
    let mut t_us = from_us;
    while t_us <= to_us {
        let t = t_us as f64 * 1e-6;
        let st = path.state(t);
        // Thrust alone (the body's z along acceleration plus gravity), and the rates of the
        // tilted attitude, in the body.
        let r = st.pose().rotation;
        let f = r.inverse() * st.specific_force();
        let w = r.inverse() * path.angular_velocity(t);
        let step = prev.map_or(0.0, |p| (t_us - p) as f64 * 1e-6);
        let s = imu.sample(t_us, step, w, f);
        out.imu(&vo::ImuSample {
            t_us,
            gyro: [s.gyro.x, s.gyro.y, s.gyro.z],
            accel: [s.accel.x, s.accel.y, s.accel.z],
        });
        if let Some(rf) = rangefinder.as_mut() {
            let down = r * -nalgebra::Vector3::z();
            // No cut-off, as MuJoCo's ray has none: the sensor's model applies its limits.
            let at = nalgebra::Point3::from(st.position);
            let truth = world.ray_cast(at, down, f64::INFINITY);
            if let Some(reading) = rf.sample(t_us, truth) {
                out.range(reading.t_us, reading.metres);
            }
        }
        prev = Some(t_us);
        t_us += IMU_PERIOD_US;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_times_follow_the_camera_rate() {
        assert_eq!(frame_time_us(0.0, 30.0, 0), 0);
        assert_eq!(frame_time_us(0.0, 30.0, 3), 100_000);
        assert_eq!(frame_time_us(2.0, 20.0, 1), 2_050_000);
    }
}
