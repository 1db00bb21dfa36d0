//! `vobench vo` reads the EuRoC layout (as `vobench render` writes it, with a body→camera
//! extrinsic) and the TUM RGB-D layout: the same ray-cast synthetic room sequence written in
//! both, scored against its ground truth.

#[path = "../vo/tests/common/room.rs"]
mod room;

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use vobench::cmd::vo::{VoArgs, evaluate};
use vobench::traj::Trajectory;

const W: usize = 320;
const H: usize = 240;
const F: f64 = 250.0;
const N: usize = 45;

/// Camera poses in the room frame: sideways with a little forward motion and yaw.
fn camera_pose(i: usize) -> Isometry3<f64> {
    let t = i as f64;
    Isometry3::from_parts(
        Translation3::new(0.02 * t, 0.0, 0.008 * t),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_euler_angles(0.0, 0.002 * t, 0.0)),
    )
}

/// Body (x forward, y left, z up) → camera (x right, y down, z forward), camera 10 cm ahead.
fn body_from_camera() -> Isometry3<f64> {
    let r = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    Isometry3::from_parts(
        Translation3::new(0.1, 0.0, 0.0),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r)),
    )
}

fn write_png(path: &Path, img: Vec<u8>) {
    image::GrayImage::from_raw(W as u32, H as u32, img)
        .unwrap()
        .save(path)
        .unwrap();
}

fn args(dir: &Path, out: &Path) -> VoArgs {
    VoArgs {
        sequence: dir.to_path_buf(),
        groundtruth: None,
        out: out.to_path_buf(),
        seed: None,
        max_frames: None,
        frontend: Default::default(),
        imu: false,
        rangefinder: false,
        calib: None,
    }
}

#[test]
fn euroc_layout_with_extrinsic() {
    let d = tempfile::tempdir().unwrap();
    let cam = d.path().join("mav0/cam0");
    std::fs::create_dir_all(cam.join("data")).unwrap();
    std::fs::create_dir_all(d.path().join("mav0/state_groundtruth_estimate0")).unwrap();
    let t_bc = body_from_camera();
    let m = t_bc.to_homogeneous();
    let data: Vec<String> = m.transpose().iter().map(|v| format!("{v}")).collect();
    std::fs::write(
        cam.join("sensor.yaml"),
        format!(
            "sensor_type: camera\nT_BS:\n  cols: 4\n  rows: 4\n  data: [{}]\nrate_hz: 30\nresolution: [{W}, {H}]\n\
             camera_model: pinhole\nintrinsics: [{F}, {F}, {}, {}]\ndistortion_model: radial-tangential\n\
             distortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n",
            data.join(", "),
            W as f64 / 2.0,
            H as f64 / 2.0
        ),
    )
    .unwrap();
    let mut csv = String::from(
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []\n",
    );
    for i in 0..N {
        let ns = 1_000_000_000u64 + i as u64 * 33_333_333;
        write_png(
            &cam.join(format!("data/{ns}.png")),
            room::render_room(&camera_pose(i), false, W, H, F),
        );
        let t_wb = camera_pose(i) * t_bc.inverse();
        let (p, q) = (t_wb.translation.vector, t_wb.rotation);
        csv.push_str(&format!(
            "{ns},{},{},{},{},{},{},{}\n",
            p.x, p.y, p.z, q.w, q.i, q.j, q.k
        ));
    }
    std::fs::write(
        d.path().join("mav0/state_groundtruth_estimate0/data.csv"),
        csv,
    )
    .unwrap();
    let out = d.path().join("out");
    let run = evaluate(&args(d.path(), &out)).unwrap();
    let vo = &run.metrics["vo"];
    assert_eq!(run.metrics["layout"], "euroc");
    assert_eq!(vo["frames"], N);
    let ate = vo["ate_sim3_rmse_m"].as_f64().unwrap();
    assert!(ate < 0.02, "Sim(3) ATE {ate} m");
    // Orientation: the body frame's yaw about world z comes out, not the camera's axes.
    let est = Trajectory::read_tum(&out.join("vo.tum")).unwrap();
    let last = est.poses.last().unwrap();
    let first = est.poses.first().unwrap();
    let rel = first.inverse() * last;
    let axis_angle = rel.rotation.scaled_axis();
    let gt_rel =
        (camera_pose(0) * t_bc.inverse()).inverse() * (camera_pose(N - 1) * t_bc.inverse());
    assert!(
        (axis_angle - gt_rel.rotation.scaled_axis()).norm() < 0.03,
        "{axis_angle} vs {}",
        gt_rel.rotation.scaled_axis()
    );
    assert!(
        axis_angle.z.abs() > 0.5 * axis_angle.norm(),
        "yaw should be about body z: {axis_angle}"
    );
}

#[test]
fn tum_layout_with_camera_file() {
    let d = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(d.path().join("rgb")).unwrap();
    let mut list = String::from("# color images\n");
    let mut gt = String::from("# timestamp tx ty tz qx qy qz qw\n");
    for i in 0..N {
        let t = 1305031102.0 + i as f64 / 30.0;
        let name = format!("rgb/{t:.6}.png");
        write_png(
            &d.path().join(&name),
            room::render_room(&camera_pose(i), false, W, H, F),
        );
        list.push_str(&format!("{t:.6} {name}\n"));
        let p = camera_pose(i);
        let (v, q) = (p.translation.vector, p.rotation);
        gt.push_str(&format!(
            "{t:.4} {} {} {} {} {} {} {}\n",
            v.x, v.y, v.z, q.i, q.j, q.k, q.w
        ));
    }
    std::fs::write(d.path().join("rgb.txt"), list).unwrap();
    std::fs::write(d.path().join("groundtruth.txt"), gt).unwrap();
    // No freiburg name and no camera.txt: a clear error saying what to provide.
    let out = d.path().join("out");
    let e = format!("{:#}", evaluate(&args(d.path(), &out)).unwrap_err());
    assert!(e.contains("camera.txt"), "{e}");
    std::fs::write(
        d.path().join("camera.txt"),
        format!("{F} {F} {} {}\n", W as f64 / 2.0, H as f64 / 2.0),
    )
    .unwrap();
    let run = evaluate(&args(d.path(), &out)).unwrap();
    assert_eq!(run.metrics["layout"], "tum");
    let ate = run.metrics["vo"]["ate_sim3_rmse_m"].as_f64().unwrap();
    assert!(ate < 0.02, "Sim(3) ATE {ate} m");
}
