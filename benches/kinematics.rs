//! Speed of the continuum kinematics.
//!
//! `cargo bench --bench kinematics` — targets: forward kinematics + Jacobian <= 1 us,
//! inverse for the axial coordinate <= 20 us.

use criterion::{Criterion, criterion_group, criterion_main};
use oct_robot_kinematics::ik::{IkParams, JointMask, Task, solve};
use oct_robot_kinematics::serial::joint;
use oct_robot_kinematics::{ArmMount, ArmParams, AxialDrive, ContinuumModel, EndoscopeParams, EndoscopeWithArm};
use std::hint::black_box;

fn robot() -> EndoscopeWithArm {
    let arm = ArmParams::stras().build().unwrap().with_tip_force(0.05).unwrap();
    EndoscopeWithArm::endoscope_with_arm(
        EndoscopeParams::stras().build().unwrap(),
        arm,
        ArmMount::Channel { channel_offset: [0.003, 0.0, 0.0] },
    )
    .unwrap()
}

fn forward(c: &mut Criterion) {
    let arm = ArmParams::stras().build().unwrap().with_tip_force(0.05).unwrap();
    let endo = EndoscopeParams::stras().build().unwrap();
    let r = robot();
    let qa = [0.7, 0.0, 0.01];
    let qe = [0.0, 0.1, 0.4, 0.2];
    let qr = [0.0, 0.1, 0.4, 0.0, 0.7, 0.0, 0.01];
    c.bench_function("fk_jacobian/arm", |b| b.iter(|| arm.tip_state(black_box(&qa)).unwrap()));
    c.bench_function("fk_jacobian/endoscope", |b| b.iter(|| endo.tip_state(black_box(&qe)).unwrap()));
    c.bench_function("fk_jacobian/endoscope_with_arm", |b| b.iter(|| r.tip_state(black_box(&qr)).unwrap()));
    c.bench_function("fk/endoscope_with_arm", |b| b.iter(|| r.forward(black_box(&qr)).unwrap()));
}

fn inverse(c: &mut Criterion) {
    let arm = ArmParams::stras().build().unwrap().with_tip_force(0.05).unwrap();
    let r = robot();
    let opts = IkParams::default();
    let qa = [0.7, 0.0, 0.01];
    let xa = arm.forward(&qa).unwrap().translation[0];
    let free = JointMask::only(3, &[0]).unwrap();
    // A 2 mm tissue step: the typical correction of one control period and more.
    c.bench_function("ik_axial/arm_2mm", |b| {
        b.iter(|| solve(&arm, &Task::Axial { axis: 0, value: black_box(xa + 0.002) }, &qa, &free, &opts).unwrap())
    });
    let mut q = r.home();
    q[joint::BETA_A] = 0.7;
    let x = r.forward(&q).unwrap().translation[0];
    for (name, drive) in [("arm", AxialDrive::Arm), ("endoscope", AxialDrive::Endoscope), ("both", AxialDrive::Both)] {
        c.bench_function(&format!("ik_axial/endoscope_with_arm_{name}_2mm"), |b| {
            b.iter(|| r.solve_axial(&q, black_box(x + 0.002), drive, None, &opts).unwrap())
        });
    }
    let target = r.forward(&[0.01, 0.3, 0.5, 0.1, 0.6, 0.1, 0.02]).unwrap();
    let start = [0.012, 0.4, 0.6, 0.2, 0.7, 0.2, 0.022];
    let all = JointMask::all(7);
    c.bench_function("ik_pose/endoscope_with_arm", |b| {
        b.iter(|| solve(&r, &Task::Pose(black_box(target)), &start, &all, &opts).unwrap())
    });
}

criterion_group!(benches, forward, inverse);
criterion_main!(benches);
