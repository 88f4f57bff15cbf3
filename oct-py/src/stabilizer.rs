//! `endoscopic_oct.Stabilizer`: online NURD correction over NumPy frames.
//!
//! `#[pyclass]` needs `Send + Sync`. `oct_denurd::Stabilizer` is `Send` but not `Sync`: its
//! rotation estimator takes `&mut self` (it keeps buffers and, for the learned branch, a
//! network), and a stabiliser is a sequential state machine anyway (frame `k` needs the
//! state left by frame `k - 1`). So the Python object holds it in a `Mutex`: one push at a
//! time per stabiliser, any number of stabilisers in parallel. The lock is taken with the GIL
//! released, so a thread waiting for it never blocks the interpreter.

use std::path::PathBuf;
use std::sync::Mutex;

use ndarray::{Array1, Array2, Array3, Axis};
use numpy::{IntoPyArray, PyArray1, PyArray2};
use oct_denurd::cnn::{CnnRotationEstimator, CnnWarpEstimator};
use oct_denurd::{
    ConsensusRotation, CorrelationParams, FusionParams, GateMode, GraphSearch, Reference, RotationEstimator,
    SheathRotation, WarpEstimator,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert;
use crate::errors::{OctError, PyResultExt, ToPyErr};

fn gate_name(g: GateMode) -> &'static str {
    match g {
        GateMode::Fused => "fused",
        GateMode::WarpOnly => "warp-only",
        GateMode::RotationOnly => "rotation-only",
    }
}

/// The result of one `Stabilizer.push`.
#[pyclass(module = "endoscopic_oct", frozen)]
pub struct Corrected {
    /// Index of the frame in the stream.
    #[pyo3(get)]
    index: usize,
    /// The corrected frame, float32 `(n_alines, depth)`.
    #[pyo3(get)]
    frame: Py<PyArray2<f32>>,
    /// The final warp of the raw frame, float32 `(n_alines,)`: raw A-line `i` shows true
    /// position `i + warp[i]`.
    #[pyo3(get)]
    warp: Py<PyArray1<f32>>,
    /// The relative warp against the previous raw frame (`None` for the first frame).
    #[pyo3(get)]
    relative: Option<Py<PyArray1<f32>>>,
    /// Quality of the relative warp (mean path correlation); `None` for the first frame.
    #[pyo3(get)]
    quality: Option<f32>,
    /// The group rotation estimate (A-lines).
    #[pyo3(get)]
    rotation: f32,
    /// Normalised peak correlation of the rotation's band, in [-1, 1].
    #[pyo3(get)]
    rotation_confidence: f32,
    /// What the fusion's innovation gate decided: "fused", "warp-only" or "rotation-only".
    #[pyo3(get)]
    gate: &'static str,
    /// Stage timings in ms: correlation, warp_estimate, rotation, fusion_warp, wall.
    #[pyo3(get)]
    timings: Py<PyDict>,
}

#[pymethods]
impl Corrected {
    fn __repr__(&self) -> String {
        format!(
            "Corrected(index={}, rotation={:.2}, quality={}, gate='{}')",
            self.index,
            self.rotation,
            self.quality.map_or("None".into(), |q| format!("{q:.3}")),
            self.gate
        )
    }
}

/// Online NURD correction of a polar stream, frame by frame (causal).
///
/// `estimator`: "gs" (graph search + sheath FFT rotation, classical; the default), "cnn"
/// (both learned branches), "cnn-a" (learned warp + sheath FFT), "cnn-b" (graph search +
/// learned rotation). `weights`: a folder with `warp/` and / or `rotation/` model folders
/// as written by `train-denurd` (default: the shipped weights). `rotation`: the classical
/// rotation, "sheath" or "consensus". `reference`: a fixed reference frame (default: the
/// first pushed frame).
#[pyclass(module = "endoscopic_oct")]
pub struct Stabilizer {
    inner: Mutex<oct_denurd::Stabilizer>,
}

fn learned(estimator: &str) -> PyResult<(bool, bool)> {
    match estimator {
        "gs" => Ok((false, false)),
        "cnn" => Ok((true, true)),
        "cnn-a" => Ok((true, false)),
        "cnn-b" => Ok((false, true)),
        other => Err(PyValueError::new_err(format!("estimator '{other}': expected 'gs', 'cnn', 'cnn-a' or 'cnn-b'"))),
    }
}

impl Stabilizer {
    fn locked(&self) -> PyResult<std::sync::MutexGuard<'_, oct_denurd::Stabilizer>> {
        self.inner.lock().map_err(|_| OctError::new_err("the stabiliser was left inconsistent by an earlier panic"))
    }
}

fn corrected_to_py(py: Python<'_>, c: oct_denurd::Corrected) -> PyResult<Corrected> {
    let t = PyDict::new(py);
    t.set_item("correlation", c.timings.correlation_ms)?;
    t.set_item("warp_estimate", c.timings.warp_estimate_ms)?;
    t.set_item("rotation", c.timings.rotation_ms)?;
    t.set_item("fusion_warp", c.timings.fusion_warp_ms)?;
    t.set_item("wall", c.timings.wall_ms)?;
    Ok(Corrected {
        index: c.index,
        frame: c.frame.into_pyarray(py).unbind(),
        warp: Array1::from(c.warp.into_vec()).into_pyarray(py).unbind(),
        relative: c.relative.map(|r| Array1::from(r.into_vec()).into_pyarray(py).unbind()),
        quality: c.quality,
        rotation: c.rotation.rotation,
        rotation_confidence: c.rotation.confidence,
        gate: gate_name(c.gate),
        timings: t.unbind(),
    })
}

