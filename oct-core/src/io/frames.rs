//! Frames for a segmenter from whatever a lab has on disk: an NPY or TIFF stack, one PNG, a
//! folder of PNGs, or a DICOM file, as polar frames `(n_alines, depth)` on `0..=1`, each
//! named after where it came from.
//!
//! Scaling: `u8` samples are divided by 255, `u16` by 65535, DICOM frames by
//! [`DicomMeta::full_scale`](super::dicom::DicomMeta::full_scale); `f32` data is taken as it
//! is. A PNG is polar (rows are depth, columns A-lines, as `oct_core::io::png` writes them)
//! or a Cartesian view around the catheter, which is resampled to polar
//! ([`PngLayout`]).
//!
//! ```no_run
//! use oct_core::io::frames::{read_frames, FrameParams};
//! let frames = read_frames("scan.npy", &FrameParams::default())?;
//! for (name, f) in frames.names.iter().zip(&frames.frames) {
//!     println!("{name}: {} A-lines x {} depth", f.n_alines(), f.depth());
//! }
//! # Ok::<(), oct_core::Error>(())
//! ```

use std::path::{Path, PathBuf};

use ndarray::Array2;

use super::png;
use crate::{Error, NonFinitePolicy, PolarFrame, PolarSampler, Result, ScanGeometry};

/// How a PNG is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PngLayout {
    /// Square pictures are Cartesian views, others polar.
    #[default]
    Auto,
    /// Columns are A-lines, rows depth.
    Polar,
    /// A Cartesian view centred on the catheter (square).
    Cartesian,
}

/// Settings of [`read_frames`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameParams {
    /// How PNGs are read.
    pub png_layout: PngLayout,
    /// A-lines of the polar frame sampled from a Cartesian PNG (its depth is half the
    /// picture's side); at least 8.
    pub cartesian_alines: usize,
    /// What a non-finite sample in an `f32` file does (DICOM input is always refused).
    pub policy: NonFinitePolicy,
}

impl Default for FrameParams {
    fn default() -> Self {
        Self { png_layout: PngLayout::Auto, cartesian_alines: 832, policy: NonFinitePolicy::Reject }
    }
}

/// What [`read_frames`] found.
#[derive(Debug, Clone)]
pub struct Frames {
    /// One name per frame: `PATH[k]` for a stack, the file for a PNG.
    pub names: Vec<String>,
    /// Polar frames `(n_alines, depth)` on `0..=1`, all of one size, checked as every
    /// [`PolarFrame`] is (finite, within [`crate::MAX_PIXEL_MAGNITUDE`]): hand them to an
    /// encoder with [`PolarFrame::checked`].
    pub frames: Vec<PolarFrame>,
    /// For DICOM input, what the file said and the catheter centre, if one was looked for.
    #[cfg(feature = "dicom")]
    pub dicom: Option<(super::dicom::DicomMeta, Option<super::dicom::CatheterCentre>)>,
}

impl Frames {
    /// The size `(n_alines, depth)` every frame has.
    pub fn frame_size(&self) -> (usize, usize) {
        self.frames[0].view().dim()
    }
}

fn in_file(path: &Path, e: Error) -> Error {
    Error::InFile { path: path.to_path_buf(), source: Box::new(e) }
}

fn refuse(path: &Path, expected: impl Into<String>) -> Error {
    Error::InvalidParameter { name: "path", value: path.display().to_string(), expected: expected.into() }
}

/// Reads the frames at `path` (a file or a folder of PNGs, sorted by name): every frame of
/// [`open`], collected.
///
/// Errors name the file: an unknown extension, an empty folder or stack, an array that is
/// neither `[n, n_alines, depth]` nor `[n_alines, depth]`, a folder whose pictures differ in
/// size, a non-square Cartesian picture or one too small, and everything the format
/// readers refuse.
pub fn read_frames(path: impl AsRef<Path>, opts: &FrameParams) -> Result<Frames> {
    let mut it = open(path, opts)?;
    let mut names = Vec::with_capacity(it.len());
    let mut frames = Vec::with_capacity(it.len());
    #[cfg(feature = "dicom")]
    let dicom = it.dicom().map(|(m, c)| (m.clone(), c.cloned()));
    for f in &mut it {
        let (name, frame) = f?;
        names.push(name);
        frames.push(frame);
    }
    Ok(Frames {
        names,
        frames,
        #[cfg(feature = "dicom")]
        dicom,
    })
}

