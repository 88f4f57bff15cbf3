//! NumPy `.npy` files (format versions 1.0, 2.0 and 3.0), element types u8, u16 and f32 in
//! either byte order, C or Fortran order, any number of dimensions.
//!
//! The header is parsed with a small strict parser (no `eval`): it must be a dict with
//! exactly the keys `descr`, `fortran_order` and `shape`. The claimed size is checked
//! against the file length and [`ReadLimits`] before any data buffer is allocated.

use std::fs::File;
use std::io::{Read, Write};
use std::path::Path;

use ndarray::{ArrayD, ArrayViewD};

use super::{
    ArrayData, DType, Element, Endian, FrameReader, ReadLimits, StreamInfo, WriteMode, decode_elements,
    encode_elements, open_regular, write_file,
};
use crate::NonFinitePolicy;
use crate::text::Shape;
use crate::{Error, Result};

const MAGIC: &[u8; 6] = b"\x93NUMPY";
/// Longest header accepted (NumPy itself writes far less; 64 KiB covers any real shape).
const MAX_HEADER: usize = 1 << 16;

/// The parsed header of an `.npy` file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NpyHeader {
    /// Element type.
    pub dtype: DType,
    /// Byte order.
    pub endian: Endian,
    /// Fortran (column-major) order.
    pub fortran_order: bool,
    /// Shape.
    pub shape: Vec<usize>,
    /// Byte offset of the data.
    pub data_offset: u64,
}

fn fmt_err(path: &Path, offset: u64, reason: impl Into<String>) -> Error {
    Error::Format { format: "NPY", path: path.to_path_buf(), offset, reason: reason.into() }
}

/// Reads an `.npy` file with default [`ReadLimits`].
///
/// ```no_run
/// let data = oct_core::io::npy::read("examples/data/sample_oct.npy")?;
/// println!("{:?} {}", data.shape(), data.dtype());
/// # Ok::<(), oct_core::Error>(())
/// ```
pub fn read(path: impl AsRef<Path>) -> Result<ArrayData> {
    read_with_limits(path, ReadLimits::default())
}

/// Reads only the header of an `.npy` file.
pub fn read_header(path: impl AsRef<Path>) -> Result<NpyHeader> {
    let path = path.as_ref();
    let (mut f, _) = open_regular(path)?;
    parse_header(&mut f, path)
}

/// Reads an `.npy` file, refusing arrays larger than `limits.max_bytes`.
pub fn read_with_limits(path: impl AsRef<Path>, limits: ReadLimits) -> Result<ArrayData> {
    let path = path.as_ref();
    let (mut f, file_len) = open_regular(path)?;
    let h = parse_header(&mut f, path)?;
    let count = h
        .shape
        .iter()
        .try_fold(1u128, |acc, &d| acc.checked_mul(d as u128))
        .ok_or_else(|| fmt_err(path, 8, format!("shape {}: the element count overflows", Shape(&h.shape))))?;
    super::check_axes(path, &h.shape)?;
    limits.check_array(path, &format!("the {} {} array", Shape(&h.shape), h.dtype), count)?;
    let bytes = (count * h.dtype.size() as u128) as u64;
    let available = file_len.saturating_sub(h.data_offset);
    if available < bytes {
        return Err(Error::Truncated { path: path.to_path_buf(), offset: h.data_offset, needed: bytes, available });
    }
    if available > bytes {
        return Err(fmt_err(
            path,
            h.data_offset + bytes,
            format!("{} bytes of trailing data after the array", available - bytes),
        ));
    }
    let mut buf = vec![0u8; bytes as usize];
    f.read_exact(&mut buf).map_err(|e| Error::io(path, e))?;
    let shape = h.shape.clone();
    if !h.fortran_order {
        return Ok(decode_elements(&buf, h.dtype, h.endian, &shape));
    }
    // Fortran order: decode with reversed shape then transpose into standard layout.
    let rev: Vec<usize> = shape.iter().rev().copied().collect();
    let to_std = |d: ArrayData| -> ArrayData {
        fn t<T: Clone>(a: ArrayD<T>) -> ArrayD<T> {
            a.reversed_axes().as_standard_layout().into_owned()
        }
        match d {
            ArrayData::U8(a) => ArrayData::U8(t(a)),
            ArrayData::U16(a) => ArrayData::U16(t(a)),
            ArrayData::F32(a) => ArrayData::F32(t(a)),
        }
    };
    Ok(to_std(decode_elements(&buf, h.dtype, h.endian, &rev)))
}

