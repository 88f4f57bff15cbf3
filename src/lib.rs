//! # endoscopic-oct
//!
//! One dependency for the whole family of crates for robotic endoscopic OCT:
//!
//! - [`core`] (`oct-core`): polar B-scans and streams, scan conversion, A-line warping,
//!   en-face projection, file I/O, synthetic OCT / IVUS scenes with known NURD, metrics.
//! - [`denurd`] (`oct-denurd`): online NURD correction (correlation, graph search, sheath
//!   rotation, PI fusion, `Stabilizer`).
//! - [`acenet`] (`oct-acenet`): surface segmentation in the A-line coordinate encoding
//!   (`SurfaceEncoder`, the classical path-search baseline).
//! - [`kinematics`] (`oct-robot-kinematics`): continuum models of the endoscope and the
//!   compliant OCT arm, Jacobians, inverse kinematics, contact force.
//! - [`control`] (`oct-control`): tactile perception, contact controllers, the scanning
//!   loop, force regression and the closed-loop tissue simulator.
//! - [`pipeline`] (`oct-pipeline`): the live loop from raw frames to robot commands (frame
//!   sources, the stages on their threads, deadlines and safe commands, the recorder).
//!
//! The examples and benches of the workspace live in this package, so
//! `cargo run --release --example denurd` works from the repository root; the command lines
//! for a lab's own data (`oct-denurd`, `oct-segment`, `oct-synth`, `oct-run`) are the `oct-cli` crate.
#![deny(missing_docs)]

pub use oct_acenet as acenet;
pub use oct_control as control;
pub use oct_core as core;
pub use oct_denurd as denurd;
pub use oct_pipeline as pipeline;
pub use oct_robot_kinematics as kinematics;
