//! Warping: identities, inverse, rotations, dead-reckoning composition.

use ndarray::Array2;
use oct_core::synth::{NurdParams, Rng, WarpShape, nurd::random_warp};
use oct_core::{Error, WarpVector, warp};
use proptest::prelude::*;

/// An image that is smooth along the A-line axis (low angular harmonics), varied in depth.
fn smooth_image(n: usize, depth: usize, seed: u64) -> Array2<f32> {
    let mut rng = Rng::new(seed);
    let terms: Vec<(f64, f64, f64)> =
        (1..=3).map(|k| (k as f64, rng.range(0.2, 1.0), rng.range(0.0, std::f64::consts::TAU))).collect();
    Array2::from_shape_fn((n, depth), |(i, d)| {
        let t = std::f64::consts::TAU * i as f64 / n as f64;
        let v: f64 = terms.iter().map(|&(k, a, p)| a * (k * t + p + 0.05 * d as f64).sin()).sum();
        v as f32
    })
}

fn smooth_warp(n: usize, max: f32, seed: u64) -> WarpVector {
    let p =
        NurdParams { max_shift: max, shape: WarpShape::Knots { min: 3, max: 6, sigma: 5.0 }, ..NurdParams::default() };
    random_warp(n, &p, &mut Rng::new(seed)).unwrap()
}

/// Bound on the loss of two or three linear interpolations of `smooth_image` (3 harmonics of
/// amplitude <= 1): each costs at most h^2 max|f''| / 8 with |f''| <= 3 (2 pi 3 / n)^2 per
/// A-line pixel; the warp's own interpolation adds a comparable term. Plus f32 round-off.
fn interp_tol(n: usize) -> f32 {
    let f2 = 3.0 * (std::f32::consts::TAU * 3.0 / n as f32).powi(2);
    4.0 * f2 / 8.0 + 0.005
}

fn max_abs_diff(a: &Array2<f32>, b: &Array2<f32>) -> f32 {
    assert_eq!(a.dim(), b.dim());
    oct_test_support::max_abs_diff(a.iter(), b.iter()) as f32
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn zero_warp_is_identity(n in 2usize..200, depth in 1usize..40, seed in any::<u64>()) {
        let img = smooth_image(n, depth, seed);
        let out = warp::apply(img.view(), &WarpVector::zeros(n).unwrap()).unwrap();
        prop_assert_eq!(out, img);
    }

    #[test]
    fn correcting_a_warped_frame_restores_it(n in 64usize..600, seed in any::<u64>(), max in 0.5f32..25.0) {
        let img = smooth_image(n, 8, seed);
        let p = smooth_warp(n, max, seed ^ 1);
        let raw = warp::apply(img.view(), &p).unwrap();
        let back = warp::correct(raw.view(), &p).unwrap();
            prop_assert!(max_abs_diff(&back, &img) < interp_tol(n), "error {}", max_abs_diff(&back, &img));
    }

    #[test]
    fn integer_rotations_compose_exactly(n in 2usize..300, a in -1000i32..1000, b in -1000i32..1000, seed in any::<u64>()) {
        let img = smooth_image(n, 5, seed);
        let ab = warp::rotate(warp::rotate(img.view(), a as f32).unwrap().view(), b as f32).unwrap();
        let direct = warp::rotate(img.view(), (a + b) as f32).unwrap();
        prop_assert_eq!(ab, direct);
    }

    #[test]
    fn fractional_rotations_compose(n in 64usize..400, a in -50.0f32..50.0, b in -50.0f32..50.0, seed in any::<u64>()) {
        let img = smooth_image(n, 5, seed);
        let ab = warp::rotate(warp::rotate(img.view(), a).unwrap().view(), b).unwrap();
        let direct = warp::rotate(img.view(), a + b).unwrap();
        prop_assert!(max_abs_diff(&ab, &direct) < interp_tol(n));
    }

    #[test]
    fn dead_reckoning_matches_sequential_warps(n in 64usize..500, seed in any::<u64>()) {
        // raw_k = apply(raw_{k-1}, rel) and raw_{k-1} = apply(true, prev)
        // must equal apply(true, prev.compose(rel))  (eq. 2.1 - 2.2).
        let img = smooth_image(n, 6, seed);
        let prev = smooth_warp(n, 15.0, seed ^ 2);
        let rel = smooth_warp(n, 15.0, seed ^ 3);
        let seq = warp::apply(warp::apply(img.view(), &prev).unwrap().view(), &rel).unwrap();
        let once = warp::apply(img.view(), &prev.compose(&rel).unwrap()).unwrap();
        prop_assert!(max_abs_diff(&seq, &once) < interp_tol(n), "error {} vs bound {}", max_abs_diff(&seq, &once), interp_tol(n));
    }

    #[test]
    fn inverse_composes_to_identity(n in 32usize..500, seed in any::<u64>(), max in 0.0f32..25.0) {
        let p = smooth_warp(n, max, seed);
        let id = p.compose(&p.inverse()).unwrap();
        prop_assert!(id.as_slice().iter().all(|v| v.abs() < 0.05), "max {:?}", id.as_slice().iter().map(|v| v.abs()).fold(0.0f32, f32::max));
    }
}

#[test]
fn constant_warp_inverse_is_negation_and_rotation_by_n_is_identity() {
    let p = WarpVector::constant(10, 3.25).unwrap();
    assert!(p.inverse().as_slice().iter().all(|&v| (v + 3.25).abs() < 1e-6));
    let img = smooth_image(10, 3, 1);
    assert_eq!(warp::rotate(img.view(), 10.0).unwrap(), img);
}

#[test]
fn warp_sign_follows_the_convention() {
    // raw[i] = true[(i + P[i]) mod n]: a positive P makes A-line i show a later A-line.
    let img = Array2::from_shape_fn((6, 1), |(i, _)| i as f32);
    let raw = warp::apply(img.view(), &WarpVector::new(vec![0.5, 1.0, 0.0, 0.0, 0.0, 1.0]).unwrap()).unwrap();
    assert_eq!(raw.column(0).to_vec(), vec![0.5, 2.0, 2.0, 3.0, 4.0, 0.0]);
}

#[test]
fn bad_warps_are_refused() {
    assert!(matches!(WarpVector::new(vec![]), Err(Error::Empty { .. })));
    assert!(matches!(WarpVector::new(vec![0.0, f32::NAN]), Err(Error::NonFinite { index, .. }) if index == vec![1]));
    let img = Array2::<f32>::zeros((8, 4));
    assert!(matches!(warp::apply(img.view(), &WarpVector::zeros(7).unwrap()), Err(Error::ShapeMismatch { .. })));
    assert!(warp::rotate(img.view(), f32::INFINITY).is_err());
    let a = WarpVector::zeros(4).unwrap();
    assert!(a.compose(&WarpVector::zeros(5).unwrap()).is_err());
}

#[test]
fn folded_warp_still_inverts_to_a_full_vector() {
    // Slope below -1 (not physical) must not leave holes or NaNs.
    let p = WarpVector::new((0..32).map(|i| if i % 8 < 4 { 3.0 } else { -3.0 }).collect()).unwrap();
    let q = p.inverse();
    assert!(q.as_slice().iter().all(|v| v.is_finite()));
}
