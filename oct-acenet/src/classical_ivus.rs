//! The classical IVUS baseline: catheter, lumen, vessel wall, plaque and calcium from
//! edge costs, circular optimal-path searches and rules.
//!
//! 1. Smoothing across `aline_smoothing` A-lines and 3 depth samples (speckle).
//! 2. **Catheter**: the brightest ridge in the first `catheter_band` of the depth, followed
//!    by a circular path search (at most 1 px change per A-line); the ring is reported from
//!    `0.8 / 0.9` to `1 / 0.9` of the ridge depth (the ring's reflection peaks inside it).
//! 3. **Acoustic shadow**: A-lines whose far half is darker than `shadow_level` lie behind
//!    calcium.
//! 4. **Lumen**: from the catheter to the blood -> intima edge: minus the contrast between
//!    windows below and above each depth, a circular path search with smoothness.
//! 5. **Wall** (intima + media): from the lumen to the next rising edge after the dark
//!    media, searched `wall_min..wall_max` px past the lumen.
//! 6. **Plaque**: where the wall is thicker than `plaque_ratio` x its median thickness
//!    around the circumference (so plaque must cover less than half of it), from the lumen
//!    to the wall's outer boundary minus that median thickness.
//! 7. **Calcium**: on shadowed A-lines, the bright band in front of the shadow: its last
//!    sample above half its peak and the first, going back.
//!
//! A baseline, not a product: it has no notion of anatomy beyond these rules.

use ndarray::Array2;
use oct_core::{FrameView, Surface, SurfaceSet};

use crate::classical::circular_path;
use crate::{Error, Result, SurfaceEncoder};

/// Settings of [`IvusPathSearchEncoder`] (depths in pixels of the frame given).
#[derive(Debug, Clone, PartialEq)]
pub struct IvusPathSearchParams {
    /// Fraction of the depth searched for the catheter ridge.
    pub catheter_band: f32,
    /// A-lines averaged before the search.
    pub aline_smoothing: usize,
    /// Contrast window (px).
    pub edge_window: usize,
    /// Maximum change of the lumen / wall paths between neighbouring A-lines (px).
    pub step: usize,
    /// Cost per px of path change.
    pub smoothness: f32,
    /// Past the catheter, px ignored before the lumen search (the ring's tail).
    pub guard: usize,
    /// Wall search range past the lumen (px).
    pub wall_min: usize,
    /// Wall search range past the lumen (px).
    pub wall_max: usize,
    /// Plaque where the wall exceeds this multiple of its median thickness.
    pub plaque_ratio: f32,
    /// Mean display value of the far half below which an A-line is shadowed.
    pub shadow_level: f32,
}

impl Default for IvusPathSearchParams {
    fn default() -> Self {
        Self {
            catheter_band: 0.2,
            aline_smoothing: 5,
            edge_window: 4,
            step: 3,
            smoothness: 0.02,
            guard: 4,
            wall_min: 6,
            wall_max: 60,
            plaque_ratio: 1.3,
            shadow_level: 0.08,
        }
    }
}

/// Classical IVUS segmentation into `catheter`, `lumen`, `wall`, `plaque`, `calcium` (the
/// objects of the IVUS generator and of the shipped IVUS ACE-Net).
#[derive(Debug, Clone)]
pub struct IvusPathSearchEncoder {
    params: IvusPathSearchParams,
    smooth: Array2<f32>,
}

impl IvusPathSearchEncoder {
    /// An encoder with `params` (checked).
    pub fn new(params: IvusPathSearchParams) -> Result<Self> {
        let bad = |name: &'static str, v: String, reason: &'static str| {
            Err(Error::InvalidParameter { name, value: v, expected: reason.into() })
        };
        if params.catheter_band.is_nan() || params.catheter_band <= 0.0 || params.catheter_band >= 0.8 {
            return bad("catheter_band", params.catheter_band.to_string(), "in (0, 0.8)");
        }
        if params.aline_smoothing == 0 || params.edge_window == 0 || params.step == 0 {
            return bad("aline_smoothing / edge_window / step", "0".into(), "must be positive");
        }
        if params.wall_min >= params.wall_max {
            return bad("wall_min", params.wall_min.to_string(), "must be below wall_max");
        }
        let smooth_ok = params.smoothness >= 0.0 && params.smoothness.is_finite();
        let ratio_ok = params.plaque_ratio > 1.0 && params.plaque_ratio.is_finite();
        if !smooth_ok || !ratio_ok {
            return bad(
                "smoothness / plaque_ratio",
                format!("{} / {}", params.smoothness, params.plaque_ratio),
                "smoothness >= 0, plaque_ratio > 1",
            );
        }
        Ok(Self { params, smooth: Array2::zeros((0, 0)) })
    }
}

impl Default for IvusPathSearchEncoder {
    fn default() -> Self {
        Self::new(IvusPathSearchParams::default()).expect("defaults are valid")
    }
}

/// Edge cost on each A-line for depths in `[from[i], to[i])`: minus (mean below - mean above).
fn edge_cost(img: &Array2<f32>, from: &[usize], to: &[usize], win: usize) -> (Array2<f32>, Array2<f32>) {
    let (n, depth) = img.dim();
    let mut cost = Array2::from_elem((n, depth), f32::INFINITY);
    let mut contrast = Array2::zeros((n, depth));
    let mut prefix = vec![0f32; depth + 1];
    for i in 0..n {
        for d in 0..depth {
            prefix[d + 1] = prefix[d] + img[[i, d]];
        }
        let mean = |a: usize, b: usize| (prefix[b] - prefix[a]) / (b - a).max(1) as f32;
        for d in from[i].max(win)..to[i].min(depth - win) {
            let c = mean(d, d + win) - mean(d - win, d);
            contrast[[i, d]] = c;
            cost[[i, d]] = -c;
        }
    }
    (cost, contrast)
}

