//! Statistics against independently known values: textbook t quantiles
//! (t_{0.975,1} = 12.7062, t_{0.975,4} = 2.7764, t_{0.975,8} = 2.3060,
//! t_{0.975,29} = 2.0452), hand-computed IQM and probability of
//! improvement, bootstrap determinism, grouping arithmetic, n = 1 and
//! zero variance.

use capfarm_results::stats::bootstrap::{percentile, stratified_bootstrap};
use capfarm_results::stats::{
    iqm, mean_ci, per_trial_group_means, probability_of_improvement, t_quantile, welch_diff, LEVEL,
};

fn close(a: f64, b: f64, tol: f64) {
    assert!((a - b).abs() <= tol, "{a} vs {b}");
}

#[test]
fn t_quantiles_match_the_textbook() {
    close(t_quantile(0.975, 1.0).unwrap(), 12.7062, 1e-4);
    close(t_quantile(0.975, 4.0).unwrap(), 2.7764, 1e-4);
    close(t_quantile(0.975, 29.0).unwrap(), 2.0452, 1e-4);
    assert!(t_quantile(0.975, 0.0).is_none());
    assert!(t_quantile(1.0, 3.0).is_none());
}

#[test]
fn t_interval_n2() {
    // mean 2, s = √2, se = 1: 2 ± 12.7062.
    let e = mean_ci(&[1.0, 3.0], LEVEL);
    assert_eq!(e.n, 2);
    close(e.mean.unwrap(), 2.0, 1e-12);
    close(e.ci_low.unwrap(), 2.0 - 12.7062, 1e-4);
    close(e.ci_high.unwrap(), 2.0 + 12.7062, 1e-4);
}

#[test]
fn t_interval_n5() {
    // mean 3, s² = 2.5, se = √0.5: 3 ± 2.7764·0.70711 = 3 ± 1.96324.
    let e = mean_ci(&[5.0, 1.0, 4.0, 2.0, 3.0], LEVEL);
    close(e.mean.unwrap(), 3.0, 1e-12);
    close(e.half_width().unwrap(), 2.7764 * 0.5f64.sqrt(), 1e-4);
    close(e.ci_low.unwrap(), 1.03676, 1e-4);
}

#[test]
fn t_interval_n30() {
    // 1..=30: mean 15.5, s² = 30·31/12 = 77.5, se = √(77.5/30).
    let xs: Vec<f64> = (1..=30).map(f64::from).collect();
    let e = mean_ci(&xs, LEVEL);
    assert_eq!(e.n, 30);
    close(e.mean.unwrap(), 15.5, 1e-12);
    close(
        e.half_width().unwrap(),
        2.0452 * (77.5f64 / 30.0).sqrt(),
        2e-4,
    );
}

#[test]
fn n1_mean_without_interval_and_nan_is_missing() {
    let e = mean_ci(&[4.5, f64::NAN], LEVEL);
    assert_eq!(e.n, 1);
    assert_eq!(e.mean, Some(4.5));
    assert_eq!((e.ci_low, e.ci_high), (None, None));
    let empty = mean_ci(&[f64::NAN], LEVEL);
    assert_eq!((empty.n, empty.mean), (0, None));
}

#[test]
fn zero_variance_gives_a_point_interval() {
    let e = mean_ci(&[0.75; 6], LEVEL);
    assert_eq!(e.n, 6);
    assert_eq!(e.mean, Some(0.75));
    assert_eq!(e.ci_low, Some(0.75));
    assert_eq!(e.ci_high, Some(0.75));
}

#[test]
fn welch_equal_variances_has_pooled_dof() {
    // Equal n and variances: ν = n_a + n_b − 2 = 8, se = 1: 2 ± 2.3060.
    let d = welch_diff(
        &[1.0, 2.0, 3.0, 4.0, 5.0],
        &[3.0, 4.0, 5.0, 6.0, 7.0],
        LEVEL,
    );
    close(d.diff.unwrap(), 2.0, 1e-12);
    close(d.dof.unwrap(), 8.0, 1e-9);
    close(d.ci_low.unwrap(), 2.0 - 2.3060, 1e-4);
    close(d.ci_high.unwrap(), 2.0 + 2.3060, 1e-4);
}

#[test]
fn welch_unequal_dof_by_hand() {
    // a: n 5, s² 2.5; b: n 3, s² 4: ν = (0.5+4/3)² / (0.5²/4 + (4/3)²/2).
    let d = welch_diff(&[1.0, 2.0, 3.0, 4.0, 5.0], &[2.0, 4.0, 6.0], LEVEL);
    let want = (0.5f64 + 4.0 / 3.0).powi(2) / (0.25 / 4.0 + (16.0 / 9.0) / 2.0);
    close(d.dof.unwrap(), want, 1e-9);
    close(d.diff.unwrap(), 1.0, 1e-12);
    let half = t_quantile(0.975, want).unwrap() * (0.5f64 + 4.0 / 3.0).sqrt();
    close(d.ci_high.unwrap(), 1.0 + half, 1e-9);
}

