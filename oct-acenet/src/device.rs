//! Which Burn backend the networks run on: [`DeviceChoice`], which lives in `oct-nn` with
//! the other Burn tooling the crates share, re-exported here where programs have always
//! found it.
//!
//! ```
//! use oct_acenet::device::DeviceChoice;
//!
//! let device = "cpu".parse::<DeviceChoice>()?.device()?;
//! # let _ = device;
//! # Ok::<(), oct_acenet::Error>(())
//! ```

pub use oct_nn::device::{DeviceChoice, DeviceError};

impl From<DeviceError> for crate::Error {
    fn from(e: DeviceError) -> Self {
        crate::Error::Device { device: e.device, reason: e.reason }
    }
}
