//! Losses (eq. 3.1 - 3.4) and the two-stage training of sec. 3.3.6.
//!
//! - **Stage 1** (early training): the backbone learns only from the balanced pixel loss
//!   `L_I`; the coordinate, auxiliary and presence losses reach the A-line branches, fusion
//!   and encoders but stop at `f0` (the backbone is frozen for them). Adam, lr `1e-3`.
//! - **Stage 2** (fine-tuning): the weighted sum of eq. 3.4 trains the whole network.
//!   Adam, lr `1e-4`.
//!
//! Coordinates are in fractions of the network depth inside the losses; [`LossParts`]
//! reports the coordinate error in pixels of the network input as well.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use oct_core::params::{Check, Checked};
use serde::{Deserialize, Serialize};

use crate::data::{Sample, resample, resample_surfaces};
use crate::net::{AceNet, AceNetConfig, AceNetOutput};
use crate::{Error, Result};

/// Loss weights `lambda` of eq. 3.4 and the learning-rate schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainParams {
    /// `[lambda_c, lambda_ca, lambda_p, lambda_I]`.
    pub lambda: [f32; 4],
    /// Adam learning rate of stage 1.
    pub lr_stage1: f64,
    /// Adam learning rate of stage 2.
    pub lr_stage2: f64,
}

impl Default for TrainParams {
    fn default() -> Self {
        // Coordinates are fractions of depth (1 px = 1/256), so their L1 terms get a large
        // weight. Presence needs one too: absent A-lines are rare (a guide-wire shadow is
        // 2 - 3 % of a turn), and with lambda_p = 1 a first run never learned to report
        // them (all 89 shadowed A-lines of 16 OCT test frames called present at 18 min).
        Self { lambda: [20.0, 10.0, 10.0, 1.0], lr_stage1: 1e-3, lr_stage2: 1e-4 }
    }
}

impl TrainParams {
    /// Checks the learning rates (each in (0, 1)) and the loss weights (finite, >= 0).
    pub fn check(&self) -> crate::Result<Checked<Self>> {
        Checked::new(self.clone())
    }
}

impl Check for TrainParams {
    type Error = crate::Error;

    fn check_values(&self) -> crate::Result<()> {
        for (name, lr) in [("lr_stage1", self.lr_stage1), ("lr_stage2", self.lr_stage2)] {
            if !(lr > 0.0 && lr < 1.0) {
                let expected = "a learning rate in (0, 1)".into();
                return Err(crate::Error::InvalidParameter { name, value: lr.to_string(), expected });
            }
        }
        if let Some(l) = self.lambda.iter().find(|l| !(l.is_finite() && **l >= 0.0)) {
            let expected = "finite loss weights >= 0".into();
            return Err(crate::Error::InvalidParameter { name: "lambda", value: l.to_string(), expected });
        }
        Ok(())
    }
}

/// Training stage (sec. 3.3.6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Stage {
    /// Backbone trained by the pixel loss only.
    Early,
    /// Everything trained by eq. 3.4.
    FineTune,
}

/// A batch on a device: input frames and every target the losses need.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Frames `[B, 1, A, D]`.
    pub x: Tensor<4>,
    /// True coordinates `[B, 2N, A]` (fractions of depth).
    pub coords: Tensor<3>,
    /// Coordinate weights `[B, 2N, A]`: the true presence of each coordinate's object.
    pub coord_w: Tensor<3>,
    /// True presence `[B, N, A]`.
    pub presence: Tensor<3>,
    /// Presence weights `[B, N, A]`: 1 where the presence is known (every A-line of a
    /// fully supervised sample), 0 elsewhere.
    pub presence_w: Tensor<3>,
    /// True masks `[B, N, A, D / 2]` (the pixel output's resolution).
    pub masks: Tensor<4>,
    /// Balanced pixel weights of eq. 3.1 `[B, N, A, D / 2]`, normalised to sum 1 per object.
    pub mask_w: Tensor<4>,
    /// Down-sampled targets for the auxiliary losses: `(coords, weights, factor)`.
    pub aux: Vec<(Tensor<3>, Tensor<3>, usize)>,
}

