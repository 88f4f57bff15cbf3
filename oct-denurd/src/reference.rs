//! Reference sheath stacks for internal pullbacks (thesis sec. 2.5): record, calibrate
//! against a ruler, save, load, and look up by lens position.
//!
//! In an internal pullback the lens moves inside a fixed sheath, so the sheath the beam sees
//! changes with the lens position and one reference frame cannot anchor the group
//! rotation. A **reference stack** holds one sheath frame per lens position, recorded once
//! over the whole travel; during a scan, frame `k` is compared with the entry at the lens's
//! position ([`crate::Reference::Calibrated`]).
//!
//! The recording has NURD of its own, so it is **calibrated** against a straight, flat
//! ruler seen through the sheath. From a probe at distance `D` from the plane (normal at
//! angle `phi`), the ruler's surface lies at radius `D / cos(theta - phi)`. With depth
//! sample `j` at radius `r0 + j dr`, the ruler of entry `k`, whose raw A-line `i` looks at
//! true angle index `i + delta_k`, is the curve
//!
//! ```text
//! j_k(i) = a / cos(2 pi (i + delta_k) / n - phi) - b,     a = D / dr,  b = r0 / dr
//! ```
//!
//! [`ReferenceStack::calibrate`] traces the ruler in every entry ([`ruler_contour`]: the
//! first rising edge below the sheath), then solves for `a`, `b` and every entry's rotation
//! `delta_k` at once: robust (Huber) Gauss-Newton least squares over all traced A-lines of
//! all entries, plus a smoothness prior `lambda sum_k (delta_{k+1} - delta_k)^2` along the
//! stack. The normal equations are an arrow matrix (two global unknowns, a tridiagonal
//! block), solved with faer's sparse Cholesky. `phi` fixes the gauge: a rotation of every
//! entry and of the ruler together changes nothing, so `phi` is the given
//! [`RulerModel::normal_rad`] or, without one, the rotations are centred on zero. Each entry
//! is then rotated by `-delta_k` into the calibrated stack, and keeps its residual and a
//! flag; the stack keeps a quality, the share of entries whose ruler was traced and fits.
//!
//! ```
//! use ndarray::Array2;
//! use oct_denurd::reference::{Lookup, ReferenceStack};
//! // An uncalibrated stack of three entries at 0, 1 and 2 mm.
//! let frames: Vec<Array2<f32>> = (0..3).map(|k| Array2::from_elem((64, 32), k as f32)).collect();
//! let stack = ReferenceStack::uncalibrated(frames, vec![0.0, 1e-3, 2e-3])?;
//! assert_eq!(stack.frame_at(0.4e-3, Lookup::Nearest)?[[0, 0]], 0.0);
//! assert!((stack.frame_at(1.5e-3, Lookup::Linear)?[[0, 0]] - 1.5).abs() < 1e-6);
//! assert!(stack.frame_at(5e-3, Lookup::Nearest).is_err()); // beyond the recorded travel
//! # Ok::<(), oct_denurd::Error>(())
//! ```

use std::borrow::Cow;
use std::f64::consts::TAU;
use std::path::Path;

use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};
use ndarray::{Array2, ArrayView2, Axis};
use oct_core::NonFinitePolicy;
use oct_core::io::{self, ReadLimits, WriteMode, npy};
use oct_core::params::{Check, Checked};
use oct_core::path::parabolic_offset;
use oct_core::{WarpVector, warp};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// `format` field of a saved stack's `stack.json`.
pub const STACK_FORMAT: &str = "oct-denurd reference stack";
/// Version of the saved stack format.
pub const STACK_VERSION: u32 = 1;
/// Largest `stack.json` read (bytes).
const MAX_JSON_BYTES: u64 = 64 << 20;
/// A-lines farther than this from the ruler's normal (rad) are not fitted: the surface is
/// too oblique there for the edge to be located well.
const MAX_OBLIQUITY_RAD: f64 = 75.0 * std::f64::consts::PI / 180.0;
/// Huber scale of the contour residuals (px).
const HUBER_PX: f64 = 1.5;
/// Huber scale of the smoothness prior's differences between neighbouring entries (A-lines).
const PRIOR_HUBER_PX: f64 = 3.0;
/// Residuals beyond this (px) are outliers once the fit has settled.
const OUTLIER_PX: f64 = 8.0;

/// What the calibration knows of the ruler, and how strict it is.
#[derive(Debug, Clone, PartialEq)]
pub struct RulerModel {
    /// Pitch of the ruler's marks (m), kept with the calibrated stack.
    pub pitch_m: f64,
    /// Direction of the ruler's normal seen from the probe (rad), if known: it fixes the
    /// stack's absolute orientation. `None`: the rotations are centred on zero.
    pub normal_rad: Option<f64>,
    /// First depth sample where the ruler is looked for; `None`: just below the sheath's
    /// band, found from the frames ([`sheath_end`]).
    pub min_depth: Option<usize>,
    /// Weight of the smoothness prior between neighbouring entries, relative to the
    /// information of a typical entry's ruler (default 0.05: a weak prior, which mainly
    /// carries entries whose ruler was not traced).
    pub smoothness: f64,
    /// Largest RMS contour residual (px) of an entry that counts as calibrated (default 5: strong NURD within a frame bends the traced curve by a few pixels where it is steep).
    pub max_residual_px: f64,
    /// Least share of the arc where the ruler should be that must be traced in an entry
    /// (default 0.3).
    pub min_traced: f64,
    /// Least share of calibrated entries for the stack to be accepted (default 0.8).
    pub min_quality: f64,
}

