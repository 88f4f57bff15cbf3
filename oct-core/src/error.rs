//! The crate's error type.

use std::path::PathBuf;

use crate::text::{At, Shape};

/// Everything that can go wrong in `oct-core`.
///
/// Library code never panics on user data: every bad shape, non-finite pixel, hostile file
/// or absurd parameter ends up here with enough context to say what and where.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An array had no elements along some axis.
    #[error("{what} is empty (shape {})", Shape(.shape))]
    Empty {
        /// What was empty.
        what: &'static str,
        /// The shape that was given.
        shape: Vec<usize>,
    },
    /// Two things that must agree in size did not.
    #[error("shape mismatch for {what}: expected {}, got {}", Shape(.expected), Shape(.got))]
    ShapeMismatch {
        /// What was checked.
        what: &'static str,
        /// The expected shape.
        expected: Vec<usize>,
        /// The shape that was given.
        got: Vec<usize>,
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
    /// A finite value too large in magnitude for the computations downstream.
    #[error(
        "{what} holds {value:e}{}: finite, but beyond the supported magnitude {limit:e} \
         (rescale the data, e.g. to dB or to the detector's counts)",
        At(.index)
    )]
    OutOfRange {
        /// What held the value.
        what: &'static str,
        /// Multi-dimensional index of the first offending element.
        index: Vec<usize>,
        /// The value itself.
        value: f32,
        /// The largest magnitude accepted.
        limit: f32,
    },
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
    /// An I/O error, with the file it concerned.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A writer refused to replace an existing file.
    #[error("{path} already exists and is not replaced")]
    WouldOverwrite {
        /// The existing file.
        path: PathBuf,
    },
    /// A file is malformed: what is wrong and the byte offset where it was found.
    #[error("malformed {format} file {path} at byte {offset}: {reason}")]
    Format {
        /// "NPY", "TIFF", "raw", ...
        format: &'static str,
        /// The file.
        path: PathBuf,
        /// Byte offset of the problem (0 when not known more precisely).
        offset: u64,
        /// What is wrong.
        reason: String,
    },
    /// A file's header claims more data than the reader is allowed to allocate.
    #[error(
        "{path}: {what} would need {claimed} bytes, above the limit of {limit} bytes \
         (raise `ReadLimits::{field}` to read it)"
    )]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// What the bytes are for (the array, a page, the file).
        what: String,
        /// Bytes the header asks for.
        claimed: u128,
        /// The reader's limit.
        limit: u64,
        /// The [`crate::io::ReadLimits`] field that sets the limit.
        field: &'static str,
    },
    /// What a file holds is unusable (a non-finite or absurd pixel, a wrong rank): the
    /// error, with the file it came from.
    #[error("{path}: {source}")]
    InFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with its content.
        #[source]
        source: Box<Error>,
    },
    /// A file named inside a folder resolves to a place outside it.
    #[error("{path} resolves to {resolved}, outside its folder {folder}: refused")]
    OutsideFolder {
        /// The path as named.
        path: PathBuf,
        /// Where it resolves to.
        resolved: PathBuf,
        /// The folder it must stay in.
        folder: PathBuf,
    },
    /// A path given to a reader is not a regular file.
    #[error("{path} is a {kind}, not a regular file: readers only read regular files, so a read stays bounded")]
    NotAFile {
        /// The path.
        path: PathBuf,
        /// What it is instead.
        kind: &'static str,
    },
    /// A file is shorter than its header says.
    #[error("{path} is truncated: header needs {needed} bytes of data from byte {offset}, file has {available}")]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Where the data starts.
        offset: u64,
        /// Bytes needed.
        needed: u64,
        /// Bytes present after `offset`.
        available: u64,
    },
    /// The file's element type is not the one asked for or not supported.
    #[error("{path}: unsupported or unexpected data type {found}; {expected}")]
    DType {
        /// The file.
        path: PathBuf,
        /// What the file holds.
        found: String,
        /// What is supported / expected.
        expected: String,
    },
    /// An error from the PNG encoder.
    #[error("PNG file {path}: {reason}")]
    Png {
        /// The file.
        path: PathBuf,
        /// The encoder's message.
        reason: String,
    },
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub(crate) fn param(name: &'static str, value: impl std::fmt::Display, reason: impl Into<String>) -> Self {
        Error::InvalidParameter { name, value: value.to_string(), expected: reason.into() }
    }

    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }
}
