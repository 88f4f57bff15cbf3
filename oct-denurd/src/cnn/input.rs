//! Turning frames and correlation matrices into network inputs (shared by inference and
//! training, so both see exactly the same thing).

use ndarray::{Array2, ArrayView2};

/// Rows `pad_lo` before and `pad_hi` after the `n` real rows, so that the padded length is
/// a multiple of 4 (the stride-2 sub-branches halve it twice).
pub(crate) fn padding(n: usize, seam_pad: usize) -> (usize, usize) {
    let ext = n.div_ceil(4) * 4;
    (seam_pad, seam_pad + ext - n)
}

/// Appends the rows of `src` (`n x w`, standard layout) circularly padded: padded row `r`
/// is `src[(r - pad_lo) mod n]`.
pub(crate) fn push_padded_rows(src: ArrayView2<'_, f32>, pad_lo: usize, pad_hi: usize, out: &mut Vec<f32>) {
    let n = src.nrows();
    let total = n + pad_lo + pad_hi;
    for r in 0..total {
        let i = (r + n * (pad_lo / n + 1) - pad_lo) % n;
        out.extend(src.row(i).iter().copied());
    }
}

/// The sheath region of a frame: the first `ceil(fraction * depth)` depth samples, averaged
/// down (area resampling) to `rows` columns, then every column standardised across the
/// A-lines (zero mean, unit variance; a flat column stays 0). What is left is the angular
/// texture: the depth profile, the same at every angle, the brightness and contrast of the
/// frame and of single A-lines no longer count, so a rotation shows as a clear peak of the correlation.
pub(crate) fn sheath_crop(frame: ArrayView2<'_, f32>, fraction: f32, rows: usize) -> Array2<f32> {
    let (n, depth) = frame.dim();
    let end = ((fraction as f64 * depth as f64).ceil() as usize).clamp(1, depth);
    let mut out = Array2::<f32>::zeros((n, rows));
    let scale = end as f64 / rows as f64;
    let taps: Vec<Vec<(usize, f64)>> = (0..rows)
        .map(|r| {
            let (a, b) = (r as f64 * scale, (r + 1) as f64 * scale);
            let mut t = Vec::new();
            let mut j = a.floor() as usize;
            while (j as f64) < b && j < end {
                let w = (b.min(j as f64 + 1.0) - a.max(j as f64)).max(0.0);
                if w > 0.0 {
                    t.push((j, w));
                }
                j += 1;
            }
            let sum: f64 = t.iter().map(|x| x.1).sum();
            t.iter_mut().for_each(|x| x.1 /= sum.max(1e-12));
            t
        })
        .collect();
    for (i, line) in frame.rows().into_iter().enumerate() {
        for (r, t) in taps.iter().enumerate() {
            out[[i, r]] = t.iter().map(|&(j, w)| w * line[j] as f64).sum::<f64>() as f32;
        }
    }
    // A bright or dark A-line (an artefact) shifts all its samples alike: centring every
    // A-line removes it before it can pair up into a false peak.
    for mut line in out.rows_mut() {
        let m = line.iter().sum::<f32>() / rows as f32;
        line.mapv_inplace(|v| v - m);
    }
    for mut col in out.columns_mut() {
        let mean = col.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
        let var = col.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n as f64;
        let inv = if var > 1e-12 { 1.0 / var.sqrt() } else { 0.0 };
        col.mapv_inplace(|v| (((v as f64 - mean) * inv) as f32).clamp(-4.0, 4.0));
    }
    out
}

/// `src` rolled along the A-line axis: `out[i] = src[(i - shift) mod n]`, so a frame
/// showing `reference[i + r]` then shows `reference[i + r - shift]`.
pub(crate) fn roll_rows(src: ArrayView2<'_, f32>, shift: i64) -> Array2<f32> {
    let n = src.nrows() as i64;
    let mut out = Array2::<f32>::zeros(src.dim());
    for i in 0..n {
        let j = (i - shift).rem_euclid(n) as usize;
        out.row_mut(i as usize).assign(&src.row(j));
    }
    out
}

