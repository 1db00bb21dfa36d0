//! The VO on a ray-cast synthetic room (textured wall and floor): translation is recovered in
//! the right direction, and the failure modes are reported honestly — a blank wall or darkness
//! drops quality to 0 at once, recovery re-initialises and counts a reset, a frozen camera stops
//! the pose claim, pure rotation never produces translation, and a rangefinder gives metres.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};
use vo::{
    CameraIntrinsics, FrameInput, ImageView, ScaleStatus, TrackingState, Vo, VoConfig, VoEstimate,
};

const W: usize = 320;
const H: usize = 240;
const F: f64 = 250.0;

mod common;

fn render(t_wc: &Isometry3<f64>, blank: bool) -> Vec<u8> {
    common::room::render_room(t_wc, blank, W, H, F)
}

fn camera() -> CameraIntrinsics {
    CameraIntrinsics::pinhole(W, H, F, F, W as f64 / 2.0, H as f64 / 2.0)
}

fn step(vo: &mut Vo, i: usize, img: &[u8], range: Option<f32>) -> VoEstimate {
    vo.process(&FrameInput {
        t_us: i as u64 * 33_333,
        image: ImageView::new(img, W, H, W).unwrap(),
        range: range.map(|metres| vo::RangeReading {
            t_us: i as u64 * 33_333,
            metres,
        }),
        imu: &[],
    })
    .unwrap()
}

/// `start` turned by `angle` (rad) about the camera's vertical (y) axis, where it stands.
fn yawed_on_the_spot(start: &Isometry3<f64>, angle: f64) -> Isometry3<f64> {
    let yaw = Rotation3::from_euler_angles(0.0, angle, 0.0);
    Isometry3::from_parts(
        start.translation,
        UnitQuaternion::from_rotation_matrix(&yaw) * start.rotation,
    )
}

fn pose_at(i: usize) -> Isometry3<f64> {
    // Sideways and slightly forward, 2 cm per frame, with a gentle yaw.
    let t = i as f64;
    Isometry3::from_parts(
        Translation3::new(0.02 * t, 0.0, 0.008 * t),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_euler_angles(0.0, 0.002 * t, 0.0)),
    )
}

#[test]
fn translation_is_tracked_and_a_blank_wall_is_reported_then_recovered() {
    let mut vo = Vo::new(VoConfig::new(camera())).unwrap();
    let mut last = None;
    for i in 0..40 {
        let e = step(&mut vo, i, &render(&pose_at(i), false), None);
        last = Some(e);
    }
    let e = last.unwrap();
    assert_eq!(e.state, TrackingState::Tracking, "{e:?}");
    assert!(e.quality > 50, "quality {}", e.quality);
    assert_eq!(e.scale, ScaleStatus::Unknown);
    assert_eq!(e.reset_counter, 0);
    // Direction of travel (scale-free): mostly +x, a little +z.
    let d = e.pose.translation.vector.normalize();
    let truth = pose_at(39).translation.vector.normalize();
    assert!(d.dot(&truth) > 0.98, "moved along {d}, truth {truth}");
    assert!(e.points.iter().filter(|p| p.inlier).count() >= 20);
    let claimed_var = e.pose_covariance[(0, 0)];

    // A white wall: the pose claim stops on the very first frame.
    let blank = render(&pose_at(40), true);
    let e = step(&mut vo, 40, &blank, None);
    assert_eq!(e.quality, 0);
    assert!(e.pose_covariance[(0, 0)] > 1e3);
    assert_ne!(e.state, TrackingState::Tracking);
    // Texture again: the VO re-initialises and counts the reset.
    let mut recovered = None;
    for i in 41..90 {
        let e = step(&mut vo, i, &render(&pose_at(i), false), None);
        if e.state == TrackingState::Tracking && e.quality > 0 {
            recovered = Some((i, e));
            break;
        }
    }
    let (i, e) = recovered.expect("did not recover after the blank wall");
    assert_eq!(e.reset_counter, 1);
    // The output goes on from the old map's last claim, so the new map inherits its doubt and
    // what the camera can have moved unseen (0.5 m/s over the frames since the last claim).
    let unseen = 0.5 * (i - 39) as f64 * 0.033_333;
    assert!(
        e.pose_covariance[(0, 0)] > claimed_var + 0.9 * unseen * unseen,
        "after the reset {} against {claimed_var} before the loss, {unseen} m unseen",
        e.pose_covariance[(0, 0)]
    );
}

