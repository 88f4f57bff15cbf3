//! Training of both branches on semi-synthetic data generated online (sec. 2.6).
//!
//! **Data.** [`generate_clip`] renders a short video with known warps: a random scene
//! preset ([`OctParams::preset`], scene seeds offset by [`TRAIN_SEED_OFFSET`], so never an
//! evaluation scene), a random condition (static + noise, decorrelating speckle with bright
//! A-lines, evolving pullback) and random NURD strength. Consecutive frames give branch-A
//! pairs ([`warp_samples`]: correlation matrix rows and the true relative warp
//! `P̄ = P_{k-1}^{-1} ∘ P_k`) and branch-B arrays ([`rotation_samples`]). Every clip is new,
//! so no sample is seen twice.
//!
//! **Augmentation** (sec. 2.6.3): a depth shift and a depth scaling, and for branch B an
//! A-line roll, are applied alike to all images of a sample; brightness, contrast and
//! Gaussian noise are drawn for each image separately.
//!
//! **Losses.** Branch A: `L_A = α L_c + (1 - α) L_2` (eq. 2.6 - 2.8) on the fused output,
//! plus `L_2` of each sub-branch (local and global soft-argmax) with weight 0.25 (deep
//! supervision of both paths), plus 0.1 of each scale's global soft-argmax error for B. Branch B:
//! the multi-scale L1 loss (eq. 2.9) `β1 |Δr - t| + β2 |r''' - t| + β3 |r'' - t| + β4 |r' - t|`.
//!
//! **Schedule** ([`Schedule`]): Table 2.1's four stages (a small fixed data set, then three
//! online stages) as fractions of the time budget, with Adam (weight decay 1e-4) instead of
//! SGD (the thesis: either works; Adam converges faster in a CPU hour).

use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use ndarray::{Array2, ArrayView2};
use oct_core::params::{Check, Checked};
use oct_core::synth::catheter::{CatheterParams, CatheterSim, NurdLevel, Style};
use oct_core::synth::nurd::NoiseParams;
use oct_core::synth::nurd::{NurdGenerator, VideoMode};
use oct_core::synth::{NurdParams, OctParams, OctScene, Rng};
use oct_core::{WarpVector, warp};
use serde::{Deserialize, Serialize};

use super::input::{padding, push_padded_rows, roll_rows, sheath_crop};
use super::nets::{RotationNet, RotationNetConfig, WarpNet, WarpNetConfig};
use crate::{CorrelationParams, Error, FastCorrelator, Result};

/// Scene seeds used for training start here (`denurd-eval` uses seeds below 1000).
pub const TRAIN_SEED_OFFSET: u64 = 1_000_000;
/// Scene seeds of the fixed validation set start here.
pub const VALIDATION_SEED_OFFSET: u64 = 2_000_000;

/// Where training clips come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum ClipSource {
    /// The 2-D warp generator ([`oct_core::synth::nurd`]) over the five scene presets.
    #[default]
    Generator,
    /// The catheter simulator ([`oct_core::synth::catheter`]) over the allowed styles.
    Catheter,
    /// Even clips from the generator, odd clips from the catheter simulator.
    Mixed,
}

impl std::str::FromStr for ClipSource {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "generator" | "synth" => Ok(Self::Generator),
            "catheter" => Ok(Self::Catheter),
            "mixed" => Ok(Self::Mixed),
            _ => Err(Error::param("source", s, "must be generator, catheter or mixed")),
        }
    }
}

/// Frame size and clip length of the generated data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct DataParams {
    /// A-lines per frame (832 as in the thesis).
    pub alines: usize,
    /// Depth samples per frame.
    pub depth: usize,
    /// Frames per generated clip (pairs: `frames - 1`).
    pub frames: usize,
    /// A-lines of each branch-A training crop (the network sees `crop + 2 seam_pad` rows).
    pub warp_crop: usize,
    /// Where the clips come from.
    #[serde(default)]
    pub source: ClipSource,
    /// Catheter styles the catheter clips draw from, in the order of [`Style::ALL`]
    /// (random, phantom, clean, clinical); hold a style out by clearing its entry.
    #[serde(default = "all_styles")]
    pub catheter_styles: [bool; 4],
}

