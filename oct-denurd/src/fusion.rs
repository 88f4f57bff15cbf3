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
//!
//! **Absolute warp** ([`Observation::absolute`]): when the stabiliser also measures the
//! per-A-line warp of the newest frame against the reference (in the depth band where the
//! rotation's bands agree, [`crate::StabilizerBuilder::absolute_warp`]), the pull goes
//! towards the vector `T_k[i] = r̄_k + g_i (A_k[i] - r̄_k)` instead of `r̄_k 1`, and the gain
//! there drops to `min(kp, kp (1 - g_i) + ABSOLUTE_KP g_i)` ([`ABSOLUTE_KP`]), with
//! `g_i = clamp((q_A - q_low) / (q_high - q_low), 0, 1) x clamp((s - 0.5) / 0.3, 0, 1) x
//! exp(-e_i² / (2 σ²))`: its own path quality `q_A`, the share `s` of A-lines whose
//! non-uniform part lies within `σ` = [`ABSOLUTE_AGREE_PX`] of a prediction (a
//! decorrelated band gives a path of scattered peaks, and few A-lines agree), and each
//! A-line's own distance `e_i`. The prediction is dead reckoning `Φ_k` or the previous
//! absolute warp carried forward by the relative warp, `Φ(P̄_k, A_{k-1})`, whichever agrees
//! more: the second still holds after dead reckoning has drifted. The non-uniform part then has an absolute reference where
//! the band still matches, and does not accumulate.
//!
//! **Loop check** ([`Observation::warp_error`]): the stabiliser estimates each relative
//! warp's mean squared error `ε` from how well two composed relative warps match the warp
//! measured directly across both frames. The warp trust then becomes
//! `f = f_q clamp((e_high - ε) / (e_high - e_low), 0, 1)`: in a fast pullback, where the
//! speckle decorrelates between frames and dead reckoning random-walks, the filter leans on
//! the rotation (and the absolute warp) instead.
//!
//! **Innovation gate** ([`GateParams`], on by default). The innovation `e_k = r̄_k -
//! mean(Φ_k)` is the disagreement of the rotation with dead reckoning. The pull always
//! scales with the rotation's trust `t_r = clamp((c - c_low) / (c_high - c_low), 0, 1)`
//! from its confidence `c`: `kp_eff = 1 - (1 - kp f) t_r`. A persistent disagreement, the
//! running mean `ē_k = λ ē_{k-1} + (1 - λ) e_k` beyond `threshold`, means one of the two
//! has failed:
//! - **the rotation** when its trust is below half the warp's (`t_r < t_w / 2`, `t_w = f`
//!   from the path quality) or when the innovation jumped (`|e_k - e_{k-1}| > jump`, while
//!   the warp was trusted) in the last `hold` frames: the gate holds **warp only**
//!   (`kp_eff = 1`, the integral frozen);
//! - **dead reckoning** otherwise (a rotation against a fixed reference does not
//!   accumulate errors; dead reckoning does): the gate holds **rotation only**
//!   (`kp_eff = 0`, the output is `T_k`), which also restarts dead reckoning from it.
//!
//! The attribution is made when the gate trips and kept for the episode: a mode is held for
//! at least `hold` frames and released when `|ē|` falls below half the threshold. A
//! warp-only episode that lasts [`REATTRIBUTE_AFTER`] x `hold` frames while the rotation
//! stays confident switches to rotation only. [`PiFusion::gate`] reports the mode of the
//! last step.

use oct_core::WarpVector;
use oct_core::params::{Check, Checked};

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

/// Thresholds of the innovation gate (see the module docs); chosen on catheter-simulator
/// videos of the `random` and `phantom` styles (seeds of `denurd-eval --seed 1`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateParams {
    /// Rotation confidence range `(c_low, c_high)` mapped to trust 0..1 (default (0.15, 0.35)).
    pub confidence: (f32, f32),
    /// Persistent innovation, A-line pixels, that trips the gate (default 3).
    pub threshold: f32,
    /// Memory `λ` of the running innovation (default 0.7).
    pub memory: f32,
    /// Innovation step, A-line pixels, that counts as a rotation jump (default 4).
    pub jump: f32,
    /// Frames a mode is held at least, and a jump is remembered (default 10).
    pub hold: u32,
}

impl Default for GateParams {
    fn default() -> Self {
        Self { confidence: (0.15, 0.35), threshold: 3.0, memory: 0.7, jump: 4.0, hold: 10 }
    }
}

