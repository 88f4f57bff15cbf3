//! Rotational endoscopic OCT scene: double sheath ring, lumen, tissue surface with folds
//! and polyps, layered tissue (mucosa, submucosa, muscularis propria) with per-layer
//! backscatter and Beer-Lambert attenuation, submucosal vessels, a guide-wire shadow and
//! tissue pressed against the sheath (a contact arc).
//!
//! Default lengths are typical of GI OCT and are assumptions, not measurements: imaging
//! range 2.5 mm from the probe axis, sheath 0.40 - 0.50 mm, lumen about 0.9 mm, mucosa
//! 0.30 mm, submucosa 0.35 mm; attenuation 5, 3 and 6 mm^-1.

use crate::params::{Check, Checked};
use std::f64::consts::TAU;

use ndarray::{Array2, Axis};
use rayon::prelude::*;

use super::{
    Acquisition, Harmonics, Rng, ScattererField, SceneImage, ang_dist, check_size, non_negative, positive, ray_circle,
};
use crate::{Error, Result, Surface, SurfaceSet};

/// A tissue layer: thickness, relative backscatter and attenuation coefficient.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layer {
    /// Thickness (m).
    pub thickness_m: f64,
    /// Backscatter relative to the sheath reflection (linear).
    pub backscatter: f64,
    /// Attenuation coefficient mu_t (1/m); intensity falls as `exp(-2 mu_t z)`.
    pub mu_t: f64,
}

/// Physical parameters of an OCT scene (SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct OctParams {
    /// Radius covered by the depth axis (m): depth sample `d` lies at `d * range_m / depth`.
    pub range_m: f64,
    /// Inner radius of the sheath (m).
    pub sheath_inner_m: f64,
    /// Outer radius of the sheath (m).
    pub sheath_outer_m: f64,
    /// Peak intensity of the two sheath interface reflections.
    pub sheath_reflection: f64,
    /// Backscatter inside the sheath wall.
    pub sheath_backscatter: f64,
    /// Mean radius of the tissue surface (m).
    pub lumen_radius_m: f64,
    /// Rectangular lumen (half-width, half-height in m) instead of a round one, like the
    /// thesis' rectangular phantom tube; folds and polyps still add to it.
    pub lumen_rectangle_m: Option<(f64, f64)>,
    /// Amplitude of the mucosal folds (m).
    pub fold_amplitude_m: f64,
    /// Number of polyps.
    pub polyps: usize,
    /// Polyp height towards the probe (m).
    pub polyp_height_m: f64,
    /// Polyp angular half-width (rad).
    pub polyp_width_rad: f64,
    /// Push the tissue against the sheath over one arc (a contact arc).
    pub contact: bool,
    /// Mucosa, submucosa, muscularis propria.
    pub layers: [Layer; 3],
    /// Relative variation of the layer thicknesses around the circumference.
    pub thickness_variation: f64,
    /// Number of submucosal vessels.
    pub vessels: usize,
    /// Vessel radius range (m).
    pub vessel_radius_m: (f64, f64),
    /// Draw a guide wire with its shadow.
    pub guide_wire: bool,
    /// Angular half-width of the guide wire (rad).
    pub wire_width_rad: f64,
    /// Speckle, noise and display.
    pub acquisition: Acquisition,
}

impl Default for OctParams {
    fn default() -> Self {
        Self {
            range_m: 2.5e-3,
            sheath_inner_m: 0.40e-3,
            sheath_outer_m: 0.50e-3,
            sheath_reflection: 1.0,
            sheath_backscatter: 0.002,
            lumen_radius_m: 0.95e-3,
            lumen_rectangle_m: None,
            fold_amplitude_m: 0.12e-3,
            polyps: 1,
            polyp_height_m: 0.30e-3,
            polyp_width_rad: 0.30,
            contact: true,
            layers: [
                Layer { thickness_m: 0.30e-3, backscatter: 0.04, mu_t: 5.0e3 },
                Layer { thickness_m: 0.35e-3, backscatter: 0.008, mu_t: 3.0e3 },
                Layer { thickness_m: 0.60e-3, backscatter: 0.03, mu_t: 6.0e3 },
            ],
            thickness_variation: 0.2,
            vessels: 3,
            vessel_radius_m: (0.04e-3, 0.10e-3),
            guide_wire: true,
            wire_width_rad: 0.10,
            acquisition: Acquisition {
                speckle_sigma_aline: 0.8,
                speckle_sigma_depth: 1.0,
                noise_floor: 3e-5,
                dynamic_range_db: 48.0,
                top_db: 3.0,
            },
        }
    }
}

