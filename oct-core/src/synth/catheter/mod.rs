//! A physically grounded catheter OCT simulator: a 3-D lumen (or phantom) in tissue
//! coordinates, a probe rotating inside a sheath, a pullback, and NURD that comes from the
//! motor's angular velocity rather than from warping a finished image.
//!
//! A-line `i` of frame `k` is acquired at time `t = (k n + i) / f_A`, at beam angle
//! `theta(t)` from the motor model ([`motor`]) and at lens position `z(t) = z_0 + v t`. It
//! samples the scene along the beam:
//!
//! ```text
//! A(r) = (h * [sqrt(beta(r) T(r) G(r)) g(u, d, z) + sum_m sqrt(R_m T(r_m) G(r_m)) delta(r - r_m)])(r) + n(r)
//! I(r) = |A(r)|^2,   T(r) = exp(-2 int_0^r mu_t),   G(r) = 10^(-rolloff r / 10 range) / (1 + ((r - r_f) / z_R)^2)
//! ```
//!
//! with `beta`, `mu_t` the backscatter and attenuation of the region the beam is in
//! (sheath, lumen content, mucosa / submucosa / muscularis, vessels, glands, phantom),
//! `g` the tissue-fixed complex scatterer field ([`field`]: the same point gives the same
//! speckle, a moved imaging plane decorrelates it), `R_m` the specular reflections of the
//! sheath surfaces, tissue surface, guide wire and rotating optics, `h` the axial
//! point-spread function (Gaussian, FWHM = axial resolution), and `n` complex Gaussian
//! detection noise of mean power `noise_floor`. Artefacts (bright A-lines, streaks, ghost
//! and DC lines) are added per A-line index, and the display mapping (log or linear,
//! window, gamma, quantisation, saturation) turns `I` into values in `[0, 1]`.
//!
//! Every frame comes with its truth ([`CatheterFrame`]): the warp in the project's
//! convention against the true beam angles and relative to frame 0, all surfaces with
//! presence, the contact arc and the lens position.
//!
//! ```
//! use oct_core::synth::catheter::{CatheterParams, CatheterSim, NurdLevel, Style};
//! let params = CatheterParams::from_style(Style::Clinical, NurdLevel::Mild, 7)?;
//! let mut sim = CatheterSim::new(params, 256, 200, 7)?;
//! let f = sim.next_frame()?;
//! assert_eq!(f.image.dim(), (256, 200));
//! assert!(f.warp_relative.as_slice().iter().all(|&v| v == 0.0)); // frame 0
//! assert!(f.surfaces.get("sheath").is_some() && f.surfaces.get("tissue").is_some());
//! # Ok::<(), oct_core::Error>(())
//! ```

pub mod field;
pub mod motor;
mod params;
mod scene;
pub mod training;

use crate::params::Checked;
use std::f64::consts::TAU;

use ndarray::{Array2, Axis, Zip};
use rayon::prelude::*;

pub use motor::{MotorNurd, MotorWarps};
pub use params::{
    ArtefactParams, CatheterParams, Compression, DisplayParams, GuideWire, MotionParams, NurdLevel, OpticsParams,
    SceneKind, SheathParams, Style, WallParams,
};

use self::field::{Lattice, gaussian, hash3};
use self::motor::Motor;
use self::scene::{Inclusion, Ray, Scene};
use super::{Rng, check_size};
use crate::{Result, Surface, SurfaceSet, WarpVector};

/// Object names of [`CatheterFrame::surfaces`], in order.
pub const OBJECTS: [&str; 5] = ["sheath", "tissue", "mucosa", "submucosa", "muscularis"];

