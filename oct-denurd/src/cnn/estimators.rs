//! [`CnnWarpEstimator`] (branch A) and [`CnnRotationEstimator`] (branch B): the trained
//! networks behind the crate's [`WarpEstimator`] and [`RotationEstimator`] traits, and
//! their model folders.

use std::path::Path;

use burn::prelude::*;
use ndarray::{Array2, ArrayView2};
use serde::{Deserialize, Serialize};

use super::input::{coarse_shift, match_score, padding, push_padded_rows, roll_rows, sheath_crop};
use super::nets::{RotationNet, RotationNetConfig, WarpNet, WarpNetConfig};
use crate::{CorrelationMatrix, Error, Result};
use crate::{RotationEstimate, RotationEstimator, RotationInput};
use crate::{WarpEstimate, WarpEstimator};

/// Configuration file of a model folder.
pub const CONFIG_FILE: &str = "config.json";
/// Weights file of a model folder (burnpack).
pub const WEIGHTS_FILE: &str = "model.bpk";

const WARP_CONFIG: &str = include_str!("../../models/warp/config.json");
const WARP_WEIGHTS: &[u8] = include_bytes!("../../models/warp/model.bpk");
const ROTATION_CONFIG: &str = include_str!("../../models/rotation/config.json");
const ROTATION_WEIGHTS: &[u8] = include_bytes!("../../models/rotation/model.bpk");

/// What a model folder's `config.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "branch", rename_all = "lowercase")]
pub enum ModelConfig {
    /// Branch A.
    Warp(WarpNetConfig),
    /// Branch B.
    Rotation(RotationNetConfig),
}

impl ModelConfig {
    /// The branch this configuration is a network of.
    pub fn branch(&self) -> super::train::Branch {
        match self {
            ModelConfig::Warp(_) => super::train::Branch::A,
            ModelConfig::Rotation(_) => super::train::Branch::B,
        }
    }
}

fn parse_config(text: &str, name: &str) -> Result<ModelConfig> {
    serde_json::from_str(text).map_err(|e| Error::model(name, format!("config.json: {e}")))
}

pub(crate) fn read_folder(dir: &Path) -> Result<(ModelConfig, Vec<u8>, String)> {
    let cfg_path = dir.join(CONFIG_FILE);
    let limits = oct_core::io::ReadLimits::default();
    let text = oct_core::io::read_text_bounded(&cfg_path, limits.max_text_bytes, "max_text_bytes")
        .map_err(|e| Error::model(cfg_path.display(), e.to_string()))?;
    let cfg = parse_config(&text, &cfg_path.display().to_string())?;
    let w = dir.join(WEIGHTS_FILE);
    oct_core::io::check_regular(&w, limits.max_bytes, "max_bytes")
        .map_err(|e| Error::model(w.display(), e.to_string()))?;
    let bytes = std::fs::read(&w).map_err(|e| Error::model(w.display(), e.to_string()))?;
    Ok((cfg, bytes, w.display().to_string()))
}

fn embedded(cfg: &str, weights: &[u8], name: &str) -> Result<(ModelConfig, Vec<u8>)> {
    Ok((parse_config(cfg, name)?, weights.to_vec()))
}

/// Writes `config.json` and `model.bpk` for `module` into `dir` (created if needed).
/// Existing files are replaced only with `overwrite`.
pub fn save_model<M: Module>(cfg: &ModelConfig, module: &M, dir: &Path, overwrite: bool) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.to_path_buf(), source })?;
    let cfg_path = dir.join(CONFIG_FILE);
    let w = dir.join(WEIGHTS_FILE);
    if !overwrite {
        for p in [&cfg_path, &w] {
            if p.exists() {
                return Err(Error::model(p.display(), "exists; pass overwrite to replace it"));
            }
        }
    }
    let text = serde_json::to_string_pretty(cfg).expect("config serialises");
    std::fs::write(&cfg_path, text).map_err(|source| Error::Io { path: cfg_path.to_path_buf(), source })?;
    module.clone().save_file(&w).map_err(|e| Error::model(w.display(), e.to_string()))
}

fn tensor_to_vec<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data().convert::<f32>().try_into_vec::<f32>().map_err(|e| Error::model("<inference>", e.to_string()))
}

