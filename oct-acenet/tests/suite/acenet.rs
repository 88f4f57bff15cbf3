//! ACE-Net: shapes, training, save / load, and the typed errors for bad input and weights.

use oct_core::FrameView;
use std::path::PathBuf;

use burn::prelude::*;
use ndarray::Array2;
use oct_acenet::data::{Sample, Task};
use oct_acenet::learned::{CONFIG_FILE, WEIGHTS_FILE};
use oct_acenet::train::{Batch, Stage, TrainParams, Trainer};
use oct_acenet::{AceNetConfig, AceNetEncoder, Error, SurfaceEncoder};

/// A small network for fast tests: 64 A-lines x 128 depth.
fn tiny(task: Task) -> AceNetConfig {
    AceNetConfig { alines: 64, depth: 128, seam_pad: 8, nx: 16, ..AceNetConfig::small(task.objects()) }
}

/// A fresh path `name` inside a temporary folder that is removed when the guard drops.
fn temp_dir(name: &str) -> (tempfile::TempDir, PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join(name);
    (t, d)
}

fn samples(task: Task, cfg: &AceNetConfig, seed: u64, n: usize) -> Vec<Sample> {
    task.generate_many(cfg.alines, cfg.depth, seed, n).unwrap()
}

#[test]
fn output_matches_the_native_size_for_any_frame_size() {
    let cfg = tiny(Task::Oct);
    let mut net = AceNetEncoder::untrained(cfg.clone(), &Device::flex()).unwrap();
    for (na, nd) in [(64, 128), (100, 77), (832, 512), (13, 300)] {
        let frame = Array2::from_shape_fn((na, nd), |(i, d)| ((i * 7 + d * 3) % 11) as f32 / 11.0);
        let set = net.encode(FrameView::new(frame.view()).unwrap()).unwrap();
        assert_eq!(set.len(), cfg.n_objects());
        assert_eq!(set.n_alines(), na);
        for s in set.surfaces() {
            for i in 0..na {
                assert!(s.upper()[i] >= 0.0 && s.upper()[i] <= s.lower()[i] && s.lower()[i] <= (nd - 1) as f32);
                assert!((0.0..=1.0).contains(&s.presence()[i]));
            }
        }
    }
    assert_eq!(net.objects(), Task::Oct.objects());
}

#[test]
fn a_batch_gives_the_same_result_as_single_frames() {
    let cfg = tiny(Task::Ivus);
    let mut net = AceNetEncoder::untrained(cfg.clone(), &Device::flex()).unwrap();
    let s = samples(Task::Ivus, &cfg, 5, 3);
    let views: Vec<_> = s.iter().map(|x| FrameView::try_from(&x.image).unwrap()).collect();
    let batch = net.encode_batch(&views).unwrap();
    for (x, b) in s.iter().zip(&batch) {
        let one = net.encode(FrameView::new(x.image.view()).unwrap()).unwrap();
        for (p, q) in one.surfaces().iter().zip(b.surfaces()) {
            for i in 0..cfg.alines {
                assert!((p.upper()[i] - q.upper()[i]).abs() < 1e-3);
                assert!((p.presence()[i] - q.presence()[i]).abs() < 1e-5);
            }
        }
    }
}

#[test]
fn training_steps_lower_the_loss_on_a_fixed_batch() {
    let cfg = tiny(Task::Oct);
    let mut tr = Trainer::new(cfg.clone(), TrainParams::default(), &Device::flex(), 3).unwrap();
    let batch = Batch::new(&samples(Task::Oct, &cfg, 11, 4), &cfg, tr.device()).unwrap();
    let first = tr.step(&batch, Stage::Early);
    let mut last = first;
    for k in 0..40 {
        last = tr.step(&batch, if k < 20 { Stage::Early } else { Stage::FineTune });
    }
    assert!(last.total < 0.6 * first.total, "loss {} -> {}", first.total, last.total);
    assert!(last.coord_px < first.coord_px, "coordinate error {} -> {}", first.coord_px, last.coord_px);
    assert!(last.pixel < first.pixel, "pixel loss {} -> {}", first.pixel, last.pixel);
}

