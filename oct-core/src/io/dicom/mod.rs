//! DICOM input: intravascular OCT (IVOCT) and IVUS / ultrasound multi-frame files.
//!
//! Built on dicom-rs (`dicom-object`, `dicom-pixeldata`) with pure-Rust codecs only:
//! uncompressed, deflate, RLE and JPEG baseline. JPEG-LS and JPEG 2000 files are refused
//! with [`Error::Format`] naming the transfer syntax.
//!
//! What each kind of file becomes (see `docs/formats.md` for the tag list):
//!
//! - **IVOCT For Processing** (SOP class `1.2.840.10008.5.1.4.1.1.14.2`): the frames are
//!   polar already, one A-line per row, catheter at the left. [`read`] drops the padded
//!   A-lines (the last rows, Number of Padded A-lines (0052,0038)), rolls each frame so that
//!   its seam A-line (Seam Line Index (0052,0036)) becomes row 0 (so row 0 is always the
//!   A-line shown at First A-line Location (0052,0034)), and shifts each A-line by OCT Z
//!   Offset Correction (0052,0030) samples when OCT Z Offset Applied (0052,0026) is not
//!   `YES` (positive: away from the catheter; the samples shifted in are 0). Pixel
//!   Intensity Relationship (0028,1040) `LIN` data are log-compressed
//!   (`10 log10(max(v, 1))`) so that every stream is on the log scale the estimators
//!   expect; `LOG` data pass as stored. Each step can be turned off in [`DicomParams`].
//! - **IVOCT For Presentation** (`.14.1`) and **ultrasound / IVUS multi-frame**: Cartesian
//!   frames. [`read`] returns them as they are (converted to grey); [`DicomImage::to_polar`]
//!   resamples them with [`PolarSampler`](crate::PolarSampler) around the catheter centre, which is given in
//!   [`DicomParams::centre`] or found by [`find_catheter_centre`].
//!
//! Colour is converted to grey with the ITU-R BT.601 luma weights
//! `0.299 R + 0.587 G + 0.114 B` (JPEG files are decoded to RGB first; native `YBR_FULL`
//! data give their Y channel; `PALETTE COLOR` indices go through the palette and are scaled
//! to 0..255). `MONOCHROME1` is inverted to `MONOCHROME2`.
//!
//! [`write_ivoct`] writes a stream (a corrected one, say) back as an IVOCT For Processing
//! file that [`read`] and other DICOM readers open.
//!
//! Hostile files: the whole file must fit [`ReadLimits::max_bytes`], and the decoded
//! frames, counted as `f32`, must fit it too; both are checked before decoding.

use std::path::Path;

use dicom_dictionary_std::tags;
use dicom_object::{DefaultDicomObject, InMemDicomObject, OpenFileOptions, file::ReadPreamble};
use dicom_pixeldata::PixelDecoder;
use ndarray::{Array3, Axis, s};

use super::ReadLimits;
use crate::{Error, FrameStream, NonFinitePolicy, Result};

mod centre;
mod decode;
mod frames;
mod ivoct;
mod lengths;
mod palette;
mod resample;
mod write;

pub use centre::find_catheter_centre;
use decode::{Header, SampleFormat, Sampler};
pub use frames::DicomReader;
use ivoct::IvoctSteps;
use palette::Palette;
use resample::Resampler;
pub use write::{IvoctWriteMeta, IvoctWriter, write_ivoct};

/// SOP Class UID of IVOCT images for presentation (Cartesian).
pub const IVOCT_PRESENTATION: &str = "1.2.840.10008.5.1.4.1.1.14.1";
/// SOP Class UID of IVOCT images for processing (polar).
pub const IVOCT_PROCESSING: &str = "1.2.840.10008.5.1.4.1.1.14.2";
/// SOP Class UID of ultrasound multi-frame images (how IVUS is usually stored).
pub const US_MULTIFRAME: &str = "1.2.840.10008.5.1.4.1.1.3.1";

/// What kind of DICOM object a file holds, from its SOP Class UID.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DicomKind {
    /// IVOCT For Processing: polar frames.
    IvoctForProcessing,
    /// IVOCT For Presentation: Cartesian frames.
    IvoctForPresentation,
    /// Ultrasound multi-frame (IVUS among them): Cartesian frames.
    Ultrasound,
    /// Any other image storage class: read as Cartesian frames.
    Other,
}

