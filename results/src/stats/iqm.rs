//! The interquartile mean (Agarwal et al., NeurIPS 2021).

/// Interquartile mean of the finite values: the mean of what is left after
/// cutting `⌊n/4⌋` values from each end of the sorted sample — exactly
/// `scipy.stats.trim_mean(x, 0.25)`, which rliable uses. `None` for an
/// empty sample.
pub fn iqm(xs: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    iqm_in_place(&mut v)
}

/// [`iqm`] on a buffer it may reorder (all values must be finite).
pub(crate) fn iqm_in_place(v: &mut [f64]) -> Option<f64> {
    let n = v.len();
    if n == 0 {
        return None;
    }
    v.sort_unstable_by(f64::total_cmp);
    let k = n / 4;
    let mid = &v[k..n - k];
    Some(mid.iter().sum::<f64>() / mid.len() as f64)
}
