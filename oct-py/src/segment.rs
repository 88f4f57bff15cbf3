//! `endoscopic_oct.segment` and `endoscopic_oct.Segmenter`: the surface encoders.

use std::sync::Mutex;

use ndarray::{Array1, Array4, ArrayView3};
use numpy::IntoPyArray;
use oct_acenet::{ModelSpec, SurfaceEncoder};
use oct_core::{FrameView, SurfaceSet};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::convert;
use crate::errors::{OctError, PyResultExt, ToPyErr};

/// Frames per ACE-Net forward pass.
const BATCH: usize = 8;

/// Corridor (px) of a `guided:M` model.
const GUIDED_CORRIDOR: usize = 16;

/// The encoder a model name selects (`oct_acenet::ModelSpec`), on the CPU.
struct Encoder(Box<dyn SurfaceEncoder>);

impl Encoder {
    fn open(model: &str) -> PyResult<Self> {
        let spec: ModelSpec = model.parse().py()?;
        Ok(Self(spec.open(&burn::prelude::Device::flex(), GUIDED_CORRIDOR).py()?))
    }

    fn objects(&self) -> Vec<String> {
        self.0.objects()
    }

    fn encode_all(&mut self, frames: &[FrameView<'_>]) -> Result<Vec<SurfaceSet>, (usize, oct_acenet::Error)> {
        oct_acenet::encode_all(&mut self.0, frames, BATCH)
    }
}

/// Surface sets -> `[n, n_obj, 3, n_alines]` (upper, lower, presence).
pub fn surfaces_array(sets: &[SurfaceSet]) -> PyResult<Array4<f32>> {
    SurfaceSet::stack(sets).py()
}

/// `[n_obj, 3, n_alines]` and the object names -> a surface set.
pub fn surface_set(surfaces: ArrayView3<'_, f32>, names: &[String]) -> PyResult<SurfaceSet> {
    let (n_obj, rows, _) = surfaces.dim();
    if rows != 3 || n_obj != names.len() {
        return Err(PyValueError::new_err(format!(
            "surfaces: expected shape ({}, 3, n_alines) for {} object names, got {}",
            names.len(),
            names.len(),
            convert::shape_str(surfaces.shape())
        )));
    }
    SurfaceSet::from_array(names, surfaces).py()
}

/// A loaded encoder, for segmenting many batches without reloading the model.
///
/// `model`: "classical" (the default: path search, sheath + tissue; the best on every
/// held-out style), "oct" (ACE-Net, sheath / mucosa / submucosa / muscularis), "ivus"
/// (ACE-Net, catheter / lumen / wall / plaque / calcium), "oct-catheter" (ACE-Net trained
/// on the catheter simulator), "classical-ivus" (path search, the five IVUS objects),
/// "guided:M" (the OCT model M refined by the path search in a 16 px corridor), or a model
/// folder written by `train-acenet` (a network, or a calibrated classical encoder).
#[pyclass(module = "endoscopic_oct")]
pub struct Segmenter {
    model: String,
    objects: Vec<String>,
    encoder: Mutex<Encoder>,
}

impl Segmenter {
    fn run<'py>(&self, py: Python<'py>, frames: &Bound<'py, PyAny>, quality: bool) -> PyResult<Bound<'py, PyAny>> {
        let (stream, ty) = convert::stream(frames, "frames", true)?;
        let scale = ty.unit_scale();
        let stream = if scale == 1.0 { stream } else { stream.mapv(|v| v * scale) };
        let (sets, scores) = py.detach(|| -> PyResult<_> {
            let mut enc =
                self.encoder.lock().map_err(|_| OctError::new_err("the encoder was left inconsistent by a panic"))?;
            let views = stream
                .outer_iter()
                .enumerate()
                .map(|(k, f)| FrameView::new(f).map_err(|e| e.to_py_in(&format!("frame {k}"))))
                .collect::<PyResult<Vec<_>>>()?;
            let sets = enc.encode_all(&views).map_err(|(k, e)| e.to_py_in(&format!("frame {k}")))?;
            let scores = if quality {
                let mut q = Array1::<f32>::from_elem(sets.len(), f32::NAN);
                for (k, (set, f)) in sets.iter().zip(&views).enumerate() {
                    if let Some(st) = oct_acenet::metrics::SheathTissue::from_set(set) {
                        q[k] =
                            oct_acenet::quality::assess(*f, &st).map_err(|e| e.to_py_in(&format!("frame {k}")))?.score;
                    }
                }
                Some(q)
            } else {
                None
            };
            Ok((sets, scores))
        })?;
        let surfaces = surfaces_array(&sets)?.into_pyarray(py);
        let names = self.objects.clone();
        Ok(match scores {
            Some(q) => (surfaces, names, q.into_pyarray(py)).into_pyobject(py)?.into_any(),
            None => (surfaces, names).into_pyobject(py)?.into_any(),
        })
    }
}

#[pymethods]
impl Segmenter {
    #[new]
    // The default is `oct_acenet::ModelSpec::default_oct()` (pyo3 wants a literal here).
    #[pyo3(signature = (model = "classical"))]
    fn new(model: &str) -> PyResult<Self> {
        let encoder = Encoder::open(model)?;
        Ok(Self { model: model.to_string(), objects: encoder.objects(), encoder: Mutex::new(encoder) })
    }

    /// Object names, in the order of the surfaces' second axis.
    #[getter]
    fn objects(&self) -> Vec<String> {
        self.objects.clone()
    }

    /// Segments frames `(n, n_alines, depth)` or one frame `(n_alines, depth)`.
    ///
    /// Float frames are display-scaled intensities (about [0, 1]); uint8 / uint16 frames are
    /// divided by 255 / 65535. Returns `(surfaces, names)`: surfaces float32
    /// `[n, n_obj, 3, n_alines]` (upper boundary, lower boundary in depth pixels, presence
    /// probability). With `quality=True`, a third item: the per-frame quality score in [0, 1]
    /// (NaN where the model has no sheath and tissue surface to check); a low score says do
    /// not act on that frame. The GIL is released while segmenting.
    #[pyo3(signature = (frames, quality = false))]
    fn segment<'py>(&self, py: Python<'py>, frames: &Bound<'py, PyAny>, quality: bool) -> PyResult<Bound<'py, PyAny>> {
        self.run(py, frames, quality)
    }

    fn __repr__(&self) -> String {
        format!("Segmenter(model='{}', objects={:?})", self.model, self.objects)
    }
}

/// Segments frames with `model` (see `Segmenter`); loads the model on every call, so keep a
/// `Segmenter` for repeated use.
#[pyfunction]
#[pyo3(signature = (frames, model = "classical", quality = false))]
pub fn segment<'py>(
    py: Python<'py>,
    frames: &Bound<'py, PyAny>,
    model: &str,
    quality: bool,
) -> PyResult<Bound<'py, PyAny>> {
    Segmenter::new(model)?.run(py, frames, quality)
}
