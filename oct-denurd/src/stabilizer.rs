//! The online, causal stabiliser: one frame in, one corrected frame out (sec. 2.4).
//!
//! ```text
//! raw F_k ──► correlation with F_{k-1} ──► M_k ──► WarpEstimator ──► P̄_k (+ quality)
//!    └──► RotationEstimator(F_k, F̂_{k-1}, reference) ──► r̄_k
//!         fusion: P̂_k from Φ(P̄_k, P̂_{k-1}) and r̄_k  (eq. 2.10 - 2.11)
//!         F̂_k = correct(F_k, P̂_k)
//! ```

use std::time::Instant;

use ndarray::{Array2, ArrayView2, s};
use oct_core::params::{Check, Checked};
use oct_core::{FrameView, PolarFrame, WarpVector, warp};

use crate::correlation::{CorrelationMatrix, CorrelationParams, FastCorrelator};
use crate::fusion::{FusionParams, GateMode, Observation, PiFusion};
use crate::graph_search::GraphSearch;
use crate::reference::{Lookup, ReferenceStack};
use crate::rotation::SheathRotation;
use crate::traits::{
    Correlator, Prepared, RotationEstimate, RotationEstimator, RotationInput, WarpEstimate, WarpEstimator,
};
use crate::{Error, Result};

/// What the group rotation is measured against.
#[derive(Debug, Clone, PartialEq)]
pub enum Reference {
    /// The first pushed frame (the thesis' `F_0`).
    FirstFrame,
    /// A given frame, e.g. a chosen frame of the recording.
    Frame(Array2<f32>),
    /// A reference stack indexed by pullback position (sec. 2.5): frame `k` is compared with
    /// `stack[position]`, the position given with [`Stabilizer::push_at`].
    Stack(Vec<Array2<f32>>),
    /// A reference stack looked up by lens position (sec. 2.5), usually calibrated against a
    /// ruler ([`crate::reference::ReferenceStack::calibrate`]): frame `k` is compared with the
    /// entry at the position given to [`Stabilizer::push_at_position`], or, with a
    /// [`Pullback`], at the position of frame `k` of a constant-speed pullback
    /// ([`Stabilizer::push`]).
    Calibrated(Box<StackReference>),
}

/// The reference as a built [`Stabilizer`] keeps it: the given frames checked once.
#[derive(Debug)]
enum Held {
    /// The first pushed frame, once it is pushed.
    FirstFrame(Option<PolarFrame>),
    Frame(PolarFrame),
    Stack(Vec<PolarFrame>),
    Calibrated(Box<StackReference>),
}

/// A position-indexed reference stack and how to look it up.
#[derive(Debug, Clone, PartialEq)]
pub struct StackReference {
    /// The stack.
    pub stack: ReferenceStack,
    /// Nearest entry or linear blend between two.
    pub lookup: Lookup,
    /// Constant-speed pullback, for [`Stabilizer::push`] (position from the frame index).
    pub pullback: Option<Pullback>,
}

/// A constant-speed pullback: frame `k` is at `start_m + k * speed_m_s * frame_period_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pullback {
    /// Lens position of frame 0 (m).
    pub start_m: f64,
    /// Pullback speed (m/s; negative for a push-forward).
    pub speed_m_s: f64,
    /// Frame period (s).
    pub frame_period_s: f64,
}

impl Pullback {
    /// A recorded pullback in the units of a scanner's settings: the lens at `start_mm` at
    /// frame 0, pulled back at `speed_mm_s` (> 0), `frame_rate_hz` frames a second. Each is
    /// refused, by name, when it is not finite or (speed, rate) not in (0, 1e6].
    ///
    /// ```
    /// let p = oct_denurd::Pullback::from_mm(1.0, 2.0, 100.0)?;
    /// assert!((p.position(50) - 2e-3).abs() < 1e-12);
    /// assert!(oct_denurd::Pullback::from_mm(0.0, 2.0, 0.0).is_err());
    /// # Ok::<(), oct_denurd::Error>(())
    /// ```
    pub fn from_mm(start_mm: f64, speed_mm_s: f64, frame_rate_hz: f64) -> Result<Self> {
        for (name, v) in [("pullback_speed", speed_mm_s), ("frame_rate", frame_rate_hz)] {
            if !(v.is_finite() && v > 0.0 && v <= 1e6) {
                return Err(Error::param(name, v, "a positive number (mm/s, Hz), at most 1e6"));
            }
        }
        if !start_mm.is_finite() {
            return Err(Error::param("start", start_mm, "a finite lens position (mm)"));
        }
        Ok(Self { start_m: start_mm * 1e-3, speed_m_s: speed_mm_s * 1e-3, frame_period_s: 1.0 / frame_rate_hz })
    }

