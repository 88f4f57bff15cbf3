//! The shipped OCT and IVUS models on generated frames they never saw (seeds `5 << 56 ..`,
//! disjoint from training, validation and acenet-eval's test set).
//!
//! Thresholds sit below what the shipped weights measured (in the comments) so that a
//! damaged model file, a broken resampling path or a regression in the network code fails.

use burn::prelude::Device;
use oct_acenet::data::Task;
use oct_acenet::metrics::{PRESENCE_THRESHOLD, score};
use oct_acenet::{AceNetEncoder, SurfaceEncoder};
use oct_core::FrameView;

const SEED: u64 = 5 << 56;

// Measured with the shipped weights on these 8 frames (2026-12-13): OCT sheath DSC 0.932 /
// MBD 0.67 px, mucosa 0.934 / 2.02 px; IVUS catheter MBD 0.38 px, lumen 0.967 / 1.02 px.
const SHEATH_DICE: f64 = 0.90;
const SHEATH_MBD: f64 = 1.2;
const MUCOSA_DICE: f64 = 0.90;
const MUCOSA_MBD: f64 = 3.0;
const LUMEN_DICE: f64 = 0.94;
const LUMEN_MBD: f64 = 2.0;
const CATHETER_MBD: f64 = 1.0;

/// Mean (Dice, MBD) per object over `n` generated frames of `alines x depth`.
fn scores(net: &mut AceNetEncoder, task: Task, alines: usize, depth: usize, n: usize) -> Vec<(f64, f64)> {
    let frames = task.generate_many(alines, depth, SEED, n).unwrap();
    eprintln!("{} at {alines} x {depth}, {n} frames:", task.name());
    let mut acc = vec![(0.0, 0.0); task.objects().len()];
    for f in &frames {
        let p = net.encode(FrameView::new(f.image.view()).unwrap()).unwrap();
        assert_eq!(p.n_alines(), alines);
        for (j, s) in score(&p, &f.surfaces, depth, PRESENCE_THRESHOLD).unwrap().iter().enumerate() {
            acc[j].0 += s.dice / n as f64;
            acc[j].1 += s.mbd / n as f64;
        }
    }
    for (o, (d, m)) in task.objects().iter().zip(&acc) {
        eprintln!("  {o:<12} DSC {d:.3}  MBD {m:.2} px");
    }
    acc
}

#[test]
fn the_oct_model_finds_sheath_and_tissue() {
    let mut net = AceNetEncoder::shipped(Task::Oct).unwrap();
    assert_eq!(net.objects(), Task::Oct.objects());
    let s = scores(&mut net, Task::Oct, 256, 256, 8);
    let (sheath, mucosa) = (s[0], s[1]);
    assert!(sheath.0 > SHEATH_DICE && sheath.1 < SHEATH_MBD, "sheath {sheath:?}");
    assert!(mucosa.0 > MUCOSA_DICE && mucosa.1 < MUCOSA_MBD, "mucosa {mucosa:?}");
    // Far better than an untrained network of the same configuration.
    let mut blank = AceNetEncoder::untrained(net.config().clone(), &Device::flex()).unwrap();
    let b = scores(&mut blank, Task::Oct, 256, 256, 8);
    assert!(mucosa.1 < 0.3 * b[1].1, "trained {mucosa:?} vs untrained {:?}", b[1]);
}

#[test]
fn the_oct_model_works_at_the_native_832_x_512() {
    // Depths come back in 512-px units (the same anatomy, twice the pixel count, and an
    // absent A-line costs H = 512). Frames are box-averaged down to 256 x 256, smoother
    // speckle than the model was trained on: measured sheath DSC 0.911 / MBD 1.82 px,
    // mucosa 0.891 / 7.95 px (against 0.934 / 2.02 px in 256-px units at 256 x 256).
    let mut net = AceNetEncoder::shipped(Task::Oct).unwrap();
    let s = scores(&mut net, Task::Oct, 832, 512, 3);
    assert!(s[0].0 > 0.88 && s[0].1 < 3.0, "sheath at 832 x 512 {:?}", s[0]);
    assert!(s[1].0 > 0.86 && s[1].1 < 10.0, "mucosa at 832 x 512 {:?}", s[1]);
}

#[test]
fn the_ivus_model_finds_the_lumen() {
    let mut net = AceNetEncoder::shipped(Task::Ivus).unwrap();
    assert_eq!(net.objects(), Task::Ivus.objects());
    let s = scores(&mut net, Task::Ivus, 256, 256, 8);
    assert!(s[1].0 > LUMEN_DICE && s[1].1 < LUMEN_MBD, "lumen {:?}", s[1]);
    assert!(s[0].1 < CATHETER_MBD, "catheter {:?}", s[0]);
}

/// `oct-catheter` against `oct` on catheter-simulator frames of the styles each never saw
/// as such (clinical is held out of `oct-catheter`'s training; `oct` saw no catheter frame).
/// Measured on 24 test frames per style (docs/acenet.md): clinical sheath + tissue error
/// 27 px against 91 px, random 35 px against 133 px.
#[test]
fn the_catheter_model_beats_the_generator_model_on_catheter_frames() {
    use oct_acenet::data::{Mixture, Source};
    use oct_acenet::metrics::{SheathTissue, agreement};
    use oct_core::synth::catheter::Style;
    let mut cath = AceNetEncoder::shipped_catheter().unwrap();
    assert_eq!(cath.objects(), AceNetEncoder::shipped(Task::Oct).unwrap().objects());
    let mut oct = AceNetEncoder::shipped(Task::Oct).unwrap();
    for style in [Style::Clinical, Style::Random] {
        let frames = Mixture { sources: vec![Source::Catheter(style)], alines: (512, 832), depth: (384, 640) }
            .draw_many(Task::Oct, SEED, 4)
            .unwrap();
        let err = |enc: &mut AceNetEncoder| {
            frames
                .iter()
                .map(|f| {
                    let p =
                        SheathTissue::from_set(&enc.encode(FrameView::new(f.image.view()).unwrap()).unwrap()).unwrap();
                    let a = agreement(&p, &SheathTissue::from_set(&f.surfaces).unwrap(), PRESENCE_THRESHOLD).unwrap();
                    a.sheath_px + a.tissue_px
                })
                .sum::<f64>()
                / frames.len() as f64
        };
        let (c, o) = (err(&mut cath), err(&mut oct));
        eprintln!("{}: oct-catheter {c:.1} px, oct {o:.1} px (sheath + tissue)", style.name());
        assert!(c < 0.6 * o, "{}: oct-catheter {c:.1} px against oct {o:.1} px", style.name());
    }
}
