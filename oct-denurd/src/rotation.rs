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
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};

use crate::{Error, Result, RotationEstimate, RotationEstimator, RotationInput};

/// FFT cross-correlation of sheath bands (see the module docs).
pub struct SheathRotation {
    /// Fixed band `start..end`; `None` searches candidate bands (default).
    pub band: Option<(usize, usize)>,
    /// Fraction of the depth range searched for bands, from the top (default 0.5).
    pub search_fraction: f32,
    /// Below this reference confidence the previous corrected frame may be used (default 0.3).
    pub fallback_below: f32,
    /// Bands scoring at least this fraction of the best confidence compete; the shallowest
    /// wins (default 0.9; 1.0 = always the most confident).
    pub shallow_tolerance: f32,
    /// Largest change of the rotation between consecutive calls (A-line pixels, default
    /// `Some(32)`): peaks farther from the previous estimate are ignored. The first call, or
    /// `None`, searches the whole circle.
    pub max_step: Option<f32>,
    /// Angular Gaussian blur (A-line pixels) applied before correlating (default 4). Fine
    /// sheath texture decorrelates under the non-uniform part of NURD (local stretches of a
    /// few pixels); blurred, it keeps matching while the peak still gives the mean shift.
    pub angular_sigma: f32,
    last: Option<f32>,
    planner: FftPlanner<f32>,
    plans: Option<Plans>,
    /// Cached spectra of the reference, identified by address, shape and a checksum of
    /// strided samples (so a reused buffer with new contents is not mistaken for it).
    cache: Option<CachedReference>,
}

impl std::fmt::Debug for SheathRotation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SheathRotation")
            .field("band", &self.band)
            .field("search_fraction", &self.search_fraction)
            .field("fallback_below", &self.fallback_below)
            .field("shallow_tolerance", &self.shallow_tolerance)
            .field("max_step", &self.max_step)
            .finish_non_exhaustive()
    }
}

impl Default for SheathRotation {
    fn default() -> Self {
        Self {
            band: None,
            search_fraction: 0.5,
            fallback_below: 0.3,
            shallow_tolerance: 0.9,
            max_step: Some(32.0),
            angular_sigma: 4.0,
            last: None,
            planner: FftPlanner::new(),
            plans: None,
            cache: None,
        }
    }
}

/// The reference's key, spectra and detected sheath band.
type CachedReference = (RefKey, Spectra, Option<(usize, usize)>);

/// Forward and inverse FFT plans for one length.
type Plans = (usize, Arc<dyn Fft<f32>>, Arc<dyn Fft<f32>>);

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RefKey {
    pub(crate) ptr: usize,
    pub(crate) dim: (usize, usize),
    pub(crate) checksum: f64,
    pub(crate) region: (usize, usize),
}

pub(crate) fn checksum(img: ArrayView2<'_, f32>) -> f64 {
    let step = (img.len() / 512).max(1);
    img.iter().step_by(step).enumerate().map(|(k, &v)| v as f64 * (1.0 + (k % 7) as f64)).sum()
}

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

/// Replaces A-lines whose mean over the region is an outlier against their neighbours
/// (bright or dark A-line artefacts) by the mean of the nearest regular A-lines on both
/// sides. Outliers: more than 5 robust standard deviations (1.4826 MAD) from the running
/// median of 9 A-lines; if more than a quarter of the A-lines qualify, nothing is changed.
fn clean_outlier_alines(region: ArrayView2<'_, f32>) -> ndarray::Array2<f32> {
    let mut out = region.to_owned();
    let n = out.nrows();
    if n < 9 || out.ncols() == 0 {
        return out;
    }
    let means: Vec<f32> = out.outer_iter().map(|r| r.mean().unwrap_or(0.0)).collect();
    let resid: Vec<f32> = (0..n)
        .map(|i| {
            let mut w: Vec<f32> = (0..9).map(|t| means[(i + n + t - 4) % n]).collect();
            w.sort_by(f32::total_cmp);
            means[i] - w[4]
        })
        .collect();
    let mut abs: Vec<f32> = resid.iter().map(|r| r.abs()).collect();
    abs.sort_by(f32::total_cmp);
    let scale = 1.4826 * abs[n / 2];
    if scale <= 0.0 {
        return out;
    }
    let bad: Vec<bool> = resid.iter().map(|r| r.abs() > 5.0 * scale).collect();
    if bad.iter().filter(|&&b| b).count() * 4 > n {
        return out;
    }
    for i in (0..n).filter(|&i| bad[i]) {
        let prev = (1..n).map(|k| (i + n - k) % n).find(|&j| !bad[j]);
        let next = (1..n).map(|k| (i + k) % n).find(|&j| !bad[j]);
        if let (Some(p), Some(q)) = (prev, next) {
            let fill = (&out.row(p) + &out.row(q)) * 0.5;
            out.row_mut(i).assign(&fill);
        }
    }
    out
}

