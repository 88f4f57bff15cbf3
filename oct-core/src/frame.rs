//! Polar B-scans and frame streams.
//!
//! A polar frame is an `(n_alines, depth)` array: axis 0 is the circular A-line (angle)
//! index, axis 1 is depth with sample 0 nearest the probe axis (see `docs/architecture.md`).
//! A stream is `(n_frames, n_alines, depth)`. Both wrap `ndarray` arrays and guarantee
//! non-empty axes and finite pixels.

use ndarray::{Array2, Array3, ArrayView2, ArrayView3, Axis, Dimension};

use crate::{Error, Result};

/// What a constructor does with NaN or infinite pixels.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum NonFinitePolicy {
    /// Refuse the data with [`Error::NonFinite`] naming the first bad pixel (the default).
    #[default]
    Reject,
    /// Replace every non-finite pixel with this value.
    Replace(f32),
}

/// Largest pixel magnitude a frame may hold. Sums of squares over a real-sized frame
/// (426 k pixels) of values up to this stay far inside `f32`'s range, so a correlation of
/// finite input never turns into infinity; real data (u16 counts, dB, linear intensity)
/// stay many orders of magnitude below it.
pub const MAX_PIXEL_MAGNITUDE: f32 = 1e15;

fn check_magnitude<'a>(values: impl Iterator<Item = &'a f32>, shape: &[usize], what: &'static str) -> Result<()> {
    if let Some((flat, v)) = values.enumerate().find(|(_, v)| v.abs() > MAX_PIXEL_MAGNITUDE) {
        return Err(Error::OutOfRange { what, index: unravel(flat, shape), value: *v, limit: MAX_PIXEL_MAGNITUDE });
    }
    Ok(())
}

/// Checks that every element is finite, or applies `policy`; then that every element is
/// within [`MAX_PIXEL_MAGNITUDE`].
pub(crate) fn apply_policy<D: Dimension>(
    data: &mut ndarray::Array<f32, D>,
    policy: NonFinitePolicy,
    what: &'static str,
) -> Result<()> {
    apply_finite_policy(data, policy, what)?;
    check_magnitude(data.iter(), data.shape(), what)
}

fn apply_finite_policy<D: Dimension>(
    data: &mut ndarray::Array<f32, D>,
    policy: NonFinitePolicy,
    what: &'static str,
) -> Result<()> {
    match policy {
        NonFinitePolicy::Reject => {
            if let Some((flat, v)) = data.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(Error::NonFinite { what, index: unravel(flat, data.shape()), value: f64::from(*v) });
            }
        }
        NonFinitePolicy::Replace(fill) => {
            if !fill.is_finite() {
                return Err(Error::param("NonFinitePolicy::Replace", fill, "the fill value must be finite"));
            }
            data.mapv_inplace(|v| if v.is_finite() { v } else { fill });
        }
    }
    Ok(())
}

/// Checks a borrowed frame without copying it: non-empty axes and finite pixels within
/// [`MAX_PIXEL_MAGNITUDE`], with the same errors as [`PolarFrame::new`] (a non-finite pixel
/// anywhere is reported before an out-of-range one).
pub(crate) fn check_frame_view(view: ArrayView2<'_, f32>, what: &'static str) -> Result<()> {
    check_non_empty(view.shape(), what)?;
    // The common case in one branch-free pass the compiler vectorises (NaN fails `<=`).
    let in_range = |c: &[f32]| c.iter().fold(true, |ok, v| ok & (v.abs() <= MAX_PIXEL_MAGNITUDE));
    let fine = match view.as_slice() {
        Some(all) => all.chunks(4096).all(in_range),
        None => view.rows().into_iter().all(|r| match r.as_slice() {
            Some(row) => in_range(row),
            None => r.iter().all(|v| v.abs() <= MAX_PIXEL_MAGNITUDE),
        }),
    };
    if fine {
        return Ok(());
    }
    if let Some((flat, v)) = view.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(Error::NonFinite { what, index: unravel(flat, view.shape()), value: f64::from(*v) });
    }
    check_magnitude(view.iter(), view.shape(), what)
}

/// Multi-dimensional index of the `flat`-th element in logical (row-major) order.
pub(crate) fn unravel(mut flat: usize, shape: &[usize]) -> Vec<usize> {
    let mut idx = vec![0; shape.len()];
    for (i, &n) in shape.iter().enumerate().rev() {
        idx[i] = flat % n.max(1);
        flat /= n.max(1);
    }
    idx
}

fn check_non_empty(shape: &[usize], what: &'static str) -> Result<()> {
    if shape.contains(&0) {
        return Err(Error::Empty { what, shape: shape.to_vec() });
    }
    Ok(())
}

/// One B-scan in polar form, `(n_alines, depth)`, finite pixels.
///
/// ```
/// use ndarray::Array2;
/// use oct_core::PolarFrame;
/// let frame = PolarFrame::new(Array2::zeros((832, 512)))?;
/// assert_eq!((frame.n_alines(), frame.depth()), (832, 512));
/// assert!(PolarFrame::new(Array2::from_elem((4, 3), f32::NAN)).is_err());
/// # Ok::<(), oct_core::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct PolarFrame {
    data: Array2<f32>,
}

