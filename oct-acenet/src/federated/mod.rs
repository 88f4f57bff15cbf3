//! Federated training of ACE-Net across sites that never share images (sec. 3.5).
//!
//! Only weights travel. This module holds the semantics; the transport is either the
//! in-process simulation (`examples/fed-sim.rs`) or Flower (`federated/flower/`, driving
//! `examples/fed-client.rs`).
//!
//! - [`Weights`]: a model's parameters as named `f32` tensors, in module order, read from
//!   and written into an [`AceNet`] ([`Weights::from_model`], [`Weights::apply_to`]) and
//!   to / from a folder of NPY files ([`Weights::save_dir`], [`Weights::load_dir`]).
//! - [`Partition`]: which tensors stay at a site (PartialFed-fix: the backbone, the "top
//!   model") and which are shared (the A-line branches, fusion, encoders: the "bottom
//!   model").
//! - [`aggregate`]: FedAvg weighted by sample counts (eq. 3.5), over the tensors of a
//!   [`TensorSpec`] list; every update is validated first (names, shapes, finite values,
//!   a positive sample count) and a bad one is refused with an error naming the site and
//!   the tensor, while the other sites' updates are still averaged.
//! - [`Schedule`]: full FedAvg for the pre-training rounds, PartialFed for the fine-tuning
//!   rounds.
//! - [`Site`]: one institution: its private train / test split, its local network and
//!   optimizer state, local epochs, and evaluation.
//! - [`Federation`]: sites in one process, one round at a time ([`Federation::round`]:
//!   local epochs, then the aggregation loaded back into every site).
//! - [`store`]: a site's folder between rounds ([`SiteStore`]: open or create, save
//!   atomically), the on-disk protocol of the Flower app's `fed-client`.
//!
//! ```
//! use oct_acenet::federated::{aggregate, NamedTensor, Update, Weights};
//! let w = |v: f32| Weights::new(vec![NamedTensor::new("fuse.weight", vec![2], vec![v, 2.0 * v])?]);
//! let updates = [
//!     Update { site: "oct".into(), num_examples: 300, weights: w(1.0)? },
//!     Update { site: "ivus".into(), num_examples: 100, weights: w(5.0)? },
//! ];
//! let agg = aggregate(&w(0.0)?.spec(), &updates)?;
//! // (300 * 1 + 100 * 5) / 400 = 2
//! assert_eq!(agg.weights.get("fuse.weight").unwrap().values, vec![2.0, 4.0]);
//! # Ok::<(), oct_acenet::Error>(())
//! ```

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use burn::module::Module;
use burn::prelude::*;
use burn::store::ModuleRecord;
use oct_core::io::{DType as NpyDType, WriteMode};
use oct_core::synth::Rng;
use serde::{Deserialize, Serialize};

use crate::data::{SHARED_OBJECTS, Sample, Task};
use crate::learned::AceNetEncoder;
use crate::metrics::ObjectScore;
use crate::net::{AceNet, AceNetConfig};
use crate::train::{Batch, LossParts, Stage, TrainParams, Trainer};
use crate::{Error, Result};