fn all_styles() -> [bool; 4] {
    [true; 4]
}

impl Default for DataParams {
    fn default() -> Self {
        Self {
            alines: 832,
            depth: 512,
            frames: 5,
            warp_crop: 256,
            source: ClipSource::Generator,
            catheter_styles: all_styles(),
        }
    }
}

impl DataParams {
    /// Clears `style` from [`DataParams::catheter_styles`]: its clips are neither trained nor
    /// validated on, so it can be evaluated on unseen.
    pub fn hold_out(&mut self, style: Style) {
        if let Some(k) = Style::ALL.iter().position(|&s| s == style) {
            self.catheter_styles[k] = false;
        }
    }

    /// Checks the sizes.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }
}

impl Check for DataParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        if self.alines < 64 || self.depth < 32 {
            return Err(Error::param("data size", format!("{}x{}", self.alines, self.depth), "at least 64 x 32"));
        }
        if self.frames < 2 {
            return Err(Error::param("frames", self.frames, "a clip needs at least 2 frames"));
        }
        if self.warp_crop < 8 || !self.warp_crop.is_multiple_of(4) || self.warp_crop > self.alines {
            return Err(Error::param("warp_crop", self.warp_crop, "a multiple of 4 in 8..=alines"));
        }
        if self.source != ClipSource::Generator && !self.catheter_styles.iter().any(|&b| b) {
            return Err(Error::param("catheter_styles", "none", "catheter clips need at least one style"));
        }
        Ok(())
    }
}

/// One frame of a clip with its true warp.
#[derive(Debug, Clone)]
pub struct ClipFrame {
    /// The frame as acquired.
    pub raw: Array2<f32>,
    /// True warp relative to the clip's frame 0 (`raw[i] = frame_0[(i + warp[i]) mod n]`).
    pub warp: WarpVector,
}

/// A generated clip: frames with their true warps.
#[derive(Debug, Clone)]
pub struct Clip {
    /// The frames, frame 0 first (its warp is zero: it is the reference).
    pub frames: Vec<ClipFrame>,
    /// What made it: `generator/<preset>/<condition>` or `catheter/<style>/<nurd>/<mm/s>`.
    pub origin: String,
    /// Frames skipped between frame 0 and frame 1 (catheter clips): the pair (0, 1) is then
    /// not consecutive and gives no branch-A sample.
    pub gap: usize,
}

/// Renders clip number `index` of the stream `seed_offset` (deterministic) from the
/// spec's [`ClipSource`].
pub fn generate_clip(spec: &DataParams, seed_offset: u64, index: u64) -> Result<Clip> {
    spec.check()?;
    let catheter = match spec.source {
        ClipSource::Generator => false,
        ClipSource::Catheter => true,
        ClipSource::Mixed => index % 2 == 1,
    };
    if catheter { catheter_clip(spec, seed_offset + index) } else { generator_clip(spec, seed_offset + index) }
}

