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
//!   resamples them with [`PolarSampler`] around the catheter centre, which is given in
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
use ndarray::{Array2, Array3, ArrayView2, Axis, s};

use super::ReadLimits;
use crate::{Error, FrameStream, NonFinitePolicy, PolarSampler, Result, ScanGeometry};

mod centre;
mod frames;
mod palette;
mod write;

pub use centre::find_catheter_centre;
pub use frames::DicomReader;
use palette::Palette;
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

/// What the header says of the frames, checked, before any pixel is decoded.
pub(super) struct Header {
    pub(super) kind: DicomKind,
    sop: String,
    pub(super) rows: usize,
    pub(super) cols: usize,
    pub(super) n_frames: usize,
    pub(super) samples: usize,
    photometric: String,
    pub(super) transfer_syntax: String,
    palette: Option<Palette>,
}

impl Header {
    /// Reads and checks the frame count, size and samples, and the palette; with `limits`,
    /// the decoded frames (counted as `f32`) must fit them.
    pub(super) fn read(path: &Path, obj: &DefaultDicomObject, limits: Option<&ReadLimits>) -> Result<Self> {
        let fmt = |reason: String| format_err(path, reason);
        let sop = text(obj, tags::SOP_CLASS_UID).unwrap_or_default();
        let kind = match sop.as_str() {
            IVOCT_PROCESSING => DicomKind::IvoctForProcessing,
            IVOCT_PRESENTATION => DicomKind::IvoctForPresentation,
            US_MULTIFRAME | "1.2.840.10008.5.1.4.1.1.6.1" => DicomKind::Ultrasound,
            _ => DicomKind::Other,
        };
        let rows = int(obj, tags::ROWS).ok_or_else(|| fmt("no Rows (0028,0010)".into()))?;
        let cols = int(obj, tags::COLUMNS).ok_or_else(|| fmt("no Columns (0028,0011)".into()))?;
        let n_frames = int(obj, tags::NUMBER_OF_FRAMES).unwrap_or(1);
        let samples = int(obj, tags::SAMPLES_PER_PIXEL).unwrap_or(1);
        if rows <= 0 || cols <= 0 || n_frames <= 0 || !(samples == 1 || samples == 3) {
            return Err(fmt(format!(
                "{n_frames} frames of {rows} x {cols} with {samples} samples per pixel: need at least one frame, \
                 one row and one column, and 1 or 3 samples per pixel"
            )));
        }
        let (rows, cols, n_frames, samples) = (rows as usize, cols as usize, n_frames as usize, samples as usize);
        super::check_axes(path, &[n_frames, rows, cols, samples])?;
        if let Some(limits) = limits {
            limits.check_array(path, "the decoded frames", (n_frames * rows * cols * samples) as u128)?;
        }
        let photometric = text(obj, tags::PHOTOMETRIC_INTERPRETATION).unwrap_or_else(|| "MONOCHROME2".into());
        let transfer_syntax = obj.meta().transfer_syntax().trim_end_matches('\0').to_string();
        let palette = if photometric == "PALETTE COLOR" { Some(Palette::from_obj(path, obj)?) } else { None };
        Ok(Self { kind, sop, rows, cols, n_frames, samples, photometric, transfer_syntax, palette })
    }

    /// The file's metadata (the IVOCT steps are recorded by [`IvoctSteps::record`]).
    pub(super) fn meta(&self, obj: &DefaultDicomObject, grey: GreyConversion, bits_stored: u16) -> DicomMeta {
        let intensity = match text(obj, tags::PIXEL_INTENSITY_RELATIONSHIP).as_deref() {
            Some("LIN") => Some(Intensity::Linear),
            Some("LOG") => Some(Intensity::Log),
            _ => None,
        };
        DicomMeta {
            sop_class_uid: self.sop.clone(),
            kind: self.kind,
            modality: text(obj, tags::MODALITY),
            transfer_syntax: self.transfer_syntax.clone(),
            photometric: self.photometric.clone(),
            grey,
            bits_stored,
            aline_rate_hz: float(obj, tags::A_LINE_RATE),
            aline_spacing_mm: float(obj, tags::A_LINE_PIXEL_SPACING),
            pixel_spacing_mm: floats(obj, tags::PIXEL_SPACING).and_then(|v| (v.len() == 2).then(|| [v[0], v[1]])),
            first_aline_deg: float(obj, tags::FIRST_A_LINE_LOCATION),
            intensity,
            log_compressed: false,
            seam_line_index: Vec::new(),
            seam_rolled: false,
            z_offset: Vec::new(),
            z_offset_applied: false,
            padded_alines: 0,
            frame_times_ms: frame_times(obj, self.n_frames),
            pullback_rate_mm_s: float(obj, tags::IVUS_PULLBACK_RATE),
            pullback_frames: match (
                int(obj, tags::IVUS_PULLBACK_START_FRAME_NUMBER),
                int(obj, tags::IVUS_PULLBACK_STOP_FRAME_NUMBER),
            ) {
                (Some(a), Some(b)) if a >= 0 && b >= 0 => Some((a as u32, b as u32)),
                _ => None,
            },
        }
    }
}

