//! A learned encoder refined by the classical path search.

use oct_core::{FrameView, SurfaceSet};

use super::{PathSearchEncoder, PathSearchParams};
use crate::metrics::SheathTissue;
use crate::{Error, Result, SurfaceEncoder};

/// A learned encoder refined by the classical path search: the learned result is the
/// prior, [`PathSearchEncoder::encode_guided`] finds the edges within `corridor` px of it.
/// Objects: `sheath` and `tissue`, as [`PathSearchEncoder`].
///
/// ```no_run
/// # #[cfg(feature = "nn")] {
/// use oct_acenet::{AceNetEncoder, GuidedEncoder, PathSearchParams, SurfaceEncoder};
/// let mut enc = GuidedEncoder::new(AceNetEncoder::shipped_catheter()?, PathSearchParams::default(), 16)?;
/// # let frame = ndarray::Array2::<f32>::zeros((512, 512));
/// let s = enc.encode(oct_core::FrameView::try_from(&frame)?)?;
/// # }
/// # Ok::<(), oct_acenet::Error>(())
/// ```
pub struct GuidedEncoder<E> {
    prior: E,
    search: PathSearchEncoder,
    corridor: usize,
}

impl<E: SurfaceEncoder> GuidedEncoder<E> {
    /// Wraps `prior` (an encoder whose result has a sheath and a tissue surface, see
    /// [`SheathTissue::from_set`]) with a path search of `params` confined to `corridor` px.
    pub fn new(prior: E, params: PathSearchParams, corridor: usize) -> Result<Self> {
        if corridor == 0 {
            return Err(Error::InvalidParameter {
                name: "corridor",
                value: "0".into(),
                expected: "must be >= 1 px".into(),
            });
        }
        Ok(Self { prior, search: PathSearchEncoder::new(params)?, corridor })
    }

    /// The wrapped encoder.
    pub fn prior(&mut self) -> &mut E {
        &mut self.prior
    }
}

impl<E: SurfaceEncoder> SurfaceEncoder for GuidedEncoder<E> {
    fn objects(&self) -> Vec<String> {
        vec!["sheath".into(), "tissue".into()]
    }

    fn encode(&mut self, frame: FrameView<'_>) -> Result<SurfaceSet> {
        let prior = self.prior.encode(frame)?;
        let st = SheathTissue::from_set(&prior).ok_or(Error::InvalidParameter {
            name: "prior",
            value: format!("{:?}", self.prior.objects()),
            expected: "the prior encoder gives no sheath and tissue (or mucosa) surface".into(),
        })?;
        self.search.encode_guided(frame, &st, self.corridor)
    }
}
