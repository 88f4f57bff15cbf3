//! The 3-D scene drawn from a seed, and the geometry along one beam.
//!
//! World coordinates: the rotation axis is the `z` axis (the pullback axis); the beam at
//! angle `theta` leaves the axis along `(cos theta, sin theta)` in the plane `z = z(t)`.
//! A lumen is star-shaped around its centreline `c(z, t)`: its wall lies at radius
//! `R(phi, z, t)` from `c` in direction `phi`. Tissue coordinates are `(u, d, z)`: `u` the
//! arc length along the wall (at the mean radius), `d` the depth below the surface along its
//! normal, uncompressed, `z` the position along the axis; the scatterer field and the
//! features (layers, vessels, glands, lesions) live in them, so they move and deform with
//! the wall.

use std::f64::consts::TAU;

use super::super::{Harmonics, Rng, ang_dist};
use super::params::{CatheterParams, SceneKind};

/// A feature inside the wall, as a depth interval along one beam.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Inclusion {
    /// A vessel: low backscatter, high attenuation.
    Vessel,
    /// A gland: low backscatter and attenuation.
    Gland,
}

/// The wall as seen along one beam.
#[derive(Debug, Clone)]
pub(crate) struct Hit {
    /// Radius of the tissue surface along the beam (m), after contact.
    pub surface: f64,
    /// Whether the free wall would lie inside the sheath (it is pressed against it).
    pub contact: bool,
    /// Cosine of the incidence angle (>= 0.2).
    pub cos_in: f64,
    /// Lateral tissue coordinate change per metre along the beam.
    pub lat: f64,
    /// Lateral tissue coordinate at the surface (m).
    pub u0: f64,
    /// Compression of the wall where pressed (1: none).
    pub squeeze: f64,
    /// Radii of the mucosa / submucosa and submucosa / muscularis boundaries and of the
    /// bottom of the muscularis (or of the phantom material, in `bounds[2]`).
    pub bounds: [f64; 3],
    /// The mucosa / submucosa boundary has vanished here.
    pub lesion: bool,
    /// Ruler mark pitch along `u` (flat phantom), if any.
    pub ruler: Option<f64>,
    /// Features as radius intervals.
    pub inclusions: Vec<(f64, f64, Inclusion)>,
}

/// One beam's geometry.
#[derive(Debug, Clone)]
pub(crate) struct Ray {
    /// Sheath inner and outer radius along the beam (m).
    pub sheath: (f64, f64),
    /// Guide wire: radius of its near surface, where it lies before the tissue.
    pub wire: Option<f64>,
    /// The wall, if within reach.
    pub hit: Option<Hit>,
}

#[derive(Debug, Clone)]
struct Polyp {
    phi: f64,
    z: f64,
    height: f64,
    width: f64,
}

#[derive(Debug, Clone)]
struct Lesion {
    phi: f64,
    z: f64,
    half_width: f64,
    half_length: f64,
}

#[derive(Debug, Clone)]
struct Tube {
    phi: f64,
    phi_rate: f64,
    depth: f64,
    radius: f64,
    z0: f64,
    z1: f64,
}

#[derive(Debug, Clone)]
struct Gland {
    phi: f64,
    depth: f64,
    z: f64,
    axes: [f64; 3],
}

/// The drawn scene.
#[derive(Debug, Clone)]
pub(crate) struct Scene {
    p: CatheterParams,
    shape: Harmonics,
    radius_phase: f64,
    bend_phase: (f64, f64),
    fold: (f64, f64),
    polyps: Vec<Polyp>,
    lesions: Vec<Lesion>,
    thickness: [Harmonics; 2],
    vessels: Vec<Tube>,
    glands: Vec<Gland>,
    sheath_thickness: Vec<(f64, f64, f64)>,
    motion_phase: (f64, f64, f64),
}