impl OctParams {
    /// The names [`OctParams::preset`] knows, in the order `denurd-eval` reports them.
    pub const PRESETS: [&'static str; 5] = ["vascular", "airway", "digestive", "tube", "colon"];

    /// Scene types of the thesis' De-NURD evaluation (sec. 2.6.1): `vascular`
    /// (intravascular OCT: small lumen, thin wall layers, guide wire), `airway` (wide lumen,
    /// strong folds), `digestive` (capsule-like: large lumen, few features, coarse speckle),
    /// `tube` (rectangular homogeneous phantom tube) and `colon` (the colon phantom, the
    /// default parameters).
    ///
    /// ```
    /// use oct_core::synth::OctParams;
    /// assert!(OctParams::preset("tube")?.lumen_rectangle_m.is_some());
    /// assert!(OctParams::preset("heart").is_err());
    /// # Ok::<(), oct_core::Error>(())
    /// ```
    pub fn preset(name: &str) -> Result<Self> {
        let d = Self::default();
        Ok(match name {
            "vascular" => Self {
                lumen_radius_m: 1.1e-3,
                fold_amplitude_m: 0.05e-3,
                polyps: 0,
                contact: false,
                layers: [
                    Layer { thickness_m: 0.15e-3, backscatter: 0.05, mu_t: 6e3 },
                    Layer { thickness_m: 0.20e-3, backscatter: 0.01, mu_t: 4e3 },
                    Layer { thickness_m: 0.60e-3, backscatter: 0.03, mu_t: 5e3 },
                ],
                vessels: 0,
                ..d
            },
            "airway" => Self {
                range_m: 3.0e-3,
                lumen_radius_m: 1.5e-3,
                fold_amplitude_m: 0.25e-3,
                polyps: 0,
                guide_wire: false,
                ..d
            },
            "digestive" => {
                let mut p = Self {
                    range_m: 3.5e-3,
                    lumen_radius_m: 2.0e-3,
                    fold_amplitude_m: 0.1e-3,
                    polyps: 0,
                    vessels: 1,
                    guide_wire: false,
                    contact: false,
                    ..d
                };
                p.acquisition.speckle_sigma_aline = 1.5;
                p.acquisition.speckle_sigma_depth = 1.5;
                p
            }
            "tube" => Self {
                lumen_rectangle_m: Some((0.9e-3, 0.7e-3)),
                fold_amplitude_m: 0.0,
                polyps: 0,
                contact: false,
                vessels: 0,
                guide_wire: false,
                thickness_variation: 0.0,
                layers: [Layer { thickness_m: 2e-3, backscatter: 0.03, mu_t: 3e3 }; 3],
                ..d
            },
            "colon" => d,
            other => {
                return Err(Error::param("scene preset", other, "one of vascular, airway, digestive, tube, colon"));
            }
        })
    }

    /// A homogeneous, non-attenuating phantom filling the whole field: no sheath features,
    /// no structure; for speckle statistics.
    pub fn homogeneous(backscatter: f64, mu_t: f64) -> Self {
        let mut p = Self {
            sheath_reflection: 0.0,
            sheath_backscatter: 0.0,
            lumen_radius_m: 0.0,
            sheath_inner_m: 0.0,
            sheath_outer_m: 0.0,
            fold_amplitude_m: 0.0,
            polyps: 0,
            contact: false,
            thickness_variation: 0.0,
            vessels: 0,
            guide_wire: false,
            ..Self::default()
        };
        p.layers = [Layer { thickness_m: 1.0, backscatter, mu_t }; 3];
        p
    }

    /// Checks the values (the rules are its [`Check`] implementation), naming the first
    /// one out of range.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(self.clone())
    }
}

