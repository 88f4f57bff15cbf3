//! `endoscopic_oct.read_stream`, `read_dicom`, `write_npy`, `scan_convert`: the readers, the
//! NPY writer and the scan converter.

use std::path::PathBuf;

use ndarray::{ArrayD, Axis};
use numpy::{IntoPyArray, PyArrayDescrMethods, PyReadonlyArrayDyn, PyUntypedArray, PyUntypedArrayMethods, dtype};
use oct_core::io::dicom::{self, DicomParams};
use oct_core::io::{self, WriteMode, npy};
use oct_core::{NonFinitePolicy, ScanConverter, ScanGeometry};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert;
use crate::errors::PyResultExt;

/// Reads a polar stream: NPY (uint8, uint16 or float32, `(n, n_alines, depth)` or one frame
/// `(n_alines, depth)`), TIFF stacks, and IVOCT / IVUS DICOM (resampled to polar around the
/// catheter, see `read_dicom`). Returns float32 `(n_frames, n_alines, depth)` with the
/// stored values (255u8 -> 255.0; DICOM: see `read_dicom`'s `full_scale`). Non-finite
/// pixels are refused with a `ValueError` naming the first.
#[pyfunction]
pub fn read_stream<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let s = py.detach(|| io::read_stream(&path, NonFinitePolicy::Reject)).py()?;
    Ok(s.into_inner().into_pyarray(py).into_any())
}

/// A stream read one frame at a time: `for frame in endoscopic_oct.frames(path)` gives
/// float32 `(n_alines, depth)` frames with the values `read_stream` gives, holding one frame
/// in memory however long the file (NPY, TIFF, DICOM). `len()` is the frame count,
/// `frame_size` `(n_alines, depth)`, `position` the index of the next frame.
#[pyclass(module = "endoscopic_oct")]
pub struct Frames {
    reader: std::sync::Mutex<Box<dyn io::FrameReader>>,
    frames: usize,
    size: (usize, usize),
}

#[pymethods]
impl Frames {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let next = py.detach(|| {
            let mut r = self.reader.lock().unwrap_or_else(|p| p.into_inner());
            r.next_frame()
        });
        Ok(next.py()?.map(|f| f.into_inner().into_pyarray(py).into_any()))
    }

    fn __len__(&self) -> usize {
        self.frames
    }

    /// `(n_alines, depth)` of every frame.
    #[getter]
    fn frame_size(&self) -> (usize, usize) {
        self.size
    }

    /// Index of the frame the iterator gives next.
    #[getter]
    fn position(&self) -> usize {
        self.reader.lock().unwrap_or_else(|p| p.into_inner()).position()
    }
}

/// Opens a stream for reading frame by frame (see `Frames`).
#[pyfunction]
pub fn frames(py: Python<'_>, path: PathBuf) -> PyResult<Frames> {
    let reader = py.detach(|| io::open_frames(&path, &io::StreamParams::default())).py()?;
    let (frames, size) = (reader.info().frames, reader.info().frame_size);
    Ok(Frames { reader: std::sync::Mutex::new(reader), frames, size })
}

/// Reads a DICOM file (IVOCT For Processing / For Presentation, IVUS, ultrasound
/// multi-frame) as a polar stream.
///
/// IVOCT For Processing frames lose their padded A-lines, have the seam A-line rolled to row
/// 0 and the Z offset applied; Cartesian frames are resampled to 512 A-lines around the
/// catheter centre, which is `centre` (`(column, row)` in pixels) when given, else found.
/// Returns `(stream, meta)`: stream float32 `(n_frames, n_alines, depth)`; meta a dict with
/// `kind` ("ivoct-for-processing", "ivoct-for-presentation", "ultrasound", "other"), `sop_class_uid`, `transfer_syntax`, `photometric`, `full_scale` (divide by it for
/// [0, 1]), `aline_rate_hz`, `aline_spacing_mm`, `pixel_spacing_mm`, `frame_times_ms`,
/// `pullback_rate_mm_s`, and `centre`, `centre_confident` for resampled files.
#[pyfunction]
#[pyo3(signature = (path, centre = None))]
pub fn read_dicom<'py>(
    py: Python<'py>,
    path: PathBuf,
    centre: Option<(f64, f64)>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
    let opts = DicomParams { centre: centre.map(|(c, r)| [c, r]), ..DicomParams::default() };
    let (stream, meta, found) = py.detach(|| dicom::read_stream(&path, NonFinitePolicy::Reject, &opts)).py()?;
    let d = PyDict::new(py);
    d.set_item("kind", kind_name(meta.kind))?;
    d.set_item("sop_class_uid", &meta.sop_class_uid)?;
    d.set_item("modality", &meta.modality)?;
    d.set_item("transfer_syntax", &meta.transfer_syntax)?;
    d.set_item("photometric", &meta.photometric)?;
    d.set_item("full_scale", meta.full_scale())?;
    d.set_item("log_compressed", meta.log_compressed)?;
    d.set_item("aline_rate_hz", meta.aline_rate_hz)?;
    d.set_item("aline_spacing_mm", meta.aline_spacing_mm)?;
    d.set_item("pixel_spacing_mm", meta.pixel_spacing_mm.map(|p| (p[0], p[1])))?;
    d.set_item("first_aline_deg", meta.first_aline_deg)?;
    d.set_item("frame_times_ms", &meta.frame_times_ms)?;
    d.set_item("pullback_rate_mm_s", meta.pullback_rate_mm_s)?;
    d.set_item("seam_line_index", &meta.seam_line_index)?;
    d.set_item("padded_alines", meta.padded_alines)?;
    d.set_item("centre", found.as_ref().map(|c| (c.centre[0], c.centre[1])))?;
    d.set_item("centre_confident", found.as_ref().map(|c| c.is_confident()))?;
    Ok((stream.into_inner().into_pyarray(py).into_any(), d))
}

