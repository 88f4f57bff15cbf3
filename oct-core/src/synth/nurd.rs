//! Non-uniform rotational distortion (NURD) with known truth (sec. 2.6.2, 2.7.1).
//!
//! - [`random_warp`]: warping vectors drawn uniformly in `[-m_s, m_s]` per A-line and then
//!   circularly Gaussian-smoothed with a sigma picked from a set (the thesis: 3, 5, 7), or
//!   drawn at a few knots and interpolated (the author's public generator).
//! - [`NurdGenerator`]: a distorted video, frame by frame, with the true warp of every frame
//!   relative to frame 0 (`P_k = r_k 1 + P_a,k`, frame 0 all zeros): a static scene with
//!   noise, a static scene with speckle decorrelation and bright A-line artefacts, or an
//!   evolving pullback where the tissue drifts and its speckle decorrelates while the sheath
//!   stays.
//! - [`warp_pair`] (branch-A training pairs) and [`rotation_sample`] (branch-B image arrays).
//!
//! All images here are display images in `[0, 1]`; noise is applied after distortion, as
//! the acquisition would.

use crate::params::{Check, Checked};
use ndarray::Array2;

use super::{OctScene, Rng, ScattererField, SceneImage};
use crate::frame::check_frame_view;
use crate::{Error, Result, SurfaceSet, WarpVector, warp};

/// How random warping vectors are shaped.
#[derive(Debug, Clone, PartialEq)]
pub enum WarpShape {
    /// Uniform per A-line, then Gaussian smoothing with a sigma (A-line pixels) picked from
    /// the list (thesis sec. 2.6.2: 3, 5 or 7).
    Smoothed(Vec<f32>),
    /// Uniform values at a number of knots (picked in `min..=max`), interpolated around the
    /// circle with periodic cosine interpolation, then smoothed with `sigma`.
    Knots {
        /// Fewest knots.
        min: usize,
        /// Most knots.
        max: usize,
        /// Smoothing sigma after interpolation (A-line pixels).
        sigma: f32,
    },
}

/// Per-frame acquisition noise on display images.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseParams {
    /// Standard deviation of additive Gaussian noise.
    pub gaussian_std: f32,
    /// Fraction of pixels set to 0 or 1 (salt and pepper).
    pub salt_pepper: f32,
    /// Shot noise scale: `v + sqrt(scale * v) N(0, 1)`.
    pub shot: f32,
}

/// Parameters of the NURD generator.
#[derive(Debug, Clone, PartialEq)]
pub struct NurdParams {
    /// `m_s`: bound of the uniform draw of the non-uniform part (A-line pixels).
    pub max_shift: f32,
    /// Shape of the non-uniform part.
    pub shape: WarpShape,
    /// Bound of the per-frame group-rotation step `|Δr|` (A-line pixels).
    pub max_rotation_step: f32,
    /// Frames during which the drift keeps one sign before reversing.
    pub drift_period: usize,
    /// Standard deviation of the shaking added to each rotation step (A-line pixels).
    pub shake_std: f32,
    /// Noise added to every raw frame.
    pub noise: NoiseParams,
    /// Bright A-line artefacts per frame.
    pub bright_alines: usize,
    /// Brightness added to those A-lines (fraction of the remaining range).
    pub bright_gain: f32,
}

impl Default for NurdParams {
    fn default() -> Self {
        Self {
            max_shift: 20.0,
            shape: WarpShape::Smoothed(vec![3.0, 5.0, 7.0]),
            max_rotation_step: 2.0,
            drift_period: 50,
            shake_std: 0.5,
            noise: NoiseParams { gaussian_std: 0.03, salt_pepper: 0.001, shot: 0.01 },
            bright_alines: 0,
            bright_gain: 0.6,
        }
    }
}

impl NurdParams {
    /// Validates the parameters.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(self.clone())
    }
}

