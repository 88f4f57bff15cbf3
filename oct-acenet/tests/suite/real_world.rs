//! What a lab with real frames relies on: the classical encoder on every catheter-simulator
//! style, the polar LabelMe reader, partial supervision, the appearance augmentation and
//! the quality score.
//!
//! Frames here use seeds `3 << 40 ..`, apart from the seeds the encoder's defaults were
//! chosen on (`acenet-eval --styles --first-seed 12345`) and from the evaluation's.

use oct_core::FrameView;
use std::path::PathBuf;

use ndarray::Array2;
use oct_acenet::data::{Known, Layout, Mixture, Sample, Source, Supervision, Task, load_folder};
use oct_acenet::labelme::{Annotation, PolarLabels, Side, polar_json};
use oct_acenet::metrics::{SheathTissue, agreement};
use oct_acenet::{Error, PathSearchEncoder, PathSearchParams, SurfaceEncoder, quality};
use oct_core::synth::Rng;
use oct_core::synth::catheter::Style;

const SEED: u64 = 3 << 40;

/// A fresh folder `name` inside a temporary folder that is removed when the guard drops.
fn temp_dir(name: &str) -> (tempfile::TempDir, PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join(name);
    std::fs::create_dir_all(&d).unwrap();
    (t, d)
}

fn frames(source: Source, n: usize) -> Vec<Sample> {
    Mixture { sources: vec![source], alines: (512, 832), depth: (384, 640) }.draw_many(Task::Oct, SEED, n).unwrap()
}

#[test]
fn classical_encoder_holds_on_every_style() {
    let mut enc = PathSearchEncoder::new(PathSearchParams::default()).unwrap();
    // Measured 2026-12-24 on these frames (4 per source, seed SEED, 512-832 A-lines x
    // 384-640 depth): sheath px, tissue px, presence. Each is guarded within 2x (the
    // presence on its missing part 1 - p), with a floor of 0.25 px and 0.01 so that a
    // near-zero error does not become a sub-pixel tripwire.
    for (source, sheath, tissue, presence) in [
        (Source::Catheter(Style::Clinical), 1.33, 1.09, 0.998),
        (Source::Catheter(Style::Random), 3.27, 3.05, 0.996),
        (Source::Catheter(Style::Phantom), 0.18, 1.22, 1.000),
        (Source::Catheter(Style::Clean), 0.04, 1.02, 1.000),
        (Source::Generator, 0.81, 0.77, 0.984),
    ] {
        let fs = frames(source, 4);
        let (mut sh, mut ti, mut pr) = (0.0, 0.0, 0.0);
        for f in &fs {
            let found = enc.encode(FrameView::new(f.image.view()).unwrap()).unwrap();
            let a =
                agreement(&SheathTissue::from_set(&found).unwrap(), &SheathTissue::from_set(&f.surfaces).unwrap(), 0.5)
                    .unwrap();
            sh += a.sheath_px / fs.len() as f64;
            ti += a.tissue_px / fs.len() as f64;
            pr += a.presence / fs.len() as f64;
        }
        eprintln!("{source}: sheath {sh:.2} px, tissue {ti:.2} px, presence {pr:.3}");
        let px = |measured: f64| (2.0 * measured).max(measured + 0.25);
        assert!(sh <= px(sheath), "{source}: sheath {sh:.2} px (measured {sheath})");
        assert!(ti <= px(tissue), "{source}: tissue {ti:.2} px (measured {tissue})");
        let missing = f64::max(2.0 * (1.0 - presence), 0.01);
        assert!(1.0 - pr <= missing, "{source}: presence {pr:.3} (measured {presence})");
    }
}

