//! A scatterer field fixed in the tissue: a 3-D lattice of circular complex Gaussian
//! scatterer amplitudes whose value at lattice node `(a, b, c)` is a hash of the node and a
//! seed, never stored. Sampling the field at a continuous point interpolates the eight
//! surrounding nodes (trilinear weights, renormalised to unit power), so
//!
//! - the same tissue point always gives the same complex amplitude, however often and from
//!   whichever beam angle it is seen (a rescan of the same plane gives the same speckle);
//! - moving the imaging plane by a fraction of the lattice spacing along the pullback axis
//!   decorrelates the speckle gradually, and by one spacing or more completely;
//! - every sample is a unit-power circular complex Gaussian (a linear combination of
//!   independent ones), so its intensity is exponential: fully developed speckle.
//!
//! The lattice spacings are the speckle grain: lateral and elevational resolution of the
//! beam; the axial grain comes from the axial point-spread function applied along the
//! A-line afterwards.

use std::sync::OnceLock;

use super::super::Rng;

/// Size of the table of complex Gaussians the hash indexes.
const TABLE_BITS: u32 = 12;
const TABLE: usize = 1 << TABLE_BITS;

fn table() -> &'static [(f32, f32)] {
    static T: OnceLock<Vec<(f32, f32)>> = OnceLock::new();
    T.get_or_init(|| {
        let mut rng = Rng::new(0x5EED_CA7E_7E12_0001);
        // Unit power per component pair after the sum of two entries: variance 1/4 each.
        (0..TABLE)
            .map(|_| {
                let (a, b) = rng.normal_pair();
                ((a * 0.5) as f32, (b * 0.5) as f32)
            })
            .collect()
    })
}

