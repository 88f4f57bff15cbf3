//! Conformance suites for [`Correlator`], [`WarpEstimator`] and [`RotationEstimator`]:
//! what every implementation, ours and yours, must do.
//!
//! Each `check` builds its inputs from a seeded synthetic OCT scene (the same on every
//! platform), runs the implementation and returns a report of the worst numbers it saw, or
//! the first failed check with what it saw.
//!
//! - [`correlator::check`]: the matrix shape, values in `[-1, 1]`, agreement with
//!   [`ReferenceCorrelator`] (eq. 2.3), shift equivariance (a frame rotated by `s` A-lines
//!   peaks at column `w/2 + s` in every row), circular equivariance along the rows, zero for
//!   zero-variance patches, a typed error for frames of different shapes.
//! - [`warp::check`]: known warps recovered from real correlation matrices, no warp for
//!   identical frames, continuity across the seam, finite quality in `[-1, 1]`, the length
//!   of the result.
//! - [`rotation::check`]: pure rotations anywhere on the circle (a first call far from
//!   zero, then a walk once around and part way back; within the range the estimator
//!   claims), finite confidence in `[-1, 1]`, a band inside the frame.
//!
//! ```
//! use oct_denurd::conformance::{correlator, rotation, warp};
//! use oct_denurd::{CorrelationParams, FastCorrelator, GraphSearch, SheathRotation};
//! correlator::check(&mut FastCorrelator::new(CorrelationParams::default())?, &Default::default())?;
//! warp::check(&mut GraphSearch::default(), &Default::default())?;
//! rotation::check(&mut SheathRotation::default(), &Default::default())?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use ndarray::Array2;
use oct_core::FrameView;
use oct_core::synth::OctScene;
use oct_core::warp as core_warp;

use crate::{CorrelationMatrix, Correlator, ReferenceCorrelator, RotationEstimator, WarpEstimator};

pub use oct_core::conformance::ConformanceFailure;

fn fail<T>(check: &'static str, detail: String) -> Result<T, ConformanceFailure> {
    ConformanceFailure::err(check, detail)
}

/// A seeded synthetic frame `(n_alines, depth)` with a sheath and layers.
fn scene(n_alines: usize, depth: usize, seed: u64) -> Result<Array2<f32>, ConformanceFailure> {
    OctScene::builder(n_alines, depth)
        .seed(seed)
        .build()
        .and_then(|s| s.render())
        .map(|s| s.image)
        .or_else(|e| fail("scene", format!("the test scene could not be made: {e}")))
}

/// A test frame as the traits take it.
fn fv(a: &Array2<f32>) -> Result<FrameView<'_>, ConformanceFailure> {
    FrameView::new(a.view()).or_else(|e| fail("scene", format!("the test frame is not a valid frame: {e}")))
}

/// Circular distance between two shifts on a circle of `n` A-lines.
fn circular(a: f32, b: f32, n: usize) -> f32 {
    oct_core::warp::circular_diff(a, b, n).abs()
}

/// The [`Correlator`] suite.
pub mod correlator {
    use super::*;

    /// Settings of [`check`].
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct Params {
        /// A-lines of the test frames (more than the correlator's window).
        pub n_alines: usize,
        /// Depth of the test frames.
        pub depth: usize,
        /// Seed of the test scene.
        pub seed: u64,
        /// Largest allowed difference from [`ReferenceCorrelator`].
        pub tolerance: f32,
    }

    impl Default for Params {
        fn default() -> Self {
            Self { n_alines: 160, depth: 96, seed: 11, tolerance: 1e-4 }
        }
    }

    /// What a passing [`check`] saw.
    #[derive(Debug, Clone, Copy, PartialEq, Default)]
    pub struct Report {
        /// Largest difference from [`ReferenceCorrelator`].
        pub max_reference_error: f32,
        /// Shifts tested for equivariance.
        pub shifts: usize,
    }

