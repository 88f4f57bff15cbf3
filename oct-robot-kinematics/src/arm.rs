//! The steerable OCT arm with its compliant probe (thesis eq. 4.1 - 4.2).

use std::f64::consts::PI;

use crate::error::{Result, check_len, check_param, check_range, check_vector};
use crate::model::{ContinuumModel, Jacobian, Joint, JointKind, TipState};
use crate::pose::{Pose, Vec3, cross, mat_mul, mat_vec, rot_y, rot_z};
use crate::section::{sinc, sinc_prime, versc, versc_prime};

/// Parameters of the OCT arm. Build with [`ArmParams::build`], which checks them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmParams {
    /// Length of the arm's continuum (bending) part `L_a` (m).
    pub continuum_length: f64,
    /// Length of the soft OCT probe outside the arm `L_p` (m), may be 0.
    pub probe_length: f64,
    /// Radius `r_a` of the cable map `beta_a = dl_a / r_a` (m).
    pub cable_radius: f64,
    /// Linear probe stiffness `k_a` (N/m): tip deflection `F / k_a` under a force `F`.
    pub stiffness: f64,
    /// Bending limit: `beta_a` in `[-max_bending, max_bending]` (rad).
    pub max_bending: f64,
    /// Limits of the arm translation `t_k` (m).
    pub translation_range: (f64, f64),
    /// Limits of the arm rotation `theta_a` (rad).
    pub rotation_range: (f64, f64),
}

impl ArmParams {
    /// A STRAS-like OCT arm. From the thesis: the probe extends 25 mm out of the
    /// instrument channel (sec. 4.3.1), and 5 mm of cable displacement bends it by about
    /// 65 degrees (sec. 4.6.1), so `r_a = 5 mm / 65 deg = 4.41 mm` (13 and 39 degrees are
    /// then 1 and 3 mm). Assumed: the 25 mm split as 15 mm continuum + 10 mm probe,
    /// `k_a = 60 N/m` (a few mm of passive deflection at the 0.1 - 0.2 N the fixed-bending
    /// experiments report), bending within +-90 degrees, 0 - 40 mm of translation,
    /// +-180 degrees of rotation.
    pub fn stras() -> Self {
        Self {
            continuum_length: 0.015,
            probe_length: 0.010,
            cable_radius: 0.005 / 65f64.to_radians(),
            stiffness: 60.0,
            max_bending: 90f64.to_radians(),
            translation_range: (0.0, 0.040),
            rotation_range: (-PI, PI),
        }
    }

    /// Checks the parameters and builds the model (no tip force).
    pub fn build(self) -> Result<OctArm> {
        check_param("continuum_length", self.continuum_length, self.continuum_length > 0.0, "must be positive")?;
        check_param("probe_length", self.probe_length, self.probe_length >= 0.0, "must be zero or positive")?;
        check_param("cable_radius", self.cable_radius, self.cable_radius > 0.0, "must be positive")?;
        check_param("stiffness", self.stiffness, self.stiffness > 0.0, "must be positive (N/m)")?;
        check_param(
            "max_bending",
            self.max_bending,
            self.max_bending > 0.0 && self.max_bending <= PI,
            "must be in (0, pi]",
        )?;
        let (t0, t1) = check_range(("translation_range.0", "translation_range.1"), self.translation_range)?;
        let (r0, r1) = check_range(("rotation_range.0", "rotation_range.1"), self.rotation_range)?;
        Ok(OctArm {
            params: self,
            tip_force: 0.0,
            joints: [
                Joint { name: "beta_a", kind: JointKind::Bending, min: -self.max_bending, max: self.max_bending },
                Joint { name: "theta_a", kind: JointKind::Rotation, min: r0, max: r1 },
                Joint { name: "t_k", kind: JointKind::Translation, min: t0, max: t1 },
            ],
        })
    }
}

/// The OCT arm with compliance, joints `[beta_a, theta_a, t_k]`, in the thesis' frame `F^ET`
/// (eq. 4.1 - 4.2): x points where positive bending takes the tip (towards the tissue),
/// y along the arm, z = x cross y.
///
/// Tip position `R_theta [L_a versc(beta_a) + L_p sin(beta_a) - F/k_a cos(gamma),
/// L_a sinc(beta_a) + L_p cos(beta_a) + t_k + F/k_a sin(gamma), 0]` with
/// `R_theta = Ry(-theta_a)` as printed in eq. 4.2. We read the "arm tip orientation" `gamma`
/// as the probe's direction in the bending plane, `gamma = beta_a`, so the contact force
/// pushes the tip back along the probe's normal. The tip rotation is
/// `R_theta Rz(-beta_a)` (its y axis is the probe direction); the linear compliance model
/// moves the tip without turning it. The force `F` (N) is a load, not a joint: set it with
/// [`OctArm::with_tip_force`].
///
/// Actuators `[dl_a, theta_a, t_k]` with `beta_a = dl_a / r_a`.
///
/// ```
/// use oct_robot_kinematics::{ArmParams, ContinuumModel};
/// let arm = ArmParams::stras().build()?;
/// let beta = 39f64.to_radians();
/// let free = arm.forward(&[beta, 0.0, 0.0])?;
/// let pressed = arm.with_tip_force(0.05)?.forward(&[beta, 0.0, 0.0])?;
/// // 50 mN on a 60 N/m probe pushes the tip 0.83 mm back along the probe normal.
/// let dx = pressed.translation[0] - free.translation[0];
/// assert!((dx + 0.05 / 60.0 * beta.cos()).abs() < 1e-12);
/// # Ok::<(), oct_robot_kinematics::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct OctArm {
    params: ArmParams,
    tip_force: f64,
    joints: [Joint; 3],
}

