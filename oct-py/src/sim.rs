//! `endoscopic_oct.simulate_catheter` and `endoscopic_oct.nurd_video`: synthetic streams
//! with their truth.

use ndarray::{Array1, Array2, Array3, Axis};
use numpy::IntoPyArray;
use oct_core::synth::catheter::{CatheterParams, CatheterSim, NurdLevel, OBJECTS, Style};
use oct_core::synth::nurd::NurdGenerator;
use oct_core::synth::{NurdParams, OctScene, VideoMode};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::{PyResultExt, ToPyErr};
use crate::segment::surfaces_array;

/// Largest simulated output (float32 elements of the image stack): 1 GiB.
const MAX_ELEMENTS: usize = 1 << 28;

fn check_size(frames: usize, n_alines: usize, depth: usize) -> PyResult<()> {
    let total = frames.checked_mul(n_alines).and_then(|v| v.checked_mul(depth));
    match total {
        Some(0) => Err(PyValueError::new_err(format!(
            "frames {frames}, n_alines {n_alines}, depth {depth}: every size must be at least 1"
        ))),
        Some(t) if t <= MAX_ELEMENTS => Ok(()),
        _ => Err(PyValueError::new_err(format!(
            "frames {frames} x n_alines {n_alines} x depth {depth}: more than {MAX_ELEMENTS} pixels (1 GiB of float32); simulate in chunks"
        ))),
    }
}

/// Simulates a rotational OCT catheter in a lumen: frames and their truth.
///
/// `style`: "random" (every appearance parameter drawn from wide distributions), "phantom",
/// "clean" or "clinical"; `nurd`: "none", "mild", "strong", "periodic" or "stick-slip".
/// `internal_pullback`: `(speed_m_s, texture_length_m)` for a lens moving inside a fixed
/// sheath. Returns a dict: `image` float32 `(frames, n_alines, depth)` in [0, 1],
/// `warp_absolute` and `warp_relative` `(frames, n_alines)` (raw A-line `i` shows position
/// `i + P[i]`; relative: against frame 0), `rotation` `(frames,)` (A-lines), `surfaces`
/// `(frames, 5, 3, n_alines)` with `objects`, `contact` bool `(frames, n_alines)`,
/// `pullback_m` and `time_s` `(frames,)`, `pixel_size_m`, `frame_period_s`.
#[pyfunction]
#[pyo3(signature = (frames = 8, n_alines = 512, depth = 512, style = "random", nurd = "mild", seed = 0, internal_pullback = None))]
#[allow(clippy::too_many_arguments)]
pub fn simulate_catheter<'py>(
    py: Python<'py>,
    frames: usize,
    n_alines: usize,
    depth: usize,
    style: &str,
    nurd: &str,
    seed: u64,
    internal_pullback: Option<(f64, f64)>,
) -> PyResult<Bound<'py, PyDict>> {
    check_size(frames, n_alines, depth)?;
    let style: Style = style.parse().py()?;
    let nurd: NurdLevel = nurd.parse().py()?;
    let out = py.detach(|| -> PyResult<_> {
        let mut params = CatheterParams::from_style(style, nurd, seed).py()?;
        if let Some((speed, length)) = internal_pullback {
            params = params.internal_pullback(speed, length);
            params.check().py()?;
        }
        let mut sim = CatheterSim::new(params, n_alines, depth, seed).py()?;
        let mut image = Array3::<f32>::zeros((frames, n_alines, depth));
        let mut wa = Array2::<f32>::zeros((frames, n_alines));
        let mut wr = Array2::<f32>::zeros((frames, n_alines));
        let mut rotation = Array1::<f32>::zeros(frames);
        let mut contact = Array2::<bool>::from_elem((frames, n_alines), false);
        let mut pullback = Array1::<f64>::zeros(frames);
        let mut time = Array1::<f64>::zeros(frames);
        let mut sets = Vec::with_capacity(frames);
        for k in 0..frames {
            let f = sim.next_frame().map_err(|e| e.to_py_in(&format!("frame {k}")))?;
            image.index_axis_mut(Axis(0), k).assign(&f.image);
            wa.row_mut(k).assign(&ndarray::ArrayView1::from(f.warp_absolute.as_slice()));
            wr.row_mut(k).assign(&ndarray::ArrayView1::from(f.warp_relative.as_slice()));
            rotation[k] = f.rotation_px();
            contact.row_mut(k).assign(&ndarray::ArrayView1::from(&f.contact[..]));
            pullback[k] = f.pullback_m;
            time[k] = f.time_s;
            sets.push(f.surfaces);
        }
        let meta = (sim.pixel_size_m(), sim.frame_period_s());
        Ok((image, wa, wr, rotation, contact, pullback, time, surfaces_array(&sets)?, meta))
    })?;
    let (image, wa, wr, rotation, contact, pullback, time, surfaces, (pixel, period)) = out;
    let d = PyDict::new(py);
    d.set_item("image", image.into_pyarray(py))?;
    d.set_item("warp_absolute", wa.into_pyarray(py))?;
    d.set_item("warp_relative", wr.into_pyarray(py))?;
    d.set_item("rotation", rotation.into_pyarray(py))?;
    d.set_item("surfaces", surfaces.into_pyarray(py))?;
    d.set_item("objects", OBJECTS.to_vec())?;
    d.set_item("contact", contact.into_pyarray(py))?;
    d.set_item("pullback_m", pullback.into_pyarray(py))?;
    d.set_item("time_s", time.into_pyarray(py))?;
    d.set_item("pixel_size_m", pixel)?;
    d.set_item("frame_period_s", period)?;
    Ok(d)
}

