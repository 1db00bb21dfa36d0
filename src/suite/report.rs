//! The suite's three reports: a table for the terminal, Markdown with each scene's plot (for a
//! person, e.g. a CI job summary), and JUnit XML (for CI test dashboards).

use std::fmt::Write as _;
use std::path::{Component, Path, PathBuf};

use super::SuiteResults;
use super::baseline::Finding;

/// The suite's verdict: scenes that fail and are not known failures, plus regressions.
pub struct Verdict {
    pub failed_scenes: Vec<String>,
    pub regressions: usize,
}

impl Verdict {
    pub fn of(results: &SuiteResults, findings: &[Finding]) -> Verdict {
        let failed_scenes = results
            .scenes
            .iter()
            .filter(|r| !r.passed && !is_known_failure(findings, &r.scene))
            .map(|r| r.scene.clone())
            .collect();
        Verdict {
            failed_scenes,
            regressions: findings.iter().filter(|f| f.is_regression()).count(),
        }
    }

    pub fn ok(&self) -> bool {
        self.failed_scenes.is_empty() && self.regressions == 0
    }

    /// `OK` or `FAILED`, as the table and the report head say it (an interrupted suite fails).
    fn word(&self, results: &SuiteResults) -> &'static str {
        if self.ok() && !results.interrupted {
            "OK"
        } else {
            "FAILED"
        }
    }
}

fn is_known_failure(findings: &[Finding], scene: &str) -> bool {
    findings
        .iter()
        .any(|f| matches!(f, Finding::KnownFailure { scene: s } if s == scene))
}

fn num(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".into(), |v| format!("{v:.digits$}"))
}

struct Row {
    cells: [String; 10],
}

const HEADER: [&str; 10] = [
    "scene",
    "result",
    "hold RMS m",
    "hold max m",
    "vert RMS m",
    "VO err m",
    "tracked",
    "resets",
    "× real time",
    "baseline",
];

fn rows(results: &SuiteResults, findings: &[Finding]) -> Vec<Row> {
    results
        .scenes
        .iter()
        .map(|r| {
            let mine: Vec<&Finding> = findings.iter().filter(|f| f.scene() == r.scene).collect();
            let regressions = mine.iter().filter(|f| f.is_regression()).count();
            let verdict = if r.metrics.is_null() {
                "ERROR"
            } else if r.passed {
                "PASS"
            } else if is_known_failure(findings, &r.scene) {
                "FAIL (known)"
            } else {
                "FAIL"
            };
            // Over several seeds, how many met the criteria.
            let result = match r.seeds.len() {
                0 | 1 => verdict.to_string(),
                n => format!(
                    "{verdict} {}/{n}",
                    r.seeds.iter().filter(|s| s.passed).count()
                ),
            };
            let vs = if regressions > 0 {
                format!("REGRESSED ({regressions})")
            } else if mine.iter().any(|f| matches!(f, Finding::New { .. })) {
                "new".into()
            } else if mine.iter().any(|f| matches!(f, Finding::Fixed { .. })) {
                "fixed".into()
            } else if mine
                .iter()
                .any(|f| matches!(f, Finding::Improvement { .. }))
            {
                "improved".into()
            } else {
                "ok".into()
            };
            Row {
                cells: [
                    r.scene.clone(),
                    result,
                    num(r.metric("hold.drift_rms_m"), 3),
                    num(r.metric("hold.drift_max_m"), 3),
                    num(r.metric("hold.vertical_rms_m"), 3),
                    num(r.metric("vo.error_rms_m"), 3),
                    r.metric("vo.tracked_fraction")
                        .map_or("–".into(), |f| format!("{:.0}%", 100.0 * f)),
                    num(r.metric("vo.resets"), 0),
                    num(r.metric("timing.realtime_factor"), 1),
                    vs,
                ],
            }
        })
        .collect()
}

