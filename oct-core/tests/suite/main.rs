//! Every integration test of `oct-core` in one binary: one link of the crate and its
//! dependencies (Burn among them) instead of one per file, which is most of a clean
//! build's time. Each module is one former test file; run one with
//! `cargo test -p oct-core --test suite MODULE::`.

mod dicom;
mod frame_view;
mod frames;
mod geometry;
mod hostile;
mod io;
mod metrics_frames;
mod streams;
mod surfaces;
mod synth;
mod warp;
