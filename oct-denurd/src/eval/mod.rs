//! Scoring estimated warps against known ones, frame by frame: the warp MSE and the
//! group-rotation error whose drift is the en-face drift (sec. 2.7). For a phantom or a
//! simulation whose true warps are known, push each frame's estimate beside its truth.
//!
//! ```
//! use oct_core::WarpVector;
//! use oct_denurd::eval::WarpScore;
//!
//! let mut score = WarpScore::default();
//! let truth = WarpVector::constant(8, 2.0)?;
//! score.push(&WarpVector::constant(8, 2.5)?, &truth)?;
//! score.push(&WarpVector::constant(8, 1.5)?, &truth)?;
//! let m = score.mse_summary(100);
//! assert!((m.mean - 0.25).abs() < 1e-9);
//! let r = score.rotation_summary(50);
//! assert!((r.mean_abs - 0.5).abs() < 1e-9 && r.first.abs() < 1e-9);
//! # Ok::<(), oct_denurd::Error>(())
//! ```

use oct_core::WarpVector;
use oct_core::metrics::warp_mse;

use crate::Result;

pub mod ablations;
pub mod internal;
pub mod lockstep;
pub mod videos;

/// Per-frame scores of estimated warps against true ones.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WarpScore {
    mse: Vec<f64>,
    rotation: Vec<f64>,
}

/// Mean and spread of a per-frame series, with the means of its first and last frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Mean over all frames.
    pub mean: f64,
    /// Population standard deviation over all frames.
    pub std: f64,
    /// Mean of the first `window` frames.
    pub first: f64,
    /// Mean of the last `window` frames.
    pub last: f64,
}

/// The group-rotation error of a series: its size and its drift.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotationSummary {
    /// Mean |error| over all frames (px).
    pub mean_abs: f64,
    /// Mean (signed) error of the first `window` frames (px).
    pub first: f64,
    /// Mean (signed) error of the last `window` frames (px).
    pub last: f64,
}

/// Mean and population standard deviation (0 and 0 for an empty series).
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
    let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len().max(1) as f64).sqrt();
    (m, s)
}

impl WarpScore {
    /// Scores one frame: the warp MSE ([`warp_mse`], circular per A-line) and the
    /// group-rotation error, the mean over A-lines of the circular difference
    /// `estimate - truth` (px), so a rotation past the seam is no error.
    pub fn push(&mut self, estimate: &WarpVector, truth: &WarpVector) -> Result<()> {
        self.mse.push(warp_mse(estimate, truth)?);
        let n = estimate.len() as f32;
        let e = estimate
            .as_slice()
            .iter()
            .zip(truth.as_slice())
            .map(|(&a, &b)| ((a - b + n / 2.0).rem_euclid(n) - n / 2.0) as f64);
        self.rotation.push(e.sum::<f64>() / n as f64);
        Ok(())
    }

    /// Frames scored.
    pub fn len(&self) -> usize {
        self.mse.len()
    }

    /// No frame scored yet.
    pub fn is_empty(&self) -> bool {
        self.mse.is_empty()
    }

    /// The warp MSE of every frame (px²).
    pub fn mse(&self) -> &[f64] {
        &self.mse
    }

    /// The group-rotation error of every frame (px).
    pub fn rotation_errors(&self) -> &[f64] {
        &self.rotation
    }

    /// The warp MSE's mean, spread, and the means of the first and last `window` frames.
    pub fn mse_summary(&self, window: usize) -> Summary {
        let v = &self.mse;
        let (mean, std) = mean_std(v);
        let first = mean_std(&v[..v.len().min(window)]).0;
        let last = mean_std(&v[v.len().saturating_sub(window)..]).0;
        Summary { mean, std, first, last }
    }

    /// The rotation error's mean size, and its mean over the first and last `window`
    /// frames (their difference is the en-face drift over the video).
    pub fn rotation_summary(&self, window: usize) -> RotationSummary {
        let e = &self.rotation;
        let mean_abs = e.iter().map(|x| x.abs()).sum::<f64>() / e.len().max(1) as f64;
        let k = e.len().min(window);
        RotationSummary { mean_abs, first: mean_std(&e[..k]).0, last: mean_std(&e[e.len() - k..]).0 }
    }
}

/// The circular difference `a - b` on a circle of `n` A-lines, in `[-n/2, n/2)`.
fn circular(a: f64, b: f64, n: f64) -> f64 {
    (a - b + n / 2.0).rem_euclid(n) - n / 2.0
}

/// Warp errors scored after the one rotation of the whole video that fits best: for a
/// stabiliser aligned to frame 0 or to a reference stack, which is right only up to that
/// rotation against the true beam angles (internal pullbacks, sec. 2.6).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AlignedWarpScore {
    sum: f64,
    sum2: f64,
    count: f64,
    /// Mean error of every frame (px).
    rotation: Vec<f64>,
}

