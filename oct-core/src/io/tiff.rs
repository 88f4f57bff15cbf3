//! Multi-page TIFF stacks of grey images (u8, u16, f32), as Fiji / ImageJ and most
//! acquisition software write them: one page per frame, rows = A-lines, columns = depth.
//! Reading goes through the `tiff` crate (any byte order, strips or tiles, uncompressed,
//! LZW, Deflate or PackBits); the whole stack's size is checked against [`ReadLimits`]
//! before any page is decoded.

use std::fs::File;
use std::io::BufReader;
use std::path::Path;

use ::tiff::ColorType;
use ::tiff::decoder::{Decoder, DecodingResult, Limits};
use ::tiff::encoder::{Rational, TiffEncoder, colortype};
use ::tiff::tags::{ResolutionUnit, Tag};
use ndarray::{Array2, ArrayD, ArrayView3, IxDyn};

use super::{
    ArrayData, DType, Element, FrameReader, ReadLimits, SliceRef, StreamInfo, WriteMode, open_regular, write_file,
};
use crate::{Error, NonFinitePolicy, Result};

fn fmt_err(path: &Path, offset: u64, reason: impl Into<String>) -> Error {
    Error::Format { format: "TIFF", path: path.to_path_buf(), offset, reason: reason.into() }
}

/// Reads a TIFF stack into `(pages, height, width)` with default limits.
pub fn read(path: impl AsRef<Path>) -> Result<ArrayData> {
    read_with_limits(path, ReadLimits::default())
}

/// Where page `page`'s directory (IFD) starts, for error messages.
fn ifd_offset<R: std::io::Read + std::io::Seek>(dec: &mut Decoder<R>) -> u64 {
    dec.ifd_pointer().map_or(0, |p| p.0)
}

/// Reads a TIFF stack into `(pages, height, width)`; every page must have the same size
/// and element type. A single page gives a 3-D array with one page.
///
/// The whole stack is budgeted before any pixel is decoded: a first pass walks the page
/// directories (at most [`ReadLimits::max_pages`]) and checks the pages' total element
/// count against [`ReadLimits::max_bytes`], so pages that share one strip cannot multiply
/// a small file into a huge array. Errors name the page and the byte offset of its
/// directory.
pub fn read_with_limits(path: impl AsRef<Path>, limits: ReadLimits) -> Result<ArrayData> {
    let path = path.as_ref();
    let (mut dec, file_len) = open_decoder(path, &limits)?;
    let Pages { w, h, dtype, pages } = scan_pages(&mut dec, path, &limits)?;
    let page_elems = w as u128 * h as u128;
    limits.check_array(
        path,
        &format!("the {pages}-page stack of {w}x{h} {dtype} pages"),
        page_elems * pages as u128,
    )?;
    check_page_fits(path, page_elems * dtype.size() as u128, file_len)?;
    // Pass 2: decode every page into one buffer of the final size.
    let total = page_elems as usize * pages;
    let mut out = match dtype {
        DType::U8 => Out::U8(Vec::with_capacity(total)),
        DType::U16 => Out::U16(Vec::with_capacity(total)),
        DType::F32 => Out::F32(Vec::with_capacity(total)),
    };
    let mut buf = DecodingResult::U8(Vec::new());
    for page in 0..pages {
        decode_page(&mut dec, path, page, page_elems, file_len, &mut buf)?;
        match (&mut out, &buf) {
            (Out::U8(o), DecodingResult::U8(v)) => o.extend_from_slice(v),
            (Out::U16(o), DecodingResult::U16(v)) => o.extend_from_slice(v),
            (Out::F32(o), DecodingResult::F32(v)) => o.extend_from_slice(v),
            _ => unreachable!("decode_page checks the sample format"),
        }
    }
    let shape = IxDyn(&[pages, h as usize, w as usize]);
    Ok(match out {
        Out::U8(v) => ArrayData::U8(ArrayD::from_shape_vec(shape, v).expect("sizes checked")),
        Out::U16(v) => ArrayData::U16(ArrayD::from_shape_vec(shape, v).expect("sizes checked")),
        Out::F32(v) => ArrayData::F32(ArrayD::from_shape_vec(shape, v).expect("sizes checked")),
    })
}