#[test]
fn turning_on_the_spot_grows_the_claimed_position_doubt() {
    // Map made sideways, then 30 frames of yaw in place (0.3 rad): the turn adds a random walk
    // of 3 % of the map's depth (1 unit here) per √radian, which no distance flown explains.
    let mut vo = Vo::new(VoConfig::new(camera())).unwrap();
    let mut before = None;
    for i in 0..40 {
        before = Some(step(&mut vo, i, &render(&pose_at(i), false), None));
    }
    let before = before.unwrap();
    let start = pose_at(39);
    let mut after = None;
    for k in 1..=30 {
        let p = yawed_on_the_spot(&start, 0.01 * k as f64);
        after = Some(step(&mut vo, 39 + k, &render(&p, false), None));
    }
    let after = after.unwrap();
    assert_eq!(after.state, TrackingState::Tracking, "{:?}", after.state);
    let moved = (after.pose.translation.vector - before.pose.translation.vector).norm();
    let grown = after.pose_covariance[(0, 0)] - before.pose_covariance[(0, 0)];
    let expected = (0.03f64).powi(2) * (0.3 - 30.0 * 1e-3);
    assert!(
        grown > 0.5 * expected,
        "x variance grew {grown} over a 0.3 rad turn (moved {moved} units); expected ~{expected}"
    );
}

#[test]
fn frozen_camera_stops_the_pose_claim() {
    let mut vo = Vo::new(VoConfig::new(camera())).unwrap();
    let mut i = 0;
    let mut q = 0;
    while i < 40 {
        q = step(&mut vo, i, &render(&pose_at(i), false), None).quality;
        i += 1;
    }
    assert!(q > 0);
    let frozen = render(&pose_at(i - 1), false);
    let qs: Vec<u8> = (0..4)
        .map(|k| step(&mut vo, i + k, &frozen, None).quality)
        .collect();
    assert!(
        qs[0] > 0,
        "one repeated frame is a drone holding still, not a fault: {qs:?}"
    );
    assert_eq!(&qs[2..], &[0, 0], "{qs:?}");
}

#[test]
fn pure_rotation_gives_no_translation_and_no_map() {
    let mut vo = Vo::new(VoConfig::new(camera())).unwrap();
    for i in 0..40 {
        let r = Rotation3::from_euler_angles(0.0, 0.006 * i as f64, 0.002 * i as f64);
        let pose = Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_rotation_matrix(&r),
        );
        let e = step(&mut vo, i, &render(&pose, false), None);
        assert_ne!(
            e.state,
            TrackingState::Tracking,
            "frame {i}: initialised on pure rotation"
        );
        assert_eq!(e.quality, 0);
        assert_eq!(e.pose.translation.vector, Vector3::zeros());
        if i == 39 {
            assert_eq!(e.state, TrackingState::RotationOnly);
            let err = e
                .pose
                .rotation
                .angle_to(&UnitQuaternion::from_rotation_matrix(&r));
            assert!(err < 0.01, "rotation error {err} rad");
        }
    }
}

