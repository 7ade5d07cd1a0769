//! Properties of the figures a reviewer checks (docs/reports.md), each a
//! test that fails when the property is lost: one legend per figure,
//! above the data; one colour and stroke per exploration in every family;
//! one y range per metric across a figure's rows; natural ranges unless
//! `--zoom`; one x-axis name; a note where bands are thinner than the
//! line; text readable at a paper's text width; PDF output with the font
//! embedded.

use capfarm_results::plot::panel::{self, Dash, Figure, Panel, Series};
use capfarm_results::plot::{families, figures, plot_all, ImageFormat};
use capfarm_results::report::load;
use capfarm_results::report::synth::{write, SynthSpec};
use capfarm_results::stats::Estimate;

fn sweep(dir: &std::path::Path) -> capfarm_results::report::Sweep {
    let h5 = dir.join("s.h5");
    write(&h5, &SynthSpec::navigation(4, 200)).unwrap();
    load(&h5).unwrap()
}

/// `(y, text)` of every `<text>` element of an SVG drawn by plotters.
fn texts(svg: &str) -> Vec<(f64, String)> {
    let mut out = Vec::new();
    for part in svg.split("<text").skip(1) {
        let (attrs, rest) = part.split_once('>').unwrap();
        let text = rest.split("</text>").next().unwrap().trim().to_string();
        let y = attrs
            .split("y=\"")
            .nth(1)
            .and_then(|v| v.split('"').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or(f64::NAN);
        out.push((y, text));
    }
    out
}

#[test]
fn one_legend_per_figure_above_the_panels() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = sweep(dir.path());
    for f in figures(&sweep, false).unwrap() {
        let legend = panel::legend(&f);
        assert!(!legend.is_empty(), "{}", f.name);
        let svg = panel::render_svg(&f).unwrap();
        let t = texts(&svg);
        for (label, _, _) in &legend {
            let at: Vec<f64> = t
                .iter()
                .filter(|(_, s)| s == label)
                .map(|(y, _)| *y)
                .collect();
            assert_eq!(at.len(), 1, "{}: legend `{label}` drawn {at:?}", f.name);
            // In the legend strip, above every panel's caption.
            let first_caption = t
                .iter()
                .filter(|(_, s)| s.starts_with("(a)"))
                .map(|(y, _)| *y)
                .fold(f64::INFINITY, f64::min);
            assert!(
                at[0] < first_caption,
                "{}: `{label}` at y {}",
                f.name,
                at[0]
            );
        }
    }
}

#[test]
fn every_exploration_one_colour_and_stroke_in_every_family() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = sweep(dir.path());
    let mut seen: Vec<(String, (u8, u8, u8), Dash)> = Vec::new();
    let mut families_seen = std::collections::BTreeSet::new();
    for f in figures(&sweep, false).unwrap() {
        for (label, c, d) in panel::legend(&f) {
            if !["RL", "RLC", "RLC-Policy"].contains(&label.as_str()) {
                continue;
            }
            families_seen.insert(f.name.split('_').next().unwrap().to_string());
            let c = (c.0, c.1, c.2);
            match seen.iter().find(|(l, _, _)| *l == label) {
                Some((_, c0, d0)) => assert_eq!((*c0, *d0), (c, d), "{label} in {}", f.name),
                None => {
                    assert!(
                        seen.iter().all(|(_, c0, d0)| *c0 != c && *d0 != d),
                        "{label} shares a colour or stroke"
                    );
                    seen.push((label, c, d));
                }
            }
        }
    }
    assert_eq!(seen.len(), 3);
    assert!(families_seen.len() >= 3, "{families_seen:?}");
}

