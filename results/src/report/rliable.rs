//! Beyond the thesis (rliable, Agarwal et al., NeurIPS 2021): for return
//! and accuracy in the final interval, the interquartile mean with a
//! stratified-bootstrap interval per unit, and the probability of
//! improvement of RLC-Policy over RL and over RLC per group.

use super::load::Sweep;
use super::table::Unit;
use crate::stats::bootstrap::{stratified_bootstrap, BootstrapCi};
use crate::stats::iqm::iqm_in_place;
use crate::stats::poi::probability_of_improvement;
use crate::stats::LEVEL;

/// The metrics the rliable statistics are reported for.
pub const RLIABLE_METRICS: [&str; 2] = ["return", "accuracy"];

/// The exploration whose improvement is measured, and its baselines.
pub const TARGET: &str = "rlc_policy";
/// The baselines RLC-Policy is compared with.
pub const BASELINES: [&str; 2] = ["rl", "rlc"];

/// One IQM or probability-of-improvement row.
#[derive(Clone, Debug)]
pub struct RliableRow {
    /// `"iqm"` or `"poi"`.
    pub statistic: &'static str,
    /// The unit's (IQM) or the comparison group's (POI) key.
    pub config: String,
    /// `return` or `accuracy`.
    pub metric: String,
    /// POI only: the baseline exploration (`rl`, `rlc`).
    pub versus: Option<String>,
    /// IQM: number of scores (runs × strata); POI: number of strata
    /// (configuration pairs).
    pub n: usize,
    /// Strata (configurations, or configuration pairs).
    pub strata: usize,
    /// Every trial of every configuration involved is done.
    pub complete: bool,
    /// The estimate and its interval (`None` where undefined).
    pub ci: Option<BootstrapCi>,
}

