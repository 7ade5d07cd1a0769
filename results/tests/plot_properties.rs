//! Properties of the figures a reviewer checks (docs/reports.md), each a
//! test that fails when the property is lost: one legend per figure,
//! above the data; one colour and stroke per exploration in every family;
//! one y range per metric across a figure's rows; natural ranges unless
//! `--zoom`; one x-axis name; a note where bands are thinner than the
//! line; text readable at a paper's text width; PDF output with the font
//! embedded.

use capfarm_results::plot::draw;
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
        let svg = draw::render_svg(&f).unwrap();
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
    assert!(draw::render_svg(&thin)
        .unwrap()
        .contains("narrower than the line"));
    let wide = one_panel(0.1);
    assert!(panel::narrow_bands(&wide).is_empty());
    assert!(panel::undefined_bands(&wide).is_empty());
    assert!(panel::notes(&wide).is_empty());
    assert!(!draw::render_svg(&wide)
        .unwrap()
        .contains("narrower than the line"));
}

#[test]
fn text_is_at_least_7_pt_at_a_papers_text_width() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = sweep(dir.path());
    for f in figures(&sweep, false).unwrap() {
        let svg = draw::render_svg(&f).unwrap();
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

/// Every `<tag …/>` element of an SVG: its attribute text.
fn elements<'a>(svg: &'a str, tag: &str) -> Vec<&'a str> {
    svg.split(&format!("<{tag} "))
        .skip(1)
        .map(|e| e.split("/>").next().unwrap())
        .collect()
}

fn attr<'a>(el: &'a str, name: &str) -> Option<&'a str> {
    el.split(&format!(" {name}=\""))
        .nth(1)
        .or_else(|| el.strip_prefix(&format!("{name}=\"")))
        .and_then(|v| v.split('"').next())
}

fn vertices(el: &str) -> Vec<(f64, f64)> {
    attr(el, "points")
        .unwrap()
        .split_whitespace()
        .map(|p| {
            let (x, y) = p.split_once(',').unwrap();
            (x.parse().unwrap(), y.parse().unwrap())
        })
        .collect()
}

fn hex((r, g, b): (u8, u8, u8)) -> String {
    format!("#{r:02X}{g:02X}{b:02X}")
}

/// The curve's strokes (polylines of its colour, 2 px: the legend's
/// sample is 3 px), bands (polygons of its colour) and markers (circles).
struct Drawn {
    lines: Vec<Vec<(f64, f64)>>,
    bands: Vec<Vec<(f64, f64)>>,
    markers: Vec<(f64, f64)>,
    bars: Vec<Vec<(f64, f64)>>,
}

fn drawn(svg: &str, color: (u8, u8, u8)) -> Drawn {
    let c = hex(color);
    let of = |e: &&str| [attr(e, "stroke"), attr(e, "fill")].contains(&Some(c.as_str()));
    let polylines: Vec<&str> = elements(svg, "polyline").into_iter().filter(of).collect();
    Drawn {
        lines: polylines
            .iter()
            .filter(|e| attr(e, "stroke-width") == Some("2"))
            .map(|e| vertices(e))
            .collect(),
        bars: polylines
            .iter()
            .filter(|e| attr(e, "stroke-width") == Some("3") && attr(e, "opacity") != Some("1"))
            .map(|e| vertices(e))
            .collect(),
        bands: elements(svg, "polygon")
            .into_iter()
            .filter(of)
            .map(vertices)
            .collect(),
        markers: elements(svg, "circle")
            .into_iter()
            .filter(of)
            .map(|e| {
                let v = |n| attr(e, n).unwrap().parse::<f64>().unwrap();
                (v("cx"), v("cy"))
            })
            .collect(),
    }
}

/// Whether a segment or polygon of `d` reaches across pixel column `px`
/// (with a pixel's tolerance at each end).
fn spans(d: &Drawn, px: f64) -> bool {
    let across = |a: f64, b: f64| a.min(b) < px - 1.0 && a.max(b) > px + 1.0;
    d.lines
        .iter()
        .any(|l| l.windows(2).any(|w| across(w[0].0, w[1].0)))
        || d.bands.iter().any(|b| {
            let (lo, hi) = b
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
                    (l.min(p.0), h.max(p.0))
                });
            across(lo, hi)
        })
}

