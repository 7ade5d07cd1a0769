//! The four figure families of the thesis, one file per figure:
//!
//! * `precision_recall_<estimator>` (Figs. 5.4–5.6): rows = initial
//!   policies, columns = Precision, Recall; lines RLC vs RLC-Policy;
//! * `accuracy_hamming_<estimator>` (5.7–5.9): likewise;
//! * `beliefs_<estimator>_<init>` (5.10–5.15): RLC-Policy, one panel per
//!   true capability combination, one line per capability's belief;
//! * `return_steps_<estimator>` (5.16–5.19): rows = initial policies,
//!   columns = Return, Steps; lines RL / RLC / RLC-Policy.
//!
//! Each curve averages over the factors the figure does not name (as the
//! thesis does, e.g. over the four true combinations): per trial across
//! configurations, then mean and 95 % t interval across trials.

use super::panel::{Dash, Figure, Panel, Series};
use crate::report::factor::pretty;
use crate::report::table::{unit_curve, Unit};
use crate::report::Sweep;
use plotters::style::RGBColor;

const BLACK: RGBColor = RGBColor(0, 0, 0);
const RED: RGBColor = RGBColor(210, 30, 30);
const BLUE: RGBColor = RGBColor(30, 80, 210);
const GREEN: RGBColor = RGBColor(20, 140, 60);
const ORANGE: RGBColor = RGBColor(230, 130, 0);
const PALETTE: [RGBColor; 5] = [BLACK, RED, BLUE, GREEN, ORANGE];

/// Distinct values of `factor`, in order of first appearance.
fn values(sweep: &Sweep, factor: &str) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for c in &sweep.configs {
        let x = c.meta.factor(factor);
        if !v.contains(&x) {
            v.push(x);
        }
    }
    v
}

/// The configurations with the given factor values, as one unit.
fn select(sweep: &Sweep, fixed: &[(&str, &str)]) -> Option<Unit> {
    let configs: Vec<usize> = sweep
        .configs
        .iter()
        .enumerate()
        .filter(|(_, c)| fixed.iter().all(|(f, v)| c.meta.factor(f) == *v))
        .map(|(i, _)| i)
        .collect();
    if configs.is_empty() {
        return None;
    }
    Some(Unit {
        key: String::new(),
        label: String::new(),
        group: Vec::new(),
        values: Vec::new(),
        trials: configs
            .iter()
            .map(|&i| sweep.configs[i].trials())
            .max()
            .unwrap_or(0),
        complete: configs.iter().all(|&i| sweep.configs[i].is_complete()),
        configs,
    })
}

/// The x of the file's interval points: the interval's middle episode, or
/// for a DQN file (intervals of steps, docs/dqn.md) its middle step.
fn xs(sweep: &Sweep, unit: &Unit) -> Vec<f64> {
    let k = sweep.intervals;
    if is_dqn(sweep) {
        let t = sweep.header.episodes as f64;
        return (0..k).map(|i| (i as f64 + 0.5) * t / k as f64).collect();
    }
    let e = unit
        .configs
        .iter()
        .flat_map(|&c| {
            let cfg = &sweep.configs[c];
            cfg.episodes
                .iter()
                .zip(&cfg.done)
                .filter(|(_, d)| **d)
                .map(|(e, _)| *e)
        })
        .max()
        .unwrap_or(sweep.intervals) as f64;
    (0..k).map(|i| (i as f64 + 0.5) * e / k as f64).collect()
}

/// A line's look: colour and stroke.
type Look = (RGBColor, Dash);

fn series(sweep: &Sweep, unit: &Unit, metric: &str, label: String, look: Look) -> Series {
    let points = unit_curve(sweep, unit, metric);
    // n over the points that have a value: an interval without one (no
    // episode in it, E < K or a DQN interval) is a gap in the line, not a
    // missing trial; "n=0/3" for a complete unit said trials were missing.
    let min_n = points
        .iter()
        .filter(|p| p.mean.is_some())
        .map(|p| p.n)
        .min()
        .unwrap_or(0);
    let note = (min_n < unit.trials || !unit.complete)
        .then(|| format!("{label} n={min_n}/{}", unit.trials));
    Series {
        label,
        color: look.0,
        dash: look.1,
        x: xs(sweep, unit),
        points,
        note,
    }
}

fn letter(i: usize) -> char {
    (b'a' + (i % 26) as u8) as char
}

fn title_of(metric: &str) -> &str {
    match metric {
        "precision" => "Precision",
        "recall" => "Recall",
        "accuracy" => "Accuracy",
        "hamming" => "Hamming loss",
        "return" => "Return",
        "steps" => "Steps",
        m => m,
    }
}

