//! The classical baseline: noise-normalised edge scores and circular optimal-path searches,
//! with no parameter tied to one generator's look.
//!
//! 1. **Smoothing and noise floor.** The frame is box-smoothed over `aline_smoothing`
//!    A-lines and 3 depth samples. The background level `floor` and its spread `sigma`
//!    come from the low quantiles of the smoothed samples inside the catheter and past the
//!    sheath: `sigma = (q20 - q5) / 0.803`, `floor = q20 + 0.842 sigma` (the quantiles of a
//!    normal background). Every score below is in units of `sigma`, so a grey floor, a
//!    gamma or a gain change the numbers, not the decisions.
//! 2. **Sheath**: the band that is bright *all around the circle*: the 30th percentile
//!    over A-lines of each depth (a tissue arc or the guide wire does not reach it). Of the
//!    bands above half height, the one with the largest area wins (a thick speckled sheath
//!    beats a thin catheter reflection). Per A-line, the outer boundary is the strongest
//!    bright-to-dark step within `band / 2 + 6` px of the band's outer edge, linked by a
//!    circular path (`sheath_step` px per A-line, sub-pixel by a parabola); the inner
//!    boundary likewise from the rising step.
//! 3. **Tissue surface**, a path over per-A-line states:
//!    - *surface at depth d* (`d > sheath + sheath_guard`): score `(below - max(above,
//!      floor)) / sigma`, minus half the excess of `above` over `floor + 2 sigma` (the
//!      first edge out of the dark lumen, not a layer boundary inside the tissue);
//!    - *contact* (tissue pressed onto the sheath): `(mean just past the guard - floor) /
//!      sigma`; reported at the sheath's outer boundary;
//!    - *absent* (out of view, shadow): the constant `presence_z`.
//!
//!    The path may move `tissue_step` px per A-line at `smoothness` per px, and switching
//!    between absent and present costs `switch_cost`. It runs on the circularly extended
//!    A-line sequence, so it is continuous across the 0 / 360 degree seam (sec. 3.6).
//! 4. The defaults were chosen on the catheter simulator's `random` style (seeds apart
//!    from every evaluation) and checked on the other styles and the 2-D generator
//!    (`acenet-eval --styles`, `docs/acenet.md`).

use ndarray::{Array2, ArrayView2};
use oct_core::params::Checked;
use oct_core::path::{CircularPathSearch, parabolic_offset};
use oct_core::{FrameView, Surface, SurfaceSet};

use crate::metrics::SheathTissue;
use crate::{Error, Result, SurfaceEncoder};

mod guided;
mod params;
mod sheath;

pub use guided::GuidedEncoder;
pub use params::PathSearchParams;
use sheath::*;

/// The classical sheath + tissue surface encoder. Objects: `"sheath"` (upper: inner
/// boundary, lower: outer boundary) and `"tissue"` (the surface, upper = lower; at the
/// sheath's outer boundary on contact arcs, presence 0 where no surface is seen).
///
/// ```
/// use oct_acenet::{PathSearchEncoder, PathSearchParams, SurfaceEncoder};
/// use oct_core::synth::OctScene;
/// let scene = OctScene::builder(256, 256).seed(4).build()?.render()?;
/// let mut enc = PathSearchEncoder::new(PathSearchParams::default())?;
/// let found = enc.encode(oct_core::FrameView::try_from(&scene.image)?)?;
/// assert_eq!(found.surfaces()[1].name(), "tissue");
/// # Ok::<(), oct_acenet::Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct PathSearchEncoder {
    params: Checked<PathSearchParams>,
    smooth: Array2<f32>,
    noise: Option<(f32, f32)>,
}

/// The smoothed frame's background level and noise spread of the last frame encoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseFloor {
    /// Background level (display units).
    pub floor: f32,
    /// Spread of the smoothed background (display units, > 0).
    pub sigma: f32,
}

impl PathSearchEncoder {
    /// An encoder with checked parameters.
    pub fn new(params: PathSearchParams) -> Result<Self> {
        let params = params.check()?;
        Ok(Self { params, smooth: Array2::zeros((0, 0)), noise: None })
    }

    /// The parameters.
    pub fn params(&self) -> &PathSearchParams {
        &self.params
    }

