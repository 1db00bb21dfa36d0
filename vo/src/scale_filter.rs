//! Metric scale kept by a filter: once a map has a scale (from the rangefinder or the
//! accelerometer window, [`crate::imu_scale`]), a small Kalman filter carries the body's
//! world velocity (m/s), the log of the map's metres per unit and a constant world
//! acceleration error (accelerometer bias, a tilted gravity) from frame to frame. The
//! accelerometer moves the velocity; every tracked frame's camera displacement in the map
//! (units) against the velocity's (metres) corrects the scale.
//!
//! Why a filter beside the window fit: the window fits a start velocity afresh every time, so
//! on a leg flown at constant speed it learns nothing, and a map that changes its scale after
//! a corner (new points triangulated from little baseline) keeps its old scale for the whole
//! leg. The filter remembers the velocity the accelerometer saw the leg start with, so a
//! steady leg still says how many metres a unit is — and the scale's random walk lets it
//! follow a map that bends.
//!
//! The output (metres) is the sum of the map's steps, each at the scale of its time. What
//! the filter learns later also corrects the steps already summed, as far as their error is
//! correlated with the state's: the output is carried like a part of the state that is never
//! predicted, a fixed-interval smoother of the scale at the cost of a 3×7 cross-covariance.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};

use crate::imu_scale::{G, integrable, integrate_step, pull_toward};
use crate::pipeline::ImuSample;

type State = SVector<f64, 7>;
type Cov = SMatrix<f64, 7, 7>;

/// Velocity process noise, m/s per √s: the accelerometer's own noise is a few mm/s per √s;
/// the rest is the error of the rotation it is turned into the world with.
const VEL_NOISE: f64 = 0.025;
/// Random walk of the world acceleration error, m/s² per √s. The default IMU's bias walks by
/// 3 mm/s² per √s, but the map's up wanders more: hovering at wall_approach's wall the error
/// grew by 5 cm/s² in 15 s (a third of a degree of tilt). At 3 mm/s² per √s the filter
/// put that into the velocity and then the scale (+33 % over the approach, on a map that kept
/// its scale within 1 %); between 0.015 and 0.03 the suite's scenes fly alike.
const ACCEL_ERR_WALK: f64 = 0.02;
/// And per √radian turned: a bias fixed in the body turns with it in the world, and a
/// rotation a tenth of a degree off puts 2 cm/s² of gravity into the horizontal.
const ACCEL_ERR_PER_RAD: f64 = 0.02;
/// Per frame, the integrated rotation is pulled this fraction of the way to the map's: the
/// gyro is smooth, the map's rotation is drift-free. At the window fit's 0.02 a pitch the
/// map got wrong while the drone tilted to accelerate leaked gravity into the velocity
/// (wall_approach: 0.65 m/s against a true 0.5).
const ROTATION_BLEND: f64 = 0.002;
/// Random walk of the log scale per keyframe: new points come from the map as it is, so its
/// scale moves when keyframes are made, not with time.
const SCALE_WALK_PER_KEYFRAME: f64 = 0.005;
/// And per √radian of heading turned: a turn replaces the map's points with ones triangulated
/// from the few centimetres the camera swings on its mount, and office_tour's map changed its
/// scale by 4–33 % over a 90° corner in the loop, ×1.4–2.25 offline (turned on the spot), and
/// stays within 1–2 % along each leg. Heading only: a flown drone's roll and pitch wobble, and
/// its pitching as it speeds up, bring no new scenery, and counting them (0.35 per √radian of
/// any rotation) loosened the scale all the time in the loop (8 of 15 flights passed). At 0.2
/// per √radian of any rotation the filter took 5–10 s of the next leg to learn a corner's
/// rescale offline; at 0.4 of heading yaw_in_place's hover turns, with no leg after them to
/// learn from, let the scale wander (3 of 10 flights failed).
const SCALE_WALK_PER_HEADING_RAD: f64 = 0.3;
/// 1σ of a frame's camera displacement in the map, as a fraction of the median depth: the
/// innovations office_tour's map gives are 1–3 × 10⁻⁴ of it; this allows for the runs in
/// which a keyframe's adjustment moves the poses after it.
const DISPLACEMENT_SIGMA_OF_DEPTH: f64 = 0.001;
/// 1σ of the velocity the filter starts a map with beyond its scale's error, m/s (the map's
/// velocity over a quarter second of frames; the drone may be accelerating).
const START_VEL_SIGMA: f64 = 0.1;
/// And where the map has placed fewer than two frames in a row, m/s.
const UNKNOWN_VEL_SIGMA: f64 = 1.0;
/// 1σ of the world acceleration error it starts with, m/s².
const START_ACCEL_ERR_SIGMA: f64 = 0.03;
/// A frame displacement whose normalised innovation is beyond this is not used (a keyframe's
/// adjustment, a re-placed pose): it would pull the scale by far more than it tells.
const GATE_CHI2: f64 = 16.0;

