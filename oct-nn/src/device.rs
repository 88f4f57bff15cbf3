//! Which Burn backend the networks of every crate run on, named as on a command line:
//! `cpu`, `cuda[:N]` or `wgpu[:N]` ([`DeviceChoice`]). The `cuda` and `wgpu` cargo
//! features of this crate build the GPU backends in.
//!
//! ```
//! use oct_nn::device::DeviceChoice;
//!
//! let choice: DeviceChoice = "cpu".parse()?;
//! let device = choice.device()?; // checked by running one small operation on it
//! assert!("tpu:0".parse::<DeviceChoice>().is_err());
//! # Ok::<(), oct_nn::device::DeviceError>(())
//! ```

use std::fmt;
use std::str::FromStr;

use burn::prelude::*;

/// A device that cannot be used: a malformed name, a backend this binary was built
/// without, or a GPU that did not start.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceError {
    /// The device as named.
    pub device: String,
    /// Why it cannot be used.
    pub reason: String,
}

impl fmt::Display for DeviceError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "device `{}`: {}", self.device, self.reason)
    }
}

impl std::error::Error for DeviceError {}

type Error = DeviceError;

/// A Burn device named on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DeviceChoice {
    /// Burn's flex backend on the CPU (always built in).
    #[default]
    Cpu,
    /// CUDA device `N` (needs the `cuda` cargo feature).
    Cuda(usize),
    /// wgpu: discrete GPU `N`, or the best adapter when `None` (needs the `wgpu` feature).
    Wgpu(Option<usize>),
}

impl FromStr for DeviceChoice {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self, Error> {
        let bad = |reason: &str| DeviceError { device: s.to_string(), reason: reason.to_string() };
        let (kind, index) = match s.split_once(':') {
            Some((k, i)) => {
                let n = i.parse::<usize>().map_err(|_| bad("the index after `:` must be a number, as in cuda:0"))?;
                (k, Some(n))
            }
            None => (s, None),
        };
        match (kind.to_ascii_lowercase().as_str(), index) {
            ("cpu" | "flex", None) => Ok(Self::Cpu),
            ("cuda", i) => Ok(Self::Cuda(i.unwrap_or(0))),
            ("wgpu", i) => Ok(Self::Wgpu(i)),
            _ => Err(bad("expected cpu, cuda[:N] or wgpu[:N]")),
        }
    }
}

impl fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Cpu => f.write_str("cpu (flex)"),
            Self::Cuda(i) => write!(f, "cuda:{i}"),
            Self::Wgpu(Some(i)) => write!(f, "wgpu:{i}"),
            Self::Wgpu(None) => f.write_str("wgpu (best adapter)"),
        }
    }
}

impl DeviceChoice {
    /// The Burn device, checked by running one small operation on it: a backend this binary
    /// was built without, or a GPU that is not there, is an error that says which and how
    /// to get it, not a panic deep inside the first network call.
    pub fn device(self) -> Result<Device, Error> {
        let device = match self {
            Self::Cpu => return Ok(Device::flex()),
            Self::Cuda(i) => cuda(i)?,
            Self::Wgpu(i) => wgpu(i)?,
        };
        probe(&device).map_err(|why| DeviceError {
            device: self.to_string(),
            reason: format!("the device did not start ({why})"),
        })?;
        Ok(device)
    }
}

#[cfg(feature = "cuda")]
fn cuda(i: usize) -> Result<Device, Error> {
    Ok(Device::cuda(i))
}

#[cfg(not(feature = "cuda"))]
fn cuda(i: usize) -> Result<Device, Error> {
    Err(DeviceError {
        device: format!("cuda:{i}"),
        reason: "this binary was built without CUDA; rebuild with `--features cuda` (for example \
                 `cargo run --release --features cuda --example train-acenet -- --device cuda:0`)"
            .into(),
    })
}

#[cfg(feature = "wgpu")]
fn wgpu(i: Option<usize>) -> Result<Device, Error> {
    use burn::tensor::DeviceKind;
    Ok(Device::wgpu(i.map_or(DeviceKind::DefaultDevice, DeviceKind::DiscreteGpu)))
}

#[cfg(not(feature = "wgpu"))]
fn wgpu(i: Option<usize>) -> Result<Device, Error> {
    Err(DeviceError {
        device: i.map_or("wgpu".to_string(), |i| format!("wgpu:{i}")),
        reason: "this binary was built without wgpu; rebuild with `--features wgpu`".into(),
    })
}

/// Runs one tiny operation on `device`, turning a backend's panic (no driver, no such GPU)
/// into an error message.
fn probe(device: &Device) -> Result<(), String> {
    let dev = device.clone();
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let result = std::panic::catch_unwind(move || {
        let x = Tensor::<1>::from_floats([1.0, 2.0], &dev);
        (x.clone() * x).sum().into_scalar::<f32>()
    });
    std::panic::set_hook(hook);
    match result {
        Ok(v) if (v - 5.0).abs() < 1e-4 => Ok(()),
        Ok(v) => Err(format!("1 + 4 came out as {v}")),
        Err(e) => Err(e
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "the backend panicked".into())),
    }
}