    /// Checks that the start and speed are finite and the frame period positive.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }

    /// Lens position of frame `k` (m).
    pub fn position(&self, k: usize) -> f64 {
        self.start_m + k as f64 * self.speed_m_s * self.frame_period_s
    }
}

impl Check for Pullback {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        let t = self.frame_period_s;
        for (name, value, ok, expected) in [
            ("pullback.start_m", self.start_m, self.start_m.is_finite(), "must be finite"),
            ("pullback.speed_m_s", self.speed_m_s, self.speed_m_s.is_finite(), "must be finite"),
            ("pullback.frame_period_s", t, t.is_finite() && t > 0.0, "must be finite and > 0"),
        ] {
            if !ok {
                return Err(Error::param(name, value, expected));
            }
        }
        Ok(())
    }
}

/// Wall time of each stage of one step, in milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepTimings {
    /// Correlation matrix (including preparing the newest frame).
    pub correlation_ms: f64,
    /// Warp estimation.
    pub warp_estimate_ms: f64,
    /// Rotation estimation.
    pub rotation_ms: f64,
    /// Fusion and the corrective warp.
    pub fusion_warp_ms: f64,
    /// Wall time of the whole step: below the sum of the stages when the rotation runs
    /// beside the correlation and warp estimate ([`StabilizerBuilder::parallel`]).
    pub wall_ms: f64,
}

impl StepTimings {
    /// Sum of the stages (the work done; see [`StepTimings::wall_ms`] for the time taken).
    pub fn total_ms(&self) -> f64 {
        self.correlation_ms + self.warp_estimate_ms + self.rotation_ms + self.fusion_warp_ms
    }
}

/// The result of one [`Stabilizer::push`].
#[derive(Debug, Clone)]
pub struct Corrected {
    /// Index of the frame in the stream.
    pub index: usize,
    /// The corrected frame `F̂_k`.
    pub frame: Array2<f32>,
    /// The final warp `P̂_k` of the raw frame (raw A-line `i` shows true position
    /// `i + P̂_k[i]`).
    pub warp: WarpVector,
    /// The relative warp `P̄_k` against the previous raw frame (`None` for the first frame).
    pub relative: Option<WarpVector>,
    /// Quality of the relative warp (mean path correlation); `None` for the first frame.
    pub quality: Option<f32>,
    /// The group rotation estimate.
    pub rotation: RotationEstimate,
    /// The per-A-line warp against the reference and its path quality, when measured
    /// ([`StabilizerBuilder::absolute_warp`]).
    pub absolute: Option<WarpEstimate>,
    /// What the fusion's innovation gate decided for this frame.
    pub gate: GateMode,
    /// The correlation matrix, when diagnostics are on.
    pub correlation: Option<CorrelationMatrix>,
    /// Stage timings.
    pub timings: StepTimings,
}

/// Default period of the dead-reckoning loop check (frames).
pub const LOOP_PERIOD: usize = 4;
/// Squared loop discrepancies are capped at this (px²), so one wrong peak does not dominate.
const LOOP_CAP_PX2: f32 = 100.0;
/// Memory of the running relative-warp error across loop checks.
const LOOP_MEMORY: f32 = 0.8;

pub use crate::traits::{MIN_FRAME_ALINES, MIN_FRAME_DEPTH};

/// Smallest band (depth samples) the absolute warp is measured in.
const ABSOLUTE_MIN_ROWS: usize = 8;