#[test]
fn rangefinder_gives_metric_scale() {
    // Camera looking forward; the rangefinder points down the camera's y axis (body = camera
    // here, so "down" in the body is +y), and the floor is 1.2 m below.
    let mut cfg = VoConfig::new(camera());
    cfg.rangefinder_dir_body = Vector3::new(0.0, 1.0, 0.0);
    let mut vo = Vo::new(cfg).unwrap();
    let mut first_metric: Option<(usize, Vector3<f64>)> = None;
    let mut e = None;
    for i in 0..70 {
        let est = step(&mut vo, i, &render(&pose_at(i), false), Some(1.2));
        if first_metric.is_none() && matches!(est.scale, ScaleStatus::Metric { .. }) {
            first_metric = Some((i, est.pose.translation.vector));
        }
        e = Some(est);
    }
    let e = e.unwrap();
    let (k, p0) = first_metric.unwrap_or_else(|| panic!("scale never became known: {e:?}"));
    assert!(k < 40, "scale known only at frame {k}");
    // Positions are metres from the moment the scale is known: compare the displacement since.
    let truth = (pose_at(69).translation.vector - pose_at(k).translation.vector).norm();
    let est = (e.pose.translation.vector - p0).norm();
    assert!(
        (est - truth).abs() < 0.1 * truth,
        "travelled {est} m since frame {k}, truth {truth} m"
    );
}

/// A VO whose camera sits at `mount` on the body, with the rangefinder along the body's "down"
/// (the camera's +y here) for a metric scale.
fn mounted_vo(mount: Isometry3<f64>) -> Vo {
    let mut cfg = VoConfig::new(camera());
    cfg.rangefinder_dir_body = Vector3::new(0.0, 1.0, 0.0);
    cfg.body_from_camera = mount;
    Vo::new(cfg).unwrap()
}

#[test]
fn a_camera_mounted_off_the_body_centre_turns_the_body_on_the_spot() {
    // The camera sits 0.3 m right of the body's centre; the scale comes from the rangefinder
    // (a map unit is not a metre). The body flies as `pose_at`, then yaws 0.3 rad on the spot:
    // the camera swings 9 cm on its mount, the body does not move. The mount's offset is in
    // metres; applied in map units it would move the claimed body by (scale − 1) × that swing.
    let mount = Isometry3::translation(0.3, 0.0, 0.0);
    let mut vo = mounted_vo(mount);
    let body_at = |i: usize| pose_at(i);
    let mut before = None;
    for i in 0..70 {
        let e = step(&mut vo, i, &render(&(body_at(i) * mount), false), Some(1.2));
        before = Some(e);
    }
    let before = before.unwrap();
    let ScaleStatus::Metric {
        metres_per_unit, ..
    } = before.scale
    else {
        panic!("no metric scale: {before:?}");
    };
    assert!(
        (metres_per_unit - 1.0).abs() > 0.3,
        "the map's unit should not be a metre here ({metres_per_unit} m)"
    );
    let start = body_at(69);
    let mut after = None;
    for k in 1..=30 {
        let body = yawed_on_the_spot(&start, 0.01 * k as f64);
        after = Some(step(
            &mut vo,
            69 + k,
            &render(&(body * mount), false),
            Some(1.2),
        ));
    }
    let after = after.unwrap();
    assert!(after.quality > 0, "{after:?}");
    let moved = (after.pose.translation.vector - before.pose.translation.vector).norm();
    assert!(
        moved < 0.02,
        "the body moved {moved} m while yawing on the spot ({metres_per_unit} m per unit)"
    );
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let mut vo = Vo::new(VoConfig::new(camera())).unwrap();
    let small = vec![0u8; 100];
    assert!(ImageView::new(&small, W, H, W).is_err());
    let img = render(&pose_at(0), false);
    step(&mut vo, 5, &img, None);
    let e = vo.process(&FrameInput {
        t_us: 0,
        image: ImageView::new(&img, W, H, W).unwrap(),
        range: None,
        imu: &[],
    });
    assert!(matches!(e, Err(vo::VoError::TimeNotIncreasing { .. })));
    let other = vec![0u8; 64 * 64];
    let e = vo.process(&FrameInput {
        t_us: 10_000_000,
        image: ImageView::new(&other, 64, 64, 64).unwrap(),
        range: None,
        imu: &[],
    });
    assert!(matches!(e, Err(vo::VoError::FrameSizeChanged { .. })));
    let mut bad = camera();
    bad.fx = -1.0;
    assert!(Vo::new(VoConfig::new(bad)).is_err());
}
/// Shape and scale consistency of a scale-free run: Sim(3) ATE (measured 1.0 cm over 1.3 m)
/// and map-scale drift between the first and last 20 tracked frames (measured 14 %: without
/// bundle adjustment the monocular map scale drifts; a 20 % bound catches a broken
/// triangulation, which drifts far more).
#[test]
fn synthetic_room_sim3_ate_is_about_a_centimetre() {
    let mut vo = Vo::new(VoConfig::new(camera())).unwrap();
    let (mut est, mut gt) = (Vec::new(), Vec::new());
    for i in 0..70 {
        let e = step(&mut vo, i, &render(&pose_at(i), false), None);
        if e.quality > 0 {
            est.push(e.pose.translation.vector);
            gt.push(pose_at(i).translation.vector);
        }
    }
    let s = vo::align::umeyama(&est, &gt, true).unwrap();
    let ate = (est
        .iter()
        .zip(&gt)
        .map(|(e, g)| (s.apply(e) - g).norm_squared())
        .sum::<f64>()
        / gt.len() as f64)
        .sqrt();
    let first = vo::align::umeyama(&est[..20], &gt[..20], true)
        .unwrap()
        .scale;
    let last = vo::align::umeyama(&est[est.len() - 20..], &gt[gt.len() - 20..], true)
        .unwrap()
        .scale;
    assert!(est.len() >= 60, "tracked {} of 70 frames", est.len());
    assert!(ate < 0.02, "Sim(3) ATE {ate} m");
    assert!(
        (last / first - 1.0).abs() < 0.2,
        "scale drift {first} -> {last}"
    );
}

