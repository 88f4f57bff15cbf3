//! Polar <-> Cartesian scan conversion for rotational OCT / IVUS.
//!
//! Geometry (see `docs/architecture.md`): A-line `i` points at angle
//! `theta = 2 pi i / n_alines`, measured from the +x (column) axis towards +y (row, down
//! the image), i.e. clockwise on screen. Depth sample `d` lies at radius
//! `rho = (d - depth_start + probe_offset) * scale` Cartesian pixels from the image centre
//! `c = (size - 1) / 2`, where `scale = (size / 2) / (depth_end - depth_start + probe_offset)`
//! so the last shown depth reaches the image border. Pixel centres are at integer
//! `(col, row)` coordinates.
//!
//! [`ScanGeometry`] converts single points and contours exactly (both ways);
//! [`ScanConverter`] and [`PolarSampler`] precompute bilinear tables for whole images.

use ndarray::{Array2, ArrayView2, ArrayViewMut2};
use rayon::prelude::*;

use crate::frame::check_depth_range;
use crate::{Error, Result};

/// Largest polar axis accepted (the tables store 32-bit offsets into the padded frame).
pub const MAX_AXIS: usize = u16::MAX as usize;

/// The mapping between polar `(aline, depth)` and Cartesian `(col, row)` coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanGeometry {
    n_alines: usize,
    depth: usize,
    depth_start: usize,
    depth_end: usize,
    probe_offset: f64,
    size: usize,
}

/// Builder for [`ScanGeometry`]: polar shape, output size, depth range, probe offset.
#[derive(Debug, Clone)]
pub struct ScanGeometryBuilder {
    n_alines: usize,
    depth: usize,
    size: usize,
    range: Option<(usize, usize)>,
    probe_offset: f64,
}

impl ScanGeometryBuilder {
    /// Cartesian output is `size x size` pixels (default 1024).
    pub fn output_size(mut self, size: usize) -> Self {
        self.size = size;
        self
    }

    /// Show only depth samples `start..end` (default: all).
    pub fn depth_range(mut self, start: usize, end: usize) -> Self {
        self.range = Some((start, end));
        self
    }

    /// Radius, in depth samples, of the first shown sample (default 0: the probe axis).
    /// A positive offset leaves an empty disc at the centre, as for a probe whose first
    /// sample lies outside its axis.
    pub fn probe_offset(mut self, offset: f64) -> Self {
        self.probe_offset = offset;
        self
    }

    /// Validates and builds.
    pub fn build(self) -> Result<ScanGeometry> {
        let (start, end) = self.range.unwrap_or((0, self.depth));
        if self.n_alines == 0 || self.n_alines > MAX_AXIS {
            return Err(Error::param("n_alines", self.n_alines, format!("must be in 1..={MAX_AXIS}")));
        }
        if self.depth == 0 || self.depth > MAX_AXIS {
            return Err(Error::param("depth", self.depth, format!("must be in 1..={MAX_AXIS}")));
        }
        if (self.n_alines + 1) * (self.depth + 1) >= u32::MAX as usize {
            return Err(Error::param("n_alines x depth", self.n_alines * self.depth, "frame too large for the tables"));
        }
        check_depth_range(start, end, self.depth)?;
        if !(2..=16384).contains(&self.size) {
            return Err(Error::param("output_size", self.size, "must be in 2..=16384"));
        }
        if !self.probe_offset.is_finite() || self.probe_offset < 0.0 || self.probe_offset > 1e6 {
            return Err(Error::param("probe_offset", self.probe_offset, "must be finite, >= 0 and <= 1e6"));
        }
        Ok(ScanGeometry {
            n_alines: self.n_alines,
            depth: self.depth,
            depth_start: start,
            depth_end: end,
            probe_offset: self.probe_offset,
            size: self.size,
        })
    }
}

impl ScanGeometry {
    /// Starts a builder for frames of shape `(n_alines, depth)`.
    ///
    /// ```
    /// use oct_core::ScanGeometry;
    /// let g = ScanGeometry::builder(832, 512).output_size(1024).build()?;
    /// let (c, r) = g.polar_to_cartesian(208.0, 256.0); // a quarter turn: straight down
    /// let (a, d) = g.cartesian_to_polar(c, r);
    /// assert!((a - 208.0).abs() < 1e-9 && (d - 256.0).abs() < 1e-9);
    /// # Ok::<(), oct_core::Error>(())
    /// ```
    pub fn builder(n_alines: usize, depth: usize) -> ScanGeometryBuilder {
        ScanGeometryBuilder { n_alines, depth, size: 1024, range: None, probe_offset: 0.0 }
    }