/// The frame a new step starts from.
#[derive(Clone, Copy, Debug)]
struct Last {
    t_us: u64,
    r_wb: Rotation3<f64>,
    /// Camera position (units) and body offset from the camera (metres, world), where the
    /// map placed the camera at this frame.
    cam: Option<(Vector3<f64>, Vector3<f64>)>,
}

/// The filter for one map. State: velocity (3), log metres per unit (1), world acceleration
/// error (3).
#[derive(Clone, Debug, Default)]
pub struct ScaleFilter {
    x: State,
    p: Cov,
    started: bool,
    last: Option<Last>,
    /// Relative 1σ the filter was started with: it answers only once it knows better.
    start_rel: f64,
    /// The last few measured camera positions (time, units, lever), for a start velocity.
    recent: VecDeque<(u64, Vector3<f64>, Vector3<f64>)>,
    /// The error the scale has put into the output since the filter started (metres): its
    /// covariance, and its cross-covariance with the state's error. Each output step is
    /// scaled by the estimate of its time; a later measurement corrects the steps that
    /// follow and, through this cross-covariance, the ones already taken (`out_fix`), and
    /// this accounts for exactly that — where a linear sum of every step's doubt claimed a
    /// 3σ of 7 m against a true error of 0.2 m on office_tour, and the flight controller's
    /// EKF stopped listening to the VO.
    out_var: Matrix3<f64>,
    out_cross: SMatrix<f64, 3, 7>,
    /// The correction the output has not yet taken (metres, see [`Self::take_output_fix`]):
    /// after a corner the map has new units and the filter learns them over seconds of the
    /// next leg, whose first steps were placed at the old scale (offline office_tour: legs
    /// 5–7 % short, drift 1.2–2.9 % of distance; with the correction 0.5–1.4 %).
    out_fix: Vector3<f64>,
}

/// Frames whose camera positions give the start velocity.
const START_VEL_FRAMES: usize = 8;

/// What one frame tells the filter (see [`ScaleFilter::observe`]).
pub struct FrameMotion<'a> {
    pub t_us: u64,
    pub imu: &'a [ImuSample],
    pub held: Option<ImuSample>,
    /// Rotation world ← body from the map or the hold; camera position (units) and the body's
    /// offset from the camera (metres, world); `measured` where the map placed the camera
    /// itself (not held through a turn).
    pub pose: Option<(Matrix3<f64>, Vector3<f64>, Vector3<f64>)>,
    pub measured: bool,
    /// The map's up (unit) and median depth (units).
    pub up: Vector3<f64>,
    pub depth: f64,
    /// Keyframe parallax against the keyframe threshold (0 without a keyframe, 1 a full one).
    pub keyframe: f64,
}

impl ScaleFilter {
    /// Forget everything (a new map has new units).
    pub fn clear(&mut self) {
        *self = Self::default();
    }

    /// Whether the filter carries a scale for this map.
    pub fn started(&self) -> bool {
        self.started
    }

