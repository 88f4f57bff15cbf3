//! Dead reckoning and PI complementary fusion (sec. 2.3, 2.4.3, eq. 2.1 - 2.2, 2.10 - 2.11).
//!
//! Dead reckoning composes the relative warp `P̄_k` onto the previous final warp:
//! `Φ(P̄_k, P̂_{k-1})[i] = P̄_k[i] + P̂_{k-1}((i + P̄_k[i]) mod n)`
//! ([`oct_core::WarpVector::compose`]). Alone it drifts, because estimation errors add up.
//! The complementary filter pulls it towards the absolute group rotation `r̄_k`:
//!
//! - [`FusionMode::Thesis`] (default), eq. 2.10 - 2.11 as printed:
//!   `P̂_k = kp Φ + (1 - kp) r̄_k 1 + ki I_k`, `I_k = I_{k-1} + (r̄_k 1 - P̂_k)`.
//!   The pull acts on the whole vector: it also shrinks the non-uniform part of `Φ` by `kp`
//!   every frame. That biases each frame's stretch a little but makes errors of the
//!   non-uniform part decay instead of random-walking, which is what keeps the fused warp
//!   from drifting over hundreds of frames (measured in `denurd-eval`).
//! - [`FusionMode::GroupOnly`]: the same filter on the mean only:
//!   `m̂ = kp mean(Φ) + (1 - kp) r̄_k + ki I_k`, `I_k = I_{k-1} + (r̄_k - m̂)`,
//!   `P̂_k = Φ - mean(Φ) + m̂`. Unbiased non-uniform part, but its estimation errors
//!   accumulate like pure dead reckoning; kept for comparison.
//!
//! Adaptive gain (both modes): when consecutive frames decorrelate (an evolving scene), the
//! warp estimate is unreliable and dead reckoning must not be trusted blindly. With the path
//! quality `q` (mean correlation along the estimated path) the effective gain is
//! `kp_eff = kp * clamp((q - q_low) / (q_high - q_low), 0, 1)` and the non-uniform part of
//! `Φ` is scaled by the same factor, so at `q <= q_low` the output is the rotation alone.

use oct_core::WarpVector;

use crate::{Error, Result};

/// How the rotation pulls the dead-reckoned warp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FusionMode {
    /// Eq. 2.10 - 2.11 as printed (vector pull), the default.
    #[default]
    Thesis,
    /// The filter on the mean only (see the module docs).
    GroupOnly,
}

/// Fusion gains and mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionParams {
    /// Proportional gain `kp` in `[0, 1]` (default 0.85, the thesis' P2); 1 = dead reckoning
    /// only, 0 = rotation only.
    pub kp: f32,
    /// Integral gain `ki` >= 0 (default 1e-4).
    pub ki: f32,
    /// Vector or mean pull.
    pub mode: FusionMode,
    /// Path-quality range `(q_low, q_high)` for the adaptive gain; `None` keeps `kp` fixed.
    /// Default `Some((0.35, 0.6))`.
    pub adapt: Option<(f32, f32)>,
}

impl Default for FusionParams {
    fn default() -> Self {
        Self { kp: 0.85, ki: 1e-4, mode: FusionMode::Thesis, adapt: Some((0.35, 0.6)) }
    }
}

impl FusionParams {
    /// Validates the parameters.
    pub fn check(&self) -> Result<()> {
        if !(0.0..=1.0).contains(&self.kp) {
            return Err(Error::param("kp", self.kp, "must be in [0, 1]"));
        }
        if !(self.ki.is_finite() && (0.0..=1.0).contains(&self.ki)) {
            return Err(Error::param("ki", self.ki, "must be in [0, 1]"));
        }
        if let Some((lo, hi)) = self.adapt
            && !(lo.is_finite() && hi.is_finite() && lo < hi)
        {
            return Err(Error::param("adapt", format!("{lo}..{hi}"), "needs finite q_low < q_high"));
        }
        Ok(())
    }

    fn gain_factor(&self, quality: f32) -> f32 {
        match self.adapt {
            Some((lo, hi)) if quality.is_finite() => ((quality - lo) / (hi - lo)).clamp(0.0, 1.0),
            Some(_) => 0.0,
            None => 1.0,
        }
    }
}

/// The PI complementary filter's state.
#[derive(Debug, Clone)]
pub struct PiFusion {
    params: FusionParams,
    integral: Vec<f32>,
    previous: Option<WarpVector>,
}

impl PiFusion {
    /// A filter with validated parameters.
    pub fn new(params: FusionParams) -> Result<Self> {
        params.check()?;
        Ok(Self { params, integral: Vec::new(), previous: None })
    }

    /// The parameters.
    pub fn params(&self) -> &FusionParams {
        &self.params
    }

    /// The last final warp `P̂_{k-1}`, if any.
    pub fn previous(&self) -> Option<&WarpVector> {
        self.previous.as_ref()
    }

    /// Starts the stream: the first frame's warp is its group rotation against the
    /// reference (0 when the reference is the first frame itself).
    pub fn start(&mut self, n: usize, rotation: f32) -> Result<WarpVector> {
        let p = WarpVector::constant(n, rotation)?;
        self.integral = vec![0.0; n];
        self.previous = Some(p.clone());
        Ok(p)
    }

    /// One step: relative warp `P̄_k` with its path quality, and rotation `r̄_k`.
    pub fn step(&mut self, relative: &WarpVector, quality: f32, rotation: f32) -> Result<WarpVector> {
        let prev = self.previous.as_ref().ok_or(Error::param("fusion", "step before start", "call start first"))?;
        if !rotation.is_finite() {
            return Err(Error::NonFinite { what: "rotation estimate" });
        }
        let n = prev.len();
        let dr = prev.compose(relative)?;
        let f = self.params.gain_factor(quality);
        let kp = self.params.kp * f;
        let ki = self.params.ki;
        let d = dr.as_slice();
        let mean = dr.mean();
        let out: Vec<f32> = match self.params.mode {
            FusionMode::Thesis => {
                // kp * (mean + f * nonuniform) + (1 - kp) r + ki I (f = 1 without adaptation).
                let v: Vec<f32> = (0..n)
                    .map(|i| kp * (mean + f * (d[i] - mean)) + (1.0 - kp) * rotation + ki * self.integral[i])
                    .collect();
                for (acc, &p) in self.integral.iter_mut().zip(&v) {
                    *acc += rotation - p;
                }
                v
            }
            FusionMode::GroupOnly => {
                let im = self.integral[0];
                let m = kp * mean + (1.0 - kp) * rotation + ki * im;
                let v = (0..n).map(|i| m + f * (d[i] - mean)).collect();
                let next = im + (rotation - m);
                self.integral.iter_mut().for_each(|x| *x = next);
                v
            }
        };
        let w = WarpVector::new(out)?;
        self.previous = Some(w.clone());
        Ok(w)
    }
}
