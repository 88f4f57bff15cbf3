//! Serial composition of two models, and the endoscope carrying the OCT arm (sec. 4.4.3).

use std::f64::consts::FRAC_PI_2;

use crate::arm::OctArm;
use crate::endoscope::Endoscope;
use crate::error::{Error, Result, check_len, check_param, check_vector};
use crate::ik::{IkParams, IkSolution, JointMask, Task, solve};
use crate::model::{ContinuumModel, Jacobian, Joint, JointVector, MAX_DOF, TipState};
use crate::pose::{Pose, Vec3, add, cross, mat_vec, rot_x, sub};

/// Model `B` mounted on the tip of model `A` through a fixed transform `mount`
/// (from `A`'s tip frame to `B`'s base frame). Joints: `A`'s, then `B`'s.
///
/// The Jacobian is composed exactly: a joint of `A` moves `B`'s tip as a rigid body
/// (`v = v_A + w_A x (p_tip - p_A)`), a joint of `B` acts through `A`'s tip rotation.
#[derive(Debug, Clone, PartialEq)]
pub struct Serial<A, B> {
    first: A,
    second: B,
    mount: Pose,
    joints: Vec<Joint>,
}

impl<A: ContinuumModel, B: ContinuumModel> Serial<A, B> {
    /// `second` mounted on `first`'s tip through `mount`. Fails when the two together have
    /// more than [`MAX_DOF`] joints or the mount is not a rigid transform.
    pub fn new(first: A, second: B, mount: Pose) -> Result<Self> {
        let n = first.dof() + second.dof();
        if n > MAX_DOF {
            return Err(Error::Length { what: "joints of the composed model", expected: MAX_DOF, got: n });
        }
        let err = mount.rotation_error();
        check_param("mount rotation error", err, err < 1e-9, "the mount rotation must be orthonormal with det +1")?;
        for (k, &t) in mount.translation.iter().enumerate() {
            if !t.is_finite() {
                return Err(Error::NonFinite { what: "mount translation", index: vec![k], value: t });
            }
        }
        let joints = first.joints().iter().chain(second.joints()).copied().collect();
        Ok(Self { first, second, mount, joints })
    }

    /// The proximal model.
    pub fn first(&self) -> &A {
        &self.first
    }

    /// The distal model.
    pub fn second(&self) -> &B {
        &self.second
    }

    /// Mutable access to the distal model (e.g. to set the arm's tip force).
    pub fn second_mut(&mut self) -> &mut B {
        &mut self.second
    }

    /// The mount transform.
    pub fn mount(&self) -> &Pose {
        &self.mount
    }

    /// Transform from the base frame to `B`'s base frame at `q` (the first `A.dof()` joints).
    pub fn second_base(&self, q: &[f64]) -> Result<Pose> {
        check_vector("joints", q, self.dof())?;
        Ok(self.first.forward(&q[..self.first.dof()])? * self.mount)
    }
}

impl<A: ContinuumModel, B: ContinuumModel> ContinuumModel for Serial<A, B> {
    fn joints(&self) -> &[Joint] {
        &self.joints
    }

    fn tip_state(&self, q: &[f64]) -> Result<TipState> {
        check_vector("joints", q, self.joints.len())?;
        let na = self.first.dof();
        let sa = self.first.tip_state(&q[..na])?;
        let sb = self.second.tip_state(&q[na..])?;
        let base_b = sa.pose * self.mount;
        let pose = base_b * sb.pose;
        let lever = sub(pose.translation, sa.pose.translation);
        let mut jacobian = Jacobian::zeros(self.joints.len());
        for j in 0..na {
            let w = sa.jacobian.angular(j);
            jacobian.set_column(j, add(sa.jacobian.linear(j), cross(w, lever)), w);
        }
        for j in 0..self.second.dof() {
            let v = mat_vec(&base_b.rotation, sb.jacobian.linear(j));
            let w = mat_vec(&base_b.rotation, sb.jacobian.angular(j));
            jacobian.set_column(na + j, v, w);
        }
        Ok(TipState { pose, jacobian })
    }

    fn actuator_count(&self) -> usize {
        self.first.actuator_count() + self.second.actuator_count()
    }

