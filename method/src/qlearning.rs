//! Tabular Q-learning and the softmax policy.
//!
//! Q-tables are flat `f32` arrays `[S][A]`.

/// Index of the greedy action in `row` (the first maximum on ties),
/// considering only actions whose bit is set in `allowed`.
#[inline]
pub fn argmax_masked(row: &[f32], allowed: u32) -> usize {
    let mut best = usize::MAX;
    let mut best_v = f32::NEG_INFINITY;
    for (a, &v) in row.iter().enumerate() {
        if allowed & (1 << a) != 0 && (best == usize::MAX || v > best_v) {
            best = a;
            best_v = v;
        }
    }
    best
}

/// Index of the greedy action in `row` (the first maximum on ties).
#[inline]
pub fn argmax(row: &[f32]) -> usize {
    let mut best = 0;
    let mut best_v = row[0];
    for (a, &v) in row.iter().enumerate().skip(1) {
        if v > best_v {
            best = a;
            best_v = v;
        }
    }
    best
}

/// The largest value of `row`.
#[inline]
pub fn max(row: &[f32]) -> f32 {
    // A plain comparison (no NaN handling): Q-values are never NaN.
    let mut m = f32::NEG_INFINITY;
    for &v in row {
        m = if v > m { v } else { m };
    }
    m
}

/// The largest value of `row` among the actions in `allowed` (−∞ if none).
#[inline]
pub fn max_masked(row: &[f32], allowed: u32) -> f32 {
    let mut m = f32::NEG_INFINITY;
    for (a, &v) in row.iter().enumerate() {
        if allowed & (1 << a) != 0 && v > m {
            m = v;
        }
    }
    m
}

/// The smallest finite value of `row` among the actions in `allowed`
/// (+∞ if none).
#[inline]
pub fn min_finite_masked(row: &[f32], allowed: u32) -> f32 {
    let mut m = f32::INFINITY;
    for (a, &v) in row.iter().enumerate() {
        if allowed & (1 << a) != 0 && v.is_finite() && v < m {
            m = v;
        }
    }
    m
}

/// The bootstrap term of eq. (2.12) after a step into the state whose row
/// is `next_row`: `max_a' Q(s', a')`, or 0 when the step `terminated` (a
/// truncated episode still bootstraps, as in Gymnasium).
#[inline]
pub fn bootstrap(terminated: bool, next_row: &[f32]) -> f32 {
    if terminated {
        0.0
    } else {
        max(next_row)
    }
}

/// The update of one cell given `max_a' Q(s',a')` (`next`, 0 at a terminal
/// state): `Q ← Q + α (r + γ·next − Q)` (eq. 2.12).
#[inline]
pub fn update_cell(cell: &mut f32, r: f32, next: f32, alpha: f32, gamma: f32) {
    *cell += alpha * (r + gamma * next - *cell);
}

/// `log softmax(row/τ)` into `out` (eq. 2.16), with the max-subtraction
/// trick so that any τ > 0 stays finite. A row of −∞ only (a state without
/// an available action) has no action to choose: −∞ throughout, not NaN.
pub fn log_softmax(row: &[f32], tau: f64, out: &mut [f64]) {
    let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    if m == f64::NEG_INFINITY {
        out.iter_mut().for_each(|o| *o = f64::NEG_INFINITY);
        return;
    }
    let mut sum = 0.0;
    for (o, &v) in out.iter_mut().zip(row) {
        *o = (v as f64 - m) / tau;
        sum += o.exp();
    }
    let log_z = sum.ln();
    for o in out.iter_mut() {
        *o -= log_z;
    }
}

/// The log-policy table `log π*(a|s,k)`, `[S][A][K]`, from the `K`
/// combination Q-tables (`q` holds at least `K` tables `[S][A]`), so that
/// deployment never recomputes a softmax per step.
pub fn log_policy_table(
    q: &[f32],
    n_states: usize,
    n_actions: usize,
    k: usize,
    tau: f64,
) -> Vec<f32> {
    let mut out = vec![0f32; n_states * n_actions * k];
    write_log_policy_table(q, n_states, n_actions, k, tau, &mut out);
    out
}

