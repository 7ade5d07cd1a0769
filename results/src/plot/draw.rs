//! Drawing a [`Figure`] with plotters: its canvas, panels, lines and CI
//! bands, legend and notes, to PNG, SVG or PDF (`docs/reports.md`).

use super::font::{self, FAMILY};
use super::panel::{legend, notes, y_ranges, Dash, Figure, Panel};
use super::ImageFormat;
use crate::stats::Estimate;
use crate::ReportError;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// Pixels of one panel. A two-panel-wide figure is 1040 px wide: at a
/// paper's text width (6.5 in, 468 pt) its tick labels (20 px fonts,
/// which plotters writes as SVG `font-size` 20 / 1.24 = 16.1) are 7.3 pt.
pub const PANEL_W: u32 = 520;
/// Pixels of one panel's height.
pub const PANEL_H: u32 = 380;
const TITLE_H: u32 = 42;
const LEGEND_H: u32 = 38;
const NOTE_H: u32 = 30;
/// Font sizes (px): figure title, panel caption, axis description, tick
/// labels, legend, note.
pub const FONT_TITLE: u32 = 24;
const FONT_CAPTION: u32 = 21;
const FONT_AXIS: u32 = 22;
/// Tick label size, the smallest text of a figure.
pub const FONT_TICK: u32 = 20;
const FONT_LEGEND: u32 = 22;
pub(crate) const X_LABEL_AREA: u32 = 58;
const Y_LABEL_AREA: u32 = 90;
pub(crate) const CAPTION_H: u32 = 34;
pub(crate) const MARGIN: u32 = 10;

fn canvas(fig: &Figure) -> (u32, u32, usize, usize) {
    let cols = fig.cols.max(1);
    let rows = fig.panels.len().div_ceil(cols).max(1);
    let note = NOTE_H * notes(fig).len() as u32;
    (
        PANEL_W * cols as u32,
        PANEL_H * rows as u32 + TITLE_H + LEGEND_H + note,
        rows,
        cols,
    )
}

/// Render `fig` to `path`.
pub fn render(fig: &Figure, path: &Path, format: ImageFormat) -> Result<(), ReportError> {
    font::ensure();
    let (w, h, rows, cols) = canvas(fig);
    let err = |why: String| ReportError::Draw {
        what: path.display().to_string(),
        why,
    };
    match format {
        ImageFormat::Png => {
            let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
            draw(&root, fig, rows, cols).map_err(err)?;
            root.present().map_err(|e| err(e.to_string()))
        }
        ImageFormat::Svg => {
            let root = SVGBackend::new(path, (w, h)).into_drawing_area();
            draw(&root, fig, rows, cols).map_err(err)?;
            root.present().map_err(|e| err(e.to_string()))
        }
        ImageFormat::Pdf => {
            let pdf = super::pdf::from_svg(&render_svg(fig)?).map_err(err)?;
            std::fs::write(path, pdf).map_err(|e| err(e.to_string()))
        }
    }
}

/// `fig` as an SVG document in a string (for pages that inline it).
pub fn render_svg(fig: &Figure) -> Result<String, ReportError> {
    font::ensure();
    let (w, h, rows, cols) = canvas(fig);
    let err = |why: String| ReportError::Draw {
        what: fig.name.clone(),
        why,
    };
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (w, h)).into_drawing_area();
        draw(&root, fig, rows, cols).map_err(err)?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(out)
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fig: &Figure,
    rows: usize,
    cols: usize,
) -> Result<(), String> {
    let s = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(s)?;
    let width = PANEL_W * cols as u32;
    let (top, rest) = root.split_vertically(TITLE_H);
    top.draw(&Text::new(
        fig.title.clone(),
        ((width / 2) as i32, (TITLE_H / 2) as i32),
        (FAMILY, FONT_TITLE)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Center)),
    ))
    .map_err(s)?;
    let (legend_area, rest) = rest.split_vertically(LEGEND_H);
    draw_legend(&legend_area, fig, width).map_err(s)?;
    let body_h = PANEL_H * rows as u32;
    let (body, note_area) = rest.split_vertically(body_h);
    let ranges = y_ranges(fig);
    let areas = body.split_evenly((rows, cols));
    for ((panel, area), range) in fig.panels.iter().zip(areas.iter()).zip(ranges) {
        draw_panel(area, panel, range).map_err(s)?;
    }
    for (j, note) in notes(fig).into_iter().enumerate() {
        note_area
            .draw(&Text::new(
                note,
                ((width / 2) as i32, (NOTE_H * j as u32 + NOTE_H / 2) as i32),
                (FAMILY, FONT_TICK)
                    .into_font()
                    .color(&RGBColor(60, 60, 60))
                    .pos(Pos::new(HPos::Center, VPos::Center)),
            ))
            .map_err(s)?;
    }
    Ok(())
}

