//! Cartesian frames resampled to polar around the catheter centre.

use ndarray::{Array2, ArrayView2, s};

use super::{CatheterCentre, DicomParams, find_catheter_centre};
use crate::{Error, PolarSampler, Result, ScanGeometry};

/// Resamples Cartesian frames to polar around the catheter centre.
pub(super) struct Resampler {
    sampler: PolarSampler,
    size: usize,
    /// The part of the frame inside the square (rows, columns) and where it lands there.
    rows: (usize, usize, usize),
    cols: (usize, usize, usize),
}

impl Resampler {
    /// The centre given in `opts`, checked, or found in the mean frame `mean()`.
    pub(super) fn centre(
        opts: &DicomParams,
        rows: usize,
        cols: usize,
        mean: impl FnOnce() -> Array2<f32>,
    ) -> Result<CatheterCentre> {
        Ok(match opts.centre {
            Some(c) => {
                if !(c[0].is_finite()
                    && c[1].is_finite()
                    && (0.0..cols as f64).contains(&c[0])
                    && (0.0..rows as f64).contains(&c[1]))
                {
                    return Err(Error::param(
                        "centre",
                        format!("[{}, {}]", c[0], c[1]),
                        format!("the catheter centre [column, row] must lie inside the {cols} x {rows} frame"),
                    ));
                }
                CatheterCentre { centre: c, sheath_radius: 0.0, spread: 0.0, coverage: 1.0, given: true }
            }
            None => find_catheter_centre(mean().view()),
        })
    }

    pub(super) fn new(centre: CatheterCentre, rows: usize, cols: usize, opts: &DicomParams) -> Result<Self> {
        let (cx, cy) = (centre.centre[0].round() as isize, centre.centre[1].round() as isize);
        // Depth: by default the distance to the farthest corner, so that nothing is lost.
        let depth = opts.depth.unwrap_or_else(|| {
            [(0, 0), (cols - 1, 0), (0, rows - 1), (cols - 1, rows - 1)]
                .iter()
                .map(|&(c, r)| ((c as f64 - cx as f64).hypot(r as f64 - cy as f64)).ceil() as usize)
                .max()
                .unwrap_or(2)
                .max(2)
        });
        if opts.n_alines < 4 {
            return Err(Error::param("n_alines", opts.n_alines, "at least 4 A-lines"));
        }
        // A square of side 2 depth + 1 centred on the catheter pixel: the sampler's radius
        // reaches its border at `depth` samples, (depth + 1/2) / depth pixels per sample.
        let half = depth;
        let size = 2 * half + 1;
        let geometry = ScanGeometry::builder(opts.n_alines, depth).output_size(size).build()?;
        // The part of the frame inside the square, and where it lands there (square index =
        // frame index - centre + half).
        let span = |centre: isize, len: usize| {
            let lo = (centre - half as isize).max(0);
            let hi = (centre + half as isize + 1).min(len as isize);
            (lo as usize, hi.max(lo) as usize, (lo - centre + half as isize) as usize)
        };
        Ok(Self { sampler: PolarSampler::new(geometry), size, rows: span(cy, rows), cols: span(cx, cols) })
    }

    /// Depth samples of the polar frames.
    pub(super) fn depth(&self) -> usize {
        self.sampler.geometry().depth()
    }

    /// One Cartesian frame as polar `(n_alines, depth)`.
    pub(super) fn convert(&self, frame: ArrayView2<'_, f32>) -> Result<Array2<f32>> {
        let ((r0, r1, sr), (c0, c1, sc)) = (self.rows, self.cols);
        let mut square = Array2::zeros((self.size, self.size));
        square.slice_mut(s![sr..sr + (r1 - r0), sc..sc + (c1 - c0)]).assign(&frame.slice(s![r0..r1, c0..c1]));
        self.sampler.convert(square.view())
    }
}
