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
        let raw: Vec<(f64, f64)> = (0..TABLE).map(|_| rng.normal_pair()).collect();
        // Centre the table and scale it to variance 1/4 per component exactly, so that the
        // sum of two entries is a zero-mean, unit-power circular Gaussian.
        let n = TABLE as f64;
        let (mr, mi) = raw.iter().fold((0.0, 0.0), |(a, b), &(x, y)| (a + x / n, b + y / n));
        let var = raw.iter().map(|&(x, y)| (x - mr).powi(2) + (y - mi).powi(2)).sum::<f64>() / (2.0 * n);
        let s = 0.5 / var.sqrt();
        raw.into_iter().map(|(x, y)| (((x - mr) * s) as f32, ((y - mi) * s) as f32)).collect()
    })
}

/// First half of the lattice hash: the lateral and pullback indices with the seed.
#[inline]
pub(crate) fn partial(seed: u64, a: i64, c: i64) -> u64 {
    let mut h = seed ^ (a as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    h = (h ^ (h >> 31)).wrapping_mul(0xBF58_476D_1CE4_E5B9) ^ (c as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    (h ^ (h >> 29)).wrapping_mul(0x94D0_49BB_1331_11EB)
}

/// Second half: the depth index.
#[inline]
pub(crate) fn finish(partial: u64, b: i64) -> u64 {
    let mut h = partial ^ (b as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 32;
    h = h.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    h ^ (h >> 29)
}

/// 64-bit mix of three lattice indices and a seed.
#[inline]
pub(crate) fn hash3(seed: u64, a: i64, b: i64, c: i64) -> u64 {
    finish(partial(seed, a, c), b)
}

/// A circular complex Gaussian of unit power (`E|g|^2 = 1`) from 64 hash bits: the sum of
/// two independent entries of a fixed table.
#[inline]
pub(crate) fn gaussian(h: u64) -> (f32, f32) {
    let t = table();
    let (a, b) = t[(h & (TABLE as u64 - 1)) as usize];
    let (c, d) = t[((h >> 32) & (TABLE as u64 - 1)) as usize];
    (a + c, b + d)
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

/// The four scatterers of one depth node: lateral `a` and pullback `c` neighbours.
type Node = [[(f32, f32); 2]; 2];

impl Lattice {
    /// Unit-power complex amplitude at tissue coordinates `(u, d, z)` (metres).
    #[cfg(test)]
    pub fn sample(&self, u: f64, d: f64, z: f64) -> (f32, f32) {
        self.line(z).sample(u, d)
    }

    /// A sampler for points at one pullback position `z`: successive samples along a beam
    /// reuse the hashes they share.
    pub fn line(&self, z: f64) -> LineSampler<'_> {
        let (fz, iz) = split(z * self.inv[2]);
        LineSampler { lat: self, iz, wz: [1.0 - fz, fz], keys_for: None, keys: [[0; 2]; 2], last: None }
    }

    fn wrap(&self, a: i64) -> i64 {
        if self.period_u > 0 { a.rem_euclid(self.period_u) } else { a }
    }
}

/// Samples of a [`Lattice`] at one pullback position.
#[derive(Debug, Clone)]
pub(crate) struct LineSampler<'a> {
    lat: &'a Lattice,
    iz: i64,
    wz: [f32; 2],
    keys_for: Option<i64>,
    keys: [[u64; 2]; 2],
    last: Option<(i64, i64, Node, Node)>,
}

impl LineSampler<'_> {
    fn node(&self, b: i64) -> Node {
        let mut n = [[(0.0, 0.0); 2]; 2];
        for (a, row) in n.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = gaussian(finish(self.keys[a][c], b));
            }
        }
        n
    }

    /// Unit-power complex amplitude at `(u, d)`.
    #[inline]
    pub fn sample(&mut self, u: f64, d: f64) -> (f32, f32) {
        let (fu, iu) = split(u * self.lat.inv[0]);
        let (fd, id) = split(d * self.lat.inv[1]);
        if self.keys_for != Some(iu) {
            for a in 0..2 {
                let ua = self.lat.wrap(iu + a as i64);
                for c in 0..2 {
                    self.keys[a][c] = partial(self.lat.seed, ua, self.iz + c as i64);
                }
            }
            self.keys_for = Some(iu);
            self.last = None;
        }
        let (n0, n1) = match self.last {
            Some((lu, ld, a, b)) if lu == iu && ld == id => (a, b),
            Some((lu, ld, _, b)) if lu == iu && ld + 1 == id => (b, self.node(id + 1)),
            _ => (self.node(id), self.node(id + 1)),
        };
        self.last = Some((iu, id, n0, n1));
        let wu = [1.0 - fu, fu];
        let wd = [1.0 - fd, fd];
        let wz = self.wz;
        let norm =
            ((wu[0] * wu[0] + wu[1] * wu[1]) * (wd[0] * wd[0] + wd[1] * wd[1]) * (wz[0] * wz[0] + wz[1] * wz[1]))
                .sqrt()
                .recip();
        let (mut re, mut im) = (0.0f32, 0.0f32);
        for (node, &w_b) in [n0, n1].iter().zip(&wd) {
            for a in 0..2 {
                for c in 0..2 {
                    let w = wu[a] * w_b * wz[c];
                    re += w * node[a][c].0;
                    im += w * node[a][c].1;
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