impl RulerModel {
    /// A model with the defaults and marks of pitch `pitch_m`.
    pub fn new(pitch_m: f64) -> Self {
        Self {
            pitch_m,
            normal_rad: None,
            min_depth: None,
            smoothness: 0.05,
            max_residual_px: 5.0,
            min_traced: 0.3,
            min_quality: 0.8,
        }
    }

    /// Checks the parameters.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(self.clone())
    }
}

impl Check for RulerModel {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        let finite_pos = |name: &'static str, v: f64, hi: f64| {
            if v.is_finite() && v > 0.0 && v <= hi {
                Ok(())
            } else {
                Err(Error::param(name, v, format!("must be in (0, {hi}]")))
            }
        };
        finite_pos("ruler.pitch_m", self.pitch_m, 1.0)?;
        finite_pos("ruler.max_residual_px", self.max_residual_px, 1e3)?;
        if !(self.smoothness.is_finite() && (0.0..=1e6).contains(&self.smoothness)) {
            return Err(Error::param("ruler.smoothness", self.smoothness, "must be in [0, 1e6]"));
        }
        for (name, v) in [("ruler.min_traced", self.min_traced), ("ruler.min_quality", self.min_quality)] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(Error::param(name, v, "must be in [0, 1]"));
            }
        }
        if let Some(a) = self.normal_rad
            && !(a.is_finite() && a.abs() <= 1e3)
        {
            return Err(Error::param("ruler.normal_rad", a, "must be finite (radians)"));
        }
        Ok(())
    }
}

/// The ruler's surface traced in one frame: a depth (px) per A-line, and the edge strength
/// (0 where no edge was found).
#[derive(Debug, Clone, PartialEq)]
pub struct RulerContour {
    /// Depth of the surface (px, sub-pixel) per A-line; meaningless where `strength` is 0.
    pub depth: Vec<f32>,
    /// Strength of the rising edge, in multiples of the detection threshold (0: none).
    pub strength: Vec<f32>,
}

impl RulerContour {
    /// Number of A-lines where the ruler was traced.
    pub fn traced(&self) -> usize {
        self.strength.iter().filter(|&&s| s > 0.0).count()
    }
}

/// The first depth sample below the sheath: past the bright band at the top, the first row
/// that is dark in 95 % of the A-lines (an eccentric sheath reaches deeper on one side, so
/// the band ends where its deepest part ends), plus a margin of 3 samples. The ruler or
/// tissue covers only an arc at any depth, so it does not end the band early; rows dark in
/// every A-line (the lumen between sheath and ruler) set the floor.
pub fn sheath_end(frame: ArrayView2<'_, f32>) -> usize {
    let (n, depth) = frame.dim();
    if n == 0 || depth == 0 {
        return 0;
    }
    // 95th percentile over A-lines of every row.
    let mut col = vec![0.0f32; n];
    let q: Vec<f32> = (0..depth)
        .map(|j| {
            for (c, v) in col.iter_mut().zip(frame.column(j)) {
                *c = *v;
            }
            let k = (n * 19 / 20).min(n - 1);
            *col.select_nth_unstable_by(k, f32::total_cmp).1
        })
        .collect();
    let half = (depth / 2).max(1);
    let floor = q.iter().copied().fold(f32::INFINITY, f32::min);
    let (peak, top) =
        q[..half].iter().enumerate().fold((0, f32::NEG_INFINITY), |a, (j, &v)| if v > a.1 { (j, v) } else { a });
    if top.partial_cmp(&floor) != Some(std::cmp::Ordering::Greater) {
        return 0;
    }
    let thr = floor + 0.25 * (top - floor);
    match (peak..depth).find(|&j| q[j] < thr) {
        Some(j) => (j + 3).min(depth - 1),
        None => 0,
    }
}

