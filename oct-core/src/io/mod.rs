//! File I/O: NPY, multi-page TIFF, raw binary, PNG pictures, DICOM (IVOCT, IVUS) input.
//!
//! Every reader checks the size a header claims against the file's length and a
//! configurable limit ([`ReadLimits`]) *before* allocating, and reports truncation and type
//! mismatches with the byte offset where they were found. Every writer refuses to replace
//! an existing file unless given [`WriteMode::Overwrite`], and then replaces it atomically
//! (write to a temporary file beside it, then rename), so a failed write never destroys
//! what was there. Formats and axis orders are described in `docs/formats.md`.

#[cfg(feature = "dicom")]
pub mod dicom;
pub mod frames;
pub mod npy;
pub mod png;
pub mod raw;
pub mod reader;
pub mod tiff;

pub use reader::{FrameReader, StreamInfo, StreamParams, open_frames};

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use ndarray::{ArrayD, IxDyn};

use crate::text::Shape;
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

/// Upper bounds every reader enforces **before** allocating, in one place the user can
/// raise (start from [`ReadLimits::default`] and change a field).
///
/// Arrays are budgeted by what their consumers hold, not by the file: the element count
/// times 4 bytes, because every stream consumer converts to `f32`, whatever the file's
/// element type. A file that claims more is refused with [`Error::TooLarge`] naming the
/// field to raise.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadLimits {
    /// Largest decoded array, counted as `f32` (4 bytes per element); default 2 GiB, which
    /// holds 1200 frames of 832 x 512.
    pub max_bytes: u64,
    /// Largest decoded picture (PNG), the decoder's output buffer plus the grey result;
    /// default 256 MiB.
    pub max_image_bytes: u64,
    /// Largest text file read whole (JSON annotations, model configs, weight indexes);
    /// default 16 MiB.
    pub max_text_bytes: u64,
    /// Most pages in one TIFF stack; default 65 536.
    pub max_pages: usize,
    /// Most shapes in one annotation file; default 10 000.
    pub max_shapes: usize,
    /// Most vertices over all shapes of one annotation file; default 1 000 000.
    pub max_vertices: usize,
}

impl Default for ReadLimits {
    fn default() -> Self {
        Self {
            max_bytes: 2 << 30,
            max_image_bytes: 256 << 20,
            max_text_bytes: 16 << 20,
            max_pages: 1 << 16,
            max_shapes: 10_000,
            max_vertices: 1_000_000,
        }
    }
}

impl ReadLimits {
    /// Refuses an array of `elements` elements from `path` when, held as `f32`, it exceeds
    /// [`ReadLimits::max_bytes`]; `what` says what the count is of.
    pub fn check_array(&self, path: &Path, what: &str, elements: u128) -> Result<()> {
        let claimed = elements.saturating_mul(4);
        if claimed > self.max_bytes as u128 {
            return Err(Error::TooLarge {
                path: path.to_path_buf(),
                what: format!("{what} ({elements} elements as f32)"),
                claimed,
                limit: self.max_bytes,
                field: "max_bytes",
            });
        }
        Ok(())
    }
}

/// Refuses a shape that no array can have: the product of its non-zero axis lengths must
/// fit `isize` (an empty array of shape `(0, 2^64 - 1)` holds no element, but cannot be
/// made either).
pub(crate) fn check_axes(path: &Path, shape: &[usize]) -> Result<()> {
    let fits = shape
        .iter()
        .filter(|&&d| d != 0)
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .is_some_and(|n| n <= isize::MAX as usize);
    if !fits {
        return Err(Error::Format {
            format: "array",
            path: path.to_path_buf(),
            offset: 0,
            reason: format!("shape {}: its axis lengths multiply beyond what any array can hold", Shape(shape)),
        });
    }
    Ok(())
}

/// Opens `path` for reading and returns the file and its length, refusing anything that is
/// not a regular file (a device such as `/dev/zero`, a FIFO, a socket, a folder), followed
/// through symbolic links, so that every read stays bounded by the length checked here.
pub fn open_regular(path: &Path) -> Result<(File, u64)> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        let kind = if meta.is_dir() { "folder" } else { "device, FIFO or socket" };
        return Err(Error::NotAFile { path: path.to_path_buf(), kind });
    }
    Ok((file, meta.len()))
}

