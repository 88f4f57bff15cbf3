//! The whole classical frame at real size: `cargo bench --bench stabilizer`.
//! Target: >= 200 frames/s (<= 5 ms per frame) at 832 x 512, w = 64, h = 3.

use criterion::{Criterion, criterion_group, criterion_main};
use oct_core::synth::nurd::{NurdGenerator, VideoMode};
use oct_core::synth::{NurdParams, OctScene};
use oct_denurd::Stabilizer;
use std::hint::black_box;

fn stabilizer(c: &mut Criterion) {
    let scene = OctScene::builder(832, 512).seed(1).build().unwrap();
    let frames: Vec<_> = NurdGenerator::new(&scene, VideoMode::Noise, 16, NurdParams::default(), 2)
        .unwrap()
        .map(|f| f.unwrap().raw)
        .collect();
    let mut stab = Stabilizer::builder().build().unwrap();
    stab.push(frames[0].view()).unwrap();
    let mut k = 1;
    c.bench_function("stabilizer/push_832x512", |b| {
        b.iter(|| {
            let out = stab.push(black_box(frames[k].view())).unwrap();
            k = k % (frames.len() - 1) + 1;
            out
        })
    });
}

criterion_group!(benches, stabilizer);
criterion_main!(benches);
