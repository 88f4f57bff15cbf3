//! Per-object scores as the thesis reports them (sec. 3.4.2): Jaccard index and Dice
//! coefficient of the decoded masks, and the mean boundary distance over every A-line with
//! the depth-`H` penalty: where an object is absent its coordinate counts as `H` (the
//! A-line length), so a false presence or a missed one costs the distance to `H`.
//! Presence is binarised at a threshold (0.6 in the thesis).

use oct_core::metrics::{dice, jaccard};
use oct_core::{Surface, SurfaceSet};

use crate::{Error, Result};

/// The thesis' presence threshold.
pub const PRESENCE_THRESHOLD: f32 = 0.6;

/// Scores of one object.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObjectScore {
    /// Object name.
    pub name: String,
    /// Jaccard index of the masks.
    pub jaccard: f64,
    /// Dice coefficient of the masks.
    pub dice: f64,
    /// Mean boundary distance (px) over all A-lines, absent = `H`.
    pub mbd: f64,
}

fn binarised(s: &Surface, threshold: f32) -> Result<Surface> {
    let p: Vec<f32> = s.presence().iter().map(|&v| if v >= threshold { 1.0 } else { 0.0 }).collect();
    Ok(Surface::new(s.name(), s.upper().to_vec(), s.lower().to_vec(), p)?)
}

/// Scores every object of `truth` against the object of the same name in `predicted`,
/// for frames `depth` samples deep, presence binarised at `threshold`.
///
/// ```
/// use oct_acenet::metrics::{score, PRESENCE_THRESHOLD};
/// use oct_core::{Surface, SurfaceSet};
/// let t = SurfaceSet::new(vec![Surface::new("lumen", vec![10.0; 4], vec![20.0; 4], vec![1.0; 4])?])?;
/// // Predicted 2 px too deep on A-line 0 and falsely absent on A-line 3.
/// let p = SurfaceSet::new(vec![Surface::new("lumen", vec![12.0, 10.0, 10.0, 10.0], vec![22.0, 20.0, 20.0, 20.0], vec![1.0, 0.9, 0.7, 0.2])?])?;
/// let s = &score(&p, &t, 64, PRESENCE_THRESHOLD)?[0];
/// // MBD: (2 + 2) / 2 on A-line 0, (|10 - 64| + |20 - 64|) / 2 on A-line 3, over 4 A-lines.
/// assert!((s.mbd - (2.0 + 49.0) / 4.0).abs() < 1e-9);
/// # Ok::<(), oct_acenet::Error>(())
/// ```
pub fn score(predicted: &SurfaceSet, truth: &SurfaceSet, depth: usize, threshold: f32) -> Result<Vec<ObjectScore>> {
    if !(0.0..=1.0).contains(&threshold) {
        return Err(Error::InvalidParameter {
            name: "threshold",
            value: threshold.to_string(),
            reason: "must be in [0, 1]",
        });
    }
    let h = depth as f64;
    let mut out = Vec::with_capacity(truth.len());
    for t in truth.surfaces() {
        let p = predicted.get(t.name()).ok_or_else(|| Error::InvalidParameter {
            name: "predicted",
            value: t.name().to_string(),
            reason: "has no object of this name",
        })?;
        if p.n_alines() != t.n_alines() {
            return Err(Error::FrameShape {
                got: (p.n_alines(), depth),
                reason: format!("`{}` has {} A-lines, the truth {}", t.name(), p.n_alines(), t.n_alines()),
            });
        }
        let (pb, tb) = (binarised(p, threshold)?, binarised(t, 0.5)?);
        let (pm, tm) = (pb.mask(depth), tb.mask(depth));
        let n = t.n_alines();
        let coord = |s: &Surface, i: usize| -> (f64, f64) {
            if s.is_present(i) { (s.upper()[i] as f64, s.lower()[i] as f64) } else { (h, h) }
        };
        let mbd = (0..n)
            .map(|i| {
                let (a, b) = (coord(&pb, i), coord(&tb, i));
                0.5 * ((a.0 - b.0).abs() + (a.1 - b.1).abs())
            })
            .sum::<f64>()
            / n as f64;
        out.push(ObjectScore {
            name: t.name().to_string(),
            jaccard: jaccard(pm.view(), tm.view())?,
            dice: dice(pm.view(), tm.view())?,
            mbd,
        });
    }
    Ok(out)
}
