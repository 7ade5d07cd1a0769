//! Probability of improvement (Agarwal et al., NeurIPS 2021, §A.3).

/// `P(X > Y) = 1/M Σ_m 1/(N_m K_m) Σ_i Σ_j S(x_{m,i}, y_{m,j})` with
/// `S(x, y) = 1` if `x > y`, `½` if `x = y`, `0` otherwise: over the `M`
/// strata (tasks) that have runs on both sides, the normalised
/// Mann–Whitney U statistic of algorithm X's runs against Y's, averaged.
/// `x[m]` and `y[m]` are the two algorithms' scores on stratum `m`.
/// Non-finite values are left out; `None` where no stratum has both.
pub fn probability_of_improvement(x: &[&[f64]], y: &[&[f64]]) -> Option<f64> {
    let mut total = 0.0;
    let mut m = 0usize;
    for (xs, ys) in x.iter().zip(y) {
        let xs: Vec<f64> = xs.iter().copied().filter(|v| v.is_finite()).collect();
        let ys: Vec<f64> = ys.iter().copied().filter(|v| v.is_finite()).collect();
        if let Some(p) = stratum_poi(&xs, &ys) {
            total += p;
            m += 1;
        }
    }
    (m > 0).then(|| total / m as f64)
}

/// One stratum's `1/(N K) Σ_i Σ_j S(x_i, y_j)` (finite values only).
pub(crate) fn stratum_poi(xs: &[f64], ys: &[f64]) -> Option<f64> {
    if xs.is_empty() || ys.is_empty() {
        return None;
    }
    let mut s = 0.0;
    for &a in xs {
        for &b in ys {
            s += if a > b {
                1.0
            } else if a == b {
                0.5
            } else {
                0.0
            };
        }
    }
    Some(s / (xs.len() * ys.len()) as f64)
}