impl Check for NurdParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        let fin = |name: &'static str, v: f32, max: f32| {
            if v.is_finite() && (0.0..=max).contains(&v) {
                Ok(())
            } else {
                Err(Error::param(name, v, format!("must be finite and in [0, {max}]")))
            }
        };
        fin("max_shift", self.max_shift, 1e4)?;
        fin("max_rotation_step", self.max_rotation_step, 1e4)?;
        fin("shake_std", self.shake_std, 1e4)?;
        fin("noise.gaussian_std", self.noise.gaussian_std, 10.0)?;
        fin("noise.salt_pepper", self.noise.salt_pepper, 1.0)?;
        fin("noise.shot", self.noise.shot, 10.0)?;
        fin("bright_gain", self.bright_gain, 1.0)?;
        if self.drift_period == 0 {
            return Err(Error::param("drift_period", 0, "must be at least 1 frame"));
        }
        match &self.shape {
            WarpShape::Smoothed(s) => {
                let bad = s.iter().position(|v| !(v.is_finite() && *v >= 0.0 && *v <= 1e4));
                if s.is_empty() || bad.is_some() {
                    let value = bad.map_or_else(|| "no sigma".to_string(), |k| format!("sigma {k} = {}", s[k]));
                    return Err(Error::param(
                        "WarpShape::Smoothed",
                        value,
                        "needs at least one finite sigma in [0, 1e4]",
                    ));
                }
            }
            WarpShape::Knots { min, max, sigma } => {
                if *min < 2 || max < min || !sigma.is_finite() || *sigma < 0.0 {
                    return Err(Error::param(
                        "WarpShape::Knots",
                        format!("{min}..={max}, sigma {sigma}"),
                        "needs 2 <= min <= max and sigma >= 0",
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Circular Gaussian smoothing of a periodic signal.
fn smooth_circular(v: &[f32], sigma: f32) -> Vec<f32> {
    let n = v.len();
    if sigma <= 0.0 {
        return v.to_vec();
    }
    let r = ((4.0 * sigma).ceil() as usize).min(n / 2);
    let k: Vec<f32> = (0..=2 * r)
        .map(|t| {
            let x = t as f32 - r as f32;
            (-(x * x) / (2.0 * sigma * sigma)).exp()
        })
        .collect();
    let s: f32 = k.iter().sum();
    (0..n).map(|i| k.iter().enumerate().map(|(t, &w)| w * v[(i + n + t - r) % n]).sum::<f32>() / s).collect()
}

/// Draws a random warping vector for `n` A-lines (sec. 2.6.2).
///
/// The result is scaled down if needed so that its slope stays above -0.9 pixel per A-line:
/// `i + P[i]` then stays monotone, as it is for a physical rotation, and the warp is
/// invertible.
///
/// ```
/// use oct_core::synth::{nurd::random_warp, NurdParams, Rng};
/// let p = random_warp(832, &NurdParams::default(), &mut Rng::new(1))?;
/// assert_eq!(p.len(), 832);
/// assert!(p.as_slice().iter().all(|v| v.abs() <= 20.0));
/// # Ok::<(), oct_core::Error>(())
/// ```
pub fn random_warp(n: usize, params: &NurdParams, rng: &mut Rng) -> Result<WarpVector> {
    params.check()?;
    if n < 2 {
        return Err(Error::param("n_alines", n, "must be at least 2"));
    }
    let m = params.max_shift as f64;
    let mut v: Vec<f32> = match &params.shape {
        WarpShape::Smoothed(sigmas) => {
            let raw: Vec<f32> = (0..n).map(|_| rng.range(-m, m) as f32).collect();
            let sigma = *rng.pick(sigmas).expect("validated non-empty");
            smooth_circular(&raw, sigma)
        }
        WarpShape::Knots { min, max, sigma } => {
            let k = min + rng.below(max - min + 1);
            let knots: Vec<f64> = (0..k).map(|_| rng.range(-m, m)).collect();
            let raw: Vec<f32> = (0..n)
                .map(|i| {
                    let x = i as f64 * k as f64 / n as f64;
                    let j = x.floor() as usize % k;
                    let f = x - x.floor();
                    let w = 0.5 - 0.5 * (std::f64::consts::PI * f).cos();
                    (knots[j] * (1.0 - w) + knots[(j + 1) % k] * w) as f32
                })
                .collect();
            smooth_circular(&raw, *sigma)
        }
    };
    let min_slope = (0..n).map(|i| v[(i + 1) % n] - v[i]).fold(f32::INFINITY, f32::min);
    if min_slope < -0.9 {
        let s = 0.9 / -min_slope;
        v.iter_mut().for_each(|x| *x *= s);
    }
    WarpVector::new(v)
}

/// Adds Gaussian, shot and salt-and-pepper noise to a display image (values kept in [0, 1]).
pub fn add_noise(img: &mut Array2<f32>, noise: &NoiseParams, rng: &mut Rng) {
    for v in img.iter_mut() {
        let mut x = *v;
        if noise.shot > 0.0 {
            x += (noise.shot * x.max(0.0)).sqrt() * rng.normal() as f32;
        }
        if noise.gaussian_std > 0.0 {
            x += noise.gaussian_std * rng.normal() as f32;
        }
        if noise.salt_pepper > 0.0 && (rng.uniform() as f32) < noise.salt_pepper {
            x = if rng.uniform() < 0.5 { 0.0 } else { 1.0 };
        }
        *v = x.clamp(0.0, 1.0);
    }
}

/// Brightens `count` random A-lines: `v + gain (1 - v)` (bright A-line artefacts).
pub fn add_bright_alines(img: &mut Array2<f32>, count: usize, gain: f32, rng: &mut Rng) {
    let n = img.nrows();
    for _ in 0..count {
        let i = rng.below(n);
        let g = gain * rng.range(0.5, 1.0) as f32;
        img.row_mut(i).mapv_inplace(|v| v + g * (1.0 - v));
    }
}

/// What the video shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VideoMode {
    /// A static scene; each raw frame gets fresh Gaussian, shot and salt-and-pepper noise.
    Noise,
    /// A static scene whose tissue speckle partly decorrelates every frame (correlation 0.8
    /// frame to frame; the sheath keeps its speckle), with bright A-line artefacts and noise
    /// (the thesis' "high-intensity A-line speckle" condition).
    Speckle,
    /// An evolving pullback: the tissue surface drifts, vessels move and speckle decorrelates
    /// from frame to frame while the sheath stays; plus noise.
    Pullback,
}

impl VideoMode {
    /// Parses `noise`, `speckle` or `pullback`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "noise" => Ok(Self::Noise),
            "speckle" => Ok(Self::Speckle),
            "pullback" => Ok(Self::Pullback),
            _ => Err(Error::param("mode", s, "expected noise, speckle or pullback")),
        }
    }

    /// The name [`VideoMode::parse`] reads: `noise`, `speckle` or `pullback`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Noise => "noise",
            Self::Speckle => "speckle",
            Self::Pullback => "pullback",
        }
    }
}