/// IMU samples for frame `i` (body = camera here) with the camera turning at `omega` rad/s.
fn gyro_for(i: usize, omega: Vector3<f64>) -> Vec<vo::ImuSample> {
    let t0 = i.saturating_sub(1) as u64 * 33_333;
    (0..=4)
        .map(|k| vo::ImuSample {
            t_us: t0 + k * 33_333 / 4,
            gyro: omega.into(),
            accel: [0.0, -9.81, 0.0],
        })
        .collect()
}

/// The gyro and the camera must agree on how the camera turned: with the true turn rate the
/// VO maps and tracks as without IMU; with a gyro that reports a turn the images do not show
/// (a wrong five-point decomposition would look just like this), it never claims a pose.
#[test]
fn a_map_that_disagrees_with_the_gyro_is_never_claimed() {
    // pose_at turns the camera by 0.002 rad per frame about its y axis.
    let true_rate = Vector3::new(0.0, 0.002 / 0.033_333, 0.0);
    let lying_rate = Vector3::new(0.0, 0.0, 0.5);
    for (rate, honest) in [(true_rate, true), (lying_rate, false)] {
        let mut vo = Vo::new(VoConfig::new(camera())).unwrap();
        let mut tracked = 0;
        for i in 0..40 {
            let imu = gyro_for(i, rate);
            let e = vo
                .process(&FrameInput {
                    t_us: i as u64 * 33_333,
                    image: ImageView::new(&render(&pose_at(i), false), W, H, W).unwrap(),
                    range: None,
                    imu: &imu,
                })
                .unwrap();
            if e.state == TrackingState::Tracking && e.quality > 0 {
                tracked += 1;
            }
        }
        if honest {
            assert!(tracked >= 20, "honest gyro: tracked only {tracked} of 40");
        } else {
            assert_eq!(tracked, 0, "claimed a pose the gyro contradicts");
        }
    }
}

