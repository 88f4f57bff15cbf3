//! The seeded random generator of the endoscopic-oct crates: xoshiro256++ seeded through
//! SplitMix64, with per-stream derivation ([`Rng::derive`]) so that parallel work does not
//! depend on the thread count.
//!
//! Written here rather than taken from `rand` so that a seed gives the same scene, the same
//! conformance inputs and the same training stream on every platform and across dependency
//! upgrades: the images in tests, samples and published numbers must not change when a
//! third-party crate changes its stream. It has no dependencies, so every crate of the
//! family (the kinematics crate included, which does not depend on oct-core) uses this one.
//!
//! ```
//! use oct_rng::Rng;
//!
//! let mut a = Rng::new(7);
//! let mut b = Rng::new(7);
//! assert_eq!(a.next_u64(), b.next_u64());
//! let x = a.range(-1.0, 1.0);
//! assert!((-1.0..1.0).contains(&x));
//! ```
#![deny(missing_docs)]

/// xoshiro256++ pseudo-random generator.
#[derive(Debug, Clone)]
pub struct Rng {
    s: [u64; 4],
    spare: Option<f64>,
}

fn splitmix(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// SplitMix64, the generator that seeds [`Rng`]: one `u64` of state, for the few places
/// whose published streams were drawn from it (the force regression's initialisation and
/// split, the kinematics conformance inputs). New code takes [`Rng`].
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator starting at `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        splitmix(&mut self.0)
    }

    /// Uniform in `[0, 1)` (the top 53 bits).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

impl Rng {
    /// A generator for `seed`.
    pub fn new(seed: u64) -> Self {
        let mut x = seed;
        let s = [splitmix(&mut x), splitmix(&mut x), splitmix(&mut x), splitmix(&mut x)];
        Self { s, spare: None }
    }

    /// An independent stream for (`seed`, `stream`), e.g. one per A-line, so that work can
    /// be split over threads without changing the result.
    pub fn derive(seed: u64, stream: u64) -> Self {
        let mut x = seed ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03);
        let _ = splitmix(&mut x);
        Self::new(splitmix(&mut x) ^ stream)
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in `[0, 1)`.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    #[inline]
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform integer in `0..n` (`n > 0`).
    #[inline]
    pub fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 32) * n as u64) >> 32) as usize
    }

    /// Standard normal (Box-Muller; the second value of each pair is kept for the next call).
    pub fn normal(&mut self) -> f64 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        let (a, b) = self.normal_pair();
        self.spare = Some(b);
        a
    }

    /// Two independent standard normals: a circular complex Gaussian, i.e. a phasor with
    /// Rayleigh amplitude and uniform phase.
    #[inline]
    pub fn normal_pair(&mut self) -> (f64, f64) {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        (r * c, r * s)
    }

    /// Two standard normals in f32 (faster; enough for image noise and speckle).
    #[inline]
    pub fn normal_pair_f32(&mut self) -> (f32, f32) {
        let bits = self.next_u64();
        let u1 = 1.0 - ((bits >> 40) as f32) * (1.0 / (1u32 << 24) as f32); // (0, 1]
        let u2 = ((bits & 0xFF_FFFF) as f32) * (1.0 / (1u32 << 24) as f32);
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f32::consts::TAU * u2).sin_cos();
        (r * c, r * s)
    }

    /// A value picked uniformly from `choices` (`None` if empty).
    pub fn pick<'a, T>(&mut self, choices: &'a [T]) -> Option<&'a T> {
        (!choices.is_empty()).then(|| &choices[self.below(choices.len())])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Known answers, so the stream cannot change unnoticed on another platform or after an
    /// edit: SplitMix64 from seed 1234567 gives the published test vector of Vigna's
    /// `splitmix64.c` (the one `java.util.SplittableRandom` and `rand_xoshiro` check), and
    /// `Rng` (xoshiro256++ seeded by four SplitMix64 outputs) the values an independent
    /// Python transcription of `xoshiro256plusplus.c` gives for seeds 0 and 7.
    #[test]
    fn known_answers() {
        let mut sm = SplitMix64::new(1234567);
        let got: Vec<u64> = (0..5).map(|_| sm.next_u64()).collect();
        assert_eq!(
            got,
            [6457827717110365317, 3203168211198807973, 9817491932198370423, 4593380528125082431, 16408922859458223821]
        );
        let mut r = Rng::new(0);
        let got: Vec<u64> = (0..4).map(|_| r.next_u64()).collect();
        assert_eq!(got, [5987356902031041503, 7051070477665621255, 6633766593972829180, 211316841551650330]);
        let mut r = Rng::new(7);
        let got: Vec<u64> = (0..4).map(|_| r.next_u64()).collect();
        assert_eq!(got, [1021219803524665661, 3174977118032272916, 13236943193235544178, 7880630202246103356]);
    }

    #[test]
    fn same_seed_same_stream_and_streams_differ() {
        let a: Vec<u64> = (0..8).scan(Rng::new(5), |r, _| Some(r.next_u64())).collect();
        let b: Vec<u64> = (0..8).scan(Rng::new(5), |r, _| Some(r.next_u64())).collect();
        let c: Vec<u64> = (0..8).scan(Rng::derive(5, 1), |r, _| Some(r.next_u64())).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn normals_have_unit_variance() {
        let mut r = Rng::new(1);
        let n = 200_000;
        let v: Vec<f64> = (0..n).map(|_| r.normal()).collect();
        let m = v.iter().sum::<f64>() / n as f64;
        let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n as f64;
        assert!(m.abs() < 0.01, "mean {m}");
        assert!((var - 1.0).abs() < 0.01, "var {var}");
        let mut r = Rng::new(2);
        let v: Vec<f32> = (0..n / 2)
            .flat_map(|_| {
                let (a, b) = r.normal_pair_f32();
                [a, b]
            })
            .collect();
        let var = v.iter().map(|&x| (x as f64).powi(2)).sum::<f64>() / v.len() as f64;
        assert!((var - 1.0).abs() < 0.01, "f32 var {var}");
    }

    #[test]
    fn below_stays_in_range() {
        let mut r = Rng::new(9);
        assert!((0..10_000).all(|_| r.below(7) < 7));
    }
}
