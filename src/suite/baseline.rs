//! The drift baseline (`ci/drift-baseline.json`): each scene's key metrics as last accepted,
//! and the tolerance each metric may worsen by before the suite calls it a regression.
//!
//! Runs are deterministic on one machine, but a closed loop amplifies the last-bit differences
//! another CPU's software rasteriser makes, so each metric gets a stated tolerance:
//! `worse by more than max(abs, rel × |baseline|)` is a regression. A scene that failed its own
//! pass criteria when the baseline was taken is a *known failure*: failing again is reported,
//! not a regression; passing is reported as fixed.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use super::{SceneResult, SuiteResults};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Better {
    Lower,
    Higher,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tolerance {
    pub better: Better,
    /// Worsening allowed in the metric's own unit.
    pub abs: f64,
    /// Worsening allowed as a fraction of the baseline value.
    pub rel: f64,
    /// Compare only when the baseline was taken with the same build profile (speed figures).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub same_build_only: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneBaseline {
    pub passed: bool,
    /// `null` where the run had no value (e.g. no ATE when the VO never tracked).
    pub metrics: BTreeMap<String, Option<f64>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Baseline {
    #[serde(default)]
    pub about: String,
    pub nav: String,
    pub build: String,
    /// Seeds per scene the figures are medians over (`vobench suite --seeds`).
    #[serde(default = "one_seed")]
    pub seeds: usize,
    pub tolerances: BTreeMap<String, Tolerance>,
    pub scenes: BTreeMap<String, SceneBaseline>,
}

fn one_seed() -> usize {
    1
}

/// The metrics a new baseline tracks, and their tolerances.
pub fn default_tolerances() -> BTreeMap<String, Tolerance> {
    let t = |better, abs, rel| Tolerance {
        better,
        abs,
        rel,
        same_build_only: false,
    };
    use Better::{Higher, Lower};
    let mut m: BTreeMap<String, Tolerance> = [
        ("hold.drift_rms_m", t(Lower, 0.01, 0.25)),
        ("hold.drift_max_m", t(Lower, 0.02, 0.25)),
        ("hold.vertical_rms_m", t(Lower, 0.01, 0.25)),
        ("vo.error_rms_m", t(Lower, 0.01, 0.25)),
        ("vo.ate_rmse_m", t(Lower, 0.01, 0.25)),
        ("vo.tracked_fraction", t(Higher, 0.02, 0.0)),
        ("vo.within_3sigma_fraction", t(Higher, 0.05, 0.0)),
        ("vo.resets", t(Lower, 1.0, 0.0)),
        ("ekf.error_rms_m", t(Lower, 0.01, 0.25)),
        ("mission.waypoint_miss_max_m", t(Lower, 0.02, 0.25)),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    m.insert(
        "timing.vo_ms_per_frame_mean".into(),
        Tolerance {
            better: Lower,
            abs: 1.0,
            rel: 2.0,
            same_build_only: true,
        },
    );
    m
}

/// What the comparison found for one scene.
#[derive(Debug, Clone, PartialEq)]
pub enum Finding {
    /// A metric worse than its baseline beyond tolerance, or a scene that passed and now fails.
    Regression {
        scene: String,
        metric: String,
        old: Option<f64>,
        new: Option<f64>,
        limit: Option<f64>,
    },
    /// Better than the baseline beyond tolerance: worth an `--update-baseline`.
    Improvement {
        scene: String,
        metric: String,
        old: f64,
        new: f64,
    },
    /// Failed its pass criteria, as it did when the baseline was taken.
    KnownFailure { scene: String },
    /// Passes now; failed in the baseline.
    Fixed { scene: String },
    /// Not in the baseline.
    New { scene: String },
}

impl Finding {
    pub fn scene(&self) -> &str {
        match self {
            Finding::Regression { scene, .. }
            | Finding::Improvement { scene, .. }
            | Finding::KnownFailure { scene }
            | Finding::Fixed { scene }
            | Finding::New { scene } => scene,
        }
    }

    pub fn is_regression(&self) -> bool {
        matches!(self, Finding::Regression { .. })
    }
}

fn show(v: Option<f64>) -> String {
    v.map_or("none".into(), |v| format!("{v:.4}"))
}

impl std::fmt::Display for Finding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Finding::Regression { scene, metric, .. } if metric == "passed" => write!(
                f,
                "regression: {scene}: passed in the baseline, fails its pass criteria now"
            ),
            Finding::Regression {
                scene,
                metric,
                old,
                new,
                limit,
            } => write!(
                f,
                "regression: {scene}: {metric} {} → {} (limit {})",
                show(*old),
                show(*new),
                show(*limit)
            ),
            Finding::Improvement {
                scene,
                metric,
                old,
                new,
            } => write!(
                f,
                "improved: {scene}: {metric} {old:.4} → {new:.4} (run with --update-baseline to keep it)"
            ),
            Finding::KnownFailure { scene } => {
                write!(f, "known failure: {scene} failed in the baseline too")
            }
            Finding::Fixed { scene } => write!(
                f,
                "fixed: {scene} passes now but failed in the baseline (run with --update-baseline)"
            ),
            Finding::New { scene } => write!(
                f,
                "new: {scene} has no baseline entry (run with --update-baseline to add it)"
            ),
        }
    }
}

