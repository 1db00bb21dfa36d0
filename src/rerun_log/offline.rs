//! The trajectories of an offline `vobench vo` run: the VO's own path (in its frame, where
//! its camera moves), and, when scored, ground truth beside the estimate aligned to it (in
//! the ground truth's frame), which is where they part ways.

use anyhow::Result;
use nalgebra::Vector3;

use super::sdk as rerun;
use super::{Recorder, TRAJECTORY, point};
use crate::traj::Trajectory;

/// Ground-truth positions and the estimate's, aligned to them.
pub type Aligned = (Vec<Vector3<f64>>, Vec<Vector3<f64>>);

/// Log the estimate `est`, and the aligned pair when the run was scored.
pub fn log_trajectories(r: &Recorder, est: &Trajectory, aligned: Option<&Aligned>) -> Result<()> {
    let mut strips = vec![("vo", est.positions(), rerun::Color::from_rgb(230, 60, 60))];
    if let Some((gt, al)) = aligned {
        strips.push((
            "aligned/truth",
            gt.clone(),
            rerun::Color::from_rgb(40, 200, 80),
        ));
        strips.push((
            "aligned/vo",
            al.clone(),
            rerun::Color::from_rgb(255, 150, 40),
        ));
    }
    for (name, ps, color) in strips {
        if ps.len() >= 2 {
            r.log_static(
                format!("{TRAJECTORY}/{name}"),
                &rerun::LineStrips3D::new([ps.iter().map(point).collect::<Vec<_>>()])
                    .with_colors([color])
                    .with_radii([0.01]),
            )?;
        }
    }
    Ok(())
}
