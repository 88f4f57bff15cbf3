//! The main endoscope: translation, roll, and one constant-curvature bending section with
//! a rigid tip (thesis eq. 4.3 - 4.4).

use std::f64::consts::{FRAC_PI_2, PI};

use crate::error::{Result, check_len, check_param, check_range, check_vector};
use crate::model::{ContinuumModel, Jacobian, Joint, JointKind, TipState};
use crate::pose::{Pose, add, cross, mat_mul, mat_vec, rot_z, sub};
use crate::section::arc;

/// Parameters of the main endoscope. Build with [`EndoscopeParams::build`], which checks them.
///
/// Lengths in m, angles in rad. [`EndoscopeParams::stras`] gives a STRAS-like set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EndoscopeParams {
    /// Length of the bending (flexible) section `L_e` (m).
    pub bending_length: f64,
    /// Length of the rigid distal tip `L_t` (m), may be 0.
    pub tip_length: f64,
    /// Outer diameter of the endoscope `D` (m).
    pub diameter: f64,
    /// Radius `r_e` of the flexible section in the cable map `beta_e = dl_e / (r_e - D/2)` (m);
    /// must exceed `D / 2`.
    pub cable_radius: f64,
    /// Bending limit: `beta_e` in `[-max_bending, max_bending]` (rad).
    pub max_bending: f64,
    /// Limits of the base translation `t_e` (m).
    pub translation_range: (f64, f64),
    /// Limits of the roll `theta_e` about the endoscope axis (rad).
    pub roll_range: (f64, f64),
}

impl EndoscopeParams {
    /// A STRAS-like main endoscope (Nageotte et al., 2020). The thesis gives none of these
    /// lengths; all are assumed, of the order of the Anubiscope platform STRAS builds on:
    /// 50 mm bending section, 20 mm rigid tip, 16 mm diameter, 14 mm cable radius
    /// (6 mm effective moment arm), bending within +-120 degrees, 100 mm of translation,
    /// +-180 degrees of roll.
    pub fn stras() -> Self {
        Self {
            bending_length: 0.050,
            tip_length: 0.020,
            diameter: 0.016,
            cable_radius: 0.014,
            max_bending: 120f64.to_radians(),
            translation_range: (-0.05, 0.05),
            roll_range: (-PI, PI),
        }
    }

    /// Checks the parameters and builds the model.
    pub fn build(self) -> Result<Endoscope> {
        check_param("bending_length", self.bending_length, self.bending_length > 0.0, "must be positive")?;
        check_param("tip_length", self.tip_length, self.tip_length >= 0.0, "must be zero or positive")?;
        check_param("diameter", self.diameter, self.diameter > 0.0, "must be positive")?;
        check_param(
            "cable_radius",
            self.cable_radius,
            self.cable_radius > self.diameter / 2.0,
            "must exceed diameter / 2 (the moment arm r_e - D/2 must be positive)",
        )?;
        check_param(
            "max_bending",
            self.max_bending,
            self.max_bending > 0.0 && self.max_bending <= PI,
            "must be in (0, pi]",
        )?;
        let (t0, t1) = check_range(("translation_range.0", "translation_range.1"), self.translation_range)?;
        let (r0, r1) = check_range(("roll_range.0", "roll_range.1"), self.roll_range)?;
        Ok(Endoscope {
            params: self,
            joints: [
                Joint { name: "t_e", kind: JointKind::Translation, min: t0, max: t1 },
                Joint { name: "theta_e", kind: JointKind::Rotation, min: r0, max: r1 },
                Joint { name: "beta_e", kind: JointKind::Bending, min: -self.max_bending, max: self.max_bending },
                Joint { name: "eta_e", kind: JointKind::BendingPlane, min: -FRAC_PI_2, max: FRAC_PI_2 },
            ],
        })
    }
}

/// The main endoscope, joints `[t_e, theta_e, beta_e, eta_e]`.
///
/// Base frame `F^0`: z along the endoscope axis at the entry of the bending section
/// (before translation). Pose: `Tz(t_e) Rz(theta_e) Arc(L_e, beta_e, eta_e) Tz(L_t)`, so with
/// `t_e = theta_e = 0` the tip position is the thesis' `T` (eq. 4.3) and its rotation
/// `R_E` (eq. 4.4). `beta_e` is signed and `eta_e` in `[-pi/2, pi/2]`, which covers every
/// bend once.
///
/// Actuators `[t_e, theta_e, dl_x, dl_y]`: two antagonist tendon pairs with
/// `dl_x = (r_e - D/2) beta_e cos(eta_e)`, `dl_y = (r_e - D/2) beta_e sin(eta_e)`; with
/// `eta_e = 0` this is the thesis' `beta_e = dl_e / (r_e - D/2)`.
///
/// ```
/// use oct_robot_kinematics::{ContinuumModel, EndoscopeParams};
/// let e = EndoscopeParams::stras().build()?;
/// let straight = e.forward(&[0.0, 0.0, 0.0, 0.0])?;
/// assert!((straight.translation[2] - 0.070).abs() < 1e-12); // L_e + L_t
/// # Ok::<(), oct_robot_kinematics::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Endoscope {
    params: EndoscopeParams,
    joints: [Joint; 4],
}

