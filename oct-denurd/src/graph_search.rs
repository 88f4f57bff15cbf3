//! Relative warp estimation from a correlation matrix.
//!
//! [`GraphSearch`] is the classical baseline the thesis compares against (Abouei et al.
//! 2018): the continuous path through `M` with the highest total correlation, found by
//! dynamic programming with a bounded column step per row, closed across the 0/360 seam,
//! with sub-pixel refinement of the path column.

use oct_core::WarpVector;

use crate::{CorrelationMatrix, Error, Result};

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
pub trait WarpEstimator: Send + Sync {
    /// Estimates `P̄_k` from `M_k`.
    fn estimate(&self, m: &CorrelationMatrix) -> Result<WarpEstimate>;
}

/// Dynamic-programming path search through the correlation matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraphSearch {
    /// Largest column change between consecutive rows (default 1).
    pub max_step: usize,
    /// Rows of circular extension on each side used to close the path across the seam
    /// (default 128, at most half the rows).
    pub seam_margin: usize,
    /// Refine each path column with a parabola through its neighbours (default true).
    pub subpixel: bool,
}

impl Default for GraphSearch {
    fn default() -> Self {
        Self { max_step: 1, seam_margin: 128, subpixel: true }
    }
}

impl WarpEstimator for GraphSearch {
    fn estimate(&self, m: &CorrelationMatrix) -> Result<WarpEstimate> {
        let (n, w) = m.values.dim();
        if n < 2 || w == 0 {
            return Err(Error::param("correlation matrix", format!("{n}x{w}"), "needs at least 2 rows and 1 column"));
        }
        if self.max_step == 0 || self.max_step >= w.max(2) {
            return Err(Error::param("max_step", self.max_step, format!("must be in 1..{}", w.max(2))));
        }
        let vals = m.values.as_standard_layout();
        let v = vals.as_slice().expect("standard layout");
        if v.iter().any(|x| !x.is_finite()) {
            return Err(Error::NonFinite { what: "correlation matrix" });
        }
        // Rows k = 0 .. n + 2e of the extended sequence map to rows (k - e) mod n; the path
        // is taken from the middle n rows, so both ends of the circle sit inside a longer
        // continuous path.
        let e = self.seam_margin.min(n / 2);
        let len = n + 2 * e;
        let row = |k: usize| (k + n - e) % n;
        let s = self.max_step;
        let mut score = v[row(0) * w..row(0) * w + w].iter().map(|&x| x as f64).collect::<Vec<f64>>();
        let mut next = vec![0.0f64; w];
        let mut back = vec![0u8; len * w];
        for k in 1..len {
            let r = row(k);
            for j in 0..w {
                let (lo, hi) = (j.saturating_sub(s), (j + s).min(w - 1));
                let mut best = lo;
                for c in lo + 1..=hi {
                    if score[c] > score[best] || (score[c] == score[best] && c.abs_diff(j) < best.abs_diff(j)) {
                        best = c;
                    }
                }
                back[k * w + j] = (best + s - j) as u8;
                next[j] = score[best] + v[r * w + j] as f64;
            }
            std::mem::swap(&mut score, &mut next);
        }
        let mut j = (0..w).max_by(|&a, &b| score[a].total_cmp(&score[b])).unwrap_or(w / 2);
        let mut path = vec![0usize; len];
        for k in (0..len).rev() {
            path[k] = j;
            if k > 0 {
                j = j + back[k * w + j] as usize - s;
            }
        }
        let mut warp = vec![0.0f32; n];
        let mut quality = 0.0f64;
        for (k, &j) in path.iter().enumerate().skip(e).take(n) {
            let r = row(k);
            let rowv = &v[r * w..(r + 1) * w];
            let mut col = j as f32;
            if self.subpixel && j > 0 && j + 1 < w {
                let (l, c, rr) = (rowv[j - 1], rowv[j], rowv[j + 1]);
                let den = l - 2.0 * c + rr;
                if den < 0.0 {
                    col += (0.5 * (l - rr) / den).clamp(-0.5, 0.5);
                }
            }
            warp[r] = m.shift_of_column(col);
            quality += rowv[j] as f64;
        }
        Ok(WarpEstimate { warp: WarpVector::new(warp)?, quality: (quality / n as f64) as f32 })
    }
}