/// A decoder over `path` whose buffers `limits.max_bytes` bounds, and the file's length.
fn open_decoder(path: &Path, limits: &ReadLimits) -> Result<(Decoder<BufReader<File>>, u64)> {
    let (file, file_len) = open_regular(path)?;
    let tl = {
        let mut l = Limits::default();
        l.decoding_buffer_size = limits.max_bytes.min(usize::MAX as u64) as usize;
        l
    };
    let dec = Decoder::new(BufReader::new(file))
        .map_err(|e| fmt_err(path, 0, format!("not a readable TIFF: {e}")))?
        .with_limits(tl);
    Ok((dec, file_len))
}

/// The stack's page format and page count.
struct Pages {
    w: u32,
    h: u32,
    dtype: DType,
    pages: usize,
}

/// Pass 1: walks the page directories only (at most [`ReadLimits::max_pages`]), checking
/// that every page has page 0's size and element type.
fn scan_pages(dec: &mut Decoder<BufReader<File>>, path: &Path, limits: &ReadLimits) -> Result<Pages> {
    let (w, h, dtype) = page_format(dec, path, 0)?;
    let mut pages = 1usize;
    while dec.more_images() {
        if pages >= limits.max_pages {
            return Err(fmt_err(
                path,
                ifd_offset(dec),
                format!("more than {} pages (raise `ReadLimits::max_pages` to read it)", limits.max_pages),
            ));
        }
        dec.next_image().map_err(|e| fmt_err(path, ifd_offset(dec), format!("page {pages}: {e}")))?;
        let got = page_format(dec, path, pages)?;
        if got != (w, h, dtype) {
            let (w1, h1, d1) = got;
            return Err(fmt_err(
                path,
                ifd_offset(dec),
                format!("page {pages} is {w1}x{h1} {d1}, page 0 is {w}x{h} {dtype}: a stack needs equal pages"),
            ));
        }
        pages += 1;
    }
    Ok(Pages { w, h, dtype, pages })
}

/// Uncompressed data cannot be larger than the file, and no codec here expands more than
/// about 1000 times: refuses a page the file cannot hold.
fn check_page_fits(path: &Path, page_bytes: u128, file_len: u64) -> Result<()> {
    if page_bytes > (file_len as u128).saturating_mul(1024) {
        return Err(fmt_err(
            path,
            0,
            format!(
                "a page needs {page_bytes} bytes decoded, more than 1024 times the {file_len}-byte file: \
                 no TIFF codec expands that much (a compression bomb or a damaged header)"
            ),
        ));
    }
    Ok(())
}

/// Decodes page `page` into `buf`, checking that it holds `page_elems` samples of one
/// supported type.
fn decode_page(
    dec: &mut Decoder<BufReader<File>>,
    path: &Path,
    page: usize,
    page_elems: u128,
    file_len: u64,
    buf: &mut DecodingResult,
) -> Result<()> {
    dec.seek_to_image(page).map_err(|e| fmt_err(path, ifd_offset(dec), format!("page {page}: {e}")))?;
    let at = ifd_offset(dec);
    check_byte_counts(dec, path, page, page_elems, file_len)?;
    dec.read_image_to_buffer(buf).map_err(|e| fmt_err(path, at, format!("page {page}: {e}")))?;
    let len = match buf {
        DecodingResult::U8(v) => Some(v.len()),
        DecodingResult::U16(v) => Some(v.len()),
        DecodingResult::F32(v) => Some(v.len()),
        _ => None,
    };
    if len.map(|l| l as u128) != Some(page_elems) {
        return Err(Error::DType {
            path: path.to_path_buf(),
            found: format!("page {page} (directory at byte {at}) decodes to an unexpected sample format or size"),
            expected: "unsigned integer u8/u16 or IEEE float f32 samples, one per pixel".into(),
        });
    }
    Ok(())
}

