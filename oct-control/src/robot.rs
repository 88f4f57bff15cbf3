//! The robot's side of the control loop, shared by the controllers, the tissue estimator,
//! the scanning loop and the simulator: the robot's state this frame, the command it gets
//! and why, which bending is driven, and the tissue offset a tactile estimate implies. Its
//! own module so that those depend on it rather than on each other.

use std::f64::consts::PI;

use crate::error::{Error, Result};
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

/// Why the command is what it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlMode {
    /// Open-loop fixed bending.
    Fixed,
    /// Closed-loop contact regulation.
    Track,
    /// Tissue lost or perception failed: holding the bending.
    Hold,
    /// Tissue lost for longer than the hold: bending away at the back-off speed.
    BackOff,
    /// Contact ratio above the force-proxy limit: bending away (at least at the force-limit speed).
    ForceLimit,
}

/// A bending command: target and the speed to move at. Always inside the limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Target bending (rad), within `[min_bending, max_bending]`.
    pub bending: f64,
    /// Commanded bending speed (rad/s), within `[-max_speed, max_speed]`.
    pub speed: f64,
    /// Why.
    pub mode: ControlMode,
}

impl std::fmt::Display for RobotState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "bending {} rad, axial position {} m, axial sensitivity {} m/rad, compliance {} m/N",
            self.bending, self.axial_position, self.axial_sensitivity, self.compliance
        )
    }
}

impl ControlMode {
    /// The mode in words: `fixed`, `track`, `hold`, `back-off` or `force-limit`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Fixed => "fixed",
            Self::Track => "track",
            Self::Hold => "hold",
            Self::BackOff => "back-off",
            Self::ForceLimit => "force-limit",
        }
    }
}

impl std::fmt::Display for ControlMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Which bending the contact controller drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Drive {
    /// The OCT arm bending `beta_a` (sec. 4.6.1 - 4.6.2).
    Arm,
    /// The main endoscope bending `beta_e`, arm fixed (sec. 4.6.4).
    Endoscope,
}

impl std::str::FromStr for Drive {
    type Err = Error;

    /// `arm` or `endoscope`.
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "arm" => Ok(Self::Arm),
            "endoscope" => Ok(Self::Endoscope),
            _ => Err(Error::InvalidParameter {
                name: "drive",
                value: s.to_string(),
                expected: "arm or endoscope".into(),
            }),
        }
    }
}

impl std::fmt::Display for Drive {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Arm => "arm",
            Self::Endoscope => "endoscope",
        })
    }
}