    /// The noise floor estimated on the last frame encoded (`None` before the first).
    pub fn noise_floor(&self) -> Option<NoiseFloor> {
        self.noise.map(|(floor, sigma)| NoiseFloor { floor, sigma })
    }
}

/// Box smoothing: `na` A-lines (circular) by 3 depth samples (clamped).
fn smooth_into(frame: &ArrayView2<'_, f32>, na: usize, out: &mut Array2<f32>) {
    let (n, depth) = frame.dim();
    let half = na / 2;
    let mut acc = vec![0.0f32; depth];
    let w = 1.0 / (na * 3) as f32;
    for i in 0..n {
        acc.iter_mut().for_each(|a| *a = 0.0);
        for k in 0..na {
            let row = frame.row((i + n + k - half) % n);
            for (a, &v) in acc.iter_mut().zip(row.iter()) {
                *a += v;
            }
        }
        for d in 0..depth {
            let a = acc[d.saturating_sub(1)] + acc[d] + acc[(d + 1).min(depth - 1)];
            out[[i, d]] = a * w;
        }
    }
}

/// Circular running median of `v` over `2 k + 1` samples.
fn running_median(v: &[f32], k: usize) -> Vec<f32> {
    let n = v.len();
    let mut win = Vec::with_capacity(2 * k + 1);
    (0..n)
        .map(|i| {
            win.clear();
            win.extend((0..=2 * k).map(|t| v[(i + n * (k / n + 1) + t - k) % n]));
            quantile(&mut win, 0.5)
        })
        .collect()
}

/// `q`-quantile (0..1) of `v` (reorders it).
fn quantile(v: &mut [f32], q: f64) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    let k = ((v.len() - 1) as f64 * q).round() as usize;
    *v.select_nth_unstable_by(k, f32::total_cmp).1
}

/// Bands of `profile` above `level` as `(start, end_exclusive, area above level)`.
fn bands(profile: &[f32], lo: usize, hi: usize, level: f32) -> Vec<(usize, usize, f32)> {
    let mut out = Vec::new();
    let mut d = lo;
    while d < hi {
        if profile[d] > level {
            let a = d;
            let mut area = 0.0;
            while d < hi && profile[d] > level {
                area += profile[d] - level;
                d += 1;
            }
            out.push((a, d, area));
        } else {
            d += 1;
        }
    }
    out
}

/// The outer sheath boundary on each A-line near the step found at `step[i]` (first
/// dark sample), on the average of `na` A-lines without depth smoothing. A line (a
/// specular surface standing out of the sheath's volume, or the outer ring of a double
/// ring, with a dip inside it) *is* the boundary: its sub-pixel peak. Otherwise the
/// boundary is where the profile crosses half-way between the levels inside and outside.
fn outer_boundary(frame: &ArrayView2<'_, f32>, step: &[usize], w: usize, na: usize) -> Vec<f32> {
    let (n, depth) = frame.dim();
    let half = na / 2;
    let wide = (3 * na).min(n | 1);
    let mut m = vec![0.0f32; depth];
    let mut m3 = vec![0.0f32; depth];
    step.iter()
        .enumerate()
        .map(|(i, &d)| {
            let lo = d.saturating_sub(2 * w + 3);
            let hi = (d + w).min(depth);
            for k in lo..hi {
                m[k] = (0..na).map(|t| frame[[(i + n + t - half) % n, k]]).sum::<f32>() / na as f32;
                m3[k] = (0..wide).map(|t| frame[[(i + n + t - wide / 2) % n, k]]).sum::<f32>() / wide as f32;
            }
            let mean = |a: usize, b: usize| {
                if b > a { m[a..b].iter().sum::<f32>() / (b - a) as f32 } else { m[a.min(depth - 1)] }
            };
            let outside = mean(d, hi);
            let (a, b) = (d.saturating_sub(w).max(lo), (d + 1).min(hi));
            let (k, top) = (a..b).map(|k| (k, m[k])).fold((d, f32::NEG_INFINITY), |x, y| if y.1 > x.1 { y } else { x });
            let inside = mean(lo, k.saturating_sub(2).max(lo));
            // A line: a peak with a dip on its inner side (a ring of a double-ring sheath),
            // or one standing out of the sheath's volume by more than half its height.
            // The dip is looked for on a 3x wider A-line average (speckle has dips too).
            let dip = m3[lo..k.saturating_sub(1).max(lo + 1)].iter().copied().fold(f32::INFINITY, f32::min);
            let line = top - inside > 0.5 * (top - outside) || m3[k] - dip > 0.4 * (m3[k] - outside);
            if line && k > lo && k + 1 < hi {
                return k as f32 + parabolic_offset(m[k - 1], m[k], m[k + 1]);
            }
            let level = 0.5 * (inside.max(top.min(inside + (top - inside) * 0.5)) + outside);
            for j in k..hi.saturating_sub(1) {
                if m[j] >= level && m[j + 1] < level {
                    return j as f32 + (m[j] - level) / (m[j] - m[j + 1]).max(1e-9);
                }
            }
            d as f32 - 0.5
        })
        .collect()
}

