//! Every integration test of `endoscopic-oct` in one binary: one link of the crate and its
//! dependencies (Burn among them) instead of one per file, which is most of a clean
//! build's time. Each module is one former test file; run one with
//! `cargo test -p endoscopic-oct --test suite MODULE::`.

mod architecture_doc;
mod fuzz_corpus;
mod hostile_cli;
mod options;
mod python_fixtures;
