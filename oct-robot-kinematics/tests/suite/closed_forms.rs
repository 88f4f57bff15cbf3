//! The models against closed forms and against the thesis' printed equations.

use std::f64::consts::PI;

use oct_robot_kinematics::contact::{Cantilever, SOFT_PHANTOM_MODULUS, STIFF_PHANTOM_MODULUS, identify_stiffness};
use oct_robot_kinematics::ik::{IkParams, JointMask, Task, solve};
use oct_robot_kinematics::pose::{Mat3, rot_x};
use oct_robot_kinematics::serial::joint;
use oct_robot_kinematics::{
    ArmMount, ArmParams, AxialDrive, CompressionLaw, ConstantCurvatureSection, ContactParams, ContinuumModel,
    EndoscopeParams, EndoscopeWithArm, Error, Pose, PostureRule,
};

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

fn mat_close(a: &Mat3, b: &Mat3, tol: f64) -> bool {
    (0..3).all(|i| (0..3).all(|j| close(a[i][j], b[i][j], tol)))
}

#[test]
fn a_section_traces_a_circle_of_radius_l_over_beta() {
    let l = 0.04;
    let s = ConstantCurvatureSection::new(l).unwrap();
    for &(beta, phi) in &[(0.3f64, 0.0f64), (1.2, 0.8), (-2.5, -2.0), (PI, 1.0), (0.02, 3.0)] {
        let rho = l / beta;
        let centre = [rho * phi.cos(), rho * phi.sin(), 0.0];
        for k in 0..=20 {
            let p = s.backbone_point(l * k as f64 / 20.0, beta, phi);
            let d = ((p[0] - centre[0]).powi(2) + (p[1] - centre[1]).powi(2) + (p[2] - centre[2]).powi(2)).sqrt();
            assert!(close(d, rho.abs(), 1e-12 * rho.abs().max(1.0)), "beta {beta}: |p - c| = {d}, rho = {rho}");
            // In the bending plane.
            assert!(close(p[0] * phi.sin() - p[1] * phi.cos(), 0.0, 1e-15));
        }
        let tip = s.forward(&[beta, phi]).unwrap();
        let end = s.backbone_point(l, beta, phi);
        assert!((0..3).all(|k| close(tip.translation[k], end[k], 1e-15)));
        // The tip tangent is perpendicular to the radius.
        let t = [tip.rotation[0][2], tip.rotation[1][2], tip.rotation[2][2]];
        let r = [end[0] - centre[0], end[1] - centre[1], end[2] - centre[2]];
        assert!(close(t[0] * r[0] + t[1] * r[1] + t[2] * r[2], 0.0, 1e-14));
    }
    assert_eq!(s.radius_of_curvature(0.0), f64::INFINITY);
}

#[test]
fn the_arm_is_eq_4_1_and_4_2_as_printed() {
    let arm = ArmParams::stras().build().unwrap().with_tip_force(0.07).unwrap();
    let p = *arm.params();
    for &(ba, theta, t) in &[(0.4f64, 0.0f64, 0.0), (-0.9, 0.3, 0.012), (1.3, -2.0, 0.03), (1e-7, 1.0, 0.001)] {
        let gamma = ba;
        let f_k = 0.07 / p.stiffness;
        let x =
            2.0 * p.continuum_length * (ba / 2.0f64).sin().powi(2) / ba + p.probe_length * ba.sin() - f_k * gamma.cos();
        let y = p.continuum_length * ba.sin() / ba + p.probe_length * ba.cos() + t + f_k * gamma.sin();
        let r: Mat3 = [[theta.cos(), 0.0, -theta.sin()], [0.0, 1.0, 0.0], [theta.sin(), 0.0, theta.cos()]];
        let expect = [r[0][0] * x + r[0][1] * y, r[1][0] * x + r[1][1] * y, r[2][0] * x + r[2][1] * y];
        let got = arm.forward(&[ba, theta, t]).unwrap().translation;
        for k in 0..3 {
            assert!(close(got[k], expect[k], 1e-15), "beta_a {ba}: {got:?} vs {expect:?}");
        }
    }
}

