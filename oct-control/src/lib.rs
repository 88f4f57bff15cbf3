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
//! - [`controller`]: [`ContactController`], [`FixedBending`], [`AdaptiveContact`], safety limits.
//! - [`scan`]: [`scan::ScanLoop`], the state machine of Algorithm 1.
//! - [`regression`]: force -> contact ratio fits (log, cubic, 8-neuron network).
//! - [`sim`]: the simulator and the metrics of sec. 4.6.
#![deny(missing_docs)]

pub mod controller;
pub mod error;
pub mod regression;
pub mod scan;
pub mod sim;
pub mod tactile;

pub use controller::{
    AdaptiveContact, AdaptiveParams, Command, ContactController, ControlMode, ErrorForm, FixedBending, OutOfView,
    RobotState, SafetyLimits,
};
pub use error::{Error, Result};
pub use tactile::{TactileEstimate, TactileFilter, TactileParams, TactileState};