impl Batch {
    /// Builds a batch from samples, resampling any whose size differs from the config.
    pub fn new(samples: &[Sample], cfg: &AceNetConfig, device: &Device) -> Result<Self> {
        let (a, d, n) = (cfg.alines, cfg.depth, cfg.n_objects());
        let b = samples.len();
        if b == 0 {
            return Err(Error::config("batch", 0, "at least one sample"));
        }
        let mut x = Vec::with_capacity(b * a * d);
        let mut coords = vec![0f32; b * 2 * n * a];
        let mut coord_w = vec![0f32; b * 2 * n * a];
        let mut presence = vec![0f32; b * n * a];
        let mut presence_w = vec![0f32; b * n * a];
        // The pixel side output is at half depth (see `net`): masks sampled at even depths.
        let dh = d / 2;
        let mut masks = vec![0f32; b * n * a * dh];
        let mut mask_w = vec![0f32; b * n * a * dh];
        for (bi, s) in samples.iter().enumerate() {
            let (na, nd) = s.image.dim();
            if s.surfaces.len() != n {
                return Err(Error::config(
                    "objects",
                    s.surfaces.len(),
                    format!("the sample has {} objects, the network {n}", s.surfaces.len()),
                ));
            }
            let img = resample(s.image.view(), a, d);
            let set = if (na, nd) == (a, d) { s.surfaces.clone() } else { resample_surfaces(&s.surfaces, nd, a, d)? };
            x.extend(img.iter().copied());
            // The sample's A-line mask, at the network's A-lines (nearest source A-line).
            let line_w: Vec<f32> =
                (0..a).map(|i| if s.supervises(((2 * i + 1) * na) / (2 * a)) { 1.0 } else { 0.0 }).collect();
            for (j, surf) in set.surfaces().iter().enumerate() {
                let known = s.supervision.known(j);
                let on = |k: bool| if k { 1.0 } else { 0.0 };
                for i in 0..a {
                    let p = surf.presence()[i] * line_w[i];
                    let base = ((bi * 2 * n) + 2 * j) * a + i;
                    coords[base] = surf.upper()[i] / d as f32;
                    coords[base + a] = surf.lower()[i] / d as f32;
                    coord_w[base] = p * on(known.upper);
                    coord_w[base + a] = p * on(known.lower);
                    presence[(bi * n + j) * a + i] = surf.presence()[i];
                    presence_w[(bi * n + j) * a + i] = on(known.presence) * line_w[i];
                }
                if !known.region {
                    continue;
                }
                let full = surf.mask(d);
                let m = full.slice(ndarray::s![.., ..;2]);
                let off = (bi * n + j) * a * dh;
                let pos = m.iter().filter(|&&v| v).count() as f32;
                let beta = pos / (a * dh) as f32;
                for (k, &v) in m.iter().enumerate() {
                    masks[off + k] = if v { 1.0 } else { 0.0 };
                    // eq. 3.1: negatives weighted by beta, positives by 1 - beta; nothing
                    // on A-lines the sample does not supervise.
                    mask_w[off + k] = if v { 1.0 - beta } else { beta } * line_w[k / dh];
                }
                let sum: f32 = mask_w[off..off + a * dh].iter().sum();
                if sum > 0.0 {
                    mask_w[off..off + a * dh].iter_mut().for_each(|w| *w /= sum * (b * n) as f32);
                }
            }
        }
        let aux = cfg
            .factors()
            .into_iter()
            .map(|s| {
                let m = a / s;
                let mut c = vec![0f32; b * 2 * n * m];
                let mut w = vec![0f32; b * 2 * n * m];
                for row in 0..b * 2 * n {
                    for i in 0..m {
                        let seg = row * a + i * s..row * a + (i + 1) * s;
                        let ws: f32 = coord_w[seg.clone()].iter().sum();
                        let cs: f32 = seg.clone().map(|k| coords[k] * coord_w[k]).sum();
                        // Mean coordinate over the present A-lines of the segment; weight =
                        // the fraction present.
                        c[row * m + i] = if ws > 0.0 { cs / ws } else { 0.0 };
                        w[row * m + i] = ws / s as f32;
                    }
                }
                (
                    Tensor::<3>::from_data(TensorData::new(c, [b, 2 * n, m]), device),
                    Tensor::<3>::from_data(TensorData::new(w, [b, 2 * n, m]), device),
                    s,
                )
            })
            .collect();
        Ok(Self {
            x: Tensor::from_data(TensorData::new(x, [b, 1, a, d]), device),
            coords: Tensor::from_data(TensorData::new(coords, [b, 2 * n, a]), device),
            coord_w: Tensor::from_data(TensorData::new(coord_w, [b, 2 * n, a]), device),
            presence: Tensor::from_data(TensorData::new(presence, [b, n, a]), device),
            presence_w: Tensor::from_data(TensorData::new(presence_w, [b, n, a]), device),
            masks: Tensor::from_data(TensorData::new(masks, [b, n, a, dh]), device),
            mask_w: Tensor::from_data(TensorData::new(mask_w, [b, n, a, dh]), device),
            aux,
        })
    }
}

