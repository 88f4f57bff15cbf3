//! Correlation matrices between consecutive frames (sec. 2.4.1, eq. 2.3).
//!
//! `M[i][j]` is the Pearson correlation of the `h`-A-line patch of the newest frame centred
//! at A-line `i` with the patch of the previous frame centred at `i - w/2 + j` (circular).
//! A patch centred at `i` spans A-lines `i - h/2 .. i - h/2 + h` (integer division), the
//! full depth. A zero-variance patch correlates to 0, never NaN.
//!
//! With `raw_k[i] = raw_{k-1}[i + P̄[i]]`, the best match of row `i` is at column
//! `j = w/2 + P̄[i]`: see [`CorrelationMatrix::shift_of_column`].

use ndarray::{Array2, ArrayView2};
use oct_core::FrameView;
use oct_core::params::{Check, Checked};
use rayon::prelude::*;

use crate::simd::{centre_row, gram_band};
use crate::traits::{Correlator, Prepared};
use crate::{Error, Result};

/// Window `w` (number of shifts) and patch height `h` (A-lines).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CorrelationParams {
    /// Number of shifts `w`; shifts `-w/2 .. w - w/2` are tested. Default 64.
    pub window: usize,
    /// Patch height `h` in A-lines. Default 3.
    pub patch: usize,
    /// Standardise every A-line (zero mean, unit variance) before eq. 2.3. An A-line
    /// brightened or scaled as a whole (bright A-line artefacts, source power drift) then
    /// looks like its neighbours instead of dominating the patch variance and producing a
    /// false peak. Default false (eq. 2.3 as printed); the [`crate::Stabilizer`] turns it on.
    pub normalize_rows: bool,
}

impl Default for CorrelationParams {
    fn default() -> Self {
        Self { window: 64, patch: 3, normalize_rows: false }
    }
}

impl CorrelationParams {
    /// Checks the values that do not depend on the frames: a window and a patch of at
    /// least 1 (the workspace's parameter pattern, `oct_core::params`).
    ///
    /// ```
    /// use oct_denurd::CorrelationParams;
    /// assert!(CorrelationParams::default().check().is_ok());
    /// assert!(CorrelationParams { patch: 0, ..Default::default() }.check().is_err());
    /// ```
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }

    /// Checks the parameters against frames of `n_alines` A-lines: the window below the
    /// A-lines and the patch at most the A-lines (what depends on the input's size is
    /// checked per call; the rest once, by [`CorrelationParams::check`]).
    pub fn check_frames(&self, n_alines: usize) -> Result<()> {
        self.check_values()?;
        if self.window >= n_alines {
            return Err(Error::param(
                "window",
                self.window,
                format!("must be in 1..{n_alines} (below the number of A-lines)"),
            ));
        }
        if self.patch > n_alines {
            return Err(Error::param("patch", self.patch, format!("must be in 1..={n_alines}")));
        }
        Ok(())
    }
}

impl Check for CorrelationParams {
    type Error = Error;

    fn check_values(&self) -> Result<()> {
        if self.window == 0 {
            return Err(Error::param("window", self.window, "must be at least 1"));
        }
        if self.patch == 0 {
            return Err(Error::param("patch", self.patch, "must be at least 1"));
        }
        Ok(())
    }
}

/// A correlation matrix `(n_alines, w)` with the parameters that made it: Pearson
/// coefficients, finite and within `[-1, 1]` (up to [`CorrelationMatrix::TOLERANCE`]),
/// `w` columns. The check is made once, where the matrix is made
/// ([`CorrelationMatrix::new`]; the crate's correlators hold it by construction), so a
/// [`crate::WarpEstimator`] reads it without scanning for NaN.
#[derive(Debug, Clone, PartialEq)]
pub struct CorrelationMatrix {
    pub(crate) values: Array2<f32>,
    pub(crate) params: CorrelationParams,
}

