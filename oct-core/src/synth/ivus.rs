//! Intravascular ultrasound scene: catheter ring, blood-filled lumen, intima / media /
//! adventitia, an eccentric plaque and a calcium arc with its acoustic shadow.
//!
//! Default lengths (assumptions typical of 40 - 60 MHz coronary IVUS): imaging range 5 mm,
//! catheter radius 0.45 mm, lumen about 1.6 mm, intima 0.15 mm, media 0.2 mm.

use crate::params::{Check, Checked};
use std::f64::consts::TAU;

use ndarray::{Array2, Axis};
use rayon::prelude::*;

use super::{Acquisition, Harmonics, Rng, ScattererField, SceneImage, ang_dist, check_size, non_negative, positive};
use crate::{Error, Result, Surface, SurfaceSet};

/// Physical parameters of an IVUS scene (SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct IvusParams {
    /// Radius covered by the depth axis (m).
    pub range_m: f64,
    /// Catheter outer radius (m); its ring is drawn from 80 % of it.
    pub catheter_radius_m: f64,
    /// Mean lumen radius (m).
    pub lumen_radius_m: f64,
    /// Lumen shape irregularity (m).
    pub lumen_irregularity_m: f64,
    /// Offset of the lumen centre from the catheter (m): eccentric catheter position.
    pub eccentricity_m: f64,
    /// Intima thickness (m).
    pub intima_m: f64,
    /// Media thickness (m).
    pub media_m: f64,
    /// Plaque angular half-width (rad); 0 for none.
    pub plaque_half_width_rad: f64,
    /// Maximum plaque thickness (m).
    pub plaque_thickness_m: f64,
    /// Calcium angular half-width (rad); 0 for none.
    pub calcium_half_width_rad: f64,
    /// Calcium thickness (m).
    pub calcium_thickness_m: f64,
    /// Backscatter of blood, intima, media, adventitia, plaque, calcium.
    pub backscatter: [f64; 6],
    /// Attenuation (1/m), applied beyond the lumen.
    pub mu_t: f64,
    /// Speckle, noise and display.
    pub acquisition: Acquisition,
}

impl Default for IvusParams {
    fn default() -> Self {
        Self {
            range_m: 5.0e-3,
            catheter_radius_m: 0.45e-3,
            lumen_radius_m: 1.6e-3,
            lumen_irregularity_m: 0.12e-3,
            eccentricity_m: 0.3e-3,
            intima_m: 0.15e-3,
            media_m: 0.20e-3,
            plaque_half_width_rad: 0.9,
            plaque_thickness_m: 0.6e-3,
            calcium_half_width_rad: 0.45,
            calcium_thickness_m: 0.12e-3,
            backscatter: [0.0015, 0.20, 0.01, 0.10, 0.08, 1.2],
            mu_t: 0.9e3,
            acquisition: Acquisition {
                speckle_sigma_aline: 1.2,
                speckle_sigma_depth: 1.5,
                noise_floor: 5e-5,
                dynamic_range_db: 45.0,
                top_db: 2.0,
            },
        }
    }
}

impl IvusParams {
    /// Checks the values (the rules are its [`Check`] implementation), naming the first
    /// one out of range.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(self.clone())
    }
}

impl Check for IvusParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        positive("range_m", self.range_m)?;
        positive("catheter_radius_m", self.catheter_radius_m)?;
        if self.lumen_radius_m <= self.catheter_radius_m || !self.lumen_radius_m.is_finite() {
            return Err(Error::param("lumen_radius_m", self.lumen_radius_m, "must exceed the catheter radius"));
        }
        if self.catheter_radius_m >= self.range_m {
            return Err(Error::param("catheter_radius_m", self.catheter_radius_m, "must lie inside the imaging range"));
        }
        for (n, v) in [
            ("lumen_irregularity_m", self.lumen_irregularity_m),
            ("eccentricity_m", self.eccentricity_m),
            ("intima_m", self.intima_m),
            ("media_m", self.media_m),
            ("plaque_half_width_rad", self.plaque_half_width_rad),
            ("plaque_thickness_m", self.plaque_thickness_m),
            ("calcium_half_width_rad", self.calcium_half_width_rad),
            ("calcium_thickness_m", self.calcium_thickness_m),
            ("mu_t", self.mu_t),
        ] {
            non_negative(n, v)?;
        }
        for b in self.backscatter {
            non_negative("backscatter", b)?;
        }
        self.acquisition.check()
    }
}

/// A seeded IVUS scene.
#[derive(Debug, Clone)]
pub struct IvusScene {
    n_alines: usize,
    depth: usize,
    seed: u64,
    params: Checked<IvusParams>,
    shape: Harmonics,
    ecc_theta: f64,
    plaque_theta: f64,
    calcium_theta: f64,
}

#[derive(Debug, Clone, Copy)]
struct Ray {
    lumen: f64,
    plaque: f64, // outer radius of plaque (== lumen where none)
    calcium: Option<(f64, f64)>,
    media_in: f64,
    media_out: f64,
}

impl IvusScene {
    /// Draws a scene of `n_alines x depth` from `seed`.
    ///
    /// ```
    /// use oct_core::synth::{IvusParams, IvusScene};
    /// let s = IvusScene::new(512, 256, 4, IvusParams::default())?.render()?;
    /// assert_eq!(s.surfaces.len(), 5);
    /// # Ok::<(), oct_core::Error>(())
    /// ```
    pub fn new(n_alines: usize, depth: usize, seed: u64, params: IvusParams) -> Result<Self> {
        check_size(n_alines, depth)?;
        let params = params.check()?;
        let mut rng = Rng::new(seed);
        let shape = Harmonics::draw(&mut rng, params.lumen_irregularity_m, 2, 6, 0.0);
        let ecc_theta = rng.range(0.0, TAU);
        let plaque_theta = rng.range(0.0, TAU);
        let calcium_theta = (plaque_theta + rng.range(-0.3, 0.3)).rem_euclid(TAU);
        Ok(Self { n_alines, depth, seed, params, shape, ecc_theta, plaque_theta, calcium_theta })
    }