/// How the samples are stored (after decoding, for compressed files).
pub(super) struct SampleFormat {
    pub(super) bits_allocated: u16,
    pub(super) bits_stored: u16,
    pub(super) signed: bool,
    /// Colour planes one after the other (Planar Configuration 1).
    pub(super) planar: bool,
    pub(super) samples: usize,
    pub(super) photometric: String,
}

/// Turns one frame's stored samples into grey `f32`.
pub(super) struct Sampler {
    bytes_per: usize,
    bits_stored: u16,
    signed: bool,
    planar: bool,
    grey: GreyConversion,
    rows: usize,
    cols: usize,
    samples: usize,
    palette: Option<Palette>,
}

impl Sampler {
    pub(super) fn new(path: &Path, head: &Header, f: SampleFormat) -> Result<Self> {
        let bits_alloc = f.bits_allocated;
        let bits_stored = f.bits_stored.clamp(1, bits_alloc.max(1));
        let bytes_per = match bits_alloc {
            8 => 1,
            16 => 2,
            _ => {
                return Err(Error::DType {
                    path: path.to_path_buf(),
                    found: format!("{bits_alloc}-bit samples"),
                    expected: "8- or 16-bit samples".into(),
                });
            }
        };
        let grey = match (f.samples, f.photometric.as_str(), &head.palette) {
            (1, _, Some(_)) => GreyConversion::Palette,
            (1, "MONOCHROME1", _) => GreyConversion::Inverted,
            (1, _, _) => GreyConversion::AsStored,
            (3, "YBR_FULL" | "YBR_FULL_422", _) => GreyConversion::LumaChannel,
            (3, "RGB", _) => GreyConversion::Luma,
            _ => {
                return Err(Error::DType {
                    path: path.to_path_buf(),
                    found: format!("photometric interpretation {} with {} samples", f.photometric, f.samples),
                    expected: "MONOCHROME1/2, PALETTE COLOR, RGB or YBR_FULL(_422)".into(),
                });
            }
        };
        Ok(Self {
            bytes_per,
            bits_stored,
            signed: f.signed,
            planar: f.planar,
            grey,
            rows: head.rows,
            cols: head.cols,
            samples: f.samples,
            palette: head.palette.clone(),
        })
    }

    /// Bytes of one stored frame.
    pub(super) fn frame_bytes(&self) -> usize {
        self.rows * self.cols * self.samples * self.bytes_per
    }

    /// One frame `(rows, cols)` as grey, from its `frame_bytes()` stored bytes.
    pub(super) fn frame(&self, raw: &[u8]) -> Array2<f32> {
        let bits_stored = self.bits_stored;
        let sample = |i: usize| -> f32 {
            let v = if self.bytes_per == 1 {
                raw[i] as u32
            } else {
                u16::from_le_bytes([raw[2 * i], raw[2 * i + 1]]) as u32
            };
            let mask = if bits_stored >= 32 { u32::MAX } else { (1u32 << bits_stored) - 1 };
            let v = v & mask;
            if self.signed && bits_stored < 32 && v >> (bits_stored - 1) & 1 == 1 {
                v as f32 - (1u64 << bits_stored) as f32
            } else {
                v as f32
            }
        };
        let max_val = ((1u64 << bits_stored) - 1) as f32;
        let (cols, planar) = (self.cols, self.planar);
        let plane = self.rows * cols;
        Array2::from_shape_fn((self.rows, cols), |(r, c)| {
            let p = r * cols + c;
            match self.grey {
                GreyConversion::AsStored => sample(p),
                GreyConversion::Inverted => max_val - sample(p),
                GreyConversion::Palette => self.palette.as_ref().map_or(0.0, |pal| pal.grey(sample(p))),
                GreyConversion::LumaChannel => {
                    if planar {
                        sample(p)
                    } else {
                        sample(3 * p)
                    }
                }
                GreyConversion::Luma => {
                    let (r0, g0, b0) = if planar {
                        (sample(p), sample(plane + p), sample(2 * plane + p))
                    } else {
                        (sample(3 * p), sample(3 * p + 1), sample(3 * p + 2))
                    };
                    luma(r0, g0, b0)
                }
            }
        })
    }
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
    /// with [`PolarSampler`] around the catheter centre for [`Layout::Cartesian`] (A-line 0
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

/// Resamples Cartesian frames to polar around the catheter centre.
pub(super) struct Resampler {
    sampler: PolarSampler,
    size: usize,
    /// The part of the frame inside the square (rows, columns) and where it lands there.
    rows: (usize, usize, usize),
    cols: (usize, usize, usize),
}

impl Resampler {
    /// The centre given in `opts`, checked, or found in the mean frame `mean()`.
    pub(super) fn centre(
        opts: &DicomParams,
        rows: usize,
        cols: usize,
        mean: impl FnOnce() -> Array2<f32>,
    ) -> Result<CatheterCentre> {
        Ok(match opts.centre {
            Some(c) => {
                if !(c[0].is_finite()
                    && c[1].is_finite()
                    && (0.0..cols as f64).contains(&c[0])
                    && (0.0..rows as f64).contains(&c[1]))
                {
                    return Err(Error::param(
                        "centre",
                        format!("[{}, {}]", c[0], c[1]),
                        format!("the catheter centre [column, row] must lie inside the {cols} x {rows} frame"),
                    ));
                }
                CatheterCentre { centre: c, sheath_radius: 0.0, spread: 0.0, coverage: 1.0, given: true }
            }
            None => find_catheter_centre(mean().view()),
        })
    }

