//! Weight files checked against the network they are for, before Burn loads them.
//!
//! [`load_into`] reads a burnpack file's tensor index and values, compares every tensor
//! with the network's own (names, shapes, data types) and checks every value: finite, and
//! no larger in magnitude than [`MAX_WEIGHT_MAGNITUDE`]. A file that fails is refused with a
//! [`WeightsError`] naming the first tensor at fault, in words, rather than being loaded
//! and blamed later on the frames it cannot segment.
//!
//! ```
//! use burn::nn::{Linear, LinearConfig};
//! use burn::prelude::*;
//! use oct_nn::weights::{WeightsError, load_into, to_bytes};
//!
//! let device = Device::flex();
//! let net: Linear = LinearConfig::new(4, 2).init(&device);
//! let bytes = to_bytes(&net)?;
//! let back: Linear = load_into(LinearConfig::new(4, 2).init(&device), &bytes)?;
//! // Weights of another shape name the tensor and both shapes.
//! let err = load_into(LinearConfig::new(3, 2).init(&device), &bytes).unwrap_err();
//! assert!(matches!(err, WeightsError::Shape { ref tensor, .. } if tensor == "weight"));
//! # Ok::<(), WeightsError>(())
//! ```

use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, DType};

/// Largest magnitude a stored weight may have. Trained weights and BatchNorm statistics
/// of these networks stay below 1e3; a value above 1e6 cannot come from training on
/// frames in 0..1 and makes every activation overflow or vanish in float32.
pub const MAX_WEIGHT_MAGNITUDE: f32 = 1e6;

/// Why a weight file does not fit its network.
#[derive(Debug, Clone, PartialEq)]
pub enum WeightsError {
    /// Not a burnpack file this version can read (or its tensor index is damaged).
    Unreadable(String),
    /// The network has a tensor the file lacks.
    Missing {
        /// The tensor's path in the network (`backbone.0.conv.weight`).
        tensor: String,
    },
    /// The file has a tensor the network does not.
    Unexpected {
        /// The tensor's path in the file.
        tensor: String,
    },
    /// A tensor of another shape: the file was trained with another configuration.
    Shape {
        /// The tensor.
        tensor: String,
        /// Its shape in the network the configuration builds.
        expected: Vec<usize>,
        /// Its shape in the file.
        found: Vec<usize>,
        /// How many other tensors also differ.
        others: usize,
    },
    /// A tensor stored in another data type.
    DType {
        /// The tensor.
        tensor: String,
        /// The network's data type.
        expected: String,
        /// The file's.
        found: String,
    },
    /// A value that is NaN or infinite.
    NonFinite {
        /// The tensor.
        tensor: String,
        /// The value's flat index in it.
        index: usize,
    },
    /// A finite value above [`MAX_WEIGHT_MAGNITUDE`] in magnitude.
    Magnitude {
        /// The tensor.
        tensor: String,
        /// The value's flat index in it.
        index: usize,
        /// The value.
        value: f32,
    },
}

impl std::fmt::Display for WeightsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Unreadable(why) => write!(f, "not a weights file this version reads: {why}"),
            Self::Missing { tensor } => write!(f, "tensor `{tensor}` is missing (the config's network has it)"),
            Self::Unexpected { tensor } => {
                write!(f, "tensor `{tensor}` is not part of the network the config describes")
            }
            Self::Shape { tensor, expected, found, others } => {
                write!(f, "tensor `{tensor}` has shape {found:?}, the config's network {expected:?}")?;
                if *others > 0 {
                    write!(f, " ({others} more tensors differ: weights trained with another config.json?)")?;
                }
                Ok(())
            }
            Self::DType { tensor, expected, found } => {
                write!(f, "tensor `{tensor}` is stored as {found}, the network uses {expected}")
            }
            Self::NonFinite { tensor, index } => {
                write!(f, "tensor `{tensor}` holds a non-finite value at index {index}")
            }
            Self::Magnitude { tensor, index, value } => write!(
                f,
                "tensor `{tensor}` holds {value:e} at index {index}, above the {MAX_WEIGHT_MAGNITUDE:e} \
                 no trained float32 weight reaches"
            ),
        }
    }
}

