//! The three pluggable stages of NURD correction, and the values they exchange:
//!
//! ```text
//! frames ──► Correlator ──► CorrelationMatrix ──► WarpEstimator ──► WarpEstimate (P̄_k)
//! frames ──► RotationEstimator ──► RotationEstimate (r̄_k)
//! ```
//!
//! [`crate::Stabilizer`] runs all three through these traits, so a user's implementation
//! gets what ours get (buffer reuse included). Each has a public suite in
//! [`crate::conformance`] that a new implementation should pass.
//!
//! **Receiver rule** (the same for every per-frame trait of the workspace): the method
//! called once per frame takes `&mut self`, so an implementation may keep buffers, plans
//! or tracking state without a lock; every trait is `Send`, so a stabiliser can move to a
//! worker thread. None requires `Sync`: sharing one estimator between threads means
//! sharing its state, which the caller makes explicit with a `Mutex`. Queries of settings
//! (`params`) take `&self`.
//!
//! **Input rule**: frames come as [`oct_core::FrameView`], a view that has passed
//! `PolarFrame`'s checks (non-empty, finite, bounded pixels). A frame is checked once where
//! it enters (`FrameView::new`, or free from a `PolarFrame` / `FrameStream`), and no
//! implementation rescans it for NaN; shape requirements (at least a patch of A-lines, two
//! frames of one size) stay each implementation's to check.

use std::any::Any;

use oct_core::{FrameView, PolarFrame, WarpVector};

use crate::{CorrelationMatrix, CorrelationParams, Error, Result};

/// Fewest A-lines a pushed frame may have (the correlation patch and the A-line warp need
/// neighbours on both sides).
pub const MIN_FRAME_ALINES: usize = 8;
/// Fewest depth samples a pushed frame may have: a correlation along depth (Pearson over the
/// A-line's samples) and the sheath band need that many; a depth-1 frame has no structure
/// to correlate.
pub const MIN_FRAME_DEPTH: usize = 8;

/// Computes correlation matrices between two frames (eq. 2.3).
///
/// [`Correlator::correlate`] is all an implementation must write. A stream correlates
/// every frame twice (as the newest, then as the previous of the next pair), so the
/// stream form prepares each frame once ([`Correlator::prepare`], [`Correlator::refill`])
/// and correlates prepared frames into a reused matrix ([`Correlator::correlate_into`]).
/// The defaults keep a copy of the frame and call `correlate`; [`crate::FastCorrelator`]
/// overrides them with its centred, padded rows.
pub trait Correlator: Send {
    /// The window and patch used.
    fn params(&self) -> CorrelationParams;

    /// Correlates `newest` against `previous` (both `(n_alines, depth)`). An
    /// implementation makes its matrix with [`CorrelationMatrix::new`], which checks the
    /// coefficients once.
    fn correlate(&mut self, newest: FrameView<'_>, previous: FrameView<'_>) -> Result<CorrelationMatrix>;

    /// Prepares one frame of a stream for [`Correlator::correlate_into`]. The default
    /// keeps a copy.
    fn prepare(&mut self, frame: FrameView<'_>) -> Result<Prepared> {
        Ok(Prepared::frame(frame.to_polar()))
    }

    /// Prepares `frame` into an earlier preparation, reusing its buffers where the
    /// implementation can (the default prepares afresh).
    fn refill(&mut self, prepared: &mut Prepared, frame: FrameView<'_>) -> Result<()> {
        *prepared = self.prepare(frame)?;
        Ok(())
    }

    /// Correlates two prepared frames into `out`, reusing its buffer where the
    /// implementation can; the same matrix as [`Correlator::correlate`] on the frames.
    /// The default correlates the frames a default [`Correlator::prepare`] kept, and
    /// refuses preparations it cannot read. To reuse the buffer, take it out with
    /// `std::mem::replace(out, CorrelationMatrix::empty(p)).into_values()`, fill it and
    /// put back `CorrelationMatrix::new(values, p)?`.
    fn correlate_into(&mut self, newest: &Prepared, previous: &Prepared, out: &mut CorrelationMatrix) -> Result<()> {
        let (Some(a), Some(b)) = (newest.as_frame(), previous.as_frame()) else {
            return Err(Error::param(
                "prepared",
                "an implementation's own preparation",
                "this correlator reads only frames kept by the default Correlator::prepare",
            ));
        };
        *out = self.correlate(a, b)?;
        Ok(())
    }
}

/// A frame prepared by a [`Correlator`] for [`Correlator::correlate_into`]: the frame
/// itself (the default) or whatever the implementation keeps, type-erased.
pub struct Prepared {
    inner: PreparedInner,
}

enum PreparedInner {
    Frame(PolarFrame),
    Custom(Box<dyn Any + Send>),
}

impl Prepared {
    /// A preparation that is the frame itself.
    pub fn frame(frame: PolarFrame) -> Self {
        Self { inner: PreparedInner::Frame(frame) }
    }

    /// A preparation of an implementation's own type.
    pub fn custom<T: Any + Send>(value: T) -> Self {
        Self { inner: PreparedInner::Custom(Box::new(value)) }
    }

