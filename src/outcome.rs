//! A run's outcome: from what the loop recorded, the verdict against the scene's pass criteria
//! and the files `run` writes — `metrics.json`, `gt.tum`, `vo.tum`, `ekf.tum`, `vo.csv`, `plot.png`,
//! `run.log`. `run` and `suite` share it, so a scene scores the same either way.

use std::path::Path;

use anyhow::{Context, Result};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde_json::json;

use crate::closed_loop::{self, LoopOptions, NavSource, Recording};
use crate::metrics::{Hold, VoHonesty, VoSample, fault_responses, mean_p99, rms_error};
use crate::plot;
use crate::traj::{self, Trajectory};

/// What a run came to.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The whole `metrics.json`.
    pub metrics: serde_json::Value,
    pub passed: bool,
    /// Each failed pass criterion (or the run's error), as the report prints it.
    pub failures: Vec<String>,
    /// One line for the terminal.
    pub summary: String,
    pub interrupted: bool,
}

/// Fly `scene` and write every output into `out`. A run that fails part-way
/// is an outcome with `passed: false`, not an error: its files are still written. Only failing
/// to write the files is an error.
pub fn fly_and_report(scene: &scenes::Scenario, opts: &LoopOptions, out: &Path) -> Result<Outcome> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let (rec, error) = match closed_loop::fly(scene, opts) {
        Ok(r) => (r, None),
        Err(b) => {
            let (e, r) = *b;
            (r, Some(e))
        }
    };
    let autopilot = match opts.autopilot {
        closed_loop::Autopilot::Standin => "standin",
        closed_loop::Autopilot::ArduPilot { .. } => "ardupilot",
    };
    let outcome = write_outputs(scene, autopilot, opts, &rec, error.as_ref(), out)?;
    if let Some(r) = &opts.rerun {
        crate::rerun_log::run::log_run(r, scene, &rec, outcome.passed, &outcome.failures)?;
    }
    Ok(outcome)
}

/// Every VO frame, claimed or not: what it said about itself beside its true error, so a
/// loss or a scale jump can be found by time without a Rerun viewer.
fn write_vo_csv(samples: &[VoSample], path: &Path) -> Result<()> {
    use std::fmt::Write;
    let mut s = String::from(
        "t_s,state,quality,tracks,landmarks,inliers,resets,keyframe,\
         metres_per_unit,scale_rel_sigma,x,y,z,true_x,true_y,true_z,error_m,sigma3_m\n",
    );
    for v in samples {
        let d = &v.diag;
        let (m, rel) = d.scale.map_or((String::new(), String::new()), |(m, r)| {
            (format!("{m:.6}"), format!("{r:.5}"))
        });
        let e = v.position - v.truth;
        let sigma3 = if v.tracking {
            format!("{:.4}", 3.0 * v.covariance.trace().max(0.0).sqrt())
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "{:.4},{},{},{},{},{},{},{},{m},{rel},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{sigma3}",
            v.t,
            d.state,
            v.quality,
            d.tracks,
            d.landmarks,
            d.inliers,
            d.resets,
            u8::from(d.keyframe),
            v.position.x,
            v.position.y,
            v.position.z,
            v.truth.x,
            v.truth.y,
            v.truth.z,
            e.norm(),
        );
    }
    std::fs::write(path, s).with_context(|| format!("cannot write {}", path.display()))
}

fn trajectory(poses: &[(f64, Isometry3<f64>)]) -> Trajectory {
    let mut t = Trajectory::default();
    for (s, p) in poses {
        t.push(*s, *p);
    }
    t
}

