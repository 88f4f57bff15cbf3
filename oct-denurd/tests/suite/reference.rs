//! Reference stacks for internal pullbacks: calibration against a ruler, refusal, lookup,
//! files, and the stabiliser's use of them.

use std::f64::consts::TAU;

use ndarray::Array2;
use oct_core::io::{ReadLimits, WriteMode};
use oct_core::synth::Rng;
use oct_core::synth::catheter::{CatheterParams, CatheterSim, NurdLevel, Style};
use oct_denurd::reference::{Lookup, ReferenceStack, RulerModel};
use oct_denurd::{Error, Pullback, Reference, Stabilizer, StackReference};

const N: usize = 256;
const DEPTH: usize = 160;
/// Ruler distance and start radius in depth pixels, and its normal.
const A: f64 = 90.0;
const B: f64 = 10.0;
const PHI: f64 = 1.2;

/// A frame whose raw A-line `i` looks at true index `i + rotation`: a bright sheath band at
/// rows 8..14, the ruler's surface `A / cos(2 pi m / n - PHI) - B` with material below it,
/// speckle-like noise.
fn ruler_frame(rotation: f64, rng: &mut Rng, with_ruler: bool) -> Array2<f32> {
    let mut f = Array2::<f32>::zeros((N, DEPTH));
    for i in 0..N {
        let m = i as f64 + rotation;
        let u = (TAU * m / N as f64 - PHI + std::f64::consts::PI).rem_euclid(TAU) - std::f64::consts::PI;
        let surface = if with_ruler && u.abs() < 1.3 { A / u.cos() - B } else { f64::INFINITY };
        for j in 0..DEPTH {
            let noise = 0.05 * rng.uniform() as f32;
            let sheath = if (8..14).contains(&j) { 0.8 } else { 0.0 };
            let d = j as f64 - surface;
            let ruler = if d >= 0.0 { (0.7 * (-d / 40.0).exp()) as f32 } else { 0.0 };
            f[[i, j]] = sheath + ruler + noise;
        }
    }
    f
}

fn synthetic_stack(count: usize, seed: u64) -> (Vec<Array2<f32>>, Vec<f64>, Vec<f64>) {
    let mut rng = Rng::new(seed);
    let mut r = 0.0;
    let mut rotations = Vec::new();
    let mut frames = Vec::new();
    for _ in 0..count {
        r += rng.range(-4.0, 4.0);
        rotations.push(r);
        frames.push(ruler_frame(r, &mut rng, true));
    }
    let positions = (0..count).map(|k| k as f64 * 25e-6).collect();
    (frames, positions, rotations)
}

#[test]
fn calibration_recovers_known_rotations() {
    let (frames, positions, truth) = synthetic_stack(24, 5);
    let mut model = RulerModel::new(0.3e-3);
    model.normal_rad = Some(PHI);
    let cal = ReferenceStack::calibrate(&frames, &positions, &model).expect("calibrates");
    assert_eq!(cal.stack.len(), 24);
    assert!(cal.stack.quality() > 0.99, "quality {}", cal.stack.quality());
    let err: Vec<f64> = cal.stack.entries().iter().zip(&truth).map(|(e, t)| e.rotation_px - t).collect();
    let rms = (err.iter().map(|e| e * e).sum::<f64>() / err.len() as f64).sqrt();
    assert!(rms < 0.3, "absolute rotation error {rms:.3} px RMS with the normal given: {err:?}");
    // Without the normal the rotations are right up to one constant, and centred on zero.
    model.normal_rad = None;
    let free = ReferenceStack::calibrate(&frames, &positions, &model).expect("calibrates");
    let est: Vec<f64> = free.stack.entries().iter().map(|e| e.rotation_px).collect();
    assert!(est.iter().sum::<f64>().abs() / 24.0 < 0.05, "centred: {est:?}");
    let off = truth.iter().zip(&est).map(|(t, e)| t - e).sum::<f64>() / 24.0;
    let rms = (truth.iter().zip(&est).map(|(t, e)| (t - e - off).powi(2)).sum::<f64>() / 24.0).sqrt();
    assert!(rms < 0.3, "relative rotation error {rms:.3} px RMS");
    // The stored entries are turned: the ruler of every entry now sits where entry 0's
    // truth-rotated ruler is, so the entries agree far better than the raw ones.
    let spread = |fs: &[Array2<f32>]| {
        fs.iter().map(|f| (f - &fs[0]).mapv(|v| v * v).sum() as f64).sum::<f64>() / fs.len() as f64
    };
    assert!(spread(cal.stack.frames()) < 0.3 * spread(&frames));
}

