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