/// Write every output and return the verdict.
fn write_outputs(
    scene: &scenes::Scenario,
    autopilot: &str,
    opts: &LoopOptions,
    rec: &Recording,
    error: Option<&anyhow::Error>,
    out: &Path,
) -> Result<Outcome> {
    let gt = trajectory(&rec.gt);
    let nav = trajectory(&rec.nav);
    let ekf = trajectory(
        &rec.ekf
            .iter()
            .map(|(t, p)| {
                (
                    *t,
                    Isometry3::from_parts(Translation3::from(*p), UnitQuaternion::identity()),
                )
            })
            .collect::<Vec<_>>(),
    );
    gt.write_tum(&out.join("gt.tum"))?;
    nav.write_tum(&out.join("vo.tum"))?;
    ekf.write_tum(&out.join("ekf.tum"))?;
    write_vo_csv(&rec.vo_samples, &out.join("vo.csv"))?;

    // Hold drift is what the drone did while holding: not before it armed, and not after a
    // failsafe took over (it is landing then, on purpose).
    let held: Vec<_> = rec
        .truth
        .iter()
        .filter(|s| rec.armed_ever && rec.failsafe_at.is_none_or(|f| s.t < f))
        .copied()
        .collect();
    let hold = Hold::from_samples(&held).unwrap_or_default();
    let honesty = VoHonesty::from_samples(&rec.vo_samples);
    let claimed = honesty.claimed > 0;
    // The delivered estimate against the truth at its own capture time (recorded in pairs,
    // so no association by time stamp), raw and SE(3)-aligned.
    let gp = &rec.nav_truth;
    let ep = &nav.poses;
    let g: Vec<_> = gp.iter().map(|p| p.translation.vector).collect();
    let e: Vec<_> = ep.iter().map(|p| p.translation.vector).collect();
    let ate = traj::ate(&g, &e, traj::Alignment::Se3).map(|a| a.rmse).ok();
    let drift_pct = traj::drift_pct(gp, ep, 1.0).ok();
    // The flight controller's belief against the truth at its time stamps.
    let ekf_pairs = traj::associate(&gt, &ekf, 0.011);
    let ekf_rms = rms_error(ekf_pairs.iter().map(|&(i, j)| {
        (
            gt.poses[i].translation.vector,
            ekf.poses[j].translation.vector,
        )
    }));
    let (vo_mean, vo_p99) = mean_p99(&rec.vo_ms);
    let (render_mean, _) = mean_p99(&rec.render_ms);
    let (to_vo_mean, _) = mean_p99(&rec.capture_to_vo_ms);

    // The verdict.
    let p = &scene.pass;
    let mut failures: Vec<String> = Vec::new();
    if let Some(e) = error {
        failures.push(format!("run failed at t = {:.2} s: {e:#}", rec.sim_time));
    }
    if rec.interrupted {
        failures.push(format!("interrupted at t = {:.2} s", rec.sim_time));
    }
    let mut check = |name: &str, value: f64, limit: Option<f64>, worse_if_above: bool| {
        if let Some(l) = limit {
            let bad = if worse_if_above { value > l } else { value < l };
            if bad || !value.is_finite() {
                failures.push(format!("{name} = {value:.4} (limit {l})"));
            }
        }
    };
    check("hold.drift_rms_m", hold.drift_rms_m, p.hold_drift_rms, true);
    check("hold.drift_max_m", hold.drift_max_m, p.hold_drift_max, true);
    check(
        "hold.vertical_rms_m",
        hold.vertical_rms_m,
        p.vertical_rms,
        true,
    );
    check(
        "vo.ate_rmse_m",
        ate.unwrap_or(f64::INFINITY),
        p.vo_ate_rmse,
        true,
    );
    let tracked_fraction = if rec.vo_frames > 0 {
        rec.vo_tracked_frames as f64 / rec.vo_frames as f64
    } else {
        1.0
    };
    if opts.nav == NavSource::Vo {
        check(
            "vo.tracked_fraction",
            tracked_fraction,
            p.min_tracked_fraction,
            false,
        );
        check(
            "vo.resets",
            rec.vo_resets as f64,
            p.max_vo_resets.map(f64::from),
            true,
        );
    }
    let responses = if opts.nav == NavSource::Vo {
        fault_responses(&scene.faults, &rec.vo_samples)
    } else {
        Vec::new()
    };
    if let Some(limit) = p.max_loss_detect_time {
        for r in &responses {
            match r.detect_s {
                Some(d) if d <= limit => {}
                Some(d) => failures.push(format!(
                    "VO reported the loss {d:.2} s after {} at t = {:.1} s (limit {limit} s)",
                    r.kind, r.at_s
                )),
                None if r.at_s < rec.sim_time => failures.push(format!(
                    "VO never reported the loss after {} at t = {:.1} s",
                    r.kind, r.at_s
                )),
                None => {}
            }
        }
    }
    let loss_detect_max = responses
        .iter()
        .filter_map(|r| r.detect_s)
        .fold(None, |m: Option<f64>, d| Some(m.map_or(d, |m| m.max(d))));
    if p.no_collision
        && let Some((t, what)) = &rec.collision
    {
        failures.push(format!("collision with {what} at t = {t:.2} s"));
    }
    if !rec.armed_ever && p.must_fly {
        let why = rec
            .fc_statustext
            .iter()
            .find(|e| e.contains("PreArm") || e.contains("refused"))
            .cloned()
            .unwrap_or_else(|| "no reason given".to_string());
        failures.push(format!("the flight controller never armed ({why})"));
    }
    // A drone that never armed ends where it started: on the ground.
    if p.must_land && rec.landed_at.is_none() && rec.armed_ever {
        failures.push("the drone did not land".into());
    }
    if let Some(f) = rec.failsafe_at
        && !p.allow_failsafe
        && rec.armed_ever
    {
        let why = rec
            .failsafe_messages()
            .next()
            .map(|(_, m)| format!(" ({m})"))
            .unwrap_or_default();
        failures.push(format!(
            "the flight controller failed safe at t = {f:.2} s{why}; the mission was not flown"
        ));
    }
    // Moves the mission went on with while the drone never armed, or after a failsafe took
    // over, are not the drone's: it was on the ground, or landing.
    let flown: Vec<_> = rec
        .step_ends
        .iter()
        .filter(|e| rec.armed_ever && rec.failsafe_at.is_none_or(|f| e.at < f))
        .collect();
    let misses: Vec<(usize, f64)> = flown
        .iter()
        .filter_map(|e| e.miss_m.map(|m| (e.index, m)))
        .collect();
    // The first of the worst, on a tie.
    let worst_miss = misses
        .iter()
        .copied()
        .reduce(|w, m| if m.1 > w.1 { m } else { w });
    let not_reached = flown.iter().filter(|e| !e.reached).count();
    if let (Some(limit), Some((i, m))) = (p.max_waypoint_miss, worst_miss)
        && m > limit
    {
        failures.push(format!(
            "mission step {} ended {m:.3} m from its waypoint (limit {limit} m)",
            i + 1
        ));
    }
    if hold.duration_s == 0.0 && (p.hold_drift_rms.is_some() || p.hold_drift_max.is_some()) {
        failures.push("no hold phase was flown, so hold drift could not be measured".into());
    }
    let passed = failures.is_empty();

    let metrics = json!({
        "scene": scene.name,
        "autopilot": autopilot,
        "flight_controller": rec.flight_controller,
        "nav": match opts.nav { NavSource::Vo => "vo", NavSource::Truth => "truth" },
        "seed": opts.seed,
        "vo_frontend": rec.vo_frontend,
        "passed": passed,
        "failures": failures,
        "sim_duration_s": rec.sim_time,
        "hold": hold,
        "mission": {
            "steps": scene.mission.len(),
            "moves_flown": flown.len(),
            "moves_not_reached": not_reached,
            "waypoint_miss_max_m": worst_miss.map(|(_, m)| m),
            "waypoint_miss_m": misses.iter().map(|(_, m)| *m).collect::<Vec<_>>(),
        },
        "vo": {
            "ate_rmse_m": ate,
            "drift_pct": drift_pct,
            // A VO that never claimed a pose has no error and no honesty to score: null, not 0.
            "error_rms_m": claimed.then_some(honesty.error_rms_m),
            "frames": rec.vo_frames,
            "tracked_fraction": tracked_fraction,
            "resets": rec.vo_resets,
            "nees_mean": claimed.then_some(honesty.nees_mean),
            "within_3sigma_fraction": claimed.then_some(honesty.within_3sigma_fraction),
            "estimates_delivered": nav.len(),
            "loss_detect_max_s": loss_detect_max,
        },
        "faults": responses,
        "ekf": { "error_rms_m": ekf_rms, "samples": ekf.len() },
        "fc": { "armed": rec.armed_ever, "failsafes": rec.failsafes, "failsafe_at_s": rec.failsafe_at },
        "collision": rec.collision.as_ref().map(|(t, w)| json!({"t_s": t, "with": w})),
        "landed_at_s": rec.landed_at,
        "interrupted": rec.interrupted,
        "timing": {
            "wall_s": rec.wall_s,
            "sim_s": rec.sim_time,
            "realtime_factor": if rec.wall_s > 0.0 { rec.sim_time / rec.wall_s } else { 0.0 },
            "vo_ms_per_frame_mean": vo_mean,
            "vo_ms_per_frame_p99": vo_p99,
            "render_ms_per_frame_mean": render_mean,
            "capture_to_vo_ms_mean": (!rec.capture_to_vo_ms.is_empty()).then_some(to_vo_mean),
            // The loop's wall time per camera frame (set-up left out).
            "frame_period_wall_ms": (!rec.vo_ms.is_empty() && loop_wall_s(rec) > 0.0)
                .then(|| loop_wall_s(rec) * 1e3 / rec.vo_ms.len() as f64),
            "setup_s": rec.setup_s,
            "loop_realtime_factor": loop_realtime_factor(rec),
            "cpu_ms_per_sim_s": rec.cpu.as_ref().filter(|_| rec.sim_time > 0.0).map(|c| {
                c.by_role
                    .iter()
                    .map(|(role, s)| (role.to_string(), json!(s * 1e3 / rec.sim_time)))
                    .collect::<serde_json::Map<_, _>>()
            }),
            "adapter": rec.adapter,
        },
    });
    std::fs::write(
        out.join("metrics.json"),
        serde_json::to_string_pretty(&metrics)? + "\n",
    )?;

    let mut log = String::new();
    for (t, e) in &rec.events {
        log.push_str(&format!("{t:9.3} {e}\n"));
    }
    std::fs::write(out.join("run.log"), log)?;

    // The plot: paths top-down; drift and nav error over time; faults shaded.
    let xy = |t: &Trajectory| {
        t.poses
            .iter()
            .map(|p| (p.translation.x, p.translation.y))
            .collect()
    };
    let drift: Vec<(f64, f64)> = rec
        .truth
        .iter()
        .filter_map(|s| {
            s.hold_setpoint
                .map(|sp| (s.t, (s.position - sp).xy().norm()))
        })
        .collect();
    let nav_err: Vec<(f64, f64)> = nav
        .stamps
        .iter()
        .zip(g.iter().zip(&e))
        .map(|(t, (g, e))| (*t, (g - e).norm()))
        .collect();
    // Faults the run lived to see, cut at its end.
    let spans: Vec<plot::Span> = scene
        .faults
        .iter()
        .filter(|f| f.at() <= rec.sim_time)
        .map(|f| plot::Span {
            label: f.kind().to_string(),
            from: f.at(),
            to: f
                .duration()
                .map_or(rec.sim_time, |d| f.at() + d)
                .min(rec.sim_time),
        })
        .collect();
    plot::run_plot(
        &out.join("plot.png"),
        &format!(
            "{} — {} — nav {} — {}",
            scene.name,
            if passed { "PASS" } else { "FAIL" },
            if opts.nav == NavSource::Vo {
                "vo"
            } else {
                "truth"
            },
            rec.flight_controller
        ),
        &[
            plot::Series {
                name: "truth",
                color: plot::TRUTH,
                points: xy(&gt),
            },
            plot::Series {
                name: "nav estimate",
                color: plot::VO,
                points: xy(&nav),
            },
            plot::Series {
                name: "flight controller",
                color: plot::EKF,
                points: xy(&ekf),
            },
        ],
        "hold drift and nav error (m)",
        &[
            plot::Series {
                name: "hold drift (horizontal)",
                color: plot::TRUTH,
                points: drift,
            },
            plot::Series {
                name: "nav error",
                color: plot::VO,
                points: nav_err,
            },
        ],
        &spans,
    )?;
    // One line: hold figures where there was a hold, the moves' worst true miss where the
    // mission flew any, then the nav errors and speed.
    let mut summary = format!("{}: {}", scene.name, if passed { "PASS" } else { "FAIL" });
    let mut parts = Vec::new();
    if hold.duration_s > 0.0 {
        parts.push(format!(
            "hold drift {:.3} m RMS ({:.3} max, {:.3} vertical RMS) over {:.0} s",
            hold.drift_rms_m, hold.drift_max_m, hold.vertical_rms_m, hold.duration_s
        ));
    }
    if let Some((_, m)) = worst_miss {
        parts.push(format!(
            "{} of {} moves reached, worst waypoint miss {m:.2} m",
            flown.len() - not_reached,
            flown.len()
        ));
    }
    let nav = if claimed || ate.is_some() {
        format!(
            "nav error {:.3} m RMS",
            honesty.error_rms_m.max(ate.unwrap_or(0.0))
        )
    } else {
        "no nav estimate claimed".to_string()
    };
    parts.push(format!(
        "{nav}; FC error {:.3} m RMS; {:.1}× real time",
        ekf_rms,
        loop_realtime_factor(rec)
    ));
    summary.push_str(" — ");
    summary.push_str(&parts.join("; "));
    Ok(Outcome {
        metrics,
        passed,
        failures,
        summary,
        interrupted: rec.interrupted,
    })
}