impl OctArm {
    /// The parameters it was built from.
    pub fn params(&self) -> &ArmParams {
        &self.params
    }

    /// The contact force on the probe tip (N).
    pub fn tip_force(&self) -> f64 {
        self.tip_force
    }

    /// A copy of the model loaded with a contact force `force` >= 0 (N).
    pub fn with_tip_force(&self, force: f64) -> Result<Self> {
        let mut out = self.clone();
        out.set_tip_force(force)?;
        Ok(out)
    }

    /// Sets the contact force (N, finite and >= 0: the tissue can only push).
    pub fn set_tip_force(&mut self, force: f64) -> Result<()> {
        self.tip_force = check_param("tip_force", force, force >= 0.0, "must be finite and >= 0 (N)")?;
        Ok(())
    }

    /// Thesis' cable map `beta_a = dl_a / r_a`.
    pub fn bending_from_cable(&self, dl: f64) -> f64 {
        dl / self.params.cable_radius
    }

    /// Inverse of [`OctArm::bending_from_cable`].
    pub fn cable_from_bending(&self, beta: f64) -> f64 {
        beta * self.params.cable_radius
    }

    /// Tip displacement per newton of contact force at `q` (m/N), in `F^ET`.
    pub fn compliance_direction(&self, q: &[f64]) -> Result<Vec3> {
        check_vector("joints", q, 3)?;
        let (sb, cb) = q[0].sin_cos();
        let k = self.params.stiffness;
        Ok(mat_vec(&rot_y(-q[1]), [-cb / k, sb / k, 0.0]))
    }

    /// Points along the backbone (arm base, continuum, probe, loaded tip) for plotting.
    pub fn backbone(&self, q: &[f64], points: usize) -> Result<Vec<[f64; 3]>> {
        check_vector("joints", q, 3)?;
        let r = rot_y(-q[1]);
        let l = self.params.continuum_length;
        let n = points.max(2);
        let mut out = Vec::with_capacity(n + 2);
        for i in 0..n {
            let s = l * i as f64 / (n - 1) as f64;
            let b = q[0] * s / l;
            out.push(mat_vec(&r, [s * versc(b), s * sinc(b) + q[2], 0.0]));
        }
        let (sb, cb) = q[0].sin_cos();
        let lp = self.params.probe_length;
        out.push(mat_vec(&r, [l * versc(q[0]) + lp * sb, l * sinc(q[0]) + lp * cb + q[2], 0.0]));
        out.push(self.forward(q)?.translation);
        Ok(out)
    }
}

impl ContinuumModel for OctArm {
    fn joints(&self) -> &[Joint] {
        &self.joints
    }

    fn tip_state(&self, q: &[f64]) -> Result<TipState> {
        check_vector("joints", q, 3)?;
        let (beta, theta, t) = (q[0], q[1], q[2]);
        let p = &self.params;
        let d = self.tip_force / p.stiffness;
        let (sb, cb) = beta.sin_cos();
        let local = [
            p.continuum_length * versc(beta) + p.probe_length * sb - d * cb,
            p.continuum_length * sinc(beta) + p.probe_length * cb + t + d * sb,
            0.0,
        ];
        let dlocal_dbeta = [
            p.continuum_length * versc_prime(beta) + p.probe_length * cb + d * sb,
            p.continuum_length * sinc_prime(beta) - p.probe_length * sb + d * cb,
            0.0,
        ];
        let r_theta = rot_y(-theta);
        let position = mat_vec(&r_theta, local);
        let rotation = mat_mul(&r_theta, &rot_z(-beta));

        let mut jacobian = Jacobian::zeros(3);
        let w_beta = mat_vec(&r_theta, [0.0, 0.0, -1.0]);
        jacobian.set_column(0, mat_vec(&r_theta, dlocal_dbeta), w_beta);
        let w_theta = [0.0, -1.0, 0.0];
        jacobian.set_column(1, cross(w_theta, position), w_theta);
        jacobian.set_column(2, [0.0, 1.0, 0.0], [0.0; 3]);
        Ok(TipState { pose: Pose::new(rotation, position), jacobian })
    }

    fn actuators_from_joints(&self, q: &[f64], actuators: &mut [f64]) -> Result<()> {
        check_vector("joints", q, 3)?;
        check_len("actuators", actuators.len(), 3)?;
        actuators[0] = self.cable_from_bending(q[0]);
        actuators[1] = q[1];
        actuators[2] = q[2];
        Ok(())
    }

    fn joints_from_actuators(&self, actuators: &[f64], q: &mut [f64]) -> Result<()> {
        check_vector("actuators", actuators, 3)?;
        check_len("joints", q.len(), 3)?;
        q[0] = self.bending_from_cable(actuators[0]);
        q[1] = actuators[1];
        q[2] = actuators[2];
        Ok(())
    }
}
