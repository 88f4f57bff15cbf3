//! The crate's error type.

/// Everything that can stop the live loop.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// From oct-core (frames, files).
    #[error(transparent)]
    Core(#[from] oct_core::Error),
    /// From the stabiliser.
    #[error(transparent)]
    Denurd(#[from] oct_denurd::Error),
    /// From the surface encoder.
    #[error(transparent)]
    Encoder(#[from] oct_acenet::Error),
    /// From the tactile reading, the controller or the simulated robot.
    #[error(transparent)]
    Control(#[from] oct_control::Error),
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
    /// A file could not be read or written.
    #[error("I/O error on {}: {source}", .path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The frame source failed; the loop stopped commanding.
    #[error("the frame source failed after frame {frame}: {message}")]
    Source {
        /// Frames delivered before the failure.
        frame: u64,
        /// What went wrong.
        message: String,
    },
    /// The robot refused a command or stopped answering; the loop stopped commanding it.
    #[error("the robot did not take the command of frame {frame}: {message}; the pipeline stopped commanding it")]
    Robot {
        /// The frame whose command was refused.
        frame: u64,
        /// What the robot (or its transport) said.
        message: String,
    },
    /// A stage's thread ended without handing on its result (a panic in a user's stage).
    #[error("the {stage} stage stopped without a result (did it panic?); the pipeline stopped commanding")]
    StageDied {
        /// `acquisition`, `stabilisation` or `segmentation`.
        stage: &'static str,
    },
}

/// The crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

pub(crate) fn param(name: &'static str, value: impl std::fmt::Display, ok: bool, expected: &str) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(Error::InvalidParameter { name, value: value.to_string(), expected: expected.to_string() })
    }
}
