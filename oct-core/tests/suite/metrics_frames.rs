//! Metrics and validated containers.

use ndarray::{Array2, Array3};
use oct_core::enface::{Projection, project};
use oct_core::metrics::{
    StackStdStream, dice, enface_drift, enface_max_drift, jaccard, mean_boundary_distance, stack_std, warp_mse,
};
use oct_core::{Error, FrameStream, NonFinitePolicy, PolarFrame, Surface, SurfaceSet, WarpVector};

#[test]
fn warp_mse_is_circular() {
    let t = WarpVector::new(vec![0.0; 4]).unwrap();
    let e = WarpVector::new(vec![3.0, 1.0, -1.0, 0.0]).unwrap(); // 3 ≡ -1 on 4 A-lines
    assert_eq!(warp_mse(&e, &t).unwrap(), 0.75);
    assert!(warp_mse(&e, &WarpVector::zeros(5).unwrap()).is_err());
}

#[test]
fn stack_std_is_zero_for_a_still_stream_and_grows_with_motion() {
    let still = Array3::from_shape_fn((6, 8, 10), |(_, i, d)| (i * d) as f32);
    assert!(stack_std(still.view(), 3, 0, 10).unwrap().iter().all(|&v| v == 0.0));
    let moving = Array3::from_shape_fn((6, 8, 10), |(k, i, d)| (((i + k) % 8) * d) as f32);
    let s = stack_std(moving.view(), 3, 0, 10).unwrap();
    assert_eq!(s.len(), 4);
    assert!(s.iter().all(|&v| v > 1.0));
    assert!(stack_std(still.view(), 7, 0, 10).is_err());
    assert!(stack_std(still.view(), 3, 5, 5).is_err());
}

#[test]
fn enface_projection_and_drift() {
    let mut st = Array3::<f32>::zeros((4, 16, 8));
    for k in 0..4 {
        st[[k, (3 + 2 * k) % 16, 5]] = 10.0; // a bright spot that moves 2 A-lines per frame
    }
    let mean = project(st.view(), 2, 8, Projection::Mean).unwrap();
    let max = project(st.view(), 2, 8, Projection::Max).unwrap();
    assert_eq!(mean.dim(), (16, 4));
    assert_eq!(max[[3, 0]], 10.0);
    assert!((mean[[3, 0]] - 10.0 / 6.0).abs() < 1e-6);
    assert_eq!(enface_max_drift(max.view()).unwrap(), 2.0);
    // A smooth profile rotating by 3 A-lines per frame drifts 3 px/frame, a still one 0.
    let rot =
        Array2::from_shape_fn((64, 5), |(i, k)| ((i as f32 - 3.0 * k as f32) * std::f32::consts::TAU / 64.0).cos());
    assert!((enface_drift(rot.view()).unwrap() - 3.0).abs() < 0.05);
    let still = Array2::from_shape_fn((64, 5), |(i, _)| (i as f32 * 0.3).sin());
    assert!(enface_drift(still.view()).unwrap() < 1e-6);
    // Excluding the spot's depth removes it.
    assert_eq!(project(st.view(), 6, 8, Projection::Max).unwrap().sum(), 0.0);
    assert!(project(st.view(), 0, 9, Projection::Mean).is_err());
}

#[test]
fn overlap_and_boundary_metrics() {
    let a = Surface::new("t", vec![2.0; 4], vec![5.0; 4], vec![1.0; 4]).unwrap();
    let b = Surface::new("t", vec![3.0; 4], vec![5.0; 4], vec![1.0, 1.0, 0.0, 0.0]).unwrap();
    let (ma, mb) = (a.mask(8), b.mask(8));
    assert_eq!(jaccard(ma.view(), ma.view()).unwrap(), 1.0);
    // a: 4 px per A-line x 4 = 16; b: 3 px x 2 = 6; intersection 6.
    assert!((jaccard(ma.view(), mb.view()).unwrap() - 6.0 / 16.0).abs() < 1e-12);
    assert!((dice(ma.view(), mb.view()).unwrap() - 12.0 / 22.0).abs() < 1e-12);
    assert_eq!(mean_boundary_distance(&a, &b).unwrap(), Some(0.5));
    let none = Surface::new("t", vec![0.0; 4], vec![0.0; 4], vec![0.0; 4]).unwrap();
    assert_eq!(mean_boundary_distance(&a, &none).unwrap(), None);
    assert!(jaccard(ma.view(), Array2::from_elem((4, 9), false).view()).is_err());
}

