//! Flight dynamics against physics: hover, climb, sink, free fall, landing, walls, ray cast.
//! Every test drives the real MuJoCo child.

mod physics_common;

use nalgebra::{UnitQuaternion, Vector3};
use physics_common::{FRAME_US, hovering, quad, room};
use sim::frames;
use sim::physics::{GRAVITY, Pose};
use sim::world::{Role, World};

#[test]
fn hover_pwm_holds_altitude_for_five_seconds() {
    let s = room("", "");
    let mut q = hovering(&s, [0.0, 0.0, 1.5]);
    let h = q.hover_pwm();
    assert!((1400.0..1700.0).contains(&h), "hover PWM {h}");
    let mut max_vz: f64 = 0.0;
    for _ in 0..6000 {
        let st = q.step([h; 4], FRAME_US).unwrap();
        max_vz = max_vz.max(st.velocity.z.abs());
    }
    let st = q.state();
    assert!((st.t_us as f64 * 1e-6 - 5.0).abs() < 0.01);
    assert!(max_vz < 0.01, "vertical speed reached {max_vz} m/s");
    assert!((st.position.z - 1.5).abs() < 0.02, "z {}", st.position.z);
    let tilt = st.attitude.angle_to(&UnitQuaternion::identity());
    assert!(tilt < 1e-3, "stays level: {tilt} rad");
    assert!(!st.contact.any());
}

#[test]
fn more_thrust_climbs_and_less_sinks() {
    let s = room("", "");
    for (delta, sign) in [(50.0, 1.0), (-50.0, -1.0)] {
        let mut q = hovering(&s, [0.0, 0.0, 1.5]);
        let pwm = q.hover_pwm() + delta;
        for _ in 0..1200 {
            q.step([pwm; 4], FRAME_US).unwrap();
        }
        let st = q.state();
        assert!(
            sign * st.velocity.z > 0.5,
            "PWM hover{delta:+}: vz {}",
            st.velocity.z
        );
        assert!(sign * (st.position.z - 1.5) > 0.2, "z {}", st.position.z);
    }
}

#[test]
fn free_fall_matches_g_and_the_accelerometer_reads_zero() {
    let s = room("drag_linear = 0.0", "");
    let mut q = quad(&s, Some(Pose::level(Vector3::new(0.0, 0.0, 2.5), 0.0)));
    for _ in 0..600 {
        q.step([1000.0; 4], FRAME_US).unwrap();
    }
    let st = q.state();
    let t = st.t_us as f64 * 1e-6;
    assert!(
        (st.velocity.z + GRAVITY * t).abs() < 1e-6,
        "vz {} vs {}",
        st.velocity.z,
        -GRAVITY * t
    );
    let z = 2.5 - 0.5 * GRAVITY * t * t;
    assert!(
        (st.position.z - z).abs() < 5e-3,
        "z {} vs {z}",
        st.position.z
    );
    assert!(st.specific_force.norm() < 1e-6, "{}", st.specific_force);
}

#[test]
fn linear_drag_slows_the_fall_as_it_should() {
    let s = room("", "");
    let c = s.vehicle.resolve().unwrap().drag_linear as f64;
    let m = s.vehicle.resolve().unwrap().mass as f64;
    let mut q = quad(&s, Some(Pose::level(Vector3::new(0.0, 0.0, 2.8), 0.0)));
    for _ in 0..700 {
        q.step([1000.0; 4], FRAME_US).unwrap();
    }
    let st = q.state();
    let t = st.t_us as f64 * 1e-6;
    let v = -(m * GRAVITY / c) * (1.0 - (-c * t / m).exp());
    assert!(
        (st.velocity.z - v).abs() < 0.01 * v.abs(),
        "vz {} vs {v}",
        st.velocity.z
    );
}

#[test]
fn a_dropped_drone_comes_to_rest_on_the_floor_reading_minus_g_in_frd() {
    let s = room("", "");
    let world = World::from_scenario(&s);
    let mut q = quad(&s, Some(Pose::level(Vector3::new(0.5, -0.5, 0.6), 0.3)));
    for _ in 0..3600 {
        q.step([1000.0; 4], FRAME_US).unwrap();
    }
    let st = *q.state();
    let rest = q.airframe().rest_height();
    assert!(
        (st.position.z - rest).abs() < 3e-3,
        "z {} vs rest {rest}",
        st.position.z
    );
    assert!(st.velocity.norm() < 1e-3, "{}", st.velocity);
    assert!(st.contact.touches(Role::Floor));
    assert!(!st.contact.touches(Role::Wall));
    let solid = st.contact.solid.expect("touching a solid");
    assert_eq!(world.solids[solid].role, Role::Floor);
    // What ArduPilot must see at rest: level, accelerometer (0, 0, −g) in FRD, gyro ≈ 0.
    let accel_frd = frames::flu_to_frd(st.specific_force);
    assert!(
        (accel_frd - Vector3::new(0.0, 0.0, -GRAVITY)).norm() < 0.01,
        "{accel_frd}"
    );
    assert!(st.angular_velocity.norm() < 1e-3, "{}", st.angular_velocity);
}

