//! The crate's error type.

use oct_core::text::{At, Shape};

/// Everything that can go wrong in surface encoding.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An error from oct-core (frame checks, surface construction).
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
    /// The frame does not fit the encoder (too small, band outside the frame, ...).
    #[error("frame {} does not fit: {reason}", Shape(&[.got.0, .got.1]))]
    FrameShape {
        /// `(n_alines, depth)` given.
        got: (usize, usize),
        /// Why.
        reason: String,
    },
    /// An annotation file could not be read or does not make sense.
    #[error("annotation {file}: {reason}")]
    Annotation {
        /// The file (or `<memory>`).
        file: String,
        /// What is wrong, with the shape index where it applies.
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
    /// A network configuration that does not fit together.
    #[error("invalid network configuration `{name}` = {value}: {reason}")]
    Config {
        /// Field name.
        name: &'static str,
        /// The value given.
        value: usize,
        /// What it must satisfy.
        reason: String,
    },
    /// A model folder or weights file that cannot be used: missing, corrupt, or made for
    /// another configuration (the message names what did not match).
    #[error("model {path}: {reason}")]
    Model {
        /// The file or folder.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// A site's federated update was refused; the other sites' updates are unaffected.
    #[error("update from site `{site}` refused: {}{reason}", tensor.as_ref().map_or(String::new(), |t| format!("tensor `{t}` ")))]
    BadUpdate {
        /// The site that sent it.
        site: String,
        /// The first tensor at fault (`None` when the update as a whole is wrong: its
        /// sample count, a second update from one site).
        tensor: Option<String>,
        /// What is wrong.
        reason: String,
    },
    /// No update of a round could be used.
    #[error("no valid update this round: {reasons}")]
    NoValidUpdates {
        /// Every refusal, joined.
        reasons: String,
    },
    /// A Burn device that cannot be used: an unknown name, a backend this build lacks, or a
    /// GPU that did not start.
    #[error("device `{device}`: {reason}")]
    Device {
        /// The device as named.
        device: String,
        /// Why it cannot be used.
        reason: String,
    },
    /// An I/O error with the file it concerns.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

#[cfg(feature = "nn")]
impl Error {
    pub(crate) fn config(name: &'static str, value: usize, reason: impl Into<String>) -> Self {
        Self::Config { name, value, reason: reason.into() }
    }

    pub(crate) fn model(path: impl AsRef<std::path::Path>, reason: impl Into<String>) -> Self {
        Self::Model { path: path.as_ref().display().to_string(), reason: reason.into() }
    }
}

/// `Result` with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