/// One simulated frame and its truth.
#[derive(Debug, Clone)]
pub struct CatheterFrame {
    /// Frame index.
    pub index: usize,
    /// Display image `(n_alines, depth)` in `[0, 1]`.
    pub image: Array2<f32>,
    /// Linear intensity before the display mapping (speckle, noise and artefacts included).
    pub intensity: Array2<f32>,
    /// Warp against the true beam angles: `raw[i] = undistorted[(i + P[i]) mod n]`, where
    /// the undistorted frame has A-line `j` at angle `2 pi j / n`.
    pub warp_absolute: WarpVector,
    /// Warp relative to frame 0 (`raw_k[i] = raw_0[(i + P[i]) mod n]`; frame 0: zeros):
    /// what a stabiliser aligned to frame 0 can recover.
    pub warp_relative: WarpVector,
    /// Surfaces in depth pixels: the objects of [`OBJECTS`], with presence false where the
    /// wall lies beyond the depth range or in a guide-wire shadow (the submucosa and
    /// muscularis also where absent: phantoms, lesions).
    pub surfaces: SurfaceSet,
    /// A-lines where the wall is pressed against the sheath (the contact arc).
    pub contact: Vec<bool>,
    /// Lens position along the pullback at the frame's first A-line (m).
    pub pullback_m: f64,
    /// Acquisition time of the first A-line (s).
    pub time_s: f64,
    /// Beam angle of every A-line (rad, unwrapped).
    pub beam_angles_rad: Vec<f64>,
}

impl CatheterFrame {
    /// The frame's group rotation against the true beam angles (A-lines): the mean of
    /// [`CatheterFrame::warp_absolute`], what one rotation of the whole frame would undo.
    pub fn rotation_px(&self) -> f32 {
        self.warp_absolute.mean()
    }
}

/// A fixed sheath texture around the circumference: 24 random harmonics, unit variance,
/// tabulated at 4096 angles.
fn texture_table(mut rng: Rng) -> Vec<f32> {
    let terms: Vec<(f64, f64, f64)> =
        (0..24).map(|_| (3.0 + rng.below(60) as f64, rng.range(0.2, 1.0), rng.range(0.0, TAU))).collect();
    let norm = (terms.iter().map(|t| t.1 * t.1).sum::<f64>() / 2.0).sqrt();
    (0..4096)
        .map(|i| {
            let th = TAU * i as f64 / 4096.0;
            (terms.iter().map(|&(k, a, p)| a * (k * th + p).sin()).sum::<f64>() / norm) as f32
        })
        .collect()
}

/// Per-A-line truth collected while rendering.
#[derive(Debug, Clone, Copy)]
struct ALineTruth {
    sheath: (f64, f64),
    surface: Option<f64>,
    bounds: [f64; 3],
    lesion: bool,
    shadowed: bool,
    contact: bool,
}

/// The simulator: a scene, a catheter and a running motor. Frames come out in order from
/// [`CatheterSim::next_frame`] (or the iterator, which never ends: use `take`).
#[derive(Debug, Clone)]
pub struct CatheterSim {
    params: Checked<CatheterParams>,
    n: usize,
    depth: usize,
    scene: Scene,
    motor: Motor,
    k: usize,
    inverse0: Option<WarpVector>,
    r0: f64,
    dr: f64,
    gain: Vec<f32>,
    psf: Vec<f32>,
    tissue: Lattice,
    sheath: Lattice,
    fluid: Lattice,
    texture: Vec<f32>,
    texture_seed: u64,
    noise_seed: u64,
    artefact_seed: u64,
}

