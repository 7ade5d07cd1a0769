//! A figure: a grid of panels, each with lines and their 95 % CI bands,
//! rendered to PNG or SVG.

use super::font::{self, FAMILY};
use super::ImageFormat;
use crate::stats::Estimate;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// One line of a panel with its band.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Colour.
    pub color: RGBColor,
    /// x of each point.
    pub x: Vec<f64>,
    /// Mean and CI of each point.
    pub points: Vec<Estimate>,
}

/// One panel.
#[derive(Clone, Debug)]
pub struct Panel {
    /// Caption, e.g. `(a) Precision — π*(a|s, {1,1})`.
    pub title: String,
    /// x-axis description.
    pub x_label: String,
    /// y-axis description.
    pub y_label: String,
    /// Fixed y range (`None`: from the data).
    pub y_range: Option<(f64, f64)>,
    /// The lines.
    pub series: Vec<Series>,
}

/// A figure file.
#[derive(Clone, Debug)]
pub struct Figure {
    /// File name without extension, e.g. `precision_recall_action`.
    pub name: String,
    /// Title over all panels.
    pub title: String,
    /// Panels per row.
    pub cols: usize,
    /// Panels, row by row.
    pub panels: Vec<Panel>,
}

const PANEL_W: u32 = 640;
const PANEL_H: u32 = 420;
const TITLE_H: u32 = 56;

/// Render `fig` to `path`.
pub fn render(fig: &Figure, path: &Path, format: ImageFormat) -> Result<(), String> {
    font::ensure();
    let cols = fig.cols.max(1);
    let rows = fig.panels.len().div_ceil(cols).max(1);
    let size = (PANEL_W * cols as u32, PANEL_H * rows as u32 + TITLE_H);
    let err = |e: String| format!("cannot draw {}: {e}", path.display());
    match format {
        ImageFormat::Png => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            draw(&root, fig, rows, cols).map_err(err)?;
            root.present().map_err(|e| err(e.to_string()))
        }
        ImageFormat::Svg => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            draw(&root, fig, rows, cols).map_err(err)?;
            root.present().map_err(|e| err(e.to_string()))
        }
    }
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fig: &Figure,
    rows: usize,
    cols: usize,
) -> Result<(), String> {
    let s = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(s)?;
    let (top, body) = root.split_vertically(TITLE_H);
    top.draw(&Text::new(
        fig.title.clone(),
        ((PANEL_W * cols as u32 / 2) as i32, (TITLE_H / 2) as i32),
        (FAMILY, 24)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Center)),
    ))
    .map_err(s)?;
    let areas = body.split_evenly((rows, cols));
    for (panel, area) in fig.panels.iter().zip(areas.iter()) {
        draw_panel(area, panel).map_err(s)?;
    }
    Ok(())
}

fn y_bounds(p: &Panel) -> (f64, f64) {
    if let Some(r) = p.y_range {
        return r;
    }
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for s in &p.series {
        for e in &s.points {
            for v in [e.mean, e.ci_low, e.ci_high].into_iter().flatten() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        (hi - lo) * 0.08
    } else {
        lo.abs().max(1.0) * 0.05
    };
    (lo - pad, hi + pad)
}

fn x_bounds(p: &Panel) -> (f64, f64) {
    let xs = p.series.iter().flat_map(|s| s.x.iter().copied());
    let (lo, hi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    if lo.is_finite() && hi > lo {
        (lo, hi)
    } else {
        (0.0, 19.0)
    }
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &Panel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (x0, x1) = x_bounds(p);
    let (y0, y1) = y_bounds(p);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, (FAMILY, 19))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 16))
        .light_line_style(RGBColor(244, 244, 244))
        .bold_line_style(RGBColor(218, 218, 218))
        .max_light_lines(1)
        .x_labels(8)
        .y_labels(8)
        .x_label_formatter(&|v| tick(*v, x1 - x0))
        .y_label_formatter(&|v| tick(*v, y1 - y0))
        .draw()?;
    for s in &p.series {
        let band: Vec<(f64, f64, f64)> =
            s.x.iter()
                .zip(&s.points)
                .filter_map(|(&x, e)| Some((x, e.ci_low?, e.ci_high?)))
                .collect();
        if band.len() >= 2 {
            let mut poly: Vec<(f64, f64)> = band.iter().map(|&(x, lo, _)| (x, lo)).collect();
            poly.extend(band.iter().rev().map(|&(x, _, hi)| (x, hi)));
            chart.draw_series(std::iter::once(Polygon::new(
                poly,
                s.color.mix(0.18).filled(),
            )))?;
        }
        let line: Vec<(f64, f64)> =
            s.x.iter()
                .zip(&s.points)
                .filter_map(|(&x, e)| Some((x, e.mean?)))
                .collect();
        let color = s.color;
        chart
            .draw_series(LineSeries::new(line.clone(), color.stroke_width(2)))?
            .label(&s.label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(3))
            });
        if line.len() == 1 {
            chart.draw_series(line.iter().map(|&pt| Circle::new(pt, 3, color.filled())))?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .label_font((FAMILY, 14))
        .position(legend_corner(p, (x0, x1), (y0, y1)))
        .draw()?;
    Ok(())
}

