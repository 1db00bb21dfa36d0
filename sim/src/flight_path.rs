//! Kinematic flight paths: the scene's mission flown perfectly, for making frames without
//! physics (`vobench render`, renderer tests, VO sequences).
//!
//! The drone starts on the floor at the origin facing east (where the validator requires
//! take-off). Every move is a minimum-jerk (quintic) profile from rest to rest, the smooth
//! path a well-tuned position controller flies; moves are scaled so their peak speed is the
//! commanded one. A step with `at` starts at that time, from wherever the drone then is
//! (cutting a move short); otherwise it starts when the previous one ends. The body tilts as a
//! multirotor must to fly that path: its thrust axis (body z) along the acceleration plus
//! gravity, so its accelerometer reads thrust alone and its gyro the pitch and roll, and the
//! camera pitches with it (office_tour offline with the loop's sensors, VO seeds 0 / 1 / 2:
//! drift 4.2 / 0.64 / 0.44 % on a level body, 1.5 / 1.7 / 3.4 % tilted). How fast it can tilt is
//! left to the physics.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use scenes::{MissionStep, Scenario};

/// Peak climb speed of a take-off, m/s.
pub const TAKEOFF_SPEED: f64 = 1.0;
/// Peak descent speed of a landing, m/s (ArduPilot's LAND_SPEED default, 50 cm/s).
pub const LAND_SPEED: f64 = 0.5;
/// Peak speed of a minimum-jerk move is this times its mean speed.
const MIN_JERK_PEAK: f64 = 1.875;

/// Position and heading of the body at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    /// ENU position, m.
    pub position: [f64; 3],
    /// Heading about z, rad (ENU: 0 = east, π/2 = north).
    pub yaw: f64,
    /// ENU velocity, m/s.
    pub velocity: [f64; 3],
    /// ENU acceleration, m/s².
    pub accel: [f64; 3],
}

impl BodyState {
    /// World ← body transform: the heading's level body, tilted so its z is along the
    /// acceleration plus gravity (the thrust a multirotor needs for it).
    pub fn pose(&self) -> Isometry3<f64> {
        let level = crate::camera::level_body(self.position, self.yaw);
        let tilt = UnitQuaternion::rotation_between(&Vector3::z(), &self.specific_force())
            .unwrap_or_else(UnitQuaternion::identity);
        Isometry3::from_parts(level.translation, tilt * level.rotation)
    }

    /// What the thrust must give per kilogram (world, m/s²): the acceleration plus gravity,
    /// which is also what an accelerometer on the body reads.
    pub fn specific_force(&self) -> Vector3<f64> {
        Vector3::from(self.accel) + Vector3::new(0.0, 0.0, crate::physics::mjcf::GRAVITY)
    }
}

#[derive(Debug, Clone, Copy)]
struct Segment {
    t0: f64,
    duration: f64,
    from: BodyState,
    to_pos: [f64; 3],
    to_yaw: f64,
}

impl Segment {
    fn sample(&self, t: f64) -> BodyState {
        let (s, ds, dds) = if self.duration <= 0.0 {
            (1.0, 0.0, 0.0)
        } else {
            let tau = ((t - self.t0) / self.duration).clamp(0.0, 1.0);
            let s = tau.powi(3) * (10.0 - 15.0 * tau + 6.0 * tau * tau);
            let ds = 30.0 * tau * tau * (1.0 - tau).powi(2) / self.duration;
            let dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / self.duration.powi(2);
            (s, ds, dds)
        };
        let lerp = |a: f64, b: f64| a + (b - a) * s;
        let p = self.from.position;
        let q = self.to_pos;
        BodyState {
            position: [lerp(p[0], q[0]), lerp(p[1], q[1]), lerp(p[2], q[2])],
            yaw: lerp(self.from.yaw, self.to_yaw),
            velocity: [(q[0] - p[0]) * ds, (q[1] - p[1]) * ds, (q[2] - p[2]) * ds],
            accel: [
                (q[0] - p[0]) * dds,
                (q[1] - p[1]) * dds,
                (q[2] - p[2]) * dds,
            ],
        }
    }
    fn end(&self) -> f64 {
        self.t0 + self.duration
    }
}

/// The mission of a scene as a smooth trajectory of the body.
#[derive(Debug, Clone)]
pub struct FlightPath {
    segments: Vec<Segment>,
    start: BodyState,
}

