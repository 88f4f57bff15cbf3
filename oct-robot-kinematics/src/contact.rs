//! Tissue contact: the elastic compression force from the OCT-measured contact arc
//! (sec. 4.4.3, after Puttock and Thwaite 1969), and the probe's linear compliance.
//!
//! # Interpretation of the thesis' formula
//!
//! The thesis prints `F = (r_s - r_s cos(c pi / r_s)) E 2 r_s sin(c pi / r_s) / d_p`. Its
//! units do not close: with `c`, `r_s`, `d_p` in metres and `E` in pascal it is a force
//! per unit length (N/m), and `c pi / r_s` is not the angle an arc of length `c` subtends
//! on a circle of radius `r_s` (that is `c / r_s`). We read it as a thin elastic layer of
//! thickness `d_p` compressed by the sheath, a cylinder of radius `r_s`:
//!
//! - the contact arc `c` (m, on the sheath) subtends `c / r_s`, so the half-angle is
//!   `alpha = c / (2 r_s)`;
//! - the sheath indents the tissue by `r_s (1 - cos alpha)` over a contact width
//!   `2 r_s sin alpha`;
//! - [`CompressionLaw::PeakIndentation`] (the thesis' product): pressure
//!   `E r_s (1 - cos alpha) / d_p` over the whole width;
//!   [`CompressionLaw::Winkler`]: the same layer with the pressure following the local
//!   indentation, integrated across the width, `E r_s^2 (alpha - sin alpha cos alpha) / d_p`;
//! - times the axial contact length `l_c` along the probe, which the thesis leaves
//!   implicit, to give newtons.
//!
//! So `F = E l_c r_s^2 2 (1 - cos alpha) sin alpha / d_p` (peak law). Force is pressure
//! times area: scaling every length by `s` scales `F` by `s^2`, which the tests check.

use std::f64::consts::PI;

use crate::error::{Error, Result, check_param};

/// How pressure is distributed over the contact width.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CompressionLaw {
    /// The thesis' product: peak indentation times contact width.
    #[default]
    PeakIndentation,
    /// Local indentation integrated over the width (Winkler foundation): 2/3 of the peak
    /// law for small arcs.
    Winkler,
}

/// Parameters of the contact model, checked by [`ContactParams::build`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactParams {
    /// Outer radius of the OCT sheath `r_s` (m).
    pub sheath_radius: f64,
    /// Young's modulus of the tissue `E` (Pa).
    pub tissue_modulus: f64,
    /// Thickness of the tissue layer `d_p` (m).
    pub tissue_thickness: f64,
    /// Axial length of the contact along the probe `l_c` (m).
    pub contact_length: f64,
    /// Pressure distribution.
    pub law: CompressionLaw,
}

/// Imaging range outside the OCT sheath (m, thesis sec. 4.7): tissue farther than this
/// from the sheath is out of view.
pub const SHEATH_FIELD_OF_VIEW: f64 = 4e-3;
/// Outer radius of the thesis' OCT catheter sheath (m; 3.5 mm diameter, sec. 4.3.2).
pub const SHEATH_RADIUS: f64 = 1.75e-3;
/// Young's modulus of the soft phantom of the experiments (Pa, sec. 4.3.3).
pub const SOFT_PHANTOM_MODULUS: f64 = 26.25e3;
/// Young's modulus of the stiff phantom of the experiments (Pa, sec. 4.3.3).
pub const STIFF_PHANTOM_MODULUS: f64 = 569.2e3;

impl ContactParams {
    /// The thesis' catheter (3.5 mm outer diameter, sec. 4.3.2) on a phantom of modulus
    /// `tissue_modulus` (Pa). Assumed (not in the thesis): a 10 mm thick phantom and 10 mm
    /// of axial contact length.
    pub fn stras(tissue_modulus: f64) -> Self {
        Self {
            sheath_radius: SHEATH_RADIUS,
            tissue_modulus,
            tissue_thickness: 0.010,
            contact_length: 0.010,
            law: CompressionLaw::PeakIndentation,
        }
    }

    /// Checks the parameters.
    pub fn build(self) -> Result<ContactModel> {
        check_param("sheath_radius", self.sheath_radius, self.sheath_radius > 0.0, "must be positive (m)")?;
        check_param("tissue_modulus", self.tissue_modulus, self.tissue_modulus > 0.0, "must be positive (Pa)")?;
        check_param("tissue_thickness", self.tissue_thickness, self.tissue_thickness > 0.0, "must be positive (m)")?;
        check_param("contact_length", self.contact_length, self.contact_length > 0.0, "must be positive (m)")?;
        Ok(ContactModel { p: self })
    }
}

/// Contact arc <-> indentation <-> force for the sheath pressed into a flat tissue layer.
///
/// The arc is limited to half the sheath circumference (`c <= pi r_s`, contact ratio
/// `delta <= 0.5`): a flat surface cannot wrap further.
///
/// ```
/// use oct_robot_kinematics::contact::{ContactParams, STIFF_PHANTOM_MODULUS};
/// let m = ContactParams::stras(STIFF_PHANTOM_MODULUS).build()?;
/// let arc = 0.1 * m.circumference(); // contact ratio 0.1
/// let f = m.force(arc)?;
/// assert!((m.arc_from_force(f)? - arc).abs() < 1e-12);
/// # Ok::<(), oct_robot_kinematics::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactModel {
    p: ContactParams,
}