impl std::fmt::Display for VideoMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One generated frame.
#[derive(Debug, Clone)]
pub struct VideoFrame {
    /// The distorted, noisy frame as acquired.
    pub raw: Array2<f32>,
    /// The undistorted, noise-free frame (the truth).
    pub clean: Array2<f32>,
    /// True warp relative to frame 0: `raw = warp(clean, warp)` before noise.
    pub warp: WarpVector,
    /// The group rotation `r_k` (mean of `warp`).
    pub rotation: f32,
    /// Ground-truth surfaces of `clean`.
    pub surfaces: SurfaceSet,
}

/// A whole generated video (see [`NurdGenerator`] to produce frames one at a time).
#[derive(Debug, Clone)]
pub struct NurdVideo {
    /// The frames in order.
    pub frames: Vec<VideoFrame>,
}

/// Pullback speed and speckle decorrelation of a [`VideoMode::Pullback`] video.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PullbackParams {
    /// Pullback step per frame (m).
    pub step_m: f64,
    /// Speckle correlation between consecutive frames (0..1).
    pub speckle_correlation: f32,
}

impl Default for PullbackParams {
    fn default() -> Self {
        Self { step_m: 10e-6, speckle_correlation: 0.6 }
    }
}

enum Source {
    Static { clean: Array2<f32>, surfaces: SurfaceSet, speckle: Option<(OctScene, ScattererField, Array2<f32>)> },
    Pullback { scene: OctScene, field: ScattererField, sheath: Array2<f32>, pb: PullbackParams },
}

/// Generates a distorted video frame by frame; an `Iterator` of `Result<VideoFrame>`.
pub struct NurdGenerator {
    source: Source,
    params: Checked<NurdParams>,
    mode: VideoMode,
    rng: Rng,
    seed: u64,
    k: usize,
    frames: usize,
    rotation: f32,
}

impl NurdGenerator {
    /// A video of `frames` frames of `scene` in `mode`, distorted with `params`, from `seed`.
    pub fn new(scene: &OctScene, mode: VideoMode, frames: usize, params: NurdParams, seed: u64) -> Result<Self> {
        Self::with_pullback(scene, mode, frames, params, PullbackParams::default(), seed)
    }

