//! Loss is reported, not hidden: when the picture stops supporting an estimate — the lights
//! go out (a dark, noisy frame), the camera sees a white wall — the VO drops its claim within
//! half a second (15 frames at 30 Hz), with an inflated covariance, and when it can see again
//! it re-initialises and counts the reset.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use vo::{CameraIntrinsics, FrameInput, ImageView, Vo, VoConfig, VoEstimate};

mod common;

const W: usize = 320;
const H: usize = 240;
const F: f64 = 250.0;
/// Half a second of frames at 30 Hz.
const DETECT_FRAMES: usize = 15;

fn pose_at(i: usize) -> Isometry3<f64> {
    let t = i as f64;
    Isometry3::from_parts(
        Translation3::new(0.02 * t, 0.0, 0.008 * t),
        UnitQuaternion::identity(),
    )
}

/// The room at `gain` of its brightness plus sensor noise of ±`noise` grey levels.
fn frame(i: usize, gain: f64, noise: f64) -> Vec<u8> {
    let img = common::room::render_room(&pose_at(i), false, W, H, F);
    img.iter()
        .enumerate()
        .map(|(k, &p)| {
            let n = (common::room::hash(k as i64, i as i64, 99) - 0.5) * 2.0 * noise;
            (p as f64 * gain + n).round().clamp(0.0, 255.0) as u8
        })
        .collect()
}

fn step(vo: &mut Vo, i: usize, img: &[u8]) -> VoEstimate {
    vo.process(&FrameInput {
        t_us: i as u64 * 33_333,
        image: ImageView::new(img, W, H, W).unwrap(),
        range: None,
        imu: &[],
    })
    .unwrap()
}

#[test]
fn lights_out_is_reported_within_half_a_second_and_recovery_counts_a_reset() {
    let mut vo = Vo::new(VoConfig::new(CameraIntrinsics::pinhole(
        W,
        H,
        F,
        F,
        W as f64 / 2.0,
        H as f64 / 2.0,
    )))
    .unwrap();
    for i in 0..40 {
        let e = step(&mut vo, i, &frame(i, 1.0, 2.0));
        if i == 39 {
            assert!(
                e.quality > 50,
                "not tracking before the lights go out: {e:?}"
            );
        }
    }
    // Lights out: 2 % of the light, the sensor's noise unchanged.
    let mut qs = Vec::new();
    for i in 40..70 {
        let e = step(&mut vo, i, &frame(i, 0.02, 2.0));
        qs.push(e.quality);
        if e.quality == 0 {
            assert!(e.pose_covariance[(0, 0)] > 1e3, "frame {i}: {e:?}");
        }
    }
    let first_loss = qs.iter().position(|q| *q == 0);
    assert!(
        first_loss.is_some_and(|k| k < DETECT_FRAMES),
        "qualities in the dark: {qs:?}"
    );
    assert!(
        qs[DETECT_FRAMES..].iter().all(|q| *q == 0),
        "claimed a pose in the dark again: {qs:?}"
    );
    // Lights on: re-initialised, the reset counted.
    let recovered = (70..120).find_map(|i| {
        let e = step(&mut vo, i, &frame(i, 1.0, 2.0));
        (e.quality > 0).then_some(e)
    });
    let e = recovered.expect("no recovery after the lights came back");
    assert_eq!(e.reset_counter, 1);
}

#[test]
fn the_same_frames_give_the_same_estimates() {
    let run = || {
        let mut vo = Vo::new(VoConfig::new(CameraIntrinsics::pinhole(
            W,
            H,
            F,
            F,
            W as f64 / 2.0,
            H as f64 / 2.0,
        )))
        .unwrap();
        (0..50)
            .map(|i| {
                let gain = if (30..38).contains(&i) { 0.02 } else { 1.0 };
                let e = step(&mut vo, i, &frame(i, gain, 2.0));
                format!(
                    "{:?} {:?} {} {}",
                    e.pose, e.pose_covariance, e.quality, e.reset_counter
                )
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run(), run());
}
