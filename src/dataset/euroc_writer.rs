//! Writes a sequence in the EuRoC layout that [`super::euroc::open`] reads: what `vobench
//! render` makes along the kinematic path and `vobench run --record-sequence` makes of a
//! closed-loop flight, so `vobench vo` can replay either.
//!
//! ```text
//! DIR/mav0/cam0/data/<ns>.png            8-bit gray frames, named by sim time in ns
//! DIR/mav0/cam0/data.csv                 #timestamp [ns],filename
//! DIR/mav0/cam0/sensor.yaml              intrinsics, radial-tangential distortion, T_BS
//! DIR/mav0/state_groundtruth_estimate0/data.csv
//!                                        camera poses (world ENU ← camera) and velocities
//! DIR/mav0/imu0/data.csv                 gyro and accelerometer (body FLU), as read
//! DIR/mav0/range0/data.csv               the downward rangefinder's readings (when there is
//!                                        one): #timestamp [ns],range [m]
//! ```
//!
//! Sensor readings and `T_BS` are written in Rust's shortest round-trip form, not rounded:
//! a replay gives the VO the very numbers it flew on, so it repeats the flight's estimates.
//!
//! Unlike the EuRoC dataset, the ground truth is the pose of the camera itself (what a VO
//! estimates), not of the body; `T_BS` in `sensor.yaml` still gives body ← camera.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use nalgebra::{Isometry3, Vector3};

/// The camera as the VO is told it, for `cam0/sensor.yaml`.
pub struct CameraSheet<'a> {
    /// Who wrote it from what (a comment line: "vobench render from office_tour").
    pub source: &'a str,
    pub rate_hz: f32,
    pub intrinsics: vo::CameraIntrinsics,
    pub body_from_camera: Isometry3<f64>,
}

/// A sequence being written; rows are kept in memory and written by [`EurocWriter::finish`]
/// (frames go to disk at once, so a run that fails part-way keeps its images).
pub struct EurocWriter {
    mav0: PathBuf,
    frames_csv: String,
    gt_csv: String,
    imu_csv: String,
    range_csv: Option<String>,
    last_range_us: Option<u64>,
    /// First and last IMU sample times, µs, and their count (for the rate in `sensor.yaml`).
    imu_span: Option<(u64, u64, usize)>,
}

impl EurocWriter {
    /// Creates `dir/mav0/…` and writes `cam0/sensor.yaml`; `rangefinder` says whether a
    /// `range0/` will be written.
    pub fn create(dir: &Path, camera: &CameraSheet, rangefinder: bool) -> anyhow::Result<Self> {
        let mav0 = dir.join("mav0");
        for d in ["cam0/data", "state_groundtruth_estimate0", "imu0"] {
            let p = mav0.join(d);
            std::fs::create_dir_all(&p).with_context(|| format!("creating {}", p.display()))?;
        }
        if rangefinder {
            let p = mav0.join("range0");
            std::fs::create_dir_all(&p).with_context(|| format!("creating {}", p.display()))?;
        }
        write_file(&mav0.join("cam0/sensor.yaml"), &sensor_yaml(camera))?;
        Ok(EurocWriter {
            mav0,
            frames_csv: String::from("#timestamp [ns],filename\n"),
            gt_csv: String::from(
                "#timestamp,p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],\
                 q_RS_z [],v_RS_R_x [m s^-1],v_RS_R_y [m s^-1],v_RS_R_z [m s^-1],\
                 b_w_RS_S_x [rad s^-1],b_w_RS_S_y [rad s^-1],b_w_RS_S_z [rad s^-1],\
                 b_a_RS_S_x [m s^-2],b_a_RS_S_y [m s^-2],b_a_RS_S_z [m s^-2]\n",
            ),
            imu_csv: String::from(
                "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],\
                 a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n",
            ),
            range_csv: rangefinder.then(|| String::from("#timestamp [ns],range [m]\n")),
            last_range_us: None,
            imu_span: None,
        })
    }

