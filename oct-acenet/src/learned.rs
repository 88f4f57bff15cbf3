//! [`AceNetEncoder`]: a trained ACE-Net behind the [`SurfaceEncoder`] trait, with model
//! folders (`config.json` + `model.bpk`) and the shipped OCT and IVUS models.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::prelude::*;
use oct_core::{FrameView, Surface, SurfaceSet};

use crate::data::{Task, resample, resample_line};
use crate::net::{AceNet, AceNetConfig};
use crate::{Error, Result, SurfaceEncoder};

/// Name of the configuration file in a model folder.
pub const CONFIG_FILE: &str = "config.json";
/// Name of the weights file (burnpack) in a model folder.
pub const WEIGHTS_FILE: &str = "model.bpk";

const OCT_CONFIG: &str = include_str!("../models/oct/config.json");
const OCT_WEIGHTS: &[u8] = include_bytes!("../models/oct/model.bpk");
const OCT_CATHETER_CONFIG: &str = include_str!("../models/oct-catheter/config.json");
const OCT_CATHETER_WEIGHTS: &[u8] = include_bytes!("../models/oct-catheter/model.bpk");
const IVUS_CONFIG: &str = include_str!("../models/ivus/config.json");
const IVUS_WEIGHTS: &[u8] = include_bytes!("../models/ivus/model.bpk");

/// ACE-Net inference: any frame size in, coordinates and presence at the frame's native
/// A-line and depth resolution out, with no mask post-processing.
///
/// Frames are resampled (box average when shrinking, linear when enlarging; circular along
/// the A-lines) to the network's input size, and the coordinates are scaled back.
///
/// ```no_run
/// use oct_acenet::{AceNetEncoder, SurfaceEncoder, data::Task};
/// let mut net = AceNetEncoder::shipped(Task::Oct)?;
/// let frame = ndarray::Array2::<f32>::zeros((832, 512));
/// let surfaces = net.encode(oct_core::FrameView::try_from(&frame)?)?;
/// assert_eq!(surfaces.len(), 4);
/// # Ok::<(), oct_acenet::Error>(())
/// ```
#[derive(Debug)]
pub struct AceNetEncoder {
    cfg: AceNetConfig,
    model: AceNet,
    /// `model` with BatchNorm folded into the convolutions, used for inference.
    folded: AceNet,
    device: Device,
    /// Presence threshold used by [`AceNetEncoder::encode`] to report 0 / 1 presence; `None`
    /// returns the probabilities.
    binarize: Option<f32>,
}

impl AceNetEncoder {
    /// Wraps a network (moved to `device`, which must not be an autodiff device for
    /// inference-mode BatchNorm).
    pub fn new(cfg: AceNetConfig, model: AceNet, device: &Device) -> Result<Self> {
        cfg.check()?;
        let device = device.clone().inner();
        let model = model.to_device(&device);
        let folded = model.fold_batchnorm();
        Ok(Self { model, folded, cfg, device, binarize: None })
    }

    /// A freshly initialised (untrained) network, for tests and as a starting point.
    pub fn untrained(cfg: AceNetConfig, device: &Device) -> Result<Self> {
        let device = device.clone().inner();
        let model = cfg.init(&device)?;
        Self::new(cfg, model, &device)
    }

    /// The shipped model for `task`, embedded in the crate, on the flex CPU device.
    pub fn shipped(task: Task) -> Result<Self> {
        Self::shipped_on(task, &Device::flex())
    }

    /// The shipped model for `task` on `device` (a GPU, when the crate is built with the
    /// `cuda` or `wgpu` feature).
    pub fn shipped_on(task: Task, device: &Device) -> Result<Self> {
        let (cfg, weights) = match task {
            Task::Oct => (OCT_CONFIG, OCT_WEIGHTS),
            Task::Ivus => (IVUS_CONFIG, IVUS_WEIGHTS),
        };
        Self::embedded(cfg, weights, &format!("<shipped {}>", task.name()), device)
    }

    /// A model from a config and burnpack bytes compiled into the crate.
    fn embedded(cfg: &str, weights: &[u8], name: &str, device: &Device) -> Result<Self> {
        let cfg = parse_config(cfg, name)?;
        Self::from_bytes(cfg, weights, device, name)
    }

    /// The OCT model trained for frames from other systems: the catheter simulator's
    /// `random`, `clean` and `phantom` styles and the 2-D generator at random native sizes
    /// with appearance augmentation, the `clinical` style held out (same objects as
    /// [`Task::Oct`]). Better than [`AceNetEncoder::shipped`] on frames that do not look
    /// like the 2-D generator, worse on those that do (`docs/acenet.md` has both tables);
    /// the usual start for fine-tuning on a lab's own frames.
    pub fn shipped_catheter() -> Result<Self> {
        Self::shipped_catheter_on(&Device::flex())
    }

