//! The correlation's vector kernels and their one dispatcher.
//!
//! - [`gram_band`], the band of the Gram matrix between consecutive frames (the one
//!   `O(n w depth)` part of the correlation), picks once per process
//!   ([`kernel`]) between hand-vectorised register tiles for x86-64 (AVX-512VL for its 32
//!   registers, AVX2 + FMA) and the portable tile, which `multiversion` compiles for
//!   AVX-512 / AVX2 / NEON and dispatches in turn (every other CPU, and rows whose length
//!   is not a multiple of 8). Both tiles run through the same band loop ([`band`]).
//! - [`centre_row`], a row's mean and centred sum of squares, through `multiversion`.
//!
//! Why intrinsics for x86-64: the auto-vectorised versions of this register tile measured
//! 3 - 5x slower here (LLVM packed the 8-lane accumulators into zmm halves and spilled
//! them).
//!
//! Safety: every `unsafe` block either calls a `#[target_feature]` function after
//! `is_x86_feature_detected!` confirmed those features, or runs intrinsics in a function
//! that only such a function calls, loading 8 floats from slices whose length was checked
//! to cover them.
#![allow(unsafe_code)]

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use multiversion::multiversion;

/// Which Gram kernel the CPU runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kernel {
    /// AVX-512VL: 4 x 4 tiles of 256-bit vectors (needs 21 of 32 registers).
    Avx512,
    /// AVX2 + FMA: 3 x 4 tiles (16 registers).
    Avx2,
    /// The portable tile (itself multiversioned).
    Portable,
}

/// Detects the best kernel once.
pub(crate) fn kernel() -> Kernel {
    static K: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();
    *K.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx512f")
                && is_x86_feature_detected!("avx512vl")
                && is_x86_feature_detected!("fma")
            {
                return Kernel::Avx512;
            }
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                return Kernel::Avx2;
            }
        }
        Kernel::Portable
    })
}

