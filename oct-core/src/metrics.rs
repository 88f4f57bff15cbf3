//! Evaluation metrics: warp error, stack standard deviation `sigma_n` (eq. 2.12), en-face
//! drift, and overlap / boundary metrics for surfaces.

use ndarray::{ArrayView2, ArrayView3, Axis};

use crate::warp::circular_diff;
use crate::{Error, Result, Surface, WarpVector};

/// Mean squared error between an estimated and a true warp, in px^2, with differences taken
/// on the circle (so 831 vs 0 on 832 A-lines is an error of 1, not 831).
///
/// ```
/// use oct_core::{metrics::warp_mse, WarpVector};
/// let t = WarpVector::zeros(8)?;
/// // 7 is -1 on a circle of 8 A-lines: errors (1, 1, 0, ...) give 2 / 8.
/// let e = WarpVector::new(vec![7.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])?;
/// assert_eq!(warp_mse(&e, &t)?, 0.25);
/// # Ok::<(), oct_core::Error>(())
/// ```
pub fn warp_mse(estimate: &WarpVector, truth: &WarpVector) -> Result<f64> {
    if estimate.len() != truth.len() {
        return Err(Error::ShapeMismatch {
            what: "warp lengths",
            expected: vec![truth.len()],
            got: vec![estimate.len()],
        });
    }
    let n = truth.len();
    let s: f64 =
        estimate.as_slice().iter().zip(truth.as_slice()).map(|(&a, &b)| (circular_diff(a, b, n) as f64).powi(2)).sum();
    Ok(s / n as f64)
}

/// `sigma_n` of eq. 2.12 for every window of `n` consecutive frames: the per-pixel standard
/// deviation over the window, averaged over the pixels of depth range `start..end`.
/// Returns one value per window (`n_frames - n + 1` of them); a good stabiliser lowers them.
pub fn stack_std(stream: ArrayView3<'_, f32>, n: usize, start: usize, end: usize) -> Result<Vec<f64>> {
    let (nf, _, depth) = stream.dim();
    if n < 2 || n > nf {
        return Err(Error::param("n", n, format!("window must be in 2..={nf} frames")));
    }
    crate::frame::check_depth_range(start, end, depth)?;
    let band = stream.slice(ndarray::s![.., .., start..end]);
    Ok((0..=nf - n)
        .map(|k| {
            let win = band.slice(ndarray::s![k..k + n, .., ..]);
            let var = win.map_axis(Axis(0), |v| {
                let m = v.iter().map(|&x| x as f64).sum::<f64>() / n as f64;
                v.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / n as f64
            });
            var.iter().map(|v| v.sqrt()).sum::<f64>() / var.len() as f64
        })
        .collect())
}

/// Streaming `sigma_n` (eq. 2.12) for long streams: push frames one by one; keeps the last
/// `n` frames' depth band and running per-pixel sums, so each push costs `O(pixels)` and
/// memory is `n` frames, not the whole stream. [`StackStdStream::mean`] equals the mean of
/// [`stack_std`] over all windows (up to f64 rounding).
#[derive(Debug, Clone)]
pub struct StackStdStream {
    n: usize,
    start: usize,
    end: usize,
    step: usize,
    ring: std::collections::VecDeque<Vec<f32>>,
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
    total: f64,
    windows: usize,
}

impl StackStdStream {
    /// Windows of `n >= 2` frames over depth samples `start..end`, every `step`-th sample
    /// (1 = all; 2 halves the work with little change on speckle).
    pub fn new(n: usize, start: usize, end: usize, step: usize) -> Result<Self> {
        if n < 2 {
            return Err(Error::param("n", n, "window must be at least 2 frames"));
        }
        if start >= end || step == 0 {
            return Err(Error::param(
                "depth band",
                format!("{start}..{end} step {step}"),
                "needs start < end, step >= 1",
            ));
        }
        Ok(Self {
            n,
            start,
            end,
            step,
            ring: Default::default(),
            sum: Vec::new(),
            sum_sq: Vec::new(),
            total: 0.0,
            windows: 0,
        })
    }

