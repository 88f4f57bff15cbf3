//! A per-frame quality score for any sheath + tissue result, from the image evidence
//! along it: does the frame show a bright-to-dark step at the reported outer sheath
//! boundary, a rising edge at the reported tissue surface, tissue right past the sheath
//! on contact arcs, and no strong edge where the tissue is called absent?
//!
//! The score needs no ground truth and no knowledge of the encoder, so it checks ACE-Net
//! and the classical path search alike ([`SurfaceEncoder::encode_scored`]). Its
//! calibration (how it falls with the true error) is in `docs/acenet.md`.
//!
//! [`SurfaceEncoder::encode_scored`]: crate::SurfaceEncoder::encode_scored

use ndarray::Array2;
use oct_core::FrameView;
use serde::{Deserialize, Serialize};

use crate::metrics::SheathTissue;
use crate::{Error, Result};

/// Evidence for one frame's result, each part the fraction of A-lines it holds on.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrameQuality {
    /// Overall score in `[0, 1]`: `0.3 sheath + 0.7 tissue`, scaled down by
    /// `sheath / 0.5` when the sheath holds on fewer than half its A-lines (without a
    /// sheath the tissue calls mean nothing: a frame of noise, where "no tissue" is
    /// trivially backed, scored 0.7 before).
    pub score: f32,
    /// A-lines (off contact arcs) with a bright-to-dark step at the outer sheath boundary.
    pub sheath: f32,
    /// A-lines whose tissue call is backed by the image: an edge at the reported surface
    /// where present (tissue past the sheath on contact), no strong edge where absent.
    pub tissue: f32,
    /// The frame's noise spread (display units), the unit of every edge test.
    pub sigma: f32,
}

/// Edge score (in noise units) a boundary must show to count as supported.
pub const EDGE_Z: f32 = 3.0;

/// Level (noise units over the floor) no window of the lumen between the sheath and a
/// stand-off surface may reach (means over `2 x 5` samples): brighter, and the reported
/// surface lies under tissue already seen.
pub const LUMEN_Z: f32 = 1.5 * EDGE_Z;

