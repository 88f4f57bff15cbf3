//! Named `f32` tensors of a model and the weights folder on disk (`index.json` + one `.npy` per tensor).

use crate::net::AceNet;
use crate::{Error, Result};
use burn::module::Module;
use burn::store::ModuleRecord;
use oct_core::io::{DType as NpyDType, WriteMode};
use oct_core::text::Shape;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

use super::partition::{Part, Partition};

/// Name of the index file of a weights folder.
pub const INDEX_FILE: &str = "index.json";

/// One named `f32` tensor, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedTensor {
    /// Module path, e.g. `backbone.stem.conv.weight`.
    pub name: String,
    /// Shape.
    pub shape: Vec<usize>,
    /// Values, `shape.iter().product()` of them.
    pub values: Vec<f32>,
}

impl NamedTensor {
    /// Checks the name (see [`check_name`]) and that the values fill the shape.
    pub fn new(name: impl Into<String>, shape: Vec<usize>, values: Vec<f32>) -> Result<Self> {
        let name = name.into();
        check_name(&name)?;
        let n: usize = shape.iter().product();
        if n != values.len() {
            return Err(Error::InvalidParameter {
                name: "tensor",
                value: format!("{name}: shape {} with {} values", Shape(&shape), values.len()),
                expected: "the values must fill the shape".into(),
            });
        }
        Ok(Self { name, shape, values })
    }
}

/// A tensor's name and shape: what an update must match.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TensorSpec {
    /// Module path.
    pub name: String,
    /// Shape.
    pub shape: Vec<usize>,
}

/// Refuses tensor names that could not be a module path or that would escape a folder:
/// empty, longer than 200 bytes, starting with a dot, or holding anything but ASCII
/// letters, digits, `_`, `-` and `.`.
pub fn check_name(name: &str) -> Result<()> {
    let ok = !name.is_empty()
        && name.len() <= 200
        && !name.starts_with('.')
        && !name.contains("..")
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.'));
    if ok {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name: "tensor name",
            value: format!("{name:?}"),
            expected: "must be a module path of ASCII letters, digits, `_`, `-` and single dots".into(),
        })
    }
}

/// A model's parameters by name, in module order (names unique).
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    tensors: Vec<NamedTensor>,
    index: BTreeMap<String, usize>,
}

#[derive(Serialize, Deserialize)]
struct IndexFile {
    format: String,
    tensors: Vec<TensorSpec>,
}

const INDEX_FORMAT: &str = "oct-acenet weights 1";

impl Weights {
    /// Collects tensors; refuses duplicate names.
    pub fn new(tensors: Vec<NamedTensor>) -> Result<Self> {
        let mut index = BTreeMap::new();
        for (i, t) in tensors.iter().enumerate() {
            if index.insert(t.name.clone(), i).is_some() {
                return Err(Error::InvalidParameter {
                    name: "weights",
                    value: t.name.clone(),
                    expected: "tensor names must be unique".into(),
                });
            }
        }
        Ok(Self { tensors, index })
    }

    /// Every parameter and BatchNorm statistic of `model`, named by its module path.
    pub fn from_model(model: &AceNet) -> Result<Self> {
        let tensors = record_tensors(model)?
            .into_iter()
            .map(|t| {
                let values = le_f32(&t.name, &t.bytes)?;
                NamedTensor::new(t.name, t.shape, values)
            })
            .collect::<Result<Vec<_>>>()?;
        Self::new(tensors)
    }

    /// Writes the tensors of `part` into `model` and returns it; the others keep their
    /// values. Parameter identities (which the optimizer state is keyed by) are kept.
    ///
    /// Every tensor of `part` in the model must be here with the model's shape, or
    /// [`Error::Model`] names the first that is missing or differs.
    pub fn apply_to(&self, model: AceNet, part: Part, partition: &Partition) -> Result<AceNet> {
        let mut tensors = record_tensors(&model)?;
        for t in &mut tensors {
            if !partition.selects(part, &t.name) {
                continue;
            }
            let src = self
                .get(&t.name)
                .ok_or_else(|| Error::model("<weights>", format!("tensor `{}` is missing", t.name)))?;
            if src.shape != t.shape {
                return Err(Error::model(
                    "<weights>",
                    format!("tensor `{}` has shape {}, the model {}", t.name, Shape(&src.shape), Shape(&t.shape)),
                ));
            }
            t.bytes = src.values.iter().flat_map(|v| v.to_le_bytes()).collect();
        }
        let packed: Vec<burn_pack::Tensor> = tensors
            .into_iter()
            .map(|t| {
                burn_pack::Tensor::new(
                    t.name,
                    burn_pack::DType::F32,
                    t.shape,
                    t.param_id,
                    burn_pack::Bytes::from_bytes_vec(t.bytes),
                )
            })
            .collect();
        let bytes =
            burn_pack::Writer::new(packed).into_bytes().map_err(|e| Error::model("<weights>", e.to_string()))?;
        let record = ModuleRecord::from_bytes(bytes).map_err(|e| Error::model("<weights>", e.to_string()))?;
        model.try_load_record(record).map_err(|e| Error::model("<weights>", e.to_string()))
    }

