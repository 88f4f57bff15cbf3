//! The live loop end to end: closed loop through the simulated catheter, the safe
//! commands on late, failed and low-quality frames, the drop policy, robot failures, the
//! recording and its replay.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use ndarray::Array2;
use oct_acenet::{Scored, SurfaceEncoder};
use oct_control::sim::{Motion, PhantomParams, SimParams};
use oct_control::spec::ControllerSpec;
use oct_control::{Command, ContactController, ControlMode, RobotState, TactileParams};
use oct_core::{FrameView, SurfaceSet};
use oct_pipeline::{FrameSource, Outcome, Pipeline, PipelineParams, PushSource, Recorder, Replay, Robot, sim};

/// The thesis' Table 4.2 condition (3.6 mm/s over 12 mm, 26.25 kPa) at 32 Hz.
fn table_4_2(frames: usize, seed: u64) -> SimParams {
    let motion = Motion::Trapezoid { range: 12e-3, speed: 3.6e-3, dwell: 0.0 };
    let mut p = SimParams::thesis(PhantomParams::with_modulus(26.25e3, motion), frames, seed);
    p.frame_rate = 32.0;
    p.latency = 1.0 / 32.0;
    p
}

fn controller(p: &SimParams) -> Box<dyn ContactController> {
    let spec: ControllerSpec = "tracking".parse().unwrap();
    spec.build(p.drive, 1.0 / p.frame_rate, &[]).unwrap()
}

#[test]
fn closed_loop_through_stabiliser_and_encoder_keeps_the_tissue_in_view() {
    // Held-out seed for the pipeline (the controller was tuned on seed 101's cells).
    let p = table_4_2(480, 7);
    let (camera, robot) = sim::rig(sim::SimRigParams::new(p.clone())).unwrap();
    let encoder = camera.classical_encoder().unwrap();
    let tactile = camera.tactile_params();
    let summary = Pipeline::builder(Box::new(camera), Box::new(encoder), tactile, controller(&p), Box::new(robot))
        .stabilizer(oct_denurd::Stabilizer::builder().build().unwrap())
        .build()
        .unwrap()
        .run()
        .unwrap();
    let m = summary.control_metrics.expect("the simulator knows the truth");
    eprintln!("{summary}");
    assert_eq!(summary.frames_in, 480);
    assert_eq!(summary.dropped, 0, "the lock-step simulator never falls behind");
    // The target of the live loop: visible >= 0.95 at <= 50 mN.
    assert!(m.visible_rate >= 0.95, "visible {}", m.visible_rate);
    assert!(m.force_mean_mn <= 50.0, "force {} mN", m.force_mean_mn);
}
