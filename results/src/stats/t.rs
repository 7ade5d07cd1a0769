//! The mean of a sample and its confidence interval by Student's t with
//! n − 1 degrees of freedom (the thesis's intervals).

use statrs::distribution::{ContinuousCDF, Normal, StudentsT};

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
    if !(p > 0.0 && p < 1.0) || dof.is_nan() || dof <= 0.0 {
        return None;
    }
    // statrs inverts the regularised beta function, which loses accuracy
    // above ~1e4 degrees of freedom (1.959981 for 1.959988 at 1e5, 1.8266
    // for 1.95996 at 1e7) and does not return at all from 1e8: there, the
    // normal quantile with the Cornish–Fisher terms of order 1/ν and 1/ν²
    // (the next term is < 1e-11 at ν = 1e4).
    if dof > 1e4 {
        let z = Normal::new(0.0, 1.0).ok()?.inverse_cdf(p);
        let (z3, z5) = (z.powi(3), z.powi(5));
        return Some(
            z + (z3 + z) / (4.0 * dof) + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * dof * dof),
        );
    }
    StudentsT::new(0.0, 1.0, dof).ok().map(|t| t.inverse_cdf(p))
}

/// Mean and two-sided `level` interval (e.g. 0.95) of the finite values of
/// `xs`; NaN values are missing ones and are left out of `n`.
pub fn mean_ci(xs: &[f64], level: f64) -> Estimate {
    let (n, mean, var) = mean_var(xs);
    let (Some(mean), Some(var)) = (mean, var) else {
        return Estimate {
            n,
            mean,
            ci_low: None,
            ci_high: None,
        };
    };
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
    // Equal values: their mean and a zero variance exactly (a sum of n
    // copies of 0.1 divided by n is 0.10000000000000002).
    if vals.iter().all(|&x| x == vals[0]) {
        return (n, Some(vals[0]), (n > 1).then_some(0.0));
    }
    let mean = vals.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return (1, Some(mean), None);
    }
    let var = vals.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (n, Some(mean), Some(var))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_are_right_at_small_and_huge_dof() {
        // Against mpmath's inversion of the regularised beta (30 digits).
        for (dof, want) in [
            (1.0, 12.706_204_736_174_7),
            (2.0, 4.302_652_729_749_46),
            (29.0, 2.045_229_642_132_7),
            (1e4, 1.960_201_239_890_63),
            (2e4, 1.960_082_605_158_14),
            (1e5, 1.959_987_707_534_61),
            (1e6, 1.959_966_356_814_11),
            // statrs gave 1.8266 here, and never returned from 1e8.
            (1e7, 1.959_964_221_767_21),
            (1e8, 1.959_964_008_262_77),
            (f64::INFINITY, 1.959_963_984_540_05),
        ] {
            let got = t_quantile(0.975, dof).unwrap();
            assert!((got - want).abs() < 1e-9, "dof {dof}: {got} vs {want}");
        }
        assert_eq!(t_quantile(0.975, 0.0), None);
        assert_eq!(t_quantile(0.975, f64::NAN), None);
    }

    #[test]
    fn equal_values_give_their_mean_and_a_point_interval_exactly() {
        for n in [2, 3, 30] {
            let e = mean_ci(&vec![0.1; n], 0.95);
            assert_eq!(
                (e.mean, e.ci_low, e.ci_high),
                (Some(0.1), Some(0.1), Some(0.1)),
                "n = {n}"
            );
        }
        assert_eq!(mean_ci(&[0.1], 0.95).mean, Some(0.1));
        assert_eq!(mean_ci(&[0.1, f64::NAN], 0.95).n, 1);
    }
}