impl CorrelationMatrix {
    /// How far outside `[-1, 1]` a coefficient may lie (rounding of another correlator).
    pub const TOLERANCE: f32 = 1e-4;

    /// The matrix of `values` `(n_alines, params.window)` made with `params`.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] when the columns are not `params.window`;
    /// [`Error::NonFinite`] for a NaN or infinite coefficient, and
    /// [`Error::Core`] (`OutOfRange`) for one outside `[-1, 1]` by more than
    /// [`CorrelationMatrix::TOLERANCE`], each with its `(row, column)`.
    ///
    /// ```
    /// use ndarray::Array2;
    /// use oct_denurd::{CorrelationMatrix, CorrelationParams};
    ///
    /// let p = CorrelationParams { window: 8, ..Default::default() };
    /// let m = CorrelationMatrix::new(Array2::zeros((16, 8)), p)?;
    /// assert_eq!(m.values().dim(), (16, 8));
    /// let mut bad = Array2::zeros((16, 8));
    /// bad[[3, 4]] = f32::NAN;
    /// assert!(CorrelationMatrix::new(bad, p).is_err());
    /// # Ok::<(), oct_denurd::Error>(())
    /// ```
    pub fn new(values: Array2<f32>, params: CorrelationParams) -> Result<Self> {
        let (n, w) = values.dim();
        if w != params.window {
            return Err(Error::ShapeMismatch {
                what: "correlation matrix (columns = window)",
                expected: vec![n, params.window],
                got: vec![n, w],
            });
        }
        let limit = 1.0 + Self::TOLERANCE;
        if let Some((flat, &v)) = values.iter().enumerate().find(|(_, v)| !v.is_finite() || v.abs() > limit) {
            let index = vec![flat / w.max(1), flat % w.max(1)];
            if !v.is_finite() {
                return Err(Error::NonFinite { what: "correlation matrix", index, value: f64::from(v) });
            }
            return Err(Error::Core(oct_core::Error::OutOfRange {
                what: "correlation matrix",
                index,
                value: v,
                limit,
            }));
        }
        Ok(Self { values, params })
    }

    /// A matrix of no rows, for [`crate::Correlator::correlate_into`] to fill.
    pub fn empty(params: CorrelationParams) -> Self {
        Self { values: Array2::zeros((0, params.window)), params }
    }

    /// The coefficients `(n_alines, window)`.
    pub fn values(&self) -> &Array2<f32> {
        &self.values
    }

    /// The parameters that made the matrix.
    pub fn params(&self) -> CorrelationParams {
        self.params
    }

    /// The coefficients, to reuse their buffer (a correlator's `correlate_into` takes them
    /// out of its `out` matrix, fills them and makes the matrix again with
    /// [`CorrelationMatrix::new`]).
    pub fn into_values(self) -> Array2<f32> {
        self.values
    }

    /// The relative shift (A-line pixels) that column `j` stands for: `j - w/2`.
    pub fn shift_of_column(&self, j: f32) -> f32 {
        j - (self.params.window / 2) as f32
    }

    /// Number of A-lines (rows).
    pub fn n_alines(&self) -> usize {
        self.values.nrows()
    }

    /// The matrix as an RGB picture `(n_alines, window * stretch, 3)` in the thesis'
    /// figure style: grey `255 (1 - M) / 2` (white where the frames agree), each column
    /// repeated `stretch` times (at least 1), and `path` (a relative warp, one shift per
    /// A-line, as [`crate::WarpEstimator::estimate`] gives it) drawn in red.
    ///
    /// A path of another length than the matrix's A-lines is refused.
    pub fn picture(&self, path: &oct_core::WarpVector, stretch: usize) -> Result<ndarray::Array3<u8>> {
        let (h, window) = self.values.dim();
        if path.len() != h {
            return Err(Error::ShapeMismatch { what: "path of the picture", expected: vec![h], got: vec![path.len()] });
        }
        let sx = stretch.max(1);
        let mut rgb = ndarray::Array3::<u8>::zeros((h, window * sx, 3));
        for i in 0..h {
            for j in 0..window * sx {
                let v = self.values[[i, j / sx]];
                let g = (255.0 * (1.0 - v).clamp(0.0, 2.0) / 2.0) as u8;
                rgb.slice_mut(ndarray::s![i, j, ..]).fill(g);
            }
            let col = (path.as_slice()[i] + (window / 2) as f32) * sx as f32;
            let c0 = (col.round() as isize).clamp(0, (window * sx - 1) as isize) as usize;
            rgb.slice_mut(ndarray::s![i, c0, ..]).assign(&ndarray::arr1(&[255u8, 0, 0]));
        }
        Ok(rgb)
    }
}

