//! Synthetic rotational OCT and IVUS scenes with ground truth, and NURD with known warps.
//!
//! Scenes are drawn from a seed (same seed, same image, on every platform) and rendered in
//! three steps that mirror the physics:
//! 1. a mean backscatter map: per A-line, the layers along the ray with their backscatter
//!    and Beer-Lambert attenuation `exp(-2 mu_t z)`, specular reflections at interfaces,
//!    shadows behind a guide wire or calcium;
//! 2. multiplication by fully developed speckle ([`speckle`]) and an additive noise floor
//!    (exponential intensity, i.e. Rayleigh amplitude);
//! 3. log compression to a dynamic range, giving display values in `[0, 1]`.
//!
//! [`SceneImage`] returns the final image, the linear speckled intensity (for physics
//! checks) and the [`SurfaceSet`] that was drawn.

pub mod catheter;
pub mod ivus;
pub mod nurd;
pub mod oct;
/// The seeded generator ([`oct_rng`], re-exported so `oct_core::synth::Rng` stays its path).
pub use oct_rng as rng;
pub mod speckle;

pub use ivus::{IvusParams, IvusScene};
pub use nurd::{NurdParams, NurdVideo, RotationSample, VideoMode, WarpPair, WarpShape};
pub use oct::{OctParams, OctScene};
pub use rng::Rng;
pub use speckle::ScattererField;

use ndarray::{Array2, Axis, Zip};
use rayon::prelude::*;

use crate::{Error, Result, SurfaceSet};

/// A rendered scene: display image, linear intensity and ground-truth surfaces.
#[derive(Debug, Clone)]
pub struct SceneImage {
    /// Log-compressed image `(n_alines, depth)` in `[0, 1]`, the way an OCT / IVUS console
    /// shows it.
    pub image: Array2<f32>,
    /// Linear intensity before log compression: mean backscatter x speckle + noise floor.
    pub intensity: Array2<f32>,
    /// Mean (speckle-free, noise-free) backscatter map, for physics checks.
    pub mean_intensity: Array2<f32>,
    /// The surfaces that were drawn, in depth pixels.
    pub surfaces: SurfaceSet,
}

/// Speckle, noise floor and log compression shared by OCT and IVUS.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Acquisition {
    /// Speckle grain: PSF standard deviation along A-lines (pixels).
    pub speckle_sigma_aline: f32,
    /// Speckle grain: PSF standard deviation along depth (pixels).
    pub speckle_sigma_depth: f32,
    /// Mean noise-floor intensity (linear; the strongest reflector is about 1).
    pub noise_floor: f32,
    /// Displayed dynamic range in dB.
    pub dynamic_range_db: f32,
    /// Intensity, in dB, that maps to display value 1.
    pub top_db: f32,
}

impl Acquisition {
    pub(crate) fn check(&self) -> Result<()> {
        let nonneg = |name: &'static str, v: f32| {
            if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(Error::param(name, v, "must be finite and >= 0")) }
        };
        nonneg("speckle_sigma_aline", self.speckle_sigma_aline)?;
        nonneg("speckle_sigma_depth", self.speckle_sigma_depth)?;
        if self.speckle_sigma_aline > 50.0 || self.speckle_sigma_depth > 50.0 {
            return Err(Error::param(
                "speckle sigma",
                self.speckle_sigma_aline.max(self.speckle_sigma_depth),
                "must be <= 50 px",
            ));
        }
        if !(self.noise_floor.is_finite() && self.noise_floor > 0.0) {
            return Err(Error::param("noise_floor", self.noise_floor, "must be finite and > 0"));
        }
        if !(self.dynamic_range_db.is_finite() && self.dynamic_range_db > 0.0) {
            return Err(Error::param("dynamic_range_db", self.dynamic_range_db, "must be finite and > 0"));
        }
        if !self.top_db.is_finite() {
            return Err(Error::param("top_db", self.top_db, "must be finite"));
        }
        Ok(())
    }

    /// Speckles `mean`, adds the noise floor and log-compresses. `speckle` is a unit-mean
    /// speckle intensity map of the same shape; `noise_seed` seeds the noise floor.
    pub(crate) fn finish(
        &self,
        mean: &Array2<f32>,
        speckle: &Array2<f32>,
        noise_seed: u64,
    ) -> (Array2<f32>, Array2<f32>) {
        let mut intensity = Array2::zeros(mean.dim());
        let nf = self.noise_floor;
        intensity
            .axis_iter_mut(Axis(0))
            .into_par_iter()
            .zip(mean.axis_iter(Axis(0)).into_par_iter())
            .zip(speckle.axis_iter(Axis(0)).into_par_iter())
            .enumerate()
            .for_each(|(i, ((mut o, m), s))| {
                let mut rng = Rng::derive(noise_seed, i as u64);
                for ((o, &m), &s) in o.iter_mut().zip(m.iter()).zip(s.iter()) {
                    let u = 1.0 - ((rng.next_u64() >> 40) as f32) * (1.0 / (1u32 << 24) as f32);
                    *o = m * s - nf * u.ln();
                }
            });
        let image = self.compress(&intensity);
        (image, intensity)
    }

    /// Log compression of linear intensity to `[0, 1]`.
    pub fn compress(&self, intensity: &Array2<f32>) -> Array2<f32> {
        let lo = self.top_db - self.dynamic_range_db;
        let inv = 1.0 / self.dynamic_range_db;
        let mut out = Array2::zeros(intensity.dim());
        Zip::from(&mut out).and(intensity).par_for_each(|o, &v| {
            let db = 10.0 * v.max(1e-30).log10();
            *o = ((db - lo) * inv).clamp(0.0, 1.0);
        });
        out
    }
}