impl Check for OctParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        positive("range_m", self.range_m)?;
        non_negative("sheath_inner_m", self.sheath_inner_m)?;
        non_negative("lumen_radius_m", self.lumen_radius_m)?;
        if let Some((hw, hh)) = self.lumen_rectangle_m {
            positive("lumen_rectangle_m.0", hw)?;
            positive("lumen_rectangle_m.1", hh)?;
        }
        if self.sheath_outer_m < self.sheath_inner_m || !self.sheath_outer_m.is_finite() {
            return Err(Error::param("sheath_outer_m", self.sheath_outer_m, "must be >= sheath_inner_m"));
        }
        if self.sheath_outer_m >= self.range_m {
            return Err(Error::param("sheath_outer_m", self.sheath_outer_m, "must lie inside the imaging range"));
        }
        for (n, v) in [
            ("sheath_reflection", self.sheath_reflection),
            ("sheath_backscatter", self.sheath_backscatter),
            ("fold_amplitude_m", self.fold_amplitude_m),
            ("polyp_height_m", self.polyp_height_m),
            ("polyp_width_rad", self.polyp_width_rad),
            ("thickness_variation", self.thickness_variation),
            ("wire_width_rad", self.wire_width_rad),
            ("vessel_radius_m.0", self.vessel_radius_m.0),
        ] {
            non_negative(n, v)?;
        }
        if self.vessel_radius_m.1 < self.vessel_radius_m.0 {
            return Err(Error::param(
                "vessel_radius_m",
                format!("{} m .. {} m", self.vessel_radius_m.0, self.vessel_radius_m.1),
                "needs min <= max",
            ));
        }
        if self.thickness_variation >= 1.0 {
            return Err(Error::param("thickness_variation", self.thickness_variation, "must be < 1"));
        }
        if self.polyps > 64 || self.vessels > 256 {
            return Err(Error::param(
                "polyps / vessels",
                self.polyps.max(self.vessels),
                "at most 64 polyps and 256 vessels",
            ));
        }
        for l in &self.layers {
            positive("layer thickness_m", l.thickness_m)?;
            non_negative("layer backscatter", l.backscatter)?;
            non_negative("layer mu_t", l.mu_t)?;
        }
        self.acquisition.check()
    }
}

#[derive(Debug, Clone)]
struct Polyp {
    theta: f64,
    z: f64,
}

#[derive(Debug, Clone)]
struct Vessel {
    theta: f64,
    /// Depth below the mucosa/submucosa boundary as a fraction of the submucosa.
    frac: f64,
    radius: f64,
    drift: f64,
}

/// A seeded OCT scene: parameters plus the random geometry drawn from the seed.
#[derive(Debug, Clone)]
pub struct OctScene {
    n_alines: usize,
    depth: usize,
    seed: u64,
    params: Checked<OctParams>,
    folds: Harmonics,
    thick: [Harmonics; 3],
    polyps: Vec<Polyp>,
    vessels: Vec<Vessel>,
    wire_theta: f64,
    contact_theta: f64,
}

/// Builder for [`OctScene`].
#[derive(Debug, Clone)]
pub struct OctSceneBuilder {
    n_alines: usize,
    depth: usize,
    seed: u64,
    params: OctParams,
}

impl OctSceneBuilder {
    /// Seed of the geometry and the speckle (default 0).
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    /// Physical parameters (default [`OctParams::default`]).
    pub fn params(mut self, params: OctParams) -> Self {
        self.params = params;
        self
    }
    /// Validates the parameters and draws the geometry.
    pub fn build(self) -> Result<OctScene> {
        check_size(self.n_alines, self.depth)?;
        let params = self.params.check()?;
        let p = &params;
        let mut rng = Rng::new(self.seed);
        let folds = Harmonics::draw(&mut rng, p.fold_amplitude_m, 3, 9, 600.0);
        let thick = [0, 1, 2].map(|_| Harmonics::draw(&mut rng, p.thickness_variation, 1, 4, 300.0));
        let polyps = (0..p.polyps).map(|_| Polyp { theta: rng.range(0.0, TAU), z: rng.range(0.5e-3, 4e-3) }).collect();
        let vessels = (0..p.vessels)
            .map(|_| Vessel {
                theta: rng.range(0.0, TAU),
                frac: rng.range(0.3, 0.7),
                radius: rng.range(p.vessel_radius_m.0, p.vessel_radius_m.1),
                drift: rng.range(-150.0, 150.0),
            })
            .collect();
        let wire_theta = rng.range(0.0, TAU);
        let contact_theta = (wire_theta + rng.range(1.5, TAU - 1.5)).rem_euclid(TAU);
        Ok(OctScene {
            n_alines: self.n_alines,
            depth: self.depth,
            seed: self.seed,
            params,
            folds,
            thick,
            polyps,
            vessels,
            wire_theta,
            contact_theta,
        })
    }
}

