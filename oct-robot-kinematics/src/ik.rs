//! Inverse kinematics: projected damped least squares (Levenberg-Marquardt) within the
//! joint limits, for the axial tip coordinate, the tip position, or the full pose.

use nalgebra::{Matrix6, Vector6};

use crate::error::{Error, Result, check_param, check_vector};
use crate::model::{ContinuumModel, JointKind, JointVector, MAX_DOF, TipState};
use crate::pose::{Pose, mat_mul, rotation_log, sub, transpose};

/// What the tip should reach.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Task {
    /// One coordinate of the tip position, `p[axis] = value` (m). `axis = 0` is the axial
    /// coordinate `T[0]` that tissue following regulates (sec. 4.4.3).
    Axial {
        /// 0, 1 or 2 (x, y, z of the base frame).
        axis: usize,
        /// Target coordinate (m).
        value: f64,
    },
    /// The tip position (m).
    Position([f64; 3]),
    /// The full tip pose; orientation errors count as `orientation_scale` metres per radian.
    Pose(Pose),
}

/// Which joints the solver may move.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JointMask {
    dof: usize,
    free: [bool; MAX_DOF],
}

impl JointMask {
    /// All `dof` joints free.
    pub fn all(dof: usize) -> Self {
        let mut free = [false; MAX_DOF];
        free.iter_mut().take(dof).for_each(|f| *f = true);
        Self { dof: dof.min(MAX_DOF), free }
    }

    /// Only the listed joints free.
    pub fn only(dof: usize, joints: &[usize]) -> Result<Self> {
        if dof > MAX_DOF {
            return Err(Error::Length { what: "joint mask", expected: MAX_DOF, got: dof });
        }
        let mut free = [false; MAX_DOF];
        for &j in joints {
            if j >= dof {
                return Err(Error::Length { what: "joint index in mask", expected: dof, got: j + 1 });
            }
            free[j] = true;
        }
        Ok(Self { dof, free })
    }

    /// Whether joint `j` is free.
    pub fn is_free(&self, j: usize) -> bool {
        j < self.dof && self.free[j]
    }
}

/// Solver settings. [`IkParams::default`] suits millimetre-scale continuum robots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkParams {
    /// Converged when the task residual is below this (m). Default 1e-7 (0.1 um).
    pub tolerance: f64,
    /// Iteration limit. Default 100.
    pub max_iterations: usize,
    /// Initial damping `lambda` (m), adapted while solving. Default 1e-4.
    pub damping: f64,
    /// Metres per radian of orientation error in [`Task::Pose`]. Default 0.01.
    pub orientation_scale: f64,
    /// Largest change of an angle joint per iteration (rad). Default 0.3.
    pub max_angle_step: f64,
    /// Largest change of a length joint per iteration (m). Default 0.005.
    pub max_length_step: f64,
}

impl Default for IkParams {
    fn default() -> Self {
        Self {
            tolerance: 1e-7,
            max_iterations: 100,
            damping: 1e-4,
            orientation_scale: 0.01,
            max_angle_step: 0.3,
            max_length_step: 0.005,
        }
    }
}

impl IkParams {
    fn check(&self) -> Result<()> {
        check_param("tolerance", self.tolerance, self.tolerance > 0.0, "must be positive")?;
        check_param("max_iterations", self.max_iterations as f64, self.max_iterations > 0, "must be at least 1")?;
        check_param("damping", self.damping, self.damping > 0.0, "must be positive")?;
        check_param("orientation_scale", self.orientation_scale, self.orientation_scale > 0.0, "must be positive")?;
        check_param("max_angle_step", self.max_angle_step, self.max_angle_step > 0.0, "must be positive")?;
        check_param("max_length_step", self.max_length_step, self.max_length_step > 0.0, "must be positive")?;
        Ok(())
    }
}

/// A converged solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// Joint values, within the limits.
    pub joints: JointVector,
    /// Iterations used.
    pub iterations: usize,
    /// Final task residual (m).
    pub residual: f64,
}

/// Task residual vector (up to 6 rows) and its row count.
fn task_error(task: &Task, pose: &Pose, scale: f64) -> ([f64; 6], usize) {
    let mut e = [0.0; 6];
    match *task {
        Task::Axial { axis, value } => {
            e[0] = value - pose.translation[axis];
            (e, 1)
        }
        Task::Position(p) => {
            let d = sub(p, pose.translation);
            e[..3].copy_from_slice(&d);
            (e, 3)
        }
        Task::Pose(target) => {
            let d = sub(target.translation, pose.translation);
            let w = rotation_log(&mat_mul(&target.rotation, &transpose(&pose.rotation)));
            e[..3].copy_from_slice(&d);
            for k in 0..3 {
                e[3 + k] = scale * w[k];
            }
            (e, 6)
        }
    }
}

/// Task Jacobian row `r`, column `j`.
fn task_jacobian(task: &Task, state: &TipState, r: usize, j: usize, scale: f64) -> f64 {
    match *task {
        Task::Axial { axis, .. } => state.jacobian.linear(j)[axis],
        Task::Position(_) => state.jacobian.linear(j)[r],
        Task::Pose(_) => {
            if r < 3 {
                state.jacobian.linear(j)[r]
            } else {
                scale * state.jacobian.angular(j)[r - 3]
            }
        }
    }
}

