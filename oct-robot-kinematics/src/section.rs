//! The constant-curvature section, and the curvature functions every model shares.
//!
//! A section of length `L` bent by `beta` in the plane at angle `phi` about its base z
//! axis has tip rotation `R = Rz(phi) Ry(beta) Rz(-phi)` and tip position
//! `L [versc(beta) cos(phi), versc(beta) sin(phi), sinc(beta)]` with
//! `sinc(b) = sin(b) / b` and `versc(b) = (1 - cos b) / b` (thesis eq. 4.3 - 4.4 with no
//! rigid tip). Both functions and their derivatives switch to Taylor series below
//! `|b| < 1e-2`, so the pose and the Jacobian are exact and smooth at zero bending.

use crate::error::{Result, check_param, check_vector};
use crate::model::{ContinuumModel, Jacobian, Joint, JointKind, TipState};
use crate::pose::{Mat3, Pose, Vec3, mat_mul, rot_y, rot_z};

const SERIES_BELOW: f64 = 1e-2;

/// `sin(b) / b`, exact at 0.
#[inline]
pub fn sinc(b: f64) -> f64 {
    if b.abs() < SERIES_BELOW {
        let b2 = b * b;
        1.0 - b2 / 6.0 * (1.0 - b2 / 20.0 * (1.0 - b2 / 42.0))
    } else {
        b.sin() / b
    }
}

/// `(1 - cos b) / b`, exact at 0.
#[inline]
pub fn versc(b: f64) -> f64 {
    if b.abs() < SERIES_BELOW {
        let b2 = b * b;
        b / 2.0 * (1.0 - b2 / 12.0 * (1.0 - b2 / 30.0 * (1.0 - b2 / 56.0)))
    } else {
        (1.0 - b.cos()) / b
    }
}

/// Derivative of [`sinc`]: `(b cos b - sin b) / b^2`.
#[inline]
pub fn sinc_prime(b: f64) -> f64 {
    if b.abs() < SERIES_BELOW {
        let b2 = b * b;
        -b / 3.0 + b * b2 / 30.0 - b * b2 * b2 / 840.0
    } else {
        (b * b.cos() - b.sin()) / (b * b)
    }
}

/// Derivative of [`versc`]: `(b sin b - 1 + cos b) / b^2`.
#[inline]
pub fn versc_prime(b: f64) -> f64 {
    if b.abs() < SERIES_BELOW {
        let b2 = b * b;
        0.5 - b2 / 8.0 + b2 * b2 / 144.0 - b2 * b2 * b2 / 5760.0
    } else {
        (b * b.sin() - 1.0 + b.cos()) / (b * b)
    }
}

/// Pose of a constant-curvature arc and the derivatives the Jacobian needs.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ArcKinematics {
    pub rotation: Mat3,
    pub position: Vec3,
    /// d position / d beta.
    pub dp_dbeta: Vec3,
    /// d position / d phi.
    pub dp_dphi: Vec3,
    /// Angular velocity per unit beta.
    pub w_beta: Vec3,
    /// Angular velocity per unit phi.
    pub w_phi: Vec3,
}

/// Arc of length `length` bent by `beta` in the plane at angle `phi`.
#[inline]
pub(crate) fn arc(length: f64, beta: f64, phi: f64) -> ArcKinematics {
    let (sp, cp) = phi.sin_cos();
    let (sb, cb) = beta.sin_cos();
    let v = versc(beta);
    let s = sinc(beta);
    let vp = versc_prime(beta);
    let spr = sinc_prime(beta);
    // Rz(phi) Ry(beta) Rz(-phi), written out (thesis eq. 4.4 with eta = phi).
    let omc = 1.0 - cb;
    let rotation = [
        [sp * sp + cb * cp * cp, -sp * cp * omc, cp * sb],
        [-sp * cp * omc, cp * cp + cb * sp * sp, sp * sb],
        [-cp * sb, -sp * sb, cb],
    ];
    let ez_tip = [cp * sb, sp * sb, cb];
    ArcKinematics {
        rotation,
        position: [length * v * cp, length * v * sp, length * s],
        dp_dbeta: [length * vp * cp, length * vp * sp, length * spr],
        dp_dphi: [-length * v * sp, length * v * cp, 0.0],
        w_beta: [-sp, cp, 0.0],
        w_phi: [-ez_tip[0], -ez_tip[1], 1.0 - ez_tip[2]],
    }
}