fn interrupted(sweep: &Sweep, fixed: &[(&str, &str)]) -> &'static str {
    match select(sweep, fixed) {
        Some(u) if !u.complete => " [interrupted: n in captions]",
        _ => "",
    }
}

/// The y range of metric `m`: its natural range for a bounded metric
/// (unless `zoom`), else from the data.
fn y_range(m: &str, zoom: bool) -> Option<(f64, f64)> {
    if zoom {
        return None;
    }
    crate::report::table::bounds(m).map(|(lo, hi)| (lo - 0.02, hi + 0.02))
}

/// Rows = initial policies, columns = `metrics`, lines = `explorations`.
fn by_init_figure(
    sweep: &Sweep,
    est: &str,
    name: &str,
    metrics: [&str; 2],
    explorations: &[(String, Look)],
    zoom: bool,
) -> Option<Figure> {
    let (task, alg) = (
        values(sweep, "task").join("+"),
        values(sweep, "algorithm").join("+"),
    );
    let mut panels = Vec::new();
    for init in values(sweep, "init_policy") {
        for m in metrics {
            let lines: Vec<Series> = explorations
                .iter()
                .filter_map(|(ex, look)| {
                    let u = select(
                        sweep,
                        &[
                            ("estimator", est),
                            ("init_policy", &init),
                            ("exploration", ex),
                        ],
                    )?;
                    Some(series(sweep, &u, m, pretty("exploration", ex), *look))
                })
                .collect();
            if lines.is_empty() {
                continue;
            }
            let i = panels.len();
            panels.push(Panel {
                title: format!(
                    "({}) {} — initial {}",
                    letter(i),
                    title_of(m),
                    pretty("init_policy", &init)
                ),
                x_label: x_label(sweep).into(),
                y_label: if m == "steps" {
                    "Steps per episode".into()
                } else {
                    title_of(m).into()
                },
                // A bounded metric on its natural range [0, 1].
                y_range: y_range(m, zoom),
                series: lines,
            });
        }
    }
    if panels.is_empty() {
        return None;
    }
    Some(Figure {
        name: format!("{name}_{est}"),
        title: format!(
            "{} and {} — {task} ({alg}), {}{}",
            title_of(metrics[0]),
            title_of(metrics[1]),
            pretty("estimator", est),
            interrupted(sweep, &[("estimator", est)])
        ),
        cols: 2,
        panels,
    })
}

fn beliefs_figure(sweep: &Sweep, est: &str, init: &str, zoom: bool) -> Option<Figure> {
    let expls = values(sweep, "exploration");
    let ex = if expls.iter().any(|e| e == "rlc_policy") {
        "rlc_policy".to_owned()
    } else {
        expls.first()?.clone()
    };
    let fixed = [
        ("estimator", est),
        ("init_policy", init),
        ("exploration", ex.as_str()),
    ];
    let mut panels = Vec::new();
    for caps in values(sweep, "true_capabilities") {
        let Some(u) = select(
            sweep,
            &[fixed[0], fixed[1], fixed[2], ("true_capabilities", &caps)],
        ) else {
            continue;
        };
        let lines: Vec<Series> = sweep
            .capabilities
            .iter()
            .enumerate()
            .map(|(j, c)| {
                series(
                    sweep,
                    &u,
                    &format!("belief_{c}"),
                    format!("P({c} = 1)"),
                    capability_look(j),
                )
            })
            .collect();
        let truth: Vec<String> = sweep
            .capabilities
            .iter()
            .zip(caps.chars())
            .map(|(c, b)| format!("{c}={b}"))
            .collect();
        let i = panels.len();
        panels.push(Panel {
            title: format!("({}) true {{{}}}", letter(i), truth.join(", ")),
            x_label: x_label(sweep).into(),
            y_label: "Belief".into(),
            y_range: (!zoom).then_some((-0.02, 1.02)),
            series: lines,
        });
    }
    if panels.is_empty() {
        return None;
    }
    let (task, alg) = (
        values(sweep, "task").join("+"),
        values(sweep, "algorithm").join("+"),
    );
    Some(Figure {
        name: format!("beliefs_{est}_{init}"),
        title: format!(
            "Beliefs — {task} ({alg}), {}, {}, {}{}",
            pretty("estimator", est),
            pretty("exploration", &ex),
            pretty("init_policy", init),
            interrupted(sweep, &fixed)
        ),
        cols: 2,
        panels,
    })
}

/// The x-axis of every family: episodes (a point per learning interval,
/// at the interval's middle episode), or steps for a DQN file, whose
/// intervals are formed by steps (its root `episodes` is the step budget).
pub fn x_label(sweep: &Sweep) -> &'static str {
    if is_dqn(sweep) {
        "Step"
    } else {
        "Episode"
    }
}

