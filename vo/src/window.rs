//! The last few keyframes and what each saw, so the local map can be bundle-adjusted: points
//! triangulated from two views once, and poses from PnP one frame at a time, are refined
//! together against every view in the window.

use std::collections::VecDeque;

use nalgebra::{Rotation3, Vector2, Vector3};

use crate::bundle::{BundleParams, BundleReport, Observation, RotationLink, bundle_adjust};
use crate::pipeline::median;
use crate::pnp::PoseCw;

#[derive(Clone, Debug)]
struct Keyframe {
    pose: PoseCw,
    /// (track id, normalised image point), in increasing id order.
    seen: Vec<(u64, Vector2<f64>)>,
    /// The gyro's rotation from the previous keyframe to this one (cam_this ← cam_prev) and its
    /// weight in the adjustment ([`RotationLink::weight`]).
    gyro: Option<(Rotation3<f64>, f64)>,
}

/// An adjustment may move a keyframe by at most this fraction of the median landmark depth…
const MAX_SHIFT_OF_DEPTH: f64 = 0.1;
/// …and turn it by at most this much; more is a different solution, not a refinement.
const MAX_TURN_RAD: f64 = 0.05;

/// Held keyframes closer together than this fraction of the map's median depth (0.6° of
/// parallax) leave its scale to [`KeyframeWindow::keep_scale`]. Measured where adjustments
/// rescaled the map wrongly: a turn on the spot 0.8–0.9 %, wall_approach slowing to a stop
/// 0.3–0.5 %; the KITTI drive, whose rescalings are corrections, 1.1 % and more.
const UNPINNED_BASELINE_OF_DEPTH: f64 = 0.01;

/// A window whose keyframes turn through more than this is a turn (on the spot, or nearly):
/// its scale rests on the camera's swing, however far apart the held keyframes are
/// (yaw_in_place: 3 of 3 CI seeds with it, 2 without; the KITTI drive turns 0.17–0.46 rad
/// over a window).
const TURNING_WINDOW_RAD: f64 = 0.6;

/// A sliding window of keyframes; the oldest two hold the gauge, and the map's scale is kept
/// as it was ([`KeyframeWindow::keep_scale`]).
#[derive(Clone, Debug)]
pub struct KeyframeWindow {
    frames: VecDeque<Keyframe>,
    capacity: usize,
    // Scratch, reused across adjustments.
    poses: Vec<PoseCw>,
    links: Vec<RotationLink>,
    points: Vec<Vector3<f64>>,
    obs: Vec<Observation>,
    used: Vec<u32>,
}

impl KeyframeWindow {
    pub fn new(capacity: usize) -> Self {
        Self {
            frames: VecDeque::with_capacity(capacity + 1),
            capacity: capacity.max(2),
            poses: Vec::new(),
            links: Vec::new(),
            points: Vec::new(),
            obs: Vec::new(),
            used: Vec::new(),
        }
    }