    /// As [`NurdGenerator::new`] with explicit pullback parameters.
    pub fn with_pullback(
        scene: &OctScene,
        mode: VideoMode,
        frames: usize,
        params: NurdParams,
        pb: PullbackParams,
        seed: u64,
    ) -> Result<Self> {
        let params = params.check()?;
        if frames == 0 {
            return Err(Error::param("frames", 0, "must be at least 1"));
        }
        if !(pb.step_m.is_finite() && pb.step_m >= 0.0) {
            return Err(Error::param("pullback.step_m", pb.step_m, "must be finite and >= 0"));
        }
        if !(0.0..=1.0).contains(&pb.speckle_correlation) {
            return Err(Error::param("pullback.speckle_correlation", pb.speckle_correlation, "must be in [0, 1]"));
        }
        let (n, d) = scene.shape();
        let acq = scene.params().acquisition;
        let field = ScattererField::new(n, d, seed ^ 0xF1E1_D000);
        let first = field.intensity(acq.speckle_sigma_aline, acq.speckle_sigma_depth);
        let source = match mode {
            VideoMode::Pullback => Source::Pullback { scene: scene.clone(), field, sheath: first, pb },
            VideoMode::Noise | VideoMode::Speckle => {
                let SceneImage { image, surfaces, .. } = scene.render_with(0.0, &first, &first, seed ^ 0xA0A0)?;
                let speckle = (mode == VideoMode::Speckle).then(|| (scene.clone(), field, first));
                Source::Static { clean: image, surfaces, speckle }
            }
        };
        Ok(Self { source, params, mode, rng: Rng::new(seed), seed, k: 0, frames, rotation: 0.0 })
    }

    /// A video of a fixed image (any source: a real B-scan, an IVUS scene): static modes
    /// only; `surfaces` are passed through as the truth of every frame.
    pub fn from_image(
        image: Array2<f32>,
        surfaces: SurfaceSet,
        mode: VideoMode,
        frames: usize,
        params: NurdParams,
        seed: u64,
    ) -> Result<Self> {
        let params = params.check()?;
        if mode != VideoMode::Noise {
            return Err(Error::param("mode", mode, "a fixed image supports only the noise mode"));
        }
        check_frame_view(image.view(), "video image")?;
        if frames == 0 {
            return Err(Error::param("frames", 0, "must be at least 1"));
        }
        Ok(Self {
            source: Source::Static { clean: image, surfaces, speckle: None },
            params,
            mode,
            rng: Rng::new(seed),
            seed,
            k: 0,
            frames,
            rotation: 0.0,
        })
    }

    /// The mode.
    pub fn mode(&self) -> VideoMode {
        self.mode
    }

    /// Collects the remaining frames.
    pub fn collect_video(self) -> Result<NurdVideo> {
        Ok(NurdVideo { frames: self.collect::<Result<Vec<_>>>()? })
    }

    fn next_frame(&mut self) -> Result<VideoFrame> {
        let k = self.k;
        let frame_seed = self.seed.wrapping_add(0x9E37_79B9 * (k as u64 + 1));
        let (clean, surfaces) = match &mut self.source {
            Source::Static { clean, surfaces, speckle } => match speckle {
                Some((scene, field, sheath)) if k > 0 => {
                    // Tissue speckle decorrelates; the sheath, a rigid object, keeps its own.
                    field.evolve(0.8, frame_seed);
                    let acq = scene.params().acquisition;
                    let sp = field.intensity(acq.speckle_sigma_aline, acq.speckle_sigma_depth);
                    let s = scene.render_with(0.0, sheath, &sp, frame_seed ^ 1)?;
                    (s.image, s.surfaces)
                }
                _ => (clean.clone(), surfaces.clone()),
            },
            Source::Pullback { scene, field, sheath, pb } => {
                if k > 0 {
                    field.evolve(pb.speckle_correlation, frame_seed);
                }
                let acq = scene.params().acquisition;
                let tissue = field.intensity(acq.speckle_sigma_aline, acq.speckle_sigma_depth);
                let s = scene.render_with(k as f64 * pb.step_m, sheath, &tissue, frame_seed ^ 1)?;
                (s.image, s.surfaces)
            }
        };
        let n = clean.nrows();
        let p = &self.params;
        let warp = if k == 0 {
            WarpVector::zeros(n)?
        } else {
            let sign = if (k / p.drift_period).is_multiple_of(2) { 1.0 } else { -1.0 };
            let step =
                sign * self.rng.range(0.0, p.max_rotation_step as f64) as f32 + p.shake_std * self.rng.normal() as f32;
            self.rotation += step;
            let pa = random_warp(n, p, &mut self.rng)?;
            let mean = pa.mean();
            WarpVector::new(pa.as_slice().iter().map(|v| v - mean + self.rotation).collect())?
        };
        let mut raw = warp::apply(clean.view(), &warp)?;
        // Acquisition artefacts hit every frame, the reference included.
        let mut nrng = Rng::derive(frame_seed, 7);
        let bright = if self.mode == VideoMode::Speckle { p.bright_alines.max(4) } else { p.bright_alines };
        add_bright_alines(&mut raw, bright, p.bright_gain, &mut nrng);
        add_noise(&mut raw, &p.noise, &mut nrng);
        let rotation = if k == 0 { 0.0 } else { self.rotation };
        Ok(VideoFrame { raw, clean, warp, rotation, surfaces })
    }
}

