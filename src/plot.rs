//! `plot.png` of a run: the top-down paths (truth, VO, flight controller) beside the drift
//! over time, with every fault shaded at its sim time — what a person looks at first when a
//! scene fails.

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

/// A named 2-D path to draw, with its colour.
pub struct Series<'a> {
    pub name: &'a str,
    pub color: RGBColor,
    pub points: Vec<(f64, f64)>,
}

/// A shaded time span with a label (a fault).
pub struct Span {
    pub label: String,
    pub from: f64,
    pub to: f64,
}

pub const TRUTH: RGBColor = RGBColor(20, 20, 20);
pub const VO: RGBColor = RGBColor(214, 39, 40);
pub const EKF: RGBColor = RGBColor(31, 119, 180);
pub const FAULT: RGBColor = RGBColor(255, 200, 120);

fn range(points: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) = points
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if lo > hi {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(pad);
    (lo - pad, hi + pad)
}

/// Write the two-panel run plot: `paths` top-down (x east, y north, equal scale) and
/// `timeline` (y against t) with `spans` shaded.
pub fn run_plot(
    out: &Path,
    title: &str,
    paths: &[Series],
    timeline_label: &str,
    timeline: &[Series],
    spans: &[Span],
) -> Result<()> {
    let err = |e: &dyn std::fmt::Display| anyhow!("plot {}: {e}", out.display());
    let root = BitMapBackend::new(out, (1400, 620)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| err(&e))?;
    let (left, right) = root.split_horizontally(620);

    // Top-down, equal scale on both axes.
    let (x0, x1) = range(
        paths.iter().flat_map(|s| s.points.iter().map(|p| p.0)),
        0.25,
    );
    let (y0, y1) = range(
        paths.iter().flat_map(|s| s.points.iter().map(|p| p.1)),
        0.25,
    );
    let half = (x1 - x0).max(y1 - y0) / 2.0;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut chart = ChartBuilder::on(&left)
        .caption("top-down path (m)", ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("x east (m)")
        .y_desc("y north (m)")
        .draw()
        .map_err(|e| err(&e))?;
    draw_lines(&mut chart, paths, SeriesLabelPosition::UpperRight).map_err(|e| err(&e))?;
    for s in paths {
        if let Some(&p) = s.points.first() {
            chart
                .draw_series([Circle::new(p, 4, s.color.filled())])
                .map_err(|e| err(&e))?;
        }
    }

    // Timeline with faults shaded.
    let (t0, t1) = range(
        timeline
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0))
            .chain(spans.iter().flat_map(|s| [s.from, s.to])),
        0.5,
    );
    let vmax = timeline
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .filter(|v| v.is_finite())
        .fold(0.05, f64::max)
        * 1.15;
    let mut chart = ChartBuilder::on(&right)
        .caption(timeline_label, ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(t0.max(0.0)..t1, 0.0..vmax)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("sim time (s)")
        .y_desc("m")
        .draw()
        .map_err(|e| err(&e))?;
    for (i, s) in spans.iter().enumerate() {
        chart
            .draw_series([Rectangle::new(
                [(s.from, 0.0), (s.to, vmax)],
                FAULT.mix(0.45).filled(),
            )])
            .map_err(|e| err(&e))?;
        chart
            .draw_series([Text::new(
                s.label.clone(),
                // Stacked, so faults starting together stay readable.
                (s.from, vmax * (0.97 - 0.06 * (i % 8) as f64)),
                ("sans-serif", 13).into_font().color(&BLACK),
            )])
            .map_err(|e| err(&e))?;
    }
    draw_lines(&mut chart, timeline, SeriesLabelPosition::UpperLeft).map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Each series as a 2-px line with its legend entry, then the legend at `legend`.
fn draw_lines<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    series: &[Series],
    legend: SeriesLabelPosition,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    for s in series {
        let color = s.color;
        chart
            .draw_series(LineSeries::new(
                s.points.iter().copied(),
                color.stroke_width(2),
            ))?
            .label(s.name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(legend)
        .draw()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_png_with_paths_timeline_and_faults() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("plot.png");
        let circle: Vec<(f64, f64)> = (0..100)
            .map(|i| {
                let a = i as f64 / 100.0 * std::f64::consts::TAU;
                (a.cos(), a.sin())
            })
            .collect();
        let drift: Vec<(f64, f64)> = (0..100)
            .map(|i| (i as f64 * 0.1, i as f64 * 0.001))
            .collect();
        run_plot(
            &out,
            "test",
            &[Series {
                name: "truth",
                color: TRUTH,
                points: circle,
            }],
            "hold drift",
            &[Series {
                name: "drift",
                color: VO,
                points: drift,
            }],
            &[Span {
                label: "lights_off".into(),
                from: 2.0,
                to: 4.0,
            }],
        )
        .unwrap();
        let img = image::open(&out).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (1400, 620));
        // Something other than white was drawn in both panels, and the fault is shaded.
        let non_white = |x0: u32, x1: u32| {
            (x0..x1).any(|x| (0..620).any(|y| img.get_pixel(x, y).0 != [255, 255, 255]))
        };
        assert!(non_white(100, 600) && non_white(700, 1390));
        assert!(img.pixels().any(|p| {
            let [r, g, b] = p.0;
            r > 240 && g > 200 && g < 240 && b < 210
        }));
    }
}