/// The loss terms of one step, as numbers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LossParts {
    /// The weighted total that was minimised.
    pub total: f32,
    /// `L_c` (eq. 3.2), mean absolute coordinate error over present A-lines, in network pixels.
    pub coord_px: f32,
    /// `L_ca`, the mean of the auxiliary coordinate losses, in network pixels.
    pub aux_px: f32,
    /// `L_p` (eq. 3.3), mean binary cross-entropy.
    pub presence: f32,
    /// `L_I` (eq. 3.1), balanced L1 pixel loss.
    pub pixel: f32,
    /// The ordering term (network pixels): the mean of `max(0, upper - lower)` over every
    /// object and A-line, weighted as `L_c`. A partial annotation trains one boundary of
    /// an object (a lab marks the sheath's outer line); without this term the other
    /// boundary drifts across it and the decoder's sorting swaps the two.
    #[serde(default)]
    pub order_px: f32,
}

fn weighted_l1(pred: Tensor<3>, truth: Tensor<3>, w: Tensor<3>) -> Tensor<1> {
    let num = ((pred - truth).abs() * w.clone()).sum();
    num / (w.sum() + 1e-6)
}

/// Computes the losses of eq. 3.1 - 3.4 for an output; returns the differentiable total
/// and the parts.
pub fn losses(out: &AceNetOutput, batch: &Batch, cfg: &AceNetConfig, p: &TrainParams) -> (Tensor<1>, LossParts) {
    let [lc, lca, lp, li] = p.lambda;
    let d = cfg.depth as f32;
    let l_c = weighted_l1(out.coords.clone(), batch.coords.clone(), batch.coord_w.clone());
    let mut total = l_c.clone() * lc;
    let mut parts = LossParts { coord_px: l_c.into_scalar::<f32>() * d, ..Default::default() };
    let [b, rows, a] = out.coords.dims();
    let pairs = out.coords.clone().reshape([b, rows / 2, 2, a]);
    let upper = pairs.clone().slice([0..b, 0..rows / 2, 0..1, 0..a]);
    let lower = pairs.slice([0..b, 0..rows / 2, 1..2, 0..a]);
    let order = (upper - lower).clamp_min(0.0).mean();
    parts.order_px = order.clone().into_scalar::<f32>() * d;
    total = total + order * lc;
    if !out.auxiliary.is_empty() {
        let mut sum: Option<Tensor<1>> = None;
        for (c, s) in &out.auxiliary {
            let (tc, tw, _) = batch.aux.iter().find(|t| t.2 == *s).expect("aux targets for every factor");
            let l = weighted_l1(c.clone(), tc.clone(), tw.clone());
            sum = Some(match sum {
                Some(acc) => acc + l,
                None => l,
            });
        }
        let l_ca = sum.expect("non-empty") / out.auxiliary.len() as f32;
        parts.aux_px = l_ca.clone().into_scalar::<f32>() * d;
        total = total + l_ca * lca;
    }
    if let Some(pr) = &out.presence {
        let q = pr.clone().clamp(1e-6, 1.0 - 1e-6);
        let t = batch.presence.clone();
        let w = batch.presence_w.clone();
        let ll = t.clone() * q.clone().log() + (t.neg() + 1.0) * (q.neg() + 1.0).log();
        let bce = ((ll * w.clone()).sum() / (w.sum() + 1e-6)).neg();
        parts.presence = bce.clone().into_scalar::<f32>();
        total = total + bce * lp;
    }
    if let Some(pix) = &out.pixel {
        let l_i = ((batch.masks.clone() - pix.clone()).abs() * batch.mask_w.clone()).sum();
        parts.pixel = l_i.clone().into_scalar::<f32>();
        total = total + l_i * li;
    }
    parts.total = total.clone().into_scalar::<f32>();
    (total, parts)
}

