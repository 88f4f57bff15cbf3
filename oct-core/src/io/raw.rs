//! Raw binary files: a headerless block of elements whose shape, type, byte order and
//! offset the caller states. The file length must match exactly, so a wrong shape or
//! type is caught instead of silently misread.

use std::io::{Read, Seek, SeekFrom, Write};
use std::path::Path;

use ndarray::ArrayViewD;

use super::{
    ArrayData, DType, Element, Endian, ReadLimits, WriteMode, decode_elements, encode_elements, open_regular,
    write_file,
};
use crate::text::Shape;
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
        .ok_or_else(|| Error::param("raw shape", Shape(&spec.shape), "element count overflows"))?;
    super::check_axes(path, &spec.shape)?;
    limits.check_array(path, &format!("the raw {} {} array", Shape(&spec.shape), spec.dtype), count)?;
    let bytes = count * spec.dtype.size() as u128;
    let (mut file, len) = open_regular(path)?;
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
                "{} bytes beyond shape {} of {}: wrong shape, type or offset?",
                available - bytes,
                Shape(&spec.shape),
                spec.dtype
            ),
        });
    }
    file.seek(SeekFrom::Start(spec.offset)).map_err(|e| Error::io(path, e))?;
    let mut data = vec![0u8; bytes as usize];
    file.read_exact(&mut data).map_err(|e| Error::io(path, e))?;
    Ok(decode_elements(&data, spec.dtype, spec.endian, &spec.shape))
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
