//! The A-line coordinate encoding (sec. 3.3.5): an object's polar mask, a polygon drawn on
//! the Cartesian image, or an open contour -> per A-line an upper and a lower boundary and
//! a presence, and back to masks ([`oct_core::Surface::mask`]).
//!
//! An object is encoded by the first and the last of its pixels along each A-line, so any
//! object whose pixels form one interval along every A-line (star-shaped about the probe
//! axis, arcs, layers) round-trips exactly; an A-line the object does not cross has
//! presence 0 (guide-wire shadow, calcium arcs). Objects leaving the field of view keep
//! their visible boundary (the lower boundary is then the last depth sample).

use ndarray::{Array2, ArrayView2};
use oct_core::{ScanGeometry, Surface};

use crate::{Error, Result};

/// Encodes a polar mask `(n_alines, depth)` of one object.
///
/// ```
/// use ndarray::Array2;
/// use oct_acenet::encoding::encode_mask;
/// let mask = Array2::from_shape_fn((8, 20), |(i, d)| i < 4 && (5..=9).contains(&d));
/// let s = encode_mask(mask.view(), "lumen")?;
/// assert_eq!((s.upper()[0], s.lower()[0]), (5.0, 9.0));
/// assert!(!s.is_present(6));
/// assert_eq!(s.mask(20), mask);
/// # Ok::<(), oct_acenet::Error>(())
/// ```
pub fn encode_mask(mask: ArrayView2<'_, bool>, name: &str) -> Result<Surface> {
    let (n, depth) = mask.dim();
    if n == 0 || depth == 0 {
        return Err(Error::FrameShape { got: (n, depth), reason: "the mask is empty".into() });
    }
    let last = (depth - 1) as f32;
    let mut upper = vec![last; n];
    let mut lower = vec![last; n];
    let mut presence = vec![0.0; n];
    for (i, row) in mask.rows().into_iter().enumerate() {
        let first = row.iter().position(|&m| m);
        if let Some(a) = first {
            let b = row.iter().rposition(|&m| m).expect("a first pixel exists");
            upper[i] = a as f32;
            lower[i] = b as f32;
            presence[i] = 1.0;
        }
    }
    Ok(Surface::new(name, upper, lower, presence)?)
}

/// Polar mask of a closed polygon drawn on the Cartesian image of `geometry` (points as
/// `[col, row]` pixels): a polar pixel belongs to the object when its centre, mapped to the
/// Cartesian image, lies inside the polygon (even-odd rule), to within a quarter pixel.
pub fn polygon_mask(polygon: &[[f64; 2]], geometry: &ScanGeometry) -> Result<Array2<bool>> {
    polygons_mask(&[polygon], geometry)
}

/// Cells per Cartesian pixel along each axis of the coverage raster.
const SUPERSAMPLE: usize = 4;

/// Most polygon-edge / scanline crossings one mask may cost (a hostile zig-zag polygon
/// whose edges each span the whole image would otherwise cost vertices x rows).
pub const MAX_CROSSINGS: usize = 1 << 26;

/// Polar mask of the union of closed polygons (each by the even-odd rule), like
/// [`polygon_mask`]. The cost is linear in the raster's cells plus the edges' scanline
/// crossings (a scanline fill on a raster of 4 x 4 cells per Cartesian pixel, then one
/// lookup per polar pixel), never pixels x vertices; more than [`MAX_CROSSINGS`]
/// crossings is refused.
pub fn polygons_mask(polygons: &[&[[f64; 2]]], geometry: &ScanGeometry) -> Result<Array2<bool>> {
    let size = geometry.size();
    for p in polygons {
        check_points(p, 3, size)?;
    }
    let s = SUPERSAMPLE as f64;
    let cells = size * SUPERSAMPLE;
    // Row (cell centre y_r = (r + 0.5) / s - 0.5) -> first row whose centre is >= y.
    let first_row = |y: f64| (((y + 0.5) * s - 0.5).ceil().max(0.0) as usize).min(cells);
    let mut crossings: Vec<(u32, f64)> = Vec::new();
    let mut diff = vec![0i32; cells * (cells + 1)];
    for poly in polygons {
        crossings.clear();
        let mut j = poly.len() - 1;
        for i in 0..poly.len() {
            let ([xi, yi], [xj, yj]) = (poly[i], poly[j]);
            j = i;
            if yi == yj {
                continue;
            }
            // Rows with min <= y_r < max, as the even-odd test `(yi > y) != (yj > y)`.
            let (r0, r1) = (first_row(yi.min(yj)), first_row(yi.max(yj)));
            if crossings.len() + (r1 - r0) > MAX_CROSSINGS {
                return Err(Error::InvalidParameter {
                    name: "polygon",
                    value: format!("{} vertices", poly.len()),
                    expected: "its edges cross more than 2^26 scanlines: too complex to fill".into(),
                });
            }
            for r in r0..r1 {
                let y = (r as f64 + 0.5) / s - 0.5;
                crossings.push((r as u32, xi + (y - yi) * (xj - xi) / (yj - yi)));
            }
        }
        crossings.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
        for row in crossings.chunk_by(|a, b| a.0 == b.0) {
            let r = row[0].0 as usize;
            for pair in row.chunks_exact(2) {
                // Cells whose centre x_c satisfies x_a <= x_c < x_b.
                let (c0, c1) = (first_row(pair[0].1), first_row(pair[1].1));
                if c0 < c1 {
                    diff[r * (cells + 1) + c0] += 1;
                    diff[r * (cells + 1) + c1] -= 1;
                }
            }
        }
    }
    let mut covered = vec![false; cells * cells];
    for r in 0..cells {
        let mut acc = 0i32;
        for c in 0..cells {
            acc += diff[r * (cells + 1) + c];
            covered[r * cells + c] = acc > 0;
        }
    }
    let (n, depth) = (geometry.n_alines(), geometry.depth());
    let cell = |v: f64| {
        let k = ((v + 0.5) * s - 0.5).round();
        (k >= 0.0 && k < cells as f64).then_some(k as usize)
    };
    Ok(Array2::from_shape_fn((n, depth), |(i, d)| {
        let (x, y) = geometry.polar_to_cartesian(i as f64, d as f64);
        match (cell(x), cell(y)) {
            (Some(c), Some(r)) => covered[r * cells + c],
            _ => false,
        }
    }))
}

