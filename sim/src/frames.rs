//! The one place where frames change: the bench's world is ENU with bodies FLU (x forward,
//! y left, z up, as MuJoCo); MAVLink and ArduPilot speak local NED with bodies FRD. Every
//! conversion at the MAVLink and JSON-SITL boundaries goes through these functions.
//!
//! ENU→NED swaps x and y and negates z; FLU→FRD negates y and z. For attitudes,
//! `q_ned_frd = Q_NED_ENU · q_enu_flu · Q_FLU_FRD`.

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

/// A vector in the world frame, ENU → NED (positions, velocities, accelerations).
pub fn enu_to_ned(v: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.y, v.x, -v.z)
}

/// A vector in the world frame, NED → ENU.
pub fn ned_to_enu(v: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.y, v.x, -v.z)
}

/// A body-frame vector, FLU → FRD (angular rates, specific force).
pub fn flu_to_frd(v: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, -v.y, -v.z)
}

/// A body-frame vector, FRD → FLU.
pub fn frd_to_flu(v: Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, -v.y, -v.z)
}

fn r_ned_enu() -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 1.0, 0.0, //
        1.0, 0.0, 0.0, //
        0.0, 0.0, -1.0,
    )))
}

fn r_flu_frd() -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::new(
        1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0, //
        0.0, 0.0, -1.0,
    )))
}

/// Attitude: body(FLU)→ENU rotation to body(FRD)→NED rotation.
pub fn att_enu_flu_to_ned_frd(q: UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    r_ned_enu() * q * r_flu_frd()
}

/// Attitude: body(FRD)→NED rotation to body(FLU)→ENU rotation.
pub fn att_ned_frd_to_enu_flu(q: UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    r_ned_enu().inverse() * q * r_flu_frd().inverse()
}

/// ArduPilot's `[w, x, y, z]` order.
pub fn quat_wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// From ArduPilot's `[w, x, y, z]` order (normalised).
pub fn quat_from_wxyz(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

/// Roll, pitch, yaw (ZYX Euler, as MAVLink ATTITUDE and ArduPilot report) of a body(FRD)→NED
/// attitude.
pub fn euler_ned_frd(q: &UnitQuaternion<f64>) -> [f64; 3] {
    let (r, p, y) = q.euler_angles();
    [r, p, y]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn close(a: Vector3<f64>, b: Vector3<f64>) -> bool {
        (a - b).norm() < 1e-12
    }

    #[test]
    fn moving_north_east_up_in_enu_is_north_east_down_in_ned() {
        // 1 m east, 2 m north, 3 m up.
        let ned = enu_to_ned(Vector3::new(1.0, 2.0, 3.0));
        assert!(close(ned, Vector3::new(2.0, 1.0, -3.0)), "{ned}");
        assert!(close(ned_to_enu(ned), Vector3::new(1.0, 2.0, 3.0)));
    }

    #[test]
    fn level_at_rest_the_accelerometer_reads_minus_g_in_frd() {
        // Specific force at rest is +g up in FLU.
        let frd = flu_to_frd(Vector3::new(0.0, 0.0, 9.81));
        assert!(close(frd, Vector3::new(0.0, 0.0, -9.81)));
        assert!(close(frd_to_flu(frd), Vector3::new(0.0, 0.0, 9.81)));
    }

    #[test]
    fn a_body_facing_east_has_ned_yaw_of_90_degrees() {
        // ENU yaw 0 faces east; NED yaw is measured from north, clockwise.
        let ned = att_enu_flu_to_ned_frd(UnitQuaternion::identity());
        let [r, p, y] = euler_ned_frd(&ned);
        assert!(r.abs() < 1e-12 && p.abs() < 1e-12, "{r} {p}");
        assert!((y - FRAC_PI_2).abs() < 1e-12, "{y}");
        // Facing north (ENU yaw 90°) is NED yaw 0.
        let north = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2);
        let [_, _, y] = euler_ned_frd(&att_enu_flu_to_ned_frd(north));
        assert!(y.abs() < 1e-12, "{y}");
    }

    #[test]
    fn nose_up_pitch_is_positive_in_both_conventions() {
        // Nose up in FLU/ENU: rotation about body y (left) by −θ lifts the nose... check via
        // the forward axis: it must gain an up (ENU) / negative down (NED) component.
        let q = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -0.3);
        let fwd_enu = q * Vector3::x();
        assert!(fwd_enu.z > 0.0);
        let ned = att_enu_flu_to_ned_frd(q);
        let [_, pitch, _] = euler_ned_frd(&ned);
        assert!((pitch - 0.3).abs() < 1e-12, "{pitch}");
    }

    #[test]
    fn attitude_round_trips_and_rotates_vectors_consistently() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7);
        let back = att_ned_frd_to_enu_flu(att_enu_flu_to_ned_frd(q));
        assert!(q.angle_to(&back) < 1e-12);
        // A body vector rotated to the world agrees in both frame pairs.
        let v_flu = Vector3::new(0.3, -0.5, 1.2);
        let w_enu = q * v_flu;
        let w_ned = att_enu_flu_to_ned_frd(q) * flu_to_frd(v_flu);
        assert!(close(enu_to_ned(w_enu), w_ned));
        let wxyz = quat_wxyz(&att_enu_flu_to_ned_frd(q));
        assert!(quat_from_wxyz(wxyz).angle_to(&att_enu_flu_to_ned_frd(q)) < 1e-12);
    }
}
