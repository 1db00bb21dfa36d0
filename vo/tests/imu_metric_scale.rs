//! Metres from the accelerometer alone: a camera that moves back and forth in a synthetic room
//! with no rangefinder claims positions only in metres (`require_metric_scale`), and once it
//! does they are right to a few percent — the scale came from the IMU, as on a drone whose
//! rangefinder sees no floor. Without acceleration (constant velocity) it never claims metres.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use vo::{CameraIntrinsics, FrameInput, ImageView, ImuSample, ScaleStatus, Vo, VoConfig};

mod common;

const W: usize = 320;
const H: usize = 240;
const F: f64 = 250.0;
const FRAME_US: u64 = 33_333;
/// Gravity in the camera frame (y down): the accelerometer reads −g·y at rest.
const G: f64 = 9.80665;

/// Camera position along its x axis (m) and its second derivative.
type Path = fn(f64) -> (f64, f64);

/// Sideways swing x = 0.4 (1 − cos 2t): up to 1.6 m/s², a brisk drone starting and stopping.
fn swing(t: f64) -> (f64, f64) {
    (0.4 * (1.0 - (2.0 * t).cos()), 1.6 * (2.0 * t).cos())
}

/// Sideways at a constant 0.3 m/s.
fn glide(t: f64) -> (f64, f64) {
    (0.3 * t, 0.0)
}

fn fly(path: Path, frames: usize) -> Vec<(f64, Option<Vector3<f64>>)> {
    let mut cfg = VoConfig::new(CameraIntrinsics::pinhole(
        W,
        H,
        F,
        F,
        W as f64 / 2.0,
        H as f64 / 2.0,
    ));
    cfg.require_metric_scale = true;
    let mut vo = Vo::new(cfg).unwrap();
    let mut out = Vec::new();
    for i in 0..frames {
        let t_us = i as u64 * FRAME_US;
        let (x, _) = path(t_us as f64 * 1e-6);
        let pose =
            Isometry3::from_parts(Translation3::new(x, 0.0, 0.0), UnitQuaternion::identity());
        let img = common::room::render_room(&pose, false, W, H, F);
        // 400 Hz samples since the previous frame.
        let from = i.saturating_sub(1) as u64 * FRAME_US;
        let imu: Vec<ImuSample> = (from..=t_us)
            .step_by(2_500)
            .filter(|&ts| i == 0 || ts > from)
            .map(|ts| ImuSample {
                t_us: ts,
                gyro: [0.0; 3],
                accel: [path(ts as f64 * 1e-6).1, -G, 0.0],
            })
            .collect();
        let est = vo
            .process(&FrameInput {
                t_us,
                image: ImageView::new(&img, W, H, W).unwrap(),
                range: None,
                imu: &imu,
            })
            .unwrap();
        let metric = matches!(est.scale, ScaleStatus::Metric { .. }) && est.quality > 0;
        out.push((x, metric.then_some(est.pose.translation.vector)));
    }
    out
}

#[test]
fn the_accelerometer_gives_metres_without_a_rangefinder() {
    let run = fly(swing, 220);
    let first = run
        .iter()
        .position(|(_, p)| p.is_some())
        .unwrap_or_else(|| panic!("never metric"));
    // A full 2 s window with enough acceleration in it, confirmed by the fit of a second
    // before.
    assert!(first < 150, "metric only from frame {first}");
    // The VO world is the camera at the first frame, which is where the path starts; the
    // first claims use a rough scale (re-placed whole when a better one arrives), then the
    // positions settle on the truth.
    for (i, (x, p)) in run.iter().enumerate().skip(first) {
        let p = p.unwrap_or_else(|| panic!("lost the metric claim at frame {i}"));
        let err = (p - Vector3::new(*x, 0.0, 0.0)).norm();
        let limit = if i < first + 20 { 0.06 } else { 0.02 };
        assert!(err < limit, "frame {i}: {p:?} against x = {x:.3} m");
    }
}

#[test]
fn constant_velocity_never_gives_metres() {
    let run = fly(glide, 120);
    assert!(
        run.iter().all(|(_, p)| p.is_none()),
        "claimed metres without any acceleration to measure them by"
    );
}
