//! Hostile input to oct-acenet: annotation files, model configs and federated updates that
//! once hung, aborted or were trusted. Each test is a regression test for a found defect.

use oct_acenet::data::SHARED_OBJECTS;
use oct_acenet::encoding::{polygon_mask, polygons_mask};
use oct_acenet::federated::{MAX_UPDATE_EXAMPLES, NamedTensor, TensorSpec, Update, Weights, aggregate};
use oct_acenet::labelme::Annotation;
use oct_acenet::{AceNetConfig, AceNetEncoder, Error};
use oct_core::ScanGeometry;
use oct_core::io::ReadLimits;
use proptest::prelude::*;

fn geometry(alines: usize, depth: usize) -> ScanGeometry {
    ScanGeometry::builder(alines, depth).build().unwrap()
}

fn labelme(size: usize, shapes: &[Vec<[f64; 2]>]) -> String {
    let shapes: Vec<String> = shapes
        .iter()
        .map(|pts| {
            let p: Vec<String> = pts.iter().map(|[x, y]| format!("[{x},{y}]")).collect();
            format!(r#"{{"label": "lumen", "points": [{}], "shape_type": "polygon"}}"#, p.join(","))
        })
        .collect();
    format!(r#"{{"imageWidth": {size}, "imageHeight": {size}, "shapes": [{}]}}"#, shapes.join(","))
}

/// Brute-force even-odd test, the definition the scanline fill must reproduce.
fn inside(poly: &[[f64; 2]], x: f64, y: f64) -> bool {
    let mut c = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let ([xi, yi], [xj, yj]) = (poly[i], poly[j]);
        if (yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi {
            c = !c;
        }
        j = i;
    }
    c
}

#[test]
fn annotation_shape_and_vertex_counts_are_bounded() {
    let d = tempfile::tempdir().unwrap();
    let tri = vec![[10.0, 10.0], [20.0, 10.0], [15.0, 20.0]];
    let p = d.path().join("many.json");
    std::fs::write(&p, labelme(64, &vec![tri.clone(); 50])).unwrap();
    assert_eq!(Annotation::read(&p).unwrap().shapes.len(), 50);
    let few = ReadLimits { max_shapes: 49, ..ReadLimits::default() };
    let e = Annotation::read_with_limits(&p, few).unwrap_err().to_string();
    assert!(e.contains("50 shapes") && e.contains("max_shapes") && e.contains("many.json"), "{e}");
    let tight = ReadLimits { max_vertices: 149, ..ReadLimits::default() };
    let e = Annotation::read_with_limits(&p, tight).unwrap_err().to_string();
    assert!(e.contains("150 vertices") && e.contains("max_vertices"), "{e}");
}

#[cfg(unix)]
#[test]
fn an_annotation_linked_to_a_device_is_refused_not_read() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("zero.json");
    std::os::unix::fs::symlink("/dev/zero", &p).unwrap();
    let e = Annotation::read(&p).unwrap_err().to_string();
    assert!(e.contains("zero.json") && e.contains("not a regular file"), "{e}");
}

#[test]
fn errors_of_a_read_annotation_name_its_file() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("typo.json");
    let json = r#"{"imageWidth": 64, "imageHeight": 64, "shapes": [
        {"label": "lumne", "points": [[20,20],[44,20],[44,44]], "shape_type": "polygon"}]}"#;
    std::fs::write(&p, json).unwrap();
    let a = Annotation::read(&p).unwrap();
    let g = ScanGeometry::builder(32, 32).output_size(64).build().unwrap();
    let e = a.to_surfaces(&g, &["lumen"]).unwrap_err().to_string();
    assert!(e.contains("typo.json") && !e.contains("<annotation>"), "{e}");
}