/// Circular least-cost path over `depth` position states (`oct_core::path`): moves of up
/// to `step` px per A-line, each px of change costing `lambda`, unrolled 48 A-lines on
/// each side to close the seam.
pub(crate) fn circular_path(cost: &Array2<f32>, step: usize, lambda: f32) -> Result<Vec<usize>> {
    let search = CircularPathSearch {
        max_step: step,
        step_cost: lambda as f64,
        seam_margin: 48,
        absent_cost: None,
        jump_cost: None,
    };
    Ok(search.solve_f32(cost.view())?.states)
}

/// Circular path search over `depth` position states plus one *absent* state (the last
/// column of `cost`): moves of up to `step` px cost `lambda` per px, entering or leaving
/// the absent state costs `switch`, unrolled 64 A-lines on each side. Returns `None` for
/// an absent A-line.
pub(crate) fn circular_path_absent(
    cost: &Array2<f32>,
    step: usize,
    lambda: f32,
    switch: f32,
    jump: Option<f32>,
) -> Result<Vec<Option<usize>>> {
    let search = CircularPathSearch {
        max_step: step,
        step_cost: lambda as f64,
        seam_margin: 64,
        absent_cost: Some(switch as f64),
        jump_cost: jump.map(f64::from),
    };
    Ok(search.solve_f32(cost.view())?.present(cost.ncols()))
}

impl SurfaceEncoder for PathSearchEncoder {
    fn objects(&self) -> Vec<String> {
        vec!["sheath".into(), "tissue".into()]
    }

    fn encode(&mut self, frame: FrameView<'_>) -> Result<SurfaceSet> {
        self.search(frame.array(), None)
    }
}

impl PathSearchEncoder {
    /// The path searches confined to a corridor of `corridor` px around a prior result
    /// (a learned encoder's sheath and tissue surface): the sheath's outer boundary within
    /// the corridor of the prior's on every A-line, the tissue surface within its corridor
    /// where the prior sees tissue (contact only where the prior's surface is near the
    /// sheath; absent stays possible), free where the prior sees none. The learned model
    /// says roughly where, the image says exactly where ([`GuidedEncoder`]).
    pub fn encode_guided(&mut self, frame: FrameView<'_>, prior: &SheathTissue, corridor: usize) -> Result<SurfaceSet> {
        let frame = frame.array();
        if prior.sheath.len() != frame.nrows()
            || prior.tissue.len() != frame.nrows()
            || prior.presence.len() != frame.nrows()
        {
            return Err(Error::FrameShape {
                got: frame.dim(),
                reason: format!("the prior has {} A-lines, the frame {}", prior.sheath.len(), frame.nrows()),
            });
        }
        if corridor == 0 {
            return Err(Error::InvalidParameter {
                name: "corridor",
                value: "0".into(),
                expected: "must be >= 1 px".into(),
            });
        }
        // A learned result can jitter between neighbouring A-lines; the corridors follow
        // its circular running median (1/32 of a turn), so they always overlap.
        let k = (frame.nrows() / 64).max(1);
        let smooth = SheathTissue {
            sheath: running_median(&prior.sheath, k),
            tissue: running_median(&prior.tissue, k),
            presence: prior.presence.clone(),
        };
        self.search(frame, Some((&smooth, corridor)))
    }