/// How the frames of a [`DicomImage`] are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// `(frames, A-lines, depth samples)`, ready for a [`FrameStream`].
    Polar,
    /// `(frames, rows, columns)`, a picture centred somewhere on the catheter.
    Cartesian,
}

/// Pixel Intensity Relationship (0028,1040) of an IVOCT file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Intensity {
    /// `LIN`: approximately proportional to the A-line intensity.
    Linear,
    /// `LOG`: log-compressed.
    Log,
}

/// How the stored samples were turned into grey values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GreyConversion {
    /// One sample per pixel, taken as it is (`MONOCHROME2`).
    AsStored,
    /// `MONOCHROME1`, inverted: `max - v` with `max = 2^BitsStored - 1`.
    Inverted,
    /// RGB (or JPEG decoded to RGB) to BT.601 luma.
    Luma,
    /// Native `YBR_FULL` / `YBR_FULL_422`: the Y channel.
    LumaChannel,
    /// `PALETTE COLOR`: through the palette, then BT.601 luma, scaled to 0..255.
    Palette,
}

/// What a DICOM file says about its frames, beyond the pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct DicomMeta {
    /// SOP Class UID (0008,0016).
    pub sop_class_uid: String,
    /// The kind of object, from the SOP class.
    pub kind: DicomKind,
    /// Modality (0008,0060), when present.
    pub modality: Option<String>,
    /// Transfer syntax UID of the file.
    pub transfer_syntax: String,
    /// Photometric Interpretation (0028,0004) as stored.
    pub photometric: String,
    /// How the samples became grey values.
    pub grey: GreyConversion,
    /// Bits Stored (0028,0101).
    pub bits_stored: u16,
    /// A-line Rate (0052,0011), A-lines per second.
    pub aline_rate_hz: Option<f64>,
    /// A-line Pixel Spacing (0052,0014): millimetres between samples along an A-line.
    pub aline_spacing_mm: Option<f64>,
    /// Pixel Spacing (0028,0030) of Cartesian frames, `[row, column]` in millimetres.
    pub pixel_spacing_mm: Option<[f64; 2]>,
    /// First A-line Location (0052,0034): degrees at which row 0 of the polar frames is
    /// shown (0 = vertical), once the seam is rolled to row 0.
    pub first_aline_deg: Option<f64>,
    /// Pixel Intensity Relationship (0028,1040).
    pub intensity: Option<Intensity>,
    /// Whether the reader log-compressed `LIN` data.
    pub log_compressed: bool,
    /// Seam Line Index (0052,0036) of each frame, as stored (before the roll).
    pub seam_line_index: Vec<usize>,
    /// Whether the reader rolled each frame's seam A-line to row 0.
    pub seam_rolled: bool,
    /// OCT Z Offset Correction (0052,0030) of each frame, in samples.
    pub z_offset: Vec<i32>,
    /// Whether the reader applied the Z offsets.
    pub z_offset_applied: bool,
    /// Number of Padded A-lines (0052,0038), removed from each frame.
    pub padded_alines: usize,
    /// Time of each frame from the first, in milliseconds (Frame Time Vector (0018,1065)
    /// summed, or Frame Time (0018,1063) times the frame index).
    pub frame_times_ms: Option<Vec<f64>>,
    /// IVUS Pullback Rate (0018,3101), millimetres per second.
    pub pullback_rate_mm_s: Option<f64>,
    /// IVUS Pullback Start / Stop Frame Number (0018,3103-3104), one-based as stored.
    pub pullback_frames: Option<(u32, u32)>,
}

impl DicomMeta {
    /// The largest grey value the frames can hold: `2^BitsStored - 1` for stored samples,
    /// 255 for colour and palette pictures, `10 log10(2^BitsStored - 1)` for log-compressed
    /// `LIN` data. Divide by it for frames on `0..=1`.
    pub fn full_scale(&self) -> f32 {
        let stored = ((1u64 << self.bits_stored.min(32)) - 1) as f32;
        match self.grey {
            GreyConversion::Luma | GreyConversion::Palette => 255.0,
            _ if self.log_compressed => 10.0 * stored.max(1.0).log10(),
            _ => stored,
        }
    }