    /// Number of A-lines of the polar side.
    pub fn n_alines(&self) -> usize {
        self.n_alines
    }
    /// Depth samples of the polar side.
    pub fn depth(&self) -> usize {
        self.depth
    }
    /// Side of the square Cartesian image.
    pub fn size(&self) -> usize {
        self.size
    }
    /// The shown depth range `start..end`.
    pub fn depth_range(&self) -> (usize, usize) {
        (self.depth_start, self.depth_end)
    }

    /// Cartesian pixels per depth sample.
    pub fn scale(&self) -> f64 {
        (self.size as f64 / 2.0) / ((self.depth_end - self.depth_start) as f64 + self.probe_offset)
    }

    fn centre(&self) -> f64 {
        (self.size as f64 - 1.0) / 2.0
    }

    /// Polar `(aline, depth)` (fractional allowed) to Cartesian `(col, row)`.
    pub fn polar_to_cartesian(&self, aline: f64, depth: f64) -> (f64, f64) {
        let theta = std::f64::consts::TAU * aline / self.n_alines as f64;
        let rho = (depth - self.depth_start as f64 + self.probe_offset) * self.scale();
        let c = self.centre();
        (c + rho * theta.cos(), c + rho * theta.sin())
    }

    /// Cartesian `(col, row)` to polar `(aline, depth)`; the A-line is in `[0, n_alines)`.
    /// The centre pixel maps to A-line 0. Depths outside the shown range are returned as
    /// they are (they may be negative); callers decide whether to keep them.
    pub fn cartesian_to_polar(&self, col: f64, row: f64) -> (f64, f64) {
        let c = self.centre();
        let (x, y) = (col - c, row - c);
        let n = self.n_alines as f64;
        let theta = y.atan2(x).rem_euclid(std::f64::consts::TAU);
        let aline = (theta / std::f64::consts::TAU * n).rem_euclid(n);
        let depth = x.hypot(y) / self.scale() - self.probe_offset + self.depth_start as f64;
        (aline, depth)
    }

    /// Converts a Cartesian contour (`[col, row]` points) to polar `[aline, depth]` points.
    pub fn contour_to_polar(&self, contour: &[[f64; 2]]) -> Vec<[f64; 2]> {
        contour
            .iter()
            .map(|&[c, r]| {
                let (a, d) = self.cartesian_to_polar(c, r);
                [a, d]
            })
            .collect()
    }

    /// Converts a polar contour (`[aline, depth]` points) to Cartesian `[col, row]` points.
    pub fn contour_to_cartesian(&self, contour: &[[f64; 2]]) -> Vec<[f64; 2]> {
        contour
            .iter()
            .map(|&[a, d]| {
                let (c, r) = self.polar_to_cartesian(a, d);
                [c, r]
            })
            .collect()
    }
}

/// One bilinear tap: flat index of the top-left source pixel in the padded source (see
/// [`Table::run`]) and 16-bit fixed-point weights along rows and columns.
#[derive(Debug, Clone, Copy)]
struct Tap {
    idx: u32,
    fr: u16,
    fc: u16,
}

const W1: f32 = 65536.0;

impl Tap {
    const OUT: Tap = Tap { idx: u32::MAX, fr: 0, fc: 0 };

    fn new(r: f64, c: f64, padded_cols: usize) -> Tap {
        let (r0, c0) = (r.floor(), c.floor());
        // Weights in 1/65536 units; 65535 at most so that they fit (error < 2e-5).
        let q = |f: f64| ((f * W1 as f64).round() as u32).min(65535) as u16;
        Tap { idx: (r0 as usize * padded_cols + c0 as usize) as u32, fr: q(r - r0), fc: q(c - c0) }
    }
}

/// A precomputed bilinear resampling table from one grid to another.
///
/// The source is copied into a padded buffer with one extra row (row 0 again when rows wrap,
/// the last row again otherwise) and one extra column (the last column again), so every tap
/// reads its four neighbours at fixed offsets without branches.
#[derive(Debug, Clone)]
struct Table {
    taps: Vec<Tap>,
    /// Per output row: first column with a tap, number of taps, offset in `taps`.
    rows: Vec<(u32, u32, u32)>,
    out_cols: usize,
    src_rows: usize,
    src_cols: usize,
    wrap_rows: bool,
}