    /// The sheath as the band bright all around the circle at constant depth (the default;
    /// see [`PathSearchParams::sheath_by_geometry`]): `(outer path, outer boundary, inner
    /// boundary, peak - base of the frame)`.
    fn sheath_bands(
        &self,
        frame: ArrayView2<'_, f32>,
        img: &Array2<f32>,
        prior: Option<(&SheathTissue, usize)>,
    ) -> Result<SheathFound> {
        let (n, depth) = frame.dim();
        let p = &self.params;
        let w = p.edge_window;
        let stride = (n / 128).max(1);
        // 2. The band bright all around: 30th percentile over A-lines per depth.
        let mut col = Vec::with_capacity(n / stride + 1);
        let profile: Vec<f32> = (0..depth)
            .map(|d| {
                col.clear();
                col.extend((0..n).step_by(stride).map(|i| img[[i, d]]));
                quantile(&mut col, 0.3)
            })
            .collect();
        let (lo, hi) = p.sheath_band.map_or((0, depth * 3 / 5), |(a, b)| (a.saturating_sub(depth / 8), b));
        let mut sorted = profile.clone();
        let base = quantile(&mut sorted, 0.2);
        let lo = lo.max(3);
        let peak = profile[lo..hi].iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let level = base + 0.5 * (peak - base);
        // Bands closer than depth / 20 form one sheath (a thin double ring is two bands);
        // a band touching the first sample is the probe's own reflection.
        // Clusters: (start, end, area, parts, widest part).
        let mut cands: Vec<(usize, usize, f32, usize, usize)> = Vec::new();
        for b in bands(&profile, lo, hi, level) {
            match cands.last_mut() {
                Some(c) if b.0 - c.1 <= (depth / 20).max(4) => {
                    c.1 = b.1;
                    c.2 += b.2;
                    c.3 += 1;
                    c.4 = c.4.max(b.1 - b.0);
                }
                _ => cands.push((b.0, b.1, b.2, 1, b.1 - b.0)),
            }
        }
        if let Some((a, b)) = p.sheath_band {
            cands.retain(|c| c.1 > a && c.0 < b + 1);
        }
        // The sheath's outer edge is sharp (lumen or tissue past it, not the slow decay of
        // a concentric tissue band). Thin lines (ghosts, optics reflections, alone or in
        // groups) give way to a band with volume when there is one: a thin double ring is
        // the sheath only when nothing thicker qualifies. Of those left, the largest.
        let max_area = cands.iter().map(|c| c.2).fold(0.0, f32::max);
        let sharp = |c: &(usize, usize, f32, usize, usize)| {
            let top = profile[c.0..c.1].iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let after = profile[(c.1 + 2 * w).min(depth - 1)];
            (top - after) >= 0.6 * (top - base)
        };
        let thin = (depth / 100).max(4);
        let lines = |c: &(usize, usize, f32, usize, usize)| c.4 <= thin;
        let ok: Vec<_> = cands.iter().filter(|c| c.2 >= 0.2 * max_area && sharp(c)).collect();
        let any_volume = ok.iter().any(|c| !lines(c));
        let chosen = ok
            .iter()
            .filter(|c| !(any_volume && lines(c)))
            .max_by(|x, y| x.2.total_cmp(&y.2))
            .copied()
            .or_else(|| cands.iter().max_by(|x, y| x.2.total_cmp(&y.2)));
        let chosen = chosen.map(|c| (c.0, c.1, c.2));
        let (mut band_in, mut band_out) = chosen.map_or((lo, (lo + 1).min(depth - 1)), |(a, b, _)| (a, b));
        if let Some((pr, c)) = prior {
            let mut v: Vec<f32> = pr.sheath.clone();
            let med = (quantile(&mut v, 0.5).max(0.0) as usize).min(depth - 1);
            if band_out.abs_diff(med) > 2 * c {
                band_in = med.saturating_sub(2 * c);
            }
            band_out = med;
        }
        let reach = (band_out.saturating_sub(band_in)) / 2 + 6;

        // Per-A-line outer boundary: strongest bright-to-dark step near `band_out`.
        let mut prefix = vec![0.0f32; depth + 1];
        let mut fall = Array2::from_elem((n, depth), f32::INFINITY);
        let mut rise = Array2::from_elem((n, depth), f32::INFINITY);
        let (o_lo, o_hi) = match p.sheath_band {
            Some((a, b)) => (a.max(w), b.min(depth - w)),
            None => (band_out.saturating_sub(reach).max(w), (band_out + reach).min(depth - w)),
        };
        let (i_lo, i_hi) = (band_in.saturating_sub(reach).max(w), (band_in + reach).min(depth - w));
        for i in 0..n {
            for d in 0..depth {
                prefix[d + 1] = prefix[d] + img[[i, d]];
            }
            let mean = |a: usize, b: usize| (prefix[b] - prefix[a]) / (b - a) as f32;
            let (a, b) = match prior {
                Some((pr, c)) => {
                    let at = pr.sheath[i].round().clamp(0.0, (depth - 1) as f32) as usize;
                    (at.saturating_sub(c).max(w), (at + c + 1).min(depth - w))
                }
                None => (o_lo, o_hi),
            };
            for d in a..b.max(a + 1).min(depth - w) {
                fall[[i, d]] = -(mean(d - w, d) - mean(d, d + w));
            }
            for d in i_lo..i_hi.max(i_lo + 1).min(depth - w) {
                rise[[i, d]] = -(mean(d, d + w) - mean(d - w, d));
            }
        }
        let outer_path = circular_path(&fall, p.sheath_step, 0.0)?;
        self.boundaries(frame, outer_path, &rise, peak - base)
    }

