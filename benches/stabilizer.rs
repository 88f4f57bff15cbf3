//! The whole frame at real size: `cargo bench --bench stabilizer`.
//! Targets at 832 x 512, w = 64, h = 3: classical >= 200 frames/s (<= 5 ms per frame);
//! learned (correlation + both CNN branches + fusion + warp) >= 30 frames/s (<= 33 ms).

use criterion::{Criterion, criterion_group, criterion_main};
use oct_core::synth::nurd::{NurdGenerator, VideoMode};
use oct_core::synth::{NurdParams, OctScene};
use oct_denurd::Stabilizer;
use oct_denurd::cnn::{CnnRotationEstimator, CnnWarpEstimator};
use std::hint::black_box;

fn bench_stream(c: &mut Criterion, name: &str, mut stab: Stabilizer) {
    let scene = OctScene::builder(832, 512).seed(1).build().unwrap();
    let frames: Vec<_> = NurdGenerator::new(&scene, VideoMode::Noise, 16, NurdParams::default(), 2)
        .unwrap()
        .map(|f| f.unwrap().raw)
        .collect();
    stab.push(frames[0].view()).unwrap();
    let mut k = 1;
    c.bench_function(name, |b| {
        b.iter(|| {
            let out = stab.push(black_box(frames[k].view())).unwrap();
            k = k % (frames.len() - 1) + 1;
            out
        })
    });
}

fn stabilizer(c: &mut Criterion) {
    bench_stream(c, "stabilizer/push_832x512", Stabilizer::builder().build().unwrap());
    let learned = |parallel: bool| {
        Stabilizer::builder()
            .warp_estimator(Box::new(CnnWarpEstimator::shipped().unwrap()))
            .rotation_estimator(Box::new(CnnRotationEstimator::shipped().unwrap()))
            .parallel(parallel)
            .build()
            .unwrap()
    };
    bench_stream(c, "stabilizer/push_832x512_cnn", learned(true));
    bench_stream(c, "stabilizer/push_832x512_cnn_sequential", learned(false));
}

criterion_group!(benches, stabilizer);
criterion_main!(benches);