/// Every strip (or tile) must lie inside the file, so a cut file is refused rather than
/// decoded from what is left; and an uncompressed page's strips must hold the whole page:
/// a file whose byte counts claim less is refused naming the page, instead of being read
/// past what it declares.
fn check_byte_counts(
    dec: &mut Decoder<BufReader<File>>,
    path: &Path,
    page: usize,
    page_elems: u128,
    file_len: u64,
) -> Result<()> {
    let at = ifd_offset(dec);
    let err = |e: ::tiff::TiffError| fmt_err(path, at, format!("page {page}: {e}"));
    let (offsets, counts) = match dec.find_tag_unsigned_vec::<u64>(Tag::StripOffsets).map_err(err)? {
        Some(o) => (o, dec.find_tag_unsigned_vec::<u64>(Tag::StripByteCounts).map_err(err)?.unwrap_or_default()),
        None => (
            dec.find_tag_unsigned_vec::<u64>(Tag::TileOffsets).map_err(err)?.unwrap_or_default(),
            dec.find_tag_unsigned_vec::<u64>(Tag::TileByteCounts).map_err(err)?.unwrap_or_default(),
        ),
    };
    if let Some((k, (o, c))) = offsets
        .iter()
        .zip(&counts)
        .enumerate()
        .find(|(_, (o, c))| u128::from(**o) + u128::from(**c) > u128::from(file_len))
    {
        return Err(fmt_err(
            path,
            *o,
            format!("page {page}: strip / tile {k} ends at byte {}, past the file's end ({file_len} bytes)", o + c),
        ));
    }
    let compression = dec.find_tag_unsigned::<u64>(Tag::Compression).map_err(err)?.unwrap_or(1);
    if compression != 1 {
        return Ok(());
    }
    let bits = dec.find_tag_unsigned_vec::<u64>(Tag::BitsPerSample).map_err(err)?.unwrap_or_else(|| vec![1]);
    let need = page_elems * u128::from(bits.first().copied().unwrap_or(1)).div_ceil(8);
    let have: u128 = counts.iter().map(|&c| u128::from(c)).sum();
    if have < need {
        return Err(fmt_err(
            path,
            at,
            format!(
                "page {page}: its strips / tiles declare {have} bytes, but an uncompressed page of {page_elems} samples needs {need}"
            ),
        ));
    }
    Ok(())
}

/// Reads a TIFF stack page by page: memory is one page, however many pages there are. The
/// page directories are walked (and checked for equal pages) when it opens, so the frame
/// count and size are known before the first frame. Page rows are A-lines, columns depth;
/// integers keep their values.
pub struct TiffReader {
    dec: Decoder<BufReader<File>>,
    file_len: u64,
    info: StreamInfo,
    policy: NonFinitePolicy,
    next: usize,
    buf: DecodingResult,
}

impl std::fmt::Debug for TiffReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TiffReader").field("info", &self.info).field("next", &self.next).finish()
    }
}

impl TiffReader {
    /// Opens `path` with default limits, refusing non-finite samples.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_with(path, NonFinitePolicy::Reject, ReadLimits::default())
    }

    /// Opens `path`; `limits` bounds one page and the page count, not the stack's size.
    pub fn open_with(path: impl AsRef<Path>, policy: NonFinitePolicy, limits: ReadLimits) -> Result<Self> {
        let path = path.as_ref();
        let (mut dec, file_len) = open_decoder(path, &limits)?;
        let Pages { w, h, dtype, pages } = scan_pages(&mut dec, path, &limits)?;
        let size = (h as usize, w as usize);
        super::reader::check_frame(path, &limits, size, dtype)?;
        check_page_fits(path, w as u128 * h as u128 * dtype.size() as u128, file_len)?;
        let info = StreamInfo { path: path.to_path_buf(), format: "TIFF", frames: pages, frame_size: size, dtype };
        Ok(Self { dec, file_len, info, policy, next: 0, buf: DecodingResult::U8(Vec::new()) })
    }
}

impl FrameReader for TiffReader {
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
        let (h, w) = self.info.frame_size;
        decode_page(&mut self.dec, &self.info.path, k, h as u128 * w as u128, self.file_len, &mut self.buf)?;
        let v: Vec<f32> = match &self.buf {
            DecodingResult::U8(v) => v.iter().map(|&x| f32::from(x)).collect(),
            DecodingResult::U16(v) => v.iter().map(|&x| f32::from(x)).collect(),
            DecodingResult::F32(v) => v.clone(),
            _ => unreachable!("decode_page checks the sample format"),
        };
        self.next += 1;
        let data = Array2::from_shape_vec((h, w), v).expect("size checked by decode_page");
        super::reader::checked_frame(&self.info.path, k, data, self.policy).map(Some)
    }
}

enum Out {
    U8(Vec<u8>),
    U16(Vec<u16>),
    F32(Vec<f32>),
}

