//! The conformance suite every [`ContinuumModel`] must pass, ours and yours.
//!
//! [`check`] samples configurations inside the joint limits (deterministically, from a
//! seed) and verifies, for each: a finite pose whose rotation is in SO(3); `forward` equal
//! to `tip_state`; the analytic Jacobian against central finite differences; smoothness
//! through zero bending and across the series switch of the curvature functions; the
//! actuator maps round trip; inverse kinematics round trips for the axial coordinate (from
//! `home`) and the tip position (from a nearby start); and typed errors for a wrong
//! length and for NaN. It returns the worst numbers it saw, or the first failure.
//!
//! ```
//! use oct_robot_kinematics::{ArmParams, conformance::{check, ConformanceParams}};
//! let arm = ArmParams::stras().build()?.with_tip_force(0.05)?;
//! let report = check(&arm, &ConformanceParams { samples: 20, ..Default::default() }).unwrap();
//! assert!(report.max_jacobian_error < 1e-7);
//! # Ok::<(), oct_robot_kinematics::Error>(())
//! ```

use crate::error::Error;
use crate::ik::{IkParams, JointMask, Task, solve};
use crate::model::{ContinuumModel, JointKind, JointVector, MAX_DOF};
use crate::pose::{Pose, mat_mul, norm, rotation_log, scale, sub, transpose};

/// Settings of [`check`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConformanceParams {
    /// Random configurations to check (plus the special ones near zero bending).
    pub samples: usize,
    /// Seed of the configuration sampler.
    pub seed: u64,
    /// Largest allowed Jacobian error against finite differences, relative to
    /// `1 + |column|` (m or rad per joint unit).
    pub jacobian_tolerance: f64,
    /// Solver settings for the round trips.
    pub ik: IkParams,
}

impl Default for ConformanceParams {
    fn default() -> Self {
        Self { samples: 200, seed: 0x5eed, jacobian_tolerance: 1e-7, ik: IkParams::default() }
    }
}

/// The worst values seen by a passing [`check`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ConformanceReport {
    /// Configurations evaluated.
    pub configurations: usize,
    /// Largest [`Pose::rotation_error`].
    pub max_rotation_error: f64,
    /// Largest Jacobian error against central differences.
    pub max_jacobian_error: f64,
    /// Largest actuator round-trip error (pose distance, m + rad).
    pub max_actuator_error: f64,
    /// Largest residual of a converged inverse-kinematics round trip (m).
    pub max_ik_residual: f64,
    /// Inverse-kinematics solves run.
    pub ik_solves: usize,
    /// Mean solver iterations.
    pub mean_ik_iterations: f64,
}

/// The first check that failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("conformance check `{check}` failed: {detail}")]
pub struct ConformanceFailure {
    /// Which check.
    pub check: &'static str,
    /// What was seen.
    pub detail: String,
}

fn fail(check: &'static str, detail: String) -> ConformanceFailure {
    ConformanceFailure { check, detail }
}

fn pose_gap(a: &Pose, b: &Pose) -> f64 {
    let (dp, da) = a.distance(b);
    dp + da
}