impl FlightPath {
    /// The kinematic path of a (validated) scene's mission.
    pub fn from_scenario(s: &Scenario) -> FlightPath {
        let start = BodyState {
            position: [0.0; 3],
            yaw: 0.0,
            velocity: [0.0; 3],
            accel: [0.0; 3],
        };
        let mut path = FlightPath {
            segments: Vec::new(),
            start,
        };
        let mut t = 0.0f64;
        for step in &s.mission {
            let t0 = step.at().unwrap_or(t);
            // A step that starts early cuts the running move short: `state` follows the
            // latest segment that has begun.
            let from = path.state(t0);
            let from = BodyState {
                velocity: [0.0; 3],
                accel: [0.0; 3],
                ..from
            };
            let p = from.position;
            let (to_pos, to_yaw, duration) = match step {
                MissionStep::Takeoff { altitude, .. } => {
                    let to = [p[0], p[1], *altitude as f64];
                    (to, from.yaw, move_time(dist(p, to), TAKEOFF_SPEED))
                }
                MissionStep::Hold { duration, .. } => (p, from.yaw, *duration),
                MissionStep::Goto {
                    position, speed, ..
                } => {
                    let to = position.map(f64::from);
                    (to, from.yaw, move_time(dist(p, to), *speed as f64))
                }
                MissionStep::Yaw {
                    yaw_deg, rate_deg, ..
                } => {
                    // Turn the short way round.
                    let target = (*yaw_deg as f64).to_radians();
                    let mut d = (target - from.yaw).rem_euclid(std::f64::consts::TAU);
                    if d > std::f64::consts::PI {
                        d -= std::f64::consts::TAU;
                    }
                    let rate = (*rate_deg as f64).to_radians();
                    (p, from.yaw + d, move_time(d.abs(), rate))
                }
                MissionStep::Land { .. } => {
                    let to = [p[0], p[1], 0.0];
                    (to, from.yaw, move_time(p[2].max(0.0), LAND_SPEED))
                }
            };
            path.segments.push(Segment {
                t0,
                duration,
                from,
                to_pos,
                to_yaw,
            });
            t = t0 + duration;
        }
        path
    }

    /// Body state at sim time `t` seconds (before the mission: on the floor at the start;
    /// after it: where it ended, at rest).
    pub fn state(&self, t: f64) -> BodyState {
        let Some(seg) = self.segments.iter().rev().find(|s| s.t0 <= t) else {
            return self.start;
        };
        let mut st = seg.sample(t);
        if t >= seg.end() {
            st.velocity = [0.0; 3];
            st.accel = [0.0; 3];
        }
        st
    }

    /// The body's angular velocity at `t` (world, rad/s): the rate of its tilted attitude,
    /// over ±1 ms.
    pub fn angular_velocity(&self, t: f64) -> Vector3<f64> {
        let h = 1e-3;
        let (t0, t1) = ((t - h).max(0.0), t + h);
        let (r0, r1) = (
            self.state(t0).pose().rotation,
            self.state(t1).pose().rotation,
        );
        (r1 * r0.inverse()).scaled_axis() / (t1 - t0)
    }

    /// Sim time at which the last step ends, s.
    pub fn end_time(&self) -> f64 {
        self.segments.last().map_or(0.0, Segment::end)
    }