    /// The tensors, in module order.
    pub fn tensors(&self) -> &[NamedTensor] {
        &self.tensors
    }

    /// The tensor named `name`.
    pub fn get(&self, name: &str) -> Option<&NamedTensor> {
        self.index.get(name).map(|&i| &self.tensors[i])
    }

    /// Number of tensors.
    pub fn len(&self) -> usize {
        self.tensors.len()
    }

    /// Whether there are no tensors.
    pub fn is_empty(&self) -> bool {
        self.tensors.is_empty()
    }

    /// Total number of values.
    pub fn num_values(&self) -> usize {
        self.tensors.iter().map(|t| t.values.len()).sum()
    }

    /// Names and shapes.
    pub fn spec(&self) -> Vec<TensorSpec> {
        self.tensors.iter().map(|t| TensorSpec { name: t.name.clone(), shape: t.shape.clone() }).collect()
    }

    /// The tensors of `part` only.
    pub fn select(&self, part: Part, partition: &Partition) -> Weights {
        let tensors = self.tensors.iter().filter(|t| partition.selects(part, &t.name)).cloned().collect();
        Self::new(tensors).expect("a subset of unique names is unique")
    }

    /// Largest absolute difference over the tensors both hold (`None` if they share none).
    pub fn max_abs_diff(&self, other: &Weights) -> Option<f32> {
        let mut out: Option<f32> = None;
        for t in &self.tensors {
            if let Some(o) = other.get(&t.name)
                && o.shape == t.shape
            {
                let d = t.values.iter().zip(&o.values).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
                out = Some(out.map_or(d, |m| m.max(d)));
            }
        }
        out
    }