/// A snap of the motor (tens of A-lines between two entries) is kept, not smoothed over by
/// the prior.
#[test]
fn a_snap_between_entries_is_kept() {
    let mut rng = Rng::new(8);
    let truth: Vec<f64> = (0..16).map(|k| if k < 8 { 0.5 * k as f64 } else { 60.0 + 0.5 * k as f64 }).collect();
    let frames: Vec<Array2<f32>> = truth.iter().map(|&r| ruler_frame(r, &mut rng, true)).collect();
    let positions: Vec<f64> = (0..16).map(|k| k as f64 * 25e-6).collect();
    let mut model = RulerModel::new(0.3e-3);
    model.normal_rad = Some(PHI);
    // With the default prior: a quadratic prior would pull the two entries at the snap
    // together by about 0.05 x 60 = 3 A-lines; the Huber-weighted one by a tenth of that.
    let cal = ReferenceStack::calibrate(&frames, &positions, &model).expect("calibrates");
    for (e, t) in cal.stack.entries().iter().zip(&truth) {
        assert!((e.rotation_px - t).abs() < 0.5, "entry at {t}: {}", e.rotation_px);
    }
}

/// The sheath's band ends below its deepest part, also when it is eccentric.
#[test]
fn sheath_end_below_an_eccentric_sheath() {
    let mut f = Array2::<f32>::zeros((N, DEPTH));
    for i in 0..N {
        let top = 10.0 + 6.0 * (TAU * i as f64 / N as f64).cos();
        for j in 0..DEPTH {
            let d = j as f64 - top;
            f[[i, j]] = if (0.0..5.0).contains(&d) { 0.9 } else { 0.02 };
        }
        // A ruler-like arc deeper down, in a third of the A-lines.
        if i < N / 3 {
            for j in 90..DEPTH {
                f[[i, j]] = 0.6;
            }
        }
    }
    let end = oct_denurd::reference::sheath_end(f.view());
    assert!((21..=26).contains(&end), "sheath ends at 21 in its deepest A-line; got {end}");
}

#[test]
fn a_stack_without_ruler_is_refused() {
    let mut rng = Rng::new(2);
    let frames: Vec<Array2<f32>> = (0..10).map(|_| ruler_frame(0.0, &mut rng, false)).collect();
    let positions: Vec<f64> = (0..10).map(|k| k as f64 * 1e-5).collect();
    match ReferenceStack::calibrate(&frames, &positions, &RulerModel::new(0.3e-3)) {
        Err(Error::RulerNotFound { calibrated, entries, quality, .. }) => {
            assert_eq!(entries, 10);
            assert!(calibrated < 8 && quality < 0.8);
        }
        other => panic!("expected RulerNotFound, got {other:?}"),
    }
    // Half the entries without the ruler: below the default quality 0.8, refused; accepted
    // when the user allows it, and the blind entries are flagged.
    let (mut frames, positions, _) = synthetic_stack(12, 9);
    for f in frames.iter_mut().skip(6) {
        *f = ruler_frame(0.0, &mut rng, false);
    }
    assert!(matches!(
        ReferenceStack::calibrate(&frames, &positions, &RulerModel::new(0.3e-3)),
        Err(Error::RulerNotFound { .. })
    ));
    let mut lax = RulerModel::new(0.3e-3);
    lax.min_quality = 0.4;
    let cal = ReferenceStack::calibrate(&frames, &positions, &lax).expect("accepted at 0.4");
    let flags: Vec<bool> = cal.stack.entries().iter().map(|e| e.calibrated).collect();
    assert!(flags[..6].iter().all(|&c| c) && flags[6..].iter().all(|&c| !c), "{flags:?}");
}