impl Baseline {
    pub fn empty(nav: &str, build: &str) -> Baseline {
        Baseline {
            about:
                "Each scene's key metrics as last accepted by `vobench suite --update-baseline`; \
                    a metric worse than this by more than max(abs, rel × value) fails the suite."
                    .into(),
            nav: nav.into(),
            build: build.into(),
            seeds: 1,
            tolerances: default_tolerances(),
            scenes: BTreeMap::new(),
        }
    }

    pub fn read(path: &Path) -> Result<Baseline> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| {
            anyhow::anyhow!(
                "{}:{}:{}: not a valid drift baseline: {e}",
                path.display(),
                e.line(),
                e.column()
            )
        })
    }

    pub fn write(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)? + "\n";
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
    }

    /// Whether a suite flown with `--nav nav` over `seeds` seeds per scene can be compared
    /// with this baseline; else what to fly instead.
    pub fn admits(&self, nav: &str, seeds: usize) -> Result<()> {
        if nav != self.nav {
            anyhow::bail!(
                "the baseline was taken with --nav {}, this suite flies --nav {}: fly with --nav {} \
                 (or name another --baseline)",
                self.nav,
                nav,
                self.nav
            );
        }
        if seeds != self.seeds {
            anyhow::bail!(
                "the baseline holds medians over {} seed(s) per scene, this suite flies {}: \
                 fly with --seeds {} (or retake the baseline with --update-baseline --seeds {})",
                self.seeds,
                seeds,
                self.seeds,
                seeds
            );
        }
        Ok(())
    }

    /// Compare a suite's results. Every scene gets at most one verdict-level finding (known
    /// failure, fixed, new) plus its metric regressions and improvements.
    pub fn compare(&self, results: &SuiteResults) -> Result<Vec<Finding>> {
        self.admits(&results.nav, results.seeds)?;
        let mut out = Vec::new();
        for r in &results.scenes {
            let Some(b) = self.scenes.get(&r.scene) else {
                out.push(Finding::New {
                    scene: r.scene.clone(),
                });
                continue;
            };
            match (b.passed, r.passed) {
                (true, false) => out.push(Finding::Regression {
                    scene: r.scene.clone(),
                    metric: "passed".into(),
                    old: Some(1.0),
                    new: Some(0.0),
                    limit: None,
                }),
                (false, false) => out.push(Finding::KnownFailure {
                    scene: r.scene.clone(),
                }),
                (false, true) => out.push(Finding::Fixed {
                    scene: r.scene.clone(),
                }),
                (true, true) => {}
            }
            for (key, tol) in &self.tolerances {
                if tol.same_build_only && results.build != self.build {
                    continue;
                }
                let Some(&old) = b.metrics.get(key) else {
                    continue;
                };
                let new = r.metric(key);
                out.extend(compare_metric(&r.scene, key, tol, old, new));
            }
        }
        Ok(out)
    }

    /// Take the results as the new baseline for the scenes they cover; others are kept.
    pub fn update(&mut self, results: &SuiteResults) {
        self.nav = results.nav.clone();
        self.build = results.build.clone();
        if results.seeds != self.seeds {
            // Medians over another number of seeds are other figures: start afresh.
            self.scenes.clear();
            self.seeds = results.seeds;
        }
        for r in results.scenes.iter().filter(|r| !r.metrics.is_null()) {
            self.scenes
                .insert(r.scene.clone(), entry(r, &self.tolerances));
        }
    }
}

fn entry(r: &SceneResult, tolerances: &BTreeMap<String, Tolerance>) -> SceneBaseline {
    SceneBaseline {
        passed: r.passed,
        metrics: tolerances
            .keys()
            .map(|k| (k.clone(), r.metric(k)))
            .collect(),
    }
}

