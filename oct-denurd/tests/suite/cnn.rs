//! The learned branches: shapes, training, weights I/O, shipped accuracy, bad input.

use burn::prelude::*;
use ndarray::Array2;
use oct_core::FrameView;
use oct_core::synth::nurd::{NurdGenerator, VideoMode, warp_pair};
use oct_core::synth::{NurdParams, OctParams, OctScene, Rng};
use oct_core::{WarpVector, metrics::warp_mse};
use oct_denurd::cnn::nets::{RotationNetConfig, WarpNetConfig};
use oct_denurd::cnn::train::{self, Branch, DataParams, Samples, Schedule, Trainee};
use oct_denurd::cnn::{CnnRotationEstimator, CnnWarpEstimator, ModelConfig, save_model};
use oct_denurd::{
    CorrelationMatrix, CorrelationParams, Correlator, Error, FastCorrelator, RotationEstimator, RotationInput,
    Stabilizer, WarpEstimator,
};
use proptest::prelude::*;

/// A fresh path `name` inside a temporary folder that is removed when the guard drops.
fn tmp(name: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join(name);
    (t, d)
}

fn random_matrix(n: usize, w: usize, seed: u64) -> CorrelationMatrix {
    let mut rng = Rng::new(seed);
    let values = Array2::from_shape_fn((n, w), |_| rng.range(-1.0, 1.0) as f32);
    CorrelationMatrix::new(values, CorrelationParams { window: w, ..Default::default() }).unwrap()
}

fn untrained_warp() -> CnnWarpEstimator {
    let cfg = WarpNetConfig::default();
    CnnWarpEstimator::new(cfg, cfg.init(&Device::flex()).unwrap()).unwrap()
}

fn correlator() -> FastCorrelator {
    FastCorrelator::new(CorrelationParams { normalize_rows: true, ..Default::default() }).unwrap()
}

#[test]
fn warp_shapes_for_any_number_of_alines() {
    let mut est = untrained_warp();
    for n in [5, 37, 256, 501, 832, 1001] {
        let e = est.estimate(&random_matrix(n, 64, n as u64)).unwrap();
        assert_eq!(e.warp.len(), n, "n = {n}");
        assert!(e.warp.as_slice().iter().all(|v| v.is_finite() && v.abs() <= 32.0));
        assert!((-1.0..=1.0).contains(&e.quality));
    }
}

#[test]
fn rotation_shapes_for_any_number_of_alines() {
    let cfg = RotationNetConfig::default();
    for (n, d) in [(37, 40), (500, 256), (832, 512)] {
        let mut est = CnnRotationEstimator::new(cfg, cfg.init(&Device::flex()).unwrap()).unwrap();
        let scene = OctScene::builder(n, d).seed(5).build().unwrap();
        let rendered = scene.render().unwrap();
        let img = &rendered.image;
        let r = est
            .estimate(&RotationInput {
                newest: FrameView::new(img.view()).unwrap(),
                previous_corrected: None,
                reference: FrameView::new(img.view()).unwrap(),
            })
            .unwrap();
        assert!(r.rotation.is_finite() && r.rotation.abs() <= n as f32 / 2.0, "n = {n}: {r:?}");
        assert!(r.band.1 <= d);
    }
}

#[test]
fn the_warp_network_is_equivariant_to_circular_shifts_by_four() {
    let mut est = untrained_warp();
    let m = random_matrix(128, 64, 9);
    let base = est.estimate(&m).unwrap();
    for s in [4usize, 20, 64] {
        let rolled = Array2::from_shape_fn((128, 64), |(i, j)| m.values()[[(i + s) % 128, j]]);
        let rolled = CorrelationMatrix::new(rolled, m.params()).unwrap();
        let e = est.estimate(&rolled).unwrap();
        for i in 0..128 {
            let (a, b) = (e.warp.as_slice()[i], base.warp.as_slice()[(i + s) % 128]);
            assert!((a - b).abs() < 1e-3, "shift {s}, row {i}: {a} vs {b}");
        }
    }
}

fn small_spec() -> DataParams {
    DataParams { alines: 128, depth: 96, frames: 3, warp_crop: 64, ..DataParams::default() }
}