    /// Start with a scale (metres per unit, relative 1σ) and the body velocity the map has
    /// shown over its last few frames.
    pub fn start(&mut self, metres_per_unit: f64, rel: f64) {
        // The map's velocity in metres is off by the scale's own error: v = u·s, so
        // dv/dlog s = v. Without that correlation a drone already at speed when its scale
        // arrives may trade one for the other (at constant speed only v/s is seen).
        let (velocity, vel_sigma) = match (self.recent.front(), self.recent.back()) {
            (Some(a), Some(b)) if b.0 > a.0 => (
                ((b.1 - a.1) * metres_per_unit + (b.2 - a.2)) / ((b.0 - a.0) as f64 * 1e-6),
                START_VEL_SIGMA,
            ),
            _ => (Vector3::zeros(), UNKNOWN_VEL_SIGMA),
        };
        self.x = State::zeros();
        self.x.fixed_rows_mut::<3>(0).copy_from(&velocity);
        self.x[3] = metres_per_unit.ln();
        self.p = Cov::zeros();
        for k in 0..3 {
            self.p[(k, k)] = vel_sigma * vel_sigma;
            self.p[(4 + k, 4 + k)] = START_ACCEL_ERR_SIGMA * START_ACCEL_ERR_SIGMA;
        }
        let dv = velocity * rel;
        let vv = self.p.fixed_view::<3, 3>(0, 0) + dv * dv.transpose();
        self.p.fixed_view_mut::<3, 3>(0, 0).copy_from(&vv);
        self.p
            .fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&(velocity * rel * rel));
        self.p
            .fixed_view_mut::<1, 3>(3, 0)
            .copy_from(&(velocity * rel * rel).transpose());
        self.p[(3, 3)] = rel * rel;
        self.start_rel = rel;
        self.started = true;
        self.restart_output();
    }

    /// The metres of a camera displacement of `d_map` units at the scale in use, and the
    /// output error that scale's doubt adds (see [`Self::output_variance`]).
    pub fn output_step(&mut self, d_map: &Vector3<f64>) -> Vector3<f64> {
        let s = self.x[3].exp();
        // Output error e' = e + g (ρ̂ − ρ), g = s d: the step is off by the scale's error.
        let g = d_map * s;
        let p_rho = self.p.row(3).into_owned();
        let c_rho = self.out_cross.column(3).into_owned();
        self.out_var +=
            g * c_rho.transpose() + c_rho * g.transpose() + g * g.transpose() * self.p[(3, 3)];
        self.out_cross += g * p_rho;
        g
    }

    /// The output is about to be placed afresh from the map's reference frame: what the
    /// scale put into it so far is replaced.
    pub fn restart_output(&mut self) {
        self.out_var = Matrix3::zeros();
        self.out_cross = SMatrix::zeros();
        self.out_fix = Vector3::zeros();
    }

    /// The correction (metres) the output's past steps want from the measurements since the
    /// last call; taken once.
    pub fn take_output_fix(&mut self) -> Vector3<f64> {
        std::mem::take(&mut self.out_fix)
    }

    /// A measurement (innovation `y`, Jacobian `h`, inverse innovation covariance `s_inv`)
    /// corrects the output as the output were part of the state: by its error's regression
    /// on the innovation, −E[e_o | y] = C_ox Hᵀ S⁻¹ y with C_ox = `out_cross` before the
    /// update (whose own update is the same either way). Steps whose error the scale walk
    /// has since decorrelated from the state's (before a corner) are moved little.
    fn fix_output<const M: usize>(
        &mut self,
        h: &SMatrix<f64, M, 7>,
        s_inv: &SMatrix<f64, M, M>,
        y: &SVector<f64, M>,
    ) {
        let ch = self.out_cross * h.transpose();
        self.out_fix += ch * (s_inv * y);
        self.out_var -= ch * s_inv * ch.transpose();
    }

    /// Covariance of the error the scale has put into the output since the start, m².
    pub fn output_variance(&self) -> Matrix3<f64> {
        self.out_var
    }

    /// A scale measured elsewhere (the rangefinder): fused as a measurement of the log scale.
    pub fn fuse_scale(&mut self, metres_per_unit: f64, rel: f64) {
        if !(self.started && metres_per_unit > 0.0 && rel > 0.0) {
            return;
        }
        let mut h = SMatrix::<f64, 1, 7>::zeros();
        h[3] = 1.0;
        let y = metres_per_unit.ln() - self.x[3];
        let s = self.p[(3, 3)] + rel * rel;
        self.fix_output(
            &h,
            &SMatrix::<f64, 1, 1>::new(1.0 / s),
            &SVector::<f64, 1>::new(y),
        );
        let k = self.p * h.transpose() / s;
        self.x += k * y;
        let i_kh = Cov::identity() - k * h;
        self.p = i_kh * self.p;
        self.out_cross *= i_kh.transpose();
        self.symmetrise();
    }

    /// The scale (metres per unit) and its relative 1σ, once the filter knows it better than
    /// it was started with.
    pub fn estimate(&self) -> Option<(f64, f64)> {
        let rel = self.p[(3, 3)].max(0.0).sqrt();
        (self.started && rel < 0.9 * self.start_rel).then(|| (self.x[3].exp(), rel))
    }

    /// The scale (metres per unit) and its relative 1σ, whatever the filter knows.
    pub fn scale(&self) -> Option<(f64, f64)> {
        self.started
            .then(|| (self.x[3].exp(), self.p[(3, 3)].max(0.0).sqrt()))
    }

    /// The filter's velocity, m/s, world.
    pub fn velocity(&self) -> Option<Vector3<f64>> {
        self.started.then(|| self.x.fixed_rows::<3>(0).into_owned())
    }

    /// One frame: predict with the IMU since the last frame, then correct with the map's
    /// camera displacement where both frames were placed by the map.
    pub fn observe(&mut self, f: &FrameMotion) {
        let Some((r_wb, cam, lever)) = f.pose else {
            // No rotation to put the accelerometer in the world with: start the step afresh.
            self.last = None;
            return;
        };
        let r_map = Rotation3::from_matrix_unchecked(r_wb);
        let here = f.measured.then_some((cam, lever));
        match here {
            Some((c, l)) => {
                if self.recent.len() == START_VEL_FRAMES {
                    self.recent.pop_front();
                }
                self.recent.push_back((f.t_us, c, l));
            }
            None => self.recent.clear(),
        }
        let Some(last) = self
            .last
            .filter(|l| integrable(f.imu, f.held, l.t_us, f.t_us))
        else {
            self.last = Some(Last {
                t_us: f.t_us,
                r_wb: r_map,
                cam: here,
            });
            return;
        };
        let dt = (f.t_us - last.t_us) as f64 * 1e-6;
        let (dv, dp, r_end) =
            integrate_step(f.imu, f.held, last.r_wb, last.t_us, f.t_us, &(-G * f.up));
        self.last = Some(Last {
            t_us: f.t_us,
            r_wb: pull_toward(r_end, &r_map, ROTATION_BLEND),
            cam: here,
        });
        if !self.started {
            return;
        }
        let turned = (last.r_wb.inverse() * r_end).angle();
        let heading = heading_change(&last.r_wb, &r_end, &f.up).unwrap_or(turned);
        self.predict(dt, &dv, f.keyframe, turned, heading);
        if let (Some((c0, l0)), Some((c1, l1))) = (last.cam, here) {
            self.update(dt, &dv, &dp, &(c1 - c0), &(l1 - l0), f.depth);
        }
    }

    /// `turned`: the body's rotation over the step, rad; `heading`: its heading change about up.
    fn predict(&mut self, dt: f64, dv: &Vector3<f64>, keyframe: f64, turned: f64, heading: f64) {
        let e = self.x.fixed_rows::<3>(4).into_owned();
        let v = self.x.fixed_rows::<3>(0) + dv - e * dt;
        self.x.fixed_rows_mut::<3>(0).copy_from(&v);
        let mut f = Cov::identity();
        f.fixed_view_mut::<3, 3>(0, 4)
            .copy_from(&(-Matrix3::identity() * dt));
        let mut q = Cov::zeros();
        for k in 0..3 {
            q[(k, k)] = VEL_NOISE * VEL_NOISE * dt;
            q[(4 + k, 4 + k)] =
                ACCEL_ERR_WALK * ACCEL_ERR_WALK * dt + ACCEL_ERR_PER_RAD.powi(2) * turned;
        }
        q[(3, 3)] = SCALE_WALK_PER_KEYFRAME.powi(2) * keyframe
            + SCALE_WALK_PER_HEADING_RAD.powi(2) * heading;
        self.p = f * self.p * f.transpose() + q;
        self.out_cross *= f.transpose();
    }

    /// The camera moved `d_map` units over `dt` while the IMU integrated `dv`, `dp` (from rest)
    /// and the lever turned by `d_lever`. With v the velocity at the step's end, the body moved
    /// `v dt − dv dt + dp + ½ e dt²` metres.
    fn update(
        &mut self,
        dt: f64,
        dv: &Vector3<f64>,
        dp: &Vector3<f64>,
        d_map: &Vector3<f64>,
        d_lever: &Vector3<f64>,
        depth: f64,
    ) {
        let v = self.x.fixed_rows::<3>(0).into_owned();
        let e = self.x.fixed_rows::<3>(4).into_owned();
        let inv_s = (-self.x[3]).exp();
        let moved_m = v * dt - dv * dt + dp + e * (0.5 * dt * dt) - d_lever;
        let pred = moved_m * inv_s;
        let mut h = SMatrix::<f64, 3, 7>::zeros();
        h.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Matrix3::identity() * (dt * inv_s)));
        h.fixed_view_mut::<3, 1>(0, 3).copy_from(&(-pred));
        h.fixed_view_mut::<3, 3>(0, 4)
            .copy_from(&(Matrix3::identity() * (0.5 * dt * dt * inv_s)));
        let sigma = DISPLACEMENT_SIGMA_OF_DEPTH * depth;
        let r = Matrix3::identity() * (sigma * sigma);
        let s = h * self.p * h.transpose() + r;
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        let y = d_map - pred;
        if (y.transpose() * s_inv * y)[0] > GATE_CHI2 {
            return;
        }
        self.fix_output(&h, &s_inv, &y);
        let k = self.p * h.transpose() * s_inv;
        self.x += k * y;
        let i_kh = Cov::identity() - k * h;
        // Joseph form: the scale's variance gets small and must stay positive.
        self.p = i_kh * self.p * i_kh.transpose() + k * r * k.transpose();
        self.out_cross *= i_kh.transpose();
        self.symmetrise();
    }

    fn symmetrise(&mut self) {
        self.p = (self.p + self.p.transpose()) * 0.5;
    }
}