    /// Runs the suite on `c`.
    pub fn check<C: Correlator + ?Sized>(c: &mut C, o: &Params) -> Result<Report, ConformanceFailure> {
        let p = c.params();
        if p.window >= o.n_alines {
            return fail("options", format!("window {} needs more than {} A-lines", p.window, o.n_alines));
        }
        let a = scene(o.n_alines, o.depth, o.seed)?;
        let b = scene(o.n_alines, o.depth, o.seed + 1)?;
        let mut reference = ReferenceCorrelator::new(p).or_else(|e| fail("params", e.to_string()))?;
        let got = c.correlate(fv(&a)?, fv(&b)?).or_else(|e| fail("correlate", e.to_string()))?;
        if got.values.dim() != (o.n_alines, p.window) {
            return fail("shape", format!("{:?}, expected ({}, {})", got.values.dim(), o.n_alines, p.window));
        }
        let limit = 1.0 + CorrelationMatrix::TOLERANCE;
        if let Some(v) = got.values.iter().find(|v| !(v.is_finite() && (-limit..=limit).contains(*v))) {
            return fail("range", format!("value {v} outside [-1, 1]"));
        }
        let want = reference.correlate(fv(&a)?, fv(&b)?).or_else(|e| fail("reference", e.to_string()))?;
        let mut worst = 0.0f32;
        for (x, y) in got.values.iter().zip(want.values.iter()) {
            worst = worst.max((x - y).abs());
        }
        if worst > o.tolerance {
            return fail("reference", format!("differs from eq. 2.3 by up to {worst} (tolerance {})", o.tolerance));
        }
        // Shift equivariance: newest[i] = previous[i + s] peaks at column w/2 + s.
        let half = (p.window / 2) as i64;
        let shifts: Vec<i64> = [-half, -half / 2, -1, 0, 1, half / 3, p.window as i64 - half - 1]
            .into_iter()
            .filter(|s| (-half..p.window as i64 - half).contains(s))
            .collect();
        for &s in &shifts {
            let newest = core_warp::rotate(a.view(), s as f32).or_else(|e| fail("rotate", e.to_string()))?;
            let m = c.correlate(fv(&newest)?, fv(&a)?).or_else(|e| fail("correlate", e.to_string()))?;
            for (i, row) in m.values.outer_iter().enumerate() {
                let (j, _) = row.iter().enumerate().fold((0, f32::MIN), |b, (j, &v)| if v > b.1 { (j, v) } else { b });
                if j as i64 != half + s {
                    return fail(
                        "shift equivariance",
                        format!("shift {s}: row {i} peaks at column {j}, expected {}", half + s),
                    );
                }
            }
        }
        // Rotating both frames rotates the rows.
        let r = (o.n_alines / 3) as f32;
        let (ra, rb) = match (core_warp::rotate(a.view(), r), core_warp::rotate(b.view(), r)) {
            (Ok(x), Ok(y)) => (x, y),
            _ => return fail("rotate", "rotation of the test frames failed".into()),
        };
        let rotated = c.correlate(fv(&ra)?, fv(&rb)?).or_else(|e| fail("correlate", e.to_string()))?;
        let n = o.n_alines;
        for i in 0..n {
            let src = (i + r as usize) % n;
            for j in 0..p.window {
                let d = (rotated.values[[i, j]] - got.values[[src, j]]).abs();
                if d > o.tolerance.max(1e-5) {
                    return fail("circular rows", format!("row {i} of the rotated pair differs from row {src} by {d}"));
                }
            }
        }
        // Zero-variance patches correlate to 0.
        let flat = Array2::<f32>::from_elem((o.n_alines, o.depth), 0.5);
        let m = c.correlate(fv(&flat)?, fv(&a)?).or_else(|e| fail("zero variance", e.to_string()))?;
        if let Some(v) = m.values.iter().find(|v| **v != 0.0) {
            return fail("zero variance", format!("a constant frame correlated to {v}, expected 0"));
        }
        // Frames of different shapes are refused.
        let small = Array2::<f32>::zeros((o.n_alines, o.depth - 1));
        if c.correlate(fv(&small)?, fv(&a)?).is_ok() {
            return fail("shape mismatch", "frames of different shapes were accepted".into());
        }
        // The stream form (prepare, refill, correlate_into, as a stabiliser calls it) gives
        // the matrices of `correlate`, including after a preparation is refilled.
        let (fa, fb, fra) = (fv(&a)?, fv(&b)?, fv(&ra)?);
        let stream = |c: &mut C| -> crate::Result<(CorrelationMatrix, CorrelationMatrix)> {
            let mut pa = c.prepare(fa)?;
            let pb = c.prepare(fb)?;
            let mut out = CorrelationMatrix::empty(p);
            c.correlate_into(&pa, &pb, &mut out)?;
            let first = out.clone();
            c.refill(&mut pa, fra)?;
            c.correlate_into(&pa, &pb, &mut out)?;
            Ok((first, out))
        };
        let (first, refilled) = stream(c).or_else(|e| fail("stream form", e.to_string()))?;
        let direct = c.correlate(fv(&ra)?, fv(&b)?).or_else(|e| fail("correlate", e.to_string()))?;
        for (name, got_s, want_s) in [("prepared", &first, &got), ("refilled", &refilled, &direct)] {
            if got_s.values.dim() != want_s.values.dim() {
                return fail(
                    "stream form",
                    format!("{name}: shape {:?} vs {:?}", got_s.values.dim(), want_s.values.dim()),
                );
            }
            // NaN-aware: a NaN anywhere is a difference, never "no difference".
            let d = got_s
                .values
                .iter()
                .zip(want_s.values.iter())
                .map(|(x, y)| if x == y { 0.0 } else { (x - y).abs() })
                .fold(0.0f32, |m, d| if d.is_nan() || m.is_nan() { f32::NAN } else { m.max(d) });
            if d.is_nan() || d > 1e-6 {
                return fail("stream form", format!("{name}: correlate_into differs from correlate by {d}"));
            }
        }
        Ok(Report { max_reference_error: worst, shifts: shifts.len() })
    }
}