/// The table printed on the terminal, then every finding and failure, then the verdict.
pub fn table(results: &SuiteResults, findings: &[Finding]) -> String {
    let rows = rows(results, findings);
    let mut width: Vec<usize> = HEADER.iter().map(|h| h.chars().count()).collect();
    for r in &rows {
        for (w, c) in width.iter_mut().zip(&r.cells) {
            *w = (*w).max(c.chars().count());
        }
    }
    let line = |cells: &[String]| {
        let mut s = String::new();
        for (k, (c, w)) in cells.iter().zip(&width).enumerate() {
            let pad = w - c.chars().count();
            if k == 0 || k == 1 || k == 9 {
                let _ = write!(s, "{c}{}  ", " ".repeat(pad));
            } else {
                let _ = write!(s, "{}{c}  ", " ".repeat(pad));
            }
        }
        s.trim_end().to_string() + "\n"
    };
    let mut out = line(&HEADER.map(String::from));
    out += &line(&width.iter().map(|w| "-".repeat(*w)).collect::<Vec<_>>());
    for r in &rows {
        out += &line(&r.cells);
    }
    out += "\n";
    for r in &results.scenes {
        for f in &r.failures {
            let _ = writeln!(out, "{}: failed: {}", r.scene, f.replace('\n', "\n    "));
        }
    }
    for f in findings {
        let _ = writeln!(out, "{f}");
    }
    let v = Verdict::of(results, findings);
    let known = findings
        .iter()
        .filter(|f| matches!(f, Finding::KnownFailure { .. }))
        .count();
    let _ = writeln!(
        out,
        "\nsuite {}: {} scenes; {} meet their pass criteria, {} do not ({} known in the baseline); {} regressions{}",
        v.word(results),
        results.scenes.len(),
        results.scenes.iter().filter(|r| r.passed).count(),
        results.scenes.iter().filter(|r| !r.passed).count(),
        known,
        v.regressions,
        if results.interrupted {
            "; INTERRUPTED"
        } else {
            ""
        },
    );
    out
}

/// `path` as seen from the folder `from` (for links in the report).
fn relative(path: &Path, from: &Path) -> PathBuf {
    let (Ok(p), Ok(f)) = (std::path::absolute(path), std::path::absolute(from)) else {
        return path.to_owned();
    };
    let (pc, fc): (Vec<Component>, Vec<Component>) =
        (p.components().collect(), f.components().collect());
    let common = pc.iter().zip(&fc).take_while(|(a, b)| a == b).count();
    let mut r = PathBuf::new();
    for _ in common..fc.len() {
        r.push("..");
    }
    for c in &pc[common..] {
        r.push(c);
    }
    r
}

/// The Markdown report, written at `report_path` (plot links are relative to it).
pub fn markdown(results: &SuiteResults, findings: &[Finding], report_path: &Path) -> String {
    let dir = report_path.parent().unwrap_or(Path::new("."));
    let v = Verdict::of(results, findings);
    let mut md = format!(
        "# vobench suite — {}\n\n{} scenes flown with nav `{}` ({} build){}: {} passed, {} failed, {} regressions against the baseline.\n\n",
        v.word(results),
        results.scenes.len(),
        results.nav,
        results.build,
        results
            .shard
            .as_ref()
            .map_or(String::new(), |s| format!(", shard {s}")),
        results.scenes.iter().filter(|r| r.passed).count(),
        results.scenes.iter().filter(|r| !r.passed).count(),
        v.regressions
    );
    md += &format!("| {} |\n", HEADER.join(" | "));
    md += &format!("|{}\n", "---|".repeat(HEADER.len()));
    for r in rows(results, findings) {
        md += &format!("| {} |\n", r.cells.join(" | "));
    }
    let notable: Vec<&Finding> = findings
        .iter()
        .filter(|f| !matches!(f, Finding::KnownFailure { .. }))
        .collect();
    if !notable.is_empty() {
        md += "\n## Against the baseline\n\n";
        for f in notable {
            md += &format!("- {f}\n");
        }
    }
    for r in &results.scenes {
        md += &format!("\n## {}\n\n`{}`", r.scene, r.file.display());
        if let Some(s) = r.metrics.get("flight_controller").and_then(|v| v.as_str()) {
            md += &format!(" — flight controller: {s}");
        }
        md += "\n\n";
        for f in &r.failures {
            md += &format!("- failed: {}\n", f.replace('\n', " "));
        }
        if let Some(out) = &r.out_dir {
            let plot = out.join("plot.png");
            if plot.exists() {
                md += &format!(
                    "\n![{} plot]({})\n",
                    r.scene,
                    relative(&plot, dir).display()
                );
            }
        }
    }
    md
}