/// The frames at `path`, one at a time: a stream file (`.npy`, `.tif`, `.dcm`) is read frame
/// by frame through [`super::open_frames`] (memory is one frame however long it is; the
/// stream's limits bound one frame); PNGs are read when opened. Frames are scaled to
/// `0..=1` as [`read_frames`] says, each named `PATH[k]` (a stack) or by its file (a PNG).
pub fn open(path: impl AsRef<Path>, opts: &FrameParams) -> Result<FrameIter> {
    let path = path.as_ref();
    if opts.cartesian_alines < 8 {
        return Err(Error::InvalidParameter {
            name: "cartesian_alines",
            value: opts.cartesian_alines.to_string(),
            expected: "at least 8".into(),
        });
    }
    let listed = |names: Vec<String>, frames: Vec<PolarFrame>| {
        let size = frames[0].view().dim();
        FrameIter { len: frames.len(), size, inner: Inner::Listed(names.into_iter().zip(frames).collect()) }
    };
    if path.is_dir() {
        let entries = std::fs::read_dir(path).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
        let mut pngs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")))
            .collect();
        pngs.sort();
        if pngs.is_empty() {
            return Err(refuse(path, "a folder with .png files; this one has none"));
        }
        let mut names = Vec::with_capacity(pngs.len());
        let mut out: Vec<PolarFrame> = Vec::with_capacity(pngs.len());
        for p in &pngs {
            let f = read_png(p, opts)?;
            if let Some(first) = out.first()
                && first.view().dim() != f.view().dim()
            {
                let mismatch = Error::ShapeMismatch {
                    what: "frame (A-lines x depth) against the folder's first picture",
                    expected: vec![first.n_alines(), first.depth()],
                    got: vec![f.n_alines(), f.depth()],
                };
                return Err(in_file(p, mismatch));
            }
            names.push(p.display().to_string());
            out.push(f);
        }
        return Ok(listed(names, out));
    }
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default();
    match ext.as_str() {
        "png" => return Ok(listed(vec![path.display().to_string()], vec![read_png(path, opts)?])),
        "npy" | "tif" | "tiff" => {}
        #[cfg(feature = "dicom")]
        "dcm" | "dicom" => {}
        _ => {
            let dicom = if cfg!(feature = "dicom") { ", .dcm" } else { "" };
            return Err(refuse(path, format!("a .npy, .tif, .tiff, .png{dicom} file or a folder of PNGs")));
        }
    }
    let reader = super::open_frames(path, &super::StreamParams::with_policy(opts.policy))?;
    let info = reader.info();
    let scale = match info.dtype {
        #[cfg(feature = "dicom")]
        _ if reader.dicom().is_some() => 1.0 / reader.dicom().expect("checked").0.full_scale(),
        super::DType::U8 => 1.0 / 255.0,
        super::DType::U16 => 1.0 / 65535.0,
        super::DType::F32 => 1.0,
    };
    let (len, size) = (info.frames, info.frame_size);
    Ok(FrameIter { len, size, inner: Inner::Stream { reader, scale, name: path.display().to_string() } })
}

/// The frames of [`open`], one at a time, each `Ok((name, frame))` or the error that ends
/// the stream.
pub struct FrameIter {
    len: usize,
    size: (usize, usize),
    inner: Inner,
}

enum Inner {
    Listed(std::collections::VecDeque<(String, PolarFrame)>),
    Stream { reader: Box<dyn super::FrameReader>, scale: f32, name: String },
}

impl std::fmt::Debug for FrameIter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameIter").field("len", &self.len).field("size", &self.size).finish()
    }
}

impl FrameIter {
    /// Frames in all (read or not).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are no frames (never: an empty input is refused when opened).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// `(n_alines, depth)` of every frame.
    pub fn frame_size(&self) -> (usize, usize) {
        self.size
    }

    /// For DICOM input, what the file said and the catheter centre, if one was looked for.
    #[cfg(feature = "dicom")]
    pub fn dicom(&self) -> Option<(&super::dicom::DicomMeta, Option<&super::dicom::CatheterCentre>)> {
        match &self.inner {
            Inner::Stream { reader, .. } => reader.dicom(),
            Inner::Listed(_) => None,
        }
    }
}

impl Iterator for FrameIter {
    type Item = Result<(String, PolarFrame)>;

    fn next(&mut self) -> Option<Self::Item> {
        match &mut self.inner {
            Inner::Listed(q) => q.pop_front().map(Ok),
            Inner::Stream { reader, scale, name } => {
                let k = reader.position();
                match reader.next_frame() {
                    Ok(None) => None,
                    Err(e) => Some(Err(e)),
                    Ok(Some(f)) => {
                        let f = if *scale == 1.0 { f } else { scaled(f, *scale) };
                        Some(Ok((format!("{name}[{k}]"), f)))
                    }
                }
            }
        }
    }
}

/// A checked frame times `scale` (a scale at most 1 keeps it within range).
fn scaled(f: PolarFrame, scale: f32) -> PolarFrame {
    let a = f.into_inner().mapv_into(|v| v * scale);
    PolarFrame::new(a).expect("a checked frame scaled down stays finite and in range")
}

/// One PNG as a checked polar frame `(n_alines, depth)`.
fn read_png(path: &Path, opts: &FrameParams) -> Result<PolarFrame> {
    let polar = read_png_array(path, opts)?;
    PolarFrame::named(polar, "frame").map_err(|e| in_file(path, e))
}

fn read_png_array(path: &Path, opts: &FrameParams) -> Result<Array2<f32>> {
    let img = png::read_gray(path)?;
    let (h, w) = img.dim();
    let cartesian = match opts.png_layout {
        PngLayout::Auto => h == w,
        PngLayout::Polar => false,
        PngLayout::Cartesian => true,
    };
    if cartesian {
        if h != w {
            return Err(refuse(path, format!("a square Cartesian view; this picture is {w} x {h}")));
        }
        if w < 16 {
            return Err(refuse(path, format!("a Cartesian view of at least 16 x 16; this picture is {w} x {h}")));
        }
        let geo = ScanGeometry::builder(opts.cartesian_alines, w / 2).output_size(w).build()?;
        let cart = img.mapv(|v| f32::from(v) / 255.0);
        return PolarSampler::new(geo).convert(cart.view());
    }
    if h < 8 || w < 8 {
        return Err(refuse(path, format!("a polar picture of at least 8 x 8; this one is {w} x {h}")));
    }
    Ok(Array2::from_shape_fn((w, h), |(i, d)| f32::from(img[[d, i]]) / 255.0))
}
