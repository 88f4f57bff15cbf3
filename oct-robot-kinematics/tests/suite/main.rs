//! Every integration test of `oct-robot-kinematics` in one binary: one link of the crate and its
//! dependencies (Burn among them) instead of one per file, which is most of a clean
//! build's time. Each module is one former test file; run one with
//! `cargo test -p oct-robot-kinematics --test suite MODULE::`.

mod closed_forms;
mod conformance;
mod properties;