/// [`log_policy_table`] written into `out` (`[S][A][K]`, every value set).
pub fn write_log_policy_table(
    q: &[f32],
    n_states: usize,
    n_actions: usize,
    k: usize,
    tau: f64,
    out: &mut [f32],
) {
    assert_eq!(out.len(), n_states * n_actions * k, "log-policy table size");
    let mut buf = vec![0f64; n_actions];
    for c in 0..k {
        let table = &q[c * n_states * n_actions..(c + 1) * n_states * n_actions];
        for s in 0..n_states {
            log_softmax(&table[s * n_actions..(s + 1) * n_actions], tau, &mut buf);
            for (a, &lp) in buf.iter().enumerate() {
                out[(s * n_actions + a) * k + c] = lp as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_softmax_is_normalised_and_finite_at_tiny_tau() {
        let row = [1.0f32, 3.0, -2.0, 3.0];
        for tau in [1.0, 0.01, 1e-4] {
            let mut out = [0.0; 4];
            log_softmax(&row, tau, &mut out);
            assert!(out.iter().all(|v| v.is_finite()), "{out:?}");
            let total: f64 = out.iter().map(|v| v.exp()).sum();
            assert!((total - 1.0).abs() < 1e-12);
        }
        let mut out = [0.0; 4];
        log_softmax(&row, 1.0, &mut out);
        let z: f64 = row.iter().map(|&v| (v as f64).exp()).sum();
        assert!((out[0] - (1.0 - z.ln())).abs() < 1e-12);
    }

    #[test]
    fn a_row_without_an_available_action_has_no_probability_not_nan() {
        let mut out = [0.0; 3];
        log_softmax(&[f32::NEG_INFINITY; 3], 0.01, &mut out);
        assert_eq!(out, [f64::NEG_INFINITY; 3]);
        // One available action takes all the probability.
        log_softmax(
            &[f32::NEG_INFINITY, -3.0, f32::NEG_INFINITY],
            0.01,
            &mut out,
        );
        assert_eq!(out, [f64::NEG_INFINITY, 0.0, f64::NEG_INFINITY]);
    }

    /// Eq. 2.12 on a flat table, as pre-training and a trial apply it.
    #[allow(clippy::too_many_arguments)]
    fn update(
        q: &mut [f32],
        na: usize,
        s: usize,
        a: usize,
        r: f32,
        s2: usize,
        terminal: bool,
        alpha: f32,
        gamma: f32,
    ) {
        let next = bootstrap(terminal, &q[s2 * na..(s2 + 1) * na]);
        update_cell(&mut q[s * na + a], r, next, alpha, gamma);
    }

    #[test]
    fn update_moves_toward_target() {
        let mut q = vec![0.0f32; 4];
        update(&mut q, 2, 0, 1, 1.0, 1, false, 0.5, 0.9);
        assert_eq!(q[1], 0.5);
        q[2] = 2.0;
        update(&mut q, 2, 0, 1, 1.0, 1, false, 0.5, 0.9);
        assert!((q[1] - (0.5 + 0.5 * (1.0 + 1.8 - 0.5))).abs() < 1e-6);
        update(&mut q, 2, 0, 0, 1.0, 1, true, 1.0, 0.9);
        assert_eq!(q[0], 1.0);
    }

    #[test]
    fn argmax_first_max_and_masked() {
        assert_eq!(argmax(&[1.0, 5.0, 5.0]), 1);
        assert_eq!(argmax_masked(&[1.0, 5.0, 5.0], 0b101), 2);
        assert_eq!(argmax_masked(&[1.0, 5.0, 0.0], 0b001), 0);
    }
}
