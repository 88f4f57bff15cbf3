//! Relative warp estimation from a correlation matrix.
//!
//! [`GraphSearch`] is the classical baseline the thesis compares against (Abouei et al.
//! 2018): the continuous path through `M` with the highest total correlation, found by
//! dynamic programming with a bounded column step per row, closed across the 0/360 seam,
//! with sub-pixel refinement of the path column.

use oct_core::WarpVector;
use oct_core::params::{Check, Checked};
use oct_core::path::{CircularPathSearch, parabolic_offset};

use crate::{CorrelationMatrix, Error, Result, WarpEstimate, WarpEstimator};

/// The settings of a [`GraphSearch`] (plain data; [`GraphSearchParams::check`] gives the
/// checked copy a [`GraphSearch`] keeps).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GraphSearchParams {
    /// Largest column change between consecutive rows (default 1; at least 1, and below the
    /// matrix's window, which is checked per matrix).
    pub max_step: usize,
    /// Rows of circular extension on each side used to close the path across the seam
    /// (default 128; at most half the rows are used).
    pub seam_margin: usize,
    /// Refine each path column with a parabola through its neighbours (default true).
    pub subpixel: bool,
}

impl Default for GraphSearchParams {
    fn default() -> Self {
        Self { max_step: 1, seam_margin: 128, subpixel: true }
    }
}

impl GraphSearchParams {
    /// Checks the values that do not depend on the matrix (`max_step` at least 1).
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }
}

impl Check for GraphSearchParams {
    type Error = Error;

    fn check_values(&self) -> Result<()> {
        if self.max_step == 0 {
            return Err(Error::param("max_step", self.max_step, "must be at least 1"));
        }
        Ok(())
    }
}

/// Dynamic-programming path search through the correlation matrix.
///
/// ```
/// use oct_denurd::{GraphSearch, GraphSearchParams};
/// let gs = GraphSearch::new(GraphSearchParams { max_step: 2, ..Default::default() })?;
/// assert_eq!(gs.params().max_step, 2);
/// assert!(GraphSearch::new(GraphSearchParams { max_step: 0, ..Default::default() }).is_err());
/// # Ok::<(), oct_denurd::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraphSearch {
    params: Checked<GraphSearchParams>,
}

impl GraphSearch {
    /// The path search with `params` (checked here; `max_step` below the window per matrix).
    pub fn new(params: GraphSearchParams) -> Result<Self> {
        Ok(Self { params: params.check()? })
    }

    /// The settings.
    pub fn params(&self) -> GraphSearchParams {
        *self.params
    }
}

impl Default for GraphSearch {
    /// [`GraphSearchParams::default`]: step 1, seam margin 128, sub-pixel refinement.
    fn default() -> Self {
        Self::new(GraphSearchParams::default()).expect("the default parameters pass their check")
    }
}

impl WarpEstimator for GraphSearch {
    fn estimate(&mut self, m: &CorrelationMatrix) -> Result<WarpEstimate> {
        let (n, w) = m.values.dim();
        if n < 2 || w == 0 {
            return Err(Error::param("correlation matrix", format!("{n}x{w}"), "needs at least 2 rows and 1 column"));
        }
        let p = *self.params;
        if p.max_step >= w.max(2) {
            return Err(Error::param("max_step", p.max_step, format!("must be in 1..{}", w.max(2))));
        }
        // Finite by construction (`CorrelationMatrix::new`): no scan here.
        let vals = m.values.as_standard_layout();
        let v = vals.as_slice().expect("standard layout");
        // The path of highest total correlation, by the workspace's one circular path
        // search (oct_core::path), unrolled by `seam_margin` rows (at most half the rows) on
        // each side so it closes across the seam.
        let search = CircularPathSearch {
            max_step: p.max_step,
            step_cost: 0.0,
            seam_margin: p.seam_margin.min(n / 2),
            absent_cost: None,
            jump_cost: None,
        };
        let path = search.solve_max(vals.view())?.states;
        let mut warp = vec![0.0f32; n];
        let mut quality = 0.0f64;
        for (r, &j) in path.iter().enumerate() {
            let rowv = &v[r * w..(r + 1) * w];
            let mut col = j as f32;
            if p.subpixel && j > 0 && j + 1 < w {
                col += parabolic_offset(rowv[j - 1], rowv[j], rowv[j + 1]);
            }
            warp[r] = m.shift_of_column(col);
            quality += rowv[j] as f64;
        }
        Ok(WarpEstimate { warp: WarpVector::new(warp)?, quality: (quality / n as f64) as f32 })
    }
}