pub mod federation;
pub mod store;
pub use federation::{Federation, RoundOutcome};
pub use store::{NewSite, SiteRecord, SiteStore, UpdateRecord};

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
                value: format!("{name}: shape {shape:?} with {} values", values.len()),
                reason: "the values must fill the shape",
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
            reason: "must be a module path of ASCII letters, digits, `_`, `-` and single dots",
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
                    reason: "tensor names must be unique",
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
                    format!("tensor `{}` has shape {:?}, the model {:?}", t.name, src.shape, t.shape),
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
        std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.display().to_string(), source })?;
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
        std::fs::write(&index_path, text).map_err(|source| Error::Io { path: index_path.display().to_string(), source })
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
                    Some(g) => format!("has shape {g:?}, the server's model {shape:?}"),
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
                        format!("shape {:?}, the index says {:?}", data.shape(), spec.shape),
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
        let bad = |value: String, reason: &'static str| Error::InvalidParameter { name: "weights", value, reason };
        for t in &self.tensors {
            let Some(o) = other.get(&t.name) else {
                return Err(bad(t.name.clone(), "only in the first set"));
            };
            if o.shape != t.shape {
                return Err(bad(format!("{}: {:?} vs {:?}", t.name, t.shape, o.shape), "shapes differ"));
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

/// Which tensors a site keeps to itself in PartialFed rounds (PartialFed-fix, sec. 3.5.2).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Partition {
    /// Name prefixes of the local part.
    pub local_prefixes: Vec<String>,
    /// Name suffixes of the local part (any module).
    pub local_suffixes: Vec<String>,
}

/// Suffixes of BatchNorm running statistics.
pub const BN_STATISTICS: [&str; 2] = [".running_mean", ".running_var"];

impl Default for Partition {
    /// ACE-Net's: the backbone (`backbone.`) is the local "top model", and every BatchNorm
    /// running statistic stays local too; the learned weights of the A-line branches,
    /// auxiliary encoder, expansion, fusion, coordinate and presence encoders are shared.
    ///
    /// Running statistics are statistics of a site's own images, not learned weights: their
    /// average over an OCT and an IVUS site describes neither modality (FedBN's argument),
    /// and `fed-sim --share-bn-stats` measures the difference.
    fn default() -> Self {
        Self {
            local_prefixes: vec!["backbone.".into()],
            local_suffixes: BN_STATISTICS.iter().map(|s| s.to_string()).collect(),
        }
    }
}

impl Partition {
    /// The thesis' PartialFed-fix exactly: only the backbone is local; BatchNorm statistics
    /// outside it are averaged with the weights.
    pub fn backbone_only() -> Self {
        Self { local_prefixes: vec!["backbone.".into()], local_suffixes: Vec::new() }
    }

    /// Whether `name` belongs to the local part.
    pub fn is_local(&self, name: &str) -> bool {
        self.local_prefixes.iter().any(|p| name.starts_with(p.as_str()))
            || self.local_suffixes.iter().any(|p| name.ends_with(p.as_str()))
    }

    /// Whether `name` is in `part`.
    pub fn selects(&self, part: Part, name: &str) -> bool {
        match part {
            Part::All => true,
            Part::Shared => !self.is_local(name),
            Part::Local => self.is_local(name),
        }
    }
}

/// A part of the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Part {
    /// Every tensor.
    All,
    /// The shared ("bottom") model.
    Shared,
    /// The local ("top") model.
    Local,
}

/// How a round combines the sites.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Strategy {
    /// Average every tensor; every site loads the whole global model.
    FedAvg,
    /// Average the shared part only; each site keeps its own backbone.
    PartialFed,
    /// No communication: every site trains alone (the baseline).
    LocalOnly,
}

impl Strategy {
    /// Parses `fedavg`, `partial` or `local-only`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "fedavg" => Ok(Self::FedAvg),
            "partial" | "partialfed" => Ok(Self::PartialFed),
            "local-only" | "local" => Ok(Self::LocalOnly),
            _ => Err(Error::InvalidParameter {
                name: "strategy",
                value: s.into(),
                reason: "fedavg, partial or local-only",
            }),
        }
    }

    /// Short name.
    pub fn name(self) -> &'static str {
        match self {
            Self::FedAvg => "fedavg",
            Self::PartialFed => "partial",
            Self::LocalOnly => "local-only",
        }
    }

    /// The part a site sends and loads back in a round of this strategy (`None`: nothing).
    pub fn part(self) -> Option<Part> {
        match self {
            Self::FedAvg => Some(Part::All),
            Self::PartialFed => Some(Part::Shared),
            Self::LocalOnly => None,
        }
    }
}

/// Pre-training rounds of full FedAvg, then fine-tuning rounds of PartialFed (sec. 3.5.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Schedule {
    /// FedAvg rounds first.
    pub pretrain_rounds: usize,
    /// PartialFed rounds after them.
    pub finetune_rounds: usize,
}

impl Schedule {
    /// All rounds.
    pub fn rounds(&self) -> usize {
        self.pretrain_rounds + self.finetune_rounds
    }

    /// The strategy of round `round` (0-based).
    pub fn strategy(&self, round: usize) -> Strategy {
        if round < self.pretrain_rounds { Strategy::FedAvg } else { Strategy::PartialFed }
    }

    /// The ACE-Net training stage of round `round` when the first `early_rounds` rounds are
    /// ACE-Net's early stage (backbone by the pixel loss only, lr 1e-3) and the rest
    /// fine-tuning (lr 1e-4). The ACE-Net stages and the federation's pre-training /
    /// fine-tuning are separate schedules.
    pub fn stage(round: usize, early_rounds: usize) -> Stage {
        if round < early_rounds { Stage::Early } else { Stage::FineTune }
    }
}

/// What a site returns after its local epochs.
#[derive(Debug, Clone)]
pub struct Update {
    /// Site name (for error messages).
    pub site: String,
    /// Training samples behind the update (`n_c` of eq. 3.5).
    pub num_examples: u64,
    /// The tensors sent.
    pub weights: Weights,
}

