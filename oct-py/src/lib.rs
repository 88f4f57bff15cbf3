//! # oct-py
//!
//! The Python package `endoscopic_oct`: the endoscopic-oct crates over NumPy arrays.
//!
//! - `Stabilizer`: online NURD correction (`push`, `correct_stream`), classical or learned
//!   estimators, shipped or user weights; the work runs with the GIL released.
//! - `segment` / `Segmenter`: the surface encoders (ACE-Net OCT / IVUS, the classical path
//!   search), surfaces as `[n, n_obj, 3, n_alines]` (upper, lower, presence).
//! - `simulate_catheter`, `nurd_video`: the catheter simulator and the NURD generator, with
//!   their truth.
//! - `read_stream`, `frames` (frame by frame), `read_dicom`, `write_npy`, `scan_convert`: the readers and the scan
//!   converter.
//! - `ContinuumModel`, `ContactController`: forward kinematics / Jacobian and one contact
//!   controller step.
//!
//! Build it with maturin (`pip install ./oct-py`); `docs/python.md` walks through it. The
//! Rust side is a thin layer: every function calls the public API of the crates, and the
//! errors keep their messages (`ValueError` for bad input, `OSError` for files,
//! `FileExistsError` for a refused overwrite, `endoscopic_oct.OctError` for the rest).
#![deny(missing_docs)]

mod convert;
mod errors;
mod io;
mod pipeline;
mod robot;
mod segment;
mod sim;
mod stabilizer;

use pyo3::prelude::*;

/// The native module `endoscopic_oct`.
#[pymodule]
fn endoscopic_oct(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("OctError", m.py().get_type::<errors::OctError>())?;
    m.add_class::<stabilizer::Stabilizer>()?;
    m.add_class::<stabilizer::Corrected>()?;
    m.add_class::<segment::Segmenter>()?;
    m.add_function(wrap_pyfunction!(segment::segment, m)?)?;
    m.add_function(wrap_pyfunction!(sim::simulate_catheter, m)?)?;
    m.add_function(wrap_pyfunction!(sim::nurd_video, m)?)?;
    m.add_function(wrap_pyfunction!(io::read_stream, m)?)?;
    m.add_function(wrap_pyfunction!(io::frames, m)?)?;
    m.add_class::<io::Frames>()?;
    m.add_function(wrap_pyfunction!(io::read_dicom, m)?)?;
    m.add_function(wrap_pyfunction!(io::write_npy, m)?)?;
    m.add_function(wrap_pyfunction!(io::scan_convert, m)?)?;
    m.add_class::<robot::ContinuumModel>()?;
    m.add_class::<robot::ContactController>()?;
    m.add_class::<pipeline::Pipeline>()?;
    Ok(())
}