/// A catheter-simulator clip: a style drawn from the allowed ones (random twice as often,
/// it is the widest), a NURD kind (strong, mild, periodic only, stick-slip only), a
/// pullback speed (static, 1, 5, 20 mm/s or anywhere in 0 - 20) and a gap of 0 - 11
/// frames between the reference (frame 0) and the rest, so branch B sees references that
/// the scene has moved away from.
fn catheter_clip(spec: &DataParams, seed: u64) -> Result<Clip> {
    let mut rng = Rng::derive(seed, 0xCA7E);
    let mut styles: Vec<Style> =
        Style::ALL.iter().zip(spec.catheter_styles).filter(|(_, on)| *on).map(|(s, _)| *s).collect();
    if styles.contains(&Style::Random) {
        styles.push(Style::Random);
    }
    let style = styles[rng.below(styles.len())];
    let nurd = [NurdLevel::Strong, NurdLevel::Strong, NurdLevel::Mild, NurdLevel::Periodic, NurdLevel::StickSlip]
        [rng.below(5)];
    let mut params = CatheterParams::from_style(style, nurd, seed)?;
    params.pullback_speed_m_s = match rng.below(5) {
        0 => 0.0,
        1 => 1e-3,
        2 => 5e-3,
        3 => 20e-3,
        _ => rng.range(0.0, 20e-3),
    };
    let mut sim = CatheterSim::new(params.clone(), spec.alines, spec.depth, seed ^ 0x51AB)?;
    let first = sim.next_frame()?;
    let gap = rng.below(12);
    for _ in 0..gap {
        sim.next_frame()?;
    }
    let inv0 = first.warp_absolute.inverse();
    let mut frames = vec![ClipFrame { raw: first.image, warp: WarpVector::zeros(spec.alines)? }];
    for _ in 1..spec.frames {
        let f = sim.next_frame()?;
        frames.push(ClipFrame { warp: inv0.compose(&f.warp_absolute)?, raw: f.image });
    }
    Ok(Clip {
        frames,
        origin: format!("catheter/{}/{}/{:.1}mm_s", style.name(), nurd.name(), params.pullback_speed_m_s * 1e3),
        gap,
    })
}

/// A 2-D generator clip (the five scene presets, three conditions).
fn generator_clip(spec: &DataParams, seed: u64) -> Result<Clip> {
    let mut rng = Rng::derive(seed, 0xC11F);
    let preset = OctParams::PRESETS[rng.below(OctParams::PRESETS.len())];
    let params = OctParams::preset(preset)?;
    let scene = OctScene::builder(spec.alines, spec.depth).seed(seed).params(params).build()?;
    let mode = [VideoMode::Noise, VideoMode::Speckle, VideoMode::Pullback][rng.below(3)];
    let nurd = NurdParams {
        max_shift: rng.range(8.0, 25.0) as f32,
        max_rotation_step: rng.range(0.5, 3.0) as f32,
        bright_alines: if rng.uniform() < 0.4 { rng.below(9) } else { 0 },
        noise: NoiseParams {
            gaussian_std: rng.range(0.01, 0.05) as f32,
            salt_pepper: rng.range(0.0, 0.002) as f32,
            shot: rng.range(0.0, 0.02) as f32,
        },
        ..NurdParams::default()
    };
    let frames = NurdGenerator::new(&scene, mode, spec.frames, nurd, seed ^ 0x5EED)?
        .map(|f| f.map(|f| ClipFrame { raw: f.raw, warp: f.warp }))
        .collect::<std::result::Result<Vec<_>, oct_core::Error>>()?;
    Ok(Clip { frames, origin: format!("generator/{preset}/{mode:?}"), gap: 0 })
}

/// Geometric augmentation drawn once per sample and applied alike to all its images.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    depth_shift: f32,
    depth_scale: f32,
}

impl Geometry {
    fn draw(rng: &mut Rng) -> Self {
        Self { depth_shift: rng.range(-8.0, 8.0) as f32, depth_scale: rng.range(0.9, 1.1) as f32 }
    }

    /// `out[i, z] = img[i, (z - shift) / scale]`, linear, zero outside.
    fn apply(&self, img: ArrayView2<'_, f32>) -> Array2<f32> {
        let (n, d) = img.dim();
        let mut out = Array2::<f32>::zeros((n, d));
        let taps: Vec<(usize, f32, bool)> = (0..d)
            .map(|z| {
                let src = (z as f32 - self.depth_shift) / self.depth_scale;
                let j = src.floor();
                (j.max(0.0) as usize, src - j, src >= 0.0 && src <= (d - 1) as f32)
            })
            .collect();
        for (mut o, line) in out.rows_mut().into_iter().zip(img.rows()) {
            for (z, &(j, f, inside)) in taps.iter().enumerate() {
                if inside {
                    let b = line[(j + 1).min(d - 1)];
                    o[z] = line[j] * (1.0 - f) + b * f;
                }
            }
        }
        out
    }
}

