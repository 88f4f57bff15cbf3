//! PNG pictures of frames, Cartesian views and en-face images (8-bit grey or RGB).

use std::path::Path;

use ndarray::{Array2, ArrayView2, ArrayView3};

use super::{WriteMode, write_file};
use crate::display::DisplayMap;
use crate::{Error, Result};

fn png_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Png { path: path.to_path_buf(), reason: e.to_string() }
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