/// A curve with undefined intervals is drawn in pieces: a line and a band
/// only between consecutive defined points, an isolated point as a marker
/// (and its interval as an error bar), nothing across a gap
/// (docs/reports.md, "Figures"). Before, the line and the band joined the
/// neighbours of a gap straight across it (one polyline of 9 points, one
/// polygon of 14 vertices, no marker).
#[test]
fn curves_are_split_at_undefined_intervals() {
    // 0–3 defined; 4 none (n = 0); 5, 6 defined; 7 a mean without an
    // interval (n = 1); 8 none; 9 defined, alone.
    let none = Estimate::default();
    let one = Estimate {
        n: 1,
        mean: Some(0.6),
        ci_low: None,
        ci_high: None,
    };
    let points: Vec<Estimate> = (0..10)
        .map(|i| match i {
            4 | 8 => none,
            7 => one,
            _ => est(0.2 + 0.05 * i as f64, 0.05),
        })
        .collect();
    let color = (200, 0, 100);
    for dash in [Dash::Solid, Dash::Dashed, Dash::Dotted] {
        let mut fig = one_panel(0.1);
        fig.panels[0].series = vec![Series {
            label: "RLC".into(),
            color: plotters::style::RGBColor(color.0, color.1, color.2),
            dash,
            x: (0..10).map(f64::from).collect(),
            points: points.clone(),
            note: None,
        }];
        let svg = draw::render_svg(&fig).unwrap();
        // x = 7 has a mean and no interval (n = 1): the figure says so,
        // as no band there is not a narrow band.
        assert_eq!(panel::undefined_bands(&fig), vec![0]);
        assert!(svg.contains("No 95 % CI band where n = 1 (undefined) in panels (a)."));
        let d = drawn(&svg, color);
        assert!(!d.lines.is_empty() && !d.bands.is_empty(), "{dash:?}");
        // The pixel column of data x, from the first band's corners (x 0
        // and 3).
        let xs: Vec<f64> = d.bands[0].iter().map(|p| p.0).collect();
        let (p0, p3) = (
            xs.iter().copied().fold(f64::INFINITY, f64::min),
            xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        );
        let px = |x: f64| p0 + (p3 - p0) * x / 3.0;
        for gap in [4.0, 8.0] {
            assert!(!spans(&d, px(gap)), "{dash:?}: drawn across x = {gap}");
        }
        // Bands: 0–3 and 5–6; the lone interval of 9 as an error bar.
        assert_eq!(
            d.bands.iter().map(Vec::len).collect::<Vec<_>>(),
            vec![8, 4],
            "{dash:?}"
        );
        assert_eq!(d.bars.len(), 1, "{dash:?}");
        assert!((d.bars[0][0].0 - px(9.0)).abs() <= 1.0, "{dash:?}");
        // The lone mean of 9 as a marker.
        assert_eq!(d.markers.len(), 1, "{dash:?}");
        assert!((d.markers[0].0 - px(9.0)).abs() <= 1.0, "{dash:?}");
        if dash == Dash::Solid {
            // Lines: 0–3 and 5–7 (7 has a mean, no interval).
            assert_eq!(d.lines.iter().map(Vec::len).collect::<Vec<_>>(), vec![4, 3]);
        }
    }
}

/// The Return/Steps figure of a synthetic file written from `spec`.
fn return_steps_figure(h5: &std::path::Path, spec: &SynthSpec) -> Figure {
    write(h5, spec).unwrap();
    let sweep = load(h5).unwrap();
    figures(&sweep, false)
        .unwrap()
        .into_iter()
        .find(|f| f.name.starts_with("return_steps"))
        .unwrap()
}

/// On a real file whose trials have fewer episodes than intervals
/// (E = 15 < K = 20: intervals 0, 4, 8, 12, 16 hold no episode, docs/
/// reports.md), the Return curve has no value there and is drawn as five
/// separate pieces, none across an empty interval.
#[test]
fn a_file_with_fewer_episodes_than_intervals_draws_its_return_in_pieces() {
    let dir = tempfile::tempdir().unwrap();
    let h5 = dir.path().join("short.h5");
    let mut spec = SynthSpec::navigation(3, 15);
    spec.init_policies.truncate(1);
    spec.estimators.truncate(1);
    let fig = return_steps_figure(&h5, &spec);
    let panel = fig
        .panels
        .iter()
        .find(|p| p.y_label == "Return")
        .unwrap()
        .clone();
    let rl = panel
        .series
        .iter()
        .find(|s| s.label == "RL")
        .unwrap()
        .clone();
    let empty: Vec<usize> = (0..20).filter(|i| rl.points[*i].mean.is_none()).collect();
    assert_eq!(empty, vec![0, 4, 8, 12, 16]);
    // Every trial is done: no "n=…" in the caption (it said "RL n=0/3",
    // the n of the empty intervals, as if no trial were done).
    assert_eq!(rl.note, None);
    let one = Figure {
        panels: vec![Panel {
            series: vec![rl.clone()],
            ..panel
        }],
        cols: 1,
        ..fig
    };
    let color = (rl.color.0, rl.color.1, rl.color.2);
    let d = drawn(&draw::render_svg(&one).unwrap(), color);
    assert_eq!(d.lines.len(), 5, "{:?}", d.lines);
    assert_eq!(d.bands.len(), 5);
    assert!(d.lines.iter().all(|l| l.len() == 3));
    // Between two pieces there is a gap of one interval's width.
    let mut pieces: Vec<(f64, f64)> = d.lines.iter().map(|l| (l[0].0, l[l.len() - 1].0)).collect();
    pieces.sort_by(|a, b| a.0.total_cmp(&b.0));
    for w in pieces.windows(2) {
        assert!(w[1].0 > w[0].1 + 1.0, "{pieces:?}");
    }
    // With a trial of the unit's first configuration not done, the
    // caption counts the trials at the intervals with a value.
    spec.undone_in_first = 1;
    let fig = return_steps_figure(&h5, &spec);
    let notes: Vec<Option<String>> = fig.panels[0]
        .series
        .iter()
        .map(|s| s.note.clone())
        .collect();
    assert_eq!(notes, vec![Some("RL n=2/3".to_string()), None, None]);
}
