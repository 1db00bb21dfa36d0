//! What a run measured, and `metrics.json`.
//!
//! The bench alone sees the truth and every estimate, so the figures are computed here from
//! samples the run loop records: the true pose against the hold set-point (drift), the VO's
//! estimate as the flight controller received it against the truth at its capture time, and
//! the flight controller's own belief against the truth. Everything outside [`Timing`] is a
//! function of sim time and seeded randomness only, so a rerun is byte-identical.

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

/// One sample of the truth, with what the mission wanted at that moment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    pub t: f64,
    pub position: Vector3<f64>,
    /// The hold set-point, when the mission is in a hold phase.
    pub hold_setpoint: Option<Vector3<f64>>,
}

/// One VO estimate, in the world frame, with the truth at its capture time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoSample {
    pub t: f64,
    pub position: Vector3<f64>,
    pub truth: Vector3<f64>,
    /// Reported 3×3 position covariance (world frame).
    pub covariance: Matrix3<f64>,
    pub quality: u8,
    pub tracking: bool,
    /// What the VO said about itself, for `vo.csv`.
    pub diag: VoDiag,
}

/// The VO's own account of a frame: its state, what it tracked and the scale it used.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VoDiag {
    pub state: &'static str,
    pub tracks: u32,
    pub landmarks: u32,
    pub inliers: u32,
    pub resets: u32,
    pub keyframe: bool,
    /// Metres per map unit and its relative 1σ, when the scale is known.
    pub scale: Option<(f64, f64)>,
}

/// Hold drift: the true position against the set-point during hold phases.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Hold {
    /// Horizontal, RMS over every hold sample, m.
    pub drift_rms_m: f64,
    pub drift_max_m: f64,
    /// Horizontal drift at the last hold sample, m.
    pub drift_final_m: f64,
    /// Vertical error, RMS, m.
    pub vertical_rms_m: f64,
    /// Seconds of hold the figures cover.
    pub duration_s: f64,
}

impl Hold {
    pub fn from_samples(samples: &[TruthSample]) -> Option<Hold> {
        let held: Vec<(f64, Vector3<f64>)> = samples
            .iter()
            .filter_map(|s| s.hold_setpoint.map(|sp| (s.t, s.position - sp)))
            .collect();
        let (first, last) = (held.first()?, held.last()?);
        let n = held.len() as f64;
        let horiz = |e: &Vector3<f64>| e.xy().norm();
        Some(Hold {
            drift_rms_m: (held.iter().map(|(_, e)| horiz(e).powi(2)).sum::<f64>() / n).sqrt(),
            drift_max_m: held.iter().map(|(_, e)| horiz(e)).fold(0.0, f64::max),
            drift_final_m: horiz(&last.1),
            vertical_rms_m: (held.iter().map(|(_, e)| e.z * e.z).sum::<f64>() / n).sqrt(),
            duration_s: last.0 - first.0,
        })
    }
}

/// Normalised estimation error squared of a 3-D position error under its covariance; `None`
/// when the covariance is not positive definite.
pub fn nees(error: &Vector3<f64>, covariance: &Matrix3<f64>) -> Option<f64> {
    let chol = covariance.cholesky()?;
    Some(error.dot(&chol.solve(error)))
}

/// The 3σ bound of a 3-D error: the χ²(3) quantile at 99.73%, the mass a 1-D Gaussian holds
/// within ±3σ. An error with NEES at most this lies inside the reported 3σ ellipsoid.
pub const CHI2_3DOF_3SIGMA: f64 = 14.16;

/// VO accuracy and honesty, as the flight controller received it (no alignment).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct VoHonesty {
    /// RMS of the position error over tracked frames, m.
    pub error_rms_m: f64,
    /// Mean NEES over frames that claimed a pose (quality > 0); 3 is ideal for 3-D.
    pub nees_mean: f64,
    /// Fraction of frames with quality > 0 whose error lies inside the reported 3σ bound.
    pub within_3sigma_fraction: f64,
    /// Frames that claimed a pose: with none, the figures above describe nothing.
    pub claimed: usize,
}

