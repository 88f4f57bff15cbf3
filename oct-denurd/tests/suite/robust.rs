//! Robustness: the band consensus survives a corrupted band and says when bands disagree;
//! the innovation gate notices a failed source and falls back to the other.

use ndarray::{Array2, s};
use oct_core::FrameView;
use oct_core::metrics::warp_mse;
use oct_core::synth::nurd::{NurdGenerator, VideoMode};
use oct_core::synth::{NurdParams, OctScene};
use oct_core::{WarpVector, warp};
use oct_denurd::{
    ConsensusRotation, CorrelationMatrix, FusionParams, GateMode, GraphSearch, PiFusion, Result, RotationEstimate,
    RotationEstimator, RotationInput, SheathRotation, Stabilizer, WarpEstimate, WarpEstimator,
};

fn frame(n: usize, d: usize, seed: u64) -> Array2<f32> {
    OctScene::builder(n, d).seed(seed).build().unwrap().render().unwrap().image
}

fn estimate(e: &mut dyn RotationEstimator, newest: &Array2<f32>, reference: &Array2<f32>) -> RotationEstimate {
    e.estimate(&RotationInput {
        newest: FrameView::new(newest.view()).unwrap(),
        previous_corrected: None,
        reference: FrameView::new(reference.view()).unwrap(),
    })
    .unwrap()
}

#[test]
fn the_consensus_survives_one_corrupted_band() {
    let reference = frame(400, 160, 11);
    let mut newest = warp::rotate(reference.view(), 7.0).unwrap();
    let clean = estimate(&mut ConsensusRotation::default(), &newest, &reference);
    assert!((clean.rotation - 7.0).abs() < 0.5, "clean {clean:?}");
    // One band shows the reference turned the other way: a confident, wrong band.
    let wrong = warp::rotate(reference.view(), -20.0).unwrap();
    newest.slice_mut(s![.., 20..32]).assign(&wrong.slice(s![.., 20..32]));
    let fixed = estimate(&mut SheathRotation::with_band(20, 32).unwrap(), &newest, &reference);
    assert!((fixed.rotation + 20.0).abs() < 1.0, "the corruption is real: {fixed:?}");
    let mut c = ConsensusRotation::default();
    let e = estimate(&mut c, &newest, &reference);
    assert!((e.rotation - 7.0).abs() < 0.5, "corrupted {e:?}");
    assert!(e.confidence < clean.confidence, "{} !< {}", e.confidence, clean.confidence);
    let outvoted = c.bands().iter().filter(|b| b.weight > 0.0 && (b.shift + 20.0).abs() < 1.5).count();
    assert!(outvoted >= 1, "the wrong band voted: {:?}", c.bands());
    assert!(c.bands().iter().filter(|b| (b.shift + 20.0).abs() < 1.5).all(|b| !b.inlier));
}

#[test]
fn confidence_drops_when_bands_disagree_or_nothing_matches() {
    let reference = frame(400, 160, 12);
    let agree = warp::rotate(reference.view(), 5.0).unwrap();
    let c_agree = estimate(&mut ConsensusRotation::default(), &agree, &reference).confidence;
    // Upper and lower halves of the searched region turned by different amounts.
    let mut split = agree.clone();
    let other = warp::rotate(reference.view(), -9.0).unwrap();
    split.slice_mut(s![.., 40..80]).assign(&other.slice(s![.., 40..80]));
    let c_split = estimate(&mut ConsensusRotation::default(), &split, &reference).confidence;
    let unrelated = frame(400, 160, 99);
    let c_none = estimate(&mut ConsensusRotation::default(), &unrelated, &reference).confidence;
    assert!(c_agree > 0.6, "agreeing bands: {c_agree}");
    assert!(c_split < 0.8 * c_agree, "split {c_split} vs {c_agree}");
    assert!(c_none < 0.5 * c_agree, "unrelated frame: {c_none} vs {c_agree}");
}

#[test]
fn depth_tracking_follows_a_path_length_drift() {
    let reference = frame(400, 200, 13);
    let turned = warp::rotate(reference.view(), 4.0).unwrap();
    // Everything 9 samples deeper (an optical path-length change).
    let mut deeper = Array2::<f32>::zeros(turned.dim());
    deeper.slice_mut(s![.., 9..]).assign(&turned.slice(s![.., ..191]));
    let mut c = ConsensusRotation::default();
    let e = estimate(&mut c, &deeper, &reference);
    assert_eq!(c.depth_offset(), 9);
    assert_eq!(e.depth_offset, 9);
    assert!((e.rotation - 4.0).abs() < 0.5, "{e:?}");
}

