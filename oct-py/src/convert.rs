//! NumPy arrays in: float32, uint8 and uint16 accepted, float64 converted with a warning,
//! anything else refused with a `ValueError` that names the array, its dtype or its shape.

use ndarray::{Array2, Array3, ArrayD, Ix2, Ix3};
use numpy::{PyArrayDescrMethods, PyReadonlyArrayDyn, PyUntypedArray, PyUntypedArrayMethods, dtype};
use pyo3::exceptions::{PyUserWarning, PyValueError};
use pyo3::prelude::*;

/// The element type an array came in as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InType {
    /// float32 (or float64, converted).
    Float,
    /// uint8.
    U8,
    /// uint16.
    U16,
}

impl InType {
    /// The factor that brings the type's full scale to 1 (integers: 255 or 65535 -> 1).
    pub fn unit_scale(self) -> f32 {
        match self {
            InType::Float => 1.0,
            InType::U8 => 1.0 / 255.0,
            InType::U16 => 1.0 / 65535.0,
        }
    }
}

/// A shape as NumPy writes it: `(2, 96, 64)`, `(96,)`.
pub fn shape_str(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    if parts.len() == 1 { format!("({},)", parts[0]) } else { format!("({})", parts.join(", ")) }
}

/// Any accepted array as an owned f32 array (values kept: 255u8 -> 255.0), and its type.
pub fn array_f32(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(ArrayD<f32>, InType)> {
    let py = obj.py();
    let arr = obj.cast::<PyUntypedArray>().map_err(|_| {
        let ty = obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into());
        PyValueError::new_err(format!("{what}: expected a NumPy array, got {ty}"))
    })?;
    let dt = arr.dtype();
    if dt.is_equiv_to(&dtype::<f32>(py)) {
        let a: PyReadonlyArrayDyn<'_, f32> = obj.extract()?;
        return Ok((a.as_array().to_owned(), InType::Float));
    }
    if dt.is_equiv_to(&dtype::<u8>(py)) {
        let a: PyReadonlyArrayDyn<'_, u8> = obj.extract()?;
        return Ok((a.as_array().mapv(f32::from), InType::U8));
    }
    if dt.is_equiv_to(&dtype::<u16>(py)) {
        let a: PyReadonlyArrayDyn<'_, u16> = obj.extract()?;
        return Ok((a.as_array().mapv(f32::from), InType::U16));
    }
    if dt.is_equiv_to(&dtype::<f64>(py)) {
        let msg = std::ffi::CString::new(format!(
            "{what}: float64 array converted to float32 (pass float32 to avoid the copy)"
        ))
        .unwrap_or_default();
        PyErr::warn(py, &py.get_type::<PyUserWarning>(), &msg, 2)?;
        let a: PyReadonlyArrayDyn<'_, f64> = obj.extract()?;
        return Ok((a.as_array().mapv(|v| v as f32), InType::Float));
    }
    let name = dt.str().map(|s| s.to_string()).unwrap_or_else(|_| "?".into());
    Err(PyValueError::new_err(format!(
        "{what}: dtype {name} is not supported; pass float32, uint8 or uint16 (float64 is converted with a warning)"
    )))
}

/// A frame `(n_alines, depth)`.
pub fn frame(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Array2<f32>, InType)> {
    let (a, t) = array_f32(obj, what)?;
    let shape = a.shape().to_vec();
    let a = a.into_dimensionality::<Ix2>().map_err(|_| {
        PyValueError::new_err(format!(
            "{what}: expected a 2-D frame (n_alines, depth), got shape {}",
            shape_str(&shape)
        ))
    })?;
    Ok((a, t))
}

/// A stream `(n_frames, n_alines, depth)`; a single 2-D frame is taken as a stream of one
/// when `allow_single` is set.
pub fn stream(obj: &Bound<'_, PyAny>, what: &str, allow_single: bool) -> PyResult<(Array3<f32>, InType)> {
    let (a, t) = array_f32(obj, what)?;
    let shape = a.shape().to_vec();
    let a = if allow_single && a.ndim() == 2 { a.insert_axis(ndarray::Axis(0)) } else { a };
    let a = a.into_dimensionality::<Ix3>().map_err(|_| {
        let expect = if allow_single {
            "a 3-D stream (n_frames, n_alines, depth) or one 2-D frame (n_alines, depth)"
        } else {
            "a 3-D stream (n_frames, n_alines, depth)"
        };
        PyValueError::new_err(format!("{what}: expected {expect}, got shape {}", shape_str(&shape)))
    })?;
    if a.is_empty() {
        return Err(PyValueError::new_err(format!("{what}: empty array of shape {}", shape_str(&shape))));
    }
    Ok((a, t))
}

/// A 1-D float vector of length `len` (when given).
pub fn vector(obj: &Bound<'_, PyAny>, what: &str, len: Option<usize>) -> PyResult<Vec<f64>> {
    let v: Vec<f64> = match obj.cast::<PyUntypedArray>() {
        Ok(_) => {
            let a = array_f64(obj, what)?;
            if a.ndim() != 1 {
                return Err(PyValueError::new_err(format!(
                    "{what}: expected a 1-D vector, got shape {}",
                    shape_str(a.shape())
                )));
            }
            a.iter().copied().collect()
        }
        Err(_) => obj.extract::<Vec<f64>>().map_err(|_| {
            PyValueError::new_err(format!("{what}: expected a sequence of numbers or a 1-D NumPy array"))
        })?,
    };
    if let Some(n) = len
        && v.len() != n
    {
        return Err(PyValueError::new_err(format!("{what}: expected {n} values, got {}", v.len())));
    }
    Ok(v)
}

/// A numeric array as f64 (for joint vectors, where f64 is the natural type: no warning).
fn array_f64(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<ArrayD<f64>> {
    let py = obj.py();
    let arr = obj.cast::<PyUntypedArray>()?;
    if arr.dtype().is_equiv_to(&dtype::<f64>(py)) {
        let a: PyReadonlyArrayDyn<'_, f64> = obj.extract()?;
        return Ok(a.as_array().to_owned());
    }
    if arr.dtype().is_equiv_to(&dtype::<f32>(py)) {
        let a: PyReadonlyArrayDyn<'_, f32> = obj.extract()?;
        return Ok(a.as_array().mapv(f64::from));
    }
    let name = arr.dtype().str().map(|s| s.to_string()).unwrap_or_else(|_| "?".into());
    Err(PyValueError::new_err(format!("{what}: dtype {name} is not supported; pass float64 or float32")))
}