/// Branch A: the relative warp `P̄_k` from the correlation matrix `M_k` by [`WarpNet`].
///
/// Any number of A-lines works: the matrix is padded circularly (`seam_pad` rows copied from
/// the other end on each side, plus up to 3 more at the end to reach a multiple of 4); no
/// resampling. The window must be the one the network was trained with (64 for the shipped
/// weights). The quality is the mean correlation along the estimated path, linearly
/// interpolated, as for [`crate::GraphSearch`], so the adaptive fusion gain works alike.
///
/// ```
/// use oct_denurd::cnn::CnnWarpEstimator;
/// use oct_denurd::{CorrelationParams, Correlator, FastCorrelator, WarpEstimator};
/// use oct_core::FrameView;
/// use oct_core::synth::{nurd::warp_pair, NurdParams, OctScene, Rng};
/// let scene = OctScene::builder(200, 128).seed(3).build()?;
/// let pair = warp_pair(&scene.render()?.image, &NurdParams::default(), &mut Rng::new(1))?;
/// let mut corr = FastCorrelator::new(CorrelationParams { normalize_rows: true, ..Default::default() })?;
/// let (a, b) = (FrameView::try_from(&pair.distorted)?, FrameView::try_from(&pair.reference)?);
/// let m = corr.correlate(a, b)?;
/// let est = CnnWarpEstimator::shipped()?.estimate(&m)?;
/// assert_eq!(est.warp.len(), 200);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct CnnWarpEstimator {
    cfg: WarpNetConfig,
    net: WarpNet,
    device: Device,
    continuity: bool,
}

impl std::fmt::Debug for CnnWarpEstimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CnnWarpEstimator").field("cfg", &self.cfg).finish_non_exhaustive()
    }
}

impl CnnWarpEstimator {
    /// Wraps a network (BatchNorm is folded for inference; the device is the network's).
    pub fn new(cfg: WarpNetConfig, net: WarpNet) -> Result<Self> {
        cfg.check()?;
        if net.window() != cfg.window {
            return Err(Error::model(
                "<network>",
                format!("built for window {}, config says {}", net.window(), cfg.window),
            ));
        }
        let device = net.devices().first().cloned().unwrap_or_else(Device::flex);
        Ok(Self { cfg, net: net.folded(), device, continuity: false })
    }

    /// The shipped weights (trained by `train-denurd --branch a`, see `models/warp/manifest.json`),
    /// on the flex CPU device.
    pub fn shipped() -> Result<Self> {
        Self::shipped_on(&Device::flex())
    }

    /// The shipped weights on `device` (a GPU, when built with the `cuda` or `wgpu` feature).
    pub fn shipped_on(device: &Device) -> Result<Self> {
        let name = "<shipped warp>";
        let (cfg, record) = embedded(WARP_CONFIG, WARP_WEIGHTS, name)?;
        Self::from_record(cfg, record, device, name)
    }

    /// Loads a model folder (`config.json` + `model.bpk`) written by [`save_model`]
    /// or `train-denurd --branch a`. A missing or malformed file, a rotation model, or
    /// weights of other shapes give [`Error::Model`] naming the file and what did not match.
    pub fn load(dir: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let (cfg, record, name) = read_folder(dir.as_ref())?;
        Self::from_record(cfg, record, device, &name)
    }

    fn from_record(cfg: ModelConfig, record: Vec<u8>, device: &Device, name: &str) -> Result<Self> {
        let ModelConfig::Warp(cfg) = cfg else {
            return Err(Error::model(name, "holds a branch-B (rotation) model, not a warp model"));
        };
        let device = device.clone().inner();
        let net = oct_nn::weights::load_into(cfg.skeleton(&device)?, &record)
            .map_err(|e| Error::model(name, e.to_string()))?;
        Self::new(cfg, net)
    }

    /// The configuration.
    pub fn config(&self) -> &WarpNetConfig {
        &self.cfg
    }

    /// Continuity-aware head: instead of the per-A-line soft-argmax, run the graph search
    /// ([`crate::GraphSearch`]: the best path with a step of at most one window column per
    /// A-line, closed across the seam) on the network's per-row probabilities, i.e. graph
    /// search on learned costs. Off by default.
    pub fn with_continuity(mut self, on: bool) -> Self {
        self.continuity = on;
        self
    }

