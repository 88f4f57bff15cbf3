//! Tactile perception from segmented surfaces (sec. 4.4.2, 4.4.4).
//!
//! From the sheath's outer boundary and the tissue surface of one B-scan: the distance
//! vector `D` (per A-line, tissue minus sheath, m), the minimum distance `d_m`, the contact
//! arc `c` (A-lines with `D = 0`, as arc length on the sheath), the contact ratio
//! `delta = c / (d pi)`, image quality `S` (eq. 4.8: `delta >= delta_s`) and visibility
//! (`d_m < 0.1 H`). [`TactileFilter`] turns the per-frame states into the filtered
//! `d_m`, `c` the controller uses, robust to single-frame segmentation outliers and
//! consistent with eq. 4.5 (`d_m > 0` exactly when `c = 0`).

use oct_core::params::{Check, Checked};
use std::f64::consts::PI;

use oct_core::SurfaceSet;

use crate::error::{Error, Result, param};

/// How to read surfaces as tactile information.
#[derive(Debug, Clone, PartialEq)]
pub struct TactileParams {
    /// Metres per depth sample.
    pub pixel_size: f64,
    /// Imaging range beyond the sheath `H` (m): 4 mm for the thesis' catheter.
    pub field_of_view: f64,
    /// Outer radius of the sheath (m), to turn A-line counts into arc length.
    pub sheath_radius: f64,
    /// `D` at or below this (px) counts as contact.
    pub contact_tolerance_px: f32,
    /// Contact runs shorter than this many A-lines are ignored (segmentation specks).
    pub min_contact_run: usize,
    /// Contact-arc refinement: re-estimate each contact run from the distances of the next
    /// `refine_edges` A-lines on either side, assuming a locally flat surface. Gaps thinner
    /// than the sheath reflection's tail (a few px) cannot be seen, so near a shallow
    /// contact edge the raw count over-states the arc (a refinement never lengthens it);
    /// 0 turns this off.
    pub refine_edges: usize,
    /// Quality threshold `delta_s` of eq. 4.8 (0.05 in sec. 4.6.1).
    pub quality_threshold: f64,
    /// Visible when `d_m < visible_fraction * H` (0.1 in sec. 4.6.2).
    pub visible_fraction: f64,
    /// Name of the sheath object in the surface set (its lower boundary is used).
    pub sheath_object: String,
    /// Name of the tissue object (its upper boundary is used).
    pub tissue_object: String,
}

impl TactileParams {
    /// The thesis' catheter (1.75 mm sheath radius, 4 mm field of view) at `pixel_size` m
    /// per depth sample, reading the objects of `oct_acenet::PathSearchEncoder`.
    pub fn stras(pixel_size: f64) -> Self {
        Self {
            pixel_size,
            field_of_view: oct_robot_kinematics::contact::SHEATH_FIELD_OF_VIEW,
            sheath_radius: oct_robot_kinematics::contact::SHEATH_RADIUS,
            contact_tolerance_px: 0.5,
            min_contact_run: 2,
            refine_edges: 6,
            quality_threshold: 0.05,
            visible_fraction: 0.1,
            sheath_object: "sheath".into(),
            tissue_object: "tissue".into(),
        }
    }

    /// Checks the parameters.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(self.clone())
    }
}

impl Check for TactileParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        param("pixel_size", self.pixel_size, self.pixel_size > 0.0, "must be positive (m)")?;
        param("field_of_view", self.field_of_view, self.field_of_view > 0.0, "must be positive (m)")?;
        param("sheath_radius", self.sheath_radius, self.sheath_radius > 0.0, "must be positive (m)")?;
        param(
            "contact_tolerance_px",
            self.contact_tolerance_px as f64,
            self.contact_tolerance_px >= 0.0,
            "must be >= 0",
        )?;
        param(
            "quality_threshold",
            self.quality_threshold,
            (0.0..=0.5).contains(&self.quality_threshold),
            "must be in [0, 0.5]",
        )?;
        param(
            "visible_fraction",
            self.visible_fraction,
            self.visible_fraction > 0.0 && self.visible_fraction <= 1.0,
            "must be in (0, 1]",
        )?;
        Ok(())
    }
}

/// What one B-scan says about the contact.
#[derive(Debug, Clone, PartialEq)]
pub struct TactileState {
    /// `D` per A-line (m); `f32::INFINITY` where no tissue is seen.
    pub distance: Vec<f32>,
    /// `d_m` (m): 0 in contact, `f64::INFINITY` when no tissue is seen.
    pub min_distance: f64,
    /// A-lines in contact.
    pub contact_alines: usize,
    /// Contact arc `c` on the sheath (m).
    pub contact_arc: f64,
    /// Contact ratio `delta = c / (d pi)`.
    pub contact_ratio: f64,
    /// A-lines where tissue is seen.
    pub tissue_alines: usize,
    /// Image quality `S` (eq. 4.8).
    pub quality: bool,
    /// `d_m < 0.1 H`.
    pub visible: bool,
}

