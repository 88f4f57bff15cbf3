//! `eval::WarpScore`: circular errors, the drift summary, and refused mismatches.

use oct_core::WarpVector;
use oct_denurd::eval::{WarpScore, mean_std};

#[test]
fn rotation_errors_are_circular_and_the_summary_shows_the_drift() {
    let n = 16;
    let mut s = WarpScore::default();
    assert!(s.is_empty());
    // The estimate drifts by 0.1 px a frame; across the seam (15.9 vs 0.0) it is 0.1 off, not 15.9.
    for k in 0..10 {
        let truth = WarpVector::constant(n, 0.0).unwrap();
        let est = WarpVector::constant(n, (n as f32 - 0.1 * k as f32).rem_euclid(n as f32)).unwrap();
        s.push(&est, &truth).unwrap();
    }
    assert_eq!(s.len(), 10);
    let e = s.rotation_errors();
    for (k, x) in e.iter().enumerate() {
        assert!((x + 0.1 * k as f64).abs() < 1e-5, "frame {k}: {x}");
    }
    let r = s.rotation_summary(3);
    assert!((r.first + 0.1).abs() < 1e-5 && (r.last + 0.8).abs() < 1e-5, "{r:?}");
    assert!((r.mean_abs - 0.45).abs() < 1e-5);
    let m = s.mse_summary(100);
    let (mean, std) = mean_std(s.mse());
    assert_eq!((m.mean, m.std), (mean, std));
    assert!((m.first - m.mean).abs() < 1e-12 && (m.last - m.mean).abs() < 1e-12, "a window longer than the series");
    assert!((s.mse()[9] - 0.81).abs() < 1e-4);
}

#[test]
fn mismatched_lengths_are_refused_and_nothing_is_recorded() {
    let mut s = WarpScore::default();
    let r = s.push(&WarpVector::zeros(8).unwrap(), &WarpVector::zeros(9).unwrap());
    assert!(r.is_err());
    assert!(s.is_empty() && s.rotation_errors().is_empty());
    assert_eq!(mean_std(&[]), (0.0, 0.0));
}