impl GateParams {
    /// Checks the values (the rules are its [`Check`] implementation), naming the first
    /// one out of range.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }
}

impl Check for GateParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        let (lo, hi) = self.confidence;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(Error::param("gate.confidence", format!("{lo}..{hi}"), "needs finite c_low < c_high"));
        }
        if !(self.threshold.is_finite() && self.threshold > 0.0) {
            return Err(Error::param("gate.threshold", self.threshold, "must be finite and > 0"));
        }
        if !(0.0..1.0).contains(&self.memory) {
            return Err(Error::param("gate.memory", self.memory, "must be in [0, 1)"));
        }
        if !(self.jump.is_finite() && self.jump > 0.0) {
            return Err(Error::param("gate.jump", self.jump, "must be finite and > 0"));
        }
        Ok(())
    }
}

/// The absolute warp's non-uniform part counts at an A-line in proportion to
/// `exp(-e² / (2 σ²))`, `e` its distance to dead reckoning's, `σ` this many A-lines.
pub const ABSOLUTE_AGREE_PX: f32 = 3.0;
/// The share of A-lines within [`ABSOLUTE_AGREE_PX`] of dead reckoning that maps to trust 0..1
/// of the whole absolute warp: below half, it is taken as garbage (a decorrelated band).
pub const ABSOLUTE_SHARE: (f32, f32) = (0.5, 0.8);

/// Share of dead reckoning kept at an A-line whose absolute warp is fully trusted (the
/// absolute warp is measured against the fixed reference and does not accumulate errors;
/// the rest of dead reckoning smooths its noise).
pub const ABSOLUTE_KP: f32 = 0.3;

/// A warp-only episode longer than this many `hold` periods, with a confident rotation, is
/// re-attributed to dead reckoning.
pub const REATTRIBUTE_AFTER: u32 = 10;

/// What the innovation gate decided for the last step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GateMode {
    /// Both sources in the PI filter.
    #[default]
    Fused,
    /// The rotation failed: dead reckoning alone.
    WarpOnly,
    /// Dead reckoning failed: the rotation (or the absolute warp) alone.
    RotationOnly,
}

/// What the filter is pulled towards in one step.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// Group rotation `r̄_k`.
    pub rotation: f32,
    /// Its confidence in `[0, 1]` (1 when the estimator gives none).
    pub confidence: f32,
    /// Per-A-line warp against the reference and its path quality, if measured.
    pub absolute: Option<(&'a WarpVector, f32)>,
    /// Estimated error of each relative warp (mean squared, px²), from the stabiliser's
    /// loop check, if known.
    pub warp_error: Option<f32>,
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
    /// The innovation gate; `None` = the filter as printed (default `Some`).
    pub gate: Option<GateParams>,
    /// Relative-warp error range `(e_low, e_high)` (px²) mapped to warp trust 1..0 when the
    /// loop check gives an error estimate (default `Some((1.0, 4.0))`; `None` ignores it).
    pub warp_error: Option<(f32, f32)>,
}

impl Default for FusionParams {
    fn default() -> Self {
        Self {
            kp: 0.85,
            ki: 1e-4,
            mode: FusionMode::Thesis,
            adapt: Some((0.35, 0.6)),
            gate: Some(GateParams::default()),
            warp_error: Some((1.0, 4.0)),
        }
    }
}

impl FusionParams {
    /// Validates the parameters.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }

    fn gain_factor(&self, quality: f32) -> f32 {
        match self.adapt {
            Some((lo, hi)) if quality.is_finite() => ((quality - lo) / (hi - lo)).clamp(0.0, 1.0),
            Some(_) => 0.0,
            None => 1.0,
        }
    }
}

impl Check for FusionParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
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
        if let Some(g) = &self.gate {
            g.check()?;
        }
        if let Some((lo, hi)) = self.warp_error
            && !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo < hi)
        {
            return Err(Error::param("warp_error", format!("{lo}..{hi}"), "needs finite 0 <= e_low < e_high"));
        }
        Ok(())
    }
}

/// The innovation gate's state.
#[derive(Debug, Clone, Copy, Default)]
struct GateState {
    mode: GateMode,
    /// Running innovation `ē`.
    mean: f32,
    /// Last innovation.
    last: Option<f32>,
    /// Frames the current mode has been held.
    held: u32,
    /// Frames since the last rotation jump.
    since_jump: Option<u32>,
}

