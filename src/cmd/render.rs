//! `vobench render`: frames of a scene without physics, along the mission flown kinematically.
//!
//! `--at S` writes one PNG; `--frames N` writes a sequence in the EuRoC layout so that any
//! VO tool can run on it:
//!
//! ```text
//! DIR/mav0/cam0/data/<ns>.png            8-bit gray frames, named by sim time in ns
//! DIR/mav0/cam0/data.csv                 #timestamp [ns],filename
//! DIR/mav0/cam0/sensor.yaml              intrinsics, radial-tangential distortion, T_BS
//! DIR/mav0/state_groundtruth_estimate0/data.csv
//!                                        camera poses (world ENU ← camera) and velocities
//! DIR/mav0/imu0/data.csv                 200 Hz gyro and accelerometer of the body flying
//!                                        the path, tilting as it accelerates (body FLU),
//!                                        with the scene's noise
//! DIR/mav0/range0/data.csv               the downward rangefinder's readings (scenes with
//!                                        one): #timestamp [ns],range [m], at its own rate
//! ```
//!
//! The IMU and rangefinder go through the scene's own sensor models (noise, rates, range
//! limits, bias and dropout faults), seeded as the closed loop seeds them, so `vobench vo
//! --imu --rangefinder` runs the VO on the sensors it flies with.
//!
//! Unlike the EuRoC dataset, the ground truth here is the pose of the camera itself (what a
//! VO estimates), not of the body; `T_BS` in `sensor.yaml` still gives body ← camera.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, bail};
use sim::flight_path::FlightPath;
use sim::render::{Conditions, FrameRequest, Gpu, RenderOptions, Renderer, save_gray_png};
use sim::world::World;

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
    let cam_dir = args.out.join("mav0/cam0");
    let data_dir = cam_dir.join("data");
    let gt_dir = args.out.join("mav0/state_groundtruth_estimate0");
    for d in [&data_dir, &gt_dir] {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    write_file(&cam_dir.join("sensor.yaml"), &sensor_yaml(r, scene))?;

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
    let mut frames_csv = String::from("#timestamp [ns],filename\n");
    let mut gt_csv = String::from(
        "#timestamp,p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],\
         q_RS_z [],v_RS_R_x [m s^-1],v_RS_R_y [m s^-1],v_RS_R_z [m s^-1],\
         b_w_RS_S_x [rad s^-1],b_w_RS_S_y [rad s^-1],b_w_RS_S_z [rad s^-1],\
         b_a_RS_S_x [m s^-2],b_a_RS_S_y [m s^-2],b_a_RS_S_z [m s^-2]\n",
    );
    let (w, h) = (scene.camera.resolution[0], scene.camera.resolution[1]);
    let mut last = None;
    let started = std::time::Instant::now();
    for i in 0..n {
        let t_us = frame_time_us(args.start, scene.camera.rate, i);
        let ns = t_us * 1000;
        let depth = log.as_mut().map(|l| &mut l.depth);
        let gray = render_at(r, scene, world, path, t_us, i as u64, &mut last, depth)?;
        let name = format!("{ns}.png");
        save_gray_png(&data_dir.join(&name), w, h, &gray)?;
        if let Some(l) = log.as_mut() {
            l.frame(path, t_us, &gray)?;
        }
        writeln!(frames_csv, "{ns},{name}").expect("string write");

        let st = path.state(t_us as f64 * 1e-6);
        let cam = r.camera().world_from_camera(&st.pose());
        let p = cam.translation.vector;
        let q = cam.rotation.coords; // x, y, z, w
        // Velocity of the optical centre: body velocity plus the body's rotation × lever arm.
        let lever = cam.translation.vector - st.pose().translation.vector;
        let v = nalgebra::Vector3::from(st.velocity)
            + path.angular_velocity(t_us as f64 * 1e-6).cross(&lever);
        writeln!(
            gt_csv,
            "{ns},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},0,0,0,0,0,0",
            p.x, p.y, p.z, q.w, q.x, q.y, q.z, v[0], v[1], v[2]
        )
        .expect("string write");
        bar.inc(1);
    }
    bar.finish_and_clear();
    write_file(&cam_dir.join("data.csv"), &frames_csv)?;
    write_file(&gt_dir.join("data.csv"), &gt_csv)?;
    let last_us = frame_time_us(args.start, scene.camera.rate, n.saturating_sub(1));
    write_sensors(
        &args.out.join("mav0"),
        scene,
        world,
        path,
        (frame_time_us(args.start, scene.camera.rate, 0), last_us),
    )?;
    let secs = started.elapsed().as_secs_f64();
    eprintln!(
        "render: {n} frames in {secs:.1} s ({:.1} ms/frame incl. PNG) → {}",
        secs * 1e3 / n.max(1) as f64,
        args.out.join("mav0").display()
    );
    Ok(())
}

