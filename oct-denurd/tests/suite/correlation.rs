//! The fast kernel against the direct formula, and the meaning of the matrix.

use ndarray::Array2;
use oct_core::FrameView;
use oct_core::synth::{OctScene, Rng};
use oct_core::{WarpVector, warp};
use oct_denurd::{CorrelationParams, Correlator, Error, FastCorrelator, ReferenceCorrelator};
use proptest::prelude::*;

fn random_frame(n: usize, depth: usize, seed: u64, offset: f32) -> Array2<f32> {
    let mut r = Rng::new(seed);
    Array2::from_shape_fn((n, depth), |_| offset + r.uniform() as f32)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]
    #[test]
    fn fast_agrees_with_reference(
        n in 3usize..300, depth in 1usize..40, w in 1usize..80, h in 1usize..8,
        seed in any::<u64>(), offset in prop::sample::select(vec![0.0f32, 100.0, -3.0]),
    ) {
        let w = w.min(n - 1).max(1);
        let h = h.min(n);
        let params = CorrelationParams { window: w, patch: h, normalize_rows: false };
        let a = random_frame(n, depth, seed, offset);
        let mut b = random_frame(n, depth, seed ^ 1, offset);
        // Make some patches flat and some rows correlated.
        if n > 4 { b.row_mut(2).fill(offset); b.row_mut(3).assign(&a.row(1)); }
        let r = ReferenceCorrelator::new(params).unwrap().correlate(FrameView::new(a.view()).unwrap(), FrameView::new(b.view()).unwrap()).unwrap();
        let f = FastCorrelator::new(params).unwrap().correlate(FrameView::new(a.view()).unwrap(), FrameView::new(b.view()).unwrap()).unwrap();
        prop_assert_eq!(r.values().dim(), f.values().dim());
        let err = oct_test_support::max_abs_diff(r.values().iter(), f.values().iter());
        prop_assert!(err < 1e-4, "max error {err} for n {n} depth {depth} w {w} h {h}");
    }
}

#[test]
fn flat_patches_give_zero_not_nan() {
    let a = Array2::from_elem((10, 8), 0.5f32);
    let b = random_frame(10, 8, 1, 0.0);
    let params = CorrelationParams { window: 5, patch: 3, normalize_rows: false };
    let fast = FastCorrelator::new(params)
        .unwrap()
        .correlate(FrameView::new(a.view()).unwrap(), FrameView::new(b.view()).unwrap())
        .unwrap();
    let reference = ReferenceCorrelator::new(params)
        .unwrap()
        .correlate(FrameView::new(a.view()).unwrap(), FrameView::new(b.view()).unwrap())
        .unwrap();
    assert!(fast.values().iter().chain(reference.values().iter()).all(|&v| v == 0.0));
}

#[test]
fn the_peak_column_is_w_half_plus_the_shift() {
    // raw_k[i] = raw_{k-1}[i + s]: the best column of every row is w/2 + s.
    let prev = OctScene::builder(256, 128).seed(4).build().unwrap().render().unwrap().image;
    for s in [-7i32, 0, 5] {
        let newest = warp::apply(prev.view(), &WarpVector::constant(256, s as f32).unwrap()).unwrap();
        let m = FastCorrelator::new(CorrelationParams { window: 32, patch: 3, normalize_rows: false })
            .unwrap()
            .correlate(FrameView::new(newest.view()).unwrap(), FrameView::new(prev.view()).unwrap())
            .unwrap();
        let hits = m
            .values()
            .outer_iter()
            .filter(|row| {
                let best = row.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap().0;
                m.shift_of_column(best as f32) == s as f32
            })
            .count();
        assert!(hits > 240, "shift {s}: {hits}/256 rows peak at the right column");
    }
}

#[test]
fn bad_inputs_are_refused() {
    let a = Array2::<f32>::zeros((16, 8));
    let mut c = FastCorrelator::new(CorrelationParams { window: 16, patch: 3, normalize_rows: false }).unwrap();
    assert!(matches!(
        c.correlate(FrameView::new(a.view()).unwrap(), FrameView::new(a.view()).unwrap()),
        Err(Error::InvalidParameter { name: "window", .. })
    ));
    // A patch of 0 is refused where the correlator is made, whatever the frames.
    assert!(matches!(
        FastCorrelator::new(CorrelationParams { window: 8, patch: 0, normalize_rows: false }),
        Err(Error::InvalidParameter { name: "patch", .. })
    ));
    assert!(matches!(
        ReferenceCorrelator::new(CorrelationParams { window: 0, patch: 3, normalize_rows: false }),
        Err(Error::InvalidParameter { name: "window", .. })
    ));
    // A patch taller than the frame is refused per call.
    let mut c = FastCorrelator::new(CorrelationParams { window: 8, patch: 17, normalize_rows: false }).unwrap();
    assert!(matches!(
        c.correlate(FrameView::new(a.view()).unwrap(), FrameView::new(a.view()).unwrap()),
        Err(Error::InvalidParameter { name: "patch", .. })
    ));
    let mut c = FastCorrelator::default();
    let b = Array2::<f32>::zeros((16, 9));
    assert!(matches!(
        c.correlate(FrameView::new(a.view()).unwrap(), FrameView::new(b.view()).unwrap()),
        Err(Error::ShapeMismatch { .. })
    ));
}

#[test]
fn the_picture_draws_the_path_where_the_peak_is() {
    let prev = OctScene::builder(128, 96).seed(5).build().unwrap().render().unwrap().image;
    let newest = warp::apply(prev.view(), &WarpVector::constant(128, 4.0).unwrap()).unwrap();
    let m = FastCorrelator::new(CorrelationParams { window: 32, patch: 3, normalize_rows: false })
        .unwrap()
        .correlate(FrameView::new(newest.view()).unwrap(), FrameView::new(prev.view()).unwrap())
        .unwrap();
    let path = WarpVector::constant(128, 4.0).unwrap();
    let pic = m.picture(&path, 3).unwrap();
    assert_eq!(pic.dim(), (128, 96, 3));
    // The red path sits at column (16 + 4) * 3, where the coefficients are highest (white
    // in the matrix, so any red there is the path's).
    for i in [0, 60, 127] {
        assert_eq!([pic[[i, 60, 0]], pic[[i, 60, 1]], pic[[i, 60, 2]]], [255, 0, 0], "row {i}");
        let g = pic[[i, 10, 0]];
        assert_eq!((pic[[i, 10, 1]], pic[[i, 10, 2]]), (g, g), "grey away from the path");
    }
    let short = WarpVector::constant(100, 0.0).unwrap();
    assert!(matches!(m.picture(&short, 1), Err(Error::ShapeMismatch { .. })));
}
