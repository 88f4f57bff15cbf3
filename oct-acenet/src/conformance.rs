//! The conformance suite every [`SurfaceEncoder`] must pass, ours and yours.
//!
//! [`check`] segments generated frames of several sizes (seeded, the same on every
//! platform) and verifies:
//! - **shapes**: one surface per name of [`SurfaceEncoder::objects`], in order, each with one
//!   value per A-line, for any frame size (odd sizes included);
//! - **values**: finite boundaries, presence in `[0, 1]`, and where an object is present
//!   `0 <= upper <= lower <= depth` (within half a pixel);
//! - **no panic**: tiny and thin frames (1 x 1, 3 x 200, 200 x 3) give an error or a
//!   result, never a panic (non-finite pixels cannot reach an encoder: frames come as
//!   checked [`oct_core::FrameView`]s);
//! - **seam continuity**: the frame rotated by a third of a turn gives the same surfaces
//!   rotated, so the seam at A-line 0 is not special (median difference within a tolerance);
//! - **repeatability**: the same frame twice gives the same result;
//! - **batches**: [`SurfaceEncoder::encode_batch`] on a frame and its rotation gives what
//!   [`SurfaceEncoder::encode`] gives on each (within [`BATCH_TOLERANCE`] px).
//!
//! It returns the worst numbers it saw, or the first failure.
//!
//! ```
//! use oct_acenet::conformance::{check, Params};
//! use oct_acenet::{PathSearchEncoder, PathSearchParams};
//! let mut enc = PathSearchEncoder::new(PathSearchParams::default())?;
//! let report = check(&mut enc, &Params::default()).unwrap();
//! assert!(report.frames >= 3);
//! # Ok::<(), oct_acenet::Error>(())
//! ```

use std::panic::{AssertUnwindSafe, catch_unwind};

use ndarray::Array2;
use oct_core::{FrameView, SurfaceSet};

use crate::SurfaceEncoder;
use crate::data::Task;

/// Settings of [`check`].
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// The kind of frames to segment (OCT or IVUS scenes).
    pub task: Task,
    /// Frame sizes `(n_alines, depth)` tried.
    pub sizes: Vec<(usize, usize)>,
    /// Seed of the generated frames.
    pub seed: u64,
    /// Largest allowed median boundary difference between the rotated frame's result and
    /// the rotated result (px).
    pub seam_tolerance: f32,
}

impl Default for Params {
    fn default() -> Self {
        Self { task: Task::Oct, sizes: vec![(256, 192), (97, 71), (160, 256)], seed: 21, seam_tolerance: 2.0 }
    }
}

/// The worst values seen by a passing [`check`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Report {
    /// Frames segmented.
    pub frames: usize,
    /// Largest median boundary difference under rotation (px).
    pub max_seam_error: f32,
}

pub use oct_core::conformance::ConformanceFailure;

/// Largest allowed difference (px, or presence) between a batched and a single-frame
/// result: batching may reorder floating-point sums, nothing more.
pub const BATCH_TOLERANCE: f32 = 1e-3;

/// Runs `encode_batch`, turning a panic into a failure.
fn encode_batch<E: SurfaceEncoder + ?Sized>(
    e: &mut E,
    frames: &[FrameView<'_>],
) -> Result<crate::Result<Vec<SurfaceSet>>, ConformanceFailure> {
    catch_unwind(AssertUnwindSafe(|| e.encode_batch(frames)))
        .or_else(|_| fail("no panic", format!("the encoder panicked on a batch of {}", frames.len())))
}

/// The largest difference between two results of one frame.
fn max_difference(a: &SurfaceSet, b: &SurfaceSet) -> f32 {
    let mut m = 0.0f32;
    for (x, y) in a.surfaces().iter().zip(b.surfaces()) {
        for (p, q) in [(x.upper(), y.upper()), (x.lower(), y.lower()), (x.presence(), y.presence())] {
            for (u, v) in p.iter().zip(q) {
                m = m.max((u - v).abs());
            }
        }
    }
    m
}

fn fail<T>(check: &'static str, detail: String) -> Result<T, ConformanceFailure> {
    ConformanceFailure::err(check, detail)
}

/// Runs `encode`, turning a panic into a failure.
fn encode<E: SurfaceEncoder + ?Sized>(
    e: &mut E,
    frame: FrameView<'_>,
    what: &str,
) -> Result<crate::Result<SurfaceSet>, ConformanceFailure> {
    catch_unwind(AssertUnwindSafe(|| e.encode(frame)))
        .or_else(|_| fail("no panic", format!("the encoder panicked on {what} {:?}", frame.dim())))
}

/// A test frame as the trait takes it.
fn fv(a: &Array2<f32>) -> Result<FrameView<'_>, ConformanceFailure> {
    FrameView::new(a.view()).or_else(|e| fail("frames", format!("the test frame is not a valid frame: {e}")))
}

