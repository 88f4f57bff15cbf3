//! What the conformance suites of the trait crates (`oct_denurd::conformance`,
//! `oct_acenet::conformance`, `oct_control::conformance`) return when a check fails.

/// The first check of a conformance suite that failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("conformance check `{check}` failed: {detail}")]
pub struct ConformanceFailure {
    /// Which check.
    pub check: &'static str,
    /// What was seen.
    pub detail: String,
}

impl ConformanceFailure {
    /// `Err` with this failure.
    pub fn err<T>(check: &'static str, detail: impl Into<String>) -> Result<T, Self> {
        Err(Self { check, detail: detail.into() })
    }
}
