//! Group rotation from a consensus of depth bands, with a confidence that says when it is
//! wrong (the robust counterpart of [`SheathRotation`](crate::rotation::SheathRotation)).
//!
//! [`ConsensusRotation`] cross-correlates, circularly in angle and by FFT, many depth bands
//! of the newest frame with the same bands of the reference: half-overlapping tiles of the
//! upper part of the depth range (sheath outer and inner walls, catheter reflections, the
//! first tissue), plus the sheath band found in the reference. It never commits to one:
//!
//! 1. **Depth tracking.** The angle-averaged depth profile of the newest frame is matched
//!    to the reference's (Pearson correlation over offsets up to `depth_track` of the
//!    searched region), so an optical path-length drift that moves the sheath in depth
//!    does not move it out of its band.
//! 2. **Per band**: the sub-pixel peak `s_b` of the normalised cross-correlation (within
//!    `max_step` of the previous estimate), its height `c_b`, and its ambiguity `a_b`: the
//!    highest other local maximum outside the peak's lobe (and at least [`AMBIGUITY_GAP`]
//!    A-lines away), relative to the peak.
//! 3. **Weights** `w_b = c_b² (1 - a_b)² π_b / (1 + ρ_b / τ²)`: peak height and
//!    distinctness, a prior `π_b` (`sheath_prior` for the sheath band, else 1), and the
//!    band's record over time `ρ_b`, the running mean (`memory`) of its squared distance to
//!    the consensus (`τ` = `inlier_px`). A band that was wrong before counts less now.
//!    Bands with `c_b < min_peak` do not vote.
//! 4. **Consensus**: the shift with the largest total weight of bands within `τ` of it
//!    (ties: nearer the previous estimate); the estimate is the weighted mean of those
//!    inliers. One corrupted band, however confident, is outvoted by agreeing others.
//! 5. **Confidence** = (inlier weight / all voting weight) x (weighted mean inlier peak)
//!    x (1 - weighted mean inlier ambiguity), in `[0, 1]`. It drops when bands disagree,
//!    when peaks are low (a decorrelated reference) or when they are ambiguous (a
//!    rotationally symmetric scene). No band voting gives confidence 0 and the previous
//!    estimate.
//!
//! Only the reference is matched: the previous corrected frame is never used, so errors
//! do not chain into a drift. [`ConsensusRotation::bands`] reports every band of the last
//! call (for plots and for tests). The band of the returned [`RotationEstimate`] is the
//! anchor: the sheath band if it matches, else the shallowest agreeing tiles (up to
//! [`ANCHOR_TILES`]); the stabiliser measures its absolute warp there.

use std::sync::Arc;

use ndarray::ArrayView2;
use oct_core::params::{Check, Checked};
use oct_core::path::parabolic_offset;
use oct_core::warp::circular_diff;
use rustfft::Fft;

use crate::rotation::find_sheath;
use crate::spectral::{FftPlans, RefKey, Spectra, band_xcorr, spectra};
use crate::{Error, Result, RotationEstimate, RotationEstimator, RotationInput};

/// Peaks closer than this (A-lines) to the main peak are part of it, not rivals.
pub const AMBIGUITY_GAP: usize = 4;

/// Parameters of [`ConsensusRotation`] (see the module docs for their roles).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConsensusParams {
    /// Fraction of the depth range tiled with bands, from the top (default 0.5).
    pub search_fraction: f32,
    /// Band height in depth samples; `None`: a sixteenth of the searched region, at least 6.
    pub band_rows: Option<usize>,
    /// Angular Gaussian blur (A-lines) before correlating (default 4).
    pub angular_sigma: f32,
    /// Largest change of the rotation between calls (A-lines, default `Some(32)`).
    pub max_step: Option<f32>,
    /// Agreement radius `τ` (A-lines, default 1.5).
    pub inlier_px: f32,
    /// Depth offsets searched, as a fraction of the searched region (default 0.125; 0 = off).
    pub depth_track: f32,
    /// Bands whose peak correlation is below this do not vote (default 0.1).
    pub min_peak: f32,
    /// Memory of each band's record (default 0.9 per frame).
    pub memory: f32,
    /// Weight multiplier of the sheath band found in the reference (default 3).
    pub sheath_prior: f32,
}

impl Default for ConsensusParams {
    fn default() -> Self {
        Self {
            search_fraction: 0.5,
            band_rows: None,
            angular_sigma: 4.0,
            max_step: Some(32.0),
            inlier_px: 1.5,
            depth_track: 0.125,
            min_peak: 0.1,
            memory: 0.9,
            sheath_prior: 3.0,
        }
    }
}