/// Reads a whole regular file of at most `max` bytes (see [`open_regular`]); a longer one
/// is refused with [`Error::TooLarge`] before it is read, naming `field` as the limit to
/// raise. The read itself is bounded too, in case the file grows meanwhile.
pub fn read_bounded(path: &Path, max: u64, field: &'static str) -> Result<Vec<u8>> {
    use std::io::Read;
    let (file, len) = open_regular(path)?;
    within_file_limit(path, len, max, field)?;
    let mut buf = Vec::with_capacity(len as usize);
    file.take(max + 1).read_to_end(&mut buf).map_err(|e| Error::io(path, e))?;
    within_file_limit(path, buf.len() as u64, max, field)?;
    Ok(buf)
}

/// Checks, without reading it, that `path` is a regular file of at most `max` bytes (for
/// files handed to another crate's loader, such as network weights), and returns its
/// length. Errors as [`read_bounded`].
pub fn check_regular(path: &Path, max: u64, field: &'static str) -> Result<u64> {
    let (_, len) = open_regular(path)?;
    within_file_limit(path, len, max, field)?;
    Ok(len)
}

/// [`Error::TooLarge`] for a whole file of `len` bytes above `max`.
fn within_file_limit(path: &Path, len: u64, max: u64, field: &'static str) -> Result<()> {
    if len > max {
        return Err(Error::TooLarge {
            path: path.to_path_buf(),
            what: "the file".into(),
            claimed: len as u128,
            limit: max,
            field,
        });
    }
    Ok(())
}

/// Resolves `name` inside the folder `dir` and refuses a result that lies outside it (a
/// symbolic link, or a name with `..`, pointing elsewhere): the canonical path of the file
/// must start with the canonical path of the folder.
pub fn resolve_in(dir: &Path, name: &str) -> Result<PathBuf> {
    let base = std::fs::canonicalize(dir).map_err(|e| Error::io(dir, e))?;
    let joined = dir.join(name);
    let real = std::fs::canonicalize(&joined).map_err(|e| Error::io(&joined, e))?;
    if !real.starts_with(&base) {
        return Err(Error::OutsideFolder { path: joined, resolved: real, folder: base });
    }
    Ok(real)
}

/// Reads a whole UTF-8 text file of at most `max` bytes (see [`read_bounded`]).
pub fn read_text_bounded(path: &Path, max: u64, field: &'static str) -> Result<String> {
    let bytes = read_bounded(path, max, field)?;
    String::from_utf8(bytes).map_err(|e| Error::Format {
        format: "text",
        path: path.to_path_buf(),
        offset: e.utf8_error().valid_up_to() as u64,
        reason: "not valid UTF-8 text".into(),
    })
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

    /// Converts to f32, moving f32 data instead of copying it.
    pub fn into_f32(self) -> ArrayD<f32> {
        match self {
            ArrayData::F32(a) => a,
            other => other.to_f32(),
        }
    }

    /// Interprets the data as a frame stream: 3-D `(n_frames, n_alines, depth)` as it is, a
    /// 2-D array as a single frame. Non-finite pixels are handled by `policy`.
    pub fn into_stream(self, policy: NonFinitePolicy) -> Result<FrameStream> {
        let a = self.into_f32();
        let a = match a.ndim() {
            2 => {
                let s = a.shape().to_vec();
                a.into_shape_with_order(IxDyn(&[1, s[0], s[1]])).map_err(|_| shape_err(&s))?
            }
            3 => a,
            _ => return Err(shape_err(a.shape())),
        };
        let shape = a.shape().to_vec();
        let a = a.into_dimensionality::<ndarray::Ix3>().map_err(|_| shape_err(&shape))?;
        FrameStream::with_policy(a, policy)
    }
}