fn parse_header(f: &mut File, path: &Path) -> Result<NpyHeader> {
    let mut pre = [0u8; 8];
    f.read_exact(&mut pre).map_err(|_| fmt_err(path, 0, "file shorter than the 8-byte NPY preamble"))?;
    if &pre[..6] != MAGIC {
        return Err(fmt_err(path, 0, "missing \\x93NUMPY magic: not an NPY file"));
    }
    let (major, minor) = (pre[6], pre[7]);
    let (len, start) = match major {
        1 => {
            let mut b = [0u8; 2];
            f.read_exact(&mut b).map_err(|_| fmt_err(path, 8, "truncated header length"))?;
            (u16::from_le_bytes(b) as usize, 10u64)
        }
        2 | 3 => {
            let mut b = [0u8; 4];
            f.read_exact(&mut b).map_err(|_| fmt_err(path, 8, "truncated header length"))?;
            (u32::from_le_bytes(b) as usize, 12u64)
        }
        _ => return Err(fmt_err(path, 6, format!("unsupported NPY format version {major}.{minor}"))),
    };
    if len > MAX_HEADER {
        return Err(fmt_err(path, 8, format!("header length {len} exceeds the {MAX_HEADER}-byte limit")));
    }
    let mut hb = vec![0u8; len];
    f.read_exact(&mut hb)
        .map_err(|_| fmt_err(path, start, format!("header claims {len} bytes but the file ends first")))?;
    let text = std::str::from_utf8(&hb).map_err(|_| fmt_err(path, start, "header is not valid text"))?;
    let mut h = parse_dict(text).map_err(|r| fmt_err(path, start, r))?;
    h.data_offset = start + len as u64;
    Ok(h)
}

/// Parses `{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }`.
fn parse_dict(text: &str) -> std::result::Result<NpyHeader, String> {
    let t = text.trim_end_matches(['\n', ' ', '\0']).trim();
    let inner = t.strip_prefix('{').and_then(|s| s.strip_suffix('}')).ok_or("header is not a {...} dict")?;
    let mut descr = None;
    let mut fortran = None;
    let mut shape = None;
    let mut rest = inner.trim();
    while !rest.is_empty() {
        let (key, after) = parse_str(rest).ok_or("expected a quoted key")?;
        let after = after.trim_start().strip_prefix(':').ok_or("expected ':' after a key")?.trim_start();
        let after = match key.as_str() {
            "descr" => {
                let (v, a) = parse_str(after).ok_or("descr must be a quoted string")?;
                descr = Some(v);
                a
            }
            "fortran_order" => {
                if let Some(a) = after.strip_prefix("True") {
                    fortran = Some(true);
                    a
                } else if let Some(a) = after.strip_prefix("False") {
                    fortran = Some(false);
                    a
                } else {
                    return Err("fortran_order must be True or False".into());
                }
            }
            "shape" => {
                let body = after.strip_prefix('(').ok_or("shape must be a tuple")?;
                let end = body.find(')').ok_or("unterminated shape tuple")?;
                let mut dims = Vec::new();
                for part in body[..end].split(',').map(str::trim).filter(|p| !p.is_empty()) {
                    let d: usize =
                        part.parse().map_err(|_| format!("shape entry '{part}' is not a non-negative integer"))?;
                    dims.push(d);
                }
                if dims.len() > 32 {
                    return Err(format!("{} dimensions is more than the 32 supported", dims.len()));
                }
                shape = Some(dims);
                &body[end + 1..]
            }
            other => return Err(format!("unexpected header key '{other}'")),
        };
        rest = after.trim_start();
        rest = rest.strip_prefix(',').unwrap_or(rest).trim_start();
    }
    let descr = descr.ok_or("header has no 'descr'")?;
    let (endian, dtype) = match descr.as_str() {
        "|u1" | "<u1" | ">u1" | "u1" => (Endian::Little, DType::U8),
        "<u2" => (Endian::Little, DType::U16),
        ">u2" => (Endian::Big, DType::U16),
        "<f4" => (Endian::Little, DType::F32),
        ">f4" => (Endian::Big, DType::F32),
        other => return Err(format!("element type '{other}' is not supported (u1, u2, f4 are)")),
    };
    Ok(NpyHeader {
        dtype,
        endian,
        fortran_order: fortran.ok_or("header has no 'fortran_order'")?,
        shape: shape.ok_or("header has no 'shape'")?,
        data_offset: 0,
    })
}