impl TactileState {
    /// Computes the state from a surface set.
    ///
    /// ```
    /// use oct_control::tactile::{TactileParams, TactileState};
    /// use oct_core::{Surface, SurfaceSet};
    /// let n = 100;
    /// let sheath = Surface::new("sheath", vec![70.0; n], vec![80.0; n], vec![1.0; n])?;
    /// // Tissue on the sheath over 10 A-lines, 20 px away elsewhere.
    /// let t: Vec<f32> = (0..n).map(|i| if (40..50).contains(&i) { 80.0 } else { 100.0 }).collect();
    /// let tissue = Surface::new("tissue", t.clone(), t, vec![1.0; n])?;
    /// let set = SurfaceSet::new(vec![sheath, tissue])?;
    /// let s = TactileState::from_surfaces(&set, &TactileParams::stras(20e-6))?;
    /// assert_eq!(s.contact_alines, 10);
    /// assert!((s.contact_ratio - 0.1).abs() < 1e-12 && s.min_distance == 0.0 && s.quality);
    /// # Ok::<(), oct_control::Error>(())
    /// ```
    pub fn from_surfaces(surfaces: &SurfaceSet, p: &TactileParams) -> Result<Self> {
        p.check()?;
        let sheath = surfaces.get(&p.sheath_object).ok_or_else(|| Error::MissingObject(p.sheath_object.clone()))?;
        let tissue = surfaces.get(&p.tissue_object).ok_or_else(|| Error::MissingObject(p.tissue_object.clone()))?;
        let n = tissue.n_alines();
        let mut distance = vec![f32::INFINITY; n];
        let mut contact = vec![false; n];
        let mut tissue_alines = 0;
        for i in 0..n {
            if tissue.is_present(i) {
                tissue_alines += 1;
                let d_px = (tissue.upper()[i] - sheath.lower()[i]).max(0.0);
                contact[i] = d_px <= p.contact_tolerance_px;
                distance[i] = if contact[i] { 0.0 } else { d_px * p.pixel_size as f32 };
            }
        }
        // Drop contact runs shorter than min_contact_run (circular).
        if p.min_contact_run > 1 && contact.iter().any(|&c| !c) {
            let start = contact.iter().position(|&c| !c).expect("checked");
            let mut k = 0;
            while k < n {
                let i = (start + k) % n;
                if contact[i] {
                    let mut len = 0;
                    while len < n && contact[(i + len) % n] {
                        len += 1;
                    }
                    if len < p.min_contact_run {
                        for j in 0..len {
                            let a = (i + j) % n;
                            contact[a] = false;
                            let d_px = (tissue.upper()[a] - sheath.lower()[a]).max(p.contact_tolerance_px + 1e-3);
                            distance[a] = d_px * p.pixel_size as f32;
                        }
                    }
                    k += len;
                } else {
                    k += 1;
                }
            }
        }
        let contact_alines = contact.iter().filter(|&&c| c).count();
        let mut contact_len = contact_alines as f64;
        if p.refine_edges >= 2 && contact_alines > 0 && contact_alines < n {
            contact_len = refined_contact_length(&contact, &distance, p.refine_edges, p.sheath_radius);
        }
        let ratio = contact_len / n as f64;
        let min_distance = distance.iter().fold(f64::INFINITY, |m, &d| m.min(d as f64));
        let visible = min_distance < p.visible_fraction * p.field_of_view;
        Ok(Self {
            distance,
            min_distance,
            contact_alines,
            contact_arc: ratio * 2.0 * PI * p.sheath_radius,
            contact_ratio: ratio,
            tissue_alines,
            quality: ratio >= p.quality_threshold,
            visible,
        })
    }

    /// Whether any tissue is seen.
    pub fn tissue_found(&self) -> bool {
        self.tissue_alines > 0
    }
}

/// Total contact length (in A-lines, fractional), each run re-estimated from the A-lines
/// just outside it under a locally flat surface: an A-line at angle `phi` from the run's
/// centre with distance `D` puts the surface plane at `h = (r_s + D) cos(phi)` from the
/// probe axis; the median `h` gives the half-angle `acos(h / r_s)` of the true contact.
fn refined_contact_length(contact: &[bool], distance: &[f32], k: usize, sheath_radius: f64) -> f64 {
    let n = contact.len();
    let start = contact.iter().position(|&c| !c).expect("some A-line is not in contact");
    let step = std::f64::consts::TAU / n as f64;
    let mut total = 0.0;
    let mut i = 0;
    while i < n {
        let a = (start + i) % n;
        if !contact[a] {
            i += 1;
            continue;
        }
        let mut len = 0;
        while len < n && contact[(a + len) % n] {
            len += 1;
        }
        let centre = a as f64 + (len as f64 - 1.0) / 2.0;
        let mut hs = Vec::with_capacity(2 * k);
        for (from, dir) in [(a as isize, -1isize), ((a + len - 1) as isize, 1)] {
            for j in 1..=k as isize {
                let idx = (from + dir * j).rem_euclid(n as isize) as usize;
                let d = distance[idx];
                if contact[idx] || !d.is_finite() {
                    break;
                }
                let offset = (from + dir * j) as f64 - centre;
                hs.push((sheath_radius + d as f64) * (offset * step).cos());
            }
        }
        let mut refined = len as f64;
        if hs.len() >= 2 {
            hs.sort_by(f64::total_cmp);
            let h = hs[hs.len() / 2];
            if h < sheath_radius && h > 0.0 {
                refined = ((h / sheath_radius).acos() * n as f64 / std::f64::consts::PI).min(len as f64);
            }
        }
        total += refined;
        i += len;
    }
    total
}