/// Wall seconds of the loop itself, set-up left out.
fn loop_wall_s(rec: &Recording) -> f64 {
    rec.wall_s - rec.setup_s
}

/// Sim seconds per wall second of the loop itself, set-up (renderer, materials, child
/// processes) left out: what a longer flight of the same scene runs at.
pub fn loop_realtime_factor(rec: &Recording) -> f64 {
    let loop_s = loop_wall_s(rec);
    if loop_s > 0.0 {
        rec.sim_time / loop_s
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::StepEnd;

    fn scene() -> scenes::Scenario {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/office_hover.toml");
        scenes::load_file(&path).unwrap()
    }

    /// A flight that armed, failed safe at 12 s and missed its one waypoint by 0.4 m.
    fn failed_safe() -> Recording {
        Recording {
            armed_ever: true,
            failsafe_at: Some(12.0),
            failsafes: 1,
            events: vec![(
                12.0,
                "FC: EKF Failsafe: external nav lost: LAND, level".to_string(),
            )],
            step_ends: vec![
                StepEnd {
                    index: 1,
                    at: 8.0,
                    reached: false,
                    miss_m: Some(0.4),
                },
                // After the failsafe: the drone was landing, not flying the mission.
                StepEnd {
                    index: 2,
                    at: 15.0,
                    reached: false,
                    miss_m: Some(2.0),
                },
            ],
            sim_time: 20.0,
            ..Recording::default()
        }
    }

    fn verdict(scene: &scenes::Scenario, rec: &Recording) -> Outcome {
        let dir = tempfile::tempdir().unwrap();
        let opts = LoopOptions::new(NavSource::Vo, 1, 20.0);
        write_outputs(scene, "standin", &opts, rec, None, dir.path()).unwrap()
    }

    #[test]
    fn a_failsafe_fails_the_scene_unless_it_is_the_right_outcome() {
        let mut s = scene();
        s.pass = scenes::PassCriteria::default();
        let o = verdict(&s, &failed_safe());
        assert!(!o.passed);
        assert!(
            o.failures
                .iter()
                .any(|f| f.contains("failed safe at t = 12.00 s") && f.contains("nav lost")),
            "{:?}",
            o.failures
        );
        // Its VO never claimed a pose: no error and no honesty to score, null rather than 0.
        assert!(o.metrics["vo"]["within_3sigma_fraction"].is_null());
        assert!(o.metrics["vo"]["error_rms_m"].is_null());
        assert!(
            o.summary.contains("no nav estimate claimed"),
            "{}",
            o.summary
        );
        s.pass.allow_failsafe = true;
        assert!(verdict(&s, &failed_safe()).passed);
    }

    #[test]
    fn a_missed_waypoint_beyond_the_limit_fails_and_is_reported() {
        let mut s = scene();
        s.pass = scenes::PassCriteria {
            allow_failsafe: true,
            max_waypoint_miss: Some(0.3),
            ..scenes::PassCriteria::default()
        };
        let o = verdict(&s, &failed_safe());
        assert_eq!(
            o.failures,
            vec!["mission step 2 ended 0.400 m from its waypoint (limit 0.3 m)".to_string()]
        );
        assert_eq!(o.metrics["mission"]["waypoint_miss_max_m"], 0.4);
        assert_eq!(o.metrics["mission"]["moves_flown"], 1);
        assert!(
            o.summary
                .contains("0 of 1 moves reached, worst waypoint miss 0.40 m"),
            "{}",
            o.summary
        );
        assert!(
            !o.summary.contains("hold drift"),
            "no hold was flown: {}",
            o.summary
        );
        s.pass.max_waypoint_miss = Some(0.5);
        assert!(verdict(&s, &failed_safe()).passed);
        // A drone that never armed flew no move: its mission's misses are not counted.
        let grounded = Recording {
            armed_ever: false,
            ..failed_safe()
        };
        s.pass.max_waypoint_miss = Some(0.3);
        s.pass.must_fly = false;
        let o = verdict(&s, &grounded);
        assert!(o.passed, "{:?}", o.failures);
        assert!(o.metrics["mission"]["waypoint_miss_max_m"].is_null());
    }
}
