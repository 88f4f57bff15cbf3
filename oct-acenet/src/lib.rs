//! # oct-acenet
//!
//! Surface segmentation of rotational OCT / IVUS B-scans in the A-line coordinate
//! encoding of the thesis (ch. 3): for every object, per A-line, an upper and a lower
//! boundary depth and a presence probability ([`oct_core::SurfaceSet`]).
//!
//! - [`SurfaceEncoder`]: polar frame -> surface set, the trait every segmenter implements.
//! - [`PathSearchEncoder`]: the classical baseline, a per-A-line edge cost and a circular
//!   dynamic-programming path search for the sheath and the tissue surface, with the
//!   ordering constraint tissue >= sheath and a smoothness limit.
//!
//! - [`encoding`]: masks, Cartesian polygons and polylines -> per-A-line boundaries and
//!   presence; [`labelme`]: LabelMe JSON annotations.
//! - [`metrics`]: Jaccard, Dice and the mean boundary distance with the depth-`H` penalty
//!   (sec. 3.4.2).
//!
//! ACE-Net (the learned encoder) and federated training build on this crate (open issues).
#![deny(missing_docs)]

pub mod classical;
pub mod encoding;
pub mod error;
pub mod labelme;
pub mod metrics;

pub use classical::{PathSearchEncoder, PathSearchParams};
pub use error::{Error, Result};

use ndarray::ArrayView2;
use oct_core::SurfaceSet;

/// Polar frame `(n_alines, depth)` -> per-A-line surfaces of the objects it knows.
///
/// Frames are display-scaled intensities (log-compressed, roughly in `[0, 1]`), in the
/// DESIGN.md axis order. Implementations refuse non-finite pixels and frames they cannot
/// handle with an [`Error`]; they take `&mut self` so they can keep buffers between frames.
pub trait SurfaceEncoder {
    /// Names of the objects returned, in order (e.g. `["sheath", "tissue"]`).
    fn objects(&self) -> Vec<String>;

    /// Segments one frame.
    fn encode(&mut self, frame: ArrayView2<'_, f32>) -> Result<SurfaceSet>;
}

impl<E: SurfaceEncoder + ?Sized> SurfaceEncoder for Box<E> {
    fn objects(&self) -> Vec<String> {
        (**self).objects()
    }
    fn encode(&mut self, frame: ArrayView2<'_, f32>) -> Result<SurfaceSet> {
        (**self).encode(frame)
    }
}