/// A network, its Adam state and the schedule, on an autodiff device.
pub struct Trainer {
    /// The configuration.
    pub cfg: AceNetConfig,
    /// The network (on the autodiff device).
    pub model: AceNet,
    /// Loss weights and learning rates ([`Trainer::params`]; checked by [`Trainer::new`] and
    /// `Trainer::start`).
    params: TrainParams,
    optim: ModuleOptimizer,
    device: Device,
}

impl Trainer {
    /// The loss weights and learning rates it trains with.
    pub fn params(&self) -> &TrainParams {
        &self.params
    }

    /// A fresh network on `device` (made autodiff if it is not), seeded.
    pub fn new(cfg: AceNetConfig, params: TrainParams, device: &Device, seed: u64) -> Result<Self> {
        params.check()?;
        let device = if device.is_autodiff() { device.clone() } else { device.clone().autodiff() };
        let model = cfg.init_seeded(&device, seed)?;
        Ok(Self { cfg, model, params, optim: AdamConfig::new().init(), device })
    }

    /// Wraps an existing network (e.g. loaded from a checkpoint) for further training.
    pub fn from_model(cfg: AceNetConfig, model: AceNet, params: TrainParams, device: &Device) -> Self {
        let device = if device.is_autodiff() { device.clone() } else { device.clone().autodiff() };
        let model = model.to_device(&device).train();
        Self { cfg, model, params, optim: AdamConfig::new().init(), device }
    }

    /// The autodiff device.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// One optimisation step on `batch` (built on [`Trainer::device`]).
    pub fn step(&mut self, batch: &Batch, stage: Stage) -> LossParts {
        let detach = stage == Stage::Early;
        let out = self.model.forward(&self.cfg, batch.x.clone(), detach, self.cfg.auxiliary);
        let (total, parts) = losses(&out, batch, &self.cfg, &self.params);
        let grads = GradientsParams::from_grads(total.backward(), &self.model);
        let lr = match stage {
            Stage::Early => self.params.lr_stage1,
            Stage::FineTune => self.params.lr_stage2,
        };
        self.model = self.optim.step(lr, self.model.clone(), grads);
        parts
    }

    /// Losses on `batch` without training (inference-mode BatchNorm).
    pub fn evaluate(&self, batch: &Batch) -> LossParts {
        let model = self.model.valid();
        let dev = model_device(&batch.x);
        let inner = to_inner(batch, &dev);
        let out = model.forward(&self.cfg, inner.x.clone(), false, self.cfg.auxiliary);
        losses(&out, &inner, &self.cfg, &self.params).1
    }

    /// Saves the Adam state (burnpack) for [`Trainer::load_optimizer`].
    pub fn save_optimizer(&self, path: &std::path::Path) -> Result<()> {
        self.optim.to_record().save(path).map_err(|e| Error::model(path, e.to_string()))
    }

    /// Restores the Adam state saved by [`Trainer::save_optimizer`] (for a network loaded
    /// from the same checkpoint).
    pub fn load_optimizer(&mut self, path: &std::path::Path) -> Result<()> {
        let rec = burn::optim::OptimizerRecord::load(path).map_err(|e| Error::model(path, e.to_string()))?;
        self.optim = std::mem::replace(&mut self.optim, AdamConfig::new().init()).load_record(rec);
        Ok(())
    }

    /// The network without autodiff, for inference or saving.
    pub fn inference_model(&self) -> AceNet {
        self.model.valid()
    }
}

fn model_device(x: &Tensor<4>) -> Device {
    x.device().inner()
}

fn to_inner(b: &Batch, dev: &Device) -> Batch {
    Batch {
        x: b.x.clone().to_device(dev),
        coords: b.coords.clone().to_device(dev),
        coord_w: b.coord_w.clone().to_device(dev),
        presence: b.presence.clone().to_device(dev),
        presence_w: b.presence_w.clone().to_device(dev),
        masks: b.masks.clone().to_device(dev),
        mask_w: b.mask_w.clone().to_device(dev),
        aux: b.aux.iter().map(|(c, w, s)| (c.clone().to_device(dev), w.clone().to_device(dev), *s)).collect(),
    }
}