/// Traces the ruler's surface in `frame`: per A-line (averaged with its two neighbours), the
/// first rising edge at or below `min_depth` whose strength (mean of the 3 samples below
/// minus the 3 above) reaches half the frame's typical strongest edge and 6 times the edge
/// signal's noise level (median absolute value), refined to the edge's sub-pixel peak.
pub fn ruler_contour(frame: ArrayView2<'_, f32>, min_depth: usize) -> RulerContour {
    let (n, depth) = frame.dim();
    let mut out = RulerContour { depth: vec![0.0; n], strength: vec![0.0; n] };
    if n == 0 || depth < min_depth + 8 {
        return out;
    }
    let start = min_depth.max(3);
    let end = depth - 3;
    // Edge strength per A-line and depth.
    let edges: Vec<Vec<f32>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let rows = [(i + n - 1) % n, i, (i + 1) % n];
            let line: Vec<f32> = (0..depth).map(|j| rows.iter().map(|&r| frame[[r, j]]).sum::<f32>() / 3.0).collect();
            (start..end)
                .map(|j| (line[j] + line[j + 1] + line[j + 2] - line[j - 1] - line[j - 2] - line[j - 3]) / 3.0)
                .collect()
        })
        .collect();
    let mut peaks: Vec<f32> = edges.iter().map(|e| e.iter().copied().fold(0.0f32, f32::max)).collect();
    let k = (peaks.len() * 9 / 10).min(peaks.len() - 1);
    let typical = *peaks.select_nth_unstable_by(k, f32::total_cmp).1;
    if typical.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
        return out;
    }
    // Noise level of the edge signal (robust: most of a frame is lumen or deep noise), so
    // a frame without a ruler does not trace its own strongest noise edges.
    let mut sample: Vec<f32> = edges.iter().step_by(4).flat_map(|e| e.iter().step_by(2).map(|v| v.abs())).collect();
    let mid = sample.len() / 2;
    let sigma = 1.4826 * *sample.select_nth_unstable_by(mid, f32::total_cmp).1;
    let thr = (0.5 * typical).max(6.0 * sigma);
    for (i, e) in edges.iter().enumerate() {
        let Some(first) = e.iter().position(|&v| v >= thr) else { continue };
        let last = (first + 5).min(e.len() - 1);
        let (mut best, mut bv) = (first, e[first]);
        for (j, &v) in e.iter().enumerate().take(last + 1).skip(first) {
            if v > bv {
                best = j;
                bv = v;
            }
        }
        let sub =
            if best > 0 && best + 1 < e.len() { parabolic_offset(e[best - 1], e[best], e[best + 1]) } else { 0.0 };
        out.depth[i] = (start + best) as f32 + sub;
        out.strength[i] = bv / thr;
    }
    out
}

/// The fitted ruler, in the calibrated stack's frame: depth `a / cos(2 pi m / n - phi) - b` at
/// true A-line index `m`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RulerFit {
    /// Distance of the ruler from the rotation axis, in depth pixels (`a = D / dr`).
    pub distance_px: f64,
    /// Radius of depth sample 0, in depth pixels (`b = r0 / dr`).
    pub start_px: f64,
    /// Direction of the ruler's normal (rad) in the calibrated frame.
    pub normal_rad: f64,
}

impl RulerFit {
    /// Depth (px) of the ruler at true A-line index `m` of an `n`-A-line frame, where the
    /// surface is within 75 degrees of normal incidence.
    pub fn depth_at(&self, m: f64, n: usize) -> Option<f64> {
        let u = wrap_angle(TAU * m / n as f64 - self.normal_rad);
        (u.abs() < MAX_OBLIQUITY_RAD).then(|| self.distance_px / u.cos() - self.start_px)
    }
}

/// One entry of a reference stack.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StackEntry {
    /// Lens position (m) at which the entry was recorded.
    pub position_m: f64,
    /// The rotation the entry was recorded with (A-lines; raw A-line `i` looked at true index
    /// `i + rotation_px`), undone in the stored frame: the mean warp over the arc where the
    /// ruler is seen. 0 for an uncalibrated stack.
    pub rotation_px: f64,
    /// RMS contour residual after calibration (px); NaN where the ruler was not traced.
    pub residual_px: f64,
    /// Share of the expected ruler arc that was traced.
    pub traced: f64,
    /// Whether the entry's own ruler calibrated it (traced and fitted within
    /// [`RulerModel::max_residual_px`]); otherwise its rotation comes from its neighbours
    /// through the smoothness prior.
    pub calibrated: bool,
}

/// A stack of reference frames indexed by lens position, calibrated or not.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceStack {
    frames: Vec<Array2<f32>>,
    entries: Vec<StackEntry>,
    pitch_m: Option<f64>,
    ruler: Option<RulerFit>,
    quality: f64,
}

/// How a position between two entries picks its reference frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Lookup {
    /// The entry nearest the position.
    #[default]
    Nearest,
    /// Linear blend of the two entries around the position.
    Linear,
}

/// The ruler's calibration and its diagnostics, besides the stack.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The calibrated stack.
    pub stack: ReferenceStack,
    /// The ruler traced in every raw entry.
    pub contours: Vec<RulerContour>,
    /// The first depth searched.
    pub min_depth: usize,
}

#[derive(Serialize, Deserialize)]
struct StackFile {
    format: String,
    version: u32,
    frames: usize,
    alines: usize,
    depth: usize,
    calibrated: bool,
    pitch_m: Option<f64>,
    ruler: Option<RulerFit>,
    quality: f64,
    entries: Vec<StackEntry>,
}

fn wrap_angle(a: f64) -> f64 {
    oct_core::warp::signed_circular(a, 0.0, TAU)
}

