//! Raw binary files: a headerless block of elements whose shape, type, byte order and
//! offset the caller states. The file length must match exactly, so a wrong shape or
//! type is caught instead of silently misread.

use std::io::Write;
use std::path::Path;

use ndarray::ArrayViewD;

use super::{ArrayData, DType, Element, Endian, ReadLimits, WriteMode, decode_elements, encode_elements, write_file};
use crate::{Error, Result};

/// What a raw file holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawSpec {
    /// Shape in C (row-major) order, e.g. `[n_frames, n_alines, depth]`.
    pub shape: Vec<usize>,
    /// Element type.
    pub dtype: DType,
    /// Byte order.
    pub endian: Endian,
    /// Bytes to skip before the data (a vendor header, say).
    pub offset: u64,
}

/// Reads a raw file described by `spec` with default limits.
pub fn read(path: impl AsRef<Path>, spec: &RawSpec) -> Result<ArrayData> {
    read_with_limits(path, spec, ReadLimits::default())
}

/// Reads a raw file described by `spec`, refusing more than `limits.max_bytes`.
pub fn read_with_limits(path: impl AsRef<Path>, spec: &RawSpec, limits: ReadLimits) -> Result<ArrayData> {
    let path = path.as_ref();
    if spec.shape.is_empty() || spec.shape.contains(&0) {
        return Err(Error::Empty { what: "raw shape", shape: spec.shape.clone() });
    }
    let count = spec
        .shape
        .iter()
        .try_fold(1u128, |a, &d| a.checked_mul(d as u128))
        .ok_or_else(|| Error::param("raw shape", format!("{:?}", spec.shape), "element count overflows"))?;
    let bytes = count * spec.dtype.size() as u128;
    if bytes > limits.max_bytes as u128 {
        return Err(Error::TooLarge { path: path.to_path_buf(), claimed: bytes, limit: limits.max_bytes });
    }
    let len = std::fs::metadata(path).map_err(|e| Error::io(path, e))?.len();
    let available = len.saturating_sub(spec.offset);
    let bytes = bytes as u64;
    if available < bytes {
        return Err(Error::Truncated { path: path.to_path_buf(), offset: spec.offset, needed: bytes, available });
    }
    if available > bytes {
        return Err(Error::Format {
            format: "raw",
            path: path.to_path_buf(),
            offset: spec.offset + bytes,
            reason: format!(
                "{} bytes beyond shape {:?} of {}: wrong shape, type or offset?",
                available - bytes,
                spec.shape,
                spec.dtype
            ),
        });
    }
    let all = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let data = &all[spec.offset as usize..];
    Ok(decode_elements(data, spec.dtype, spec.endian, &spec.shape))
}

/// Writes `array` as raw elements in C order with the given byte order (no header).
pub fn write<T: Element>(
    path: impl AsRef<Path>,
    array: ArrayViewD<'_, T>,
    endian: Endian,
    mode: WriteMode,
) -> Result<()> {
    let path = path.as_ref();
    let std = array.as_standard_layout();
    let data = encode_elements(std.iter(), std.len(), endian);
    write_file(path, mode, |w| w.write_all(&data).map_err(|e| Error::io(path, e)))
}
