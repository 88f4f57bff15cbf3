//! Every integration test of `oct-acenet` in one binary: one link of the crate and its
//! dependencies (Burn among them) instead of one per file, which is most of a clean
//! build's time. Each module is one former test file; run one with
//! `cargo test -p oct-acenet --test suite MODULE::`.

#[cfg(feature = "nn")]
mod acenet;
mod annotated;
mod classical;
#[cfg(feature = "nn")]
mod conformance;
#[cfg(feature = "nn")]
mod data;
mod encoding;
mod eval;
#[cfg(feature = "nn")]
mod federated;
#[cfg(feature = "nn")]
mod hostile;
mod ivus_classical;
#[cfg(feature = "nn")]
mod model;
#[cfg(feature = "nn")]
mod real_world;
#[cfg(feature = "nn")]
mod shipped;
mod tissue;
