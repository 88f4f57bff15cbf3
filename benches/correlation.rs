//! Correlation kernels at real sizes: `cargo bench --bench correlation`.
//! Target: `FastCorrelator` <= 1 ms per 832 x 512 frame pair with w = 64, h = 3.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use oct_core::FrameView;
use oct_core::synth::{NurdParams, OctScene, Rng, nurd::random_warp};
use oct_core::warp;
use oct_denurd::{CorrelationParams, Correlator, FastCorrelator, PreparedFrame, ReferenceCorrelator};
use std::hint::black_box;

fn correlation(c: &mut Criterion) {
    let params = CorrelationParams { window: 64, patch: 3, normalize_rows: false };
    let mut g = c.benchmark_group("correlation");
    for depth in [512usize, 1024] {
        let prev = OctScene::builder(832, depth).seed(1).build().unwrap().render().unwrap().image;
        let p = random_warp(832, &NurdParams::default(), &mut Rng::new(2)).unwrap();
        let newest = warp::apply(prev.view(), &p).unwrap();
        let id = format!("832x{depth}");
        // Checked once, as a stabiliser checks each pushed frame once.
        let (fnew, fprev) = (FrameView::new(newest.view()).unwrap(), FrameView::new(prev.view()).unwrap());
        g.bench_with_input(BenchmarkId::new("fast", &id), &(), |b, _| {
            b.iter(|| FastCorrelator::new(params).unwrap().correlate(black_box(fnew), fprev).unwrap())
        });
        // The stabiliser's per-frame cost: prepare the newest frame (the previous one is
        // already prepared) and correlate into a reused matrix.
        let fast = FastCorrelator::new(params).unwrap();
        let mut pn = PreparedFrame::new(fnew).unwrap();
        let pp = PreparedFrame::new(fprev).unwrap();
        let mut m = fast.correlate_prepared(&pn, &pp).unwrap();
        g.bench_with_input(BenchmarkId::new("fast_stream_pair", &id), &(), |b, _| {
            b.iter(|| {
                pn.refill(black_box(fnew)).unwrap();
                fast.correlate_prepared_into(&pn, &pp, &mut m).unwrap()
            })
        });
        if depth == 512 {
            g.sample_size(10);
            g.bench_with_input(BenchmarkId::new("reference", &id), &(), |b, _| {
                b.iter(|| ReferenceCorrelator::new(params).unwrap().correlate(black_box(fnew), fprev).unwrap())
            });
            g.sample_size(100);
        }
    }
    g.finish();
}

criterion_group!(benches, correlation);
criterion_main!(benches);
