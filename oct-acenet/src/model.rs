//! [`ModelSpec`]: the model names a user types (`--model` of the command lines, `model=` of
//! the Python package), parsed once and opened as one boxed [`SurfaceEncoder`].
//!
//! | name | encoder |
//! |---|---|
//! | `oct`, `ivus` | the shipped ACE-Net ([`AceNetEncoder::shipped_on`]) |
//! | `oct-catheter` | the shipped catheter-trained OCT model ([`AceNetEncoder::shipped_catheter_on`]) |
//! | `classical` | [`PathSearchEncoder`] with default parameters (sheath + tissue) |
//! | `classical-ivus` | [`IvusPathSearchEncoder`] with default parameters (the five IVUS objects) |
//! | `guided:M` | the OCT model `M` (`oct`, `oct-catheter` or a folder) refined by the path search in a corridor ([`GuidedEncoder`]) |
//! | anything else | a model folder: a network (`config.json` + `model.bpk`, [`AceNetEncoder::load`]) or a calibrated classical encoder (`classical.json`, [`crate::calibrate`]) |
//!
//! ```
//! use oct_acenet::ModelSpec;
//! let spec: ModelSpec = "guided:oct-catheter".parse()?;
//! assert!(spec.is_learned());
//! assert_eq!(spec.to_string(), "guided:oct-catheter");
//! let mut enc = "classical".parse::<ModelSpec>()?.open(&burn::prelude::Device::flex(), 16)?;
//! assert_eq!(enc.objects(), ["sheath", "tissue"]);
//! # Ok::<(), oct_acenet::Error>(())
//! ```

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use burn::prelude::Device;

use oct_core::text::List;

use crate::data::Task;
use crate::metrics::SheathTissue;
use crate::{
    AceNetEncoder, Error, GuidedEncoder, IvusPathSearchEncoder, PathSearchEncoder, PathSearchParams, Result,
    SurfaceEncoder,
};

/// A model named by the user; see the [module docs](self) for the names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ModelSpec {
    /// The shipped ACE-Net for a task (`oct`, `ivus`).
    Shipped(Task),
    /// The shipped catheter-trained OCT model (`oct-catheter`).
    ShippedCatheter,
    /// A model folder written by [`AceNetEncoder::save`] or `train-acenet`.
    Folder(PathBuf),
    /// The OCT path search with default parameters (`classical`).
    Classical,
    /// The IVUS path search with default parameters (`classical-ivus`).
    ClassicalIvus,
    /// A learned OCT model refined by the path search (`guided:M`).
    Guided(Box<ModelSpec>),
}

/// The names [`ModelSpec`] knows, for messages.
pub const MODEL_NAMES: &str = "oct, ivus, oct-catheter, classical, classical-ivus, guided:M or a model folder";

impl FromStr for ModelSpec {
    type Err = Error;

    /// Parses a name. A folder name is not checked here ([`ModelSpec::open`] reads it); an
    /// empty name, `guided:` without a model, a guided classical or a nested guide is refused.
    fn from_str(s: &str) -> Result<Self> {
        let refuse =
            |expected: &str| Error::InvalidParameter { name: "model", value: s.into(), expected: expected.into() };
        Ok(match s {
            "" => return Err(refuse(MODEL_NAMES)),
            "oct" => Self::Shipped(Task::Oct),
            "ivus" => Self::Shipped(Task::Ivus),
            "oct-catheter" => Self::ShippedCatheter,
            "classical" => Self::Classical,
            "classical-ivus" => Self::ClassicalIvus,
            _ => match s.strip_prefix("guided:") {
                Some(inner) => {
                    let inner: ModelSpec = inner.parse().map_err(|_| refuse("guided:M with M an OCT model"))?;
                    if !inner.is_learned() || matches!(inner, Self::Guided(_)) {
                        return Err(refuse(
                            "guided:M with M a learned OCT model (oct, oct-catheter or a network folder)",
                        ));
                    }
                    Self::Guided(Box::new(inner))
                }
                None => Self::Folder(PathBuf::from(s)),
            },
        })
    }
}