impl CatheterSim {
    /// A simulator for frames of `n_alines x depth` samples. `seed` draws the scene, the
    /// scatterers, the motor's randomness and the noise (each from its own stream).
    pub fn new(params: CatheterParams, n_alines: usize, depth: usize, seed: u64) -> Result<Self> {
        check_size(n_alines, depth)?;
        let params = params.check()?;
        let o = &params.optics;
        let dr = o.range_m / depth as f64;
        let r0 = o.start_radius_m;
        let gain = (0..depth)
            .map(|j| {
                let r = r0 + j as f64 * dr;
                let x = (r - o.focus_radius_m) / o.rayleigh_m;
                let roll = 10f64.powf(-o.rolloff_db * j as f64 / depth as f64 / 10.0);
                (roll / (1.0 + x * x)) as f32
            })
            .collect();
        // Axial PSF: Gaussian with FWHM = axial resolution, unit sum of squares.
        let sigma = o.axial_res_m / 2.3548 / dr;
        let psf = if sigma < 0.25 {
            vec![1.0]
        } else {
            let rad = (3.0 * sigma).ceil().min(64.0) as i32;
            let k: Vec<f64> = (-rad..=rad).map(|x| (-(x * x) as f64 / (2.0 * sigma * sigma)).exp()).collect();
            let norm = k.iter().map(|v| v * v).sum::<f64>().sqrt();
            k.into_iter().map(|v| (v / norm) as f32).collect()
        };
        let scene = Scene::new(&params, seed);
        let periodic = |radius: f64| {
            let nodes = (TAU * radius / o.lateral_res_m).round().max(1.0);
            (nodes / (TAU * radius), nodes as i64)
        };
        let (inv_u, period_u) = match params.scene {
            SceneKind::FlatPhantom { .. } => (1.0 / o.lateral_res_m, 0),
            _ => periodic(params.wall.lumen_radius_m),
        };
        let inv_d = 2.0 / o.axial_res_m;
        let inv_z = 1.0 / o.elevational_res_m;
        let tissue = Lattice { seed: Rng::derive(seed, 11).next_u64(), inv: [inv_u, inv_d, inv_z], period_u };
        let (inv_us, period_s) = periodic(params.sheath.inner_radius_m);
        let sheath =
            Lattice { seed: Rng::derive(seed, 12).next_u64(), inv: [inv_us, inv_d, inv_z], period_u: period_s };
        let fluid = Lattice { seed: Rng::derive(seed, 13).next_u64(), inv: [inv_us, inv_d, inv_z], period_u: period_s };
        let texture = texture_table(Rng::derive(seed, 14));
        let motor = Motor::new(params.nurd.clone(), n_alines, o.aline_rate_hz, Rng::derive(seed, 15).next_u64());
        Ok(Self {
            n: n_alines,
            depth,
            scene,
            motor,
            k: 0,
            inverse0: None,
            r0,
            dr,
            gain,
            psf,
            tissue,
            sheath,
            fluid,
            texture,
            texture_seed: Rng::derive(seed, 18).next_u64(),
            noise_seed: Rng::derive(seed, 16).next_u64(),
            artefact_seed: Rng::derive(seed, 17).next_u64(),
            params,
        })
    }

    /// The same simulator with the sheath drawn from `seed` instead of the scene's seed:
    /// its speckle, texture and thickness. Two simulators with one sheath seed share one
    /// physical sheath, e.g. a reference recording against a ruler and a later scan of
    /// tissue with the same catheter (internal pullback, [`CatheterParams::internal_pullback`]).
    pub fn with_sheath_seed(mut self, seed: u64) -> Self {
        let sheath_seed = Rng::derive(seed, 0x5EA7).next_u64();
        self.sheath.seed = Rng::derive(sheath_seed, 12).next_u64();
        self.texture = texture_table(Rng::derive(sheath_seed, 14));
        self.texture_seed = Rng::derive(sheath_seed, 18).next_u64();
        self.scene.redraw_sheath(&self.params, sheath_seed);
        self
    }

    /// The sheath texture (relative modulation, unit variance) at beam angle `theta` and
    /// lens position `z`.
    fn texture_at(&self, theta: f64, z: f64) -> f32 {
        let length = self.params.sheath.texture_length_m;
        if length <= 0.0 {
            return self.texture[((theta / TAU * 4096.0) as usize) % 4096];
        }
        // Independent textures at nodes `m * length`, blended with weights whose squares
        // sum to 1 so the variance stays 1 between nodes.
        let x = z / length;
        let m = x.floor();
        let f = x - m;
        let node = |m: i64| -> f64 {
            let mut rng = Rng::derive(self.texture_seed, m as u64);
            let terms: Vec<(f64, f64, f64)> =
                (0..24).map(|_| (3.0 + rng.below(60) as f64, rng.range(0.2, 1.0), rng.range(0.0, TAU))).collect();
            let norm = (terms.iter().map(|t| t.1 * t.1).sum::<f64>() / 2.0).sqrt();
            terms.iter().map(|&(k, a, p)| a * (k * theta + p).sin()).sum::<f64>() / norm
        };
        let h = f * std::f64::consts::FRAC_PI_2;
        (h.cos() * node(m as i64) + h.sin() * node(m as i64 + 1)) as f32
    }