fn parse_str(s: &str) -> Option<(String, &str)> {
    let q = s.chars().next()?;
    if q != '\'' && q != '"' {
        return None;
    }
    let body = &s[1..];
    let end = body.find(q)?;
    Some((body[..end].to_string(), &body[end + 1..]))
}

/// The header bytes of a little-endian, C-order `.npy` file of `shape` (version 1.0, or
/// 2.0 for huge headers), padded to a multiple of 64 bytes.
fn header_bytes(dtype: DType, shape: &[usize]) -> Vec<u8> {
    header_bytes_at_least(dtype, shape, 0)
}

/// As [`header_bytes`], padded to at least `min_total` bytes (a multiple of 64): the
/// header an open-ended stream rewrites in place once its frame count is known.
fn header_bytes_at_least(dtype: DType, shape: &[usize], min_total: usize) -> Vec<u8> {
    let descr = match dtype {
        DType::U8 => "|u1",
        DType::U16 => "<u2",
        DType::F32 => "<f4",
    };
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    let (ver, pre) = if dict.len() + 11 < 65536 { (1u8, 10usize) } else { (2u8, 12usize) };
    let total = ((pre + dict.len() + 1).div_ceil(64) * 64).max(min_total);
    let mut header = dict.into_bytes();
    header.resize(total - pre - 1, b' ');
    header.push(b'\n');
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[ver, 0]);
    if ver == 1 {
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    } else {
        out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    }
    out.extend_from_slice(&header);
    out
}

/// Writes `array` as a version 1.0 (or 2.0 for huge headers) little-endian, C-order `.npy`.
///
/// Refuses to replace an existing file unless `mode` is [`WriteMode::Overwrite`].
pub fn write<T: Element>(path: impl AsRef<Path>, array: ArrayViewD<'_, T>, mode: WriteMode) -> Result<()> {
    let path = path.as_ref();
    let header = header_bytes(T::DTYPE, array.shape());
    let std = array.as_standard_layout();
    let data = encode_elements(std.iter(), std.len(), Endian::Little);
    write_file(path, mode, |w| {
        w.write_all(&header).map_err(|e| Error::io(path, e))?;
        w.write_all(&data).map_err(|e| Error::io(path, e))
    })
}

/// Writes an `.npy` file of a known shape piece by piece (frame by frame), so a long
/// stream never has to be held in memory.
///
/// The file is created (under `mode`'s rules) when the writer is made; it is complete only
/// after [`StreamWriter::finish`], which checks that exactly the promised number of
/// elements was written. A writer dropped before that removes its file again, so an
/// interrupted run leaves no truncated array behind.
///
/// ```
/// use ndarray::Array2;
/// use oct_core::io::{npy, WriteMode};
/// let dir = std::env::temp_dir().join(format!("npy-stream-doc-{}", std::process::id()));
/// std::fs::create_dir_all(&dir)?;
/// let path = dir.join("video.npy");
/// let mut w = npy::StreamWriter::<f32>::create(&path, &[3, 4, 5], WriteMode::CreateNew)?;
/// for k in 0..3 {
///     w.write(Array2::from_elem((4, 5), k as f32).view().into_dyn())?;
/// }
/// w.finish()?;
/// assert_eq!(npy::read(&path)?.shape(), &[3, 4, 5]);
/// std::fs::remove_dir_all(&dir)?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug)]
pub struct StreamWriter<T: Element> {
    target: std::path::PathBuf,
    file: Option<super::AtomicFile>,
    expected: usize,
    written: usize,
    buf: Vec<u8>,
    /// For an open-ended stream: the shape of one frame and the header's length.
    open_ended: Option<(Vec<usize>, usize)>,
    _t: std::marker::PhantomData<T>,
}

/// The frame count an open-ended stream's first header is written with: its digits
/// reserve the room the final count is written into.
const OPEN_ENDED_PLACEHOLDER: usize = 99_999_999_999;

impl<T: Element> StreamWriter<T> {
    /// Creates the file and writes the header for an array of `shape`.
    pub fn create(path: impl AsRef<Path>, shape: &[usize], mode: WriteMode) -> Result<Self> {
        let target = path.as_ref().to_path_buf();
        let expected = shape
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .filter(|n| n.checked_mul(T::DTYPE.size()).is_some())
            .ok_or_else(|| Error::param("NPY shape", Shape(shape), "element count overflows"))?;
        let file = super::AtomicFile::create(&target, mode)?;
        let mut w = Self {
            target,
            file: Some(file),
            expected,
            written: 0,
            buf: Vec::new(),
            open_ended: None,
            _t: std::marker::PhantomData,
        };
        let header = header_bytes(T::DTYPE, shape);
        w.put(&header)?;
        Ok(w)
    }

