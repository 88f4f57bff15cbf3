//! Sheath candidates: closed bright-to-dark rings around the circle, and the choice among
//! them by geometry.

use ndarray::Array2;

use super::{circular_path, quantile};
use crate::Result;

/// A sheath found on one frame: the outer boundary's path (first dark sample per A-line),
/// the outer and inner boundaries (sub-pixel) and the frame's peak - base spread.
pub(super) type SheathFound = (Vec<usize>, Vec<f32>, Vec<f32>, f32);

/// `z` up to `cap`, logarithmic beyond: still monotone (the best edge stays where it is),
/// but a saturating reflector no longer outweighs a faint first surface on score alone.
#[inline]
pub(super) fn soft_cap(z: f32, cap: f32) -> f32 {
    if z <= cap { z } else { cap + (1.0 + z - cap).ln() }
}

/// A closed bright-to-dark path around the circle: a sheath candidate.
#[derive(Debug, Clone)]
pub(super) struct Ring {
    /// Depth of the first dark sample on every A-line.
    depths: Vec<usize>,
    /// Fraction of A-lines with a step of at least 3 noise units on the path.
    support: f32,
    /// Median step on the path (noise units).
    strength: f32,
    /// RMS distance (px) of the path from its best eccentric ellipse (harmonics 0 - 2).
    roundness: f32,
    /// Mean depth (px).
    mean: f32,
    /// Peak-to-peak depth change of that ellipse around the turn (px): 0 for a line that
    /// turns with the optics (a catheter band, a ghost), more for a sheath fixed in space
    /// and seen from an off-centre probe.
    swing: f32,
}

/// Fit of `d` by harmonics 0, 1 and 2 of the turn (a sheath seen from an off-centre
/// probe, the sheath's own ellipticity included): `(RMS residual, mean, peak-to-peak of
/// the fit)` in px.
pub(super) fn ring_fit(d: &[usize]) -> (f32, f32, f32) {
    let n = d.len() as f64;
    let mut c = [0.0f64; 5];
    let basis = |i: usize| {
        let th = std::f64::consts::TAU * i as f64 / n;
        [th.cos(), th.sin(), (2.0 * th).cos(), (2.0 * th).sin()]
    };
    for (i, &v) in d.iter().enumerate() {
        let b = basis(i);
        c[0] += v as f64;
        for k in 0..4 {
            c[k + 1] += v as f64 * b[k];
        }
    }
    let m = c[0] / n;
    let k = 2.0 / n;
    let (mut ss, mut lo, mut hi) = (0.0f64, f64::INFINITY, f64::NEG_INFINITY);
    for (i, &v) in d.iter().enumerate() {
        let b = basis(i);
        let fit = m + k * (c[1] * b[0] + c[2] * b[1] + c[3] * b[2] + c[4] * b[3]);
        ss += (v as f64 - fit).powi(2);
        lo = lo.min(fit);
        hi = hi.max(fit);
    }
    ((ss / n).sqrt() as f32, m as f32, (hi - lo) as f32)
}

/// Up to 5 sheath candidates on the step table `fall` (`(n, width)`, noise units; column
/// `k` is depth `k + offset`): the best closed path, then the best one away from it, and
/// so on.
pub(super) fn find_rings(fall: &Array2<f32>, step: usize, w: usize, offset: usize) -> Result<Vec<Ring>> {
    let (n, width) = fall.dim();
    let mut cost = fall.mapv(|f| -f.clamp(0.0, 30.0));
    let mut rings = Vec::new();
    for _ in 0..5 {
        let path = circular_path(&cost, step, 0.3)?;
        let mut vals = Vec::with_capacity(n);
        let mut support = 0usize;
        for (i, &k) in path.iter().enumerate() {
            let f = (k.saturating_sub(1)..=(k + 1).min(width - 1)).map(|j| fall[[i, j]]).fold(f32::MIN, f32::max);
            support += usize::from(f >= 3.0);
            vals.push(f);
        }
        let depths: Vec<usize> = path.iter().map(|&k| k + offset).collect();
        let (roundness, mean, swing) = ring_fit(&depths);
        rings.push(Ring {
            depths,
            support: support as f32 / n as f32,
            strength: quantile(&mut vals, 0.5),
            roundness,
            mean,
            swing,
        });
        for (i, &k) in path.iter().enumerate() {
            for j in k.saturating_sub(w + 2)..(k + w + 3).min(width) {
                cost[[i, j]] = 0.0;
            }
        }
    }
    Ok(rings)
}