/// 64-bit mix of three lattice indices and a seed (a SplitMix / Murmur style finaliser).
#[inline]
pub(crate) fn hash3(seed: u64, a: i64, b: i64, c: i64) -> u64 {
    let mut h = seed ^ (a as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    h = (h ^ (h >> 31)).wrapping_mul(0xBF58_476D_1CE4_E5B9) ^ (b as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h = (h ^ (h >> 29)).wrapping_mul(0x94D0_49BB_1331_11EB) ^ (c as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 32;
    h = h.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    h ^ (h >> 29)
}

/// A circular complex Gaussian of unit power (`E|g|^2 = 1`) from 64 hash bits: the sum of
/// two table entries, each turned by a random multiple of 90 degrees.
#[inline]
pub(crate) fn gaussian(h: u64) -> (f32, f32) {
    let t = table();
    let (a, b) = t[(h & (TABLE as u64 - 1)) as usize];
    let (c, d) = t[((h >> TABLE_BITS) & (TABLE as u64 - 1)) as usize];
    let (a, b) = quarter_turn(a, b, (h >> 40) as u32);
    let (c, d) = quarter_turn(c, d, (h >> 42) as u32);
    (a + c, b + d)
}

#[inline]
fn quarter_turn(re: f32, im: f32, bits: u32) -> (f32, f32) {
    match bits & 3 {
        0 => (re, im),
        1 => (-im, re),
        2 => (-re, -im),
        _ => (im, -re),
    }
}

/// A tissue-fixed lattice: spacing along the three tissue coordinates and the period of the
/// first (circumferential) one, in nodes (0: not periodic).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Lattice {
    pub seed: u64,
    /// Inverse spacings (nodes per metre) of the lateral `u`, depth `d` and pullback `z`
    /// coordinates.
    pub inv: [f64; 3],
    /// Period of `u` in nodes (0: none).
    pub period_u: i64,
}

impl Lattice {
    /// Unit-power complex amplitude at tissue coordinates `(u, d, z)` (metres).
    #[inline]
    pub fn sample(&self, u: f64, d: f64, z: f64) -> (f32, f32) {
        let (fu, iu) = split(u * self.inv[0]);
        let (fd, id) = split(d * self.inv[1]);
        let (fz, iz) = split(z * self.inv[2]);
        let wu = [1.0 - fu, fu];
        let wd = [1.0 - fd, fd];
        let wz = [1.0 - fz, fz];
        let norm =
            ((wu[0] * wu[0] + wu[1] * wu[1]) * (wd[0] * wd[0] + wd[1] * wd[1]) * (wz[0] * wz[0] + wz[1] * wz[1]))
                .sqrt()
                .recip();
        let (mut re, mut im) = (0.0f32, 0.0f32);
        for (a, &w_a) in wu.iter().enumerate() {
            let mut ua = iu + a as i64;
            if self.period_u > 0 {
                ua = ua.rem_euclid(self.period_u);
            }
            for (b, &w_b) in wd.iter().enumerate() {
                for (c, &w_c) in wz.iter().enumerate() {
                    let w = w_a * w_b * w_c;
                    let (gr, gi) = gaussian(hash3(self.seed, ua, id + b as i64, iz + c as i64));
                    re += w * gr;
                    im += w * gi;
                }
            }
        }
        (re * norm, im * norm)
    }
}

#[inline]
fn split(x: f64) -> (f32, i64) {
    let f = x.floor();
    ((x - f) as f32, f as i64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_are_unit_power_circular_gaussians() {
        let lat = Lattice { seed: 3, inv: [1.0 / 20e-6, 1.0 / 8e-6, 1.0 / 20e-6], period_u: 0 };
        let n = 200_000;
        let mut rng = Rng::new(4);
        let (mut p, mut m_re, mut m_im, mut cross, mut p2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for _ in 0..n {
            let (re, im) = lat.sample(rng.range(0.0, 0.05), rng.range(0.0, 0.05), rng.range(0.0, 0.05));
            let i = (re * re + im * im) as f64;
            p += i;
            p2 += i * i;
            m_re += re as f64;
            m_im += im as f64;
            cross += (re * im) as f64;
        }
        let nf = n as f64;
        let mean = p / nf;
        // Exponential intensity: mean 1, second moment 2.
        assert!((mean - 1.0).abs() < 0.02, "mean intensity {mean}");
        assert!((p2 / nf - 2.0).abs() < 0.08, "second moment {}", p2 / nf);
        assert!((m_re / nf).abs() < 0.01 && (m_im / nf).abs() < 0.01);
        assert!((cross / nf).abs() < 0.01, "re/im correlated: {}", cross / nf);
    }

    #[test]
    fn same_point_same_value_and_decorrelates_with_distance() {
        let lat = Lattice { seed: 9, inv: [1.0 / 20e-6, 1.0 / 8e-6, 1.0 / 20e-6], period_u: 0 };
        assert_eq!(lat.sample(1e-3, 2e-4, 3e-3), lat.sample(1e-3, 2e-4, 3e-3));
        let corr = |dz: f64| {
            let mut rng = Rng::new(1);
            let (mut num, mut den) = (0.0, 0.0);
            for _ in 0..20_000 {
                let (u, d, z) = (rng.range(0.0, 0.01), rng.range(0.0, 0.01), rng.range(0.0, 0.01));
                let a = lat.sample(u, d, z);
                let b = lat.sample(u, d, z + dz);
                num += (a.0 * b.0 + a.1 * b.1) as f64;
                den += (a.0 * a.0 + a.1 * a.1) as f64;
            }
            num / den
        };
        let (c0, c1, c2) = (corr(0.0), corr(5e-6), corr(40e-6));
        assert!((c0 - 1.0).abs() < 1e-6);
        assert!(c1 > 0.6 && c1 < 0.98, "quarter-spacing correlation {c1}");
        assert!(c2.abs() < 0.05, "two-spacing correlation {c2}");
    }

    #[test]
    fn periodic_lattice_wraps() {
        let lat = Lattice { seed: 2, inv: [1.0, 1.0, 1.0], period_u: 10 };
        let a = lat.sample(3.25, 0.5, 0.5);
        let b = lat.sample(13.25, 0.5, 0.5);
        assert!((a.0 - b.0).abs() < 1e-6 && (a.1 - b.1).abs() < 1e-6);
    }
}
