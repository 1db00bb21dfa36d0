//! The MJCF model MuJoCo integrates: the scene's solids as static collision geoms (generated
//! from the same [`World`] the renderer draws, so the drone hits the wall it sees) and an
//! X-quad whose mass, inertia and rotor layout follow the scene's vehicle.
//!
//! Geom ids matter to the protocol: the world's solids come first, in `World::solids` order,
//! so the child's "deepest contact geom" is directly an index into `World::solids`. Each
//! solid's `group` is its role ([`role_group`]), so the child's contact mask says floor,
//! ceiling, wall or obstacle without a lookup.

use std::fmt::Write;

use scenes::VehicleParams;

use crate::world::{Role, Shape, World};

/// Standard gravity, m/s², as ArduPilot's `GRAVITY_MSS`.
pub const GRAVITY: f64 = 9.80665;

/// MuJoCo geom group of the drone's own geoms (never reported as contact).
pub const DRONE_GROUP: u32 = 5;

/// MuJoCo geom group (and contact-mask bit) of a solid's role.
pub fn role_group(role: Role) -> u32 {
    match role {
        Role::Floor => 0,
        Role::Ceiling => 1,
        Role::Wall => 2,
        Role::Obstacle => 3,
    }
}

/// One rotor of the X-quad, in ArduPilot's motor order (FRAME_CLASS=1, FRAME_TYPE=1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotor {
    /// Hub position in the body frame (FLU), m.
    pub pos: [f64; 3],
    /// True when the propeller spins counter-clockwise seen from above; its drag torque on
    /// the airframe is then clockwise (−z in FLU).
    pub ccw: bool,
}

/// The airframe derived from the scene's vehicle: dimensions, mass split, rotors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Airframe {
    pub params: VehicleParams,
    /// Half extents of the central body (frame, battery, electronics), m.
    pub body_half: [f64; 3],
    /// Propeller disc radius, m.
    pub prop_radius: f64,
    /// Rotors in ArduPilot's motor order 1..4 (servo channels 1..4).
    pub rotors: [Rotor; 4],
}

/// Contact time constant, s (MuJoCo keeps it at least two time steps).
const CONTACT_TIMECONST: f64 = 0.004;

/// Share of the take-off mass in the central body; the rest sits in the four motors, which
/// is what gives a quad its roll/pitch inertia.
const BODY_MASS_SHARE: f64 = 0.6;

impl Airframe {
    pub fn new(params: VehicleParams) -> Airframe {
        let l = params.arm_length as f64;
        let c = l * std::f64::consts::FRAC_1_SQRT_2;
        let z = 0.2 * l;
        // ArduPilot quad X: 1 front-right CCW, 2 back-left CCW, 3 front-left CW, 4 back-right CW.
        let rotor = |x: f64, y: f64, ccw| Rotor {
            pos: [x, y, z],
            ccw,
        };
        Airframe {
            params,
            body_half: [0.35 * l, 0.2 * l, 0.25 * l],
            prop_radius: 0.5 * l,
            rotors: [
                rotor(c, -c, true),
                rotor(-c, c, true),
                rotor(c, c, false),
                rotor(-c, -c, false),
            ],
        }
    }

    /// Height of the body origin above a floor it rests on, m.
    pub fn rest_height(&self) -> f64 {
        self.hull_half()[2]
    }

    /// Half extents of the collision box: the propeller discs' footprint, the body's height.
    pub fn hull_half(&self) -> [f64; 3] {
        let reach = self
            .rotors
            .iter()
            .map(|r| r.pos[0].abs().max(r.pos[1].abs()))
            .fold(0.0, f64::max)
            + self.prop_radius;
        [reach, reach, self.body_half[2]]
    }
}