    /// One frame captured at `t_us`: its image (PNG, lossless, so a replay sees the same
    /// pixels), the camera's true pose (world ← camera) and its optical centre's velocity.
    pub fn frame(
        &mut self,
        t_us: u64,
        (w, h): (u32, u32),
        gray: &[u8],
        world_from_camera: &Isometry3<f64>,
        velocity: &Vector3<f64>,
    ) -> anyhow::Result<()> {
        let ns = t_us * 1000;
        let name = format!("{ns}.png");
        sim::render::save_gray_png(&self.mav0.join("cam0/data").join(&name), w, h, gray)?;
        writeln!(self.frames_csv, "{ns},{name}").expect("string write");
        let p = world_from_camera.translation.vector;
        let q = world_from_camera.rotation.coords; // x, y, z, w
        let v = velocity;
        writeln!(
            self.gt_csv,
            "{ns},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},0,0,0,0,0,0",
            p.x, p.y, p.z, q.w, q.x, q.y, q.z, v[0], v[1], v[2]
        )
        .expect("string write");
        Ok(())
    }

    /// One IMU reading (body FLU), as the VO is given it.
    pub fn imu(&mut self, s: &vo::ImuSample) {
        let (g, a) = (s.gyro, s.accel);
        writeln!(
            self.imu_csv,
            "{},{},{},{},{},{},{}",
            s.t_us * 1000,
            g[0],
            g[1],
            g[2],
            a[0],
            a[1],
            a[2]
        )
        .expect("string write");
        let (from, _, n) = self.imu_span.unwrap_or((s.t_us, s.t_us, 0));
        self.imu_span = Some((from, s.t_us, n + 1));
    }

    /// A rangefinder reading; one seen before (a sensor's held value) is not repeated.
    pub fn range(&mut self, t_us: u64, metres: f64) {
        if let Some(csv) = self.range_csv.as_mut()
            && self.last_range_us != Some(t_us)
        {
            self.last_range_us = Some(t_us);
            writeln!(csv, "{},{}", t_us * 1000, metres).expect("string write");
        }
    }

    /// Writes the CSV files and the IMU's and rangefinder's `sensor.yaml` (their noise, so a
    /// reader knows what the VO flew with); returns the `mav0` folder.
    pub fn finish(
        self,
        imu: &scenes::Imu,
        imu_comment: &str,
        rangefinder: Option<&scenes::Rangefinder>,
    ) -> anyhow::Result<PathBuf> {
        let m = &self.mav0;
        let imu_rate_hz = match self.imu_span {
            Some((from, to, n)) if to > from => {
                ((n - 1) as f64 / ((to - from) as f64 * 1e-6)).round()
            }
            _ => 0.0,
        };
        write_file(&m.join("cam0/data.csv"), &self.frames_csv)?;
        write_file(
            &m.join("state_groundtruth_estimate0/data.csv"),
            &self.gt_csv,
        )?;
        write_file(&m.join("imu0/data.csv"), &self.imu_csv)?;
        write_file(
            &m.join("imu0/sensor.yaml"),
            &format!(
                "sensor_type: imu\ncomment: {imu_comment}\n\
                 T_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, \
                 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]\n\
                 rate_hz: {imu_rate_hz}\ngyroscope_noise_density: {}\ngyroscope_random_walk: {}\n\
                 accelerometer_noise_density: {}\naccelerometer_random_walk: {}\n",
                imu.gyro_noise_density,
                imu.gyro_bias_walk,
                imu.accel_noise_density,
                imu.accel_bias_walk
            ),
        )?;
        if let (Some(csv), Some(cfg)) = (&self.range_csv, rangefinder) {
            write_file(&m.join("range0/data.csv"), csv)?;
            write_file(
                &m.join("range0/sensor.yaml"),
                &format!(
                    "sensor_type: rangefinder\ncomment: vobench simulated downward rangefinder \
                     along the body's -z from its origin\nrate_hz: {}\nmin_range: {}\n\
                     max_range: {}\nnoise_sigma: {}\n",
                    cfg.rate, cfg.min_range, cfg.max_range, cfg.noise
                ),
            )?;
        }
        Ok(self.mav0)
    }
}

/// `sensor.yaml` of EuRoC's cam0: intrinsics, distortion and body ← camera extrinsics.
fn sensor_yaml(c: &CameraSheet) -> String {
    let t = c.body_from_camera.to_homogeneous();
    let rows: Vec<String> = (0..4)
        .map(|i| {
            (0..4)
                .map(|j| format!("{}", t[(i, j)]))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .collect();
    let k = &c.intrinsics;
    format!(
        "%YAML:1.0\n\
         # Written by {source}.\n\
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
        source = c.source,
        rate = c.rate_hz,
        w = k.width,
        h = k.height,
        fx = k.fx,
        fy = k.fy,
        cx = k.cx,
        cy = k.cy,
        k1 = k.k1,
        k2 = k.k2,
        p1 = k.p1,
        p2 = k.p2,
    )
}

fn write_file(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}