/// Per-image photometric augmentation: contrast, brightness, extra Gaussian noise.
fn photometric(img: &mut Array2<f32>, rng: &mut Rng) {
    let c = rng.range(0.8, 1.2) as f32;
    let b = rng.range(-0.08, 0.08) as f32;
    let s = rng.range(0.0, 0.02) as f32;
    for v in img.iter_mut() {
        let noise = if s > 0.0 { s * rng.normal() as f32 } else { 0.0 };
        *v = (c * (*v - 0.5) + 0.5 + b + noise).clamp(0.0, 1.0);
    }
}

/// A branch-A sample: padded correlation rows and the true warp of the central rows.
#[derive(Debug, Clone)]
pub struct WarpSample {
    /// `(crop + 2 seam_pad) x w` rows of the correlation matrix, row-major.
    pub matrix: Vec<f32>,
    /// True relative warp of the `crop` central rows.
    pub truth: Vec<f32>,
}

/// The true relative warp between consecutive raw frames:
/// `raw_k[i] = raw_{k-1}[i + P̄[i]]`, i.e. `P̄ = P_{k-1}^{-1} ∘ P_k`.
pub fn relative_warp(previous: &WarpVector, newest: &WarpVector) -> Result<WarpVector> {
    Ok(previous.inverse().compose(newest)?)
}

/// Branch-A samples from every consecutive pair of `clip`: each pair is augmented,
/// correlated (window `window`, patch 3, rows standardised, as the [`crate::Stabilizer`]
/// does) and cut into `crops` crops of `spec.warp_crop` rows at random offsets.
pub fn warp_samples(
    clip: &Clip,
    spec: &DataParams,
    cfg: &WarpNetConfig,
    crops: usize,
    rng: &mut Rng,
) -> Result<Vec<WarpSample>> {
    let corr = FastCorrelator::new(CorrelationParams { window: cfg.window, patch: 3, normalize_rows: true })?;
    let mut out = Vec::new();
    let first_pair = if clip.gap > 0 { 2 } else { 1 };
    for k in first_pair..clip.frames.len() {
        let (prev, next) = (&clip.frames[k - 1], &clip.frames[k]);
        let g = Geometry::draw(rng);
        let mut a = g.apply(prev.raw.view());
        let mut b = g.apply(next.raw.view());
        photometric(&mut a, rng);
        photometric(&mut b, rng);
        let m = corr.correlate_arrays(b.view(), a.view())?;
        let truth = relative_warp(&prev.warp, &next.warp)?;
        let n = m.values.nrows();
        for _ in 0..crops {
            let start = rng.below(n);
            let rows: Vec<usize> =
                (0..spec.warp_crop + 2 * cfg.seam_pad).map(|r| (start + n + r - cfg.seam_pad) % n).collect();
            let mut matrix = Vec::with_capacity(rows.len() * cfg.window);
            for &r in &rows {
                matrix.extend(m.values.row(r).iter().copied());
            }
            let t = rows[cfg.seam_pad..cfg.seam_pad + spec.warp_crop].iter().map(|&r| truth.as_slice()[r]).collect();
            out.push(WarpSample { matrix, truth: t });
        }
    }
    Ok(out)
}

/// A branch-B sample: the three padded crops and the true residual rotation.
#[derive(Debug, Clone)]
pub struct RotationSample {
    /// `3 x L x crop_rows` (newest rolled by the prior, previous corrected, reference).
    pub crops: Vec<f32>,
    /// True residual `r_k - prior` (A-line pixels).
    pub residual: f32,
}