impl Table {
    fn padded(&self, src: ArrayView2<'_, f32>) -> Vec<f32> {
        let (rows, cols) = (self.src_rows, self.src_cols);
        let pc = cols + 1;
        let mut p = vec![0.0f32; (rows + 1) * pc];
        for (r, row) in src.outer_iter().enumerate() {
            let dst = &mut p[r * pc..(r + 1) * pc];
            match row.as_slice() {
                Some(s) => dst[..cols].copy_from_slice(s),
                None => dst[..cols].iter_mut().zip(row.iter()).for_each(|(d, &v)| *d = v),
            }
            dst[cols] = dst[cols - 1];
        }
        let extra = if self.wrap_rows { 0 } else { rows - 1 };
        p.copy_within(extra * pc..(extra + 1) * pc, rows * pc);
        p
    }

    fn run(&self, src: ArrayView2<'_, f32>, mut out: ArrayViewMut2<'_, f32>, fill: f32) -> Result<()> {
        if src.dim() != (self.src_rows, self.src_cols) {
            return Err(Error::ShapeMismatch {
                what: "converter input",
                expected: vec![self.src_rows, self.src_cols],
                got: src.shape().to_vec(),
            });
        }
        if out.dim() != (self.rows.len(), self.out_cols) {
            return Err(Error::ShapeMismatch {
                what: "converter output",
                expected: vec![self.rows.len(), self.out_cols],
                got: out.shape().to_vec(),
            });
        }
        if !out.is_standard_layout() {
            let mut tmp = Array2::zeros(out.dim());
            self.run(src, tmp.view_mut(), fill)?;
            out.assign(&tmp);
            return Ok(());
        }
        let p = self.padded(src);
        let stride = self.src_cols + 1;
        let work = |(r, mut orow): (usize, ndarray::ArrayViewMut1<'_, f32>)| {
            let o = orow.as_slice_mut().expect("standard layout checked above");
            let (first, count, off) = self.rows[r];
            let (first, count, off) = (first as usize, count as usize, off as usize);
            let taps = &self.taps[off..off + count];
            o[..first].fill(fill);
            for (v, t) in o[first..first + count].iter_mut().zip(taps) {
                *v = if t.idx == u32::MAX {
                    fill
                } else {
                    let i = t.idx as usize;
                    let (fr, fc) = (t.fr as f32 * (1.0 / W1), t.fc as f32 * (1.0 / W1));
                    let top = p[i] + (p[i + 1] - p[i]) * fc;
                    let bot = p[i + stride] + (p[i + stride + 1] - p[i + stride]) * fc;
                    top + (bot - top) * fr
                };
            }
            o[first + count..].fill(fill);
        };
        if self.taps.len() > 1 << 16 {
            out.outer_iter_mut().into_par_iter().enumerate().for_each(work);
        } else {
            out.outer_iter_mut().enumerate().for_each(work);
        }
        Ok(())
    }
}

/// Builds a table for an `out_rows x out_cols` grid where `map(row, col)` gives the source
/// `(row, col)` to sample, or `None` outside the source.
fn build_table(
    out_rows: usize,
    out_cols: usize,
    src_rows: usize,
    src_cols: usize,
    wrap_rows: bool,
    map: impl Fn(usize, usize) -> Option<(f64, f64)> + Sync,
) -> Table {
    let per_row: Vec<(usize, Vec<Tap>)> = (0..out_rows)
        .into_par_iter()
        .map(|r| {
            let taps: Vec<Option<Tap>> =
                (0..out_cols).map(|c| map(r, c).map(|(a, b)| Tap::new(a, b, src_cols + 1))).collect();
            let first = taps.iter().position(Option::is_some);
            match first {
                None => (0, Vec::new()),
                Some(f) => {
                    let last = taps.iter().rposition(Option::is_some).unwrap_or(f);
                    (f, taps[f..=last].iter().map(|t| t.unwrap_or(Tap::OUT)).collect())
                }
            }
        })
        .collect();
    let mut taps = Vec::new();
    let mut rows = Vec::with_capacity(out_rows);
    for (first, t) in per_row {
        rows.push((first as u32, t.len() as u32, taps.len() as u32));
        taps.extend(t);
    }
    Table { taps, rows, out_cols, src_rows, src_cols, wrap_rows }
}

