//! Declared valid ranges of parameters, checked when a grid is loaded
//! (docs/reliability.md): every check returns one line naming the parameter,
//! the value and what would be valid. Used by the tasks' and the method's
//! parameter structs (`validate`).

use crate::error::ParamError;

/// The largest magnitude accepted for a reward term: Q-values stay finite
/// in `f32` for any discount below 1 and any episode length.
pub const MAX_REWARD: f64 = 1e6;

/// A closed or half-open interval of `f64`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
    /// Whether `lo` itself is valid.
    pub lo_inclusive: bool,
    /// Whether `hi` itself is valid.
    pub hi_inclusive: bool,
}

impl Range {
    /// `[lo, hi]`.
    pub const fn closed(lo: f64, hi: f64) -> Range {
        Range {
            lo,
            hi,
            lo_inclusive: true,
            hi_inclusive: true,
        }
    }
    /// `(lo, hi]`.
    pub const fn open_closed(lo: f64, hi: f64) -> Range {
        Range {
            lo,
            hi,
            lo_inclusive: false,
            hi_inclusive: true,
        }
    }
    /// `[0, 1]`: a probability (or a fraction).
    pub const PROBABILITY: Range = Range::closed(0.0, 1.0);
    /// `(0, 1]`: a learning rate.
    pub const LEARNING_RATE: Range = Range::open_closed(0.0, 1.0);
    /// `[-MAX_REWARD, MAX_REWARD]`.
    pub const REWARD: Range = Range::closed(-MAX_REWARD, MAX_REWARD);

    /// Whether `v` lies in the range (NaN never does).
    pub fn contains(&self, v: f64) -> bool {
        let above = if self.lo_inclusive {
            v >= self.lo
        } else {
            v > self.lo
        };
        let below = if self.hi_inclusive {
            v <= self.hi
        } else {
            v < self.hi
        };
        above && below
    }
}

impl std::fmt::Display for Range {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}{}, {}{}",
            if self.lo_inclusive { '[' } else { '(' },
            self.lo,
            self.hi,
            if self.hi_inclusive { ']' } else { ')' }
        )
    }
}

/// `name = v` must lie in `r`.
pub fn check(name: &str, v: f64, r: Range) -> Result<(), ParamError> {
    if r.contains(v) {
        Ok(())
    } else {
        Err(ParamError::OutOfRange {
            key: name.to_string(),
            value: v,
            range: r,
        })
    }
}

/// `name = v` (an `f32` parameter) must lie in `r`; the error gives the
/// value as the `f32` is written (`1.01`, not its `f64` widening
/// `1.0099999904632568`).
pub fn check_f32(name: &str, v: f32, r: Range) -> Result<(), ParamError> {
    check(name, v.into(), r).map_err(|e| match e {
        ParamError::OutOfRange { key, range, .. } => ParamError::OutOfRange {
            key,
            value: as_written(v),
            range,
        },
        other => other,
    })
}

/// The `f64` nearest to the shortest decimal that reads back as `v`: what
/// `v` was written as.
pub fn as_written(v: f32) -> f64 {
    v.to_string().parse().unwrap_or(v.into())
}

/// `name = v` must be an integer in `lo..=hi`.
pub fn check_int(name: &str, v: u64, lo: u64, hi: u64) -> Result<(), ParamError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(ParamError::IntOutOfRange {
            key: name.to_string(),
            value: v,
            lo,
            hi,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_reject_nan_and_the_open_ends() {
        assert!(check("a", f64::NAN, Range::PROBABILITY).is_err());
        assert!(check("a", 0.0, Range::LEARNING_RATE).is_err());
        assert!(check("a", 1.0, Range::LEARNING_RATE).is_ok());
        assert_eq!(
            check("deploy.alpha", 2.0, Range::LEARNING_RATE)
                .unwrap_err()
                .to_string(),
            "deploy.alpha = 2: must be in (0, 1]"
        );
        assert!(check("r", f64::INFINITY, Range::REWARD).is_err());
        assert!(check_int("n", 0, 1, 10).is_err());
        assert_eq!(
            check_f32("pretrain.gamma", 1.01, Range::closed(0.0, 1.0))
                .unwrap_err()
                .to_string(),
            "pretrain.gamma = 1.01: must be in [0, 1]"
        );
        assert_eq!(
            check_f32("deploy.gamma", -0.1, Range::closed(0.0, 1.0))
                .unwrap_err()
                .to_string(),
            "deploy.gamma = -0.1: must be in [0, 1]"
        );
        // The check itself reads the f32's own value.
        assert!(check_f32("a", 1.0, Range::LEARNING_RATE).is_ok());
        assert!(check_f32("a", f32::MIN_POSITIVE, Range::LEARNING_RATE).is_ok());
    }
}