/// Branch-B samples from frames `1..` of `clip`, two per frame with their own augmentation,
/// prior and `δ`: reference = frame 0, newest = frame `k`,
/// previous corrected = frame `k-1` corrected with its true warp and rotated by a residual
/// error within `±delta_max` (Table 2.1's `δ`), the prior = the true rotation plus an error
/// within `±(radius - 1)`, rounded.
pub fn rotation_samples(
    clip: &Clip,
    cfg: &RotationNetConfig,
    delta_max: f32,
    rng: &mut Rng,
) -> Result<Vec<RotationSample>> {
    let mut out = Vec::new();
    let reference = &clip.frames[0];
    let n = reference.raw.nrows();
    let (lo, hi) = padding(n, cfg.seam_pad);
    for k in (1..clip.frames.len()).flat_map(|k| [k, k]) {
        let (prev, next) = (&clip.frames[k - 1], &clip.frames[k]);
        let g = Geometry::draw(rng);
        let roll = rng.below(n) as i64;
        let delta = rng.range(-(delta_max as f64), delta_max as f64) as f32;
        let corrected = warp::rotate(warp::correct(prev.raw.view(), &prev.warp)?.view(), delta)?;
        let mut imgs = [next.raw.clone(), corrected, reference.raw.clone()];
        for img in imgs.iter_mut() {
            *img = roll_rows(g.apply(img.view()).view(), roll);
            photometric(img, rng);
        }
        let r = next.warp.mean();
        let err = rng.range(-(cfg.radius as f64 - 1.0), cfg.radius as f64 - 1.0) as f32;
        let prior = (r + err).round() as i64;
        let newest = roll_rows(sheath_crop(imgs[0].view(), cfg.crop_fraction, cfg.crop_rows).view(), prior);
        let mut crops = Vec::new();
        push_padded_rows(newest.view(), lo, hi, &mut crops);
        for img in &imgs[1..] {
            push_padded_rows(sheath_crop(img.view(), cfg.crop_fraction, cfg.crop_rows).view(), lo, hi, &mut crops);
        }
        out.push(RotationSample { crops, residual: r - prior as f32 });
    }
    Ok(out)
}

/// One stage of Table 2.1 (adapted to a CPU budget).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stage {
    /// Name: `SDS` (small fixed data set), `S1`, `S2`, `S3` (online).
    pub name: &'static str,
    /// Fraction of the budget at which the stage ends.
    pub until: f64,
    /// Learning rate.
    pub lr: f64,
    /// Batch size.
    pub batch: usize,
    /// Continuity weight `α` (branch A).
    pub alpha: f32,
    /// Multi-scale weights `β` (branch B).
    pub beta: [f32; 4],
    /// Largest residual error `δ_m` of the previous corrected frame (branch B, px).
    pub delta_max: f32,
}

/// The staged schedule.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Schedule {
    /// The stages, in order.
    pub stages: Vec<Stage>,
}

impl Schedule {
    /// Whether a stage trains on the small fixed data set (a stage named `SDS`), which
    /// then needs [`crate::cnn::fit::FitParams::sds_clips`] >= 1.
    pub fn has_sds(&self) -> bool {
        self.stages.iter().any(|st| st.name == "SDS")
    }

    /// Multiplies every stage's learning rate by `factor` (in (0, 10], e.g. 0.3 when
    /// fine-tuning).
    pub fn scale_lr(&mut self, factor: f64) -> Result<()> {
        if !(factor.is_finite() && factor > 0.0 && factor <= 10.0) {
            return Err(Error::param("lr_scale", factor, "a factor in (0, 10]"));
        }
        self.stages.iter_mut().for_each(|st| st.lr *= factor);
        Ok(())
    }

    /// Table 2.1 adapted: the stage boundaries are fractions of the budget (the thesis
    /// switched on validation plateaus over 48 h); learning rates are Adam's, 10x larger
    /// than the thesis' SGD rates and decaying 2-4x per stage instead of 10x; batch sizes
    /// fit a CPU and grow instead of shrinking; `α`, `β` and `δ_m` follow the table.
    pub fn table_2_1(branch: Branch) -> Self {
        let st =
            |name, until, lr, batch, alpha, beta, delta_max| Stage { name, until, lr, batch, alpha, beta, delta_max };
        let stages = match branch {
            Branch::A => vec![
                st("SDS", 0.1, 3e-3, 8, 0.2, [0.0; 4], 0.0),
                st("S1", 0.45, 2e-3, 8, 0.1, [0.0; 4], 0.0),
                st("S2", 0.8, 7e-4, 12, 0.1, [0.0; 4], 0.0),
                st("S3", 1.0, 2e-4, 16, 0.02, [0.0; 4], 0.0),
            ],
            Branch::B => vec![
                st("SDS", 0.1, 3e-3, 8, 0.0, [0.25; 4], 0.0),
                st("S1", 0.45, 2e-3, 8, 0.0, [0.3, 0.3, 0.2, 0.2], 0.0),
                st("S2", 0.8, 7e-4, 8, 0.0, [0.4, 0.3, 0.15, 0.15], 0.5),
                st("S3", 1.0, 2e-4, 12, 0.0, [0.5, 0.3, 0.1, 0.1], 1.5),
            ],
        };
        Self { stages }
    }