/// The per-A-line warp of `newest` against `reference` in the depth band where the rotation's
/// bands agreed: the reference band is rotated by the rounded rotation, correlated with the
/// newest frame's band (shifted by the rotation's depth offset) and graph-searched, so the
/// window only has to hold the non-uniform part. `None` when the band is too thin or leaves
/// the frame.
fn absolute_warp(
    newest: ArrayView2<'_, f32>,
    reference: ArrayView2<'_, f32>,
    rotation: &RotationEstimate,
    correlator: &FastCorrelator,
) -> Result<Option<WarpEstimate>> {
    let (n, depth) = newest.dim();
    let (lo, hi) = rotation.band;
    if hi <= lo || hi - lo < ABSOLUTE_MIN_ROWS || hi > depth || rotation.confidence <= 0.0 {
        return Ok(None);
    }
    let start = lo as i64 + rotation.depth_offset;
    if start < 0 || start as usize + (hi - lo) > depth {
        return Ok(None);
    }
    let start = start as usize;
    let shift = rotation.rotation.round() as i64;
    let mut rotated = Array2::<f32>::zeros((n, hi - lo));
    for (j, mut row) in rotated.rows_mut().into_iter().enumerate() {
        let src = (j as i64 + shift).rem_euclid(n as i64) as usize;
        row.assign(&reference.slice(s![src, lo..hi]));
    }
    let m = correlator.correlate_arrays(newest.slice(s![.., start..start + (hi - lo)]), rotated.view())?;
    let est = GraphSearch::default().estimate(&m)?;
    let warp = WarpVector::new(est.warp.as_slice().iter().map(|&v| v + shift as f32).collect())?;
    Ok(Some(WarpEstimate { warp, quality: est.quality }))
}

/// Builder for [`Stabilizer`] with validated parameters.
pub struct StabilizerBuilder {
    correlation: CorrelationParams,
    custom_correlator: Option<Box<dyn Correlator>>,
    warp: Box<dyn WarpEstimator>,
    rotation: Box<dyn RotationEstimator>,
    fusion: FusionParams,
    reference: Reference,
    diagnostics: bool,
    parallel: bool,
    absolute: bool,
    loop_check: Option<usize>,
}