pub(crate) fn letter(i: usize) -> char {
    (b'a' + (i % 26) as u8) as char
}

/// Strokes `points` with `dash`.
fn stroke<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    points: Vec<(i32, i32)>,
    color: RGBColor,
    dash: Dash,
    width: u32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    match dash.pattern() {
        None => area.draw(&PathElement::new(points, color.stroke_width(width))),
        Some((on, off)) => area.draw(&DashedPathElement::new(
            points,
            on,
            off,
            color.stroke_width(width),
        )),
    }
}

/// One row of legend entries, centred, above the panels (outside the
/// data).
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    fig: &Figure,
    width: u32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let entries = legend(fig);
    let font = (FAMILY, FONT_LEGEND).into_font().color(&BLACK);
    let sample = 40i32;
    let sizes: Vec<i32> = entries
        .iter()
        .map(|(l, _, _)| {
            area.estimate_text_size(l, &font)
                .map(|(w, _)| w as i32)
                .unwrap_or(10 * l.len() as i32)
        })
        .collect();
    let gap = 28i32;
    let total: i32 =
        sizes.iter().map(|w| sample + 8 + w).sum::<i32>() + gap * (entries.len() as i32 - 1).max(0);
    let mut x = ((width as i32 - total) / 2).max(4);
    let y = (LEGEND_H / 2) as i32;
    for ((label, color, dash), w) in entries.iter().zip(sizes) {
        stroke(area, vec![(x, y), (x + sample, y)], *color, *dash, 3)?;
        area.draw(&Text::new(
            label.clone(),
            (x + sample + 8, y),
            font.clone().pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
        x += sample + 8 + w + gap;
    }
    Ok(())
}

pub(crate) fn data_bounds(panels: &[&Panel]) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for p in panels {
        for s in &p.series {
            for e in &s.points {
                for v in [e.mean, e.ci_low, e.ci_high].into_iter().flatten() {
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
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

/// Radius (px) of the marker of an isolated defined point.
pub const MARKER_R: u32 = 4;
/// Opacity of the error bar drawn for an isolated point's interval.
pub const ISOLATED_BAND_OPACITY: f64 = 0.4;

/// The maximal runs of consecutive points at which `value` is defined
/// (and finite), each point with its x: a curve's line (`value` = the
/// mean) or band (the interval) is drawn run by run, never across a point
/// without a value.
pub fn runs<T: Copy + Finite>(
    x: &[f64],
    points: &[Estimate],
    value: impl Fn(&Estimate) -> Option<T>,
) -> Vec<Vec<(f64, T)>> {
    let at: Vec<Option<(f64, T)>> = x
        .iter()
        .zip(points)
        .map(|(&x, e)| {
            value(e)
                .filter(|v| x.is_finite() && v.finite())
                .map(|v| (x, v))
        })
        .collect();
    at.split(Option::is_none)
        .filter(|run| !run.is_empty())
        .map(|run| run.iter().flatten().copied().collect())
        .collect()
}

/// A value every part of which is finite.
pub trait Finite {
    /// Whether it is.
    fn finite(&self) -> bool;
}

impl Finite for f64 {
    fn finite(&self) -> bool {
        self.is_finite()
    }
}

impl Finite for (f64, f64) {
    fn finite(&self) -> bool {
        self.0.is_finite() && self.1.is_finite()
    }
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &Panel,
    (y0, y1): (f64, f64),
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let (x0, x1) = x_bounds(p);
    let mut caption = p.title.clone();
    let notes: Vec<&str> = p.series.iter().filter_map(|s| s.note.as_deref()).collect();
    if !notes.is_empty() {
        caption = format!("{caption} [{}]", notes.join(", "));
    }
    let mut chart = ChartBuilder::on(area)
        .caption(&caption, (FAMILY, FONT_CAPTION))
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style((FAMILY, FONT_TICK))
        .axis_desc_style((FAMILY, FONT_AXIS))
        .light_line_style(RGBColor(244, 244, 244))
        .bold_line_style(RGBColor(218, 218, 218))
        .max_light_lines(1)
        .x_labels(6)
        .y_labels(6)
        .x_label_formatter(&|v| tick(*v, x1 - x0))
        .y_label_formatter(&|v| tick(*v, y1 - y0))
        .draw()?;
    for s in &p.series {
        // A band and a line only between consecutive defined points: an
        // interval without a value (a DQN interval in which no episode
        // ends, an empty episode range, a unit with no done trial) splits
        // them (docs/reports.md, "Figures").
        let fill = s.color.mix(0.18).filled();
        for run in runs(&s.x, &s.points, |e| Some((e.ci_low?, e.ci_high?))) {
            if let [(x, (lo, hi))] = run[..] {
                // An isolated interval: its band as an error bar.
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(x, lo), (x, hi)],
                    s.color.mix(ISOLATED_BAND_OPACITY).stroke_width(3),
                )))?;
                continue;
            }
            let mut poly: Vec<(f64, f64)> = run.iter().map(|&(x, (lo, _))| (x, lo)).collect();
            poly.extend(run.iter().rev().map(|&(x, (_, hi))| (x, hi)));
            chart.draw_series(std::iter::once(Polygon::new(poly, fill)))?;
        }
        let color = s.color;
        for line in runs(&s.x, &s.points, |e| e.mean) {
            if let [pt] = line[..] {
                // An isolated point: a marker, so it is not lost.
                chart.draw_series(std::iter::once(Circle::new(pt, MARKER_R, color.filled())))?;
                continue;
            }
            match s.dash.pattern() {
                None => {
                    chart.draw_series(LineSeries::new(line, color.stroke_width(2)))?;
                }
                Some((on, off)) => {
                    chart.draw_series(DashedLineSeries::new(
                        line,
                        on,
                        off,
                        color.stroke_width(2),
                    ))?;
                }
            }
        }
    }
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

#[cfg(test)]
mod tests {
    use super::{runs, tick};
    use crate::stats::Estimate;

    /// A point without a value ends a run, and so does a NaN mean or x
    /// (an estimate never holds one, but a caller's series might).
    #[test]
    fn runs_split_at_points_without_a_finite_value() {
        let at = |m: Option<f64>| Estimate {
            n: 2,
            mean: m,
            ci_low: None,
            ci_high: None,
        };
        let points = [
            at(Some(1.0)),
            at(Some(2.0)),
            at(None),
            at(Some(f64::NAN)),
            at(Some(3.0)),
            at(Some(4.0)),
            at(Some(5.0)),
        ];
        let x = [0.0, 1.0, 2.0, 3.0, 4.0, f64::NAN, 6.0];
        let r = runs(&x, &points, |e| e.mean);
        assert_eq!(
            r,
            vec![
                vec![(0.0, 1.0), (1.0, 2.0)],
                vec![(4.0, 3.0)],
                vec![(6.0, 5.0)]
            ]
        );
        assert!(runs(&x, &points, |e| Some((e.ci_low?, e.ci_high?))).is_empty());
    }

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