/// Checks a scene size.
pub(crate) fn check_size(n_alines: usize, depth: usize) -> Result<()> {
    if !(8..=16384).contains(&n_alines) {
        return Err(Error::param("n_alines", n_alines, "must be in 8..=16384"));
    }
    if !(16..=16384).contains(&depth) {
        return Err(Error::param("depth", depth, "must be in 16..=16384"));
    }
    Ok(())
}

/// Checks that a physical parameter is finite and positive.
pub(crate) fn positive(name: &'static str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(Error::param(name, v, "must be finite and > 0")) }
}

/// Checks that a parameter is finite and in `[lo, hi]`.
pub(crate) fn in_range(name: &'static str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(Error::param(name, v, format!("must be finite and in [{lo}, {hi}]")))
    }
}

/// Checks that a parameter is finite and non-negative.
pub(crate) fn non_negative(name: &'static str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(Error::param(name, v, "must be finite and >= 0")) }
}

/// A smooth random periodic function of angle: a sum of harmonics with random phases and
/// amplitudes falling as `1/k`, scaled so its largest harmonic has amplitude `amp`.
#[derive(Debug, Clone)]
pub(crate) struct Harmonics {
    terms: Vec<(f64, f64, f64, f64)>, // (k, amplitude, phase, phase rate per metre of pullback)
}

impl Harmonics {
    pub(crate) fn draw(rng: &mut Rng, amp: f64, kmin: usize, kmax: usize, rate: f64) -> Self {
        let terms = (kmin..=kmax)
            .map(|k| {
                let a = amp * rng.range(0.3, 1.0) / (k - kmin + 1) as f64;
                (k as f64, a, rng.range(0.0, std::f64::consts::TAU), rng.range(-rate, rate))
            })
            .collect();
        Self { terms }
    }

    pub(crate) fn eval(&self, theta: f64, z: f64) -> f64 {
        self.terms.iter().map(|&(k, a, p, w)| a * (k * theta + p + w * z).sin()).sum()
    }
}

/// Smallest absolute angular difference in `[0, pi]`.
pub(crate) fn ang_dist(a: f64, b: f64) -> f64 {
    crate::warp::circular_distance(a, b, std::f64::consts::TAU)
}

/// Depth interval (radii) where the ray at angle `theta` crosses a circle of radius `rho`
/// centred at polar position (`r_c`, `theta_c`).
pub(crate) fn ray_circle(theta: f64, r_c: f64, theta_c: f64, rho: f64) -> Option<(f64, f64)> {
    let dt = theta - theta_c;
    let along = r_c * dt.cos();
    let perp = r_c * dt.sin();
    let disc = rho * rho - perp * perp;
    (disc > 0.0 && along > 0.0).then(|| (along - disc.sqrt(), along + disc.sqrt()))
}
