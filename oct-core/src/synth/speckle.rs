//! Fully developed speckle: a circular complex Gaussian field (the limit of a random-phasor
//! sum of many scatterers per resolution cell) filtered by a Gaussian point-spread function.
//! Its amplitude is Rayleigh distributed (mean / std = sqrt(pi / (4 - pi)) ~ 1.91) and its
//! intensity exponential (contrast 1), whatever the PSF; the PSF only sets the grain size.

use ndarray::{Array2, Axis};
use rayon::prelude::*;

use super::rng::Rng;

/// White circular complex Gaussian scatterer field `(n_alines, depth)`, unit power.
#[derive(Debug, Clone)]
pub struct ScattererField {
    re: Array2<f32>,
    im: Array2<f32>,
}

impl ScattererField {
    /// A new field; A-line `i` uses its own stream of `seed`, so the result does not
    /// depend on the number of threads.
    pub fn new(n_alines: usize, depth: usize, seed: u64) -> Self {
        let mut re = Array2::zeros((n_alines, depth));
        let mut im = Array2::zeros((n_alines, depth));
        fill_normals(&mut re, &mut im, seed, None);
        Self { re, im }
    }

    /// Partially renews the field: `z <- rho z + sqrt(1 - rho^2) w` with fresh white `w`,
    /// so consecutive fields have correlation `rho` and the same statistics (speckle
    /// decorrelation between frames of a pullback).
    pub fn evolve(&mut self, rho: f32, seed: u64) {
        let rho = rho.clamp(0.0, 1.0);
        if rho >= 1.0 {
            return;
        }
        fill_normals(&mut self.re, &mut self.im, seed, Some(rho));
    }

    /// Speckle intensity `|h * z|^2` for a Gaussian PSF with standard deviations
    /// `sigma_aline` and `sigma_depth` (pixels), normalised to unit mean. A sigma of 0 keeps
    /// the field white in that direction.
    pub fn intensity(&self, sigma_aline: f32, sigma_depth: f32) -> Array2<f32> {
        let ka = kernel(sigma_aline);
        let kd = kernel(sigma_depth);
        let re = filter(&self.re, &ka, &kd);
        let im = filter(&self.im, &ka, &kd);
        let mut out = re;
        ndarray::Zip::from(&mut out).and(&im).for_each(|r, &i| *r = *r * *r + i * i);
        // Unit-power white input and a kernel with sum of squares 1 give E|h*z|^2 = 2 for
        // real + imaginary parts of unit variance each: divide by 2 for unit mean intensity.
        out.mapv_inplace(|v| 0.5 * v);
        out
    }
}

fn fill_normals(re: &mut Array2<f32>, im: &mut Array2<f32>, seed: u64, mix: Option<f32>) {
    let (a, b) = mix.map_or((0.0, 1.0), |rho| (rho, (1.0 - rho * rho).sqrt()));
    re.axis_iter_mut(Axis(0)).into_par_iter().zip(im.axis_iter_mut(Axis(0)).into_par_iter()).enumerate().for_each(
        |(i, (mut r, mut m))| {
            let mut rng = Rng::derive(seed, i as u64);
            for (x, y) in r.iter_mut().zip(m.iter_mut()) {
                let (u, v) = rng.normal_pair_f32();
                *x = a * *x + b * u;
                *y = a * *y + b * v;
            }
        },
    );
}

/// Gaussian taps normalised to unit sum of squares (so white noise keeps its power).
fn kernel(sigma: f32) -> Vec<f32> {
    if sigma <= 0.0 || !sigma.is_finite() {
        return vec![1.0];
    }
    let r = (3.0 * sigma).ceil() as i32;
    let k: Vec<f32> = (-r..=r).map(|x| (-(x * x) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let norm = k.iter().map(|v| v * v).sum::<f32>().sqrt();
    k.into_iter().map(|v| v / norm).collect()
}

/// Separable filter: circular along A-lines (axis 0), zero-padded along depth (axis 1).
fn filter(src: &Array2<f32>, ka: &[f32], kd: &[f32]) -> Array2<f32> {
    let (n, w) = src.dim();
    // Depth pass, row by row (contiguous).
    let mut tmp = Array2::zeros((n, w));
    let rd = (kd.len() / 2) as isize;
    tmp.axis_iter_mut(Axis(0)).into_par_iter().zip(src.axis_iter(Axis(0)).into_par_iter()).for_each(|(mut o, s)| {
        let s = s.as_slice().expect("standard layout");
        let o = o.as_slice_mut().expect("standard layout");
        if kd.len() == 1 {
            o.copy_from_slice(s);
            return;
        }
        for (t, &kv) in kd.iter().enumerate() {
            let off = t as isize - rd;
            let (lo, hi) = ((-off).max(0) as usize, (w as isize - off).min(w as isize).max(0) as usize);
            for j in lo..hi {
                o[j] += kv * s[(j as isize + off) as usize];
            }
        }
    });
    if ka.len() == 1 {
        return tmp;
    }
    // A-line pass: each output row is a weighted sum of whole neighbouring rows.
    let ra = (ka.len() / 2) as isize;
    let mut out = Array2::zeros((n, w));
    out.axis_iter_mut(Axis(0)).into_par_iter().enumerate().for_each(|(i, mut o)| {
        let o = o.as_slice_mut().expect("standard layout");
        for (t, &kv) in ka.iter().enumerate() {
            let src_row = (i as isize + t as isize - ra).rem_euclid(n as isize) as usize;
            let s = tmp.row(src_row);
            let s = s.as_slice().expect("standard layout");
            for (x, &y) in o.iter_mut().zip(s) {
                *x += kv * y;
            }
        }
    });
    out
}