/// The complete MJCF document for a world and an airframe, with the drone's body origin
/// starting at `start` (ENU, m).
pub fn build(world: &World, air: &Airframe, start: [f64; 3]) -> String {
    let p = &air.params;
    let mut x = String::with_capacity(8192);
    let _ = writeln!(x, r#"<mujoco model="vobench_quad">"#);
    let _ = writeln!(x, r#"  <compiler angle="radian" autolimits="true"/>"#);
    // Euler is one forward pass per step and treats the drag (joint damping) implicitly.
    let _ = writeln!(
        x,
        r#"  <option timestep="{}" gravity="0 0 {}" integrator="Euler"/>"#,
        1.0 / 1200.0,
        -GRAVITY
    );
    // Stiffer contacts than MuJoCo's default (time constant 20 ms): a drone hitting a wall at
    // a few m/s then sinks in about a centimetre, not several.
    let _ = writeln!(
        x,
        r#"  <default><geom solref="{CONTACT_TIMECONST} 1"/></default>"#
    );
    let _ = writeln!(x, r#"  <custom>"#);
    let _ = writeln!(
        x,
        r#"    <numeric name="drag_linear" data="{}"/>"#,
        p.drag_linear
    );
    let _ = writeln!(
        x,
        r#"    <numeric name="drag_angular" data="{}"/>"#,
        p.drag_angular
    );
    let _ = writeln!(x, r#"  </custom>"#);
    let _ = writeln!(x, r#"  <worldbody>"#);
    for (i, s) in world.solids.iter().enumerate() {
        let g = role_group(s.role);
        match s.shape {
            Shape::Box { center, half, yaw } => {
                let _ = writeln!(
                    x,
                    r#"    <geom name="solid{i}" type="box" group="{g}" pos="{} {} {}" size="{} {} {}" euler="0 0 {}"/>"#,
                    center[0], center[1], center[2], half[0], half[1], half[2], yaw
                );
            }
            Shape::Cylinder {
                center,
                radius,
                z0,
                z1,
            } => {
                let _ = writeln!(
                    x,
                    r#"    <geom name="solid{i}" type="cylinder" group="{g}" pos="{} {} {}" size="{} {}"/>"#,
                    center[0],
                    center[1],
                    (z0 + z1) / 2.0,
                    radius,
                    (z1 - z0) / 2.0
                );
            }
        }
    }
    let m = p.mass as f64;
    let [bx, by, bz] = air.body_half;
    let _ = writeln!(
        x,
        r#"    <body name="drone" pos="{} {} {}">"#,
        start[0], start[1], start[2]
    );
    let _ = writeln!(x, r#"      <freejoint name="root"/>"#);
    // Mass and inertia come from the frame and rotor geoms, which do not collide; one
    // massless box around the propeller discs does (a single box-box test per nearby solid
    // keeps a physics step cheap).
    let _ = writeln!(
        x,
        r#"      <geom name="frame" type="box" group="{DRONE_GROUP}" contype="0" conaffinity="0" size="{bx} {by} {bz}" mass="{}"/>"#,
        BODY_MASS_SHARE * m
    );
    let [hx, hy, hz] = air.hull_half();
    let _ = writeln!(
        x,
        r#"      <geom name="hull" type="box" group="{DRONE_GROUP}" size="{hx} {hy} {hz}" mass="0"/>"#
    );
    let rotor_mass = (1.0 - BODY_MASS_SHARE) * m / 4.0;
    for (i, r) in air.rotors.iter().enumerate() {
        let [rx, ry, rz] = r.pos;
        let _ = writeln!(
            x,
            r#"      <geom name="rotor{i}" type="cylinder" group="{DRONE_GROUP}" contype="0" conaffinity="0" pos="{rx} {ry} {rz}" size="{} 0.005" mass="{rotor_mass}"/>"#,
            air.prop_radius
        );
        let _ = writeln!(x, r#"      <site name="rotor{i}" pos="{rx} {ry} {rz}"/>"#);
    }
    let _ = writeln!(x, r#"      <site name="imu" pos="0 0 0"/>"#);
    // The rangefinder looks straight down the body's −z axis from the body origin.
    let _ = writeln!(
        x,
        r#"      <site name="rangefinder" pos="0 0 0" zaxis="0 0 -1"/>"#
    );
    let _ = writeln!(x, r#"    </body>"#);
    let _ = writeln!(x, r#"  </worldbody>"#);
    let _ = writeln!(x, r#"  <actuator>"#);
    let k = p.torque_per_thrust as f64;
    for (i, r) in air.rotors.iter().enumerate() {
        // Thrust along the rotor's +z; the propeller's drag torque opposes its spin.
        let yaw = if r.ccw { -k } else { k };
        let _ = writeln!(
            x,
            r#"    <motor name="motor{i}" site="rotor{i}" gear="0 0 1 0 0 {yaw}"/>"#
        );
    }
    let _ = writeln!(x, r#"  </actuator>"#);
    let _ = writeln!(x, r#"  <sensor>"#);
    let _ = writeln!(x, r#"    <accelerometer name="accel" site="imu"/>"#);
    let _ = writeln!(x, r#"    <gyro name="gyro" site="imu"/>"#);
    let _ = writeln!(x, r#"    <rangefinder name="range" site="rangefinder"/>"#);
    let _ = writeln!(x, r#"  </sensor>"#);
    let _ = writeln!(x, r#"</mujoco>"#);
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn x250() -> VehicleParams {
        scenes::VEHICLE_PRESETS[0].1
    }

    #[test]
    fn rotors_follow_ardupilot_quad_x_order() {
        let a = Airframe::new(x250());
        // Motor 1 front-right, 2 back-left, 3 front-left, 4 back-right (FLU: +y is left).
        let quadrant: Vec<(bool, bool)> = a
            .rotors
            .iter()
            .map(|r| (r.pos[0] > 0.0, r.pos[1] > 0.0))
            .collect();
        assert_eq!(
            quadrant,
            vec![(true, false), (false, true), (true, true), (false, false)]
        );
        assert_eq!(
            a.rotors.map(|r| r.ccw),
            [true, true, false, false],
            "1,2 CCW; 3,4 CW"
        );
        for r in a.rotors {
            let d = (r.pos[0].powi(2) + r.pos[1].powi(2)).sqrt();
            assert!((d - 0.125).abs() < 1e-12);
        }
    }

    #[test]
    fn solids_come_first_with_their_role_as_group() {
        let s = scenes::load_file(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/office_hover.toml"),
        )
        .unwrap();
        let w = World::from_scenario(&s);
        let xml = build(&w, &Airframe::new(x250()), [0.0, 0.0, 1.0]);
        let first_geoms: Vec<&str> = xml
            .lines()
            .filter(|l| l.contains("<geom name="))
            .take(w.solids.len())
            .collect();
        for (i, (line, solid)) in first_geoms.iter().zip(&w.solids).enumerate() {
            assert!(line.contains(&format!(r#"name="solid{i}""#)), "{line}");
            let g = role_group(solid.role);
            assert!(line.contains(&format!(r#"group="{g}""#)), "{line}");
        }
        assert_eq!(xml.matches("<motor ").count(), 4);
    }
}