    fn actuators_from_joints(&self, q: &[f64], actuators: &mut [f64]) -> Result<()> {
        check_vector("joints", q, self.dof())?;
        check_len("actuators", actuators.len(), self.actuator_count())?;
        let (na, ma) = (self.first.dof(), self.first.actuator_count());
        self.first.actuators_from_joints(&q[..na], &mut actuators[..ma])?;
        self.second.actuators_from_joints(&q[na..], &mut actuators[ma..])
    }

    fn joints_from_actuators(&self, actuators: &[f64], q: &mut [f64]) -> Result<()> {
        check_vector("actuators", actuators, self.actuator_count())?;
        check_len("joints", q.len(), self.dof())?;
        let (na, ma) = (self.first.dof(), self.first.actuator_count());
        self.first.joints_from_actuators(&actuators[..ma], &mut q[..na])?;
        self.second.joints_from_actuators(&actuators[ma..], &mut q[na..])
    }

    fn home(&self) -> JointVector {
        let a = self.first.home();
        let b = self.second.home();
        let mut q = JointVector::zeros(self.dof());
        q[..a.len()].copy_from_slice(&a);
        q[a.len()..].copy_from_slice(&b);
        q
    }
}

/// The STRAS configuration: the OCT arm in an instrument channel of the main endoscope.
pub type EndoscopeWithArm = Serial<Endoscope, OctArm>;

/// Joint indices of [`EndoscopeWithArm`].
pub mod joint {
    /// Endoscope translation `t_e`.
    pub const T_E: usize = 0;
    /// Endoscope roll `theta_e`.
    pub const THETA_E: usize = 1;
    /// Endoscope bending `beta_e`.
    pub const BETA_E: usize = 2;
    /// Endoscope bending plane `eta_e`.
    pub const ETA_E: usize = 3;
    /// Arm bending `beta_a`.
    pub const BETA_A: usize = 4;
    /// Arm rotation `theta_a`.
    pub const THETA_A: usize = 5;
    /// Arm translation `t_k`.
    pub const T_K: usize = 6;
}

/// How the arm's frame `F^ET` (eq. 4.1: x towards the tissue, y along the arm) sits in
/// the endoscope tip frame (z along the endoscope axis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ArmMount {
    /// Physically consistent: the arm leaves the channel along the endoscope axis
    /// (arm y -> tip z) and bends in the endoscope's `eta_e = 0` plane (arm x -> tip x),
    /// from a channel exit at `channel_offset` (m, tip frame). This is `Rx(pi/2)`.
    Channel {
        /// Position of the channel exit in the endoscope tip frame (m).
        channel_offset: Vec3,
    },
    /// The composition exactly as printed, `T^0 = R_E T^ET + T` (sec. 4.4.3), which puts
    /// the arm axis (y) across the endoscope axis (z). Kept to reproduce the thesis'
    /// numbers; see docs/kinematics.md.
    ThesisLiteral,
}

/// `channel` (the exit on the endoscope axis) or `thesis` ([`ArmMount::ThesisLiteral`]).
impl std::str::FromStr for ArmMount {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "channel" => Ok(ArmMount::Channel { channel_offset: [0.0; 3] }),
            "thesis" => Ok(ArmMount::ThesisLiteral),
            _ => Err(Error::InvalidParameter {
                name: "mount",
                value: s.to_string(),
                expected: "channel (physical) or thesis (the equation as printed)".into(),
            }),
        }
    }
}

/// `channel` (with its offset in mm when it is not zero) or `thesis`.
impl std::fmt::Display for ArmMount {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ArmMount::Channel { channel_offset: [0.0, 0.0, 0.0] } => f.write_str("channel"),
            ArmMount::Channel { channel_offset: [x, y, z] } => {
                write!(f, "channel at ({:.2}, {:.2}, {:.2}) mm", x * 1e3, y * 1e3, z * 1e3)
            }
            ArmMount::ThesisLiteral => f.write_str("thesis"),
        }
    }
}

impl ArmMount {
    /// The mount transform.
    pub fn pose(self) -> Pose {
        match self {
            ArmMount::Channel { channel_offset } => Pose::new(rot_x(FRAC_PI_2), channel_offset),
            ArmMount::ThesisLiteral => Pose::IDENTITY,
        }
    }
}

