//! One camera frame and the VO's answer to it: the image under the camera's pinhole, the
//! tracked features (inliers and outliers apart, coloured by track age), their flow since the
//! previous frame, the VO's pose, and the per-frame figures; a VO reset or a change of
//! tracking state goes to the event log.

use std::collections::HashMap;

use anyhow::Result;
use nalgebra::Isometry3;
use vo::{TrackingState, VoEstimate};

use super::sdk as rerun;
use super::{PLOTS, Recorder, TRUTH, VO, transform};
use crate::closed_loop::position_block;
use crate::metrics::nees;

/// Track age at which the colour scale saturates, frames.
const OLD_TRACK_FRAMES: f32 = 30.0;

/// Logs frames for one camera; keeps the previous frame's features for their flow.
pub struct FrameLog {
    rec: Recorder,
    /// `<body>/camera`: the pinhole; the image and features lie under it.
    camera: String,
    previous: HashMap<u64, [f32; 2]>,
    resets: u32,
    state: Option<TrackingState>,
    size: [u32; 2],
}

/// A pinhole camera on a body.
#[derive(Debug, Clone, Copy)]
pub struct CameraInfo {
    pub width: u32,
    pub height: u32,
    pub focal: [f64; 2],
    pub principal: [f64; 2],
    pub body_from_camera: Isometry3<f64>,
}

impl From<&sim::camera::CameraModel> for CameraInfo {
    fn from(m: &sim::camera::CameraModel) -> CameraInfo {
        CameraInfo {
            width: m.width,
            height: m.height,
            focal: [m.fx, m.fy],
            principal: [m.cx, m.cy],
            body_from_camera: m.body_from_camera,
        }
    }
}

impl FrameLog {
    /// A camera riding on the body entity `body` (static pinhole and mounting).
    pub fn new(rec: &Recorder, body: &str, cam: &CameraInfo) -> Result<FrameLog> {
        let camera = format!("{body}/camera");
        rec.log_static(camera.as_str(), &transform(&cam.body_from_camera))?;
        rec.log_static(
            camera.as_str(),
            &rerun::Pinhole::from_focal_length_and_resolution(
                [cam.focal[0] as f32, cam.focal[1] as f32],
                [cam.width as f32, cam.height as f32],
            )
            .with_principal_point([cam.principal[0] as f32, cam.principal[1] as f32])
            .with_image_plane_distance(0.4),
        )?;
        rec.log_static(body, &rerun::TransformAxes3D::new(0.25))?;
        Ok(FrameLog {
            rec: rec.clone(),
            camera,
            previous: HashMap::new(),
            resets: 0,
            state: None,
            size: [cam.width, cam.height],
        })
    }

    /// A frame of the closed loop: the true body pose at capture (home frame), what the camera
    /// saw, and the VO's answer with what it cost.
    pub fn camera_frame(
        &mut self,
        gray: &[u8],
        est: &VoEstimate,
        truth: &Isometry3<f64>,
        vo_ms: f64,
        render_ms: f64,
    ) -> Result<()> {
        self.rec.pose(secs(est.t_us), TRUTH, truth)?;
        self.image(est.t_us, gray)?;
        self.estimate(est, Some(truth), vo_ms)?;
        self.render_ms(est.t_us, render_ms)
    }

    /// The 8-bit gray image captured at `t_us`.
    pub fn image(&self, t_us: u64, gray: &[u8]) -> Result<()> {
        self.rec.log_at(
            secs(t_us),
            format!("{}/image", self.camera),
            &rerun::Image::from_l8(gray.to_vec(), self.size),
        )
    }

    /// Metric depth (camera z, m; 0 where nothing was hit) of the frame at `t_us`.
    pub fn depth(&self, t_us: u64, depth: &[f32]) -> Result<()> {
        let bytes: Vec<u8> = depth.iter().flat_map(|d| d.to_le_bytes()).collect();
        self.rec.log_at(
            secs(t_us),
            format!("{}/depth", self.camera),
            &rerun::DepthImage::from_data_type_and_bytes(
                bytes,
                self.size,
                rerun::ChannelDatatype::F32,
            )
            .with_meter(1.0),
        )
    }

