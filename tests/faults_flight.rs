//! Issue 8's acceptance for the faults between the sensors and the flight controller, in one
//! short `--nav truth` flight with the stand-in: each fault shows in what the flight controller
//! received (its own record) or in the true flight, inside its window and not outside, and the
//! run's log names each fault at its time.

use std::path::Path;

use vobench::closed_loop::{LoopOptions, NavSource, Recording, fly};

const FAULTS: &str = r#"
[[faults]]
kind = "link_latency"
at = 5.0
duration = 2.0
latency = 0.2
jitter = 0.05

[[faults]]
kind = "link_loss"
at = 8.0
duration = 3.0
probability = 0.5

[[faults]]
kind = "link_blackout"
at = 12.0
duration = 0.6

[[faults]]
kind = "low_frame_rate"
at = 14.0
duration = 2.0
rate = 5.0

[[faults]]
kind = "gust"
at = 17.0
duration = 3.0
velocity = [0.0, 4.0, 0.0]
"#;

fn fly_with_faults() -> Recording {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/office_hover.toml");
    let text = std::fs::read_to_string(&path).unwrap() + FAULTS;
    let scene = scenes::load_str(&text, &path).unwrap_or_else(|e| panic!("{e}"));
    fly(&scene, &LoopOptions::new(NavSource::Truth, 1, 21.0))
        .unwrap_or_else(|e| panic!("flight failed: {}", e.0))
}

/// Seconds, from µs.
fn s(us: u64) -> f64 {
    us as f64 * 1e-6
}

#[test]
fn link_rate_and_wind_faults_show_where_they_land() {
    let rec = fly_with_faults();
    let got = &rec.fc_nav_received;
    assert!(got.len() > 400, "only {} nav messages arrived", got.len());
    let stamped = |from: f64, to: f64| {
        got.iter()
            .filter(move |(_, st)| (from..to).contains(&s(*st)))
    };
    // Lag from capture to arrival: the VO's modelled latency, plus the link's.
    let lags =
        |from: f64, to: f64| -> Vec<f64> { stamped(from, to).map(|(r, st)| s(r - st)).collect() };
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;

    // Latency with jitter: arrivals lag 0.2 s more, spread over ±0.05 s.
    let calm = lags(3.0, 5.0);
    let late = lags(5.2, 6.8);
    let extra = mean(&late) - mean(&calm);
    let spread = late.iter().cloned().fold(f64::MIN, f64::max)
        - late.iter().cloned().fold(f64::MAX, f64::min);
    eprintln!(
        "lag calm {:.3} s, late {:.3} s, spread {spread:.3} s",
        mean(&calm),
        mean(&late)
    );
    assert!((extra - 0.2).abs() < 0.02, "extra lag {extra} s, want 0.2");
    assert!(
        spread > 0.04 && spread < 0.12,
        "jitter spread {spread} s, want about 0.1"
    );
    assert!(
        calm.iter().all(|l| *l < 0.05),
        "no extra lag outside the window: {calm:?}"
    );

    // Loss: about half of what was sent in the window arrives (30 Hz: ~90 sent).
    let sent = |from: f64, to: f64| {
        rec.nav
            .iter()
            .filter(|(t, _)| (from..to).contains(t))
            .count()
    };
    let kept = stamped(8.0, 11.0).count() as f64 / sent(8.0, 11.0) as f64;
    eprintln!("loss window: {:.2} of {} arrived", kept, sent(8.0, 11.0));
    assert!((kept - 0.5).abs() < 0.15, "{kept} arrived, want about 0.5");
    assert_eq!(
        stamped(2.0, 5.0).count(),
        sent(2.0, 5.0),
        "nothing lost before it"
    );

    // Blackout: nothing arrives while it lasts; arrivals on both sides of it.
    let arrived = |from: f64, to: f64| {
        got.iter()
            .filter(|(r, _)| (from..to).contains(&s(*r)))
            .count()
    };
    assert_eq!(
        arrived(12.02, 12.6),
        0,
        "nav reached the flight controller in the blackout"
    );
    assert!(arrived(11.7, 12.0) > 5 && arrived(12.7, 13.0) > 5);
    assert_eq!(
        rec.failsafes, 0,
        "0.6 s without nav is below the failsafe's 1 s"
    );

    // Low frame rate: 5 frames (so 5 truth estimates) a second instead of 30.
    assert_eq!(stamped(14.5, 15.5).count(), 5);
    assert_eq!(stamped(12.8, 13.8).count(), 30);

    // The gust pushes the drone north off its hold point; before it, it sat still.
    let north = |from: f64, to: f64| {
        rec.truth
            .iter()
            .filter(|t| (from..to).contains(&t.t))
            .filter_map(|t| t.hold_setpoint.map(|sp| t.position.y - sp.y))
            .fold(0.0f64, |m, d| if d.abs() > m.abs() { d } else { m })
    };
    let (before, during) = (north(13.0, 17.0), north(17.0, 20.0));
    eprintln!("largest north offset: before the gust {before:.3} m, during {during:.3} m");
    assert!(
        during > 0.05 && during > 3.0 * before.abs(),
        "gust {during} m vs {before} m"
    );

    // The log names each fault at its time.
    for (at, kind) in [
        (5.0, "link_latency"),
        (8.0, "link_loss"),
        (12.0, "link_blackout"),
        (14.0, "low_frame_rate"),
        (17.0, "gust"),
    ] {
        assert!(
            rec.events
                .iter()
                .any(|(t, e)| *t == at && e.starts_with(&format!("fault {kind} starts"))),
            "no log line for {kind} at {at} s: {:?}",
            rec.events
        );
    }
}
