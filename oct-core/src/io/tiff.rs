//! Multi-page TIFF stacks of grey images (u8, u16, f32), as Fiji / ImageJ and most
//! acquisition software write them: one page per frame, rows = A-lines, columns = depth.
//! Reading goes through the `tiff` crate (any byte order, strips or tiles, uncompressed,
//! LZW, Deflate or PackBits); the whole stack's size is checked against [`ReadLimits`]
//! before any page is decoded.

use std::io::BufReader;
use std::path::Path;

use ::tiff::ColorType;
use ::tiff::decoder::{Decoder, DecodingResult, Limits};
use ::tiff::encoder::{TiffEncoder, colortype};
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