impl StabilizerBuilder {
    /// Every `period` frames, check dead reckoning: the warp from frame `k - 2` to `k`
    /// measured directly against the composition of the last two relative warps (default
    /// `Some(4)`; `None` = off; with any correlator, through its stream form). See [`Stabilizer`].
    pub fn loop_check(mut self, period: Option<usize>) -> Self {
        self.loop_check = period;
        self
    }
    /// Also measure the per-A-line warp against the reference, in the depth band the rotation
    /// estimate reports (the sheath band [`SheathRotation`] used, or the anchor band of
    /// [`crate::ConsensusRotation`]), and pull the fused warp's non-uniform part towards it
    /// ([`crate::fusion`]; default on).
    ///
    /// This measurement has its own [`FastCorrelator`] (the builder's window, patch 3, rows
    /// standardised) and [`GraphSearch`], whatever correlator and warp estimator the
    /// stabiliser was given: it runs beside them (with the rotation estimate, see
    /// [`StabilizerBuilder::parallel`]) on a band of the frame, not on the whole frame.
    pub fn absolute_warp(mut self, on: bool) -> Self {
        self.absolute = on;
        self
    }
    /// Run the rotation estimate beside the correlation and warp estimate (default true;
    /// the results are the same either way).
    pub fn parallel(mut self, on: bool) -> Self {
        self.parallel = on;
        self
    }
    /// Correlation window `w`, patch `h` and row standardisation (default 64, 3, on).
    pub fn correlation(mut self, params: CorrelationParams) -> Self {
        self.correlation = params;
        self
    }
    /// A custom correlator instead of [`FastCorrelator`] (its own parameters then apply).
    /// The stabiliser prepares each frame once through [`Correlator::prepare`] /
    /// [`Correlator::refill`] and correlates with [`Correlator::correlate_into`], so an
    /// implementation that overrides them gets buffer reuse like the built-in one.
    pub fn correlator(mut self, c: Box<dyn Correlator>) -> Self {
        self.custom_correlator = Some(c);
        self
    }
    /// The warp estimator (default [`GraphSearch`]).
    pub fn warp_estimator(mut self, e: Box<dyn WarpEstimator>) -> Self {
        self.warp = e;
        self
    }
    /// The rotation estimator (default [`SheathRotation`] with band search).
    pub fn rotation_estimator(mut self, e: Box<dyn RotationEstimator>) -> Self {
        self.rotation = e;
        self
    }
    /// Fusion gains and mode.
    pub fn fusion(mut self, p: FusionParams) -> Self {
        self.fusion = p;
        self
    }
    /// The reference (default the first frame).
    pub fn reference(mut self, r: Reference) -> Self {
        self.reference = r;
        self
    }
    /// Keep the correlation matrix of every step in [`Corrected::correlation`].
    pub fn diagnostics(mut self, on: bool) -> Self {
        self.diagnostics = on;
        self
    }
    /// Validates and builds.
    pub fn build(self) -> Result<Stabilizer> {
        self.fusion.check()?;
        if self.loop_check == Some(0) {
            return Err(Error::param("loop_check", 0, "the period must be >= 1 (or None)"));
        }
        if self.correlation.window == 0 {
            return Err(Error::param("correlation.window", 0, "must be >= 1"));
        }
        if self.correlation.patch == 0 {
            return Err(Error::param("correlation.patch", 0, "must be >= 1"));
        }
        // The given reference frames are checked here, once, and kept as `PolarFrame`s.
        let held = |a: Array2<f32>, what: &'static str| -> Result<PolarFrame> {
            if a.is_empty() {
                return Err(Error::param(what, "empty", "the reference must not be empty"));
            }
            Ok(PolarFrame::named(a, what)?)
        };
        let reference = match self.reference {
            Reference::FirstFrame => Held::FirstFrame(None),
            Reference::Frame(f) => Held::Frame(held(f, "reference frame")?),
            Reference::Stack(s) => {
                let Some(first) = s.first().map(Array2::dim) else {
                    return Err(Error::param("reference stack", 0, "must hold at least one frame"));
                };
                let mut frames = Vec::with_capacity(s.len());
                for f in s {
                    let f = held(f, "reference stack frame")?;
                    if f.view().dim() != first {
                        return Err(Error::ShapeMismatch {
                            what: "reference stack frames",
                            expected: vec![first.0, first.1],
                            got: f.view().shape().to_vec(),
                        });
                    }
                    frames.push(f);
                }
                Held::Stack(frames)
            }
            Reference::Calibrated(r) => {
                if let Some(p) = &r.pullback {
                    p.check()?;
                }
                Held::Calibrated(r)
            }
        };
        let correlator: Box<dyn Correlator> = match self.custom_correlator {
            Some(c) => c,
            None => Box::new(FastCorrelator::new(self.correlation)?),
        };
        Ok(Stabilizer {
            correlator,
            warp: self.warp,
            rotation: self.rotation,
            fusion: PiFusion::new(self.fusion)?,
            reference,
            diagnostics: self.diagnostics,
            parallel: self.parallel,
            absolute: match self.absolute {
                true => Some(FastCorrelator::new(CorrelationParams {
                    window: self.correlation.window,
                    patch: 3,
                    normalize_rows: true,
                })?),
                false => None,
            },
            ring: [None, None, None],
            loop_period: self.loop_check,
            loop_matrix: None,
            prev_relative: None,
            warp_error: None,
            prev_corrected: None,
            matrix: None,
            k: 0,
            shape: None,
        })
    }
}