/// A tick label with as many decimals as the axis range needs for ticks
/// about a tenth of it apart to read differently (1.000 on every tick of
/// a 0.9996–1.0 axis was the bug).
pub(crate) fn tick(v: f64, range: f64) -> String {
    let step = (range / 10.0).abs();
    let dec = if step > 0.0 && step.is_finite() {
        (-step.log10()).ceil().clamp(0.0, 8.0) as usize
    } else {
        0
    };
    format!("{v:.dec$}")
}

/// The corner of the panel the legend covers the fewest points in.
fn legend_corner(p: &Panel, (x0, x1): (f64, f64), (y0, y1): (f64, f64)) -> SeriesLabelPosition {
    // (position, right side, vertical band of the panel as fractions)
    let corners = [
        (SeriesLabelPosition::LowerRight, true, (0.0, 0.28)),
        (SeriesLabelPosition::UpperRight, true, (0.72, 1.0)),
        (SeriesLabelPosition::MiddleRight, true, (0.36, 0.64)),
        (SeriesLabelPosition::LowerLeft, false, (0.0, 0.28)),
        (SeriesLabelPosition::UpperLeft, false, (0.72, 1.0)),
        (SeriesLabelPosition::MiddleLeft, false, (0.36, 0.64)),
    ];
    let (w, h) = (
        (x1 - x0).max(f64::MIN_POSITIVE),
        (y1 - y0).max(f64::MIN_POSITIVE),
    );
    let mut best = (usize::MAX, SeriesLabelPosition::LowerRight);
    // Points along every line and band edge, 8 per segment.
    let mut pts: Vec<(f64, f64)> = Vec::new();
    for s in &p.series {
        for pick in [0usize, 1, 2] {
            let line: Vec<(f64, f64)> =
                s.x.iter()
                    .zip(&s.points)
                    .filter_map(|(&x, e)| Some((x, [e.mean, e.ci_low, e.ci_high][pick]?)))
                    .collect();
            for w in line.windows(2) {
                for k in 0..8 {
                    let f = k as f64 / 8.0;
                    pts.push((
                        w[0].0 + (w[1].0 - w[0].0) * f,
                        w[0].1 + (w[1].1 - w[0].1) * f,
                    ));
                }
            }
            pts.extend(line.last());
        }
    }
    for (pos, right, (lo, hi)) in corners {
        let hits = pts
            .iter()
            .filter(|&&(x, y)| {
                let fx = (x - x0) / w;
                let fy = (y - y0) / h;
                (if right { fx > 0.6 } else { fx < 0.4 }) && fy >= lo && fy <= hi
            })
            .count();
        if hits < best.0 {
            best = (hits, pos);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::tick;

    /// Ticks a tenth of the range apart read differently, whatever the
    /// range; wide ranges get no needless decimals.
    #[test]
    fn tick_labels_of_a_panel_are_distinct() {
        for (lo, hi) in [
            (0.9996, 1.0),
            (0.995, 1.0),
            (0.0, 1.0),
            (-180.0, 40.0),
            (6.9, 7.3),
        ] {
            let r = hi - lo;
            let labels: Vec<String> = (0..=10)
                .map(|i| tick(lo + r * i as f64 / 10.0, r))
                .collect();
            let mut d = labels.clone();
            d.dedup();
            assert_eq!(d.len(), labels.len(), "{lo}..{hi}: {labels:?}");
        }
        assert_eq!(tick(40.0, 220.0), "40");
        assert_eq!(tick(0.5, 1.0), "0.5");
    }
}
