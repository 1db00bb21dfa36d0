//! Frames across the bench → bridge boundary, with numbers: a drone in the bench's ENU world
//! (body FLU) converted by `sim::frames` and encoded by the bridge must read as the right local
//! NED / body FRD values in VISION_POSITION_ESTIMATE, VISION_SPEED_ESTIMATE and ODOMETRY.

use bridge::mavlink::dialects::ardupilotmega::MavMessage;
use bridge::{NavEstimate, NavFormat, encode};
use nalgebra::{UnitQuaternion, Vector3};
use sim::frames;

/// 3 m east, 4 m north, 1.2 m up, flying north-east-up at (1, 2, 0.5) m/s ENU, facing north
/// (ENU yaw 90°).
fn bench_estimate() -> NavEstimate {
    let pos_enu = Vector3::new(3.0, 4.0, 1.2);
    let vel_enu = Vector3::new(1.0, 2.0, 0.5);
    let att_enu = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
    let p = frames::enu_to_ned(pos_enu);
    let v = frames::enu_to_ned(vel_enu);
    let q = frames::quat_wxyz(&frames::att_enu_flu_to_ned_frd(att_enu));
    NavEstimate::new(
        2_000_000,
        [p.x as f32, p.y as f32, p.z as f32],
        [v.x as f32, v.y as f32, v.z as f32],
        q.map(|c| c as f32),
    )
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() < 1e-5
}

#[test]
fn north_east_up_in_enu_is_the_right_ned_in_vision_position_estimate() {
    let msgs = encode(&bench_estimate(), NavFormat::VisionPosition);
    let MavMessage::VISION_POSITION_ESTIMATE(p) = &msgs[0] else {
        panic!("{msgs:?}")
    };
    // North 4, east 3, down −1.2; facing north: NED yaw 0, level.
    assert!(
        close(p.x, 4.0) && close(p.y, 3.0) && close(p.z, -1.2),
        "{p:?}"
    );
    assert!(
        close(p.roll, 0.0) && close(p.pitch, 0.0) && close(p.yaw, 0.0),
        "{p:?}"
    );
    let MavMessage::VISION_SPEED_ESTIMATE(v) = &msgs[1] else {
        panic!("{msgs:?}")
    };
    // 2 m/s north, 1 m/s east, climbing 0.5 m/s: vz = −0.5.
    assert!(
        close(v.x, 2.0) && close(v.y, 1.0) && close(v.z, -0.5),
        "{v:?}"
    );
}

#[test]
fn north_east_up_in_enu_is_the_right_ned_and_frd_in_odometry() {
    let msgs = encode(&bench_estimate(), NavFormat::Odometry);
    let MavMessage::ODOMETRY(o) = &msgs[0] else {
        panic!("{msgs:?}")
    };
    assert!(
        close(o.x, 4.0) && close(o.y, 3.0) && close(o.z, -1.2),
        "{o:?}"
    );
    // Facing north the body's forward is north (2 m/s), its right is east (1 m/s), its down
    // is down (−0.5 m/s: climbing).
    assert!(
        close(o.vx, 2.0) && close(o.vy, 1.0) && close(o.vz, -0.5),
        "{o:?}"
    );
    assert!(
        close(o.q[0].abs(), 1.0),
        "facing north is the identity in NED/FRD: {:?}",
        o.q
    );
}

#[test]
fn facing_east_turns_the_body_velocity() {
    // ENU yaw 0 faces east: then north is the body's left (−y in FRD).
    let mut e = bench_estimate();
    e.q_wxyz = frames::quat_wxyz(&frames::att_enu_flu_to_ned_frd(UnitQuaternion::identity()))
        .map(|c| c as f32);
    let MavMessage::VISION_POSITION_ESTIMATE(p) = &encode(&e, NavFormat::VisionPosition)[0] else {
        panic!()
    };
    assert!(close(p.yaw, std::f32::consts::FRAC_PI_2), "{}", p.yaw);
    let MavMessage::ODOMETRY(o) = &encode(&e, NavFormat::Odometry)[0] else {
        panic!()
    };
    assert!(
        close(o.vx, 1.0) && close(o.vy, -2.0) && close(o.vz, -0.5),
        "{o:?}"
    );
}
