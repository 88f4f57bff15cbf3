//! File I/O: NPY, multi-page TIFF, raw binary, PNG pictures.
//!
//! Every reader checks the size a header claims against the file's length and a
//! configurable limit ([`ReadLimits`]) *before* allocating, and reports truncation and type
//! mismatches with the byte offset where they were found. Every writer refuses to replace
//! an existing file unless given [`WriteMode::Overwrite`], and then replaces it atomically
//! (write to a temporary file beside it, then rename), so a failed write never destroys
//! what was there. Formats and axis orders are described in `docs/formats.md`.

pub mod npy;
pub mod png;
pub mod raw;
pub mod tiff;

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use ndarray::{ArrayD, IxDyn};

use crate::{Error, FrameStream, NonFinitePolicy, Result};

/// Whether a writer may replace an existing file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WriteMode {
    /// Fail with [`Error::WouldOverwrite`] if the file exists (the default).
    #[default]
    CreateNew,
    /// Replace an existing file (atomically, through a temporary file and a rename).
    Overwrite,
}

/// Upper bounds a reader enforces before allocating.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadLimits {
    /// Largest decoded array, in bytes (default 4 GiB).
    pub max_bytes: u64,
}

impl Default for ReadLimits {
    fn default() -> Self {
        Self { max_bytes: 4 << 30 }
    }
}

/// Element types the readers and writers handle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DType {
    /// Unsigned 8-bit.
    U8,
    /// Unsigned 16-bit.
    U16,
    /// IEEE 754 single precision.
    F32,
}

impl DType {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::U8 => 1,
            DType::U16 => 2,
            DType::F32 => 4,
        }
    }

    /// Parses `u8`, `u16` or `f32` (as used by the command-line examples).
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "u8" | "uint8" => Ok(DType::U8),
            "u16" | "uint16" => Ok(DType::U16),
            "f32" | "float32" => Ok(DType::F32),
            _ => Err(Error::param("dtype", s, "expected u8, u16 or f32")),
        }
    }
}

impl std::fmt::Display for DType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DType::U8 => "u8",
            DType::U16 => "u16",
            DType::F32 => "f32",
        })
    }
}

/// Byte order of multi-byte elements.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endian {
    /// Least significant byte first (x86, ARM, NumPy's `<`).
    Little,
    /// Most significant byte first (NumPy's `>`, ImageJ's default TIFF order).
    Big,
}

/// An n-dimensional array read from a file, in the element type the file holds.
#[derive(Debug, Clone, PartialEq)]
pub enum ArrayData {
    /// 8-bit data.
    U8(ArrayD<u8>),
    /// 16-bit data.
    U16(ArrayD<u16>),
    /// 32-bit float data.
    F32(ArrayD<f32>),
}

impl ArrayData {
    /// The element type.
    pub fn dtype(&self) -> DType {
        match self {
            ArrayData::U8(_) => DType::U8,
            ArrayData::U16(_) => DType::U16,
            ArrayData::F32(_) => DType::F32,
        }
    }

    /// The shape.
    pub fn shape(&self) -> &[usize] {
        match self {
            ArrayData::U8(a) => a.shape(),
            ArrayData::U16(a) => a.shape(),
            ArrayData::F32(a) => a.shape(),
        }
    }

    /// Converts to f32 (integers keep their values: 255u8 -> 255.0).
    pub fn to_f32(&self) -> ArrayD<f32> {
        match self {
            ArrayData::U8(a) => a.mapv(f32::from),
            ArrayData::U16(a) => a.mapv(f32::from),
            ArrayData::F32(a) => a.clone(),
        }
    }

    /// Interprets the data as a frame stream: 3-D `(n_frames, n_alines, depth)` as it is, a
    /// 2-D array as a single frame. Non-finite pixels are handled by `policy`.
    pub fn into_stream(self, policy: NonFinitePolicy) -> Result<FrameStream> {
        let a = self.to_f32();
        let a = match a.ndim() {
            2 => {
                let s = a.shape().to_vec();
                a.into_shape_with_order(IxDyn(&[1, s[0], s[1]])).map_err(|_| shape_err(&s))?
            }
            3 => a,
            _ => return Err(shape_err(a.shape())),
        };
        let a = a.into_dimensionality::<ndarray::Ix3>().map_err(|_| shape_err(&[]))?;
        FrameStream::with_policy(a, policy)
    }
}

fn shape_err(got: &[usize]) -> Error {
    Error::ShapeMismatch { what: "stream file (2-D frame or 3-D stream)", expected: vec![], got: got.to_vec() }
}

/// Reads a stream from `.npy`, `.tif` / `.tiff` (by extension) with default limits.
pub fn read_stream(path: impl AsRef<Path>, policy: NonFinitePolicy) -> Result<FrameStream> {
    let path = path.as_ref();
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let data = match ext.as_deref() {
        Some("npy") => npy::read(path)?,
        Some("tif") | Some("tiff") => tiff::read(path)?,
        _ => {
            return Err(Error::param(
                "path",
                path.display(),
                "unknown extension: use .npy or .tif/.tiff (raw files need io::raw::read with an explicit shape)",
            ));
        }
    };
    data.into_stream(policy)
}

