//! The whole frame at real size: `cargo bench --bench stabilizer`.
//! Targets at 832 x 512, w = 64, h = 3: classical >= 200 frames/s (<= 5 ms per frame);
//! learned (correlation + both CNN branches + fusion + warp) >= 30 frames/s (<= 33 ms).

use criterion::{Criterion, criterion_group, criterion_main};
use oct_core::synth::nurd::{NurdGenerator, VideoMode};
use oct_core::synth::{NurdParams, OctScene};
use oct_denurd::Stabilizer;
use oct_denurd::cnn::{CnnRotationEstimator, CnnWarpEstimator};
use std::hint::black_box;

/// Times `push` of one 832 x 512 stream frame. The stabiliser (`make`, which may load the
/// shipped networks) and the stream are built on the benchmark's first run, so a name
/// filter (`--exact stabilizer/push_832x512`) skips the set-up of the others.
fn bench_stream(c: &mut Criterion, name: &str, make: impl Fn() -> Stabilizer) {
    let mut state: Option<(Stabilizer, Vec<ndarray::Array2<f32>>, usize)> = None;
    c.bench_function(name, |b| {
        let (stab, frames, k) = state.get_or_insert_with(|| {
            let scene = OctScene::builder(832, 512).seed(1).build().unwrap();
            let frames: Vec<_> = NurdGenerator::new(&scene, VideoMode::Noise, 16, NurdParams::default(), 2)
                .unwrap()
                .map(|f| f.unwrap().raw)
                .collect();
            let mut stab = make();
            stab.push(frames[0].view()).unwrap();
            (stab, frames, 1)
        });
        b.iter(|| {
            let out = stab.push(black_box(frames[*k].view())).unwrap();
            *k = *k % (frames.len() - 1) + 1;
            out
        })
    });
}

fn stabilizer(c: &mut Criterion) {
    bench_stream(c, "stabilizer/push_832x512", || Stabilizer::builder().build().unwrap());
    let learned = |parallel: bool| {
        move || {
            Stabilizer::builder()
                .warp_estimator(Box::new(CnnWarpEstimator::shipped().unwrap()))
                .rotation_estimator(Box::new(CnnRotationEstimator::shipped().unwrap()))
                .parallel(parallel)
                .build()
                .unwrap()
        }
    };
    bench_stream(c, "stabilizer/push_832x512_cnn", learned(true));
    bench_stream(c, "stabilizer/push_832x512_cnn_sequential", learned(false));
}

criterion_group!(benches, stabilizer);
criterion_main!(benches);