fn check_frames(frames: &[Array2<f32>], positions_m: &[f64]) -> Result<(usize, usize)> {
    let first = frames.first().ok_or_else(|| Error::param("reference stack", 0, "must hold at least one frame"))?;
    if positions_m.len() != frames.len() {
        return Err(Error::ShapeMismatch {
            what: "reference stack positions vs frames",
            expected: vec![frames.len()],
            got: vec![positions_m.len()],
        });
    }
    let dim = first.dim();
    if dim.0 < crate::traits::MIN_FRAME_ALINES || dim.1 < crate::traits::MIN_FRAME_DEPTH {
        return Err(Error::FrameTooSmall {
            frame: 0,
            got: [dim.0, dim.1],
            min: [crate::traits::MIN_FRAME_ALINES, crate::traits::MIN_FRAME_DEPTH],
        });
    }
    for (k, f) in frames.iter().enumerate() {
        if f.dim() != dim {
            return Err(Error::FrameShape { frame: k, expected: [dim.0, dim.1], got: [f.dim().0, f.dim().1] });
        }
        crate::error::check_finite("reference stack frame", f)?;
    }
    for (k, w) in positions_m.windows(2).enumerate() {
        if w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) {
            return Err(Error::param(
                "reference stack positions",
                format!("{} m at entry {} after {} m", w[1], k + 1, w[0]),
                "lens positions must be finite and strictly increasing",
            ));
        }
    }
    if let Some((k, p)) = positions_m.iter().enumerate().find(|(_, p)| !p.is_finite()) {
        return Err(Error::NonFinite { what: "reference stack positions", index: vec![k], value: *p });
    }
    Ok(dim)
}

/// IRLS weight of a difference `d` (A-lines) in the smoothness prior.
fn prior_weight(d: f64) -> f64 {
    if d.abs() <= PRIOR_HUBER_PX { 1.0 } else { PRIOR_HUBER_PX / d.abs() }
}

/// One entry's share of the normal equations: the global 2 x 2 block (upper triangle), the
/// cross terms with its rotation, its rotation's own term, and the right-hand sides.
type EntryBlock = ([f64; 3], [f64; 2], f64, [f64; 2], f64);

/// Per-entry state of the fit.
struct Fitted {
    a: f64,
    b: f64,
    phi: f64,
}

/// Fits `(a, b, phi)` to one contour (a starting point for the joint fit).
fn fit_single(c: &RulerContour, n: usize) -> Option<Fitted> {
    let pts: Vec<(usize, f64)> = (0..n).filter(|&i| c.strength[i] > 0.0).map(|i| (i, c.depth[i] as f64)).collect();
    if pts.len() < 12 {
        return None;
    }
    // Start: the nearest point of the ruler (median of 5 around the shallowest A-line).
    let depth_of = |i: usize| -> Option<f64> { (c.strength[i % n] > 0.0).then(|| c.depth[i % n] as f64) };
    let (imin, _) = pts
        .iter()
        .map(|&(i, _)| {
            let mut v: Vec<f64> = (0..5).filter_map(|d| depth_of(i + n + d - 2)).collect();
            v.sort_by(f64::total_cmp);
            (i, if v.len() >= 3 { v[v.len() / 2] } else { f64::INFINITY })
        })
        .fold((0, f64::INFINITY), |acc, x| if x.1 < acc.1 { x } else { acc });
    let mut phi = TAU * imin as f64 / n as f64;
    // Parabola near the minimum: depth = (a - b) + a u^2 / 2.
    let near: Vec<(f64, f64)> = pts
        .iter()
        .map(|&(i, d)| (wrap_angle(TAU * i as f64 / n as f64 - phi), d))
        .filter(|(u, _)| u.abs() < 0.5)
        .map(|(u, d)| (u * u / 2.0, d))
        .collect();
    if near.len() < 6 {
        return None;
    }
    let m = near.len() as f64;
    let (sx, sy) = near.iter().fold((0.0, 0.0), |s, p| (s.0 + p.0, s.1 + p.1));
    let (mx, my) = (sx / m, sy / m);
    let sxx: f64 = near.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = near.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let mut a = if sxx > 1e-12 { sxy / sxx } else { 0.0 };
    if !(a.is_finite() && a > 1.0) {
        a = my.max(1.0) * 2.0;
    }
    let mut b = a - (my - a * mx);
    // Gauss-Newton on (a, b, phi), Huber-weighted.
    for it in 0..20 {
        let mut h = [[0.0f64; 3]; 3];
        let mut g = [0.0f64; 3];
        for &(i, d) in &pts {
            let u = wrap_angle(TAU * i as f64 / n as f64 - phi);
            if u.abs() >= MAX_OBLIQUITY_RAD {
                continue;
            }
            let cu = u.cos();
            let r = d - (a / cu - b);
            if it > 4 && r.abs() > OUTLIER_PX {
                continue;
            }
            let w = if r.abs() <= HUBER_PX { 1.0 } else { HUBER_PX / r.abs() };
            let j = [1.0 / cu, -1.0, -a * u.sin() / (cu * cu)];
            for p in 0..3 {
                g[p] += w * j[p] * r;
                for q in 0..3 {
                    h[p][q] += w * j[p] * j[q];
                }
            }
        }
        let hm = solve3(h, g);
        let hm = hm?;
        a += hm[0];
        b += hm[1];
        phi += hm[2];
        if hm.iter().map(|v| v.abs()).fold(0.0, f64::max) < 1e-6 {
            break;
        }
    }
    (a.is_finite() && b.is_finite() && phi.is_finite() && a > 0.0).then_some(Fitted { a, b, phi })
}

