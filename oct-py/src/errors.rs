//! Our error types -> Python exceptions, with the same message.
//!
//! Bad input (a parameter, a shape, a non-finite pixel, a missing object) is a
//! `ValueError`; a file that cannot be read or written an `OSError`; a refused overwrite a
//! `FileExistsError`; everything else (a malformed file, a model folder that does not load,
//! a solver that did not converge) an `endoscopic_oct.OctError`.

use pyo3::PyErr;
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyFileExistsError, PyOSError, PyValueError};

create_exception!(
    endoscopic_oct,
    OctError,
    PyException,
    "An endoscopic-oct error that is neither bad input (ValueError) nor a file system failure (OSError): a malformed file, a model that does not load, a solver that did not converge."
);

/// Which Python exception an error becomes.
#[derive(Clone, Copy)]
pub enum Kind {
    /// `ValueError`.
    Value,
    /// `OSError`.
    Os,
    /// `FileExistsError`.
    Exists,
    /// `OctError`.
    Other,
}

fn make(kind: Kind, message: String) -> PyErr {
    match kind {
        Kind::Value => PyValueError::new_err(message),
        Kind::Os => PyOSError::new_err(message),
        Kind::Exists => PyFileExistsError::new_err(message),
        Kind::Other => OctError::new_err(message),
    }
}

fn core_kind(e: &oct_core::Error) -> Kind {
    use oct_core::Error as E;
    match e {
        E::Empty { .. }
        | E::ShapeMismatch { .. }
        | E::NonFinite { .. }
        | E::OutOfRange { .. }
        | E::InvalidParameter { .. } => Kind::Value,
        E::Io { .. } | E::NotAFile { .. } => Kind::Os,
        E::WouldOverwrite { .. } => Kind::Exists,
        E::InFile { source, .. } => core_kind(source),
        _ => Kind::Other,
    }
}

/// Turns a crate error into the Python exception of its kind (no GIL needed: the
/// exception is created lazily).
pub trait ToPyErr: Sized + std::fmt::Display {
    /// Which exception.
    fn kind(&self) -> Kind;
    /// The exception, with the error's message.
    fn to_py(self) -> PyErr {
        make(self.kind(), self.to_string())
    }
    /// The exception, with the error's message after `context: `.
    fn to_py_in(self, context: &str) -> PyErr {
        make(self.kind(), format!("{context}: {self}"))
    }
}

impl ToPyErr for oct_core::Error {
    fn kind(&self) -> Kind {
        core_kind(self)
    }
}

impl ToPyErr for oct_denurd::Error {
    fn kind(&self) -> Kind {
        use oct_denurd::Error as E;
        match self {
            E::Core(c) => core_kind(c),
            E::InvalidParameter { .. }
            | E::FrameShape { .. }
            | E::FrameTooSmall { .. }
            | E::ShapeMismatch { .. }
            | E::NonFinite { .. }
            | E::OutsideStack { .. } => Kind::Value,
            E::Io { .. } => Kind::Os,
            _ => Kind::Other,
        }
    }
}

fn acenet_kind(e: &oct_acenet::Error) -> Kind {
    use oct_acenet::Error as E;
    match e {
        E::Core(c) => core_kind(c),
        E::InvalidParameter { .. } | E::FrameShape { .. } | E::NonFinite { .. } => Kind::Value,
        E::Io { .. } => Kind::Os,
        _ => Kind::Other,
    }
}

impl ToPyErr for oct_acenet::Error {
    fn kind(&self) -> Kind {
        acenet_kind(self)
    }
}

fn kinematics_kind(e: &oct_robot_kinematics::Error) -> Kind {
    use oct_robot_kinematics::Error as E;
    match e {
        E::InvalidParameter { .. } | E::Length { .. } | E::NonFinite { .. } => Kind::Value,
        _ => Kind::Other,
    }
}

impl ToPyErr for oct_robot_kinematics::Error {
    fn kind(&self) -> Kind {
        kinematics_kind(self)
    }
}

impl ToPyErr for oct_control::Error {
    fn kind(&self) -> Kind {
        use oct_control::Error as E;
        match self {
            E::Core(c) => core_kind(c),
            E::Encoder(a) => acenet_kind(a),
            E::Kinematics(k) => kinematics_kind(k),
            E::InvalidParameter { .. } | E::NonFinite { .. } | E::MissingObject(_) => Kind::Value,
            _ => Kind::Other,
        }
    }
}

impl ToPyErr for oct_pipeline::Error {
    fn kind(&self) -> Kind {
        use oct_pipeline::Error as E;
        match self {
            E::Core(c) => core_kind(c),
            E::Denurd(d) => d.kind(),
            E::Encoder(a) => acenet_kind(a),
            E::Control(c) => c.kind(),
            E::InvalidParameter { .. } => Kind::Value,
            E::Io { .. } => Kind::Os,
            _ => Kind::Other,
        }
    }
}

/// `result.py()?`: a crate result as a Python result.
pub trait PyResultExt<T> {
    /// The value, or the error as its Python exception.
    fn py(self) -> pyo3::PyResult<T>;
}

impl<T, E: ToPyErr> PyResultExt<T> for Result<T, E> {
    fn py(self) -> pyo3::PyResult<T> {
        self.map_err(ToPyErr::to_py)
    }
}