impl Endoscope {
    /// The parameters it was built from.
    pub fn params(&self) -> &EndoscopeParams {
        &self.params
    }

    /// Effective cable moment arm `r_e - D/2` (m).
    pub fn moment_arm(&self) -> f64 {
        self.params.cable_radius - self.params.diameter / 2.0
    }

    /// Thesis' single-plane cable map: `beta_e = dl_e / (r_e - D/2)`.
    pub fn bending_from_cable(&self, dl: f64) -> f64 {
        dl / self.moment_arm()
    }

    /// Inverse of [`Endoscope::bending_from_cable`].
    pub fn cable_from_bending(&self, beta: f64) -> f64 {
        beta * self.moment_arm()
    }

    /// Points along the backbone (base, bending section, rigid tip) for plotting.
    pub fn backbone(&self, q: &[f64], points: usize) -> Result<Vec<[f64; 3]>> {
        check_vector("joints", q, 4)?;
        let base = Pose::new(rot_z(q[1]), [0.0, 0.0, q[0]]);
        let n = points.max(2);
        let mut out = Vec::with_capacity(n + 1);
        let l = self.params.bending_length;
        for i in 0..n {
            let s = l * i as f64 / (n - 1) as f64;
            let a = arc(s, q[2] * s / l, q[3]);
            out.push(base.transform_point(a.position));
        }
        out.push(self.forward(q)?.translation);
        Ok(out)
    }
}

impl ContinuumModel for Endoscope {
    fn joints(&self) -> &[Joint] {
        &self.joints
    }

    fn tip_state(&self, q: &[f64]) -> Result<TipState> {
        check_vector("joints", q, 4)?;
        let (t, roll, beta, eta) = (q[0], q[1], q[2], q[3]);
        let a = arc(self.params.bending_length, beta, eta);
        let tip_offset = [
            a.rotation[0][2] * self.params.tip_length,
            a.rotation[1][2] * self.params.tip_length,
            a.rotation[2][2] * self.params.tip_length,
        ];
        let local_tip = add(a.position, tip_offset);
        let rz = rot_z(roll);
        let position = add(mat_vec(&rz, local_tip), [0.0, 0.0, t]);
        let rotation = mat_mul(&rz, &a.rotation);

        let mut jacobian = Jacobian::zeros(4);
        jacobian.set_column(0, [0.0, 0.0, 1.0], [0.0; 3]);
        let ez = [0.0, 0.0, 1.0];
        jacobian.set_column(1, cross(ez, sub(position, [0.0, 0.0, t])), ez);
        let vb = add(a.dp_dbeta, cross(a.w_beta, tip_offset));
        jacobian.set_column(2, mat_vec(&rz, vb), mat_vec(&rz, a.w_beta));
        let vp = add(a.dp_dphi, cross(a.w_phi, tip_offset));
        jacobian.set_column(3, mat_vec(&rz, vp), mat_vec(&rz, a.w_phi));
        Ok(TipState { pose: Pose::new(rotation, position), jacobian })
    }

    fn actuators_from_joints(&self, q: &[f64], actuators: &mut [f64]) -> Result<()> {
        check_vector("joints", q, 4)?;
        check_len("actuators", actuators.len(), 4)?;
        let m = self.moment_arm();
        let (s, c) = q[3].sin_cos();
        actuators[0] = q[0];
        actuators[1] = q[1];
        actuators[2] = m * q[2] * c;
        actuators[3] = m * q[2] * s;
        Ok(())
    }

    fn joints_from_actuators(&self, actuators: &[f64], q: &mut [f64]) -> Result<()> {
        check_vector("actuators", actuators, 4)?;
        check_len("joints", q.len(), 4)?;
        let m = self.moment_arm();
        let (dx, dy) = (actuators[2], actuators[3]);
        q[0] = actuators[0];
        q[1] = actuators[1];
        if dx == 0.0 && dy == 0.0 {
            q[2] = 0.0;
            q[3] = 0.0;
        } else if dx == 0.0 {
            q[2] = dy / m;
            q[3] = FRAC_PI_2;
        } else {
            // Signed bending, plane angle in (-pi/2, pi/2): every bend exactly once.
            q[3] = (dy / dx).atan();
            q[2] = dx.signum() * dx.hypot(dy) / m;
        }
        Ok(())
    }
}