impl VoHonesty {
    pub fn from_samples(samples: &[VoSample]) -> VoHonesty {
        let claimed: Vec<&VoSample> = samples.iter().filter(|s| s.quality > 0).collect();
        if claimed.is_empty() {
            return VoHonesty::default();
        }
        let n = claimed.len() as f64;
        let errs: Vec<Vector3<f64>> = claimed.iter().map(|s| s.position - s.truth).collect();
        let nees: Vec<f64> = claimed
            .iter()
            .zip(&errs)
            .map(|(s, e)| nees(e, &s.covariance).unwrap_or(f64::INFINITY))
            .collect();
        VoHonesty {
            error_rms_m: (errs.iter().map(|e| e.norm_squared()).sum::<f64>() / n).sqrt(),
            nees_mean: nees.iter().sum::<f64>() / n,
            within_3sigma_fraction: nees.iter().filter(|v| **v <= CHI2_3DOF_3SIGMA).count() as f64
                / n,
            claimed: claimed.len(),
        }
    }
}

/// How the VO answered one fault that blinds the camera (lights off, blackout, frozen image).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultResponse {
    pub kind: String,
    pub at_s: f64,
    /// When the fault ends; `None` when it lasts to the end.
    pub until_s: Option<f64>,
    /// Seconds from the fault to the first frame claiming no pose; `None`: never reported.
    pub detect_s: Option<f64>,
    /// Seconds from the fault's end to the first frame claiming a pose again.
    pub recover_s: Option<f64>,
}

/// The faults of a scene that take the VO's sight away.
pub fn blinds_the_camera(f: &scenes::Fault) -> bool {
    matches!(f.kind(), "lights_off" | "camera_blackout" | "camera_freeze")
}

/// Loss detection and recovery after each blinding fault, from the VO's per-frame samples.
pub fn fault_responses(faults: &[scenes::Fault], samples: &[VoSample]) -> Vec<FaultResponse> {
    faults
        .iter()
        .filter(|f| blinds_the_camera(f))
        .map(|f| {
            let at = f.at();
            let until = f.duration().map(|d| at + d);
            let detect = samples
                .iter()
                .filter(|s| s.t >= at && until.is_none_or(|u| s.t < u))
                .find(|s| !s.tracking)
                .map(|s| s.t - at);
            let recover = until.and_then(|u| {
                samples
                    .iter()
                    .find(|s| s.t >= u && s.tracking)
                    .map(|s| s.t - u)
            });
            FaultResponse {
                kind: f.kind().to_string(),
                at_s: at,
                until_s: until,
                detect_s: detect,
                recover_s: recover,
            }
        })
        .collect()
}

/// Mean and 99th percentile of a list of milliseconds (0 for an empty list).
pub fn mean_p99(ms: &[f64]) -> (f64, f64) {
    if ms.is_empty() {
        return (0.0, 0.0);
    }
    let mut v = ms.to_vec();
    v.sort_by(f64::total_cmp);
    let idx = ((v.len() as f64 * 0.99).ceil() as usize).clamp(1, v.len()) - 1;
    (v.iter().sum::<f64>() / v.len() as f64, v[idx])
}