/// The sheath among the candidate rings, by geometry. Candidates: rings closed around the
/// turn (a step on 60 % of the A-lines) and round (within `depth / 100`, at least 3 px, of
/// an eccentric ellipse); a layer boundary inside the tissue is not round.
/// - Where some candidates swing with the turn (their fit changes by 2 px or more), only
///   those: the sheath is fixed in space while catheter bands, optics reflections and ghost
///   lines turn with the beam and keep their depth. Of them the innermost with at least
///   40 % of the strongest one's step: everything else fixed in space (a tube phantom's
///   far wall) lies beyond the sheath.
/// - Where none swings, the strongest.
///
/// The sheath is then the outermost candidate within `depth / 20` outside that ring with
/// 40 % of its step: the outer surface of a thin double ring. With no candidate, the ring
/// with the largest support x strength.
pub(super) fn choose_ring(rings: &[Ring], depth: usize) -> Vec<usize> {
    let tol = (depth as f32 / 100.0).max(3.0);
    let good: Vec<&Ring> = rings.iter().filter(|r| r.support >= 0.6 && r.roundness <= tol).collect();
    let swinging: Vec<&Ring> = good.iter().copied().filter(|r| r.swing >= 2.0).collect();
    let anchor = if swinging.is_empty() {
        good.iter().max_by(|a, b| a.strength.total_cmp(&b.strength)).copied()
    } else {
        let top = swinging.iter().map(|r| r.strength).fold(0.0, f32::max);
        swinging.iter().filter(|r| r.strength >= 0.4 * top).min_by(|a, b| a.mean.total_cmp(&b.mean)).copied()
    };
    let set = if swinging.is_empty() { &good } else { &swinging };
    let chosen = anchor.and_then(|s| {
        let reach = s.mean + (depth / 20) as f32;
        set.iter()
            .filter(|r| r.mean >= s.mean && r.mean <= reach && r.strength >= 0.4 * s.strength)
            .max_by(|a, b| a.mean.total_cmp(&b.mean))
            .copied()
    });
    chosen
        .or_else(|| rings.iter().max_by(|a, b| (a.support * a.strength).total_cmp(&(b.support * b.strength))))
        .map(|r| r.depths.clone())
        .unwrap_or_default()
}

/// The outer edge of the sheath band that `ring` lies in: a step inside a thick speckled
/// band, or the inner surface of a thin double ring, is a closed round ring too. On the
/// ring-relative profile (30th percentile over A-lines at each distance outside the ring)
/// the band is followed outward, across dark gaps of up to `depth / 30` (a double ring),
/// for at most `depth / 20`; when it goes on past the ring, the strongest step around its
/// end on each A-line, as a circular path.
pub(super) fn extend_band(
    img: &Array2<f32>,
    fall: &Array2<f32>,
    ring: Vec<usize>,
    (r_lo, r_hi): (usize, usize),
    depth: usize,
    stride: usize,
    step: usize,
) -> Result<Vec<usize>> {
    let n = ring.len();
    if n == 0 {
        return Ok(ring);
    }
    let room = ring.iter().map(|&d| r_hi.saturating_sub(d + 1)).min().unwrap_or(0);
    let tmax = (depth / 20).min(room);
    let inside = ring.iter().copied().min().unwrap_or(0).min(4);
    let mut col = Vec::with_capacity(n / stride + 1);
    let mut prof = |t: isize| {
        col.clear();
        col.extend((0..n).step_by(stride).map(|i| img[[i, (ring[i] as isize + t) as usize]]));
        quantile(&mut col, 0.3)
    };
    let top = (-(inside as isize)..0).map(&mut prof).fold(f32::NEG_INFINITY, f32::max);
    let after: Vec<f32> = (0..=tmax as isize).map(&mut prof).collect();
    let floor = after.iter().copied().fold(f32::INFINITY, f32::min);
    let level = floor + 0.5 * (top - floor);
    let gap = (depth / 30).max(4);
    let (mut end, mut dark) = (0usize, 0usize);
    for (t, &v) in after.iter().enumerate() {
        if v > level {
            end = t;
            dark = 0;
        } else {
            dark += 1;
            if dark > gap {
                break;
            }
        }
    }
    if end < 3 {
        return Ok(ring);
    }
    let width = r_hi - r_lo;
    let mut cost = Array2::from_elem((n, width), f32::INFINITY);
    for i in 0..n {
        let c = ring[i] + end;
        for d in c.saturating_sub(4).max(r_lo)..(c + 5).min(r_hi) {
            cost[[i, d - r_lo]] = -fall[[i, d - r_lo]].clamp(0.0, 30.0);
        }
    }
    Ok(circular_path(&cost, step, 0.3)?.into_iter().map(|k| k + r_lo).collect())
}