/// Runs the suite on `model`.
pub fn check<M: ContinuumModel + ?Sized>(
    model: &M,
    options: &ConformanceParams,
) -> Result<ConformanceReport, ConformanceFailure> {
    let joints = model.joints().to_vec();
    let n = joints.len();
    if n == 0 || n > MAX_DOF {
        return Err(fail("joint count", format!("{n} joints, need 1..={MAX_DOF}")));
    }
    for (k, j) in joints.iter().enumerate() {
        if !(j.min.is_finite() && j.max.is_finite() && j.min < j.max) {
            return Err(fail("joint limits", format!("joint {k} `{}`: [{}, {}]", j.name, j.min, j.max)));
        }
    }
    let home = model.home();
    if home.len() != n || home.iter().zip(&joints).any(|(v, j)| !j.contains(*v)) {
        return Err(fail("home", format!("home {home:?} is not inside the limits")));
    }
    // Typed errors for bad input.
    let long = vec![0.0; n + 1];
    if !matches!(model.tip_state(&long), Err(Error::Length { .. })) {
        return Err(fail("wrong length", "tip_state accepted n + 1 joints".into()));
    }
    let mut nan = home;
    nan[n - 1] = f64::NAN;
    if !matches!(model.tip_state(&nan), Err(Error::NonFinite { .. })) {
        return Err(fail("non-finite", "tip_state accepted NaN".into()));
    }
    if !matches!(model.forward(&nan), Err(Error::NonFinite { .. })) {
        return Err(fail("non-finite", "forward accepted NaN".into()));
    }

    let mut rng = oct_rng::SplitMix64::new(options.seed);
    let mut report = ConformanceReport::default();
    let mut iterations = 0usize;
    let bending: Vec<usize> = (0..n).filter(|&j| joints[j].kind == JointKind::Bending).collect();
    for sample in 0..options.samples.max(1) {
        let mut q = JointVector::zeros(n);
        for (v, j) in q.iter_mut().zip(&joints) {
            *v = j.min + (j.max - j.min) * rng.uniform();
        }
        // One sample in four puts a bending joint near zero curvature.
        if sample % 4 == 1 && !bending.is_empty() {
            let j = bending[sample / 4 % bending.len()];
            q[j] = [0.0, 1e-12, -3e-9, 1e-5, -1e-2][sample / 4 % 5];
        }
        check_configuration(model, &q, options, &mut report)?;

        // Axial round trip from home, all joints free.
        let target = model.forward(&q).map_err(|e| fail("forward", e.to_string()))?;
        let task = Task::Axial { axis: 0, value: target.translation[0] };
        let all = JointMask::all(n);
        let sol = solve(model, &task, &home, &all, &options.ik)
            .map_err(|e| fail("ik axial round trip", format!("q = {q:?}: {e}")))?;
        verify_solution(model, &task, &sol.joints, &joints, options)?;
        report.max_ik_residual = report.max_ik_residual.max(sol.residual);
        iterations += sol.iterations;
        report.ik_solves += 1;

        // Position round trip from a nearby start.
        let mut start = q;
        for (v, j) in start.iter_mut().zip(&joints) {
            let step = if j.kind == JointKind::Translation { 1e-3 } else { 0.05 };
            *v = j.clamp(*v + step * (2.0 * rng.uniform() - 1.0));
        }
        let task = Task::Position(target.translation);
        let sol = solve(model, &task, &start, &all, &options.ik)
            .map_err(|e| fail("ik position round trip", format!("q = {q:?}, start {start:?}: {e}")))?;
        verify_solution(model, &task, &sol.joints, &joints, options)?;
        report.max_ik_residual = report.max_ik_residual.max(sol.residual);
        iterations += sol.iterations;
        report.ik_solves += 1;
    }

    // Smoothness through zero bending and across the series switch.
    for &j in &bending {
        let mut base = home;
        for (k, (v, jt)) in base.iter_mut().zip(&joints).enumerate() {
            if k != j {
                *v = jt.clamp(jt.min + 0.37 * (jt.max - jt.min));
            }
        }
        let pairs = [(0.0, 1e-12), (-1e-9, 1e-9), (1e-2 - 1e-13, 1e-2 + 1e-13), (-1e-2 - 1e-13, -1e-2 + 1e-13)];
        for (a, b) in pairs {
            let mut qa = base;
            let mut qb = base;
            qa[j] = a;
            qb[j] = b;
            let sa = model.tip_state(&qa).map_err(|e| fail("zero curvature", e.to_string()))?;
            let sb = model.tip_state(&qb).map_err(|e| fail("zero curvature", e.to_string()))?;
            let speed = norm(sa.jacobian.linear(j)) + norm(sa.jacobian.angular(j));
            let gap = pose_gap(&sa.pose, &sb.pose);
            if gap > speed * (b - a) * 1.01 + 1e-14 {
                return Err(fail(
                    "zero curvature",
                    format!("joint {j}: pose jumps by {gap:e} between {a:e} and {b:e}"),
                ));
            }
            for c in 0..n {
                let d = norm(sub(sa.jacobian.linear(c), sb.jacobian.linear(c)))
                    + norm(sub(sa.jacobian.angular(c), sb.jacobian.angular(c)));
                // Smooth means a jump no larger than a generous Lipschitz bound on the step.
                if d > 10.0 * (b - a) + 1e-10 {
                    return Err(fail(
                        "zero curvature",
                        format!("joint {j}: Jacobian column {c} jumps by {d:e} between {a:e} and {b:e}"),
                    ));
                }
            }
        }
    }
    report.mean_ik_iterations = iterations as f64 / report.ik_solves.max(1) as f64;
    Ok(report)
}