#[test]
fn quality_falls_on_injected_failures() {
    let mut enc = PathSearchEncoder::new(PathSearchParams::default()).unwrap();
    for f in frames(Source::Catheter(Style::Clinical), 2).iter().chain(&frames(Source::Catheter(Style::Random), 2)) {
        let found = enc.encode(FrameView::new(f.image.view()).unwrap()).unwrap();
        let good = SheathTissue::from_set(&found).unwrap();
        let q0 = quality::assess(FrameView::new(f.image.view()).unwrap(), &good).unwrap();
        let depth = f.image.ncols() as f32;
        let mut shifted = good.clone();
        shifted.tissue.iter_mut().for_each(|t| *t = (*t + 30.0).min(depth - 1.0));
        let mut flipped = good.clone();
        flipped.presence.iter_mut().for_each(|p| *p = 1.0 - *p);
        let mut sheath = good.clone();
        sheath.sheath.iter_mut().for_each(|s| *s = (*s - 12.0).max(0.0));
        for (what, bad) in [("tissue +30 px", shifted), ("presence flipped", flipped), ("sheath -12 px", sheath)] {
            let q = quality::assess(FrameView::new(f.image.view()).unwrap(), &bad).unwrap();
            eprintln!("{what}: {:.2} -> {:.2}", q0.score, q.score);
            assert!(q.score < q0.score - 0.15, "{what}: quality {:.2} vs {:.2} of the good result", q.score, q0.score);
        }
        assert!(q0.score > 0.85, "a good result scores {:.2}", q0.score);
    }
    // Shape errors are typed.
    let f = Array2::<f32>::zeros((64, 64));
    let st = SheathTissue { sheath: vec![5.0; 32], tissue: vec![9.0; 32], presence: vec![1.0; 32] };
    assert!(matches!(quality::assess(FrameView::new(f.view()).unwrap(), &st), Err(Error::FrameShape { .. })));
}

/// A polar annotation folder of `n` clinical-style frames, labels `1` / `2`.
fn write_polar_folder(dir: &std::path::Path, fs: &[Sample], embed: bool) {
    for (k, f) in fs.iter().enumerate() {
        let (n, depth) = f.image.dim();
        let img = Array2::from_shape_fn((depth, n), |(d, i)| (f.image[[i, d]].clamp(0.0, 1.0) * 255.0).round() as u8);
        let png = dir.join(format!("f{k}.png"));
        oct_core::io::png::write_gray(&png, img.view(), oct_core::io::WriteMode::CreateNew).unwrap();
        let st = SheathTissue::from_set(&f.surfaces).unwrap();
        let all = vec![true; n];
        let seen: Vec<bool> = st.presence.iter().map(|&p| p >= 0.5).collect();
        let bytes = std::fs::read(&png).unwrap();
        let name = format!("f{k}.png");
        let json = polar_json(
            n,
            depth,
            &[("1", &st.sheath, &all), ("2", &st.tissue, &seen)],
            1,
            if embed { None } else { Some(&name) },
            if embed { Some(&bytes) } else { None },
        );
        if embed {
            std::fs::remove_file(&png).unwrap();
        }
        std::fs::write(dir.join(format!("f{k}.json")), json).unwrap();
    }
}