/// One constant-curvature section with joints `[beta, phi]`: bending angle and
/// bending-plane angle (rad). The base frame has z along the section's base tangent.
///
/// ```
/// use oct_robot_kinematics::{ConstantCurvatureSection, ContinuumModel};
/// let s = ConstantCurvatureSection::new(0.05)?;
/// // Bent by 90 degrees in the x-z plane: the tip sits at (L/beta, 0, L/beta).
/// let beta = std::f64::consts::FRAC_PI_2;
/// let tip = s.forward(&[beta, 0.0])?.translation;
/// let r = 0.05 / beta;
/// assert!((tip[0] - r).abs() < 1e-12 && tip[1].abs() < 1e-12 && (tip[2] - r).abs() < 1e-12);
/// # Ok::<(), oct_robot_kinematics::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ConstantCurvatureSection {
    length: f64,
    joints: [Joint; 2],
}

impl ConstantCurvatureSection {
    /// A section of `length` m (> 0), bending within +-pi and any bending plane.
    pub fn new(length: f64) -> Result<Self> {
        Self::with_max_bending(length, std::f64::consts::PI)
    }

    /// A section of `length` m whose bending is limited to `[-max_bending, max_bending]` rad.
    pub fn with_max_bending(length: f64, max_bending: f64) -> Result<Self> {
        check_param("length", length, length > 0.0, "must be positive")?;
        check_param(
            "max_bending",
            max_bending,
            max_bending > 0.0 && max_bending <= 2.0 * std::f64::consts::PI,
            "must be in (0, 2 pi]",
        )?;
        let pi = std::f64::consts::PI;
        Ok(Self {
            length,
            joints: [
                Joint { name: "beta", kind: JointKind::Bending, min: -max_bending, max: max_bending },
                Joint { name: "phi", kind: JointKind::BendingPlane, min: -pi, max: pi },
            ],
        })
    }

    /// Arc length (m).
    pub fn length(&self) -> f64 {
        self.length
    }

    /// Point of the backbone at arc length `s` in `[0, L]` for bending `beta`, plane `phi`.
    pub fn backbone_point(&self, s: f64, beta: f64, phi: f64) -> Vec3 {
        let s = s.clamp(0.0, self.length);
        let b = beta * s / self.length;
        let (sp, cp) = phi.sin_cos();
        [s * versc(b) * cp, s * versc(b) * sp, s * sinc(b)]
    }

    /// Radius of curvature `L / |beta|` (infinite when straight).
    pub fn radius_of_curvature(&self, beta: f64) -> f64 {
        if beta == 0.0 { f64::INFINITY } else { self.length / beta.abs() }
    }
}

impl ContinuumModel for ConstantCurvatureSection {
    fn joints(&self) -> &[Joint] {
        &self.joints
    }

    fn tip_state(&self, q: &[f64]) -> Result<TipState> {
        check_vector("joints", q, 2)?;
        let a = arc(self.length, q[0], q[1]);
        let mut jacobian = Jacobian::zeros(2);
        jacobian.set_column(0, a.dp_dbeta, a.w_beta);
        jacobian.set_column(1, a.dp_dphi, a.w_phi);
        Ok(TipState { pose: Pose::new(a.rotation, a.position), jacobian })
    }
}

/// `Rz(phi) Ry(beta) Rz(-phi)` by matrix products (used by tests to check [`arc`]).
#[doc(hidden)]
pub fn arc_rotation_reference(beta: f64, phi: f64) -> Mat3 {
    mat_mul(&mat_mul(&rot_z(phi), &rot_y(beta)), &rot_z(-phi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_and_closed_forms_agree_at_the_switch() {
        for &b in &[SERIES_BELOW * 0.999_999, -SERIES_BELOW * 0.999_999] {
            let c = b.sin() / b;
            assert!((sinc(b) - c).abs() < 1e-15);
            assert!((versc(b) - (1.0 - b.cos()) / b).abs() < 1e-14);
            assert!((sinc_prime(b) - (b * b.cos() - b.sin()) / (b * b)).abs() < 1e-12);
            assert!((versc_prime(b) - (b * b.sin() - 1.0 + b.cos()) / (b * b)).abs() < 1e-11);
        }
        assert_eq!(sinc(0.0), 1.0);
        assert_eq!(versc(0.0), 0.0);
        assert_eq!(versc_prime(0.0), 0.5);
        assert_eq!(sinc_prime(0.0), 0.0);
    }

    #[test]
    fn written_out_rotation_matches_the_product() {
        for &(b, p) in &[(0.0, 0.0), (0.3, 1.2), (-2.0, -0.4), (3.0, 2.9)] {
            let a = arc(1.0, b, p).rotation;
            let r = arc_rotation_reference(b, p);
            for i in 0..3 {
                for j in 0..3 {
                    assert!((a[i][j] - r[i][j]).abs() < 1e-15);
                }
            }
        }
    }
}