    /// Writes `DIR/index.json` (names and shapes, in order) and one `DIR/<name>.npy`
    /// (little-endian `<f4`) per tensor. Existing files are replaced only with `overwrite`.
    pub fn save_dir(&self, dir: impl AsRef<Path>, overwrite: bool) -> Result<()> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.to_path_buf(), source })?;
        let index_path = dir.join(INDEX_FILE);
        if !overwrite && index_path.exists() {
            return Err(Error::model(&index_path, "exists; pass overwrite to replace it"));
        }
        let mode = if overwrite { WriteMode::Overwrite } else { WriteMode::CreateNew };
        for t in &self.tensors {
            let a =
                ndarray::ArrayViewD::from_shape(t.shape.as_slice(), &t.values).expect("shape checked at construction");
            oct_core::io::npy::write(dir.join(format!("{}.npy", t.name)), a, mode)?;
        }
        let index = IndexFile { format: INDEX_FORMAT.into(), tensors: self.spec() };
        let text = serde_json::to_string_pretty(&index).expect("index serialises");
        std::fs::write(&index_path, text).map_err(|source| Error::Io { path: index_path.to_path_buf(), source })
    }

    /// Reads a folder written by [`Weights::save_dir`] (or by the Flower client).
    ///
    /// Refused with [`Error::Model`] naming the file: a missing, oversized or malformed
    /// index, a name that is not a module path, a tensor file that is not a regular file
    /// inside the folder (a symbolic link out of it, a device), a missing, truncated or
    /// non-`f32` NPY file, a shape that differs from the index, a non-finite value, more
    /// values in all than [`oct_core::io::ReadLimits::max_bytes`] allows.
    pub fn load_dir(dir: impl AsRef<Path>) -> Result<Self> {
        Self::load_dir_checked(dir, None)
    }

    /// [`Weights::load_dir`] that first checks the folder's index against `expected` (the
    /// server's own schema: names and shapes, in any order) and reads no tensor data when
    /// they differ, so a malformed update costs nothing and cannot define what the others
    /// must match.
    pub fn load_dir_expecting(dir: impl AsRef<Path>, expected: &[TensorSpec]) -> Result<Self> {
        Self::load_dir_checked(dir, Some(expected))
    }

    fn load_dir_checked(dir: impl AsRef<Path>, expected: Option<&[TensorSpec]>) -> Result<Self> {
        let dir = dir.as_ref();
        let limits = oct_core::io::ReadLimits::default();
        let index_path = dir.join(INDEX_FILE);
        let text = oct_core::io::read_text_bounded(&index_path, limits.max_text_bytes, "max_text_bytes")
            .map_err(|e| Error::model(&index_path, e.to_string()))?;
        let index: IndexFile =
            serde_json::from_str(&text).map_err(|e| Error::model(&index_path, format!("malformed index: {e}")))?;
        if index.format != INDEX_FORMAT {
            return Err(Error::model(&index_path, format!("format {:?}, expected {INDEX_FORMAT:?}", index.format)));
        }
        let mut total: u128 = 0;
        for spec in &index.tensors {
            check_name(&spec.name).map_err(|e| Error::model(&index_path, e.to_string()))?;
            let n = spec.shape.iter().try_fold(1u128, |a, &d| a.checked_mul(d as u128)).unwrap_or(u128::MAX);
            total = total.saturating_add(n);
        }
        if total.saturating_mul(4) > limits.max_bytes as u128 {
            return Err(Error::model(
                &index_path,
                format!("the index claims {total} values, above `ReadLimits::max_bytes` {} as f32", limits.max_bytes),
            ));
        }
        if let Some(expected) = expected {
            let want: BTreeMap<&str, &[usize]> =
                expected.iter().map(|t| (t.name.as_str(), t.shape.as_slice())).collect();
            let got: BTreeMap<&str, &[usize]> =
                index.tensors.iter().map(|t| (t.name.as_str(), t.shape.as_slice())).collect();
            if let Some((name, shape)) = want.iter().find(|(n, s)| got.get(*n) != Some(*s)) {
                let why = match got.get(name) {
                    None => "is missing".to_string(),
                    Some(g) => format!("has shape {}, the server's model {}", Shape(g), Shape(shape)),
                };
                return Err(Error::model(&index_path, format!("tensor `{name}` {why}")));
            }
            if let Some(extra) = got.keys().find(|n| !want.contains_key(*n)) {
                return Err(Error::model(&index_path, format!("tensor `{extra}` is not in the server's model")));
            }
        }
        let tensors = index
            .tensors
            .into_iter()
            .map(|spec| {
                let named = dir.join(format!("{}.npy", spec.name));
                let path = oct_core::io::resolve_in(dir, &format!("{}.npy", spec.name))
                    .map_err(|e| Error::model(&named, e.to_string()))?;
                let data = oct_core::io::npy::read(&path).map_err(|e| Error::model(&named, e.to_string()))?;
                if data.dtype() != NpyDType::F32 {
                    return Err(Error::model(&named, format!("dtype {}, expected f32", data.dtype())));
                }
                if data.shape() != spec.shape.as_slice() {
                    return Err(Error::model(
                        &named,
                        format!("shape {}, the index says {}", Shape(data.shape()), Shape(&spec.shape)),
                    ));
                }
                let values: Vec<f32> = data.into_f32().iter().copied().collect();
                if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                    return Err(Error::model(&named, format!("tensor `{}` value {i} is {v}", spec.name)));
                }
                NamedTensor::new(spec.name, spec.shape, values)
            })
            .collect::<Result<Vec<_>>>()?;
        Self::new(tensors)
    }

    /// Largest absolute difference between two weight sets that must hold the same tensors:
    /// an error ([`Error::InvalidParameter`]) names the first tensor missing from either,
    /// of another shape, or holding a non-finite value, so a comparison can fail.
    pub fn compare(&self, other: &Weights) -> Result<f32> {
        let bad = |value: String, reason: &'static str| Error::InvalidParameter {
            name: "weights",
            value,
            expected: reason.into(),
        };
        for t in &self.tensors {
            let Some(o) = other.get(&t.name) else {
                return Err(bad(t.name.clone(), "only in the first set"));
            };
            if o.shape != t.shape {
                return Err(bad(format!("{}: {} vs {}", t.name, Shape(&t.shape), Shape(&o.shape)), "shapes differ"));
            }
            if t.values.iter().chain(&o.values).any(|v| !v.is_finite()) {
                return Err(bad(t.name.clone(), "holds a non-finite value"));
            }
        }
        if let Some(t) = other.tensors.iter().find(|t| self.get(&t.name).is_none()) {
            return Err(bad(t.name.clone(), "only in the second set"));
        }
        Ok(self.max_abs_diff(other).unwrap_or(0.0))
    }
}

struct RawTensor {
    name: String,
    shape: Vec<usize>,
    param_id: Option<u64>,
    bytes: Vec<u8>,
}

fn record_tensors(model: &AceNet) -> Result<Vec<RawTensor>> {
    let bytes = model.clone().into_record().into_bytes().map_err(|e| Error::model("<model>", e.to_string()))?;
    let reader = burn_pack::Reader::from_bytes(bytes).map_err(|e| Error::model("<model>", e.to_string()))?;
    let tensors = reader.into_tensors().map_err(|e| Error::model("<model>", e.to_string()))?;
    tensors
        .into_iter()
        .map(|t| {
            let (name, dtype, shape, param_id, bytes) =
                t.into_parts().map_err(|e| Error::model("<model>", e.to_string()))?;
            if dtype != burn_pack::DType::F32 {
                return Err(Error::model("<model>", format!("tensor `{name}` is {dtype:?}; only f32 models federate")));
            }
            Ok(RawTensor { name, shape: shape.to_vec(), param_id, bytes: bytes.to_vec() })
        })
        .collect()
}

fn le_f32(name: &str, bytes: &[u8]) -> Result<Vec<f32>> {
    if !bytes.len().is_multiple_of(4) {
        return Err(Error::model("<model>", format!("tensor `{name}`: {} bytes is not whole f32s", bytes.len())));
    }
    Ok(bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
}