impl Scene {
    pub fn new(p: &CatheterParams, seed: u64) -> Self {
        let mut rng = Rng::derive(seed, 0x5CE7E);
        let w = &p.wall;
        let r0 = w.lumen_radius_m;
        let len = w.scene_length_m;
        let shape = Harmonics::draw(&mut rng, w.cross_section * r0, 2, 4, 200.0);
        let radius_phase = rng.range(0.0, TAU);
        let bend_phase = (rng.range(0.0, TAU), rng.range(0.0, TAU));
        let fold = (rng.range(0.0, TAU), rng.range(-300.0, 300.0));
        let lumen = p.scene == SceneKind::Lumen;
        let count = |n: usize| if lumen { n } else { 0 };
        let polyps = (0..count(w.polyps))
            .map(|_| Polyp {
                phi: rng.range(0.0, TAU),
                z: rng.range(0.0, len),
                height: w.polyp_height_m * rng.range(0.6, 1.0),
                width: w.polyp_width_m * rng.range(0.7, 1.3),
            })
            .collect();
        let lesions = (0..count(w.lesions))
            .map(|_| Lesion {
                phi: rng.range(0.0, TAU),
                z: rng.range(0.0, len),
                half_width: w.lesion_width_rad * rng.range(0.6, 1.0),
                half_length: rng.range(0.5e-3, 3e-3),
            })
            .collect();
        let tv = w.thickness_variation;
        let thickness = [Harmonics::draw(&mut rng, tv, 1, 6, 300.0), Harmonics::draw(&mut rng, tv, 1, 6, 300.0)];
        let (t1, t2) = (w.layers[0].thickness_m, w.layers[1].thickness_m);
        let vessels = (0..count(w.vessels))
            .map(|_| {
                let radius = rng.range(w.vessel_radius_m.0, w.vessel_radius_m.1);
                let z0 = rng.range(0.0, len);
                Tube {
                    phi: rng.range(0.0, TAU),
                    phi_rate: rng.range(-100.0, 100.0),
                    depth: t1 + rng.range(0.3, 0.7) * t2,
                    radius: radius.min(0.45 * t2.max(radius)),
                    z0,
                    z1: z0 + rng.range(1e-3, 8e-3),
                }
            })
            .collect();
        let glands = (0..count(w.glands))
            .map(|_| {
                let b = rng.range(0.15, 0.3) * t1;
                Gland {
                    phi: rng.range(0.0, TAU),
                    depth: rng.range(0.4, 0.7) * t1,
                    z: rng.range(0.0, len),
                    axes: [rng.range(30e-6, 80e-6), b, rng.range(30e-6, 120e-6)],
                }
            })
            .collect();
        let irr = p.sheath.irregularity;
        let sheath_thickness =
            (1..=6u32).map(|k| (k as f64, irr * rng.range(0.3, 1.0) / k as f64, rng.range(0.0, TAU))).collect();
        let motion_phase = (rng.range(0.0, TAU), rng.range(0.0, TAU), rng.range(0.0, len));
        Self {
            p: p.clone(),
            shape,
            radius_phase,
            bend_phase,
            fold,
            polyps,
            lesions,
            thickness,
            vessels,
            glands,
            sheath_thickness,
            motion_phase,
        }
    }

    /// Draws the sheath's thickness variation from `seed` instead of the scene's seed.
    pub fn redraw_sheath(&mut self, p: &CatheterParams, seed: u64) {
        let mut rng = Rng::derive(seed, 0x5CE7E);
        let irr = p.sheath.irregularity;
        self.sheath_thickness =
            (1..=6u32).map(|k| (k as f64, irr * rng.range(0.3, 1.0) / k as f64, rng.range(0.0, TAU))).collect();
    }

    /// Circular distance along the scene length.
    fn zdist(&self, a: f64, b: f64) -> f64 {
        crate::warp::circular_distance(a, b, self.p.wall.scene_length_m)
    }