impl AlignedWarpScore {
    /// Scores one frame (both warps of the same length; the difference is circular).
    pub fn push(&mut self, estimate: &WarpVector, truth: &WarpVector) -> Result<()> {
        if estimate.len() != truth.len() {
            return Err(crate::Error::InvalidParameter {
                name: "truth",
                value: format!("{} A-lines", truth.len()),
                expected: format!("the estimate's {} A-lines", estimate.len()),
            });
        }
        let n = estimate.len() as f64;
        let (mut s, mut s2) = (0.0, 0.0);
        for (&a, &b) in estimate.as_slice().iter().zip(truth.as_slice()) {
            let d = circular(a as f64, b as f64, n);
            s += d;
            s2 += d * d;
        }
        self.sum += s;
        self.sum2 += s2;
        self.count += n;
        self.rotation.push(s / n);
        Ok(())
    }

    /// The rotation of the whole video that fits best (px): the mean error.
    pub fn offset(&self) -> f64 {
        self.sum / self.count.max(1.0)
    }

    /// The warp MSE after that rotation (px²).
    pub fn mse(&self) -> f64 {
        self.sum2 / self.count.max(1.0) - self.offset().powi(2)
    }

    /// Mean |rotation error| of the first and of the last `window` frames, after the
    /// offset (px): the drift over the video.
    pub fn drift(&self, window: usize) -> (f64, f64) {
        let k = self.rotation.len().min(window);
        let o = self.offset();
        let m = |v: &[f64]| v.iter().map(|x| (x - o).abs()).sum::<f64>() / v.len().max(1) as f64;
        (m(&self.rotation[..k]), m(&self.rotation[self.rotation.len() - k..]))
    }
}

/// How well estimated group rotations match true ones up to one constant
/// ([`RotationFit::new`]): a reference stack's calibration against the true beam angles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotationFit {
    /// The best constant: the mean circular error (px).
    pub offset: f64,
    /// RMS error after the constant (px).
    pub rms: f64,
    /// RMS error without it (px).
    pub abs_rms: f64,
}

impl RotationFit {
    /// Compares `estimated` with `truth` (px, one per entry) on a circle of `n_alines`.
    /// Refused: different lengths, no entry.
    pub fn new(estimated: &[f64], truth: &[f64], n_alines: usize) -> Result<Self> {
        if estimated.len() != truth.len() || estimated.is_empty() {
            return Err(crate::Error::InvalidParameter {
                name: "estimated",
                value: format!("{} rotations", estimated.len()),
                expected: format!("as many as the truth ({}), at least 1", truth.len()),
            });
        }
        let n = n_alines as f64;
        let d: Vec<f64> = estimated.iter().zip(truth).map(|(&e, &t)| circular(e, t, n)).collect();
        let len = d.len() as f64;
        let offset = d.iter().sum::<f64>() / len;
        let rms = (d.iter().map(|x| (x - offset).powi(2)).sum::<f64>() / len).sqrt();
        let abs_rms = (d.iter().map(|x| x * x).sum::<f64>() / len).sqrt();
        Ok(Self { offset, rms, abs_rms })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A constant rotation costs nothing after the fit, and is the offset; a per-frame
    /// error that changes shows as drift.
    #[test]
    fn aligned_score_removes_one_rotation() {
        let n = 16;
        let truth = WarpVector::zeros(n).unwrap();
        let mut s = AlignedWarpScore::default();
        for k in 0..10 {
            let e = 3.0 + if k >= 5 { 1.0 } else { 0.0 };
            s.push(&WarpVector::constant(n, e).unwrap(), &truth).unwrap();
        }
        assert!((s.offset() - 3.5).abs() < 1e-9);
        assert!((s.mse() - 0.25).abs() < 1e-9, "{}", s.mse());
        let (first, last) = s.drift(5);
        assert!((first - 0.5).abs() < 1e-9 && (last - 0.5).abs() < 1e-9);
        assert!(s.push(&WarpVector::zeros(8).unwrap(), &truth).is_err());
        // Past the seam is no error: 15.5 against 0 on 16 A-lines is -0.5.
        let mut seam = AlignedWarpScore::default();
        seam.push(&WarpVector::constant(n, 15.5).unwrap(), &truth).unwrap();
        assert!((seam.offset() + 0.5).abs() < 1e-9);
    }

    #[test]
    fn rotation_fit_separates_offset_and_scatter() {
        let truth = [0.0, 1.0, 2.0, 3.0];
        let est = [10.0, 11.0, 12.5, 12.5];
        let f = RotationFit::new(&est, &truth, 64).unwrap();
        assert!((f.offset - 10.0).abs() < 1e-12);
        assert!((f.rms - 0.125f64.sqrt()).abs() < 1e-12 && f.abs_rms > 10.0, "{f:?}");
        assert!(RotationFit::new(&est[..2], &truth, 64).is_err());
        assert!(RotationFit::new(&[], &[], 64).is_err());
    }
}