#[test]
fn a_polygon_of_many_vertices_is_filled_in_linear_time() {
    // 200 000 vertices on a circle: the old pixels x vertices test would take minutes
    // (426 k polar pixels x 200 k vertices); the scanline fill takes milliseconds.
    let g = geometry(832, 512);
    let c = (g.size() as f64 - 1.0) / 2.0;
    let n = 200_000;
    let poly: Vec<[f64; 2]> = (0..n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            [c + 300.0 * a.cos(), c + 300.0 * a.sin()]
        })
        .collect();
    let m = polygon_mask(&poly, &g).unwrap();
    let expect = 300.0 / g.scale();
    for i in (0..832).step_by(97) {
        let last = m.row(i).iter().rposition(|&b| b).unwrap() as f64;
        assert!((last - expect).abs() <= 1.0, "A-line {i}: {last} vs {expect}");
    }
}

#[test]
fn a_zig_zag_polygon_beyond_the_crossing_budget_is_refused() {
    let g = geometry(64, 512);
    let top = g.size() as f64 - 1.0;
    // 2^17 vertices, every edge spanning the whole image height: 2^17 x 4096 crossings.
    let n = 1 << 17;
    let poly: Vec<[f64; 2]> = (0..n).map(|k| [top * k as f64 / n as f64, if k % 2 == 0 { 0.0 } else { top }]).collect();
    let e = polygon_mask(&poly, &g).unwrap_err().to_string();
    assert!(e.contains("too complex"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// The scanline fill agrees with the even-odd definition away from the edges (within a
    /// quarter pixel of an edge the raster may differ), for unions of random polygons.
    #[test]
    fn scanline_fill_matches_the_even_odd_rule(
        polys in prop::collection::vec(prop::collection::vec((0.0f64..63.0, 0.0f64..63.0), 3..9), 1..4),
    ) {
        let g = ScanGeometry::builder(48, 32).output_size(64).build().unwrap();
        let polys: Vec<Vec<[f64; 2]>> = polys.into_iter().map(|p| p.into_iter().map(|(x, y)| [x, y]).collect()).collect();
        let refs: Vec<&[[f64; 2]]> = polys.iter().map(|p| p.as_slice()).collect();
        let m = polygons_mask(&refs, &g).unwrap();
        let mut checked = 0;
        for i in 0..48 {
            for d in 0..32 {
                let (x, y) = g.polar_to_cartesian(i as f64, d as f64);
                let near_edge = polys.iter().any(|p| {
                    (0..p.len()).any(|k| dist_to_segment(p[k], p[(k + 1) % p.len()], x, y) < 0.3)
                });
                if near_edge {
                    continue;
                }
                let want = polys.iter().any(|p| inside(p, x, y));
                prop_assert_eq!(m[[i, d]], want, "polar ({}, {}) at ({:.2}, {:.2})", i, d, x, y);
                checked += 1;
            }
        }
        prop_assert!(checked > 0);
    }
}

fn dist_to_segment(a: [f64; 2], b: [f64; 2], x: f64, y: f64) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 == 0.0 { 0.0 } else { (((x - a[0]) * dx + (y - a[1]) * dy) / l2).clamp(0.0, 1.0) };
    ((a[0] + t * dx - x).powi(2) + (a[1] + t * dy - y).powi(2)).sqrt()
}

#[test]
fn model_configs_with_absurd_sizes_are_refused_before_allocating() {
    let d = tempfile::tempdir().unwrap();
    let mut cfg = serde_json::to_value(AceNetConfig::tiny(&SHARED_OBJECTS)).unwrap();
    for (field, value) in [("alines", 1_000_000_000u64), ("depth", 1 << 21), ("alines", 4096)] {
        let mut c = cfg.clone();
        c[field] = value.into();
        if field == "alines" && value == 4096 {
            // Within the A-line bound but, with depth 4096, above the pixel bound.
            c["depth"] = 4096.into();
        }
        let dir = d.path().join(format!("{field}-{value}"));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("config.json"), c.to_string()).unwrap();
        std::fs::write(dir.join("model.bpk"), b"not read").unwrap();
        let Err(e) = AceNetEncoder::load(&dir, &burn::prelude::Device::flex()) else {
            panic!("{field}={value}: accepted");
        };
        let e = e.to_string();
        assert!(e.contains("config.json") && e.contains("at most"), "{field}={value}: {e}");
    }
    cfg["alines"] = 64.into();
    assert!(serde_json::from_value::<AceNetConfig>(cfg).unwrap().check().is_ok());
}