/// The angle between the body's forward axes at `a` and `b` seen from above (`up`, unit), rad;
/// `None` where either points (nearly) along up.
fn heading_change(a: &Rotation3<f64>, b: &Rotation3<f64>, up: &Vector3<f64>) -> Option<f64> {
    let flat = |r: &Rotation3<f64>| {
        let x = r * Vector3::x();
        x - up * x.dot(up)
    };
    let (fa, fb) = (flat(a), flat(b));
    (fa.norm() > 1e-6 && fb.norm() > 1e-6).then(|| fa.angle(&fb))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A level body flown along world x with acceleration `acc(t)` from rest, yawing at
    /// `yaw_rate(t)` about up (z), seen by a map whose unit is `unit(t)` metres: each frame's
    /// map displacement is the true one over the unit of its time. 400 Hz IMU, 30 frames per
    /// second, a keyframe every 5 frames. The filter starts at `start` s with the true scale
    /// times `factor` and doubt `rel`. Returns the filter and its estimates per frame (time,
    /// metres per unit, relative 1σ).
    fn fly(
        acc: impl Fn(f64) -> f64,
        yaw_rate: impl Fn(f64) -> f64,
        unit: impl Fn(f64) -> f64,
        (start, factor, rel): (f64, f64, f64),
        secs: f64,
    ) -> (ScaleFilter, Vec<(f64, f64, f64)>) {
        let (f, est, _) = fly_output(acc, yaw_rate, unit, (start, factor, rel), secs, 1.0);
        (f, est)
    }

    /// The output (metres) since the start summed from each frame's step and the filter's
    /// corrections, the same without the corrections, and the true distance flown.
    struct Output {
        fixed: f64,
        unfixed: f64,
        truth: f64,
    }

    /// [`fly`], with the output placed as the pipeline places it, in a map whose median
    /// depth is `depth` units (which sets the doubt of a frame's displacement).
    fn fly_output(
        acc: impl Fn(f64) -> f64,
        yaw_rate: impl Fn(f64) -> f64,
        unit: impl Fn(f64) -> f64,
        (start, factor, rel): (f64, f64, f64),
        secs: f64,
        depth: f64,
    ) -> (ScaleFilter, Vec<(f64, f64, f64)>, Output) {
        const H: f64 = 2.5e-3;
        let mut f = ScaleFilter::default();
        let mut output = Output {
            fixed: 0.0,
            unfixed: 0.0,
            truth: 0.0,
        };
        let (mut v, mut x, mut yaw, mut map_x) = (0.0, 0.0, 0.0f64, 0.0);
        let (mut held, mut out, mut imu_t) = (None, Vec::new(), 0.0f64);
        for frame in 0..(secs * 30.0) as u32 {
            let t = f64::from(frame) / 30.0;
            let x0 = x;
            // The truth (and the IMU's samples) up to this frame, each sample's rates held.
            let mut batch = Vec::new();
            while imu_t <= t + 1e-9 {
                let (a, w) = (acc(imu_t), yaw_rate(imu_t));
                let r = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
                batch.push(ImuSample {
                    t_us: (imu_t * 1e6).round() as u64,
                    gyro: [0.0, 0.0, w],
                    accel: (r.inverse() * Vector3::new(a, 0.0, G)).into(),
                });
                x += v * H + 0.5 * a * H * H;
                v += a * H;
                yaw += w * H;
                imu_t += H;
            }
            let step = (x - x0) / unit(t);
            map_x += step;
            let started = f.started();
            if !started && t >= start {
                f.start(unit(t) * factor, rel);
            }
            let r_wb = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw).into_inner();
            f.observe(&FrameMotion {
                t_us: (t * 1e6).round() as u64,
                imu: &batch,
                held,
                pose: Some((r_wb, Vector3::new(map_x, 0.0, 0.0), Vector3::zeros())),
                measured: true,
                up: Vector3::z(),
                depth,
                keyframe: if frame % 5 == 0 { 1.0 } else { 0.0 },
            });
            if let Some((m, r)) = f.estimate() {
                out.push((t, m, r));
            }
            if started {
                let fix = f.take_output_fix().x;
                let placed = f.output_step(&Vector3::new(step, 0.0, 0.0)).x;
                output.fixed += fix + placed;
                output.unfixed += placed;
                output.truth += x - x0;
            }
            held = batch.last().copied().or(held);
        }
        (f, out, output)
    }

    /// A leg from rest at `t0`: 1 m/s² for half a second, a cruise at 0.5 m/s, and a stop.
    fn leg(t0: f64) -> impl Fn(f64) -> f64 {
        move |t| match t - t0 {
            d if (0.0..0.5).contains(&d) => 1.0,
            d if (1.5..2.0).contains(&d) => -1.0,
            _ => 0.0,
        }
    }

    /// A 90° yaw on the spot over 0.5–1.5 s (rad/s)…
    fn quarter_turn(t: f64) -> f64 {
        if (0.5..1.5).contains(&t) {
            std::f64::consts::FRAC_PI_2
        } else {
            0.0
        }
    }

    /// …that leaves the map a third larger in its units (metres per unit).
    fn unit_after_turn(t: f64) -> f64 {
        if t < 1.0 { 0.30 } else { 0.40 }
    }

    #[test]
    fn a_map_rescaled_by_a_turn_is_relearned_at_the_next_legs_start() {
        // A 90° yaw on the spot (0.5–1.5 s) leaves the map a third larger in its units: the
        // next leg (from 2 s) must read the new scale, the one before the old.
        let (f, _) = fly(
            leg(2.0),
            quarter_turn,
            unit_after_turn,
            (0.2, 1.0, 0.03),
            4.5,
        );
        let (m, rel) = f.scale().expect("started");
        assert!((m / 0.40 - 1.0).abs() < 0.03, "{m} ± {rel}");
        assert!((m / 0.40).ln().abs() < 3.0 * rel, "{m} ± {rel}");
    }

    #[test]
    fn a_leg_placed_on_a_wrong_scale_is_corrected_once_the_scale_is_learnt() {
        // A turn on the spot leaves the map a third larger in its units; the next leg's first
        // steps are placed at the old scale, a quarter short, until its start teaches the
        // filter the new one (slowly: a map of distant points, each frame's displacement
        // doubtful). What it learns then re-places those steps too.
        let (f, _, out) = fly_output(
            leg(2.0),
            quarter_turn,
            unit_after_turn,
            (0.2, 1.0, 0.03),
            4.5,
            5.0,
        );
        let (err, unfixed) = (out.fixed - out.truth, out.unfixed - out.truth);
        assert!(out.truth > 0.7, "{}", out.truth);
        assert!(unfixed.abs() > 0.01, "{unfixed}");
        assert!(err.abs() < 0.4 * unfixed.abs(), "{err} vs {unfixed}");
        // And the output's doubt still covers what is left.
        let sigma = f.output_variance()[(0, 0)].sqrt();
        assert!(err.abs() < 3.0 * sigma, "{err} vs σ {sigma}");
    }

    #[test]
    fn a_hovering_body_gives_no_scale_beyond_its_start() {
        // Nothing moves: the map's displacement says nothing about its unit.
        let (f, est) = fly(|_| 0.0, |_| 0.0, |_| 0.3, (0.2, 1.0, 0.05), 4.0);
        assert!(est.is_empty(), "{:?}", est.last());
        assert!(f.velocity().unwrap().norm() < 0.01);
    }

    #[test]
    fn a_wrong_start_is_corrected_by_the_accelerometer() {
        // Started 15 % off with a 20 % doubt: a leg's start and stop pull it in (the rest is
        // the doubt the accelerometer's own error leaves).
        let (_, est) = fly(leg(0.5), |_| 0.0, |_| 0.3, (0.2, 1.15, 0.2), 3.0);
        let &(_, m, rel) = est.last().expect("an estimate");
        assert!((m / 0.3 - 1.0).abs() < 0.05, "{m} ± {rel}");
        assert!(rel < 0.05, "{rel}");
        assert!((m / 0.3).ln().abs() < 3.0 * rel, "{m} ± {rel}");
    }

    #[test]
    fn the_output_doubts_only_the_steps_flown_before_the_scale_was_known() {
        // 15 % off at 20 % doubt, then a leg that corrects it: steps placed before the
        // correction carry their error for good, steps after it add almost nothing.
        let mut f = ScaleFilter::default();
        f.start(0.3, 0.2);
        f.output_step(&Vector3::new(1.0, 0.0, 0.0));
        let before = f.output_variance()[(0, 0)].sqrt();
        assert!((before - 0.3 * 0.2).abs() < 1e-9, "{before}");
        let (mut f, _) = fly(leg(0.5), |_| 0.0, |_| 0.3, (0.2, 1.15, 0.2), 3.0);
        let fixed = f.output_variance()[(0, 0)];
        for _ in 0..10 {
            f.output_step(&Vector3::new(0.3, 0.0, 0.0));
        }
        let after = f.output_variance()[(0, 0)];
        let rel = f.scale().unwrap().1;
        // Ten steps of 0.3 units at the corrected scale: about rel × 1 m more, not 20 %.
        assert!(
            (after.sqrt() - fixed.sqrt()) < 1.5 * rel * 1.0,
            "{fixed} -> {after}, rel {rel}"
        );
    }
}