    /// What the file said about its frames and the steps the reader applied, as lines of
    /// text for a log: kind, grey conversion, A-line rate and spacing, pullback rate, removed
    /// padding, seam roll, Z offsets, and the catheter centre when one was looked for (with
    /// `DOUBTFUL` when it is not [`CatheterCentre::is_confident`]).
    pub fn summary(&self, centre: Option<&CatheterCentre>) -> String {
        let opt = |v: Option<f64>, unit: &str| v.map_or("-".to_string(), |v| format!("{v} {unit}"));
        let mut s = format!(
            "dicom    {:?} ({}), {} -> grey {:?}; A-line rate {}, A-line spacing {}, pullback {}",
            self.kind,
            self.sop_class_uid,
            self.photometric,
            self.grey,
            opt(self.aline_rate_hz, "Hz"),
            opt(self.aline_spacing_mm, "mm"),
            opt(self.pullback_rate_mm_s, "mm/s"),
        );
        if self.padded_alines > 0 || self.seam_rolled || self.z_offset_applied || self.log_compressed {
            s += &format!(
                "\n         removed {} padded A-lines, seam rolled {}, Z offsets applied {}, LIN log-compressed {}",
                self.padded_alines, self.seam_rolled, self.z_offset_applied, self.log_compressed
            );
        }
        if let Some(c) = centre {
            let how = if c.given {
                "given"
            } else if c.is_confident() {
                "found"
            } else {
                "found, DOUBTFUL"
            };
            s += &format!(
                "\n         catheter centre [{:.2}, {:.2}] ({how}; sheath radius {:.1} px, spread {:.2} px, {:.0} % of rays)",
                c.centre[0],
                c.centre[1],
                c.sheath_radius,
                c.spread,
                100.0 * c.coverage
            );
        }
        s
    }
}

/// Frames read from a DICOM file, converted to grey `f32`, with what the file says of them.
#[derive(Debug, Clone)]
pub struct DicomImage {
    /// The frames, laid out as [`DicomImage::layout`] says.
    pub frames: Array3<f32>,
    /// Polar or Cartesian.
    pub layout: Layout,
    /// The file's metadata.
    pub meta: DicomMeta,
}

/// Options of [`read_with`] and [`DicomImage::to_polar`]; start from
/// [`DicomParams::default`] and change a field.
#[derive(Debug, Clone, PartialEq)]
pub struct DicomParams {
    /// Limits on the file and on the decoded frames.
    pub limits: ReadLimits,
    /// Roll each polar frame so that its seam A-line is row 0 (default true).
    pub roll_seam: bool,
    /// Shift A-lines by OCT Z Offset Correction when the file has not (default true).
    pub apply_z_offset: bool,
    /// Log-compress `LIN` IVOCT data (default true).
    pub log_compress_linear: bool,
    /// Catheter centre `[column, row]` of Cartesian frames, in pixels; `None` finds it
    /// with [`find_catheter_centre`].
    pub centre: Option<[f64; 2]>,
    /// A-lines of the polar frames made from Cartesian ones (default 512).
    pub n_alines: usize,
    /// Depth samples of those polar frames; `None` takes the distance from the centre to
    /// the farthest image corner, one sample per pixel.
    pub depth: Option<usize>,
}

impl Default for DicomParams {
    fn default() -> Self {
        Self {
            limits: ReadLimits::default(),
            roll_seam: true,
            apply_z_offset: true,
            log_compress_linear: true,
            centre: None,
            n_alines: 512,
            depth: None,
        }
    }
}

/// Where the catheter centre of Cartesian frames lies, and how sure the finder is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CatheterCentre {
    /// `[column, row]`, in pixels.
    pub centre: [f64; 2],
    /// Radius of the sheath ring found around it, in pixels (0 when the centre was given).
    pub sheath_radius: f64,
    /// Mean absolute deviation of the sheath radius from its median over the 80 % of rays
    /// nearest it, in pixels: near 0 for
    /// a round sheath around the right centre; a few pixels or more means the centre (or
    /// the ring) is doubtful.
    pub spread: f64,
    /// Fraction of rays that found the ring (1 when the centre was given).
    pub coverage: f64,
    /// Whether the centre came from [`DicomParams::centre`].
    pub given: bool,
}

impl CatheterCentre {
    /// Whether the centre can be trusted: given, or found on at least 80 % of the rays with
    /// a spread under 1.5 pixels.
    pub fn is_confident(&self) -> bool {
        self.given || (self.coverage >= 0.8 && self.spread <= 1.5)
    }
}

/// Reads a DICOM file with default options.
pub fn read(path: impl AsRef<Path>) -> Result<DicomImage> {
    read_with(path, &DicomParams::default())
}

