//! A-line warping: applying a warp vector, inverting it (correction), group rotation and
//! the dead-reckoning composition `Φ` of eq. 2.1 - 2.2.
//!
//! Convention (`docs/architecture.md`): a warp vector `P` (A-line pixels) says that raw A-line `i` shows
//! the angular position `(i + P[i]) mod n` of the true geometry:
//! `raw[i] = true[(i + P[i]) mod n]`, linearly interpolated between the two nearest A-lines.
//! Correction inverts that mapping.

use ndarray::{Array2, ArrayView2, ArrayViewMut2};

use crate::{Error, Result};

/// A per-A-line angular displacement in A-line pixels (see the module docs for the sign).
///
/// ```
/// use oct_core::WarpVector;
/// let p = WarpVector::new(vec![0.5; 8])?;
/// let q = p.inverse();
/// assert!(q.as_slice().iter().all(|&v| (v + 0.5).abs() < 1e-6));
/// # Ok::<(), oct_core::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct WarpVector {
    values: Vec<f32>,
}

impl WarpVector {
    /// Wraps `values`, rejecting an empty vector and non-finite entries.
    pub fn new(values: Vec<f32>) -> Result<Self> {
        if values.is_empty() {
            return Err(Error::Empty { what: "warp vector", shape: vec![0] });
        }
        if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(Error::NonFinite { what: "warp vector", index: vec![i], value: f64::from(*v) });
        }
        Ok(Self { values })
    }

    /// The identity warp for `n` A-lines. `n` must be positive.
    pub fn zeros(n: usize) -> Result<Self> {
        Self::constant(n, 0.0)
    }

    /// A pure group rotation: every A-line displaced by `r` pixels.
    pub fn constant(n: usize, r: f32) -> Result<Self> {
        Self::new(vec![r; n])
    }

    /// Number of A-lines.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Always false: a warp vector has at least one A-line.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The displacements.
    pub fn as_slice(&self) -> &[f32] {
        &self.values
    }

    /// Unwraps the displacements.
    pub fn into_vec(self) -> Vec<f32> {
        self.values
    }

    /// Mean displacement: the group-rotation part `r` of `P = r 1 + P_a` (sec. 2.3).
    pub fn mean(&self) -> f32 {
        (self.values.iter().map(|&v| v as f64).sum::<f64>() / self.len() as f64) as f32
    }

    /// The displacement at a fractional, circular A-line position (linear interpolation).
    pub fn sample(&self, position: f64) -> f32 {
        let (i0, i1, f) = circular_taps(position, self.len());
        let (a, b) = (self.values[i0], self.values[i1]);
        a + (b - a) * f
    }

    /// The inverse warp `Q`: `true[j] = raw[(j + Q[j]) mod n]`, so applying `Q` to a raw
    /// frame corrects it.
    ///
    /// The mapping `g(i) = i + P(i)` (with `P` linear between A-lines) is inverted exactly,
    /// segment by segment. Where `g` folds back (a warp whose slope is below -1, which real
    /// NURD does not produce), the first increasing branch is used; every A-line is still
    /// covered because `g` winds once around the circle.
    pub fn inverse(&self) -> WarpVector {
        let n = self.len();
        let nf = n as f64;
        let mut out = vec![f32::NAN; n];
        let mut filled = 0usize;
        for i in 0..n {
            let a = i as f64 + self.values[i] as f64;
            let b = (i + 1) as f64 + self.values[(i + 1) % n] as f64;
            if b <= a {
                continue;
            }
            let mut j = a.ceil();
            while j < b {
                let jm = j.rem_euclid(nf) as usize % n;
                if out[jm].is_nan() {
                    let src = i as f64 + (j - a) / (b - a);
                    out[jm] = (src - j) as f32;
                    filled += 1;
                }
                j += 1.0;
            }
            if filled == n {
                break;
            }
        }
        // Only reachable through rounding at a segment end: take the neighbour's value.
        if filled < n {
            for j in 0..n {
                if out[j].is_nan() {
                    out[j] = (1..n).map(|k| out[(j + n - k) % n]).find(|v| !v.is_nan()).unwrap_or(0.0);
                }
            }
        }
        WarpVector { values: out }
    }

    /// Dead reckoning `Φ` (eq. 2.1 - 2.2): the warp of frame `k` relative to the reference,
    /// from the warp `self` = `P_{k-1}` of the previous frame and the relative warp
    /// `relative` = `P̄_k` between raw frames `k-1` and `k`:
    /// `P_k[i] = P̄_k[i] + P_{k-1}((i + P̄_k[i]) mod n)`, with circular sub-pixel indexing.
    ///
    /// Applying `relative` to a frame already warped by `self` equals applying the result.
    pub fn compose(&self, relative: &WarpVector) -> Result<WarpVector> {
        check_len(self.len(), relative.len(), "relative warp")?;
        let values = relative.values.iter().enumerate().map(|(i, &r)| r + self.sample(i as f64 + r as f64)).collect();
        Ok(WarpVector { values })
    }
}

fn check_len(expected: usize, got: usize, what: &'static str) -> Result<()> {
    if expected != got {
        return Err(Error::ShapeMismatch { what, expected: vec![expected], got: vec![got] });
    }
    Ok(())
}

/// The two A-lines around a fractional circular position and the weight of the second.
#[inline]
pub(crate) fn circular_taps(position: f64, n: usize) -> (usize, usize, f32) {
    let p = position.rem_euclid(n as f64);
    let i0f = p.floor();
    let f = (p - i0f) as f32;
    let i0 = (i0f as usize).min(n - 1);
    (i0, (i0 + 1) % n, f)
}