#[test]
fn the_early_stage_leaves_the_backbone_to_the_pixel_loss() {
    // With lambda_I = 0 the early stage must not move the backbone at all (the coordinate
    // and presence losses stop at f0), while fine-tuning does. The pixel map is compared in
    // training mode, where BatchNorm uses batch statistics, so only weights matter.
    let cfg = tiny(Task::Oct);
    let params = TrainParams { lambda: [20.0, 10.0, 1.0, 0.0], ..TrainParams::default() };
    let batch_of = |tr: &Trainer| Batch::new(&samples(Task::Oct, &cfg, 21, 2), &cfg, tr.device()).unwrap();
    let pixel_map = |tr: &Trainer, b: &Batch| {
        let out = tr.model.forward(&cfg, b.x.clone(), false, false);
        out.pixel.unwrap().into_data().try_to_vec::<f32>().unwrap()
    };
    let diff = |x: &[f32], y: &[f32]| oct_test_support::max_abs_diff(x, y);
    for (stage, moves) in [(Stage::Early, false), (Stage::FineTune, true)] {
        let mut tr = Trainer::new(cfg.clone(), params.clone(), &Device::flex(), 4).unwrap();
        let batch = batch_of(&tr);
        let before = pixel_map(&tr, &batch);
        for _ in 0..3 {
            tr.step(&batch, stage);
        }
        let d = diff(&before, &pixel_map(&tr, &batch));
        if moves {
            assert!(d > 1e-4, "fine-tuning left the backbone unchanged ({d})");
        } else {
            assert!(d < 1e-6, "the early stage moved the backbone by {d}");
        }
    }
}