    /// Lumen centre at `(z, t)`.
    fn centre(&self, z: f64, t: f64) -> (f64, f64) {
        let w = &self.p.wall;
        let m = &self.p.motion;
        let (mut x, mut y) = (w.eccentricity_m * w.eccentricity_rad.cos(), w.eccentricity_m * w.eccentricity_rad.sin());
        if w.bend_amplitude_m > 0.0 {
            x += w.bend_amplitude_m * (TAU * z / w.bend_period_m + self.bend_phase.0).sin();
            y += w.bend_amplitude_m * (TAU * 0.77 * z / w.bend_period_m + self.bend_phase.1).sin();
        }
        if m.lateral_m > 0.0 {
            let s = m.lateral_m * (TAU * m.frequency_hz * t + self.motion_phase.0).sin();
            x += s * w.eccentricity_rad.cos();
            y += s * w.eccentricity_rad.sin();
        }
        (x, y)
    }

    /// Wall radius from the centre in direction `phi`.
    fn wall_radius(&self, phi: f64, z: f64, t: f64) -> f64 {
        let w = &self.p.wall;
        let m = &self.p.motion;
        let r0 = w.lumen_radius_m;
        let mut r = r0 * (1.0 + w.radius_variation * (TAU * z / w.radius_period_m + self.radius_phase).sin());
        r += self.shape.eval(phi, z);
        if self.p.scene != SceneKind::Lumen {
            return r.max(0.1 * r0);
        }
        if w.fold_amplitude_m > 0.0 {
            let s = 0.5 + 0.5 * (w.fold_count as f64 * phi + self.fold.0 + self.fold.1 * z).sin();
            r -= w.fold_amplitude_m * s * s * s;
        }
        for pp in &self.polyps {
            let da = ang_dist(phi, pp.phi) * r0;
            let dz = self.zdist(z, pp.z);
            r -= pp.height * (-(da * da + dz * dz) / (2.0 * pp.width * pp.width)).exp();
        }
        if m.radial_m > 0.0 {
            r += m.radial_m * (TAU * m.frequency_hz * t + self.motion_phase.1).sin();
        }
        if m.peristalsis_m > 0.0 {
            let dz = self.zdist(z, self.motion_phase.2 + m.peristalsis_speed_m_s * t);
            r -= m.peristalsis_m * (-(dz * dz) / (2.0 * 1.5e-3 * 1.5e-3)).exp();
        }
        r.max(0.1 * r0)
    }

    /// Signed distance-like function of the wall: negative in the lumen, positive in the
    /// wall (metres, exact for a circle).
    fn wall_fn(&self, x: f64, y: f64, z: f64, t: f64, c: (f64, f64)) -> f64 {
        match &self.p.scene {
            SceneKind::FlatPhantom { distance_m, normal_rad, .. } => {
                x * normal_rad.cos() + y * normal_rad.sin() - distance_m
            }
            _ => {
                let (vx, vy) = (x - c.0, y - c.1);
                vx.hypot(vy) - self.wall_radius(vy.atan2(vx), z, t)
            }
        }
    }

    /// Radius along direction `theta` of a circle of radius `rho` centred at
    /// `(off, angle)` that contains the axis.
    fn enclosing(theta: f64, off: f64, angle: f64, rho: f64) -> f64 {
        let dt = theta - angle;
        let along = off * dt.cos();
        let perp = off * dt.sin();
        along + (rho * rho - perp * perp).max(0.0).sqrt()
    }

    /// Sheath inner and outer radius along `theta` (the sheath does not turn with the beam).
    pub fn sheath(&self, theta: f64) -> (f64, f64) {
        let s = &self.p.sheath;
        let t = s.thickness_m
            * (1.0 + self.sheath_thickness.iter().map(|&(k, a, p)| a * (k * theta + p).sin()).sum::<f64>());
        let inner = Self::enclosing(theta, s.offset_m, 0.3, s.inner_radius_m);
        let outer = Self::enclosing(theta, s.offset_m, 0.3, s.inner_radius_m + t.max(0.1 * s.thickness_m));
        (inner, outer.max(inner + 1e-7))
    }