/// Opens `path` for writing under `mode`, runs `body`, and finishes the file: a new file is
/// removed again if `body` fails; an overwrite goes through a temporary file and a rename.
pub(crate) fn write_file(
    path: &Path,
    mode: WriteMode,
    body: impl FnOnce(&mut BufWriter<File>) -> Result<()>,
) -> Result<()> {
    let target: PathBuf = path.to_path_buf();
    let (write_path, is_temp) = match mode {
        WriteMode::CreateNew => (target.clone(), false),
        WriteMode::Overwrite => {
            let name = target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            (target.with_file_name(format!(".{name}.tmp-{}", std::process::id())), true)
        }
    };
    let file = OpenOptions::new().write(true).create_new(true).open(&write_path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::AlreadyExists && !is_temp {
            Error::WouldOverwrite { path: target.clone() }
        } else {
            Error::io(&write_path, e)
        }
    })?;
    let mut w = BufWriter::new(file);
    let result = body(&mut w).and_then(|()| w.flush().map_err(|e| Error::io(&write_path, e)));
    drop(w);
    match result {
        Ok(()) if is_temp => std::fs::rename(&write_path, &target).map_err(|e| {
            let _ = std::fs::remove_file(&write_path);
            Error::io(&target, e)
        }),
        Ok(()) => Ok(()),
        Err(e) => {
            let _ = std::fs::remove_file(&write_path);
            Err(e)
        }
    }
}

/// Decodes `count` elements of `dtype` from `bytes` into an array of `shape`.
pub(crate) fn decode_elements(bytes: &[u8], dtype: DType, endian: Endian, shape: &[usize]) -> ArrayData {
    let sh = IxDyn(shape);
    match dtype {
        DType::U8 => ArrayData::U8(ArrayD::from_shape_vec(sh, bytes.to_vec()).expect("length checked by caller")),
        DType::U16 => {
            let v = bytes
                .chunks_exact(2)
                .map(|c| match endian {
                    Endian::Little => u16::from_le_bytes([c[0], c[1]]),
                    Endian::Big => u16::from_be_bytes([c[0], c[1]]),
                })
                .collect();
            ArrayData::U16(ArrayD::from_shape_vec(sh, v).expect("length checked by caller"))
        }
        DType::F32 => {
            let v = bytes
                .chunks_exact(4)
                .map(|c| {
                    let b = [c[0], c[1], c[2], c[3]];
                    match endian {
                        Endian::Little => f32::from_le_bytes(b),
                        Endian::Big => f32::from_be_bytes(b),
                    }
                })
                .collect();
            ArrayData::F32(ArrayD::from_shape_vec(sh, v).expect("length checked by caller"))
        }
    }
}

/// Element types that can be written (u8, u16, f32).
pub trait Element: Copy + sealed::Sealed + 'static {
    /// The matching [`DType`].
    const DTYPE: DType;
    /// Appends the little-endian bytes of `self`.
    fn put_le(self, out: &mut Vec<u8>);
    /// Appends the big-endian bytes of `self`.
    fn put_be(self, out: &mut Vec<u8>);
    /// The slice, tagged with its element type.
    fn slice_ref(data: &[Self]) -> SliceRef<'_>;
}

/// A slice of one of the supported element types.
#[derive(Debug, Clone, Copy)]
pub enum SliceRef<'a> {
    /// u8 elements.
    U8(&'a [u8]),
    /// u16 elements.
    U16(&'a [u16]),
    /// f32 elements.
    F32(&'a [f32]),
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for u8 {}
    impl Sealed for u16 {}
    impl Sealed for f32 {}
}

impl Element for u8 {
    const DTYPE: DType = DType::U8;
    fn slice_ref(data: &[Self]) -> SliceRef<'_> {
        SliceRef::U8(data)
    }
    fn put_le(self, out: &mut Vec<u8>) {
        out.push(self);
    }
    fn put_be(self, out: &mut Vec<u8>) {
        out.push(self);
    }
}
impl Element for u16 {
    const DTYPE: DType = DType::U16;
    fn slice_ref(data: &[Self]) -> SliceRef<'_> {
        SliceRef::U16(data)
    }
    fn put_le(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
    fn put_be(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_be_bytes());
    }
}
impl Element for f32 {
    const DTYPE: DType = DType::F32;
    fn slice_ref(data: &[Self]) -> SliceRef<'_> {
        SliceRef::F32(data)
    }
    fn put_le(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
    fn put_be(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_be_bytes());
    }
}

/// Serialises elements in logical (row-major) order.
pub(crate) fn encode_elements<'a, T: Element>(
    values: impl Iterator<Item = &'a T>,
    len: usize,
    endian: Endian,
) -> Vec<u8> {
    let mut out = Vec::with_capacity(len * T::DTYPE.size());
    for &v in values {
        match endian {
            Endian::Little => v.put_le(&mut out),
            Endian::Big => v.put_be(&mut out),
        }
    }
    out
}