fn verify_solution<M: ContinuumModel + ?Sized>(
    model: &M,
    task: &Task,
    q: &[f64],
    joints: &[crate::model::Joint],
    options: &ConformanceParams,
) -> Result<(), ConformanceFailure> {
    if q.iter().zip(joints).any(|(v, j)| !j.contains(*v)) {
        return Err(fail("ik limits", format!("solution {q:?} leaves the joint limits")));
    }
    let p = model.forward(q).map_err(|e| fail("ik verify", e.to_string()))?.translation;
    let err = match *task {
        Task::Axial { axis, value } => (p[axis] - value).abs(),
        Task::Position(t) => norm(sub(p, t)),
        Task::Pose(t) => norm(sub(p, t.translation)),
    };
    if err > options.ik.tolerance * 1.000_001 {
        return Err(fail("ik verify", format!("solution misses the target by {err:e} m")));
    }
    Ok(())
}

fn check_configuration<M: ContinuumModel + ?Sized>(
    model: &M,
    q: &JointVector,
    options: &ConformanceParams,
    report: &mut ConformanceReport,
) -> Result<(), ConformanceFailure> {
    let n = q.len();
    report.configurations += 1;
    let state = model.tip_state(q).map_err(|e| fail("tip_state", format!("q = {q:?}: {e}")))?;
    let pose = model.forward(q).map_err(|e| fail("forward", format!("q = {q:?}: {e}")))?;
    if pose_gap(&pose, &state.pose) > 1e-12 {
        return Err(fail("forward = tip_state", format!("q = {q:?}: {:?} vs {:?}", pose, state.pose)));
    }
    if state.jacobian.dof() != n {
        return Err(fail("jacobian size", format!("{} columns for {n} joints", state.jacobian.dof())));
    }
    let finite = pose.translation.iter().chain(pose.rotation.iter().flatten()).all(|v| v.is_finite());
    if !finite {
        return Err(fail("finite pose", format!("q = {q:?}: {pose:?}")));
    }
    let rerr = pose.rotation_error();
    if rerr > 1e-12 {
        return Err(fail("SO(3)", format!("q = {q:?}: rotation error {rerr:e}")));
    }
    report.max_rotation_error = report.max_rotation_error.max(rerr);

    // Central differences.
    for j in 0..n {
        let h = 1e-6;
        let mut qp = *q;
        let mut qm = *q;
        qp[j] += h;
        qm[j] -= h;
        let pp = model.forward(&qp).map_err(|e| fail("finite differences", e.to_string()))?;
        let pm = model.forward(&qm).map_err(|e| fail("finite differences", e.to_string()))?;
        let v = scale(sub(pp.translation, pm.translation), 0.5 / h);
        let w = scale(rotation_log(&mat_mul(&pp.rotation, &transpose(&pm.rotation))), 0.5 / h);
        let jl = state.jacobian.linear(j);
        let ja = state.jacobian.angular(j);
        let err = norm(sub(v, jl)) + norm(sub(w, ja));
        let allowed = options.jacobian_tolerance * (1.0 + norm(jl) + norm(ja));
        if err.is_nan() || err > allowed {
            return Err(fail(
                "jacobian vs finite differences",
                format!("q = {q:?}, joint {j}: analytic ({jl:?}, {ja:?}) vs numeric ({v:?}, {w:?}), error {err:e}"),
            ));
        }
        report.max_jacobian_error = report.max_jacobian_error.max(err);
    }

    // Actuator round trips.
    let m = model.actuator_count();
    let mut a = [0.0; MAX_DOF * 2];
    let mut q2 = JointVector::zeros(n);
    model.actuators_from_joints(q, &mut a[..m]).map_err(|e| fail("actuators", e.to_string()))?;
    model.joints_from_actuators(&a[..m], &mut q2).map_err(|e| fail("actuators", e.to_string()))?;
    let back = model.forward(&q2).map_err(|e| fail("actuators", e.to_string()))?;
    let gap = pose_gap(&back, &pose);
    if gap > 1e-12 {
        return Err(fail(
            "actuator round trip",
            format!("q = {q:?} -> {:?} -> {q2:?}: poses differ by {gap:e}", &a[..m]),
        ));
    }
    let mut a2 = [0.0; MAX_DOF * 2];
    model.actuators_from_joints(&q2, &mut a2[..m]).map_err(|e| fail("actuators", e.to_string()))?;
    for k in 0..m {
        if (a[k] - a2[k]).abs() > 1e-12 * (1.0 + a[k].abs()) {
            return Err(fail("actuator round trip", format!("actuators {:?} -> {q2:?} -> {:?}", &a[..m], &a2[..m])));
        }
    }
    report.max_actuator_error = report.max_actuator_error.max(gap);
    Ok(())
}
