//! Multi-page TIFF stacks of grey images (u8, u16, f32), as Fiji / ImageJ and most
//! acquisition software write them: one page per frame, rows = A-lines, columns = depth.
//! Reading goes through the `tiff` crate (any byte order, strips or tiles, uncompressed,
//! LZW, Deflate or PackBits); the whole stack's size is checked against [`ReadLimits`]
//! before any page is decoded.

use std::io::BufReader;
use std::path::Path;

use ::tiff::ColorType;
use ::tiff::decoder::{Decoder, DecodingResult, Limits};
use ::tiff::encoder::{Rational, TiffEncoder, colortype};
use ::tiff::tags::{ResolutionUnit, Tag};
use ndarray::{ArrayD, ArrayView3, IxDyn};

use super::{ArrayData, DType, Element, ReadLimits, SliceRef, WriteMode, open_regular, write_file};
use crate::{Error, Result};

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
    let (file, file_len) = open_regular(path)?;
    let tl = {
        let mut l = Limits::default();
        l.decoding_buffer_size = limits.max_bytes.min(usize::MAX as u64) as usize;
        l
    };
    let mut dec = Decoder::new(BufReader::new(file))
        .map_err(|e| fmt_err(path, 0, format!("not a readable TIFF: {e}")))?
        .with_limits(tl);
    // Pass 1: page directories only.
    let (w, h, dtype) = page_format(&mut dec, path, 0)?;
    let mut pages = 1usize;
    while dec.more_images() {
        if pages >= limits.max_pages {
            return Err(fmt_err(
                path,
                ifd_offset(&mut dec),
                format!("more than {} pages (raise `ReadLimits::max_pages` to read it)", limits.max_pages),
            ));
        }
        dec.next_image().map_err(|e| fmt_err(path, ifd_offset(&mut dec), format!("page {pages}: {e}")))?;
        let got = page_format(&mut dec, path, pages)?;
        if got != (w, h, dtype) {
            let (w1, h1, d1) = got;
            return Err(fmt_err(
                path,
                ifd_offset(&mut dec),
                format!("page {pages} is {w1}x{h1} {d1}, page 0 is {w}x{h} {dtype}: a stack needs equal pages"),
            ));
        }
        pages += 1;
    }
    let page_elems = w as u128 * h as u128;
    limits.check_array(
        path,
        &format!("the {pages}-page stack of {w}x{h} {dtype} pages"),
        page_elems * pages as u128,
    )?;
    // Uncompressed data cannot be larger than the file, and no codec here expands more
    // than about 1000 times: refuse a page the file cannot hold.
    let page_bytes = page_elems * dtype.size() as u128;
    if page_bytes > (file_len as u128).saturating_mul(1024) {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            offset: 0,
            needed: page_bytes as u64,
            available: file_len,
        });
    }
    // Pass 2: decode every page into one buffer of the final size.
    let total = page_elems as usize * pages;
    let mut out = match dtype {
        DType::U8 => Out::U8(Vec::with_capacity(total)),
        DType::U16 => Out::U16(Vec::with_capacity(total)),
        DType::F32 => Out::F32(Vec::with_capacity(total)),
    };
    let mut buf = DecodingResult::U8(Vec::new());
    for page in 0..pages {
        dec.seek_to_image(page).map_err(|e| fmt_err(path, ifd_offset(&mut dec), format!("page {page}: {e}")))?;
        let at = ifd_offset(&mut dec);
        dec.read_image_to_buffer(&mut buf).map_err(|e| fmt_err(path, at, format!("page {page}: {e}")))?;
        let ok = match (&mut out, &buf) {
            (Out::U8(o), DecodingResult::U8(v)) if v.len() as u128 == page_elems => {
                o.extend_from_slice(v);
                true
            }
            (Out::U16(o), DecodingResult::U16(v)) if v.len() as u128 == page_elems => {
                o.extend_from_slice(v);
                true
            }
            (Out::F32(o), DecodingResult::F32(v)) if v.len() as u128 == page_elems => {
                o.extend_from_slice(v);
                true
            }
            _ => false,
        };
        if !ok {
            return Err(Error::DType {
                path: path.to_path_buf(),
                found: format!("page {page} (directory at byte {at}) decodes to an unexpected sample format or size"),
                expected: "unsigned integer u8/u16 or IEEE float f32 samples, one per pixel".into(),
            });
        }
    }
    let shape = IxDyn(&[pages, h as usize, w as usize]);
    Ok(match out {
        Out::U8(v) => ArrayData::U8(ArrayD::from_shape_vec(shape, v).expect("sizes checked")),
        Out::U16(v) => ArrayData::U16(ArrayD::from_shape_vec(shape, v).expect("sizes checked")),
        Out::F32(v) => ArrayData::F32(ArrayD::from_shape_vec(shape, v).expect("sizes checked")),
    })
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