/// Root-mean-square of the distances between paired points.
pub fn rms_error(pairs: impl IntoIterator<Item = (Vector3<f64>, Vector3<f64>)>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (a, b) in pairs {
        sum += (a - b).norm_squared();
        n += 1;
    }
    if n == 0 { 0.0 } else { (sum / n as f64).sqrt() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: f64, x: f64, z: f64, hold: bool) -> TruthSample {
        TruthSample {
            t,
            position: Vector3::new(x, 0.0, z),
            hold_setpoint: hold.then(|| Vector3::new(0.0, 0.0, 1.0)),
        }
    }

    #[test]
    fn hold_drift_counts_only_hold_phases() {
        let s = [
            sample(0.0, 5.0, 0.0, false), // climbing: ignored
            sample(1.0, 0.3, 1.0, true),
            sample(2.0, 0.4, 1.1, true),
            sample(3.0, 9.0, 0.0, false),
        ];
        let h = Hold::from_samples(&s).unwrap();
        assert!((h.drift_rms_m - ((0.09f64 + 0.16) / 2.0).sqrt()).abs() < 1e-12);
        assert!((h.drift_max_m - 0.4).abs() < 1e-12);
        assert!((h.drift_final_m - 0.4).abs() < 1e-12);
        assert!((h.vertical_rms_m - (0.01f64 / 2.0).sqrt()).abs() < 1e-9);
        assert!((h.duration_s - 1.0).abs() < 1e-12);
        assert!(Hold::from_samples(&s[..1]).is_none());
    }

    #[test]
    fn nees_of_a_one_sigma_error_is_one_per_axis() {
        let cov = Matrix3::from_diagonal(&Vector3::new(0.04, 0.04, 0.01));
        let e = Vector3::new(0.2, 0.0, 0.0);
        assert!((nees(&e, &cov).unwrap() - 1.0).abs() < 1e-12);
        assert!(nees(&e, &Matrix3::zeros()).is_none());
    }

    #[test]
    fn an_overconfident_vo_is_caught() {
        let honest = VoSample {
            t: 0.0,
            position: Vector3::new(0.1, 0.0, 0.0),
            truth: Vector3::zeros(),
            covariance: Matrix3::identity() * 0.01,
            quality: 80,
            tracking: true,
            diag: VoDiag::default(),
        };
        let liar = VoSample {
            covariance: Matrix3::identity() * 1e-6,
            ..honest
        };
        let blind = VoSample {
            quality: 0,
            position: Vector3::new(50.0, 0.0, 0.0),
            ..honest
        };
        let h = VoHonesty::from_samples(&[honest, blind]);
        assert_eq!(
            h.within_3sigma_fraction, 1.0,
            "a blind frame claims nothing"
        );
        let l = VoHonesty::from_samples(&[liar]);
        assert_eq!(l.within_3sigma_fraction, 0.0);
        assert!(l.nees_mean > 1000.0);
    }

    #[test]
    fn loss_is_timed_from_the_fault() {
        let faults: Vec<scenes::Fault> = toml::from_str::<toml::Table>(
            "[[f]]\nkind = \"camera_blackout\"\nat = 1.0\nduration = 1.0\n[[f]]\nkind = \"wind\"\nat = 0.0\nvelocity = [1.0, 0.0, 0.0]\n",
        )
        .unwrap()["f"]
            .clone()
            .try_into()
            .unwrap();
        let s = |t: f64, tracking: bool| VoSample {
            t,
            position: Vector3::zeros(),
            truth: Vector3::zeros(),
            covariance: Matrix3::identity(),
            quality: if tracking { 50 } else { 0 },
            tracking,
            diag: VoDiag::default(),
        };
        let samples: Vec<VoSample> = (0..40)
            .map(|k| {
                let t = k as f64 / 10.0;
                s(t, !(1.3..2.5).contains(&t))
            })
            .collect();
        let r = fault_responses(&faults, &samples);
        assert_eq!(r.len(), 1, "wind does not blind the camera: {r:?}");
        assert!((r[0].detect_s.unwrap() - 0.3).abs() < 1e-9, "{r:?}");
        assert!((r[0].recover_s.unwrap() - 0.5).abs() < 1e-9, "{r:?}");
        let all_tracking: Vec<VoSample> = (0..40).map(|k| s(k as f64 / 10.0, true)).collect();
        assert_eq!(fault_responses(&faults, &all_tracking)[0].detect_s, None);
    }

    #[test]
    fn percentiles() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(mean_p99(&v), (50.5, 99.0));
        assert_eq!(mean_p99(&[]), (0.0, 0.0));
    }
}