/// Size and element type of the current page.
fn page_format<R: std::io::Read + std::io::Seek>(
    dec: &mut Decoder<R>,
    path: &Path,
    page: usize,
) -> Result<(u32, u32, DType)> {
    let at = ifd_offset(dec);
    let (w, h) = dec.dimensions().map_err(|e| fmt_err(path, at, format!("page {page}: {e}")))?;
    let ct = dec.colortype().map_err(|e| fmt_err(path, at, format!("page {page}: {e}")))?;
    let dtype = match ct {
        ColorType::Gray(8) => DType::U8,
        ColorType::Gray(16) => DType::U16,
        ColorType::Gray(32) => DType::F32,
        other => {
            return Err(Error::DType {
                path: path.to_path_buf(),
                found: format!("{other:?} on page {page} (directory at byte {at})"),
                expected: "single-channel grey u8, u16 or f32 pages".into(),
            });
        }
    };
    Ok((w, h, dtype))
}

/// Writes a `(pages, height, width)` stack as an uncompressed multi-page TIFF (one page
/// per frame), which Fiji opens as a stack with the same shape and type.
pub fn write<T: Element>(path: impl AsRef<Path>, stack: ArrayView3<'_, T>, mode: WriteMode) -> Result<()> {
    let path = path.as_ref();
    let (n, h, w) = stack.dim();
    if n == 0 || h == 0 || w == 0 {
        return Err(Error::Empty { what: "TIFF stack", shape: vec![n, h, w] });
    }
    if h > u32::MAX as usize || w > u32::MAX as usize {
        return Err(Error::param("TIFF page size", format!("{w}x{h}"), "exceeds u32"));
    }
    write_file(path, mode, |out| {
        let mut enc = TiffEncoder::new(out).map_err(|e| fmt_err(path, 0, e.to_string()))?;
        for page in stack.outer_iter() {
            let page = page.as_standard_layout();
            let data = page.as_slice().expect("standard layout");
            let r = match T::slice_ref(data) {
                SliceRef::U8(d) => enc.write_image::<colortype::Gray8>(w as u32, h as u32, d),
                SliceRef::U16(d) => enc.write_image::<colortype::Gray16>(w as u32, h as u32, d),
                SliceRef::F32(d) => enc.write_image::<colortype::Gray32Float>(w as u32, h as u32, d),
            };
            r.map_err(|e| fmt_err(path, 0, format!("encoding failed: {e}")))?;
        }
        Ok(())
    })
}

/// Writes a TIFF stack page by page, so a long stream never has to be held in memory: one
/// uncompressed page per frame, as [`write()`] and (with units) [`write_imagej`] write them,
/// except that a float stack's display range is not recorded (it needs every page first).
///
/// The file is created (under `mode`'s rules) when the writer is made and is complete only
/// after [`StackWriter::finish`], which checks that every promised page was written; a
/// writer dropped before that removes its file. Classic TIFF addresses 4 GiB: a larger
/// stack is refused when the writer is made (write NPY instead).
///
/// ```
/// use ndarray::Array2;
/// use oct_core::io::{WriteMode, tiff};
/// let dir = tempfile::tempdir()?;
/// let path = dir.path().join("stack.tif");
/// let mut w = tiff::StackWriter::<u8>::create(&path, 3, (4, 5), None, WriteMode::CreateNew)?;
/// for k in 0..3 {
///     w.write(Array2::from_elem((4, 5), k as u8).view())?;
/// }
/// w.finish()?;
/// assert_eq!(tiff::read(&path)?.shape(), &[3, 4, 5]);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct StackWriter<T: Element> {
    path: std::path::PathBuf,
    shared: std::sync::Arc<std::sync::Mutex<Option<super::AtomicFile>>>,
    enc: Option<TiffEncoder<SharedFile>>,
    frames: usize,
    size: (usize, usize),
    written: usize,
    meta: Option<(ImageJMeta, String)>,
    _t: std::marker::PhantomData<T>,
}

impl<T: Element> std::fmt::Debug for StackWriter<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StackWriter").field("path", &self.path).field("written", &self.written).finish()
    }
}

/// The file a [`TiffEncoder`] writes through, shared with the writer that finishes it.
struct SharedFile(std::sync::Arc<std::sync::Mutex<Option<super::AtomicFile>>>);

impl SharedFile {
    fn with<R>(&self, f: impl FnOnce(&mut std::io::BufWriter<File>) -> std::io::Result<R>) -> std::io::Result<R> {
        let mut g = self.0.lock().map_err(|_| std::io::Error::other("TIFF writer poisoned"))?;
        let file = g.as_mut().ok_or_else(|| std::io::Error::other("TIFF writer closed"))?;
        f(file.writer())
    }
}