/// A refused update: which site and why.
#[derive(Debug)]
pub struct Refusal {
    /// Site name.
    pub site: String,
    /// The reason ([`Error::BadUpdate`]).
    pub error: Error,
}

/// The result of a round of aggregation.
#[derive(Debug)]
pub struct Aggregation {
    /// The sample-weighted mean of the accepted updates, over the expected tensors.
    pub weights: Weights,
    /// Sites whose updates were averaged, in the order given.
    pub accepted: Vec<String>,
    /// Sites whose updates were refused, with the reason.
    pub refused: Vec<Refusal>,
    /// Sum of the accepted sites' sample counts.
    pub total_examples: u64,
}

/// Most training samples one update may claim (2^40): a claim above it is refused, so the
/// weighted mean cannot overflow or be captured by one site.
pub const MAX_UPDATE_EXAMPLES: u64 = 1 << 40;

/// Checks an update against the expected tensors: exactly these names, these shapes, only
/// finite values, a sample count from 1 to [`MAX_UPDATE_EXAMPLES`]. The error ([`Error::BadUpdate`]) names the site
/// and the first tensor at fault.
pub fn validate_update(expected: &[TensorSpec], update: &Update) -> Result<()> {
    let bad = |tensor: &str, reason: String| Error::BadUpdate {
        site: update.site.clone(),
        tensor: tensor.to_string(),
        reason,
    };
    if update.num_examples == 0 {
        return Err(bad("-", "reports 0 training samples".into()));
    }
    if update.num_examples > MAX_UPDATE_EXAMPLES {
        return Err(bad(
            "-",
            format!("reports {} training samples, above the cap of {MAX_UPDATE_EXAMPLES}", update.num_examples),
        ));
    }
    for spec in expected {
        let Some(t) = update.weights.get(&spec.name) else {
            return Err(bad(&spec.name, "missing".into()));
        };
        if t.shape != spec.shape {
            return Err(bad(&spec.name, format!("shape {:?}, expected {:?}", t.shape, spec.shape)));
        }
        if let Some((i, v)) = t.values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(bad(&spec.name, format!("value {i} is {v}")));
        }
    }
    let names: BTreeSet<&str> = expected.iter().map(|s| s.name.as_str()).collect();
    if let Some(extra) = update.weights.tensors().iter().find(|t| !names.contains(t.name.as_str())) {
        return Err(bad(&extra.name, "not expected in this round".into()));
    }
    Ok(())
}

/// FedAvg (eq. 3.5): `W = sum_c n_c / n * W_c` over the valid updates, for every tensor of
/// `expected` (all of them for FedAvg, the shared part for PartialFed). Sums run in `f64`.
///
/// Invalid updates are refused one by one ([`Aggregation::refused`]) and the others are
/// still averaged; duplicate site names are refused after the first. Only when no update
/// is valid is the round an error ([`Error::NoValidUpdates`], listing every refusal).
pub fn aggregate(expected: &[TensorSpec], updates: &[Update]) -> Result<Aggregation> {
    let mut accepted: Vec<&Update> = Vec::new();
    let mut refused = Vec::new();
    let mut seen = BTreeSet::new();
    for u in updates {
        let check = if seen.contains(u.site.as_str()) {
            Err(Error::BadUpdate {
                site: u.site.clone(),
                tensor: "-".into(),
                reason: "a second update this round".into(),
            })
        } else {
            validate_update(expected, u)
        };
        match check {
            Ok(()) => {
                seen.insert(u.site.as_str());
                accepted.push(u);
            }
            Err(error) => refused.push(Refusal { site: u.site.clone(), error }),
        }
    }
    if accepted.is_empty() {
        let reasons = refused.iter().map(|r| r.error.to_string()).collect::<Vec<_>>().join("; ");
        return Err(Error::NoValidUpdates { reasons });
    }
    // At most 2^40 per update: the sum fits u64 for any realistic number of sites, and
    // saturates rather than wraps beyond.
    let total: u64 = accepted.iter().fold(0u64, |a, u| a.saturating_add(u.num_examples));
    let tensors = expected
        .iter()
        .map(|spec| {
            let n = spec.shape.iter().product::<usize>();
            let mut acc = vec![0f64; n];
            for u in &accepted {
                let w = u.num_examples as f64 / total as f64;
                let t = u.weights.get(&spec.name).expect("validated");
                acc.iter_mut().zip(&t.values).for_each(|(a, &v)| *a += w * v as f64);
            }
            NamedTensor::new(spec.name.clone(), spec.shape.clone(), acc.into_iter().map(|v| v as f32).collect())
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Aggregation {
        weights: Weights::new(tensors)?,
        accepted: accepted.iter().map(|u| u.site.clone()).collect(),
        refused,
        total_examples: total,
    })
}

/// One institution's private data and generation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SiteSpec {
    /// Name (e.g. `oct`).
    pub name: String,
    /// Modality of its images.
    pub task: Task,
    /// Private training samples (generated once from `seed`, augmented every epoch).
    pub train_size: usize,
    /// Private test samples (seeds disjoint from the training ones).
    pub test_size: usize,
    /// Seed of the site's data and augmentation.
    pub seed: u64,
}