/// Per-A-line geometry, in metres.
#[derive(Debug, Clone, Copy)]
struct ALineGeometry {
    surface: f64,
    b1: f64,
    b2: f64,
    b3: f64,
    shadowed: bool,
    wire_r: f64,
}

impl OctScene {
    /// Starts a builder for frames of `n_alines x depth`.
    ///
    /// ```
    /// use oct_core::synth::OctScene;
    /// let s = OctScene::builder(832, 512).seed(1).build()?.render()?;
    /// assert_eq!(s.image.dim(), (832, 512));
    /// assert!(s.surfaces.get("sheath").is_some());
    /// # Ok::<(), oct_core::Error>(())
    /// ```
    pub fn builder(n_alines: usize, depth: usize) -> OctSceneBuilder {
        OctSceneBuilder { n_alines, depth, seed: 0, params: OctParams::default() }
    }

    /// The parameters.
    pub fn params(&self) -> &OctParams {
        &self.params
    }
    /// Frame shape `(n_alines, depth)`.
    pub fn shape(&self) -> (usize, usize) {
        (self.n_alines, self.depth)
    }
    /// Metres per depth sample.
    pub fn pixel_size_m(&self) -> f64 {
        self.params.range_m / self.depth as f64
    }
    /// The seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Renders the static scene (pullback position 0) with speckle from the seed.
    pub fn render(&self) -> Result<SceneImage> {
        let field = ScattererField::new(self.n_alines, self.depth, self.seed ^ 0x5EED_0001);
        let acq = &self.params.acquisition;
        let speckle = field.intensity(acq.speckle_sigma_aline, acq.speckle_sigma_depth);
        self.render_with(0.0, &speckle, &speckle, self.seed ^ 0x5EED_0002)
    }

    /// Renders the scene at pullback position `z_m` (m). The sheath (everything up to the
    /// outer sheath radius) takes its speckle from `sheath_speckle`, the rest from
    /// `tissue_speckle`; both are unit-mean speckle intensity maps of the frame's shape
    /// (see [`ScattererField::intensity`]). This lets a pullback keep the sheath while the
    /// tissue changes and its speckle decorrelates.
    pub fn render_with(
        &self,
        z_m: f64,
        sheath_speckle: &Array2<f32>,
        tissue_speckle: &Array2<f32>,
        noise_seed: u64,
    ) -> Result<SceneImage> {
        self.render_inner(z_m, None, sheath_speckle, tissue_speckle, noise_seed)
    }

    /// Renders the scene with a caller-given tissue surface: `surface_m[i]` is the distance
    /// (m) from the probe axis to the tissue surface along A-line `i`, or `+inf` where no
    /// tissue lies on the A-line. Values inside the sheath are pressed onto its outer
    /// radius (tissue in contact). Layers, vessels and speckle follow as in
    /// [`OctScene::render_with`]; the scene's own folds, polyps and contact arc are not
    /// used. This is how a simulator turns its geometry (a flat phantom at some distance,
    /// indented by the sheath) into B-scans.
    ///
    /// ```
    /// use oct_core::synth::{OctParams, OctScene};
    /// let p = OctParams { guide_wire: false, ..OctParams::default() };
    /// let scene = OctScene::builder(64, 128).params(p).seed(3).build()?;
    /// // Flat tissue 1.2 mm from the axis towards A-line 16, absent on the far side.
    /// let surface: Vec<f64> = (0..64)
    ///     .map(|i| {
    ///         let a = std::f64::consts::TAU * (i as f64 - 16.0) / 64.0;
    ///         if a.cos() > 0.0 { 1.2e-3 / a.cos() } else { f64::INFINITY }
    ///     })
    ///     .collect();
    /// let speckle = oct_core::synth::ScattererField::new(64, 128, 1).intensity(0.8, 1.0);
    /// let img = scene.render_surface(&surface, &speckle, &speckle, 2)?;
    /// let tissue = img.surfaces.get("mucosa").unwrap();
    /// assert!(tissue.is_present(16) && !tissue.is_present(48));
    /// # Ok::<(), oct_core::Error>(())
    /// ```
    pub fn render_surface(
        &self,
        surface_m: &[f64],
        sheath_speckle: &Array2<f32>,
        tissue_speckle: &Array2<f32>,
        noise_seed: u64,
    ) -> Result<SceneImage> {
        if surface_m.len() != self.n_alines {
            return Err(Error::ShapeMismatch {
                what: "surface radii",
                expected: vec![self.n_alines],
                got: vec![surface_m.len()],
            });
        }
        if let Some((i, &v)) = surface_m.iter().enumerate().find(|(_, v)| v.is_nan() || **v < 0.0) {
            return Err(Error::param("surface_m", format!("[{i}] = {v}"), "must be >= 0 or +inf"));
        }
        self.render_inner(0.0, Some(surface_m), sheath_speckle, tissue_speckle, noise_seed)
    }

