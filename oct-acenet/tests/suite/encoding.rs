//! A-line coordinate encoding: round trips, Cartesian contours, LabelMe files.

use ndarray::Array2;
use oct_acenet::Error;
use oct_acenet::encoding::{encode_mask, encode_polygon, encode_polyline};
use oct_acenet::labelme::Annotation;
use oct_core::ScanGeometry;
use oct_core::synth::OctScene;
use proptest::prelude::*;

fn geometry(n: usize, d: usize) -> ScanGeometry {
    ScanGeometry::builder(n, d).output_size(400).build().unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    /// Star-shaped (one interval per A-line) and arc-shaped (present on an arc that may
    /// cross the seam) objects: encode -> decode -> encode is the identity.
    #[test]
    fn star_and_arc_objects_round_trip(
        n in 8usize..96, depth in 16usize..128, arc_start in 0usize..96, arc_len in 1usize..96,
        base in 0.0f64..0.6, amp in 0.0f64..0.2, freq in 1u32..6, thick in 0.05f64..0.4,
    ) {
        let mask = Array2::from_shape_fn((n, depth), |(i, d)| {
            let on_arc = (i + n - arc_start % n) % n < arc_len.min(n);
            let t = std::f64::consts::TAU * i as f64 / n as f64;
            let a = ((base + amp * (freq as f64 * t).sin()) * depth as f64).floor().max(0.0) as usize;
            let b = (a + (thick * depth as f64) as usize).min(depth - 1);
            on_arc && d >= a && d <= b
        });
        let s = encode_mask(mask.view(), "object").unwrap();
        prop_assert_eq!(&s.mask(depth), &mask);
        let again = encode_mask(s.mask(depth).view(), "object").unwrap();
        prop_assert_eq!(again, s);
    }
}

#[test]
fn a_centred_disc_polygon_encodes_to_a_constant_radius() {
    let g = geometry(128, 200);
    let c = (g.size() as f64 - 1.0) / 2.0;
    let r_px = 120.0;
    let poly: Vec<[f64; 2]> = (0..180)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 180.0;
            [c + r_px * a.cos(), c + r_px * a.sin()]
        })
        .collect();
    let s = encode_polygon(&poly, &g, "disc").unwrap();
    let expect = r_px / g.scale(); // depth samples
    for i in 0..128 {
        assert!(s.is_present(i));
        assert_eq!(s.upper()[i], 0.0);
        assert!((s.lower()[i] as f64 - expect).abs() <= 1.0, "A-line {i}: {} vs {expect}", s.lower()[i]);
    }
}

#[test]
fn an_off_centre_blob_is_present_only_on_its_arc() {
    let g = geometry(256, 200);
    let c = (g.size() as f64 - 1.0) / 2.0;
    // A blob to the right of the centre (A-line 0 points along +col).
    let poly: Vec<[f64; 2]> = (0..60)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 60.0;
            [c + 120.0 + 30.0 * a.cos(), c + 30.0 * a.sin()]
        })
        .collect();
    let s = encode_polygon(&poly, &g, "blob").unwrap();
    assert!(s.is_present(0) && s.is_present(3) && s.is_present(253), "around A-line 0, across the seam");
    assert!(!s.is_present(64) && !s.is_present(128));
    let d0 = (s.upper()[0] as f64, s.lower()[0] as f64);
    assert!((d0.0 - 90.0 / g.scale()).abs() <= 1.0 && (d0.1 - 150.0 / g.scale()).abs() <= 1.0, "{d0:?}");
}

#[test]
fn a_surface_drawn_as_a_cartesian_polyline_comes_back_within_a_pixel() {
    let scene = OctScene::builder(256, 256).seed(3).build().unwrap().render().unwrap();
    let truth = scene.surfaces.get("mucosa").unwrap();
    let g = geometry(256, 256);
    // Draw the true surface on the Cartesian image as a closed line strip of present A-lines.
    let polar: Vec<[f64; 2]> = (0..=256)
        .map(|k| k % 256)
        .filter(|&i| truth.is_present(i))
        .map(|i| [i as f64, truth.upper()[i] as f64])
        .collect();
    let cart = g.contour_to_cartesian(&polar);
    let s = encode_polyline(&cart, &g, "tissue").unwrap();
    let mut worst: f32 = 0.0;
    let mut compared = 0;
    for i in 0..256 {
        if truth.is_present(i) && truth.is_present((i + 1) % 256) && truth.is_present((i + 255) % 256) {
            assert!(s.is_present(i), "A-line {i}");
            worst = worst.max((s.upper()[i] - truth.upper()[i]).abs());
            compared += 1;
        }
    }
    assert!(compared > 200 && worst <= 1.0, "worst {worst} px over {compared} A-lines");
}

