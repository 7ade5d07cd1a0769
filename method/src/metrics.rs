//! Multi-label metrics of thesis §5.1, per episode, with the predicted set
//! `Y` (capabilities whose belief is at least the threshold) and the true
//! set `Z`, both as bit masks over `n` capabilities.
//!
//! **Choice** (docs/method.md): the thesis prints the denominators of Precision and
//! Recall swapped; the standard ones are used, and every 0/0 is 1
//! (scikit-learn's `average='samples'`, `zero_division=1`).

use crate::estimation::binary_estimate;
use crate::BeliefPolicy;

/// The four metrics of one episode.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LabelMetrics {
    /// `|Y∩Z| / |Y∪Z|`, eq. (5.1).
    pub accuracy: f64,
    /// `|Y∩Z| / |Y|`, eq. (5.2) with the standard denominator.
    pub precision: f64,
    /// `|Y∩Z| / |Z|`, eq. (5.3) with the standard denominator.
    pub recall: f64,
    /// `|Y Δ Z| / n`, eq. (5.4).
    pub hamming: f64,
}

fn ratio(num: u32, den: u32) -> f64 {
    if den == 0 {
        1.0
    } else {
        num as f64 / den as f64
    }
}

/// Eqs. (5.1)–(5.4) for one sample.
pub fn label_metrics(predicted: u32, truth: u32, n: usize) -> LabelMetrics {
    let inter = (predicted & truth).count_ones();
    LabelMetrics {
        accuracy: ratio(inter, (predicted | truth).count_ones()),
        precision: ratio(inter, predicted.count_ones()),
        recall: ratio(inter, truth.count_ones()),
        hamming: (predicted ^ truth).count_ones() as f64 / n as f64,
    }
}

/// The episodes of interval `i` of `intervals` over `episodes`:
/// `[i·E/I, (i+1)·E/I)` (x = 0 is the first 5 % for I = 20).
pub fn interval_range(i: usize, intervals: usize, episodes: usize) -> std::ops::Range<usize> {
    i * episodes / intervals..(i + 1) * episodes / intervals
}

/// Mean of `values` per interval; an empty interval (fewer episodes than
/// intervals) is NaN.
pub fn interval_means(values: &[f64], intervals: usize) -> Vec<f32> {
    (0..intervals)
        .map(|i| {
            let r = interval_range(i, intervals, values.len());
            if r.is_empty() {
                f32::NAN
            } else {
                (values[r.clone()].iter().sum::<f64>() / r.len() as f64) as f32
            }
        })
        .collect()
}

/// Eqs. (5.1)–(5.4) of every episode of a trial, in episode order, read
/// from the beliefs at each episode's end: `Y` is the deterministic binary
/// estimate (eq. 4.11 with the thresholds `d_i`), whatever belief policy the
/// agent explores with.
#[derive(Debug, Default)]
pub struct EpisodeMetrics {
    accuracy: Vec<f64>,
    precision: Vec<f64>,
    recall: Vec<f64>,
    hamming: Vec<f64>,
}

impl EpisodeMetrics {
    /// Records the episode that ended with `beliefs` (one per capability).
    pub fn record(&mut self, beliefs: &[f64], thresholds: &[f64], truth: u32) {
        let predicted = binary_estimate(beliefs, BeliefPolicy::Deterministic, thresholds, || 0.0);
        let m = label_metrics(predicted, truth, beliefs.len());
        self.accuracy.push(m.accuracy);
        self.precision.push(m.precision);
        self.recall.push(m.recall);
        self.hamming.push(m.hamming);
    }

    /// Each metric's per-interval means, `[accuracy, precision, recall,
    /// hamming]`, by the trial's interval rule `means` (episodes for
    /// Q-learning, [`interval_means`]; steps for DQN).
    pub fn interval_means(&self, means: impl Fn(&[f64]) -> Vec<f32>) -> [Vec<f32>; 4] {
        [&self.accuracy, &self.precision, &self.recall, &self.hamming].map(|v| means(v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_cases() {
        // (Y, Z, n) → (accuracy, precision, recall, hamming); every 0/0 is 1.
        let cases = [
            ((0b01, 0b11, 2), (0.5, 1.0, 0.5, 0.5)), // Y = {c0}, Z = {c0, c1}
            ((0b10, 0b01, 2), (0.0, 0.0, 0.0, 1.0)), // disjoint
            ((0, 0, 2), (1.0, 1.0, 1.0, 0.0)),       // both empty
            ((0, 0b10, 2), (0.0, 1.0, 0.0, 0.5)),    // Y empty: precision 0/0
            ((0b0111, 0b1100, 4), (0.25, 1.0 / 3.0, 0.5, 0.75)),
        ];
        for ((y, z, n), want) in cases {
            let m = label_metrics(y, z, n);
            assert_eq!(
                (m.accuracy, m.precision, m.recall, m.hamming),
                want,
                "Y={y:b} Z={z:b}"
            );
        }
    }

    #[test]
    fn episode_metrics_read_the_thresholds_and_keep_episode_order() {
        let mut e = EpisodeMetrics::default();
        e.record(&[0.9, 0.2], &[0.5, 0.5], 0b01); // Y = {c0} = Z
        e.record(&[0.9, 0.6], &[0.5, 0.7], 0b11); // c1 below its own threshold
        let firsts = e.interval_means(|v| vec![v[0] as f32, v[1] as f32]);
        assert_eq!(firsts, [[1.0, 0.5], [1.0, 1.0], [1.0, 0.5], [0.0, 0.5]]);
    }

    #[test]
    fn intervals_cover_every_episode_once() {
        let v: Vec<f64> = (0..45).map(|x| x as f64).collect();
        let total: usize = (0..20).map(|i| interval_range(i, 20, 45).len()).sum();
        assert_eq!(total, 45);
        let means = interval_means(&v, 20);
        assert_eq!(means[0], 0.5); // episodes 0, 1
        assert!(interval_means(&v[..3], 20)[0].is_nan());
    }
}