    fn render_inner(
        &self,
        z_m: f64,
        surface_m: Option<&[f64]>,
        sheath_speckle: &Array2<f32>,
        tissue_speckle: &Array2<f32>,
        noise_seed: u64,
    ) -> Result<SceneImage> {
        let shape = (self.n_alines, self.depth);
        for s in [sheath_speckle, tissue_speckle] {
            if s.dim() != shape {
                return Err(Error::ShapeMismatch {
                    what: "speckle map",
                    expected: vec![shape.0, shape.1],
                    got: s.shape().to_vec(),
                });
            }
        }
        if !z_m.is_finite() {
            return Err(Error::param("z_m", z_m, "must be finite"));
        }
        let geo: Vec<ALineGeometry> =
            (0..self.n_alines).map(|i| self.aline_geometry(i, z_m, surface_m.map(|s| s[i]))).collect();
        let dz = self.pixel_size_m();
        let p = &self.params;
        let sheath_end_px = (p.sheath_outer_m / dz + 3.0).ceil() as usize;
        let mut mean = Array2::<f32>::zeros(shape);
        mean.axis_iter_mut(Axis(0)).into_par_iter().enumerate().for_each(|(i, mut row)| {
            let g = geo[i];
            let theta = TAU * i as f64 / self.n_alines as f64;
            let vessels: Vec<(f64, f64)> = self
                .vessels
                .iter()
                .filter_map(|v| {
                    let rc = g.b1 + v.frac * (g.b2 - g.b1);
                    ray_circle(theta, rc, v.theta + v.drift * z_m, v.radius)
                })
                .collect();
            self.fill_aline(row.as_slice_mut().expect("standard layout"), &g, &vessels, dz);
        });
        // Sheath speckle up to just past the sheath, tissue speckle beyond.
        let speckle = if std::ptr::eq(sheath_speckle, tissue_speckle) {
            std::borrow::Cow::Borrowed(tissue_speckle)
        } else {
            let mut s = tissue_speckle.clone();
            let e = sheath_end_px.min(self.depth);
            s.slice_mut(ndarray::s![.., ..e]).assign(&sheath_speckle.slice(ndarray::s![.., ..e]));
            std::borrow::Cow::Owned(s)
        };
        let (image, intensity) = p.acquisition.finish(&mean, &speckle, noise_seed);
        let surfaces = self.surfaces(&geo, dz)?;
        Ok(SceneImage { image, intensity, mean_intensity: mean, surfaces })
    }

    fn aline_geometry(&self, i: usize, z: f64, surface: Option<f64>) -> ALineGeometry {
        let p = &self.params;
        let theta = TAU * i as f64 / self.n_alines as f64;
        let s = match surface {
            Some(s) => s,
            None => self.model_surface(theta, z),
        };
        let s = s.max(p.sheath_outer_m);
        let t = |k: usize| p.layers[k].thickness_m * (1.0 + self.thick[k].eval(theta, z).clamp(-0.9, 0.9));
        let b1 = s + t(0);
        let b2 = b1 + t(1);
        let b3 = b2 + t(2);
        let shadowed = p.guide_wire && ang_dist(theta, self.wire_theta) < p.wire_width_rad;
        let wire_r = p.sheath_outer_m + 0.35 * (s - p.sheath_outer_m).max(0.0) + 0.03e-3;
        ALineGeometry { surface: s, b1, b2, b3, shadowed, wire_r }
    }