    /// Creates a stream of frames of `frame_shape` whose count is not known yet (a live
    /// recording): [`StreamWriter::write`] appends whole frames or parts of them, and
    /// [`StreamWriter::finish`] writes the count into the header (`(count, *frame_shape)`).
    /// Memory stays that of one write, however long the stream.
    ///
    /// ```
    /// use ndarray::Array2;
    /// use oct_core::io::{WriteMode, npy};
    /// let dir = std::env::temp_dir().join(format!("oct-open-ended-doc-{}", std::process::id()));
    /// std::fs::create_dir_all(&dir)?;
    /// let path = dir.join("live.npy");
    /// let mut w = npy::StreamWriter::<f32>::open_ended(&path, &[4, 5], WriteMode::CreateNew)?;
    /// for k in 0..7 {
    ///     w.write(Array2::from_elem((4, 5), k as f32).view().into_dyn())?;
    /// }
    /// w.finish()?;
    /// assert_eq!(npy::read(&path)?.shape(), &[7, 4, 5]);
    /// std::fs::remove_dir_all(&dir)?;
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn open_ended(path: impl AsRef<Path>, frame_shape: &[usize], mode: WriteMode) -> Result<Self> {
        let frame = frame_shape
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .filter(|&n| n > 0 && n.checked_mul(OPEN_ENDED_PLACEHOLDER).is_some())
            .ok_or_else(|| Error::param("NPY frame shape", Shape(frame_shape), "must be non-empty and not overflow"))?;
        let mut shape = vec![OPEN_ENDED_PLACEHOLDER];
        shape.extend_from_slice(frame_shape);
        let mut w = Self::create(path, &shape, mode)?;
        w.expected = frame * OPEN_ENDED_PLACEHOLDER;
        w.open_ended = Some((frame_shape.to_vec(), header_bytes(T::DTYPE, &shape).len()));
        Ok(w)
    }

    /// Elements written so far.
    pub fn written(&self) -> usize {
        self.written
    }

    fn put(&mut self, bytes: &[u8]) -> Result<()> {
        let f = self.file.as_mut().expect("open until finish");
        f.writer().write_all(bytes).map_err(|e| Error::io(&self.target, e))
    }

    /// Appends the elements of `part` in logical (row-major) order.
    pub fn write(&mut self, part: ArrayViewD<'_, T>) -> Result<()> {
        if self.written + part.len() > self.expected {
            return Err(Error::ShapeMismatch {
                what: "NPY stream elements",
                expected: vec![self.expected],
                got: vec![self.written + part.len()],
            });
        }
        let std = part.as_standard_layout();
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        for &v in std.iter() {
            v.put_le(&mut buf);
        }
        let r = self.put(&buf);
        self.buf = buf;
        r?;
        self.written += part.len();
        Ok(())
    }

    /// Checks the element count, flushes and puts the file in place.
    ///
    /// An open-ended stream ([`StreamWriter::open_ended`]) must hold whole frames; its
    /// header gets their count.
    pub fn finish(mut self) -> Result<()> {
        let header = match &self.open_ended {
            Some((frame, len)) => {
                let per: usize = frame.iter().product();
                if !self.written.is_multiple_of(per) {
                    return Err(Error::ShapeMismatch {
                        what: "NPY stream elements (whole frames)",
                        expected: vec![self.written.div_ceil(per) * per],
                        got: vec![self.written],
                    });
                }
                let mut shape = vec![self.written / per];
                shape.extend_from_slice(frame);
                let h = header_bytes_at_least(T::DTYPE, &shape, *len);
                debug_assert_eq!(h.len(), *len);
                Some(h)
            }
            None if self.written != self.expected => {
                return Err(Error::ShapeMismatch {
                    what: "NPY stream elements",
                    expected: vec![self.expected],
                    got: vec![self.written],
                });
            }
            None => None,
        };
        let mut f = self.file.take().expect("open until finish");
        if let Some(h) = header {
            use std::io::Seek;
            let w = f.writer();
            w.seek(std::io::SeekFrom::Start(0))
                .and_then(|_| w.write_all(&h))
                .map_err(|e| Error::io(&self.target, e))?;
        }
        f.finish()
    }
}