fn thesis_t_and_re(le: f64, lt: f64, be: f64, ee: f64) -> ([f64; 3], Mat3) {
    let (sb, cb) = be.sin_cos();
    let (se, ce) = ee.sin_cos();
    let t =
        [lt * ce * sb + le / be * (1.0 - cb) * ce, lt * se * sb + le / be * (1.0 - cb) * se, lt * cb + le / be * sb];
    let r = [
        [se * se + cb * ce * ce, -se * ce * (1.0 - cb), ce * sb],
        [-se * ce * (1.0 - cb), ce * ce + cb * se * se, se * sb],
        [-ce * sb, -se * sb, cb],
    ];
    (t, r)
}

#[test]
fn the_endoscope_is_eq_4_3_and_4_4_as_printed() {
    let e = EndoscopeParams::stras().build().unwrap();
    let p = *e.params();
    for &(be, ee) in &[(0.3, 0.0), (-1.1, 0.7), (2.0, -1.3), (0.5, 1.5)] {
        let (t, r) = thesis_t_and_re(p.bending_length, p.tip_length, be, ee);
        let pose = e.forward(&[0.0, 0.0, be, ee]).unwrap();
        assert!((0..3).all(|k| close(pose.translation[k], t[k], 1e-15)), "{:?} vs {t:?}", pose.translation);
        assert!(mat_close(&pose.rotation, &r, 1e-15));
    }
}

#[test]
fn the_literal_composition_is_t0_equals_re_tet_plus_t() {
    let e = EndoscopeParams::stras().build().unwrap();
    let a = ArmParams::stras().build().unwrap().with_tip_force(0.02).unwrap();
    let robot = EndoscopeWithArm::endoscope_with_arm(e.clone(), a.clone(), ArmMount::ThesisLiteral).unwrap();
    let p = *e.params();
    let (be, ee, ba, ta, tk) = (0.6, 0.2, 0.9, 0.0, 0.01);
    let (t, r) = thesis_t_and_re(p.bending_length, p.tip_length, be, ee);
    let tet = a.forward(&[ba, ta, tk]).unwrap().translation;
    let expect: Vec<f64> = (0..3).map(|i| r[i][0] * tet[0] + r[i][1] * tet[1] + r[i][2] * tet[2] + t[i]).collect();
    let got = robot.forward(&[0.0, 0.0, be, ee, ba, ta, tk]).unwrap().translation;
    for k in 0..3 {
        assert!(close(got[k], expect[k], 1e-15));
    }
}

#[test]
fn with_a_straight_endoscope_the_composition_is_the_arm_on_a_fixed_base() {
    let e = EndoscopeParams::stras().build().unwrap();
    let a = ArmParams::stras().build().unwrap();
    let offset = [0.003, 0.001, 0.0];
    let robot =
        EndoscopeWithArm::endoscope_with_arm(e.clone(), a.clone(), ArmMount::Channel { channel_offset: offset })
            .unwrap();
    let straight = Pose::from_translation([0.0, 0.0, e.params().bending_length + e.params().tip_length]);
    let base = straight * Pose::new(rot_x(PI / 2.0), offset);
    for &(eta, ba, ta, tk) in &[(0.0, 0.5, 0.0, 0.0), (1.2, -0.3, 0.4, 0.02), (-0.7, 1.4, -1.0, 0.035)] {
        let composed = robot.forward(&[0.0, 0.0, 0.0, eta, ba, ta, tk]).unwrap();
        let arm_only = base * a.forward(&[ba, ta, tk]).unwrap();
        let (dp, da) = composed.distance(&arm_only);
        assert!(dp < 1e-15 && da < 1e-14, "{dp} {da}");
    }
}

#[test]
fn cable_maps_match_the_thesis_bending_angles() {
    let arm = ArmParams::stras().build().unwrap();
    // Sec. 4.6.1: 5 mm of cable is about 65 degrees; the fixed bendings 13 / 39 / 65 degrees.
    for (mm, deg) in [(1.0, 13.0), (3.0, 39.0), (5.0, 65.0)] {
        let beta = arm.bending_from_cable(mm * 1e-3).to_degrees();
        assert!(close(beta, deg, 1e-9), "{mm} mm -> {beta} deg");
        assert!(close(arm.cable_from_bending(beta.to_radians()), mm * 1e-3, 1e-15));
    }
    let e = EndoscopeParams::stras().build().unwrap();
    let m = e.params().cable_radius - e.params().diameter / 2.0;
    assert!(close(e.bending_from_cable(0.003), 0.003 / m, 1e-15));
    // Planar tendon displacement -> eta_e = 0 and the thesis' beta_e = dl / (r_e - D/2).
    let mut q = [0.0; 4];
    e.joints_from_actuators(&[0.0, 0.0, -0.004, 0.0], &mut q).unwrap();
    assert!(close(q[2], -0.004 / m, 1e-15) && q[3] == 0.0);
}

