//! Resampling between a frame's native size and the network's: frames, per-A-line
//! vectors and surface sets.

use crate::Result;
use ndarray::{Array2, ArrayView2};
use oct_core::{Surface, SurfaceSet};
use rayon::prelude::*;

pub(super) fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    let half = (3.0 * sigma).ceil() as i32;
    let k: Vec<f32> = (-half..=half).map(|x| (-(x * x) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let s: f32 = k.iter().sum();
    k.into_iter().map(|v| v / s).collect()
}

/// `k` (odd length, centred) applied to `src` at `d`, edges clamped.
pub(super) fn convolve_at(src: &[f32], k: &[f32], d: usize) -> f32 {
    let half = (k.len() / 2) as isize;
    let last = src.len() as isize - 1;
    k.iter().enumerate().map(|(t, w)| w * src[(d as isize + t as isize - half).clamp(0, last) as usize]).sum()
}

/// Bilinear resampling of a polar frame to `(alines, depth)`, circular along the A-lines.
///
/// Sample `i` of the output lies at `i * n_in / n_out` of the input on both axes, so a
/// depth coordinate `y` of the output is `y * depth_in / depth_out` in the input. When an
/// axis shrinks, each output sample is the box average of the input samples it covers (no
/// aliasing of the speckle); when it grows, linear interpolation.
pub fn resample(frame: ArrayView2<'_, f32>, alines: usize, depth: usize) -> Array2<f32> {
    let (na, nd) = frame.dim();
    if (na, nd) == (alines, depth) {
        return frame.to_owned();
    }
    let frame = frame.as_standard_layout();
    let src = frame.as_slice().expect("standard layout is contiguous");
    let taps_d = taps(nd, depth, false);
    let taps_a = taps(na, alines, true);
    // Depth first (each A-line), then across A-lines; rows in parallel.
    let mut tmp = vec![0f32; na * depth];
    tmp.par_chunks_mut(depth).enumerate().for_each(|(i, row)| {
        let s = &src[i * nd..(i + 1) * nd];
        for (o, t) in row.iter_mut().zip(&taps_d) {
            *o = t.iter().map(|&(j, w)| s[j] * w).sum();
        }
    });
    let mut out = vec![0f32; alines * depth];
    out.par_chunks_mut(depth).zip(taps_a.par_iter()).for_each(|(row, t)| {
        for &(j, w) in t {
            for (o, &v) in row.iter_mut().zip(&tmp[j * depth..(j + 1) * depth]) {
                *o += w * v;
            }
        }
    });
    Array2::from_shape_vec((alines, depth), out).expect("sizes match")
}

/// Input samples and weights of each of `n_out` output samples (see [`resample`]).
fn taps(n_in: usize, n_out: usize, circular: bool) -> Vec<Vec<(usize, f32)>> {
    let s = n_in as f32 / n_out as f32;
    (0..n_out)
        .map(|k| {
            if s > 1.0 {
                let a = (k as f32 * s) as usize;
                let b = (((k + 1) as f32 * s) as usize).clamp(a + 1, n_in);
                let w = 1.0 / (b - a) as f32;
                (a..b).map(|j| (j, w)).collect()
            } else {
                let x = k as f32 * s;
                let j = (x as usize).min(n_in - 1);
                let f = x - j as f32;
                let next = if circular { (j + 1) % n_in } else { (j + 1).min(n_in - 1) };
                vec![(j, 1.0 - f), (next, f)]
            }
        })
        .collect()
}

/// Circular linear interpolation of a per-A-line vector from `v.len()` to `n` A-lines.
pub fn resample_line(v: &[f32], n: usize) -> Vec<f32> {
    let m = v.len();
    if m == n {
        return v.to_vec();
    }
    (0..n)
        .map(|i| {
            let x = i as f32 * m as f32 / n as f32;
            let j = (x as usize).min(m - 1);
            let f = x - j as f32;
            v[j] * (1.0 - f) + v[(j + 1) % m] * f
        })
        .collect()
}

/// Rescales a surface set to `(alines, depth)` from `(alines_in, depth_in)`.
pub fn resample_surfaces(set: &SurfaceSet, depth_in: usize, alines: usize, depth: usize) -> Result<SurfaceSet> {
    let k = depth as f32 / depth_in as f32;
    let last = depth.saturating_sub(1) as f32;
    let scale = |v: &[f32]| resample_line(v, alines).into_iter().map(|y| (y * k).clamp(0.0, last)).collect();
    let out = set
        .surfaces()
        .iter()
        .map(|s| {
            let p: Vec<f32> = resample_line(s.presence(), alines);
            Surface::new(s.name(), scale(s.upper()), scale(s.lower()), p)
        })
        .collect::<std::result::Result<Vec<_>, _>>()?;
    Ok(SurfaceSet::new(out)?)
}