#[test]
fn polar_labelme_round_trips_with_a_numeric_label_map() {
    let fs = frames(Source::Catheter(Style::Clinical), 2);
    for embed in [false, true] {
        let (_tmp, dir) = temp_dir(if embed { "embedded" } else { "external" });
        write_polar_folder(&dir, &fs, embed);
        let labels = PolarLabels::parse("1=sheath,2=tissue").unwrap();
        let loaded = load_folder(&dir, Task::Oct.objects(), Layout::Auto, &labels, 256, 256).unwrap();
        assert_eq!(loaded.len(), 2);
        for (l, f) in loaded.iter().zip(&fs) {
            assert_eq!(l.image.dim(), f.image.dim(), "polar images keep their native size");
            let px = (l.image[[10, 20]] - f.image[[10, 20]].clamp(0.0, 1.0)).abs();
            assert!(px <= 0.5 / 255.0 + 1e-6, "pixel off by {px}");
            let truth = SheathTissue::from_set(&f.surfaces).unwrap();
            let sheath = l.surfaces.get("sheath").unwrap();
            let mucosa = l.surfaces.get("mucosa").unwrap();
            for i in 0..truth.sheath.len() {
                assert!((sheath.lower()[i] - truth.sheath[i]).abs() < 1e-3);
                let seen = truth.presence[i] >= 0.5;
                // The absent-at-bottom rule: presence is read back from the contour (a
                // surface within the 1.5 px tolerance of the bottom reads as absent).
                if truth.tissue[i] < (f.image.ncols() - 3) as f32 {
                    assert_eq!(mucosa.is_present(i), seen, "A-line {i}");
                }
                if seen && mucosa.is_present(i) {
                    assert!((mucosa.upper()[i] - truth.tissue[i]).abs() < 1e-3);
                }
            }
            let Supervision::Partial(known) = &l.supervision else { panic!("polar annotations are partial") };
            assert_eq!(known[0], Known { upper: false, lower: true, presence: true, region: false });
            assert_eq!(known[1], Known { upper: true, lower: false, presence: true, region: false });
            assert_eq!(known[2], Known::NONE);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn polar_labelme_refuses_malformed_files() {
    let ok = |pts: &str| format!(r#"{{"imageWidth": 40, "imageHeight": 30, "shapes": [{pts}]}}"#);
    let strip = r#"{"label": "1", "points": [[0,5],[39,6]], "shape_type": "linestrip"}"#;
    let labels = PolarLabels::parse("1=sheath,2=tissue").unwrap();
    let a = Annotation::parse(&ok(strip), "a.json").unwrap();
    let b = a.polar_boundaries(&labels, 1.5, "a.json").unwrap();
    assert_eq!((b[0].name.as_str(), b[0].side), ("sheath", Side::Lower));
    assert!((b[0].depth[20] - (5.0 + 20.0 / 39.0)).abs() < 1e-4);
    // A strip that covers half the A-lines, a polygon, an unmapped label.
    let half = r#"{"label": "1", "points": [[0,5],[19,6]], "shape_type": "linestrip"}"#;
    let poly = r#"{"label": "1", "points": [[0,5],[39,6],[20,20]], "shape_type": "polygon"}"#;
    let stray = r#"{"label": "7", "points": [[0,5],[39,6]], "shape_type": "linestrip"}"#;
    for (what, shapes) in [("half", half), ("polygon", poly), ("unmapped", stray)] {
        let a = Annotation::parse(&ok(shapes), "bad.json").unwrap();
        let e = a.polar_boundaries(&labels, 1.5, "bad.json");
        assert!(matches!(&e, Err(Error::Annotation { file, .. }) if file == "bad.json"), "{what}: {e:?}");
    }
    // Two labels that resolve to one boundary.
    let twice = PolarLabels::parse("1=sheath,2=sheath").unwrap();
    let two = format!("{strip}, {}", strip.replace("\"1\"", "\"2\""));
    assert!(Annotation::parse(&ok(&two), "t.json").unwrap().polar_boundaries(&twice, 1.5, "t.json").is_err());
    // Label maps.
    for bad in ["1", "1=sheath:middle", "=sheath", "1=sheath,1=tissue"] {
        assert!(matches!(PolarLabels::parse(bad), Err(Error::InvalidParameter { .. })), "{bad}");
    }
    // Images: bad base64, not a PNG, missing file, wrong size.
    let (_tmp, dir) = temp_dir("badimg");
    let json = dir.join("x.json");
    for data in [r#""imageData": "@@@""#, r#""imageData": "aGVsbG8=""#, r#""imagePath": "missing.png""#] {
        let text = format!(r#"{{"imageWidth": 40, "imageHeight": 30, {data}, "shapes": [{strip}]}}"#);
        let a = Annotation::parse(&text, "x.json").unwrap();
        assert!(matches!(a.image(&json), Err(Error::Annotation { .. })), "{data}");
    }
    let img = Array2::<u8>::zeros((10, 10));
    oct_core::io::png::write_gray(dir.join("small.png"), img.view(), oct_core::io::WriteMode::CreateNew).unwrap();
    let text = format!(r#"{{"imageWidth": 40, "imageHeight": 30, "imagePath": "small.png", "shapes": [{strip}]}}"#);
    let e = Annotation::parse(&text, "x.json").unwrap().image(&json);
    assert!(matches!(&e, Err(Error::Annotation { reason, .. }) if reason.contains("10 x 10")), "{e:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn partial_supervision_weights_only_what_is_known() {
    use burn::prelude::*;
    use oct_acenet::AceNetConfig;
    use oct_acenet::train::Batch;
    let mut s = frames(Source::Catheter(Style::Clinical), 1).pop().unwrap();
    s.supervision = Supervision::Partial(vec![
        Known { upper: false, lower: true, presence: true, region: false },
        Known { upper: true, lower: false, presence: true, region: false },
        Known::NONE,
        Known::NONE,
    ]);
    let cfg = AceNetConfig::small(Task::Oct.objects());
    let b = Batch::new(&[s], &cfg, &Device::flex()).unwrap();
    let a = cfg.alines;
    let cw: Vec<f32> = b.coord_w.into_data().try_to_vec::<f32>().unwrap();
    let pw: Vec<f32> = b.presence_w.into_data().try_to_vec::<f32>().unwrap();
    let mw: Vec<f32> = b.mask_w.into_data().try_to_vec::<f32>().unwrap();
    let sum = |v: &[f32]| v.iter().sum::<f32>();
    // Rows: sheath upper, sheath lower, mucosa upper, mucosa lower, ...
    assert_eq!(sum(&cw[0..a]), 0.0);
    assert!(sum(&cw[a..2 * a]) > 0.9 * a as f32);
    assert!(sum(&cw[2 * a..3 * a]) > 0.0);
    assert_eq!(sum(&cw[3 * a..]), 0.0);
    assert_eq!(sum(&pw[..2 * a]), 2.0 * a as f32);
    assert_eq!(sum(&pw[2 * a..]), 0.0);
    assert_eq!(sum(&mw), 0.0, "no region is known, so no pixel loss");
}

#[test]
fn appearance_augmentation_keeps_geometry_and_range() {
    let s = frames(Source::Catheter(Style::Random), 1).pop().unwrap();
    let mut changed = 0;
    for k in 0..8 {
        let a = s.clone().augment_appearance(&mut Rng::new(k));
        assert_eq!(a.image.dim(), s.image.dim());
        assert!(a.image.iter().all(|v| (0.0..=1.0).contains(v)));
        assert_eq!(a.surfaces, s.surfaces);
        changed += usize::from(a.image != s.image);
    }
    assert!(changed >= 6, "only {changed} of 8 draws changed the image");
    assert_eq!(
        Source::parse_list("generator, clinical").unwrap(),
        vec![Source::Generator, Source::Catheter(Style::Clinical)]
    );
    assert!(Source::parse_list("generator,real").is_err());
    assert!(Source::parse_list("").is_err());
}

#[test]
fn fine_tuning_on_a_few_annotated_frames_lowers_the_error_on_unannotated_ones() {
    use burn::prelude::*;
    use oct_acenet::AceNetEncoder;
    use oct_acenet::train::{Batch, Stage, TrainParams, Trainer};
    // The lab's 4 annotated frames (sheath + tissue contours on polar images) and 4 it
    // never annotated, all clinical style.
    let all = Mixture { sources: vec![Source::Catheter(Style::Clinical)], alines: (512, 640), depth: (384, 448) }
        .draw_many(Task::Oct, SEED + 100, 8)
        .unwrap();
    let (annotated, unseen) = all.split_at(4);
    let (_tmp, dir) = temp_dir("finetune");
    write_polar_folder(&dir, annotated, false);
    let labels = PolarLabels::parse("1=sheath,2=tissue").unwrap();
    let train = load_folder(&dir, Task::Oct.objects(), Layout::Polar, &labels, 256, 256).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    let error = |enc: &mut AceNetEncoder| {
        unseen
            .iter()
            .map(|f| {
                let p = SheathTissue::from_set(&enc.encode(FrameView::new(f.image.view()).unwrap()).unwrap()).unwrap();
                let a = agreement(&p, &SheathTissue::from_set(&f.surfaces).unwrap(), 0.6).unwrap();
                a.sheath_px + a.tissue_px
            })
            .sum::<f64>()
            / unseen.len() as f64
    };
    let mut shipped = AceNetEncoder::shipped(Task::Oct).unwrap();
    let before = error(&mut shipped);
    let params = TrainParams { lr_stage2: 1e-3, ..TrainParams::default() };
    let cfg = shipped.config().clone();
    let mut t = Trainer::from_model(cfg.clone(), shipped.model().clone(), params, &Device::flex());
    let mut rng = Rng::new(5);
    for _ in 0..40 {
        let batch: Vec<Sample> =
            (0..4).map(|_| train[rng.below(train.len())].clone().augment(&mut rng).unwrap()).collect();
        t.step(&Batch::new(&batch, &cfg, t.device()).unwrap(), Stage::FineTune);
    }
    let mut tuned = AceNetEncoder::new(cfg, t.inference_model(), &Device::flex()).unwrap();
    let after = error(&mut tuned);
    eprintln!("sheath + tissue error on 4 unannotated frames: {before:.1} px -> {after:.1} px");
    assert!(after < 0.6 * before, "fine-tuning: {before:.1} px -> {after:.1} px");
}

#[test]
fn the_guided_search_follows_a_good_prior_and_refuses_bad_ones() {
    use oct_acenet::GuidedEncoder;
    // Guided by the classical result itself, the search lands where the free one did.
    let mut free = PathSearchEncoder::new(PathSearchParams::default()).unwrap();
    let mut guided = GuidedEncoder::new(
        PathSearchEncoder::new(PathSearchParams::default()).unwrap(),
        PathSearchParams::default(),
        12,
    )
    .unwrap();
    for f in frames(Source::Catheter(Style::Clinical), 2) {
        let a = SheathTissue::from_set(&free.encode(FrameView::new(f.image.view()).unwrap()).unwrap()).unwrap();
        let b = SheathTissue::from_set(&guided.encode(FrameView::new(f.image.view()).unwrap()).unwrap()).unwrap();
        let d = agreement(&b, &a, 0.5).unwrap();
        assert!(d.sheath_px < 0.5 && d.tissue_px < 1.0 && d.presence > 0.98, "{d:?}");
    }
    // A prior shifted 40 px off the sheath: the corridor keeps the search away from the
    // true boundary, which the quality score then reports.
    let f = frames(Source::Catheter(Style::Clinical), 1).pop().unwrap();
    let mut prior = SheathTissue::from_set(&free.encode(FrameView::new(f.image.view()).unwrap()).unwrap()).unwrap();
    let q_good = quality::assess(FrameView::new(f.image.view()).unwrap(), &prior).unwrap().score;
    prior.sheath.iter_mut().for_each(|s| *s += 40.0);
    let off = free.encode_guided(FrameView::new(f.image.view()).unwrap(), &prior, 8).unwrap();
    let q_off =
        quality::assess(FrameView::new(f.image.view()).unwrap(), &SheathTissue::from_set(&off).unwrap()).unwrap().score;
    assert!(q_off < q_good - 0.15, "quality {q_off:.2} against {q_good:.2}");
    // Typed errors.
    assert!(matches!(
        GuidedEncoder::new(free.clone(), PathSearchParams::default(), 0),
        Err(Error::InvalidParameter { .. })
    ));
    let short = SheathTissue { sheath: vec![10.0; 3], tissue: vec![20.0; 3], presence: vec![1.0; 3] };
    assert!(matches!(
        free.encode_guided(FrameView::new(f.image.view()).unwrap(), &short, 8),
        Err(Error::FrameShape { .. })
    ));
}

#[test]
fn labelme_points_on_and_past_the_edge_are_clamped_and_past_the_bottom_mean_absent() {
    // The thesis' own file drags a contour to row 785 of a 770-row image, and points past
    // the left and right edges: a 40 x 30 polar image here.
    let json = r#"{"imageWidth": 40, "imageHeight": 30, "shapes": [
        {"label": "1", "points": [[-3,5],[43,6]], "shape_type": "linestrip"},
        {"label": "2", "points": [[-2,10],[20,10],[25,35],[44,36]], "shape_type": "linestrip"}]}"#;
    let a = Annotation::parse(json, "edge.json").unwrap();
    assert!(
        a.shapes.iter().flat_map(|s| &s.points).all(|p| (0.0..=39.0).contains(&p[0]) && (0.0..=29.0).contains(&p[1]))
    );
    let b = a.polar_boundaries(&PolarLabels::parse("1=sheath,2=tissue").unwrap(), 1.5, "edge.json").unwrap();
    let tissue = b.iter().find(|x| x.name == "tissue").unwrap();
    assert!(tissue.present[..=20].iter().all(|&p| p), "above the bottom: present");
    assert!(tissue.present[25..].iter().all(|&p| !p), "dragged past the bottom: absent");
    assert!(b[0].present.iter().all(|&p| p) && b[0].depth.iter().all(|d| (5.0..=6.0).contains(d)));
    // Far outside (more than one image size past the edge) is a coordinate error, named.
    let far = json.replace("[44,36]", "[44,3600]");
    let e = Annotation::parse(&far, "far.json").unwrap_err().to_string();
    assert!(e.contains("far.json") && e.contains("far outside"), "{e}");
    assert!(Annotation::parse(&json.replace("[44,36]", "[44,NaN]"), "nan.json").is_err());
}

#[test]
fn an_a_line_hold_out_lets_one_frame_train_and_validate() {
    use burn::prelude::*;
    use oct_acenet::AceNetConfig;
    use oct_acenet::data::{Holdout, hold_out};
    use oct_acenet::train::Batch;
    let s = frames(Source::Catheter(Style::Clinical), 1).pop().unwrap();
    let n = s.image.nrows();
    let (train, val) = hold_out(vec![s.clone()], None).unwrap();
    assert_eq!((train.len(), val.len()), (1, 1), "one file: the default holds A-lines out, not the file");
    let (t, v) = (&train[0], &val[0]);
    for i in 0..n {
        assert_ne!(t.supervises(i), v.supervises(i), "A-line {i}: in exactly one of the two");
        assert_eq!(v.supervises(i), i >= (0.75 * n as f64).round() as usize, "A-line {i}");
    }
    // The held-out A-lines carry no weight in training, the others all of it.
    let cfg = AceNetConfig::small(Task::Oct.objects());
    let a = cfg.alines;
    let weights = |s: &Sample| {
        let b = Batch::new(std::slice::from_ref(s), &cfg, &Device::flex()).unwrap();
        let cw: Vec<f32> = b.coord_w.into_data().try_to_vec::<f32>().unwrap();
        let pw: Vec<f32> = b.presence_w.into_data().try_to_vec::<f32>().unwrap();
        let mw: Vec<f32> = b.mask_w.into_data().try_to_vec::<f32>().unwrap();
        (cw, pw, mw)
    };
    let (cw, pw, mw) = weights(t);
    let tail = (3 * a / 4 + 1)..a;
    assert!(tail.clone().all(|i| cw[a + i] == 0.0 && pw[i] == 0.0), "sheath lower / presence on held-out A-lines");
    let dh = cfg.depth / 2;
    assert!(tail.clone().all(|i| mw[i * dh..(i + 1) * dh].iter().all(|&w| w == 0.0)), "no pixel loss there");
    assert!((0..3 * a / 4 - 1).all(|i| pw[i] == 1.0));
    let (cw_v, _, _) = weights(v);
    assert!(tail.clone().any(|i| cw_v[a + i] > 0.0) && (0..a / 2).all(|i| cw_v[a + i] == 0.0));
    // A circular shift moves the mask with the image.
    let shifted = t.clone().augment(&mut Rng::new(3)).unwrap();
    assert_eq!(
        shifted.supervised_alines.as_ref().unwrap().iter().filter(|&&m| m).count(),
        (0..n).filter(|&i| t.supervises(i)).count()
    );
    // Ranges that leave nothing on one side, or are not FROM < TO in [0, 1], are refused.
    for (from, to) in [(0.0, 1.0), (0.5, 0.5), (-0.1, 0.5), (0.5, 1.2), (0.999, 1.0)] {
        assert!(s.clone().split_alines(from, to).is_err(), "{from}:{to}");
    }
    assert_eq!(Holdout::parse_alines("0.25:0.5").unwrap(), Holdout::Alines { from: 0.25, to: 0.5 });
}

#[test]
fn the_ordering_term_penalises_an_upper_boundary_below_the_lower() {
    use burn::prelude::*;
    use oct_acenet::AceNetConfig;
    use oct_acenet::net::AceNetOutput;
    use oct_acenet::train::{Batch, TrainParams, losses};
    // A partial annotation trains the sheath's outer line only; the untrained inner line
    // must not drift below it (the decoder sorts the two, which would swap them).
    let s = frames(Source::Catheter(Style::Clinical), 1).pop().unwrap();
    let cfg = AceNetConfig::small(Task::Oct.objects());
    let (n, a, d) = (cfg.n_objects(), cfg.alines, cfg.depth as f32);
    let batch = Batch::new(&[s], &cfg, &Device::flex()).unwrap();
    let out = |upper: f32, lower: f32| {
        let v: Vec<f32> = (0..2 * n).flat_map(|r| vec![if r % 2 == 0 { upper } else { lower }; a]).collect();
        AceNetOutput {
            coords: Tensor::<3>::from_data(TensorData::new(v, [1, 2 * n, a]), &Device::flex()),
            presence: None,
            pixel: None,
            auxiliary: Vec::new(),
        }
    };
    let p = TrainParams::default();
    let (_, crossed) = losses(&out(0.6, 0.5), &batch, &cfg, &p);
    let (_, ordered) = losses(&out(0.4, 0.5), &batch, &cfg, &p);
    assert!((crossed.order_px - 0.1 * d).abs() < 1e-3 * d, "{}", crossed.order_px);
    assert_eq!(ordered.order_px, 0.0);
    assert!(crossed.total > ordered.total);
}

#[test]
fn pseudo_labels_keep_the_teachers_confident_frames_and_drop_the_rest() {
    use oct_acenet::data::pseudo_label;
    let good = frames(Source::Catheter(Style::Clinical), 2);
    // A frame of pure speckle-free noise: nothing a sheath or a surface could be.
    let mut rng = Rng::new(9);
    let noise = Array2::from_shape_fn((512, 384), |_| rng.uniform() as f32 * 0.2);
    let views = vec![good[0].image.view(), noise.view(), good[1].image.view()];
    let mut teacher = PathSearchEncoder::new(PathSearchParams::default()).unwrap();
    let pl = pseudo_label(&views, &mut teacher, Task::Oct.objects(), 0.7).unwrap();
    let kept: Vec<usize> = pl.kept.iter().map(|k| k.0).collect();
    assert_eq!(kept, vec![0, 2], "kept {:?}, dropped {:?}", pl.kept, pl.dropped);
    assert_eq!(pl.dropped.len(), 1);
    assert!(pl.dropped[0].1.unwrap() < 0.7);
    // The kept frames supervise the sheath's outer line and the tissue surface only, with
    // the teacher's values.
    let s = &pl.samples[1];
    let Supervision::Partial(known) = &s.supervision else { panic!("pseudo-labels are partial") };
    assert_eq!(known[0], Known { upper: false, lower: true, presence: true, region: false });
    assert_eq!(known[1], Known { upper: true, lower: false, presence: true, region: false });
    assert_eq!(known[2], Known::NONE);
    let direct = SheathTissue::from_set(&teacher.encode(FrameView::new(views[2]).unwrap()).unwrap()).unwrap();
    assert_eq!(s.surfaces.get("sheath").unwrap().lower(), &direct.sheath[..]);
    let a = agreement(
        &SheathTissue::from_set(&s.surfaces).unwrap(),
        &SheathTissue::from_set(&good[1].surfaces).unwrap(),
        0.6,
    )
    .unwrap();
    assert!(a.sheath_px < 3.0 && a.tissue_px < 3.0, "a confident clinical frame is a good label: {a:?}");
    // Every frame is dropped at a threshold no result reaches; bad thresholds are refused.
    assert!(pseudo_label(&views, &mut teacher, Task::Oct.objects(), 1.0).unwrap().samples.is_empty());
    assert!(pseudo_label(&views, &mut teacher, Task::Oct.objects(), 1.5).is_err());
    assert!(pseudo_label(&views, &mut teacher, Task::Ivus.objects(), 0.7).is_err(), "IVUS has no sheath");
}

/// The default segmentation (`ModelSpec::default_oct()`, what `oct-segment` and the
/// Python `Segmenter` use) is the one that scores best on held-out frames: on clinical-
/// style frames at the native 832 x 512 the classical encoder beats the shipped ACE-Net
/// (docs/acenet.md: 1.5 / 1.3 px against 9.3 / 67.8 px over 24 frames).
#[test]
fn the_default_encoder_beats_the_shipped_network_on_held_out_frames() {
    use oct_acenet::ModelSpec;
    let fs = Mixture { sources: vec![Source::Catheter(Style::Clinical)], alines: (832, 832), depth: (512, 512) }
        .draw_many(Task::Oct, SEED + 200, 2)
        .unwrap();
    let device = burn::prelude::Device::flex();
    let error = |spec: &ModelSpec| {
        let mut enc = spec.open(&device, 16).unwrap();
        fs.iter()
            .map(|f| {
                let found = enc.encode(FrameView::new(f.image.view()).unwrap()).unwrap();
                let a = agreement(
                    &SheathTissue::from_set(&found).unwrap(),
                    &SheathTissue::from_set(&f.surfaces).unwrap(),
                    0.6,
                )
                .unwrap();
                a.sheath_px + a.tissue_px
            })
            .sum::<f64>()
            / fs.len() as f64
    };
    let default = ModelSpec::default_oct();
    assert_eq!(default, ModelSpec::Classical);
    let (ours, net) = (error(&default), error(&"oct".parse().unwrap()));
    eprintln!("sheath + tissue error: default {ours:.1} px, shipped ACE-Net {net:.1} px");
    // Measured 2026-12-24 on these two frames: 2.9 px against 74.0 px; the limits are
    // twice the default's error, and a quarter of the network's.
    assert!(ours < 5.8 && ours < 0.25 * net, "default {ours:.1} px, ACE-Net {net:.1} px");
}