/// The NURD generator of sec. 2.6.2: a layered OCT scene warped by random NURD, frame by
/// frame.
///
/// `mode`: "noise" (one image, fresh noise per frame), "speckle" (evolving speckle) or
/// "pullback" (the scene moves past the lens). Returns a dict: `raw` float32
/// `(frames, n_alines, depth)` (the warped, noisy frames), `clean` (the same frames
/// unwarped and noise-free), `warp` `(frames, n_alines)` (raw A-line `i` shows position
/// `i + warp[i]`), `rotation` `(frames,)`, `surfaces` `(frames, n_obj, 3, n_alines)` with
/// `objects`.
#[pyfunction]
#[pyo3(signature = (frames = 16, n_alines = 512, depth = 256, mode = "speckle", seed = 0, max_shift = 20.0, max_rotation_step = 2.0))]
#[allow(clippy::too_many_arguments)]
pub fn nurd_video<'py>(
    py: Python<'py>,
    frames: usize,
    n_alines: usize,
    depth: usize,
    mode: &str,
    seed: u64,
    max_shift: f32,
    max_rotation_step: f32,
) -> PyResult<Bound<'py, PyDict>> {
    check_size(frames, n_alines, depth)?;
    let mode = VideoMode::parse(mode).py()?;
    let params = NurdParams { max_shift, max_rotation_step, ..NurdParams::default() };
    let out = py.detach(|| -> PyResult<_> {
        let scene = OctScene::builder(n_alines, depth).seed(seed).build().py()?;
        let generator = NurdGenerator::new(&scene, mode, frames, params, seed).py()?;
        let mut raw = Array3::<f32>::zeros((frames, n_alines, depth));
        let mut clean = Array3::<f32>::zeros((frames, n_alines, depth));
        let mut warp = Array2::<f32>::zeros((frames, n_alines));
        let mut rotation = Array1::<f32>::zeros(frames);
        let mut sets = Vec::with_capacity(frames);
        for (k, f) in generator.enumerate() {
            let f = f.map_err(|e| e.to_py_in(&format!("frame {k}")))?;
            raw.index_axis_mut(Axis(0), k).assign(&f.raw);
            clean.index_axis_mut(Axis(0), k).assign(&f.clean);
            warp.row_mut(k).assign(&ndarray::ArrayView1::from(f.warp.as_slice()));
            rotation[k] = f.rotation;
            sets.push(f.surfaces);
        }
        Ok((raw, clean, warp, rotation, sets))
    })?;
    let (raw, clean, warp, rotation, sets) = out;
    let names: Vec<String> =
        sets.first().map(|s| s.surfaces().iter().map(|x| x.name().to_string()).collect()).unwrap_or_default();
    let d = PyDict::new(py);
    d.set_item("raw", raw.into_pyarray(py))?;
    d.set_item("clean", clean.into_pyarray(py))?;
    d.set_item("warp", warp.into_pyarray(py))?;
    d.set_item("rotation", rotation.into_pyarray(py))?;
    d.set_item("surfaces", surfaces_array(&sets)?.into_pyarray(py))?;
    d.set_item("objects", names)?;
    Ok(d)
}