/// The online NURD stabiliser. Causal: frame `k` uses frames `<= k` only.
///
/// ```
/// use oct_core::synth::{nurd::NurdGenerator, NurdParams, OctScene, VideoMode};
/// use oct_denurd::Stabilizer;
/// let scene = OctScene::builder(256, 128).seed(1).build()?;
/// let mut stab = Stabilizer::builder().build()?;
/// for frame in NurdGenerator::new(&scene, VideoMode::Noise, 5, NurdParams::default(), 2)? {
///     let f = frame?;
///     let out = stab.push(f.raw.view())?;
///     assert_eq!(out.frame.dim(), (256, 128));
/// }
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Stabilizer {
    correlator: Box<dyn Correlator>,
    warp: Box<dyn WarpEstimator>,
    rotation: Box<dyn RotationEstimator>,
    fusion: PiFusion,
    reference: Held,
    diagnostics: bool,
    parallel: bool,
    absolute: Option<FastCorrelator>,
    /// Prepared frames `k % 3` (the newest, the previous and the one before).
    ring: [Option<Prepared>; 3],
    loop_period: Option<usize>,
    loop_matrix: Option<CorrelationMatrix>,
    prev_relative: Option<WarpVector>,
    /// Running estimate of the relative warp's error (px², from the loop checks).
    warp_error: Option<f32>,
    prev_corrected: Option<PolarFrame>,
    matrix: Option<CorrelationMatrix>,
    k: usize,
    shape: Option<(usize, usize)>,
}

impl Stabilizer {
    /// A builder with the defaults: [`FastCorrelator`] (w 64, h 3, rows standardised), [`GraphSearch`],
    /// [`SheathRotation`], [`FusionParams::default`], first-frame reference.
    pub fn builder() -> StabilizerBuilder {
        StabilizerBuilder {
            correlation: CorrelationParams { normalize_rows: true, ..CorrelationParams::default() },
            custom_correlator: None,
            warp: Box::new(GraphSearch::default()),
            rotation: Box::new(SheathRotation::default()),
            fusion: FusionParams::default(),
            reference: Reference::FirstFrame,
            diagnostics: false,
            parallel: true,
            absolute: true,
            loop_check: Some(LOOP_PERIOD),
        }
    }

    /// Frames pushed so far.
    pub fn frames_seen(&self) -> usize {
        self.k
    }

    /// Corrects the next frame (reference: the first frame, a fixed frame, or a calibrated
    /// stack with a [`Pullback`], looked up at frame `k`'s position).
    pub fn push(&mut self, frame: ArrayView2<'_, f32>) -> Result<Corrected> {
        match &self.reference {
            Held::Stack(_) => {
                return Err(Error::param("reference", "stack", "a reference stack needs push_at(frame, position)"));
            }
            Held::Calibrated(r) => match r.pullback {
                Some(p) => return self.step(frame, None, Some(p.position(self.k))),
                None => {
                    return Err(Error::param(
                        "reference",
                        "calibrated stack without a pullback",
                        "give the lens position with push_at_position, or a Pullback to derive it from the frame index",
                    ));
                }
            },
            _ => {}
        }
        self.step(frame, None, None)
    }

    /// Corrects the next frame against the entry of a [`Reference::Calibrated`] stack at lens
    /// position `position_m` (or as [`Stabilizer::push`] for other references, ignoring it).
    ///
    /// # Errors
    /// As [`Stabilizer::push`], and [`Error::OutsideStack`] for a position beyond the stack.
    pub fn push_at_position(&mut self, frame: ArrayView2<'_, f32>, position_m: f64) -> Result<Corrected> {
        self.step(frame, None, Some(position_m))
    }

    /// Corrects the next frame against `stack[position]` of a [`Reference::Stack`]
    /// (or as [`Stabilizer::push`] for other references, ignoring `position`).
    pub fn push_at(&mut self, frame: ArrayView2<'_, f32>, position: usize) -> Result<Corrected> {
        if matches!(self.reference, Held::Calibrated(_)) {
            return Err(Error::param(
                "position",
                position,
                "a calibrated stack is looked up by lens position: use push_at_position",
            ));
        }
        self.step(frame, Some(position), None)
    }