    /// The sheath chosen among closed rings by geometry ([`PathSearchParams::sheath_by_geometry`],
    /// [`choose_ring`]), returned as [`Self::sheath_bands`] does.
    fn sheath_rings(&self, frame: ArrayView2<'_, f32>, img: &Array2<f32>) -> Result<SheathFound> {
        let (n, depth) = frame.dim();
        let p = &self.params;
        let w = p.edge_window;
        let stride = (n / 128).max(1);
        // 0. A first noise spread from the whole frame (most of a frame is background).
        let mut all: Vec<f32> = Vec::with_capacity(n / stride * depth / 2 + 1);
        for i in (0..n).step_by(stride) {
            all.extend((0..depth).step_by(2).map(|d| img[[i, d]]));
        }
        let (q05_all, q20_all) = (quantile(&mut all, 0.05), quantile(&mut all, 0.20));
        let peak = quantile(&mut all, 0.999);
        let base = q20_all;
        let sigma0 = ((q20_all - q05_all) / 0.803).max(1e-4 * (peak - q05_all).abs()).max(1e-6);

        // 2. Sheath rings: closed bright-to-dark paths around the circle.
        let (r_lo, r_hi) = match p.sheath_band {
            Some((a, b)) => (a.max(w), b.min(depth - w)),
            None => (w.max(3), (depth * 3 / 5).min(depth - w)),
        };
        let r_hi = r_hi.max(r_lo + 1);
        let width = r_hi - r_lo;
        let mut prefix = vec![0.0f32; depth + 1];
        let mut fall = Array2::<f32>::zeros((n, width));
        for i in 0..n {
            for d in 0..depth {
                prefix[d + 1] = prefix[d] + img[[i, d]];
            }
            let mean = |a: usize, b: usize| (prefix[b] - prefix[a]) / (b - a) as f32;
            for (k, d) in (r_lo..r_hi).enumerate() {
                fall[[i, k]] = (mean(d - w, d) - mean(d, d + w)) / sigma0;
            }
        }
        let ring = choose_ring(&find_rings(&fall, p.sheath_step, w, r_lo)?, depth);
        let outer_path = extend_band(img, &fall, ring, (r_lo, r_hi), depth, stride, p.sheath_step)?;
        // The band's thickness on the ring-relative profile (30th percentile over A-lines
        // at each distance inside the outer boundary): thin lines closer than depth / 30
        // form one sheath (a thin double ring).
        let tmax = outer_path.iter().copied().min().unwrap_or(0).min(depth / 3);
        let mut col = Vec::with_capacity(n / stride + 1);
        let rel: Vec<f32> = (0..=tmax)
            .map(|t| {
                col.clear();
                col.extend((0..n).step_by(stride).map(|i| img[[i, outer_path[i] - t]]));
                quantile(&mut col, 0.3)
            })
            .collect();
        let top = rel.iter().take(3 * w + 3).copied().fold(f32::NEG_INFINITY, f32::max);
        let level = base + 0.5 * (top - base);
        let gap = (depth / 30).max(4);
        let mut thick = 1usize;
        let mut dark = 0usize;
        for (t, &v) in rel.iter().enumerate().skip(1) {
            if v > level {
                thick = t;
                dark = 0;
            } else if t > thick {
                dark += 1;
                if dark > gap && thick > 1 || t > 3 * w + 3 && thick == 1 {
                    break;
                }
            }
        }
        let reach = thick / 2 + 6;

        // Per-A-line inner boundary: the strongest dark-to-bright step near the band's start.
        let mut rise = Array2::from_elem((n, depth), f32::INFINITY);
        for i in 0..n {
            for d in 0..depth {
                prefix[d + 1] = prefix[d] + img[[i, d]];
            }
            let mean = |a: usize, b: usize| (prefix[b] - prefix[a]) / (b - a) as f32;
            let centre = outer_path[i].saturating_sub(thick);
            let (a, b) = (centre.saturating_sub(reach).max(w), (centre + reach).min(outer_path[i]).min(depth - w));
            for d in a..b.max(a + 1).min(depth - w) {
                rise[[i, d]] = -(mean(d, d + w) - mean(d - w, d));
            }
        }
        self.boundaries(frame, outer_path, &rise, peak - base)
    }