fn check_inputs(newest: &ArrayView2<'_, f32>, previous: &ArrayView2<'_, f32>, p: &CorrelationParams) -> Result<()> {
    if newest.dim() != previous.dim() {
        return Err(Error::ShapeMismatch {
            what: "frames to correlate",
            expected: previous.shape().to_vec(),
            got: newest.shape().to_vec(),
        });
    }
    if newest.is_empty() {
        return Err(Error::ShapeMismatch {
            what: "frames to correlate (empty)",
            expected: vec![],
            got: newest.shape().to_vec(),
        });
    }
    p.check_frames(newest.nrows())
}

/// Each row minus its mean, divided by its standard deviation (flat rows become 0), in f64.
fn standardize_rows(img: ArrayView2<'_, f32>) -> Array2<f32> {
    let mut out = img.to_owned();
    for mut row in out.outer_iter_mut() {
        let n = row.len() as f64;
        let m = row.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = row.iter().map(|&v| (v as f64 - m).powi(2)).sum::<f64>() / n;
        let e = row.iter().map(|&v| (v as f64).powi(2)).sum::<f64>() / n;
        let s = if var > FLAT * e + f64::MIN_POSITIVE { 1.0 / var.sqrt() } else { 0.0 };
        row.mapv_inplace(|v| ((v as f64 - m) * s) as f32);
    }
    out
}

#[inline]
fn wrap(i: isize, n: usize) -> usize {
    i.rem_euclid(n as isize) as usize
}

/// The direct formula of eq. 2.3 in f64: slow and obviously right; the test oracle.
#[derive(Debug, Clone, Copy)]
pub struct ReferenceCorrelator {
    params: Checked<CorrelationParams>,
}

impl ReferenceCorrelator {
    /// The reference correlator with `params` (checked here; the frame-size rules per call).
    pub fn new(params: CorrelationParams) -> Result<Self> {
        Ok(Self { params: params.check()? })
    }
}

impl Default for ReferenceCorrelator {
    fn default() -> Self {
        Self::new(CorrelationParams::default()).expect("the default parameters pass their check")
    }
}

impl Correlator for ReferenceCorrelator {
    fn params(&self) -> CorrelationParams {
        *self.params
    }

    fn correlate(&mut self, newest: FrameView<'_>, previous: FrameView<'_>) -> Result<CorrelationMatrix> {
        let p = *self.params;
        let (newest, previous) = (newest.array(), previous.array());
        check_inputs(&newest, &previous, &p)?;
        let (newest, previous) = if p.normalize_rows {
            (standardize_rows(newest), standardize_rows(previous))
        } else {
            (newest.to_owned(), previous.to_owned())
        };
        let (n, depth) = newest.dim();
        let (w, h) = (p.window as isize, p.patch as isize);
        let count = (p.patch * depth) as f64;
        let mut out = Array2::zeros((n, p.window));
        for i in 0..n {
            for j in 0..p.window {
                let rows =
                    |t: isize| (wrap(i as isize + t - h / 2, n), wrap(i as isize - w / 2 + j as isize + t - h / 2, n));
                // Two passes: means, then centred sums (no cancellation).
                let (mut sa, mut sb) = (0.0f64, 0.0f64);
                for t in 0..h {
                    let (ra, rb) = rows(t);
                    for d in 0..depth {
                        sa += newest[[ra, d]] as f64;
                        sb += previous[[rb, d]] as f64;
                    }
                }
                let (ma, mb) = (sa / count, sb / count);
                let (mut va, mut vb, mut cov, mut ea, mut eb) = (0.0f64, 0.0, 0.0, 0.0, 0.0);
                for t in 0..h {
                    let (ra, rb) = rows(t);
                    for d in 0..depth {
                        let (a, b) = (newest[[ra, d]] as f64, previous[[rb, d]] as f64);
                        va += (a - ma) * (a - ma);
                        vb += (b - mb) * (b - mb);
                        cov += (a - ma) * (b - mb);
                        ea += a * a;
                        eb += b * b;
                    }
                }
                out[[i, j]] = pearson(cov, va, vb, ea, eb);
            }
        }
        Ok(CorrelationMatrix { values: out, params: p })
    }
}

