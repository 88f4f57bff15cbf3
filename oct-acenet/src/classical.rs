//! The classical baseline: per-A-line edge costs and a circular optimal-path search.
//!
//! 1. The frame is smoothed across `aline_smoothing` neighbouring A-lines (speckle).
//! 2. **Sheath**: the outer sheath reflection is the brightest ridge inside the sheath band
//!    (given, or found from the median A-line); a dynamic-programming path follows it with
//!    at most `sheath_step` px of change between A-lines.
//! 3. **Tissue surface**: on each A-line, depths from the sheath boundary down; the cost of
//!    depth `d` is minus the contrast between the mean intensity just below `d` and just
//!    above it, where samples inside the sheath (up to `sheath_guard` px past its boundary,
//!    the tail of its reflection) count as the dark background level. Tissue pressed onto the sheath therefore scores
//!    at the sheath boundary itself (zero distance, a contact), a gap of dark lumen does
//!    not. The path may change by `tissue_step` px per A-line, each px costing
//!    `smoothness`; it never rises above the sheath (the ordering constraint).
//! 4. Both searches run on the circularly extended sequence of A-lines and keep the middle,
//!    so the path is continuous across the 0 / 360 degree seam (sec. 3.6).
//! 5. **Presence**: the tissue counts as present where the contrast at the path exceeds
//!    `presence_contrast` (majority over 5 A-lines), absent elsewhere (out of view, shadow).

use ndarray::{Array2, ArrayView2};
use oct_core::{Surface, SurfaceSet};

use crate::{Error, Result, SurfaceEncoder};

/// Settings of [`PathSearchEncoder`].
#[derive(Debug, Clone, PartialEq)]
pub struct PathSearchParams {
    /// Depth band `[start, end)` (px) holding the sheath's outer reflection; `None` finds it
    /// from the frame's median A-line (the deeper of the two brightest sheath peaks).
    pub sheath_band: Option<(usize, usize)>,
    /// Thickness of the sheath (px), reported as its upper boundary above the outer one.
    pub sheath_thickness: f32,
    /// Largest change of the sheath boundary between neighbouring A-lines (px).
    pub sheath_step: usize,
    /// Largest change of the tissue surface between neighbouring A-lines (px).
    pub tissue_step: usize,
    /// Cost of one px of change between neighbouring A-lines (display units).
    pub smoothness: f32,
    /// Length (px) of the windows the edge contrast compares.
    pub edge_window: usize,
    /// Samples past the sheath boundary still counted as sheath (its reflection's tail).
    pub sheath_guard: usize,
    /// Contrast (display units) above which the tissue counts as present.
    pub presence_contrast: f32,
    /// A-lines averaged together before the edge costs (odd, >= 1).
    pub aline_smoothing: usize,
}

impl Default for PathSearchParams {
    fn default() -> Self {
        Self {
            sheath_band: None,
            sheath_thickness: 8.0,
            sheath_step: 1,
            tissue_step: 4,
            smoothness: 0.01,
            edge_window: 4,
            sheath_guard: 5,
            presence_contrast: 0.12,
            aline_smoothing: 3,
        }
    }
}

impl PathSearchParams {
    fn check(&self) -> Result<()> {
        let bad = |name, value: String, reason| Err(Error::InvalidParameter { name, value, reason });
        if let Some((a, b)) = self.sheath_band
            && a >= b
        {
            return bad("sheath_band", format!("{a}..{b}"), "start must be below end");
        }
        if !(self.sheath_thickness.is_finite() && self.sheath_thickness >= 0.0) {
            return bad("sheath_thickness", self.sheath_thickness.to_string(), "must be finite and >= 0");
        }
        if self.tissue_step == 0 {
            return bad("tissue_step", "0".into(), "must be >= 1");
        }
        if !(self.smoothness.is_finite() && self.smoothness >= 0.0) {
            return bad("smoothness", self.smoothness.to_string(), "must be finite and >= 0");
        }
        if self.edge_window == 0 {
            return bad("edge_window", "0".into(), "must be >= 1");
        }
        if !(self.presence_contrast.is_finite() && self.presence_contrast > 0.0) {
            return bad("presence_contrast", self.presence_contrast.to_string(), "must be finite and > 0");
        }
        if self.aline_smoothing == 0 || self.aline_smoothing.is_multiple_of(2) {
            return bad("aline_smoothing", self.aline_smoothing.to_string(), "must be odd and >= 1");
        }
        Ok(())
    }
}

/// The classical sheath + tissue surface encoder. Objects: `"sheath"` (upper: inner
/// boundary estimate, lower: outer boundary) and `"tissue"` (the surface, upper = lower).
///
/// ```
/// use oct_acenet::{PathSearchEncoder, PathSearchParams, SurfaceEncoder};
/// use oct_core::synth::OctScene;
/// let scene = OctScene::builder(256, 256).seed(4).build()?.render()?;
/// let mut enc = PathSearchEncoder::new(PathSearchParams::default())?;
/// let found = enc.encode(scene.image.view())?;
/// assert_eq!(found.surfaces()[1].name(), "tissue");
/// # Ok::<(), oct_acenet::Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct PathSearchEncoder {
    params: PathSearchParams,
    smooth: Array2<f32>,
}