/// Convenience: reads an `.npy` file expected to hold f32 (or integer) data of `ndim`
/// dimensions, converting integers to f32.
pub fn read_f32(path: impl AsRef<Path>, ndim: usize) -> Result<ArrayD<f32>> {
    let path = path.as_ref();
    let data = read(path)?;
    if data.shape().len() != ndim {
        let wrong = Error::ShapeMismatch { what: "NPY dimensions", expected: vec![ndim], got: data.shape().to_vec() };
        return Err(Error::InFile { path: path.to_path_buf(), source: Box::new(wrong) });
    }
    Ok(data.to_f32())
}

/// Reads an NPY stream frame by frame: memory is one frame, however long the stream (a
/// replay of a 10 000-frame recording). The file is a 3-D `(n_frames, n_alines, depth)`
/// array (or a 2-D single frame) of u8, u16 or f32 in either byte order; integers keep
/// their values. C order is read one frame at a time; a Fortran-order stream, whose frames
/// are interleaved through the whole file, is read in batches of frames of at most
/// [`FORTRAN_BATCH_BYTES`] (one short read per A-line sample and batch, so it is several
/// times slower than C order).
///
/// ```
/// use ndarray::Array3;
/// use oct_core::io::{FrameReader, WriteMode, npy};
/// let dir = std::env::temp_dir().join(format!("oct-frame-reader-doc-{}", std::process::id()));
/// std::fs::create_dir_all(&dir)?;
/// let path = dir.join("s.npy");
/// npy::write(&path, Array3::<f32>::from_elem((3, 8, 16), 0.5).view().into_dyn(), WriteMode::CreateNew)?;
/// let mut r = npy::NpyReader::open(&path)?;
/// assert_eq!((r.frames(), r.frame_size()), (3, (8, 16)));
/// let mut n = 0;
/// while let Some(frame) = r.next_frame()? {
///     assert_eq!(frame.view().dim(), (8, 16));
///     n += 1;
/// }
/// assert_eq!(n, 3);
/// std::fs::remove_dir_all(&dir)?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug)]
pub struct NpyReader {
    file: std::io::BufReader<File>,
    header: NpyHeader,
    info: StreamInfo,
    policy: NonFinitePolicy,
    next: usize,
    buf: Vec<u8>,
    /// Fortran order: the first frame of the batch in `buf`, and its frame count.
    batch: Option<(usize, usize)>,
    batch_bytes: usize,
}

/// The most bytes of a Fortran-order stream [`NpyReader`] holds at once (one batch of
/// frames, as stored): 64 MiB.
pub const FORTRAN_BATCH_BYTES: usize = 64 << 20;