    /// The frame, for a preparation made by [`Prepared::frame`].
    pub fn as_frame(&self) -> Option<FrameView<'_>> {
        match &self.inner {
            PreparedInner::Frame(f) => Some(f.checked()),
            PreparedInner::Custom(_) => None,
        }
    }

    /// The implementation's value, if it is a `T`.
    pub fn downcast_ref<T: Any>(&self) -> Option<&T> {
        match &self.inner {
            PreparedInner::Custom(b) => b.downcast_ref(),
            PreparedInner::Frame(_) => None,
        }
    }

    /// The implementation's value, mutably, if it is a `T`.
    pub fn downcast_mut<T: Any>(&mut self) -> Option<&mut T> {
        match &mut self.inner {
            PreparedInner::Custom(b) => b.downcast_mut(),
            PreparedInner::Frame(_) => None,
        }
    }
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.inner {
            PreparedInner::Frame(a) => f.debug_struct("Prepared").field("frame", &a.view().dim()).finish(),
            PreparedInner::Custom(_) => f.debug_struct("Prepared").finish_non_exhaustive(),
        }
    }
}

/// A relative warp `P̄_k` with a quality score.
#[derive(Debug, Clone, PartialEq)]
pub struct WarpEstimate {
    /// The relative warp between the previous and the newest raw frame:
    /// `raw_k[i] = raw_{k-1}[i + P̄[i]]`.
    pub warp: WarpVector,
    /// Mean correlation along the estimated path, in `[-1, 1]`: near 1 when consecutive
    /// frames match well, low when they decorrelate (evolving scenes, missing features).
    pub quality: f32,
}

/// Estimates the relative warp between consecutive raw frames from their correlation matrix.
pub trait WarpEstimator: Send {
    /// Estimates `P̄_k` from `M_k` (finite, within `[-1, 1]`: checked where it was made).
    fn estimate(&mut self, m: &CorrelationMatrix) -> Result<WarpEstimate>;
}

/// A group rotation with its confidence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotationEstimate {
    /// Rotation `r̄_k` in A-line pixels: `newest[i] ≈ reference[i + r]`.
    pub rotation: f32,
    /// Normalised peak correlation in `[-1, 1]` of the band that was used.
    pub confidence: f32,
    /// The depth band `start..end` (of the reference) that was used.
    pub band: (usize, usize),
    /// Depth samples by which that band lies deeper in the newest frame than in the reference
    /// (0 unless the estimator tracks depth, as [`crate::ConsensusRotation`] does).
    pub depth_offset: i64,
}

/// The images a rotation estimator sees (sec. 2.4: `F̃_k`, `F̂_{k-1}`, `F_0`).
#[derive(Debug, Clone, Copy)]
pub struct RotationInput<'a> {
    /// Newest raw frame `F̃_k`.
    pub newest: FrameView<'a>,
    /// Previous corrected frame `F̂_{k-1}`, if there is one.
    pub previous_corrected: Option<FrameView<'a>>,
    /// Reference frame `F_0` (or the reference-stack frame for this position).
    pub reference: FrameView<'a>,
}

impl RotationInput<'_> {
    /// The frames' `(n_alines, depth)`, once the reference and the previous corrected frame
    /// (when given) are known to share the newest frame's shape; a frame of another shape is
    /// `Error::ShapeMismatch` naming it. Every estimator of this crate starts with it, so
    /// all refuse a malformed input the same way.
    pub fn dim(&self) -> Result<(usize, usize)> {
        let dim = self.newest.dim();
        for (what, frame) in
            [("reference frame", Some(self.reference)), ("previous corrected frame", self.previous_corrected)]
        {
            if let Some(f) = frame
                && f.dim() != dim
            {
                return Err(Error::ShapeMismatch {
                    what,
                    expected: vec![dim.0, dim.1],
                    got: vec![f.dim().0, f.dim().1],
                });
            }
        }
        Ok(dim)
    }
}

/// Estimates the group rotation of the newest frame against the reference.
pub trait RotationEstimator: Send {
    /// Estimates `r̄_k`.
    fn estimate(&mut self, input: &RotationInput<'_>) -> Result<RotationEstimate>;
}

impl<C: Correlator + ?Sized> Correlator for Box<C> {
    fn params(&self) -> CorrelationParams {
        (**self).params()
    }
    fn correlate(&mut self, newest: FrameView<'_>, previous: FrameView<'_>) -> Result<CorrelationMatrix> {
        (**self).correlate(newest, previous)
    }
    fn prepare(&mut self, frame: FrameView<'_>) -> Result<Prepared> {
        (**self).prepare(frame)
    }
    fn refill(&mut self, prepared: &mut Prepared, frame: FrameView<'_>) -> Result<()> {
        (**self).refill(prepared, frame)
    }
    fn correlate_into(&mut self, newest: &Prepared, previous: &Prepared, out: &mut CorrelationMatrix) -> Result<()> {
        (**self).correlate_into(newest, previous, out)
    }
}

impl<W: WarpEstimator + ?Sized> WarpEstimator for Box<W> {
    fn estimate(&mut self, m: &CorrelationMatrix) -> Result<WarpEstimate> {
        (**self).estimate(m)
    }
}

impl<R: RotationEstimator + ?Sized> RotationEstimator for Box<R> {
    fn estimate(&mut self, input: &RotationInput<'_>) -> Result<RotationEstimate> {
        (**self).estimate(input)
    }
}