/// The PI complementary filter's state.
#[derive(Debug, Clone)]
pub struct PiFusion {
    params: Checked<FusionParams>,
    integral: Vec<f32>,
    previous: Option<WarpVector>,
    prev_absolute: Option<WarpVector>,
    gate: GateState,
}

impl PiFusion {
    /// A filter with validated parameters.
    pub fn new(params: FusionParams) -> Result<Self> {
        let params = params.check()?;
        Ok(Self { params, integral: Vec::new(), previous: None, prev_absolute: None, gate: GateState::default() })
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
        self.gate = GateState::default();
        self.prev_absolute = None;
        Ok(p)
    }

    /// The gate's decision in the last step ([`GateMode::Fused`] without a gate).
    pub fn gate(&self) -> GateMode {
        self.gate.mode
    }

    /// The running innovation `ē` (A-line pixels; 0 without a gate).
    pub fn innovation(&self) -> f32 {
        self.gate.mean
    }

    /// Updates the gate with the innovation `e` and the trusts; returns the mode to use.
    fn update_gate(&mut self, e: f32, t_w: f32, t_r: f32) -> GateMode {
        let Some(g) = self.params.gate else { return GateMode::Fused };
        let st = &mut self.gate;
        if let Some(last) = st.last
            && (e - last).abs() > g.jump
            && t_w > 0.5
        {
            st.since_jump = Some(0);
        }
        st.last = Some(e);
        st.mean = g.memory * st.mean + (1.0 - g.memory) * e;
        st.held = st.held.saturating_add(1);
        let jumped = st.since_jump.is_some_and(|k| k < g.hold);
        let (tripped, calm) = (st.mean.abs() > g.threshold, st.mean.abs() < 0.5 * g.threshold);
        let next = match st.mode {
            GateMode::Fused if tripped => {
                if t_r < 0.5 * t_w || jumped {
                    GateMode::WarpOnly
                } else {
                    GateMode::RotationOnly
                }
            }
            GateMode::WarpOnly | GateMode::RotationOnly if calm && st.held >= g.hold => GateMode::Fused,
            // A rotation that stays confident and keeps disagreeing for long is given back
            // the benefit of the doubt: over a long time dead reckoning is the likelier culprit.
            GateMode::WarpOnly if st.held >= REATTRIBUTE_AFTER * g.hold && t_r >= 0.5 => GateMode::RotationOnly,
            keep => keep,
        };
        if next != st.mode {
            st.mode = next;
            st.held = 0;
        }
        if let Some(k) = st.since_jump.as_mut() {
            *k = k.saturating_add(1);
        }
        st.mode
    }

    /// One step: relative warp `P̄_k` with its path quality, and rotation `r̄_k` (trusted
    /// fully, no absolute warp).
    pub fn step(&mut self, relative: &WarpVector, quality: f32, rotation: f32) -> Result<WarpVector> {
        self.step_observed(
            relative,
            quality,
            &Observation { rotation, confidence: 1.0, absolute: None, warp_error: None },
        )
    }

