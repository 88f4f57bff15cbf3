//! Training data from a folder of Cartesian PNGs + LabelMe JSON (`data::load_annotated`).

use std::path::{Path, PathBuf};

use ndarray::Array2;
use oct_acenet::Error;
use oct_acenet::data::{Task, load_annotated};
use oct_core::io::{WriteMode, png};
use oct_core::{ScanConverter, ScanGeometry, Surface};

/// A fresh folder `name` inside a temporary folder that is removed when the guard drops.
fn temp_dir(name: &str) -> (tempfile::TempDir, PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join(name);
    std::fs::create_dir_all(&d).unwrap();
    (t, d)
}

/// A polygon around the present run of `s` that does not touch A-line 0 (upper boundary
/// forward, lower boundary back), in Cartesian pixels.
fn arc_polygon(s: &Surface, geo: &ScanGeometry) -> Option<Vec<[f64; 2]>> {
    let n = s.n_alines();
    let present: Vec<usize> = (0..n).filter(|&i| s.is_present(i)).collect();
    let (&a, &b) = (present.first()?, present.last()?);
    if a == 0 || b == n - 1 || b - a + 1 != present.len() || present.len() < 4 {
        return None; // crosses the seam or is not one run: skip this object
    }
    let mut pts = Vec::new();
    for i in a..=b {
        let (c, r) = geo.polar_to_cartesian(i as f64 - 0.5 * (i == a) as u8 as f64, s.upper()[i] as f64);
        pts.push([c, r]);
    }
    for i in (a..=b).rev() {
        let (c, r) = geo.polar_to_cartesian(i as f64 + 0.5 * (i == b) as u8 as f64, s.lower()[i] as f64 + 1.0);
        pts.push([c, r]);
    }
    Some(pts)
}

fn write_json(path: &Path, size: usize, shapes: &[(&str, Vec<[f64; 2]>)]) {
    let shapes: Vec<String> = shapes
        .iter()
        .map(|(label, pts)| {
            let p: Vec<String> = pts.iter().map(|[x, y]| format!("[{x:.3}, {y:.3}]")).collect();
            format!(r#"{{"label": "{label}", "points": [{}], "shape_type": "polygon"}}"#, p.join(", "))
        })
        .collect();
    let text = format!(r#"{{"imageWidth": {size}, "imageHeight": {size}, "shapes": [{}]}}"#, shapes.join(", "));
    std::fs::write(path, text).unwrap();
}

#[test]
fn an_annotated_folder_round_trips_to_polar_samples() {
    let (_tmp, dir) = temp_dir("ok");
    let (na, nd, size) = (128, 128, 384);
    let geo = ScanGeometry::builder(na, nd).output_size(size).build().unwrap();
    let conv = ScanConverter::new(geo);
    let mut checked = 0;
    for seed in 0..12u64 {
        let s = Task::Ivus.generate(na, nd, 40 + seed).unwrap();
        let cal = s.surfaces.get("calcium").unwrap();
        let Some(poly) = arc_polygon(cal, &geo) else { continue };
        let cart = conv.convert(s.image.view()).unwrap();
        let img: Array2<u8> = cart.mapv(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8);
        let name = format!("frame{seed:02}");
        png::write_gray(dir.join(format!("{name}.png")), img.view(), WriteMode::CreateNew).unwrap();
        write_json(&dir.join(format!("{name}.json")), size, &[("calcium", poly)]);
        checked += 1;
        let loaded = load_annotated(&dir, &["calcium"], na, nd).unwrap();
        let got = loaded.last().unwrap();
        assert_eq!(got.image.dim(), (na, nd));
        // The polar image resampled from the PNG matches the original frame.
        let mad = (&got.image - &s.image).mapv(f32::abs).mean().unwrap();
        assert!(mad < 0.12, "mean abs image difference {mad}");
        let g = got.surfaces.get("calcium").unwrap();
        let agree = (0..na).filter(|&i| g.is_present(i) == cal.is_present(i)).count();
        assert!(agree >= na - 3, "presence agrees on {agree} of {na} A-lines");
        for i in (0..na).filter(|&i| g.is_present(i) && cal.is_present(i)) {
            assert!((g.upper()[i] - cal.upper()[i]).abs() <= 1.5, "A-line {i}: {} vs {}", g.upper()[i], cal.upper()[i]);
            assert!((g.lower()[i] - cal.lower()[i]).abs() <= 2.0, "A-line {i}: {} vs {}", g.lower()[i], cal.lower()[i]);
        }
        if checked == 3 {
            break;
        }
    }
    assert!(checked >= 2, "too few calcium arcs drawn to test");
    // Files are read in name order.
    assert_eq!(load_annotated(&dir, &["calcium"], na, nd).unwrap().len(), checked);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_bad_folder_gives_errors_naming_the_file() {
    let (_tmp, dir) = temp_dir("bad");
    assert!(matches!(load_annotated(&dir, &["lumen"], 64, 64), Err(Error::Annotation { .. })));
    write_json(&dir.join("a.json"), 64, &[("lumen", vec![[10.0, 10.0], [50.0, 10.0], [30.0, 40.0]])]);
    match load_annotated(&dir, &["lumen"], 64, 64) {
        Err(Error::Annotation { file, .. }) => assert!(file.ends_with("a.png"), "{file}"),
        other => panic!("missing image: {other:?}"),
    }
    png::write_gray(dir.join("a.png"), Array2::<u8>::zeros((64, 80)).view(), WriteMode::CreateNew).unwrap();
    match load_annotated(&dir, &["lumen"], 64, 64) {
        Err(Error::Annotation { reason, .. }) => assert!(reason.contains("square"), "{reason}"),
        other => panic!("non-square image: {other:?}"),
    }
    png::write_gray(dir.join("a.png"), Array2::<u8>::zeros((64, 64)).view(), WriteMode::Overwrite).unwrap();
    assert!(load_annotated(&dir, &["lumen"], 64, 64).is_ok());
    // A label the caller did not ask for is an error, not a silently dropped object.
    assert!(matches!(load_annotated(&dir, &["plaque"], 64, 64), Err(Error::Annotation { .. })));
    std::fs::write(dir.join("a.png"), b"not a png").unwrap();
    assert!(matches!(load_annotated(&dir, &["lumen"], 64, 64), Err(Error::Annotation { .. })));
    std::fs::remove_dir_all(&dir).unwrap();
}
