//! Property tests of the kinematic invariants.
#![allow(clippy::needless_range_loop)]

use oct_robot_kinematics::contact::STIFF_PHANTOM_MODULUS;
use oct_robot_kinematics::ik::{IkParams, JointMask, Task, solve};
use oct_robot_kinematics::pose::rotation_log;
use oct_robot_kinematics::serial::joint;
use oct_robot_kinematics::{
    ArmMount, ArmParams, ConstantCurvatureSection, ContactParams, ContinuumModel, EndoscopeParams, EndoscopeWithArm,
    Pose,
};
use proptest::prelude::*;

fn robot(offset: [f64; 3]) -> EndoscopeWithArm {
    EndoscopeWithArm::endoscope_with_arm(
        EndoscopeParams::stras().build().unwrap(),
        ArmParams::stras().build().unwrap(),
        ArmMount::Channel { channel_offset: offset },
    )
    .unwrap()
}

fn robot_joints() -> impl Strategy<Value = [f64; 7]> {
    (-0.05f64..0.05, -3.1f64..3.1, -2.0f64..2.0, -1.5f64..1.5, -1.5f64..1.5, -3.1f64..3.1, 0.0f64..0.04)
        .prop_map(|(a, b, c, d, e, f, g)| [a, b, c, d, e, f, g])
}