/// Whether the file's configurations are all DQN ones (a file mixing
/// algorithms, which no grid writes, keeps episodes).
fn is_dqn(sweep: &Sweep) -> bool {
    !sweep.header.configs.is_empty()
        && sweep
            .header
            .configs
            .iter()
            .all(|c| c.algorithm == crate::report::bins::DQN)
}

/// The look of capability `j`'s belief line.
pub fn capability_look(j: usize) -> Look {
    const DASHES: [Dash; 3] = [Dash::Solid, Dash::Dashed, Dash::Dotted];
    (PALETTE[j % PALETTE.len()], DASHES[j % DASHES.len()])
}

/// Every figure of the sweep; bounded metrics on their natural range
/// unless `zoom`.
pub fn all(sweep: &Sweep, zoom: bool) -> Vec<Figure> {
    let expls = values(sweep, "exploration");
    // One colour and stroke per exploration in every family (RL black
    // solid, RLC blue dashed, RLC-Policy red dotted; others from the rest
    // of the palette).
    let look_of = |e: &str| -> Look {
        match e {
            "rl" => (BLACK, Dash::Solid),
            "rlc" => (BLUE, Dash::Dashed),
            "rlc_policy" => (RED, Dash::Dotted),
            _ => {
                let i = expls.iter().position(|x| x == e).unwrap_or(0);
                (PALETTE[3 + i % 2], Dash::Solid)
            }
        }
    };
    let mut est_lines: Vec<(String, Look)> = ["rlc", "rlc_policy"]
        .iter()
        .filter(|e| expls.iter().any(|x| x == *e))
        .map(|e| (e.to_string(), look_of(e)))
        .collect();
    if est_lines.is_empty() {
        est_lines = expls.iter().map(|e| (e.clone(), look_of(e))).collect();
    }
    let rl_lines: Vec<(String, Look)> = expls.iter().map(|e| (e.clone(), look_of(e))).collect();
    let mut figs = Vec::new();
    for est in values(sweep, "estimator") {
        figs.extend(by_init_figure(
            sweep,
            &est,
            "precision_recall",
            ["precision", "recall"],
            &est_lines,
            zoom,
        ));
        figs.extend(by_init_figure(
            sweep,
            &est,
            "accuracy_hamming",
            ["accuracy", "hamming"],
            &est_lines,
            zoom,
        ));
        for init in values(sweep, "init_policy") {
            figs.extend(beliefs_figure(sweep, &est, &init, zoom));
        }
        figs.extend(by_init_figure(
            sweep,
            &est,
            "return_steps",
            ["return", "steps"],
            &rl_lines,
            zoom,
        ));
    }
    figs
}

#[cfg(test)]
mod tests {
    use crate::report::synth::{self, SynthSpec};

    /// Every series of one exploration has the same colour in every figure
    /// of every family, and two explorations never share one.
    #[test]
    fn one_colour_per_exploration_across_families() {
        let dir = std::env::temp_dir().join(format!("results-colours-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("s.h5");
        synth::write(&p, &SynthSpec::navigation(2, 40)).unwrap();
        let sweep = crate::report::load(&p).unwrap();
        let mut seen: Vec<(String, (u8, u8, u8))> = Vec::new();
        let mut families = std::collections::BTreeSet::new();
        for f in super::all(&sweep, false) {
            for panel in &f.panels {
                for s in &panel.series {
                    let name = s.label.split(" (n=").next().unwrap().to_string();
                    if !["RL", "RLC", "RLC-Policy"].contains(&name.as_str()) {
                        continue;
                    }
                    families.insert(f.name.split('_').next().unwrap().to_string());
                    let c = (s.color.0, s.color.1, s.color.2);
                    match seen.iter().find(|(n, _)| *n == name) {
                        Some((_, c0)) => assert_eq!(*c0, c, "{name} in {}", f.name),
                        None => {
                            assert!(
                                seen.iter().all(|(_, c0)| *c0 != c),
                                "{name} reuses a colour"
                            );
                            seen.push((name, c));
                        }
                    }
                }
            }
        }
        assert_eq!(seen.len(), 3);
        // Bounded metrics on their natural range, in every family.
        for f in super::all(&sweep, false) {
            for panel in &f.panels {
                if ["Precision", "Recall", "Accuracy"]
                    .iter()
                    .any(|m| panel.y_label.contains(m))
                {
                    let (lo, hi) = panel.y_range.expect("a fixed range");
                    assert!(lo <= 0.0 && hi >= 1.0, "{}: {lo}..{hi}", panel.title);
                }
            }
        }
        assert!(families.len() >= 3, "{families:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
