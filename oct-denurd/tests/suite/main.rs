//! Every integration test of `oct-denurd` in one binary: one link of the crate and its
//! dependencies (Burn among them) instead of one per file, which is most of a clean
//! build's time. Each module is one former test file; run one with
//! `cargo test -p oct-denurd --test suite MODULE::`.

#[cfg(feature = "nn")]
mod cnn;
mod conformance;
mod correlation;
mod eval;
mod reference;
mod robust;
mod stabilizer;