    /// Adds the next frame `(n_alines, depth)`.
    pub fn push(&mut self, frame: ArrayView2<'_, f32>) -> Result<()> {
        crate::frame::check_depth_range(self.start, self.end, frame.ncols())?;
        let px: Vec<f32> =
            frame.outer_iter().flat_map(|r| r.slice(ndarray::s![self.start..self.end;self.step]).to_vec()).collect();
        if self.sum.is_empty() {
            self.sum = vec![0.0; px.len()];
            self.sum_sq = vec![0.0; px.len()];
        } else if px.len() != self.sum.len() {
            return Err(Error::ShapeMismatch {
                what: "frame in sigma_n stream",
                expected: vec![self.sum.len()],
                got: vec![px.len()],
            });
        }
        for ((s, q), &v) in self.sum.iter_mut().zip(self.sum_sq.iter_mut()).zip(&px) {
            *s += v as f64;
            *q += (v as f64) * (v as f64);
        }
        self.ring.push_back(px);
        if self.ring.len() > self.n {
            let old = self.ring.pop_front().expect("longer than n");
            for ((s, q), &v) in self.sum.iter_mut().zip(self.sum_sq.iter_mut()).zip(&old) {
                *s -= v as f64;
                *q -= (v as f64) * (v as f64);
            }
        }
        if self.ring.len() == self.n {
            let nf = self.n as f64;
            let std: f64 = self
                .sum
                .iter()
                .zip(&self.sum_sq)
                .map(|(&s, &q)| {
                    let m = s / nf;
                    (q / nf - m * m).max(0.0).sqrt()
                })
                .sum();
            self.total += std / self.sum.len() as f64;
            self.windows += 1;
        }
        Ok(())
    }

    /// Mean `sigma_n` over the windows so far (`None` before `n` frames).
    pub fn mean(&self) -> Option<f64> {
        (self.windows > 0).then(|| self.total / self.windows as f64)
    }
}

/// Mean squared change between consecutive frames of a stream: the mean over
/// `k = 1..n` of the per-pixel mean of `(frame_k - frame_{k-1})^2`; 0 for fewer than two
/// frames.
///
/// A stabilised stream should change less from frame to frame than its input, never more,
/// so `frame_to_frame_change(corrected) > frame_to_frame_change(raw)` flags a correction
/// not to trust (what the `oct-denurd` command line checks). Non-finite frames give a
/// non-finite result; refuse them before.
///
/// ```
/// use ndarray::Array3;
/// let still = Array3::<f32>::ones((4, 8, 8));
/// assert_eq!(oct_core::metrics::frame_to_frame_change(still.view()), 0.0);
/// ```
pub fn frame_to_frame_change(stream: ArrayView3<'_, f32>) -> f64 {
    let mut c = FrameChange::default();
    stream.outer_iter().for_each(|f| c.push(f));
    c.value()
}

/// [`frame_to_frame_change`] of a stream seen one frame at a time: memory is one frame.
#[derive(Debug, Clone, Default)]
pub struct FrameChange {
    last: Option<ndarray::Array2<f32>>,
    sum: f64,
    pairs: usize,
}

impl FrameChange {
    /// Takes the next frame (all frames of one size; an empty frame adds nothing).
    pub fn push(&mut self, frame: ndarray::ArrayView2<'_, f32>) {
        if frame.is_empty() {
            return;
        }
        if let Some(a) = &self.last
            && a.dim() == frame.dim()
        {
            self.sum += a.iter().zip(frame.iter()).map(|(x, y)| f64::from(x - y).powi(2)).sum::<f64>() / a.len() as f64;
            self.pairs += 1;
        }
        match &mut self.last {
            Some(a) if a.dim() == frame.dim() => a.assign(&frame),
            last => *last = Some(frame.to_owned()),
        }
    }

    /// The mean over consecutive pairs so far (0 before two frames).
    pub fn value(&self) -> f64 {
        if self.pairs == 0 { 0.0 } else { self.sum / self.pairs as f64 }
    }
}

/// En-face max-intensity drift: for every frame (column of an `(n_alines, n_frames)` en-face
/// image) the A-line of maximum intensity, and the mean absolute circular change of that
/// A-line between consecutive frames (A-line pixels). A stabilised stream drifts less.
pub fn enface_max_drift(enface: ArrayView2<'_, f32>) -> Result<f64> {
    let (n, nf) = enface.dim();
    if n == 0 || nf < 2 {
        return Err(Error::param("en-face frames", nf, "need at least 2 frames and 1 A-line"));
    }
    let peaks: Vec<f32> = enface
        .axis_iter(Axis(1))
        .map(|col| {
            let (i, _) =
                col.iter().enumerate().fold((0, f32::NEG_INFINITY), |b, (i, &v)| if v > b.1 { (i, v) } else { b });
            i as f32
        })
        .collect();
    Ok(peaks.windows(2).map(|w| circular_diff(w[1], w[0], n).abs() as f64).sum::<f64>() / (nf - 1) as f64)
}