impl ContactModel {
    /// The parameters.
    pub fn params(&self) -> &ContactParams {
        &self.p
    }

    /// Sheath circumference `2 pi r_s` (m).
    pub fn circumference(&self) -> f64 {
        2.0 * PI * self.p.sheath_radius
    }

    /// Longest possible contact arc, `pi r_s` (m).
    pub fn max_arc(&self) -> f64 {
        PI * self.p.sheath_radius
    }

    /// Contact ratio `delta = c / (d pi)` (sec. 4.4.4) of an arc `c` (m).
    pub fn contact_ratio(&self, arc: f64) -> f64 {
        arc / self.circumference()
    }

    fn check_arc(&self, arc: f64) -> Result<f64> {
        check_param("contact arc", arc, (0.0..=self.max_arc()).contains(&arc), "must be in [0, pi r_s] (m)")
    }

    /// Indentation depth (m) for a contact arc (m).
    pub fn indentation(&self, arc: f64) -> Result<f64> {
        let alpha = self.check_arc(arc)? / (2.0 * self.p.sheath_radius);
        Ok(self.p.sheath_radius * (1.0 - alpha.cos()))
    }

    /// Contact arc (m) for an indentation depth (m) in `[0, r_s]`.
    pub fn arc_from_indentation(&self, depth: f64) -> Result<f64> {
        let r = self.p.sheath_radius;
        check_param("indentation", depth, (0.0..=r).contains(&depth), "must be in [0, r_s] (m)")?;
        Ok(2.0 * r * (1.0 - depth / r).clamp(-1.0, 1.0).acos())
    }

    fn force_of_half_angle(&self, alpha: f64) -> f64 {
        let p = &self.p;
        let k = p.tissue_modulus * p.contact_length * p.sheath_radius * p.sheath_radius / p.tissue_thickness;
        match p.law {
            CompressionLaw::PeakIndentation => k * 2.0 * (1.0 - alpha.cos()) * alpha.sin(),
            CompressionLaw::Winkler => k * (alpha - alpha.sin() * alpha.cos()),
        }
    }

    /// Contact force (N) for a contact arc (m), monotonic in the arc.
    pub fn force(&self, arc: f64) -> Result<f64> {
        let alpha = self.check_arc(arc)? / (2.0 * self.p.sheath_radius);
        Ok(self.force_of_half_angle(alpha))
    }

    /// Largest force the model can express (at the longest arc), N.
    pub fn max_force(&self) -> f64 {
        self.force_of_half_angle(PI / 2.0)
    }

    /// Contact arc (m) for a force (N), the inverse of [`ContactModel::force`]
    /// (bisection to machine precision; the force is monotonic in the arc).
    pub fn arc_from_force(&self, force: f64) -> Result<f64> {
        let fmax = self.max_force();
        check_param("force", force, (0.0..=fmax).contains(&force), "must be in [0, max_force()] (N)")?;
        let (mut lo, mut hi) = (0.0f64, PI / 2.0);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            if self.force_of_half_angle(mid) < force {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Ok(2.0 * self.p.sheath_radius * 0.5 * (lo + hi))
    }
}

/// The contact produced by pressing the sheath `indentation` metres into the tissue.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactState {
    /// Indentation depth (m).
    pub indentation: f64,
    /// Contact arc on the sheath (m), at most half the circumference.
    pub arc: f64,
    /// Contact ratio `delta = c / (d pi)`, at most 0.5.
    pub ratio: f64,
    /// Contact force (N).
    pub force: f64,
}

impl ContactModel {
    /// Arc, ratio and force for an indentation depth (m, >= 0, any size).
    ///
    /// Up to `r_s` this is [`ContactModel::force`] of the arc; deeper, the sheath is
    /// buried to its equator, the arc stays at half the circumference and the layer keeps
    /// compressing under the full width `2 r_s`: `F = F(pi r_s) + 2 E l_c r_s (depth - r_s) / d_p`,
    /// which continues the force with a continuous slope.
    pub fn contact(&self, indentation: f64) -> Result<ContactState> {
        check_param("indentation", indentation, indentation >= 0.0, "must be finite and >= 0 (m)")?;
        let r = self.p.sheath_radius;
        let (arc, force) = if indentation <= r {
            let arc = 2.0 * r * (1.0 - indentation / r).clamp(-1.0, 1.0).acos();
            (arc, self.force_of_half_angle(arc / (2.0 * r)))
        } else {
            let slope = 2.0 * self.p.tissue_modulus * self.p.contact_length * r / self.p.tissue_thickness;
            (self.max_arc(), self.max_force() + slope * (indentation - r))
        };
        Ok(ContactState { indentation, arc, ratio: self.contact_ratio(arc), force })
    }
}

