//! The classical path-search encoder against ground truth of synthetic scenes.

use ndarray::{Array2, s};
use oct_acenet::{Error, PathSearchEncoder, PathSearchParams, SurfaceEncoder};
use oct_core::FrameView;
use oct_core::SurfaceSet;
use oct_core::synth::{OctParams, OctScene, ScattererField};

struct Scores {
    sheath_mae: f64,
    tissue_mae: f64,
    presence_agreement: f64,
    compared: usize,
}

fn score(found: &SurfaceSet, truth: &SurfaceSet) -> Scores {
    let (fs, ft) = (found.get("sheath").unwrap(), found.get("tissue").unwrap());
    let (ts, tt) = (truth.get("sheath").unwrap(), truth.get("mucosa").unwrap());
    let n = fs.n_alines();
    let sheath_mae = (0..n).map(|i| (fs.lower()[i] - ts.lower()[i]).abs() as f64).sum::<f64>() / n as f64;
    let both: Vec<usize> = (0..n).filter(|&i| ft.is_present(i) && tt.is_present(i)).collect();
    let tissue_mae =
        both.iter().map(|&i| (ft.upper()[i] - tt.upper()[i]).abs() as f64).sum::<f64>() / both.len().max(1) as f64;
    let agree = (0..n).filter(|&i| ft.is_present(i) == tt.is_present(i)).count();
    Scores { sheath_mae, tissue_mae, presence_agreement: agree as f64 / n as f64, compared: both.len() }
}

#[test]
fn finds_sheath_and_tissue_on_generated_scenes() {
    let mut enc = PathSearchEncoder::new(PathSearchParams::default()).unwrap();
    let mut worst_tissue: f64 = 0.0;
    for (seed, (n, d)) in [(1u64, (256, 256)), (2, (256, 256)), (3, (832, 512)), (4, (512, 256)), (5, (256, 256))] {
        let scene = OctScene::builder(n, d).seed(seed).build().unwrap().render().unwrap();
        let found = enc.encode(FrameView::new(scene.image.view()).unwrap()).unwrap();
        let sc = score(&found, &scene.surfaces);
        eprintln!(
            "seed {seed} {n}x{d}: sheath {:.2} px, tissue {:.2} px on {} A-lines, presence {:.3}",
            sc.sheath_mae, sc.tissue_mae, sc.compared, sc.presence_agreement
        );
        assert!(sc.sheath_mae < 1.5, "seed {seed}: sheath error {:.2} px", sc.sheath_mae);
        assert!(sc.presence_agreement > 0.9, "seed {seed}: presence agreement {:.3}", sc.presence_agreement);
        assert!(sc.compared > n / 2);
        worst_tissue = worst_tissue.max(sc.tissue_mae * 256.0 / d as f64);
    }
    assert!(worst_tissue < 3.0, "tissue surface error {worst_tissue:.2} px (256-px depth scale)");
}

fn flat_scene(n: usize, d: usize, h_m: f64, seed: u64) -> (OctScene, Vec<f64>) {
    let p = OctParams {
        range_m: 5.75e-3,
        sheath_inner_m: 1.55e-3,
        sheath_outer_m: 1.75e-3,
        guide_wire: false,
        ..OctParams::default()
    };
    let scene = OctScene::builder(n, d).params(p).seed(seed).build().unwrap();
    let surface = (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * (i as f64 - n as f64 / 4.0) / n as f64;
            if a.cos() > 1e-6 { (h_m / a.cos()).max(1.75e-3) } else { f64::INFINITY }
        })
        .collect();
    (scene, surface)
}