impl SiteSpec {
    /// The site's private training and test samples at `(alines, depth)`, labelled with
    /// [`SHARED_OBJECTS`]. Deterministic in the spec.
    pub fn generate(&self, alines: usize, depth: usize) -> Result<(Vec<Sample>, Vec<Sample>)> {
        if self.train_size == 0 {
            return Err(Error::InvalidParameter { name: "train_size", value: "0".into(), reason: "at least 1" });
        }
        let base = self.seed.wrapping_mul(1_000_003);
        let gen_range = |first: u64, n: usize| -> Result<Vec<Sample>> {
            self.task.generate_many(alines, depth, first, n)?.into_iter().map(|s| s.into_shared(self.task)).collect()
        };
        let train = gen_range(base, self.train_size)?;
        let test = gen_range(base + 500_000, self.test_size)?;
        Ok((train, test))
    }
}

/// A site's training progress, kept with its model between rounds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SiteProgress {
    /// Local epochs done.
    pub epochs: u64,
    /// Optimisation steps done.
    pub steps: u64,
}

/// One institution: private data, its local network with its optimizer state, local
/// training and evaluation. Images never leave it; [`Site::update`] is what it sends.
pub struct Site {
    /// What the site holds.
    pub spec: SiteSpec,
    trainer: Trainer,
    train: Vec<Sample>,
    test: Vec<Sample>,
    progress: SiteProgress,
    batch: usize,
}

impl Site {
    /// A site with its generated private data ([`SiteSpec::generate`]) and a fresh network
    /// initialised from `init_seed` (a federation then loads the broadcast initial model).
    pub fn new(
        spec: SiteSpec,
        cfg: AceNetConfig,
        params: TrainParams,
        batch: usize,
        init_seed: u64,
        device: &Device,
    ) -> Result<Self> {
        let (train, test) = spec.generate(cfg.alines, cfg.depth)?;
        Self::with_samples(spec, cfg, params, batch, init_seed, train, test, device)
    }

    /// A site with its own samples (e.g. an annotated folder read by
    /// [`crate::data::load_annotated`] with [`SHARED_OBJECTS`]); `spec.train_size` and
    /// `spec.test_size` are set from them.
    ///
    /// Refused: a network or a sample whose objects are not [`SHARED_OBJECTS`], no
    /// training sample, a batch of 0.
    #[allow(clippy::too_many_arguments)]
    pub fn with_samples(
        mut spec: SiteSpec,
        cfg: AceNetConfig,
        params: TrainParams,
        batch: usize,
        init_seed: u64,
        train: Vec<Sample>,
        test: Vec<Sample>,
        device: &Device,
    ) -> Result<Self> {
        if cfg.objects.iter().map(String::as_str).ne(SHARED_OBJECTS) {
            return Err(Error::config(
                "objects",
                cfg.objects.len(),
                format!("a federated network segments {SHARED_OBJECTS:?}"),
            ));
        }
        if batch == 0 {
            return Err(Error::InvalidParameter { name: "batch", value: "0".into(), reason: "at least 1" });
        }
        if train.is_empty() {
            return Err(Error::InvalidParameter { name: "train", value: "0".into(), reason: "at least one sample" });
        }
        for s in train.iter().chain(&test) {
            if s.surfaces.surfaces().iter().map(|x| x.name()).ne(SHARED_OBJECTS) {
                return Err(Error::InvalidParameter {
                    name: "sample",
                    value: format!("{:?}", s.surfaces.surfaces().iter().map(|x| x.name()).collect::<Vec<_>>()),
                    reason: "federated samples are labelled catheter, lumen, tissue (in this order)",
                });
            }
        }
        spec.train_size = train.len();
        spec.test_size = test.len();
        let trainer = Trainer::new(cfg, params, device, init_seed)?;
        Ok(Self { spec, trainer, train, test, progress: SiteProgress::default(), batch })
    }