#[test]
fn a_training_step_lowers_the_loss_on_a_fixed_batch() {
    let device = Device::flex().autodiff();
    let spec = small_spec();
    let wcfg = WarpNetConfig { width1: 4, width2: 2, ..Default::default() };
    let samples = Samples::A(train::warp_set(&spec, &wcfg, 77, 0, 2, 2).unwrap());
    let stage = Schedule::table_2_1(Branch::A).stages[0];
    // Seeded, so the run is the same on every machine (initialisations 0 to 15 all reach
    // below 0.56 of the first loss on both branches; a random one once stopped at 0.88).
    let mut t = Trainee::A(wcfg, wcfg.init_seeded(&device, 0).unwrap());
    let mut opt = train::optimizer();
    let first = t.step(&mut opt, &samples, &stage, &device).unwrap();
    let mut last = first;
    for _ in 0..25 {
        last = t.step(&mut opt, &samples, &stage, &device).unwrap();
    }
    assert!(last.total < 0.7 * first.total, "A: {first:?} -> {last:?}");

    let rcfg = RotationNetConfig { features: 4, width: 8, ..Default::default() };
    let samples = Samples::B(train::rotation_set(&spec, &rcfg, 78, 0, 3, 0.0).unwrap());
    let stage = Schedule::table_2_1(Branch::B).stages[0];
    let mut t = Trainee::B(rcfg, rcfg.init_seeded(&device, 0).unwrap());
    let mut opt = train::optimizer();
    let first = t.step(&mut opt, &samples, &stage, &device).unwrap();
    let mut last = first;
    for _ in 0..25 {
        last = t.step(&mut opt, &samples, &stage, &device).unwrap();
    }
    assert!(last.total < 0.7 * first.total, "B: {first:?} -> {last:?}");
}

#[test]
fn a_seed_gives_one_network_while_other_threads_initialise() {
    // Burn's generator is global and layers draw on first use: without the shared section
    // and the drawing of every parameter inside it, the other thread's networks would draw
    // between `seed` and the seeded network's draws.
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let cfg = WarpNetConfig { width1: 4, width2: 2, ..Default::default() };
    let rcfg = RotationNetConfig { features: 4, width: 8, ..Default::default() };
    let m = random_matrix(64, 64, 3);
    let (stop, drawn) = (std::sync::Arc::new(AtomicBool::new(false)), std::sync::Arc::new(AtomicUsize::new(0)));
    let busy = {
        let (stop, drawn) = (stop.clone(), drawn.clone());
        std::thread::spawn(move || {
            let m = random_matrix(64, 64, 4);
            while !stop.load(Ordering::Relaxed) {
                let net = cfg.init(&Device::flex()).unwrap();
                CnnWarpEstimator::new(cfg, net).unwrap().estimate(&m).unwrap();
                rcfg.init(&Device::flex()).unwrap();
                drawn.fetch_add(1, Ordering::Relaxed);
            }
        })
    };
    let warp = |k: usize| {
        let net = cfg.init_seeded(&Device::flex(), 10 + k as u64 % 2).unwrap();
        CnnWarpEstimator::new(cfg, net).unwrap().estimate(&m).unwrap().warp
    };
    // Seeded networks until the other thread has built a few meanwhile.
    let mut runs = vec![warp(0)];
    let before = drawn.load(Ordering::Relaxed);
    while runs.len() < 6 || drawn.load(Ordering::Relaxed) < before + 4 {
        runs.push(warp(runs.len()));
        assert!(runs.len() < 10_000, "the other thread never initialised");
    }
    stop.store(true, Ordering::Relaxed);
    busy.join().unwrap();
    for (k, w) in runs.iter().enumerate() {
        assert_eq!(w, &runs[k % 2], "seed {}, run {k}", 10 + k % 2);
    }
    assert_ne!(runs[0], runs[1], "two seeds gave one network");
}