#[test]
fn containers_validate_their_input() {
    let mut a = Array2::<f32>::zeros((3, 4));
    a[[2, 1]] = f32::INFINITY;
    match PolarFrame::new(a.clone()) {
        Err(Error::NonFinite { index, .. }) => assert_eq!(index, vec![2, 1]),
        other => panic!("{other:?}"),
    }
    assert_eq!(PolarFrame::with_policy(a.clone(), NonFinitePolicy::Replace(0.0)).unwrap().view()[[2, 1]], 0.0);
    assert!(PolarFrame::with_policy(a, NonFinitePolicy::Replace(f32::NAN)).is_err());
    assert!(matches!(PolarFrame::new(Array2::zeros((0, 4))), Err(Error::Empty { .. })));
    assert!(FrameStream::new(Array3::zeros((2, 0, 3))).is_err());
    let f = PolarFrame::new(Array2::from_shape_fn((3, 6), |(_, d)| d as f32)).unwrap();
    assert_eq!(f.crop_depth(2, 5).unwrap().view().row(0).to_vec(), vec![2.0, 3.0, 4.0]);
    assert!(f.crop_depth(4, 7).is_err());
    let g = PolarFrame::new(Array2::zeros((3, 5))).unwrap();
    assert!(matches!(FrameStream::from_frames(&[f.clone(), g]), Err(Error::ShapeMismatch { .. })));
    let st = FrameStream::from_frames(&[f.clone(), f]).unwrap();
    assert_eq!((st.n_frames(), st.n_alines(), st.depth()), (2, 3, 6));
    assert!(st.frame(2).is_none());
    // Non-standard layout input is normalised.
    let t = PolarFrame::new(Array2::from_shape_fn((4, 3), |(i, j)| (i * 3 + j) as f32).reversed_axes()).unwrap();
    assert_eq!(t.as_slice()[1], 3.0);
}

#[test]
fn surfaces_validate_their_input() {
    assert!(Surface::new("x", vec![1.0; 3], vec![2.0; 2], vec![1.0; 3]).is_err());
    assert!(Surface::new("x", vec![1.0; 3], vec![2.0; 3], vec![1.5; 3]).is_err());
    assert!(Surface::new("x", vec![f32::NAN; 3], vec![2.0; 3], vec![1.0; 3]).is_err());
    assert!(
        Surface::new("x", vec![3.0; 3], vec![2.0; 3], vec![0.0; 3]).is_ok(),
        "absent A-lines may hold anything finite"
    );
    let a = Surface::new("a", vec![1.0; 3], vec![2.0; 3], vec![1.0; 3]).unwrap();
    let b = Surface::new("a", vec![1.0; 3], vec![2.0; 3], vec![1.0; 3]).unwrap();
    let c = Surface::new("c", vec![1.0; 4], vec![2.0; 4], vec![1.0; 4]).unwrap();
    assert!(SurfaceSet::new(vec![a.clone(), b]).is_err(), "duplicate names");
    assert!(SurfaceSet::new(vec![a, c]).is_err(), "different A-line counts");
}

#[test]
fn streaming_stack_std_matches_the_batch_version() {
    let st = Array3::from_shape_fn((12, 9, 20), |(k, i, d)| {
        ((k * 7 + i * 3 + d) % 11) as f32 * 0.1 + (k as f32 * 0.37).sin()
    });
    for n in [2usize, 3, 10] {
        let batch = stack_std(st.view(), n, 4, 20).unwrap();
        let batch_mean = batch.iter().sum::<f64>() / batch.len() as f64;
        let mut s = StackStdStream::new(n, 4, 20, 1).unwrap();
        for f in st.outer_iter() {
            s.push(f).unwrap();
        }
        assert!((s.mean().unwrap() - batch_mean).abs() < 1e-9, "n {n}");
    }
    let mut s = StackStdStream::new(3, 0, 5, 1).unwrap();
    assert!(s.mean().is_none());
    s.push(Array2::<f32>::zeros((4, 5)).view()).unwrap();
    assert!(s.push(Array2::<f32>::zeros((5, 5)).view()).is_err());
    assert!(StackStdStream::new(1, 0, 5, 1).is_err());
}