    fn model_surface(&self, theta: f64, z: f64) -> f64 {
        let p = &self.params;
        let base = match p.lumen_rectangle_m {
            Some((hw, hh)) => (hw / theta.cos().abs().max(1e-9)).min(hh / theta.sin().abs().max(1e-9)),
            None => p.lumen_radius_m,
        };
        let mut s = base + self.folds.eval(theta, z);
        for poly in &self.polyps {
            let a = ang_dist(theta, poly.theta);
            let along = ((z - poly.z) / 1.5e-3).powi(2);
            s -= p.polyp_height_m * (-(a / p.polyp_width_rad.max(1e-9)).powi(2) - along).exp();
        }
        if p.contact {
            let a = ang_dist(theta, self.contact_theta);
            s -= (p.lumen_radius_m - p.sheath_outer_m + 0.1e-3).max(0.0) * (-(a / 0.35).powi(2)).exp();
        }
        s
    }

    fn fill_aline(&self, out: &mut [f32], g: &ALineGeometry, vessels: &[(f64, f64)], dz: f64) {
        let p = &self.params;
        let spec_w = (1.2 * dz).max(4e-6);
        let layer_fac = p.layers.map(|l| (-2.0 * l.mu_t * dz).exp());
        let mut att = 1.0f64; // two-way transmission accumulated from the tissue surface
        for (d, o) in out.iter_mut().enumerate() {
            let r = d as f64 * dz;
            let mut v = 0.0f64;
            // Sheath: weak bulk scattering and two interface reflections.
            if r >= p.sheath_inner_m && r <= p.sheath_outer_m {
                v += p.sheath_backscatter;
            }
            for rb in [p.sheath_inner_m, p.sheath_outer_m] {
                let x = (r - rb) / spec_w;
                if x.abs() < 4.0 {
                    v += p.sheath_reflection * (-0.5 * x * x).exp();
                }
            }
            if g.shadowed {
                let x = (r - g.wire_r) / (2.0 * spec_w);
                if x.abs() < 4.0 {
                    v += 0.8 * p.sheath_reflection * (-0.5 * x * x).exp();
                }
                *o = v as f32;
                continue;
            }
            if r >= g.surface {
                let k = if r < g.b1 {
                    0
                } else if r < g.b2 {
                    1
                } else {
                    2
                };
                let in_vessel = vessels.iter().any(|&(a, b)| r >= a && r <= b);
                let (b, f) = if in_vessel {
                    (0.1 * p.layers[k].backscatter, layer_fac[k].sqrt())
                } else {
                    (p.layers[k].backscatter, layer_fac[k])
                };
                // Entrance reflection at the surface.
                let x = (r - g.surface) / spec_w;
                let spec = if x < 4.0 { 0.15 * p.sheath_reflection * (-0.5 * x * x).exp() } else { 0.0 };
                v += (b + spec) * att;
                att *= f;
            }
            *o = v as f32;
        }
    }

    fn surfaces(&self, geo: &[ALineGeometry], dz: f64) -> Result<SurfaceSet> {
        let n = self.n_alines;
        let last = (self.depth - 1) as f32;
        let px = |m: f64| (m / dz) as f32;
        let p = &self.params;
        let mut out = Vec::new();
        if p.sheath_outer_m > 0.0 {
            out.push(Surface::new(
                "sheath",
                vec![px(p.sheath_inner_m).min(last); n],
                vec![px(p.sheath_outer_m).min(last); n],
                vec![1.0; n],
            )?);
        }
        let names = ["mucosa", "submucosa", "muscularis"];
        for (k, name) in names.iter().enumerate() {
            let mut up = Vec::with_capacity(n);
            let mut lo = Vec::with_capacity(n);
            let mut pr = Vec::with_capacity(n);
            for g in geo {
                let (a, b) = match k {
                    0 => (g.surface, g.b1),
                    1 => (g.b1, g.b2),
                    _ => (g.b2, g.b3),
                };
                let (a, b) = (px(a), px(b));
                let visible = !g.shadowed && a < last;
                up.push(a.min(last));
                lo.push(b.min(last));
                pr.push(if visible { 1.0 } else { 0.0 });
            }
            out.push(Surface::new(*name, up, lo, pr)?);
        }
        SurfaceSet::new(out)
    }

    /// A-lines where the tissue touches the sheath (the contact arc), as a mask.
    pub fn contact_mask(&self, z_m: f64) -> Vec<bool> {
        (0..self.n_alines)
            .map(|i| self.aline_geometry(i, z_m, None).surface <= self.params.sheath_outer_m + 1e-12)
            .collect()
    }
}
