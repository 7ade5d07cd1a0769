//! The report's units (configurations or groups of them) and its rows:
//! per unit, metric and interval, n, the mean and its 95 % t interval.

use super::load::Sweep;
use crate::stats::{mean_ci, per_trial_group_means, Estimate, LEVEL};
use std::fmt;

/// What a row is about: one configuration, or a group of them.
#[derive(Clone, Debug)]
pub struct Unit {
    /// `0007` for a configuration; `estimator=policy,init_policy=11` for a
    /// group.
    pub key: String,
    /// A longer description (a configuration's factors, or the group's).
    pub label: String,
    /// The factors and values of a group (empty for a configuration).
    pub group: Vec<(String, String)>,
    /// Every factor whose value is one across the unit's configurations:
    /// all of them for a configuration, the group's for a group.
    pub values: Vec<(String, String)>,
    /// Indices into `Sweep::configs`.
    pub configs: Vec<usize>,
    /// Trials per configuration (the largest, where they differ).
    pub trials: usize,
    /// Every trial of every configuration is done.
    pub complete: bool,
}

/// The units of a report: one per configuration (`by` = `None`), or one
/// per distinct value of the `by` factors, in order of first appearance.
pub fn units(sweep: &Sweep, by: Option<&[String]>) -> Vec<Unit> {
    let mut out: Vec<Unit> = Vec::new();
    for (i, c) in sweep.configs.iter().enumerate() {
        match by {
            None => out.push(Unit {
                key: c.key(),
                label: c.meta.describe(),
                group: Vec::new(),
                values: c
                    .meta
                    .factor_names()
                    .into_iter()
                    .map(|f| {
                        let v = c.meta.factor(&f);
                        (f, v)
                    })
                    .collect(),
                configs: vec![i],
                trials: c.trials(),
                complete: c.is_complete(),
            }),
            Some(factors) => {
                let key = c.meta.key(factors);
                if let Some(u) = out.iter_mut().find(|u| u.key == key) {
                    u.configs.push(i);
                    u.trials = u.trials.max(c.trials());
                    u.complete &= c.is_complete();
                } else {
                    let group: Vec<(String, String)> = factors
                        .iter()
                        .map(|f| (f.clone(), c.meta.factor(f)))
                        .collect();
                    out.push(Unit {
                        label: key.clone(),
                        values: group.clone(),
                        group,
                        key,
                        configs: vec![i],
                        trials: c.trials(),
                        complete: c.is_complete(),
                    });
                }
            }
        }
    }
    out
}

impl Unit {
    /// The unit's value of factor `f`, where it has one.
    pub fn factor(&self, f: &str) -> Option<String> {
        self.values
            .iter()
            .find(|(k, _)| k == f)
            .map(|(_, v)| v.clone())
    }
}

/// An interval of the learning progress, or the final one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Interval {
    /// Interval `0..intervals`.
    At(usize),
    /// The last interval (the same numbers as `At(intervals - 1)`).
    Final,
}

impl Interval {
    /// The `intervals` intervals of a file, then `Final`.
    pub fn all(intervals: usize) -> impl Iterator<Item = Interval> {
        (0..intervals)
            .map(Interval::At)
            .chain(std::iter::once(Interval::Final))
    }
    /// The interval's index in the data of a file with `intervals`.
    pub fn index(self, intervals: usize) -> usize {
        match self {
            Interval::At(i) => i,
            Interval::Final => intervals - 1,
        }
    }
    /// JSON form: the number, or `"final"`.
    pub fn to_json(self) -> serde_json::Value {
        match self {
            Interval::At(i) => serde_json::Value::from(i),
            Interval::Final => serde_json::Value::from("final"),
        }
    }
}

impl fmt::Display for Interval {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Interval::At(i) => write!(f, "{i}"),
            Interval::Final => write!(f, "final"),
        }
    }
}

