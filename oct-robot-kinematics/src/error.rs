//! The crate's one error type.

/// Everything that can go wrong in this crate.
///
/// Library code never panics on user input: wrong joint counts, non-finite values,
/// impossible parameters and solver failures all come back as one of these.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter outside its valid range.
    #[error("invalid parameter `{name}` = {value}: {expected}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The value given, formatted.
        value: String,
        /// What it must be.
        expected: String,
    },
    /// A joint or actuator vector has the wrong length for the model.
    #[error("{what}: expected {expected} values, got {got}")]
    Length {
        /// Which vector (joints, actuators, target, ...).
        what: &'static str,
        /// Length the model needs.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// A NaN or infinite value where a finite one is needed.
    #[error("{what} holds a non-finite value ({value}){}", at(.index))]
    NonFinite {
        /// What held the value.
        what: &'static str,
        /// Index of the first offending element (empty for a scalar).
        index: Vec<usize>,
        /// The value itself.
        value: f64,
    },
    /// The inverse-kinematics solver stopped before reaching the tolerance.
    ///
    /// `best` is the joint vector with the smallest residual found, within the joint
    /// limits; a controller may still use it (for example as a saturated command).
    #[error(
        "inverse kinematics did not converge after {iterations} iterations: residual {residual:.3e} > tolerance {tolerance:.3e}{}",
        if *at_limit { " (stopped at a joint limit: the target is out of reach)" } else { "" }
    )]
    NoConvergence {
        /// Iterations run.
        iterations: usize,
        /// Weighted task residual of `best` (m).
        residual: f64,
        /// Tolerance that was asked for (m).
        tolerance: f64,
        /// Whether the solver stopped because every free joint sat on a limit.
        at_limit: bool,
        /// Best joint vector found (its values; `JointVector::from_slice` makes it one again).
        best: Vec<f64>,
    },
    /// Too few or degenerate samples for a fit.
    #[error("cannot fit {what}: {reason}")]
    Fit {
        /// What was being fitted.
        what: &'static str,
        /// Why it failed.
        reason: &'static str,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Checks that `value` is finite and satisfies `ok`, naming it otherwise.
pub(crate) fn check_param(name: &'static str, value: f64, ok: bool, reason: &'static str) -> Result<f64> {
    if value.is_finite() && ok {
        Ok(value)
    } else {
        Err(Error::InvalidParameter { name, value: value.to_string(), expected: reason.into() })
    }
}

/// Checks a `(low, high)` range: both finite, `low < high`; names each end in the error.
pub(crate) fn check_range(names: (&'static str, &'static str), range: (f64, f64)) -> Result<(f64, f64)> {
    let (a, b) = range;
    check_param(names.0, a, a < b, "must be finite and below the upper limit")?;
    check_param(names.1, b, b > a, "must be finite and above the lower limit")?;
    Ok(range)
}

/// Checks that an output buffer has the length the model writes.
pub(crate) fn check_len(what: &'static str, got: usize, expected: usize) -> Result<()> {
    if got == expected { Ok(()) } else { Err(Error::Length { what, expected, got }) }
}

/// Checks a slice for length and finiteness.
pub(crate) fn check_vector(what: &'static str, values: &[f64], expected: usize) -> Result<()> {
    if values.len() != expected {
        return Err(Error::Length { what, expected, got: values.len() });
    }
    for (index, &value) in values.iter().enumerate() {
        if !value.is_finite() {
            return Err(Error::NonFinite { what, index: vec![index], value });
        }
    }
    Ok(())
}

/// ` at index (i, j)`, or nothing for a scalar: the spelling of every crate's `NonFinite`
/// (written here because this crate does not depend on oct-core).
fn at(index: &[usize]) -> String {
    if index.is_empty() {
        return String::new();
    }
    let list: Vec<String> = index.iter().map(usize::to_string).collect();
    format!(" at index ({})", list.join(", "))
}
