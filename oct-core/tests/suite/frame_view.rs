//! `FrameView`, the checked frame the per-frame traits take: it refuses exactly what
//! `PolarFrame` refuses, names the first bad pixel in logical order whatever the memory
//! layout, and costs nothing to take from a `PolarFrame` or a `FrameStream`.

use ndarray::{Array2, Array3, s};
use oct_core::{Error, FrameStream, FrameView, MAX_PIXEL_MAGNITUDE, PolarFrame};
use proptest::prelude::*;

/// What the check must answer, computed the plain way: the first non-finite pixel in
/// logical (row-major) order, else the first one above the limit, else nothing.
fn expected(a: &Array2<f32>) -> Option<(bool, Vec<usize>)> {
    let first = |bad: &dyn Fn(f32) -> bool| a.indexed_iter().find(|(_, v)| bad(**v)).map(|((i, j), _)| vec![i, j]);
    if let Some(ix) = first(&|v| !v.is_finite()) {
        return Some((true, ix));
    }
    first(&|v| v.abs() > MAX_PIXEL_MAGNITUDE).map(|ix| (false, ix))
}

fn outcome(r: Result<(), Error>) -> Option<(bool, Vec<usize>)> {
    match r {
        Ok(()) => None,
        Err(Error::NonFinite { index, .. }) => Some((true, index)),
        Err(Error::OutOfRange { index, .. }) => Some((false, index)),
        Err(e) => panic!("unexpected error {e}"),
    }
}

const BAD: [f32; 5] = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 2e15, -3e15];

proptest! {
    #[test]
    fn refuses_what_polar_frame_refuses_in_any_layout(
        n in 1usize..12,
        d in 1usize..12,
        layout in 0usize..3,
        bad in proptest::collection::vec((0usize..144, 0usize..5), 0..4),
    ) {
        // The logical frame, with a few bad pixels.
        let mut logical = Array2::from_shape_fn((n, d), |(i, j)| (i * 7 + j) as f32 * 0.01 - 0.3);
        for &(at, kind) in &bad {
            let (i, j) = ((at / 12) % n, at % d);
            logical[[i, j]] = BAD[kind];
        }
        // The same pixels in three memory layouts: standard, transposed (column-major),
        // every other row of a taller array (strided).
        let transposed = logical.t().to_owned();
        let mut tall = Array2::<f32>::zeros((2 * n, d));
        tall.slice_mut(s![..;2, ..]).assign(&logical);
        let view = match layout {
            0 => logical.view(),
            1 => transposed.t(),
            _ => tall.slice(s![..;2, ..]),
        };
        let want = expected(&logical);
        let got = outcome(FrameView::new(view).map(|f| assert_eq!(f.array(), logical.view())));
        prop_assert_eq!(&got, &want);
        let polar = outcome(PolarFrame::new(view.to_owned()).map(|_| ()));
        prop_assert_eq!(&polar, &want);
    }
}

#[test]
fn empty_frames_are_refused_and_the_error_names_the_frame() {
    let empty = Array2::<f32>::zeros((0, 8));
    assert!(matches!(FrameView::new(empty.view()), Err(Error::Empty { what: "frame", .. })));
    let mut a = Array2::<f32>::zeros((3, 4));
    a[[1, 2]] = f32::NAN;
    let err = FrameView::named(a.view(), "reference frame").unwrap_err();
    assert_eq!(
        err.to_string(),
        Error::NonFinite { what: "reference frame", index: vec![1, 2], value: f64::NAN }.to_string()
    );
}

#[test]
fn checked_frames_of_polar_frames_and_streams_are_their_pixels() {
    let a = Array2::from_shape_fn((5, 3), |(i, j)| (i + j) as f32);
    let frame = PolarFrame::new(a.clone()).unwrap();
    assert_eq!(frame.checked().array(), a.view());
    assert_eq!(FrameView::from(&frame).dim(), (5, 3));
    assert_eq!(frame.checked().to_polar(), frame);
    let stream = FrameStream::new(Array3::from_shape_fn((2, 5, 3), |(k, i, j)| (k * 10 + i + j) as f32)).unwrap();
    assert_eq!(stream.checked_frames().len(), 2);
    for (k, f) in stream.checked_frames().enumerate() {
        assert_eq!(f.array(), stream.frame(k).unwrap());
    }
    assert!(stream.checked_frame(2).is_none());
}