    /// Layer thickness modulation at wall angle `phi`.
    fn thicknesses(&self, phi: f64, z: f64) -> [f64; 3] {
        let w = &self.p.wall;
        let mut t1 = w.layers[0].thickness_m * (1.0 + self.thickness[0].eval(phi, z)).max(0.2);
        let t2 = w.layers[1].thickness_m * (1.0 + self.thickness[1].eval(phi, z)).max(0.2);
        // Polyps are mucosal growths: the mucosa thickens under them.
        let r0 = w.lumen_radius_m;
        for pp in &self.polyps {
            let da = ang_dist(phi, pp.phi) * r0;
            let dz = self.zdist(z, pp.z);
            t1 += pp.height * (-(da * da + dz * dz) / (2.0 * pp.width * pp.width)).exp();
        }
        [t1, t2, w.layers[2].thickness_m]
    }

    fn in_lesion(&self, phi: f64, z: f64) -> bool {
        self.lesions.iter().any(|l| ang_dist(phi, l.phi) < l.half_width && self.zdist(z, l.z) < l.half_length)
    }

    /// The geometry along the beam at angle `theta`, lens position `z`, time `t`, out to
    /// radius `reach`.
    pub fn ray(&self, theta: f64, z: f64, t: f64, reach: f64) -> Ray {
        let sheath = self.sheath(theta);
        let (dx, dy) = (theta.cos(), theta.sin());
        let c = self.centre(z, t);
        let f = |s: f64| self.wall_fn(s * dx, s * dy, z, t, c);
        let outer = sheath.1;
        let f0 = f(outer);
        let mut hit_s = None;
        let mut contact = false;
        if f0 >= 0.0 {
            hit_s = Some(outer);
            contact = true;
        } else {
            // Sphere tracing with a safety factor, then bisection of the last bracket.
            let (mut s, mut fs) = (outer, f0);
            let limit = reach + 0.05e-3;
            while s < limit {
                let step = (0.6 * -fs).max(5e-6);
                let s2 = s + step;
                let f2 = f(s2);
                if f2 >= 0.0 {
                    let (mut lo, mut hi) = (s, s2);
                    for _ in 0..30 {
                        let mid = 0.5 * (lo + hi);
                        if f(mid) >= 0.0 {
                            hi = mid;
                        } else {
                            lo = mid;
                        }
                        if hi - lo < 1e-7 {
                            break;
                        }
                    }
                    hit_s = Some(0.5 * (lo + hi));
                    break;
                }
                s = s2;
                fs = f2;
            }
        }
        let wire = self.p.guide_wire.and_then(|g| {
            let dt = theta - g.angle_rad;
            let along = g.offset_m * dt.cos();
            let perp = g.offset_m * dt.sin();
            let disc = g.radius_m * g.radius_m - perp * perp;
            (disc > 0.0 && along > 0.0).then(|| along - disc.sqrt())
        });
        let wire = wire.filter(|&wr| hit_s.is_none_or(|s| wr < s));
        let hit = hit_s.filter(|&s| s <= reach).map(|s| self.hit(s, f0.max(0.0), contact, (dx, dy), z, t, c));
        Ray { sheath, wire, hit }
    }

    #[allow(clippy::too_many_arguments)]
    fn hit(&self, s: f64, intrusion: f64, contact: bool, d: (f64, f64), z: f64, t: f64, c: (f64, f64)) -> Hit {
        let w = &self.p.wall;
        let (x, y) = (s * d.0, s * d.1);
        let (n, tang, u0, phi) = match &self.p.scene {
            SceneKind::FlatPhantom { normal_rad, .. } => {
                let n = (normal_rad.cos(), normal_rad.sin());
                let tang = (-n.1, n.0);
                (n, tang, x * tang.0 + y * tang.1, 0.0)
            }
            _ => {
                let eps = 1e-6;
                let gx = self.wall_fn(x + eps, y, z, t, c) - self.wall_fn(x - eps, y, z, t, c);
                let gy = self.wall_fn(x, y + eps, z, t, c) - self.wall_fn(x, y - eps, z, t, c);
                let g = gx.hypot(gy).max(1e-30);
                let phi = (y - c.1).atan2(x - c.0);
                ((gx / g, gy / g), (-phi.sin(), phi.cos()), phi.rem_euclid(TAU) * w.lumen_radius_m, phi)
            }
        };
        let cos_in = (d.0 * n.0 + d.1 * n.1).max(0.2);
        let lat = d.0 * tang.0 + d.1 * tang.1;
        let reach_layers = w.layers[0].thickness_m + w.layers[1].thickness_m;
        let squeeze = 1.0 / (1.0 + intrusion / reach_layers.max(1e-6));
        let k = squeeze / cos_in;
        let (bounds, lesion) = match self.p.scene {
            SceneKind::Lumen => {
                let th = self.thicknesses(phi, z);
                let b1 = s + th[0] * k;
                let b2 = b1 + th[1] * k;
                ([b1, b2, b2 + th[2] * k], self.in_lesion(phi, z))
            }
            _ => {
                let b = s + w.layers[0].thickness_m * k;
                ([b, b, b], false)
            }
        };
        let ruler = match &self.p.scene {
            SceneKind::FlatPhantom { ruler_pitch_m, .. } => *ruler_pitch_m,
            _ => None,
        };
        let mut hit =
            Hit { surface: s, contact, cos_in, lat, u0, squeeze, bounds, lesion, ruler, inclusions: Vec::new() };
        if self.p.scene == SceneKind::Lumen {
            self.inclusions(&mut hit, phi, z);
        }
        hit
    }

