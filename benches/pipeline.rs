//! Throughput and latency of the live loop at the real size.
//!
//! `cargo bench --bench pipeline` — target (issue 42): >= 30 frames/s end to end at
//! 832 x 512 on 2 cores with the default stabiliser and classical segmentation. Each
//! iteration runs 30 frames through the whole pipeline (acquisition, stabilisation and
//! segmentation threads, control) as fast as it takes them; criterion reports the time per
//! 30 frames, so a time under 1 s is above 30 frames/s. The p99 latency of a paced run
//! at 30 Hz is `oct-run --source FILE --rate 30 --timings` (docs/pipeline.md).

use criterion::{Criterion, criterion_group, criterion_main};
use ndarray::Array2;
use oct_control::sim::{Motion, PhantomParams, Plant, SimParams};
use oct_control::spec::ControllerSpec;
use oct_pipeline::{DryRun, FrameSource, Pipeline, PipelineParams, RawFrame};

/// Frames from memory, as fast as asked.
struct Frames {
    frames: Vec<Array2<f32>>,
    next: usize,
    total: usize,
}

impl FrameSource for Frames {
    fn next_frame(&mut self) -> oct_pipeline::Result<Option<RawFrame>> {
        if self.next >= self.total {
            return Ok(None);
        }
        let k = self.next;
        self.next += 1;
        let image = self.frames[k % self.frames.len()].clone();
        Ok(Some(RawFrame { index: k as u64, time_s: k as f64 / 30.0, image, truth: None }))
    }
    fn frame_rate(&self) -> Option<f64> {
        None
    }
    fn frame_size(&self) -> Option<(usize, usize)> {
        self.frames.first().map(Array2::dim)
    }
    fn describe(&self) -> String {
        "frames in memory".into()
    }
}

fn pipeline(c: &mut Criterion) {
    let motion = Motion::Trapezoid { range: 0.012, speed: 0.0036, dwell: 0.0 };
    let mut p = SimParams::thesis(PhantomParams::with_modulus(26.25e3, motion), 1, 1);
    p.image = (832, 512);
    let plant = Plant::new(p).unwrap();
    let frames: Vec<Array2<f32>> = (0..8).map(|k| plant.render(1.8e-3 + 2e-5 * k as f64, k).unwrap()).collect();
    let tactile = plant.tactile_params().clone();
    let spec: ControllerSpec = "tracking".parse().unwrap();
    let mut group = c.benchmark_group("pipeline");
    group.sample_size(10);
    group.bench_function("832x512/30_frames/stabiliser+classical", |b| {
        b.iter(|| {
            let source = Frames { frames: frames.clone(), next: 0, total: 30 };
            let summary = Pipeline::builder(
                Box::new(source),
                Box::new(oct_acenet::PathSearchEncoder::new(oct_acenet::PathSearchParams::default()).unwrap()),
                tactile.clone(),
                spec.build(oct_control::sim::Drive::Arm, 1.0 / 30.0, &[]).unwrap(),
                Box::new(DryRun::new(0.68, 0.014)),
            )
            .stabilizer(oct_denurd::Stabilizer::builder().build().unwrap())
            .params(PipelineParams { control_period: Some(1.0 / 30.0), ..Default::default() })
            .build()
            .unwrap()
            .run()
            .unwrap();
            assert_eq!(summary.frames_in, 30);
            summary
        })
    });
    group.finish();
}

criterion_group!(benches, pipeline);
criterion_main!(benches);