    /// Replaces the network (e.g. one restored from the site's folder) and the progress.
    pub fn restore(&mut self, model: AceNet, progress: SiteProgress) {
        let dev = self.trainer.device().clone();
        self.trainer.model = model.to_device(&dev).train();
        self.progress = progress;
    }

    /// Restores the optimizer state saved with [`Site::save_optimizer`].
    pub fn load_optimizer(&mut self, path: &Path) -> Result<()> {
        self.trainer.load_optimizer(path)
    }

    /// Saves the optimizer state (it stays at the site).
    pub fn save_optimizer(&self, path: &Path) -> Result<()> {
        self.trainer.save_optimizer(path)
    }

    /// The network configuration.
    pub fn config(&self) -> &AceNetConfig {
        &self.trainer.cfg
    }

    /// The network without autodiff.
    pub fn model(&self) -> AceNet {
        self.trainer.inference_model()
    }

    /// Progress so far.
    pub fn progress(&self) -> SiteProgress {
        self.progress
    }

    /// The private test split.
    pub fn test_set(&self) -> &[Sample] {
        &self.test
    }

    /// `n_c`: the number of private training samples.
    pub fn num_examples(&self) -> u64 {
        self.train.len() as u64
    }

    /// The current weights.
    pub fn weights(&self) -> Result<Weights> {
        Weights::from_model(&self.model())
    }

    /// What the site sends after a round of `strategy` (`None` for local-only).
    pub fn update(&self, strategy: Strategy, partition: &Partition) -> Result<Option<Update>> {
        let Some(part) = strategy.part() else { return Ok(None) };
        Ok(Some(Update {
            site: self.spec.name.clone(),
            num_examples: self.num_examples(),
            weights: self.weights()?.select(part, partition),
        }))
    }

    /// Loads the `part` of global weights into the local network (the rest stays as the
    /// site trained it); the optimizer state is kept.
    pub fn load_global(&mut self, global: &Weights, part: Part, partition: &Partition) -> Result<()> {
        let model = global.apply_to(self.trainer.model.clone(), part, partition)?;
        self.trainer.model = model;
        Ok(())
    }

    /// `epochs` passes over the private training set in a fresh augmented order each, in
    /// batches; returns the mean loss parts. Zero epochs is refused: the update would be
    /// the received weights, sent back as trained.
    pub fn train_epochs(&mut self, epochs: usize, stage: Stage) -> Result<LossParts> {
        if epochs == 0 {
            return Err(Error::InvalidParameter {
                name: "epochs",
                value: "0".into(),
                reason: "at least one local epoch: an untrained update would be sent as trained",
            });
        }
        let mut sum = LossParts::default();
        let mut n = 0usize;
        for _ in 0..epochs {
            let mut rng = Rng::derive(self.spec.seed, 0xFED0_0000 + self.progress.epochs);
            let mut order: Vec<usize> = (0..self.train.len()).collect();
            for i in (1..order.len()).rev() {
                order.swap(i, rng.below(i + 1));
            }
            for chunk in order.chunks(self.batch) {
                let samples =
                    chunk.iter().map(|&i| self.train[i].clone().augment(&mut rng)).collect::<Result<Vec<_>>>()?;
                let batch = Batch::new(&samples, &self.trainer.cfg, self.trainer.device())?;
                let p = self.trainer.step(&batch, stage);
                if !p.total.is_finite() {
                    return Err(Error::model(
                        format!("<site {}>", self.spec.name),
                        format!("training diverged at step {} (loss {})", self.progress.steps, p.total),
                    ));
                }
                sum.total += p.total;
                sum.coord_px += p.coord_px;
                sum.aux_px += p.aux_px;
                sum.presence += p.presence;
                sum.pixel += p.pixel;
                n += 1;
                self.progress.steps += 1;
            }
            self.progress.epochs += 1;
        }
        let k = n.max(1) as f32;
        Ok(LossParts {
            total: sum.total / k,
            coord_px: sum.coord_px / k,
            aux_px: sum.aux_px / k,
            presence: sum.presence / k,
            pixel: sum.pixel / k,
        })
    }

    /// Scores the current network on `samples` (per object, means over the samples).
    pub fn evaluate(&self, samples: &[Sample]) -> Result<Vec<ObjectScore>> {
        AceNetEncoder::new(self.trainer.cfg.clone(), self.model(), &self.trainer.device().clone().inner())?
            .mean_scores(samples)
    }
}