/// Result of identifying the probe stiffness from force / deflection pairs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StiffnessFit {
    /// Stiffness `k_a` (N/m).
    pub stiffness: f64,
    /// Deflection at zero force (m): 0 for a fit through the origin.
    pub offset: f64,
    /// Root-mean-square deflection residual (m).
    pub rms_residual: f64,
    /// Coefficient of determination of the deflection fit.
    pub r_squared: f64,
    /// Number of pairs used.
    pub samples: usize,
}

/// Identifies the linear probe stiffness `k_a` from forces (N) and the deflections (m)
/// they caused, with `beta_a = 0` as in the thesis (sec. 4.4.3): least squares on
/// `deflection = offset + force / k_a`, through the origin unless `with_offset`.
///
/// ```
/// use oct_robot_kinematics::contact::identify_stiffness;
/// let forces = [0.0, 0.05, 0.10, 0.15];
/// let deflections: Vec<f64> = forces.iter().map(|f| f / 80.0).collect();
/// let fit = identify_stiffness(&forces, &deflections, false)?;
/// assert!((fit.stiffness - 80.0).abs() < 1e-9);
/// # Ok::<(), oct_robot_kinematics::Error>(())
/// ```
pub fn identify_stiffness(forces: &[f64], deflections: &[f64], with_offset: bool) -> Result<StiffnessFit> {
    if forces.len() != deflections.len() {
        return Err(Error::Length { what: "deflections", expected: forces.len(), got: deflections.len() });
    }
    crate::error::check_vector("forces", forces, forces.len())?;
    crate::error::check_vector("deflections", deflections, deflections.len())?;
    let n = forces.len();
    let need = if with_offset { 3 } else { 2 };
    if n < need {
        return Err(Error::Fit { what: "probe stiffness", reason: "needs at least 2 pairs (3 with an offset)" });
    }
    let nf = n as f64;
    let (mf, md) =
        if with_offset { (forces.iter().sum::<f64>() / nf, deflections.iter().sum::<f64>() / nf) } else { (0.0, 0.0) };
    let sff: f64 = forces.iter().map(|f| (f - mf) * (f - mf)).sum();
    let sfd: f64 = forces.iter().zip(deflections).map(|(f, d)| (f - mf) * (d - md)).sum();
    let scale = forces.iter().fold(0.0f64, |a, f| a.max(f.abs()));
    if sff <= (scale * scale) * 1e-20 * nf || sff == 0.0 {
        return Err(Error::Fit { what: "probe stiffness", reason: "the forces do not vary" });
    }
    let compliance = sfd / sff;
    if compliance <= 0.0 {
        return Err(Error::Fit {
            what: "probe stiffness",
            reason: "deflection does not grow with force (stiffness would be <= 0)",
        });
    }
    let offset = md - compliance * mf;
    let mut ss_res = 0.0;
    let mean_d = deflections.iter().sum::<f64>() / nf;
    let mut ss_tot = 0.0;
    for (f, d) in forces.iter().zip(deflections) {
        let r = d - (offset + compliance * f);
        ss_res += r * r;
        ss_tot += (d - mean_d) * (d - mean_d);
    }
    Ok(StiffnessFit {
        stiffness: 1.0 / compliance,
        offset,
        rms_residual: (ss_res / nf).sqrt(),
        r_squared: if ss_tot > 0.0 { 1.0 - ss_res / ss_tot } else { 1.0 },
        samples: n,
    })
}

/// An Euler-Bernoulli cantilever: tip deflection `F L^3 / (3 E I)` under a tip force.
///
/// Useful to estimate `k_a` before measuring it, and as the closed form the compliance
/// model is tested against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cantilever {
    /// Free length `L` (m).
    pub length: f64,
    /// Young's modulus `E` (Pa).
    pub modulus: f64,
    /// Second moment of area `I` (m^4).
    pub second_moment: f64,
}

impl Cantilever {
    /// A tube of outer and inner diameters (m) and free length (m) of modulus `modulus` (Pa):
    /// `I = pi (D^4 - d^4) / 64`.
    pub fn tube(length: f64, outer_diameter: f64, inner_diameter: f64, modulus: f64) -> Result<Self> {
        check_param("length", length, length > 0.0, "must be positive (m)")?;
        check_param("outer_diameter", outer_diameter, outer_diameter > 0.0, "must be positive (m)")?;
        check_param(
            "inner_diameter",
            inner_diameter,
            (0.0..outer_diameter).contains(&inner_diameter),
            "must be in [0, outer_diameter) (m)",
        )?;
        check_param("modulus", modulus, modulus > 0.0, "must be positive (Pa)")?;
        let i = PI * (outer_diameter.powi(4) - inner_diameter.powi(4)) / 64.0;
        Ok(Self { length, modulus, second_moment: i })
    }

    /// Tip stiffness `3 E I / L^3` (N/m).
    pub fn stiffness(&self) -> f64 {
        3.0 * self.modulus * self.second_moment / self.length.powi(3)
    }

    /// Tip deflection (m) under a tip force (N).
    pub fn deflection(&self, force: f64) -> f64 {
        force * self.length.powi(3) / (3.0 * self.modulus * self.second_moment)
    }
}
