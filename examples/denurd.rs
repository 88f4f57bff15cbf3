//! Corrects NURD in the bundled sample scan, frame by frame, with the default `Stabilizer`
//! (graph search + sheath FFT rotation + PI fusion), and writes into a fresh `denurd-out/`:
//! the corrected stream, the estimated warps, and a report (en-face before / after, the
//! correlation matrix of the middle frame with its path, three consecutive frames as RGB
//! before / after).
//!
//! ```text
//! cargo run --release --example denurd
//! ```
//! For your own scans, with every option (learned estimators, reference stacks, DICOM in
//! and out, timings): the `oct-denurd` command line (`cargo install --path oct-cli`).

mod common;

use ndarray::{Array2, Array3, Axis};
use oct_core::display::{DisplayMap, rgb_consecutive};
use oct_core::enface::{Projection, project};
use oct_core::io::{WriteMode, npy, png};
use oct_core::metrics::{frame_to_frame_change, warp_mse};
use oct_core::{NonFinitePolicy, WarpVector};
use oct_denurd::Stabilizer;

fn main() {
    common::exit_on_error(run());
}

fn run() -> common::AnyResult {
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/data");
    let raw = oct_core::io::read_stream(data.join("sample_oct.npy"), NonFinitePolicy::Reject)?.into_inner();
    let truth = npy::read_f32(data.join("sample_oct_warp.npy"), 2)?.into_dimensionality::<ndarray::Ix2>()?;
    let (n, h, w) = raw.dim();
    let dir = oct_core::io::fresh_dir("denurd-out")?;
    println!("correcting the bundled sample ({n} frames x {h} A-lines x {w} depth) into {}/", dir.display());

    let mut stab = Stabilizer::builder().diagnostics(true).build()?;
    let mut corrected = Array3::<f32>::zeros((n, h, w));
    let mut warps = Array2::<f32>::zeros((n, h));
    let middle = n / 2;
    let mut matrix = None;
    let started = std::time::Instant::now();
    for (k, frame) in raw.outer_iter().enumerate() {
        let out = stab.push(frame)?;
        if k == middle {
            matrix = out.correlation.clone().zip(out.relative.clone());
        }
        corrected.index_axis_mut(Axis(0), k).assign(&out.frame);
        warps.row_mut(k).assign(&ndarray::ArrayView1::from(out.warp.as_slice()));
    }
    let secs = started.elapsed().as_secs_f64();
    println!("corrected {n} frames in {secs:.2} s ({:.1} frames/s)", n as f64 / secs);

    let m = WriteMode::CreateNew;
    npy::write(dir.join("corrected.npy"), corrected.view().into_dyn(), m)?;
    npy::write(dir.join("warp.npy"), warps.view().into_dyn(), m)?;
    let report = dir.join("report");
    std::fs::create_dir(&report)?;
    let map = DisplayMap::default();
    for (name, s) in [("enface_before.png", &raw), ("enface_after.png", &corrected)] {
        png::write_mapped(report.join(name), project(s.view(), w / 4, w, Projection::Mean)?.view(), &map, m)?;
        let rgb = rgb_consecutive(s.view(), middle.clamp(1, n - 2), 768)?;
        png::write_rgb(report.join(name.replace("enface", "rgb")), rgb.view(), m)?;
    }
    if let Some((mat, path)) = &matrix {
        png::write_rgb(report.join(format!("correlation_frame{middle}.png")), mat.picture(path, 4)?.view(), m)?;
    }

    let (mut before, mut after) = (0.0, 0.0);
    for k in 1..n {
        let t = WarpVector::new(truth.row(k).to_vec())?;
        before += warp_mse(&WarpVector::zeros(h)?, &t)?;
        after += warp_mse(&WarpVector::new(warps.row(k).to_vec())?, &t)?;
    }
    let frames = (n - 1) as f64;
    println!(
        "warp MSE against the sample's true warps: uncorrected {:.2} px^2, corrected {:.2} px^2",
        before / frames,
        after / frames
    );
    println!(
        "frame-to-frame change (mean squared): input {:.4e}, corrected {:.4e}",
        frame_to_frame_change(raw.view()),
        frame_to_frame_change(corrected.view())
    );
    println!(
        "wrote corrected.npy, warp.npy and report/ (enface_*, rgb_*, correlation_frame{middle}) in {}",
        dir.display()
    );
    Ok(())
}
