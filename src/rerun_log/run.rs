//! What a closed-loop run recorded, logged once it ends: the truth at its full rate, the
//! flight controller's belief, the three trajectories, hold drift, the scene's faults starting
//! and ending, the run's events (mode commands, STATUSTEXT, collisions, landing) and the
//! verdict. Timestamps are the sim times the loop recorded, so the order of logging does not
//! matter to the viewer.

use anyhow::Result;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rerun::TextLogLevel;

use super::sdk as rerun;
use super::{FC, PLOTS, Recorder, TRAJECTORY, TRUTH, point};
use crate::closed_loop::Recording;

/// Log the run `rec` of `scene`, and its verdict.
pub fn log_run(
    r: &Recorder,
    scene: &scenes::Scenario,
    rec: &Recording,
    passed: bool,
    failures: &[String],
) -> Result<()> {
    for (t, pose) in &rec.gt {
        r.pose(*t, TRUTH, pose)?;
    }
    for (t, p) in &rec.ekf {
        r.pose(
            *t,
            FC,
            &Isometry3::from_parts(Translation3::from(*p), UnitQuaternion::identity()),
        )?;
    }
    r.log_static(FC, &rerun::TransformAxes3D::new(0.15))?;
    for s in &rec.truth {
        if let Some(sp) = s.hold_setpoint {
            r.scalar(
                s.t,
                &format!("{PLOTS}/metres/hold_drift"),
                (s.position - sp).xy().norm(),
            )?;
        }
    }

    let home = r.home();
    let strip = |ps: Vec<Vector3<f64>>| -> Vec<[f32; 3]> {
        ps.iter().map(|p| point(&(p + home))).collect()
    };
    let strips = [
        (
            "truth",
            strip(rec.gt.iter().map(|(_, p)| p.translation.vector).collect()),
            rerun::Color::from_rgb(40, 200, 80),
        ),
        (
            "vo",
            strip(rec.nav.iter().map(|(_, p)| p.translation.vector).collect()),
            rerun::Color::from_rgb(230, 60, 60),
        ),
        (
            "fc",
            strip(rec.ekf.iter().map(|(_, p)| *p).collect()),
            rerun::Color::from_rgb(70, 130, 255),
        ),
    ];
    for (name, strip, color) in strips {
        if strip.len() >= 2 {
            r.log_static(
                format!("{TRAJECTORY}/{name}"),
                &rerun::LineStrips3D::new([strip])
                    .with_colors([color])
                    .with_radii([0.01]),
            )?;
        }
    }

    for f in &scene.faults {
        r.event(
            f.at(),
            TextLogLevel::WARN,
            &format!("fault starts: {}", f.kind()),
        )?;
        if let Some(d) = f.duration() {
            r.event(
                f.at() + d,
                TextLogLevel::INFO,
                &format!("fault ends: {}", f.kind()),
            )?;
        }
    }
    for (t, text) in &rec.events {
        r.event(*t, level_of(text), text)?;
    }
    let verdict = if passed {
        format!("PASSED: {}", scene.name)
    } else {
        format!("FAILED: {}: {}", scene.name, failures.join("; "))
    };
    r.event(
        rec.sim_time,
        if passed {
            TextLogLevel::INFO
        } else {
            TextLogLevel::ERROR
        },
        &verdict,
    )
}

/// How loud a recorded event is, from its text (the loop records events as text).
fn level_of(text: &str) -> &'static str {
    let t = text.to_ascii_lowercase();
    if t.starts_with("collision") || t.contains("refused") || t.contains("failsafe") {
        TextLogLevel::ERROR
    } else if t.starts_with("interrupted") || t.contains("prearm") || t.contains("lost") {
        TextLogLevel::WARN
    } else {
        TextLogLevel::INFO
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn collisions_and_refusals_are_errors() {
        assert_eq!(level_of("collision with a wall"), TextLogLevel::ERROR);
        assert_eq!(
            level_of("FC refused MAV_CMD_COMPONENT_ARM_DISARM: MAV_RESULT_DENIED"),
            TextLogLevel::ERROR
        );
        assert_eq!(level_of("FC: PreArm: no position"), TextLogLevel::WARN);
        assert_eq!(level_of("Arm"), TextLogLevel::INFO);
    }
}