/// Reusable polar -> Cartesian scan converter (bilinear, circular in angle).
///
/// Building it precomputes one tap per output pixel (8 bytes each); converting is then a
/// gather and two blends per pixel, split over output rows with rayon.
///
/// ```
/// use ndarray::Array2;
/// use oct_core::{ScanConverter, ScanGeometry};
/// let conv = ScanConverter::new(ScanGeometry::builder(64, 32).output_size(128).build()?);
/// let cart = conv.convert(Array2::from_elem((64, 32), 1.0f32).view())?;
/// assert_eq!(cart.dim(), (128, 128));
/// assert_eq!(cart[[64, 64]], 1.0);  // inside the disc
/// assert_eq!(cart[[0, 0]], 0.0);    // corner: outside the field of view
/// # Ok::<(), oct_core::Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct ScanConverter {
    geometry: ScanGeometry,
    table: Table,
    fill: f32,
}

impl ScanConverter {
    /// Precomputes the table for `geometry`.
    pub fn new(geometry: ScanGeometry) -> Self {
        let g = geometry;
        let (d0, d1) = (g.depth_start as f64, g.depth_end as f64);
        let table = build_table(g.size, g.size, g.n_alines, g.depth, true, |r, c| {
            let (a, d) = g.cartesian_to_polar(c as f64, r as f64);
            // Bilinear support: the last shown sample is d1 - 1; allow half a pixel beyond
            // it (clamped) so the disc edge is not ragged.
            (d >= d0 && d <= d1 - 0.5).then(|| (a, d.min(d1 - 1.0)))
        });
        Self { geometry, table, fill: 0.0 }
    }

    /// Value written outside the field of view (default 0).
    pub fn with_fill(mut self, fill: f32) -> Self {
        self.fill = fill;
        self
    }

    /// The geometry this converter was built for.
    pub fn geometry(&self) -> &ScanGeometry {
        &self.geometry
    }

    /// Converts a polar frame `(n_alines, depth)` into a new `size x size` image.
    pub fn convert(&self, polar: ArrayView2<'_, f32>) -> Result<Array2<f32>> {
        let mut out = Array2::zeros((self.geometry.size, self.geometry.size));
        self.convert_into(polar, out.view_mut())?;
        Ok(out)
    }

    /// Converts into a caller-owned `size x size` buffer (no allocation).
    pub fn convert_into(&self, polar: ArrayView2<'_, f32>, out: ArrayViewMut2<'_, f32>) -> Result<()> {
        self.table.run(polar, out, self.fill)
    }
}

/// Reusable Cartesian -> polar resampler for images (e.g. annotation masks drawn in
/// Cartesian views), the inverse of [`ScanConverter`] up to interpolation.
#[derive(Debug, Clone)]
pub struct PolarSampler {
    geometry: ScanGeometry,
    table: Table,
    fill: f32,
}

impl PolarSampler {
    /// Precomputes the table for `geometry` (polar output `(n_alines, depth)`; depths
    /// outside the geometry's shown range get the fill value).
    pub fn new(geometry: ScanGeometry) -> Self {
        let g = geometry;
        let max = g.size as f64 - 1.0;
        let table = build_table(g.n_alines, g.depth, g.size, g.size, false, |a, d| {
            if d < g.depth_start || d >= g.depth_end {
                return None;
            }
            let (c, r) = g.polar_to_cartesian(a as f64, d as f64);
            (r >= 0.0 && c >= 0.0 && r <= max && c <= max).then_some((r, c))
        });
        Self { geometry, table, fill: 0.0 }
    }

    /// Value written where the polar pixel has no Cartesian source (default 0).
    pub fn with_fill(mut self, fill: f32) -> Self {
        self.fill = fill;
        self
    }

    /// The geometry this sampler was built for.
    pub fn geometry(&self) -> &ScanGeometry {
        &self.geometry
    }

    /// Resamples a `size x size` Cartesian image into a polar `(n_alines, depth)` frame.
    pub fn convert(&self, cartesian: ArrayView2<'_, f32>) -> Result<Array2<f32>> {
        let mut out = Array2::zeros((self.geometry.n_alines, self.geometry.depth));
        self.table.run(cartesian, out.view_mut(), self.fill)?;
        Ok(out)
    }
}