/// Integer shift `s` maximising `sum_i <a[i], b[i + s]>` over the whole circle (the coarse
/// search that seeds branch B on its first frame), O(n^2 rows).
pub(crate) fn coarse_shift(a: ArrayView2<'_, f32>, b: ArrayView2<'_, f32>) -> i64 {
    let n = a.nrows();
    let mut best = (f64::NEG_INFINITY, 0i64);
    for s in 0..n {
        let mut acc = 0.0f64;
        for i in 0..n {
            let j = (i + s) % n;
            acc += a.row(i).iter().zip(b.row(j).iter()).map(|(x, y)| (x * y) as f64).sum::<f64>();
        }
        if acc > best.0 {
            best = (acc, s as i64);
        }
    }
    let s = best.1;
    if s > n as i64 / 2 { s - n as i64 } else { s }
}

/// Pearson correlation of `a[i]` with `b[i + r]` (linear interpolation), both standardised
/// crops: the confidence reported with a rotation.
pub(crate) fn match_score(a: ArrayView2<'_, f32>, b: ArrayView2<'_, f32>, r: f32) -> f32 {
    let n = a.nrows();
    let (mut ab, mut aa, mut bb) = (0.0f64, 0.0f64, 0.0f64);
    let fl = r.floor();
    let f = (r - fl) as f64;
    for i in 0..n {
        let j0 = (i as i64 + fl as i64).rem_euclid(n as i64) as usize;
        let j1 = (j0 + 1) % n;
        for ((&x, &y0), &y1) in a.row(i).iter().zip(b.row(j0).iter()).zip(b.row(j1).iter()) {
            let y = y0 as f64 * (1.0 - f) + y1 as f64 * f;
            ab += x as f64 * y;
            aa += (x as f64).powi(2);
            bb += y * y;
        }
    }
    if aa <= 0.0 || bb <= 0.0 { 0.0 } else { (ab / (aa * bb).sqrt()) as f32 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn textured(n: usize, d: usize, seed: u64) -> Array2<f32> {
        let mut rng = oct_core::synth::Rng::new(seed);
        Array2::from_shape_fn((n, d), |(_, z)| (z as f32 / d as f32) + 0.3 * rng.uniform() as f32)
    }

    #[test]
    fn padding_reaches_a_multiple_of_four() {
        for n in [1, 4, 37, 832, 1001] {
            let (lo, hi) = padding(n, 16);
            assert_eq!(lo, 16);
            assert_eq!((n + lo + hi) % 4, 0);
            assert!((16..20).contains(&hi));
        }
    }

    #[test]
    fn padded_rows_wrap_around() {
        let a = Array2::from_shape_fn((5, 2), |(i, j)| (10 * i + j) as f32);
        let mut v = Vec::new();
        push_padded_rows(a.view(), 2, 3, &mut v);
        let rows: Vec<f32> = v.chunks(2).map(|c| c[0]).collect();
        assert_eq!(rows, vec![30.0, 40.0, 0.0, 10.0, 20.0, 30.0, 40.0, 0.0, 10.0, 20.0]);
    }

    #[test]
    fn crops_are_standardised_and_ignore_bright_alines() {
        let mut f = textured(64, 40, 1);
        let c = sheath_crop(f.view(), 0.5, 4);
        assert_eq!(c.dim(), (64, 4));
        for col in c.columns() {
            let m = col.sum() / 64.0;
            assert!(m.abs() < 1e-4, "column mean {m}");
        }
        // A uniformly brightened A-line changes nothing after centring.
        f.row_mut(7).mapv_inplace(|v| v + 0.5);
        let c2 = sheath_crop(f.view(), 0.5, 4);
        assert!((&c - &c2).iter().all(|d| d.abs() < 1e-3));
        // A flat frame gives zeros, never NaN.
        assert!(sheath_crop(Array2::<f32>::ones((8, 8)).view(), 1.0, 2).iter().all(|&v| v == 0.0));
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 16, ..ProptestConfig::default() })]
        #[test]
        fn roll_then_unroll_is_the_identity(shift in -300i64..300) {
            let a = textured(37, 3, 2);
            let back = roll_rows(roll_rows(a.view(), shift).view(), -shift);
            prop_assert_eq!(back, a);
        }

        #[test]
        fn the_coarse_search_finds_an_integer_rotation(shift in -40i64..40) {
            let a = sheath_crop(textured(96, 16, 3).view(), 1.0, 4);
            // newest[i] = reference[i + shift]
            let newest = roll_rows(a.view(), -shift);
            prop_assert_eq!(coarse_shift(newest.view(), a.view()), shift);
            prop_assert!(match_score(newest.view(), a.view(), shift as f32) > 0.999);
        }
    }
}