fn kind_name(k: dicom::DicomKind) -> &'static str {
    match k {
        dicom::DicomKind::IvoctForProcessing => "ivoct-for-processing",
        dicom::DicomKind::IvoctForPresentation => "ivoct-for-presentation",
        dicom::DicomKind::Ultrasound => "ultrasound",
        _ => "other",
    }
}

/// Writes an array (float32, uint8 or uint16, any shape) as NPY. An existing file is kept
/// (`FileExistsError`) unless `overwrite=True`, which replaces it atomically.
#[pyfunction]
#[pyo3(signature = (path, array, overwrite = false))]
pub fn write_npy(py: Python<'_>, path: PathBuf, array: &Bound<'_, PyAny>, overwrite: bool) -> PyResult<()> {
    let mode = if overwrite { WriteMode::Overwrite } else { WriteMode::CreateNew };
    let arr = array.cast::<PyUntypedArray>().map_err(|_| PyValueError::new_err("array: expected a NumPy array"))?;
    let dt = arr.dtype();
    if dt.is_equiv_to(&dtype::<u8>(py)) {
        let a: PyReadonlyArrayDyn<'_, u8> = array.extract()?;
        let a: ArrayD<u8> = a.as_array().to_owned();
        return py.detach(|| npy::write(&path, a.view(), mode)).py();
    }
    if dt.is_equiv_to(&dtype::<u16>(py)) {
        let a: PyReadonlyArrayDyn<'_, u16> = array.extract()?;
        let a: ArrayD<u16> = a.as_array().to_owned();
        return py.detach(|| npy::write(&path, a.view(), mode)).py();
    }
    let (a, _) = convert::array_f32(array, "array")?;
    py.detach(|| npy::write(&path, a.view(), mode)).py()
}

/// Scan-converts polar frames `(n_alines, depth)` or `(n, n_alines, depth)` to Cartesian
/// `size x size` images around the image centre: A-line `i` at angle `2 pi i / n_alines`
/// from the +column axis (3 o'clock), turning towards +row (clockwise on screen).
/// `depth_range`: the samples shown, `(start, end)` (default: all); `probe_offset`: depth
/// samples added to every radius (the catheter's radius, so the sheath is not drawn at the
/// centre). Pixels outside the disc are 0.
#[pyfunction]
#[pyo3(signature = (frames, size = 1024, depth_range = None, probe_offset = 0.0))]
pub fn scan_convert<'py>(
    py: Python<'py>,
    frames: &Bound<'py, PyAny>,
    size: usize,
    depth_range: Option<(usize, usize)>,
    probe_offset: f64,
) -> PyResult<Bound<'py, PyAny>> {
    let (stream, _) = convert::stream(frames, "frames", true)?;
    let single = frames.cast::<PyUntypedArray>().map(|a| a.ndim() == 2).unwrap_or(false);
    let (_, n_alines, depth) = stream.dim();
    let mut b = ScanGeometry::builder(n_alines, depth).output_size(size).probe_offset(probe_offset);
    if let Some((s, e)) = depth_range {
        b = b.depth_range(s, e);
    }
    let geometry = b.build().py()?;
    let out = py
        .detach(|| -> oct_core::Result<_> {
            let conv = ScanConverter::new(geometry);
            let mut out = ndarray::Array3::<f32>::zeros((stream.dim().0, size, size));
            for (f, o) in stream.outer_iter().zip(out.outer_iter_mut()) {
                conv.convert_into(f, o)?;
            }
            Ok(out)
        })
        .py()?;
    Ok(if single {
        out.index_axis_move(Axis(0), 0).into_pyarray(py).into_any()
    } else {
        out.into_pyarray(py).into_any()
    })
}
