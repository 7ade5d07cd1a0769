//! The low-prior belief figures (thesis §5.2.5, Figs. 5.20 and 5.21):
//! EST-Policy, RLC-Policy, initial policy `random`; one row per true
//! capability combination, the left panel over the first 50 episodes, the
//! right one over episodes 50–800, one line per capability's belief (mean
//! over trials per episode, 95 % t interval, clipped to [0, 1] by the
//! reports' one rule, [`bounded`]: a belief is a probability).
//!
//! Unlike the other families these read the per-episode `belief` dataset
//! (the first 800 episodes of each trial, through the store's reader
//! [`ResultsFile`](crate::store::ResultsFile)), not the interval means.
//! Drawn for every sweep that has such configurations (file
//! `beliefs_early_<estimator>_<init>`), so a high-prior sweep can be set
//! beside a low-prior one.

use super::families::capability_look;
use super::panel::{Figure, Panel, Series};
use crate::report::table::bounded;
use crate::report::Sweep;
use crate::stats::{mean_ci, LEVEL};
use crate::ReportError;

/// The two ranges of episodes, as in the thesis (first 50, then 50–800).
const RANGES: [(usize, usize); 2] = [(0, 50), (50, 800)];

/// The figure for EST-Policy / RLC-Policy / init `random`, if the sweep has
/// those configurations.
pub fn figures(sweep: &Sweep) -> Result<Vec<Figure>, ReportError> {
    let (est, init, ex) = ("policy", "random", "rlc_policy");
    let file = crate::store::ResultsFile::open(&sweep.path)?;
    let n_caps = sweep.capabilities.len();
    let trials = file.header().trials;
    // Only the episodes the panels show are read.
    let episodes = RANGES[RANGES.len() - 1].1.min(file.header().episodes);
    let mut panels = Vec::new();
    for cfg in sweep.configs.iter().filter(|c| {
        c.meta.factor("estimator") == est
            && c.meta.factor("init_policy") == init
            && c.meta.factor("exploration") == ex
    }) {
        let beliefs = file.series_block(cfg.meta.id, "belief", 0..trials, 0..episodes)?;
        let done: Vec<usize> = (0..cfg.trials()).filter(|&t| cfg.done[t]).collect();
        let truth: Vec<String> = sweep
            .capabilities
            .iter()
            .zip(cfg.meta.caps_bits().chars())
            .map(|(c, b)| format!("{c}={b}"))
            .collect();
        for (lo, hi) in RANGES {
            let hi = hi.min(episodes);
            let series = sweep
                .capabilities
                .iter()
                .enumerate()
                .map(|(c, name)| {
                    let metric = format!("belief_{name}");
                    Series {
                        label: format!("P({name} = 1)"),
                        color: capability_look(c).0,
                        dash: capability_look(c).1,
                        note: None,
                        x: (lo..hi).map(|e| (e + 1) as f64).collect(),
                        points: (lo..hi)
                            .map(|e| {
                                let xs: Vec<f64> = done
                                    .iter()
                                    .map(|&t| beliefs[(t * episodes + e) * n_caps + c] as f64)
                                    .collect();
                                bounded(&metric, mean_ci(&xs, LEVEL)).0
                            })
                            .collect(),
                    }
                })
                .collect();
            let i = panels.len();
            panels.push(Panel {
                title: format!(
                    "({}) true {{{}}}, episodes {}–{hi}",
                    (b'a' + (i % 26) as u8) as char,
                    truth.join(", "),
                    lo + 1
                ),
                // Per episode, whatever the algorithm (not per interval).
                x_label: "Episode".into(),
                y_label: "Belief".into(),
                y_range: Some((-0.02, 1.02)),
                series,
            });
        }
    }
    if panels.is_empty() {
        return Ok(Vec::new());
    }
    Ok(vec![Figure {
        name: format!("beliefs_early_{est}_{init}"),
        title: format!(
            "Early beliefs — {}, EST-Policy, RLC-Policy, π*(a|s, random)",
            sweep.grid()
        ),
        cols: 2,
        panels,
    }])
}