/// Reads a DICOM file: its frames as grey `f32` (polar for IVOCT For Processing, Cartesian
/// otherwise) and its metadata.
pub fn read_with(path: impl AsRef<Path>, opts: &DicomParams) -> Result<DicomImage> {
    let path = path.as_ref();
    let bytes = super::read_bounded(path, opts.limits.max_bytes, "max_bytes")?;
    let obj = parse(path, &bytes)?;
    let fmt = |reason: String| format_err(path, reason);
    let head = Header::read(path, &obj, Some(&opts.limits))?;
    let decoded = obj
        .decode_pixel_data()
        .map_err(|e| fmt(format!("cannot decode the pixel data (transfer syntax {}): {e}", head.transfer_syntax)))?;
    let (rows, cols, n_frames) = (head.rows, head.cols, head.n_frames);
    if decoded.rows() as usize != rows
        || decoded.columns() as usize != cols
        || (decoded.number_of_frames() as usize) < n_frames
    {
        return Err(fmt(format!(
            "decoded {} frames of {} x {}, the header says {n_frames} of {rows} x {cols}",
            decoded.number_of_frames(),
            decoded.rows(),
            decoded.columns()
        )));
    }
    let sampler = Sampler::new(
        path,
        &head,
        SampleFormat {
            bits_allocated: decoded.bits_allocated(),
            bits_stored: decoded.bits_stored(),
            signed: matches!(decoded.pixel_representation(), dicom_pixeldata::PixelRepresentation::Signed),
            planar: matches!(decoded.planar_configuration(), dicom_pixeldata::PlanarConfiguration::PixelFirst),
            samples: decoded.samples_per_pixel() as usize,
            photometric: decoded.photometric_interpretation().as_str().to_string(),
        },
    )?;
    let raw = decoded.data();
    let per = sampler.frame_bytes();
    if raw.len() < n_frames * per {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            offset: 0,
            needed: (n_frames * per) as u64,
            available: raw.len() as u64,
        });
    }
    let mut frames = Array3::zeros((n_frames, rows, cols));
    for (k, mut f) in frames.outer_iter_mut().enumerate() {
        f.assign(&sampler.frame(&raw[k * per..(k + 1) * per]));
    }
    let mut meta = head.meta(&obj, sampler.grey, sampler.bits_stored);
    if head.kind != DicomKind::IvoctForProcessing {
        return Ok(DicomImage { frames, layout: Layout::Cartesian, meta });
    }
    let steps = IvoctSteps::read(path, &obj, n_frames, rows, cols, meta.intensity, opts)?;
    steps.record(&mut meta);
    let mut out = Array3::zeros((n_frames, steps.n_alines, cols));
    for (k, mut o) in out.outer_iter_mut().enumerate() {
        o.assign(&steps.apply(k, frames.index_axis(Axis(0), k)));
    }
    Ok(DicomImage { frames: out, layout: Layout::Polar, meta })
}

/// Reads a DICOM file as a polar [`FrameStream`] (Cartesian frames resampled around the
/// catheter centre), with the file's metadata and the centre used.
pub fn read_stream(
    path: impl AsRef<Path>,
    policy: NonFinitePolicy,
    opts: &DicomParams,
) -> Result<(FrameStream, DicomMeta, Option<CatheterCentre>)> {
    let path = path.as_ref();
    read_with(path, opts)?
        .into_polar(policy, opts)
        .map_err(|e| Error::InFile { path: path.to_path_buf(), source: Box::new(e) })
}

impl DicomImage {
    /// The frames as a polar [`FrameStream`]: as they are for [`Layout::Polar`]; resampled
    /// with [`PolarSampler`](crate::PolarSampler) around the catheter centre for [`Layout::Cartesian`] (A-line 0
    /// points along +column, A-lines turn clockwise on screen, one depth sample per pixel).
    /// Returns the centre used for Cartesian frames.
    pub fn to_polar(
        &self,
        policy: NonFinitePolicy,
        opts: &DicomParams,
    ) -> Result<(FrameStream, Option<CatheterCentre>)> {
        match self.layout {
            Layout::Polar => Ok((FrameStream::with_policy(self.frames.clone(), policy)?, None)),
            Layout::Cartesian => {
                let (frames, centre) = self.resample(opts)?;
                Ok((FrameStream::with_policy(frames, policy)?, Some(centre)))
            }
        }
    }