    /// Body velocity at `t` as a vector (convenience for sensors).
    pub fn velocity(&self, t: f64) -> Vector3<f64> {
        Vector3::from(self.state(t).velocity)
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Duration of a minimum-jerk move of `distance` whose peak speed is `speed`.
fn move_time(distance: f64, speed: f64) -> f64 {
    if speed <= 0.0 {
        return 0.0;
    }
    MIN_JERK_PEAK * distance / speed
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene(mission: &str) -> Scenario {
        let text = format!(
            r#"
name = "t"
duration = 100.0
[materials.m]
kind = "plain"
color = [0.5, 0.5, 0.5]
[world]
ceiling_height = 3.0
[[world.rooms]]
center = [0.0, 0.0]
size = [10.0, 10.0]
walls = "m"
floor = "m"
ceiling = "m"
{mission}
"#
        );
        scenes::load_str(&text, std::path::Path::new("t.toml")).unwrap()
    }

    #[test]
    fn takeoff_hold_land_is_smooth_and_ends_on_the_floor() {
        let p = FlightPath::from_scenario(&scene(
            "[[mission]]\naction = \"takeoff\"\naltitude = 1.2\n\
             [[mission]]\naction = \"hold\"\nduration = 10.0\n\
             [[mission]]\naction = \"land\"\n",
        ));
        let climb = 1.875 * 1.2 / TAKEOFF_SPEED;
        assert!((p.state(climb).position[2] - 1.2).abs() < 1e-6);
        assert!((p.state(climb + 5.0).position[2] - 1.2).abs() < 1e-6);
        // Peak climb speed is the take-off speed, reached half way.
        assert!((p.state(climb / 2.0).velocity[2] - TAKEOFF_SPEED).abs() < 1e-6);
        let end = p.end_time();
        assert!((end - (climb + 10.0 + 1.875 * 1.2 / LAND_SPEED)).abs() < 1e-6);
        assert_eq!(p.state(end + 1.0).position, [0.0, 0.0, 0.0]);
        // No jumps: positions 1 ms apart differ by at most peak speed × 1 ms.
        let mut t = 0.0;
        while t < end {
            let (a, b) = (p.state(t).position, p.state(t + 1e-3).position);
            assert!(dist(a, b) <= 1.0e-3 + 1e-6, "jump at {t}");
            t += 0.01;
        }
    }

    #[test]
    fn goto_and_yaw_reach_their_targets_the_short_way_round() {
        let p = FlightPath::from_scenario(&scene(
            "[[mission]]\naction = \"takeoff\"\naltitude = 1.0\n\
             [[mission]]\naction = \"goto\"\nposition = [2.0, 1.0, 1.5]\nspeed = 0.5\n\
             [[mission]]\naction = \"yaw\"\nyaw_deg = 270.0\nrate_deg = 30.0\n",
        ));
        let s = p.state(p.end_time());
        assert!(dist(s.position, [2.0, 1.0, 1.5]) < 1e-6);
        // 0 → 270° is -90° the short way.
        assert!(
            (s.yaw + std::f64::consts::FRAC_PI_2).abs() < 1e-6,
            "{}",
            s.yaw
        );
    }

    #[test]
    fn the_body_tilts_into_its_acceleration_and_the_accelerations_integrate_to_the_path() {
        let p = FlightPath::from_scenario(&scene(
            "[[mission]]\naction = \"takeoff\"\naltitude = 1.0\n\
             [[mission]]\naction = \"goto\"\nposition = [3.0, 0.0, 1.0]\nspeed = 1.0\n",
        ));
        // The goto east: find its strongest acceleration, then the body's z there.
        let (mut t_max, mut a_max) = (0.0, 0.0f64);
        let mut t = 0.0;
        while t < p.end_time() {
            let a = p.state(t).accel[0];
            if a > a_max {
                (t_max, a_max) = (t, a);
            }
            t += 0.01;
        }
        assert!(a_max > 0.3, "{a_max}");
        let st = p.state(t_max);
        let z = st.pose().rotation * Vector3::z();
        let want = (a_max / crate::physics::mjcf::GRAVITY).atan();
        assert!(
            (z.x.atan2(z.z) - want).abs() < 1e-6,
            "tilt {} want {want}",
            z.x.atan2(z.z)
        );
        assert!(z.y.abs() < 1e-9, "{z:?}");
        // At rest (hovering at the end) the body is level.
        let z_end = p.state(p.end_time() + 1.0).pose().rotation * Vector3::z();
        assert!((z_end - Vector3::z()).norm() < 1e-12, "{z_end:?}");
        // The acceleration is the velocity's rate (central difference, 1 ms).
        let h = 1e-3;
        let dv = (p.state(t_max + h).velocity[0] - p.state(t_max - h).velocity[0]) / (2.0 * h);
        assert!(
            (dv - a_max).abs() < 1e-4 * a_max.max(1.0),
            "{dv} vs {a_max}"
        );
        // Tilting forward then back: the pitch rate shows in the angular velocity (about y).
        let w = p.angular_velocity(t_max - 0.5);
        assert!(w.y.abs() > 1e-3 && w.x.abs() < 1e-9, "{w:?}");
    }

    #[test]
    fn a_step_with_at_cuts_the_running_move() {
        let p = FlightPath::from_scenario(&scene(
            "[[mission]]\naction = \"takeoff\"\naltitude = 2.0\n\
             [[mission]]\naction = \"land\"\nat = 1.0\n",
        ));
        let at1 = p.state(1.0).position[2];
        assert!(at1 > 0.0 && at1 < 2.0);
        assert!(p.state(1.5).position[2] < at1 + 1e-3);
        assert_eq!(p.state(100.0).position[2], 0.0);
    }
}