    /// The parameters.
    pub fn params(&self) -> &CatheterParams {
        &self.params
    }

    /// Depth pixel size (m).
    pub fn pixel_size_m(&self) -> f64 {
        self.dr
    }

    /// Radius of depth sample 0 (m).
    pub fn start_radius_m(&self) -> f64 {
        self.r0
    }

    /// Frame period (s): `n_alines / aline_rate`.
    pub fn frame_period_s(&self) -> f64 {
        self.n as f64 / self.params.optics.aline_rate_hz
    }

    /// Renders the next frame.
    pub fn next_frame(&mut self) -> Result<CatheterFrame> {
        let (n, w) = (self.n, self.depth);
        let k = self.k;
        let (theta, times) = self.motor.angles();
        let p = &self.params;
        let z = |t: f64| p.pullback_start_m + p.pullback_speed_m_s * t;
        let reach = self.r0 + (w - 1) as f64 * self.dr;
        // Per-A-line artefacts of this frame, drawn up front (thread-count independent).
        let mut arng = Rng::derive(self.artefact_seed, k as u64);
        let mut bright = vec![1.0f32; n];
        for _ in 0..poisson(&mut arng, p.artefacts.bright_alines) {
            bright[arng.below(n)] = p.artefacts.bright_gain as f32;
        }
        let mut streak = vec![0.0f32; n];
        for _ in 0..poisson(&mut arng, p.artefacts.streaks) {
            let start = arng.below(n);
            let width = 1 + arng.below(p.artefacts.streak_width);
            let level = (p.artefacts.streak_level * p.optics.noise_floor * arng.range(0.5, 1.0)) as f32;
            for j in 0..width {
                streak[(start + j) % n] += level;
            }
        }
        let mut intensity = Array2::<f32>::zeros((n, w));
        let this = &*self;
        let truth: Vec<ALineTruth> = intensity
            .axis_iter_mut(Axis(0))
            .into_par_iter()
            .enumerate()
            .map_init(
                || (vec![0.0f32; w], vec![0.0f32; w], vec![0.0f32; w]),
                |(re, im, att_before), (i, mut row)| {
                    let t = times[i];
                    let th = theta[i].rem_euclid(TAU);
                    let ray = this.scene.ray(th, z(t), t, reach);
                    let aline = (k * n + i) as u64;
                    let row = row.as_slice_mut().expect("standard layout");
                    this.render_aline(&ray, th, z(t), aline, (re, im, att_before), row);
                    if bright[i] != 1.0 || streak[i] > 0.0 {
                        // A bright A-line scales the whole A-line; a streak adds a speckled
                        // grey level over the whole depth.
                        for (j, v) in row.iter_mut().enumerate() {
                            *v *= bright[i];
                            if streak[i] > 0.0 {
                                *v += streak[i] * exp_sample(hash3(this.noise_seed ^ 0x5A, aline as i64, j as i64, 1));
                            }
                        }
                    }
                    let shadowed = ray.wire.is_some();
                    let hit = ray.hit.as_ref();
                    ALineTruth {
                        sheath: ray.sheath,
                        surface: hit.map(|h| h.surface),
                        bounds: hit.map_or([0.0; 3], |h| h.bounds),
                        lesion: hit.is_some_and(|h| h.lesion),
                        shadowed,
                        contact: hit.is_some_and(|h| h.contact),
                    }
                },
            )
            .collect();
        let image = self.display(&intensity);
        // Truth warps.
        let nf = n as f64;
        let warp_absolute = motor::absolute_warp(&theta, k)?;
        let inverse0 = self.inverse0.get_or_insert_with(|| warp_absolute.inverse());
        let warp_relative = if k == 0 {
            WarpVector::zeros(n)?
        } else {
            let r = inverse0.compose(&warp_absolute)?;
            let m = r.mean() as f64;
            let shift = (nf * (m / nf).round()) as f32;
            WarpVector::new(r.into_vec().into_iter().map(|v| v - shift).collect())?
        };
        let surfaces = self.surfaces(&truth)?;
        let contact = truth.iter().map(|t| t.contact).collect();
        self.k += 1;
        Ok(CatheterFrame {
            index: k,
            image,
            intensity,
            warp_absolute,
            warp_relative,
            surfaces,
            contact,
            pullback_m: z(times[0]),
            time_s: times[0],
            beam_angles_rad: theta,
        })
    }

