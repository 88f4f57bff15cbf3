//! Speed of the oct-core kernels at real sizes (832 A-lines x 512 depth samples).
//!
//! `cargo bench --bench core` — targets: scan conversion to 1024 x 1024 <= 2 ms, warp of a
//! frame <= 0.3 ms, synthetic scene <= 50 ms, catheter simulator frame <= 33 ms (30 frames/s
//! with the NPY write, which the `oct-synth --kind catheter` example times).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use ndarray::Array2;
use oct_core::synth::{IvusParams, IvusScene, NurdParams, OctScene, Rng, nurd::random_warp};
use oct_core::{ScanConverter, ScanGeometry, warp};
use std::hint::black_box;

fn frame() -> Array2<f32> {
    OctScene::builder(832, 512).seed(1).build().unwrap().render().unwrap().image
}

fn scan_conversion(c: &mut Criterion) {
    let img = frame();
    let conv = ScanConverter::new(ScanGeometry::builder(832, 512).output_size(1024).build().unwrap());
    let mut out = Array2::zeros((1024, 1024));
    c.bench_function("scan_convert/832x512->1024x1024", |b| {
        b.iter(|| conv.convert_into(black_box(img.view()), out.view_mut()).unwrap())
    });
    c.bench_function("scan_convert/build_table_1024", |b| {
        b.iter(|| ScanConverter::new(ScanGeometry::builder(832, 512).output_size(1024).build().unwrap()))
    });
}

fn warping(c: &mut Criterion) {
    let img = frame();
    let p = random_warp(832, &NurdParams::default(), &mut Rng::new(2)).unwrap();
    let mut out = Array2::zeros((832, 512));
    c.bench_function("warp/apply_832x512", |b| {
        b.iter(|| warp::warp_into(black_box(img.view()), &p, out.view_mut()).unwrap())
    });
    c.bench_function("warp/inverse_832", |b| b.iter(|| black_box(&p).inverse()));
    c.bench_function("warp/correct_832x512", |b| b.iter(|| warp::correct(black_box(img.view()), &p).unwrap()));
}

fn scenes(c: &mut Criterion) {
    let mut g = c.benchmark_group("synth");
    g.sample_size(20);
    for (n, d) in [(512usize, 512usize), (832, 512)] {
        g.bench_with_input(BenchmarkId::new("oct_scene_build_render", format!("{n}x{d}")), &(n, d), |b, &(n, d)| {
            b.iter(|| OctScene::builder(n, d).seed(3).build().unwrap().render().unwrap())
        });
        g.bench_with_input(BenchmarkId::new("ivus_scene_render", format!("{n}x{d}")), &(n, d), |b, &(n, d)| {
            b.iter(|| IvusScene::new(n, d, 3, IvusParams::default()).unwrap().render().unwrap())
        });
    }
    g.finish();
}

fn catheter(c: &mut Criterion) {
    use oct_core::synth::catheter::{CatheterParams, CatheterSim, NurdLevel, Style};
    let mut g = c.benchmark_group("catheter");
    g.sample_size(20);
    for style in [Style::Clinical, Style::Random] {
        let p = CatheterParams::from_style(style, NurdLevel::Mild, 1).unwrap();
        let mut sim = CatheterSim::new(p, 832, 512, 1).unwrap();
        g.bench_function(format!("next_frame_832x512/{}", style.name()), |b| b.iter(|| sim.next_frame().unwrap()));
    }
    g.finish();
}

criterion_group!(benches, scan_conversion, warping, scenes, catheter);
criterion_main!(benches);
