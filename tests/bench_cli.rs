//! `vobench bench` runs end to end on tiny settings and writes every figure DESIGN.md lists, so
//! the benchmark cannot rot between the sessions that record its numbers.

use std::process::Command;

#[test]
fn bench_writes_every_figure_with_the_peer_beside_ours() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench.json");
    let o = Command::new(env!("CARGO_BIN_EXE_vobench"))
        .args([
            "bench",
            "--render-frames",
            "4",
            "--vo-frames",
            "40",
            "--loop-seconds",
            "3",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "{text}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    for k in [
        "render_ms_640x480",
        "render_ms_320x240",
        "vo_klt_ms",
        "opencv_seed_ms",
        "vo_klt_ate_m",
        "vo_orb_ms",
        "opencv_seed_ate_m",
        "physics_steps_per_s",
        "loop_realtime_factor",
        "loop_cpu_ms_per_sim_s_total",
        "loop_realtime_factor_cpu_bound",
    ] {
        // Where /proc has no scheduler statistics the loop's CPU is not split by thread.
        let split = k.starts_with("loop_cpu") || k.ends_with("cpu_bound");
        if split && !std::path::Path::new("/proc/self/schedstat").exists() {
            continue;
        }
        let x = v[k]
            .as_f64()
            .unwrap_or_else(|| panic!("{k} missing: {v:#}"));
        assert!(x.is_finite() && x > 0.0, "{k} = {x}");
    }
    // The renderer's CPU is counted where it is spent (lavapipe's threads), not in "the rest".
    if std::path::Path::new("/proc/self/schedstat").exists() {
        assert!(
            v["loop_cpu_ms_per_sim_s"]["render"].as_f64().unwrap() > 0.0,
            "{v:#}"
        );
    }
    // The loop's wall time per camera frame, split along its critical path: the parts add up
    // to the period, and the period is what the real-time factor says (30 frames a second).
    let w = &v["loop_frame_wall_ms"];
    let part = |k: &str| {
        w[k].as_f64()
            .unwrap_or_else(|| panic!("loop_frame_wall_ms.{k} missing: {v:#}"))
    };
    let period = part("period");
    assert!(part("capture_to_vo") > 0.0 && part("vo") > 0.0, "{v:#}");
    let sum = part("capture_to_vo") + part("vo") + part("vo_to_next_capture");
    assert!(
        (sum - period).abs() < 1e-6 * period,
        "{sum} against {period}: {v:#}"
    );
    let rtf = v["loop_realtime_factor"].as_f64().unwrap();
    let implied = 1e3 / (30.0 * rtf);
    assert!(
        (period / implied - 1.0).abs() < 0.1,
        "{period} ms per frame, {rtf}× real time: {v:#}"
    );
    assert!(v["adapter"].as_str().is_some_and(|a| !a.is_empty()));
    // On these 40 frames ORB may not yet have a map to score (null); the key must be there.
    assert!(
        v.get("vo_orb_ate_m")
            .is_some_and(|x| x.is_null() || x.as_f64().is_some_and(|a| a > 0.0)),
        "vo_orb_ate_m: {v:#}"
    );
    assert!(
        text.contains("OpenCV peer") && text.contains("× real time"),
        "{text}"
    );
}
