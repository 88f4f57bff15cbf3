//! Frame-by-frame reading of stream files of any length: [`FrameReader`] and
//! [`open_frames`].
//!
//! A reader knows the stream's shape and element type before its first frame
//! ([`StreamInfo`]) and hands out one checked [`PolarFrame`] at a time, so memory is one
//! frame (one batch for Fortran-order NPY) however long the file is. [`ReadLimits`] then
//! bounds a frame and the header, not the stream. The whole-stream reader
//! [`super::read_stream`] is a collector over these readers.
//!
//! ```
//! use ndarray::Array3;
//! use oct_core::NonFinitePolicy;
//! use oct_core::io::{self, WriteMode};
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("pullback.npy");
//! io::npy::write(&path, Array3::<u8>::from_elem((5, 8, 16), 7).view().into_dyn(), WriteMode::CreateNew)?;
//! let mut frames = io::open_frames(&path, &io::StreamParams::default())?;
//! assert_eq!((frames.info().frames, frames.info().frame_size), (5, (8, 16)));
//! while let Some(frame) = frames.next_frame()? {
//!     assert_eq!(frame.view()[[0, 0]], 7.0); // integers keep their values
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::path::{Path, PathBuf};

use super::{DType, ReadLimits};
use crate::{Error, NonFinitePolicy, PolarFrame, Result};

/// What a stream file holds, known before its first frame is read.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamInfo {
    /// The file.
    pub path: PathBuf,
    /// Its format: `"NPY"`, `"TIFF"`, `"raw"` or `"DICOM"`.
    pub format: &'static str,
    /// Frames in the stream.
    pub frames: usize,
    /// `(n_alines, depth)` of every frame.
    pub frame_size: (usize, usize),
    /// The element type on disk (for DICOM, `U16` for 16-bit and `U8` for 8-bit samples).
    pub dtype: DType,
}

impl StreamInfo {
    /// Samples in the whole stream.
    pub fn elements(&self) -> u128 {
        self.frames as u128 * self.frame_size.0 as u128 * self.frame_size.1 as u128
    }
}

/// A stream file read one frame at a time.
///
/// Frames hold the values [`super::read_stream`] would give (integers keep their values;
/// DICOM frames are converted to grey and, for IVOCT For Processing, seam-rolled and
/// Z-offset as [`super::dicom::DicomParams`] says), each checked as every [`PolarFrame`]
/// is. An error names the file and, for a pixel, the frame index first.
pub trait FrameReader: Send {
    /// The stream's shape and element type.
    fn info(&self) -> &StreamInfo;
    /// Index of the frame [`FrameReader::next_frame`] returns next.
    fn position(&self) -> usize;
    /// The next frame, or `None` after the last.
    fn next_frame(&mut self) -> Result<Option<PolarFrame>>;
    /// For DICOM input, what the file said and the catheter centre used, if one was.
    #[cfg(feature = "dicom")]
    fn dicom(&self) -> Option<(&super::dicom::DicomMeta, Option<&super::dicom::CatheterCentre>)> {
        None
    }
}

impl std::fmt::Debug for dyn FrameReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameReader").field("info", self.info()).field("position", &self.position()).finish()
    }
}

/// Settings of [`open_frames`].
#[derive(Debug, Clone, PartialEq)]
pub struct StreamParams {
    /// What a non-finite sample does (DICOM input is always checked as `Reject`).
    pub policy: NonFinitePolicy,
    /// Limits on one frame and on the header (not on the stream's length).
    pub limits: ReadLimits,
    /// How DICOM files are read (its `limits` field is replaced by `limits` above).
    #[cfg(feature = "dicom")]
    pub dicom: super::dicom::DicomParams,
}

impl Default for StreamParams {
    fn default() -> Self {
        Self {
            policy: NonFinitePolicy::Reject,
            limits: ReadLimits::default(),
            #[cfg(feature = "dicom")]
            dicom: super::dicom::DicomParams::default(),
        }
    }
}

impl StreamParams {
    /// Default settings with `policy`.
    pub fn with_policy(policy: NonFinitePolicy) -> Self {
        Self { policy, ..Self::default() }
    }
}

/// Opens `path` (`.npy`, `.tif` / `.tiff`, `.dcm` / `.dicom`, by extension) for reading
/// frame by frame. Raw files have no header to read a shape from: use
/// [`super::raw::RawReader`].
pub fn open_frames(path: impl AsRef<Path>, params: &StreamParams) -> Result<Box<dyn FrameReader>> {
    let path = path.as_ref();
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("npy") => Ok(Box::new(super::npy::NpyReader::open_with(path, params.policy, params.limits)?)),
        Some("tif") | Some("tiff") => {
            Ok(Box::new(super::tiff::TiffReader::open_with(path, params.policy, params.limits)?))
        }
        #[cfg(feature = "dicom")]
        Some("dcm") | Some("dicom") => {
            let opts = super::dicom::DicomParams { limits: params.limits, ..params.dicom.clone() };
            Ok(Box::new(super::dicom::DicomReader::open(path, &opts)?))
        }
        _ => Err(Error::param(
            "path",
            path.display(),
            if cfg!(feature = "dicom") {
                "unknown extension: use .npy, .tif/.tiff or .dcm (raw files need io::raw::RawReader with an explicit shape)"
            } else {
                "unknown extension: use .npy or .tif/.tiff (raw files need io::raw::RawReader with an explicit shape)"
            },
        )),
    }
}

/// Reads every frame of `reader` into a [`crate::FrameStream`], refusing a stream larger
/// than `limits.max_bytes` (counted as `f32`) before reading any frame.
pub fn collect(mut reader: Box<dyn FrameReader>, limits: ReadLimits) -> Result<crate::FrameStream> {
    let info = reader.info().clone();
    let (h, w) = info.frame_size;
    limits.check_array(
        &info.path,
        &format!("the {} x {h} x {w} {} stream (read whole)", info.frames, info.dtype),
        info.elements(),
    )?;
    let mut data = ndarray::Array3::<f32>::zeros((info.frames, h, w));
    for mut slot in data.outer_iter_mut() {
        let f = reader.next_frame()?.ok_or_else(|| Error::Truncated {
            path: info.path.clone(),
            offset: 0,
            needed: info.frames as u64,
            available: reader.position() as u64,
        })?;
        slot.assign(&f.view());
    }
    // Every frame was checked as it was read.
    Ok(crate::FrameStream::from_checked_frames(data))
}

/// Checks a decoded frame as every [`PolarFrame`] is, naming the file and putting the
/// frame index `k` before a pixel's.
pub(crate) fn checked_frame(
    path: &Path,
    k: usize,
    data: ndarray::Array2<f32>,
    policy: NonFinitePolicy,
) -> Result<PolarFrame> {
    PolarFrame::with_policy(data, policy).map_err(|e| {
        let e = match e {
            Error::NonFinite { index, value, .. } => {
                Error::NonFinite { what: "frame stream", index: std::iter::once(k).chain(index).collect(), value }
            }
            Error::OutOfRange { index, value, limit, .. } => Error::OutOfRange {
                what: "frame stream",
                index: std::iter::once(k).chain(index).collect(),
                value,
                limit,
            },
            other => other,
        };
        Error::InFile { path: path.to_path_buf(), source: Box::new(e) }
    })
}

/// Refuses one frame larger than `limits.max_bytes` (counted as `f32`).
pub(crate) fn check_frame(path: &Path, limits: &ReadLimits, size: (usize, usize), dtype: DType) -> Result<()> {
    limits.check_array(path, &format!("one {} x {} {dtype} frame", size.0, size.1), size.0 as u128 * size.1 as u128)
}
