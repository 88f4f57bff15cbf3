//! What the controllers and the tissue estimator both read: the robot's state this frame,
//! and the tissue offset a tactile estimate implies. Its own module so that `controller`
//! and `estimate` depend on it rather than on each other.

use std::f64::consts::PI;

use crate::tactile::TactileEstimate;

/// What the controller knows about the robot this frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotState {
    /// Current value of the controlled bending (rad).
    pub bending: f64,
    /// Axial tip coordinate `T[0]` of the unloaded probe at the current configuration (m),
    /// from a `ContinuumModel`.
    pub axial_position: f64,
    /// `dT[0] / d bending` at the current configuration (m/rad), from the model's Jacobian.
    pub axial_sensitivity: f64,
    /// Axial compliance of the probe at the current configuration (m/N, the `|c_x|` of
    /// eq. 4.1; about 1/60 for the STRAS-like arm); 0 when unknown. The tracking law uses it
    /// to turn the identified contact gain into a stiffness and a force.
    pub compliance: f64,
}

/// Distance from the probe axis to the tissue surface implied by the estimate (m).
pub(crate) fn tissue_offset(t: &TactileEstimate, sheath_radius: f64, field_of_view: f64) -> f64 {
    if t.contact_ratio > 0.0 {
        sheath_radius * (PI * t.contact_ratio.min(0.5)).cos()
    } else {
        sheath_radius + t.distance_ratio * field_of_view
    }
}