    /// [`AceNetEncoder::shipped_catheter`] on `device`.
    pub fn shipped_catheter_on(device: &Device) -> Result<Self> {
        Self::embedded(OCT_CATHETER_CONFIG, OCT_CATHETER_WEIGHTS, "<shipped oct-catheter>", device)
    }

    /// Loads a model folder written by [`AceNetEncoder::save`] (or by `train-acenet`).
    ///
    /// A missing or malformed `config.json`, a corrupt `model.bpk` or weights of another
    /// shape give [`Error::Model`] naming the file and the tensor that did not match.
    pub fn load(dir: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let dir = dir.as_ref();
        let cfg_path = dir.join(CONFIG_FILE);
        let limits = oct_core::io::ReadLimits::default();
        let text = oct_core::io::read_text_bounded(&cfg_path, limits.max_text_bytes, "max_text_bytes")
            .map_err(|e| Error::model(&cfg_path, e.to_string()))?;
        let cfg = parse_config(&text, &cfg_path.display().to_string())?;
        let w = dir.join(WEIGHTS_FILE);
        oct_core::io::check_regular(&w, limits.max_bytes, "max_bytes").map_err(|e| Error::model(&w, e.to_string()))?;
        let bytes = std::fs::read(&w).map_err(|e| Error::model(&w, e.to_string()))?;
        Self::from_bytes(cfg, &bytes, device, &w.display().to_string())
    }

    /// The network `cfg` describes with the burnpack `bytes` loaded, after
    /// `oct_nn::weights::check` (names, shapes, data types, finite values of sane size).
    fn from_bytes(cfg: AceNetConfig, bytes: &[u8], device: &Device, name: &str) -> Result<Self> {
        let device = device.clone().inner();
        let model =
            oct_nn::weights::load_into(cfg.skeleton(&device)?, bytes).map_err(|e| Error::model(name, e.to_string()))?;
        Self::new(cfg, model, &device)
    }

    /// Writes `config.json` and `model.bpk` into `dir` (created if needed). Existing files
    /// are replaced only with `overwrite`.
    pub fn save(&self, dir: impl AsRef<Path>, overwrite: bool) -> Result<()> {
        save_model(&self.cfg, &self.model, dir.as_ref(), overwrite)
    }

    /// The configuration.
    pub fn config(&self) -> &AceNetConfig {
        &self.cfg
    }

    /// The network.
    pub fn model(&self) -> &AceNet {
        &self.model
    }

    /// Reports presence as 0 / 1 at `threshold` (the thesis uses 0.6) instead of the
    /// probability.
    pub fn with_threshold(mut self, threshold: Option<f32>) -> Self {
        self.binarize = threshold;
        self
    }

