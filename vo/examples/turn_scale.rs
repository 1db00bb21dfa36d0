//! Does the map keep its scale through a turn on the spot? The synthetic room, flown as
//! office_tour flies a corner: a sideways leg to initialise, a 90° yaw on the spot (the camera
//! swings on its mount's lever), then a forward leg. Prints the map's units per metre on each
//! half second of motion; a map that keeps its scale prints the same figure before and after.
//!
//! `cargo run --release -p vo --example turn_scale [LEVER_M] [TRIANGULATION_PARALLAX_DEG]
//! [TURN_DEG]` (defaults 0.08 m, the VO's default and 90°; 0° hovers instead of turning).
//! With a perfect gyro and accelerometer at 400 Hz.
//! 2026-12-13: 0.253 before the turn, 0.297 after (+18 %); lever 0.2 m: 0.202 (−20 %): the
//! fault behind office_tour's legs reading 16–22 % short after a corner, in seconds instead of
//! a closed-loop flight. Since the keyframe window keeps the map's scale through its
//! adjustments (`window::keep_scale`): 0.250 → 0.241 (−4 %); lever 0.2 m: 0.266 (+6 %).
//! 2026-12-14: 0.253 → 0.237 (−6 %) at 90°, 0.253 → 0.254 at 30°. What a turn leaves of the
//! map's scale is re-learned by the accelerometer at the next leg's start
//! (`scale_filter`); this example flies no rangefinder and prints the map's own units.

#[path = "../tests/common/room.rs"]
mod room;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use vo::{CameraIntrinsics, FrameInput, ImageView, ImuSample, Vo, VoConfig};

const SIDE_S: f64 = 1.0;
const TURN_S: f64 = 2.0;
const FORWARD_S: f64 = 3.0;
const SPEED: f64 = 0.5;
const RAMP_S: f64 = 0.5;
const FPS: f64 = 30.0;
const IMU_HZ: f64 = 400.0;

/// The flight: body position and camera rotation (camera axes: x right, y down, z forward).
struct Flight {
    lever: Vector3<f64>,
    turn_rad: f64,
}

impl Flight {
    fn yaw(&self, t: f64) -> f64 {
        let k = ((t - SIDE_S) / TURN_S).clamp(0.0, 1.0);
        -self.turn_rad * k * k * (3.0 - 2.0 * k)
    }
    fn rot(&self, t: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), self.yaw(t))
    }
    fn body(&self, t: f64) -> Vector3<f64> {
        let side = Vector3::new(SPEED * t.min(SIDE_S), 0.0, 0.0) - self.lever;
        let tf = t - SIDE_S - TURN_S;
        if tf <= 0.0 {
            return side;
        }
        let d = if tf < RAMP_S {
            SPEED * tf * tf / (2.0 * RAMP_S)
        } else {
            SPEED * (tf - RAMP_S / 2.0)
        };
        side + self.rot(SIDE_S + TURN_S) * Vector3::new(0.0, 0.0, d)
    }
    fn camera(&self, t: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.body(t) + self.rot(t) * self.lever),
            self.rot(t),
        )
    }
    /// Perfect gyro and accelerometer (body = camera axes), gravity along +y (down).
    fn imu(&self, t: f64) -> ImuSample {
        let h = 1e-3;
        let a = (self.body(t + h) - 2.0 * self.body(t) + self.body(t - h)) / (h * h);
        let f = self.rot(t).inverse() * (a - Vector3::new(0.0, 9.80665, 0.0));
        let w = (self.yaw(t + h) - self.yaw(t - h)) / (2.0 * h);
        ImuSample {
            t_us: (t * 1e6).round() as u64,
            gyro: [0.0, w, 0.0],
            accel: [f.x, f.y, f.z],
        }
    }
}

fn main() {
    let arg = |i: usize| std::env::args().nth(i).and_then(|a| a.parse::<f64>().ok());
    let flight = Flight {
        lever: Vector3::new(0.0, 0.0, arg(1).unwrap_or(0.08)),
        turn_rad: arg(3).unwrap_or(90.0).to_radians(),
    };
    let (w, h, f) = (640usize, 480usize, 320.0);
    let mut cfg = VoConfig::new(CameraIntrinsics::pinhole(w, h, f, f, 320.0, 240.0));
    cfg.body_from_camera =
        Isometry3::from_parts(Translation3::from(flight.lever), UnitQuaternion::identity());
    if let Some(p) = arg(2) {
        cfg.triangulation_parallax_deg = p;
    }
    let mut vo = Vo::new(cfg).expect("valid configuration");
    let frames = ((SIDE_S + TURN_S + FORWARD_S) * FPS) as usize;
    let mut est = Vec::with_capacity(frames);
    let mut next_imu = 0.0;
    for i in 0..frames {
        let t = i as f64 / FPS;
        let mut imu = Vec::new();
        while next_imu < t {
            imu.push(flight.imu(next_imu));
            next_imu += 1.0 / IMU_HZ;
        }
        let img = room::render_room(&flight.camera(t), false, w, h, f);
        let input = FrameInput {
            t_us: (t * 1e6).round() as u64,
            image: ImageView::new(&img, w, h, w).expect("frame"),
            range: None,
            imu: &imu,
        };
        let e = vo.process(&input).expect("frame processed");
        est.push((e.quality > 0).then_some(e.pose.translation.vector));
    }
    let half = (FPS / 2.0) as usize;
    for i in (0..frames - half).step_by(half) {
        let (t0, t1) = (i as f64 / FPS, (i + half) as f64 / FPS);
        let truth = (flight.body(t1) - flight.body(t0)).norm();
        let phase = if t1 <= SIDE_S {
            "sideways"
        } else if t0 >= SIDE_S + TURN_S {
            "forward"
        } else {
            continue;
        };
        match (est[i], est[i + half]) {
            (Some(a), Some(b)) if truth > 0.05 => {
                println!(
                    "{t0:.1}–{t1:.1} s {phase:8}: {:.3} map units per metre",
                    (b - a).norm() / truth
                )
            }
            _ => println!("{t0:.1}–{t1:.1} s {phase:8}: no pose claimed"),
        }
    }
}
