//! Angular spectra of depth bands and their circular cross-correlation: the FFT machinery
//! shared by [`SheathRotation`](crate::rotation::SheathRotation) and
//! [`ConsensusRotation`](crate::consensus::ConsensusRotation).
//!
//! A frame's search region is turned into one spectrum per pair of depth columns
//! ([`spectra`]); the band-summed, energy-normalised circular cross-correlation of two
//! such sets ([`band_xcorr`]) is what both estimators search for a peak. How they pick the
//! peak differs (a sheath-first band search, a consensus of bands) and stays with them.

use std::sync::Arc;

use ndarray::ArrayView2;
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};

use crate::Result;

/// Identity of a cached reference: its buffer, shape, a checksum of strided samples (so a
/// reused buffer with new contents is not mistaken for it) and the search region.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RefKey {
    ptr: usize,
    dim: (usize, usize),
    checksum: f64,
    region: (usize, usize),
}

impl RefKey {
    /// The key of `reference` searched over depth samples `region`.
    pub(crate) fn new(reference: ArrayView2<'_, f32>, region: (usize, usize)) -> Self {
        Self { ptr: reference.as_ptr() as usize, dim: reference.dim(), checksum: checksum(reference), region }
    }
}

fn checksum(img: ArrayView2<'_, f32>) -> f64 {
    let step = (img.len() / 512).max(1);
    img.iter().step_by(step).enumerate().map(|(k, &v)| v as f64 * (1.0 + (k % 7) as f64)).sum()
}

/// A forward and an inverse FFT plan.
type PlanPair = (Arc<dyn Fft<f32>>, Arc<dyn Fft<f32>>);

/// Forward and inverse FFT plans, kept for the last length asked for.
pub(crate) struct FftPlans {
    planner: FftPlanner<f32>,
    plans: Option<(usize, PlanPair)>,
}

impl FftPlans {
    /// No plans yet.
    pub(crate) fn new() -> Self {
        Self { planner: FftPlanner::new(), plans: None }
    }

    /// The forward and inverse plans of length `n`.
    pub(crate) fn get(&mut self, n: usize) -> PlanPair {
        match &self.plans {
            Some((m, pair)) if *m == n => pair.clone(),
            _ => {
                let pair = (self.planner.plan_fft_forward(n), self.planner.plan_fft_inverse(n));
                self.plans = Some((n, pair.clone()));
                pair
            }
        }
    }
}

/// Replaces A-lines whose mean over the region is an outlier against their neighbours
/// (bright or dark A-line artefacts) by the mean of the nearest regular A-lines on both
/// sides. Outliers: more than 5 robust standard deviations (1.4826 MAD) from the running
/// median of 9 A-lines; if more than a quarter of the A-lines qualify, nothing is changed.
pub(crate) fn clean_outlier_alines(region: ArrayView2<'_, f32>) -> ndarray::Array2<f32> {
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

/// Spectra of depth samples `start..end` of `img` (outlier A-lines replaced first), each
/// column blurred in angle by a Gaussian of `sigma` A-lines.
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

/// The normalised circular cross-correlation of spectrum columns `c0..c1` of `a` and `b`,
/// summed over the band: entry `i` is the correlation at an angular shift of `i` A-lines,
/// in [-1, 1]. `None` when either band has no energy (a constant band).
pub(crate) fn band_xcorr(inv: &Arc<dyn Fft<f32>>, a: &Spectra, b: &Spectra, c0: usize, c1: usize) -> Option<Vec<f32>> {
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
    let norm = (ea * eb).sqrt() * n as f32;
    if norm.is_nan() || norm <= f32::MIN_POSITIVE {
        return None;
    }
    inv.process(&mut acc);
    Some(acc.iter().map(|z| z.re / norm).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;

    fn textured(n: usize, depth: usize, shift: usize) -> Array2<f32> {
        Array2::from_shape_fn((n, depth), |(i, d)| {
            let a = ((i + n - shift) % n) as f32;
            (a * 0.37 + d as f32 * 0.11).sin() + (a * 0.091).cos() * (1.0 + d as f32 * 0.01)
        })
    }

    #[test]
    fn the_band_correlation_peaks_at_the_rotation() {
        let (n, depth) = (128, 16);
        let mut plans = FftPlans::new();
        let (fft, inv) = plans.get(n);
        let a = spectra(&fft, textured(n, depth, 0).view(), 0, depth, 0.0).unwrap();
        for shift in [0usize, 5, 64, 121] {
            let b = spectra(&fft, textured(n, depth, shift).view(), 0, depth, 0.0).unwrap();
            let xc = band_xcorr(&inv, &a, &b, 0, a.spec.len()).unwrap();
            let best = (0..n).max_by(|&i, &j| xc[i].total_cmp(&xc[j])).unwrap();
            assert_eq!(best, shift, "shift {shift}");
            assert!((xc[best] - 1.0).abs() < 1e-3, "a pure rotation correlates fully: {}", xc[best]);
            assert!(xc.iter().all(|v| (-1.0 - 1e-4..=1.0 + 1e-4).contains(v)));
        }
    }

    #[test]
    fn a_constant_band_has_no_correlation() {
        let mut plans = FftPlans::new();
        let (fft, inv) = plans.get(32);
        let flat = spectra(&fft, Array2::from_elem((32, 8), 3.0).view(), 0, 8, 1.0).unwrap();
        let tex = spectra(&fft, textured(32, 8, 0).view(), 0, 8, 1.0).unwrap();
        assert!(band_xcorr(&inv, &flat, &tex, 0, flat.spec.len()).is_none());
        assert!(band_xcorr(&inv, &tex, &tex, 0, tex.spec.len()).is_some());
    }

    #[test]
    fn plans_follow_the_length() {
        let mut plans = FftPlans::new();
        assert_eq!(plans.get(16).0.len(), 16);
        assert_eq!(plans.get(16).1.len(), 16);
        assert_eq!(plans.get(24).0.len(), 24);
    }
}