    /// The stage at `fraction` of the budget (the last one past the end).
    pub fn at(&self, fraction: f64) -> &Stage {
        self.stages.iter().find(|s| fraction < s.until).unwrap_or_else(|| self.stages.last().expect("non-empty"))
    }
}

/// Which branch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Branch {
    /// Warp vector (correlation matrix).
    A,
    /// Group rotation (sheath crops).
    B,
}

impl Branch {
    /// The branch's model configuration at its default size.
    pub fn default_model(self) -> super::ModelConfig {
        match self {
            Branch::A => super::ModelConfig::Warp(super::nets::WarpNetConfig::default()),
            Branch::B => super::ModelConfig::Rotation(super::nets::RotationNetConfig::default()),
        }
    }

    /// What the branch's validation metric is.
    pub fn metric(self) -> &'static str {
        match self {
            Branch::A => "warp MSE px^2 (central 256 rows of each crop)",
            Branch::B => "mean |residual rotation error| px",
        }
    }
}

/// `a` or `b` (either case).
impl std::str::FromStr for Branch {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "a" | "A" => Ok(Branch::A),
            "b" | "B" => Ok(Branch::B),
            _ => Err(Error::param("branch", s, "a (warp vector) or b (group rotation)")),
        }
    }
}

/// `a` or `b`.
impl std::fmt::Display for Branch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Branch::A => "a",
            Branch::B => "b",
        })
    }
}

/// Loss values of one step (means over the batch).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StepLoss {
    /// The optimised total.
    pub total: f32,
    /// Branch A: `L_2` of the fused output (px²); branch B: `|Δr - t|` (px).
    pub main: f32,
}

/// Batched branch-A tensors.
pub fn warp_batch(samples: &[WarpSample], cfg: &WarpNetConfig, device: &Device) -> (Tensor<4>, Tensor<2>) {
    let b = samples.len();
    let crop = samples[0].truth.len();
    let l = crop + 2 * cfg.seam_pad;
    let x: Vec<f32> = samples.iter().flat_map(|s| s.matrix.iter().copied()).collect();
    let t: Vec<f32> = samples.iter().flat_map(|s| s.truth.iter().copied()).collect();
    (
        Tensor::from_data(TensorData::new(x, [b, 1, l, cfg.window]), device),
        Tensor::from_data(TensorData::new(t, [b, crop]), device),
    )
}

/// Batched branch-B tensors.
pub fn rotation_batch(samples: &[RotationSample], cfg: &RotationNetConfig, device: &Device) -> (Tensor<4>, Tensor<1>) {
    let b = samples.len();
    let l = samples[0].crops.len() / (3 * cfg.crop_rows);
    let x: Vec<f32> = samples.iter().flat_map(|s| s.crops.iter().copied()).collect();
    let t: Vec<f32> = samples.iter().map(|s| s.residual).collect();
    (
        Tensor::from_data(TensorData::new(x, [b, 3, l, cfg.crop_rows]), device),
        Tensor::from_data(TensorData::new(t, [b]), device),
    )
}