#[test]
fn flying_into_a_wall_stops_at_the_wall() {
    let s = room("", "");
    let world = World::from_scenario(&s);
    let mut q = hovering(&s, [0.0, 0.0, 1.2]);
    let h = q.hover_pwm();
    let p = Pose::level(Vector3::new(0.0, 0.0, 1.2), 0.0);
    q.place(&p, Vector3::new(2.5, 0.0, 0.0), Vector3::zeros())
        .unwrap();
    // The east wall's inner face is at x = 3: no corner of the collision hull may pass it
    // (beyond MuJoCo's soft-contact penetration, millimetres).
    let [hx, hy, hz] = q.airframe().hull_half();
    let (mut max_x, mut max_corner, mut wall_hit) = (f64::MIN, f64::MIN, None);
    for _ in 0..4800 {
        let st = q.step([h; 4], FRAME_US).unwrap();
        max_x = max_x.max(st.position.x);
        for c in 0..8 {
            let corner = Vector3::new(
                if c & 1 == 0 { hx } else { -hx },
                if c & 2 == 0 { hy } else { -hy },
                if c & 4 == 0 { hz } else { -hz },
            );
            max_corner = max_corner.max((st.position + st.attitude * corner).x);
        }
        if st.contact.touches(Role::Wall) && wall_hit.is_none() {
            wall_hit = st.contact.solid;
        }
    }
    println!("deepest hull corner at x = {max_corner}");
    assert!(
        max_corner < 3.0 + 0.005,
        "went into the wall: hull at x {max_corner}"
    );
    assert!(
        max_corner > 3.0 - 0.005,
        "never reached the wall: hull at x {max_corner}"
    );
    assert!(max_x < 3.0, "{max_x}");
    let solid = wall_hit.expect("touched a wall");
    assert_eq!(world.solids[solid].role, Role::Wall);
    match world.solids[solid].shape {
        sim::world::Shape::Box { center, .. } => assert!(center[0] > 2.9, "{center:?}"),
        other => panic!("{other:?}"),
    }
    assert!(q.state().position.x < 3.0);
}

#[test]
fn the_rangefinder_is_a_ray_cast_along_the_body_down_axis() {
    let s = room("", "");
    let mut q = hovering(&s, [0.0, 0.0, 1.5]);
    let st = q.step([q.hover_pwm(); 4], FRAME_US).unwrap();
    let r = st.range.expect("floor below");
    assert!(
        (r - st.position.z).abs() < 1e-3,
        "range {r} at z {}",
        st.position.z
    );
    // Rolled 20°: the ray meets the floor at 1.5 / cos 20°.
    let tilt = 20f64.to_radians();
    let pose = Pose {
        position: Vector3::new(0.0, 0.0, 1.5),
        attitude: UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt),
    };
    let st = q.place(&pose, Vector3::zeros(), Vector3::zeros()).unwrap();
    let r = st.range.unwrap();
    assert!((r - 1.5 / tilt.cos()).abs() < 1e-3, "{r}");
    // Upside down it sees the ceiling (3 m up, 1.5 m away).
    let pose = Pose {
        position: Vector3::new(0.0, 0.0, 1.5),
        attitude: UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    };
    let r = q
        .place(&pose, Vector3::zeros(), Vector3::zeros())
        .unwrap()
        .range
        .unwrap();
    assert!((r - 1.5).abs() < 1e-3, "{r}");
}

#[test]
fn steady_wind_pushes_the_drone_downwind() {
    let s = room(
        "",
        r#"[[faults]]
kind = "wind"
at = 0.0
velocity = [0.0, 2.0, 0.0]"#,
    );
    let mut q = hovering(&s, [0.0, 0.0, 1.5]);
    let h = q.hover_pwm();
    for _ in 0..1200 {
        q.step([h; 4], FRAME_US).unwrap();
    }
    let st = q.state();
    // F = c·w = 0.12 · 2 = 0.24 N on 0.9 kg: ≈ 0.27 m/s² north, minus drag as it speeds up.
    assert!(
        st.velocity.y > 0.2 && st.velocity.y < 0.3,
        "{}",
        st.velocity
    );
    assert_eq!(st.wind, Vector3::new(0.0, 2.0, 0.0));
    assert!(st.velocity.x.abs() < 1e-6);
}

#[test]
fn differential_thrust_yaws_the_way_ardupilot_mixes_it() {
    // ArduPilot quad X: motors 1,2 spin CCW, so speeding them up yaws the nose clockwise
    // seen from above, which is positive yaw in NED (FRD z down).
    let s = room("", "");
    let mut q = hovering(&s, [0.0, 0.0, 1.5]);
    let h = q.hover_pwm();
    for _ in 0..240 {
        q.step([h + 30.0, h + 30.0, h - 30.0, h - 30.0], FRAME_US)
            .unwrap();
    }
    let st = q.state();
    let rate_frd = frames::flu_to_frd(st.angular_velocity);
    assert!(rate_frd.z > 0.1, "yaw rate {rate_frd}");
    assert!(
        rate_frd.x.abs() < 1e-3 && rate_frd.y.abs() < 1e-3,
        "{rate_frd}"
    );
}

#[test]
fn the_same_commands_give_the_same_flight_bit_for_bit() {
    let s = room("", "");
    let fly = || {
        let mut q = hovering(&s, [0.0, 0.0, 1.0]);
        let h = q.hover_pwm();
        let mut states = Vec::new();
        for i in 0..600 {
            let wobble = 40.0 * ((i as f64) * 0.05).sin();
            let st = q
                .step([h + wobble, h - wobble, h + 10.0, h - 10.0], FRAME_US)
                .unwrap();
            states.push(*st);
        }
        states
    };
    assert_eq!(fly(), fly());
}