fn shape_err(got: &[usize]) -> Error {
    Error::param(
        "stream file",
        format!("{} dimensions ({})", got.len(), Shape(got)),
        "a stream file holds a 2-D frame (A-lines x depth) or a 3-D stream (frames x A-lines x depth)",
    )
}

/// Reads a stream from `.npy`, `.tif` / `.tiff` or `.dcm` (by extension) with default limits;
/// see [`dicom::read_stream`] for what a DICOM file becomes and for its metadata.
pub fn read_stream(path: impl AsRef<Path>, policy: NonFinitePolicy) -> Result<FrameStream> {
    read_stream_with_limits(path, policy, ReadLimits::default())
}

/// Reads a stream from `.npy`, `.tif` / `.tiff` or `.dcm` (by extension) under `limits`:
/// the frames of [`open_frames`] collected into one array, which `limits.max_bytes` bounds
/// (counted as `f32`). A stream of any length can be read frame by frame instead.
pub fn read_stream_with_limits(
    path: impl AsRef<Path>,
    policy: NonFinitePolicy,
    limits: ReadLimits,
) -> Result<FrameStream> {
    let path = path.as_ref();
    #[cfg(feature = "dicom")]
    if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("dcm") || e.eq_ignore_ascii_case("dicom")) {
        let opts = dicom::DicomParams { limits, ..Default::default() };
        return dicom::read_stream(path, policy, &opts).map(|(stream, _, _)| stream);
    }
    let params = StreamParams { policy, limits, ..StreamParams::default() };
    reader::collect(open_frames(path, &params)?, limits)
}

/// Creates and returns the first of `base`, `base-2`, `base-3`, ... that does not exist
/// yet, so a program's default output folder never lands in an earlier run's. Creation is
/// atomic (`create_dir`), so two programs started together get two folders. Gives up after
/// 10 000 names with [`Error::Io`].
///
/// ```
/// let d = tempfile::tempdir()?;
/// let base = d.path().join("run");
/// let a = oct_core::io::fresh_dir(&base)?;
/// let b = oct_core::io::fresh_dir(&base)?;
/// assert_eq!((a, b), (base.clone(), d.path().join("run-2")));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn fresh_dir(base: impl AsRef<Path>) -> Result<PathBuf> {
    let base = base.as_ref();
    for k in 1..=10_000u32 {
        let p = if k == 1 {
            base.to_path_buf()
        } else {
            let mut name = base.as_os_str().to_os_string();
            name.push(format!("-{k}"));
            PathBuf::from(name)
        };
        match std::fs::create_dir(&p) {
            Ok(()) => return Ok(p),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(Error::io(p, e)),
        }
    }
    let exhausted = std::io::Error::new(std::io::ErrorKind::AlreadyExists, "10 000 folders of this name exist");
    Err(Error::io(base, exhausted))
}

/// Checks before any work that `path` can be written under `mode`: refused with
/// [`Error::WouldOverwrite`] when it exists under [`WriteMode::CreateNew`], and with
/// [`Error::Io`] naming the folder when the folder it would go into does not exist or is
/// not a folder. A program calls it for every output before minutes of computation, so a
/// typo does not cost the run.
///
/// ```
/// use oct_core::io::{check_writable, WriteMode};
/// let d = tempfile::tempdir()?;
/// check_writable(&d.path().join("new.csv"), WriteMode::CreateNew)?;
/// assert!(check_writable(d.path(), WriteMode::CreateNew).is_err()); // exists
/// assert!(check_writable(&d.path().join("no/such/x.csv"), WriteMode::Overwrite).is_err());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn check_writable(path: &Path, mode: WriteMode) -> Result<()> {
    if mode == WriteMode::CreateNew && (path.exists() || path.is_symlink()) {
        return Err(Error::WouldOverwrite { path: path.to_path_buf() });
    }
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty())
        && !parent.is_dir()
    {
        let why = if parent.exists() { "is not a folder" } else { "does not exist" };
        let e = std::io::Error::new(std::io::ErrorKind::NotFound, format!("the folder to write into {why}"));
        return Err(Error::io(parent, e));
    }
    Ok(())
}