/// Solves a 3 x 3 symmetric system with faer's dense Cholesky (`None` if not positive
/// definite).
fn solve3(h: [[f64; 3]; 3], g: [f64; 3]) -> Option<[f64; 3]> {
    let m = Mat::<f64>::from_fn(3, 3, |i, j| h[i][j] + if i == j { 1e-9 * (1.0 + h[i][i]) } else { 0.0 });
    let llt = m.llt(Side::Lower).ok()?;
    let mut rhs = Mat::<f64>::from_fn(3, 1, |i, _| g[i]);
    llt.solve_in_place(rhs.as_mut());
    let x = [rhs[(0, 0)], rhs[(1, 0)], rhs[(2, 0)]];
    x.iter().all(|v| v.is_finite()).then_some(x)
}

impl ReferenceStack {
    /// A stack of `frames` recorded at lens positions `positions_m` (strictly increasing),
    /// taken as they are (no calibration: every rotation 0, quality 0).
    pub fn uncalibrated(frames: Vec<Array2<f32>>, positions_m: Vec<f64>) -> Result<Self> {
        check_frames(&frames, &positions_m)?;
        let entries = positions_m
            .iter()
            .map(|&p| StackEntry {
                position_m: p,
                rotation_px: 0.0,
                residual_px: f64::NAN,
                traced: 0.0,
                calibrated: false,
            })
            .collect();
        Ok(Self { frames, entries, pitch_m: None, ruler: None, quality: 0.0 })
    }