fn xml_escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c if (c as u32) < 0x20 && !matches!(c, '\n' | '\t' | '\r') => {}
            c => o.push(c),
        }
    }
    o
}

/// JUnit XML: one test case per scene; failing criteria and regressions are failures, known
/// failures are skipped with the reason.
pub fn junit(results: &SuiteResults, findings: &[Finding]) -> String {
    let mut cases = String::new();
    let (mut failures, mut skipped) = (0, 0);
    let mut total_time = 0.0;
    for r in &results.scenes {
        let time = r.metric("timing.wall_s").unwrap_or(0.0);
        total_time += time;
        let _ = write!(
            cases,
            "    <testcase classname=\"vobench.suite.{}\" name=\"{}\" time=\"{time:.3}\"",
            xml_escape(&results.nav),
            xml_escape(&r.scene)
        );
        let regressions: Vec<String> = findings
            .iter()
            .filter(|f| f.scene() == r.scene && f.is_regression())
            .map(|f| f.to_string())
            .collect();
        let known = is_known_failure(findings, &r.scene);
        if (!r.passed && !known) || !regressions.is_empty() {
            failures += 1;
            let mut text: Vec<String> = r.failures.clone();
            text.extend(regressions.iter().cloned());
            let first = text.first().cloned().unwrap_or_default();
            let _ = write!(
                cases,
                ">\n      <failure message=\"{}\">{}</failure>\n    </testcase>\n",
                xml_escape(first.lines().next().unwrap_or("")),
                xml_escape(&text.join("\n"))
            );
        } else if known {
            skipped += 1;
            let _ = write!(
                cases,
                ">\n      <skipped message=\"known failure in the baseline: {}\"/>\n    </testcase>\n",
                xml_escape(&r.failures.join("; "))
            );
        } else {
            cases.push_str("/>\n");
        }
    }
    format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuites>\n  <testsuite name=\"vobench suite\" tests=\"{}\" failures=\"{failures}\" skipped=\"{skipped}\" errors=\"0\" time=\"{total_time:.3}\">\n{cases}  </testsuite>\n</testsuites>\n",
        results.scenes.len()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::suite::SceneResult;

    #[test]
    fn relative_links_climb_out_of_the_report_folder() {
        assert_eq!(
            relative(Path::new("/a/out/s/plot.png"), Path::new("/a/out")),
            PathBuf::from("s/plot.png")
        );
        assert_eq!(
            relative(Path::new("/a/out/s/plot.png"), Path::new("/a/rep")),
            PathBuf::from("../out/s/plot.png")
        );
    }

    #[test]
    fn junit_escapes_and_counts() {
        let r = SuiteResults {
            nav: "vo".into(),
            build: "debug".into(),
            shard: None,
            interrupted: false,
            seeds: 1,
            scenes: vec![
                SceneResult {
                    scene: "a<b".into(),
                    file: "a.toml".into(),
                    out_dir: None,
                    passed: false,
                    failures: vec!["hold.drift_rms_m = 0.5 (limit 0.1) & \"more\"".into()],
                    metrics: serde_json::json!({"timing": {"wall_s": 2.5}}),
                    seeds: vec![],
                },
                SceneResult {
                    scene: "ok".into(),
                    file: "ok.toml".into(),
                    out_dir: None,
                    passed: true,
                    failures: vec![],
                    metrics: serde_json::json!({}),
                    seeds: vec![],
                },
            ],
        };
        let x = junit(&r, &[]);
        assert!(x.contains("tests=\"2\" failures=\"1\""), "{x}");
        assert!(x.contains("name=\"a&lt;b\""), "{x}");
        assert!(x.contains("&amp; &quot;more&quot;"), "{x}");
        let t = table(&r, &[]);
        assert!(
            t.contains("FAILED") && t.contains("a<b: failed: hold.drift_rms_m"),
            "{t}"
        );
    }
}