#[test]
fn welch_degenerate_cases() {
    let d = welch_diff(&[1.0, 1.0], &[3.0, 3.0, 3.0], LEVEL);
    assert_eq!(
        (d.diff, d.ci_low, d.ci_high, d.dof),
        (Some(2.0), Some(2.0), Some(2.0), None)
    );
    let one = welch_diff(&[1.0], &[3.0, 4.0], LEVEL);
    assert_eq!(one.diff, Some(2.5));
    assert_eq!(one.ci_low, None);
}

#[test]
fn iqm_hand_cases() {
    assert_eq!(iqm(&[8.0, 1.0, 7.0, 2.0, 6.0, 3.0, 5.0, 4.0]), Some(4.5));
    assert_eq!(iqm(&[1.0, 2.0, 3.0, 4.0, 100.0]), Some(3.0));
    assert_eq!(iqm(&[10.0, 1.0, 7.0, 3.0]), Some(5.0));
    assert_eq!(iqm(&[5.0]), Some(5.0));
    assert_eq!(iqm(&[]), None);
}

#[test]
fn probability_of_improvement_hand_cases() {
    // x = [3, 4] vs y = [1, 3]: 1 + ½ + 1 + 1 = 3.5 of 4.
    let p = probability_of_improvement(&[&[3.0, 4.0]], &[&[1.0, 3.0]]).unwrap();
    close(p, 0.875, 1e-12);
    // A second stratum lost outright: mean of 0.875 and 0.
    let p2 = probability_of_improvement(&[&[3.0, 4.0], &[0.0]], &[&[1.0, 3.0], &[1.0]]).unwrap();
    close(p2, 0.4375, 1e-12);
    assert_eq!(probability_of_improvement(&[&[]], &[&[1.0]]), None);
}

fn pooled_iqm(s: &[Vec<f64>]) -> Option<f64> {
    iqm(&s.concat())
}

#[test]
fn bootstrap_is_deterministic_for_a_seed() {
    let strata = vec![
        (0..30).map(|i| (i * 7 % 13) as f64).collect::<Vec<f64>>(),
        vec![1.0, 5.0, 2.0, 9.0],
    ];
    let a = stratified_bootstrap(&strata, 2000, 42, LEVEL, pooled_iqm).unwrap();
    let b = stratified_bootstrap(&strata, 2000, 42, LEVEL, pooled_iqm).unwrap();
    assert_eq!(a, b);
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let c =
        one_thread.install(|| stratified_bootstrap(&strata, 2000, 42, LEVEL, pooled_iqm).unwrap());
    assert_eq!(a, c);
    let d = stratified_bootstrap(&strata, 2000, 43, LEVEL, pooled_iqm).unwrap();
    assert_ne!((a.ci_low, a.ci_high), (d.ci_low, d.ci_high));
    assert_eq!(a.value, iqm(&strata.concat()).unwrap());
    assert!(a.ci_low <= a.value && a.value <= a.ci_high);
    assert_eq!(a.resamples, 2000);
}

#[test]
fn bootstrap_of_constant_data_is_a_point() {
    let c =
        stratified_bootstrap(&[vec![2.5; 10], vec![2.5; 3]], 500, 1, LEVEL, pooled_iqm).unwrap();
    assert_eq!((c.value, c.ci_low, c.ci_high), (2.5, 2.5, 2.5));
    assert!(stratified_bootstrap(&[vec![]], 10, 1, LEVEL, pooled_iqm).is_none());
}

#[test]
fn percentile_interpolates_like_numpy() {
    let v = [1.0, 2.0, 3.0, 4.0, 5.0];
    assert_eq!(percentile(&v, 0.5), 3.0);
    assert_eq!(percentile(&v, 0.025), 1.1);
    close(percentile(&v, 0.975), 4.9, 1e-12);
}

#[test]
fn group_means_per_trial_then_across_trials() {
    // Trial 2 is missing in A: it is left out, not averaged over B alone.
    let a = [1.0, 2.0, f64::NAN];
    let b = [3.0, 4.0, 5.0];
    let g = per_trial_group_means(&[&a, &b]);
    assert_eq!(g, vec![2.0, 3.0]);
    let e = mean_ci(&g, LEVEL);
    close(e.mean.unwrap(), 2.5, 1e-12);
    // se = s/√2 = (√0.5)/√2 = 0.5: 2.5 ± 12.7062·0.5.
    close(e.half_width().unwrap(), 12.7062 * 0.5, 1e-4);
    // Unequal trial counts: the shorter configuration bounds the trials.
    assert_eq!(
        per_trial_group_means(&[&[1.0, 1.0, 1.0], &[3.0]]),
        vec![2.0]
    );
    assert!(per_trial_group_means(&[]).is_empty());
}