impl PathSearchEncoder {
    /// An encoder with checked parameters.
    pub fn new(params: PathSearchParams) -> Result<Self> {
        params.check()?;
        Ok(Self { params, smooth: Array2::zeros((0, 0)) })
    }

    /// The parameters.
    pub fn params(&self) -> &PathSearchParams {
        &self.params
    }

    fn sheath_band(&self, depth: usize) -> Result<(usize, usize)> {
        if let Some((a, b)) = self.params.sheath_band {
            if b > depth {
                return Err(Error::FrameShape {
                    got: (self.smooth.nrows(), depth),
                    reason: format!("sheath band {a}..{b} reaches past the depth {depth}"),
                });
            }
            return Ok((a, b));
        }
        // Median A-line (mean of the per-depth medians over a subsample of A-lines).
        let n = self.smooth.nrows();
        let stride = (n / 64).max(1);
        let mut profile = vec![0.0f32; depth];
        let mut col = Vec::with_capacity(n / stride + 1);
        for (d, p) in profile.iter_mut().enumerate() {
            col.clear();
            col.extend((0..n).step_by(stride).map(|i| self.smooth[[i, d]]));
            let mid = col.len() / 2;
            col.select_nth_unstable_by(mid, f32::total_cmp);
            *p = col[mid];
        }
        let search = depth / 3;
        let (p1, &v1) = profile[..search].iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).expect("depth >= 16");
        // The other sheath peak: brightest local maximum within depth/8 on either side.
        let reach = (depth / 8).max(4);
        let lo = p1.saturating_sub(reach);
        let hi = (p1 + reach).min(depth - 2);
        let mut best: Option<(usize, f32)> = None;
        for d in lo.max(1)..hi {
            if d.abs_diff(p1) < 3 {
                continue;
            }
            let v = profile[d];
            if v >= profile[d - 1] && v >= profile[d + 1] && v > 0.5 * v1 && best.is_none_or(|(_, bv)| v > bv) {
                best = Some((d, v));
            }
        }
        let outer = best.map_or(p1, |(d, _)| d.max(p1));
        Ok((outer.saturating_sub(3), (outer + 4).min(depth)))
    }
}

/// Minimum-cost path through `cost` (n x depth, `f32::INFINITY` = forbidden), with at most
/// `step` px of change between neighbouring rows, each px costing `lambda`, on the
/// circularly extended sequence.
pub(crate) fn circular_path(cost: &Array2<f32>, step: usize, lambda: f32) -> Vec<usize> {
    let (n, depth) = cost.dim();
    let wrap = n.min(48);
    let m = n + 2 * wrap;
    let row = |k: usize| (k + n - wrap % n) % n;
    let mut acc = vec![f32::INFINITY; depth];
    let mut next = vec![f32::INFINITY; depth];
    let mut from = vec![0u32; m * depth];
    for d in 0..depth {
        acc[d] = cost[[row(0), d]];
    }
    for k in 1..m {
        let r = row(k);
        for d in 0..depth {
            let c = cost[[r, d]];
            if !c.is_finite() {
                next[d] = f32::INFINITY;
                continue;
            }
            let lo = d.saturating_sub(step);
            let hi = (d + step).min(depth - 1);
            let mut best = f32::INFINITY;
            let mut arg = d;
            for (p, &a) in acc.iter().enumerate().take(hi + 1).skip(lo) {
                let v = a + lambda * p.abs_diff(d) as f32;
                if v < best {
                    best = v;
                    arg = p;
                }
            }
            next[d] = c + best;
            from[k * depth + d] = arg as u32;
        }
        std::mem::swap(&mut acc, &mut next);
    }
    let mut d = acc.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).map_or(0, |(d, _)| d);
    let mut path = vec![0usize; m];
    for k in (0..m).rev() {
        path[k] = d;
        if k > 0 {
            d = from[k * depth + d] as usize;
        }
    }
    (0..n).map(|i| path[i + wrap]).collect()
}

impl SurfaceEncoder for PathSearchEncoder {
    fn objects(&self) -> Vec<String> {
        vec!["sheath".into(), "tissue".into()]
    }