    fn step(
        &mut self,
        frame: ArrayView2<'_, f32>,
        position: Option<usize>,
        position_m: Option<f64>,
    ) -> Result<Corrected> {
        let dim = frame.dim();
        let shape = *self.shape.get_or_insert(dim);
        if dim != shape {
            return Err(Error::FrameShape { frame: self.k, expected: [shape.0, shape.1], got: [dim.0, dim.1] });
        }
        if dim.0 < MIN_FRAME_ALINES || dim.1 < MIN_FRAME_DEPTH {
            return Err(Error::FrameTooSmall {
                frame: self.k,
                got: [dim.0, dim.1],
                min: [MIN_FRAME_ALINES, MIN_FRAME_DEPTH],
            });
        }
        // One check where the frame enters; the estimators take the checked view.
        let frame = FrameView::named(frame, "pushed frame")?;
        let raw = frame.to_polar();
        let mut t = StepTimings::default();
        // Reference for this frame.
        if self.k == 0
            && let Held::FirstFrame(first) = &mut self.reference
        {
            *first = Some(raw.clone());
        }
        // Given frames were checked at build; only a blend of a calibrated stack is new.
        let blended;
        let reference_view = match &self.reference {
            Held::FirstFrame(f) => f.as_ref().expect("set at frame 0").checked(),
            Held::Frame(f) => f.checked(),
            Held::Stack(s) => {
                let p = position.ok_or(Error::param("position", "none", "a reference stack needs push_at"))?;
                s.get(p)
                    .ok_or_else(|| Error::param("position", p, format!("reference stack has {} frames", s.len())))?
                    .checked()
            }
            Held::Calibrated(r) => {
                let p = position_m.ok_or(Error::param(
                    "position",
                    "none",
                    "a calibrated stack needs push_at_position (or a Pullback)",
                ))?;
                blended = r.stack.frame_at(p, r.lookup)?;
                FrameView::named(blended.view(), "reference frame")?
            }
        };
        if reference_view.dim() != dim {
            return Err(Error::ShapeMismatch {
                what: "reference vs frame",
                expected: vec![reference_view.dim().0, reference_view.dim().1],
                got: vec![dim.0, dim.1],
            });
        }
        let previous_view = self.prev_corrected.as_ref().map(PolarFrame::checked);
        let t_step = Instant::now();
        // The rotation (branch B) does not depend on the correlation and the warp estimate
        // (branch A): with `parallel` both run at once, as in the thesis (sec. 2.7).
        let Self {
            correlator,
            warp: warp_est,
            rotation: rot_est,
            ring,
            loop_period,
            loop_matrix,
            prev_relative,
            matrix,
            k,
            diagnostics,
            parallel,
            absolute,
            ..
        } = self;
        let (k, diagnostics, parallel) = (*k, *diagnostics, *parallel);
        let absolute = &*absolute;
        let mut rotation_job = || -> Result<(RotationEstimate, Option<WarpEstimate>, f64)> {
            let t0 = Instant::now();
            let r = rot_est.estimate(&RotationInput {
                newest: raw.checked(),
                previous_corrected: previous_view,
                reference: reference_view,
            })?;
            let abs = match absolute {
                Some(c) if k > 0 => absolute_warp(raw.view(), reference_view.array(), &r, c)?,
                _ => None,
            };
            Ok((r, abs, t0.elapsed().as_secs_f64() * 1e3))
        };
        let loop_period = *loop_period;
        let mut warp_job = || -> Result<(Option<WarpEstimate>, Option<f32>, f64, f64)> {
            let t1 = Instant::now();
            let slot = k % 3;
            // Every correlator through the trait: each frame is prepared once, into the
            // ring slot it keeps for the next two pairs (the next frame's and the loop check's).
            match &mut ring[slot] {
                Some(p) => correlator.refill(p, raw.checked())?,
                None => ring[slot] = Some(correlator.prepare(raw.checked())?),
            }
            if k == 0 {
                return Ok((None, None, t1.elapsed().as_secs_f64() * 1e3, 0.0));
            }
            let (Some(next), Some(prev)) = (&ring[slot], &ring[(k - 1) % 3]) else {
                return Err(Error::param("stabilizer", "state", "prepared frames missing"));
            };
            let params = correlator.params();
            let m = matrix.get_or_insert_with(|| CorrelationMatrix::empty(params));
            correlator.correlate_into(next, prev, m)?;
            let m = matrix.as_ref().expect("set just above");
            let corr_ms = t1.elapsed().as_secs_f64() * 1e3;
            let t2 = Instant::now();
            let est = warp_est.estimate(m)?;
            // Loop check of dead reckoning (see `Stabilizer`).
            let mut loop_error = None;
            if let (Some(period), Some(prev_rel)) = (loop_period, &*prev_relative)
                && k >= 2
                && k.is_multiple_of(period)
                && let (Some(next), Some(older)) = (&ring[slot], &ring[(k - 2) % 3])
                && est.warp.len() == prev_rel.len()
            {
                let m2 = loop_matrix.get_or_insert_with(|| CorrelationMatrix::empty(params));
                correlator.correlate_into(next, older, m2)?;
                let direct = GraphSearch::default().estimate(m2)?;
                let composed = prev_rel.compose(&est.warp)?;
                let reach = (params.window / 2) as f32 - 4.0;
                let (mut sum, mut count) = (0.0f32, 0usize);
                for (&a, &b) in composed.as_slice().iter().zip(direct.warp.as_slice()) {
                    if a.abs() <= reach {
                        sum += (a - b).powi(2).min(LOOP_CAP_PX2);
                        count += 1;
                    }
                }
                if count * 4 >= composed.len() {
                    loop_error = Some(sum / count as f32 / 3.0);
                }
            }
            Ok((Some(est), loop_error, corr_ms, t2.elapsed().as_secs_f64() * 1e3))
        };
        let (rot, wst) = if parallel {
            rayon::join(rotation_job, warp_job)
        } else {
            let r = rotation_job();
            (r, warp_job())
        };
        let (rotation, absolute, rot_ms) = rot?;
        let (est, loop_error, corr_ms, warp_ms) = wst?;
        if let Some(e) = loop_error {
            self.warp_error = Some(match self.warp_error {
                Some(prev) => LOOP_MEMORY * prev + (1.0 - LOOP_MEMORY) * e,
                None => e,
            });
        }
        let warp_error = self.warp_error;
        let fusion = &mut self.fusion;
        t.rotation_ms = rot_ms;
        t.correlation_ms = corr_ms;
        t.warp_estimate_ms = warp_ms;
        let (warp, relative, quality, matrix) = match est {
            None => (fusion.start(dim.0, rotation.rotation)?, None, None, None),
            Some(est) => {
                if est.warp.len() != dim.0 {
                    return Err(Error::ShapeMismatch {
                        what: "warp estimate",
                        expected: vec![dim.0],
                        got: vec![est.warp.len()],
                    });
                }
                let t3 = Instant::now();
                let obs = Observation {
                    rotation: rotation.rotation,
                    confidence: rotation.confidence,
                    absolute: absolute.as_ref().map(|a| (&a.warp, a.quality)),
                    warp_error,
                };
                let fused = fusion.step_observed(&est.warp, est.quality, &obs)?;
                t.fusion_warp_ms = t3.elapsed().as_secs_f64() * 1e3;
                let m = diagnostics.then(|| matrix.clone()).flatten();
                (fused, Some(est.warp), Some(est.quality), m)
            }
        };
        let t4 = Instant::now();
        let corrected = warp::correct(raw.view(), &warp)?;
        t.fusion_warp_ms += t4.elapsed().as_secs_f64() * 1e3;
        t.wall_ms = t_step.elapsed().as_secs_f64() * 1e3;
        // The next frame's previous corrected frame: checked once, here.
        self.prev_corrected = Some(PolarFrame::named(corrected.clone(), "corrected frame")?);
        self.prev_relative = relative.clone();
        let index = self.k;
        self.k += 1;
        let gate = self.fusion.gate();
        Ok(Corrected {
            index,
            frame: corrected,
            warp,
            relative,
            quality,
            rotation,
            absolute,
            gate,
            correlation: matrix,
            timings: t,
        })
    }
}