/// "Not moved" is claimed only over a reference old enough to show motion: after the
/// features are lost (a blank frame) and re-detected, a camera creeping sideways by a tenth of
/// a pixel per frame looks still one frame later, and would be claimed parked while it drifts.
#[test]
fn a_creeping_camera_is_not_claimed_still_after_its_features_are_reborn() {
    let mut vo = Vo::new(VoConfig::new(camera())).unwrap();
    let at =
        |x: f64| Isometry3::from_parts(Translation3::new(x, 0.0, 0.0), UnitQuaternion::identity());
    let mut claimed_parked = 0;
    for i in 0..4 {
        // Parked (a micrometre apart: identical frames would read as a frozen camera).
        let e = step(&mut vo, i, &render(&at(1e-6 * i as f64), false), None);
        claimed_parked += usize::from(e.quality > 0);
    }
    assert!(claimed_parked > 0, "a parked camera is claimed still");
    step(&mut vo, 4, &render(&at(0.0), true), None);
    for i in 5..25 {
        // 1.2 mm a frame at ~3 m: ~0.1 px of flow per frame.
        let e = step(
            &mut vo,
            i,
            &render(&at(0.0012 * (i - 5) as f64), false),
            None,
        );
        assert!(
            e.quality == 0 || e.state == TrackingState::Tracking,
            "frame {i}: claimed still while creeping ({:?}, quality {})",
            e.state,
            e.quality
        );
    }
}

/// Turning on the spot the map's points leave the view and no new ones can be made without a
/// baseline. The VO holds the map (body held, camera turned by the gyro and swung on its
/// mount) instead of dropping a map whose scale it knows: it keeps claiming, with a doubt
/// that covers the body's true position, and never re-initialises.
#[test]
fn a_long_turn_on_the_spot_holds_the_map_and_keeps_claiming() {
    let mount = Isometry3::translation(0.05, 0.0, 0.0);
    let mut vo = mounted_vo(mount);
    let frame = |vo: &mut Vo, i: usize, body: &Isometry3<f64>, imu: &[vo::ImuSample]| {
        vo.process(&FrameInput {
            t_us: i as u64 * 33_333,
            image: ImageView::new(&render(&(body * mount), false), W, H, W).unwrap(),
            range: Some(vo::RangeReading {
                t_us: i as u64 * 33_333,
                metres: 1.2,
            }),
            imu,
        })
        .unwrap()
    };
    let rate = Vector3::new(0.0, 0.002 / 0.033_333, 0.0);
    for i in 0..70 {
        frame(&mut vo, i, &pose_at(i), &gyro_for(i, rate));
    }
    let start = pose_at(69);
    let turn = -0.03; // rad per frame, to the left (toward the side wall)
    let (mut held, mut worst) = (0, 0.0f64);
    let mut last = None;
    for k in 1..=50 {
        let body = yawed_on_the_spot(&start, turn * k as f64);
        let mut imu = gyro_for(69 + k, Vector3::new(0.0, turn / 0.033_333, 0.0));
        if k == 1 {
            // The body stops dead where the turn starts, and its accelerometer says so: the
            // 0.65 m/s of pose_at (world = the first camera's axes) undone within the frame.
            let v_body = start.rotation.inverse() * Vector3::new(0.6, 0.0, 0.24);
            for s in &mut imu[..4] {
                let a = Vector3::from(s.accel) - v_body / 0.033_333;
                s.accel = a.into();
            }
        }
        let e = frame(&mut vo, 69 + k, &body, &imu);
        assert!(
            e.quality > 0,
            "frame {k} of the turn claims nothing: {:?}",
            e.state
        );
        held += usize::from(e.state == TrackingState::RotationOnly);
        let err = (e.pose.translation.vector - start.translation.vector).norm();
        let sigma = e.pose_covariance[(0, 0)]
            .max(e.pose_covariance[(2, 2)])
            .sqrt();
        worst = worst.max(err / sigma);
        last = Some(e);
    }
    let last = last.unwrap();
    assert_eq!(last.reset_counter, 0);
    assert!(
        held > 0,
        "the map never had to be held: make the turn longer"
    );
    assert!(
        worst < 3.0,
        "the claim strayed {worst}σ from the body's true position"
    );
}