    /// The sheath's sub-pixel outer boundary along `outer_path` (first dark sample per
    /// A-line) and its inner boundary along the least-cost path of `rise`, the same rule
    /// seen from the probe (depth reversed).
    fn boundaries(
        &self,
        frame: ArrayView2<'_, f32>,
        outer_path: Vec<usize>,
        rise: &Array2<f32>,
        spread: f32,
    ) -> Result<SheathFound> {
        let (n, depth) = frame.dim();
        let p = &self.params;
        let (w, na) = (p.edge_window, p.aline_smoothing.min(n | 1));
        let outer = outer_boundary(&frame, &outer_path, w, na);
        let inner_path = circular_path(rise, p.sheath_step, 0.0)?;
        let flipped: Vec<usize> = inner_path.iter().map(|&d| depth - d).collect();
        let inner: Vec<f32> = outer_boundary(&frame.slice(ndarray::s![.., ..;-1]), &flipped, w, na)
            .into_iter()
            .map(|r| (depth - 1) as f32 - r)
            .collect();
        Ok((outer_path, outer, inner, spread))
    }

    fn search(&mut self, frame: ArrayView2<'_, f32>, prior: Option<(&SheathTissue, usize)>) -> Result<SurfaceSet> {
        let (n, depth) = frame.dim();
        let p = self.params.clone();
        let w = p.edge_window;
        if n < 8 || depth < 16 + 4 * w {
            return Err(Error::FrameShape {
                got: (n, depth),
                reason: format!("needs at least 8 A-lines and {} depth samples", 16 + 4 * w),
            });
        }
        if let Some((_, b)) = p.sheath_band
            && b > depth
        {
            return Err(Error::FrameShape {
                got: (n, depth),
                reason: format!("sheath band ends at {b}, past the depth {depth}"),
            });
        }
        if self.smooth.dim() != (n, depth) {
            self.smooth = Array2::zeros((n, depth));
        }
        smooth_into(&frame, p.aline_smoothing.min(n | 1), &mut self.smooth);
        let img = &self.smooth;
        let stride = (n / 128).max(1);

        let (outer_path, outer, inner, spread) = if p.sheath_by_geometry && prior.is_none() {
            self.sheath_rings(frame, img)?
        } else {
            self.sheath_bands(frame, img, prior)?
        };
        let mut prefix = vec![0.0f32; depth + 1];

        // 1. Noise floor from inside the catheter and past the sheath.
        let mut sample: Vec<f32> = Vec::with_capacity(n / stride * depth / 2);
        for i in (0..n).step_by(stride) {
            let (a, b) = (inner[i].max(0.0) as usize, outer_path[i] + p.sheath_guard);
            sample.extend((0..a.saturating_sub(3)).map(|d| img[[i, d]]));
            sample.extend((b.min(depth)..depth).map(|d| img[[i, d]]));
        }
        let q05 = quantile(&mut sample, 0.05);
        let q20 = quantile(&mut sample, 0.20);
        let sigma = ((q20 - q05) / 0.803).max(1e-4 * spread.abs()).max(1e-6);
        let floor = q20 + 0.842 * sigma;
        self.noise = Some((floor, sigma));
        let inv = 1.0 / sigma;

        // The lumen level just past the sheath: grey in some systems (flush, haze), so
        // contact and the first surface are told against it, not against the noise floor.
        // The band's 20th percentile over A-lines (the contact arc is rarely 80 % of a
        // turn), at most 6 noise units above the floor (a lumen pressed all round).
        let band_len = (depth / 20).clamp(8, 40);
        let band: Vec<f32> = (0..n)
            .map(|i| {
                let a = (outer_path[i] + p.sheath_guard + 2).min(depth - 1);
                let row = img.row(i);
                let b = (a + band_len).min(depth);
                row.slice(ndarray::s![a..b]).sum() / (b - a) as f32
            })
            .collect();
        let lumen =
            if p.contact_vs_lumen { quantile(&mut band.clone(), 0.2).clamp(floor, floor + 6.0 * sigma) } else { floor };

        // 3. Tissue states: depth d = surface, column `depth` = absent.
        let mut cost = Array2::from_elem((n, depth + 1), f32::INFINITY);
        let w2 = 2 * w;
        let cap = p.score_cap.unwrap_or(f32::INFINITY);
        for i in 0..n {
            for d in 0..depth {
                prefix[d + 1] = prefix[d] + img[[i, d]];
            }
            let mean = |a: usize, b: usize| (prefix[b] - prefix[a]) / (b - a) as f32;
            let s = outer_path[i];
            let start = s + p.sheath_guard + 1;
            // Contact: tissue right past the guard, reported at the sheath.
            // Tissue continues past its surface (a reflection line or ghost does not):
            // the window below and the one after it must both be bright.
            let deep = |d: usize| (mean((d + w).min(depth - 1), (d + 3 * w).min(depth)) - floor) * inv;
            // With a prior that sees tissue here: only its corridor (and contact when its
            // surface is near the sheath).
            let (lo_t, hi_t, contact_ok) = match prior {
                Some((pr, c)) if pr.presence[i] >= 0.5 => {
                    let t = pr.tissue[i].max(0.0) as usize;
                    (t.saturating_sub(c), t + c + 1, t <= s + c)
                }
                _ => (0, depth, true),
            };
            if start + w <= depth && contact_ok {
                // Bright past the guard, brighter than the lumen band elsewhere.
                let mut z = ((mean(start, start + w) - floor) * inv).min(deep(start));
                if p.contact_vs_lumen {
                    z = z.min((band[i] - lumen) * inv);
                }
                cost[[i, s.min(depth - 1)]] = -soft_cap(z, cap);
            }
            // The first surface out of the lumen: the brightest window met so far above d
            // (tissue already seen) lowers every deeper candidate.
            let mut seen = f32::NEG_INFINITY;
            for d in start.max(w2).max(lo_t)..depth.saturating_sub(w).min(hi_t) {
                if d >= start + w2 {
                    seen = seen.max(mean(d - w2, d - w));
                }
                let above = mean(d.saturating_sub(w2).max(start), d.max(start + 1));
                let below = mean(d, d + w);
                let z = soft_cap(((below - above.max(floor)) * inv).min(deep(d)), cap);
                let excess = ((above - lumen) * inv - 2.0).max(0.0);
                let earlier = ((seen - lumen) * inv - 2.0).max(0.0);
                cost[[i, d]] = -(z - 0.5 * excess - p.first_surface * earlier);
            }
            cost[[i, depth]] = -p.presence_z;
        }
        let path = circular_path_absent(
            &cost,
            p.tissue_step.max(p.sheath_guard + 2),
            p.smoothness,
            p.switch_cost,
            p.jump_cost,
        )?;
        let last = (depth - 1) as f32;
        let mut tissue = vec![last; n];
        let mut presence = vec![0.0f32; n];
        for (i, st) in path.iter().enumerate() {
            if let Some(d) = *st {
                presence[i] = 1.0;
                tissue[i] = if d <= outer_path[i] { outer[i].max(0.0) } else { (d as f32 - 0.5).clamp(0.0, last) };
            }
        }
        let sheath_lower: Vec<f32> = outer.iter().map(|&v| v.clamp(0.0, last)).collect();
        let sheath_upper: Vec<f32> = inner.iter().zip(&sheath_lower).map(|(&u, &l)| u.clamp(0.0, l)).collect();
        Ok(SurfaceSet::new(vec![
            Surface::new("sheath", sheath_upper, sheath_lower, vec![1.0; n])?,
            Surface::new("tissue", tissue.clone(), tissue, presence)?,
        ])?)
    }
}