/// En-face shift drift: for each pair of consecutive frames (columns of an
/// `(n_alines, n_frames)` en-face image), the circular shift (sub-pixel, parabolic peak)
/// that best aligns the two mean-removed columns, and the mean of its absolute value in
/// A-line pixels. Less sensitive to flat or noisy profiles than [`enface_max_drift`], whose
/// single argmax can jump across the circle.
pub fn enface_drift(enface: ArrayView2<'_, f32>) -> Result<f64> {
    let (n, nf) = enface.dim();
    if n < 3 || nf < 2 {
        return Err(Error::param("en-face size", format!("{n}x{nf}"), "need at least 3 A-lines and 2 frames"));
    }
    let cols: Vec<Vec<f64>> = enface
        .axis_iter(Axis(1))
        .map(|c| {
            let m = c.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
            c.iter().map(|&v| v as f64 - m).collect()
        })
        .collect();
    let mut total = 0.0;
    for w in cols.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let xc: Vec<f64> = (0..n).map(|s| (0..n).map(|i| a[(i + s) % n] * b[i]).sum()).collect();
        let best = (0..n).max_by(|&i, &j| xc[i].total_cmp(&xc[j])).unwrap_or(0);
        let (l, c, r) = (xc[(best + n - 1) % n], xc[best], xc[(best + 1) % n]);
        let frac = crate::path::parabolic_offset(l as f32, c as f32, r as f32);
        let shift = circular_diff(best as f32 + frac, 0.0, n);
        total += shift.abs() as f64;
    }
    Ok(total / (nf - 1) as f64)
}

/// Overlap counts between two masks of the same shape.
fn overlap(a: ArrayView2<'_, bool>, b: ArrayView2<'_, bool>) -> Result<(usize, usize, usize)> {
    if a.dim() != b.dim() {
        return Err(Error::ShapeMismatch { what: "masks", expected: a.shape().to_vec(), got: b.shape().to_vec() });
    }
    let (mut inter, mut na, mut nb) = (0, 0, 0);
    for (&x, &y) in a.iter().zip(b.iter()) {
        inter += (x && y) as usize;
        na += x as usize;
        nb += y as usize;
    }
    Ok((inter, na, nb))
}

/// Jaccard index |A ∩ B| / |A ∪ B| of two masks (1 for two empty masks).
pub fn jaccard(a: ArrayView2<'_, bool>, b: ArrayView2<'_, bool>) -> Result<f64> {
    let (i, na, nb) = overlap(a, b)?;
    let u = na + nb - i;
    Ok(if u == 0 { 1.0 } else { i as f64 / u as f64 })
}

/// Dice coefficient 2 |A ∩ B| / (|A| + |B|) of two masks (1 for two empty masks).
pub fn dice(a: ArrayView2<'_, bool>, b: ArrayView2<'_, bool>) -> Result<f64> {
    let (i, na, nb) = overlap(a, b)?;
    Ok(if na + nb == 0 { 1.0 } else { 2.0 * i as f64 / (na + nb) as f64 })
}

/// Mean boundary distance (px along depth) between two surfaces of one object: the mean of
/// `|upper_a - upper_b|` and `|lower_a - lower_b|` over A-lines where both are present.
/// `None` when they share no present A-line.
pub fn mean_boundary_distance(a: &Surface, b: &Surface) -> Result<Option<f64>> {
    if a.n_alines() != b.n_alines() {
        return Err(Error::ShapeMismatch {
            what: "surface A-lines",
            expected: vec![a.n_alines()],
            got: vec![b.n_alines()],
        });
    }
    let (mut s, mut k) = (0.0f64, 0usize);
    for i in 0..a.n_alines() {
        if a.is_present(i) && b.is_present(i) {
            s += (a.upper()[i] - b.upper()[i]).abs() as f64 + (a.lower()[i] - b.lower()[i]).abs() as f64;
            k += 2;
        }
    }
    Ok((k > 0).then(|| s / k as f64))
}