fn w(vals: &[f32]) -> Weights {
    Weights::new(vec![NamedTensor::new("fuse.weight", vec![vals.len()], vals.to_vec()).unwrap()]).unwrap()
}

#[test]
fn sample_counts_are_capped_and_cannot_overflow_the_mean() {
    let spec = w(&[0.0, 0.0]).spec();
    let ups = [
        Update { site: "a".into(), num_examples: u64::MAX, weights: w(&[9.0, 9.0]) },
        Update { site: "b".into(), num_examples: u64::MAX, weights: w(&[9.0, 9.0]) },
        Update { site: "c".into(), num_examples: 10, weights: w(&[1.0, 2.0]) },
    ];
    let agg = aggregate(&spec, &ups).unwrap();
    assert_eq!(agg.accepted, vec!["c".to_string()]);
    assert_eq!(agg.total_examples, 10);
    assert_eq!(agg.weights.get("fuse.weight").unwrap().values, vec![1.0, 2.0]);
    assert!(agg.refused[0].error.to_string().contains("cap"));
    let at_cap = [
        Update { site: "a".into(), num_examples: MAX_UPDATE_EXAMPLES, weights: w(&[1.0, 1.0]) },
        Update { site: "b".into(), num_examples: MAX_UPDATE_EXAMPLES, weights: w(&[3.0, 3.0]) },
    ];
    let agg = aggregate(&spec, &at_cap).unwrap();
    assert_eq!(agg.total_examples, 2 * MAX_UPDATE_EXAMPLES);
    assert_eq!(agg.weights.get("fuse.weight").unwrap().values, vec![2.0, 2.0]);
}

#[test]
fn an_update_folder_is_checked_against_the_servers_schema_before_its_data() {
    let d = tempfile::tempdir().unwrap();
    let expected = vec![TensorSpec { name: "fuse.weight".into(), shape: vec![2] }];
    let wrong = d.path().join("wrong");
    Weights::new(vec![NamedTensor::new("fuse.weight", vec![3], vec![1.0; 3]).unwrap()])
        .unwrap()
        .save_dir(&wrong, false)
        .unwrap();
    let e = Weights::load_dir_expecting(&wrong, &expected).unwrap_err().to_string();
    assert!(e.contains("shape 3,") && e.contains("server"), "{e}");
    let extra = d.path().join("extra");
    Weights::new(vec![
        NamedTensor::new("fuse.weight", vec![2], vec![1.0; 2]).unwrap(),
        NamedTensor::new("evil.weight", vec![1], vec![1.0]).unwrap(),
    ])
    .unwrap()
    .save_dir(&extra, false)
    .unwrap();
    let e = Weights::load_dir_expecting(&extra, &expected).unwrap_err().to_string();
    assert!(e.contains("evil.weight"), "{e}");
    let ok = d.path().join("ok");
    w(&[1.0, 2.0]).save_dir(&ok, false).unwrap();
    assert_eq!(Weights::load_dir_expecting(&ok, &expected).unwrap(), w(&[1.0, 2.0]));
}

#[test]
fn received_weights_holding_nan_are_refused_by_tensor() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path().join("w");
    w(&[1.0, 2.0]).save_dir(&dir, false).unwrap();
    let a = ndarray::ArrayD::from_shape_vec(ndarray::IxDyn(&[2]), vec![1.0f32, f32::NAN]).unwrap();
    oct_core::io::npy::write(dir.join("fuse.weight.npy"), a.view(), oct_core::io::WriteMode::Overwrite).unwrap();
    let e = Weights::load_dir(&dir).unwrap_err().to_string();
    assert!(e.contains("fuse.weight") && e.contains("NaN"), "{e}");
}

