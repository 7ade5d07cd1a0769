//! Grouping arithmetic: a group's value for trial `t` is the mean over the
//! group's configurations of their values for trial `t`; the group's
//! estimate is then the mean and interval over those per-trial means.

/// Per-trial means over the configurations of a group. `configs[c][t]` is
/// configuration `c`'s value in trial `t` (NaN = missing: the trial is not
/// done, or the value undefined). Trial `t` counts only where every
/// configuration has a finite value for it, so a trial is never averaged
/// over part of the group; the result holds those trials' means, in trial
/// order.
pub fn per_trial_group_means(configs: &[&[f64]]) -> Vec<f64> {
    if configs.is_empty() {
        return Vec::new();
    }
    let trials = configs.iter().map(|c| c.len()).max().unwrap_or(0);
    (0..trials)
        .filter_map(|t| {
            let mut sum = 0.0;
            for c in configs {
                let v = *c.get(t)?;
                if !v.is_finite() {
                    return None;
                }
                sum += v;
            }
            Some(sum / configs.len() as f64)
        })
        .collect()
}