#[test]
fn compliance_matches_an_euler_bernoulli_cantilever_through_identification() {
    // A polymer probe tube: 25 mm free, 3.5 / 2.5 mm diameters, 0.4 GPa.
    let beam = Cantilever::tube(0.025, 3.5e-3, 2.5e-3, 0.4e9).unwrap();
    // "Measured" force / deflection pairs with +-0.5 um of deterministic noise.
    let forces: Vec<f64> = (0..12).map(|i| 0.02 * i as f64).collect();
    let deflections: Vec<f64> =
        forces.iter().enumerate().map(|(i, &f)| beam.deflection(f) + 5e-7 * ((i as f64 * 2.3).sin())).collect();
    let fit = identify_stiffness(&forces, &deflections, false).unwrap();
    assert!((fit.stiffness / beam.stiffness() - 1.0).abs() < 0.01, "{} vs {}", fit.stiffness, beam.stiffness());
    assert!(fit.r_squared > 0.999 && fit.rms_residual < 1e-6);
    let with_offset = identify_stiffness(&forces, &deflections, true).unwrap();
    assert!((with_offset.stiffness / beam.stiffness() - 1.0).abs() < 0.02);
    assert!(with_offset.offset.abs() < 1e-6);

    let arm = ArmParams { stiffness: fit.stiffness, ..ArmParams::stras() }.build().unwrap();
    let free = arm.forward(&[0.0, 0.0, 0.0]).unwrap().translation;
    for &f in &[0.01, 0.05, 0.2] {
        let loaded = arm.with_tip_force(f).unwrap().forward(&[0.0, 0.0, 0.0]).unwrap().translation;
        let deflection = free[0] - loaded[0];
        let expect = f * beam.length.powi(3) / (3.0 * beam.modulus * beam.second_moment);
        assert!((deflection / expect - 1.0).abs() < 0.01, "F = {f}: {deflection} vs {expect}");
        assert!(close(loaded[1], free[1], 1e-15), "at beta_a = 0 the deflection is purely lateral");
    }
}

#[test]
fn stiffness_identification_refuses_bad_data() {
    assert!(matches!(identify_stiffness(&[0.1, 0.2], &[0.001], false), Err(Error::Length { .. })));
    assert!(matches!(identify_stiffness(&[0.1], &[0.001], false), Err(Error::Fit { .. })));
    assert!(matches!(identify_stiffness(&[0.1, 0.1, 0.1], &[0.001, 0.002, 0.0015], true), Err(Error::Fit { .. })));
    assert!(matches!(identify_stiffness(&[0.0, 0.0], &[0.001, 0.002], false), Err(Error::Fit { .. })));
    assert!(matches!(identify_stiffness(&[0.1, 0.2], &[0.002, 0.001], true), Err(Error::Fit { .. })));
    assert!(matches!(identify_stiffness(&[0.1, f64::NAN], &[0.001, 0.002], false), Err(Error::NonFinite { .. })));
}

#[test]
fn contact_force_is_dimensionally_a_pressure_times_an_area() {
    let base = ContactParams::stras(SOFT_PHANTOM_MODULUS);
    let m = base.build().unwrap();
    let arc = 0.3 * m.max_arc();
    let f = m.force(arc).unwrap();
    // Every length times s: force times s^2 (pressure is unchanged, area grows by s^2).
    for s in [0.5, 2.0, 10.0] {
        let scaled = ContactParams {
            sheath_radius: base.sheath_radius * s,
            tissue_thickness: base.tissue_thickness * s,
            contact_length: base.contact_length * s,
            ..base
        }
        .build()
        .unwrap();
        let fs = scaled.force(arc * s).unwrap();
        assert!(close(fs / f, s * s, 1e-12), "s = {s}: ratio {}", fs / f);
    }
    // Linear in the modulus.
    let stiff = ContactParams::stras(STIFF_PHANTOM_MODULUS).build().unwrap();
    assert!(close(stiff.force(arc).unwrap() / f, STIFF_PHANTOM_MODULUS / SOFT_PHANTOM_MODULUS, 1e-12));
    // Peak-indentation law by hand: E l_c r^2 2 (1 - cos a) sin a / d_p.
    let a: f64 = arc / (2.0 * base.sheath_radius);
    let by_hand =
        base.tissue_modulus * base.contact_length * base.sheath_radius.powi(2) * 2.0 * (1.0 - a.cos()) * a.sin()
            / base.tissue_thickness;
    assert!(close(f, by_hand, 1e-15));
}

