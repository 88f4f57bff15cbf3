//! The classical encoder's settings.

use oct_core::params::{Check, Checked};

use crate::{Error, Result};

/// Settings of [`PathSearchEncoder`](super::PathSearchEncoder). Scores are in units of the frame's own noise
/// spread (see the module docs); lengths in native pixels.
///
/// Serialised (a calibrated model folder's `classical.json`, [`crate::calibrate`]) with
/// every field optional (missing = default) and unknown fields refused.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PathSearchParams {
    /// Depth band `[start, end)` (px) that holds the sheath's outer boundary; `None` finds
    /// the sheath from the frame (the band bright all around the circle).
    pub sheath_band: Option<(usize, usize)>,
    /// Largest change of the sheath boundary between neighbouring A-lines (px).
    pub sheath_step: usize,
    /// Largest change of the tissue surface between neighbouring A-lines (px).
    pub tissue_step: usize,
    /// Cost of one px of change between neighbouring A-lines (noise units).
    pub smoothness: f32,
    /// Length (px) of the windows the edge scores compare.
    pub edge_window: usize,
    /// Samples past the sheath's outer boundary that belong to its reflection's tail: a
    /// surface starts deeper, or is a contact.
    pub sheath_guard: usize,
    /// Score (noise units) an A-line's best edge must beat to call the tissue present.
    pub presence_z: f32,
    /// Cost of switching between present and absent (noise units).
    pub switch_cost: f32,
    /// A-lines averaged together before the edge scores (odd, >= 1).
    pub aline_smoothing: usize,
    /// Edge score (noise units) past which scores grow only logarithmically, so a saturating
    /// reflector under a faint first surface does not outweigh it on score alone
    /// (>= `presence_z`). `None` (the default): scores as they are; on held-out seeds of
    /// the catheter simulator a cap of 6 cost 0.5 px of tissue error on the `clean` style
    /// and 0.4 px on the 2-D generator, and gained nothing on `lab`.
    pub score_cap: Option<f32>,
    /// Cost (noise units) per noise unit of tissue already seen above a candidate surface
    /// (beyond 2 units over the lumen), so the first surface out of the lumen wins. 0 (the
    /// default) turns it off: at 1 it doubled the tissue error on held-out `random` seeds
    /// (speckled lumens read as tissue seen earlier).
    pub first_surface: f32,
    /// Tell contact from stand-off against the lumen level just past the sheath (the 20th
    /// percentile over A-lines of the band `sheath_guard + 2 .. + depth / 20` below it, at
    /// most 6 noise units over the floor) as well as against the noise floor: in systems
    /// whose lumen is grey, every A-line is otherwise bright enough to read as contact.
    /// Off by default (the behaviour every shipped number was measured with).
    pub contact_vs_lumen: bool,
    /// Choose the sheath among closed rings by geometry (rings closed around the turn, round, swinging with an
    /// off-centre probe, round, closed, then the band's outer edge) instead of the band
    /// bright all around at constant depth. For systems with bright catheter bands inside
    /// the sheath and an eccentric thin sheath line (the `lab` style): there it cut the
    /// sheath error from 38 to 14 px on held-out seeds. Off by default: on the `clinical`
    /// style and the 2-D generator it is worse (9.7 and 21.3 px against 1.6 and 0.6).
    pub sheath_by_geometry: bool,
    /// Cost of a jump of the tissue surface beyond `tissue_step` between neighbouring
    /// A-lines (noise units): a surface leaving contact on a steep flank. `None` (the
    /// default, the behaviour every shipped number was measured with): no jumps; 8 changed
    /// held-out numbers on the simulator's styles by at most 0.1 px.
    pub jump_cost: Option<f32>,
}

impl Default for PathSearchParams {
    fn default() -> Self {
        Self {
            sheath_band: None,
            sheath_step: 2,
            tissue_step: 6,
            smoothness: 0.05,
            edge_window: 5,
            sheath_guard: 3,
            presence_z: 3.0,
            switch_cost: 20.0,
            aline_smoothing: 3,
            score_cap: None,
            first_surface: 0.0,
            sheath_by_geometry: false,
            contact_vs_lumen: false,
            jump_cost: None,
        }
    }
}

impl PathSearchParams {
    /// Checks the values (the rules are its [`Check`] implementation), naming the first
    /// one out of range.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(self.clone())
    }
}

impl Check for PathSearchParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        let bad =
            |name, value: String, reason: &str| Err(Error::InvalidParameter { name, value, expected: reason.into() });
        if let Some((a, b)) = self.sheath_band
            && a >= b
        {
            return bad("sheath_band", format!("{a}..{b}"), "start must be below end");
        }
        if self.tissue_step == 0 || self.sheath_step == 0 {
            return bad("tissue_step / sheath_step", "0".into(), "must be >= 1");
        }
        if !(self.smoothness.is_finite() && self.smoothness >= 0.0) {
            return bad("smoothness", self.smoothness.to_string(), "must be finite and >= 0");
        }
        if self.edge_window == 0 {
            return bad("edge_window", "0".into(), "must be >= 1");
        }
        if !(self.presence_z.is_finite() && self.presence_z > 0.0) {
            return bad("presence_z", self.presence_z.to_string(), "must be finite and > 0");
        }
        if !(self.switch_cost.is_finite() && self.switch_cost >= 0.0) {
            return bad("switch_cost", self.switch_cost.to_string(), "must be finite and >= 0");
        }
        if let Some(c) = self.score_cap
            && !(c.is_finite() && c >= self.presence_z)
        {
            return bad("score_cap", c.to_string(), "must be finite and >= presence_z");
        }
        if !(self.first_surface.is_finite() && self.first_surface >= 0.0) {
            return bad("first_surface", self.first_surface.to_string(), "must be finite and >= 0");
        }
        if let Some(j) = self.jump_cost
            && !(j.is_finite() && j >= 0.0)
        {
            return bad("jump_cost", j.to_string(), "must be finite and >= 0");
        }
        if self.aline_smoothing == 0 || self.aline_smoothing.is_multiple_of(2) {
            return bad("aline_smoothing", self.aline_smoothing.to_string(), "must be odd and >= 1");
        }
        Ok(())
    }
}
