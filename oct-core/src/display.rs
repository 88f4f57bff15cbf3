//! Display mapping: from f32 pixels to 8-bit grey levels for pictures.

use ndarray::{Array2, ArrayView2};

use crate::{Error, Result};

/// The intensity window that maps to 0..=255.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Window {
    /// Fixed limits `lo..hi` (after the optional log).
    Fixed(f32, f32),
    /// Percentiles of the (finite) pixels, e.g. `Percentile(0.5, 99.5)`.
    Percentile(f32, f32),
    /// The top `dB` decibels below the maximum (only meaningful with `log`).
    DynamicRange(f32),
}

/// A display mapping: optional log compression, then a window to 0..=255.
///
/// ```
/// use ndarray::array;
/// use oct_core::display::{DisplayMap, Window};
/// let map = DisplayMap { log: false, window: Window::Fixed(0.0, 1.0) };
/// let img = map.to_u8(array![[0.0f32, 0.5, 2.0]].view())?;
/// assert_eq!(img.into_raw_vec_and_offset().0, vec![0, 128, 255]);
/// # Ok::<(), oct_core::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisplayMap {
    /// Convert linear intensity to decibels (`10 log10`) first; non-positive values map to
    /// the bottom of the window.
    pub log: bool,
    /// The window.
    pub window: Window,
}

impl Default for DisplayMap {
    /// Percentile window 0.5 - 99.5 %, no log: right for already log-compressed frames.
    fn default() -> Self {
        Self { log: false, window: Window::Percentile(0.5, 99.5) }
    }
}

impl DisplayMap {
    /// Log-compressed display with `db` decibels of dynamic range (for linear intensity).
    pub fn log_range(db: f32) -> Self {
        Self { log: true, window: Window::DynamicRange(db) }
    }

    /// Maps `img` to 8-bit grey levels. Non-finite pixels become 0.
    pub fn to_u8(&self, img: ArrayView2<'_, f32>) -> Result<Array2<u8>> {
        let tr = |v: f32| if self.log { if v > 0.0 { 10.0 * v.log10() } else { f32::NEG_INFINITY } } else { v };
        let vals: Array2<f32> = img.mapv(tr);
        let (lo, hi) = self.limits(&vals)?;
        let span = if hi > lo { hi - lo } else { 1.0 };
        Ok(vals.mapv(|v| if v.is_nan() { 0 } else { (((v - lo) / span).clamp(0.0, 1.0) * 255.0).round() as u8 }))
    }

    fn limits(&self, vals: &Array2<f32>) -> Result<(f32, f32)> {
        let finite = || vals.iter().copied().filter(|v| v.is_finite());
        match self.window {
            Window::Fixed(lo, hi) => {
                if !(lo.is_finite() && hi.is_finite() && hi > lo) {
                    return Err(Error::param("Window::Fixed", format!("{lo}..{hi}"), "needs finite lo < hi"));
                }
                Ok((lo, hi))
            }
            Window::Percentile(p0, p1) => {
                if !(0.0..=100.0).contains(&p0) || !(0.0..=100.0).contains(&p1) || p0 >= p1 {
                    return Err(Error::param("Window::Percentile", format!("{p0}..{p1}"), "needs 0 <= lo < hi <= 100"));
                }
                let mut v: Vec<f32> = finite().collect();
                if v.is_empty() {
                    return Ok((0.0, 1.0));
                }
                v.sort_unstable_by(f32::total_cmp);
                let at = |p: f32| v[((p / 100.0) * (v.len() - 1) as f32).round() as usize];
                Ok((at(p0), at(p1)))
            }
            Window::DynamicRange(db) => {
                if !(db.is_finite() && db > 0.0) {
                    return Err(Error::param("Window::DynamicRange", db, "must be finite and positive"));
                }
                let hi = finite().fold(f32::NEG_INFINITY, f32::max);
                if !hi.is_finite() {
                    return Ok((0.0, 1.0));
                }
                Ok((hi - db, hi))
            }
        }
    }
}
