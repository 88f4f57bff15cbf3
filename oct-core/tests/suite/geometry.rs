//! Scan conversion: exact point round trips, image conversions, parameter checks.

use ndarray::Array2;
use oct_core::{Error, PolarSampler, ScanConverter, ScanGeometry};
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn point_round_trip_is_exact(
        n in 8usize..2000, depth in 8usize..1024, size in 16usize..2048,
        offset in 0.0f64..100.0, a in 0.0f64..1.0, d in 0.0f64..1.0,
    ) {
        let g = ScanGeometry::builder(n, depth).output_size(size).probe_offset(offset).build().unwrap();
        let (aline, dep) = (a * n as f64 * 0.999, 0.5 + d * (depth as f64 - 1.0));
        let (c, r) = g.polar_to_cartesian(aline, dep);
        let (a2, d2) = g.cartesian_to_polar(c, r);
        let da = (a2 - aline).abs().min(n as f64 - (a2 - aline).abs());
        prop_assert!(da < 1e-6 && (d2 - dep).abs() < 1e-6, "({aline},{dep}) -> ({a2},{d2})");
    }

    #[test]
    fn contour_round_trip(n in 16usize..1000, depth in 16usize..600, start in 0usize..8, pts in prop::collection::vec((0.0f64..1.0, 0.1f64..1.0), 1..50)) {
        let g = ScanGeometry::builder(n, depth).depth_range(start, depth).output_size(512).build().unwrap();
        let polar: Vec<[f64; 2]> = pts.iter().map(|&(a, d)| [a * (n as f64 - 0.01), start as f64 + d * (depth - start - 1) as f64]).collect();
        let back = g.contour_to_polar(&g.contour_to_cartesian(&polar));
        for (p, q) in polar.iter().zip(&back) {
            prop_assert!((p[0] - q[0]).abs() < 1e-6 && (p[1] - q[1]).abs() < 1e-6);
        }
    }
}

#[test]
fn quarter_turn_points_down_and_radius_scales_with_depth() {
    let g = ScanGeometry::builder(400, 100).output_size(201).build().unwrap();
    let c = 100.0;
    let (x, y) = g.polar_to_cartesian(100.0, 50.0); // 90 degrees: +row direction
    assert!((x - c).abs() < 1e-9 && (y - (c + 50.0 * g.scale())).abs() < 1e-9);
    let (x, y) = g.polar_to_cartesian(0.0, 0.0);
    assert!((x - c).abs() < 1e-12 && (y - c).abs() < 1e-12);
}

#[test]
fn converted_depth_ramp_shows_the_radius() {
    // Polar value = depth index, so each Cartesian pixel should read its radius / scale.
    let (n, depth, size) = (832, 512, 1024);
    let polar = Array2::from_shape_fn((n, depth), |(_, d)| d as f32);
    let g = ScanGeometry::builder(n, depth).output_size(size).build().unwrap();
    let conv = ScanConverter::new(g).with_fill(-1.0);
    let cart = conv.convert(polar.view()).unwrap();
    let c = (size as f64 - 1.0) / 2.0;
    let mut checked = 0;
    for (r, row) in cart.outer_iter().enumerate().step_by(7) {
        for (col, &v) in row.iter().enumerate().step_by(5) {
            let rho = ((r as f64 - c).powi(2) + (col as f64 - c).powi(2)).sqrt() / g.scale();
            if rho < depth as f64 - 1.0 {
                assert!((v as f64 - rho).abs() < 1e-2, "pixel ({r},{col}) = {v}, radius {rho}");
                checked += 1;
            } else if rho > depth as f64 {
                assert_eq!(v, -1.0);
            }
        }
    }
    assert!(checked > 10_000);
}

#[test]
fn polar_to_cartesian_and_back_restores_a_smooth_image() {
    let (n, depth) = (360, 128);
    let polar = Array2::from_shape_fn((n, depth), |(i, d)| {
        let t = std::f32::consts::TAU * i as f32 / n as f32;
        (2.0 * t).sin() + 0.01 * d as f32
    });
    let g = ScanGeometry::builder(n, depth).output_size(1024).probe_offset(20.0).build().unwrap();
    let cart = ScanConverter::new(g).convert(polar.view()).unwrap();
    let back = PolarSampler::new(g).convert(cart.view()).unwrap();
    for i in 0..n {
        for d in 4..depth - 2 {
            assert!((back[[i, d]] - polar[[i, d]]).abs() < 0.02, "({i},{d}): {} vs {}", back[[i, d]], polar[[i, d]]);
        }
    }
}

#[test]
fn probe_offset_leaves_an_empty_centre() {
    let g = ScanGeometry::builder(64, 32).output_size(128).probe_offset(16.0).build().unwrap();
    let cart = ScanConverter::new(g).with_fill(7.0).convert(Array2::from_elem((64, 32), 1.0).view()).unwrap();
    assert_eq!(cart[[64, 64]], 7.0);
    assert_eq!(cart[[64, 64 + 45]], 1.0);
}

#[test]
fn bad_parameters_and_shapes_are_refused() {
    assert!(ScanGeometry::builder(0, 10).build().is_err());
    assert!(ScanGeometry::builder(10, 10).depth_range(5, 5).build().is_err());
    assert!(ScanGeometry::builder(10, 10).depth_range(0, 11).build().is_err());
    assert!(ScanGeometry::builder(10, 10).output_size(1).build().is_err());
    assert!(ScanGeometry::builder(10, 10).probe_offset(f64::NAN).build().is_err());
    assert!(ScanGeometry::builder(10, 10).probe_offset(-1.0).build().is_err());
    assert!(ScanGeometry::builder(70_000, 10).build().is_err());
    let conv = ScanConverter::new(ScanGeometry::builder(10, 10).output_size(32).build().unwrap());
    assert!(matches!(conv.convert(Array2::zeros((10, 11)).view()), Err(Error::ShapeMismatch { .. })));
    let mut out = Array2::zeros((31, 32));
    assert!(conv.convert_into(Array2::zeros((10, 10)).view(), out.view_mut()).is_err());
}
