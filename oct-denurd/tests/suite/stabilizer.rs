//! Estimators recover known warps and rotations; fusion suppresses drift; the stabiliser
//! corrects synthetic NURD and refuses bad input.

use ndarray::Array2;
use oct_core::FrameView;
use oct_core::metrics::warp_mse;
use oct_core::synth::nurd::{NoiseParams, NurdGenerator, VideoMode, random_warp};
use oct_core::synth::{NurdParams, OctScene, Rng, WarpShape};
use oct_core::{WarpVector, warp};
use oct_denurd::{
    CorrelationMatrix, CorrelationParams, Correlator, Error, FastCorrelator, FusionParams, GraphSearch,
    GraphSearchParams, PiFusion, Reference, RotationEstimator, RotationInput, SheathRotation, Stabilizer,
    WarpEstimator,
};

fn scene(n: usize, d: usize, seed: u64) -> OctScene {
    OctScene::builder(n, d).seed(seed).build().unwrap()
}

fn quiet() -> NurdParams {
    NurdParams { noise: NoiseParams { gaussian_std: 0.0, salt_pepper: 0.0, shot: 0.0 }, ..NurdParams::default() }
}

fn correlate(newest: &Array2<f32>, prev: &Array2<f32>, w: usize) -> CorrelationMatrix {
    FastCorrelator::new(CorrelationParams { window: w, patch: 3, normalize_rows: true })
        .unwrap()
        .correlate(FrameView::new(newest.view()).unwrap(), FrameView::new(prev.view()).unwrap())
        .unwrap()
}

#[test]
fn graph_search_recovers_a_known_relative_warp() {
    let prev = scene(256, 128, 3).render().unwrap().image;
    let params = NurdParams { max_shift: 10.0, shape: WarpShape::Knots { min: 4, max: 8, sigma: 4.0 }, ..quiet() };
    let mut rng = Rng::new(5);
    for _ in 0..3 {
        let p = random_warp(256, &params, &mut rng).unwrap();
        let newest = warp::apply(prev.view(), &p).unwrap();
        let est = GraphSearch::default().estimate(&correlate(&newest, &prev, 32)).unwrap();
        let mse = warp_mse(&est.warp, &p).unwrap();
        assert!(mse < 0.3, "mse {mse}");
        assert!(est.quality > 0.8, "quality {}", est.quality);
    }
}

#[test]
fn graph_search_closes_the_path_across_the_seam_and_checks_input() {
    let prev = scene(200, 96, 4).render().unwrap().image;
    let p = WarpVector::constant(200, -6.0).unwrap();
    let newest = warp::apply(prev.view(), &p).unwrap();
    let est = GraphSearch::default().estimate(&correlate(&newest, &prev, 24)).unwrap();
    let v = est.warp.as_slice();
    // Both ends of the circle, where an open path search would go astray.
    for i in [0usize, 1, 2, 197, 198, 199] {
        assert!((v[i] + 6.0).abs() < 0.3, "A-line {i}: {}", v[i]);
    }
    let close = v.iter().filter(|x| (*x + 6.0).abs() < 0.3).count();
    assert!(close >= 190, "{close}/200 A-lines within 0.3 px");
    assert!(v.iter().all(|x| (x + 6.0).abs() < 1.0));
    let m = correlate(&newest, &prev, 24);
    assert!(matches!(
        GraphSearch::new(GraphSearchParams { max_step: 0, ..Default::default() }),
        Err(Error::InvalidParameter { name: "max_step", .. })
    ));
    // A step as wide as the window is refused per matrix.
    let mut wide = GraphSearch::new(GraphSearchParams { max_step: 24, ..Default::default() }).unwrap();
    assert!(matches!(wide.estimate(&m), Err(Error::InvalidParameter { name: "max_step", .. })));
    let (params, mut bad) = (m.params(), m.into_values());
    bad[[3, 3]] = 1.5;
    assert!(matches!(CorrelationMatrix::new(bad, params), Err(Error::Core(oct_core::Error::OutOfRange { .. }))));
}

