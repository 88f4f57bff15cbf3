//! # oct-acenet
//!
//! Surface segmentation of rotational OCT / IVUS B-scans in the A-line coordinate
//! encoding of the thesis (ch. 3): for every object, per A-line, an upper and a lower
//! boundary depth and a presence probability ([`oct_core::SurfaceSet`]).
//!
//! - [`SurfaceEncoder`]: polar frame -> surface set, the trait every segmenter implements.
//! - [`AceNetEncoder`]: ACE-Net (sec. 3.3) in Burn, any frame size in, coordinates at the
//!   frame's native resolution out, no mask post-processing. [`AceNetEncoder::shipped`]
//!   gives the trained OCT (sheath, mucosa, submucosa, muscularis) and IVUS (catheter,
//!   lumen, wall, plaque, calcium) models embedded in the crate.
//! - [`net`]: the architecture ([`AceNetConfig`], [`AceNet`]); [`train`]: the losses of
//!   eq. 3.1 - 3.4 and the two-stage schedule; [`data`]: generated training scenes,
//!   augmentation, resampling and annotated folders.
//! - [`PathSearchEncoder`] (OCT sheath + tissue surface) and [`IvusPathSearchEncoder`] (all
//!   five IVUS objects): classical baselines from edge costs and circular
//!   dynamic-programming path searches; [`GuidedEncoder`] confines the OCT search to a
//!   corridor around a learned result.
//! - [`ModelSpec`]: the model names the command lines and the Python package take
//!   (`oct`, `ivus`, `oct-catheter`, `classical`, `classical-ivus`, `guided:M`, a folder),
//!   opened as one boxed encoder; [`encode_all`] segments a list of frames in batches.
//! - [`encoding`]: masks, Cartesian polygons and polylines -> per-A-line boundaries and
//!   presence; [`labelme`]: LabelMe JSON annotations.
//! - [`federated`]: FedAvg and PartialFed over named tensors, validated updates, the
//!   pre-train / fine-tune schedule and simulated sites (sec. 3.5).
//! - [`quality`]: a per-frame quality score of any sheath + tissue result from the image
//!   evidence along it ([`SurfaceEncoder::encode_scored`]).
//! - [`metrics`]: Jaccard, Dice and the mean boundary distance with the depth-`H` penalty
//!   (sec. 3.4.2); [`tissue`]: healthy / suspicious sectors from the layer structure
//!   (sec. 4.7).
//!
//! Features: `nn` (default) is ACE-Net in Burn: [`net`], [`train`], [`federated`] and
//! `AceNetEncoder`. Without it (`default-features = false`) the crate has no Burn in its
//! build: the trait, the classical encoders, [`encoding`], [`labelme`], [`metrics`],
//! [`quality`], [`tissue`], [`data`] and the [`conformance`] suite. `cuda` and `wgpu` turn
//! on `nn` with a GPU backend.
//!
//! ```no_run
//! # #[cfg(feature = "nn")] {
//! use oct_acenet::{AceNetEncoder, SurfaceEncoder, data::Task};
//! let mut net = AceNetEncoder::shipped(Task::Ivus)?;
//! let frame = Task::Ivus.generate(512, 256, 1)?.image;   // any polar frame in [0, 1]
//! let surfaces = net.encode(oct_core::FrameView::try_from(&frame)?)?;
//! let lumen = surfaces.get("lumen").unwrap();
//! println!("lumen border at A-line 0: {:.1} px", lumen.lower()[0]);
//! # }
//! # Ok::<(), oct_acenet::Error>(())
//! ```
#![deny(missing_docs)]

pub mod calibrate;
pub mod classical;
pub mod classical_ivus;
pub mod conformance;
pub mod data;
#[cfg(feature = "nn")]
pub mod device;
pub mod encoding;
pub mod error;
pub mod eval;
#[cfg(feature = "nn")]
pub mod federated;
#[cfg(feature = "nn")]
pub mod fit;
pub mod labelme;
#[cfg(feature = "nn")]
pub mod learned;
pub mod metrics;
#[cfg(feature = "nn")]
pub mod model;
#[cfg(feature = "nn")]
pub mod net;
pub mod quality;
pub mod tissue;
#[cfg(feature = "nn")]
pub mod train;

pub use classical::{GuidedEncoder, PathSearchEncoder, PathSearchParams};
pub use classical_ivus::{IvusPathSearchEncoder, IvusPathSearchParams};
pub use error::{Error, Result};
#[cfg(feature = "nn")]
pub use learned::AceNetEncoder;
#[cfg(feature = "nn")]
pub use model::ModelSpec;
#[cfg(feature = "nn")]
pub use net::{Ablation, AceNet, AceNetConfig};

