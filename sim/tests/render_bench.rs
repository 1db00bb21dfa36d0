//! Renderer speed on this machine (a benchmark, not a timed test: run it on purpose).
//!
//! `cargo test --release -p sim --test render_bench -- --ignored --nocapture`

use std::sync::Arc;

#[test]
#[ignore = "benchmark: run with --ignored in a release build"]
fn render_speed_of_the_office_scene() {
    let scene = scenes::load_file(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenes/office_hover.toml"),
    )
    .unwrap();
    let gpu = Arc::new(sim::render::Gpu::new().unwrap());
    let r = sim::render::bench_render(gpu, &scene, 200).unwrap();
    println!("adapter: {}", r.adapter);
    println!(
        "640x480: {:.2} ms/frame pipelined, {:.2} ms/frame blocking",
        r.render_ms_640x480, r.render_ms_640x480_blocking
    );
    println!(
        "320x240: {:.2} ms/frame pipelined, {:.2} ms/frame blocking",
        r.render_ms_320x240, r.render_ms_320x240_blocking
    );
    assert!(r.render_ms_640x480 > 0.0);
}
