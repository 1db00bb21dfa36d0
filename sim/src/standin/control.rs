//! Cascaded multirotor control, as ArduPilot's AC_PosControl and AC_AttitudeControl stack it:
//! position P → velocity PID → acceleration → lean angles (and collective) → attitude P →
//! rate PID → roll/pitch/yaw/throttle for the mixer. All in NED / body FRD, SI units.

use nalgebra::{UnitQuaternion, Vector3};

use super::ekf::{GRAVITY, wrap_pi};

#[derive(Debug, Clone, Copy, Default)]
pub struct Pid {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    pub imax: f64,
    integ: f64,
    last_err: Option<f64>,
    d_filt: f64,
}

impl Pid {
    pub fn new(kp: f64, ki: f64, kd: f64, imax: f64) -> Pid {
        Pid {
            kp,
            ki,
            kd,
            imax,
            ..Default::default()
        }
    }

    /// `freeze`: do not grow the integrator (output saturated, or on the ground).
    pub fn update(&mut self, err: f64, dt: f64, freeze: bool) -> f64 {
        if !freeze {
            self.integ = (self.integ + self.ki * err * dt).clamp(-self.imax, self.imax);
        }
        let d = match self.last_err {
            Some(l) if dt > 0.0 => (err - l) / dt,
            _ => 0.0,
        };
        // 20 Hz derivative filter, as ArduPilot's default FLTD.
        let alpha = if dt > 0.0 {
            dt / (dt + 1.0 / (2.0 * std::f64::consts::PI * 20.0))
        } else {
            1.0
        };
        self.d_filt += alpha * (d - self.d_filt);
        self.last_err = Some(err);
        self.kp * err + self.integ + self.kd * self.d_filt
    }

    pub fn reset(&mut self) {
        self.integ = 0.0;
        self.last_err = None;
        self.d_filt = 0.0;
    }

    pub fn integrator(&self) -> f64 {
        self.integ
    }
}

/// Gains and limits, read from the parameters.
#[derive(Debug, Clone, Copy)]
pub struct Gains {
    pub pos_xy_p: f64,
    pub vel_xy: (f64, f64, f64),
    pub pos_z_p: f64,
    pub vel_z: (f64, f64),
    pub ang_p: [f64; 3],
    pub rate_rp: [(f64, f64, f64); 2],
    pub rate_yaw: (f64, f64),
    pub lean_max: f64,
    pub speed_xy: f64,
    pub speed_up: f64,
    pub speed_down: f64,
    pub hover_throttle: f64,
}

/// What the position controller is asked to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Target {
    /// Hold / fly to a NED point with a heading.
    Position { pos: Vector3<f64>, yaw: f64 },
    /// Level attitude, descend at this speed (landing without position).
    LevelDescend { speed: f64, yaw: f64 },
}

pub struct Controller {
    pub gains: Gains,
    vel_pid: [Pid; 2],
    vz_pid: Pid,
    rate_pid: [Pid; 3],
}

/// What the controller flies on: the EKF's belief (NED, body FRD) and the gyro.
#[derive(Debug, Clone, Copy)]
pub struct NavState {
    pub pos: Vector3<f64>,
    pub vel: Vector3<f64>,
    pub att: UnitQuaternion<f64>,
    pub rates: Vector3<f64>,
}

/// The controller's outputs for the mixer.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Demand {
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
    pub throttle: f64,
}

impl Controller {
    pub fn new(gains: Gains) -> Controller {
        let (p, i, d) = gains.vel_xy;
        let rp = |k: usize| {
            Pid::new(
                gains.rate_rp[k].0,
                gains.rate_rp[k].1,
                gains.rate_rp[k].2,
                0.3,
            )
        };
        Controller {
            gains,
            vel_pid: [Pid::new(p, i, d, 3.0), Pid::new(p, i, d, 3.0)],
            vz_pid: Pid::new(gains.vel_z.0, gains.vel_z.1, 0.0, 6.0),
            rate_pid: [
                rp(0),
                rp(1),
                Pid::new(gains.rate_yaw.0, gains.rate_yaw.1, 0.0, 0.2),
            ],
        }
    }

    /// Clear every integrator (disarmed, landed).
    pub fn reset(&mut self) {
        self.vel_pid.iter_mut().for_each(Pid::reset);
        self.vz_pid.reset();
        self.rate_pid.iter_mut().for_each(Pid::reset);
    }

    /// One control step. `on_ground` freezes the horizontal and attitude integrators.
    pub fn update(&mut self, target: Target, est: &NavState, dt: f64, on_ground: bool) -> Demand {
        let NavState {
            pos,
            vel,
            att,
            rates,
        } = *est;
        let g = self.gains;
        let (roll, pitch, yaw) = att.euler_angles();
        let (acc_xy, vz_target, yaw_target) = match target {
            Target::Position { pos: p_t, yaw } => {
                let mut v_t = (p_t - pos) * g.pos_xy_p;
                let h = (v_t.x * v_t.x + v_t.y * v_t.y).sqrt();
                if h > g.speed_xy {
                    v_t.x *= g.speed_xy / h;
                    v_t.y *= g.speed_xy / h;
                }
                let vz = ((p_t.z - pos.z) * g.pos_z_p).clamp(-g.speed_up, g.speed_down);
                let ax = self.vel_pid[0].update(v_t.x - vel.x, dt, on_ground);
                let ay = self.vel_pid[1].update(v_t.y - vel.y, dt, on_ground);
                ([ax, ay], vz, yaw)
            }
            Target::LevelDescend { speed, yaw } => {
                self.vel_pid.iter_mut().for_each(Pid::reset);
                ([0.0, 0.0], speed, yaw)
            }
        };
        // Lean angles from the horizontal acceleration (ArduPilot's accel_to_lean_angles).
        let (sy, cy) = yaw.sin_cos();
        let a_fwd = acc_xy[0] * cy + acc_xy[1] * sy;
        let a_right = -acc_xy[0] * sy + acc_xy[1] * cy;
        let mut pitch_t = (-a_fwd / GRAVITY).atan();
        let mut roll_t = (a_right * pitch_t.cos() / GRAVITY).atan();
        pitch_t = pitch_t.clamp(-g.lean_max, g.lean_max);
        roll_t = roll_t.clamp(-g.lean_max, g.lean_max);
        // Vertical: velocity PID → acceleration (NED, down +) → collective.
        let az = self.vz_pid.update(vz_target - vel.z, dt, false);
        let tilt = (roll.cos() * pitch.cos()).max(0.5);
        let throttle = (g.hover_throttle * (GRAVITY - az) / GRAVITY / tilt).clamp(0.0, 1.0);
        // Attitude P → body rate targets.
        let rate_t = Vector3::new(
            g.ang_p[0] * (roll_t - roll),
            g.ang_p[1] * (pitch_t - pitch),
            (g.ang_p[2] * wrap_pi(yaw_target - yaw)).clamp(-1.5, 1.5),
        );
        let freeze = on_ground;
        let r = self.rate_pid[0].update(rate_t.x - rates.x, dt, freeze);
        let p = self.rate_pid[1].update(rate_t.y - rates.y, dt, freeze);
        let y = self.rate_pid[2].update(rate_t.z - rates.z, dt, freeze);
        Demand {
            roll: r.clamp(-1.0, 1.0),
            pitch: p.clamp(-1.0, 1.0),
            yaw: y.clamp(-0.5, 0.5),
            throttle,
        }
    }
}
