//! The classical IVUS baseline on generated frames, and its input checks.

use ndarray::Array2;
use oct_acenet::data::Task;
use oct_acenet::metrics::{PRESENCE_THRESHOLD, score};
use oct_acenet::{Error, IvusPathSearchEncoder, IvusPathSearchParams, SurfaceEncoder};
use oct_core::FrameView;

#[test]
fn the_baseline_finds_lumen_and_wall_on_generated_frames() {
    let mut enc = IvusPathSearchEncoder::default();
    let frames = Task::Ivus.generate_many(256, 256, 300, 12).unwrap();
    let (mut lumen, mut wall, mut cath) = (0.0, 0.0, 0.0);
    for f in &frames {
        let p = enc.encode(FrameView::new(f.image.view()).unwrap()).unwrap();
        assert_eq!(p.len(), 5);
        let sc = score(&p, &f.surfaces, 256, PRESENCE_THRESHOLD).unwrap();
        cath += sc[0].mbd / 12.0;
        lumen += sc[1].dice / 12.0;
        wall += sc[2].dice / 12.0;
    }
    // Measured 2026-12-24 on these frames (seeds 300..311, 256 x 256): catheter MBD
    // 0.836 px, lumen DSC 0.982, wall DSC 0.896. Each guarded within 2x: the MBD, and the
    // missing 1 - DSC.
    assert!(cath <= 2.0 * 0.836, "catheter MBD {cath} (measured 0.836)");
    assert!(1.0 - lumen <= 2.0 * (1.0 - 0.982), "lumen Dice {lumen} (measured 0.982)");
    assert!(1.0 - wall <= 2.0 * (1.0 - 0.896), "wall Dice {wall} (measured 0.896)");
}

#[test]
fn bad_input_and_parameters_are_refused() {
    let mut enc = IvusPathSearchEncoder::default();
    assert!(matches!(
        enc.encode(FrameView::new(Array2::<f32>::zeros((64, 32)).view()).unwrap()),
        Err(Error::FrameShape { .. })
    ));
    for p in [
        IvusPathSearchParams { catheter_band: 0.0, ..Default::default() },
        IvusPathSearchParams { catheter_band: f32::NAN, ..Default::default() },
        IvusPathSearchParams { wall_min: 60, wall_max: 10, ..Default::default() },
        IvusPathSearchParams { plaque_ratio: 1.0, ..Default::default() },
        IvusPathSearchParams { step: 0, ..Default::default() },
    ] {
        assert!(matches!(IvusPathSearchEncoder::new(p), Err(Error::InvalidParameter { .. })));
    }
    // A blank frame is answered, not a panic.
    let s = enc.encode(FrameView::new(Array2::<f32>::zeros((64, 128)).view()).unwrap()).unwrap();
    assert_eq!(s.n_alines(), 64);
}