/// What the controller reads each frame: filtered `d_m` and `delta`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TactileEstimate {
    /// Filtered `d_m / H` in `[0, 1]` (1 when the tissue is farther than `H` or unseen).
    pub distance_ratio: f64,
    /// Filtered contact ratio `delta`.
    pub contact_ratio: f64,
    /// Image quality `S` from the filtered ratio.
    pub quality: bool,
    /// Whether tissue was seen in this frame.
    pub tissue_found: bool,
    /// Whether perception worked at all this frame (false: segmentation failed).
    pub perception_ok: bool,
    /// How far the segmentation is trusted, in [0, 1]: the encoder's quality score when it
    /// has one, 1 otherwise. The tracking law's estimator divides the measurement noise by
    /// its square.
    pub confidence: f64,
}

impl std::fmt::Display for TactileEstimate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "distance ratio {}, contact ratio {}, quality {}, tissue {}, perception {}, confidence {}",
            self.distance_ratio,
            self.contact_ratio,
            if self.quality { "good" } else { "poor" },
            if self.tissue_found { "found" } else { "not found" },
            if self.perception_ok { "ok" } else { "failed" },
            self.confidence
        )
    }
}

impl TactileEstimate {
    /// An estimate for a frame whose segmentation failed.
    pub fn failed() -> Self {
        Self {
            distance_ratio: 1.0,
            contact_ratio: 0.0,
            quality: false,
            tissue_found: false,
            perception_ok: false,
            confidence: 0.0,
        }
    }
}

/// A gated filter for `d_m` and `c`: each new measurement is compared with the value
/// predicted from the last two accepted ones; a jump beyond the gate is taken for a
/// segmentation outlier and replaced by the prediction, unless it persists for a second
/// frame (then it is real and accepted). Unlike a median it adds no delay to consistent
/// measurements. The output satisfies eq. 4.5: a contact forces the distance to 0, no
/// contact keeps it above 0.
#[derive(Debug, Clone)]
pub struct TactileFilter {
    gate_distance: f64,
    gate_ratio: f64,
    quality_threshold: f64,
    field_of_view: f64,
    last: Option<(f64, f64)>,
    velocity: (f64, f64),
    rejected: usize,
}

impl TactileFilter {
    /// A filter that gates jumps above `gate_distance` (in `d_m / H`) and `gate_ratio`
    /// (contact ratio) per frame; 0.3 and 0.15 in the simulator.
    pub fn new(gate_distance: f64, gate_ratio: f64, params: &TactileParams) -> Result<Self> {
        params.check()?;
        param("gate_distance", gate_distance, gate_distance > 0.0, "must be positive")?;
        param("gate_ratio", gate_ratio, gate_ratio > 0.0, "must be positive")?;
        Ok(Self {
            gate_distance,
            gate_ratio,
            quality_threshold: params.quality_threshold,
            field_of_view: params.field_of_view,
            last: None,
            velocity: (0.0, 0.0),
            rejected: 0,
        })
    }

    /// Forgets the history.
    pub fn reset(&mut self) {
        self.last = None;
        self.velocity = (0.0, 0.0);
        self.rejected = 0;
    }

    /// Adds a frame's state and returns the filtered estimate.
    pub fn update(&mut self, state: &TactileState) -> TactileEstimate {
        let d = (state.min_distance / self.field_of_view).min(1.0);
        let c = state.contact_ratio;
        let (mut distance_ratio, contact_ratio) = match self.last {
            None => {
                self.last = Some((d, c));
                (d, c)
            }
            Some((ld, lc)) => {
                let pd = (ld + self.velocity.0).clamp(0.0, 1.0);
                let pc = (lc + self.velocity.1).clamp(0.0, 0.5);
                let outlier = (d - pd).abs() > self.gate_distance || (c - pc).abs() > self.gate_ratio;
                if outlier && self.rejected == 0 {
                    self.rejected = 1;
                    (pd, pc)
                } else {
                    self.rejected = 0;
                    self.velocity = (0.5 * (d - ld), 0.5 * (c - lc));
                    if outlier {
                        self.velocity = (0.0, 0.0);
                    }
                    self.last = Some((d, c));
                    (d, c)
                }
            }
        };
        // Eq. 4.5.
        if contact_ratio > 0.0 {
            distance_ratio = 0.0;
        } else if distance_ratio <= 0.0 {
            distance_ratio = f64::MIN_POSITIVE;
        }
        TactileEstimate {
            distance_ratio,
            contact_ratio,
            quality: contact_ratio >= self.quality_threshold,
            tissue_found: state.tissue_found(),
            perception_ok: true,
            confidence: 1.0,
        }
    }
}