fn check_set(set: &SurfaceSet, names: &[String], n: usize, depth: usize) -> Result<(), ConformanceFailure> {
    let got: Vec<&str> = set.surfaces().iter().map(|s| s.name()).collect();
    if got != names.iter().map(String::as_str).collect::<Vec<_>>() {
        return fail("objects", format!("surfaces {got:?}, objects() says {names:?}"));
    }
    for s in set.surfaces() {
        if s.n_alines() != n {
            return fail("shape", format!("{}: {} A-lines for a frame of {n}", s.name(), s.n_alines()));
        }
        for i in 0..n {
            let (u, l, p) = (s.upper()[i], s.lower()[i], s.presence()[i]);
            if !(u.is_finite() && l.is_finite() && p.is_finite()) {
                return fail("values", format!("{} at A-line {i}: non-finite ({u}, {l}, {p})", s.name()));
            }
            if !(0.0..=1.0).contains(&p) {
                return fail("presence", format!("{} at A-line {i}: presence {p} outside [0, 1]", s.name()));
            }
            if p >= 0.5 && !(u >= -0.5 && u <= l + 0.5 && l <= depth as f32 + 0.5) {
                return fail(
                    "boundaries",
                    format!("{} at A-line {i}: upper {u}, lower {l} not in 0 <= upper <= lower <= {depth}", s.name()),
                );
            }
        }
    }
    Ok(())
}

fn median(mut v: Vec<f32>) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

/// Runs the suite on `e`.
pub fn check<E: SurfaceEncoder + ?Sized>(e: &mut E, o: &Params) -> Result<Report, ConformanceFailure> {
    let names = e.objects();
    let mut report = Report::default();
    for (k, &(n, depth)) in o.sizes.iter().enumerate() {
        let frame = o
            .task
            .generate(n, depth, o.seed + k as u64)
            .or_else(|err| fail("frames", format!("the test frame could not be made: {err}")))?
            .image;
        let set = encode(e, fv(&frame)?, "a generated frame")?
            .or_else(|err| fail("encode", format!("{n} x {depth}: {err}")))?;
        check_set(&set, &names, n, depth)?;
        report.frames += 1;
        let again = encode(e, fv(&frame)?, "the same frame")?.or_else(|err| fail("encode", err.to_string()))?;
        if again.surfaces() != set.surfaces() {
            return fail("repeatable", format!("{n} x {depth}: the same frame gave a different result"));
        }
        // Rotate by a third of a turn: rotated[i] = frame[(i + r) % n].
        let r = n / 3;
        let mut rotated = Array2::<f32>::zeros((n, depth));
        for i in 0..n {
            rotated.row_mut(i).assign(&frame.row((i + r) % n));
        }
        let rset = encode(e, fv(&rotated)?, "a rotated frame")?.or_else(|err| fail("encode", err.to_string()))?;
        check_set(&rset, &names, n, depth)?;
        report.frames += 1;
        for (a, b) in set.surfaces().iter().zip(rset.surfaces()) {
            let diffs: Vec<f32> = (0..n)
                .filter(|&i| a.presence()[(i + r) % n] >= 0.5 && b.presence()[i] >= 0.5)
                .map(|i| (a.upper()[(i + r) % n] - b.upper()[i]).abs())
                .collect();
            let m = median(diffs);
            if m > o.seam_tolerance {
                return fail(
                    "seam continuity",
                    format!(
                        "{n} x {depth}, {}: the rotated frame's upper boundary differs by a median {m} px (tolerance {})",
                        a.name(),
                        o.seam_tolerance
                    ),
                );
            }
            report.max_seam_error = report.max_seam_error.max(m);
        }
        // Batches agree with single frames.
        let batch = encode_batch(e, &[fv(&frame)?, fv(&rotated)?])?
            .or_else(|err| fail("encode_batch", format!("{n} x {depth}: {err}")))?;
        if batch.len() != 2 {
            return fail("encode_batch", format!("{n} x {depth}: {} results for a batch of 2", batch.len()));
        }
        for (got, single) in batch.iter().zip([&set, &rset]) {
            check_set(got, &names, n, depth)?;
            let d = max_difference(got, single);
            if d > BATCH_TOLERANCE {
                return fail(
                    "encode_batch",
                    format!(
                        "{n} x {depth}: a batched frame differs from the same frame alone by {d} (tolerance {BATCH_TOLERANCE})"
                    ),
                );
            }
        }
    }
    // Degenerate frames: an error or a result, never a panic.
    for (n, depth) in [(1usize, 1usize), (3, 200), (200, 3), (8, 16)] {
        let f = Array2::<f32>::zeros((n, depth));
        let _ = encode(e, fv(&f)?, "a degenerate frame")?;
    }
    Ok(report)
}