    /// Segments several frames of one size in one forward pass.
    pub fn encode_batch(&mut self, frames: &[FrameView<'_>]) -> Result<Vec<SurfaceSet>> {
        let Some(first) = frames.first() else { return Ok(Vec::new()) };
        let (na, nd) = first.dim();
        if na < 8 || nd < 8 {
            return Err(Error::FrameShape { got: (na, nd), reason: "at least 8 A-lines and 8 depth samples".into() });
        }
        let (a, d, n) = (self.cfg.alines, self.cfg.depth, self.cfg.n_objects());
        let mut x = Vec::with_capacity(frames.len() * a * d);
        for f in frames {
            if f.dim() != (na, nd) {
                return Err(Error::FrameShape {
                    got: f.dim(),
                    reason: format!("frames of one batch must share a size ({na}, {nd})"),
                });
            }
            let r = resample(f.array(), a, d);
            x.extend(r.iter().copied());
        }
        let b = frames.len();
        let input = Tensor::<4>::from_data(TensorData::new(x, [b, 1, a, d]), &self.device);
        let out = self.folded.forward(&self.cfg, input, false, false);
        let coords: Vec<f32> =
            out.coords.into_data().try_to_vec::<f32>().map_err(|e| Error::model("<inference>", e.to_string()))?;
        let presence: Option<Vec<f32>> = match out.presence {
            Some(p) => Some(p.into_data().try_to_vec::<f32>().map_err(|e| Error::model("<inference>", e.to_string()))?),
            None => None,
        };
        let scale = nd as f32; // fraction of depth -> native pixels
        let last = (nd - 1) as f32;
        (0..b)
            .map(|bi| {
                let surfaces = (0..n)
                    .map(|j| {
                        let row = |r: usize| &coords[((bi * 2 * n) + r) * a..((bi * 2 * n) + r + 1) * a];
                        let (u, l) = (row(2 * j), row(2 * j + 1));
                        let up: Vec<f32> =
                            u.iter().zip(l).map(|(&u, &l)| (u.min(l) * scale).clamp(0.0, last)).collect();
                        let lo: Vec<f32> =
                            u.iter().zip(l).map(|(&u, &l)| (u.max(l) * scale).clamp(0.0, last)).collect();
                        let pr: Vec<f32> = match &presence {
                            Some(p) => p[(bi * n + j) * a..(bi * n + j + 1) * a].to_vec(),
                            None => vec![1.0; a],
                        };
                        let mut pr = resample_line(&pr, na);
                        if let Some(t) = self.binarize {
                            pr.iter_mut().for_each(|p| *p = if *p >= t { 1.0 } else { 0.0 });
                        }
                        Surface::new(self.cfg.objects[j].clone(), resample_line(&up, na), resample_line(&lo, na), pr)
                    })
                    .collect::<std::result::Result<Vec<_>, _>>()?;
                Ok(SurfaceSet::new(surfaces)?)
            })
            .collect()
    }
}

impl AceNetEncoder {
    /// Mean JI, DSC and MBD per object over `samples` (presence at
    /// [`crate::metrics::PRESENCE_THRESHOLD`]), segmented in batches of 8: the validation of
    /// `train-acenet` and the site evaluation of [`crate::federated`].
    pub fn mean_scores(&mut self, samples: &[crate::data::Sample]) -> Result<Vec<crate::metrics::ObjectScore>> {
        use crate::metrics::{ObjectScore, PRESENCE_THRESHOLD, score};
        if samples.is_empty() {
            return Err(Error::InvalidParameter {
                name: "samples",
                value: "0".into(),
                expected: "at least one sample".into(),
            });
        }
        let mut sums: Vec<ObjectScore> = Vec::new();
        // Batches of up to 8 consecutive samples of one size (each scored at its own depth).
        let mut chunks: Vec<&[crate::data::Sample]> = Vec::new();
        let mut start = 0;
        for k in 1..=samples.len() {
            if k == samples.len() || k - start == 8 || samples[k].image.dim() != samples[start].image.dim() {
                chunks.push(&samples[start..k]);
                start = k;
            }
        }
        for chunk in chunks {
            let frames = chunk.iter().map(|s| FrameView::try_from(&s.image)).collect::<oct_core::Result<Vec<_>>>()?;
            let preds = self.encode_batch(&frames)?;
            for (p, s) in preds.iter().zip(chunk) {
                let sc = score(p, &s.surfaces, s.image.ncols(), PRESENCE_THRESHOLD)?;
                if sums.is_empty() {
                    sums = sc
                        .iter()
                        .map(|o| ObjectScore { name: o.name.clone(), jaccard: 0.0, dice: 0.0, mbd: 0.0 })
                        .collect();
                }
                for (acc, o) in sums.iter_mut().zip(&sc) {
                    acc.jaccard += o.jaccard;
                    acc.dice += o.dice;
                    acc.mbd += o.mbd;
                }
            }
        }
        let n = samples.len() as f64;
        for o in &mut sums {
            o.jaccard /= n;
            o.dice /= n;
            o.mbd /= n;
        }
        Ok(sums)
    }
}

impl SurfaceEncoder for AceNetEncoder {
    fn objects(&self) -> Vec<String> {
        self.cfg.objects.clone()
    }

    fn encode(&mut self, frame: FrameView<'_>) -> Result<SurfaceSet> {
        Ok(AceNetEncoder::encode_batch(self, &[frame])?.pop().expect("one frame in, one out"))
    }

    fn encode_batch(&mut self, frames: &[FrameView<'_>]) -> Result<Vec<SurfaceSet>> {
        AceNetEncoder::encode_batch(self, frames)
    }
}

fn parse_config(text: &str, name: &str) -> Result<AceNetConfig> {
    let cfg: AceNetConfig =
        serde_json::from_str(text).map_err(|e| Error::model(name, format!("malformed {CONFIG_FILE}: {e}")))?;
    cfg.check().map_err(|e| Error::model(name, e.to_string()))?;
    Ok(cfg)
}

/// Writes a model folder; refuses to replace existing files unless `overwrite`.
pub fn save_model(cfg: &AceNetConfig, model: &AceNet, dir: &Path, overwrite: bool) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.to_path_buf(), source })?;
    let cfg_path: PathBuf = dir.join(CONFIG_FILE);
    let w = dir.join(WEIGHTS_FILE);
    if !overwrite {
        for p in [&cfg_path, &w] {
            if p.exists() {
                return Err(Error::model(p, "exists; pass overwrite to replace it"));
            }
        }
    }
    let text = serde_json::to_string_pretty(cfg).expect("config serialises");
    std::fs::write(&cfg_path, text).map_err(|source| Error::Io { path: cfg_path.to_path_buf(), source })?;
    model.clone().save_file(&w).map_err(|e| Error::model(&w, e.to_string()))
}