    fn encode(&mut self, frame: ArrayView2<'_, f32>) -> Result<SurfaceSet> {
        let (n, depth) = frame.dim();
        let p = self.params.clone();
        if n < 8 || depth < 16 + 2 * p.edge_window {
            return Err(Error::FrameShape {
                got: (n, depth),
                reason: format!("needs at least 8 A-lines and {} depth samples", 16 + 2 * p.edge_window),
            });
        }
        crate::check_finite(&frame)?;
        // 1. Smooth across A-lines (circular box).
        if self.smooth.dim() != (n, depth) {
            self.smooth = Array2::zeros((n, depth));
        }
        let half = p.aline_smoothing / 2;
        let w = 1.0 / p.aline_smoothing as f32;
        for i in 0..n {
            for d in 0..depth {
                let mut s = 0.0;
                for k in 0..p.aline_smoothing {
                    s += frame[[(i + n + k - half) % n, d]];
                }
                self.smooth[[i, d]] = s * w;
            }
        }
        let img = &self.smooth;

        // 2. Sheath ridge inside the band.
        let (b0, b1) = self.sheath_band(depth)?;
        let mut cost = Array2::from_elem((n, depth), f32::INFINITY);
        for i in 0..n {
            for d in b0..b1 {
                cost[[i, d]] = -img[[i, d]];
            }
        }
        let sheath = circular_path(&cost, p.sheath_step, p.smoothness);

        // Dark background level: 20th percentile of the samples past the sheath band.
        let start = (b1 + p.sheath_guard).min(depth - 1);
        let mut sample: Vec<f32> = (0..n)
            .step_by((n / 64).max(1))
            .flat_map(|i| (start..depth).map(move |d| (i, d)))
            .map(|(i, d)| img[[i, d]])
            .collect();
        let k20 = sample.len() / 5;
        let dark = if sample.is_empty() { 0.0 } else { *sample.select_nth_unstable_by(k20, f32::total_cmp).1 };

        // 3. Tissue edge costs; prefix sums per A-line for window means.
        let win = p.edge_window;
        let mut prefix = vec![0.0f32; depth + 1];
        let mut contrast = Array2::<f32>::zeros((n, depth));
        for i in 0..n {
            let s = sheath[i];
            let guard_end = s + p.sheath_guard; // samples <= guard_end count as dark
            for d in 0..depth {
                let v = if d <= guard_end { dark } else { img[[i, d]] };
                prefix[d + 1] = prefix[d] + v;
            }
            let mean = |a: usize, b: usize| if b > a { (prefix[b] - prefix[a]) / (b - a) as f32 } else { dark };
            for d in 0..depth {
                cost[[i, d]] = f32::INFINITY;
                if d < s || d + win >= depth {
                    continue;
                }
                let below_start = d.max(guard_end + 1);
                let below = mean(below_start, (below_start + win).min(depth));
                let above = mean(d.saturating_sub(win), d);
                let c = below - above;
                contrast[[i, d]] = c;
                cost[[i, d]] = -c;
            }
        }
        let tissue = circular_path(&cost, p.tissue_step, p.smoothness);

        // 5. Presence by contrast, majority over 5 A-lines.
        let raw: Vec<bool> = (0..n).map(|i| contrast[[i, tissue[i]]] >= p.presence_contrast).collect();
        let presence: Vec<f32> = (0..n)
            .map(|i| {
                let votes = (0..5).filter(|k| raw[(i + n + k - 2) % n]).count();
                if votes >= 3 { 1.0 } else { 0.0 }
            })
            .collect();
        let last = (depth - 1) as f32;
        let sheath_lower: Vec<f32> = sheath.iter().map(|&d| d as f32).collect();
        let sheath_upper: Vec<f32> = sheath_lower.iter().map(|&d| (d - p.sheath_thickness).max(0.0)).collect();
        // Anywhere inside the guard scores the same: that is contact, at the sheath itself,
        // unless the profile dips to the background between the sheath's reflection and
        // the tissue (a thin gap the guard hid): then the tissue starts at the rising edge
        // after the dip.
        let tissue_px: Vec<f32> = (0..n)
            .map(|i| {
                let (d, s) = (tissue[i], sheath[i]);
                if d > s + p.sheath_guard + 1 {
                    return (d as f32).min(last);
                }
                let g_end = (s + p.sheath_guard + 2).min(depth - 1);
                let level = {
                    let a = (g_end + 1).min(depth - 1);
                    let b = (a + p.edge_window).min(depth);
                    (a..b).map(|k| img[[i, k]]).sum::<f32>() / (b - a).max(1) as f32
                };
                let (k_min, v_min) = (s + 2..=g_end)
                    .map(|k| (k, img[[i, k]]))
                    .fold((s, f32::INFINITY), |m, x| if x.1 < m.1 { x } else { m });
                if v_min.is_finite() && level - v_min > 0.5 * (level - dark).max(p.presence_contrast) {
                    // Rising edge after the dip.
                    let mut edge = k_min;
                    let mut best = f32::NEG_INFINITY;
                    for k in k_min..g_end.min(depth - 2) + 1 {
                        let grad = img[[i, k + 1]] - img[[i, k]];
                        if grad > best {
                            best = grad;
                            edge = k + 1;
                        }
                    }
                    (edge as f32).min(last)
                } else {
                    s as f32
                }
            })
            .collect();
        Ok(SurfaceSet::new(vec![
            Surface::new("sheath", sheath_upper, sheath_lower, vec![1.0; n])?,
            Surface::new("tissue", tissue_px.clone(), tissue_px, presence)?,
        ])?)
    }
}
