//! The difference of two means and its confidence interval by Welch's t
//! (unequal variances, Welch–Satterthwaite degrees of freedom).

use super::t::{mean_var, t_quantile};

/// `mean(b) − mean(a)` and its interval.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Difference {
    /// Finite values in `a`.
    pub n_a: usize,
    /// Finite values in `b`.
    pub n_b: usize,
    /// Mean of `a`.
    pub mean_a: Option<f64>,
    /// Mean of `b`.
    pub mean_b: Option<f64>,
    /// `mean_b − mean_a`.
    pub diff: Option<f64>,
    /// Lower end of the interval (undefined when either side has n < 2).
    pub ci_low: Option<f64>,
    /// Upper end of the interval.
    pub ci_high: Option<f64>,
    /// Welch–Satterthwaite degrees of freedom (`None` when both variances
    /// are zero: the interval is then the point `[diff, diff]`).
    pub dof: Option<f64>,
}

/// Welch's interval at `level` for `mean(b) − mean(a)`:
/// `se² = s_a²/n_a + s_b²/n_b`,
/// `ν = se⁴ / ((s_a²/n_a)²/(n_a−1) + (s_b²/n_b)²/(n_b−1))`,
/// `diff ± t_{(1+level)/2, ν} · se`.
pub fn welch_diff(a: &[f64], b: &[f64], level: f64) -> Difference {
    let (n_a, mean_a, var_a) = mean_var(a);
    let (n_b, mean_b, var_b) = mean_var(b);
    let mut d = Difference {
        n_a,
        n_b,
        mean_a,
        mean_b,
        ..Difference::default()
    };
    let (Some(ma), Some(mb)) = (mean_a, mean_b) else {
        return d;
    };
    let diff = mb - ma;
    d.diff = Some(diff);
    let (Some(va), Some(vb)) = (var_a, var_b) else {
        return d;
    };
    let (qa, qb) = (va / n_a as f64, vb / n_b as f64);
    let se2 = qa + qb;
    if se2 == 0.0 {
        d.ci_low = Some(diff);
        d.ci_high = Some(diff);
        return d;
    }
    let dof = se2 * se2 / (qa * qa / (n_a - 1) as f64 + qb * qb / (n_b - 1) as f64);
    if let Some(q) = t_quantile(0.5 + level / 2.0, dof) {
        let half = q * se2.sqrt();
        d.ci_low = Some(diff - half);
        d.ci_high = Some(diff + half);
        d.dof = Some(dof);
    }
    d
}
