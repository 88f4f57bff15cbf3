//! Group rotation `r̄_k` of the newest raw frame against the reference (sec. 2.4.2, the
//! classical counterpart of branch B).
//!
//! [`SheathRotation`] cross-correlates, circularly in angle and by FFT, a depth band of the
//! newest frame with the same band of the reference frame, and takes the sub-pixel peak.
//! The band is chosen from the data. First the sheath is looked for in the reference: the
//! thin bright ring nearest the probe in the angle-averaged depth profile. While that band
//! still matches (confidence >= 0.3) it is used. Otherwise candidate bands tile the upper
//! part of the depth range
//! (where the sheath is) and every candidate is scored per frame by its normalised peak
//! correlation. Of the bands within `shallow_tolerance` (default 0.9) of the best score the
//! one nearest the probe wins: the sheath lies nearest the probe and never changes, while
//! deeper tissue bands of an evolving scene can match confidently but with a shift biased by
//! the tissue's own motion. So a faint or textured sheath, a static or an evolving scene
//! need no tuning; an explicit band overrides the search. Bright A-line artefacts (single
//! A-lines far brighter or darker than their neighbours) are replaced by their neighbours
//! before the FFTs, so they cannot pair up into a false peak. After the first frame the
//! peak is searched within `max_step` of the previous estimate, so a scene with rotational
//! symmetry (a rectangular tube has two equal peaks 180 degrees apart) cannot flip. When the
//! reference match is weak, the previous corrected frame, if given and more confident, is
//! used instead.

use std::sync::Arc;

use ndarray::ArrayView2;
use oct_core::path::parabolic_offset;
use oct_core::warp::circular_diff;
use rustfft::Fft;

use crate::spectral::{FftPlans, RefKey, Spectra, band_xcorr, clean_outlier_alines, spectra};
use oct_core::params::{Check, Checked};

use crate::{Error, Result, RotationEstimate, RotationEstimator, RotationInput};

/// The settings of a [`SheathRotation`] (plain data; [`SheathParams::check`] gives the
/// checked copy a [`SheathRotation`] keeps).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SheathParams {
    /// Fixed band `start..end` (depth samples); `None` searches candidate bands (default).
    /// A fixed band must be non-empty here, and inside the frame's depth per call.
    pub band: Option<(usize, usize)>,
    /// Fraction of the depth range searched for bands, from the top (default 0.5; in (0, 1]).
    pub search_fraction: f32,
    /// Below this reference confidence the previous corrected frame may be used (default 0.3).
    pub fallback_below: f32,
    /// Bands scoring at least this fraction of the best confidence compete; the shallowest
    /// wins (default 0.9; in [0, 1], 1.0 = always the most confident).
    pub shallow_tolerance: f32,
    /// Largest change of the rotation between consecutive calls (A-line pixels, default
    /// `Some(32)`, > 0): peaks farther from the previous estimate are ignored. The first
    /// call, or `None`, searches the whole circle.
    pub max_step: Option<f32>,
    /// Angular Gaussian blur (A-line pixels, >= 0) applied before correlating (default 4).
    /// Fine sheath texture decorrelates under the non-uniform part of NURD (local stretches
    /// of a few pixels); blurred, it keeps matching while the peak still gives the mean shift.
    pub angular_sigma: f32,
}

impl Default for SheathParams {
    fn default() -> Self {
        Self {
            band: None,
            search_fraction: 0.5,
            fallback_below: 0.3,
            shallow_tolerance: 0.9,
            max_step: Some(32.0),
            angular_sigma: 4.0,
        }
    }
}

impl SheathParams {
    /// Checks every value that does not depend on the frames, naming the first bad one.
    ///
    /// ```
    /// use oct_denurd::SheathParams;
    /// assert!(SheathParams::default().check().is_ok());
    /// assert!(SheathParams { angular_sigma: f32::NAN, ..Default::default() }.check().is_err());
    /// assert!(SheathParams { band: Some((40, 20)), ..Default::default() }.check().is_err());
    /// ```
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }
}

impl Check for SheathParams {
    type Error = Error;

    fn check_values(&self) -> Result<()> {
        if let Some((a, b)) = self.band
            && a >= b
        {
            return Err(Error::param("band", format!("{a}..{b}"), "must be a non-empty range start..end"));
        }
        let sf = self.search_fraction;
        if !(sf > 0.0 && sf <= 1.0) {
            return Err(Error::param("search_fraction", sf, "must be in (0, 1]"));
        }
        if !self.fallback_below.is_finite() {
            return Err(Error::param("fallback_below", self.fallback_below, "must be finite"));
        }
        let st = self.shallow_tolerance;
        if !(0.0..=1.0).contains(&st) {
            return Err(Error::param("shallow_tolerance", st, "must be in [0, 1]"));
        }
        if let Some(step) = self.max_step
            && !(step.is_finite() && step > 0.0)
        {
            return Err(Error::param("max_step", step, "must be finite and > 0 (or None)"));
        }
        if !(self.angular_sigma.is_finite() && self.angular_sigma >= 0.0) {
            return Err(Error::param("angular_sigma", self.angular_sigma, "must be finite and >= 0"));
        }
        Ok(())
    }
}