/// Graph search with a constant bias added: dead reckoning that drifts.
struct Biased(f32);

impl WarpEstimator for Biased {
    fn estimate(&mut self, m: &CorrelationMatrix) -> Result<WarpEstimate> {
        let e = GraphSearch::default().estimate(m)?;
        let w = WarpVector::new(e.warp.as_slice().iter().map(|v| v + self.0).collect())?;
        Ok(WarpEstimate { warp: w, quality: e.quality })
    }
}

/// A rotation estimator that jumps to a wrong band (a fixed offset) from frame `from` on,
/// still claiming full confidence.
struct WrongBandFrom {
    inner: ConsensusRotation,
    from: usize,
    offset: f32,
    k: usize,
}

impl RotationEstimator for WrongBandFrom {
    fn estimate(&mut self, input: &RotationInput<'_>) -> Result<RotationEstimate> {
        let mut e = self.inner.estimate(input)?;
        if self.k >= self.from {
            e.rotation += self.offset;
        }
        self.k += 1;
        Ok(e)
    }
}

fn run(stab: &mut Stabilizer, frames: usize, seed: u64) -> (f64, Vec<GateMode>) {
    let scene = OctScene::builder(320, 160).seed(seed).build().unwrap();
    let video = NurdGenerator::new(&scene, VideoMode::Noise, frames, NurdParams::default(), seed + 1).unwrap();
    let (mut mse, mut modes) = (0.0, Vec::new());
    for f in video {
        let f = f.unwrap();
        let c = stab.push(f.raw.view()).unwrap();
        mse += warp_mse(&c.warp, &f.warp).unwrap() / frames as f64;
        modes.push(c.gate);
    }
    (mse, modes)
}

#[test]
fn the_gate_falls_back_to_the_rotation_when_dead_reckoning_is_biased() {
    let printed = FusionParams { gate: None, warp_error: None, ..FusionParams::default() };
    let mk = |f: FusionParams| {
        Stabilizer::builder().fusion(f).absolute_warp(false).loop_check(None).warp_estimator(Box::new(Biased(1.5)))
    };
    let (gated, modes) = run(&mut mk(FusionParams::default()).build().unwrap(), 60, 21);
    let (ungated, _) = run(&mut mk(printed).build().unwrap(), 60, 21);
    assert!(modes.contains(&GateMode::RotationOnly), "{modes:?}");
    assert!(!modes.contains(&GateMode::WarpOnly), "{modes:?}");
    assert!(gated < 0.6 * ungated, "gated {gated:.2} vs ungated {ungated:.2}");
}

#[test]
fn the_gate_falls_back_to_dead_reckoning_when_the_rotation_takes_a_wrong_band() {
    let wrong = || WrongBandFrom { inner: ConsensusRotation::default(), from: 15, offset: 14.0, k: 0 };
    let printed = FusionParams { gate: None, warp_error: None, ..FusionParams::default() };
    let mk = |f: FusionParams| {
        Stabilizer::builder().fusion(f).absolute_warp(false).rotation_estimator(Box::new(wrong())).build().unwrap()
    };
    let (gated, modes) = run(&mut mk(FusionParams::default()), 60, 22);
    let (ungated, _) = run(&mut mk(printed), 60, 22);
    assert!(modes[15..].contains(&GateMode::WarpOnly), "{modes:?}");
    assert!(!modes.contains(&GateMode::RotationOnly), "{modes:?}");
    assert!(gated < 0.5 * ungated, "gated {gated:.2} vs ungated {ungated:.2}");
}

#[test]
fn a_low_confidence_rotation_barely_pulls() {
    let n = 64;
    let mut f = PiFusion::new(FusionParams::default()).unwrap();
    f.start(n, 0.0).unwrap();
    let zero = WarpVector::zeros(n).unwrap();
    let mut last = zero.clone();
    for k in 0..30 {
        let wild = if k % 2 == 0 { 20.0 } else { -20.0 };
        let obs = oct_denurd::Observation { rotation: wild, confidence: 0.05, absolute: None, warp_error: None };
        last = f.step_observed(&zero, 0.9, &obs).unwrap();
    }
    assert!(last.mean().abs() < 0.5, "mean {}", last.mean());
}