impl std::io::Write for SharedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.with(|w| w.write(buf))
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.with(|w| w.flush())
    }
}

impl std::io::Seek for SharedFile {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.with(|w| w.seek(pos))
    }
}

/// The largest stack [`StackWriter`] writes: classic TIFF's 32-bit offsets, less room for
/// the page directories.
const MAX_CLASSIC_BYTES: u128 = (u32::MAX as u128) - (64 << 20);

impl<T: Element> StackWriter<T> {
    /// Creates `path` for `frames` pages of `(rows, cols)` (A-lines x depth), with Fiji units
    /// when `meta` is given.
    pub fn create(
        path: impl AsRef<Path>,
        frames: usize,
        (rows, cols): (usize, usize),
        meta: Option<&ImageJMeta>,
        mode: WriteMode,
    ) -> Result<Self> {
        let path = path.as_ref();
        if frames == 0 || rows == 0 || cols == 0 {
            return Err(Error::Empty { what: "TIFF stack", shape: vec![frames, rows, cols] });
        }
        if rows > u32::MAX as usize || cols > u32::MAX as usize {
            return Err(Error::param("TIFF page size", format!("{cols}x{rows}"), "exceeds u32"));
        }
        let bytes = frames as u128 * rows as u128 * cols as u128 * T::DTYPE.size() as u128;
        if bytes > MAX_CLASSIC_BYTES {
            return Err(Error::param(
                "TIFF stack",
                format!("{frames} x {rows} x {cols} {} ({bytes} bytes)", T::DTYPE),
                "at most 4 GiB in a classic TIFF: write .npy for longer streams",
            ));
        }
        if let Some(m) = meta {
            m.check()?;
        }
        let shared = std::sync::Arc::new(std::sync::Mutex::new(Some(super::AtomicFile::create(path, mode)?)));
        let enc = TiffEncoder::new(SharedFile(shared.clone())).map_err(|e| fmt_err(path, 0, e.to_string()))?;
        Ok(Self {
            path: path.to_path_buf(),
            shared,
            enc: Some(enc),
            frames,
            size: (rows, cols),
            written: 0,
            meta: meta.map(|m| (m.clone(), m.description(frames, None))),
            _t: std::marker::PhantomData,
        })
    }

    /// Pages written so far.
    pub fn written(&self) -> usize {
        self.written
    }

    /// Appends one page `(rows, cols)`.
    pub fn write(&mut self, page: ndarray::ArrayView2<'_, T>) -> Result<()> {
        let path = &self.path;
        if page.dim() != self.size {
            return Err(Error::ShapeMismatch {
                what: "TIFF page (rows x columns)",
                expected: vec![self.size.0, self.size.1],
                got: vec![page.nrows(), page.ncols()],
            });
        }
        if self.written >= self.frames {
            return Err(Error::ShapeMismatch {
                what: "TIFF stack pages",
                expected: vec![self.frames],
                got: vec![self.written + 1],
            });
        }
        let k = self.written;
        let (h, w) = (self.size.0 as u32, self.size.1 as u32);
        let page = page.as_standard_layout();
        let data = page.as_slice().expect("standard layout");
        let enc = self.enc.as_mut().expect("open until finish");
        let err = |e: ::tiff::TiffError| fmt_err(path, 0, format!("encoding page {k} failed: {e}"));
        macro_rules! page {
            ($ct:ty, $d:expr) => {{
                match &self.meta {
                    None => enc.write_image::<$ct>(w, h, $d).map_err(err)?,
                    Some((m, description)) => {
                        let mut img = enc.new_image::<$ct>(w, h).map_err(err)?;
                        if k == 0 {
                            img.encoder().write_tag(Tag::ImageDescription, description.as_str()).map_err(err)?;
                        }
                        img.resolution_unit(ResolutionUnit::None);
                        img.x_resolution(per_unit(m.pixel_width));
                        img.y_resolution(per_unit(m.pixel_height));
                        img.write_data($d).map_err(err)?;
                    }
                }
            }};
        }
        match T::slice_ref(data) {
            SliceRef::U8(d) => page!(colortype::Gray8, d),
            SliceRef::U16(d) => page!(colortype::Gray16, d),
            SliceRef::F32(d) => page!(colortype::Gray32Float, d),
        }
        self.written += 1;
        Ok(())
    }