impl PolarFrame {
    /// Wraps `data`, rejecting empty axes and non-finite pixels.
    pub fn new(data: Array2<f32>) -> Result<Self> {
        Self::with_policy(data, NonFinitePolicy::Reject)
    }

    /// As [`PolarFrame::new`], naming the frame `what` in the errors (`reference frame`).
    pub fn named(data: Array2<f32>, what: &'static str) -> Result<Self> {
        check_frame_view(data.view(), what)?;
        Ok(Self { data: if data.is_standard_layout() { data } else { data.as_standard_layout().into_owned() } })
    }

    /// Wraps `data` with an explicit policy for non-finite pixels.
    pub fn with_policy(mut data: Array2<f32>, policy: NonFinitePolicy) -> Result<Self> {
        check_non_empty(data.shape(), "polar frame")?;
        apply_policy(&mut data, policy, "polar frame")?;
        if !data.is_standard_layout() {
            data = data.as_standard_layout().into_owned();
        }
        Ok(Self { data })
    }

    /// Copies a view into a new frame (same checks as [`PolarFrame::new`]).
    pub fn from_view(view: ArrayView2<'_, f32>) -> Result<Self> {
        Self::new(view.to_owned())
    }

    /// Number of A-lines (angular samples), axis 0.
    pub fn n_alines(&self) -> usize {
        self.data.nrows()
    }

    /// Number of depth samples, axis 1.
    pub fn depth(&self) -> usize {
        self.data.ncols()
    }

    /// Read-only view of the pixels.
    pub fn view(&self) -> ArrayView2<'_, f32> {
        self.data.view()
    }

    /// The pixels as a checked view, for the per-frame traits (no scan: the frame was
    /// checked when it was made).
    pub fn checked(&self) -> FrameView<'_> {
        FrameView { view: self.data.view() }
    }

    /// The pixels as a contiguous row-major slice (A-line after A-line).
    pub fn as_slice(&self) -> &[f32] {
        self.data.as_slice().expect("PolarFrame is always in standard layout")
    }

    /// Unwraps the array.
    pub fn into_inner(self) -> Array2<f32> {
        self.data
    }

    /// Keeps only depth samples `start..end` (a B-scan crop, e.g. to drop the sheath).
    pub fn crop_depth(&self, start: usize, end: usize) -> Result<PolarFrame> {
        check_depth_range(start, end, self.depth())?;
        Ok(PolarFrame { data: self.data.slice(ndarray::s![.., start..end]).to_owned() })
    }
}

/// A borrowed polar frame, `(n_alines, depth)`, that has passed [`PolarFrame`]'s checks:
/// non-empty axes, finite pixels, none above [`MAX_PIXEL_MAGNITUDE`].
///
/// The per-frame traits of the workspace (`Correlator`, `RotationEstimator`,
/// `SurfaceEncoder`) take frames as `FrameView`, so a frame is checked once, where it
/// enters (here, or when a [`PolarFrame`] or [`FrameStream`] is made), and an
/// implementation never rescans it for NaN. Making one costs a pass over the pixels;
/// [`PolarFrame::checked`] and [`FrameStream::checked_frame`] cost nothing.
///
/// ```
/// use ndarray::Array2;
/// use oct_core::{Error, FrameView};
/// let pixels = Array2::<f32>::zeros((832, 512));
/// let frame = FrameView::new(pixels.view())?;
/// assert_eq!((frame.n_alines(), frame.depth()), (832, 512));
///
/// let mut bad = Array2::<f32>::zeros((4, 3));
/// bad[[2, 1]] = f32::NAN;
/// let err = FrameView::named(bad.view(), "newest frame").unwrap_err();
/// assert!(matches!(err, Error::NonFinite { what: "newest frame", ref index, .. } if *index == vec![2, 1]));
/// # Ok::<(), oct_core::Error>(())
/// ```
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    view: ArrayView2<'a, f32>,
}

impl<'a> FrameView<'a> {
    /// Checks `view` (the errors of [`PolarFrame::new`], naming it "frame").
    pub fn new(view: ArrayView2<'a, f32>) -> Result<Self> {
        Self::named(view, "frame")
    }

    /// Checks `view`; an error names it `what` ("newest frame", "reference frame", ...).
    pub fn named(view: ArrayView2<'a, f32>, what: &'static str) -> Result<Self> {
        check_frame_view(view, what)?;
        Ok(Self { view })
    }