impl std::error::Error for WeightsError {}

/// A tensor of a burnpack buffer: its name, data type, shape and raw bytes.
struct Entry {
    name: String,
    dtype: DType,
    shape: Vec<usize>,
    bytes: Bytes,
}

fn entries(bytes: Bytes) -> Result<Vec<Entry>, WeightsError> {
    let reader = burn_pack::Reader::from_bytes(bytes).map_err(|e| WeightsError::Unreadable(plain(&e.to_string())))?;
    let tensors = reader.into_tensors().map_err(|e| WeightsError::Unreadable(plain(&e.to_string())))?;
    tensors
        .into_iter()
        .map(|t| {
            let (name, dtype, shape, _, bytes) =
                t.into_parts().map_err(|e| WeightsError::Unreadable(plain(&e.to_string())))?;
            Ok(Entry { name, dtype, shape: shape.to_vec(), bytes })
        })
        .collect()
}

/// The words of a decoder's message without its Debug wrapping
/// (`Semantic(None, "unknown variant `Q99`")` becomes `unknown variant `Q99``).
fn plain(message: &str) -> String {
    match (message.find('"'), message.rfind('"')) {
        (Some(a), Some(b)) if b > a => {
            let head = message[..a].rsplit_once(": ").map_or("", |(h, _)| h);
            let inner = &message[a + 1..b];
            if head.is_empty() { inner.to_string() } else { format!("{head}: {inner}") }
        }
        _ => message.to_string(),
    }
}

/// The burnpack bytes of `module`'s parameters (what `model.bpk` holds).
pub fn to_bytes<M: Module>(module: &M) -> Result<Vec<u8>, WeightsError> {
    let bytes = module.clone().into_record().into_bytes().map_err(|e| WeightsError::Unreadable(e.to_string()))?;
    Ok(bytes.to_vec())
}

/// Checks the burnpack `bytes` against `skeleton` (the network the config builds: its
/// tensor names, shapes and data types) and every stored value, then loads them into it.
pub fn load_into<M: Module>(skeleton: M, bytes: &[u8]) -> Result<M, WeightsError> {
    check(&skeleton, bytes)?;
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes.to_vec()))
        .map_err(|e| WeightsError::Unreadable(plain(&e.to_string())))?;
    // Everything Burn checks was checked above; a refusal here is Burn's own wording.
    skeleton.try_load_record(record).map_err(|e| WeightsError::Unreadable(plain(&e.to_string())))
}