/// Which bending drives the axial tip coordinate `T^0[0]` (fig. 4.7 b, c).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AxialDrive {
    /// The OCT arm bending `beta_a` alone (fig. 4.7 b).
    Arm,
    /// The main endoscope bending `beta_e` alone (fig. 4.7 c).
    Endoscope,
    /// Both, as the minimum-norm least-squares split.
    Both,
}

/// The thesis' posture rule (sec. 4.4.3): when the endoscope bending target exceeds
/// `endoscope_threshold`, reduce the arm bending by `arm_step` (not below `arm_floor`) and
/// let the endoscope make up the difference, so the probe does not rely on its passive
/// compliance at a steep angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PostureRule {
    /// `beta_e` above which the arm bending is reduced (rad).
    pub endoscope_threshold: f64,
    /// Reduction of `beta_a` per solve (rad, > 0).
    pub arm_step: f64,
    /// `beta_a` is not reduced below this (rad).
    pub arm_floor: f64,
}

impl Serial<Endoscope, OctArm> {
    /// The endoscope with the arm in its channel, mounted as `mount` says.
    pub fn endoscope_with_arm(endoscope: Endoscope, arm: OctArm, mount: ArmMount) -> Result<Self> {
        Self::new(endoscope, arm, mount.pose())
    }

    /// Tip displacement per newton of contact force at `q` (m/N) in the base frame `F^0`:
    /// the arm's [`OctArm::compliance_direction`] turned by the endoscope.
    pub fn tip_compliance(&self, q: &[f64]) -> Result<Vec3> {
        let base = self.second_base(q)?;
        Ok(base.rotate_vector(self.second().compliance_direction(&q[joint::BETA_A..])?))
    }

    /// Points along both backbones in `F^0` for plotting: the endoscope's
    /// ([`Endoscope::backbone`], `endoscope_points` samples) and the arm's
    /// ([`OctArm::backbone`], `arm_points`).
    pub fn backbones(&self, q: &[f64], endoscope_points: usize, arm_points: usize) -> Result<(Vec<Vec3>, Vec<Vec3>)> {
        let base = self.second_base(q)?;
        let endoscope = self.first().backbone(&q[..joint::BETA_A], endoscope_points)?;
        let arm = self.second().backbone(&q[joint::BETA_A..], arm_points)?;
        let arm = arm.into_iter().map(|p| base.transform_point(p));
        Ok((endoscope, arm.collect()))
    }

    /// Solves for the axial tip coordinate `T^0[0] = target` (m) from `q`, moving only the
    /// bending(s) `drive` selects, within the joint limits; then applies `posture`, if any.
    pub fn solve_axial(
        &self,
        q: &[f64],
        target: f64,
        drive: AxialDrive,
        posture: Option<PostureRule>,
        options: &IkParams,
    ) -> Result<IkSolution> {
        let free = match drive {
            AxialDrive::Arm => JointMask::only(self.dof(), &[joint::BETA_A])?,
            AxialDrive::Endoscope => JointMask::only(self.dof(), &[joint::BETA_E])?,
            AxialDrive::Both => JointMask::only(self.dof(), &[joint::BETA_E, joint::BETA_A])?,
        };
        let task = Task::Axial { axis: 0, value: target };
        let first = solve(self, &task, q, &free, options)?;
        let Some(rule) = posture else { return Ok(first) };
        check_param("endoscope_threshold", rule.endoscope_threshold, true, "must be finite")?;
        check_param("arm_step", rule.arm_step, rule.arm_step > 0.0, "must be positive")?;
        check_param("arm_floor", rule.arm_floor, true, "must be finite")?;
        let beta_a = first.joints[joint::BETA_A];
        if drive == AxialDrive::Arm
            || first.joints[joint::BETA_E] <= rule.endoscope_threshold
            || beta_a <= rule.arm_floor
        {
            return Ok(first);
        }
        let mut start = first.joints;
        start[joint::BETA_A] = (beta_a - rule.arm_step).max(rule.arm_floor);
        let endo_only = JointMask::only(self.dof(), &[joint::BETA_E])?;
        let mut second = solve(self, &task, &start, &endo_only, options)?;
        second.iterations += first.iterations;
        Ok(second)
    }
}
