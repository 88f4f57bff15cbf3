//! Per-object scores as the thesis reports them (sec. 3.4.2): Jaccard index and Dice
//! coefficient of the decoded masks, and the mean boundary distance over every A-line with
//! the depth-`H` penalty: where an object is absent its coordinate counts as `H` (the
//! A-line length), so a false presence or a missed one costs the distance to `H`.
//! Presence is binarised at a threshold (0.6 in the thesis).

use oct_core::metrics::{dice, jaccard};
use oct_core::text::List;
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
            expected: "must be in [0, 1]".into(),
        });
    }
    let h = depth as f64;
    let mut out = Vec::with_capacity(truth.len());
    for t in truth.surfaces() {
        let p = predicted.get(t.name()).ok_or_else(|| Error::InvalidParameter {
            name: "predicted",
            value: t.name().to_string(),
            expected: "has no object of this name".into(),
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

/// The two boundaries a contact controller needs, per A-line, in native pixels: the
/// sheath's outer boundary and the tissue surface with its presence.
#[derive(Debug, Clone, PartialEq)]
pub struct SheathTissue {
    /// Outer sheath boundary (px).
    pub sheath: Vec<f32>,
    /// Tissue surface (px).
    pub tissue: Vec<f32>,
    /// Tissue presence in `[0, 1]`.
    pub presence: Vec<f32>,
}

impl SheathTissue {
    /// The names the sheath may go by, in order of preference.
    pub const SHEATH_NAMES: [&'static str; 2] = ["sheath", "catheter"];
    /// The names the tissue may go by, in order of preference.
    pub const TISSUE_NAMES: [&'static str; 2] = ["tissue", "mucosa"];

    /// Whether an encoder segmenting `objects` gives a sheath and a tissue surface
    /// ([`SheathTissue::from_set`] finds both in its results).
    pub fn fits<S: AsRef<str>>(objects: &[S]) -> bool {
        let has = |names: &[&str]| objects.iter().any(|o| names.contains(&o.as_ref()));
        has(&Self::SHEATH_NAMES) && has(&Self::TISSUE_NAMES)
    }

    /// Picks the boundaries out of a surface set by name: the `sheath`'s (or `catheter`'s)
    /// lower boundary, and the upper boundary of `tissue` or else `mucosa` (the layer whose
    /// top is the surface). `None` when the set has neither pair.
    pub fn from_set(set: &SurfaceSet) -> Option<Self> {
        let first = |names: &[&str]| names.iter().find_map(|n| set.get(n));
        let sheath = first(&Self::SHEATH_NAMES)?;
        let tissue = first(&Self::TISSUE_NAMES)?;
        Some(Self {
            sheath: sheath.lower().to_vec(),
            tissue: tissue.upper().to_vec(),
            presence: tissue.presence().to_vec(),
        })
    }
}

/// How far a sheath + tissue result is from the truth, in native pixels.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Agreement {
    /// Mean absolute error of the outer sheath boundary over all A-lines (px).
    pub sheath_px: f64,
    /// Mean absolute error of the tissue surface over the A-lines where both the result
    /// and the truth see tissue (px); 0 when there is none.
    pub tissue_px: f64,
    /// Fraction of A-lines where the binarised presence agrees with the truth.
    pub presence: f64,
    /// A-lines the tissue error is taken over.
    pub tissue_alines: usize,
}

/// Compares `predicted` with `truth` (same A-line count), presence binarised at
/// `threshold` (the truth at 0.5).
///
/// ```
/// use oct_acenet::metrics::{agreement, SheathTissue};
/// let t = SheathTissue { sheath: vec![10.0; 4], tissue: vec![30.0; 4], presence: vec![1.0, 1.0, 1.0, 0.0] };
/// let p = SheathTissue { sheath: vec![11.0; 4], tissue: vec![33.0, 30.0, 30.0, 90.0], presence: vec![1.0; 4] };
/// let a = agreement(&p, &t, 0.6)?;
/// assert_eq!((a.sheath_px, a.tissue_px, a.presence, a.tissue_alines), (1.0, 1.0, 0.75, 3));
/// # Ok::<(), oct_acenet::Error>(())
/// ```
pub fn agreement(predicted: &SheathTissue, truth: &SheathTissue, threshold: f32) -> Result<Agreement> {
    let n = truth.sheath.len();
    let lens = [
        truth.tissue.len(),
        truth.presence.len(),
        predicted.sheath.len(),
        predicted.tissue.len(),
        predicted.presence.len(),
    ];
    if n == 0 || lens.iter().any(|&l| l != n) {
        return Err(Error::InvalidParameter {
            name: "agreement",
            value: format!("{n} vs {}", List(&lens)),
            expected: "every vector must have the truth's (non-zero) A-line count".into(),
        });
    }
    let sheath_px = (0..n).map(|i| (predicted.sheath[i] - truth.sheath[i]).abs() as f64).sum::<f64>() / n as f64;
    let (mut sum, mut count, mut agree) = (0.0, 0usize, 0usize);
    for i in 0..n {
        let (p, t) = (predicted.presence[i] >= threshold, truth.presence[i] >= 0.5);
        agree += usize::from(p == t);
        if p && t {
            sum += (predicted.tissue[i] - truth.tissue[i]).abs() as f64;
            count += 1;
        }
    }
    Ok(Agreement {
        sheath_px,
        tissue_px: if count > 0 { sum / count as f64 } else { 0.0 },
        presence: agree as f64 / n as f64,
        tissue_alines: count,
    })
}