    /// One step with the rotation's confidence and an optional absolute warp (module docs).
    pub fn step_observed(&mut self, relative: &WarpVector, quality: f32, obs: &Observation<'_>) -> Result<WarpVector> {
        let prev = self.previous.as_ref().ok_or(Error::param("fusion", "step before start", "call start first"))?;
        let rotation = obs.rotation;
        crate::error::check_finite_scalar("rotation estimate", f64::from(rotation))?;
        let n = prev.len();
        if let Some((a, q)) = obs.absolute {
            if a.len() != n {
                return Err(Error::ShapeMismatch { what: "absolute warp", expected: vec![n], got: vec![a.len()] });
            }
            crate::error::check_finite_scalar("absolute warp quality", f64::from(q))?;
        }
        let dr = prev.compose(relative)?;
        let loop_trust = match (self.params.warp_error, obs.warp_error) {
            (Some((lo, hi)), Some(e)) if e.is_finite() => ((hi - e) / (hi - lo)).clamp(0.0, 1.0),
            _ => 1.0,
        };
        let f = self.params.gain_factor(quality) * loop_trust;
        let d = dr.as_slice();
        let mean = dr.mean();
        // The target: the rotation, moved towards the absolute warp where that is trusted;
        // there dead reckoning keeps only the share ABSOLUTE_KP.
        let mut trust = vec![0.0f32; n];
        let target: Vec<f32> = match obs.absolute {
            Some((a, q)) => {
                // Agreement of its non-uniform part with dead reckoning's, or with the
                // previous absolute warp carried forward by the relative warp (which holds
                // even after dead reckoning has drifted).
                let am = a.mean();
                let deviation = |p: &[f32]| -> Vec<f32> {
                    let pm = p.iter().sum::<f32>() / n as f32;
                    a.as_slice().iter().zip(p).map(|(&v, &x)| ((v - am) - (x - pm)).abs()).collect()
                };
                let share = |dev: &[f32]| dev.iter().filter(|&&x| x <= ABSOLUTE_AGREE_PX).count() as f32 / n as f32;
                let mut dev = deviation(d);
                if let Some(pa) = &self.prev_absolute
                    && pa.len() == n
                {
                    let carried = pa.compose(relative)?;
                    let alt = deviation(carried.as_slice());
                    if share(&alt) > share(&dev) {
                        dev = alt;
                    }
                }
                let (lo, hi) = ABSOLUTE_SHARE;
                let g = self.params.gain_factor(q) * ((share(&dev) - lo) / (hi - lo)).clamp(0.0, 1.0);
                let s2 = 2.0 * ABSOLUTE_AGREE_PX * ABSOLUTE_AGREE_PX;
                for (t, &e) in trust.iter_mut().zip(&dev) {
                    *t = g * (-e * e / s2).exp();
                }
                self.prev_absolute = Some(a.clone());
                a.as_slice().iter().zip(&trust).map(|(&v, &t)| rotation + t * (v - rotation)).collect()
            }
            None => {
                self.prev_absolute = None;
                vec![rotation; n]
            }
        };
        let t_r = match self.params.gate {
            Some(g) => {
                let c = if obs.confidence.is_finite() { obs.confidence } else { 0.0 };
                ((c - g.confidence.0) / (g.confidence.1 - g.confidence.0)).clamp(0.0, 1.0)
            }
            None => 1.0,
        };
        let mode = self.update_gate(rotation - mean, f, t_r);
        let (kp, freeze) = match mode {
            GateMode::Fused => (1.0 - (1.0 - self.params.kp * f) * t_r, false),
            GateMode::WarpOnly => (1.0, true),
            GateMode::RotationOnly => (0.0, false),
        };
        // Warp only keeps the whole dead-reckoned vector; otherwise the non-uniform part of Φ
        // is scaled by the path-quality factor f.
        let fw = if mode == GateMode::WarpOnly { 1.0 } else { f };
        let ki = if mode == GateMode::Fused { self.params.ki } else { 0.0 };
        // Where the absolute warp is trusted, dead reckoning keeps at most ABSOLUTE_KP.
        let kp_at = |i: usize| {
            if mode == GateMode::WarpOnly { kp } else { kp.min(kp * (1.0 - trust[i]) + ABSOLUTE_KP * trust[i]) }
        };
        let out: Vec<f32> = match self.params.mode {
            FusionMode::Thesis => {
                let v: Vec<f32> = (0..n)
                    .map(|i| {
                        let kp = kp_at(i);
                        kp * (mean + fw * (d[i] - mean)) + (1.0 - kp) * target[i] + ki * self.integral[i]
                    })
                    .collect();
                if !freeze {
                    for ((acc, &p), &t) in self.integral.iter_mut().zip(&v).zip(&target) {
                        *acc += t - p;
                    }
                }
                v
            }
            FusionMode::GroupOnly => {
                let im = self.integral[0];
                let tm = target.iter().sum::<f32>() / n as f32;
                let m = kp * mean + (1.0 - kp) * tm + ki * im;
                // The non-uniform part stays dead-reckoned (unbiased), unless an absolute warp
                // gives one to pull towards.
                let v = match obs.absolute {
                    None => (0..n).map(|i| m + fw * (d[i] - mean)).collect(),
                    Some(_) => (0..n).map(|i| m + kp * fw * (d[i] - mean) + (1.0 - kp) * (target[i] - tm)).collect(),
                };
                if !freeze {
                    let next = im + (tm - m);
                    self.integral.iter_mut().for_each(|x| *x = next);
                }
                v
            }
        };
        let w = WarpVector::new(out)?;
        self.previous = Some(w.clone());
        Ok(w)
    }
}