    /// Completes the file: every promised page must have been written.
    pub fn finish(mut self) -> Result<()> {
        if self.written != self.frames {
            return Err(Error::ShapeMismatch {
                what: "TIFF stack pages",
                expected: vec![self.frames],
                got: vec![self.written],
            });
        }
        drop(self.enc.take());
        let file = self.shared.lock().ok().and_then(|mut g| g.take());
        file.ok_or_else(|| fmt_err(&self.path, 0, "the TIFF writer lost its file"))?.finish()
    }
}

/// Physical units of a stack for Fiji / ImageJ: written into the first page's ImageJ
/// description (`unit=`, `finterval=`) and into every page's X / Y resolution, so that Fiji
/// shows the stack with real units, scale bars and frame times.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageJMeta {
    /// Size of one pixel along a row (a depth sample of a polar frame), in `unit`.
    pub pixel_width: f64,
    /// Size of one pixel down a column (one A-line of a polar frame; for polar frames an
    /// angle, so often left at 1), in `unit`.
    pub pixel_height: f64,
    /// Length unit, as ImageJ spells it: `"mm"`, `"micron"`, `"pixel"`.
    pub unit: String,
    /// Unit down the columns when it differs from `unit` (ImageJ's `yunit`; `"deg"` for
    /// the A-lines of a polar frame).
    pub y_unit: Option<String>,
    /// Seconds between frames, when known (ImageJ's frame interval).
    pub frame_interval_s: Option<f64>,
}

impl ImageJMeta {
    /// Square pixels of `size` `unit` each, no frame interval.
    pub fn square(size: f64, unit: impl Into<String>) -> Self {
        Self { pixel_width: size, pixel_height: size, unit: unit.into(), y_unit: None, frame_interval_s: None }
    }

    /// A polar frame's units: `sample_mm` millimetres per depth sample along a row, `360 /
    /// n_alines` degrees per A-line down the columns, and `frame_interval_s` between frames.
    pub fn polar(sample_mm: f64, n_alines: usize, frame_interval_s: Option<f64>) -> Self {
        Self {
            pixel_width: sample_mm,
            pixel_height: 360.0 / n_alines.max(1) as f64,
            unit: "mm".into(),
            y_unit: Some("deg".into()),
            frame_interval_s,
        }
    }

    fn check(&self) -> Result<()> {
        for (name, v) in [("pixel_width", self.pixel_width), ("pixel_height", self.pixel_height)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::param(name, v, "must be finite and > 0"));
            }
        }
        let word = |u: &str| !u.is_empty() && u.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '\\');
        if !word(&self.unit) {
            return Err(Error::param("unit", &self.unit, "a non-empty ASCII word such as mm, micron or pixel"));
        }
        if let Some(y) = self.y_unit.as_ref().filter(|y| !word(y)) {
            return Err(Error::param("y_unit", y, "a non-empty ASCII word such as deg or mm"));
        }
        if let Some(t) = self.frame_interval_s.filter(|t| !(t.is_finite() && *t > 0.0)) {
            return Err(Error::param("frame_interval_s", t, "must be finite and > 0"));
        }
        Ok(())
    }

    /// The ImageJ description for `n` frames (a time series, not a z-stack).
    fn description(&self, n: usize, range: Option<(f64, f64)>) -> String {
        let mut d = format!("ImageJ=1.11a\nimages={n}\nframes={n}\nunit={}\n", self.unit);
        if let Some(y) = &self.y_unit {
            d.push_str(&format!("yunit={y}\n"));
        }
        if let Some(t) = self.frame_interval_s {
            d.push_str(&format!("finterval={t}\n"));
        }
        if let Some((lo, hi)) = range {
            d.push_str(&format!("min={lo}\nmax={hi}\n"));
        }
        d.push_str("loop=false\n");
        d
    }
}

/// Pixels per unit as a TIFF rational (ImageJ reads `1 / resolution` as the pixel size).
fn per_unit(size: f64) -> Rational {
    let r = 1.0 / size;
    let d = (1_000_000.0f64).min(u32::MAX as f64 / r.max(1.0)).max(1.0);
    Rational { n: (r * d).round().clamp(1.0, u32::MAX as f64) as u32, d: d as u32 }
}