impl fmt::Display for ModelSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Shipped(t) => f.write_str(t.name()),
            Self::ShippedCatheter => f.write_str("oct-catheter"),
            Self::Folder(d) => write!(f, "{}", d.display()),
            Self::Classical => f.write_str("classical"),
            Self::ClassicalIvus => f.write_str("classical-ivus"),
            Self::Guided(m) => write!(f, "guided:{m}"),
        }
    }
}

impl ModelSpec {
    /// The OCT segmentation a user gets when naming none (`oct-segment`, the Python
    /// `Segmenter`): the classical encoder, which scores best on every held-out style of
    /// `docs/acenet.md` (on clinical-style frames at 832 x 512, 1.5 / 1.3 px sheath /
    /// tissue against the shipped ACE-Net's 9.3 / 67.8).
    pub fn default_oct() -> Self {
        Self::Classical
    }

    /// Whether the model is a network (it then runs on a Burn device): not the classical
    /// names, nor a calibrated classical folder.
    pub fn is_learned(&self) -> bool {
        match self {
            Self::Classical | Self::ClassicalIvus => false,
            Self::Folder(dir) => !crate::calibrate::is_classical_folder(dir),
            _ => true,
        }
    }

    /// Opens the encoder. Networks go to `device` (the classical encoders ignore it);
    /// `corridor` (px) is the guided search's, unused otherwise.
    ///
    /// A folder that does not exist gives [`Error::InvalidParameter`] naming it and listing
    /// the other names, one that is not a model folder [`Error::Model`]; a guided model
    /// whose objects have no sheath and tissue (or mucosa) surface, an IVUS one say, is
    /// refused before any frame.
    pub fn open(&self, device: &Device, corridor: usize) -> Result<Box<dyn SurfaceEncoder>> {
        Ok(match self {
            Self::Classical => Box::new(PathSearchEncoder::new(PathSearchParams::default())?),
            Self::Folder(dir) if crate::calibrate::is_classical_folder(dir) => {
                Box::new(PathSearchEncoder::new(crate::calibrate::load_params(dir)?)?)
            }
            Self::ClassicalIvus => Box::new(IvusPathSearchEncoder::default()),
            Self::Guided(inner) => {
                let prior = inner.open(device, corridor)?;
                let objects = prior.objects();
                if !SheathTissue::fits(&objects) {
                    return Err(Error::InvalidParameter {
                        name: "model",
                        value: self.to_string(),
                        expected: format!(
                            "a guided model needs a sheath and a tissue (or mucosa) surface; {inner} gives {}",
                            List(&objects)
                        ),
                    });
                }
                Box::new(GuidedEncoder::new(prior, PathSearchParams::default(), corridor)?)
            }
            Self::Shipped(_) | Self::ShippedCatheter | Self::Folder(_) => Box::new(self.open_acenet(device)?),
        })
    }

    /// The ACE-Net of a learned name (`oct`, `ivus`, `oct-catheter`, a folder) as the
    /// network itself, with its configuration and weights (to fine-tune from, say).
    /// Refused: a classical or guided name, and what [`ModelSpec::open`] refuses.
    pub fn open_acenet(&self, device: &Device) -> Result<AceNetEncoder> {
        match self {
            Self::Shipped(task) => AceNetEncoder::shipped_on(*task, device),
            Self::ShippedCatheter => AceNetEncoder::shipped_catheter_on(device),
            Self::Folder(dir) => {
                if !dir.is_dir() {
                    // A name that is neither a model nor a folder: most often a typo.
                    return Err(Error::InvalidParameter {
                        name: "model",
                        value: dir.display().to_string(),
                        expected: format!("one of {MODEL_NAMES} (no such folder)"),
                    });
                }
                if crate::calibrate::is_classical_folder(dir) {
                    return Err(Error::InvalidParameter {
                        name: "model",
                        value: dir.display().to_string(),
                        expected: "a network; this folder is a calibrated classical encoder".into(),
                    });
                }
                AceNetEncoder::load(dir, device)
            }
            Self::Classical | Self::ClassicalIvus | Self::Guided(_) => Err(Error::InvalidParameter {
                name: "model",
                value: self.to_string(),
                expected: "a learned model: oct, ivus, oct-catheter or a model folder".into(),
            }),
        }
    }
}
