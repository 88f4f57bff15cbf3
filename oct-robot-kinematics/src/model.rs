//! The [`ContinuumModel`] trait and the small types it speaks in.

use crate::error::{Error, Result, check_len, check_vector};
use crate::pose::{Pose, Vec3};

/// The most joints a model may have (the endoscope with its arm has 7).
pub const MAX_DOF: usize = 8;

/// What a joint does, which sets its unit and how solvers treat it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum JointKind {
    /// Bending angle of a continuum section (rad).
    Bending,
    /// Angle of the plane a section bends in (rad).
    BendingPlane,
    /// Rotation about the instrument axis (rad).
    Rotation,
    /// Translation along the instrument axis (m).
    Translation,
}

impl JointKind {
    /// Whether the joint is an angle (rad) rather than a length (m).
    pub fn is_angle(self) -> bool {
        !matches!(self, JointKind::Translation)
    }
}

/// One joint: its name, kind and limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Joint {
    /// Name, with the thesis' symbol (e.g. `beta_a`).
    pub name: &'static str,
    /// Kind (sets the unit: rad or m).
    pub kind: JointKind,
    /// Lower limit (rad or m).
    pub min: f64,
    /// Upper limit (rad or m).
    pub max: f64,
}

impl Joint {
    /// A joint with limits `[min, max]`; `min < max`, both finite.
    pub fn new(name: &'static str, kind: JointKind, min: f64, max: f64) -> Result<Self> {
        crate::error::check_param("joint min", min, min < max, "must be finite and below the maximum")?;
        crate::error::check_param("joint max", max, max > min, "must be finite and above the minimum")?;
        Ok(Self { name, kind, min, max })
    }

    /// `value` clamped into the limits.
    pub fn clamp(&self, value: f64) -> f64 {
        value.clamp(self.min, self.max)
    }

    /// Whether `value` is within the limits.
    pub fn contains(&self, value: f64) -> bool {
        value >= self.min && value <= self.max
    }

    /// `value` (rad or m) in the units people read, with the unit: degrees for an angle,
    /// millimetres for a translation.
    ///
    /// ```
    /// use oct_robot_kinematics::{Joint, JointKind};
    /// let j = Joint::new("t_k", JointKind::Translation, 0.0, 0.02)?;
    /// assert_eq!(j.readable(0.005), (5.0, "mm"));
    /// # Ok::<(), oct_robot_kinematics::Error>(())
    /// ```
    pub fn readable(&self, value: f64) -> (f64, &'static str) {
        if self.kind == JointKind::Translation { (value * 1e3, "mm") } else { (value.to_degrees(), "deg") }
    }
}

/// A joint vector of at most [`MAX_DOF`] values, on the stack.
///
/// Dereferences to `[f64]`, so it can be passed wherever a slice is expected.
#[derive(Clone, Copy, PartialEq)]
pub struct JointVector {
    len: usize,
    values: [f64; MAX_DOF],
}

impl JointVector {
    /// Copies a slice of at most [`MAX_DOF`] values.
    pub fn from_slice(values: &[f64]) -> Result<Self> {
        if values.len() > MAX_DOF {
            return Err(Error::Length { what: "joint vector", expected: MAX_DOF, got: values.len() });
        }
        let mut out = Self { len: values.len(), values: [0.0; MAX_DOF] };
        out.values[..values.len()].copy_from_slice(values);
        Ok(out)
    }

    /// `len` zeros (`len <= MAX_DOF`, else clamped to `MAX_DOF`).
    pub fn zeros(len: usize) -> Self {
        Self { len: len.min(MAX_DOF), values: [0.0; MAX_DOF] }
    }

    /// The values as a slice.
    pub fn as_slice(&self) -> &[f64] {
        &self.values[..self.len]
    }

    /// The values as a mutable slice.
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.values[..self.len]
    }
}

impl std::ops::Deref for JointVector {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        self.as_slice()
    }
}

impl std::ops::DerefMut for JointVector {
    fn deref_mut(&mut self) -> &mut [f64] {
        self.as_mut_slice()
    }
}

impl std::fmt::Debug for JointVector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.as_slice()).finish()
    }
}

/// The geometric Jacobian of the tip, in the model's base frame.
///
/// Column `j` is the tip's twist per unit of joint `j`: linear velocity of the tip point
/// (m per joint unit) and angular velocity (rad per joint unit), both in the base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jacobian {
    dof: usize,
    linear: [Vec3; MAX_DOF],
    angular: [Vec3; MAX_DOF],
}

impl Jacobian {
    /// An all-zero Jacobian with `dof` columns (at most [`MAX_DOF`]).
    pub fn zeros(dof: usize) -> Self {
        Self { dof: dof.min(MAX_DOF), linear: [[0.0; 3]; MAX_DOF], angular: [[0.0; 3]; MAX_DOF] }
    }

    /// Number of columns.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// Linear part of column `j` (tip-point velocity per joint unit).
    pub fn linear(&self, j: usize) -> Vec3 {
        self.linear[j]
    }

    /// Angular part of column `j` (angular velocity per joint unit).
    pub fn angular(&self, j: usize) -> Vec3 {
        self.angular[j]
    }