    /// The VO's estimate for the frame at `est.t_us`: features, flow, pose and figures.
    /// `truth`: the true body pose at capture (home frame), when the bench knows it.
    pub fn estimate(
        &mut self,
        est: &VoEstimate,
        truth: Option<&Isometry3<f64>>,
        vo_ms: f64,
    ) -> Result<()> {
        let t = secs(est.t_us);
        let features = format!("{}/features", self.camera);
        for (inlier, name) in [(true, "inliers"), (false, "outliers")] {
            let pts: Vec<_> = est.points.iter().filter(|p| p.inlier == inlier).collect();
            // Outliers in red whatever their age, so they stand apart at a glance.
            let colors: Vec<rerun::Color> = if inlier {
                pts.iter().map(|p| age_color(p.age)).collect()
            } else {
                vec![rerun::Color::from_rgb(255, 40, 40)]
            };
            let points = rerun::Points2D::new(pts.iter().map(|p| p.px))
                .with_colors(colors)
                .with_radii([if inlier { 3.0 } else { 2.0 }]);
            self.rec.log_at(t, format!("{features}/{name}"), &points)?;
        }
        let (origins, vectors): (Vec<[f32; 2]>, Vec<[f32; 2]>) = est
            .points
            .iter()
            .filter_map(|p| {
                let q = self.previous.get(&p.id)?;
                Some((*q, [p.px[0] - q[0], p.px[1] - q[1]]))
            })
            .unzip();
        self.rec.log_at(
            t,
            format!("{features}/flow"),
            &rerun::Arrows2D::from_vectors(vectors)
                .with_origins(origins)
                .with_colors([rerun::Color::from_rgb(80, 200, 255)])
                .with_radii([0.5]),
        )?;
        self.previous = est.points.iter().map(|p| (p.id, p.px)).collect();

        let claims = est.quality > 0;
        if claims {
            self.rec.pose(t, VO, &est.pose)?;
        }
        if let Some(truth) = truth.filter(|_| claims) {
            let err = est.pose.translation.vector - truth.translation.vector;
            self.rec
                .scalar(t, &format!("{PLOTS}/metres/vo_error"), err.norm())?;
            if let Some(n) = nees(&err, &position_block(&est.pose_covariance)) {
                self.rec.scalar(t, &format!("{PLOTS}/nees/vo"), n)?;
            }
        }
        self.rec
            .scalar(t, &format!("{PLOTS}/vo/quality"), est.quality as f64)?;
        self.rec
            .scalar(t, &format!("{PLOTS}/vo/features"), est.num_tracks as f64)?;
        self.rec
            .scalar(t, &format!("{PLOTS}/vo/inliers"), est.num_inliers as f64)?;
        self.rec.scalar(t, &format!("{PLOTS}/ms/vo"), vo_ms)?;

        if est.reset_counter != self.resets {
            self.resets = est.reset_counter;
            self.rec.event(
                t,
                rerun::TextLogLevel::WARN,
                &format!("VO reset #{} ({:?})", est.reset_counter, est.state),
            )?;
        }
        if self.state.is_some_and(|s| s != est.state) {
            let level = if est.state == TrackingState::Lost {
                rerun::TextLogLevel::WARN
            } else {
                rerun::TextLogLevel::INFO
            };
            self.rec.event(
                t,
                level,
                &format!("VO {:?} → {:?}", self.state.unwrap(), est.state),
            )?;
        }
        self.state = Some(est.state);
        Ok(())
    }

    /// Wall milliseconds the renderer spent on the frame at `t_us`.
    pub fn render_ms(&self, t_us: u64, ms: f64) -> Result<()> {
        self.rec
            .scalar(secs(t_us), &format!("{PLOTS}/ms/render"), ms)
    }
}

fn secs(t_us: u64) -> f64 {
    t_us as f64 * 1e-6
}

/// New tracks yellow, old ones blue (saturating at [`OLD_TRACK_FRAMES`]).
fn age_color(age: u32) -> rerun::Color {
    let a = (age as f32 / OLD_TRACK_FRAMES).min(1.0);
    let lerp = |x: f32, y: f32| (x + (y - x) * a).round() as u8;
    rerun::Color::from_rgb(lerp(255.0, 40.0), lerp(230.0, 120.0), lerp(40.0, 255.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn track_colours_run_from_yellow_to_blue_and_saturate() {
        assert_eq!(age_color(0), rerun::Color::from_rgb(255, 230, 40));
        assert_eq!(age_color(30), rerun::Color::from_rgb(40, 120, 255));
        assert_eq!(age_color(300), age_color(30));
    }
}