    pub(super) fn new(centre: CatheterCentre, rows: usize, cols: usize, opts: &DicomParams) -> Result<Self> {
        let (cx, cy) = (centre.centre[0].round() as isize, centre.centre[1].round() as isize);
        // Depth: by default the distance to the farthest corner, so that nothing is lost.
        let depth = opts.depth.unwrap_or_else(|| {
            [(0, 0), (cols - 1, 0), (0, rows - 1), (cols - 1, rows - 1)]
                .iter()
                .map(|&(c, r)| ((c as f64 - cx as f64).hypot(r as f64 - cy as f64)).ceil() as usize)
                .max()
                .unwrap_or(2)
                .max(2)
        });
        if opts.n_alines < 4 {
            return Err(Error::param("n_alines", opts.n_alines, "at least 4 A-lines"));
        }
        // A square of side 2 depth + 1 centred on the catheter pixel: the sampler's radius
        // reaches its border at `depth` samples, (depth + 1/2) / depth pixels per sample.
        let half = depth;
        let size = 2 * half + 1;
        let geometry = ScanGeometry::builder(opts.n_alines, depth).output_size(size).build()?;
        // The part of the frame inside the square, and where it lands there (square index =
        // frame index - centre + half).
        let span = |centre: isize, len: usize| {
            let lo = (centre - half as isize).max(0);
            let hi = (centre + half as isize + 1).min(len as isize);
            (lo as usize, hi.max(lo) as usize, (lo - centre + half as isize) as usize)
        };
        Ok(Self { sampler: PolarSampler::new(geometry), size, rows: span(cy, rows), cols: span(cx, cols) })
    }

    /// Depth samples of the polar frames.
    pub(super) fn depth(&self) -> usize {
        self.sampler.geometry().depth()
    }