    /// Estimates for several matrices of one shape at once (one network pass).
    pub fn estimate_batch(&self, ms: &[&CorrelationMatrix]) -> Result<Vec<WarpEstimate>> {
        let Some(first) = ms.first() else { return Ok(vec![]) };
        let (n, w) = first.values.dim();
        if w != self.cfg.window {
            return Err(Error::ShapeMismatch {
                what: "correlation window (the network's)",
                expected: vec![n, self.cfg.window],
                got: vec![n, w],
            });
        }
        if n < 4 {
            return Err(Error::param("correlation matrix", format!("{n}x{w}"), "needs at least 4 rows"));
        }
        let (lo, hi) = padding(n, self.cfg.seam_pad);
        let l = n + lo + hi;
        // The input tensor takes the buffer, so there is nothing to keep between calls.
        let mut buf = Vec::with_capacity(ms.len() * l * w);
        for m in ms {
            if m.values.dim() != (n, w) {
                return Err(Error::ShapeMismatch {
                    what: "correlation matrices of one batch",
                    expected: vec![n, w],
                    got: m.values.shape().to_vec(),
                });
            }
            push_padded_rows(m.values.view(), lo, hi, &mut buf);
        }
        let b = ms.len();
        let x = Tensor::<4>::from_data(TensorData::new(buf, [b, 1, l, w]), &self.device);
        let fw = self.net.forward(x);
        if self.continuity {
            let scores = tensor_to_vec(fw.scores.exp())?;
            let mut res = Vec::with_capacity(b);
            for (k, m) in ms.iter().enumerate() {
                let start = (k * l + lo) * w;
                let probs = ndarray::Array2::from_shape_vec((n, w), scores[start..start + n * w].to_vec())
                    .map_err(|e| Error::model("<network>", e.to_string()))?;
                // The network's output is a new matrix: checked like any other.
                let est = crate::GraphSearch::default().estimate(&CorrelationMatrix::new(probs, m.params)?)?;
                let quality = path_quality(m.values.view(), est.warp.as_slice());
                res.push(WarpEstimate { warp: est.warp, quality });
            }
            return Ok(res);
        }
        let out = tensor_to_vec(fw.warp)?;
        let mut res = Vec::with_capacity(b);
        for (k, m) in ms.iter().enumerate() {
            let p: Vec<f32> = out[k * l + lo..k * l + lo + n].to_vec();
            let quality = path_quality(m.values.view(), &p);
            res.push(WarpEstimate { warp: oct_core::WarpVector::new(p)?, quality });
        }
        Ok(res)
    }
}

/// Mean of `M[i, w/2 + P[i]]` (linear interpolation, clamped to the window).
fn path_quality(m: ArrayView2<'_, f32>, p: &[f32]) -> f32 {
    let (n, w) = m.dim();
    let mut q = 0.0f64;
    for (i, &s) in p.iter().enumerate() {
        let col = ((w / 2) as f32 + s).clamp(0.0, (w - 1) as f32);
        let j = col.floor() as usize;
        let f = col - j as f32;
        let v = if j + 1 < w { m[[i, j]] * (1.0 - f) + m[[i, j + 1]] * f } else { m[[i, j]] };
        q += v as f64;
    }
    (q / n.max(1) as f64) as f32
}

impl WarpEstimator for CnnWarpEstimator {
    fn estimate(&mut self, m: &CorrelationMatrix) -> Result<WarpEstimate> {
        Ok(self.estimate_batch(&[m])?.remove(0))
    }
}

/// Below this match score branch B checks its prior against a whole-circle search.
pub const RESEED_BELOW: f32 = 0.5;

/// Branch B: the group rotation `r̄_k` of the newest raw frame against the reference by
/// [`RotationNet`].
///
/// All three images are cropped to the sheath region (the first `crop_fraction` of depth,
/// resampled to `crop_rows` and standardised). The network tests residual rotations within
/// `±radius` A-lines, so the newest crop is first rolled by the previous estimate (the
/// thesis' `r̄_k = r̄_{k-1} + Δr̄_k`, sec. 2.4.2); the residual is measured against the
/// reference itself, so errors do not accumulate. The first call seeds the prior with a
/// coarse whole-circle search of the crops, and so does any frame whose match score falls
/// below `RESEED_BELOW` (0.5) when the whole-circle search matches better (a jump beyond the
/// network's radius). Any number of A-lines (circular padding).
pub struct CnnRotationEstimator {
    cfg: RotationNetConfig,
    net: RotationNet,
    device: Device,
    prior: Option<f32>,
    buffer: Vec<f32>,
    reference_cache: Option<(u64, Array2<f32>)>,
}

impl std::fmt::Debug for CnnRotationEstimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CnnRotationEstimator")
            .field("cfg", &self.cfg)
            .field("prior", &self.prior)
            .finish_non_exhaustive()
    }
}

fn checksum(img: ArrayView2<'_, f32>) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64 ^ (img.nrows() as u64) << 32 ^ img.ncols() as u64;
    for (k, v) in img.iter().enumerate().step_by(7) {
        h = (h ^ (v.to_bits() as u64).wrapping_add(k as u64)).wrapping_mul(0x100_0000_01b3);
    }
    h
}

impl CnnRotationEstimator {
    /// Wraps a network (BatchNorm folded for inference).
    pub fn new(cfg: RotationNetConfig, net: RotationNet) -> Result<Self> {
        cfg.check()?;
        if net.radius() != cfg.radius {
            return Err(Error::model(
                "<network>",
                format!("built for radius {}, config says {}", net.radius(), cfg.radius),
            ));
        }
        let device = net.devices().first().cloned().unwrap_or_else(Device::flex);
        Ok(Self { cfg, net: net.folded(), device, prior: None, buffer: Vec::new(), reference_cache: None })
    }

    /// The shipped weights (trained by `train-denurd --branch b`, see `models/rotation/manifest.json`),
    /// on the flex CPU device.
    pub fn shipped() -> Result<Self> {
        Self::shipped_on(&Device::flex())
    }

