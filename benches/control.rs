//! Speed of one closed-loop control step.
//!
//! `cargo bench --bench control` — target: a closed-loop step without the segmentation
//! network <= 1 ms (tactile state from surfaces, filter, controller, kinematics and
//! contact physics; B-scan rendering and segmentation measured separately).

use criterion::{Criterion, criterion_group, criterion_main};
use oct_acenet::{PathSearchEncoder, PathSearchParams, SurfaceEncoder};
use oct_control::controller::{AdaptiveContact, AdaptiveParams, SafetyLimits, TrackingParams};
use oct_control::sim::{Motion, PhantomParams, SimParams, Simulator};
use oct_control::tactile::{TactileFilter, TactileParams, TactileState};
use oct_core::FrameView;
use oct_core::synth::{OctParams, OctScene};
use oct_robot_kinematics::contact::SOFT_PHANTOM_MODULUS;
use std::hint::black_box;

fn config(frames: usize) -> SimParams {
    let motion = Motion::Trapezoid { range: 0.012, speed: 0.0036, dwell: 0.0 };
    SimParams::thesis(PhantomParams::with_modulus(SOFT_PHANTOM_MODULUS, motion), frames, 1)
}

fn step(c: &mut Criterion) {
    // Without segmentation: the simulator reads the true surfaces (no rendering).
    let mut sim = Simulator::new(config(oct_control::sim::MAX_FRAMES)).unwrap();
    let mut ctrl = AdaptiveContact::new(AdaptiveParams::arm(), SafetyLimits::arm()).unwrap();
    c.bench_function("closed_loop_step/no_segmentation", |b| b.iter(|| sim.step(&mut ctrl, None).unwrap()));
    // The same with the default (tracking) law: Kalman filter, stiffness, feed-forward.
    let mut sim = Simulator::new(config(oct_control::sim::MAX_FRAMES)).unwrap();
    let mut tracking = AdaptiveContact::default();
    c.bench_function("closed_loop_step/no_segmentation/tracking", |b| {
        b.iter(|| sim.step(&mut tracking, None).unwrap())
    });
    // The model-predictive variant (a 6-period horizon).
    let mut sim = Simulator::new(config(oct_control::sim::MAX_FRAMES)).unwrap();
    let p = TrackingParams { horizon: 6, ..TrackingParams::default() };
    let mut mpc = AdaptiveContact::tracking(p, SafetyLimits::arm()).unwrap();
    c.bench_function("closed_loop_step/no_segmentation/tracking_mpc6", |b| {
        b.iter(|| sim.step(&mut mpc, None).unwrap())
    });

    // Perception and control alone, on a fixed surface set.
    let scene = OctScene::builder(256, 256)
        .params(OctParams { guide_wire: false, ..OctParams::default() })
        .seed(2)
        .build()
        .unwrap()
        .render()
        .unwrap();
    let mut enc = PathSearchEncoder::new(PathSearchParams::default()).unwrap();
    let surfaces = enc.encode(FrameView::new(scene.image.view()).unwrap()).unwrap();
    let p = TactileParams::stras(scene_pixel());
    let mut filter = TactileFilter::new(0.3, 0.15, &p).unwrap();
    c.bench_function("tactile_state+filter/256_alines", |b| {
        b.iter(|| filter.update(&TactileState::from_surfaces(black_box(&surfaces), &p).unwrap()))
    });

    // With rendering and the classical segmentation (what the simulator does per frame).
    let mut sim = Simulator::new(config(oct_control::sim::MAX_FRAMES)).unwrap();
    let mut enc = sim.classical_encoder().unwrap();
    c.bench_function("closed_loop_step/render+classical_256x256", |b| {
        b.iter(|| sim.step(&mut ctrl, Some(&mut enc)).unwrap())
    });
    let frame = scene.image.clone();
    c.bench_function("path_search_encoder/256x256", |b| {
        b.iter(|| enc.encode(black_box(FrameView::new(frame.view()).unwrap())).unwrap())
    });
}

fn scene_pixel() -> f64 {
    22.5e-6
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = step
}
criterion_main!(benches);