/// One row of the mean table.
#[derive(Clone, Debug)]
pub struct Row {
    /// The unit's key.
    pub config: String,
    /// The metric's name.
    pub metric: String,
    /// The interval.
    pub interval: Interval,
    /// Configurations in the unit.
    pub configs: usize,
    /// Trials per configuration.
    pub trials: usize,
    /// The unit has every trial done.
    pub complete: bool,
    /// n, mean, interval (clipped to the metric's bounds).
    pub est: Estimate,
    /// The t interval reached past the metric's bounds and was clipped.
    pub clipped: bool,
}

/// A unit's per-trial values of `metric` in interval `i` (group arithmetic
/// applied: per trial, the mean over the unit's configurations).
pub fn unit_values(sweep: &Sweep, unit: &Unit, metric: &str, i: usize) -> Vec<f64> {
    let cols: Vec<Vec<f64>> = unit
        .configs
        .iter()
        .filter_map(|&c| sweep.configs[c].metric(metric).map(|m| m.column(i)))
        .collect();
    if cols.len() != unit.configs.len() {
        return Vec::new();
    }
    let refs: Vec<&[f64]> = cols.iter().map(Vec::as_slice).collect();
    per_trial_group_means(&refs)
}

/// The range a metric's values lie in by definition: `[0, 1]` for the
/// label metrics (thesis Eqs. 5.1–5.4) and the beliefs (probabilities);
/// `None` for return and steps.
pub fn bounds(metric: &str) -> Option<(f64, f64)> {
    let bounded = super::load::LABEL_METRICS.contains(&metric) || metric.starts_with("belief_");
    bounded.then_some((0.0, 1.0))
}

/// The thesis's t interval, clipped to the metric's [`bounds`]: the mean is
/// untouched, an end outside the bounds is set to the bound. Returns the
/// estimate and whether an end was clipped (`docs/reports.md`).
pub fn bounded(metric: &str, e: Estimate) -> (Estimate, bool) {
    let Some((lo, hi)) = bounds(metric) else {
        return (e, false);
    };
    let clip = |v: Option<f64>| v.map(|x| x.clamp(lo, hi));
    let out = Estimate {
        ci_low: clip(e.ci_low),
        ci_high: clip(e.ci_high),
        ..e
    };
    let clipped = out.ci_low != e.ci_low || out.ci_high != e.ci_high;
    (out, clipped)
}

/// A unit's curve: at each of the file's intervals, the estimate (interval
/// clipped to the metric's bounds) and whether it was clipped.
pub fn unit_curve_marked(sweep: &Sweep, unit: &Unit, metric: &str) -> Vec<(Estimate, bool)> {
    (0..sweep.intervals)
        .map(|i| bounded(metric, mean_ci(&unit_values(sweep, unit, metric, i), LEVEL)))
        .collect()
}

/// A unit's curve: the estimate at each of the file's intervals, its
/// interval clipped to the metric's bounds.
pub fn unit_curve(sweep: &Sweep, unit: &Unit, metric: &str) -> Vec<Estimate> {
    unit_curve_marked(sweep, unit, metric)
        .into_iter()
        .map(|(e, _)| e)
        .collect()
}

/// Every row: units × metrics × (the file's intervals + final).
pub fn mean_rows(sweep: &Sweep, units: &[Unit]) -> Vec<Row> {
    let metrics = sweep.metric_names();
    let mut rows = Vec::new();
    for u in units {
        for m in &metrics {
            let curve = unit_curve_marked(sweep, u, m);
            for interval in Interval::all(sweep.intervals) {
                rows.push(Row {
                    config: u.key.clone(),
                    metric: m.clone(),
                    interval,
                    configs: u.configs.len(),
                    trials: u.trials,
                    complete: u.complete,
                    est: curve[interval.index(sweep.intervals)].0,
                    clipped: curve[interval.index(sweep.intervals)].1,
                });
            }
        }
    }
    rows
}
