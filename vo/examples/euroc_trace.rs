//! Per-frame trace of the VO on a EuRoC sequence written by `vobench render` (pinhole
//! 640×480, fx = fy = 320, forward camera): state, tracks, landmarks, inliers, keyframes,
//! position and the ground truth camera position, for finding where an estimate goes wrong.
//!
//! `cargo run --release -p vo --example euroc_trace -- SEQ/mav0 [EVERY]`

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use vo::{CameraIntrinsics, FrameInput, ImageView, Vo, VoConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let root = std::path::PathBuf::from(&args[1]);
    let every: usize = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(1);
    let mut frames: Vec<(u64, std::path::PathBuf)> = std::fs::read_dir(root.join("cam0/data"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| {
            (
                p.file_stem()
                    .unwrap()
                    .to_str()
                    .unwrap()
                    .parse::<u64>()
                    .unwrap(),
                p,
            )
        })
        .collect();
    frames.sort();
    let gt: Vec<(u64, [f64; 3])> =
        std::fs::read_to_string(root.join("state_groundtruth_estimate0/data.csv"))
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| {
                let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
                (v[0] as u64, [v[1], v[2], v[3]])
            })
            .collect();
    let mut cfg = VoConfig::new(CameraIntrinsics::pinhole(
        640, 480, 320.0, 320.0, 320.0, 240.0,
    ));
    let r = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    cfg.body_from_camera = Isometry3::from_parts(
        Translation3::new(0.08, 0.0, 0.02),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r)),
    );
    cfg.max_features = 307;
    cfg.cell_size = 28;
    // VO_BA=N sets the local bundle adjustment window (0 turns it off), for A/B runs.
    if let Ok(v) = std::env::var("VO_BA") {
        cfg.local_ba_keyframes = v.parse().expect("VO_BA must be a number of keyframes");
    }
    let mut vo = Vo::new(cfg).unwrap();
    let (mut est, mut truth, mut ms) = (Vec::new(), Vec::new(), Vec::new());
    for (k, (t_ns, p)) in frames.iter().enumerate() {
        let img = image::open(p).unwrap().to_luma8();
        let t0 = std::time::Instant::now();
        let e = vo
            .process(&FrameInput {
                t_us: t_ns / 1000,
                image: ImageView::new(img.as_raw(), 640, 480, 640).unwrap(),
                range: None,
                imu: &[],
            })
            .unwrap();
        ms.push(t0.elapsed().as_secs_f64() * 1e3);
        let g = gt
            .iter()
            .find(|(t, _)| t == t_ns)
            .map(|g| g.1)
            .unwrap_or([0.0; 3]);
        if e.quality > 0 {
            est.push(e.pose.translation.vector);
            truth.push(nalgebra::Vector3::from(g));
        }
        if k % every == 0 || e.keyframe || e.quality == 0 {
            let q = e.pose.translation.vector;
            println!(
                "{k} t={:.3} {:?} q{} tr{} lm{} in{} kf{} r{} pos [{:.3} {:.3} {:.3}] gt [{:.2} {:.2} {:.2}]",
                *t_ns as f64 * 1e-9,
                e.state,
                e.quality,
                e.num_tracks,
                e.num_landmarks,
                e.num_inliers,
                e.keyframe as u8,
                e.reset_counter,
                q.x,
                q.y,
                q.z,
                g[0],
                g[1],
                g[2]
            );
        }
    }
    // Scale-aligned summary: ATE and end-point error as % of the path (the loop's drift).
    if let Some(s) = vo::align::umeyama(&est, &truth, true) {
        let n = est.len();
        let ate = (est
            .iter()
            .zip(&truth)
            .map(|(e, g)| (s.apply(e) - g).norm_squared())
            .sum::<f64>()
            / n as f64)
            .sqrt();
        let len: f64 = truth.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        let end =
            (s.scale * (s.rotation * (est[n - 1] - est[0])) - (truth[n - 1] - truth[0])).norm();
        println!(
            "summary: claimed {n}/{} ATE(Sim3) {ate:.3} m, end error {:.2} % of {len:.1} m, scale {:.3}, {:.2} ms/frame",
            frames.len(),
            100.0 * end / len,
            s.scale,
            ms.iter().sum::<f64>() / ms.len() as f64
        );
    }
}