#[test]
fn one_y_range_per_metric_across_rows_and_natural_ranges_unless_zoomed() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = sweep(dir.path());
    for zoom in [false, true] {
        for f in figures(&sweep, zoom).unwrap() {
            let r = panel::y_ranges(&f);
            for (i, p) in f.panels.iter().enumerate() {
                for (j, q) in f.panels.iter().enumerate() {
                    if p.y_label == q.y_label {
                        assert_eq!(r[i], r[j], "{}: {} vs {}", f.name, p.title, q.title);
                    }
                }
                // Every point of the panel is inside its range.
                for s in &p.series {
                    for e in &s.points {
                        for v in [e.mean, e.ci_low, e.ci_high].into_iter().flatten() {
                            assert!(v >= r[i].0 && v <= r[i].1, "{}: {v} outside", p.title);
                        }
                    }
                }
                let bounded = ["Precision", "Recall", "Accuracy", "Hamming", "Belief"]
                    .iter()
                    .any(|m| p.y_label.starts_with(m));
                if bounded && !zoom {
                    assert!(r[i].0 <= 0.0 && r[i].1 >= 1.0, "{}: {:?}", p.title, r[i]);
                }
            }
        }
    }
    // Zoomed, the synthetic accuracy (near its learning curve, not 0 to 1)
    // gets a narrower axis.
    let zoomed = figures(&sweep, true).unwrap();
    let acc = zoomed
        .iter()
        .find(|f| f.name.starts_with("accuracy_hamming"))
        .unwrap();
    let r = panel::y_ranges(acc)[0];
    assert!(r.1 - r.0 < 1.0, "zoomed accuracy axis {r:?}");
}

#[test]
fn every_family_has_the_same_x_axis() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = sweep(dir.path());
    for f in figures(&sweep, false).unwrap() {
        for p in &f.panels {
            assert_eq!(p.x_label, families::x_label(&sweep), "{}", f.name);
        }
    }
}

fn est(m: f64, h: f64) -> Estimate {
    Estimate {
        n: 5,
        mean: Some(m),
        ci_low: Some(m - h),
        ci_high: Some(m + h),
    }
}

fn one_panel(half_width: f64) -> Figure {
    Figure {
        name: "t".into(),
        title: "t".into(),
        cols: 1,
        panels: vec![Panel {
            title: "(a) t".into(),
            x_label: "Episode".into(),
            y_label: "Accuracy".into(),
            y_range: Some((0.0, 1.0)),
            series: vec![Series {
                label: "RL".into(),
                color: plotters::style::RGBColor(0, 0, 0),
                dash: Dash::Solid,
                x: vec![0.0, 1.0, 2.0],
                points: vec![est(0.5, half_width); 3],
                note: None,
            }],
        }],
    }
}

#[test]
fn bands_thinner_than_the_line_are_noted() {
    let thin = one_panel(0.0005);
    assert_eq!(panel::narrow_bands(&thin), vec![0]);
    assert!(panel::render_svg(&thin)
        .unwrap()
        .contains("narrower than the line"));
    let wide = one_panel(0.1);
    assert!(panel::narrow_bands(&wide).is_empty());
    assert!(!panel::render_svg(&wide)
        .unwrap()
        .contains("narrower than the line"));
}

#[test]
fn text_is_at_least_7_pt_at_a_papers_text_width() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = sweep(dir.path());
    for f in figures(&sweep, false).unwrap() {
        let svg = panel::render_svg(&f).unwrap();
        let width: f64 = svg
            .split("width=\"")
            .nth(1)
            .and_then(|v| v.split('"').next())
            .unwrap()
            .parse()
            .unwrap();
        let smallest = svg
            .split("font-size=\"")
            .skip(1)
            .filter_map(|v| v.split('"').next()?.parse::<f64>().ok())
            .fold(f64::INFINITY, f64::min);
        assert!(smallest.is_finite(), "{}: no text", f.name);
        // Scaled to 6.5 in = 468 pt.
        let pt = smallest * 468.0 / width;
        assert!(
            pt >= 7.0,
            "{}: {smallest} px of {width} px = {pt:.1} pt",
            f.name
        );
    }
}

#[test]
fn pdf_figures_are_vector_with_the_font_embedded() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = sweep(dir.path());
    let out = dir.path().join("figs");
    let files = plot_all(&sweep, &out, &[ImageFormat::Pdf], false).unwrap();
    assert_eq!(files.len(), 3 * 6 + 1);
    let pdf = std::fs::read(out.join("return_steps_policy.pdf")).unwrap();
    assert!(pdf.starts_with(b"%PDF-"), "a PDF");
    let text = String::from_utf8_lossy(&pdf);
    assert!(text.contains("/FontFile2"), "the TrueType font is embedded");
    assert!(text.contains("DejaVu"), "the font is DejaVu Sans");
    assert!(!text.contains("/Subtype /Image"), "no raster image");
}