#[test]
fn contact_arcs_and_gaps_on_a_flat_phantom() {
    let (n, d) = (256, 256);
    let mut enc = PathSearchEncoder::new(PathSearchParams {
        sheath_band: Some((72, 82)),
        tissue_step: 16,
        ..PathSearchParams::default()
    })
    .unwrap();
    for (k, h) in [1.2e-3, 1.6e-3, 2.0e-3, 2.6e-3].into_iter().enumerate() {
        let (scene, surface) = flat_scene(n, d, h, 10 + k as u64);
        let speckle = ScattererField::new(n, d, 20 + k as u64).intensity(0.8, 1.0);
        let img = scene.render_surface(&surface, &speckle, &speckle, 30 + k as u64).unwrap();
        let found = enc.encode(FrameView::new(img.image.view()).unwrap()).unwrap();
        let sc = score(&found, &img.surfaces);
        // Contact A-lines: truth at the sheath; found within the guard of the sheath.
        let truth = img.surfaces.get("mucosa").unwrap();
        let sheath_px = img.surfaces.get("sheath").unwrap().lower()[0];
        let contact_truth: Vec<usize> =
            (0..n).filter(|&i| truth.is_present(i) && truth.upper()[i] <= sheath_px + 0.5).collect();
        let ft = found.get("tissue").unwrap();
        let fs = found.get("sheath").unwrap();
        let hits = contact_truth.iter().filter(|&&i| ft.is_present(i) && ft.upper()[i] - fs.lower()[i] <= 3.5).count();
        // Near the probe (what the tactile state uses) the surface is accurate; on the steep
        // flanks far out the A-line averaging pulls it up a few px.
        let near: Vec<usize> = (0..n).filter(|&i| truth.is_present(i) && truth.upper()[i] < sheath_px + 50.0).collect();
        let near_mae =
            near.iter().map(|&i| (ft.upper()[i] - truth.upper()[i]).abs() as f64).sum::<f64>() / near.len() as f64;
        eprintln!(
            "h {:.1} mm: tissue {:.2} px ({near_mae:.2} px within 50 px of the sheath), presence {:.3}, contact {} of {}",
            h * 1e3,
            sc.tissue_mae,
            sc.presence_agreement,
            hits,
            contact_truth.len()
        );
        // Measured 2.06 px at h 1.2 mm with the noise-normalised encoder (2026-12-14); the
        // earlier fixed-contrast one did 1.4 px here but failed on catheter-style frames.
        assert!(near_mae < 2.5, "h {h}: near tissue error {near_mae:.2} px");
        assert!(sc.tissue_mae < 3.5, "h {h}: tissue error {:.2} px", sc.tissue_mae);
        assert!(sc.presence_agreement > 0.9);
        if !contact_truth.is_empty() {
            assert!(
                hits as f64 >= 0.85 * contact_truth.len() as f64,
                "h {h}: {hits} of {} contact A-lines",
                contact_truth.len()
            );
        } else {
            let false_contacts = (0..n).filter(|&i| ft.is_present(i) && ft.upper()[i] - fs.lower()[i] <= 3.5).count();
            assert!(false_contacts <= 2, "h {h}: {false_contacts} false contact A-lines");
        }
    }
}

#[test]
fn the_path_is_continuous_across_the_seam_and_rotates_with_the_image() {
    let scene = OctScene::builder(256, 256).seed(8).build().unwrap().render().unwrap();
    let mut enc = PathSearchEncoder::new(PathSearchParams::default()).unwrap();
    let a = enc.encode(FrameView::new(scene.image.view()).unwrap()).unwrap();
    let mut rolled = Array2::zeros((256, 256));
    rolled.slice_mut(s![..128, ..]).assign(&scene.image.slice(s![128.., ..]));
    rolled.slice_mut(s![128.., ..]).assign(&scene.image.slice(s![..128, ..]));
    let b = enc.encode(FrameView::new(rolled.view()).unwrap()).unwrap();
    let (ta, tb) = (a.get("tissue").unwrap(), b.get("tissue").unwrap());
    let same = (0..256).filter(|&i| (ta.upper()[(i + 128) % 256] - tb.upper()[i]).abs() <= 1.0).count();
    assert!(same >= 250, "only {same} of 256 A-lines agree after rolling the image");
    let seam = (ta.upper()[0] - ta.upper()[255]).abs();
    assert!(seam <= PathSearchParams::default().tissue_step as f32 || !ta.is_present(0));
}

#[test]
fn refuses_bad_frames_and_parameters() {
    let mut enc = PathSearchEncoder::new(PathSearchParams::default()).unwrap();
    assert!(matches!(
        enc.encode(FrameView::new(Array2::<f32>::zeros((4, 64)).view()).unwrap()),
        Err(Error::FrameShape { .. })
    ));
    let mut banded =
        PathSearchEncoder::new(PathSearchParams { sheath_band: Some((50, 90)), ..PathSearchParams::default() })
            .unwrap();
    assert!(matches!(
        banded.encode(FrameView::new(Array2::<f32>::zeros((64, 64)).view()).unwrap()),
        Err(Error::FrameShape { .. })
    ));
    for bad in [
        PathSearchParams { sheath_band: Some((10, 10)), ..PathSearchParams::default() },
        PathSearchParams { aline_smoothing: 2, ..PathSearchParams::default() },
        PathSearchParams { presence_z: f32::NAN, ..PathSearchParams::default() },
        PathSearchParams { switch_cost: -1.0, ..PathSearchParams::default() },
        PathSearchParams { tissue_step: 0, ..PathSearchParams::default() },
    ] {
        assert!(matches!(PathSearchEncoder::new(bad), Err(Error::InvalidParameter { .. })));
    }
    // A featureless frame: no tissue anywhere.
    let flat = enc.encode(FrameView::new(Array2::<f32>::from_elem((64, 64), 0.2).view()).unwrap()).unwrap();
    assert!((0..64).all(|i| !flat.get("tissue").unwrap().is_present(i)));
}