/// FFT cross-correlation of sheath bands (see the module docs).
pub struct SheathRotation {
    params: Checked<SheathParams>,
    last: Option<f32>,
    plans: FftPlans,
    /// Cached spectra of the reference, identified by address, shape and a checksum of
    /// strided samples (so a reused buffer with new contents is not mistaken for it).
    cache: Option<CachedReference>,
}

impl std::fmt::Debug for SheathRotation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SheathRotation").field("params", self.params.get()).finish_non_exhaustive()
    }
}

impl Default for SheathRotation {
    /// [`SheathParams::default`]: searched bands, sheath first.
    fn default() -> Self {
        Self::new(SheathParams::default()).expect("the default parameters pass their check")
    }
}

/// The reference's key, spectra and detected sheath band.
type CachedReference = (RefKey, Spectra, Option<(usize, usize)>);

/// Confidence the detected sheath band must keep to be used (else the band search runs).
const SHEATH_MIN_CONFIDENCE: f32 = 0.3;

/// Finds the sheath in the reference: in the angle-averaged depth profile of the search
/// region, the first depth reaching 70 % of the profile's range above its median starts the
/// sheath; it ends at the last such depth within a quarter of the region after it (the
/// outer wall of a double ring). Two samples of margin on each side. `None` when the
/// profile is flat or the run fills more than a quarter of the region (no thin ring).
pub(crate) fn find_sheath(reference: ArrayView2<'_, f32>, start: usize, end: usize) -> Option<(usize, usize)> {
    let region = clean_outlier_alines(reference.slice(ndarray::s![.., start..end]));
    let w = region.ncols();
    if w < 8 {
        return None;
    }
    let profile: Vec<f32> = (0..w).map(|d| region.column(d).mean().unwrap_or(0.0)).collect();
    let mut sorted = profile.clone();
    sorted.sort_by(f32::total_cmp);
    let (median, top) = (sorted[w / 2], sorted[w - 1]);
    if top.is_nan() || median.is_nan() || top - median <= 1e-6 * top.abs().max(1e-12) {
        return None;
    }
    let thr = median + 0.7 * (top - median);
    let first = profile.iter().position(|&v| v >= thr)?;
    let reach = (first + w / 4).min(w - 1);
    let last = (first..=reach).rev().find(|&d| profile[d] >= thr)?;
    if last - first + 1 > w / 4 {
        return None;
    }
    Some((start + first.saturating_sub(2), (start + last + 3).min(end)))
}

impl SheathRotation {
    /// The estimator with `params`, checked here (a fixed band inside the frame per call).
    ///
    /// ```
    /// use oct_denurd::SheathRotation;
    /// use oct_denurd::SheathParams;
    /// let r = SheathRotation::new(SheathParams { max_step: None, ..Default::default() })?;
    /// assert_eq!(r.params().max_step, None);
    /// assert!(SheathRotation::new(SheathParams { search_fraction: 0.0, ..Default::default() }).is_err());
    /// # Ok::<(), oct_denurd::Error>(())
    /// ```
    pub fn new(params: SheathParams) -> Result<Self> {
        Ok(Self { params: params.check()?, last: None, plans: FftPlans::new(), cache: None })
    }

    /// The defaults with a fixed band `start..end` (depth samples); an empty range is
    /// refused.
    pub fn with_band(start: usize, end: usize) -> Result<Self> {
        Self::new(SheathParams { band: Some((start, end)), ..SheathParams::default() })
    }

    /// The settings.
    pub fn params(&self) -> SheathParams {
        *self.params
    }

    fn region(&self, depth: usize) -> Result<(usize, usize)> {
        match self.params.band {
            Some((a, b)) => {
                // Non-empty by its check (`SheathParams`); inside this frame's depth here.
                if b > depth {
                    return Err(Error::param(
                        "band",
                        format!("{a}..{b}"),
                        format!("must be a non-empty range inside 0..{depth}"),
                    ));
                }
                Ok((a, b))
            }
            None => Ok((0, ((depth as f32 * self.params.search_fraction) as usize).clamp(2.min(depth), depth))),
        }
    }