#[test]
fn sheath_rotation_recovers_rotations_in_static_and_evolving_scenes() {
    let sc = scene(416, 256, 6);
    let frames: Vec<_> =
        NurdGenerator::new(&sc, VideoMode::Pullback, 12, quiet(), 3).unwrap().map(Result::unwrap).collect();
    let reference = &frames[0].clean;
    let mut est = SheathRotation::default();
    for (k, r) in [(0usize, 7.3f32), (0, -15.6), (11, 4.4), (11, -20.2)] {
        let newest = warp::rotate(frames[k].clean.view(), r).unwrap();
        let e = est
            .estimate(&RotationInput {
                newest: FrameView::new(newest.view()).unwrap(),
                previous_corrected: None,
                reference: FrameView::new(reference.view()).unwrap(),
            })
            .unwrap();
        assert!((e.rotation - r).abs() < 0.3, "frame {k}: estimated {} for {r}", e.rotation);
        assert!(e.confidence > 0.5, "confidence {}", e.confidence);
    }
    // The tissue replaced by a different scene's (as far into a pullback as one likes): only
    // the sheath still matches, and the band search must find it.
    let sheath_end = (sc.params().sheath_outer_m / sc.pixel_size_m()) as usize + 4;
    let other = scene(416, 256, 77).render().unwrap().image;
    let mut mixed = reference.clone();
    mixed.slice_mut(ndarray::s![.., sheath_end..]).assign(&other.slice(ndarray::s![.., sheath_end..]));
    let newest = warp::rotate(mixed.view(), -9.7).unwrap();
    let e = est
        .estimate(&RotationInput {
            newest: FrameView::new(newest.view()).unwrap(),
            previous_corrected: None,
            reference: FrameView::new(reference.view()).unwrap(),
        })
        .unwrap();
    assert!((e.rotation + 9.7).abs() < 0.3, "estimated {}", e.rotation);
    assert!(e.band.0 < sheath_end, "band {:?} should cover the sheath (ends at {sheath_end})", e.band);
    // An empty band is refused where the estimator is made; one below the frame's depth
    // (256 here) per call.
    assert!(matches!(SheathRotation::with_band(300, 200), Err(Error::InvalidParameter { name: "band", .. })));
    let mut fixed = SheathRotation::with_band(200, 300).unwrap();
    let r = fixed.estimate(&RotationInput {
        newest: FrameView::new(reference.view()).unwrap(),
        previous_corrected: None,
        reference: FrameView::new(reference.view()).unwrap(),
    });
    assert!(matches!(r, Err(Error::InvalidParameter { name: "band", .. })));
}

#[test]
fn fusion_suppresses_the_drift_that_dead_reckoning_accumulates() {
    // No motion, but every relative estimate is biased by +0.05 px.
    let n = 64;
    let rel = WarpVector::constant(n, 0.05).unwrap();
    let mut dr = PiFusion::new(FusionParams {
        kp: 1.0,
        ki: 0.0,
        adapt: None,
        gate: None,
        warp_error: None,
        ..FusionParams::default()
    })
    .unwrap();
    let mut fu = PiFusion::new(FusionParams::default()).unwrap();
    dr.start(n, 0.0).unwrap();
    fu.start(n, 0.0).unwrap();
    let (mut a, mut b) = (WarpVector::zeros(n).unwrap(), WarpVector::zeros(n).unwrap());
    for _ in 0..500 {
        a = dr.step(&rel, 0.9, 0.0).unwrap();
        b = fu.step(&rel, 0.9, 0.0).unwrap();
    }
    assert!((a.mean() - 25.0).abs() < 1e-2, "dead reckoning drifts 0.05 px/frame: {}", a.mean());
    assert!(b.mean().abs() < 0.5, "fusion stays bounded: {}", b.mean());
    // Low path quality: the output falls back to the rotation.
    let mut q = PiFusion::new(FusionParams::default()).unwrap();
    q.start(n, 0.0).unwrap();
    let out = q.step(&WarpVector::constant(n, 9.0).unwrap(), 0.1, 2.0).unwrap();
    assert!(out.as_slice().iter().all(|v| (v - 2.0).abs() < 1e-3));
    assert!(PiFusion::new(FusionParams { kp: 1.5, ..FusionParams::default() }).is_err());
    assert!(PiFusion::new(FusionParams { ki: f32::NAN, ..FusionParams::default() }).is_err());
}

#[test]
fn stabilizer_corrects_a_noisy_video() {
    let sc = scene(256, 128, 8);
    let mut stab = Stabilizer::builder()
        .correlation(CorrelationParams { window: 48, patch: 3, normalize_rows: true })
        .build()
        .unwrap();
    let (mut before, mut after) = (0.0, 0.0);
    let frames = 40;
    for (k, f) in
        NurdGenerator::new(&sc, VideoMode::Noise, frames, NurdParams { max_shift: 12.0, ..NurdParams::default() }, 9)
            .unwrap()
            .enumerate()
    {
        let f = f.unwrap();
        let out = stab.push(f.raw.view()).unwrap();
        assert_eq!(out.index, k);
        if k == 0 {
            assert!(out.warp.as_slice().iter().all(|&v| v == 0.0), "frame 0 is the reference");
            assert!(out.relative.is_none());
            continue;
        }
        before += warp_mse(&WarpVector::zeros(256).unwrap(), &f.warp).unwrap();
        after += warp_mse(&out.warp, &f.warp).unwrap();
    }
    let (before, after) = (before / (frames - 1) as f64, after / (frames - 1) as f64);
    // Measured 0.093 px^2 (uncorrected 764) on 2026-12-24, inside the README's 0.04 - 0.20
    // for the noise videos; guarded within 2x.
    assert!(after <= 2.0 * 0.093, "warp MSE {after} px^2 (uncorrected {before}); measured 0.093");
}