    /// Renders the linear intensity of one A-line into `out`.
    fn render_aline(
        &self,
        ray: &Ray,
        theta: f64,
        z: f64,
        aline: u64,
        (re, im, att_before): (&mut [f32], &mut [f32], &mut [f32]),
        out: &mut [f32],
    ) {
        let p = &self.params;
        let w = self.depth;
        let (dr, r0) = (self.dr, self.r0);
        let wall = &p.wall;
        let sh = &p.sheath;
        let (s_in, s_out) = ray.sheath;
        let z_sheath = if p.internal_pullback { z } else { 0.0 };
        let tex = 1.0 + sh.texture as f32 * self.texture_at(theta, z_sheath);
        let u_sheath = theta * sh.inner_radius_m;
        let shadow = ray.wire.unwrap_or(f64::INFINITY);
        let hit = ray.hit.as_ref();
        let surface = hit.map_or(f64::INFINITY, |h| h.surface);
        let phantom = p.scene != SceneKind::Lumen;
        let c = wall.layer_contrast;
        let mean_b = wall.layers.iter().map(|l| l.backscatter).sum::<f64>() / 3.0;
        let lb = |b: f64| (mean_b + c * (b - mean_b)).max(0.0);
        let layer_b = [lb(wall.layers[0].backscatter), lb(wall.layers[1].backscatter), lb(wall.layers[2].backscatter)];
        let merged_b = 0.5 * (layer_b[0] + layer_b[1]);
        let merged_mu = 0.5 * (wall.layers[0].mu_t + wall.layers[1].mu_t);
        let mut att = 1.0f64;
        let mut sheath_field = self.sheath.line(z_sheath);
        let mut fluid_field = self.fluid.line(z);
        let mut tissue_field = self.tissue.line(z);
        let (mut mu_last, mut step) = (0.0f64, 1.0f64);
        for j in 0..w {
            let r = r0 + j as f64 * dr;
            let (mut beta, mut mu) = (0.0f64, 0.0f64);
            let mut g = (0.0f32, 0.0f32);
            if r < s_in {
                // Inside the catheter: only the bands that turn with the optics.
                if let Some(&(_, _, b)) = sh.inner_bands.iter().find(|b| r >= b.0 && r < b.1) {
                    beta = b;
                    g = fluid_field.sample(theta * r, r);
                }
            } else if r >= shadow {
                // In the guide wire's shadow: no scatterers.
            } else if r < s_out {
                beta = sh.backscatter * tex.max(0.0) as f64;
                mu = sh.mu_t;
                g = sheath_field.sample(u_sheath, r - s_in);
            } else if r < surface {
                beta = wall.lumen_backscatter;
                mu = wall.lumen_mu_t;
                if beta > 0.0 {
                    g = fluid_field.sample(u_sheath, r);
                }
            } else if let Some(h) = hit {
                let delta = r - h.surface;
                let u = h.u0 + delta * h.lat;
                let d = delta * h.cos_in / h.squeeze;
                if phantom {
                    if r < h.bounds[2] {
                        beta = wall.layers[0].backscatter;
                        mu = wall.layers[0].mu_t;
                    }
                } else if r < h.bounds[1] && h.lesion {
                    beta = merged_b;
                    mu = merged_mu;
                } else if r < h.bounds[0] {
                    beta = layer_b[0];
                    mu = wall.layers[0].mu_t;
                } else if r < h.bounds[1] {
                    beta = layer_b[1];
                    mu = wall.layers[1].mu_t;
                } else if r < h.bounds[2] {
                    beta = layer_b[2];
                    mu = wall.layers[2].mu_t;
                } else {
                    beta = wall.deep.backscatter;
                    mu = wall.deep.mu_t;
                }
                for &(a, b, kind) in &h.inclusions {
                    if r >= a && r < b {
                        match kind {
                            Inclusion::Vessel => beta *= 0.08,
                            Inclusion::Gland => {
                                beta *= 0.05;
                                mu *= 0.3;
                            }
                        }
                    }
                }
                if let Some(pitch) = h.ruler
                    && d < 40e-6
                    && (u / pitch).rem_euclid(1.0) < 0.25
                {
                    beta *= 4.0;
                }
                if beta > 0.0 {
                    g = tissue_field.sample(u, d);
                }
            }
            att_before[j] = att as f32;
            let a = if beta > 0.0 { (beta * att * self.gain[j] as f64).sqrt() as f32 } else { 0.0 };
            re[j] = a * g.0;
            im[j] = a * g.1;
            if mu != mu_last {
                mu_last = mu;
                step = (-2.0 * mu * dr).exp();
            }
            att *= step;
        }
        // Specular reflections (coherent, real), attenuated by what lies before them and
        // split between the two nearest samples.
        let mut add_spec = |r: f64, energy: f64, attenuated: bool| {
            let x = (r - r0) / dr;
            if energy <= 0.0 || x < 0.0 || x > (w - 1) as f64 {
                return;
            }
            let j = x.floor() as usize;
            let f = (x - j as f64) as f32;
            let a = (energy * if attenuated { att_before[j] as f64 } else { 1.0 }).sqrt() as f32;
            re[j] += a * (1.0 - f) * self.gain[j].sqrt();
            if j + 1 < w {
                re[j + 1] += a * f * self.gain[j + 1].sqrt();
            }
        };
        // The rotating optics and ghost lines, at constant depth.
        for &(r, e) in sh.reflections.iter().chain(p.artefacts.ghost_lines.iter()) {
            add_spec(r, e, false);
        }
        add_spec(s_in, sh.reflection, true);
        add_spec(s_out, sh.reflection, true);
        if let Some(g) = p.guide_wire.filter(|_| ray.wire.is_some()) {
            add_spec(shadow, g.reflection, true);
        }
        if let Some(h) = hit.filter(|h| h.surface < shadow) {
            add_spec(h.surface, wall.surface_reflection * h.cos_in.powi(8), true);
        }
        if let (Some(h), Some((below, refl))) = (hit.filter(|h| h.surface < shadow), wall.buried_reflector) {
            add_spec(h.surface + below, refl * h.cos_in.powi(2), true);
        }
        // Axial PSF, noise, intensity.
        let rad = self.psf.len() / 2;
        let sn = p.optics.noise_floor.sqrt() as f32;
        for (j, o) in out.iter_mut().enumerate() {
            let (mut a, mut b) = (0.0f32, 0.0f32);
            let lo = j.saturating_sub(rad);
            let hi = (j + rad).min(w - 1);
            for t in lo..=hi {
                let kv = self.psf[t + rad - j];
                a += kv * re[t];
                b += kv * im[t];
            }
            let (nr, ni) = gaussian(hash3(self.noise_seed, aline as i64, j as i64, 7));
            a += sn * nr;
            b += sn * ni;
            *o = a * a + b * b;
        }
        if p.artefacts.dc_line > 0.0 {
            out[0] += p.artefacts.dc_line as f32;
            if w > 1 {
                out[1] += 0.5 * p.artefacts.dc_line as f32;
            }
        }
    }

