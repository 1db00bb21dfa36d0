//! A drone taking off, as the flight controller sees it: every position the VO claims is in
//! metres from the first one on, and its covariance covers the error. A VO that reports map
//! units (or a scale that settles late) during the climb makes the flight controller keep
//! climbing; one that claims nothing until the scale is known is safe.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use vo::{CameraIntrinsics, FrameInput, ImageView, ScaleStatus, Vo, VoConfig, VoEstimate};

mod common;

const W: usize = 320;
const H: usize = 240;
const F: f64 = 250.0;
/// The floor is 1.2 m below the starting camera (camera y is down).
const FLOOR_Y: f64 = 1.2;

fn config() -> VoConfig {
    let mut cfg = VoConfig::new(CameraIntrinsics::pinhole(
        W,
        H,
        F,
        F,
        W as f64 / 2.0,
        H as f64 / 2.0,
    ));
    // Body = camera; the rangefinder looks down the camera's y axis.
    cfg.rangefinder_dir_body = Vector3::new(0.0, 1.0, 0.0);
    cfg
}

/// Still for 10 frames, then a climb of 2 cm per frame (0.6 m/s) with a slight forward drift
/// for 40 frames, then a hover that sways by a millimetre (a drone is never quite still).
fn pose_at(i: usize) -> Isometry3<f64> {
    let k = i.saturating_sub(10).min(40) as f64;
    let sway = if i > 50 { 0.001 * (i % 2) as f64 } else { 0.0 };
    Isometry3::from_parts(
        Translation3::new(0.0005 * k + sway, -0.02 * k, 0.001 * k),
        UnitQuaternion::identity(),
    )
}

/// The rangefinder: distance to the floor with ±1 cm of deterministic noise.
fn range_at(i: usize) -> f32 {
    let noise = [0.01, -0.007, 0.004, -0.01, 0.0][i % 5];
    (FLOOR_Y - pose_at(i).translation.y + noise) as f32
}

/// How the rangefinder reaches the VO.
#[derive(Clone, Copy, PartialEq)]
enum Range {
    None,
    /// A reading taken at every frame.
    EveryFrame,
    /// A 20 Hz rangefinder: each frame gets the latest reading, stamped with its own time
    /// (some readings reach two frames, none is fresh at every frame).
    Held20Hz,
}

/// The true floor distance at `t_us` (the climb interpolated between frames) with the
/// deterministic noise of the reading's index.
fn range_at_time(t_us: u64, k: usize) -> f32 {
    let f = t_us as f64 / 33_333.0;
    let (i, a) = (f.floor() as usize, f.fract());
    let y = pose_at(i).translation.y * (1.0 - a) + pose_at(i + 1).translation.y * a;
    let noise = [0.01, -0.007, 0.004, -0.01, 0.0][k % 5];
    (FLOOR_Y - y + noise) as f32
}

fn run(cfg: VoConfig, range: Range) -> Vec<(usize, VoEstimate)> {
    let mut vo = Vo::new(cfg).unwrap();
    (0..70)
        .map(|i| {
            let img = common::room::render_room(&pose_at(i), false, W, H, F);
            let e = vo
                .process(&FrameInput {
                    t_us: i as u64 * 33_333,
                    image: ImageView::new(&img, W, H, W).unwrap(),
                    range: match range {
                        Range::None => None,
                        Range::EveryFrame => Some(vo::RangeReading {
                            t_us: i as u64 * 33_333,
                            metres: range_at(i),
                        }),
                        Range::Held20Hz => {
                            let k = i * 33_333 / 50_000;
                            let t_us = k as u64 * 50_000;
                            Some(vo::RangeReading {
                                t_us,
                                metres: range_at_time(t_us, k),
                            })
                        }
                    },
                    imu: &[],
                })
                .unwrap();
            (i, e)
        })
        .collect()
}

#[test]
fn every_claimed_position_during_a_climb_is_metric_and_covered() {
    check_climb(run(config(), Range::EveryFrame));
}

/// A rangefinder slower than the camera: each reading is paired with the map's height at its
/// own time, once (taken as fresh at every frame, a held reading lags the climb).
#[test]
fn a_slower_rangefinder_gives_the_same_metres() {
    check_climb(run(config(), Range::Held20Hz));
}

fn check_climb(est: Vec<(usize, VoEstimate)>) {
    let mut moving_claims = 0;
    for (i, e) in &est {
        if e.quality == 0 {
            continue;
        }
        let truth = pose_at(*i).translation.vector;
        let err = e.pose.translation.vector - truth;
        let cov = e.pose_covariance.fixed_view::<3, 3>(0, 0).into_owned();
        let nees = err.dot(&(cov.try_inverse().unwrap() * err));
        // 3σ in three dimensions: χ²(3) at 99.7 % is 14.2.
        assert!(
            nees < 14.2,
            "frame {i}: error {err:?} m, σ {:?} m, NEES {nees}",
            cov.diagonal().map(f64::sqrt)
        );
        assert!(
            err.norm() < 0.06,
            "frame {i}: position {:?} vs truth {truth:?}",
            e.pose.translation.vector
        );
        if truth.norm() > 0.05 {
            moving_claims += 1;
            assert!(matches!(e.scale, ScaleStatus::Metric { .. }), "frame {i}");
        }
    }
    // The climb is tracked (not just refused): most frames after the first metres of parallax.
    assert!(
        moving_claims >= 40,
        "only {moving_claims} claimed frames off the ground"
    );
    let (_, last) = est.last().unwrap();
    let climbed = -last.pose.translation.vector.y;
    assert!((climbed - 0.8).abs() < 0.04, "climbed {climbed} m of 0.8 m");
}

#[test]
fn without_its_rangefinder_a_metric_vo_claims_no_moving_pose() {
    let mut cfg = config();
    cfg.require_metric_scale = true;
    for (i, e) in run(cfg, Range::None) {
        if i >= 12 {
            assert_eq!(e.quality, 0, "frame {i}: claimed {:?}", e.pose.translation);
            assert!(e.pose_covariance[(0, 0)] > 1e3);
        }
    }
}