#[test]
fn reference_stack_is_indexed_by_position() {
    let sc = scene(256, 128, 2);
    let frames: Vec<_> =
        NurdGenerator::new(&sc, VideoMode::Pullback, 4, quiet(), 1).unwrap().map(Result::unwrap).collect();
    let stack: Vec<Array2<f32>> = frames.iter().map(|f| f.clean.clone()).collect();
    let mut stab = Stabilizer::builder().reference(Reference::Stack(stack)).build().unwrap();
    let newest = warp::rotate(frames[2].clean.view(), 5.0).unwrap();
    let out = stab.push_at(newest.view(), 2).unwrap();
    assert!((out.rotation.rotation - 5.0).abs() < 0.3, "{}", out.rotation.rotation);
    assert!(matches!(stab.push_at(newest.view(), 9), Err(Error::InvalidParameter { name: "position", .. })));
    assert!(stab.push(newest.view()).is_err(), "a stack needs positions");
    assert!(Stabilizer::builder().reference(Reference::Stack(vec![])).build().is_err());
}

#[test]
fn stabilizer_refuses_bad_input() {
    let a = Array2::<f32>::from_shape_fn((64, 32), |(i, j)| ((i * 7 + j * 3) % 13) as f32);
    let mut s = Stabilizer::builder()
        .correlation(CorrelationParams { window: 16, patch: 3, normalize_rows: true })
        .build()
        .unwrap();
    s.push(a.view()).unwrap();
    match s.push(Array2::<f32>::zeros((64, 31)).view()) {
        Err(Error::FrameShape { frame, expected, got }) => assert_eq!((frame, expected, got), (1, [64, 32], [64, 31])),
        other => panic!("{other:?}"),
    }
    let mut nan = a.clone();
    nan[[5, 5]] = f32::INFINITY;
    assert!(matches!(
        s.push(nan.view()),
        Err(Error::Core(oct_core::Error::NonFinite { what: "pushed frame", ref index, .. })) if *index == vec![5, 5]
    ));
    // A window as wide as the frame is refused when the first pair is correlated.
    let mut wide = Stabilizer::builder()
        .correlation(CorrelationParams { window: 64, patch: 3, normalize_rows: true })
        .build()
        .unwrap();
    wide.push(a.view()).unwrap();
    assert!(matches!(wide.push(a.view()), Err(Error::InvalidParameter { name: "window", .. })));
    assert!(Stabilizer::builder().fusion(FusionParams { kp: -0.1, ..FusionParams::default() }).build().is_err());
    let mut bad_ref = Array2::<f32>::zeros((4, 4));
    bad_ref[[0, 0]] = f32::NAN;
    assert!(Stabilizer::builder().reference(Reference::Frame(bad_ref)).build().is_err());
}

#[test]
fn sheath_rotation_ignores_bright_alines_and_twin_peaks() {
    // A bright A-line in both frames at different angles must not pair up.
    let sc = scene(416, 256, 11);
    let reference = sc.render().unwrap().image;
    let mut est = SheathRotation::default();
    let mut r_img = reference.clone();
    oct_core::synth::nurd::add_bright_alines(&mut r_img, 6, 0.9, &mut Rng::new(1));
    let mut newest = warp::rotate(reference.view(), 12.5).unwrap();
    oct_core::synth::nurd::add_bright_alines(&mut newest, 6, 0.9, &mut Rng::new(2));
    let e = est
        .estimate(&RotationInput {
            newest: FrameView::new(newest.view()).unwrap(),
            previous_corrected: None,
            reference: FrameView::new(r_img.view()).unwrap(),
        })
        .unwrap();
    assert!((e.rotation - 12.5).abs() < 0.3, "{}", e.rotation);
    // A pattern with 180-degree symmetry: after the first estimate the peak is tracked
    // within max_step, so a rotation of 150 px reached in steps of 10 never flips by 208.
    let sym = Array2::from_shape_fn((416, 64), |(i, d)| {
        (i as f32 * std::f32::consts::TAU * 2.0 / 416.0).cos() * (1.0 + d as f32 * 0.01)
    });
    let mut est = SheathRotation::default();
    for k in 0..=15 {
        let r = 10.0 * k as f32;
        let newest = warp::rotate(sym.view(), r).unwrap();
        let e = est
            .estimate(&RotationInput {
                newest: FrameView::new(newest.view()).unwrap(),
                previous_corrected: None,
                reference: FrameView::new(sym.view()).unwrap(),
            })
            .unwrap();
        let d = (e.rotation - r + 208.0).rem_euclid(416.0) - 208.0;
        assert!(d.abs() < 0.5, "step {k}: {} for {r}", e.rotation);
    }
}
