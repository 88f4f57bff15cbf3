//! Every `ContinuumModel` in the crate runs the same conformance suite.

use oct_robot_kinematics::conformance::{ConformanceParams, ConformanceReport, check};
use oct_robot_kinematics::{
    ArmMount, ArmParams, ConstantCurvatureSection, ContinuumModel, EndoscopeParams, EndoscopeWithArm, Pose, Serial,
};

fn run<M: ContinuumModel>(name: &str, model: &M) -> ConformanceReport {
    let report = check(model, &ConformanceParams::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
    eprintln!("{name}: {report:?}");
    assert!(report.configurations >= 200);
    assert!(report.ik_solves >= 400);
    report
}

#[test]
fn constant_curvature_section() {
    run("section", &ConstantCurvatureSection::new(0.04).unwrap());
    run("short stiff section", &ConstantCurvatureSection::with_max_bending(0.002, 0.5).unwrap());
}

#[test]
fn endoscope() {
    run("endoscope", &EndoscopeParams::stras().build().unwrap());
    let no_tip = EndoscopeParams { tip_length: 0.0, ..EndoscopeParams::stras() };
    run("endoscope without rigid tip", &no_tip.build().unwrap());
}

#[test]
fn oct_arm_free_and_loaded() {
    let arm = ArmParams::stras().build().unwrap();
    run("arm", &arm);
    run("arm under 80 mN", &arm.with_tip_force(0.08).unwrap());
    let no_probe = ArmParams { probe_length: 0.0, ..ArmParams::stras() };
    run("arm without probe", &no_probe.build().unwrap());
}

#[test]
fn endoscope_with_arm_both_mounts() {
    let e = EndoscopeParams::stras().build().unwrap();
    let a = ArmParams::stras().build().unwrap().with_tip_force(0.03).unwrap();
    let channel = ArmMount::Channel { channel_offset: [0.004, -0.002, 0.0] };
    run("endoscope + arm", &EndoscopeWithArm::endoscope_with_arm(e.clone(), a.clone(), channel).unwrap());
    run(
        "endoscope + arm (thesis literal)",
        &EndoscopeWithArm::endoscope_with_arm(e, a, ArmMount::ThesisLiteral).unwrap(),
    );
}

#[test]
fn two_sections_in_series_and_boxed_models() {
    let mount = Pose::new(oct_robot_kinematics::pose::rot_x(0.0), [0.0, 0.0, 0.0]);
    let two =
        Serial::new(ConstantCurvatureSection::new(0.03).unwrap(), ConstantCurvatureSection::new(0.02).unwrap(), mount)
            .unwrap();
    run("two sections", &two);
    let twisted = Pose::new(oct_robot_kinematics::pose::axis_angle([0.0, 0.0, 1.0], 0.7), [0.001, 0.0, 0.002]);
    let boxed: Box<dyn ContinuumModel> = Box::new(
        Serial::new(EndoscopeParams::stras().build().unwrap(), ConstantCurvatureSection::new(0.01).unwrap(), twisted)
            .unwrap(),
    );
    run("boxed endoscope + section", &boxed);
}

#[test]
fn the_suite_catches_a_wrong_jacobian() {
    // A model whose Jacobian has a sign error must fail, or the suite proves nothing.
    struct Broken(ConstantCurvatureSection);
    impl ContinuumModel for Broken {
        fn joints(&self) -> &[oct_robot_kinematics::Joint] {
            self.0.joints()
        }
        fn tip_state(&self, q: &[f64]) -> oct_robot_kinematics::Result<oct_robot_kinematics::TipState> {
            let mut s = self.0.tip_state(q)?;
            let v = s.jacobian.linear(1);
            let w = s.jacobian.angular(1);
            s.jacobian.set_column(1, [-v[0], -v[1], -v[2]], w);
            Ok(s)
        }
    }
    let err = check(&Broken(ConstantCurvatureSection::new(0.03).unwrap()), &ConformanceParams::default()).unwrap_err();
    assert_eq!(err.check, "jacobian vs finite differences", "{err}");
}

#[test]
fn the_suite_catches_a_non_rotation() {
    struct Sheared(ConstantCurvatureSection);
    impl ContinuumModel for Sheared {
        fn joints(&self) -> &[oct_robot_kinematics::Joint] {
            self.0.joints()
        }
        fn tip_state(&self, q: &[f64]) -> oct_robot_kinematics::Result<oct_robot_kinematics::TipState> {
            let mut s = self.0.tip_state(q)?;
            s.pose.rotation[0][1] += 1e-6;
            Ok(s)
        }
    }
    let err = check(&Sheared(ConstantCurvatureSection::new(0.03).unwrap()), &ConformanceParams::default()).unwrap_err();
    assert_eq!(err.check, "SO(3)", "{err}");
}