impl SurfaceEncoder for IvusPathSearchEncoder {
    fn objects(&self) -> Vec<String> {
        ["catheter", "lumen", "wall", "plaque", "calcium"].iter().map(|s| s.to_string()).collect()
    }

    fn encode(&mut self, frame: FrameView<'_>) -> Result<SurfaceSet> {
        let frame = frame.array();
        let (n, depth) = frame.dim();
        let p = self.params.clone();
        if n < 8 || depth < 64 {
            return Err(Error::FrameShape {
                got: (n, depth),
                reason: "needs at least 8 A-lines and 64 depth samples".into(),
            });
        }
        if self.smooth.dim() != (n, depth) {
            self.smooth = Array2::zeros((n, depth));
        }
        let half = p.aline_smoothing / 2;
        let w = 1.0 / (3 * p.aline_smoothing) as f32;
        for i in 0..n {
            for d in 0..depth {
                let mut s = 0.0;
                for k in 0..p.aline_smoothing {
                    let r = (i + n + k - half) % n;
                    for dd in d.saturating_sub(1)..(d + 2).min(depth) {
                        s += frame[[r, dd]];
                    }
                }
                self.smooth[[i, d]] = s * w;
            }
        }
        let img = &self.smooth;
        let last = (depth - 1) as f32;

        // 2. Catheter ridge.
        let band = ((depth as f32 * p.catheter_band) as usize).max(4);
        let mut cost = Array2::from_elem((n, depth), f32::INFINITY);
        for i in 0..n {
            for d in 1..band {
                cost[[i, d]] = -img[[i, d]];
            }
        }
        let ridge = circular_path(&cost, 1, p.smoothness)?;
        let cath_lo: Vec<f32> = ridge.iter().map(|&r| (r as f32 / 0.9).min(last)).collect();
        let cath_up: Vec<f32> = ridge.iter().map(|&r| r as f32 * 0.8 / 0.9).collect();

        // 3. Shadow.
        let shadowed: Vec<bool> = (0..n)
            .map(|i| {
                (depth / 2..depth).map(|d| frame[[i, d]]).sum::<f32>() / (depth - depth / 2) as f32 <= p.shadow_level
            })
            .collect();

        // 4. Lumen edge.
        let from: Vec<usize> = cath_lo.iter().map(|&c| c as usize + p.guard).collect();
        let to = vec![depth; n];
        let (cost, _) = edge_cost(img, &from, &to, p.edge_window);
        let lumen = circular_path(&cost, p.step, p.smoothness)?;

        // 5. Wall: next rising edge after the media.
        let from: Vec<usize> = lumen.iter().map(|&l| l + p.wall_min).collect();
        let to: Vec<usize> = lumen.iter().map(|&l| (l + p.wall_max).min(depth)).collect();
        let (mut cost, _) = edge_cost(img, &from, &to, p.edge_window);
        for i in 0..n {
            // Rows with no candidate (lumen near the end of the range) end at the last sample.
            if cost.row(i).iter().all(|c| !c.is_finite()) {
                cost[[i, depth - 1]] = 0.0;
            }
        }
        let wall = circular_path(&cost, p.step, p.smoothness)?;

        // 6. Plaque from the wall thickness.
        let mut thick: Vec<f32> = (0..n).map(|i| wall[i] as f32 - lumen[i] as f32).collect();
        let median = {
            let mut t = thick.clone();
            let k = t.len() / 2;
            *t.select_nth_unstable_by(k, f32::total_cmp).1
        };
        let plaque_present: Vec<f32> = thick
            .iter()
            .zip(&shadowed)
            .map(|(&t, &s)| if t > p.plaque_ratio * median || s { 1.0 } else { 0.0 })
            .collect();
        for t in thick.iter_mut() {
            *t = (*t - median).max(0.0);
        }
        let plaque_lo: Vec<f32> = (0..n).map(|i| (lumen[i] as f32 + thick[i]).min(last)).collect();

        // 7. Calcium in front of the shadow.
        let mut cal_up = vec![0f32; n];
        let mut cal_lo = vec![0f32; n];
        let mut cal_p = vec![0f32; n];
        for i in 0..n {
            if !shadowed[i] {
                continue;
            }
            let start = lumen[i].min(depth - 1);
            let (peak_d, peak) = (start..depth)
                .map(|d| (d, img[[i, d]]))
                .fold((start, f32::NEG_INFINITY), |m, x| if x.1 > m.1 { x } else { m });
            let thr = 0.5 * peak;
            let mut lo = peak_d;
            while lo + 1 < depth && img[[i, lo + 1]] >= thr {
                lo += 1;
            }
            let mut up = peak_d;
            while up > start && img[[i, up - 1]] >= thr {
                up -= 1;
            }
            cal_up[i] = up as f32;
            cal_lo[i] = lo as f32;
            cal_p[i] = 1.0;
        }
        let lumen_f: Vec<f32> = lumen.iter().map(|&l| (l as f32).min(last)).collect();
        let wall_f: Vec<f32> = wall.iter().map(|&l| (l as f32).min(last)).collect();
        Ok(SurfaceSet::new(vec![
            Surface::new("catheter", cath_up, cath_lo.clone(), vec![1.0; n])?,
            Surface::new("lumen", cath_lo, lumen_f.clone(), vec![1.0; n])?,
            Surface::new("wall", lumen_f.clone(), wall_f, vec![1.0; n])?,
            Surface::new("plaque", lumen_f, plaque_lo, plaque_present)?,
            Surface::new("calcium", cal_up, cal_lo, cal_p)?,
        ])?)
    }
}