#[test]
fn metrics_score_the_baseline_sheath_and_penalise_false_presence() {
    use oct_acenet::metrics::{PRESENCE_THRESHOLD, score};
    let scene = OctScene::builder(256, 256).seed(6).build().unwrap().render().unwrap();
    let mut enc = PathSearchEncoder::new(PathSearchParams::default()).unwrap();
    let found = enc.encode(FrameView::new(scene.image.view()).unwrap()).unwrap();
    let truth = SurfaceSet::new(vec![scene.surfaces.get("sheath").unwrap().clone()]).unwrap();
    let s = &score(&found, &truth, 256, PRESENCE_THRESHOLD).unwrap()[0];
    eprintln!("sheath: JI {:.3}, DSC {:.3}, MBD {:.2} px", s.jaccard, s.dice, s.mbd);
    assert!(s.dice > 0.85 && s.jaccard > 0.75 && s.mbd < 1.5, "{s:?}");
    // The tissue surface read as an object present everywhere is penalised on shadowed
    // A-lines, against the same surface with the true presence.
    let mucosa = scene.surfaces.get("mucosa").unwrap();
    let found_tissue = found.get("tissue").unwrap();
    let tissue = oct_core::Surface::new(
        "tissue",
        found_tissue.upper().to_vec(),
        found_tissue.lower().to_vec(),
        mucosa.presence().to_vec(),
    )
    .unwrap();
    let tissue = &tissue;
    let everywhere =
        oct_core::Surface::new("tissue", tissue.upper().to_vec(), tissue.lower().to_vec(), vec![1.0; 256]).unwrap();
    let pred = SurfaceSet::new(vec![tissue.clone()]).unwrap();
    let over = SurfaceSet::new(vec![everywhere]).unwrap();
    let t = SurfaceSet::new(vec![
        oct_core::Surface::new("tissue", mucosa.upper().to_vec(), mucosa.upper().to_vec(), mucosa.presence().to_vec())
            .unwrap(),
    ])
    .unwrap();
    let honest = score(&pred, &t, 256, PRESENCE_THRESHOLD).unwrap()[0].mbd;
    let greedy = score(&over, &t, 256, PRESENCE_THRESHOLD).unwrap()[0].mbd;
    assert!(greedy > honest + 1.0, "false presence must cost: {honest} vs {greedy}");
    assert!(score(&pred, &truth, 256, PRESENCE_THRESHOLD).is_err(), "no `sheath` in the prediction set");
}

/// `sheath_by_geometry` takes the eccentric sheath line, not the brighter catheter band at
/// constant depth next to the probe (the `lab` style of the catheter simulator), where the
/// default band rule takes the band.
#[test]
fn sheath_by_geometry_passes_over_the_catheter_band() {
    use oct_core::synth::catheter::{CatheterParams, CatheterSim, NurdLevel, SceneKind, Style};
    let geometry = PathSearchParams { sheath_by_geometry: true, ..PathSearchParams::default() };
    let (mut by_band, mut by_ring, mut frames) = (0.0, 0.0, 0);
    for seed in 1..=8u64 {
        let p = CatheterParams::from_style(Style::Lab, NurdLevel::None, seed).unwrap();
        if p.scene != SceneKind::Lumen {
            continue;
        }
        let f = CatheterSim::new(p, 416, 385, seed).unwrap().next_frame().unwrap();
        let truth = f.surfaces.get("sheath").unwrap();
        let err = |params: &PathSearchParams| {
            let found = PathSearchEncoder::new(params.clone()).unwrap().encode(FrameView::try_from(&f.image).unwrap());
            let s = found.unwrap();
            let lower = s.get("sheath").unwrap().lower();
            lower.iter().zip(truth.lower()).map(|(a, b)| (a - b).abs() as f64).sum::<f64>() / lower.len() as f64
        };
        let (b, r) = (err(&PathSearchParams::default()), err(&geometry));
        eprintln!("lab seed {seed}: sheath error {b:.1} px by band, {r:.1} px by geometry");
        by_band += b;
        by_ring += r;
        frames += 1;
    }
    assert!(frames >= 3, "only {frames} lumen seeds");
    let (b, r) = (by_band / frames as f64, by_ring / frames as f64);
    eprintln!("mean over {frames} frames: {b:.1} px by band, {r:.1} px by geometry");
    assert!(r < 0.5 * b, "geometry {r:.1} px against band {b:.1} px");
}