use oct_core::{FrameView, SurfaceSet};

/// Polar frame `(n_alines, depth)` -> per-A-line surfaces of the objects it knows.
///
/// Frames are display-scaled intensities (log-compressed, roughly in `[0, 1]`), in the
/// axis order of `docs/architecture.md`. They come as [`FrameView`], checked once where they
/// entered (non-empty, finite, bounded pixels), so no encoder rescans them; implementations
/// refuse frames they cannot handle (too small, say) with an [`Error`].
///
/// Receiver rule (the workspace's, `docs/architecture.md`): [`SurfaceEncoder::encode`] is
/// called once per frame and takes `&mut self`, so an encoder keeps buffers or tracking
/// state without a lock; encoders are `Send` (a scanning loop may run on a worker thread)
/// but need not be `Sync`. The suite every encoder should pass is [`conformance::check`].
pub trait SurfaceEncoder: Send {
    /// Names of the objects returned, in order (e.g. `["sheath", "tissue"]`).
    fn objects(&self) -> Vec<String>;

    /// Segments one frame.
    fn encode(&mut self, frame: FrameView<'_>) -> Result<SurfaceSet>;

    /// Segments one frame and scores the result against the image
    /// ([`quality::assess`]); the quality is `None` when the result has no sheath and
    /// tissue surface to check (an IVUS model, say). A low score says: do not act on this
    /// frame.
    fn encode_scored(&mut self, frame: FrameView<'_>) -> Result<Scored> {
        let surfaces = self.encode(frame)?;
        let quality = match metrics::SheathTissue::from_set(&surfaces) {
            Some(st) => Some(quality::assess(frame, &st)?),
            None => None,
        };
        Ok(Scored { surfaces, quality })
    }

    /// Segments several frames, in order, one result per frame. The default calls
    /// [`SurfaceEncoder::encode`] on each; encoders that gain from batching override it
    /// ([`AceNetEncoder`] runs one forward pass, so its frames must share one size). The
    /// results equal those of [`SurfaceEncoder::encode`] frame by frame (the conformance
    /// suite checks it).
    fn encode_batch(&mut self, frames: &[FrameView<'_>]) -> Result<Vec<SurfaceSet>> {
        frames.iter().map(|f| self.encode(*f)).collect()
    }
}

/// Segments `frames` in batches of at most `batch` ([`SurfaceEncoder::encode_batch`]).
///
/// On failure the error comes with the index of the first frame of the batch that failed,
/// so a caller can say which input it was. A `batch` of 0 is taken as 1.
///
/// ```
/// use oct_acenet::{encode_all, PathSearchEncoder, PathSearchParams, data::Task};
/// let mut enc = PathSearchEncoder::new(PathSearchParams::default())?;
/// let frames: Vec<_> = (0..3).map(|s| Task::Oct.generate(128, 96, s).map(|g| g.image)).collect::<Result<_, _>>()?;
/// let views: Vec<_> = frames.iter().map(oct_core::FrameView::try_from).collect::<Result<_, _>>()?;
/// let sets = encode_all(&mut enc, &views, 2).map_err(|(_, e)| e)?;
/// assert_eq!(sets.len(), 3);
/// # Ok::<(), oct_acenet::Error>(())
/// ```
pub fn encode_all<E: SurfaceEncoder + ?Sized>(
    encoder: &mut E,
    frames: &[FrameView<'_>],
    batch: usize,
) -> std::result::Result<Vec<SurfaceSet>, (usize, Error)> {
    let batch = batch.max(1);
    let mut out = Vec::with_capacity(frames.len());
    for (c, chunk) in frames.chunks(batch).enumerate() {
        out.extend(encoder.encode_batch(chunk).map_err(|e| (c * batch, e))?);
    }
    Ok(out)
}

/// A segmentation and its quality ([`SurfaceEncoder::encode_scored`]).
#[derive(Debug, Clone)]
pub struct Scored {
    /// The surfaces.
    pub surfaces: SurfaceSet,
    /// The image evidence for them, if the set has a sheath and a tissue surface.
    pub quality: Option<quality::FrameQuality>,
}

impl<E: SurfaceEncoder + ?Sized> SurfaceEncoder for Box<E> {
    fn objects(&self) -> Vec<String> {
        (**self).objects()
    }
    fn encode(&mut self, frame: FrameView<'_>) -> Result<SurfaceSet> {
        (**self).encode(frame)
    }
    fn encode_scored(&mut self, frame: FrameView<'_>) -> Result<Scored> {
        (**self).encode_scored(frame)
    }
    fn encode_batch(&mut self, frames: &[FrameView<'_>]) -> Result<Vec<SurfaceSet>> {
        (**self).encode_batch(frames)
    }
}