/// Writes a `(frames, height, width)` stack as [`write()`] does, with ImageJ metadata (see
/// [`ImageJMeta`]): Fiji opens it as a time series with the pixel size, unit and frame
/// interval set. Other readers see an ordinary multi-page TIFF.
pub fn write_imagej<T: Element>(
    path: impl AsRef<Path>,
    stack: ArrayView3<'_, T>,
    meta: &ImageJMeta,
    mode: WriteMode,
) -> Result<()> {
    let path = path.as_ref();
    meta.check()?;
    let (n, h, w) = stack.dim();
    if n == 0 || h == 0 || w == 0 {
        return Err(Error::Empty { what: "TIFF stack", shape: vec![n, h, w] });
    }
    if h > u32::MAX as usize || w > u32::MAX as usize {
        return Err(Error::param("TIFF page size", format!("{w}x{h}"), "exceeds u32"));
    }
    // Display range for float stacks (ImageJ otherwise shows 0..1 or its own guess).
    let range = match T::DTYPE {
        DType::F32 => {
            let mut lo = f64::INFINITY;
            let mut hi = f64::NEG_INFINITY;
            for page in stack.outer_iter() {
                let page = page.as_standard_layout();
                if let SliceRef::F32(d) = T::slice_ref(page.as_slice().expect("standard layout")) {
                    for &v in d.iter().filter(|v| v.is_finite()) {
                        lo = lo.min(v as f64);
                        hi = hi.max(v as f64);
                    }
                }
            }
            (lo < hi).then_some((lo, hi))
        }
        _ => None,
    };
    let description = meta.description(n, range);
    let (xres, yres) = (per_unit(meta.pixel_width), per_unit(meta.pixel_height));
    write_file(path, mode, |out| {
        let mut enc = TiffEncoder::new(out).map_err(|e| fmt_err(path, 0, e.to_string()))?;
        for (k, page) in stack.outer_iter().enumerate() {
            let page = page.as_standard_layout();
            let data = page.as_slice().expect("standard layout");
            let err = |e: ::tiff::TiffError| fmt_err(path, 0, format!("encoding page {k} failed: {e}"));
            macro_rules! page {
                ($ct:ty, $d:expr) => {{
                    let mut img = enc.new_image::<$ct>(w as u32, h as u32).map_err(err)?;
                    if k == 0 {
                        img.encoder().write_tag(Tag::ImageDescription, description.as_str()).map_err(err)?;
                    }
                    img.resolution_unit(ResolutionUnit::None);
                    img.x_resolution(xres.clone());
                    img.y_resolution(yres.clone());
                    img.write_data($d).map_err(err)?;
                }};
            }
            match T::slice_ref(data) {
                SliceRef::U8(d) => page!(colortype::Gray8, d),
                SliceRef::U16(d) => page!(colortype::Gray16, d),
                SliceRef::F32(d) => page!(colortype::Gray32Float, d),
            }
        }
        Ok(())
    })
}

/// The ImageJ metadata of a TIFF written by ImageJ, Fiji or [`write_imagej`]: the first
/// page's description (`unit`, `finterval`) and X / Y resolution. `None` when the file has
/// no ImageJ description.
pub fn read_imagej_meta(path: impl AsRef<Path>) -> Result<Option<ImageJMeta>> {
    let path = path.as_ref();
    let (file, _) = open_regular(path)?;
    let mut dec = Decoder::new(BufReader::new(file)).map_err(|e| fmt_err(path, 0, e.to_string()))?;
    let Ok(desc) = dec.get_tag_ascii_string(Tag::ImageDescription) else { return Ok(None) };
    if !desc.starts_with("ImageJ=") {
        return Ok(None);
    }
    let field = |key: &str| {
        desc.lines().find_map(|l| l.strip_prefix(key).and_then(|r| r.strip_prefix('=')).map(str::to_string))
    };
    let mut size = |tag: Tag| -> Option<f64> {
        let v = dec.find_tag(tag).ok()??;
        let r = v.into_u32_vec().ok()?;
        (r.len() == 2 && r[0] > 0 && r[1] > 0).then(|| r[1] as f64 / r[0] as f64)
    };
    let (pw, ph) = (size(Tag::XResolution).unwrap_or(1.0), size(Tag::YResolution).unwrap_or(1.0));
    Ok(Some(ImageJMeta {
        pixel_width: pw,
        pixel_height: ph,
        unit: field("unit").unwrap_or_else(|| "pixel".into()),
        y_unit: field("yunit"),
        frame_interval_s: field("finterval").and_then(|t| t.parse().ok()),
    }))
}