/// A patch is flat (zero variance) when its variance is below this fraction of its energy
/// `sum f^2`: what rounding leaves of an exactly constant patch.
const FLAT: f64 = 1e-10;

#[inline]
fn pearson(cov: f64, va: f64, vb: f64, ea: f64, eb: f64) -> f32 {
    if va <= FLAT * ea + f64::MIN_POSITIVE || vb <= FLAT * eb + f64::MIN_POSITIVE {
        return 0.0;
    }
    (cov / (va * vb).sqrt()).clamp(-1.0, 1.0) as f32
}

/// The production kernel.
///
/// Every patch statistic is a box sum over `h` A-lines of per-A-line quantities: means and
/// centred sums of squares (computed once per frame, see [`PreparedFrame`]) and the dot
/// products `<A_k^r, A_{k-1}^{r + s}>` for the `w` shifts `s` (a band of the Gram matrix,
/// the only `O(n w depth)` part). Rows are centred first, so the dot products carry no
/// large offset; the offset terms are added back exactly in f64. The band is split over
/// A-line blocks with rayon; the dot products run on the widest kernel the CPU has,
/// chosen at run time (AVX-512VL / AVX2 intrinsics, or a portable kernel compiled for
/// AVX-512 / AVX2 / NEON), so a portable build still runs wide vectors.
#[derive(Debug, Clone, Copy)]
pub struct FastCorrelator {
    params: Checked<CorrelationParams>,
}

impl FastCorrelator {
    /// The fast correlator with `params` (checked here; the frame-size rules per call).
    ///
    /// ```
    /// use oct_denurd::{CorrelationParams, FastCorrelator};
    /// let c = FastCorrelator::new(CorrelationParams { window: 32, ..Default::default() })?;
    /// assert!(FastCorrelator::new(CorrelationParams { window: 0, ..Default::default() }).is_err());
    /// # Ok::<(), oct_denurd::Error>(())
    /// ```
    pub fn new(params: CorrelationParams) -> Result<Self> {
        Ok(Self { params: params.check()? })
    }
}

impl Default for FastCorrelator {
    /// The default parameters ([`CorrelationParams::default`]).
    fn default() -> Self {
        Self::new(CorrelationParams::default()).expect("the default parameters pass their check")
    }
}

/// A frame prepared for [`FastCorrelator`]: centred rows (padded stride), row means and
/// centred sums of squares. A stabiliser prepares each frame once and reuses it as the
/// "previous" frame of the next pair.
#[derive(Debug, Clone)]
pub struct PreparedFrame {
    normalized: bool,
    data: Vec<f32>,
    stride: usize,
    n: usize,
    depth: usize,
    mean: Vec<f64>,
    ss: Vec<f64>,
}

impl PreparedFrame {
    /// Centres the rows of `frame` `(n_alines, depth)` (a checked frame: finite pixels).
    pub fn new(frame: FrameView<'_>) -> Result<Self> {
        Self::with_normalization(frame, false)
    }

