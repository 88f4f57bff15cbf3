//! When a training run stops: [`Budget`], shared by the ACE-Net trainer
//! (`oct_acenet::fit`) and the De-NURD branch trainer (`oct_denurd::cnn::fit`).

use crate::params::{Check, Checked};
use crate::{Error, Result};

/// Longest time budget accepted: 10 000 minutes (about a week).
pub const MAX_MINUTES: f64 = 10_000.0;

/// When a run stops: at the first limit reached, a resumed run's earlier part included.
/// With the `serde` feature it serialises as `{"minutes": .., "steps": ..}`.
///
/// ```
/// use oct_core::budget::Budget;
/// let b = Budget { minutes: Some(10.0), steps: Some(1000) };
/// assert_eq!(b.fraction(250, 1.0), 0.25); // the steps are the nearer limit
/// assert!(!b.spent(999, 9.9) && b.spent(1000, 1.0) && b.spent(10, 10.0));
/// assert!(Budget { minutes: None, steps: None }.check().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Budget {
    /// Wall-clock minutes of training in total.
    pub minutes: Option<f64>,
    /// Optimisation steps in total.
    pub steps: Option<u64>,
}

impl Budget {
    /// A time budget.
    pub fn minutes(minutes: f64) -> Self {
        Self { minutes: Some(minutes), steps: None }
    }

    /// A step budget (reproducible runs, tests).
    pub fn steps(steps: u64) -> Self {
        Self { minutes: None, steps: Some(steps) }
    }

    /// At least one limit; minutes in `(0, MAX_MINUTES]`; steps at least 1.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }

    /// The fraction spent after `step` steps and `minutes` minutes: the larger of the two
    /// limits' fractions (0 for a limit not set; passes 1 once a limit is passed).
    pub fn fraction(&self, step: u64, minutes: f64) -> f64 {
        let t = self.minutes.map_or(0.0, |m| minutes / m);
        let s = self.steps.map_or(0.0, |n| step as f64 / n as f64);
        t.max(s)
    }

    /// Whether a limit is reached.
    pub fn spent(&self, step: u64, minutes: f64) -> bool {
        self.minutes.is_some_and(|m| minutes >= m) || self.steps.is_some_and(|s| step >= s)
    }
}

impl Check for Budget {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        match (self.minutes, self.steps) {
            (None, None) => Err(Error::param("budget", "no limit", "give minutes, steps or both")),
            (Some(m), _) if !(m > 0.0 && m <= MAX_MINUTES) => {
                Err(Error::param("budget.minutes", m, format!("must be in (0, {MAX_MINUTES}]")))
            }
            (_, Some(0)) => Err(Error::param("budget.steps", 0, "must be >= 1")),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearer_limit_decides() {
        let both = Budget { minutes: Some(2.0), steps: Some(100) };
        assert_eq!(both.fraction(10, 1.0), 0.5);
        assert_eq!(both.fraction(80, 1.0), 0.8);
        assert!(both.fraction(200, 0.0) > 1.0, "the fraction passes 1 with the limit");
        assert!(!both.spent(99, 1.99) && both.spent(100, 0.0) && both.spent(0, 2.0));
        assert_eq!(Budget::minutes(4.0).fraction(1_000_000, 1.0), 0.25, "no step limit");
        assert_eq!(Budget::steps(10).fraction(5, 1e9), 0.5, "no time limit");
        for bad in [
            Budget { minutes: None, steps: None },
            Budget::minutes(0.0),
            Budget::minutes(-1.0),
            Budget::minutes(f64::NAN),
            Budget::minutes(f64::INFINITY),
            Budget::minutes(MAX_MINUTES * 2.0),
            Budget::steps(0),
        ] {
            assert!(matches!(bad.check(), Err(Error::InvalidParameter { .. })), "{bad:?}");
        }
        assert!(both.check().is_ok() && Budget::minutes(MAX_MINUTES).check().is_ok());
    }
}