#[test]
fn save_then_load_gives_identical_outputs() {
    let dev = Device::flex();
    let cfg = WarpNetConfig::default();
    let net = cfg.init(&dev).unwrap();
    let (_tmp, dir) = tmp("save-load");
    save_model(&ModelConfig::Warp(cfg), &net, &dir.join("warp"), false).unwrap();
    // Not overwritten without asking.
    assert!(matches!(save_model(&ModelConfig::Warp(cfg), &net, &dir.join("warp"), false), Err(Error::Model { .. })));
    let m = random_matrix(300, 64, 4);
    let a = CnnWarpEstimator::new(cfg, net).unwrap().estimate(&m).unwrap();
    let b = CnnWarpEstimator::load(dir.join("warp"), &dev).unwrap().estimate(&m).unwrap();
    assert_eq!(a, b);

    let rcfg = RotationNetConfig::default();
    let rnet = rcfg.init(&dev).unwrap();
    save_model(&ModelConfig::Rotation(rcfg), &rnet, &dir.join("rotation"), false).unwrap();
    let scene = OctScene::builder(200, 128).seed(2).build().unwrap();
    let image = scene.render().unwrap().image;
    let moved = oct_core::warp::rotate(image.view(), 3.0).unwrap();
    let input = RotationInput {
        newest: FrameView::new(moved.view()).unwrap(),
        previous_corrected: None,
        reference: FrameView::new(image.view()).unwrap(),
    };
    let ra = CnnRotationEstimator::new(rcfg, rnet).unwrap().estimate(&input).unwrap();
    let rb = CnnRotationEstimator::load(dir.join("rotation"), &dev).unwrap().estimate(&input).unwrap();
    assert_eq!(ra, rb);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_weights_give_typed_errors_naming_the_problem() {
    let dev = Device::flex();
    let cfg = WarpNetConfig::default();
    let (_tmp, dir) = tmp("bad");
    let good = dir.join("warp");
    save_model(&ModelConfig::Warp(cfg), &cfg.init(&dev).unwrap(), &good, false).unwrap();
    let msg = |r: Result<CnnWarpEstimator, Error>| match r {
        Err(Error::Model { path, reason }) => format!("{path}: {reason}"),
        Err(e) => panic!("expected Error::Model, got {e}"),
        Ok(_) => panic!("expected an error"),
    };
    // Missing folder.
    assert!(msg(CnnWarpEstimator::load(dir.join("nothing"), &dev)).contains("config.json"));
    // Truncated weights.
    let trunc = dir.join("trunc");
    std::fs::create_dir_all(&trunc).unwrap();
    std::fs::copy(good.join("config.json"), trunc.join("config.json")).unwrap();
    let bytes = std::fs::read(good.join("model.bpk")).unwrap();
    std::fs::write(trunc.join("model.bpk"), &bytes[..bytes.len() / 2]).unwrap();
    assert!(msg(CnnWarpEstimator::load(&trunc, &dev)).contains("model.bpk"));
    // Weights of another size.
    let other = dir.join("other");
    let big = WarpNetConfig { width1: 12, ..cfg };
    save_model(&ModelConfig::Warp(big), &big.init(&dev).unwrap(), &other, false).unwrap();
    std::fs::copy(good.join("config.json"), other.join("config.json")).unwrap();
    let m = msg(CnnWarpEstimator::load(&other, &dev));
    assert!(m.contains("model.bpk") && m.contains("tensor `") && m.contains("has shape"), "{m}");
    assert!(!m.contains("Shape {") && m.len() < 400, "a Debug dump, not words: {m}");
    // NaN weights are refused at load, naming the tensor.
    let mut poisoned = bytes.clone();
    let n = poisoned.len();
    poisoned[n - 4..].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(trunc.join("model.bpk"), &poisoned).unwrap();
    let m = msg(CnnWarpEstimator::load(&trunc, &dev));
    assert!(m.contains("model.bpk") && m.contains("non-finite value"), "{m}");
    // A rotation model where a warp model is expected.
    let rot = dir.join("rot");
    let rcfg = RotationNetConfig::default();
    save_model(&ModelConfig::Rotation(rcfg), &rcfg.init(&dev).unwrap(), &rot, false).unwrap();
    assert!(msg(CnnWarpEstimator::load(&rot, &dev)).contains("rotation"));
    // Malformed configuration.
    std::fs::write(trunc.join("config.json"), "{\"branch\": \"warp\", \"window\": \"wide\"}").unwrap();
    assert!(msg(CnnWarpEstimator::load(&trunc, &dev)).contains("config.json"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_input_is_refused() {
    let mut est = untrained_warp();
    assert!(matches!(est.estimate(&random_matrix(100, 32, 1)), Err(Error::ShapeMismatch { .. })));
    // A NaN cannot reach the estimator: the matrix refuses it where it is made.
    let mut v = random_matrix(100, 64, 1).into_values();
    v[[3, 3]] = f32::NAN;
    let p = CorrelationParams { window: 64, ..Default::default() };
    assert!(matches!(CorrelationMatrix::new(v, p), Err(Error::NonFinite { ref index, .. }) if index == &[3, 3]));
    let cfg = RotationNetConfig::default();
    let mut rot = CnnRotationEstimator::new(cfg, cfg.init(&Device::flex()).unwrap()).unwrap();
    let a = Array2::<f32>::zeros((64, 32));
    let b = Array2::<f32>::zeros((64, 40));
    let input = RotationInput {
        newest: FrameView::new(a.view()).unwrap(),
        previous_corrected: None,
        reference: FrameView::new(b.view()).unwrap(),
    };
    assert!(matches!(rot.estimate(&input), Err(Error::ShapeMismatch { .. })));
    assert!(WarpNetConfig { seam_pad: 6, ..Default::default() }.check().is_err());
    assert!(RotationNetConfig { radius: 0, ..Default::default() }.check().is_err());
}

#[test]
fn the_shipped_branch_a_recovers_a_generated_warp_far_better_than_chance() {
    let mut est = CnnWarpEstimator::shipped().unwrap();
    let mut total = (0.0, 0.0);
    for (k, preset) in ["colon", "vascular", "tube"].into_iter().enumerate() {
        let scene = OctScene::builder(832, 512)
            .seed(900 + k as u64)
            .params(OctParams::preset(preset).unwrap())
            .build()
            .unwrap();
        let pair =
            warp_pair(&scene.render().unwrap().image, &NurdParams::default(), &mut Rng::new(31 + k as u64)).unwrap();
        let m = correlator()
            .correlate(FrameView::new(pair.distorted.view()).unwrap(), FrameView::new(pair.reference.view()).unwrap())
            .unwrap();
        let e = est.estimate(&m).unwrap();
        total.0 += warp_mse(&e.warp, &pair.warp).unwrap();
        total.1 += warp_mse(&WarpVector::zeros(832).unwrap(), &pair.warp).unwrap();
    }
    // Chance (the zero warp) scores the truth's mean square; the network must be 20x better.
    assert!(total.0 < total.1 / 20.0, "CNN {:.3} px^2 vs zero {:.3} px^2", total.0 / 3.0, total.1 / 3.0);
}

#[test]
fn the_shipped_branches_stabilise_a_short_video() {
    let scene = OctScene::builder(832, 512).seed(4242).params(OctParams::preset("airway").unwrap()).build().unwrap();
    let video = NurdGenerator::new(&scene, VideoMode::Noise, 25, NurdParams::default(), 99).unwrap();
    let mut stab = Stabilizer::builder()
        .warp_estimator(Box::new(CnnWarpEstimator::shipped().unwrap()))
        .rotation_estimator(Box::new(CnnRotationEstimator::shipped().unwrap()))
        .build()
        .unwrap();
    let (mut fixed, mut none) = (0.0, 0.0);
    for (k, f) in video.enumerate() {
        let f = f.unwrap();
        let out = stab.push(f.raw.view()).unwrap();
        if k > 0 {
            fixed += warp_mse(&out.warp, &f.warp).unwrap();
            none += warp_mse(&WarpVector::zeros(832).unwrap(), &f.warp).unwrap();
        }
    }
    assert!(
        fixed / 24.0 < 3.0 && fixed < none / 20.0,
        "fixed {:.2} px^2, uncorrected {:.2}",
        fixed / 24.0,
        none / 24.0
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]
    /// The residual network's estimate follows a pure rotation of the newest frame: the
    /// shipped branch B, seeded by the coarse search, lands within 1 px of a rotation drawn
    /// anywhere on the circle.
    #[test]
    fn shipped_branch_b_finds_pure_rotations(r in -400.0f32..400.0) {
        let scene = OctScene::builder(832, 512).seed(77).build().unwrap();
        let image = scene.render().unwrap().image;
        let moved = oct_core::warp::rotate(image.view(), r).unwrap();
        let mut est = CnnRotationEstimator::shipped().unwrap();
        let e = est.estimate(&RotationInput { newest: FrameView::new(moved.view()).unwrap(), previous_corrected: None, reference: FrameView::new(image.view()).unwrap() }).unwrap();
        let err = oct_core::warp::circular_diff(e.rotation, r, 832).abs();
        prop_assert!(err < 1.0, "rotation {r}: estimated {}", e.rotation);
    }
}

/// The shipped branch B was fine-tuned with the catheter simulator's `clinical` style held
/// out: on that style it must still beat doing nothing by a wide margin. (Branch A does not
/// yet: see `docs/denurd.md`.)
#[test]
fn shipped_branch_b_beats_zero_rotation_on_the_held_out_style() {
    use oct_core::synth::catheter::{CatheterParams, NurdLevel, Style, training};
    let p = CatheterParams::from_style(Style::Clinical, NurdLevel::Strong, 31).unwrap();
    let mut b = CnnRotationEstimator::shipped().unwrap();
    let (mut eb, mut z) = (0.0f32, 0.0f32);
    for s in training::rotation_samples(&p, 832, 512, 32, 4, 0.0).unwrap() {
        let input = RotationInput {
            newest: FrameView::new(s.newest.view()).unwrap(),
            previous_corrected: None,
            reference: FrameView::new(s.reference.view()).unwrap(),
        };
        eb += (b.estimate(&input).unwrap().rotation - s.rotation).abs();
        z += s.rotation.abs();
    }
    assert!(eb < 0.2 * z, "branch B {eb:.2} px vs zero rotation {z:.2} px (sums over 4 frames)");
}

#[test]
fn fit_validates_checkpoints_keeps_the_best_and_resumes() {
    use oct_denurd::cnn::fit::{BranchTrainer, Budget, FitEvent, FitParams, Progress};
    let t = tempfile::tempdir().unwrap();
    let (ckpt, best) = (t.path().join("ckpt"), t.path().join("best"));
    let small = |branch, steps| FitParams {
        budget: Budget::steps(steps),
        data: small_spec(),
        val_clips: 1,
        sds_clips: 1,
        val_every_seconds: None,
        val_every_steps: Some(3),
        ..FitParams::new(branch)
    };
    let mut small_stages = small(Branch::A, 6);
    for st in small_stages.schedule.stages.iter_mut() {
        st.batch = 2;
    }
    let wcfg = WarpNetConfig { width1: 4, width2: 2, ..Default::default() };
    let mut trainer = BranchTrainer::new(ModelConfig::Warp(wcfg), &Device::flex(), 3).unwrap();
    let mut seen = Vec::new();
    let p = trainer
        .fit(&small_stages, &ckpt, &best, Progress::new(&small_stages), |e| {
            if let FitEvent::Validated { record, best } = e {
                seen.push((record.step, best));
            }
        })
        .unwrap();
    // Validations at steps 3 and 6 (the end); the first is the best so far by definition.
    assert_eq!(seen.iter().map(|s| s.0).collect::<Vec<_>>(), vec![3, 6]);
    assert!(seen[0].1);
    assert_eq!(p.step, 6);
    assert_eq!(p.samples, 12);
    assert!(p.best_val.is_finite() && p.history.iter().all(|r| r.val >= p.best_val));
    // Steps 0 (fraction 0) to 5 cross the SDS stage (10 % of the budget) into online clips.
    assert!(p.next_clip > small_stages.sds_clips, "no online clip was drawn");
    assert!(p.to_csv().lines().count() == 3);
    // The best folder is a model the estimator loads.
    assert!(CnnWarpEstimator::load(&best, &Device::flex()).is_ok());
    // The run's manifest: what the plan and the progress know, and the caller's provenance.
    let manifest = oct_denurd::cnn::fit::Manifest {
        command: "train-denurd --branch a".into(),
        ..oct_denurd::cnn::fit::Manifest::of_run(&small_stages, &ModelConfig::Warp(wcfg), &p)
    };
    manifest.write(&best).unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(best.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(
        (json["branch"].as_str(), json["steps"].as_u64(), json["samples_seen"].as_u64()),
        (Some("a"), Some(6), Some(12))
    );
    assert_eq!(json["command"], "train-denurd --branch a");
    assert_eq!(json["validation"]["clips"], 1);
    let last = p.history.last().unwrap().val as f64;
    assert!((json["validation"]["final"].as_f64().unwrap() - last).abs() <= 1e-6 * last.abs());
    let at = p.best_at_minutes().unwrap();
    assert!((json["validation"]["best_at_minutes"].as_f64().unwrap() - at).abs() <= 1e-9 * at.abs().max(1e-9));
    assert!(manifest.write(&t.path().join("missing")).is_err(), "a folder that does not exist is an error");
    // Resume: the same progress, and a longer budget continues from it.
    let (mut resumed, q) = BranchTrainer::resume(&ckpt, &Device::flex()).unwrap();
    // (Times and scores pass through JSON, whose float parsing may be one digit off.)
    assert_eq!((q.step, q.samples, q.next_clip, q.history.len()), (p.step, p.samples, p.next_clip, p.history.len()));
    assert!((q.best_val - p.best_val).abs() <= 1e-6 * p.best_val.abs());
    assert_eq!(resumed.model_config(), &ModelConfig::Warp(wcfg));
    let longer = FitParams { budget: Budget::steps(9), ..small_stages.clone() };
    let r = resumed.fit(&longer, &ckpt, &best, q, |_| {}).unwrap();
    assert_eq!((r.step, r.samples, r.history.len()), (9, 18, 3));
    assert!(r.next_clip >= p.next_clip);
    // Refusals: a plan without a budget, a folder of the other branch, a broken progress file.
    let none = FitParams { budget: Budget { minutes: None, steps: None }, ..small_stages.clone() };
    assert!(matches!(
        resumed.fit(&none, &ckpt, &best, Progress::new(&none), |_| {}),
        Err(Error::Core(oct_core::Error::InvalidParameter { name: "budget", .. }))
    ));
    let rot = ModelConfig::Rotation(RotationNetConfig::default());
    let Err(e) = BranchTrainer::from_folder(&best, Some(&rot), &Device::flex()) else {
        panic!("a folder of the other branch was accepted")
    };
    let e = e.to_string();
    assert!(e.contains(r#"branch "warp" (asked for "rotation")"#) && !e.contains("WarpNetConfig"), "{e}");
    let mut b = BranchTrainer::new(
        ModelConfig::Rotation(RotationNetConfig { features: 4, width: 8, ..Default::default() }),
        &Device::flex(),
        1,
    )
    .unwrap();
    assert!(
        b.fit(&small(Branch::A, 2), &ckpt, &best, Progress::new(&small(Branch::A, 2)), |_| {}).is_err(),
        "branch A's schedule trains nothing in B"
    );
    std::fs::write(ckpt.join("state.json"), "[1, 2").unwrap();
    let err = BranchTrainer::resume(&ckpt, &Device::flex()).err().expect("refused");
    assert!(err.to_string().contains("state.json"), "{err}");
}

/// What a training command line builds on: branches by name, held-out styles, a learning
/// rate factor, and a start from a model folder of the other branch refused.
#[test]
fn branch_names_held_out_styles_lr_scale_and_start_refusals() {
    use oct_core::synth::catheter::Style;
    use oct_denurd::cnn::fit::{BranchTrainer, FitParams, Start};
    for (name, b) in [("a", Branch::A), ("B", Branch::B)] {
        assert_eq!(name.parse::<Branch>().unwrap(), b);
        assert_eq!(b.to_string(), name.to_lowercase());
    }
    assert!(matches!("c".parse::<Branch>(), Err(Error::InvalidParameter { name: "branch", .. })));
    assert!(matches!(Branch::A.default_model(), ModelConfig::Warp(_)));
    assert!(matches!(Branch::B.default_model(), ModelConfig::Rotation(_)));
    let mut data = DataParams::default();
    data.hold_out(Style::Clinical);
    let k = Style::ALL.iter().position(|&s| s == Style::Clinical).unwrap();
    assert!(!data.catheter_styles[k] && data.catheter_styles.iter().filter(|&&on| on).count() == 3);
    // The small fixed set is needed by any stage named SDS, not only a first one.
    let mut late_sds = FitParams::new(Branch::A);
    assert!(late_sds.schedule.has_sds());
    late_sds.schedule.stages.rotate_left(1);
    late_sds.sds_clips = 0;
    assert!(matches!(late_sds.check(), Err(Error::InvalidParameter { name: "sds_clips", .. })));
    late_sds.schedule.stages.retain(|st| st.name != "SDS");
    assert!(!late_sds.schedule.has_sds() && late_sds.check().is_ok(), "no SDS stage needs no SDS clips");
    let mut sched = Schedule::table_2_1(Branch::A);
    let lr0: Vec<f64> = sched.stages.iter().map(|st| st.lr).collect();
    sched.scale_lr(0.5).unwrap();
    assert!(sched.stages.iter().zip(&lr0).all(|(st, l)| (st.lr - l * 0.5).abs() < 1e-15));
    for bad in [0.0, -1.0, f64::NAN, 11.0] {
        assert!(sched.scale_lr(bad).is_err(), "{bad}");
    }
    // A model folder of branch A cannot start a branch-B run.
    let (_t, dir) = tmp("warp-model");
    let wcfg = WarpNetConfig::default();
    save_model(&ModelConfig::Warp(wcfg), &wcfg.init(&Device::flex()).unwrap(), &dir, false).unwrap();
    let plan = FitParams::new(Branch::B);
    let rot = Branch::B.default_model();
    assert!(BranchTrainer::start(Start::From(&dir), &rot, &plan, &Device::flex()).is_err());
    let (t, p) = BranchTrainer::start(Start::Fresh { seed: 3 }, &rot, &plan, &Device::flex()).unwrap();
    assert_eq!((t.model_config(), p.step), (&rot, 0));
}