    /// Calibrates a stack recorded against a ruler: `frames` at lens positions
    /// `positions_m` (strictly increasing). See the [module docs](self) for the model.
    ///
    /// # Errors
    /// Empty or inconsistent input, non-finite pixels or positions
    /// ([`Error::FrameShape`], [`Error::NonFinite`], ...), an invalid `model`, and
    /// [`Error::RulerNotFound`] when fewer than `model.min_quality` of the entries are
    /// calibrated by their own ruler.
    pub fn calibrate(frames: &[Array2<f32>], positions_m: &[f64], model: &RulerModel) -> Result<Calibration> {
        model.check()?;
        let (n, depth) = check_frames(frames, positions_m)?;
        let count = frames.len();
        let min_depth = match model.min_depth {
            Some(d) if d >= depth => {
                return Err(Error::param("ruler.min_depth", d, format!("the frames have {depth} depth samples")));
            }
            Some(d) => d,
            None => {
                let mut ends: Vec<usize> =
                    frames.iter().step_by(count.div_ceil(16)).map(|f| sheath_end(f.view())).collect();
                ends.sort_unstable();
                ends[ends.len() / 2]
            }
        };
        let contours: Vec<RulerContour> = frames.par_iter().map(|f| ruler_contour(f.view(), min_depth)).collect();
        let singles: Vec<Option<Fitted>> = contours.par_iter().map(|c| fit_single(c, n)).collect();
        let fitted: Vec<&Fitted> = singles.iter().flatten().collect();
        let not_found = |found: usize| Error::RulerNotFound {
            calibrated: found,
            entries: count,
            quality: found as f64 / count as f64,
            min_quality: model.min_quality,
        };
        if fitted.is_empty() {
            return Err(not_found(0));
        }
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let mut a = median(fitted.iter().map(|f| f.a).collect());
        let mut b = median(fitted.iter().map(|f| f.b).collect());
        let (s, c) = fitted.iter().fold((0.0, 0.0), |acc, f| (acc.0 + f.phi.sin(), acc.1 + f.phi.cos()));
        let phi = s.atan2(c);
        let nf = n as f64;
        // Starting rotations: from the single fits, carried to entries without one.
        let mut delta: Vec<f64> = singles
            .iter()
            .map(|f| f.as_ref().map(|f| wrap_angle(phi - f.phi) * nf / TAU))
            .map(|d| d.unwrap_or(f64::NAN))
            .collect();
        fill_gaps(&mut delta);
        // Unwrap along the stack, so the prior sees the real change between neighbours when
        // the drift passes half a turn.
        for k in 1..count {
            let step = delta[k] - delta[k - 1];
            delta[k] = delta[k - 1] + oct_core::warp::signed_circular(step, 0.0, nf);
        }

        // Joint robust Gauss-Newton: unknowns [a, b, delta_0 .. delta_{N-1}].
        let dim = 2 + count;
        let mut info_scale = 0.0;
        for it in 0..30 {
            // Per entry: the 2 x 2 global block, the cross terms and the entry's own term.
            let blocks: Vec<EntryBlock> = (0..count)
                .into_par_iter()
                .map(|k| {
                    let cont = &contours[k];
                    let (mut hg, mut hx, mut hd, mut gg, mut gd) = ([0.0f64; 3], [0.0f64; 2], 0.0f64, [0.0f64; 2], 0.0);
                    for i in 0..n {
                        if cont.strength[i] <= 0.0 {
                            continue;
                        }
                        let u = wrap_angle(TAU * (i as f64 + delta[k]) / nf - phi);
                        if u.abs() >= MAX_OBLIQUITY_RAD {
                            continue;
                        }
                        let cu = u.cos();
                        let r = cont.depth[i] as f64 - (a / cu - b);
                        if it > 4 && r.abs() > OUTLIER_PX {
                            continue;
                        }
                        let (ja, jb, jd) = (1.0 / cu, -1.0, a * u.sin() / (cu * cu) * TAU / nf);
                        // Huber, and equal weight for every A-line whose depth moves by at
                        // least a pixel per A-line of rotation (so the rotation is the arc's
                        // mean warp, not one dominated by the steepest flank).
                        let w = if r.abs() <= HUBER_PX { 1.0 } else { HUBER_PX / r.abs() } / (jd * jd).max(1.0);
                        hg[0] += w * ja * ja;
                        hg[1] += w * ja * jb;
                        hg[2] += w * jb * jb;
                        hx[0] += w * ja * jd;
                        hx[1] += w * jb * jd;
                        hd += w * jd * jd;
                        gg[0] += w * ja * r;
                        gg[1] += w * jb * r;
                        gd += w * jd * r;
                    }
                    (hg, hx, hd, gg, gd)
                })
                .collect();
            if it == 0 {
                let mut infos: Vec<f64> = blocks.iter().map(|b| b.2).filter(|&v| v > 0.0).collect();
                if infos.is_empty() {
                    return Err(not_found(0));
                }
                infos.sort_by(f64::total_cmp);
                info_scale = infos[infos.len() / 2];
            }
            let lambda = model.smoothness * info_scale;
            let mut trip: Vec<Triplet<usize, usize, f64>> = Vec::with_capacity(6 + 4 * count);
            let mut rhs = Mat::<f64>::zeros(dim, 1);
            let (mut h00, mut h01, mut h11) = (0.0, 0.0, 0.0);
            for (k, (hg, hx, hd, gg, gd)) in blocks.iter().enumerate() {
                h00 += hg[0];
                h01 += hg[1];
                h11 += hg[2];
                rhs[(0, 0)] += gg[0];
                rhs[(1, 0)] += gg[1];
                let mut diag = *hd;
                let mut g = *gd;
                // Smoothness prior with the neighbours, Huber-weighted too: a snap of the
                // motor (a jump of tens of A-lines between entries) must not be smoothed
                // over when both entries see their ruler.
                if k + 1 < count {
                    let l = lambda * prior_weight(delta[k] - delta[k + 1]);
                    diag += l;
                    g -= l * (delta[k] - delta[k + 1]);
                    trip.push(Triplet::new(2 + k + 1, 2 + k, -l));
                }
                if k > 0 {
                    let l = lambda * prior_weight(delta[k] - delta[k - 1]);
                    diag += l;
                    g -= l * (delta[k] - delta[k - 1]);
                }
                // A little damping keeps entries without data (and no neighbours) regular.
                diag += 1e-9 * (1.0 + info_scale);
                trip.push(Triplet::new(2 + k, 2 + k, diag));
                rhs[(2 + k, 0)] = g;
                if hx[0] != 0.0 || hx[1] != 0.0 {
                    trip.push(Triplet::new(2 + k, 0, hx[0]));
                    trip.push(Triplet::new(2 + k, 1, hx[1]));
                }
            }
            trip.push(Triplet::new(0, 0, h00 * (1.0 + 1e-9) + 1e-9));
            trip.push(Triplet::new(1, 0, h01));
            trip.push(Triplet::new(1, 1, h11 * (1.0 + 1e-9) + 1e-9));
            let system = || format!("{dim} x {dim} normal equations");
            let h = SparseColMat::<usize, f64>::try_new_from_triplets(dim, dim, &trip).map_err(|_| {
                Error::param("calibration", system(), "could not be assembled (out of memory or an index overflow)")
            })?;
            let llt = h.sp_cholesky(Side::Lower).map_err(|e| {
                let why = match e {
                    faer::sparse::linalg::LltError::Numeric(_) => "are not positive definite (a degenerate ruler)",
                    faer::sparse::linalg::LltError::Generic(_) => "could not be factored (out of memory)",
                };
                Error::param("calibration", system(), why)
            })?;
            llt.solve_in_place(rhs.as_mut());
            let step: Vec<f64> = (0..dim).map(|i| rhs[(i, 0)]).collect();
            if step.iter().any(|v| !v.is_finite()) {
                return Err(not_found(0));
            }
            a += step[0];
            b += step[1];
            for (d, s) in delta.iter_mut().zip(&step[2..]) {
                *d += s;
            }
            if it > 5 && step.iter().map(|v| v.abs()).fold(0.0, f64::max) < 1e-5 {
                break;
            }
        }
        if !(a.is_finite() && a > 0.0 && b.is_finite()) {
            return Err(not_found(0));
        }
        // Residuals and flags.
        let ruler_at = RulerFit { distance_px: a, start_px: b, normal_rad: phi };
        let expected: usize =
            (0..n).filter(|&m| ruler_at.depth_at(m as f64, n).is_some_and(|d| d < (depth - 3) as f64)).count();
        let mut entries: Vec<StackEntry> = (0..count)
            .map(|k| {
                let cont = &contours[k];
                let (mut ss, mut m) = (0.0, 0usize);
                for i in 0..n {
                    if cont.strength[i] <= 0.0 {
                        continue;
                    }
                    if let Some(pred) = ruler_at.depth_at(i as f64 + delta[k], n) {
                        let r = cont.depth[i] as f64 - pred;
                        if r.abs() <= OUTLIER_PX {
                            ss += r * r;
                            m += 1;
                        }
                    }
                }
                let residual = if m > 0 { (ss / m as f64).sqrt() } else { f64::NAN };
                let traced = if expected > 0 { m as f64 / expected as f64 } else { 0.0 };
                StackEntry {
                    position_m: positions_m[k],
                    rotation_px: delta[k],
                    residual_px: residual,
                    traced: traced.min(1.0),
                    calibrated: residual <= model.max_residual_px && traced >= model.min_traced,
                }
            })
            .collect();
        let good = entries.iter().filter(|e| e.calibrated).count();
        let quality = good as f64 / count as f64;
        if quality < model.min_quality {
            return Err(not_found(good));
        }
        // Gauge.
        let shift = match model.normal_rad {
            Some(normal) => wrap_angle(normal - phi) * nf / TAU,
            None => {
                // Centred on zero: the circular mean of the calibrated entries' rotations.
                let (s, c) = entries.iter().filter(|e| e.calibrated).fold((0.0, 0.0), |a, e| {
                    let t = TAU * e.rotation_px / nf;
                    (a.0 + t.sin(), a.1 + t.cos())
                });
                -s.atan2(c) * nf / TAU
            }
        };
        for e in entries.iter_mut() {
            // Back into one turn, (-n/2, n/2].
            e.rotation_px = oct_core::warp::signed_circular(e.rotation_px + shift, 0.0, nf);
        }
        let ruler = RulerFit { distance_px: a, start_px: b, normal_rad: wrap_angle(phi + TAU * shift / nf) };
        let stack_frames: Vec<Array2<f32>> = frames
            .par_iter()
            .zip(&entries)
            .map(|(f, e)| warp::correct(f.view(), &WarpVector::constant(n, e.rotation_px as f32)?).map_err(Error::from))
            .collect::<Result<_>>()?;
        Ok(Calibration {
            stack: Self { frames: stack_frames, entries, pitch_m: Some(model.pitch_m), ruler: Some(ruler), quality },
            contours,
            min_depth,
        })
    }

