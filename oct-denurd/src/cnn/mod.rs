//! The learned branches of the two-branch De-NURD framework (sec. 2.4.1 - 2.4.2, 2.6).
//!
//! - [`CnnWarpEstimator`] (branch A, a [`crate::WarpEstimator`]): correlation matrix ->
//!   relative warp, by [`nets::WarpNet`];
//! - [`CnnRotationEstimator`] (branch B, a [`crate::RotationEstimator`]): sheath crops of
//!   the newest, previous corrected and reference frames -> group rotation, by
//!   [`nets::RotationNet`];
//! - [`train`]: online generation of training pairs and arrays, the losses (eq. 2.6 - 2.9)
//!   and the staged schedule (Table 2.1), used by the `train-denurd` example.
//!
//! Shipped weights are embedded in the crate ([`CnnWarpEstimator::shipped`],
//! [`CnnRotationEstimator::shipped`]); `models/*/manifest.json` says how they were trained.
mod blocks;
mod estimators;
pub mod fit;
mod input;
pub mod nets;
pub mod train;

pub use estimators::{CONFIG_FILE, CnnRotationEstimator, CnnWarpEstimator, ModelConfig, WEIGHTS_FILE, save_model};