impl ConsensusParams {
    /// Checks the parameters.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }
}

impl Check for ConsensusParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        if !(self.search_fraction > 0.0 && self.search_fraction <= 1.0) {
            return Err(Error::param("search_fraction", self.search_fraction, "must be in (0, 1]"));
        }
        if self.band_rows == Some(0) {
            return Err(Error::param("band_rows", 0, "must be >= 1"));
        }
        if !(self.angular_sigma.is_finite() && self.angular_sigma >= 0.0) {
            return Err(Error::param("angular_sigma", self.angular_sigma, "must be finite and >= 0"));
        }
        if let Some(m) = self.max_step
            && !(m.is_finite() && m > 0.0)
        {
            return Err(Error::param("max_step", m, "must be finite and > 0"));
        }
        if !(self.inlier_px.is_finite() && self.inlier_px > 0.0) {
            return Err(Error::param("inlier_px", self.inlier_px, "must be finite and > 0"));
        }
        if !(0.0..=0.5).contains(&self.depth_track) {
            return Err(Error::param("depth_track", self.depth_track, "must be in [0, 0.5]"));
        }
        if !(0.0..1.0).contains(&self.min_peak) {
            return Err(Error::param("min_peak", self.min_peak, "must be in [0, 1)"));
        }
        if !(0.0..1.0).contains(&self.memory) {
            return Err(Error::param("memory", self.memory, "must be in [0, 1)"));
        }
        if !(self.sheath_prior.is_finite() && self.sheath_prior > 0.0) {
            return Err(Error::param("sheath_prior", self.sheath_prior, "must be finite and > 0"));
        }
        Ok(())
    }
}

/// One band of the last [`ConsensusRotation::estimate`] call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BandReport {
    /// Depth samples `start..end` in the reference.
    pub band: (usize, usize),
    /// Whether this is the sheath band found in the reference.
    pub sheath: bool,
    /// Its shift `s_b` (A-lines).
    pub shift: f32,
    /// Its normalised peak correlation `c_b`.
    pub peak: f32,
    /// Its ambiguity `a_b` in `[0, 1]`.
    pub ambiguity: f32,
    /// Its vote `w_b` (0: did not vote).
    pub weight: f32,
    /// Whether it agreed with the consensus.
    pub inlier: bool,
}

/// The reference's key, spectra, sheath band and depth profile.
struct CachedReference {
    key: RefKey,
    spectra: Spectra,
    sheath: Option<(usize, usize)>,
    profile: Vec<f32>,
}

/// Consensus of depth bands (see the module docs).
pub struct ConsensusRotation {
    params: Checked<ConsensusParams>,
    plans: FftPlans,
    cache: Option<CachedReference>,
    /// Running mean squared distance of each band to the consensus.
    record: Vec<f32>,
    last: Option<f32>,
    depth_offset: i64,
    report: Vec<BandReport>,
}

impl std::fmt::Debug for ConsensusRotation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ConsensusRotation")
            .field("params", &self.params)
            .field("last", &self.last)
            .field("depth_offset", &self.depth_offset)
            .finish_non_exhaustive()
    }
}

impl Default for ConsensusRotation {
    fn default() -> Self {
        Self::new(ConsensusParams::default()).expect("default parameters are valid")
    }
}

