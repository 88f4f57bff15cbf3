//! Training data for the learned De-NURD branches drawn from the catheter simulator instead
//! of the 2-D warp generator: consecutive frames of a simulated video, whose speckle
//! decorrelates with the pullback and whose NURD comes from the motor, as in a real video.

use super::{CatheterParams, CatheterSim};
use crate::synth::Rng;
use crate::synth::nurd::{RotationSample, WarpPair};
use crate::{Error, Result, WarpVector, warp};

/// Most samples one call makes (each needs a rendered frame).
pub const MAX_SAMPLES: usize = 100_000;

fn check_count(count: usize) -> Result<()> {
    if count == 0 || count > MAX_SAMPLES {
        return Err(Error::param("count", count, format!("must be in 1..={MAX_SAMPLES}")));
    }
    Ok(())
}

/// `count` branch-A pairs from one simulated video: `reference` is frame `k - 1`,
/// `distorted` frame `k`, and `warp` the true relative warp between them
/// (`distorted[i] ~ reference[(i + warp[i]) mod n]`, exact up to speckle decorrelation,
/// tissue motion and noise).
///
/// ```
/// use oct_core::synth::catheter::{training, CatheterParams, NurdLevel, Style};
/// let p = CatheterParams::from_style(Style::Clinical, NurdLevel::Strong, 3)?;
/// let pairs = training::warp_pairs(&p, 128, 96, 3, 2)?;
/// assert_eq!(pairs.len(), 2);
/// assert_eq!(pairs[0].warp.len(), 128);
/// # Ok::<(), oct_core::Error>(())
/// ```
pub fn warp_pairs(
    params: &CatheterParams,
    n_alines: usize,
    depth: usize,
    seed: u64,
    count: usize,
) -> Result<Vec<WarpPair>> {
    check_count(count)?;
    let mut sim = CatheterSim::new(params.clone(), n_alines, depth, seed)?;
    let mut prev = sim.next_frame()?;
    let mut out = Vec::with_capacity(count);
    for _ in 0..count {
        let next = sim.next_frame()?;
        let rel = prev.warp_absolute.inverse().compose(&next.warp_absolute)?;
        out.push(WarpPair { reference: prev.image, distorted: next.image.clone(), warp: rel });
        prev = next;
    }
    Ok(out)
}

/// `count` branch-B samples from one simulated video: `reference` is frame 0, `newest`
/// frame `k` with its true warp relative to frame 0 (`rotation` its mean), and
/// `previous_corrected` frame `k - 1` corrected by its true relative warp and then rotated
/// by a residual error `delta`, `|delta| <= max_delta`.
pub fn rotation_samples(
    params: &CatheterParams,
    n_alines: usize,
    depth: usize,
    seed: u64,
    count: usize,
    max_delta: f32,
) -> Result<Vec<RotationSample>> {
    check_count(count)?;
    if !(max_delta.is_finite() && max_delta >= 0.0) {
        return Err(Error::param("max_delta", max_delta, "must be finite and >= 0"));
    }
    let mut sim = CatheterSim::new(params.clone(), n_alines, depth, seed)?;
    let mut rng = Rng::derive(seed, 0xB0B);
    let first = sim.next_frame()?;
    let mut prev = (first.image.clone(), WarpVector::zeros(n_alines)?);
    let mut out = Vec::with_capacity(count);
    for _ in 0..count {
        let f = sim.next_frame()?;
        let delta = rng.range(-(max_delta as f64), max_delta as f64) as f32;
        let corrected = warp::correct(prev.0.view(), &prev.1)?;
        let previous_corrected = warp::rotate(corrected.view(), delta)?;
        out.push(RotationSample {
            reference: first.image.clone(),
            previous_corrected,
            newest: f.image.clone(),
            rotation: f.warp_relative.mean(),
            delta,
            warp: f.warp_relative.clone(),
        });
        prev = (f.image, f.warp_relative);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::catheter::{NurdLevel, Style};

    fn mse(a: &ndarray::Array2<f32>, b: &ndarray::Array2<f32>) -> f64 {
        a.iter().zip(b.iter()).map(|(&x, &y)| ((x - y) as f64).powi(2)).sum::<f64>() / a.len() as f64
    }

    #[test]
    fn pairs_carry_the_true_relative_warp() {
        let mut p = CatheterParams::from_style(Style::Clean, NurdLevel::Strong, 4).unwrap();
        p.optics.noise_floor = 1e-8;
        for pair in warp_pairs(&p, 512, 128, 4, 3).unwrap() {
            let aligned = warp::apply(pair.reference.view(), &pair.warp).unwrap();
            let (e_true, e_none) = (mse(&aligned, &pair.distorted), mse(&pair.reference, &pair.distorted));
            assert!(e_true < 0.6 * e_none, "aligned {e_true:.5} vs unaligned {e_none:.5}");
        }
    }

    #[test]
    fn rotation_samples_report_the_mean_warp_and_bounded_delta() {
        let p = CatheterParams::from_style(Style::Random, NurdLevel::Mild, 6).unwrap();
        let s = rotation_samples(&p, 256, 96, 6, 3, 1.5).unwrap();
        for r in &s {
            assert!((r.rotation - r.warp.mean()).abs() < 1e-6);
            assert!(r.delta.abs() <= 1.5);
            assert_eq!(r.newest.dim(), (256, 96));
        }
        assert!(warp_pairs(&p, 256, 96, 6, 0).is_err());
        assert!(rotation_samples(&p, 256, 96, 6, 1, f32::NAN).is_err());
    }
}