/// Checks that a run may write into the folder `dir`: it does not exist yet or is empty, or
/// `reuse` is set (the caller resumes or replaces what is there). A non-empty folder without
/// `reuse` is [`Error::WouldOverwrite`]; a `dir` that is a file, or a folder that cannot be
/// read, is [`Error::Io`].
///
/// ```
/// let dir = tempfile::tempdir()?;
/// oct_core::io::check_output_dir(dir.path(), false)?; // empty: fine
/// std::fs::write(dir.path().join("model.bpk"), b"x")?;
/// assert!(oct_core::io::check_output_dir(dir.path(), false).is_err());
/// oct_core::io::check_output_dir(dir.path(), true)?; // resuming
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn check_output_dir(dir: &Path, reuse: bool) -> Result<()> {
    if !dir.exists() && !dir.is_symlink() {
        return Ok(());
    }
    let mut entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    if entries.next().is_some() && !reuse {
        return Err(Error::WouldOverwrite { path: dir.to_path_buf() });
    }
    Ok(())
}

/// Writes `text` to `path` under `mode` (a new file, or an atomic replacement).
pub fn write_text(path: impl AsRef<Path>, text: &str, mode: WriteMode) -> Result<()> {
    let path = path.as_ref();
    write_file(path, mode, |w| w.write_all(text.as_bytes()).map_err(|e| Error::io(path, e)))
}

/// Writes `value` as pretty JSON to `path` under `mode` (a new file, or an atomic
/// replacement); a value serde cannot write is an [`Error::Io`] naming the file.
/// Feature `serde`.
#[cfg(feature = "serde")]
pub fn write_json<T: serde::Serialize + ?Sized>(path: impl AsRef<Path>, value: &T, mode: WriteMode) -> Result<()> {
    let path = path.as_ref();
    write_file(path, mode, |w| serde_json::to_writer_pretty(w, value).map_err(|e| Error::io(path, e.into())))
}

/// Opens `path` for writing under `mode`, runs `body`, and finishes the file: a new file is
/// removed again if `body` fails; an overwrite goes through a temporary file and a rename.
pub(crate) fn write_file(
    path: &Path,
    mode: WriteMode,
    body: impl FnOnce(&mut BufWriter<File>) -> Result<()>,
) -> Result<()> {
    let mut f = AtomicFile::create(path, mode)?;
    // On an error `f` is dropped, which removes what was written.
    body(f.writer())?;
    f.finish()
}

/// A file written piece by piece under [`WriteMode`]'s rules: a new file is written in
/// place, an overwrite goes to a temporary file beside the target that
/// [`AtomicFile::finish`] renames over it. Dropped unfinished, it removes what it wrote, so
/// an interrupted run leaves no half-written file.
pub(crate) struct AtomicFile {
    target: PathBuf,
    write_path: PathBuf,
    file: Option<BufWriter<File>>,
}

impl AtomicFile {
    pub(crate) fn create(path: &Path, mode: WriteMode) -> Result<Self> {
        let target = path.to_path_buf();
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
        Ok(Self { target, write_path, file: Some(BufWriter::with_capacity(1 << 20, file)) })
    }

    /// The open file.
    pub(crate) fn writer(&mut self) -> &mut BufWriter<File> {
        self.file.as_mut().expect("open until finish")
    }

    /// Flushes and, for an overwrite, renames the file over its target.
    pub(crate) fn finish(mut self) -> Result<()> {
        let mut w = self.file.take().expect("open until finish");
        if let Err(e) = w.flush() {
            let _ = std::fs::remove_file(&self.write_path);
            return Err(Error::io(&self.write_path, e));
        }
        drop(w);
        if self.write_path != self.target {
            std::fs::rename(&self.write_path, &self.target).map_err(|e| {
                let _ = std::fs::remove_file(&self.write_path);
                Error::io(&self.target, e)
            })?;
        }
        Ok(())
    }
}

impl std::fmt::Debug for AtomicFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AtomicFile").field("target", &self.target).field("write_path", &self.write_path).finish()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.write_path);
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