/// Per-column spectra of a frame's search region, columns paired two by two
/// (depth samples 2c and 2c + 1 averaged) to halve the FFT count.
#[derive(Debug, Clone)]
pub(crate) struct Spectra {
    /// `cols x n` spectra of the mean-removed, pair-averaged columns.
    pub(crate) spec: Vec<Vec<Complex32>>,
    /// Energy of each mean-removed column.
    pub(crate) energy: Vec<f32>,
    /// First depth sample covered.
    pub(crate) start: usize,
    /// One past the last depth sample covered.
    pub(crate) end: usize,
}

impl SheathRotation {
    /// A fixed band `start..end`.
    pub fn with_band(start: usize, end: usize) -> Self {
        Self { band: Some((start, end)), ..Self::default() }
    }

    fn region(&self, depth: usize) -> Result<(usize, usize)> {
        match self.band {
            Some((a, b)) => {
                if a >= b || b > depth {
                    return Err(Error::param(
                        "band",
                        format!("{a}..{b}"),
                        format!("must be a non-empty range inside 0..{depth}"),
                    ));
                }
                Ok((a, b))
            }
            None => {
                if !(self.search_fraction > 0.0 && self.search_fraction <= 1.0) {
                    return Err(Error::param("search_fraction", self.search_fraction, "must be in (0, 1]"));
                }
                Ok((0, ((depth as f32 * self.search_fraction) as usize).clamp(2.min(depth), depth)))
            }
        }
    }

    fn plans(&mut self, n: usize) -> (Arc<dyn Fft<f32>>, Arc<dyn Fft<f32>>) {
        match &self.plans {
            Some((m, f, i)) if *m == n => (f.clone(), i.clone()),
            _ => {
                let f = self.planner.plan_fft_forward(n);
                let i = self.planner.plan_fft_inverse(n);
                self.plans = Some((n, f.clone(), i.clone()));
                (f, i)
            }
        }
    }