    /// The display mapping.
    fn display(&self, intensity: &Array2<f32>) -> Array2<f32> {
        let d = &self.params.display;
        let nf = self.params.optics.noise_floor;
        let dr_db = d.dynamic_range_db;
        let lo = 10.0 * nf.log10() - d.floor_level * dr_db;
        let hi_lin = (nf * 10f64.powf(dr_db / 10.0)) as f32;
        let (lo, inv) = (lo as f32, (1.0 / dr_db) as f32);
        let gamma = d.gamma as f32;
        let levels = d.bits.map(|b| ((1u32 << b) - 1) as f32);
        let mut out = Array2::zeros(intensity.dim());
        let compression = d.compression;
        Zip::from(&mut out).and(intensity).par_for_each(|o, &v| {
            let mut x = match compression {
                Compression::Log => (10.0 * v.max(1e-30).log10() - lo) * inv,
                Compression::Linear => v / hi_lin,
            }
            .clamp(0.0, 1.0);
            if gamma != 1.0 {
                x = x.powf(gamma);
            }
            if let Some(l) = levels {
                x = (x * l).round() / l;
            }
            *o = x;
        });
        out
    }

    fn surfaces(&self, truth: &[ALineTruth]) -> Result<SurfaceSet> {
        let n = self.n;
        let last = (self.depth - 1) as f64;
        let px = |r: f64| ((r - self.r0) / self.dr).clamp(0.0, last) as f32;
        let visible = |r: f64| (r - self.r0) / self.dr <= last + 1e-9;
        let lumen = self.params.scene == SceneKind::Lumen;
        let mut cols: Vec<[Vec<f32>; 3]> =
            (0..OBJECTS.len()).map(|_| [vec![0.0; n], vec![0.0; n], vec![0.0; n]]).collect();
        for (i, t) in truth.iter().enumerate() {
            let mut set = |o: usize, up: f64, lo: f64, present: bool| {
                let (a, b) = (px(up), px(lo));
                cols[o][0][i] = a;
                cols[o][1][i] = b.max(a);
                cols[o][2][i] = if present { 1.0 } else { 0.0 };
            };
            set(0, t.sheath.0, t.sheath.1, visible(t.sheath.0) && (t.sheath.1 - self.r0) >= 0.0);
            match t.surface {
                Some(s) => {
                    let tissue = visible(s) && !t.shadowed;
                    let b = t.bounds;
                    set(1, s, s, tissue);
                    if lumen {
                        set(2, s, if t.lesion { b[1] } else { b[0] }, tissue);
                        set(3, b[0], b[1], tissue && !t.lesion && visible(b[0]));
                        set(4, b[1], b[2], tissue && visible(b[1]));
                    } else {
                        set(2, s, b[2], tissue);
                        set(3, s, s, false);
                        set(4, s, s, false);
                    }
                }
                None => {
                    for o in 1..OBJECTS.len() {
                        set(o, f64::INFINITY, f64::INFINITY, false);
                    }
                }
            }
        }
        let surfaces = cols
            .into_iter()
            .zip(OBJECTS)
            .map(|([u, l, pr], name)| Surface::new(name, u, l, pr))
            .collect::<Result<Vec<_>>>()?;
        SurfaceSet::new(surfaces)
    }
}

impl Iterator for CatheterSim {
    type Item = Result<CatheterFrame>;
    fn next(&mut self) -> Option<Self::Item> {
        Some(self.next_frame())
    }
}

/// A unit-mean exponential variate from hash bits.
#[inline]
fn exp_sample(h: u64) -> f32 {
    let u = 1.0 - ((h >> 40) as f32) * (1.0 / (1u32 << 24) as f32);
    -u.ln()
}

/// Poisson variate (Knuth; `lambda` is small here, validated <= 1000).
fn poisson(rng: &mut Rng, lambda: f64) -> usize {
    if lambda <= 0.0 {
        return 0;
    }
    if lambda > 30.0 {
        return (lambda + lambda.sqrt() * rng.normal()).round().max(0.0) as usize;
    }
    let l = (-lambda).exp();
    let (mut k, mut p) = (0usize, 1.0);
    loop {
        p *= rng.uniform();
        if p <= l {
            return k;
        }
        k += 1;
    }
}

#[cfg(test)]
mod tests;
