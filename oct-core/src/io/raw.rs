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
    check_length(path, spec, bytes, len)?;
    let bytes = bytes as u64;
    file.seek(SeekFrom::Start(spec.offset)).map_err(|e| Error::io(path, e))?;
    let mut data = vec![0u8; bytes as usize];
    file.read_exact(&mut data).map_err(|e| Error::io(path, e))?;
    Ok(decode_elements(&data, spec.dtype, spec.endian, &spec.shape))
}

/// Refuses a file of `len` bytes that does not hold exactly `bytes` after `spec.offset`: a
/// wrong shape, type or offset is caught instead of silently misread.
fn check_length(path: &Path, spec: &RawSpec, bytes: u128, len: u64) -> Result<()> {
    let available = u128::from(len.saturating_sub(spec.offset));
    if available < bytes {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            offset: spec.offset,
            needed: bytes.min(u64::MAX as u128) as u64,
            available: available as u64,
        });
    }
    if available > bytes {
        return Err(Error::Format {
            format: "raw",
            path: path.to_path_buf(),
            offset: spec.offset + bytes as u64,
            reason: format!(
                "{} bytes beyond shape {} of {}: wrong shape, type or offset?",
                available - bytes,
                Shape(&spec.shape),
                spec.dtype
            ),
        });
    }
    Ok(())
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

/// Reads a raw stream frame by frame: `spec.shape` is `[n_frames, n_alines, depth]` (or
/// `[n_alines, depth]`, one frame) in C order. Memory is one frame, however long the file;
/// `limits` bounds one frame. The file's length is checked against the shape when it
/// opens, as [`read`] checks it.
pub struct RawReader {
    file: std::io::BufReader<std::fs::File>,
    spec: RawSpec,
    info: super::StreamInfo,
    policy: crate::NonFinitePolicy,
    next: usize,
    buf: Vec<u8>,
}

impl std::fmt::Debug for RawReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RawReader").field("info", &self.info).field("next", &self.next).finish()
    }
}

impl RawReader {
    /// Opens `path` as `spec` says.
    pub fn open(
        path: impl AsRef<Path>,
        spec: &RawSpec,
        policy: crate::NonFinitePolicy,
        limits: ReadLimits,
    ) -> Result<Self> {
        let path = path.as_ref();
        let (frames, size) = match spec.shape[..] {
            [a, d] => (1, (a, d)),
            [n, a, d] => (n, (a, d)),
            _ => {
                return Err(Error::param(
                    "raw shape",
                    Shape(&spec.shape),
                    "a stream is [n_frames, n_alines, depth] or one frame [n_alines, depth]",
                ));
            }
        };
        if frames == 0 || size.0 == 0 || size.1 == 0 {
            return Err(Error::Empty { what: "raw shape", shape: spec.shape.clone() });
        }
        super::check_axes(path, &spec.shape)?;
        super::reader::check_frame(path, &limits, size, spec.dtype)?;
        let per = size.0 as u128 * size.1 as u128 * spec.dtype.size() as u128;
        let bytes = per * frames as u128;
        let (mut file, len) = open_regular(path)?;
        check_length(path, spec, bytes, len)?;
        file.seek(SeekFrom::Start(spec.offset)).map_err(|e| Error::io(path, e))?;
        let info =
            super::StreamInfo { path: path.to_path_buf(), format: "raw", frames, frame_size: size, dtype: spec.dtype };
        Ok(Self {
            file: std::io::BufReader::with_capacity(1 << 20, file),
            spec: spec.clone(),
            info,
            policy,
            next: 0,
            buf: vec![0u8; per as usize],
        })
    }
}

impl super::FrameReader for RawReader {
    fn info(&self) -> &super::StreamInfo {
        &self.info
    }

    fn position(&self) -> usize {
        self.next
    }

    fn next_frame(&mut self) -> Result<Option<crate::PolarFrame>> {
        if self.next >= self.info.frames {
            return Ok(None);
        }
        let k = self.next;
        self.file.read_exact(&mut self.buf).map_err(|e| Error::io(&self.info.path, e))?;
        let (a, d) = self.info.frame_size;
        let data = decode_elements(&self.buf, self.spec.dtype, self.spec.endian, &[a, d]).into_f32();
        let data = data.into_dimensionality::<ndarray::Ix2>().expect("decoded as 2-D");
        self.next += 1;
        super::reader::checked_frame(&self.info.path, k, data, self.policy).map(Some)
    }
}