#[test]
fn contact_model_inverts_and_orders_its_laws() {
    let peak = ContactParams::stras(STIFF_PHANTOM_MODULUS).build().unwrap();
    let winkler =
        ContactParams { law: CompressionLaw::Winkler, ..ContactParams::stras(STIFF_PHANTOM_MODULUS) }.build().unwrap();
    let mut last = -1.0;
    for k in 0..=50 {
        let arc = peak.max_arc() * k as f64 / 50.0;
        let f = peak.force(arc).unwrap();
        assert!(f > last || k == 0, "force must grow with the arc");
        last = f;
        assert!(close(peak.arc_from_force(f).unwrap(), arc, 1e-12));
        let fw = winkler.force(arc).unwrap();
        assert!(close(winkler.arc_from_force(fw).unwrap(), arc, 1e-12));
        assert!(fw <= f + 1e-18, "the integrated law never exceeds the peak law");
        let depth = peak.indentation(arc).unwrap();
        assert!(close(peak.arc_from_indentation(depth).unwrap(), arc, 1e-9));
    }
    // Small arcs: the Winkler integral is 2/3 of the peak product.
    let small = 1e-3 * peak.max_arc();
    assert!(close(winkler.force(small).unwrap() / peak.force(small).unwrap(), 2.0 / 3.0, 1e-4));
    assert!(close(peak.contact_ratio(peak.max_arc()), 0.5, 1e-15));
    assert!(matches!(peak.force(-1e-6), Err(Error::InvalidParameter { .. })));
    assert!(matches!(peak.force(peak.max_arc() * 1.01), Err(Error::InvalidParameter { .. })));
    assert!(matches!(peak.force(f64::NAN), Err(Error::InvalidParameter { .. })));
    assert!(matches!(peak.arc_from_force(peak.max_force() * 2.0), Err(Error::InvalidParameter { .. })));
}

#[test]
fn builders_reject_impossible_parameters() {
    let bad = |r: Result<_, Error>, name: &str| match r {
        Err(Error::InvalidParameter { name: n, .. }) => assert_eq!(n, name),
        other => panic!("{name}: expected InvalidParameter, got {other:?}"),
    };
    bad(ArmParams { continuum_length: -0.01, ..ArmParams::stras() }.build().map(|_| ()), "continuum_length");
    bad(ArmParams { cable_radius: 0.0, ..ArmParams::stras() }.build().map(|_| ()), "cable_radius");
    bad(ArmParams { stiffness: f64::NAN, ..ArmParams::stras() }.build().map(|_| ()), "stiffness");
    bad(ArmParams { translation_range: (0.02, 0.01), ..ArmParams::stras() }.build().map(|_| ()), "translation_range.0");
    bad(EndoscopeParams { diameter: 0.0, ..EndoscopeParams::stras() }.build().map(|_| ()), "diameter");
    bad(EndoscopeParams { cable_radius: 0.008, ..EndoscopeParams::stras() }.build().map(|_| ()), "cable_radius");
    bad(EndoscopeParams { max_bending: 4.0, ..EndoscopeParams::stras() }.build().map(|_| ()), "max_bending");
    bad(ConstantCurvatureSection::new(0.0).map(|_| ()), "length");
    bad(ContactParams { sheath_radius: 0.0, ..ContactParams::stras(1e4) }.build().map(|_| ()), "sheath_radius");
    bad(Cantilever::tube(0.02, 1e-3, 2e-3, 1e9).map(|_| ()), "inner_diameter");
    let arm = ArmParams::stras().build().unwrap();
    bad(arm.with_tip_force(-0.1).map(|_| ()), "tip_force");
    assert!(matches!(arm.forward(&[0.1, 0.0]), Err(Error::Length { expected: 3, got: 2, .. })));
    assert!(matches!(arm.forward(&[0.1, f64::INFINITY, 0.0]), Err(Error::NonFinite { index, .. }) if index == vec![1]));
}