/// Shortest signed circular difference `a - b` on a circle of `n` A-lines, in `[-n/2, n/2)`.
///
/// ```
/// use oct_core::warp::circular_diff;
/// assert_eq!(circular_diff(1.0, 99.0, 100), 2.0);
/// assert_eq!(circular_diff(99.0, 1.0, 100), -2.0);
/// assert_eq!(circular_diff(50.0, 0.0, 100), -50.0);
/// ```
pub fn circular_diff(a: f32, b: f32, n: usize) -> f32 {
    let nf = n as f32;
    (a - b + nf / 2.0).rem_euclid(nf) - nf / 2.0
}

/// The signed smallest difference `a - b` on a circle of `period` (radians with `TAU`,
/// millimetres around a circumference, ...), in `(-period / 2, period / 2]`: the `f64`,
/// any-period form of [`circular_diff`].
///
/// ```
/// use oct_core::warp::signed_circular;
/// use std::f64::consts::{PI, TAU};
/// assert!((signed_circular(0.1, TAU - 0.1, TAU) - 0.2).abs() < 1e-12);
/// assert_eq!(signed_circular(PI, 0.0, TAU), PI);
/// ```
pub fn signed_circular(a: f64, b: f64, period: f64) -> f64 {
    let d = (a - b).rem_euclid(period);
    if d > period / 2.0 { d - period } else { d }
}

/// The smallest absolute difference between `a` and `b` on a circle of `period`, in
/// `[0, period / 2]` (the magnitude of [`signed_circular`]).
pub fn circular_distance(a: f64, b: f64, period: f64) -> f64 {
    let d = (a - b).rem_euclid(period);
    d.min(period - d)
}

#[inline]
fn lerp_row(dst: &mut [f32], a: &[f32], b: &[f32], f: f32) {
    if f == 0.0 {
        dst.copy_from_slice(a);
        return;
    }
    let g = 1.0 - f;
    for ((d, &x), &y) in dst.iter_mut().zip(a).zip(b) {
        *d = g * x + f * y;
    }
}

fn check_frame(src: &ArrayView2<'_, f32>, dst: &ArrayViewMut2<'_, f32>, n: usize) -> Result<()> {
    if src.nrows() != n {
        return Err(Error::ShapeMismatch {
            what: "frame A-lines vs warp length",
            expected: vec![n],
            got: vec![src.nrows()],
        });
    }
    if src.dim() != dst.dim() {
        return Err(Error::ShapeMismatch {
            what: "warp output",
            expected: src.shape().to_vec(),
            got: dst.shape().to_vec(),
        });
    }
    Ok(())
}

/// Writes `raw[i] = src[(i + P[i]) mod n]` into `dst` (same shape as `src`).
///
/// Works on any `(n_alines, depth)` view; rows are interpolated whole, so the inner loop is
/// a vectorised blend of two contiguous A-lines when the views are in standard layout.
pub fn warp_into(src: ArrayView2<'_, f32>, warp: &WarpVector, mut dst: ArrayViewMut2<'_, f32>) -> Result<()> {
    let n = warp.len();
    check_frame(&src, &dst, n)?;
    let src_std = src.as_standard_layout();
    let s = src_std.as_slice().expect("standard layout");
    let w = src.ncols();
    for (i, mut row) in dst.rows_mut().into_iter().enumerate() {
        let (i0, i1, f) = circular_taps(i as f64 + warp.values[i] as f64, n);
        let (a, b) = (&s[i0 * w..(i0 + 1) * w], &s[i1 * w..(i1 + 1) * w]);
        match row.as_slice_mut() {
            Some(d) => lerp_row(d, a, b, f),
            None => row.iter_mut().zip(a.iter().zip(b)).for_each(|(d, (&x, &y))| *d = x + (y - x) * f),
        }
    }
    Ok(())
}

/// Applies a warp: returns `raw` with `raw[i] = src[(i + P[i]) mod n]`.
///
/// ```
/// use ndarray::Array2;
/// use oct_core::{warp, WarpVector};
/// let src = Array2::from_shape_fn((8, 2), |(i, _)| i as f32);
/// let raw = warp::apply(src.view(), &WarpVector::constant(8, 2.0)?)?;
/// assert_eq!(raw[[0, 0]], 2.0);
/// assert_eq!(raw[[7, 1]], 1.0); // circular: A-line 9 is A-line 1
/// # Ok::<(), oct_core::Error>(())
/// ```
pub fn apply(src: ArrayView2<'_, f32>, warp: &WarpVector) -> Result<Array2<f32>> {
    let mut out = Array2::zeros(src.dim());
    warp_into(src, warp, out.view_mut())?;
    Ok(out)
}

/// Corrects a raw frame distorted by `warp`: the inverse mapping of [`apply`].
pub fn correct(raw: ArrayView2<'_, f32>, warp: &WarpVector) -> Result<Array2<f32>> {
    apply(raw, &warp.inverse())
}

/// Group rotation by `r` A-line pixels: `out[i] = src[(i + r) mod n]`.
pub fn rotate(src: ArrayView2<'_, f32>, r: f32) -> Result<Array2<f32>> {
    if !r.is_finite() {
        return Err(Error::NonFinite { what: "rotation", index: vec![], value: f64::from(r) });
    }
    let n = src.nrows();
    if n == 0 {
        return Err(Error::Empty { what: "frame", shape: src.shape().to_vec() });
    }
    apply(src, &WarpVector::constant(n, r)?)
}