    /// One Cartesian frame as polar `(n_alines, depth)`.
    pub(super) fn convert(&self, frame: ArrayView2<'_, f32>) -> Result<Array2<f32>> {
        let ((r0, r1, sr), (c0, c1, sc)) = (self.rows, self.cols);
        let mut square = Array2::zeros((self.size, self.size));
        square.slice_mut(s![sr..sr + (r1 - r0), sc..sc + (c1 - c0)]).assign(&frame.slice(s![r0..r1, c0..c1]));
        self.sampler.convert(square.view())
    }
}

/// Padding, seam, Z offset and intensity of IVOCT For Processing frames, read from the
/// header and applied frame by frame.
pub(super) struct IvoctSteps {
    pub(super) n_alines: usize,
    depth: usize,
    seams: Vec<usize>,
    zs: Vec<i32>,
    pad: usize,
    roll: bool,
    apply_z: bool,
    log: bool,
}

impl IvoctSteps {
    /// Reads the steps of `n` frames of `rows` stored A-lines (padding included) and
    /// `depth` samples.
    pub(super) fn read(
        path: &Path,
        obj: &DefaultDicomObject,
        n: usize,
        rows: usize,
        depth: usize,
        intensity: Option<Intensity>,
        opts: &DicomParams,
    ) -> Result<Self> {
        let fmt = |reason: String| format_err(path, reason);
        let per_frame = obj.get(tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE).and_then(|e| e.items());
        let shared =
            obj.get(tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE).and_then(|e| e.items()).and_then(|items| items.first());
        // A frame-content attribute: the frame's own item, else the shared one, else top level.
        let content = |k: usize, tag| -> Option<i64> {
            let from = |item: &InMemDicomObject| {
                item.get(tags::INTRAVASCULAR_OCT_FRAME_CONTENT_SEQUENCE)
                    .and_then(|e| e.items())
                    .and_then(|c| c.first())
                    .and_then(|c| int(c, tag))
            };
            per_frame
                .and_then(|items| items.get(k))
                .and_then(from)
                .or_else(|| shared.and_then(from))
                .or_else(|| int(obj, tag))
        };
        let mut pads = (0..n).map(|k| content(k, tags::NUMBER_OF_PADDED_A_LINES).unwrap_or(0));
        let pad = pads.next().unwrap_or(0);
        if pads.any(|p| p != pad) {
            return Err(fmt(
                "Number of Padded A-lines (0052,0038) differs between frames; this reader needs one value".into(),
            ));
        }
        if pad < 0 || pad as usize >= rows {
            return Err(fmt(format!("Number of Padded A-lines (0052,0038) is {pad}, but a frame has {rows} rows")));
        }
        let n_alines = rows - pad as usize;
        let mut seams = Vec::with_capacity(n);
        let mut zs = Vec::with_capacity(n);
        for k in 0..n {
            let seam = content(k, tags::SEAM_LINE_INDEX).unwrap_or(0);
            if seam < 0 || seam as usize >= n_alines {
                return Err(fmt(format!(
                    "frame {k}: Seam Line Index (0052,0036) is {seam}, outside the {n_alines} A-lines"
                )));
            }
            let z = content(k, tags::OCTZ_OFFSET_CORRECTION).unwrap_or(0);
            if z.unsigned_abs() as usize >= depth {
                return Err(fmt(format!(
                    "frame {k}: OCT Z Offset Correction (0052,0030) is {z} samples, but an A-line has {depth}"
                )));
            }
            seams.push(seam as usize);
            zs.push(z as i32);
        }
        let already = text(obj, tags::OCTZ_OFFSET_APPLIED).is_some_and(|t| t == "YES");
        Ok(Self {
            n_alines,
            depth,
            seams,
            zs,
            pad: pad as usize,
            roll: opts.roll_seam,
            apply_z: opts.apply_z_offset && !already,
            log: opts.log_compress_linear && intensity == Some(Intensity::Linear),
        })
    }

    /// Frame `k` (stored rows x depth) with its padding removed, seam rolled to row 0, Z
    /// offset applied and `LIN` data log-compressed, as the steps say.
    pub(super) fn apply(&self, k: usize, frame: ArrayView2<'_, f32>) -> Array2<f32> {
        let (n_alines, depth) = (self.n_alines, self.depth);
        let seam = if self.roll { self.seams[k] } else { 0 };
        let z = if self.apply_z { self.zs[k] as isize } else { 0 };
        let mut out = Array2::zeros((n_alines, depth));
        for a in 0..n_alines {
            let src_row = (a + seam) % n_alines;
            for d in 0..depth {
                let sd = d as isize - z;
                if (0..depth as isize).contains(&sd) {
                    let v = frame[[src_row, sd as usize]];
                    out[[a, d]] = if self.log { 10.0 * v.max(1.0).log10() } else { v };
                }
            }
        }
        out
    }

    /// Records the steps in the file's metadata.
    pub(super) fn record(&self, meta: &mut DicomMeta) {
        meta.seam_line_index = self.seams.clone();
        meta.seam_rolled = self.roll;
        meta.z_offset = self.zs.clone();
        meta.z_offset_applied = self.apply_z;
        meta.padded_alines = self.pad;
        meta.log_compressed = self.log;
    }
}

/// Parses a DICOM file held in memory (with or without the 128-byte preamble).
fn parse(path: &Path, bytes: &[u8]) -> Result<DefaultDicomObject> {
    let body = if bytes.len() >= 132 && &bytes[128..132] == b"DICM" {
        &bytes[128..]
    } else if bytes.starts_with(b"DICM") {
        bytes
    } else {
        return Err(Error::Format {
            format: "DICOM",
            path: path.to_path_buf(),
            offset: 128,
            reason: "no \"DICM\" marker at byte 128 (or 0): not a DICOM Part 10 file".into(),
        });
    };
    OpenFileOptions::new()
        .read_preamble(ReadPreamble::Never)
        .from_reader(body)
        .map_err(|e| format_err(path, format!("cannot parse: {e}")))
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

fn frame_times(obj: &InMemDicomObject, n: usize) -> Option<Vec<f64>> {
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