/// Branch-A loss on the central `crop` rows: `α L_c + (1 - α) L_2` of the fused output plus
/// `0.25 L_2` of each sub-branch, local and global. Returns (total, fused `L_2`).
pub fn warp_loss(net: &WarpNet, x: Tensor<4>, truth: Tensor<2>, pad: usize, alpha: f32) -> (Tensor<1>, Tensor<1>) {
    let [b, crop] = truth.dims();
    let out = net.forward(x);
    let mid = |t: Tensor<2>| t.slice([0..b, pad..pad + crop]);
    let (p, p1, p2) = (mid(out.warp), mid(out.sub1), mid(out.sub2));
    let [g1, g2] = out.global.map(mid);
    let l2 = (p.clone() - truth.clone()).powi_scalar(2).mean();
    let lc = (p.clone().slice([0..b, 1..crop]) - p.slice([0..b, 0..crop - 1])).powi_scalar(2).mean();
    let mut aux = (p1 - truth.clone()).powi_scalar(2).mean() + (p2 - truth.clone()).powi_scalar(2).mean();
    for g in [g1, g2] {
        aux = aux + (g - truth.clone()).powi_scalar(2).mean();
    }
    let total = lc * alpha + l2.clone() * (1.0 - alpha) + aux * 0.25;
    (total, l2)
}

/// Branch-B multi-scale L1 loss (eq. 2.9), plus `0.1 |r - t|` of each scale's global
/// soft-argmax. Returns (total, `|Δr - t|`).
pub fn rotation_loss(
    net: &RotationNet,
    x: Tensor<4>,
    truth: Tensor<1>,
    pad: usize,
    n: usize,
    beta: [f32; 4],
) -> (Tensor<1>, Tensor<1>) {
    let out = net.forward(x, pad, n);
    let main = (out.rotation - truth.clone()).abs().mean();
    let mut total = main.clone() * beta[0];
    for (s, w) in out.scales.into_iter().zip(&beta[1..]) {
        total = total + (s - truth.clone()).abs().mean() * *w;
    }
    for g in out.global {
        total = total + (g - truth.clone()).abs().mean() * 0.1;
    }
    (total, main)
}

/// Adam with weight decay 1e-4 (sec. 2.6.3).
pub fn optimizer() -> ModuleOptimizer {
    AdamConfig::new().with_weight_decay(Some(WeightDecayConfig::new(1e-4))).init()
}

/// A training state for either branch.
// One trainee exists per training run: the size difference of the variants costs nothing.
#[allow(clippy::large_enum_variant)]
pub enum Trainee {
    /// Branch A.
    A(WarpNetConfig, WarpNet),
    /// Branch B.
    B(RotationNetConfig, RotationNet),
}

/// Samples of either branch.
pub enum Samples {
    /// Branch A.
    A(Vec<WarpSample>),
    /// Branch B.
    B(Vec<RotationSample>),
}

impl Samples {
    /// Number of samples.
    pub fn len(&self) -> usize {
        match self {
            Samples::A(v) => v.len(),
            Samples::B(v) => v.len(),
        }
    }
    /// No samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl Trainee {
    /// One optimisation step on `samples` with `stage`'s parameters; the network must live
    /// on an autodiff device.
    pub fn step(
        &mut self,
        optim: &mut ModuleOptimizer,
        samples: &Samples,
        stage: &Stage,
        device: &Device,
    ) -> Result<StepLoss> {
        match (self, samples) {
            (Trainee::A(cfg, net), Samples::A(s)) => {
                let (x, t) = warp_batch(s, cfg, device);
                let (total, l2) = warp_loss(net, x, t, cfg.seam_pad, stage.alpha);
                let loss = StepLoss { total: scalar(total.clone())?, main: scalar(l2)? };
                let grads = GradientsParams::from_grads(total.backward(), &*net);
                *net = optim.step(stage.lr, net.clone(), grads);
                Ok(loss)
            }
            (Trainee::B(cfg, net), Samples::B(s)) => {
                let (x, t) = rotation_batch(s, cfg, device);
                let n = real_alines(s, cfg);
                let (lo, _) = padding(n, cfg.seam_pad);
                let (total, main) = rotation_loss(net, x, t, lo, n, stage.beta);
                let loss = StepLoss { total: scalar(total.clone())?, main: scalar(main)? };
                let grads = GradientsParams::from_grads(total.backward(), &*net);
                *net = optim.step(stage.lr, net.clone(), grads);
                Ok(loss)
            }
            _ => Err(Error::param("samples", "other branch", "samples must match the trained branch")),
        }
    }