    /// Sets column `j`.
    pub fn set_column(&mut self, j: usize, linear: Vec3, angular: Vec3) {
        self.linear[j] = linear;
        self.angular[j] = angular;
    }

    /// Row `r` (0-2 linear x, y, z; 3-5 angular x, y, z) as a joint vector.
    pub fn row(&self, r: usize) -> JointVector {
        let mut out = JointVector::zeros(self.dof);
        for j in 0..self.dof {
            out[j] = if r < 3 { self.linear[j][r] } else { self.angular[j][r - 3] };
        }
        out
    }

    /// `J dq`: the tip twist `(linear, angular)` for joint velocities `dq`.
    pub fn apply(&self, dq: &[f64]) -> (Vec3, Vec3) {
        let mut v = [0.0; 3];
        let mut w = [0.0; 3];
        for (j, &d) in dq.iter().enumerate().take(self.dof) {
            for k in 0..3 {
                v[k] += self.linear[j][k] * d;
                w[k] += self.angular[j][k] * d;
            }
        }
        (v, w)
    }
}

/// Tip pose with its Jacobian.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipState {
    /// Tip pose in the model's base frame.
    pub pose: Pose,
    /// Geometric Jacobian at the tip, in the base frame.
    pub jacobian: Jacobian,
}

/// A continuum-robot model: joint values -> tip pose, Jacobian, actuator maps.
///
/// Joints are given as a slice in the order of [`ContinuumModel::joints`]; angles in rad,
/// lengths in m. Forward kinematics accepts any finite configuration (limits are the
/// solvers' business, so a user can evaluate a pose just outside them); it rejects a
/// wrong length or a non-finite value with an [`Error`].
///
/// Every implementation must pass [`crate::conformance::check`]: SE(3)-valid poses,
/// an analytic Jacobian that matches finite differences, smoothness through zero
/// curvature, exact actuator round trips and inverse-kinematics round trips.
///
/// Receiver rule (the workspace's, `docs/architecture.md`): a model is a pure function of
/// the joint vector, so every method takes `&self`, and models are `Send + Sync`: one model
/// can serve a controller and a planner on different threads.
pub trait ContinuumModel: Send + Sync {
    /// The joints, in the order the joint vector uses.
    fn joints(&self) -> &[Joint];

    /// Number of joints.
    fn dof(&self) -> usize {
        self.joints().len()
    }

    /// Tip pose and geometric Jacobian at `q`.
    fn tip_state(&self, q: &[f64]) -> Result<TipState>;

    /// Tip pose at `q` (the default computes the Jacobian too and drops it).
    fn forward(&self, q: &[f64]) -> Result<Pose> {
        Ok(self.tip_state(q)?.pose)
    }

    /// Number of actuator coordinates (cable displacements, motor rotation and translation).
    fn actuator_count(&self) -> usize {
        self.dof()
    }

    /// Joint values -> actuator coordinates (cable displacements in m; rotations and
    /// translations pass through). The default is the identity.
    fn actuators_from_joints(&self, q: &[f64], actuators: &mut [f64]) -> Result<()> {
        check_vector("joints", q, self.dof())?;
        check_len("actuators", actuators.len(), self.actuator_count())?;
        actuators.copy_from_slice(q);
        Ok(())
    }

    /// Actuator coordinates -> joint values, the inverse of
    /// [`ContinuumModel::actuators_from_joints`].
    fn joints_from_actuators(&self, actuators: &[f64], q: &mut [f64]) -> Result<()> {
        check_vector("actuators", actuators, self.actuator_count())?;
        check_len("joints", q.len(), self.dof())?;
        q.copy_from_slice(actuators);
        Ok(())
    }

    /// A configuration inside the limits to start solvers from (all zeros clamped into
    /// the limits by default).
    fn home(&self) -> JointVector {
        let joints = self.joints();
        let mut q = JointVector::zeros(joints.len());
        for (v, j) in q.iter_mut().zip(joints) {
            *v = j.clamp(0.0);
        }
        q
    }
}

/// Forwards every method to the pointee, so `&M` and `Box<M>` (including
/// `Box<dyn ContinuumModel>`) are models too.
macro_rules! forward_model {
    ($($ty:ty),*) => {$(
        impl<M: ContinuumModel + ?Sized> ContinuumModel for $ty {
            fn joints(&self) -> &[Joint] {
                (**self).joints()
            }
            fn tip_state(&self, q: &[f64]) -> Result<TipState> {
                (**self).tip_state(q)
            }
            fn forward(&self, q: &[f64]) -> Result<Pose> {
                (**self).forward(q)
            }
            fn actuator_count(&self) -> usize {
                (**self).actuator_count()
            }
            fn actuators_from_joints(&self, q: &[f64], a: &mut [f64]) -> Result<()> {
                (**self).actuators_from_joints(q, a)
            }
            fn joints_from_actuators(&self, a: &[f64], q: &mut [f64]) -> Result<()> {
                (**self).joints_from_actuators(a, q)
            }
            fn home(&self) -> JointVector {
                (**self).home()
            }
        }
    )*};
}

forward_model!(&M, Box<M>);