    /// Number of entries.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether the stack is empty (never, for a constructed stack).
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// `(A-lines, depth)` of every entry.
    pub fn frame_shape(&self) -> (usize, usize) {
        self.frames[0].dim()
    }

    /// The stored (calibrated) frames.
    pub fn frames(&self) -> &[Array2<f32>] {
        &self.frames
    }

    /// The entries' positions, rotations, residuals and flags.
    pub fn entries(&self) -> &[StackEntry] {
        &self.entries
    }

    /// Whether the stack was calibrated against a ruler.
    pub fn is_calibrated(&self) -> bool {
        self.ruler.is_some()
    }

    /// Share of entries calibrated by their own ruler (0 for an uncalibrated stack).
    pub fn quality(&self) -> f64 {
        self.quality
    }

    /// The fitted ruler, for a calibrated stack.
    pub fn ruler(&self) -> Option<&RulerFit> {
        self.ruler.as_ref()
    }

    /// Pitch of the ruler's marks (m), for a calibrated stack.
    pub fn pitch_m(&self) -> Option<f64> {
        self.pitch_m
    }

    /// The entries around `position_m`: `(i, j, w)` with the reference `(1 - w) F_i + w F_j`.
    /// Positions beyond the first or last entry by up to one mean entry spacing take the end
    /// entry.
    ///
    /// # Errors
    /// [`Error::OutsideStack`] for a position farther out, or not finite.
    pub fn locate(&self, position_m: f64) -> Result<(usize, usize, f32)> {
        let e = &self.entries;
        let (first, last) = (e[0].position_m, e[e.len() - 1].position_m);
        let spacing = if e.len() > 1 { (last - first) / (e.len() - 1) as f64 } else { f64::INFINITY };
        if !position_m.is_finite() || position_m < first - spacing || position_m > last + spacing {
            return Err(Error::OutsideStack { position_m, first_m: first, last_m: last });
        }
        if position_m <= first {
            return Ok((0, 0, 0.0));
        }
        if position_m >= last {
            return Ok((e.len() - 1, e.len() - 1, 0.0));
        }
        let j = e.partition_point(|x| x.position_m <= position_m);
        let i = j - 1;
        let w = (position_m - e[i].position_m) / (e[j].position_m - e[i].position_m);
        Ok((i, j, w as f32))
    }