fn norm_rows(e: &[f64; 6], m: usize) -> f64 {
    e[..m].iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// Solves `task` from `start`, moving only the joints `free` allows, within the limits.
///
/// Each iteration solves `(J J^T + lambda^2 I) y = e`, `dq = J^T y` over the free joints
/// that are not pressed against a limit, limits the step, and projects onto the limits;
/// `lambda` shrinks after a successful step and grows after a failed one. The start is
/// clamped into the limits first. Errors: wrong lengths or non-finite input, invalid
/// options, and [`Error::NoConvergence`] (with the best joints found) when the tolerance
/// is not reached, `at_limit` saying whether the limits stopped it.
///
/// ```
/// use oct_robot_kinematics::{ArmParams, ContinuumModel, ik::{solve, IkParams, JointMask, Task}};
/// let arm = ArmParams::stras().build()?;
/// // Bend the arm until its tip is 8 mm towards the tissue.
/// let task = Task::Axial { axis: 0, value: 0.008 };
/// let free = JointMask::only(3, &[0])?;
/// let sol = solve(&arm, &task, &[0.0, 0.0, 0.0], &free, &IkParams::default())?;
/// let tip = arm.forward(&sol.joints)?.translation;
/// assert!((tip[0] - 0.008).abs() < 1e-7);
/// # Ok::<(), oct_robot_kinematics::Error>(())
/// ```
pub fn solve<M: ContinuumModel + ?Sized>(
    model: &M,
    task: &Task,
    start: &[f64],
    free: &JointMask,
    options: &IkParams,
) -> Result<IkSolution> {
    options.check()?;
    let joints = model.joints();
    let n = joints.len();
    check_vector("start", start, n)?;
    if free.dof != n {
        return Err(Error::Length { what: "joint mask", expected: n, got: free.dof });
    }
    match *task {
        Task::Axial { axis, value } => {
            if axis > 2 {
                return Err(Error::Length { what: "axial task axis", expected: 3, got: axis + 1 });
            }
            check_param("axial target", value, true, "must be finite")?;
        }
        Task::Position(p) => check_vector("target position", &p, 3)?,
        Task::Pose(p) => {
            check_vector("target position", &p.translation, 3)?;
            let err = p.rotation_error();
            check_param("target rotation error", err, err < 1e-6, "the target rotation must be orthonormal")?;
        }
    }
    let scale = options.orientation_scale;

    let mut q = JointVector::from_slice(start)?;
    for (v, j) in q.iter_mut().zip(joints) {
        *v = j.clamp(*v);
    }
    let mut state = model.tip_state(&q)?;
    let (mut e, m) = task_error(task, &state.pose, scale);
    let mut residual = norm_rows(&e, m);
    let mut lambda = options.damping;
    let mut at_limit = false;
    let mut iterations = 0;

    while iterations < options.max_iterations {
        if residual <= options.tolerance {
            return Ok(IkSolution { joints: q, iterations, residual });
        }
        iterations += 1;
        // Active set: free joints not pushed outwards against a limit.
        let mut active = [false; MAX_DOF];
        for (j, a) in active.iter_mut().enumerate().take(n) {
            *a = free.is_free(j);
        }
        let mut dq = [0.0; MAX_DOF];
        let mut moved = false;
        for _ in 0..=n {
            let mut a = Matrix6::<f64>::identity();
            for r in 0..m {
                for c in 0..m {
                    let mut s = 0.0;
                    for j in (0..n).filter(|&j| active[j]) {
                        s += task_jacobian(task, &state, r, j, scale) * task_jacobian(task, &state, c, j, scale);
                    }
                    a[(r, c)] = s + if r == c { lambda * lambda } else { 0.0 };
                }
            }
            let mut rhs = Vector6::<f64>::zeros();
            for r in 0..m {
                rhs[r] = e[r];
            }
            let Some(chol) = a.cholesky() else { break };
            let y = chol.solve(&rhs);
            let mut blocked = false;
            for j in 0..n {
                dq[j] = 0.0;
                if !active[j] {
                    continue;
                }
                let mut s = 0.0;
                for r in 0..m {
                    s += task_jacobian(task, &state, r, j, scale) * y[r];
                }
                dq[j] = s;
                let jt = &joints[j];
                if (q[j] >= jt.max && s > 0.0) || (q[j] <= jt.min && s < 0.0) {
                    active[j] = false;
                    blocked = true;
                }
            }
            if !blocked {
                moved = (0..n).any(|j| active[j] && dq[j] != 0.0);
                break;
            }
        }
        if !moved {
            at_limit = (0..n).any(|j| free.is_free(j));
            break;
        }
        // Step limit, uniform so the direction is kept.
        let mut shrink: f64 = 1.0;
        for j in 0..n {
            let cap =
                if joints[j].kind == JointKind::Translation { options.max_length_step } else { options.max_angle_step };
            if dq[j].abs() > cap {
                shrink = shrink.min(cap / dq[j].abs());
            }
        }
        let mut trial = q;
        for j in 0..n {
            trial[j] = joints[j].clamp(q[j] + dq[j] * shrink);
        }
        let trial_state = model.tip_state(&trial)?;
        let (trial_e, _) = task_error(task, &trial_state.pose, scale);
        let trial_residual = norm_rows(&trial_e, m);
        if trial_residual < residual {
            q = trial;
            state = trial_state;
            e = trial_e;
            residual = trial_residual;
            lambda = (lambda / 3.0).max(1e-12);
        } else {
            lambda *= 4.0;
            if lambda > 1e3 {
                break;
            }
        }
    }
    if residual <= options.tolerance {
        return Ok(IkSolution { joints: q, iterations, residual });
    }
    Err(Error::NoConvergence { iterations, residual, tolerance: options.tolerance, at_limit, best: q.to_vec() })
}
