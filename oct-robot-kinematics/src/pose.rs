//! Rigid transforms (SE(3)) as plain arrays, so no third-party type leaks into the API.
//!
//! A [`Pose`] maps coordinates of a child frame into its parent frame:
//! `p_parent = R p_child + t`. Rotations are row-major 3 x 3 arrays (`rotation[i][j]` is
//! row `i`, column `j`); lengths are in metres.

use std::ops::Mul;

/// A 3-vector (m, or rad for rotation vectors).
pub type Vec3 = [f64; 3];
/// A row-major 3 x 3 matrix.
pub type Mat3 = [[f64; 3]; 3];

/// The 3 x 3 identity.
pub const IDENTITY3: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// A rigid transform: rotation `R` (orthonormal, det +1) and translation `t`.
///
/// ```
/// use oct_robot_kinematics::{Pose, pose::rot_z};
/// let a = Pose::new(rot_z(std::f64::consts::FRAC_PI_2), [1.0, 0.0, 0.0]);
/// let p = a.transform_point([1.0, 0.0, 0.0]);
/// assert!((p[0] - 1.0).abs() < 1e-12 && (p[1] - 1.0).abs() < 1e-12);
/// let back = a.inverse().transform_point(p);
/// assert!((back[0] - 1.0).abs() < 1e-12 && back[1].abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Rotation, row-major.
    pub rotation: Mat3,
    /// Translation (m).
    pub translation: Vec3,
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

/// Five lines for a log: the position in millimetres, the three rotation rows, and the
/// rotation angle with the distance of the rotation from SO(3) ([`Pose::rotation_error`]).
///
/// ```
/// use oct_robot_kinematics::Pose;
/// let text = Pose::IDENTITY.to_string();
/// assert!(text.starts_with("position (mm): [") && text.contains("rotation angle 0.000 deg"));
/// ```
impl std::fmt::Display for Pose {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let t = self.translation;
        writeln!(f, "position (mm): [{:9.4} {:9.4} {:9.4}]", t[0] * 1e3, t[1] * 1e3, t[2] * 1e3)?;
        for row in &self.rotation {
            writeln!(f, "rotation     : [{:9.6} {:9.6} {:9.6}]", row[0], row[1], row[2])?;
        }
        let w = self.rotation_vector();
        let angle = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
        write!(f, "rotation angle {:.3} deg, SO(3) error {:.1e}", angle.to_degrees(), self.rotation_error())
    }
}

impl Pose {
    /// The identity transform.
    pub const IDENTITY: Pose = Pose { rotation: IDENTITY3, translation: [0.0; 3] };

    /// A pose from a rotation and a translation (not checked; see [`Pose::rotation_error`]).
    pub const fn new(rotation: Mat3, translation: Vec3) -> Self {
        Self { rotation, translation }
    }

    /// A pure translation.
    pub const fn from_translation(translation: Vec3) -> Self {
        Self { rotation: IDENTITY3, translation }
    }

    /// A pure rotation.
    pub const fn from_rotation(rotation: Mat3) -> Self {
        Self { rotation, translation: [0.0; 3] }
    }

    /// `self * other`: first `other`, then `self` (`other` is expressed in `self`'s child frame).
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rotation: mat_mul(&self.rotation, &other.rotation),
            translation: add(mat_vec(&self.rotation, other.translation), self.translation),
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Pose {
        let rt = transpose(&self.rotation);
        let t = mat_vec(&rt, self.translation);
        Pose { rotation: rt, translation: [-t[0], -t[1], -t[2]] }
    }

    /// Maps a point from the child frame into the parent frame.
    pub fn transform_point(&self, p: Vec3) -> Vec3 {
        add(mat_vec(&self.rotation, p), self.translation)
    }

    /// Rotates a direction (no translation).
    pub fn rotate_vector(&self, v: Vec3) -> Vec3 {
        mat_vec(&self.rotation, v)
    }