impl NpyReader {
    /// Opens `path` with default limits, refusing non-finite samples.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_with(path, NonFinitePolicy::Reject, ReadLimits::default())
    }

    /// Opens `path` and checks its header and length (a truncated or padded file is refused
    /// here, not at its last frame). `limits` bounds one frame, not the stream.
    pub fn open_with(path: impl AsRef<Path>, policy: NonFinitePolicy, limits: ReadLimits) -> Result<Self> {
        let path = path.as_ref();
        let (mut f, file_len) = open_regular(path)?;
        let header = parse_header(&mut f, path)?;
        let (frames, size) = match header.shape[..] {
            [a, d] => (1, (a, d)),
            [n, a, d] => (n, (a, d)),
            _ => {
                return Err(Error::InFile {
                    path: path.to_path_buf(),
                    source: Box::new(Error::param(
                        "stream file",
                        format!("{} dimensions ({})", header.shape.len(), Shape(&header.shape)),
                        "a stream file holds a 2-D frame (A-lines x depth) or a 3-D stream (frames x A-lines x depth)",
                    )),
                });
            }
        };
        if frames == 0 || size.0 == 0 || size.1 == 0 {
            return Err(Error::InFile {
                path: path.to_path_buf(),
                source: Box::new(Error::Empty { what: "stream", shape: header.shape.clone() }),
            });
        }
        super::check_axes(path, &header.shape)?;
        super::reader::check_frame(path, &limits, size, header.dtype)?;
        let per = (size.0 as u128) * (size.1 as u128) * header.dtype.size() as u128;
        let bytes = per * frames as u128;
        let available = file_len.saturating_sub(header.data_offset) as u128;
        if available < bytes {
            return Err(Error::Truncated {
                path: path.to_path_buf(),
                offset: header.data_offset,
                needed: bytes.min(u64::MAX as u128) as u64,
                available: available as u64,
            });
        }
        if available > bytes {
            return Err(fmt_err(
                path,
                header.data_offset + bytes as u64,
                format!("{} bytes of trailing data after the array", available - bytes),
            ));
        }
        let per = usize::try_from(per).map_err(|_| fmt_err(path, 8, "one frame does not fit in memory"))?;
        let batched = header.fortran_order && frames > 1;
        let buf = if batched { Vec::new() } else { vec![0u8; per] };
        let info =
            StreamInfo { path: path.to_path_buf(), format: "NPY", frames, frame_size: size, dtype: header.dtype };
        Ok(Self {
            file: std::io::BufReader::with_capacity(1 << 20, f),
            header,
            info,
            policy,
            next: 0,
            buf,
            batch: None,
            batch_bytes: FORTRAN_BATCH_BYTES,
        })
    }

    /// Frames in the file.
    pub fn frames(&self) -> usize {
        self.info.frames
    }

    /// `(n_alines, depth)` of every frame.
    pub fn frame_size(&self) -> (usize, usize) {
        self.info.frame_size
    }

    /// Holds at most `bytes` of a Fortran-order stream at once instead of
    /// [`FORTRAN_BATCH_BYTES`] (at least one frame); C-order streams are not affected.
    pub fn with_fortran_batch(mut self, bytes: usize) -> Self {
        self.batch_bytes = bytes;
        self.batch = None;
        self
    }

    /// Frame `k` of a Fortran-order stream, from the batch that holds it (read when needed).
    fn fortran_frame(&mut self, k: usize) -> Result<ndarray::Array2<f32>> {
        let (a, d) = self.info.frame_size;
        let n = self.info.frames;
        let size = self.header.dtype.size();
        let (start, len) = match self.batch {
            Some((s, l)) if (s..s + l).contains(&k) => (s, l),
            _ => {
                let len = (self.batch_bytes / (a * d * size)).clamp(1, n - k);
                self.buf.resize(len * a * d * size, 0);
                // On disk the array is C-order (depth, A-line, frame): for every sample
                // (j, i) the batch's frames are one contiguous run.
                let file = self.file.get_mut();
                for col in 0..a * d {
                    let at = self.header.data_offset + ((col * n + k) * size) as u64;
                    read_exact_at(file, &mut self.buf[col * len * size..(col + 1) * len * size], at)
                        .map_err(|e| Error::io(&self.info.path, e))?;
                }
                self.batch = Some((k, len));
                (k, len)
            }
        };
        let b = k - start;
        let run = len * size;
        let mut one = vec![0u8; a * d * size];
        for col in 0..a * d {
            let src = col * run + b * size;
            one[col * size..(col + 1) * size].copy_from_slice(&self.buf[src..src + size]);
        }
        // `one` is the frame in (depth, A-line) order.
        let data = decode_elements(&one, self.header.dtype, self.header.endian, &[d, a]).into_f32().reversed_axes();
        Ok(data.into_dimensionality::<ndarray::Ix2>().expect("decoded as 2-D").as_standard_layout().into_owned())
    }
}

#[cfg(unix)]
fn read_exact_at(file: &File, buf: &mut [u8], at: u64) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::read_exact_at(file, buf, at)
}

#[cfg(not(unix))]
fn read_exact_at(mut file: &File, buf: &mut [u8], at: u64) -> std::io::Result<()> {
    use std::io::Seek;
    file.seek(std::io::SeekFrom::Start(at))?;
    file.read_exact(buf)
}

impl FrameReader for NpyReader {
    fn info(&self) -> &StreamInfo {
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
        let (a, d) = self.info.frame_size;
        let data = if self.header.fortran_order && self.info.frames > 1 {
            self.fortran_frame(k)?
        } else {
            self.file.read_exact(&mut self.buf).map_err(|e| Error::io(&self.info.path, e))?;
            let h = &self.header;
            let data = if h.fortran_order {
                // A single frame in Fortran order.
                decode_elements(&self.buf, h.dtype, h.endian, &[d, a]).into_f32().reversed_axes()
            } else {
                decode_elements(&self.buf, h.dtype, h.endian, &[a, d]).into_f32()
            };
            data.into_dimensionality::<ndarray::Ix2>().expect("decoded as 2-D")
        };
        self.next += 1;
        super::reader::checked_frame(&self.info.path, k, data, self.policy).map(Some)
    }
}