    /// As [`PreparedFrame::new`], standardising every A-line when `normalize_rows` (see
    /// [`CorrelationParams::normalize_rows`]); [`PreparedFrame::refill`] keeps the choice.
    pub fn with_normalization(frame: FrameView<'_>, normalize_rows: bool) -> Result<Self> {
        Ok(Self::from_array(frame.array(), normalize_rows))
    }

    /// [`PreparedFrame::with_normalization`] of pixels the crate knows are finite.
    pub(crate) fn from_array(frame: ArrayView2<'_, f32>, normalize_rows: bool) -> Self {
        let mut p = Self {
            normalized: normalize_rows,
            data: Vec::new(),
            stride: 0,
            n: 0,
            depth: 0,
            mean: Vec::new(),
            ss: Vec::new(),
        };
        p.refill_array(frame);
        p
    }

    /// Whether the A-lines were standardised.
    pub fn is_normalized(&self) -> bool {
        self.normalized
    }

    /// Prepares `frame` in place, reusing this buffer (no allocation when the shape is
    /// unchanged). On error the contents are unspecified but the buffer stays usable.
    pub fn refill(&mut self, frame: FrameView<'_>) -> Result<()> {
        self.refill_array(frame.array());
        Ok(())
    }

    fn refill_array(&mut self, frame: ArrayView2<'_, f32>) {
        let (n, depth) = frame.dim();
        // Pad rows to a multiple of 16 floats, and away from multiples of 4 KiB (cache aliasing).
        let mut stride = depth.div_ceil(16) * 16;
        if (stride * 4) % 4096 == 0 {
            stride += 16;
        }
        let mut data = std::mem::take(&mut self.data);
        let mut mean = std::mem::take(&mut self.mean);
        let mut ss = std::mem::take(&mut self.ss);
        if data.len() != n * stride {
            data.clear();
            data.resize(n * stride, 0.0);
        }
        mean.resize(n, 0.0);
        ss.resize(n, 0.0);
        let normalized = self.normalized;
        data.par_chunks_mut(stride * 32).zip(mean.par_chunks_mut(32)).zip(ss.par_chunks_mut(32)).enumerate().for_each(
            |(blk, ((rows, ms), qs))| {
                for (k, ((dst, m), q)) in rows.chunks_mut(stride).zip(ms.iter_mut()).zip(qs.iter_mut()).enumerate() {
                    let row = frame.row(blk * 32 + k);
                    let (mu, sq) = match row.as_slice() {
                        Some(s) => centre_row(s, dst),
                        None => centre_row(&row.to_vec(), dst),
                    };
                    if normalized {
                        // Unit variance per A-line; the patch statistics below then see
                        // mean 0 and sum of squares `depth` (0 for a flat A-line).
                        let energy = sq + depth as f64 * mu * mu;
                        let scale =
                            if sq > FLAT * energy + f64::MIN_POSITIVE { (depth as f64 / sq).sqrt() } else { 0.0 };
                        let sf = scale as f32;
                        dst[..depth].iter_mut().for_each(|v| *v *= sf);
                        *m = 0.0;
                        *q = if scale > 0.0 { depth as f64 } else { 0.0 };
                    } else {
                        *m = mu;
                        *q = sq;
                    }
                }
            },
        );
        *self = Self { normalized, data, stride, n, depth, mean, ss };
    }

    /// `(n_alines, depth)`.
    pub fn dim(&self) -> (usize, usize) {
        (self.n, self.depth)
    }

    fn row(&self, r: usize) -> &[f32] {
        &self.data[r * self.stride..(r + 1) * self.stride]
    }
}

impl FastCorrelator {
    /// Correlates two prepared frames (see [`PreparedFrame`]); same result as
    /// [`Correlator::correlate`] on the original frames.
    pub fn correlate_prepared(&self, a: &PreparedFrame, b: &PreparedFrame) -> Result<CorrelationMatrix> {
        let mut out = CorrelationMatrix::empty(*self.params);
        self.correlate_prepared_into(a, b, &mut out)?;
        Ok(out)
    }