    /// The reference frame at `position_m`.
    ///
    /// # Errors
    /// As [`ReferenceStack::locate`].
    pub fn frame_at(&self, position_m: f64, lookup: Lookup) -> Result<Cow<'_, Array2<f32>>> {
        let (i, j, w) = self.locate(position_m)?;
        Ok(match lookup {
            Lookup::Nearest => Cow::Borrowed(&self.frames[if w < 0.5 { i } else { j }]),
            Lookup::Linear if i == j || w == 0.0 => Cow::Borrowed(&self.frames[i]),
            Lookup::Linear => {
                let mut f = self.frames[i].clone();
                f.zip_mut_with(&self.frames[j], |a, &b| *a += w * (b - *a));
                Cow::Owned(f)
            }
        })
    }

    /// Saves the stack in `dir` (created if missing): `stack.npy` (entries x A-lines x depth,
    /// f32) and `stack.json` (format, sizes, positions, rotations, residuals, ruler,
    /// quality). Existing files are replaced only with [`WriteMode::Overwrite`].
    pub fn save(&self, dir: impl AsRef<Path>, mode: WriteMode) -> Result<()> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|e| Error::Io { path: dir.to_path_buf(), source: e })?;
        let (n, depth) = self.frame_shape();
        let json = dir.join("stack.json");
        let npy_path = dir.join("stack.npy");
        if mode == WriteMode::CreateNew {
            for p in [&json, &npy_path] {
                if p.exists() {
                    return Err(oct_core::Error::WouldOverwrite { path: p.clone() }.into());
                }
            }
        }
        let views: Vec<ArrayView2<'_, f32>> = self.frames.iter().map(|f| f.view()).collect();
        let all = ndarray::stack(Axis(0), &views).map_err(|e| Error::param("reference stack", e, "frames differ"))?;
        npy::write(&npy_path, all.view().into_dyn(), mode)?;
        let file = StackFile {
            format: STACK_FORMAT.to_string(),
            version: STACK_VERSION,
            frames: self.len(),
            alines: n,
            depth,
            calibrated: self.is_calibrated(),
            pitch_m: self.pitch_m,
            ruler: self.ruler,
            quality: self.quality,
            entries: self.entries.clone(),
        };
        let text = serde_json::to_string_pretty(&file).expect("stack metadata serialises");
        io::write_text(&json, &text, mode)?;
        Ok(())
    }

    /// Loads a stack saved by [`ReferenceStack::save`], under `limits`.
    ///
    /// # Errors
    /// A missing or unreadable file, another format or version, sizes in `stack.json` that
    /// differ from `stack.npy`'s shape, non-finite or unsorted positions and rotations, and
    /// non-finite pixels ([`Error::StackFile`] names the file and the field).
    pub fn load(dir: impl AsRef<Path>, limits: ReadLimits) -> Result<Self> {
        let dir = dir.as_ref();
        let json = dir.join("stack.json");
        let bad = |reason: String| Error::StackFile { path: json.display().to_string(), reason };
        let text = io::read_text_bounded(&json, MAX_JSON_BYTES.min(limits.max_text_bytes), "max_text_bytes")?;
        let file: StackFile = serde_json::from_str(&text).map_err(|e| bad(format!("not a reference stack: {e}")))?;
        if file.format != STACK_FORMAT || file.version != STACK_VERSION {
            return Err(bad(format!(
                "format '{}' version {}: expected '{STACK_FORMAT}' version {STACK_VERSION}",
                file.format, file.version
            )));
        }
        if file.entries.len() != file.frames {
            return Err(bad(format!("`frames` is {} but `entries` has {}", file.frames, file.entries.len())));
        }
        if !(file.quality.is_finite() && (0.0..=1.0).contains(&file.quality)) {
            return Err(bad(format!("`quality` {} is not in [0, 1]", file.quality)));
        }
        for (k, e) in file.entries.iter().enumerate() {
            if !e.position_m.is_finite() || !e.rotation_px.is_finite() || e.rotation_px.abs() > file.alines as f64 {
                return Err(bad(format!("entry {k}: position {} m, rotation {} px", e.position_m, e.rotation_px)));
            }
        }
        let npy_path = dir.join("stack.npy");
        let data = npy::read_with_limits(&npy_path, limits)?;
        let expected = [file.frames, file.alines, file.depth];
        if data.shape() != expected {
            return Err(bad(format!(
                "stack.npy has shape {:?}, stack.json says {expected:?} (entries, A-lines, depth)",
                data.shape()
            )));
        }
        let stream = data
            .into_stream(NonFinitePolicy::Reject)
            .map_err(|e| Error::StackFile { path: npy_path.display().to_string(), reason: e.to_string() })?;
        let frames: Vec<Array2<f32>> = stream.frames().map(|f| f.to_owned()).collect();
        let positions: Vec<f64> = file.entries.iter().map(|e| e.position_m).collect();
        check_frames(&frames, &positions).map_err(|e| bad(e.to_string()))?;
        if let Some(r) = &file.ruler
            && !(r.distance_px.is_finite() && r.start_px.is_finite() && r.normal_rad.is_finite())
        {
            return Err(bad("`ruler` holds a non-finite value".into()));
        }
        Ok(Self { frames, entries: file.entries, pitch_m: file.pitch_m, ruler: file.ruler, quality: file.quality })
    }
}

/// Replaces NaN entries by linear interpolation between their nearest finite neighbours
/// (the end values beyond the ends; zeros if none is finite).
fn fill_gaps(v: &mut [f64]) {
    let known: Vec<usize> = (0..v.len()).filter(|&i| v[i].is_finite()).collect();
    if known.is_empty() {
        v.iter_mut().for_each(|x| *x = 0.0);
        return;
    }
    for i in 0..v.len() {
        if v[i].is_finite() {
            continue;
        }
        let after = known.partition_point(|&k| k < i);
        v[i] = match (after.checked_sub(1).map(|p| known[p]), known.get(after)) {
            (Some(l), Some(&r)) => v[l] + (v[r] - v[l]) * (i - l) as f64 / (r - l) as f64,
            (Some(l), None) => v[l],
            (None, Some(&r)) => v[r],
            (None, None) => 0.0,
        };
    }
}