fn compare_metric(
    scene: &str,
    key: &str,
    tol: &Tolerance,
    old: Option<f64>,
    new: Option<f64>,
) -> Option<Finding> {
    let regression = |limit| Finding::Regression {
        scene: scene.into(),
        metric: key.into(),
        old,
        new,
        limit,
    };
    match (old, new) {
        (None, _) => None,
        // A figure the baseline had is gone (e.g. the VO never tracked): worse.
        (Some(_), None) => Some(regression(None)),
        (Some(old), Some(new)) => {
            let slack = tol.abs.max(tol.rel * old.abs());
            let (limit, worse, better) = match tol.better {
                Better::Lower => (old + slack, new > old + slack, new < old - slack),
                Better::Higher => (old - slack, new < old - slack, new > old + slack),
            };
            if worse || !new.is_finite() {
                Some(regression(Some(limit)))
            } else if better {
                Some(Finding::Improvement {
                    scene: scene.into(),
                    metric: key.into(),
                    old,
                    new,
                })
            } else {
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(name: &str, passed: bool, drift: f64) -> SceneResult {
        SceneResult {
            scene: name.into(),
            file: format!("{name}.toml").into(),
            out_dir: None,
            passed,
            failures: vec![],
            metrics: serde_json::json!({
                "hold": {"drift_rms_m": drift},
                "vo": {"tracked_fraction": 0.9},
                "timing": {"vo_ms_per_frame_mean": 2.0},
            }),
            seeds: vec![],
        }
    }

    fn suite(scenes: Vec<SceneResult>) -> SuiteResults {
        SuiteResults {
            nav: "vo".into(),
            build: "debug".into(),
            shard: None,
            interrupted: false,
            seeds: 1,
            scenes,
        }
    }

    fn baseline_of(r: &SuiteResults) -> Baseline {
        let mut b = Baseline::empty("vo", "debug");
        b.update(r);
        b
    }

    #[test]
    fn worse_beyond_tolerance_is_a_regression_naming_the_metric() {
        let b = baseline_of(&suite(vec![result("hover", true, 0.05)]));
        // 0.05 + max(0.01, 0.25 × 0.05) = 0.0625
        let ok = b
            .compare(&suite(vec![result("hover", true, 0.062)]))
            .unwrap();
        assert!(ok.iter().all(|f| !f.is_regression()), "{ok:?}");
        let bad = b
            .compare(&suite(vec![result("hover", true, 0.07)]))
            .unwrap();
        let msg: Vec<String> = bad
            .iter()
            .filter(|f| f.is_regression())
            .map(|f| f.to_string())
            .collect();
        assert_eq!(msg.len(), 1, "{bad:?}");
        assert!(
            msg[0].contains("hover") && msg[0].contains("hold.drift_rms_m"),
            "{}",
            msg[0]
        );
        assert!(
            msg[0].contains("0.0500") && msg[0].contains("0.0700"),
            "{}",
            msg[0]
        );
    }

    #[test]
    fn failing_a_scene_that_passed_is_a_regression_failing_again_is_known() {
        let b = baseline_of(&suite(vec![
            result("a", true, 0.05),
            result("b", false, 1.0),
        ]));
        let f = b
            .compare(&suite(vec![
                result("a", false, 0.05),
                result("b", false, 1.0),
            ]))
            .unwrap();
        assert!(
            f.iter().any(|f| f.is_regression() && f.scene() == "a"),
            "{f:?}"
        );
        assert!(
            f.contains(&Finding::KnownFailure { scene: "b".into() }),
            "{f:?}"
        );
    }

    #[test]
    fn a_lost_figure_is_a_regression_and_new_scenes_are_reported() {
        let b = baseline_of(&suite(vec![result("a", true, 0.05)]));
        let mut r = result("a", true, 0.05);
        r.metrics["hold"]["drift_rms_m"] = serde_json::Value::Null;
        let f = b.compare(&suite(vec![r, result("z", true, 0.1)])).unwrap();
        assert!(f.iter().any(|f| f.is_regression()), "{f:?}");
        assert!(f.contains(&Finding::New { scene: "z".into() }), "{f:?}");
    }

    #[test]
    fn speed_is_compared_only_within_one_build_profile() {
        let b = baseline_of(&suite(vec![result("a", true, 0.05)]));
        let mut slow = result("a", true, 0.05);
        slow.metrics["timing"]["vo_ms_per_frame_mean"] = serde_json::json!(9.0);
        let mut s = suite(vec![slow]);
        assert!(b.compare(&s).unwrap().iter().any(|f| f.is_regression()));
        s.build = "release".into();
        assert!(!b.compare(&s).unwrap().iter().any(|f| f.is_regression()));
    }

    #[test]
    fn the_baseline_round_trips_and_rejects_unknown_keys() {
        let b = baseline_of(&suite(vec![result("a", true, 0.05)]));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("b.json");
        b.write(&p).unwrap();
        assert_eq!(Baseline::read(&p).unwrap(), b);
        std::fs::write(
            &p,
            r#"{"nav":"vo","build":"debug","tolerances":{},"scenes":{},"extra":1}"#,
        )
        .unwrap();
        let e = Baseline::read(&p).unwrap_err().to_string();
        assert!(e.contains("extra") && e.contains("b.json:1:"), "{e}");
    }
}
