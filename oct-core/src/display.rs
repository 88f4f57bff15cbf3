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

/// Three consecutive frames `k - 1`, `k`, `k + 1` of a polar stream, scan-converted to a
/// `side x side` picture and laid over each other as the red, green and blue channels (the
/// thesis' fig. 2.14): where the frames agree the picture is grey, where they moved it shows
/// colour fringes. Intensities are scaled by the whole stream's range.
///
/// Refuses a stream of fewer than 3 frames, a `k` without both neighbours, or a side below 8.
pub fn rgb_consecutive(stream: ndarray::ArrayView3<'_, f32>, k: usize, side: usize) -> Result<ndarray::Array3<u8>> {
    let n = stream.dim().0;
    if n < 3 || k == 0 || k + 1 >= n {
        return Err(Error::param(
            "k",
            k.to_string(),
            format!("1 to {} (a frame with both neighbours)", n.saturating_sub(2)),
        ));
    }
    if side < 8 {
        return Err(Error::param("side", side.to_string(), "at least 8 pixels"));
    }
    let lo = stream.iter().copied().filter(|v| v.is_finite()).fold(f32::INFINITY, f32::min);
    let hi = stream.iter().copied().filter(|v| v.is_finite()).fold(f32::NEG_INFINITY, f32::max);
    let at = |kk| stream.index_axis(ndarray::Axis(0), kk);
    rgb_frames([at(k - 1), at(k), at(k + 1)], (lo, hi), side)
}

/// [`rgb_consecutive`] of three frames `(n_alines, depth)` whose grey range `(lo, hi)` is
/// given (a long stream's, gathered while it passed): `lo` shows as 0 and `hi` as 255.
pub fn rgb_frames(frames: [ArrayView2<'_, f32>; 3], (lo, hi): (f32, f32), side: usize) -> Result<ndarray::Array3<u8>> {
    let (h, w) = frames[0].dim();
    if frames.iter().any(|f| f.dim() != (h, w)) {
        return Err(Error::param("frames", "three frames", "one size (A-lines x depth)"));
    }
    if side < 8 {
        return Err(Error::param("side", side.to_string(), "at least 8 pixels"));
    }
    let conv = crate::ScanConverter::new(crate::ScanGeometry::builder(h, w).output_size(side).build()?);
    let span = (hi - lo).max(1e-12);
    let mut rgb = ndarray::Array3::<u8>::zeros((side, side, 3));
    for (ch, f) in frames.into_iter().enumerate() {
        let cart = conv.convert(f)?;
        let to = |v: f32| (((v - lo) / span).clamp(0.0, 1.0) * 255.0) as u8;
        rgb.slice_mut(ndarray::s![.., .., ch]).assign(&cart.mapv(to));
    }
    Ok(rgb)
}

/// Colour-blind-safe colours (Okabe-Ito) for the objects of a [`surface_overlay`], in
/// object order, repeating after six: blue, vermillion, bluish green, reddish purple,
/// orange, sky blue.
pub const PALETTE: [[u8; 3]; 6] =
    [[0, 114, 178], [213, 94, 0], [0, 158, 115], [204, 121, 167], [230, 159, 0], [86, 180, 233]];

/// A polar frame with its surfaces drawn over it, as one RGB picture `side` high: on the
/// left the polar view (A-lines across, resampled to `side` columns; depth down), on the
/// right the Cartesian view, `gap` white columns between. Each object `j` is drawn in
/// `PALETTE[j % 6]` where its presence is at least `threshold`: the upper boundary solid,
/// the lower one dotted (every third A-line). Grey levels are the frame's values on
/// `0..=1`, clamped.
///
/// Refuses a set whose A-lines differ from the frame's, a non-finite threshold, or a side
/// below 8.
pub fn surface_overlay(
    frame: ArrayView2<'_, f32>,
    set: &crate::SurfaceSet,
    side: usize,
    gap: usize,
    threshold: f32,
) -> Result<ndarray::Array3<u8>> {
    let (na, nd) = frame.dim();
    if side < 8 {
        return Err(Error::param("side", side.to_string(), "at least 8 pixels"));
    }
    if !threshold.is_finite() {
        return Err(Error::param("threshold", threshold, "a finite presence threshold"));
    }
    if set.n_alines() != na {
        return Err(Error::ShapeMismatch {
            what: "surface set A-lines against the frame",
            expected: vec![na],
            got: vec![set.n_alines()],
        });
    }
    let geo = crate::ScanGeometry::builder(na, nd).output_size(side).build()?;
    let width = 2 * side + gap;
    let mut rgb = ndarray::Array3::<u8>::from_elem((side, width, 3), 255);
    let grey = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    for y in 0..side {
        let d = y * nd / side;
        for x in 0..side {
            rgb.slice_mut(ndarray::s![y, x, ..]).fill(grey(frame[[x * na / side, d]]));
        }
    }
    for row in 0..side {
        for col in 0..side {
            let (a, d) = geo.cartesian_to_polar(col as f64, row as f64);
            if (0.0..nd as f64).contains(&d) {
                let v = grey(frame[[(a as usize).min(na - 1), d as usize]]);
                rgb.slice_mut(ndarray::s![row, side + gap + col, ..]).fill(v);
            }
        }
    }
    let mut dot = |x: f64, y: f64, c: [u8; 3]| {
        let (x, y) = (x.round() as i64, y.round() as i64);
        for (dx, dy) in [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)] {
            let (px, py) = (x + dx, y + dy);
            if px >= 0 && py >= 0 && (px as usize) < width && (py as usize) < side {
                rgb.slice_mut(ndarray::s![py as usize, px as usize, ..]).assign(&ndarray::ArrayView1::from(&c));
            }
        }
    };
    for (j, s) in set.surfaces().iter().enumerate() {
        let c = PALETTE[j % PALETTE.len()];
        for i in 0..na {
            if s.presence()[i] < threshold {
                continue;
            }
            for (k, depth) in [s.upper()[i], s.lower()[i]].into_iter().enumerate() {
                if k == 1 && i % 3 != 0 {
                    continue;
                }
                dot(i as f64 * side as f64 / na as f64, f64::from(depth) * side as f64 / nd as f64, c);
                let (cc, rr) = geo.polar_to_cartesian(i as f64, f64::from(depth));
                dot((side + gap) as f64 + cc, rr, c);
            }
        }
    }
    Ok(rgb)
}