/// [`load_into`]'s checks alone. Takes [`crate::global_section`] (not reentrant: do not
/// call it from inside the section).
pub fn check<M: Module>(skeleton: &M, bytes: &[u8]) -> Result<(), WeightsError> {
    let found = entries(Bytes::from_bytes_vec(bytes.to_vec()))?;
    // The skeleton's parameters are drawn to learn their names and shapes: inside the
    // global section, so the draws never fall between another thread's seed and its
    // initialisation (`crate::initialise`).
    let expected = entries(Bytes::from_bytes_vec(crate::global_section(|| to_bytes(skeleton))?))?;
    for e in &expected {
        if !found.iter().any(|f| f.name == e.name) {
            return Err(WeightsError::Missing { tensor: e.name.clone() });
        }
    }
    let mut shape_errors = Vec::new();
    for f in &found {
        let Some(e) = expected.iter().find(|e| e.name == f.name) else {
            return Err(WeightsError::Unexpected { tensor: f.name.clone() });
        };
        if e.shape != f.shape {
            shape_errors.push((f.name.clone(), e.shape.clone(), f.shape.clone()));
        } else if e.dtype != f.dtype {
            return Err(WeightsError::DType {
                tensor: f.name.clone(),
                expected: format!("{:?}", e.dtype),
                found: format!("{:?}", f.dtype),
            });
        }
    }
    shape_errors.sort();
    if let Some((tensor, expected, found)) = shape_errors.first().cloned() {
        return Err(WeightsError::Shape { tensor, expected, found, others: shape_errors.len() - 1 });
    }
    for f in &found {
        if f.dtype != DType::F32 {
            continue;
        }
        for (index, c) in f.bytes.chunks_exact(4).enumerate() {
            let value = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            if !value.is_finite() {
                return Err(WeightsError::NonFinite { tensor: f.name.clone(), index });
            }
            if value.abs() > MAX_WEIGHT_MAGNITUDE {
                return Err(WeightsError::Magnitude { tensor: f.name.clone(), index, value });
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};
    use burn::prelude::*;

    /// Drawn inside the global section (through `initialise`): a draw outside it races
    /// with the seeded-initialisation test running beside this one.
    fn net(i: usize, o: usize) -> Linear {
        let device = Device::flex();
        crate::initialise(&device, None, || LinearConfig::new(i, o).init(&device))
    }

    /// `bytes` with the f32 at byte `at` of the data section replaced by `v`.
    fn poke(bytes: &[u8], old: f32, v: f32) -> Vec<u8> {
        let pat = old.to_le_bytes();
        let at = bytes.windows(4).position(|w| w == pat).expect("value present");
        let mut b = bytes.to_vec();
        b[at..at + 4].copy_from_slice(&v.to_le_bytes());
        b
    }

    #[test]
    fn every_class_of_bad_weights_is_named() {
        let good = net(4, 2);
        let bytes = to_bytes(&good).unwrap();
        assert!(load_into(net(4, 2), &bytes).is_ok());
        // Shape: both shapes and the tensor named.
        let e = load_into(net(4, 3), &bytes).unwrap_err();
        assert!(
            matches!(&e, WeightsError::Shape { tensor, expected, found, others: 1 }
            if tensor == "bias" && expected == &vec![3] && found == &vec![2]),
            "{e:?}"
        );
        assert!(!e.to_string().contains("Shape {"), "{e}");
        // A value the weights hold, replaced by NaN, by 3e38 and by a large finite value.
        let w: Vec<f32> = good.weight.val().into_data().try_to_vec().unwrap();
        let nan = poke(&bytes, w[0], f32::NAN);
        assert!(
            matches!(load_into(net(4, 2), &nan), Err(WeightsError::NonFinite { ref tensor, .. }) if tensor == "weight")
        );
        let huge = poke(&bytes, w[1], 3e38);
        let e = load_into(net(4, 2), &huge).unwrap_err();
        assert!(matches!(e, WeightsError::Magnitude { index: 1, .. }), "{e:?}");
        assert!(e.to_string().contains("`weight`") && e.to_string().contains("3e38"), "{e}");
        // Just below the limit is a weight like any other.
        assert!(load_into(net(4, 2), &poke(&bytes, w[1], MAX_WEIGHT_MAGNITUDE)).is_ok());
        // Missing and unexpected tensors.
        let device = Device::flex();
        let no_bias = crate::initialise(&device, None, || LinearConfig::new(4, 2).with_bias(false).init(&device));
        let e = load_into(no_bias.clone(), &bytes).unwrap_err();
        assert_eq!(e, WeightsError::Unexpected { tensor: "bias".into() });
        let e = load_into(net(4, 2), &to_bytes(&no_bias).unwrap()).unwrap_err();
        assert_eq!(e, WeightsError::Missing { tensor: "bias".into() });
        // Not a burnpack file.
        assert!(matches!(load_into(net(4, 2), b"not weights"), Err(WeightsError::Unreadable(_))));
    }

    #[test]
    fn plain_strips_debug_wrapping() {
        assert_eq!(
            plain("Metadata deserialization error: Semantic(None, \"unknown variant `Q99`\")"),
            "Metadata deserialization error: unknown variant `Q99`"
        );
        assert_eq!(plain("Invalid magic number"), "Invalid magic number");
    }
}