    /// Sub-pixel circular peak of the band-summed cross-correlation of columns `c0..c1`.
    fn peak(
        inv: &Arc<dyn Fft<f32>>,
        a: &Spectra,
        b: &Spectra,
        c0: usize,
        c1: usize,
        window: Option<(f32, f32)>,
    ) -> (f32, f32) {
        let Some(xc) = band_xcorr(inv, a, b, c0, c1) else { return (0.0, 0.0) };
        let n = xc.len();
        // With a prior (previous estimate, largest step), only shifts near it compete:
        // symmetric scenes (a rectangular tube: 180-degree twin peaks) cannot flip.
        let allowed = |i: usize| match window {
            Some((centre, half)) => circular_diff(i as f32, centre, n).abs() <= half,
            None => true,
        };
        // Ties (exactly symmetric scenes) go to the smallest rotation.
        let dist = |i: usize| circular_diff(i as f32, 0.0, n).abs();
        let top = (0..n).filter(|&i| allowed(i)).map(|i| xc[i]).fold(f32::NEG_INFINITY, f32::max);
        let best = (0..n)
            .filter(|&i| allowed(i) && xc[i] >= top - 1e-5)
            .min_by(|&i, &j| dist(i).total_cmp(&dist(j)))
            .unwrap_or(0);
        let (l, c, r) = (xc[(best + n - 1) % n], xc[best], xc[(best + 1) % n]);
        let shift = circular_diff(best as f32 + parabolic_offset(l, c, r), 0.0, n);
        (shift, c)
    }

    /// Best band of `a` against `b`: (shift, confidence, band in depth samples).
    fn best(
        &self,
        inv: &Arc<dyn Fft<f32>>,
        a: &Spectra,
        b: &Spectra,
        depth_span: usize,
        sheath: Option<(usize, usize)>,
    ) -> RotationEstimate {
        let cols = a.spec.len();
        let window = match (self.last, self.params.max_step) {
            (Some(prev), Some(step)) => Some((prev, step)),
            _ => None,
        };
        // The sheath found in the reference wins whenever it still matches.
        if let (None, Some((d0, d1))) = (self.params.band, sheath) {
            let (c0, c1) = ((d0 - a.start) / 2, (d1 - a.start).div_ceil(2).min(cols));
            if c1 > c0 {
                let (shift, conf) = Self::peak(inv, a, b, c0, c1, window);
                if conf >= SHEATH_MIN_CONFIDENCE {
                    return RotationEstimate { rotation: shift, confidence: conf, band: (d0, d1), depth_offset: 0 };
                }
            }
        }
        let candidates: Vec<(usize, usize)> = if self.params.band.is_some() {
            vec![(0, cols)]
        } else {
            // Bands of about depth/32 samples (>= 6), half-overlapping.
            let h = (depth_span.div_ceil(16)).max(3).min(cols);
            let stride = (h / 2).max(1);
            let mut v: Vec<(usize, usize)> =
                (0..).map(|k| k * stride).take_while(|&s| s + h <= cols).map(|s| (s, s + h)).collect();
            if v.is_empty() {
                v.push((0, cols));
            }
            v
        };
        // Candidates are in depth order; keep the shallowest within tolerance of the best.
        let scored: Vec<RotationEstimate> = candidates
            .into_iter()
            .map(|(c0, c1)| {
                let (shift, conf) = Self::peak(inv, a, b, c0, c1, window);
                RotationEstimate {
                    rotation: shift,
                    confidence: conf,
                    band: (a.start + 2 * c0, (a.start + 2 * c1).min(a.end)),
                    depth_offset: 0,
                }
            })
            .collect();
        let top = scored.iter().map(|e| e.confidence).fold(f32::NEG_INFINITY, f32::max);
        let tol = self.params.shallow_tolerance;
        scored
            .into_iter()
            .find(|e| (e.confidence > 0.0 && e.confidence >= top * tol) || e.confidence == top)
            .unwrap_or(RotationEstimate { rotation: 0.0, confidence: 0.0, band: (0, 0), depth_offset: 0 })
    }
}

impl RotationEstimator for SheathRotation {
    fn estimate(&mut self, input: &RotationInput<'_>) -> Result<RotationEstimate> {
        let (n, depth) = input.dim()?;
        if n < 3 || depth == 0 {
            return Err(Error::param("frame", format!("{n}x{depth}"), "needs at least 3 A-lines and 1 depth sample"));
        }
        let (start, end) = self.region(depth)?;
        let (fft, inv) = self.plans.get(n);
        let key = RefKey::new(input.reference.array(), (start, end));
        if self.cache.as_ref().is_none_or(|(k, _, _)| *k != key) {
            let sheath =
                if self.params.band.is_none() { find_sheath(input.reference.array(), start, end) } else { None };
            self.cache =
                Some((key, spectra(&fft, input.reference.array(), start, end, self.params.angular_sigma)?, sheath));
        }
        let (_, reference, sheath) = self.cache.as_ref().expect("filled above");
        let sheath = *sheath;
        let newest = spectra(&fft, input.newest.array(), start, end, self.params.angular_sigma)?;
        let mut est = self.best(&inv, &newest, reference, end - start, sheath);
        if est.confidence < self.params.fallback_below
            && let Some(prev) = input.previous_corrected.map(|f| f.array())
        {
            let ps = spectra(&fft, prev, start, end, self.params.angular_sigma)?;
            let alt = self.best(&inv, &newest, &ps, end - start, sheath);
            if alt.confidence > est.confidence {
                est = alt;
            }
        }
        if !est.confidence.is_finite() {
            est.confidence = 0.0;
        }
        if est.confidence > 0.0 {
            self.last = Some(est.rotation);
        }
        Ok(est)
    }
}
