//! The sweep's picture, `heatmap.png`: for two parameters a heat map of the metric with a
//! colour bar, for one a bar chart. Cells whose runs failed the scene's pass criteria are
//! framed in red and say FAIL; cells without a value (the drone never held) are grey.

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::coord::ranged1d::SegmentValue;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{Cell, SweepResults};

const FAILED: RGBColor = RGBColor(214, 39, 40);
const MISSING: RGBColor = RGBColor(200, 200, 200);
const BAR: RGBColor = RGBColor(31, 119, 180);

/// Matplotlib's viridis at five stops (dark purple = low, yellow = high): perceptually even
/// and readable in grey, so "worse" is simply "brighter".
const VIRIDIS: [(u8, u8, u8); 5] = [
    (0x44, 0x01, 0x54),
    (0x3b, 0x52, 0x8b),
    (0x21, 0x91, 0x8c),
    (0x5e, 0xc9, 0x62),
    (0xfd, 0xe7, 0x25),
];

/// The colour of `v` on a `lo..hi` scale.
fn viridis(v: f64, lo: f64, hi: f64) -> RGBColor {
    let t = ((v - lo) / (hi - lo)).clamp(0.0, 1.0) * (VIRIDIS.len() - 1) as f64;
    let k = (t.floor() as usize).min(VIRIDIS.len() - 2);
    let f = t - k as f64;
    let mix = |a: u8, b: u8| (f64::from(a) + (f64::from(b) - f64::from(a)) * f).round() as u8;
    let (a, b) = (VIRIDIS[k], VIRIDIS[k + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Draw `sweep` into `out`.
pub fn draw(sweep: &SweepResults, out: &Path) -> Result<()> {
    let err = |e: &dyn std::fmt::Display| anyhow!("plot {}: {e}", out.display());
    let root = BitMapBackend::new(out, (1100, 720)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let seeds = if sweep.seeds.len() > 1 {
        format!(", mean of {} seeds", sweep.seeds.len())
    } else {
        format!(", seed {}", sweep.seeds[0])
    };
    let (w, h) = root.dim_in_pixel();
    root.draw(&Text::new(
        "red frame, FAIL: failed the scene's pass criteria;  grey, —: no value (e.g. never held)",
        (12, h as i32 - 22),
        ("sans-serif", 14).into_font().color(&BLACK.mix(0.7)),
    ))
    .map_err(|e| err(&e))?;
    let root = root.shrink((0, 0), (w, h - 26));
    let root = root
        .titled(
            &format!("{}: {}{seeds}", sweep.scene, sweep.metric),
            ("sans-serif", 22),
        )
        .map_err(|e| err(&e))?;
    let (lo, hi) = value_range(&sweep.cells);
    match sweep.axes.len() {
        1 => bars(sweep, &root, hi).map_err(|e| err(&e)),
        _ => heat(sweep, &root, lo, hi).map_err(|e| err(&e)),
    }?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

fn value_range(cells: &[Cell]) -> (f64, f64) {
    let (lo, hi) = cells
        .iter()
        .filter_map(|c| c.mean)
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if lo > hi {
        (0.0, 1.0)
    } else if hi - lo < 1e-12 {
        (lo - 0.5 * lo.abs().max(1e-3), hi + 0.5 * hi.abs().max(1e-3))
    } else {
        (lo, hi)
    }
}

/// The label of a segment's centre.
fn seg_label(labels: &[String], v: &SegmentValue<usize>) -> String {
    match v {
        SegmentValue::CenterOf(i) => labels.get(*i).cloned().unwrap_or_default(),
        _ => String::new(),
    }
}

fn value_text(c: &Cell) -> String {
    c.mean.map_or("—".into(), |m| format!("{m:.3}"))
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;
type DrawResult<'a> =
    Result<(), DrawingAreaErrorKind<<BitMapBackend<'a> as DrawingBackend>::ErrorType>>;

fn heat<'a>(sweep: &SweepResults, root: &Area<'a>, lo: f64, hi: f64) -> DrawResult<'a> {
    let (a, b) = (&sweep.axes[0], &sweep.axes[1]);
    let (nx, ny) = (a.values.len(), b.values.len());
    let (main, bar) = root.split_horizontally(root.dim_in_pixel().0 - 150);
    let mut chart = ChartBuilder::on(&main)
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(80)
        .build_cartesian_2d((0..nx - 1).into_segmented(), (0..ny - 1).into_segmented())?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(a.key.as_str())
        .y_desc(b.key.as_str())
        .x_labels(nx)
        .y_labels(ny)
        .x_label_formatter(&|v| seg_label(&a.values, v))
        .y_label_formatter(&|v| seg_label(&b.values, v))
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .draw()?;
    for c in &sweep.cells {
        let (i, j) = (c.index[0], c.index[1]);
        let corners = [
            (SegmentValue::Exact(i), SegmentValue::Exact(j)),
            (SegmentValue::Exact(i + 1), SegmentValue::Exact(j + 1)),
        ];
        let fill = c.mean.map_or(MISSING, |m| viridis(m, lo, hi));
        chart.draw_series([Rectangle::new(corners.clone(), fill.filled())])?;
        if c.failed > 0 {
            chart.draw_series([Rectangle::new(corners, FAILED.stroke_width(5))])?;
        }
        // Dark text on the bright end of the map, light text on the dark end.
        let light = c.mean.is_some_and(|m| (m - lo) / (hi - lo) < 0.6);
        let ink = if light { WHITE } else { BLACK };
        let mut text = value_text(c);
        if c.failed > 0 {
            text += if c.failed == c.runs {
                "  FAIL".to_string()
            } else {
                format!("  FAIL {}/{}", c.failed, c.runs)
            }
            .as_str();
        }
        let style = ("sans-serif", 17)
            .into_font()
            .color(&ink)
            .pos(Pos::new(HPos::Center, VPos::Center));
        chart.draw_series([Text::new(
            text,
            (SegmentValue::CenterOf(i), SegmentValue::CenterOf(j)),
            style,
        )])?;
    }

    // The colour bar, with enough decimals to tell its labels apart.
    let prec = (2.0 - (hi - lo).log10()).ceil().clamp(2.0, 8.0) as usize;
    let mut cb = ChartBuilder::on(&bar)
        .margin_top(16)
        .margin_bottom(64)
        .margin_right(16)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..1.0, lo..hi)?;
    cb.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(8)
        .y_label_formatter(&|v| format!("{v:.prec$}"))
        .label_style(("sans-serif", 14))
        .draw()?;
    let steps = 100;
    cb.draw_series((0..steps).map(|k| {
        let v0 = lo + (hi - lo) * k as f64 / steps as f64;
        let v1 = lo + (hi - lo) * (k + 1) as f64 / steps as f64;
        Rectangle::new(
            [(0.0, v0), (1.0, v1)],
            viridis((v0 + v1) / 2.0, lo, hi).filled(),
        )
    }))?;
    Ok(())
}

fn bars<'a>(sweep: &SweepResults, root: &Area<'a>, hi: f64) -> DrawResult<'a> {
    let a = &sweep.axes[0];
    let n = a.values.len();
    let top = hi.max(1e-3) * 1.2;
    let mut chart = ChartBuilder::on(root)
        .margin(20)
        .x_label_area_size(48)
        .y_label_area_size(80)
        .build_cartesian_2d((0..n - 1).into_segmented(), 0.0..top)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_desc(a.key.as_str())
        .y_desc(sweep.metric.as_str())
        .x_labels(n)
        .x_label_formatter(&|v| seg_label(&a.values, v))
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .draw()?;
    for c in &sweep.cells {
        let i = c.index[0];
        let v = c.mean.unwrap_or(0.0);
        let color = if c.failed > 0 { FAILED } else { BAR };
        if c.mean.is_some() {
            chart.draw_series([Rectangle::new(
                [
                    (SegmentValue::Exact(i), 0.0),
                    (SegmentValue::Exact(i + 1), v),
                ],
                color.mix(0.85).filled(),
            )])?;
        }
        let mut text = value_text(c);
        if c.failed > 0 {
            text = format!("{text} FAIL");
        }
        chart.draw_series([Text::new(
            text,
            (SegmentValue::CenterOf(i), v + top * 0.02),
            ("sans-serif", 16)
                .into_font()
                .color(&color)
                .pos(Pos::new(HPos::Center, VPos::Bottom)),
        )])?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::{Axis, Cell, SweepResults};
    use super::*;

    fn sweep(axes: Vec<Axis>, cells: Vec<Cell>) -> SweepResults {
        SweepResults {
            scene: "t".into(),
            file: "t.toml".into(),
            metric: "hold.drift_rms_m".into(),
            nav: "vo".into(),
            build: "debug".into(),
            seeds: vec![1],
            axes,
            cells,
            interrupted: false,
        }
    }

    fn cell(index: Vec<usize>, mean: Option<f64>, failed: usize) -> Cell {
        Cell {
            index,
            mean,
            runs: 1,
            failed,
            failures: Vec::new(),
            out_dirs: Vec::new(),
        }
    }

    #[test]
    fn heat_map_colours_cells_by_value_and_frames_failures() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("heatmap.png");
        let axes = vec![
            Axis {
                key: "light_scale".into(),
                values: vec!["1".into(), "0.5".into()],
            },
            Axis {
                key: "camera.gain".into(),
                values: vec!["1".into(), "2".into()],
            },
        ];
        let cells = vec![
            cell(vec![0, 0], Some(0.02), 0),
            cell(vec![0, 1], Some(0.03), 0),
            cell(vec![1, 0], Some(0.4), 1),
            cell(vec![1, 1], None, 1),
        ];
        draw(&sweep(axes, cells), &out).unwrap();
        let img = image::open(&out).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (1100, 720));
        let has = |want: [u8; 3]| img.pixels().any(|p| p.0 == want);
        let lo = viridis(0.02, 0.02, 0.4);
        let hi = viridis(0.4, 0.02, 0.4);
        assert!(has([lo.0, lo.1, lo.2]) && has([hi.0, hi.1, hi.2]));
        assert!(has([FAILED.0, FAILED.1, FAILED.2]) && has([MISSING.0, MISSING.1, MISSING.2]));
    }

    #[test]
    fn one_parameter_draws_bars() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("heatmap.png");
        let axes = vec![Axis {
            key: "light_scale".into(),
            values: vec!["1".into(), "0.5".into()],
        }];
        let cells = vec![cell(vec![0], Some(0.02), 0), cell(vec![1], Some(0.3), 1)];
        draw(&sweep(axes, cells), &out).unwrap();
        let img = image::open(&out).unwrap().to_rgb8();
        let failed = |p: &image::Rgb<u8>| {
            let [r, g, b] = p.0;
            r > 190 && g < 90 && b < 90
        };
        assert!(img.pixels().any(failed));
        // The failed bar is the last, at the right end of the plot: no empty slot after it.
        assert!((950..1060).any(|x| failed(img.get_pixel(x, 600))));
        // A single value still draws.
        let axes = vec![Axis {
            key: "light_scale".into(),
            values: vec!["1".into()],
        }];
        draw(&sweep(axes, vec![cell(vec![0], Some(0.02), 0)]), &out).unwrap();
    }
}