/// The [`WarpEstimator`] suite.
pub mod warp {
    use super::*;
    use crate::{CorrelationParams, FastCorrelator};
    use oct_core::WarpVector;

    /// Settings of [`check`].
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct Params {
        /// A-lines of the test frames.
        pub n_alines: usize,
        /// Depth of the test frames.
        pub depth: usize,
        /// Seed of the test scene.
        pub seed: u64,
        /// Correlation window the estimator expects.
        pub window: usize,
        /// Largest allowed mean absolute error on a known warp (A-lines).
        pub mean_tolerance: f32,
        /// Largest allowed `|P|` on identical frames (A-lines; sub-pixel estimators jitter).
        pub identity_tolerance: f32,
    }

    impl Default for Params {
        fn default() -> Self {
            Self { n_alines: 256, depth: 128, seed: 5, window: 64, mean_tolerance: 0.75, identity_tolerance: 1.0 }
        }
    }

    /// What a passing [`check`] saw.
    #[derive(Debug, Clone, Copy, PartialEq, Default)]
    pub struct Report {
        /// Worst mean absolute error over the known warps (A-lines).
        pub worst_mean_error: f32,
        /// Largest `|P|` on identical frames.
        pub identity_error: f32,
        /// Largest seam jump beyond the truth's (A-lines).
        pub seam_error: f32,
    }

    /// A smooth known warp of amplitude `amp` with `k` periods and a phase.
    fn known(n: usize, amp: f32, k: f32, phase: f32) -> Result<WarpVector, ConformanceFailure> {
        let v = (0..n).map(|i| amp * (std::f32::consts::TAU * k * i as f32 / n as f32 + phase).sin()).collect();
        WarpVector::new(v).or_else(|e| fail("warp", e.to_string()))
    }

    /// Runs the suite on `w`.
    pub fn check<W: WarpEstimator + ?Sized>(w: &mut W, o: &Params) -> Result<Report, ConformanceFailure> {
        let image = scene(o.n_alines, o.depth, o.seed)?;
        let corr = FastCorrelator::new(CorrelationParams { window: o.window, patch: 3, normalize_rows: true })
            .or_else(|e| fail("options", e.to_string()))?;
        let mut report = Report::default();
        let amp_max = (o.window / 4) as f32;
        let cases = [(amp_max / 2.0, 1.0, 0.3), (amp_max, 2.0, 1.7), (3.0, 3.0, 0.0)];
        for (amp, k, phase) in cases {
            let truth = known(o.n_alines, amp, k, phase)?;
            let newest = core_warp::apply(image.view(), &truth).or_else(|e| fail("warp", e.to_string()))?;
            let m = corr.correlate_frames(fv(&newest)?, fv(&image)?).or_else(|e| fail("correlate", e.to_string()))?;
            let est = w.estimate(&m).or_else(|e| fail("estimate", e.to_string()))?;
            if est.warp.len() != o.n_alines {
                return fail("length", format!("{} values for {} A-lines", est.warp.len(), o.n_alines));
            }
            if !(est.quality.is_finite() && (-1.0..=1.0).contains(&est.quality)) {
                return fail("quality", format!("quality {} outside [-1, 1]", est.quality));
            }
            let (e, t) = (est.warp.as_slice(), truth.as_slice());
            let mean = e.iter().zip(t).map(|(a, b)| (a - b).abs()).sum::<f32>() / o.n_alines as f32;
            if !mean.is_finite() || mean > o.mean_tolerance {
                return fail(
                    "known warp",
                    format!("amplitude {amp}, {k} periods: mean error {mean} px (tolerance {})", o.mean_tolerance),
                );
            }
            report.worst_mean_error = report.worst_mean_error.max(mean);
            let n = o.n_alines - 1;
            let seam = ((e[0] - e[n]) - (t[0] - t[n])).abs();
            if seam > 1.5 {
                return fail("seam", format!("the jump across the seam is off the truth's by {seam} px"));
            }
            report.seam_error = report.seam_error.max(seam);
        }
        let m = corr.correlate_frames(fv(&image)?, fv(&image)?).or_else(|e| fail("correlate", e.to_string()))?;
        let est = w.estimate(&m).or_else(|e| fail("estimate", e.to_string()))?;
        let worst = est.warp.as_slice().iter().fold(0.0f32, |a, v| a.max(v.abs()));
        if worst > o.identity_tolerance {
            return fail(
                "identity",
                format!("identical frames gave a warp of up to {worst} px (tolerance {})", o.identity_tolerance),
            );
        }
        report.identity_error = worst;
        Ok(report)
    }
}

