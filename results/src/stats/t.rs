//! The mean of a sample and its confidence interval by Student's t with
//! n − 1 degrees of freedom (the thesis's intervals).

use statrs::distribution::{ContinuousCDF, StudentsT};

/// A sample's size, mean and confidence interval.
///
/// * `n = 0`: everything is `None`.
/// * `n = 1`: the mean is the value; the interval is undefined (`None`):
///   one trial says nothing about the spread.
/// * zero variance with `n ≥ 2`: the interval is the point `[mean, mean]`
///   (the t formula with s = 0), not undefined.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Estimate {
    /// Number of (finite) values the estimate is made of.
    pub n: usize,
    /// Arithmetic mean.
    pub mean: Option<f64>,
    /// Lower end of the interval.
    pub ci_low: Option<f64>,
    /// Upper end of the interval.
    pub ci_high: Option<f64>,
}

impl Estimate {
    /// Half the width of the interval, where it is defined.
    pub fn half_width(&self) -> Option<f64> {
        Some((self.ci_high? - self.ci_low?) / 2.0)
    }
}

/// The `p` quantile of Student's t distribution with `dof` degrees of
/// freedom; `None` where `dof` is not positive or `p` not in (0, 1).
pub fn t_quantile(p: f64, dof: f64) -> Option<f64> {
    if !(p > 0.0 && p < 1.0) {
        return None;
    }
    StudentsT::new(0.0, 1.0, dof).ok().map(|t| t.inverse_cdf(p))
}

/// Mean and two-sided `level` interval (e.g. 0.95) of the finite values of
/// `xs`; NaN values are missing ones and are left out of `n`.
pub fn mean_ci(xs: &[f64], level: f64) -> Estimate {
    let vals: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    let n = vals.len();
    if n == 0 {
        return Estimate::default();
    }
    let mean = vals.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return Estimate {
            n,
            mean: Some(mean),
            ci_low: None,
            ci_high: None,
        };
    }
    let var = vals.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let half = match t_quantile(0.5 + level / 2.0, (n - 1) as f64) {
        Some(q) => q * (var / n as f64).sqrt(),
        None => {
            return Estimate {
                n,
                mean: Some(mean),
                ci_low: None,
                ci_high: None,
            }
        }
    };
    Estimate {
        n,
        mean: Some(mean),
        ci_low: Some(mean - half),
        ci_high: Some(mean + half),
    }
}

/// Sample mean and unbiased variance of finite values (`None` for n < 1;
/// variance `None` for n < 2).
pub(crate) fn mean_var(xs: &[f64]) -> (usize, Option<f64>, Option<f64>) {
    let vals: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    let n = vals.len();
    if n == 0 {
        return (0, None, None);
    }
    let mean = vals.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return (1, Some(mean), None);
    }
    let var = vals.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (n, Some(mean), Some(var))
}
