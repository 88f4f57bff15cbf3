//! SurfaceSet <-> arrays: round trips and refusals.

use ndarray::Array3;
use oct_core::{Error, Surface, SurfaceSet};
use proptest::prelude::*;

fn set(names: &[&str], n: usize, seed: f32) -> SurfaceSet {
    SurfaceSet::new(
        names
            .iter()
            .enumerate()
            .map(|(o, name)| {
                let up: Vec<f32> = (0..n).map(|i| seed + o as f32 * 10.0 + i as f32 * 0.5).collect();
                let lo: Vec<f32> = up.iter().map(|u| u + 3.0).collect();
                let pr: Vec<f32> = (0..n).map(|i| if (i + o) % 3 == 0 { 0.0 } else { 1.0 }).collect();
                Surface::new(*name, up, lo, pr).unwrap()
            })
            .collect(),
    )
    .unwrap()
}

proptest! {
    #[test]
    fn to_array_and_back(n in 1usize..40, n_obj in 1usize..4, seed in 0.0f32..50.0) {
        let names = ["sheath", "tissue", "wall", "plaque"];
        let s = set(&names[..n_obj], n, seed);
        let a = s.to_array();
        prop_assert_eq!(a.dim(), (n_obj, 3, n));
        for (o, surf) in s.surfaces().iter().enumerate() {
            prop_assert_eq!(a.slice(ndarray::s![o, 1, ..]).to_vec(), surf.lower().to_vec());
        }
        let back = SurfaceSet::from_array(&names[..n_obj], a.view()).unwrap();
        prop_assert_eq!(back, s);
    }
}

#[test]
fn stack_of_a_stream_and_its_refusals() {
    let a = set(&["sheath", "tissue"], 16, 1.0);
    let b = set(&["sheath", "tissue"], 16, 2.0);
    let st = SurfaceSet::stack(&[a.clone(), b.clone()]).unwrap();
    assert_eq!(st.dim(), (2, 2, 3, 16));
    assert_eq!(st.slice(ndarray::s![1, .., .., ..]), b.to_array());
    assert_eq!(SurfaceSet::stack(&[]).unwrap().dim(), (0, 0, 3, 0));
    let other_names = set(&["sheath", "lumen"], 16, 1.0);
    match SurfaceSet::stack(&[a.clone(), other_names]) {
        Err(Error::ShapeMismatch { what, got, .. }) => {
            assert!(what.contains("objects"), "{what}");
            assert_eq!(got[0], 1);
        }
        other => panic!("expected ShapeMismatch, got {other:?}"),
    }
    let other_len = set(&["sheath", "tissue"], 12, 1.0);
    assert!(matches!(SurfaceSet::stack(&[a, other_len]), Err(Error::ShapeMismatch { .. })));
    // from_array refuses a wrong row count and a name count that does not fit.
    let bad = Array3::<f32>::zeros((2, 2, 8));
    assert!(matches!(SurfaceSet::from_array(&["a", "b"], bad.view()), Err(Error::ShapeMismatch { .. })));
    let ok = Array3::<f32>::zeros((2, 3, 8));
    assert!(matches!(SurfaceSet::from_array(&["a"], ok.view()), Err(Error::ShapeMismatch { .. })));
    // Duplicate names are refused by the set.
    assert!(SurfaceSet::from_array(&["a", "a"], ok.view()).is_err());
}