#[pymethods]
impl Stabilizer {
    #[new]
    #[pyo3(signature = (estimator = "gs", weights = None, kp = 0.85, ki = 1e-4, window = 64, patch = 3, rotation = "sheath", reference = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        estimator: &str,
        weights: Option<PathBuf>,
        kp: f32,
        ki: f32,
        window: usize,
        patch: usize,
        rotation: &str,
        reference: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (learned_warp, learned_rotation) = learned(estimator)?;
        let rot: Box<dyn RotationEstimator> = if learned_rotation {
            Box::new(match &weights {
                Some(d) => CnnRotationEstimator::load(d.join("rotation"), &burn_cpu()).py()?,
                None => CnnRotationEstimator::shipped().py()?,
            })
        } else {
            match rotation {
                "sheath" => Box::new(SheathRotation::default()),
                "consensus" => Box::new(ConsensusRotation::default()),
                other => {
                    return Err(PyValueError::new_err(format!("rotation '{other}': expected 'sheath' or 'consensus'")));
                }
            }
        };
        let warp: Box<dyn WarpEstimator> = if learned_warp {
            let e = match &weights {
                Some(d) => CnnWarpEstimator::load(d.join("warp"), &burn_cpu()).py()?,
                None => CnnWarpEstimator::shipped().py()?,
            };
            if e.config().window != window {
                return Err(PyValueError::new_err(format!(
                    "window {window}: the warp network was trained on a window of {}",
                    e.config().window
                )));
            }
            Box::new(e)
        } else {
            Box::new(GraphSearch::default())
        };
        let reference = match reference {
            None => Reference::FirstFrame,
            Some(r) => Reference::Frame(convert::frame(r, "reference")?.0),
        };
        let inner = oct_denurd::Stabilizer::builder()
            .correlation(CorrelationParams { window, patch, normalize_rows: true })
            .warp_estimator(warp)
            .rotation_estimator(rot)
            .fusion(FusionParams { kp, ki, ..FusionParams::default() })
            .reference(reference)
            .build()
            .py()?;
        Ok(Self { inner: Mutex::new(inner) })
    }

    /// Frames pushed so far.
    #[getter]
    fn frames_seen(&self) -> PyResult<usize> {
        Ok(self.locked()?.frames_seen())
    }

    /// Corrects the next frame `(n_alines, depth)` (float32, uint8 or uint16; values kept).
    /// The GIL is released while the frame is corrected.
    fn push(&self, py: Python<'_>, frame: &Bound<'_, PyAny>) -> PyResult<Corrected> {
        let (frame, _) = convert::frame(frame, "frame")?;
        let out = py.detach(|| -> PyResult<oct_denurd::Corrected> {
            let mut s = self.locked()?;
            s.push(frame.view()).py()
        })?;
        corrected_to_py(py, out)
    }

    /// Corrects a whole stream `(n_frames, n_alines, depth)` frame by frame, continuing from
    /// the frames pushed before. Returns a dict: `frames` (float32, the input's shape),
    /// `warps` `(n_frames, n_alines)`, `rotation` and `quality` `(n_frames,)` (quality NaN for
    /// the stabiliser's first frame) and `gate` (a list of str).
    fn correct_stream<'py>(&self, py: Python<'py>, stream: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyDict>> {
        let (raw, _) = convert::stream(stream, "stream", false)?;
        let (n, a, d) = raw.dim();
        let result = py.detach(|| -> PyResult<_> {
            let mut s = self.locked()?;
            let mut frames = Array3::<f32>::zeros((n, a, d));
            let mut warps = Array2::<f32>::zeros((n, a));
            let mut rotation = Array1::<f32>::zeros(n);
            let mut quality = Array1::<f32>::from_elem(n, f32::NAN);
            let mut gates = Vec::with_capacity(n);
            for (k, f) in raw.axis_iter(Axis(0)).enumerate() {
                let c = s.push(f).map_err(|e| e.to_py_in(&format!("frame {k}")))?;
                frames.index_axis_mut(Axis(0), k).assign(&c.frame);
                warps.row_mut(k).assign(&ndarray::ArrayView1::from(c.warp.as_slice()));
                rotation[k] = c.rotation.rotation;
                if let Some(q) = c.quality {
                    quality[k] = q;
                }
                gates.push(gate_name(c.gate));
            }
            Ok((frames, warps, rotation, quality, gates))
        })?;
        let (frames, warps, rotation, quality, gates) = result;
        let out = PyDict::new(py);
        out.set_item("frames", frames.into_pyarray(py))?;
        out.set_item("warps", warps.into_pyarray(py))?;
        out.set_item("rotation", rotation.into_pyarray(py))?;
        out.set_item("quality", quality.into_pyarray(py))?;
        out.set_item("gate", gates)?;
        Ok(out)
    }

    fn __repr__(&self) -> PyResult<String> {
        Ok(format!("Stabilizer(frames_seen={})", self.locked()?.frames_seen()))
    }
}

/// The CPU device the learned estimators run on from Python.
fn burn_cpu() -> burn::prelude::Device {
    burn::prelude::Device::flex()
}