#[test]
fn frame_to_frame_change_is_the_mean_squared_step() {
    use oct_core::metrics::frame_to_frame_change;
    // Frames 0, 1, 3 (constant): steps of 1 and 2 give (1 + 4) / 2.
    let mut s = ndarray::Array3::<f32>::zeros((3, 4, 5));
    s.index_axis_mut(ndarray::Axis(0), 1).fill(1.0);
    s.index_axis_mut(ndarray::Axis(0), 2).fill(3.0);
    assert_eq!(frame_to_frame_change(s.view()), 2.5);
    assert_eq!(frame_to_frame_change(s.slice(ndarray::s![..1, .., ..])), 0.0);
    // Shifting one frame by an A-line costs; the stream order matters, not only the values.
    let f = ndarray::Array2::from_shape_fn((8, 6), |(i, _)| i as f32);
    let mut moved = ndarray::Array3::<f32>::zeros((2, 8, 6));
    moved.index_axis_mut(ndarray::Axis(0), 0).assign(&f);
    for i in 0..8 {
        moved.slice_mut(ndarray::s![1, i, ..]).assign(&f.row((i + 1) % 8));
    }
    assert!(frame_to_frame_change(moved.view()) > 1.0);
}

#[test]
fn consecutive_frames_in_rgb_are_grey_where_still_and_coloured_where_moved() {
    use oct_core::display::rgb_consecutive;
    let f = oct_core::synth::OctScene::builder(128, 64).seed(2).build().unwrap().render().unwrap().image;
    let mut still = ndarray::Array3::<f32>::zeros((3, 128, 64));
    for k in 0..3 {
        still.index_axis_mut(ndarray::Axis(0), k).assign(&f);
    }
    let rgb = rgb_consecutive(still.view(), 1, 64).unwrap();
    assert_eq!(rgb.dim(), (64, 64, 3));
    assert!(rgb.outer_iter().all(|row| row.outer_iter().all(|px| px[0] == px[1] && px[1] == px[2])));
    let mut moved = still.clone();
    let shifted = oct_core::warp::apply(f.view(), &oct_core::WarpVector::constant(128, 6.0).unwrap()).unwrap();
    moved.index_axis_mut(ndarray::Axis(0), 2).assign(&shifted);
    let rgb = rgb_consecutive(moved.view(), 1, 64).unwrap();
    let coloured =
        rgb.outer_iter().flat_map(|r| r.outer_iter().map(|p| p[2] != p[1]).collect::<Vec<_>>()).filter(|&c| c).count();
    assert!(coloured > 100, "{coloured} pixels show the motion");
    for (k, side) in [(0, 64), (2, 64), (1, 4)] {
        assert!(matches!(rgb_consecutive(still.view(), k, side), Err(oct_core::Error::InvalidParameter { .. })));
    }
}

#[test]
fn the_overlay_draws_each_object_in_its_colour() {
    use oct_core::display::{PALETTE, surface_overlay};
    let scene = oct_core::synth::OctScene::builder(256, 128).seed(3).build().unwrap().render().unwrap();
    let pic = surface_overlay(scene.image.view(), &scene.surfaces, 128, 10, 0.5).unwrap();
    assert_eq!(pic.dim(), (128, 266, 3));
    for (j, _) in scene.surfaces.surfaces().iter().enumerate().take(2) {
        let c = PALETTE[j];
        let n = pic
            .outer_iter()
            .flat_map(|r| r.outer_iter().map(|p| [p[0], p[1], p[2]]).collect::<Vec<_>>())
            .filter(|p| *p == c)
            .count();
        assert!(n > 100, "object {j}: {n} pixels in its colour");
    }
    // The gap stays white.
    assert!(pic.slice(ndarray::s![.., 130, ..]).iter().all(|&v| v == 255));
    let other = oct_core::synth::OctScene::builder(200, 128).seed(3).build().unwrap().render().unwrap();
    assert!(surface_overlay(scene.image.view(), &other.surfaces, 128, 10, 0.5).is_err());
    assert!(surface_overlay(scene.image.view(), &scene.surfaces, 4, 10, 0.5).is_err());
}