/// Encodes a closed polygon drawn on the Cartesian image.
pub fn encode_polygon(polygon: &[[f64; 2]], geometry: &ScanGeometry, name: &str) -> Result<Surface> {
    encode_mask(polygon_mask(polygon, geometry)?.view(), name)
}

/// Encodes an open contour (a boundary such as a tissue surface, drawn as a polyline on the
/// Cartesian image) as a boundary-only object (`upper = lower`): on each A-line the
/// nearest crossing of the contour; presence 0 where the contour does not cross.
pub fn encode_polyline(polyline: &[[f64; 2]], geometry: &ScanGeometry, name: &str) -> Result<Surface> {
    check_points(polyline, 2, geometry.size())?;
    let n = geometry.n_alines();
    let depth = geometry.depth();
    let last = (depth - 1) as f32;
    // Vertices in polar (A-line, depth), A-line angles unwrapped along the contour.
    let polar = geometry.contour_to_polar(polyline);
    let mut pts: Vec<[f64; 2]> = Vec::with_capacity(polar.len());
    for p in polar {
        let mut a = p[0];
        if let Some(prev) = pts.last() {
            let nf = n as f64;
            while a - prev[0] > nf / 2.0 {
                a -= nf;
            }
            while prev[0] - a > nf / 2.0 {
                a += nf;
            }
        }
        pts.push([a, p[1]]);
    }
    let mut best = vec![f64::INFINITY; n];
    for w in pts.windows(2) {
        let ([a0, d0], [a1, d1]) = (w[0], w[1]);
        let (lo, hi) = if a0 <= a1 { (a0, a1) } else { (a1, a0) };
        let mut k = lo.ceil();
        while k <= hi {
            let t = if a1 == a0 { 0.0 } else { (k - a0) / (a1 - a0) };
            let d = d0 + t * (d1 - d0);
            let i = (k as i64).rem_euclid(n as i64) as usize;
            if d >= 0.0 && d < depth as f64 {
                best[i] = best[i].min(d);
            }
            k += 1.0;
        }
    }
    let upper: Vec<f32> = best.iter().map(|&d| if d.is_finite() { d as f32 } else { last }).collect();
    let presence: Vec<f32> = best.iter().map(|&d| if d.is_finite() { 1.0 } else { 0.0 }).collect();
    Ok(Surface::new(name, upper.clone(), upper, presence)?)
}

fn check_points(points: &[[f64; 2]], min: usize, size: usize) -> Result<()> {
    if points.len() < min {
        return Err(Error::InvalidParameter {
            name: "contour",
            value: format!("{} points", points.len()),
            expected: if min == 3 { "a polygon needs at least 3 points" } else { "a contour needs at least 2 points" }
                .into(),
        });
    }
    let s = size as f64;
    if let Some((k, p)) = points.iter().enumerate().find(|(_, p)| !(p[0].is_finite() && p[1].is_finite())) {
        return Err(Error::InvalidParameter {
            name: "contour point",
            value: format!("point {k} ({}, {})", p[0], p[1]),
            expected: "must be finite".into(),
        });
    }
    if let Some((k, p)) =
        points.iter().enumerate().find(|(_, p)| p[0] < -0.5 || p[1] < -0.5 || p[0] > s - 0.5 || p[1] > s - 0.5)
    {
        return Err(Error::InvalidParameter {
            name: "contour point",
            value: format!("point {k} ({}, {})", p[0], p[1]),
            expected: "lies outside the Cartesian image".into(),
        });
    }
    Ok(())
}