    /// Validation error on `samples` with inference-mode BatchNorm: branch A the warp MSE
    /// (px²), branch B the mean absolute rotation error (px).
    pub fn validate(&self, samples: &Samples) -> Result<f32> {
        let mut sum = 0.0f64;
        let mut count = 0usize;
        match (self, samples) {
            (Trainee::A(cfg, net), Samples::A(s)) => {
                let net = net.valid();
                let dev = net.devices()[0].clone();
                for chunk in s.chunks(16) {
                    let (x, t) = warp_batch(chunk, cfg, &dev);
                    let (_, l2) = warp_loss(&net, x, t, cfg.seam_pad, 0.0);
                    sum += scalar(l2)? as f64 * chunk.len() as f64;
                    count += chunk.len();
                }
            }
            (Trainee::B(cfg, net), Samples::B(s)) => {
                let net = net.valid();
                let dev = net.devices()[0].clone();
                let n = real_alines(s, cfg);
                let (lo, _) = padding(n, cfg.seam_pad);
                for chunk in s.chunks(16) {
                    let (x, t) = rotation_batch(chunk, cfg, &dev);
                    let (_, main) = rotation_loss(&net, x, t, lo, n, [1.0, 0.0, 0.0, 0.0]);
                    sum += scalar(main)? as f64 * chunk.len() as f64;
                    count += chunk.len();
                }
            }
            _ => return Err(Error::param("samples", "other branch", "samples must match the trained branch")),
        }
        Ok((sum / count.max(1) as f64) as f32)
    }
}

/// The real A-line count behind padded branch-B crops.
fn real_alines(s: &[RotationSample], cfg: &RotationNetConfig) -> usize {
    let l = s[0].crops.len() / (3 * cfg.crop_rows);
    // l = n + 2 pad + (ext - n) with ext = ceil4(n): n is the largest value giving l.
    (1..=l)
        .rev()
        .find(|&n| {
            let (lo, hi) = padding(n, cfg.seam_pad);
            n + lo + hi == l
        })
        .unwrap_or(l)
}

fn scalar(t: Tensor<1>) -> Result<f32> {
    let v =
        t.into_data().convert::<f32>().try_into_vec::<f32>().map_err(|e| Error::model("<training>", e.to_string()))?;
    v.first().copied().ok_or_else(|| Error::model("<training>", "empty loss"))
}

/// Branch-A samples generated from clips `first..first + clips` of stream `seed_offset`.
pub fn warp_set(
    spec: &DataParams,
    cfg: &WarpNetConfig,
    seed_offset: u64,
    first: u64,
    clips: u64,
    crops: usize,
) -> Result<Vec<WarpSample>> {
    use rayon::prelude::*;
    let sets: Vec<Result<Vec<WarpSample>>> = (first..first + clips)
        .into_par_iter()
        .map(|i| {
            let clip = generate_clip(spec, seed_offset, i)?;
            warp_samples(&clip, spec, cfg, crops, &mut Rng::derive(seed_offset + i, 0xA))
        })
        .collect();
    Ok(sets.into_iter().collect::<Result<Vec<_>>>()?.into_iter().flatten().collect())
}

/// Branch-B samples generated from clips `first..first + clips` of stream `seed_offset`.
pub fn rotation_set(
    spec: &DataParams,
    cfg: &RotationNetConfig,
    seed_offset: u64,
    first: u64,
    clips: u64,
    delta_max: f32,
) -> Result<Vec<RotationSample>> {
    use rayon::prelude::*;
    let sets: Vec<Result<Vec<RotationSample>>> = (first..first + clips)
        .into_par_iter()
        .map(|i| {
            let clip = generate_clip(spec, seed_offset, i)?;
            rotation_samples(&clip, cfg, delta_max, &mut Rng::derive(seed_offset + i, 0xB))
        })
        .collect();
    Ok(sets.into_iter().collect::<Result<Vec<_>>>()?.into_iter().flatten().collect())
}