fn robot() -> EndoscopeWithArm {
    EndoscopeWithArm::endoscope_with_arm(
        EndoscopeParams::stras().build().unwrap(),
        ArmParams::stras().build().unwrap(),
        ArmMount::Channel { channel_offset: [0.0; 3] },
    )
    .unwrap()
}

#[test]
fn axial_drives_move_only_their_bendings() {
    let r = robot();
    let mut q = r.home();
    q[joint::BETA_A] = 0.5;
    q[joint::T_K] = 0.01;
    let x0 = r.forward(&q).unwrap().translation[0];
    let opts = IkParams::default();
    for (drive, moved) in [
        (AxialDrive::Arm, &[joint::BETA_A][..]),
        (AxialDrive::Endoscope, &[joint::BETA_E][..]),
        (AxialDrive::Both, &[joint::BETA_A, joint::BETA_E][..]),
    ] {
        let sol = r.solve_axial(&q, x0 + 0.003, drive, None, &opts).unwrap();
        let x = r.forward(&sol.joints).unwrap().translation[0];
        assert!(close(x, x0 + 0.003, opts.tolerance), "{drive:?}");
        for j in 0..r.dof() {
            let changed = sol.joints[j] != q[j];
            assert_eq!(changed, moved.contains(&j), "{drive:?}: joint {j}");
        }
    }
}

#[test]
fn unreachable_axial_targets_stop_at_the_limit_with_an_error() {
    let arm = ArmParams::stras().build().unwrap();
    let free = JointMask::only(3, &[0]).unwrap();
    let err =
        solve(&arm, &Task::Axial { axis: 0, value: 0.5 }, &[0.0, 0.0, 0.0], &free, &IkParams::default()).unwrap_err();
    match err {
        Error::NoConvergence { at_limit, best, residual, .. } => {
            // The best reachable point: x is largest at the bending limit here (90 degrees).
            assert!(close(best[0], arm.params().max_bending, 1e-12), "{best:?}");
            assert!(at_limit && residual > 0.4);
        }
        other => panic!("expected NoConvergence, got {other:?}"),
    }
    let nan = solve(&arm, &Task::Axial { axis: 0, value: f64::NAN }, &[0.0; 3], &free, &IkParams::default());
    assert!(matches!(nan, Err(Error::InvalidParameter { .. })));
    let bad_axis = solve(&arm, &Task::Axial { axis: 3, value: 0.0 }, &[0.0; 3], &free, &IkParams::default());
    assert!(matches!(bad_axis, Err(Error::Length { .. })));
}

#[test]
fn full_pose_inverse_kinematics_recovers_reachable_poses() {
    let r = robot();
    let opts = IkParams { max_iterations: 200, ..IkParams::default() };
    let all = JointMask::all(r.dof());
    let targets = [[0.01, 0.2, 0.4, 0.1, 0.6, 0.2, 0.01], [-0.02, -0.5, 1.0, -0.4, -0.2, 1.0, 0.02]];
    for q in targets {
        let target = r.forward(&q).unwrap();
        let mut start = q;
        for (k, v) in start.iter_mut().enumerate() {
            *v += if k == 0 || k == 6 { 0.002 } else { 0.1 };
        }
        let sol = solve(&r, &Task::Pose(target), &start, &all, &opts).unwrap();
        let got = r.forward(&sol.joints).unwrap();
        let (dp, da) = got.distance(&target);
        assert!(dp < 1e-6 && da < 1e-4, "{dp} m, {da} rad");
    }
}

#[test]
fn posture_rule_reduces_the_arm_bending_and_still_meets_the_target() {
    let r = robot();
    let mut q = r.home();
    q[joint::BETA_A] = 65f64.to_radians();
    let x0 = r.forward(&q).unwrap().translation[0];
    let rule = PostureRule {
        endoscope_threshold: 10f64.to_radians(),
        arm_step: 2f64.to_radians(),
        arm_floor: 13f64.to_radians(),
    };
    let opts = IkParams::default();
    let target = x0 + 0.012;
    let plain = r.solve_axial(&q, target, AxialDrive::Endoscope, None, &opts).unwrap();
    assert!(plain.joints[joint::BETA_E] > rule.endoscope_threshold);
    let sol = r.solve_axial(&q, target, AxialDrive::Endoscope, Some(rule), &opts).unwrap();
    assert!(close(sol.joints[joint::BETA_A], 63f64.to_radians(), 1e-12));
    assert!(sol.joints[joint::BETA_E] > plain.joints[joint::BETA_E], "the endoscope makes up for the arm");
    assert!(close(r.forward(&sol.joints).unwrap().translation[0], target, opts.tolerance));
    // Below the threshold nothing changes.
    let small = r.solve_axial(&q, x0 + 0.0005, AxialDrive::Endoscope, Some(rule), &opts).unwrap();
    assert_eq!(small.joints[joint::BETA_A], q[joint::BETA_A]);
}