impl Iterator for NurdGenerator {
    type Item = Result<VideoFrame>;
    fn next(&mut self) -> Option<Self::Item> {
        if self.k >= self.frames {
            return None;
        }
        let f = self.next_frame();
        self.k += 1;
        Some(f)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let r = self.frames - self.k;
        (r, Some(r))
    }
}

/// A branch-A training pair: an image, its distorted copy and the true warp between them.
#[derive(Debug, Clone)]
pub struct WarpPair {
    /// The original image (previous raw frame's role).
    pub reference: Array2<f32>,
    /// `warp(reference, warp)` (newest raw frame's role).
    pub distorted: Array2<f32>,
    /// The true relative warp `P_s`.
    pub warp: WarpVector,
}

/// Draws a branch-A pair from `image` (sec. 2.6.2). Noise from `params.noise` is applied
/// independently to both images.
pub fn warp_pair(image: &Array2<f32>, params: &NurdParams, rng: &mut Rng) -> Result<WarpPair> {
    check_frame_view(image.view(), "training image")?;
    let warp = random_warp(image.nrows(), params, rng)?;
    let mut distorted = warp::apply(image.view(), &warp)?;
    let mut reference = image.clone();
    add_noise(&mut reference, &params.noise, rng);
    add_noise(&mut distorted, &params.noise, rng);
    Ok(WarpPair { reference, distorted, warp })
}

/// A branch-B training array (sec. 2.6.2): reference `F_0`, a previous corrected frame
/// `F̂_{k-1}` (the reference shifted by a small residual error `delta`), the newest raw frame
/// `F̃_k = rotate(warp(F_0, P_a), r_s)` with zero-mean `P_a`, and the true rotation `r_s`.
#[derive(Debug, Clone)]
pub struct RotationSample {
    /// Reference frame `F_0`.
    pub reference: Array2<f32>,
    /// Previous corrected frame `F̂_{k-1}`.
    pub previous_corrected: Array2<f32>,
    /// Newest raw frame `F̃_k`.
    pub newest: Array2<f32>,
    /// True group rotation `r_s` of `newest` against `reference` (A-line pixels).
    pub rotation: f32,
    /// The residual shift applied to `previous_corrected`.
    pub delta: f32,
    /// The full true warp of `newest`: `newest = warp(reference, warp)`.
    pub warp: WarpVector,
}

/// Draws a branch-B sample with `|r_s| <= max_rotation` and `|delta| <= max_delta`.
pub fn rotation_sample(
    image: &Array2<f32>,
    params: &NurdParams,
    max_rotation: f32,
    max_delta: f32,
    rng: &mut Rng,
) -> Result<RotationSample> {
    check_frame_view(image.view(), "training image")?;
    for (name, v) in [("max_rotation", max_rotation), ("max_delta", max_delta)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::param(name, v, "must be finite and >= 0"));
        }
    }
    let n = image.nrows();
    let pa = random_warp(n, params, rng)?;
    let m = pa.mean();
    let pa = WarpVector::new(pa.as_slice().iter().map(|v| v - m).collect())?;
    let r = rng.range(-(max_rotation as f64), max_rotation as f64) as f32;
    let delta = rng.range(-(max_delta as f64), max_delta as f64) as f32;
    // rotate(warp(F0, Pa), r): total warp P[i] = r + Pa((i + r) mod n).
    let rot = WarpVector::constant(n, r)?;
    let warp = pa.compose(&rot)?;
    let mut newest = warp::apply(image.view(), &warp)?;
    let mut previous_corrected = warp::rotate(image.view(), delta)?;
    let mut reference = image.clone();
    for img in [&mut reference, &mut previous_corrected, &mut newest] {
        add_noise(img, &params.noise, rng);
    }
    Ok(RotationSample { reference, previous_corrected, newest, rotation: r, delta, warp })
}