    /// Frame shape `(n_alines, depth)`.
    pub fn shape(&self) -> (usize, usize) {
        (self.n_alines, self.depth)
    }

    /// Metres per depth sample.
    pub fn pixel_size_m(&self) -> f64 {
        self.params.range_m / self.depth as f64
    }

    fn ray(&self, i: usize) -> Ray {
        let p = &self.params;
        let theta = TAU * i as f64 / self.n_alines as f64;
        // Lumen seen from an off-centre catheter: a shifted, irregular circle.
        let r0 = p.lumen_radius_m + self.shape.eval(theta, 0.0);
        let e = p.eccentricity_m.min(0.8 * r0);
        let dt = theta - self.ecc_theta;
        let lumen = (e * dt.cos() + (r0 * r0 - (e * dt.sin()).powi(2)).max(0.0).sqrt()).max(p.catheter_radius_m * 1.1);
        let pa = ang_dist(theta, self.plaque_theta);
        let pt = if p.plaque_half_width_rad > 0.0 && pa < p.plaque_half_width_rad {
            p.plaque_thickness_m * (1.0 - (pa / p.plaque_half_width_rad).powi(2))
        } else {
            0.0
        };
        // Plaque grows inwards (narrowing the lumen) and outwards in equal parts.
        let lumen = (lumen - 0.5 * pt).max(p.catheter_radius_m * 1.1);
        let plaque = lumen + pt;
        let media_in = plaque + p.intima_m;
        let media_out = media_in + p.media_m;
        let calcium = (p.calcium_half_width_rad > 0.0
            && ang_dist(theta, self.calcium_theta) < p.calcium_half_width_rad
            && pt > 0.0)
            .then(|| {
                let top = lumen + 0.35 * pt;
                (top, top + p.calcium_thickness_m)
            });
        Ray { lumen, plaque, calcium, media_in, media_out }
    }

    /// Renders the scene with speckle from the seed.
    pub fn render(&self) -> Result<SceneImage> {
        let shape = (self.n_alines, self.depth);
        let acq = &self.params.acquisition;
        let speckle = ScattererField::new(shape.0, shape.1, self.seed ^ 0x1705_0001)
            .intensity(acq.speckle_sigma_aline, acq.speckle_sigma_depth);
        let rays: Vec<Ray> = (0..self.n_alines).map(|i| self.ray(i)).collect();
        let dz = self.pixel_size_m();
        let p = &self.params;
        let [blood, intima, media, adventitia, plaque_b, calcium_b] = p.backscatter;
        let fac = (-2.0 * p.mu_t * dz).exp();
        let mut mean = Array2::<f32>::zeros(shape);
        mean.axis_iter_mut(Axis(0)).into_par_iter().enumerate().for_each(|(i, mut row)| {
            let g = rays[i];
            let rc_in = 0.8 * p.catheter_radius_m;
            let mut att = 1.0f64;
            for (d, o) in row.iter_mut().enumerate() {
                let r = d as f64 * dz;
                let v = if r < rc_in {
                    0.0
                } else if r <= p.catheter_radius_m {
                    // Bright catheter ring with ring-down.
                    0.9
                } else if r < g.lumen {
                    blood
                } else if let Some((_, c1)) = g.calcium.filter(|&(c0, _)| r >= c0) {
                    if r <= c1 { calcium_b * att } else { 0.0 } // acoustic shadow behind calcium
                } else if r < g.plaque {
                    plaque_b * att
                } else if r < g.media_in {
                    intima * att
                } else if r < g.media_out {
                    media * att
                } else {
                    adventitia * att
                };
                if r >= g.lumen {
                    att *= fac;
                }
                *o = v as f32;
            }
        });
        let (image, intensity) = p.acquisition.finish(&mean, &speckle, self.seed ^ 0x1705_0002);
        let surfaces = self.surfaces(&rays, dz)?;
        Ok(SceneImage { image, intensity, mean_intensity: mean, surfaces })
    }

    fn surfaces(&self, rays: &[Ray], dz: f64) -> Result<SurfaceSet> {
        let n = self.n_alines;
        let last = (self.depth - 1) as f32;
        let px = |m: f64| ((m / dz) as f32).min(last);
        let p = &self.params;
        let col = |f: &dyn Fn(&Ray) -> (f64, f64, bool)| {
            let mut u = Vec::with_capacity(n);
            let mut l = Vec::with_capacity(n);
            let mut pr = Vec::with_capacity(n);
            for r in rays {
                let (a, b, present) = f(r);
                u.push(px(a));
                l.push(px(b));
                pr.push(if present && (a / dz) < last as f64 { 1.0 } else { 0.0 });
            }
            (u, l, pr)
        };
        let mk = |name: &str, (u, l, pr): (Vec<f32>, Vec<f32>, Vec<f32>)| Surface::new(name, u, l, pr);
        SurfaceSet::new(vec![
            mk("catheter", col(&|_| (0.8 * p.catheter_radius_m, p.catheter_radius_m, true)))?,
            mk("lumen", col(&|r| (p.catheter_radius_m, r.lumen, true)))?,
            mk("wall", col(&|r| (r.lumen, r.media_out, true)))?,
            mk("plaque", col(&|r| (r.lumen, r.plaque, r.plaque > r.lumen + 1e-9)))?,
            mk("calcium", col(&|r| r.calcium.map_or((0.0, 0.0, false), |(a, b)| (a, b, true))))?,
        ])
    }
}