    pub fn clear(&mut self) {
        self.frames.clear();
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Adds a keyframe (dropping the oldest beyond capacity); `seen` in increasing id order;
    /// `gyro`: the gyro's rotation from the previous keyframe and its weight, where known.
    pub fn push(
        &mut self,
        pose: PoseCw,
        seen: impl Iterator<Item = (u64, Vector2<f64>)>,
        gyro: Option<(Rotation3<f64>, f64)>,
    ) {
        if self.frames.len() == self.capacity {
            self.frames.pop_front();
        }
        self.frames.push_back(Keyframe {
            pose,
            seen: seen.collect(),
            gyro,
        });
    }

    /// Adds observations (of tracks born at it, ids above those it holds) to the newest keyframe.
    pub fn extend_newest(&mut self, seen: impl Iterator<Item = (u64, Vector2<f64>)>) {
        if let Some(k) = self.frames.back_mut() {
            k.seen.extend(seen);
        }
    }

    /// Whether an adjustment refined the window rather than re-solved it: no keyframe moved
    /// by more than [`MAX_SHIFT_OF_DEPTH`] of the map's median depth or turned more than
    /// [`MAX_TURN_RAD`]. A window of short baselines (just after take-off) leaves the scale
    /// weakly pinned, and an adjustment that runs away there would hand the flight controller
    /// a confident pose metres off; keeping the pre-adjustment estimate is the safe answer.
    fn plausible(&self, report: &BundleReport) -> bool {
        if !report.final_cost.is_finite() {
            return false;
        }
        let Some(newest) = self.poses.last() else {
            return false;
        };
        let c = newest.center();
        let mut depth: Vec<f64> = self.points.iter().map(|p| (p - c).norm()).collect();
        let limit = MAX_SHIFT_OF_DEPTH * median(&mut depth);
        self.frames.iter().zip(&self.poses).all(|(k, p)| {
            let turn = ((k.pose.r.transpose() * p.r).trace() - 1.0) / 2.0;
            (k.pose.center() - p.center()).norm() <= limit
                && turn.clamp(-1.0, 1.0).acos() <= MAX_TURN_RAD
        })
    }

    /// Undoes any change of the map's scale the adjustment made while the held keyframes are
    /// closer than [`UNPINNED_BASELINE_OF_DEPTH`] or the window turns through more than
    /// [`TURNING_WINDOW_RAD`]: the points and the free keyframes are
    /// scaled back about the newest held keyframe's centre by the median change of the
    /// points' distances from it. Two held keyframes fix the scale only through the baseline
    /// between them; through a turn on the spot (or a hover) that is millimetres, the scale
    /// is all but free, and the adjustment let it wander: in `examples/turn_scale` a
    /// 90° turn rescaled the map by 8 % and 12 % at two keyframes, and it read +18 % after
    /// the turn (−4 % with this), and wall_approach's forward flight held 0.38 m RMS off its
    /// set-point (0.04 m with this, median of the CI seeds).
    fn keep_scale(&mut self, before: &[(u64, Vector3<f64>)], fixed: usize) {
        let Some(anchor) = fixed.checked_sub(1).and_then(|i| self.poses.get(i)) else {
            return;
        };
        // Without the gyro's links the keyframes' rotations are free too, and a rescaling
        // comes with the rotations it corrects: undone, the rendered office_tour flown
        // without an IMU (`vobench vo`, 2250 frames) went from 0.44 to 0.59 m Sim(3) ATE.
        if self.links.is_empty() {
            return;
        }
        let c = anchor.center();
        // Held keyframes further apart pin the scale, and an adjustment that rescales the map
        // there corrects it (the KITTI drive: 1.1–9.6 % of the depth, rescaled by −4…+3 %;
        // undoing those took its Sim(3) ATE from 0.079 to 0.35 m).
        let mut depth: Vec<f64> = before.iter().map(|(_, p)| (p - c).norm()).collect();
        let oldest = &self.poses[0];
        let newest = self.poses.last().expect("the anchor is one of them");
        let turned = Rotation3::from_matrix_unchecked(newest.r * oldest.r.transpose()).angle();
        if (c - oldest.center()).norm() >= UNPINNED_BASELINE_OF_DEPTH * median(&mut depth)
            && turned < TURNING_WINDOW_RAD
        {
            return;
        }
        let mut ratios: Vec<f64> = self
            .used
            .iter()
            .zip(before)
            .filter(|(u, _)| **u > 0)
            .filter_map(|(u, (_, p0))| {
                let d0 = (p0 - c).norm();
                (d0 > 1e-9).then(|| (self.points[*u as usize - 1] - c).norm() / d0)
            })
            .collect();
        // No point to compare (median 0) or a degenerate change: nothing to undo.
        let k = median(&mut ratios);
        if !(k.is_finite() && k > 0.0) {
            return;
        }
        for p in &mut self.points {
            *p = c + (*p - c) / k;
        }
        for pose in self.poses.iter_mut().skip(fixed) {
            let centre = c + (pose.center() - c) / k;
            pose.t = -pose.r * centre;
        }
    }

    /// Bundle-adjusts the window against `landmarks` ((track id, world point), increasing id),
    /// using the points seen by at least two keyframes; writes the refined points back and
    /// returns the refined newest pose. `None` when there is nothing to adjust.
    pub fn adjust(
        &mut self,
        landmarks: &mut [(u64, Vector3<f64>)],
        params: &BundleParams,
    ) -> Option<(PoseCw, BundleReport)> {
        if self.frames.len() < 2 || landmarks.is_empty() {
            return None;
        }
        // How many keyframes see each landmark.
        self.used.clear();
        self.used.resize(landmarks.len(), 0);
        for k in &self.frames {
            for (id, _) in &k.seen {
                if let Ok(j) = landmarks.binary_search_by_key(id, |l| l.0) {
                    self.used[j] += 1;
                }
            }
        }
        // Point slots for the landmarks seen twice or more (`used` becomes slot + 1, or 0).
        self.points.clear();
        for (j, u) in self.used.iter_mut().enumerate() {
            if *u >= 2 {
                self.points.push(landmarks[j].1);
                *u = self.points.len() as u32;
            } else {
                *u = 0;
            }
        }
        if self.points.len() < 6 {
            return None;
        }
        self.obs.clear();
        self.poses.clear();
        for (i, k) in self.frames.iter().enumerate() {
            self.poses.push(k.pose);
            for (id, xy) in &k.seen {
                if let Ok(j) = landmarks.binary_search_by_key(id, |l| l.0)
                    && self.used[j] > 0
                {
                    self.obs.push(Observation {
                        pose: i,
                        point: self.used[j] as usize - 1,
                        xy: *xy,
                    });
                }
            }
        }
        // The gyro between neighbours in the window (the oldest one's link leads outside it).
        self.links.clear();
        for (j, k) in self.frames.iter().enumerate().skip(1) {
            if let Some((r_ji, weight)) = k.gyro {
                self.links.push(RotationLink {
                    i: j - 1,
                    j,
                    r_ji,
                    weight,
                });
            }
        }
        let report = bundle_adjust(
            &mut self.poses,
            &mut self.points,
            &self.obs,
            &self.links,
            params,
        );
        self.keep_scale(landmarks, params.fixed);
        if !self.plausible(&report) {
            return None;
        }
        for (k, p) in self.frames.iter_mut().zip(&self.poses) {
            k.pose = *p;
        }
        for (j, u) in self.used.iter().enumerate() {
            if *u > 0 {
                landmarks[j].1 = self.points[*u as usize - 1];
            }
        }
        Some((*self.poses.last()?, report))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    /// `n` points spread over a wall-like patch 3–5 units ahead.
    fn scene_points(n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|i| {
                let a = i as f64;
                Vector3::new(
                    (a * 0.37).sin() * 2.0,
                    (a * 0.71).cos(),
                    4.0 + (a * 0.13).sin(),
                )
            })
            .collect()
    }

    #[test]
    fn adjusting_a_window_pulls_a_displaced_point_and_newest_pose_back() {
        let pts = scene_points(40);
        let poses: Vec<PoseCw> = (0..4)
            .map(|i| {
                let r = Rotation3::from_euler_angles(0.0, 0.02 * i as f64, 0.0).into_inner();
                PoseCw {
                    r,
                    t: -r * Vector3::new(0.25 * i as f64, 0.0, 0.05 * i as f64),
                }
            })
            .collect();
        let mut w = KeyframeWindow::new(3);
        for (i, p) in poses.iter().enumerate() {
            let start = if i == 3 {
                PoseCw {
                    r: p.r,
                    t: p.t + Vector3::new(0.03, -0.02, 0.05),
                }
            } else {
                *p
            };
            w.push(
                start,
                pts.iter().enumerate().map(|(j, x)| {
                    let c = p.apply(x);
                    (j as u64 * 2, Vector2::new(c.x / c.z, c.y / c.z))
                }),
                None,
            );
        }
        assert_eq!(w.len(), 3, "the oldest keyframe leaves the window");
        let mut lms: Vec<(u64, Vector3<f64>)> = pts
            .iter()
            .enumerate()
            .map(|(j, x)| (j as u64 * 2, *x))
            .collect();
        lms[5].1 += Vector3::new(0.3, 0.0, 0.5);
        let params = BundleParams {
            huber: 0.01,
            max_iterations: 30,
            fixed: 2,
        };
        let (newest, rep) = w.adjust(&mut lms, &params).unwrap();
        assert!(rep.final_cost < 1e-14, "{rep:?}");
        assert!((newest.center() - poses[3].center()).norm() < 1e-6);
        assert!((lms[5].1 - pts[5]).norm() < 1e-5);
    }

    /// Two held keyframes with one centre (a turn on the spot, the gyro linking them) leave
    /// the scale free: a newest keyframe placed 50 % too far and noisy points must not
    /// rescale the map.
    #[test]
    fn a_window_turning_on_the_spot_keeps_the_map_scale() {
        let pts = scene_points(60);
        let yawed = |yaw: f64, centre: Vector3<f64>| {
            let r = Rotation3::from_euler_angles(0.0, yaw, 0.0).into_inner();
            PoseCw { r, t: -r * centre }
        };
        let truth = [
            yawed(0.0, Vector3::zeros()),
            yawed(0.05, Vector3::zeros()),
            yawed(0.1, Vector3::new(0.01, 0.0, 0.004)),
            yawed(0.15, Vector3::new(0.02, 0.0, 0.01)),
        ];
        let mut w = KeyframeWindow::new(4);
        for (i, p) in truth.iter().enumerate() {
            let start = if i >= 2 {
                yawed(0.05 * i as f64, p.center() * 1.5)
            } else {
                *p
            };
            w.push(
                start,
                pts.iter().enumerate().map(|(j, x)| {
                    let c = p.apply(x);
                    (j as u64, Vector2::new(c.x / c.z, c.y / c.z))
                }),
                // The gyro's turn from the previous keyframe.
                i.checked_sub(1).map(|h| {
                    let r_ji = p.r * truth[h].r.transpose();
                    (Rotation3::from_matrix_unchecked(r_ji), 1.0)
                }),
            );
        }
        // Depth noise of a few per cent, as two-view triangulation on a short baseline gives.
        let lms0: Vec<(u64, Vector3<f64>)> = pts
            .iter()
            .enumerate()
            .map(|(j, x)| (j as u64, x * (1.0 + 0.03 * (j as f64 * 1.7).sin())))
            .collect();
        let mut lms = lms0.clone();
        let params = BundleParams {
            huber: 0.01,
            max_iterations: 30,
            fixed: 2,
        };
        w.adjust(&mut lms, &params).unwrap();
        let mut ratios: Vec<f64> = lms
            .iter()
            .zip(&lms0)
            .map(|(a, b)| a.1.norm() / b.1.norm())
            .collect();
        ratios.sort_by(f64::total_cmp);
        let k = ratios[ratios.len() / 2];
        assert!((k - 1.0).abs() < 1e-6, "the map was rescaled by {k}");
    }
}