    /// Radius intervals where this beam crosses vessels and glands.
    fn inclusions(&self, hit: &mut Hit, phi: f64, z: f64) {
        let r0 = self.p.wall.lumen_radius_m;
        // Along the beam, at distance delta below the surface: lateral offset
        // a0 + delta * lat, tissue depth delta * m.
        let m = hit.cos_in / hit.squeeze;
        let mut push = |du0: f64, depth: f64, ax: f64, bx: f64, scale: f64, kind: Inclusion| {
            // Solve ((du0 + delta lat) / ax)^2 + ((delta m - depth) / bx)^2 < scale.
            let (l, a) = (hit.lat / ax, du0 / ax);
            let (mm, dd) = (m / bx, depth / bx);
            let qa = l * l + mm * mm;
            let qb = 2.0 * (a * l - mm * dd);
            let qc = a * a + dd * dd - scale;
            let disc = qb * qb - 4.0 * qa * qc;
            if disc > 0.0 && qa > 0.0 {
                let sq = disc.sqrt();
                let (d1, d2) = ((-qb - sq) / (2.0 * qa), (-qb + sq) / (2.0 * qa));
                if d2 > 0.0 {
                    hit.inclusions.push((hit.surface + d1.max(0.0), hit.surface + d2, kind));
                }
            }
        };
        for v in &self.vessels {
            if z < v.z0 || z > v.z1 {
                continue;
            }
            let vphi = v.phi + v.phi_rate * (z - v.z0);
            let du0 = signed_arc(phi, vphi) * r0;
            push(du0, v.depth, v.radius, v.radius, 1.0, Inclusion::Vessel);
        }
        for g in &self.glands {
            let dz = self.zdist(z, g.z) / g.axes[2];
            let q = 1.0 - dz * dz;
            if q <= 0.0 {
                continue;
            }
            let du0 = signed_arc(phi, g.phi) * r0;
            push(du0, g.depth, g.axes[0], g.axes[1], q, Inclusion::Gland);
        }
    }
}

/// Signed smallest angle `a - b` in `(-pi, pi]`.
fn signed_arc(a: f64, b: f64) -> f64 {
    crate::warp::signed_circular(a, b, TAU)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circular_lumen_hit_matches_the_chord() {
        let mut p = CatheterParams::phantom();
        p.wall.cross_section = 0.0;
        let scene = Scene::new(&p, 1);
        let (r, e, psi) = (p.wall.lumen_radius_m, p.wall.eccentricity_m, p.wall.eccentricity_rad);
        for k in 0..64 {
            let theta = TAU * k as f64 / 64.0;
            let ray = scene.ray(theta, 0.0, 0.0, 10e-3);
            let expect = Scene::enclosing(theta, e, psi, r).max(ray.sheath.1);
            let got = ray.hit.expect("tube within reach").surface;
            assert!((got - expect).abs() < 1e-7, "theta {theta}: {got} vs {expect}");
        }
    }
}
