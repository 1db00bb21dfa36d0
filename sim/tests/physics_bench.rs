//! The physics benchmark `vobench bench` reports (`physics_steps_per_s`). The figure itself is
//! not asserted (it depends on the machine and its load); the plain test checks that the
//! benchmark runs and reports consistent numbers. For the real figure, from a release build:
//! `cargo test -p sim --release --test physics_bench -- --ignored --nocapture`.

mod physics_common;

use physics_common::room;
use sim::physics::{ChildOptions, bench_physics};

#[test]
fn the_benchmark_runs_and_counts_steps_and_round_trips() {
    let s = room("", "");
    for substeps in [1, 4] {
        let r = bench_physics(&s, 2000, substeps, &ChildOptions::default()).unwrap();
        assert_eq!(r.steps, 2000);
        assert_eq!(r.substeps, substeps);
        assert!(r.steps_per_s > 0.0 && r.wall_s > 0.0);
        let ratio = r.steps_per_s / r.round_trips_per_s;
        assert!((ratio - substeps as f64).abs() < 1e-9, "{r:?}");
    }
}

#[test]
#[ignore = "a measurement, not a check: run it in release with --nocapture"]
fn physics_steps_per_second() {
    let s = scenes::load_file(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenes/office_hover.toml"
    )))
    .unwrap();
    for substeps in [1, 4] {
        let r = bench_physics(&s, 100_000, substeps, &ChildOptions::default()).unwrap();
        println!(
            "physics office_hover: {substeps} sub-step(s)/round trip: {:.0} steps/s, {:.0} round trips/s, CPU {:.1} µs/step",
            r.steps_per_s,
            r.round_trips_per_s,
            r.cpu_us_per_step.unwrap_or(f64::NAN)
        );
    }
}
