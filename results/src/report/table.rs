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
                    out.push(Unit {
                        label: key.clone(),
                        group: factors
                            .iter()
                            .map(|f| (f.clone(), c.meta.factor(f)))
                            .collect(),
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

/// An interval of the learning progress, or the final one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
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
    /// n, mean, interval.
    pub est: Estimate,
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

/// A unit's curve: the estimate at each of the file's intervals.
pub fn unit_curve(sweep: &Sweep, unit: &Unit, metric: &str) -> Vec<Estimate> {
    (0..sweep.intervals)
        .map(|i| mean_ci(&unit_values(sweep, unit, metric, i), LEVEL))
        .collect()
}

/// Every row: units × metrics × (the file's intervals + final).
pub fn mean_rows(sweep: &Sweep, units: &[Unit]) -> Vec<Row> {
    let metrics = sweep.metric_names();
    let mut rows = Vec::new();
    for u in units {
        for m in &metrics {
            let curve = unit_curve(sweep, u, m);
            for interval in Interval::all(sweep.intervals) {
                rows.push(Row {
                    config: u.key.clone(),
                    metric: m.clone(),
                    interval,
                    configs: u.configs.len(),
                    trials: u.trials,
                    complete: u.complete,
                    est: curve[interval.index(sweep.intervals)],
                });
            }
        }
    }
    rows
}
