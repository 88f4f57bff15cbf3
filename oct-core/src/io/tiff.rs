//! Multi-page TIFF stacks of grey images (u8, u16, f32), as Fiji / ImageJ and most
//! acquisition software write them: one page per frame, rows = A-lines, columns = depth.
//! Reading goes through the `tiff` crate (any byte order, strips or tiles, uncompressed,
//! LZW, Deflate or PackBits); page sizes are checked against [`ReadLimits`] before each
//! page is decoded.

use std::fs::File;
use std::io::BufReader;
use std::path::Path;

use ::tiff::ColorType;
use ::tiff::decoder::{Decoder, DecodingResult, Limits};
use ::tiff::encoder::{TiffEncoder, colortype};
use ndarray::{ArrayD, ArrayView3, IxDyn};

use super::{ArrayData, DType, Element, ReadLimits, SliceRef, WriteMode, write_file};
use crate::{Error, Result};

/// Most pages accepted in one stack.
pub const MAX_PAGES: usize = 1 << 20;

fn fmt_err(path: &Path, reason: impl Into<String>) -> Error {
    Error::Format { format: "TIFF", path: path.to_path_buf(), offset: 0, reason: reason.into() }
}

/// Reads a TIFF stack into `(pages, height, width)` with default limits.
pub fn read(path: impl AsRef<Path>) -> Result<ArrayData> {
    read_with_limits(path, ReadLimits::default())
}

/// Reads a TIFF stack into `(pages, height, width)`; every page must have the same size
/// and element type. A single page gives a 3-D array with one page.
pub fn read_with_limits(path: impl AsRef<Path>, limits: ReadLimits) -> Result<ArrayData> {
    let path = path.as_ref();
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let file_len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let tl = {
        let mut l = Limits::default();
        l.decoding_buffer_size = limits.max_bytes.min(usize::MAX as u64) as usize;
        l
    };
    let mut dec = Decoder::new(BufReader::new(file))
        .map_err(|e| fmt_err(path, format!("not a readable TIFF: {e}")))?
        .with_limits(tl);
    let mut first: Option<(u32, u32, DType)> = None;
    let mut raw: Vec<DecodingResult> = Vec::new();
    let mut total: u128 = 0;
    loop {
        let page = raw.len();
        let (w, h) = dec.dimensions().map_err(|e| fmt_err(path, format!("page {page}: {e}")))?;
        let ct = dec.colortype().map_err(|e| fmt_err(path, format!("page {page}: {e}")))?;
        let dtype = match ct {
            ColorType::Gray(8) => DType::U8,
            ColorType::Gray(16) => DType::U16,
            ColorType::Gray(32) => DType::F32,
            other => {
                return Err(Error::DType {
                    path: path.to_path_buf(),
                    found: format!("{other:?} on page {page}"),
                    expected: "single-channel grey u8, u16 or f32 pages".into(),
                });
            }
        };
        match first {
            None => first = Some((w, h, dtype)),
            Some((w0, h0, d0)) if (w0, h0, d0) != (w, h, dtype) => {
                return Err(fmt_err(
                    path,
                    format!("page {page} is {w}x{h} {dtype}, page 0 is {w0}x{h0} {d0}: a stack needs equal pages"),
                ));
            }
            _ => {}
        }
        let page_bytes = w as u128 * h as u128 * dtype.size() as u128;
        total += page_bytes;
        if total > limits.max_bytes as u128 {
            return Err(Error::TooLarge { path: path.to_path_buf(), claimed: total, limit: limits.max_bytes });
        }
        // Uncompressed data cannot be larger than the file; compressed data is bounded by
        // the decoder's limit. Refuse an uncompressed page the file cannot hold.
        if page_bytes > (file_len as u128).saturating_mul(1024) {
            return Err(Error::Truncated {
                path: path.to_path_buf(),
                offset: 0,
                needed: page_bytes as u64,
                available: file_len,
            });
        }
        let img = dec.read_image().map_err(|e| fmt_err(path, format!("page {page}: {e}")))?;
        let ok = match (&img, dtype) {
            (DecodingResult::U8(v), DType::U8) => v.len() as u128 == page_bytes,
            (DecodingResult::U16(v), DType::U16) => v.len() as u128 * 2 == page_bytes,
            (DecodingResult::F32(v), DType::F32) => v.len() as u128 * 4 == page_bytes,
            _ => false,
        };
        if !ok {
            return Err(Error::DType {
                path: path.to_path_buf(),
                found: format!("page {page} decodes to an unexpected sample format"),
                expected: "unsigned integer u8/u16 or IEEE float f32 samples".into(),
            });
        }
        raw.push(img);
        if !dec.more_images() {
            break;
        }
        if raw.len() >= MAX_PAGES {
            return Err(fmt_err(path, format!("more than {MAX_PAGES} pages")));
        }
        dec.next_image().map_err(|e| fmt_err(path, format!("page {}: {e}", raw.len())))?;
    }
    let (w, h, dtype) = first.expect("at least one page was read");
    let shape = IxDyn(&[raw.len(), h as usize, w as usize]);
    Ok(match dtype {
        DType::U8 => ArrayData::U8(
            ArrayD::from_shape_vec(
                shape,
                flatten(raw, |r| match r {
                    DecodingResult::U8(v) => v,
                    _ => unreachable!(),
                }),
            )
            .expect("sizes checked"),
        ),
        DType::U16 => ArrayData::U16(
            ArrayD::from_shape_vec(
                shape,
                flatten(raw, |r| match r {
                    DecodingResult::U16(v) => v,
                    _ => unreachable!(),
                }),
            )
            .expect("sizes checked"),
        ),
        DType::F32 => ArrayData::F32(
            ArrayD::from_shape_vec(
                shape,
                flatten(raw, |r| match r {
                    DecodingResult::F32(v) => v,
                    _ => unreachable!(),
                }),
            )
            .expect("sizes checked"),
        ),
    })
}

fn flatten<T>(pages: Vec<DecodingResult>, f: impl Fn(DecodingResult) -> Vec<T>) -> Vec<T> {
    let mut out = Vec::new();
    for p in pages {
        out.extend(f(p));
    }
    out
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
        let mut enc = TiffEncoder::new(out).map_err(|e| fmt_err(path, e.to_string()))?;
        for page in stack.outer_iter() {
            let page = page.as_standard_layout();
            let data = page.as_slice().expect("standard layout");
            let r = match T::slice_ref(data) {
                SliceRef::U8(d) => enc.write_image::<colortype::Gray8>(w as u32, h as u32, d),
                SliceRef::U16(d) => enc.write_image::<colortype::Gray16>(w as u32, h as u32, d),
                SliceRef::F32(d) => enc.write_image::<colortype::Gray32Float>(w as u32, h as u32, d),
            };
            r.map_err(|e| fmt_err(path, format!("encoding failed: {e}")))?;
        }
        Ok(())
    })
}