#[test]
fn contours_must_be_inside_the_image_and_long_enough() {
    let g = geometry(64, 64);
    assert!(matches!(encode_polygon(&[[1.0, 1.0], [5.0, 5.0]], &g, "x"), Err(Error::InvalidParameter { .. })));
    assert!(matches!(
        encode_polygon(&[[1.0, 1.0], [5.0, 5.0], [900.0, 5.0]], &g, "x"),
        Err(Error::InvalidParameter { .. })
    ));
    assert!(matches!(encode_polyline(&[[1.0, f64::NAN], [5.0, 5.0]], &g, "x"), Err(Error::InvalidParameter { .. })));
    assert!(matches!(encode_mask(Array2::<bool>::from_elem((0, 4), false).view(), "x"), Err(Error::FrameShape { .. })));
}

#[test]
fn labelme_files_are_read_checked_and_encoded() {
    let g = geometry(128, 128);
    let c = (g.size() as f64 - 1.0) / 2.0;
    let ring: Vec<String> = (0..24)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 24.0;
            format!("[{:.2}, {:.2}]", c + 60.0 * a.cos(), c + 60.0 * a.sin())
        })
        .collect();
    let line: Vec<String> = (0..12).map(|k| format!("[{:.2}, {:.2}]", 50.0 + 25.0 * k as f64, 330.0)).collect();
    let json = format!(
        r#"{{"version": "5.2.1", "flags": {{}}, "imagePath": "frame.png", "imageData": null,
           "imageWidth": 400, "imageHeight": 400, "shapes": [
           {{"label": "sheath", "points": [{}], "shape_type": "polygon", "flags": {{}}}},
           {{"label": "tissue", "points": [{}], "shape_type": "linestrip"}}]}}"#,
        ring.join(","),
        line.join(",")
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("frame.json");
    std::fs::write(&path, &json).unwrap();
    let a = Annotation::read(&path).unwrap();
    let set = a.to_surfaces(&g, &["sheath", "tissue", "calcium"]).unwrap();
    let sheath = set.get("sheath").unwrap();
    assert!((0..128).all(|i| sheath.is_present(i)));
    let tissue = set.get("tissue").unwrap();
    assert!(tissue.is_present(32) && !tissue.is_present(96), "the line lies below the centre (A-line 32 points down)");
    assert!((0..128).all(|i| !set.get("calcium").unwrap().is_present(i)), "an unannotated label is absent");
    std::fs::remove_dir_all(&dir).ok();

    // What goes wrong is named.
    let err = |text: &str| Annotation::parse(text, "t.json").unwrap_err().to_string();
    assert!(err("{not json").contains("not LabelMe JSON"));
    let base = |shape: &str| format!(r#"{{"imageWidth": 400, "imageHeight": 400, "shapes": [{shape}]}}"#);
    assert!(
        err(&base(r#"{"label": "a", "points": [[1,1],[2,2]], "shape_type": "polygon"}"#)).contains("needs at least 3")
    );
    // Past the edge is clamped to it (annotators drag contours there); more than one
    // image size past it is a coordinate error.
    let past = Annotation::parse(
        &base(r#"{"label": "a", "points": [[1,1],[2,2],[500,2]], "shape_type": "polygon"}"#),
        "t.json",
    );
    assert_eq!(past.unwrap().shapes[0].points[2], [399.0, 2.0]);
    assert!(
        err(&base(r#"{"label": "a", "points": [[1,1],[2,2],[900,2]], "shape_type": "polygon"}"#))
            .contains("far outside")
    );
    assert!(err(&base(r#"{"label": "a", "points": [[1,1],[2,2]], "shape_type": "circle"}"#)).contains("unsupported"));
    assert!(err(r#"{"imageWidth": 0, "imageHeight": 400, "shapes": []}"#).contains("out of range"));
    let ok = Annotation::parse(&base(r#"{"label": "lumne", "points": [[1,1],[2,2],[3,1]]}"#), "t.json").unwrap();
    assert!(ok.to_surfaces(&g, &["lumen"]).unwrap_err().to_string().contains("unknown label `lumne`"));
    let small_g = ScanGeometry::builder(64, 64).output_size(200).build().unwrap();
    assert!(ok.to_surfaces(&small_g, &["lumne"]).unwrap_err().to_string().contains("image is 400 x 400"));
}
