//! Speed of the pipeline on 640×480 frames of the synthetic room, one core:
//! `cargo run --release -p vo --example bench_synthetic [FRAMES] [REPS] [klt|orb] [THREADS]`
//! (KLT's threads, default 1: one core). Frames are rendered first,
//! only `Vo::process` is timed (per frame, the fastest of REPS identical passes). Prints mean / median / p99 ms per frame and the Sim(3) ATE.

#[path = "../tests/common/room.rs"]
mod room;

use std::time::Instant;

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion};
use vo::{CameraIntrinsics, FrameInput, ImageView, Vo, VoConfig};

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(150);
    let (w, h, f) = (640usize, 480usize, 500.0);
    let pose = |i: usize| {
        let t = i as f64;
        Isometry3::from_parts(
            Translation3::new(0.01 * t, 0.002 * (t * 0.1).sin(), 0.004 * t),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_euler_angles(
                0.0,
                0.001 * t,
                0.0,
            )),
        )
    };
    let frames: Vec<Vec<u8>> = (0..n)
        .map(|i| room::render_room(&pose(i), false, w, h, f))
        .collect();
    // The machine may be shared: run the same deterministic pass several times and keep each
    // frame's fastest time, which removes preemption by other processes.
    let reps: usize = std::env::args()
        .nth(2)
        .and_then(|a| a.parse().ok())
        .unwrap_or(5);
    let frontend = match std::env::args().nth(3).as_deref() {
        None | Some("klt") => vo::Frontend::Klt,
        Some("orb") => vo::Frontend::Orb,
        Some(o) => panic!("frontend {o}: expected klt or orb"),
    };
    let threads: usize = std::env::args()
        .nth(4)
        .map_or(1, |a| a.parse().expect("THREADS: a count"));
    let mut ms = vec![f64::MAX; n];
    let (mut est, mut gt) = (Vec::new(), Vec::new());
    for rep in 0..reps {
        let cam = CameraIntrinsics::pinhole(w, h, f, f, w as f64 / 2.0, h as f64 / 2.0);
        let mut cfg = VoConfig::new(cam);
        cfg.frontend = frontend;
        cfg.klt.threads = threads;
        let mut vo = Vo::new(cfg).unwrap();
        for (i, img) in frames.iter().enumerate() {
            let input = FrameInput {
                t_us: i as u64 * 33_333,
                image: ImageView::new(img, w, h, w).unwrap(),
                range: None,
                imu: &[],
            };
            let t0 = Instant::now();
            let e = vo.process(&input).unwrap();
            ms[i] = ms[i].min(t0.elapsed().as_secs_f64() * 1e3);
            if rep == 0 && e.quality > 0 {
                est.push(e.pose.translation.vector);
                gt.push(pose(i).translation.vector);
            }
            if rep == reps - 1 && std::env::var("VO_BENCH_VERBOSE").is_ok() && ms[i] > 2.0 {
                eprintln!(
                    "frame {i}: {:.2} ms {:?} kf {} tracks {} lm {}",
                    ms[i], e.state, e.keyframe, e.num_tracks, e.num_landmarks
                );
            }
        }
    }
    let mut s = ms.clone();
    s.sort_by(f64::total_cmp);
    let mean = ms.iter().sum::<f64>() / ms.len() as f64;
    let p99 = s[((s.len() as f64 * 0.99).ceil() as usize).saturating_sub(1)];
    let sim = vo::align::umeyama(&est, &gt, true).unwrap();
    let ate = (est
        .iter()
        .zip(&gt)
        .map(|(e, g)| (sim.apply(e) - g).norm_squared())
        .sum::<f64>()
        / gt.len() as f64)
        .sqrt();
    let path: f64 = gt.windows(2).map(|p| (p[1] - p[0]).norm()).sum();
    println!(
        "640x480 {}: {n} frames, mean {mean:.3} ms, median {:.3} ms, p99 {p99:.3} ms; tracked {}/{n}, Sim(3) ATE {:.4} m over {path:.2} m",
        frontend.name(),
        s[s.len() / 2],
        est.len(),
        ate
    );
}
