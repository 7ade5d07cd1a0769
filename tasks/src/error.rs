//! Why a task's or a method's parameters were refused: the one error type
//! of parameter checking. Every variant prints one line naming the key,
//! the value and what would be valid (docs/reliability.md).

use crate::ranges::Range;

/// A parameter (or a combination of them) that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// A number outside its declared range ([`crate::ranges::check`]).
    #[error("{key} = {value}: must be in {range}")]
    OutOfRange {
        /// The dotted key, e.g. `deploy.alpha`.
        key: String,
        /// The value given.
        value: f64,
        /// The valid range.
        range: Range,
    },
    /// An integer outside its declared range
    /// ([`crate::ranges::check_int`]).
    #[error("{key} = {value}: must be an integer in {lo}..={hi}")]
    IntOutOfRange {
        /// The dotted key, e.g. `task.max_steps`.
        key: String,
        /// The value given.
        value: u64,
        /// The smallest valid value.
        lo: u64,
        /// The largest valid value.
        hi: u64,
    },
    /// The task definition holds another task than the one asked for.
    #[error("the task is `{is}`, not {wanted}")]
    WrongTask {
        /// The task it holds.
        is: &'static str,
        /// The task asked for.
        wanted: &'static str,
    },
    /// Any other inconsistency (an unknown name, two values that contradict
    /// each other), described in one line.
    #[error("{0}")]
    Invalid(String),
}

impl From<String> for ParamError {
    fn from(line: String) -> Self {
        ParamError::Invalid(line)
    }
}

impl From<&str> for ParamError {
    fn from(line: &str) -> Self {
        ParamError::Invalid(line.to_string())
    }
}