    /// As [`FastCorrelator::correlate_prepared`], writing into `out` and reusing its buffer
    /// (a stabiliser keeps one matrix for the whole stream; no allocation per frame).
    pub fn correlate_prepared_into(
        &self,
        a: &PreparedFrame,
        b: &PreparedFrame,
        out: &mut CorrelationMatrix,
    ) -> Result<()> {
        let p = *self.params;
        if a.dim() != b.dim() {
            return Err(Error::ShapeMismatch {
                what: "frames to correlate",
                expected: vec![b.n, b.depth],
                got: vec![a.n, a.depth],
            });
        }
        p.check_frames(a.n)?;
        if a.normalized != p.normalize_rows || b.normalized != p.normalize_rows {
            return Err(Error::param(
                "normalize_rows",
                p.normalize_rows,
                "the prepared frames were made with the other setting",
            ));
        }
        self.finish(a, b, out)
    }

    fn finish(&self, a: &PreparedFrame, b: &PreparedFrame, result: &mut CorrelationMatrix) -> Result<()> {
        let p = *self.params;
        let (n, depth) = a.dim();
        let (w, h) = (p.window, p.patch);
        let half = (w / 2) as isize;
        let hh = (h / 2) as isize;
        // Patch statistics of B for every patch start k of the circularly extended row
        // range: with row means m_t, patch mean mu and centred sums of squares ss_t,
        // var = sum_t [ss_t + depth (m_t - mu)^2] (exact, no cancellation).
        let wd = depth as f64;
        let off = half as usize + h + 1;
        let next = n + 2 * off;
        let bm: Vec<f64> = (0..next).map(|k| b.mean[wrap(k as isize - off as isize, n)]).collect();
        let bs: Vec<f64> = (0..next).map(|k| b.ss[wrap(k as isize - off as isize, n)]).collect();
        let starts = next - h + 1;
        let mut pvar = vec![0.0f64; starts];
        let mut pen = vec![0.0f64; starts];
        for k in 0..starts {
            let mu = bm[k..k + h].iter().sum::<f64>() / h as f64;
            pvar[k] = (0..h).map(|t| bs[k + t] + wd * (bm[k + t] - mu).powi(2)).sum();
            pen[k] = (0..h).map(|t| bs[k + t] + wd * bm[k + t] * bm[k + t]).sum();
        }
        if result.values.dim() != (n, w) {
            result.values = Array2::zeros((n, w));
        }
        result.params = p;
        // One parallel region (thread wake-ups are costly on small VMs): each task computes
        // the Gram band for its A-lines plus the h - 1 halo lines its patches need, then
        // the Pearson coefficients of its rows.
        const TASK_ROWS: usize = 64;
        result.values.as_slice_mut().expect("standard layout").par_chunks_mut(w * TASK_ROWS).enumerate().for_each(
            |(task, out_rows)| {
                let i0 = task * TASK_ROWS;
                let rows = out_rows.len() / w;
                // Gram rows cover A-lines i0 - h/2 .. i0 + rows - h/2 + h - 1 (circular).
                let g_rows = rows + h - 1;
                let first = i0 as isize - hh;
                let arows: Vec<&[f32]> = (0..g_rows).map(|t| a.row(wrap(first + t as isize, n))).collect();
                let brows: Vec<&[f32]> =
                    (0..g_rows + w - 1).map(|t| b.row(wrap(first + t as isize - half, n))).collect();
                let mut g = vec![0.0f32; g_rows * w];
                gram_band(&arows, &brows, w, &mut g);
                let mut dma = vec![0.0f64; h];
                for (li, row) in out_rows.chunks_mut(w).enumerate() {
                    let i = i0 + li;
                    // A-line of patch row t is first + li + t, i.e. local Gram row li + t.
                    let ra = |t: usize| wrap(first + (li + t) as isize, n);
                    let mua = (0..h).map(|t| a.mean[ra(t)]).sum::<f64>() / h as f64;
                    let (mut va, mut ea) = (0.0f64, 0.0f64);
                    for (t, d) in dma.iter_mut().enumerate() {
                        let r = ra(t);
                        *d = a.mean[r] - mua;
                        va += a.ss[r] + wd * *d * *d;
                        ea += a.ss[r] + wd * a.mean[r] * a.mean[r];
                    }
                    // Extended index of B's patch start for column 0.
                    let k0 = (i as isize - hh - half + off as isize) as usize;
                    for (j, o) in row.iter_mut().enumerate() {
                        let k = k0 + j;
                        // sum_t dma_t (m_t - mu_b) = sum_t dma_t m_t, since sum_t dma_t = 0.
                        let mut cov = 0.0f64;
                        for (t, &d) in dma.iter().enumerate() {
                            cov += g[(li + t) * w + j] as f64 + wd * d * bm[k + t];
                        }
                        *o = pearson(cov, va, pvar[k], ea, pen[k]);
                    }
                }
            },
        );
        Ok(())
    }
}