    /// [`DicomImage::to_polar`], consuming the image: polar frames are moved into the
    /// stream, not copied. Returns the metadata too.
    pub fn into_polar(
        self,
        policy: NonFinitePolicy,
        opts: &DicomParams,
    ) -> Result<(FrameStream, DicomMeta, Option<CatheterCentre>)> {
        match self.layout {
            Layout::Polar => Ok((FrameStream::with_policy(self.frames, policy)?, self.meta, None)),
            Layout::Cartesian => {
                let (frames, centre) = self.resample(opts)?;
                Ok((FrameStream::with_policy(frames, policy)?, self.meta, Some(centre)))
            }
        }
    }

    /// Cartesian frames resampled to polar around the catheter centre.
    fn resample(&self, opts: &DicomParams) -> Result<(Array3<f32>, CatheterCentre)> {
        let (n, rows, cols) = self.frames.dim();
        let centre =
            Resampler::centre(opts, rows, cols, || self.frames.mean_axis(Axis(0)).expect("at least one frame"))?;
        let resampler = Resampler::new(centre, rows, cols, opts)?;
        let mut out = Array3::zeros((n, opts.n_alines, resampler.depth()));
        for (k, frame) in self.frames.outer_iter().enumerate() {
            out.slice_mut(s![k, .., ..]).assign(&resampler.convert(frame)?);
        }
        Ok((out, centre))
    }
}

/// Parses a DICOM file held in memory (with or without the 128-byte preamble).
fn parse(path: &Path, bytes: &[u8]) -> Result<DefaultDicomObject> {
    let start = body_offset(path, bytes)?;
    // No declared length may run past the file: dicom-rs allocates at the declared length.
    lengths::check(path, &mut std::io::Cursor::new(bytes), start as u64, bytes.len() as u64, false)?;
    let body = &bytes[start..];
    OpenFileOptions::new()
        .read_preamble(ReadPreamble::Never)
        .from_reader(body)
        .map_err(|e| format_err(path, format!("cannot parse: {e}")))
}

/// Where the file meta group starts: after the 128-byte preamble and its `DICM` marker
/// (or at 0 for a file that starts with the marker), from the file's first bytes.
pub(super) fn body_offset(path: &Path, head: &[u8]) -> Result<usize> {
    if head.len() >= 132 && &head[128..132] == b"DICM" {
        Ok(128)
    } else if head.starts_with(b"DICM") {
        Ok(0)
    } else {
        Err(Error::Format {
            format: "DICOM",
            path: path.to_path_buf(),
            offset: 128,
            reason: "no \"DICM\" marker at byte 128 (or 0): not a DICOM Part 10 file".into(),
        })
    }
}

pub(super) fn text(obj: &InMemDicomObject, tag: dicom_object::Tag) -> Option<String> {
    obj.get(tag)
        .and_then(|e| e.to_str().ok())
        .map(|s| s.trim_matches(|c: char| c == '\0' || c.is_whitespace()).to_string())
        .filter(|s| !s.is_empty())
}

pub(super) fn int(obj: &InMemDicomObject, tag: dicom_object::Tag) -> Option<i64> {
    obj.get(tag).and_then(|e| e.to_int::<i64>().ok())
}

pub(super) fn float(obj: &InMemDicomObject, tag: dicom_object::Tag) -> Option<f64> {
    obj.get(tag).and_then(|e| e.to_float64().ok()).filter(|v| v.is_finite())
}

pub(super) fn floats(obj: &InMemDicomObject, tag: dicom_object::Tag) -> Option<Vec<f64>> {
    obj.get(tag).and_then(|e| e.to_multi_float64().ok()).filter(|v| v.iter().all(|x| x.is_finite()))
}

pub(super) fn frame_times(obj: &InMemDicomObject, n: usize) -> Option<Vec<f64>> {
    if let Some(v) = floats(obj, tags::FRAME_TIME_VECTOR).filter(|v| v.len() == n) {
        let mut t = 0.0;
        return Some(
            v.iter()
                .map(|d| {
                    t += d;
                    t
                })
                .collect(),
        );
    }
    float(obj, tags::FRAME_TIME).filter(|&ft| ft > 0.0).map(|ft| (0..n).map(|k| k as f64 * ft).collect())
}

/// [`Error::Format`] for a DICOM file.
pub(super) fn format_err(path: &Path, reason: impl Into<String>) -> Error {
    Error::Format { format: "DICOM", path: path.to_path_buf(), offset: 0, reason: reason.into() }
}

/// ITU-R BT.601 luma.
pub(super) fn luma(r: f32, g: f32, b: f32) -> f32 {
    (0.299 * r as f64 + 0.587 * g as f64 + 0.114 * b as f64) as f32
}
