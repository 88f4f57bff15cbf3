//! The stabiliser variants of the evaluation (sec. 2.7.1, Table 2.2), by name: the
//! classical ablations, each changing one thing of the default fusion, and the learned
//! branches with the thesis' gains. The `denurd-eval` example runs them in lockstep on the
//! same frames; a user can run any of them on their own video.
//!
//! ```
//! use oct_denurd::FusionParams;
//! use oct_denurd::eval::ablations::classical;
//! let variants = classical(FusionParams::default())?;
//! let names: Vec<&str> = variants.iter().map(|(n, _)| *n).collect();
//! assert_eq!(names[0], "fusion");
//! assert!(names.contains(&"rotation only") && names.contains(&"thesis fusion"));
//! # Ok::<(), oct_denurd::Error>(())
//! ```

#[cfg(feature = "nn")]
use std::path::Path;

#[cfg(feature = "nn")]
use burn::prelude::Device;

#[cfg(feature = "nn")]
use crate::cnn::{CnnRotationEstimator, CnnWarpEstimator};
use crate::{ConsensusRotation, FusionMode, FusionParams, Result, RotationEstimator, SheathRotation, Stabilizer};

/// A named stabiliser.
pub type Variant = (&'static str, Stabilizer);

/// The classical variants: `fusion` (the default, `fusion` parameters), then the ablations
/// `thesis fusion` (eq. 2.10 as printed: no gate, no loop check, no absolute warp), `no gate`,
/// `no loop check`, `no absolute`, `consensus rot.` (consensus rotation instead of the sheath
/// FFT), `mean-pull fusion` (the filter on the mean only), `warp only` (kp 1, ki 0),
/// `rotation only` (kp 0) and `absolute only` (kp 0 with the absolute warp).
pub fn classical(fusion: FusionParams) -> Result<Vec<Variant>> {
    let with = |f: FusionParams, abs: bool, rot: Option<Box<dyn RotationEstimator>>| {
        let mut b = Stabilizer::builder().fusion(f).absolute_warp(abs);
        if let Some(r) = rot {
            b = b.rotation_estimator(r);
        }
        b.build()
    };
    let printed = FusionParams { gate: None, warp_error: None, ..fusion };
    let rot_only = FusionParams { kp: 0.0, ki: 0.0, adapt: None, gate: None, warp_error: None, ..fusion };
    let warp_only = FusionParams { kp: 1.0, ki: 0.0, adapt: None, gate: None, warp_error: None, ..fusion };
    Ok(vec![
        ("fusion", Stabilizer::builder().fusion(fusion).build()?),
        ("thesis fusion", with(printed, false, Some(Box::new(SheathRotation::default())))?),
        ("no gate", with(FusionParams { gate: None, ..fusion }, true, None)?),
        ("no loop check", with(FusionParams { warp_error: None, ..fusion }, true, None)?),
        ("no absolute", with(fusion, false, None)?),
        ("consensus rot.", with(fusion, true, Some(Box::new(ConsensusRotation::default())))?),
        ("mean-pull fusion", with(FusionParams { mode: FusionMode::GroupOnly, ..fusion }, true, None)?),
        ("warp only", with(warp_only, false, None)?),
        ("rotation only", with(rot_only, false, None)?),
        ("absolute only", with(rot_only, true, None)?),
    ])
}

/// The learned variants on the shipped weights, or on `weights` (a folder with `warp/` and
/// `rotation/` model folders): `CNN fusion P2` / `P1` / `P3` (both CNN branches with the
/// gains of Table 2.2: kp 0.85 / 0.55 / 0.95, ki 1e-4 / 1e-3 / 1e-5), `CNN A only` (CNN warp
/// and sheath FFT rotation, P2), `CNN B only` (graph search and CNN rotation, P2) and
/// `CNN A+DP fusion` (the CNN warp with the continuity search). `fusion` supplies every
/// other setting. Needs the `nn` feature.
#[cfg(feature = "nn")]
pub fn learned(fusion: FusionParams, weights: Option<&Path>) -> Result<Vec<Variant>> {
    let warp = || -> Result<CnnWarpEstimator> {
        match weights {
            Some(d) => CnnWarpEstimator::load(d.join("warp"), &Device::flex()),
            None => CnnWarpEstimator::shipped(),
        }
    };
    let rotation = || -> Result<CnnRotationEstimator> {
        match weights {
            Some(d) => CnnRotationEstimator::load(d.join("rotation"), &Device::flex()),
            None => CnnRotationEstimator::shipped(),
        }
    };
    let make = |a: bool, b: bool, kp: f32, ki: f32| -> Result<Stabilizer> {
        let mut bld = Stabilizer::builder().fusion(FusionParams { kp, ki, ..fusion });
        if a {
            bld = bld.warp_estimator(Box::new(warp()?));
        }
        if b {
            bld = bld.rotation_estimator(Box::new(rotation()?));
        }
        bld.build()
    };
    let dp = Stabilizer::builder()
        .fusion(fusion)
        .warp_estimator(Box::new(warp()?.with_continuity(true)))
        .rotation_estimator(Box::new(rotation()?))
        .build()?;
    Ok(vec![
        ("CNN fusion P2", make(true, true, 0.85, 1e-4)?),
        ("CNN fusion P1", make(true, true, 0.55, 1e-3)?),
        ("CNN fusion P3", make(true, true, 0.95, 1e-5)?),
        ("CNN A only", make(true, false, 0.85, 1e-4)?),
        ("CNN B only", make(false, true, 0.85, 1e-4)?),
        ("CNN A+DP fusion", dp),
    ])
}