    pub(crate) fn spectra(
        fft: &Arc<dyn Fft<f32>>,
        img: ArrayView2<'_, f32>,
        start: usize,
        end: usize,
        sigma: f32,
    ) -> Result<Spectra> {
        let region = img.slice(ndarray::s![.., start..end]);
        let img = clean_outlier_alines(region);
        let nn = img.nrows();
        let blur: Vec<f32> = (0..nn)
            .map(|f| {
                let fs = if f <= nn / 2 { f as f32 } else { f as f32 - nn as f32 };
                let x = std::f32::consts::TAU * fs * sigma / nn as f32;
                (-0.5 * x * x).exp()
            })
            .collect();
        let blur = &blur;
        let (offset, width) = (start, end - start);
        let (start, end) = (0usize, width);
        let n = img.nrows();
        let mut spec = Vec::new();
        let mut energy = Vec::new();
        let mut buf = vec![Complex32::new(0.0, 0.0); n];
        let mut c = start;
        while c < end {
            let c2 = (c + 1).min(end - 1);
            let mut mean = 0.0f64;
            for i in 0..n {
                let v = 0.5 * (img[[i, c]] + img[[i, c2]]);
                buf[i] = Complex32::new(v, 0.0);
                mean += v as f64;
            }
            let mean = (mean / n as f64) as f32;
            for z in buf.iter_mut() {
                z.re -= mean;
            }
            fft.process(&mut buf);
            // Angular Gaussian blur in the frequency domain; energy by Parseval.
            let mut e = 0.0f32;
            for (z, &g) in buf.iter_mut().zip(blur) {
                *z *= g;
                e += z.norm_sqr();
            }
            let e = e / n as f32;
            spec.push(buf.clone());
            energy.push(e);
            c += 2;
        }
        Ok(Spectra { spec, energy, start: offset, end: offset + width })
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
        let n = a.spec[0].len();
        let mut acc = vec![Complex32::new(0.0, 0.0); n];
        let (mut ea, mut eb) = (0.0f32, 0.0f32);
        for c in c0..c1 {
            for ((z, x), y) in acc.iter_mut().zip(&a.spec[c]).zip(&b.spec[c]) {
                *z += x.conj() * y;
            }
            ea += a.energy[c];
            eb += b.energy[c];
        }
        inv.process(&mut acc);
        let norm = (ea * eb).sqrt() * n as f32;
        if norm <= f32::MIN_POSITIVE {
            return (0.0, 0.0);
        }
        let xc: Vec<f32> = acc.iter().map(|z| z.re / norm).collect();
        let nf = n as f32;
        // With a prior (previous estimate, largest step), only shifts near it compete:
        // symmetric scenes (a rectangular tube: 180-degree twin peaks) cannot flip.
        let allowed = |i: usize| match window {
            Some((centre, half)) => ((i as f32 - centre + nf / 2.0).rem_euclid(nf) - nf / 2.0).abs() <= half,
            None => true,
        };
        // Ties (exactly symmetric scenes) go to the smallest rotation.
        let dist = |i: usize| ((i as f32 + nf / 2.0).rem_euclid(nf) - nf / 2.0).abs();
        let top = (0..n).filter(|&i| allowed(i)).map(|i| xc[i]).fold(f32::NEG_INFINITY, f32::max);
        let best = (0..n)
            .filter(|&i| allowed(i) && xc[i] >= top - 1e-5)
            .min_by(|&i, &j| dist(i).total_cmp(&dist(j)))
            .unwrap_or(0);
        let (l, c, r) = (xc[(best + n - 1) % n], xc[best], xc[(best + 1) % n]);
        let den = l - 2.0 * c + r;
        let frac = if den < 0.0 { (0.5 * (l - r) / den).clamp(-0.5, 0.5) } else { 0.0 };
        let shift = (best as f32 + frac + nf / 2.0).rem_euclid(nf) - nf / 2.0;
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
        let window = match (self.last, self.max_step) {
            (Some(prev), Some(step)) => Some((prev, step)),
            _ => None,
        };
        // The sheath found in the reference wins whenever it still matches.
        if let (None, Some((d0, d1))) = (self.band, sheath) {
            let (c0, c1) = ((d0 - a.start) / 2, (d1 - a.start).div_ceil(2).min(cols));
            if c1 > c0 {
                let (shift, conf) = Self::peak(inv, a, b, c0, c1, window);
                if conf >= SHEATH_MIN_CONFIDENCE {
                    return RotationEstimate { rotation: shift, confidence: conf, band: (d0, d1), depth_offset: 0 };
                }
            }
        }
        let candidates: Vec<(usize, usize)> = if self.band.is_some() {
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
        let tol = self.shallow_tolerance.clamp(0.0, 1.0);
        scored
            .into_iter()
            .find(|e| (e.confidence > 0.0 && e.confidence >= top * tol) || e.confidence == top)
            .unwrap_or(RotationEstimate { rotation: 0.0, confidence: 0.0, band: (0, 0), depth_offset: 0 })
    }
}

impl RotationEstimator for SheathRotation {
    fn estimate(&mut self, input: &RotationInput<'_>) -> Result<RotationEstimate> {
        let (n, depth) = input.newest.dim();
        if input.reference.dim() != (n, depth) {
            return Err(Error::ShapeMismatch {
                what: "reference frame",
                expected: vec![n, depth],
                got: input.reference.array().shape().to_vec(),
            });
        }
        if let Some(p) = input.previous_corrected.map(|f| f.array())
            && p.dim() != (n, depth)
        {
            return Err(Error::ShapeMismatch {
                what: "previous corrected frame",
                expected: vec![n, depth],
                got: p.shape().to_vec(),
            });
        }
        if n < 3 || depth == 0 {
            return Err(Error::param("frame", format!("{n}x{depth}"), "needs at least 3 A-lines and 1 depth sample"));
        }
        let (start, end) = self.region(depth)?;
        let (fft, inv) = self.plans(n);
        let key = RefKey {
            ptr: input.reference.array().as_ptr() as usize,
            dim: (n, depth),
            checksum: checksum(input.reference.array()),
            region: (start, end),
        };
        if self.cache.as_ref().is_none_or(|(k, _, _)| *k != key) {
            let sheath = if self.band.is_none() { find_sheath(input.reference.array(), start, end) } else { None };
            self.cache =
                Some((key, Self::spectra(&fft, input.reference.array(), start, end, self.angular_sigma)?, sheath));
        }
        let (_, reference, sheath) = self.cache.as_ref().expect("filled above");
        let sheath = *sheath;
        let newest = Self::spectra(&fft, input.newest.array(), start, end, self.angular_sigma)?;
        let mut est = self.best(&inv, &newest, reference, end - start, sheath);
        if est.confidence < self.fallback_below
            && let Some(prev) = input.previous_corrected.map(|f| f.array())
        {
            let ps = Self::spectra(&fft, prev, start, end, self.angular_sigma)?;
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
