//! # oct-denurd
//!
//! Online correction of non-uniform rotational distortion (NURD) in rotational OCT
//! (thesis ch. 2), classical and learned estimators behind the same traits:
//!
//! - [`traits`]: the three pluggable stages ([`Correlator`], [`WarpEstimator`],
//!   [`RotationEstimator`]), the values they exchange, and the receiver rule; their
//!   suites are in [`conformance`];
//! - [`correlation`]: correlation matrices between consecutive frames (eq. 2.3), a reference
//!   implementation and a fast kernel;
//! - [`graph_search`]: relative warp `P̄_k` from a correlation matrix by dynamic programming;
//! - [`rotation`]: group rotation `r̄_k` from the sheath by FFT cross-correlation;
//! - [`consensus`]: group rotation from a consensus of depth bands, with a confidence that
//!   drops when the bands disagree;
//! - [`fusion`]: dead reckoning `Φ` and the PI complementary filter (eq. 2.10 - 2.11);
//! - [`reference`](mod@reference): reference sheath stacks for internal pullbacks, calibrated against a
//!   ruler (sec. 2.5), looked up by lens position;
//! - [`stabilizer`]: the causal, frame-by-frame [`Stabilizer`];
//! - `cnn` (feature `nn`, on by default): the learned branches A (warp vector) and B
//!   (group rotation) in Burn, with shipped weights and online training. With
//!   `default-features = false` the crate is the classical stabiliser and has no Burn in
//!   its build.
//!
//! Sign convention (`docs/architecture.md`): a warp `P` means `raw[i] = true[(i + P[i]) mod n]`.
#![deny(missing_docs)]

#[cfg(feature = "nn")]
pub mod cnn;
pub mod conformance;
pub mod consensus;
pub mod correlation;
mod error;
pub mod eval;
pub mod fusion;
pub mod graph_search;
pub mod reference;
pub mod rotation;
mod simd;
mod spectral;
pub mod stabilizer;
pub mod traits;

pub use consensus::{BandReport, ConsensusParams, ConsensusRotation};
pub use correlation::{CorrelationMatrix, CorrelationParams, FastCorrelator, PreparedFrame, ReferenceCorrelator};
pub use error::{Error, Result};
pub use fusion::{FusionMode, FusionParams, GateMode, GateParams, Observation, PiFusion};
pub use graph_search::{GraphSearch, GraphSearchParams};
pub use reference::{Lookup, ReferenceStack, RulerModel};
pub use rotation::{SheathParams, SheathRotation};
pub use stabilizer::{Corrected, Pullback, Reference, Stabilizer, StabilizerBuilder, StackReference, StepTimings};
pub use traits::{
    Correlator, Prepared, RotationEstimate, RotationEstimator, RotationInput, WarpEstimate, WarpEstimator,
};
