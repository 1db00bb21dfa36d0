//! What a scene's faults mean to the parts of the loop the root package owns: the seeded link
//! fault model the bridge applies, the calibration the VO is told (miscalibration), and the
//! lines a run logs when each fault starts and ends. Camera-side faults live in
//! `sim::render::Conditions`, sensor faults in `sim::sensors`, wind in `sim::physics::wind`.

use scenes::{Fault, Scenario};

/// The link fault windows of a scene, seeded by the run: the bridge decides each nav message's
/// fate from them in sim time.
pub fn link_faults(scene: &Scenario, seed: u64) -> bridge::LinkFaults {
    use bridge::{FaultKind, FaultWindow};
    let windows = scene
        .faults
        .iter()
        .filter_map(|f| {
            let kind = match f {
                Fault::LinkLatency {
                    latency, jitter, ..
                } => FaultKind::Latency {
                    latency_s: *latency as f64,
                    jitter_s: *jitter as f64,
                },
                Fault::LinkLoss { probability, .. } => FaultKind::Loss {
                    probability: *probability as f64,
                },
                Fault::LinkBlackout { .. } => FaultKind::Blackout,
                _ => return None,
            };
            Some(FaultWindow {
                start_us: (f.at() * 1e6) as u64,
                end_us: f.duration().map(|d| ((f.at() + d) * 1e6) as u64),
                kind,
            })
        })
        .collect();
    bridge::LinkFaults::new(seed, scene.link.latency as f64, windows)
}

/// The calibration the VO is told at sim time `t`: the renderer's camera, unless a
/// `miscalibration` fault is in force — then focal lengths × `focal_scale` and, with
/// `ignore_distortion`, no distortion at all (the renderer keeps drawing the true camera).
pub fn told_camera(
    model: &sim::camera::CameraModel,
    faults: &[Fault],
    t: f64,
) -> vo::CameraIntrinsics {
    let [k1, k2, p1, p2] = model.distortion;
    let mut cam = vo::CameraIntrinsics {
        width: model.width as usize,
        height: model.height as usize,
        fx: model.fx,
        fy: model.fy,
        cx: model.cx,
        cy: model.cy,
        k1,
        k2,
        p1,
        p2,
        k3: 0.0,
    };
    for f in faults.iter().filter(|f| f.active_at(t)) {
        if let Fault::Miscalibration {
            focal_scale,
            ignore_distortion,
            ..
        } = f
        {
            cam.fx *= *focal_scale as f64;
            cam.fy *= *focal_scale as f64;
            if *ignore_distortion {
                (cam.k1, cam.k2, cam.p1, cam.p2, cam.k3) = (0.0, 0.0, 0.0, 0.0, 0.0);
            }
        }
    }
    cam
}

/// One log line per fault start and end, at its sim time, in time order (ends before starts
/// at the same instant). Faults that would start after `until` are left out.
pub fn events(scene: &Scenario, until: f64) -> Vec<(f64, String)> {
    let mut ev: Vec<(f64, u8, String)> = Vec::new();
    for f in &scene.faults {
        if f.at() > until {
            continue;
        }
        let lasting = match f.duration() {
            Some(d) => format!("for {d} s"),
            None => "until the end".to_string(),
        };
        ev.push((
            f.at(),
            1,
            format!("fault {} starts{} {lasting}", f.kind(), settings(f)),
        ));
        if let Some(d) = f.duration() {
            ev.push((f.at() + d, 0, format!("fault {} ends", f.kind())));
        }
    }
    ev.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    ev.into_iter().map(|(t, _, s)| (t, s)).collect()
}

/// A fault's own settings as `key=value` pairs (everything but kind, at and duration).
fn settings(f: &Fault) -> String {
    // Through text, so f32 settings print as written (0.3, not 0.30000001192092896).
    let text = serde_json::to_string(f).expect("fault serialises");
    let v: serde_json::Value = serde_json::from_str(&text).expect("fault JSON parses");
    let pairs: Vec<String> = v
        .as_object()
        .into_iter()
        .flatten()
        .filter(|(k, _)| !matches!(k.as_str(), "kind" | "at" | "duration"))
        .map(|(k, v)| format!("{k}={v}"))
        .collect();
    if pairs.is_empty() {
        String::new()
    } else {
        format!(" ({})", pairs.join(", "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn faults(text: &str) -> Vec<Fault> {
        #[derive(serde::Deserialize)]
        struct F {
            faults: Vec<Fault>,
        }
        toml::from_str::<F>(text).unwrap().faults
    }

    #[test]
    fn a_miscalibration_changes_only_what_the_vo_is_told_and_only_while_active() {
        let cam: scenes::Camera =
            toml::from_str("fov_deg = 90.0\ndistortion = [-0.2, 0.05, 0.001, -0.001]").unwrap();
        let model = sim::camera::CameraModel::from_scene(&cam);
        let f = faults(
            "[[faults]]\nkind = \"miscalibration\"\nat = 2.0\nduration = 3.0\n\
             focal_scale = 1.02\nignore_distortion = true\n",
        );
        let before = told_camera(&model, &f, 1.0);
        assert_eq!(
            [before.fx, before.k1, before.p2],
            [model.fx, model.distortion[0], model.distortion[3]]
        );
        assert!(before.has_distortion());
        let during = told_camera(&model, &f, 2.5);
        assert!((during.fx / model.fx - 1.02).abs() < 1e-6, "{during:?}");
        assert!((during.fy / model.fy - 1.02).abs() < 1e-6, "{during:?}");
        assert_eq!((during.cx, during.cy), (model.cx, model.cy));
        assert!(!during.has_distortion(), "{during:?}");
        assert_eq!(told_camera(&model, &f, 5.0), before);
    }

    #[test]
    fn each_fault_logs_its_start_with_settings_and_its_end_in_time_order() {
        let mut s = scenes::load_file(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/office_hover.toml"),
        )
        .unwrap();
        s.faults = faults(
            "[[faults]]\nkind = \"link_loss\"\nat = 10.0\nduration = 2.0\nprobability = 0.3\n\
             [[faults]]\nkind = \"camera_blackout\"\nat = 12.0\n\
             [[faults]]\nkind = \"gust\"\nat = 80.0\nduration = 2.0\nvelocity = [1.0, 0.0, 0.0]\n",
        );
        let ev = events(&s, 70.0);
        let lines: Vec<String> = ev.iter().map(|(t, e)| format!("{t} {e}")).collect();
        assert_eq!(
            lines,
            [
                "10 fault link_loss starts (probability=0.3) for 2 s",
                "12 fault link_loss ends",
                "12 fault camera_blackout starts until the end",
            ]
        );
    }
}
