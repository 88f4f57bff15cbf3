//! Every integration test of `oct-cli` in one binary: one link of the crate and its
//! dependencies (Burn among them) instead of one per file, which is most of a clean
//! build's time. Each module is one former test file; run one with
//! `cargo test -p oct-cli --test suite MODULE::`.

mod cli;
mod hostile;
mod options;
mod streaming;