impl ConsensusRotation {
    /// An estimator with checked parameters.
    pub fn new(params: ConsensusParams) -> Result<Self> {
        let params = params.check()?;
        Ok(Self {
            params,
            plans: FftPlans::new(),
            cache: None,
            record: Vec::new(),
            last: None,
            depth_offset: 0,
            report: Vec::new(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &ConsensusParams {
        &self.params
    }

    /// Every band of the last call, shallowest first (the sheath band, if found, last).
    pub fn bands(&self) -> &[BandReport] {
        &self.report
    }

    /// The depth offset of the newest frame against the reference found by the last call.
    pub fn depth_offset(&self) -> i64 {
        self.depth_offset
    }

    /// Forgets the previous estimate and the bands' records (a new stream).
    pub fn reset(&mut self) {
        self.record.clear();
        self.last = None;
        self.depth_offset = 0;
        self.report.clear();
    }
}

/// Angle-averaged depth profile.
fn profile(img: ArrayView2<'_, f32>) -> Vec<f32> {
    let n = img.nrows().max(1) as f32;
    let mut p = vec![0.0f32; img.ncols()];
    for row in img.rows() {
        for (acc, &v) in p.iter_mut().zip(row.iter()) {
            *acc += v;
        }
    }
    p.iter_mut().for_each(|v| *v /= n);
    p
}

/// Depth offset `dz` in `-reach..=reach` maximising the Pearson correlation of
/// `reference[z]` with `newest[z + dz]` over `z` in `start..end`. Ties go to the smaller
/// offset; a profile without variance gives 0.
fn depth_offset(reference: &[f32], newest: &[f32], start: usize, end: usize, reach: usize) -> i64 {
    let depth = newest.len() as i64;
    let mut best = (f32::NEG_INFINITY, 0i64);
    for dz in -(reach as i64)..=reach as i64 {
        let (mut sa, mut sb, mut saa, mut sbb, mut sab, mut m) = (0f64, 0f64, 0f64, 0f64, 0f64, 0f64);
        for (z, &a) in reference.iter().enumerate().take(end).skip(start) {
            let zz = z as i64 + dz;
            if zz < 0 || zz >= depth {
                continue;
            }
            let (a, b) = (a as f64, newest[zz as usize] as f64);
            sa += a;
            sb += b;
            saa += a * a;
            sbb += b * b;
            sab += a * b;
            m += 1.0;
        }
        if m < 4.0 {
            continue;
        }
        let va = saa - sa * sa / m;
        let vb = sbb - sb * sb / m;
        if va <= 1e-12 || vb <= 1e-12 {
            continue;
        }
        let r = ((sab - sa * sb / m) / (va * vb).sqrt()) as f32;
        if r > best.0 + 1e-6 || ((r - best.0).abs() <= 1e-6 && dz.abs() < best.1.abs()) {
            best = (r, dz);
        }
    }
    if best.0.is_finite() { best.1 } else { 0 }
}

/// The normalised circular cross-correlation of columns `c0..c1` and its sub-pixel peak
/// within `window` (centre, half-width), with the ambiguity: `(shift, peak, ambiguity)`.
fn band_peak(
    inv: &Arc<dyn Fft<f32>>,
    a: &Spectra,
    b: &Spectra,
    c0: usize,
    c1: usize,
    window: Option<(f32, f32)>,
) -> (f32, f32, f32) {
    let Some(xc) = band_xcorr(inv, a, b, c0, c1) else { return (0.0, 0.0, 1.0) };
    let n = xc.len();
    let shift_of = |i: usize| circular_diff(i as f32, 0.0, n);
    let allowed = |i: usize| match window {
        Some((centre, half)) => circular_diff(i as f32, centre, n).abs() <= half,
        None => true,
    };
    let mut best: Option<usize> = None;
    for i in (0..n).filter(|&i| allowed(i)) {
        best = match best {
            None => Some(i),
            Some(j) if xc[i] > xc[j] + 1e-6 => Some(i),
            Some(j) if (xc[i] - xc[j]).abs() <= 1e-6 && shift_of(i).abs() < shift_of(j).abs() => Some(i),
            keep => keep,
        };
    }
    let Some(best) = best else { return (0.0, 0.0, 1.0) };
    let peak = xc[best];
    // Rivals: other local maxima, outside the main peak's lobe (the A-lines around the peak
    // while the curve keeps falling, and at least AMBIGUITY_GAP away).
    let mut left = 0usize;
    while left + 1 < n / 2 && xc[(best + n - left - 1) % n] <= xc[(best + n - left) % n] {
        left += 1;
    }
    let mut right = 0usize;
    while right + 1 < n / 2 && xc[(best + right + 1) % n] <= xc[(best + right) % n] {
        right += 1;
    }
    let (left, right) = (left.max(AMBIGUITY_GAP), right.max(AMBIGUITY_GAP));
    let rival = (0..n)
        .filter(|&i| {
            let d = circular_diff(i as f32, best as f32, n);
            allowed(i) && (d > right as f32 || d < -(left as f32))
        })
        .filter(|&i| xc[i] >= xc[(i + n - 1) % n] && xc[i] >= xc[(i + 1) % n])
        .map(|i| xc[i])
        .fold(f32::NEG_INFINITY, f32::max);
    let ambiguity = if peak > 0.0 { (rival.max(0.0) / peak).clamp(0.0, 1.0) } else { 1.0 };
    let (l, c, r) = (xc[(best + n - 1) % n], peak, xc[(best + 1) % n]);
    (shift_of(best) + parabolic_offset(l, c, r), peak, ambiguity)
}

/// The band reported with the estimate: where the reference matches most surely. The sheath
/// band when it matches (peak >= [`ANCHOR_SHEATH_PEAK`], shift within [`ANCHOR_SHEATH_PX`]
/// of the consensus); otherwise the shallowest agreeing tile, extended over up to
/// [`ANCHOR_TILES`] - 1 following agreeing tiles (the sheath lies nearest the probe and
/// moves with the catheter; deeper tissue can move by itself).
fn anchor_band(report: &[BandReport], consensus: f32, n: usize) -> (usize, usize) {
    if let Some(b) = report.iter().find(|b| {
        b.sheath && b.peak >= ANCHOR_SHEATH_PEAK && circular_diff(b.shift, consensus, n).abs() <= ANCHOR_SHEATH_PX
    }) {
        return b.band;
    }
    let tiles: Vec<&BandReport> = report.iter().filter(|b| !b.sheath).collect();
    let Some(first) = tiles.iter().position(|b| b.inlier) else { return (0, 0) };
    let mut last = first;
    while last + 1 < tiles.len() && last + 1 - first < ANCHOR_TILES && tiles[last + 1].inlier {
        last += 1;
    }
    (tiles[first].band.0, tiles[last].band.1)
}

/// The sheath band anchors when its peak reaches this...
pub const ANCHOR_SHEATH_PEAK: f32 = 0.3;
/// ... and its shift lies within this many A-lines of the consensus (bands of a frame with
/// strong non-uniform NURD peak a few A-lines apart).
pub const ANCHOR_SHEATH_PX: f32 = 8.0;

/// Most tiles in the reported band.
pub const ANCHOR_TILES: usize = 3;

impl RotationEstimator for ConsensusRotation {
    fn estimate(&mut self, input: &RotationInput<'_>) -> Result<RotationEstimate> {
        let (n, depth) = input.dim()?;
        if n < 3 || depth < 2 {
            return Err(Error::param("frame", format!("{n}x{depth}"), "needs at least 3 A-lines and 2 depth samples"));
        }
        let p = self.params;
        let end = ((depth as f32 * p.search_fraction) as usize).clamp(2, depth);
        let start = 0usize;
        let (fft, inv) = self.plans.get(n);
        let key = RefKey::new(input.reference.array(), (start, end));
        if self.cache.as_ref().is_none_or(|c| c.key != key) {
            let spectra = spectra(&fft, input.reference.array(), start, end, p.angular_sigma)?;
            let sheath = find_sheath(input.reference.array(), start, end);
            self.cache = Some(CachedReference { key, spectra, sheath, profile: profile(input.reference.array()) });
            self.record.clear();
        }
        let cache = self.cache.as_ref().expect("filled above");
        // 1. Depth tracking.
        let width = end - start;
        let reach = ((width as f32 * p.depth_track) as usize).min(depth - width);
        let dz =
            if reach > 0 { depth_offset(&cache.profile, &profile(input.newest.array()), start, end, reach) } else { 0 };
        let new_start = (start as i64 + dz).clamp(0, (depth - width) as i64) as usize;
        self.depth_offset = new_start as i64 - start as i64;
        let newest = spectra(&fft, input.newest.array(), new_start, new_start + width, p.angular_sigma)?;
        // 2. Bands: tiles (in spectrum columns, two depth samples each) and the sheath.
        let cols = cache.spectra.spec.len();
        let rows = p.band_rows.unwrap_or((width / 16).max(6));
        let h = rows.div_ceil(2).clamp(1, cols);
        let stride = (h / 2).max(1);
        let mut bands: Vec<(usize, usize, bool)> =
            (0..).map(|k| k * stride).take_while(|&c| c + h <= cols).map(|c| (c, c + h, false)).collect();
        if bands.is_empty() {
            bands.push((0, cols, false));
        }
        if let Some((d0, d1)) = cache.sheath {
            let (c0, c1) = ((d0 - start) / 2, (d1 - start).div_ceil(2).min(cols));
            if c1 > c0 {
                bands.push((c0, c1, true));
            }
        }
        if self.record.len() != bands.len() {
            self.record = vec![0.0; bands.len()];
        }
        let window = match (self.last, p.max_step) {
            (Some(prev), Some(step)) => Some((prev, step)),
            _ => None,
        };
        let tau2 = p.inlier_px * p.inlier_px;
        // 3. Peaks and votes.
        let mut report: Vec<BandReport> = bands
            .iter()
            .zip(&self.record)
            .map(|(&(c0, c1, sheath), &rho)| {
                let (shift, peak, ambiguity) = band_peak(&inv, &newest, &cache.spectra, c0, c1, window);
                let prior = if sheath { p.sheath_prior } else { 1.0 };
                let weight = if peak >= p.min_peak {
                    peak * peak * (1.0 - ambiguity).powi(2) * prior / (1.0 + rho / tau2)
                } else {
                    0.0
                };
                BandReport {
                    band: (start + 2 * c0, (start + 2 * c1).min(end)),
                    sheath,
                    shift,
                    peak,
                    ambiguity,
                    weight: if weight.is_finite() { weight } else { 0.0 },
                    inlier: false,
                }
            })
            .collect();
        // 4. Consensus.
        let total: f32 = report.iter().map(|b| b.weight).sum();
        let support = |c: f32| -> f32 {
            report
                .iter()
                .filter(|b| b.weight > 0.0 && circular_diff(b.shift, c, n).abs() <= p.inlier_px)
                .map(|b| b.weight)
                .sum()
        };
        let reference_shift = self.last.unwrap_or(0.0);
        let mut centre: Option<(f32, f32)> = None;
        for b in report.iter().filter(|b| b.weight > 0.0) {
            let sup = support(b.shift);
            centre = match centre {
                None => Some((b.shift, sup)),
                Some((_, s)) if sup > s * (1.0 + 1e-6) => Some((b.shift, sup)),
                Some((c, s))
                    if sup >= s * (1.0 - 1e-6)
                        && circular_diff(b.shift, reference_shift, n).abs()
                            < circular_diff(c, reference_shift, n).abs() =>
                {
                    Some((b.shift, sup))
                }
                keep => keep,
            };
        }
        let estimate = match centre {
            Some((c, _)) if total > 0.0 => {
                let (mut sw, mut sws, mut swp, mut swa) = (0f32, 0f32, 0f32, 0f32);
                for b in report.iter_mut().filter(|b| b.weight > 0.0) {
                    let d = circular_diff(b.shift, c, n);
                    if d.abs() <= p.inlier_px {
                        b.inlier = true;
                        sw += b.weight;
                        sws += b.weight * d;
                        swp += b.weight * b.peak;
                        swa += b.weight * b.ambiguity;
                    }
                }
                let rotation = circular_diff(c + sws / sw, 0.0, n);
                let (lo, hi) = anchor_band(&report, rotation, n);
                let confidence = ((sw / total) * (swp / sw) * (1.0 - swa / sw)).clamp(0.0, 1.0);
                RotationEstimate { rotation, confidence, band: (lo, hi), depth_offset: self.depth_offset }
            }
            _ => {
                RotationEstimate { rotation: self.last.unwrap_or(0.0), confidence: 0.0, band: (0, 0), depth_offset: 0 }
            }
        };
        // Records: squared distance to the consensus (capped), non-voters count as far off.
        let cap = 16.0 * tau2;
        if estimate.confidence > 0.0 {
            for (rho, b) in self.record.iter_mut().zip(&report) {
                let d2 =
                    if b.weight > 0.0 { circular_diff(b.shift, estimate.rotation, n).powi(2).min(cap) } else { cap };
                *rho = p.memory * *rho + (1.0 - p.memory) * d2;
            }
            self.last = Some(estimate.rotation);
        }
        report.sort_by_key(|b| b.sheath);
        self.report = report;
        Ok(estimate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_offset_finds_a_shifted_profile() {
        let reference: Vec<f32> = (0..200).map(|z| (-((z as f32 - 40.0) / 4.0).powi(2)).exp()).collect();
        let newest: Vec<f32> = (0..200).map(|z| (-((z as f32 - 47.0) / 4.0).powi(2)).exp()).collect();
        assert_eq!(depth_offset(&reference, &newest, 0, 100, 12), 7);
        assert_eq!(depth_offset(&reference, &reference, 0, 100, 12), 0);
        assert_eq!(depth_offset(&[1.0; 50], &[1.0; 50], 0, 50, 5), 0);
    }

    #[test]
    fn bad_parameters_are_refused() {
        for p in [
            ConsensusParams { search_fraction: 0.0, ..Default::default() },
            ConsensusParams { inlier_px: -1.0, ..Default::default() },
            ConsensusParams { memory: 1.0, ..Default::default() },
            ConsensusParams { band_rows: Some(0), ..Default::default() },
            ConsensusParams { max_step: Some(f32::NAN), ..Default::default() },
        ] {
            assert!(matches!(ConsensusRotation::new(p), Err(Error::InvalidParameter { .. })), "{p:?}");
        }
    }
}