/// The [`RotationEstimator`] suite.
pub mod rotation {
    use super::*;
    use crate::RotationInput;

    /// Settings of [`check`].
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct Params {
        /// A-lines of the test frames.
        pub n_alines: usize,
        /// Depth of the test frames.
        pub depth: usize,
        /// Seed of the test scene.
        pub seed: u64,
        /// Largest rotation the estimator claims to measure (A-lines); `None`: the whole
        /// circle (half the A-lines either way).
        pub max_rotation: Option<f32>,
        /// Largest allowed error (A-lines, circular).
        pub tolerance: f32,
        /// Rotation change between consecutive calls of the walk (A-lines).
        pub step: f32,
    }

    impl Default for Params {
        fn default() -> Self {
            Self { n_alines: 256, depth: 128, seed: 9, max_rotation: None, tolerance: 1.0, step: 8.0 }
        }
    }

    /// What a passing [`check`] saw.
    #[derive(Debug, Clone, Copy, PartialEq, Default)]
    pub struct Report {
        /// Rotations tested.
        pub rotations: usize,
        /// Largest circular error (A-lines).
        pub max_error: f32,
    }

    /// Runs the suite on `r`: a first call at a large rotation (estimators search the
    /// whole circle on their first call), then a walk once around the circle and part way
    /// back in steps of `step` A-lines (estimators may track from call to call), every
    /// estimate within the tolerance of the truth.
    pub fn check<R: RotationEstimator + ?Sized>(r: &mut R, o: &Params) -> Result<Report, ConformanceFailure> {
        let n = o.n_alines;
        let reference = scene(n, o.depth, o.seed)?;
        let limit = o.max_rotation.map_or(f32::INFINITY, |m| m.abs());
        let start = (0.37 * n as f32).round().min(limit.floor());
        let mut path = vec![start];
        let mut s = start;
        let mut walked = 0.0;
        while walked < n as f32 {
            s += o.step;
            walked += o.step;
            path.push(s);
        }
        for _ in 0..(n as f32 / (3.0 * o.step)).ceil() as usize {
            s -= o.step;
            path.push(s);
        }
        let mut report = Report::default();
        for &truth in &path {
            // Keep the claimed range: fold the rotation into it where one is given.
            let truth = if limit.is_finite() {
                let wrapped = oct_core::warp::circular_diff(truth, 0.0, n);
                wrapped.clamp(-limit, limit)
            } else {
                truth
            };
            let newest = core_warp::rotate(reference.view(), truth).or_else(|e| fail("rotate", e.to_string()))?;
            let input = RotationInput { newest: fv(&newest)?, previous_corrected: None, reference: fv(&reference)? };
            let est = r.estimate(&input).or_else(|e| fail("estimate", e.to_string()))?;
            if !(est.confidence.is_finite() && (-1.0 - 1e-4..=1.0 + 1e-4).contains(&est.confidence)) {
                return fail("confidence", format!("confidence {} outside [-1, 1]", est.confidence));
            }
            if est.band.0 > est.band.1 || est.band.1 > o.depth {
                return fail("band", format!("band {}..{} outside the depth 0..{}", est.band.0, est.band.1, o.depth));
            }
            let err = if est.rotation.is_finite() { circular(est.rotation, truth, n) } else { f32::INFINITY };
            if err > o.tolerance {
                return fail(
                    "pure rotation",
                    format!(
                        "call {}: rotation {truth} A-lines estimated as {} (error {err}, tolerance {})",
                        report.rotations, est.rotation, o.tolerance
                    ),
                );
            }
            report.max_error = report.max_error.max(err);
            report.rotations += 1;
        }
        // A frame of another shape is refused, as `RotationInput::dim` does.
        let other = scene(n / 2, o.depth, o.seed)?;
        let mismatched = [
            ("reference", RotationInput { newest: fv(&reference)?, previous_corrected: None, reference: fv(&other)? }),
            (
                "previous corrected frame",
                RotationInput {
                    newest: fv(&reference)?,
                    previous_corrected: Some(fv(&other)?),
                    reference: fv(&reference)?,
                },
            ),
        ];
        for (what, input) in mismatched {
            if r.estimate(&input).is_ok() {
                return fail("shape mismatch", format!("a {what} of another shape was accepted"));
            }
        }
        Ok(report)
    }
}