    /// The 4 x 4 homogeneous matrix, row-major.
    pub fn to_homogeneous(&self) -> [[f64; 4]; 4] {
        let r = &self.rotation;
        let t = &self.translation;
        [
            [r[0][0], r[0][1], r[0][2], t[0]],
            [r[1][0], r[1][1], r[1][2], t[1]],
            [r[2][0], r[2][1], r[2][2], t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    /// How far the rotation is from SO(3): the larger of `max |R^T R - I|` and `|det R - 1|`.
    pub fn rotation_error(&self) -> f64 {
        let r = &self.rotation;
        let rtr = mat_mul(&transpose(r), r);
        let mut worst: f64 = 0.0;
        for (i, row) in rtr.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                let target = if i == j { 1.0 } else { 0.0 };
                worst = worst.max((v - target).abs());
            }
        }
        worst.max((det(r) - 1.0).abs())
    }

    /// Rotation vector (axis times angle, rad) of `R`, the SO(3) logarithm.
    pub fn rotation_vector(&self) -> Vec3 {
        rotation_log(&self.rotation)
    }

    /// Position distance (m) and rotation angle (rad) between two poses.
    pub fn distance(&self, other: &Pose) -> (f64, f64) {
        let dp = norm(sub(self.translation, other.translation));
        let rel = mat_mul(&transpose(&self.rotation), &other.rotation);
        (dp, norm(rotation_log(&rel)))
    }
}

impl Mul for Pose {
    type Output = Pose;
    fn mul(self, rhs: Pose) -> Pose {
        self.compose(&rhs)
    }
}

/// Rotation about x by `a` (rad, right-handed).
pub fn rot_x(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}

/// Rotation about y by `a` (rad, right-handed).
pub fn rot_y(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}

/// Rotation about z by `a` (rad, right-handed).
pub fn rot_z(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

/// Rotation of `angle` (rad) about `axis` (any length but zero; the identity for a zero
/// axis or angle): the SO(3) exponential of `angle * axis / |axis|`, by nalgebra.
pub fn axis_angle(axis: Vec3, angle: f64) -> Mat3 {
    let n = norm(axis);
    if n == 0.0 || angle == 0.0 || !n.is_finite() {
        return IDENTITY3;
    }
    let v = scale(axis, angle / n);
    from_na(nalgebra::Rotation3::new(nalgebra::Vector3::new(v[0], v[1], v[2])).matrix())
}

/// SO(3) logarithm: the rotation vector of `r` (angle in `[0, pi]`), robust near 0 and pi
/// (through nalgebra's unit quaternion of `r`).
pub fn rotation_log(r: &Mat3) -> Vec3 {
    let m = nalgebra::Matrix3::from_fn(|i, j| r[i][j]);
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(m));
    let v = q.scaled_axis();
    [v[0], v[1], v[2]]
}

fn from_na(m: &nalgebra::Matrix3<f64>) -> Mat3 {
    [[m[(0, 0)], m[(0, 1)], m[(0, 2)]], [m[(1, 0)], m[(1, 1)], m[(1, 2)]], [m[(2, 0)], m[(2, 1)], m[(2, 2)]]]
}

#[inline]
pub(crate) fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    out
}

#[inline]
pub(crate) fn mat_vec(a: &Mat3, v: Vec3) -> Vec3 {
    [
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    ]
}

#[inline]
pub(crate) fn transpose(a: &Mat3) -> Mat3 {
    [[a[0][0], a[1][0], a[2][0]], [a[0][1], a[1][1], a[2][1]], [a[0][2], a[1][2], a[2][2]]]
}

#[inline]
pub(crate) fn det(a: &Mat3) -> f64 {
    a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
}

#[inline]
pub(crate) fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline]
pub(crate) fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
pub(crate) fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

#[inline]
pub(crate) fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub(crate) fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[inline]
pub(crate) fn norm(a: Vec3) -> f64 {
    dot(a, a).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_inverts_axis_angle_across_the_range() {
        let axis = [0.3, -0.5, 0.8];
        let n = norm(axis);
        for &angle in &[0.0, 1e-9, 1e-4, 0.5, 2.0, 3.0, std::f64::consts::PI - 1e-7, std::f64::consts::PI] {
            let r = axis_angle(axis, angle);
            let v = rotation_log(&r);
            let back = axis_angle(v, norm(v));
            let p = Pose::from_rotation(r);
            assert!(p.rotation_error() < 1e-12);
            let (_, err) = Pose::from_rotation(back).distance(&p);
            assert!(err < 1e-6, "angle {angle}: error {err}");
            if angle > 0.0 && angle < 3.0 {
                for k in 0..3 {
                    assert!((v[k] - axis[k] / n * angle).abs() < 1e-9);
                }
            }
        }
    }

    #[test]
    fn compose_and_inverse_are_consistent() {
        let a = Pose::new(mat_mul(&rot_x(0.3), &rot_z(-1.1)), [0.01, -0.02, 0.3]);
        let b = Pose::new(rot_y(0.7), [0.0, 0.05, -0.01]);
        let ab = a * b;
        let p = [0.1, 0.2, 0.3];
        let direct = a.transform_point(b.transform_point(p));
        let composed = ab.transform_point(p);
        for k in 0..3 {
            assert!((direct[k] - composed[k]).abs() < 1e-15);
        }
        let id = ab * ab.inverse();
        let (dp, da) = id.distance(&Pose::IDENTITY);
        assert!(dp < 1e-15 && da < 1e-12);
    }
}
