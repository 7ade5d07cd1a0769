//! A figure: a grid of panels, each with lines and their 95 % CI bands,
//! one legend for the whole figure above the panels, panels of one metric
//! on one y range (`docs/reports.md`); what is drawn of it is decided
//! here, the drawing is [`super::draw`].

use super::draw::{data_bounds, letter, CAPTION_H, MARGIN, PANEL_H, X_LABEL_AREA};
use crate::stats::Estimate;
use plotters::prelude::*;

/// How a line is stroked: one per exploration, so figures read in
/// greyscale print too.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dash {
    /// A solid line.
    Solid,
    /// Long dashes.
    Dashed,
    /// Short dashes.
    Dotted,
}

impl Dash {
    /// Dash length and gap in pixels (`None`: solid).
    pub(crate) fn pattern(self) -> Option<(u32, u32)> {
        match self {
            Dash::Solid => None,
            Dash::Dashed => Some((12, 6)),
            Dash::Dotted => Some((3, 4)),
        }
    }
}

/// One line of a panel with its band.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text (the same for the same line in every panel).
    pub label: String,
    /// Colour.
    pub color: RGBColor,
    /// Stroke pattern.
    pub dash: Dash,
    /// x of each point.
    pub x: Vec<f64>,
    /// Mean and CI of each point.
    pub points: Vec<Estimate>,
    /// Shown in the panel's caption: e.g. `RLC n=3/5` where trials are
    /// missing (an interrupted sweep).
    pub note: Option<String>,
}

/// One panel.
#[derive(Clone, Debug)]
pub struct Panel {
    /// Caption, e.g. `(a) Precision — π*(a|s, {1,1})`.
    pub title: String,
    /// x-axis description.
    pub x_label: String,
    /// y-axis description; panels of one figure with the same one share
    /// their y range.
    pub y_label: String,
    /// Fixed y range (`None`: from the data of every panel with this
    /// panel's `y_label`).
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

/// The legend of a figure: every distinct (label, colour, dash) of its
/// series, in order of first appearance.
pub fn legend(fig: &Figure) -> Vec<(String, RGBColor, Dash)> {
    let mut out: Vec<(String, RGBColor, Dash)> = Vec::new();
    for p in &fig.panels {
        for s in &p.series {
            if !out
                .iter()
                .any(|(l, c, d)| *l == s.label && *c == s.color && *d == s.dash)
            {
                out.push((s.label.clone(), s.color, s.dash));
            }
        }
    }
    out
}

/// The y range each panel is drawn with: its fixed range, or the range of
/// the data of every panel of the figure with the same `y_label` (so the
/// rows, e.g. the initial policies, can be compared), padded.
pub fn y_ranges(fig: &Figure) -> Vec<(f64, f64)> {
    fig.panels
        .iter()
        .map(|p| {
            if let Some(r) = p.y_range {
                return r;
            }
            let same: Vec<&Panel> = fig
                .panels
                .iter()
                .filter(|q| q.y_label == p.y_label)
                .collect();
            data_bounds(&same)
        })
        .collect()
}

/// Panels whose 95 % bands are everywhere thinner than the line drawn
/// over them (under 2 px): their letters, for the figure's note.
pub fn narrow_bands(fig: &Figure) -> Vec<usize> {
    let plot_h = (PANEL_H - CAPTION_H - X_LABEL_AREA - 2 * MARGIN) as f64;
    fig.panels
        .iter()
        .zip(y_ranges(fig))
        .enumerate()
        .filter(|(_, (p, (y0, y1)))| {
            let widest = p
                .series
                .iter()
                .flat_map(|s| &s.points)
                .filter_map(|e| Some(e.ci_high? - e.ci_low?))
                .fold(f64::NAN, f64::max);
            widest.is_finite() && widest / (y1 - y0).max(f64::MIN_POSITIVE) * plot_h < 2.0
        })
        .map(|(i, _)| i)
        .collect()
}

/// Panels with a point whose mean is drawn but whose 95 % interval is
/// undefined (n = 1: one trial says nothing about the spread): their
/// letters, for the figure's note — no band there is not a narrow one.
pub fn undefined_bands(fig: &Figure) -> Vec<usize> {
    fig.panels
        .iter()
        .enumerate()
        .filter(|(_, p)| {
            p.series.iter().flat_map(|s| &s.points).any(|e| {
                e.mean.is_some_and(f64::is_finite) && (e.ci_low.is_none() || e.ci_high.is_none())
            })
        })
        .map(|(i, _)| i)
        .collect()
}

/// The lines under the panels: bands thinner than the line, intervals
/// undefined.
pub fn notes(fig: &Figure) -> Vec<String> {
    let which = |v: Vec<usize>| -> String {
        v.iter()
            .map(|&i| format!("({})", letter(i)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut out = Vec::new();
    let narrow = narrow_bands(fig);
    if !narrow.is_empty() {
        out.push(format!(
            "95 % CI bands in panels {} are narrower than the line drawn over them.",
            which(narrow)
        ));
    }
    let undefined = undefined_bands(fig);
    if !undefined.is_empty() {
        out.push(format!(
            "No 95 % CI band where n = 1 (undefined) in panels {}.",
            which(undefined)
        ));
    }
    out
}