#[test]
fn bad_input_is_refused_with_typed_errors() {
    let (frames, positions, _) = synthetic_stack(4, 1);
    let model = RulerModel::new(0.3e-3);
    assert!(matches!(ReferenceStack::calibrate(&[], &[], &model), Err(Error::InvalidParameter { .. })));
    assert!(matches!(ReferenceStack::calibrate(&frames, &positions[..3], &model), Err(Error::ShapeMismatch { .. })));
    let mut unsorted = positions.clone();
    unsorted.swap(1, 2);
    assert!(matches!(ReferenceStack::calibrate(&frames, &unsorted, &model), Err(Error::InvalidParameter { .. })));
    let mut nan = frames.clone();
    nan[2][[3, 3]] = f32::NAN;
    assert!(matches!(ReferenceStack::calibrate(&nan, &positions, &model), Err(Error::NonFinite { .. })));
    let mut odd = frames.clone();
    odd[1] = Array2::zeros((N, DEPTH - 1));
    assert!(matches!(ReferenceStack::calibrate(&odd, &positions, &model), Err(Error::FrameShape { frame: 1, .. })));
    let bad = RulerModel { pitch_m: -1.0, ..RulerModel::new(0.3e-3) };
    assert!(matches!(ReferenceStack::calibrate(&frames, &positions, &bad), Err(Error::InvalidParameter { .. })));
}

#[test]
fn lookup_at_the_ends_and_between_entries() {
    let frames: Vec<Array2<f32>> = (0..4).map(|k| Array2::from_elem((16, 8), k as f32 * 10.0)).collect();
    let stack = ReferenceStack::uncalibrated(frames, vec![1e-3, 2e-3, 3e-3, 4e-3]).expect("stack");
    let at = |p: f64, l: Lookup| stack.frame_at(p, l).map(|f| f[[0, 0]]);
    // Exactly on entries.
    assert_eq!(at(1e-3, Lookup::Nearest).unwrap(), 0.0);
    assert_eq!(at(4e-3, Lookup::Linear).unwrap(), 30.0);
    // Between entries: nearest and a linear blend.
    assert_eq!(at(2.4e-3, Lookup::Nearest).unwrap(), 10.0);
    assert_eq!(at(2.6e-3, Lookup::Nearest).unwrap(), 20.0);
    assert!((at(2.25e-3, Lookup::Linear).unwrap() - 12.5).abs() < 1e-4);
    assert_eq!(stack.locate(3.5e-3).unwrap().0, 2);
    // Within one spacing beyond the ends: the end entry; farther out: refused.
    assert_eq!(at(0.2e-3, Lookup::Linear).unwrap(), 0.0);
    assert_eq!(at(4.9e-3, Lookup::Nearest).unwrap(), 30.0);
    for p in [-0.1e-3, 5.2e-3, f64::NAN] {
        assert!(matches!(stack.frame_at(p, Lookup::Nearest), Err(Error::OutsideStack { .. })), "{p}");
    }
}

#[test]
fn saved_stacks_load_back_and_mismatched_files_are_refused() {
    let (frames, positions, _) = synthetic_stack(6, 3);
    let cal = ReferenceStack::calibrate(&frames, &positions, &RulerModel::new(0.3e-3)).expect("calibrates");
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("stack");
    cal.stack.save(&path, WriteMode::CreateNew).expect("saves");
    let back = ReferenceStack::load(&path, ReadLimits::default()).expect("loads");
    assert_eq!(back.frames(), cal.stack.frames());
    assert_eq!(back.len(), cal.stack.len());
    for (a, b) in back.entries().iter().zip(cal.stack.entries()) {
        assert_eq!(a.calibrated, b.calibrated);
        assert!((a.position_m - b.position_m).abs() < 1e-15 && (a.rotation_px - b.rotation_px).abs() < 1e-9);
    }
    let (r0, r1) = (back.ruler().expect("ruler"), cal.stack.ruler().expect("ruler"));
    // JSON keeps the numbers to the last bit or two.
    for (a, b) in [(r0.distance_px, r1.distance_px), (r0.start_px, r1.start_px), (r0.normal_rad, r1.normal_rad)] {
        assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{a} vs {b}");
    }
    assert_eq!(back.quality(), cal.stack.quality());
    // Nothing is overwritten without asking.
    assert!(matches!(
        cal.stack.save(&path, WriteMode::CreateNew),
        Err(Error::Core(oct_core::Error::WouldOverwrite { .. }))
    ));
    // A JSON that disagrees with the NPY's shape.
    let json = path.join("stack.json");
    let text = std::fs::read_to_string(&json).expect("json");
    std::fs::write(&json, text.replace(&format!("\"alines\": {N}"), "\"alines\": 128")).expect("write");
    match ReferenceStack::load(&path, ReadLimits::default()) {
        Err(Error::StackFile { reason, .. }) => assert!(reason.contains("shape"), "{reason}"),
        other => panic!("expected StackFile, got {other:?}"),
    }
    std::fs::write(&json, text.replace("\"version\": 1", "\"version\": 9")).expect("write");
    assert!(matches!(ReferenceStack::load(&path, ReadLimits::default()), Err(Error::StackFile { .. })));
    std::fs::write(&json, "{").expect("write");
    assert!(matches!(ReferenceStack::load(&path, ReadLimits::default()), Err(Error::StackFile { .. })));
    assert!(ReferenceStack::load(dir.path().join("missing"), ReadLimits::default()).is_err());
}

