//! The crate's error type.

use oct_core::text::{At, List};

/// Everything that can go wrong in perception, control and simulation.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// From oct-core (surfaces, scene rendering).
    #[error(transparent)]
    Core(#[from] oct_core::Error),
    /// From the surface encoder.
    #[error(transparent)]
    Encoder(#[from] oct_acenet::Error),
    /// From the kinematics.
    #[error(transparent)]
    Kinematics(#[from] oct_robot_kinematics::Error),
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
    /// A NaN or infinite value where a finite one is needed.
    #[error("{what} holds a non-finite value ({value}){}", At(.index))]
    NonFinite {
        /// What held the value.
        what: &'static str,
        /// Index of the first offending element (empty for a scalar).
        index: Vec<usize>,
        /// The value itself.
        value: f64,
    },
    /// A surface the tactile state needs is missing from the surface set.
    #[error("surface set has no object named `{0}`")]
    MissingObject(String),
    /// The surface encoder does not segment an object the tactile reading needs.
    #[error(
        "the encoder segments {}, without `{missing}` that the tactile reading needs \
         (set SimParams::tactile, or TactileParams' sheath_object / tissue_object, to its names)",
        List(.objects)
    )]
    EncoderObjects {
        /// The object the reading needs.
        missing: String,
        /// The encoder's objects.
        objects: Vec<String>,
    },
    /// Too little or degenerate data for a fit.
    #[error("cannot fit {what}: {reason}")]
    Fit {
        /// What.
        what: &'static str,
        /// Why.
        reason: String,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

pub(crate) fn param(name: &'static str, value: f64, ok: bool, reason: &'static str) -> Result<f64> {
    if value.is_finite() && ok {
        Ok(value)
    } else {
        Err(Error::InvalidParameter { name, value: value.to_string(), expected: reason.into() })
    }
}

pub(crate) fn finite(what: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() { Ok(value) } else { Err(Error::NonFinite { what, index: Vec::new(), value }) }
}