    /// The shipped weights on `device` (a GPU, when built with the `cuda` or `wgpu` feature).
    pub fn shipped_on(device: &Device) -> Result<Self> {
        let name = "<shipped rotation>";
        let (cfg, record) = embedded(ROTATION_CONFIG, ROTATION_WEIGHTS, name)?;
        Self::from_record(cfg, record, device, name)
    }

    /// Loads a model folder written by `train-denurd --branch b` (errors as
    /// [`CnnWarpEstimator::load`]).
    pub fn load(dir: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let (cfg, record, name) = read_folder(dir.as_ref())?;
        Self::from_record(cfg, record, device, &name)
    }

    fn from_record(cfg: ModelConfig, record: Vec<u8>, device: &Device, name: &str) -> Result<Self> {
        let ModelConfig::Rotation(cfg) = cfg else {
            return Err(Error::model(name, "holds a branch-A (warp) model, not a rotation model"));
        };
        let device = device.clone().inner();
        let net = oct_nn::weights::load_into(cfg.skeleton(&device)?, &record)
            .map_err(|e| Error::model(name, e.to_string()))?;
        Self::new(cfg, net)
    }

    /// The configuration.
    pub fn config(&self) -> &RotationNetConfig {
        &self.cfg
    }

    /// Forgets the prior: the next call searches the whole circle again.
    pub fn reset(&mut self) {
        self.prior = None;
    }

    /// One network pass on prepared crops (`newest` already rolled by `shift`): the residual.
    pub(crate) fn residual(&mut self, crops: [&Array2<f32>; 3]) -> Result<f32> {
        let n = crops[0].nrows();
        let (lo, hi) = padding(n, self.cfg.seam_pad);
        let l = n + lo + hi;
        let mut buf = std::mem::take(&mut self.buffer);
        buf.clear();
        for c in crops {
            push_padded_rows(c.view(), lo, hi, &mut buf);
        }
        let x = Tensor::<4>::from_data(TensorData::new(buf, [1, 3, l, self.cfg.crop_rows]), &self.device);
        let v = tensor_to_vec(self.net.forward(x, lo, n).rotation)?;
        Ok(v[0])
    }
}

impl RotationEstimator for CnnRotationEstimator {
    fn estimate(&mut self, input: &RotationInput<'_>) -> Result<RotationEstimate> {
        let dim = input.dim()?;
        if dim.0 < 4 || dim.1 == 0 {
            return Err(Error::param("frame", format!("{}x{}", dim.0, dim.1), "needs at least 4 A-lines"));
        }
        let (frac, rows) = (self.cfg.crop_fraction, self.cfg.crop_rows);
        let key = checksum(input.reference.array());
        let reference = match &self.reference_cache {
            Some((k, c)) if *k == key && c.nrows() == dim.0 => c.clone(),
            _ => {
                let c = sheath_crop(input.reference.array(), frac, rows);
                self.reference_cache = Some((key, c.clone()));
                c
            }
        };
        let newest = sheath_crop(input.newest.array(), frac, rows);
        let previous = match input.previous_corrected.map(|f| f.array()) {
            Some(p) => sheath_crop(p, frac, rows),
            None => reference.clone(),
        };
        let n = dim.0 as i64;
        let prior = match self.prior {
            Some(p) => p.round() as i64,
            None => coarse_shift(newest.view(), reference.view()),
        };
        let half = n as f32 / 2.0;
        let wrap = |r: f32| {
            if r > half {
                r - n as f32
            } else if r <= -half {
                r + n as f32
            } else {
                r
            }
        };
        let rolled = roll_rows(newest.view(), prior);
        let delta = self.residual([&rolled, &previous, &reference])?;
        let mut r = wrap(prior as f32 + delta);
        let mut confidence = match_score(newest.view(), reference.view(), r);
        // A jump larger than the network's radius leaves the prior behind for good: when the
        // match is poor, re-seed from a whole-circle search if that matches better.
        if confidence < RESEED_BELOW {
            let coarse = coarse_shift(newest.view(), reference.view());
            if match_score(newest.view(), reference.view(), coarse as f32) > confidence + 0.05 {
                let rolled = roll_rows(newest.view(), coarse);
                let delta = self.residual([&rolled, &previous, &reference])?;
                let r2 = wrap(coarse as f32 + delta);
                let c2 = match_score(newest.view(), reference.view(), r2);
                if c2 > confidence {
                    (r, confidence) = (r2, c2);
                }
            }
        }
        self.prior = Some(r);
        let end = ((frac as f64 * dim.1 as f64).ceil() as usize).clamp(1, dim.1);
        Ok(RotationEstimate { rotation: r, confidence, band: (0, end), depth_offset: 0 })
    }
}