/// Scores `result` against `frame` (`(n_alines, depth)`, display units).
///
/// ```
/// use oct_acenet::{PathSearchEncoder, PathSearchParams, SurfaceEncoder, metrics::SheathTissue, quality};
/// use oct_core::synth::OctScene;
/// let scene = OctScene::builder(256, 256).seed(3).build()?.render()?;
/// let frame = oct_core::FrameView::try_from(&scene.image)?;
/// let found = PathSearchEncoder::new(PathSearchParams::default())?.encode(frame)?;
/// let mut st = SheathTissue::from_set(&found).unwrap();
/// let good = quality::assess(frame, &st)?.score;
/// st.tissue.iter_mut().for_each(|t| *t = (*t + 25.0).min(255.0)); // a wrong surface
/// assert!(quality::assess(frame, &st)?.score < good);
/// # Ok::<(), oct_acenet::Error>(())
/// ```
pub fn assess(frame: FrameView<'_>, result: &SheathTissue) -> Result<FrameQuality> {
    let frame = frame.array();
    let (n, depth) = frame.dim();
    if [result.sheath.len(), result.tissue.len(), result.presence.len()].iter().any(|&l| l != n) || n < 8 || depth < 32
    {
        return Err(Error::FrameShape {
            got: (n, depth),
            reason: format!(
                "quality needs >= 8 A-lines, >= 32 depth and a result with as many A-lines (it has {})",
                result.sheath.len()
            ),
        });
    }
    // A-line average over 5 (circular), as the classical encoder sees it.
    let mut img = Array2::<f32>::zeros((n, depth));
    for i in 0..n {
        for k in 0..5 {
            let row = frame.row((i + n + k - 2) % n);
            img.row_mut(i).zip_mut_with(&row, |a, &b| *a += 0.2 * b);
        }
    }
    let w = 5usize;
    // Noise floor from the low quantiles past the reported sheath.
    let stride = (n / 128).max(1);
    let mut sample: Vec<f32> = Vec::new();
    for i in (0..n).step_by(stride) {
        let s = (result.sheath[i].max(0.0) as usize + 4).min(depth);
        sample.extend((s..depth).step_by(2).map(|d| img[[i, d]]));
    }
    if sample.len() < 16 {
        return Err(Error::FrameShape {
            got: (n, depth),
            reason: "the sheath leaves no depth to estimate the noise".into(),
        });
    }
    let q = |v: &mut Vec<f32>, f: f64| {
        let k = ((v.len() - 1) as f64 * f) as usize;
        *v.select_nth_unstable_by(k, f32::total_cmp).1
    };
    let (q05, q20) = (q(&mut sample, 0.05), q(&mut sample, 0.20));
    let sigma = ((q20 - q05) / 0.803).max(1e-6);
    let floor = q20 + 0.842 * sigma;
    let mut prefix = vec![0.0f32; depth + 1];
    let (mut sheath_ok, mut sheath_n, mut tissue_ok) = (0usize, 0usize, 0usize);
    for i in 0..n {
        for d in 0..depth {
            prefix[d + 1] = prefix[d] + img[[i, d]];
        }
        let mean = |a: usize, b: usize| {
            let (a, b) = (a.min(depth), b.min(depth));
            if b > a { (prefix[b] - prefix[a]) / (b - a) as f32 } else { floor }
        };
        let s = result.sheath[i].round().clamp(0.0, (depth - 1) as f32) as usize;
        let present = result.presence[i] >= 0.5;
        let t = result.tissue[i].round().clamp(0.0, (depth - 1) as f32) as usize;
        let contact = present && t <= s + 3;
        if !contact {
            sheath_n += 1;
            let step = (0..=2)
                .map(|o| mean((s + o).saturating_sub(w), s + o) - mean(s + o + 1, s + o + 1 + w))
                .fold(f32::MIN, f32::max);
            // Past the outer boundary lies the lumen (near the floor) up to the tissue; a
            // boundary placed inside the sheath has sheath past it.
            let gap_end = if present { t.min(s + 2 * w) } else { s + 2 * w };
            let past = if gap_end > s + w { (mean(s + w, gap_end) - floor) / sigma } else { 0.0 };
            sheath_ok += usize::from(step / sigma >= EDGE_Z && past < EDGE_Z);
        }
        // Best rising edge anywhere past the sheath (for absent A-lines).
        let edge = |d: usize| {
            let above = mean(d.saturating_sub(2 * w).max(s + 4), d.max(s + 5));
            ((mean(d, d + w) - above.max(floor)) / sigma).min((mean(d + w, d + 3 * w) - floor) / sigma)
        };
        let ok = if contact {
            (mean(s + 4, s + 4 + w) - floor) / sigma >= EDGE_Z
        } else if present {
            // A rising edge at the surface, and lumen above it: a surface reported under
            // tissue already seen (a reflector taken for the first, faint surface; a grey
            // lumen read as tissue) has bright samples between the sheath and it.
            let edge_ok = (t.saturating_sub(2)..=(t + 2).min(depth - 1)).map(edge).fold(f32::MIN, f32::max) >= EDGE_Z;
            let (a, b) = (s + 2 * w, t.saturating_sub(w));
            let brightest = (a..b.saturating_sub(2 * w)).step_by(w).map(|d| mean(d, d + 2 * w)).fold(floor, f32::max);
            let lumen_ok = (brightest - floor) / sigma < LUMEN_Z;
            edge_ok && lumen_ok
        } else {
            (s + 8..depth.saturating_sub(w)).step_by(2).map(edge).fold(f32::MIN, f32::max) < 2.0 * EDGE_Z
        };
        tissue_ok += usize::from(ok);
    }
    let sheath = if sheath_n > 0 { sheath_ok as f32 / sheath_n as f32 } else { 1.0 };
    let tissue = tissue_ok as f32 / n as f32;
    let gate = (sheath / 0.5).min(1.0);
    Ok(FrameQuality { score: (0.3 * sheath + 0.7 * tissue) * gate, sheath, tissue, sigma })
}