/// EuRoC's imu0 at 200 Hz over [`from_us`, `to_us`], and the rangefinder's readings
/// (`range0`, where the scene has one): what the body's sensors read flying the kinematic path
/// (tilting with its acceleration, see `sim::flight_path`). The rangefinder's truth is the
/// world's solids cast along the body's down axis, as MuJoCo casts it in the loop.
fn write_sensors(
    mav0: &Path,
    scene: &scenes::Scenario,
    world: &World,
    path: &FlightPath,
    (from_us, to_us): (u64, u64),
) -> anyhow::Result<()> {
    const PERIOD_US: u64 = 5_000;
    let mut imu = sim::sensors::Imu::new(&scene.imu, &scene.faults, scene.seed);
    let mut rangefinder = scene
        .rangefinder
        .as_ref()
        .map(|r| sim::sensors::Rangefinder::new(r, &scene.faults, scene.seed));
    let mut imu_csv = String::from(
        "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],\
         a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n",
    );
    let mut range_csv = String::from("#timestamp [ns],range [m]\n");
    let mut last_range_us = None;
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
        writeln!(
            imu_csv,
            "{},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9}",
            t_us * 1000,
            s.gyro.x,
            s.gyro.y,
            s.gyro.z,
            s.accel.x,
            s.accel.y,
            s.accel.z
        )
        .expect("string write");
        if let Some(rf) = rangefinder.as_mut() {
            let down = r * -nalgebra::Vector3::z();
            // No cut-off, as MuJoCo's ray has none: the sensor's model applies its limits.
            let at = nalgebra::Point3::from(st.position);
            let truth = world.ray_cast(at, down, f64::INFINITY);
            if let Some(reading) = rf.sample(t_us, truth)
                && last_range_us != Some(reading.t_us)
            {
                last_range_us = Some(reading.t_us);
                writeln!(range_csv, "{},{:.6}", reading.t_us * 1000, reading.metres)
                    .expect("string write");
            }
        }
        prev = Some(t_us);
        t_us += PERIOD_US;
    }
    let imu_dir = mav0.join("imu0");
    std::fs::create_dir_all(&imu_dir).with_context(|| format!("creating {}", imu_dir.display()))?;
    write_file(&imu_dir.join("data.csv"), &imu_csv)?;
    write_file(
        &imu_dir.join("sensor.yaml"),
        &format!(
            "sensor_type: imu\ncomment: vobench simulated IMU of the body on the kinematic path (FLU)\n\
             T_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, \
             0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]\n\
             rate_hz: 200\ngyroscope_noise_density: {}\ngyroscope_random_walk: {}\n\
             accelerometer_noise_density: {}\naccelerometer_random_walk: {}\n",
            scene.imu.gyro_noise_density,
            scene.imu.gyro_bias_walk,
            scene.imu.accel_noise_density,
            scene.imu.accel_bias_walk
        ),
    )?;
    if let Some(cfg) = &scene.rangefinder {
        let dir = mav0.join("range0");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        write_file(&dir.join("data.csv"), &range_csv)?;
        write_file(
            &dir.join("sensor.yaml"),
            &format!(
                "sensor_type: rangefinder\ncomment: vobench simulated downward rangefinder \
                 along the body's -z from its origin\nrate_hz: {}\nmin_range: {}\n\
                 max_range: {}\nnoise_sigma: {}\n",
                cfg.rate, cfg.min_range, cfg.max_range, cfg.noise
            ),
        )?;
    }
    Ok(())
}

/// `sensor.yaml` of EuRoC's cam0: intrinsics, distortion and body ← camera extrinsics.
fn sensor_yaml(r: &Renderer, scene: &scenes::Scenario) -> String {
    let m = r.camera();
    let t = m.body_from_camera.to_homogeneous();
    let mut rows = Vec::new();
    for i in 0..4 {
        rows.push(
            (0..4)
                .map(|j| format!("{:.12}", t[(i, j)]))
                .collect::<Vec<_>>()
                .join(", "),
        );
    }
    let [k1, k2, p1, p2] = m.distortion;
    format!(
        "%YAML:1.0\n\
         # Written by vobench render from {scene}.\n\
         sensor_type: camera\n\
         comment: vobench simulated camera (ground truth is of this camera, not the body)\n\
         \n\
         # Sensor extrinsics wrt. the body-frame (FLU): body <- camera.\n\
         T_BS:\n  cols: 4\n  rows: 4\n  data: [{}]\n\
         \n\
         rate_hz: {rate}\n\
         resolution: [{w}, {h}]\n\
         camera_model: pinhole\n\
         intrinsics: [{fx}, {fy}, {cx}, {cy}] #fu, fv, cu, cv\n\
         distortion_model: radial-tangential\n\
         distortion_coefficients: [{k1}, {k2}, {p1}, {p2}]\n",
        rows.join(",\n         "),
        scene = scene.name,
        rate = scene.camera.rate,
        w = m.width,
        h = m.height,
        fx = m.fx,
        fy = m.fy,
        cx = m.cx,
        cy = m.cy,
    )
}

fn write_file(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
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