#[test]
fn save_then_load_gives_identical_outputs() {
    let cfg = tiny(Task::Ivus);
    let mut tr = Trainer::new(cfg.clone(), TrainParams::default(), &Device::flex(), 5).unwrap();
    let batch = Batch::new(&samples(Task::Ivus, &cfg, 31, 2), &cfg, tr.device()).unwrap();
    tr.step(&batch, Stage::FineTune);
    let mut a = AceNetEncoder::new(cfg.clone(), tr.inference_model(), &Device::flex()).unwrap();
    let (_tmp, dir) = temp_dir("save");
    a.save(&dir, false).unwrap();
    // A second save without overwrite is refused and leaves the files alone.
    let before = std::fs::read(dir.join(WEIGHTS_FILE)).unwrap();
    assert!(matches!(a.save(&dir, false), Err(Error::Model { .. })));
    assert_eq!(std::fs::read(dir.join(WEIGHTS_FILE)).unwrap(), before);
    let mut b = AceNetEncoder::load(&dir, &Device::flex()).unwrap();
    let frame = samples(Task::Ivus, &cfg, 77, 1).remove(0).image;
    let (p, q) = (
        a.encode(FrameView::new(frame.view()).unwrap()).unwrap(),
        b.encode(FrameView::new(frame.view()).unwrap()).unwrap(),
    );
    for (s, t) in p.surfaces().iter().zip(q.surfaces()) {
        assert_eq!(s.upper(), t.upper());
        assert_eq!(s.lower(), t.lower());
        assert_eq!(s.presence(), t.presence());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_model_folders_give_typed_errors() {
    let cfg = tiny(Task::Oct);
    let net = AceNetEncoder::untrained(cfg.clone(), &Device::flex()).unwrap();
    let (_tmp, dir) = temp_dir("bad");
    net.save(&dir, false).unwrap();
    let dev = Device::flex();
    let expect_model = |what: &str| match AceNetEncoder::load(&dir, &dev) {
        Err(Error::Model { path, reason }) => format!("{path}: {reason}"),
        Err(e) => panic!("{what}: wrong error {e}"),
        Ok(_) => panic!("{what}: loaded"),
    };
    // Weights of another configuration: the message names what did not match.
    let mut other = cfg.clone();
    other.nx = 24;
    std::fs::write(dir.join(CONFIG_FILE), serde_json::to_string(&other).unwrap()).unwrap();
    let msg = expect_model("mismatched");
    assert!(msg.contains(WEIGHTS_FILE), "{msg}");
    assert!(msg.contains("tensor `") && msg.contains("the config's network"), "{msg}");
    assert!(!msg.contains("Shape {") && msg.len() < 400, "a Debug dump, not words: {msg}");
    // Malformed and invalid configurations.
    std::fs::write(dir.join(CONFIG_FILE), "{ not json").unwrap();
    assert!(expect_model("malformed").contains("malformed"));
    let mut invalid = cfg.clone();
    invalid.branches = 9;
    std::fs::write(dir.join(CONFIG_FILE), serde_json::to_string(&invalid).unwrap()).unwrap();
    assert!(expect_model("invalid").contains("branches"));
    // Corrupt and truncated weights.
    std::fs::write(dir.join(CONFIG_FILE), serde_json::to_string(&cfg).unwrap()).unwrap();
    let good = std::fs::read(dir.join(WEIGHTS_FILE)).unwrap();
    std::fs::write(dir.join(WEIGHTS_FILE), &good[..good.len() / 2]).unwrap();
    expect_model("truncated");
    std::fs::write(dir.join(WEIGHTS_FILE), vec![0x5Au8; 4096]).unwrap();
    expect_model("garbage");
    // NaN or absurd weights are refused at load, naming the tensor (not blamed later on
    // the frames the network cannot segment).
    for (bad, why) in [(f32::NAN, "non-finite"), (3e38, "3e38")] {
        let mut b = good.clone();
        let n = b.len();
        b[n - 4..].copy_from_slice(&bad.to_le_bytes());
        std::fs::write(dir.join(WEIGHTS_FILE), &b).unwrap();
        let msg = expect_model("poisoned");
        assert!(msg.contains(WEIGHTS_FILE) && msg.contains("tensor `") && msg.contains(why), "{msg}");
    }
    std::fs::remove_file(dir.join(WEIGHTS_FILE)).unwrap();
    assert!(expect_model("missing").contains(WEIGHTS_FILE));
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(matches!(AceNetEncoder::load(&dir, &dev), Err(Error::Model { .. })));
}

#[test]
fn bad_frames_and_configurations_are_refused() {
    let cfg = tiny(Task::Oct);
    let mut net = AceNetEncoder::untrained(cfg.clone(), &Device::flex()).unwrap();
    // Non-finite pixels cannot reach an encoder (FrameView refuses them, oct-core's tests).
    assert!(matches!(
        net.encode(FrameView::new(Array2::<f32>::zeros((4, 128)).view()).unwrap()),
        Err(Error::FrameShape { .. })
    ));
    let (a, b) = (Array2::<f32>::zeros((64, 128)), Array2::<f32>::zeros((64, 100)));
    assert!(matches!(
        net.encode_batch(&[FrameView::new(a.view()).unwrap(), FrameView::new(b.view()).unwrap()]),
        Err(Error::FrameShape { .. })
    ));
    assert!(net.encode_batch(&[]).unwrap().is_empty());
    for bad in [
        AceNetConfig { branches: 0, ..cfg.clone() },
        AceNetConfig { branches: 5, ..cfg.clone() },
        AceNetConfig { depth: 100, ..cfg.clone() },
        AceNetConfig { alines: 60, ..cfg.clone() },
        AceNetConfig { seam_pad: 12, ..cfg.clone() },
        AceNetConfig { nx: 0, ..cfg.clone() },
        AceNetConfig { objects: vec![], ..cfg.clone() },
        AceNetConfig { depth: 64, branches: 4, alines: 128, ..cfg.clone() },
    ] {
        assert!(matches!(bad.check(), Err(Error::Config { .. })), "{bad:?}");
        assert!(AceNetEncoder::untrained(bad, &Device::flex()).is_err());
    }
    // A sample with the wrong number of objects for the network.
    let s = samples(Task::Ivus, &cfg, 1, 1);
    assert!(matches!(Batch::new(&s, &cfg, &Device::flex()), Err(Error::Config { .. })));
}

#[test]
fn ablation_variants_build_and_run() {
    let base = tiny(Task::Ivus);
    for cfg in [
        AceNetConfig { presence: false, ..base.clone() },
        AceNetConfig { branches: 1, ..base.clone() },
        AceNetConfig { backbone: false, ..base.clone() },
        AceNetConfig { auxiliary: false, ..base.clone() },
    ] {
        let mut tr = Trainer::new(cfg.clone(), TrainParams::default(), &Device::flex(), 9).unwrap();
        let batch = Batch::new(&samples(Task::Ivus, &cfg, 41, 2), &cfg, tr.device()).unwrap();
        let parts = tr.step(&batch, Stage::FineTune);
        assert!(parts.total.is_finite());
        assert_eq!(parts.presence == 0.0, !cfg.presence);
        assert_eq!(parts.pixel == 0.0, !cfg.backbone);
        assert_eq!(parts.aux_px == 0.0, !cfg.auxiliary);
        let mut enc = AceNetEncoder::new(cfg.clone(), tr.inference_model(), &Device::flex()).unwrap();
        let set = enc.encode(FrameView::new(samples(Task::Ivus, &cfg, 42, 1)[0].image.view()).unwrap()).unwrap();
        if !cfg.presence {
            assert!(set.surfaces().iter().all(|s| s.presence().iter().all(|&p| p == 1.0)));
        }
    }
}

#[test]
fn folding_batchnorm_keeps_the_outputs() {
    let cfg = tiny(Task::Oct);
    let mut tr = Trainer::new(cfg.clone(), TrainParams::default(), &Device::flex(), 6).unwrap();
    let batch = Batch::new(&samples(Task::Oct, &cfg, 51, 4), &cfg, tr.device()).unwrap();
    for _ in 0..3 {
        tr.step(&batch, Stage::FineTune); // moves the running statistics away from 0 / 1
    }
    let model = tr.inference_model();
    let folded = model.fold_batchnorm();
    let x = Tensor::<4>::from_data(
        TensorData::new(samples(Task::Oct, &cfg, 52, 1)[0].image.iter().copied().collect::<Vec<_>>(), [1, 1, 64, 128]),
        &Device::flex(),
    );
    let a = model.forward(&cfg, x.clone(), false, false);
    let b = folded.forward(&cfg, x, false, false);
    let max_diff = |p: Tensor<3>, q: Tensor<3>| (p - q).abs().max().into_scalar::<f32>();
    assert!(max_diff(a.coords.clone(), b.coords) < 1e-4);
    assert!(max_diff(a.presence.unwrap(), b.presence.unwrap()) < 1e-4);
    assert!(model.num_params() > folded.num_params());
}

/// Fit on 64 x 128 generated OCT frames (the tiny network's own size).
fn tiny_data() -> oct_acenet::fit::TrainingData {
    use oct_acenet::data::{Mixture, Source};
    let mixture = Mixture { sources: vec![Source::Generator], alines: (64, 64), depth: (128, 128) };
    oct_acenet::fit::TrainingData::Generated { task: Task::Oct, mixture }
}

#[test]
fn fit_checkpoints_and_a_resumed_run_continues_where_it_stopped() {
    use oct_acenet::fit::{Budget, FitEvent, FitParams, Progress, TrainingData};
    let cfg = tiny(Task::Oct);
    let data = tiny_data();
    let val = data.validation_set(2).unwrap();
    let plan = |steps| FitParams {
        budget: Budget::steps(steps),
        batch: 2,
        val_every: 2,
        stage1_fraction: 0.5,
        ..FitParams::default()
    };
    let (_t, dir) = temp_dir("ckpt");
    // Both runs start from one initialisation (Burn's seed is global to the backend, and
    // other tests run beside this one).
    let init = Trainer::new(cfg.clone(), TrainParams::default(), &Device::flex(), 9).unwrap().inference_model();
    let start = || Trainer::from_model(cfg.clone(), init.clone(), TrainParams::default(), &Device::flex());
    // 4 steps in one go.
    let mut straight = start();
    let mut validated = Vec::new();
    let (p4, v4) = straight
        .fit(&plan(4), &data, &val, &dir.join("a"), Progress::default(), |e| {
            if let FitEvent::Validated { record, .. } = e {
                validated.push((record.step, record.stage.clone()));
            }
        })
        .unwrap();
    assert_eq!((p4.step, p4.samples), (4, 8));
    assert_eq!(validated, vec![(2, "Early".to_string()), (4, "FineTune".to_string())]);
    assert_eq!(p4.history.len(), 2);
    assert_eq!(v4.dice.len(), cfg.n_objects());
    assert!(v4.dice.iter().all(|d| (0.0..=1.0).contains(d)));
    // 2 steps, stop, resume from the checkpoint for 2 more: the same batches, the same Adam
    // state, so the same network as the straight run.
    let mut first = start();
    let half = FitParams { budget: Budget::steps(2), stage1_fraction: 1.0, ..plan(2) };
    let (p2, _) = first.fit(&half, &data, &val, &dir.join("b"), Progress::default(), |_| {}).unwrap();
    assert_eq!((p2.step, p2.samples), (2, 4));
    drop(first);
    let (mut resumed, progress) = Trainer::resume(&dir.join("b"), TrainParams::default(), &Device::flex()).unwrap();
    // (JSON keeps the f64 scores to the last digit or one off: serde_json parses floats
    // without its float_roundtrip feature.)
    assert_eq!((progress.step, progress.samples, progress.history.len()), (p2.step, p2.samples, 1));
    for (a, b) in progress.history[0].val_mbd.iter().zip(&p2.history[0].val_mbd) {
        assert!((a - b).abs() <= 1e-12 * b.abs());
    }
    assert!(progress.history[0].train_total > 0.0, "the record holds the steps' mean loss");
    assert_eq!(resumed.cfg, cfg);
    let (p, v) = resumed.fit(&plan(4), &data, &val, &dir.join("b"), progress, |_| {}).unwrap();
    assert_eq!((p.step, p.samples, p.history.len()), (4, 8, 2));
    // Trainer::start refuses a checkpoint of another configuration and a model of other
    // objects, and resumes the right one where it stopped.
    {
        use oct_acenet::fit::Start;
        let (params, dev) = (TrainParams::default(), Device::flex());
        let other = AceNetConfig { presence: false, ..cfg.clone() };
        let e = Trainer::start(Start::Resume(&dir.join("b")), other, params.clone(), &dev).err().expect("refused");
        assert!(matches!(e, Error::InvalidParameter { name: "checkpoint", .. }), "{e}");
        // The refusal names the field that differs, in words, not the whole configuration.
        assert!(e.to_string().contains("presence true (asked for false)"), "{e}");
        assert!(!e.to_string().contains("AceNetConfig"), "{e}");
        let (_, at) = Trainer::start(Start::Resume(&dir.join("b")), cfg.clone(), params.clone(), &dev).unwrap();
        assert_eq!(at.step, 4);
        let ivus = AceNetEncoder::shipped(Task::Ivus).unwrap();
        let e = Trainer::start(Start::From(Box::new(ivus)), cfg.clone(), params, &dev).err().expect("refused");
        assert!(matches!(e, Error::InvalidParameter { name: "init", .. }), "{e}");
        assert!(e.to_string().contains("a model of catheter, lumen"), "{e}");
    }
    for (a, b) in v.mbd_px.iter().zip(&v4.mbd_px) {
        assert!((a - b).abs() < 1e-3 * b.abs().max(1.0), "resumed {a} vs straight {b}");
    }
    let x = Tensor::<4>::from_data(
        TensorData::new(val[0].image.iter().copied().collect::<Vec<_>>(), [1, 1, 64, 128]),
        &Device::flex(),
    );
    let ya = straight
        .inference_model()
        .forward(&cfg, x.clone(), false, false)
        .coords
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let yb = resumed.inference_model().forward(&cfg, x, false, false).coords.into_data().try_to_vec::<f32>().unwrap();
    let diff = oct_test_support::max_abs_diff(&ya, &yb);
    assert!(diff < 1e-4, "resumed network differs from the straight one by {diff}");
    // A user's frames instead of generated ones; a broken plan and a missing checkpoint are refused.
    let frames = TrainingData::Frames(samples(Task::Oct, &cfg, 40, 3));
    let mut t = Trainer::new(cfg.clone(), TrainParams::default(), &Device::flex(), 2).unwrap();
    let (p, _) = t.fit(&plan(2), &frames, &val, &dir.join("c"), Progress::default(), |_| {}).unwrap();
    assert_eq!(p.step, 2);
    assert!(frames.validation_set(2).is_err());
    let bad = FitParams { batch: 0, ..plan(2) };
    assert!(matches!(
        t.fit(&bad, &data, &val, &dir.join("d"), Progress::default(), |_| {}),
        Err(Error::InvalidParameter { name: "batch", .. })
    ));
    let none = FitParams { budget: Budget { minutes: None, steps: None }, ..plan(2) };
    assert!(t.fit(&none, &data, &val, &dir.join("d"), Progress::default(), |_| {}).is_err());
    assert!(t.fit(&plan(2), &data, &[], &dir.join("d"), Progress::default(), |_| {}).is_err());
    assert!(Trainer::resume(&dir.join("missing"), TrainParams::default(), &Device::flex()).is_err());
    std::fs::write(dir.join("b").join("progress.json"), "{ not json").unwrap();
    let err = Trainer::resume(&dir.join("b"), TrainParams::default(), &Device::flex()).err().expect("refused");
    assert!(err.to_string().contains("progress.json"), "{err}");
}

/// The checks a training command line relies on: learning rates, the IVUS sources, a data
/// folder without frames; and the manifest and validation summary it writes.
#[test]
fn training_settings_are_checked_and_the_manifest_records_the_run() {
    use oct_acenet::data::{Layout, Mixture, Source};
    use oct_acenet::fit::{FitParams, Manifest, TrainingData, Validation};
    use oct_acenet::labelme::PolarLabels;
    assert!(TrainParams::default().check().is_ok());
    let bad = TrainParams { lr_stage2: 1.5, ..TrainParams::default() };
    assert!(matches!(bad.check(), Err(Error::InvalidParameter { name: "lr_stage2", .. })));
    let nan = TrainParams { lambda: [1.0, f32::NAN, 1.0, 1.0], ..TrainParams::default() };
    assert!(matches!(nan.check(), Err(Error::InvalidParameter { name: "lambda", .. })));
    let phantom = Source::Catheter(oct_core::synth::catheter::Style::Phantom);
    let mixture = Mixture { sources: vec![Source::Generator, phantom], alines: (64, 64), depth: (128, 128) };
    assert!(mixture.check_for(Task::Oct).is_ok());
    assert!(matches!(mixture.check_for(Task::Ivus), Err(Error::InvalidParameter { name: "sources", .. })));
    let said = mixture.check_for(Task::Ivus).unwrap_err().to_string();
    assert!(said.contains("= generator,phantom: "), "names, not Debug: {said}");
    let unordered = Mixture { alines: (90, 80), ..mixture.clone() };
    let said = unordered.check_for(Task::Oct).unwrap_err().to_string();
    assert!(said.contains("A-lines 90:80") && !said.contains("Catheter("), "in words, not Debug: {said}");
    let (_t, dir) = temp_dir("frames");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = tiny(Task::Oct);
    let empty = TrainingData::from_folder(&dir, Task::Oct, Layout::Auto, &PolarLabels::identity(), None, 64, 128);
    assert!(empty.is_err(), "a folder without annotated frames is refused");
    let validation = Validation {
        frames: 3,
        source: "test".into(),
        objects: vec!["sheath".into(), "mucosa".into()],
        jaccard: vec![0.9, 0.8],
        dice: vec![0.95, 0.85],
        mbd_px: vec![1.25, 2.5],
    };
    let text = validation.to_string();
    assert!(text.contains("sheath       JI 0.900  DSC 0.950  MBD 1.25 px") && text.lines().count() == 2, "{text}");
    let partial = Validation { jaccard: vec![], dice: vec![], ..validation.clone() };
    assert!(partial.to_string().contains("annotated-boundary error 2.50 px"));
    let manifest = Manifest {
        command: "train".into(),
        task: "oct".into(),
        git_revision: "abc".into(),
        machine: "test".into(),
        minutes_trained: 1.5,
        steps: 10,
        samples: 80,
        plan: FitParams::default(),
        sources: "generator".into(),
        init: None,
        params: TrainParams::default(),
        parameters: 123,
        config: cfg,
        validation,
    };
    let (_u, out) = temp_dir("model");
    std::fs::create_dir_all(&out).unwrap();
    manifest.write(&out).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(json["steps"], 10);
    assert_eq!(json["validation"]["dice"][1], 0.85);
    assert_eq!(json["config"]["alines"], 64);
    assert!(manifest.write(&out.join("missing")).is_err(), "a folder that does not exist is an error");
}

#[test]
fn a_run_writes_its_model_folder_and_names_its_data() {
    use oct_acenet::Ablation;
    use oct_acenet::data::{Layout, Mixture, Source};
    use oct_acenet::fit::{
        DataSource, FitParams, Holdout, Manifest, Progress, Record, Start, TrainingData, Validation,
    };
    use oct_acenet::labelme::PolarLabels;
    // Every ablation round-trips its name and switches off exactly its own part.
    let full = tiny(Task::Ivus);
    for a in Ablation::ALL {
        assert_eq!(a.name().parse::<Ablation>().unwrap(), a);
        assert_eq!(a.to_string(), a.name());
        let cfg = a.apply(full.clone());
        let changed = [cfg.presence != full.presence, cfg.branches != full.branches, cfg.backbone != full.backbone]
            .into_iter()
            .chain([cfg.auxiliary != full.auxiliary])
            .filter(|&c| c)
            .count();
        assert_eq!(changed, usize::from(a != Ablation::Full), "{a}");
        assert!(cfg.check().is_ok(), "{a} is a valid configuration");
    }
    assert!(matches!("no-head".parse::<Ablation>(), Err(Error::InvalidParameter { name: "ablation", .. })));
    // Bad training settings are refused before a network is built.
    let bad = TrainParams { lr_stage1: -1.0, ..TrainParams::default() };
    let refused = Trainer::start(Start::Fresh { seed: 1 }, full.clone(), bad, &Device::flex());
    assert!(matches!(refused, Err(Error::InvalidParameter { name: "lr_stage1", .. })));

    // Generated data: the mixture is checked for the task, the validation set drawn.
    let phantom = Source::Catheter(oct_core::synth::catheter::Style::Phantom);
    let mixture = Mixture { sources: vec![Source::Generator, phantom], alines: (64, 64), depth: (128, 128) };
    let generated = DataSource::Generated { mixture, validation_frames: 2 };
    let (data, val) = generated.open(Task::Oct, 64, 128).unwrap();
    assert!(matches!(data, TrainingData::Generated { task: Task::Oct, .. }));
    assert_eq!(val.len(), 2);
    assert_eq!(generated.describe("seeds 7.."), "seeds 7.. (generator,phantom)");
    assert!(matches!(generated.open(Task::Ivus, 64, 128), Err(Error::InvalidParameter { name: "sources", .. })));
    let (_t, empty) = temp_dir("frames");
    std::fs::create_dir_all(&empty).unwrap();
    let folder =
        DataSource::Folder { dir: empty.clone(), layout: Layout::Auto, labels: PolarLabels::identity(), holdout: None };
    assert!(folder.open(Task::Oct, 64, 128).is_err(), "a folder without annotated frames is refused");
    assert!(folder.describe("held out").starts_with("held out of "));
    let halves = DataSource::Folder {
        dir: empty.clone(),
        layout: Layout::Auto,
        labels: PolarLabels::identity(),
        holdout: Some(Holdout::parse_alines("0.5:1").unwrap()),
    };
    assert!(Holdout::parse_alines("0.8:0.2").is_err() && Holdout::parse_alines("half").is_err());
    assert!(halves.describe("v").starts_with("A-lines 0.5:1 of the turn of every file of "));

    // The model folder: network, history and manifest, loadable as a model.
    let cfg = tiny(Task::Oct);
    let (trainer, _) =
        Trainer::start(Start::Fresh { seed: 2 }, cfg.clone(), TrainParams::default(), &Device::flex()).unwrap();
    let record = Record {
        step: 100,
        minutes: 1.5,
        stage: "Early".into(),
        train_total: 2.0,
        train_coord_px: 4.0,
        val_coord_px: 3.25,
        val_dice: vec![0.9, 0.8, 0.7, 0.6],
        val_mbd: vec![1.0, 2.0, 3.0, 4.5],
    };
    assert_eq!(record.to_string(), "L_c 3.25 px | Dice 0.900 0.800 0.700 0.600 | MBD 1.00 2.00 3.00 4.50");
    let progress = Progress { step: 100, samples: 800, minutes: 1.5, history: vec![record] };
    let validation = Validation {
        frames: 2,
        source: "test".into(),
        objects: cfg.objects.clone(),
        jaccard: vec![0.5; 4],
        dice: vec![0.6; 4],
        mbd_px: vec![2.0; 4],
    };
    let manifest = Manifest {
        command: "train-acenet --out x".into(),
        ..Manifest::of_run(Task::Oct, &FitParams::default(), &trainer, &progress, validation)
    };
    assert_eq!((manifest.task.as_str(), manifest.steps, manifest.samples), ("oct", 100, 800));
    assert_eq!(manifest.config, cfg);
    assert!(manifest.parameters > 0);
    let (_u, out) = temp_dir("model");
    std::fs::create_dir_all(&out).unwrap();
    trainer.write_model_folder(&out, &progress, &manifest).unwrap();
    let history = std::fs::read_to_string(out.join("history.csv")).unwrap();
    assert_eq!(history.lines().count(), 2, "{history}");
    assert!(history.starts_with("step,minutes,stage") && history.contains(",dice_sheath,mbd_sheath"));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(json["command"], "train-acenet --out x");
    assert_eq!(json["samples"], 800);
    let loaded = AceNetEncoder::load(&out, &Device::flex()).unwrap();
    assert_eq!(loaded.config(), &cfg);
    // A second write replaces the folder's files.
    trainer.write_model_folder(&out, &Progress::default(), &manifest).unwrap();
    assert_eq!(std::fs::read_to_string(out.join("history.csv")).unwrap().lines().count(), 1);
}