    /// The pixels.
    pub fn array(&self) -> ArrayView2<'a, f32> {
        self.view
    }

    /// Number of A-lines (angular samples), axis 0.
    pub fn n_alines(&self) -> usize {
        self.view.nrows()
    }

    /// Number of depth samples, axis 1.
    pub fn depth(&self) -> usize {
        self.view.ncols()
    }

    /// `(n_alines, depth)`.
    pub fn dim(&self) -> (usize, usize) {
        self.view.dim()
    }

    /// Copies the pixels into a [`PolarFrame`] (no second check).
    pub fn to_polar(&self) -> PolarFrame {
        PolarFrame { data: self.view.as_standard_layout().into_owned() }
    }
}

impl<'a> TryFrom<ArrayView2<'a, f32>> for FrameView<'a> {
    type Error = Error;
    fn try_from(view: ArrayView2<'a, f32>) -> Result<Self> {
        Self::new(view)
    }
}

impl<'a> TryFrom<&'a Array2<f32>> for FrameView<'a> {
    type Error = Error;
    fn try_from(array: &'a Array2<f32>) -> Result<Self> {
        Self::new(array.view())
    }
}

impl<'a> From<&'a PolarFrame> for FrameView<'a> {
    fn from(frame: &'a PolarFrame) -> Self {
        frame.checked()
    }
}

pub(crate) fn check_depth_range(start: usize, end: usize, depth: usize) -> Result<()> {
    if start >= end || end > depth {
        return Err(Error::param(
            "depth range",
            format!("{start}..{end}"),
            format!("must be a non-empty range inside 0..{depth}"),
        ));
    }
    Ok(())
}

/// A stream of polar frames, `(n_frames, n_alines, depth)`, finite pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameStream {
    data: Array3<f32>,
}

impl FrameStream {
    /// Wraps `data`, rejecting empty axes and non-finite pixels.
    pub fn new(data: Array3<f32>) -> Result<Self> {
        Self::with_policy(data, NonFinitePolicy::Reject)
    }

    /// Wraps `data` with an explicit policy for non-finite pixels.
    pub fn with_policy(mut data: Array3<f32>, policy: NonFinitePolicy) -> Result<Self> {
        check_non_empty(data.shape(), "frame stream")?;
        apply_policy(&mut data, policy, "frame stream")?;
        if !data.is_standard_layout() {
            data = data.as_standard_layout().into_owned();
        }
        Ok(Self { data })
    }

    /// A stream of frames that were each checked already (a frame reader's, stacked), in
    /// standard layout: no second scan.
    pub(crate) fn from_checked_frames(data: Array3<f32>) -> Self {
        debug_assert!(data.is_standard_layout() && !data.is_empty());
        Self { data }
    }

    /// Stacks frames of equal shape into a stream.
    pub fn from_frames(frames: &[PolarFrame]) -> Result<Self> {
        let first = frames.first().ok_or(Error::Empty { what: "frame list", shape: vec![0] })?;
        let (h, w) = (first.n_alines(), first.depth());
        let mut data = Array3::zeros((frames.len(), h, w));
        for (k, f) in frames.iter().enumerate() {
            if f.view().dim() != (h, w) {
                return Err(Error::ShapeMismatch {
                    what: "frame in stream",
                    expected: vec![h, w],
                    got: f.view().shape().to_vec(),
                });
            }
            data.index_axis_mut(Axis(0), k).assign(&f.view());
        }
        Ok(Self { data })
    }

    /// Number of frames, axis 0.
    pub fn n_frames(&self) -> usize {
        self.data.shape()[0]
    }

    /// Number of A-lines per frame, axis 1.
    pub fn n_alines(&self) -> usize {
        self.data.shape()[1]
    }

    /// Depth samples per A-line, axis 2.
    pub fn depth(&self) -> usize {
        self.data.shape()[2]
    }

    /// View of frame `k`, or `None` past the end.
    pub fn frame(&self, k: usize) -> Option<ArrayView2<'_, f32>> {
        (k < self.n_frames()).then(|| self.data.index_axis(Axis(0), k))
    }

    /// Frame `k` as a checked view, for the per-frame traits (no scan: the stream was
    /// checked when it was made), or `None` past the end.
    pub fn checked_frame(&self, k: usize) -> Option<FrameView<'_>> {
        self.frame(k).map(|view| FrameView { view })
    }

    /// Iterates over the frames in order.
    pub fn frames(&self) -> impl ExactSizeIterator<Item = ArrayView2<'_, f32>> {
        self.data.outer_iter()
    }

    /// Iterates over the frames in order, as checked views.
    pub fn checked_frames(&self) -> impl ExactSizeIterator<Item = FrameView<'_>> {
        self.data.outer_iter().map(|view| FrameView { view })
    }

    /// Read-only view of the whole stream.
    pub fn view(&self) -> ArrayView3<'_, f32> {
        self.data.view()
    }

    /// Unwraps the array.
    pub fn into_inner(self) -> Array3<f32> {
        self.data
    }

    /// Keeps only depth samples `start..end` of every frame.
    pub fn crop_depth(&self, start: usize, end: usize) -> Result<FrameStream> {
        check_depth_range(start, end, self.depth())?;
        Ok(FrameStream { data: self.data.slice(ndarray::s![.., .., start..end]).to_owned() })
    }
}
