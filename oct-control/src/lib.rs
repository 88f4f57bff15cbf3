//! # oct-control
//!
//! Contact-regulated scanning with a robotic OCT probe (thesis ch. 4): tactile
//! perception from segmented B-scans, the PD + reference-adaptive contact controller,
//! the scanning loop of Algorithm 1, force regression, and a closed-loop simulator of
//! moving soft tissue in which B-scans are synthesised by oct-core and segmented by any
//! `oct_acenet::SurfaceEncoder`.
//!
//! - [`tactile`]: distance vector, `d_m`, contact arc and ratio, quality, visibility;
//!   [`tactile::TactileFilter`].
//! - [`controller`]: [`ContactController`], [`FixedBending`], [`AdaptiveContact`] (the tracking
//!   law by default, the thesis' eq. 4.6 - 4.9 as an option), safety limits.
//! - [`robot`]: what the loop exchanges with the robot: [`RobotState`], [`Command`],
//!   [`ControlMode`], [`robot::Drive`].
//! - [`estimate`]: the Kalman filter on the tissue's motion and the contact stiffness.
//! - [`scan`]: [`scan::ScanLoop`], the state machine of Algorithm 1.
//! - [`regression`]: force -> contact ratio fits (log, cubic, 8-neuron network).
//! - [`sim`]: the simulator and the metrics of sec. 4.6.
//! - [`spec`]: controllers by name ([`spec::ControllerSpec`], `tracking`, `thesis`, `fixed:39`, ...)
//!   with parameter overrides by field name.
//! - [`experiments`]: Table 4.2, Table 4.3 and the speed sweep of fig. 4.15 in simulation.
//! - [`grid`]: the grid of conditions a controller is judged on (`scan-experiments --grid`).
#![deny(missing_docs)]

pub mod conformance;
pub mod controller;
pub mod error;
pub mod estimate;
pub mod experiments;
pub mod grid;
pub mod regression;
pub mod robot;
pub mod scan;
pub mod sim;
pub mod spec;
pub mod tactile;

pub use controller::{
    AdaptiveContact, AdaptiveLaw, AdaptiveParams, Command, ContactController, ControlMode, ErrorForm, FixedBending,
    OutOfView, RobotState, SafetyLimits, TrackingParams,
};
pub use error::{Error, Result};
pub use estimate::{EstimatorParams, TissueEstimate, TissueEstimator};
pub use tactile::{TactileEstimate, TactileFilter, TactileParams, TactileState};
