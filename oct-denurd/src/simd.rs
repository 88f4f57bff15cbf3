//! Hand-vectorised Gram-band kernel for x86-64 (AVX2 + FMA, and AVX-512VL for its 32
//! registers), selected at run time.
//!
//! Why intrinsics: the auto-vectorised versions of this register tile measured 3 - 5x
//! slower here (LLVM packed the 8-lane accumulators into zmm halves and spilled them), and
//! the Gram band is the one `O(n w depth)` part of the correlation.
//!
//! Safety: every `unsafe` block either calls a `#[target_feature]` function after
//! `is_x86_feature_detected!` confirmed those features, or loads 8 floats from a slice
//! whose length was checked to cover them.
#![allow(unsafe_code)]

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// Which kernel the CPU supports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kernel {
    /// AVX-512VL: 4 x 4 tiles of 256-bit vectors (needs 21 of 32 registers).
    Avx512,
    /// AVX2 + FMA: 3 x 4 tiles (16 registers).
    Avx2,
    /// No wide kernel: the caller uses portable code.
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

/// The Gram band of consecutive A-lines: `out[x * w + j] = <a[x], b[x + j]>`, where `b`
/// holds `a.len() - 1 + w` B-lines. All lines have the same length, a multiple of 8.
/// Returns false (and writes nothing) when no wide kernel is available.
pub(crate) fn gram_band(a: &[&[f32]], b: &[&[f32]], w: usize, out: &mut [f32]) -> bool {
    let len = a.first().map_or(0, |r| r.len());
    debug_assert!(len.is_multiple_of(8) && a.iter().chain(b).all(|r| r.len() == len));
    debug_assert!(b.len() + 1 >= a.len() + w && out.len() >= a.len() * w);
    if !len.is_multiple_of(8)
        || a.iter().chain(b).any(|r| r.len() != len)
        || b.len() + 1 < a.len() + w
        || out.len() < a.len() * w
    {
        return false;
    }
    match kernel() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: features checked by `kernel()`.
        Kernel::Avx512 => unsafe { band_avx512(a, b, w, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: features checked by `kernel()`.
        Kernel::Avx2 => unsafe { band_avx2(a, b, w, out) },
        _ => return false,
    }
    true
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn band_avx512(a: &[&[f32]], b: &[&[f32]], w: usize, out: &mut [f32]) {
    band::<4, 4>(a, b, w, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn band_avx2(a: &[&[f32]], b: &[&[f32]], w: usize, out: &mut [f32]) {
    band::<3, 4>(a, b, w, out);
}

#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn band<const RA: usize, const RB: usize>(a: &[&[f32]], b: &[&[f32]], w: usize, out: &mut [f32]) {
    let mut x = 0;
    while x < a.len() {
        let rows = (a.len() - x).min(RA);
        let (ax, bx, o) = (&a[x..x + rows], &b[x..], &mut out[x * w..(x + rows) * w]);
        match rows {
            r if r == RA => rows_tiles::<RA, RB>(ax, bx, w, o),
            3 => rows_tiles::<3, RB>(ax, bx, w, o),
            2 => rows_tiles::<2, RB>(ax, bx, w, o),
            _ => rows_tiles::<1, RB>(ax, bx, w, o),
        }
        x += rows;
    }
}

/// The Gram band for `RA` consecutive A-lines, `out[x * w + j] = <a[x], b[x + j]>` (`b`
/// lists the `RA - 1 + w` B-lines from the first A-line's shift `-w/2` on), computed in
/// `RA x RB` tiles by `tile` (the portable fallback; see `rows_tiles` for the intrinsics).
#[inline(always)]
pub(crate) fn band_rows<const RA: usize, const RB: usize>(
    a: &[&[f32]],
    b: &[&[f32]],
    w: usize,
    out: &mut [f32],
    tile: impl Fn(&[&[f32]; RA], &[&[f32]; RB]) -> [[f32; RB]; RA],
) {
    let need = RA - 1 + w;
    let at: [&[f32]; RA] = std::array::from_fn(|x| a[x]);
    let mut t = 0;
    while t < need {
        // Pad the last tile with the last B-line; those products fall outside the band.
        let bt: [&[f32]; RB] = std::array::from_fn(|y| b[(t + y).min(need - 1)]);
        let d = tile(&at, &bt);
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

/// The same loop as [`band_rows`], with the intrinsics tile called directly: passed as a
/// function value, `tile` was compiled apart from the `#[target_feature]` caller and every
/// `_mm256_fmadd_ps` became a function call (1.6 ms instead of 0.8 ms per frame pair).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn rows_tiles<const RA: usize, const RB: usize>(a: &[&[f32]], b: &[&[f32]], w: usize, out: &mut [f32]) {
    let need = RA - 1 + w;
    let at: [&[f32]; RA] = std::array::from_fn(|x| a[x]);
    let mut t = 0;
    while t < need {
        let bt: [&[f32]; RB] = std::array::from_fn(|y| b[(t + y).min(need - 1)]);
        let d = tile::<RA, RB>(&at, &bt);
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

#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn tile<const RA: usize, const RB: usize>(a: &[&[f32]; RA], b: &[&[f32]; RB]) -> [[f32; RB]; RA] {
    let len = a[0].len();
    // SAFETY: only called from the target_feature functions above (AVX2 + FMA present);
    // every load reads 8 floats at `c < len`, `len` a multiple of 8, all rows `len` long.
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

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    /// Both intrinsics kernels against plain dot products, whichever this CPU dispatches to.
    #[test]
    fn avx2_and_avx512_kernels_match_plain_dots() {
        let mut rng = oct_core::synth::Rng::new(1);
        let mut next = || rng.range(-0.5, 0.5) as f32;
        for (rows, w, len) in [(1usize, 3usize, 8usize), (5, 9, 40), (9, 64, 528)] {
            let av: Vec<Vec<f32>> = (0..rows).map(|_| (0..len).map(|_| next()).collect()).collect();
            let bv: Vec<Vec<f32>> = (0..rows + w - 1).map(|_| (0..len).map(|_| next()).collect()).collect();
            let a: Vec<&[f32]> = av.iter().map(|v| v.as_slice()).collect();
            let b: Vec<&[f32]> = bv.iter().map(|v| v.as_slice()).collect();
            let check = |out: &[f32], name: &str| {
                for x in 0..rows {
                    for j in 0..w {
                        let exact: f64 = a[x].iter().zip(b[x + j]).map(|(&p, &q)| p as f64 * q as f64).sum();
                        assert!((out[x * w + j] as f64 - exact).abs() < 1e-3, "{name} ({x},{j})");
                    }
                }
            };
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                let mut out = vec![0.0f32; rows * w];
                // SAFETY: features detected just above.
                unsafe { band_avx2(&a, &b, w, &mut out) };
                check(&out, "avx2");
            }
            if is_x86_feature_detected!("avx512f")
                && is_x86_feature_detected!("avx512vl")
                && is_x86_feature_detected!("fma")
            {
                let mut out = vec![0.0f32; rows * w];
                // SAFETY: features detected just above.
                unsafe { band_avx512(&a, &b, w, &mut out) };
                check(&out, "avx512");
            }
        }
    }
}