#[test]
fn deep_indentation_continues_the_force_smoothly() {
    for law in [CompressionLaw::PeakIndentation, CompressionLaw::Winkler] {
        let m = ContactParams { law, ..ContactParams::stras(SOFT_PHANTOM_MODULUS) }.build().unwrap();
        let r = m.params().sheath_radius;
        let h = 1e-9;
        let below = m.contact(r - h).unwrap();
        let at = m.contact(r).unwrap();
        let above = m.contact(r + h).unwrap();
        assert!(close(at.ratio, 0.5, 1e-12) && close(above.ratio, 0.5, 1e-15));
        // Continuous value and slope across the equator.
        let s_below = (at.force - below.force) / h;
        let s_above = (above.force - at.force) / h;
        assert!(close(s_below / s_above, 1.0, 1e-3), "{law:?}: {s_below} vs {s_above}");
        // Shallow contact agrees with the arc form.
        let shallow = m.contact(0.1 * r).unwrap();
        assert!(close(shallow.force, m.force(shallow.arc).unwrap(), 1e-15));
        assert!(m.contact(-1e-6).is_err() && m.contact(f64::NAN).is_err());
        assert!(m.contact(3.0 * r).unwrap().force > above.force);
    }
}

/// The arm's backbone in `F^0` ends at the tip the forward kinematics give, and the tip
/// compliance in `F^0` is the arm's turned by the endoscope (its length unchanged).
#[test]
fn backbones_end_at_the_tip_and_compliance_keeps_its_length() {
    use oct_robot_kinematics::serial::joint;
    use oct_robot_kinematics::{ArmMount, ArmParams, ContinuumModel, EndoscopeParams, EndoscopeWithArm};
    let arm = ArmParams::stras().build().unwrap();
    let robot = EndoscopeWithArm::endoscope_with_arm(
        EndoscopeParams::stras().build().unwrap(),
        arm.clone(),
        ArmMount::Channel { channel_offset: [0.002, 0.0, 0.0] },
    )
    .unwrap();
    let mut q = robot.home();
    q[joint::BETA_E] = 0.4;
    q[joint::ETA_E] = 0.3;
    q[joint::BETA_A] = 0.7;
    let (endo, arm_pts) = robot.backbones(&q, 20, 15).unwrap();
    let tip = robot.tip_state(&q).unwrap().pose.translation;
    let last = arm_pts[arm_pts.len() - 1];
    assert!((0..3).all(|i| (last[i] - tip[i]).abs() < 1e-9), "{last:?} vs {tip:?}");
    let base = robot.second_base(&q).unwrap().translation;
    let endo_tip = robot.first().forward(&q[..joint::BETA_A]).unwrap().translation;
    let e_last = endo[endo.len() - 1];
    assert!((0..3).all(|i| (e_last[i] - endo_tip[i]).abs() < 1e-9) && base != endo_tip);
    let c = robot.tip_compliance(&q).unwrap();
    let local = arm.compliance_direction(&q[joint::BETA_A..]).unwrap();
    let norm = |v: [f64; 3]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    assert!((norm(c) - norm(local)).abs() < 1e-12 && norm(c) > 0.0);
    assert!(robot.backbones(&q[..3], 20, 15).is_err(), "a short joint vector is refused");
}

#[test]
fn arm_mounts_parse_and_print_by_name() {
    use oct_robot_kinematics::ArmMount;
    for name in ["channel", "thesis"] {
        assert_eq!(name.parse::<ArmMount>().unwrap().to_string(), name);
    }
    assert!("sideways".parse::<ArmMount>().unwrap_err().to_string().contains("channel"));
    let off = ArmMount::Channel { channel_offset: [0.001, 0.0, 0.0] };
    assert!(off.to_string().starts_with("channel at (1.00"));
}
