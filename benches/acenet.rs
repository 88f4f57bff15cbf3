//! Speed of ACE-Net inference and of the classical baselines.
//!
//! `cargo bench --bench acenet` — target: the small ACE-Net >= 60 frames/s (<= 16.7 ms per
//! frame) at 256 A-lines x 256 depth on 2 CPU cores, coordinates returned without mask
//! post-processing. Also 832 x 512 frames (resampled to the network's 256 x 256) and a
//! batch of 4.

use burn::prelude::Device;
use criterion::{Criterion, criterion_group, criterion_main};
use oct_acenet::data::Task;
use oct_acenet::{AceNetEncoder, IvusPathSearchEncoder, PathSearchEncoder, PathSearchParams, SurfaceEncoder};
use oct_core::FrameView;
use std::hint::black_box;

fn acenet(c: &mut Criterion) {
    let _ = Device::flex();
    for task in [Task::Oct, Task::Ivus] {
        let mut net = AceNetEncoder::shipped(task).unwrap();
        let frames = task.generate_many(256, 256, 5, 4).unwrap();
        let name = task.name();
        c.bench_function(&format!("acenet_{name}/256x256"), |b| {
            b.iter(|| net.encode(black_box(FrameView::new(frames[0].image.view()).unwrap())).unwrap())
        });
        let views: Vec<_> = frames.iter().map(|f| FrameView::try_from(&f.image).unwrap()).collect();
        c.bench_function(&format!("acenet_{name}/256x256_batch4_per_call"), |b| {
            b.iter(|| net.encode_batch(black_box(&views)).unwrap())
        });
        let big = task.generate(832, 512, 6).unwrap();
        c.bench_function(&format!("acenet_{name}/832x512"), |b| {
            b.iter(|| net.encode(black_box(FrameView::new(big.image.view()).unwrap())).unwrap())
        });
    }
    let oct = Task::Oct.generate(256, 256, 7).unwrap();
    let mut ps = PathSearchEncoder::new(PathSearchParams::default()).unwrap();
    c.bench_function("classical_oct/256x256", |b| {
        b.iter(|| ps.encode(black_box(FrameView::new(oct.image.view()).unwrap())).unwrap())
    });
    let ivus = Task::Ivus.generate(256, 256, 7).unwrap();
    let mut iv = IvusPathSearchEncoder::default();
    c.bench_function("classical_ivus/256x256", |b| {
        b.iter(|| iv.encode(black_box(FrameView::new(ivus.image.view()).unwrap())).unwrap())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = acenet
}
criterion_main!(benches);