#[test]
fn the_stabiliser_looks_the_stack_up_by_position() {
    let (frames, positions, _) = synthetic_stack(5, 4);
    let stack = ReferenceStack::uncalibrated(frames.clone(), positions).expect("stack");
    let reference = |pullback| {
        Reference::Calibrated(Box::new(StackReference { stack: stack.clone(), lookup: Lookup::Nearest, pullback }))
    };
    let mut s = Stabilizer::builder().reference(reference(None)).build().expect("builds");
    assert!(matches!(s.push(frames[0].view()), Err(Error::InvalidParameter { .. })));
    assert!(matches!(s.push_at(frames[0].view(), 0), Err(Error::InvalidParameter { .. })));
    s.push_at_position(frames[0].view(), 0.0).expect("position 0");
    assert!(matches!(s.push_at_position(frames[1].view(), 1.0), Err(Error::OutsideStack { .. })));
    // With a pullback, push derives the position from the frame index.
    let p = Pullback { start_m: 0.0, speed_m_s: 2.5e-3, frame_period_s: 0.01 };
    let mut s = Stabilizer::builder().reference(reference(Some(p))).build().expect("builds");
    for f in &frames {
        s.push(f.view()).expect("inside the stack");
    }
    let bad = Pullback { frame_period_s: 0.0, ..p };
    assert!(Stabilizer::builder().reference(reference(Some(bad))).build().is_err());
}

/// The catheter simulator's ruler recording with strong NURD of its own: the calibration's
/// rotations follow the true group rotations of the entries.
#[test]
fn simulated_ruler_stack_with_strong_nurd() {
    let base = CatheterParams::from_style(Style::Phantom, NurdLevel::Strong, 21)
        .expect("params")
        .internal_pullback(2e-3, 1.5e-3);
    let outer = base.sheath.inner_radius_m + base.sheath.thickness_m;
    let params = base.ruler_recording(outer + 0.3 * base.optics.range_m, 1.0, 0.3e-3);
    let mut sim = CatheterSim::new(params, 256, 256, 21).expect("sim").with_sheath_seed(4);
    let (mut frames, mut positions, mut truth) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..40 {
        let f = sim.next_frame().expect("frame");
        positions.push(f.pullback_m);
        truth.push(f.rotation_px() as f64);
        frames.push(f.image);
    }
    let cal = ReferenceStack::calibrate(&frames, &positions, &RulerModel::new(0.3e-3)).expect("calibrates");
    let est: Vec<f64> = cal.stack.entries().iter().map(|e| e.rotation_px).collect();
    let off = truth.iter().zip(&est).map(|(t, e)| t - e).sum::<f64>() / 40.0;
    let rms = (truth.iter().zip(&est).map(|(t, e)| (t - e - off).powi(2)).sum::<f64>() / 40.0).sqrt();
    let mean = truth.iter().sum::<f64>() / 40.0;
    let spread = (truth.iter().map(|t| (t - mean).powi(2)).sum::<f64>() / 40.0).sqrt();
    assert!(spread > 3.0, "the recording should have NURD of its own: spread {spread:.2} px");
    assert!(rms < 0.3 * spread && rms < 2.0, "rotation error {rms:.2} px RMS vs spread {spread:.2} px");
}