#[cfg(unix)]
#[test]
fn a_tensor_file_linked_out_of_its_folder_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let outside = d.path().join("secret.npy");
    let a = ndarray::ArrayD::from_shape_vec(ndarray::IxDyn(&[2]), vec![5.0f32, 6.0]).unwrap();
    oct_core::io::npy::write(&outside, a.view(), oct_core::io::WriteMode::CreateNew).unwrap();
    let dir = d.path().join("w");
    w(&[1.0, 2.0]).save_dir(&dir, false).unwrap();
    std::fs::remove_file(dir.join("fuse.weight.npy")).unwrap();
    std::os::unix::fs::symlink(&outside, dir.join("fuse.weight.npy")).unwrap();
    let e = Weights::load_dir(&dir).unwrap_err();
    assert!(matches!(&e, Error::Model { .. }), "{e:?}");
    assert!(e.to_string().contains("outside its folder"), "{e}");
}

#[test]
fn compare_fails_on_nan_shape_and_name_differences() {
    let a = w(&[1.0, 2.0]);
    assert_eq!(a.compare(&w(&[1.0, 2.5])).unwrap(), 0.5);
    assert!(a.compare(&w(&[1.0, 2.0, 3.0])).unwrap_err().to_string().contains("shapes differ"));
    let nan = Weights::new(vec![NamedTensor::new("fuse.weight", vec![2], vec![1.0, f32::NAN]).unwrap()]).unwrap();
    assert!(a.compare(&nan).unwrap_err().to_string().contains("non-finite"));
    let other = Weights::new(vec![NamedTensor::new("other.weight", vec![2], vec![1.0, 2.0]).unwrap()]).unwrap();
    assert!(a.compare(&other).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    /// Arbitrary text never panics the annotation parser or the encodings after it.
    #[test]
    fn arbitrary_annotation_text_never_panics(
        text in prop_oneof![
            ".{0,300}",
            r#"\{"imageWidth": [0-9]{1,3}, "imageHeight": [0-9]{1,3}, "shapes": \[\{"label": "lumen", "points": \[\[[0-9]{1,3}, [0-9]{1,3}\], \[[0-9]{1,3}, [0-9]{1,3}\], \[[0-9]{1,3}, -?[0-9]{1,3}\]\]\}\]\}"#,
        ],
    ) {
        if let Ok(a) = Annotation::parse(&text, "arb.json") {
            prop_assert!(a.shapes.iter().all(|s| s.points.len() >= 3));
            if a.width == a.height && a.width >= 16 {
                let g = ScanGeometry::builder(32, a.width / 2).output_size(a.width).build().unwrap();
                let _ = a.to_surfaces(&g, &["lumen"]);
            }
        }
    }

    /// Arbitrary index text and tensor bytes never panic the weights loader, and whatever it
    /// accepts is finite.
    #[test]
    fn arbitrary_weights_folders_never_panic(
        index in prop_oneof![
            ".{0,200}",
            r#"\{"format": "oct-acenet weights 1", "tensors": \[\{"name": "fuse\.weight", "shape": \[[0-9]{1,2}\]\}\]\}"#,
        ],
        tensor in prop::collection::vec(any::<u8>(), 0..300),
    ) {
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("index.json"), &index).unwrap();
        std::fs::write(d.path().join("fuse.weight.npy"), &tensor).unwrap();
        if let Ok(w) = Weights::load_dir(d.path()) {
            prop_assert!(w.tensors().iter().all(|t| t.values.iter().all(|v| v.is_finite())));
        }
    }

    /// Arbitrary JSON never yields a config that validates beyond the bounds.
    #[test]
    fn arbitrary_configs_stay_within_bounds(alines in any::<u32>(), depth in any::<u32>(), pad in any::<u16>()) {
        let mut c = serde_json::to_value(AceNetConfig::tiny(&SHARED_OBJECTS)).unwrap();
        c["alines"] = alines.into();
        c["depth"] = depth.into();
        c["seam_pad"] = pad.into();
        if let Ok(cfg) = serde_json::from_value::<AceNetConfig>(c)
            && cfg.check().is_ok()
        {
            prop_assert!(cfg.alines * cfg.depth <= oct_acenet::net::MAX_INPUT_PIXELS);
        }
    }
}
