//! PNG pictures of frames, Cartesian views and en-face images (8-bit grey or RGB).

use std::path::Path;

use ndarray::{Array2, ArrayView2, ArrayView3};

use super::{ReadLimits, WriteMode, open_regular, write_file};
use crate::display::DisplayMap;
use crate::{Error, Result};

fn png_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Png { path: path.to_path_buf(), reason: e.to_string() }
}

/// Reads a PNG as an 8-bit grey image (`rows x cols`): palettes are expanded, 16-bit
/// samples reduced to 8, colour converted to luminance (Rec. 601 weights) and alpha dropped.
/// The decoded picture may take at most [`ReadLimits::max_image_bytes`] (256 MiB by
/// default, checked from the header before any pixel is decoded); a larger picture gives
/// [`Error::TooLarge`], a truncated or malformed file [`Error::Png`].
///
/// ```
/// # let dir = std::env::temp_dir().join(format!("oct-core-doc-png-{}", std::process::id()));
/// # std::fs::create_dir_all(&dir)?;
/// use oct_core::io::{WriteMode, png};
/// let img = ndarray::Array2::from_shape_fn((3, 5), |(r, c)| (r * 50 + c) as u8);
/// let path = dir.join("grey.png");
/// png::write_gray(&path, img.view(), WriteMode::Overwrite)?;
/// assert_eq!(png::read_gray(&path)?, img);
/// # std::fs::remove_dir_all(&dir)?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn read_gray(path: impl AsRef<Path>) -> Result<Array2<u8>> {
    read_gray_with_limits(path, ReadLimits::default())
}

/// [`read_gray`] under `limits`.
pub fn read_gray_with_limits(path: impl AsRef<Path>, limits: ReadLimits) -> Result<Array2<u8>> {
    let path = path.as_ref();
    let (file, _) = open_regular(path)?;
    decode_gray_from(std::io::BufReader::new(file), path, limits)
}

/// Decodes PNG bytes held in memory (an image embedded in an annotation, say) like
/// [`read_gray`]; `origin` names them in errors.
pub fn decode_gray(bytes: &[u8], origin: impl AsRef<Path>) -> Result<Array2<u8>> {
    decode_gray_from(std::io::Cursor::new(bytes), origin.as_ref(), ReadLimits::default())
}

fn decode_gray_from<R: std::io::BufRead + std::io::Seek>(
    input: R,
    path: &Path,
    limits: ReadLimits,
) -> Result<Array2<u8>> {
    let cap = limits.max_image_bytes.min(usize::MAX as u64) as usize;
    let mut dec = ::png::Decoder::new_with_limits(input, ::png::Limits { bytes: cap });
    dec.set_transformations(::png::Transformations::normalize_to_color8());
    let mut reader = dec.read_info().map_err(|e| png_err(path, e))?;
    let (w, h) = {
        let info = reader.info();
        (info.width as u128, info.height as u128)
    };
    // The decoder's buffer (up to 4 bytes per pixel after the transformations) plus the
    // grey result, from the header alone, before anything is allocated.
    let need = w * h * 5;
    if need > limits.max_image_bytes as u128 {
        return Err(Error::TooLarge {
            path: path.to_path_buf(),
            what: format!("a {w}x{h} picture"),
            claimed: need,
            limit: limits.max_image_bytes,
            field: "max_image_bytes",
        });
    }
    let size = reader.output_buffer_size().ok_or_else(|| png_err(path, "image too large"))?;
    let mut buf = vec![0u8; size];
    let info = reader.next_frame(&mut buf).map_err(|e| png_err(path, e))?;
    let (w, h) = (info.width as usize, info.height as usize);
    let ch = match info.color_type {
        ::png::ColorType::Grayscale => 1,
        ::png::ColorType::GrayscaleAlpha => 2,
        ::png::ColorType::Rgb => 3,
        ::png::ColorType::Rgba => 4,
        ::png::ColorType::Indexed => return Err(png_err(path, "palette not expanded")),
    };
    let line = info.line_size;
    let mut out = Array2::<u8>::zeros((h, w));
    for r in 0..h {
        let row = &buf[r * line..r * line + w * ch];
        for c in 0..w {
            let px = &row[c * ch..(c + 1) * ch];
            out[[r, c]] = if ch >= 3 {
                (0.299 * px[0] as f32 + 0.587 * px[1] as f32 + 0.114 * px[2] as f32).round() as u8
            } else {
                px[0]
            };
        }
    }
    Ok(out)
}

/// Writes an 8-bit grey image (`rows x cols`).
pub fn write_gray(path: impl AsRef<Path>, img: ArrayView2<'_, u8>, mode: WriteMode) -> Result<()> {
    let path = path.as_ref();
    let (h, w) = img.dim();
    if h == 0 || w == 0 {
        return Err(Error::Empty { what: "PNG image", shape: vec![h, w] });
    }
    let data: Vec<u8> = img.iter().copied().collect();
    encode(path, w, h, ::png::ColorType::Grayscale, &data, mode)
}

/// Writes an 8-bit RGB image given as `(rows, cols, 3)`.
pub fn write_rgb(path: impl AsRef<Path>, img: ArrayView3<'_, u8>, mode: WriteMode) -> Result<()> {
    let path = path.as_ref();
    let (h, w, c) = img.dim();
    if c != 3 {
        return Err(Error::ShapeMismatch { what: "RGB image channels", expected: vec![3], got: vec![c] });
    }
    if h == 0 || w == 0 {
        return Err(Error::Empty { what: "PNG image", shape: vec![h, w, c] });
    }
    let data: Vec<u8> = img.iter().copied().collect();
    encode(path, w, h, ::png::ColorType::Rgb, &data, mode)
}

/// Maps an f32 image through `map` and writes it as 8-bit grey.
pub fn write_mapped(path: impl AsRef<Path>, img: ArrayView2<'_, f32>, map: &DisplayMap, mode: WriteMode) -> Result<()> {
    let grey: Array2<u8> = map.to_u8(img)?;
    write_gray(path, grey.view(), mode)
}

fn encode(path: &Path, w: usize, h: usize, color: ::png::ColorType, data: &[u8], mode: WriteMode) -> Result<()> {
    if w > u32::MAX as usize || h > u32::MAX as usize {
        return Err(Error::param("PNG size", format!("{w}x{h}"), "exceeds u32"));
    }
    write_file(path, mode, |out| {
        let mut enc = ::png::Encoder::new(out, w as u32, h as u32);
        enc.set_color(color);
        enc.set_depth(::png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(|e| png_err(path, e))?;
        writer.write_image_data(data).map_err(|e| png_err(path, e))?;
        writer.finish().map_err(|e| png_err(path, e))
    })
}