/// The Gram band of consecutive A-lines: `out[x * w + j] = <a[x], b[x + j]>` over the
/// first `len / 8 * 8` samples, where `b` holds `a.len() - 1 + w` B-lines of the same
/// length `len` as the A-lines, and `out` at least `a.len() * w` values.
pub(crate) fn gram_band(a: &[&[f32]], b: &[&[f32]], w: usize, out: &mut [f32]) {
    let len = a.first().map_or(0, |r| r.len());
    assert!(b.len() + 1 >= a.len() + w && out.len() >= a.len() * w, "Gram band buffers too short");
    let wide = len.is_multiple_of(8) && a.iter().chain(b).all(|r| r.len() == len);
    match (kernel(), wide) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: features checked by `kernel()`; row lengths checked just above.
        (Kernel::Avx512, true) => unsafe { band_avx512(a, b, w, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        (Kernel::Avx2, true) => unsafe { band_avx2(a, b, w, out) },
        _ => gram_portable(a, b, w, out),
    }
}

/// A register tile: the dot products of `RA` A-lines with `RB` B-lines.
trait Tile {
    fn tile<const RA: usize, const RB: usize>(a: &[&[f32]; RA], b: &[&[f32]; RB]) -> [[f32; RB]; RA];
}

/// The band in groups of up to `RA` A-lines, each computed in `RA x RB` tiles by `T`.
/// Always inlined, so `T`'s tile is compiled with the caller's target features.
#[inline(always)]
fn band<T: Tile, const RA: usize, const RB: usize>(a: &[&[f32]], b: &[&[f32]], w: usize, out: &mut [f32]) {
    let mut x = 0;
    while x < a.len() {
        let rows = (a.len() - x).min(RA);
        let (ax, bx, o) = (&a[x..x + rows], &b[x..], &mut out[x * w..(x + rows) * w]);
        match rows {
            r if r == RA => band_rows::<T, RA, RB>(ax, bx, w, o),
            3 => band_rows::<T, 3, RB>(ax, bx, w, o),
            2 => band_rows::<T, 2, RB>(ax, bx, w, o),
            _ => band_rows::<T, 1, RB>(ax, bx, w, o),
        }
        x += rows;
    }
}

/// The band for `RA` consecutive A-lines (`b` lists the `RA - 1 + w` B-lines from the
/// first A-line's shift on), in `RA x RB` tiles.
#[inline(always)]
fn band_rows<T: Tile, const RA: usize, const RB: usize>(a: &[&[f32]], b: &[&[f32]], w: usize, out: &mut [f32]) {
    let need = RA - 1 + w;
    let at: [&[f32]; RA] = std::array::from_fn(|x| a[x]);
    let mut t = 0;
    while t < need {
        // Pad the last tile with the last B-line; those products fall outside the band.
        let bt: [&[f32]; RB] = std::array::from_fn(|y| b[(t + y).min(need - 1)]);
        let d = T::tile::<RA, RB>(&at, &bt);
        for (x, dx) in d.iter().enumerate() {
            for (y, &v) in dx.iter().enumerate() {
                let k = t + y;
                if k < need && k >= x && k - x < w {
                    out[x * w + k - x] = v;
                }
            }
        }
        t += RB;
    }
}

/// The portable tile with fused multiply-adds (`FMA`) or separate ones: each 8-float step
/// loads `RA + RB` vectors and does `RA * RB` multiply-adds into independent accumulators
/// (2 per load for 4 x 4), so the band runs near the FMA peak instead of the load or
/// add-latency limit.
struct Portable<const FMA: bool>;

impl<const FMA: bool> Tile for Portable<FMA> {
    #[inline(always)]
    fn tile<const RA: usize, const RB: usize>(a: &[&[f32]; RA], b: &[&[f32]; RB]) -> [[f32; RB]; RA] {
        let len = a[0].len() / 8 * 8;
        let mut acc = [[[0.0f32; 8]; RB]; RA];
        let mut c = 0;
        while c < len {
            let av: [[f32; 8]; RA] = std::array::from_fn(|x| a[x][c..c + 8].try_into().expect("8 floats"));
            let bv: [[f32; 8]; RB] = std::array::from_fn(|y| b[y][c..c + 8].try_into().expect("8 floats"));
            for x in 0..RA {
                for y in 0..RB {
                    for k in 0..8 {
                        acc[x][y][k] = if FMA {
                            av[x][k].mul_add(bv[y][k], acc[x][y][k])
                        } else {
                            acc[x][y][k] + av[x][k] * bv[y][k]
                        };
                    }
                }
            }
            c += 8;
        }
        std::array::from_fn(|x| std::array::from_fn(|y| acc[x][y].iter().sum()))
    }
}

/// The portable kernel, also the fallback of [`gram_band`].
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma", "aarch64+neon"))]
pub(crate) fn gram_portable(a: &[&[f32]], b: &[&[f32]], w: usize, out: &mut [f32]) {
    let fma = multiversion::target::target_cfg_f!(target_feature = "fma");
    // 4 x 4 tiles need 16 accumulators + 8 operands: 32 vector registers (AVX-512, NEON);
    // AVX2 and baseline x86 have 16, so use 2 x 4 there to avoid spills.
    let wide = multiversion::target::target_cfg_f!(any(target_feature = "avx512f", target_arch = "aarch64"));
    match (fma, wide) {
        (true, true) => band::<Portable<true>, 4, 4>(a, b, w, out),
        (true, false) => band::<Portable<true>, 2, 4>(a, b, w, out),
        (false, true) => band::<Portable<false>, 4, 4>(a, b, w, out),
        (false, false) => band::<Portable<false>, 2, 4>(a, b, w, out),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn band_avx512(a: &[&[f32]], b: &[&[f32]], w: usize, out: &mut [f32]) {
    band::<Avx, 4, 4>(a, b, w, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn band_avx2(a: &[&[f32]], b: &[&[f32]], w: usize, out: &mut [f32]) {
    band::<Avx, 3, 4>(a, b, w, out);
}

/// The AVX2 + FMA intrinsics tile; only `band_avx2` and `band_avx512` use it.
#[cfg(target_arch = "x86_64")]
struct Avx;

#[cfg(target_arch = "x86_64")]
impl Tile for Avx {
    #[inline(always)]
    fn tile<const RA: usize, const RB: usize>(a: &[&[f32]; RA], b: &[&[f32]; RB]) -> [[f32; RB]; RA] {
        let len = a[0].len();
        // SAFETY: only inlined into the target_feature functions above (AVX2 + FMA
        // present); every load reads 8 floats at `c < len`, `len` a multiple of 8 and all
        // rows `len` long (checked by `gram_band`).
        unsafe {
            let mut acc = [[_mm256_setzero_ps(); RB]; RA];
            let ap: [*const f32; RA] = std::array::from_fn(|x| a[x].as_ptr());
            let bp: [*const f32; RB] = std::array::from_fn(|y| b[y].as_ptr());
            let mut c = 0;
            while c < len {
                let mut av = [_mm256_setzero_ps(); RA];
                for x in 0..RA {
                    av[x] = _mm256_loadu_ps(ap[x].add(c));
                }
                for y in 0..RB {
                    let bv = _mm256_loadu_ps(bp[y].add(c));
                    for x in 0..RA {
                        acc[x][y] = _mm256_fmadd_ps(av[x], bv, acc[x][y]);
                    }
                }
                c += 8;
            }
            let mut out = [[0.0f32; RB]; RA];
            for x in 0..RA {
                for y in 0..RB {
                    out[x][y] = hsum(acc[x][y]);
                }
            }
            out
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn hsum(v: __m256) -> f32 {
    // SAFETY: AVX is implied by the callers' target features.
    unsafe {
        let lo = _mm256_castps256_ps128(v);
        let hi = _mm256_extractf128_ps(v, 1);
        let s = _mm_add_ps(lo, hi);
        let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
        let s = _mm_add_ss(s, _mm_shuffle_ps(s, s, 1));
        _mm_cvtss_f32(s)
    }
}

/// The mean of `row` and its centred sum of squares, with the centred row in `dst`
/// (`dst.len() >= row.len()`).
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma", "aarch64+neon"))]
pub(crate) fn centre_row(row: &[f32], dst: &mut [f32]) -> (f64, f64) {
    // 64-lane partial sums: independent chains; f32 is exact enough per lane.
    const M: usize = 64;
    let n = row.len();
    let main = n / M * M;
    let mut acc = [0.0f32; M];
    for c in row[..main].chunks_exact(M) {
        for k in 0..M {
            acc[k] += c[k];
        }
    }
    let sum = acc.iter().map(|&v| v as f64).sum::<f64>() + row[main..].iter().map(|&v| v as f64).sum::<f64>();
    let mu = sum / n as f64;
    let muf = mu as f32;
    let mut sq = [0.0f32; M];
    for (d, r) in dst[..main].chunks_exact_mut(M).zip(row[..main].chunks_exact(M)) {
        for k in 0..M {
            d[k] = r[k] - muf;
            sq[k] += d[k] * d[k];
        }
    }
    let mut tail = 0.0f64;
    for (d, &r) in dst[main..n].iter_mut().zip(&row[main..]) {
        *d = r - muf;
        tail += (*d as f64) * (*d as f64);
    }
    (mu, sq.iter().map(|&v| v as f64).sum::<f64>() + tail)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(rng: &mut oct_core::synth::Rng, count: usize, len: usize) -> Vec<Vec<f32>> {
        (0..count).map(|_| (0..len).map(|_| rng.range(-1.0, 1.0) as f32).collect()).collect()
    }

    /// Every kernel this CPU can run (the portable one, the dispatched one, and each
    /// intrinsics kernel whose features are present) against plain f64 dot products.
    #[test]
    fn every_gram_kernel_matches_plain_dots() {
        let mut rng = oct_core::synth::Rng::new(3);
        for (rows, w, len) in [(1usize, 1usize, 16usize), (1, 3, 8), (4, 7, 48), (5, 9, 40), (7, 64, 528), (13, 5, 32)]
        {
            let (av, bv) = (lines(&mut rng, rows, len), lines(&mut rng, rows + w - 1, len));
            let a: Vec<&[f32]> = av.iter().map(|v| v.as_slice()).collect();
            let b: Vec<&[f32]> = bv.iter().map(|v| v.as_slice()).collect();
            let check = |out: &[f32], name: &str| {
                for x in 0..rows {
                    for j in 0..w {
                        let exact: f64 = a[x].iter().zip(b[x + j]).map(|(&p, &q)| p as f64 * q as f64).sum();
                        assert!((out[x * w + j] as f64 - exact).abs() < 1e-3, "{name} ({x},{j}) of {rows}x{w}x{len}");
                    }
                }
            };
            let run = |f: &dyn Fn(&mut [f32])| {
                let mut out = vec![f32::NAN; rows * w];
                f(&mut out);
                out
            };
            check(&run(&|o| gram_portable(&a, &b, w, o)), "portable");
            check(&run(&|o| gram_band(&a, &b, w, o)), "dispatched");
            #[cfg(target_arch = "x86_64")]
            {
                if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                    // SAFETY: features detected just above.
                    check(&run(&|o| unsafe { band_avx2(&a, &b, w, o) }), "avx2");
                }
                if is_x86_feature_detected!("avx512f")
                    && is_x86_feature_detected!("avx512vl")
                    && is_x86_feature_detected!("fma")
                {
                    // SAFETY: features detected just above.
                    check(&run(&|o| unsafe { band_avx512(&a, &b, w, o) }), "avx512");
                }
            }
        }
    }

    /// Rows whose length is not a multiple of 8 go to the portable kernel, which reads the
    /// first `len / 8 * 8` samples, whatever the CPU.
    #[test]
    fn ragged_rows_fall_back_to_the_portable_kernel() {
        let mut rng = oct_core::synth::Rng::new(5);
        let (rows, w, len) = (3, 4, 20);
        let (av, bv) = (lines(&mut rng, rows, len), lines(&mut rng, rows + w - 1, len));
        let a: Vec<&[f32]> = av.iter().map(|v| v.as_slice()).collect();
        let b: Vec<&[f32]> = bv.iter().map(|v| v.as_slice()).collect();
        let mut out = vec![0.0f32; rows * w];
        gram_band(&a, &b, w, &mut out);
        for x in 0..rows {
            for j in 0..w {
                let exact: f64 = a[x][..16].iter().zip(&b[x + j][..16]).map(|(&p, &q)| p as f64 * q as f64).sum();
                assert!((out[x * w + j] as f64 - exact).abs() < 1e-3, "({x},{j})");
            }
        }
    }

    #[test]
    fn centre_row_gives_the_mean_and_centred_energy() {
        let row: Vec<f32> = (0..150).map(|i| (i % 7) as f32 * 0.5 + 3.0).collect();
        let mut dst = vec![0.0f32; 150];
        let (mu, ss) = centre_row(&row, &mut dst);
        let m = row.iter().map(|&v| v as f64).sum::<f64>() / 150.0;
        let s: f64 = row.iter().map(|&v| (v as f64 - m).powi(2)).sum();
        assert!((mu - m).abs() < 1e-9 && (ss - s).abs() < 1e-3 * s, "{mu} {m} {ss} {s}");
        assert!(dst.iter().zip(&row).all(|(&d, &r)| (d - (r - m as f32)).abs() < 1e-5));
    }
}
