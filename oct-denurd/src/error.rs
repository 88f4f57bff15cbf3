//! The crate's error type.

use oct_core::text::{At, Shape};

/// Everything that can go wrong in `oct-denurd`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An error from `oct-core` (shapes, non-finite pixels, I/O, ...).
    #[error(transparent)]
    Core(#[from] oct_core::Error),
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
    /// A frame whose shape differs from the stream's.
    #[error(
        "frame {frame} is {} (A-lines x depth), unlike the stream's first frame, {}: \
         every frame of a stream must have the same size",
        Shape(.got),
        Shape(.expected)
    )]
    FrameShape {
        /// Index of the offending frame in the stream.
        frame: usize,
        /// The stream's frame shape.
        expected: [usize; 2],
        /// The frame's shape.
        got: [usize; 2],
    },
    /// A frame too small to be stabilised.
    #[error(
        "frame {frame} is {} (A-lines x depth): the stabiliser needs at least {} \
         (A-lines for the correlation patch, depth samples to correlate along); check the axis order",
        Shape(.got),
        Shape(.min)
    )]
    FrameTooSmall {
        /// Index of the frame.
        frame: usize,
        /// Its `(A-lines, depth)`.
        got: [usize; 2],
        /// The least `(A-lines, depth)` accepted.
        min: [usize; 2],
    },
    /// Two inputs that must agree in shape did not.
    #[error("shape mismatch for {what}: expected {}, got {}", Shape(.expected), Shape(.got))]
    ShapeMismatch {
        /// What was checked.
        what: &'static str,
        /// The expected shape.
        expected: Vec<usize>,
        /// The shape that was given.
        got: Vec<usize>,
    },
    /// Network weights or configuration that could not be read, or do not fit the network.
    #[error("model {path}: {reason}")]
    Model {
        /// The file (or `<shipped ...>` for embedded weights).
        path: String,
        /// What went wrong, naming the tensor or field that did not match.
        reason: String,
    },
    /// An I/O error on a file the crate wrote or read.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A reference stack whose ruler was not found, or did not fit, in enough entries.
    #[error(
        "ruler found and fitted in {calibrated} of {entries} reference entries (quality {quality:.2}, \
         at least {min_quality:.2} needed): check that the ruler is in view below the sheath in \
         every frame, or lower RulerModel::min_quality"
    )]
    RulerNotFound {
        /// Entries calibrated by their own ruler.
        calibrated: usize,
        /// Entries in the stack.
        entries: usize,
        /// `calibrated / entries`.
        quality: f64,
        /// The least quality accepted.
        min_quality: f64,
    },
    /// A lens position outside the reference stack's recorded travel.
    #[error(
        "lens position {position_m} m is outside the reference stack, recorded from {first_m} m to \
         {last_m} m (one entry spacing of slack at each end)"
    )]
    OutsideStack {
        /// The position asked for.
        position_m: f64,
        /// Position of the first entry.
        first_m: f64,
        /// Position of the last entry.
        last_m: f64,
    },
    /// A saved reference stack that cannot be used.
    #[error("reference stack {path}: {reason}")]
    StackFile {
        /// The file.
        path: String,
        /// What is wrong, naming the field.
        reason: String,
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
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub(crate) fn param(name: &'static str, value: impl std::fmt::Display, reason: impl Into<String>) -> Self {
        Error::InvalidParameter { name, value: value.to_string(), expected: reason.into() }
    }

    #[cfg_attr(not(feature = "nn"), allow(dead_code))]
    pub(crate) fn model(path: impl std::fmt::Display, reason: impl Into<String>) -> Self {
        Error::Model { path: path.to_string(), reason: reason.into() }
    }
}

/// Refuses the first NaN or infinite element of `a` (in logical, row-major order) with
/// [`Error::NonFinite`] naming its index.
pub(crate) fn check_finite<S, D>(what: &'static str, a: &ndarray::ArrayBase<S, D>) -> Result<()>
where
    S: ndarray::Data<Elem = f32>,
    D: ndarray::Dimension,
{
    match a.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        None => Ok(()),
        Some((flat, v)) => {
            let mut index = vec![0; a.ndim()];
            let mut rest = flat;
            for (k, &len) in a.shape().iter().enumerate().rev() {
                index[k] = rest % len.max(1);
                rest /= len.max(1);
            }
            Err(Error::NonFinite { what, index, value: f64::from(*v) })
        }
    }
}

/// Refuses a NaN or infinite scalar with [`Error::NonFinite`].
pub(crate) fn check_finite_scalar(what: &'static str, v: f64) -> Result<()> {
    if v.is_finite() { Ok(()) } else { Err(Error::NonFinite { what, index: Vec::new(), value: v }) }
}