impl FastCorrelator {
    /// [`Correlator::correlate`] without `&mut self` (the fast correlator keeps no state
    /// between calls), for callers that hold it shared.
    pub fn correlate_frames(&self, newest: FrameView<'_>, previous: FrameView<'_>) -> Result<CorrelationMatrix> {
        self.correlate_arrays(newest.array(), previous.array())
    }

    /// [`FastCorrelator::correlate_frames`] of pixels the crate knows are finite.
    pub(crate) fn correlate_arrays(
        &self,
        newest: ArrayView2<'_, f32>,
        previous: ArrayView2<'_, f32>,
    ) -> Result<CorrelationMatrix> {
        check_inputs(&newest, &previous, &self.params)?;
        let norm = self.params.normalize_rows;
        self.correlate_prepared(&PreparedFrame::from_array(newest, norm), &PreparedFrame::from_array(previous, norm))
    }
}

impl Correlator for FastCorrelator {
    fn params(&self) -> CorrelationParams {
        *self.params
    }

    fn correlate(&mut self, newest: FrameView<'_>, previous: FrameView<'_>) -> Result<CorrelationMatrix> {
        self.correlate_frames(newest, previous)
    }

    /// A [`PreparedFrame`] with this correlator's row normalisation.
    fn prepare(&mut self, frame: FrameView<'_>) -> Result<Prepared> {
        Ok(Prepared::custom(PreparedFrame::with_normalization(frame, self.params.normalize_rows)?))
    }

    /// Refills the [`PreparedFrame`] in place (no allocation for an unchanged shape).
    fn refill(&mut self, prepared: &mut Prepared, frame: FrameView<'_>) -> Result<()> {
        match prepared.downcast_mut::<PreparedFrame>() {
            Some(p) if p.is_normalized() == self.params.normalize_rows => p.refill(frame),
            _ => {
                *prepared = self.prepare(frame)?;
                Ok(())
            }
        }
    }

    /// [`FastCorrelator::correlate_prepared_into`] on two of its own preparations; frames
    /// kept by the default `prepare` are correlated directly.
    fn correlate_into(&mut self, newest: &Prepared, previous: &Prepared, out: &mut CorrelationMatrix) -> Result<()> {
        match (newest.downcast_ref::<PreparedFrame>(), previous.downcast_ref::<PreparedFrame>()) {
            (Some(a), Some(b)) => self.correlate_prepared_into(a, b, out),
            _ => match (newest.as_frame(), previous.as_frame()) {
                (Some(a), Some(b)) => {
                    *out = self.correlate_frames(a, b)?;
                    Ok(())
                }
                _ => Err(Error::param(
                    "prepared",
                    "a mix of preparations",
                    "pass two FastCorrelator preparations or two frames",
                )),
            },
        }
    }
}