/// A stable per-row seed from the run's seed and the row's names (FNV-1a).
fn row_seed(seed: u64, parts: &[&str]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325 ^ seed;
    for p in parts {
        for b in p.bytes().chain(std::iter::once(0)) {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// Finite final-interval values of one configuration.
fn finals(sweep: &Sweep, c: usize, metric: &str) -> Vec<f64> {
    sweep.configs[c]
        .metric(metric)
        .map(|m| {
            m.column(sweep.intervals - 1)
                .into_iter()
                .filter(|v| v.is_finite())
                .collect()
        })
        .unwrap_or_default()
}

/// IQM of the pooled strata.
fn pooled_iqm(strata: &[Vec<f64>]) -> Option<f64> {
    let mut all: Vec<f64> = strata.iter().flatten().copied().collect();
    iqm_in_place(&mut all)
}

/// Per unit and metric: the IQM of all final-interval scores (each
/// configuration of the unit is a stratum, each done trial a run) and its
/// stratified-bootstrap interval.
pub fn iqm_rows(sweep: &Sweep, units: &[Unit], resamples: usize, seed: u64) -> Vec<RliableRow> {
    let mut rows = Vec::new();
    for u in units {
        for m in RLIABLE_METRICS {
            let strata: Vec<Vec<f64>> = u
                .configs
                .iter()
                .map(|&c| finals(sweep, c, m))
                .filter(|s| !s.is_empty())
                .collect();
            let n = strata.iter().map(Vec::len).sum();
            // Like a mean row, never over part of the unit's configurations
            // (a configuration without a done trial would drop a stratum).
            let ci = (strata.len() == u.configs.len())
                .then(|| {
                    stratified_bootstrap(
                        &strata,
                        resamples,
                        row_seed(seed, &["iqm", &u.key, m]),
                        LEVEL,
                        pooled_iqm,
                    )
                })
                .flatten();
            rows.push(RliableRow {
                statistic: "iqm",
                config: u.key.clone(),
                metric: m.to_owned(),
                versus: None,
                n,
                strata: strata.len(),
                complete: u.complete,
                ci,
            });
        }
    }
    rows
}

/// The factors that define a POI group: `by` without `exploration`, or
/// every factor of `sweep` but `exploration` when there is no `by`.
pub fn poi_factors(sweep: &Sweep, by: Option<&[String]>) -> Vec<String> {
    match by {
        Some(b) => b.iter().filter(|f| *f != "exploration").cloned().collect(),
        None => sweep
            .header
            .factors()
            .into_iter()
            .filter(|f| f != "exploration")
            .collect(),
    }
}

/// Per group (see [`poi_factors`]), metric and baseline: the probability
/// that RLC-Policy scores higher than the baseline, pairing each
/// RLC-Policy configuration with the baseline configuration equal to it
/// in every other factor (each pair a stratum), with a stratified-bootstrap
/// interval (both sides resampled within each stratum).
///
/// A comparison in which every score of both sides is one and the same
/// value (e.g. Accuracy 1 in every trial) is left out: its probability is
/// ½ with the interval [½, ½] whatever the method, and carries no
/// information. The second value counts those left out.
pub fn poi_rows(
    sweep: &Sweep,
    by: Option<&[String]>,
    resamples: usize,
    seed: u64,
) -> (Vec<RliableRow>, usize) {
    let factors = poi_factors(sweep, by);
    let mut ties = 0;
    let mut groups: Vec<(String, Vec<usize>)> = Vec::new();
    for (i, c) in sweep.configs.iter().enumerate() {
        let key = if factors.is_empty() {
            "all".to_owned()
        } else {
            c.meta.key(&factors)
        };
        match groups.iter_mut().find(|g| g.0 == key) {
            Some(g) => g.1.push(i),
            None => groups.push((key, vec![i])),
        }
    }
    let mut rows = Vec::new();
    for (key, members) in &groups {
        for versus in BASELINES {
            let pairs: Vec<(usize, usize)> = members
                .iter()
                .filter(|&&x| sweep.configs[x].meta.exploration == TARGET)
                .filter_map(|&x| {
                    members
                        .iter()
                        .find(|&&y| {
                            let (a, b) = (&sweep.configs[x].meta, &sweep.configs[y].meta);
                            b.exploration == versus && a.same_except(b, "exploration")
                        })
                        .map(|&y| (x, y))
                })
                .collect();
            if pairs.is_empty() {
                continue;
            }
            let complete = pairs
                .iter()
                .all(|&(x, y)| sweep.configs[x].is_complete() && sweep.configs[y].is_complete());
            for m in RLIABLE_METRICS {
                let (xs, ys): (Vec<Vec<f64>>, Vec<Vec<f64>>) = pairs
                    .iter()
                    .map(|&(x, y)| (finals(sweep, x, m), finals(sweep, y, m)))
                    .filter(|(a, b)| !a.is_empty() && !b.is_empty())
                    .unzip();
                let strata: Vec<Vec<f64>> = xs.iter().chain(ys.iter()).cloned().collect();
                let first = strata.iter().flatten().next().copied();
                if first.is_some_and(|v| strata.iter().flatten().all(|x| *x == v)) {
                    ties += 1;
                    continue;
                }
                let half = xs.len();
                // Over every pair or none (as the IQM rows).
                let ci = (half == pairs.len())
                    .then(|| {
                        stratified_bootstrap(
                            &strata,
                            resamples,
                            row_seed(seed, &["poi", key, m, versus]),
                            LEVEL,
                            |s| {
                                let x: Vec<&[f64]> = s[..half].iter().map(Vec::as_slice).collect();
                                let y: Vec<&[f64]> = s[half..].iter().map(Vec::as_slice).collect();
                                probability_of_improvement(&x, &y)
                            },
                        )
                    })
                    .flatten();
                rows.push(RliableRow {
                    statistic: "poi",
                    config: key.clone(),
                    metric: m.to_owned(),
                    versus: Some(versus.to_owned()),
                    n: half,
                    strata: half,
                    complete,
                    ci,
                });
            }
        }
    }
    (rows, ties)
}