/// One annotated frame of a system the defaults fail on (the `lab-phantom` system: a grey
/// band above the sheath, a faint first surface over a saturating reflector): calibrating
/// on half its A-lines fixes the other half and a second frame of the system, and the
/// result is a model folder every `--model` option opens.
#[test]
fn calibrating_on_half_a_frame_fixes_the_other_half_and_other_frames() {
    use oct_acenet::calibrate::{CalibrationGrid, calibrate, score_params};
    use oct_acenet::data::{Sample, Task};
    use oct_core::synth::catheter::Style;
    let frame = |seed| Task::Oct.generate_catheter(512, 384, seed, Style::LabPhantom).unwrap();
    let (train, val) = frame(301).split_alines(0.5, 1.0).unwrap();
    let cal = calibrate(&[train], std::slice::from_ref(&val), &CalibrationGrid::default()).unwrap();
    let (v, d) = (cal.validation.unwrap(), cal.default_validation.unwrap());
    eprintln!("held-out half: calibrated {v} | default {d}; {}", serde_json::to_string(&cal.params).unwrap());
    // Measured 2026-12-24: calibrated 1.29 / 1.31 px / 1.000, default 8.9 / 72 px; the
    // limits are twice the measured errors.
    assert!(v.sheath_px < 2.6 && v.tissue_px < 2.6 && v.presence > 0.95, "calibrated {v}");
    assert!(d.tissue_px > 10.0 * v.tissue_px, "the defaults fail here ({d}), or the test proves nothing");
    let other = frame(302);
    let whole = Sample { supervised_alines: None, ..other.clone() };
    let (on_other, default_other) = (
        score_params(&cal.params, std::slice::from_ref(&whole)).unwrap(),
        score_params(&PathSearchParams::default(), &[whole]).unwrap(),
    );
    eprintln!("another frame: calibrated {on_other} | default {default_other}");
    // Measured: 1.08 / 0.87 px against the defaults' 16.5 / 50.7 px.
    assert!(on_other.sheath_px < 2.2 && on_other.tissue_px < 1.8, "{on_other}");

    #[cfg(feature = "nn")]
    model_folder(&cal, &other);
}

/// The model folder of a calibration: `classical.json` opens as a classical encoder,
/// giving what the parameters give; a broken file is refused naming it.
#[cfg(feature = "nn")]
fn model_folder(cal: &oct_acenet::calibrate::Calibration, other: &oct_acenet::data::Sample) {
    use oct_acenet::ModelSpec;
    use oct_acenet::calibrate::{CLASSICAL_FILE, line_agreement};
    use oct_acenet::metrics::SheathTissue;
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("my-system");
    cal.save(&folder, &serde_json::json!({"test": true}), oct_core::io::WriteMode::CreateNew).unwrap();
    assert!(
        cal.save(&folder, &serde_json::json!({}), oct_core::io::WriteMode::CreateNew).is_err(),
        "no silent replace"
    );
    let spec: ModelSpec = folder.display().to_string().parse().unwrap();
    assert!(!spec.is_learned());
    let mut opened = spec.open(&burn::prelude::Device::flex(), 16).unwrap();
    let view = FrameView::try_from(&other.image).unwrap();
    let got = SheathTissue::from_set(&opened.encode(view).unwrap()).unwrap();
    let direct =
        SheathTissue::from_set(&PathSearchEncoder::new(cal.params.clone()).unwrap().encode(view).unwrap()).unwrap();
    assert_eq!(got, direct);
    assert!(line_agreement(&got, other).unwrap().tissue_px < 4.0);
    assert!(spec.open_acenet(&burn::prelude::Device::flex()).is_err(), "not a network");
    std::fs::write(folder.join(CLASSICAL_FILE), r#"{"edge_windw": 5}"#).unwrap();
    let Err(e) = spec.open(&burn::prelude::Device::flex(), 16) else { panic!("a typo must be refused") };
    assert!(e.to_string().contains(CLASSICAL_FILE) && e.to_string().contains("edge_windw"), "{e}");
    std::fs::write(folder.join(CLASSICAL_FILE), r#"{"edge_window": 0}"#).unwrap();
    assert!(spec.open(&burn::prelude::Device::flex(), 16).is_err(), "out of range");
}