fn fd_jacobian_error<M: ContinuumModel>(m: &M, q: &[f64]) -> f64 {
    let s = m.tip_state(q).unwrap();
    let h = 1e-6;
    let mut worst: f64 = 0.0;
    for j in 0..q.len() {
        let mut qp = q.to_vec();
        let mut qm = q.to_vec();
        qp[j] += h;
        qm[j] -= h;
        let (pp, pm) = (m.forward(&qp).unwrap(), m.forward(&qm).unwrap());
        let rel = Pose::from_rotation(pp.rotation) * Pose::from_rotation(pm.rotation).inverse();
        let w = rotation_log(&rel.rotation);
        for k in 0..3 {
            let v = (pp.translation[k] - pm.translation[k]) / (2.0 * h);
            worst = worst.max((v - s.jacobian.linear(j)[k]).abs());
            worst = worst.max((w[k] / (2.0 * h) - s.jacobian.angular(j)[k]).abs());
        }
    }
    worst
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn every_rotation_is_orthonormal_with_det_one(q in robot_joints(), f in 0.0f64..0.3) {
        let mut r = robot([0.002, 0.0, 0.001]);
        r.second_mut().set_tip_force(f).unwrap();
        let pose = r.forward(&q).unwrap();
        prop_assert!(pose.rotation_error() < 1e-12);
    }

    #[test]
    fn analytic_jacobian_matches_central_differences(q in robot_joints(), f in 0.0f64..0.3) {
        let mut r = robot([0.002, -0.001, 0.0]);
        r.second_mut().set_tip_force(f).unwrap();
        prop_assert!(fd_jacobian_error(&r, &q) < 1e-7);
    }

    #[test]
    fn pose_and_jacobian_are_continuous_as_curvature_vanishes(b in -1e-3f64..1e-3, phi in -3.1f64..3.1) {
        let s = ConstantCurvatureSection::new(0.03).unwrap();
        let s0 = s.tip_state(&[0.0, phi]).unwrap();
        let sb = s.tip_state(&[b, phi]).unwrap();
        let (dp, da) = sb.pose.distance(&s0.pose);
        // Lipschitz: |dp| <= |J| |b| (|J_beta| = L/2 at zero), angle = |b| exactly.
        prop_assert!(dp <= 0.03 / 2.0 * b.abs() * 1.000_001 + 1e-18);
        prop_assert!((da - b.abs()).abs() < 1e-12);
        for c in 0..2 {
            for k in 0..3 {
                prop_assert!((sb.jacobian.linear(c)[k] - s0.jacobian.linear(c)[k]).abs() <= 0.03 * b.abs() + 1e-15);
                prop_assert!((sb.jacobian.angular(c)[k] - s0.jacobian.angular(c)[k]).abs() <= 1.0001 * b.abs() + 1e-15);
            }
        }
    }

    #[test]
    fn axial_ik_round_trips_over_the_arm_workspace(beta in -1.5f64..1.5, start in -1.5f64..1.5, t in 0.0f64..0.04) {
        let arm = ArmParams::stras().build().unwrap();
        let target = arm.forward(&[beta, 0.0, t]).unwrap().translation[0];
        let free = JointMask::only(3, &[0]).unwrap();
        let opts = IkParams::default();
        let sol = solve(&arm, &Task::Axial { axis: 0, value: target }, &[start, 0.0, t], &free, &opts).unwrap();
        // T[0] is monotonic in beta_a within +-90 degrees, so the bending itself comes back.
        prop_assert!((sol.joints[0] - beta).abs() < 1e-4, "{} vs {}", sol.joints[0], beta);
        prop_assert_eq!(sol.joints[2], t);
    }

    #[test]
    fn position_ik_round_trips_for_the_composed_robot(q in robot_joints(), d in prop::array::uniform7(-1.0f64..1.0)) {
        let r = robot([0.0; 3]);
        let target = r.forward(&q).unwrap().translation;
        let mut start = q;
        for (k, v) in start.iter_mut().enumerate() {
            *v += d[k] * if k == joint::T_E || k == joint::T_K { 2e-3 } else { 0.1 };
        }
        let opts = IkParams::default();
        let sol = solve(&r, &Task::Position(target), &start, &JointMask::all(7), &opts).unwrap();
        let p = r.forward(&sol.joints).unwrap().translation;
        let err = ((p[0] - target[0]).powi(2) + (p[1] - target[1]).powi(2) + (p[2] - target[2]).powi(2)).sqrt();
        prop_assert!(err <= opts.tolerance);
        for (v, jt) in sol.joints.iter().zip(r.joints()) {
            prop_assert!(jt.contains(*v));
        }
    }

    #[test]
    fn cable_maps_invert(dl in -0.01f64..0.01, dx in -0.01f64..0.01, dy in -0.01f64..0.01) {
        let arm = ArmParams::stras().build().unwrap();
        prop_assert!((arm.cable_from_bending(arm.bending_from_cable(dl)) - dl).abs() < 1e-17);
        let e = EndoscopeParams::stras().build().unwrap();
        let a = [0.01, 0.2, dx, dy];
        let mut q = [0.0; 4];
        e.joints_from_actuators(&a, &mut q).unwrap();
        prop_assert!(q[3] >= -std::f64::consts::FRAC_PI_2 && q[3] <= std::f64::consts::FRAC_PI_2);
        let mut back = [0.0; 4];
        e.actuators_from_joints(&q, &mut back).unwrap();
        for k in 0..4 {
            prop_assert!((back[k] - a[k]).abs() < 1e-16);
        }
    }

    #[test]
    fn straight_endoscope_reduces_to_the_arm(eta in -1.5f64..1.5, ba in -1.5f64..1.5, ta in -3.0f64..3.0, tk in 0.0f64..0.04, te in -0.05f64..0.05) {
        let r = robot([0.0; 3]);
        let arm = ArmParams::stras().build().unwrap();
        let composed = r.forward(&[te, 0.0, 0.0, eta, ba, ta, tk]).unwrap();
        let base = r.second_base(&[te, 0.0, 0.0, eta, ba, ta, tk]).unwrap();
        let expect = base * arm.forward(&[ba, ta, tk]).unwrap();
        let (dp, da) = composed.distance(&expect);
        prop_assert!(dp < 1e-15 && da < 1e-14);
        // And the base is the straight endoscope: identity rotation up to the mount.
        prop_assert!((base.translation[2] - (te + 0.070)).abs() < 1e-15);
    }

    #[test]
    fn contact_force_round_trips_and_grows(frac in 0.0f64..1.0, frac2 in 0.0f64..1.0) {
        let m = ContactParams::stras(STIFF_PHANTOM_MODULUS).build().unwrap();
        let (a1, a2) = (frac * m.max_arc(), frac2 * m.max_arc());
        let (f1, f2) = (m.force(a1).unwrap(), m.force(a2).unwrap());
        prop_assert!((m.arc_from_force(f1).unwrap() - a1).abs() < 1e-12);
        if a1 < a2 { prop_assert!(f1 <= f2); }
    }
}
