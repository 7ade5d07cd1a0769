//! `capfarm plot`: the thesis's figure families (Figs. 5.4–5.19 and their
//! manipulation counterparts) as PNG, SVG and PDF, drawn with plotters and
//! the embedded DejaVu Sans font (no system font needed).

use crate::ReportError;
pub mod draw;
pub mod families;
pub mod font;
pub mod lowprior;
pub mod panel;
pub mod pdf;

use crate::report::Sweep;
use std::path::{Path, PathBuf};

/// An image format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ImageFormat {
    /// Portable Network Graphics (raster).
    Png,
    /// Scalable Vector Graphics (text as `<text>`).
    Svg,
    /// Portable Document Format (vector; the SVG converted by svg2pdf with
    /// the embedded font, docs/reports.md).
    Pdf,
}

impl ImageFormat {
    /// The file extension.
    pub fn ext(self) -> &'static str {
        match self {
            ImageFormat::Png => "png",
            ImageFormat::Svg => "svg",
            ImageFormat::Pdf => "pdf",
        }
    }
}

/// Every figure of `sweep`, in order (the families, then the low-prior
/// ones); bounded metrics on their natural range unless `zoom`; an error
/// when there is none.
pub fn figures(sweep: &Sweep, zoom: bool) -> Result<Vec<panel::Figure>, ReportError> {
    let mut figures = Vec::new();
    for (suffix, slice) in slices(sweep) {
        let mut some = families::all(&slice, zoom);
        some.extend(lowprior::figures(&slice)?);
        for f in &mut some {
            if !suffix.is_empty() {
                f.name = format!("{}_{}", f.name, suffix.replace(' ', "_"));
                f.title = format!("{} — {suffix}", f.title);
            }
        }
        figures.extend(some);
    }
    if figures.is_empty() {
        return Err(ReportError::NothingToPlot {
            path: sweep.path.clone(),
        });
    }
    Ok(figures)
}

/// Draw every figure of `sweep` into `dir` (created if missing) in each
/// of `formats` (`zoom`: see [`figures`]); the files written, in order.
pub fn plot_all(
    sweep: &Sweep,
    dir: &Path,
    formats: &[ImageFormat],
    zoom: bool,
) -> Result<Vec<PathBuf>, ReportError> {
    std::fs::create_dir_all(dir).map_err(ReportError::io("create", dir))?;
    let probe = dir.join(".capfarm-write-test");
    std::fs::write(&probe, b"").map_err(ReportError::io("write into", dir))?;
    let _ = std::fs::remove_file(&probe);
    let figures = figures(sweep, zoom)?;
    let jobs: Vec<(usize, ImageFormat)> = (0..figures.len())
        .flat_map(|i| formats.iter().map(move |f| (i, *f)))
        .collect();
    use rayon::prelude::*;
    jobs.par_iter()
        .map(|&(i, f)| {
            let path = dir.join(format!("{}.{}", figures[i].name, f.ext()));
            draw::render(&figures[i], &path, f)?;
            Ok(path)
        })
        .collect()
}

/// The sweep split by the values of its extra axes (docs/grids.md), one
/// slice per combination, each with its label (`deploy.kappa=0.3`), in
/// order of first appearance; the whole sweep (label empty) when it has
/// none. Each figure family is drawn per slice: a figure averages over the
/// factors it does not name, and must not average over a swept parameter.
pub fn slices(sweep: &Sweep) -> Vec<(String, Sweep)> {
    let mut out: Vec<(String, Sweep)> = Vec::new();
    for c in &sweep.configs {
        let label = c
            .meta
            .params
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(" ");
        match out.iter_mut().find(|(l, _)| *l == label) {
            Some((_, s)) => s.configs.push(c.clone()),
            None => out.push((
                label,
                Sweep {
                    path: sweep.path.clone(),
                    header: sweep.header.clone(),
                    capabilities: sweep.capabilities.clone(),
                    intervals: sweep.intervals,
                    configs: vec![c.clone()],
                    provenance: sweep.provenance.clone(),
                    attributes: sweep.attributes.clone(),
                },
            )),
        }
    }
    out
}
