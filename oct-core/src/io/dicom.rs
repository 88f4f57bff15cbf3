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

/// The old name of [`DicomParams`].
#[deprecated(since = "0.1.1", note = "renamed to `DicomParams`: settings structs are `*Params`")]
pub type DicomOptions = DicomParams;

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

    let sop = text(&obj, tags::SOP_CLASS_UID).unwrap_or_default();
    let kind = match sop.as_str() {
        IVOCT_PROCESSING => DicomKind::IvoctForProcessing,
        IVOCT_PRESENTATION => DicomKind::IvoctForPresentation,
        US_MULTIFRAME | "1.2.840.10008.5.1.4.1.1.6.1" => DicomKind::Ultrasound,
        _ => DicomKind::Other,
    };
    let rows = int(&obj, tags::ROWS).ok_or_else(|| fmt("no Rows (0028,0010)".into()))?;
    let cols = int(&obj, tags::COLUMNS).ok_or_else(|| fmt("no Columns (0028,0011)".into()))?;
    let n_frames = int(&obj, tags::NUMBER_OF_FRAMES).unwrap_or(1);
    let samples = int(&obj, tags::SAMPLES_PER_PIXEL).unwrap_or(1);
    if rows <= 0 || cols <= 0 || n_frames <= 0 || !(samples == 1 || samples == 3) {
        return Err(fmt(format!(
            "{n_frames} frames of {rows} x {cols} with {samples} samples per pixel: need at least one frame, \
             one row and one column, and 1 or 3 samples per pixel"
        )));
    }
    let (rows, cols, n_frames, samples) = (rows as usize, cols as usize, n_frames as usize, samples as usize);
    super::check_axes(path, &[n_frames, rows, cols, samples])?;
    opts.limits.check_array(path, "the decoded frames", (n_frames * rows * cols * samples) as u128)?;

    let photometric = text(&obj, tags::PHOTOMETRIC_INTERPRETATION).unwrap_or_else(|| "MONOCHROME2".into());
    let transfer_syntax = obj.meta().transfer_syntax().trim_end_matches('\0').to_string();
    let palette = if photometric == "PALETTE COLOR" { Some(Palette::from_obj(path, &obj)?) } else { None };
    let decoded = obj
        .decode_pixel_data()
        .map_err(|e| fmt(format!("cannot decode the pixel data (transfer syntax {transfer_syntax}): {e}")))?;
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
    let bits_alloc = decoded.bits_allocated();
    let bits_stored = decoded.bits_stored().clamp(1, bits_alloc.max(1));
    let signed = matches!(decoded.pixel_representation(), dicom_pixeldata::PixelRepresentation::Signed);
    let planar = matches!(decoded.planar_configuration(), dicom_pixeldata::PlanarConfiguration::PixelFirst);
    let out_photometric = decoded.photometric_interpretation().as_str().to_string();
    let raw = decoded.data();
    let per_frame = rows * cols * decoded.samples_per_pixel() as usize;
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
    if raw.len() < n_frames * per_frame * bytes_per {
        return Err(Error::Truncated {
            path: path.to_path_buf(),
            offset: 0,
            needed: (n_frames * per_frame * bytes_per) as u64,
            available: raw.len() as u64,
        });
    }
    let sample = |i: usize| -> f32 {
        let v = if bytes_per == 1 { raw[i] as u32 } else { u16::from_le_bytes([raw[2 * i], raw[2 * i + 1]]) as u32 };
        let mask = if bits_stored >= 32 { u32::MAX } else { (1u32 << bits_stored) - 1 };
        let v = v & mask;
        if signed && bits_stored < 32 && v >> (bits_stored - 1) & 1 == 1 {
            v as f32 - (1u64 << bits_stored) as f32
        } else {
            v as f32
        }
    };
    let samples_out = decoded.samples_per_pixel() as usize;
    let max_val = ((1u64 << bits_stored) - 1) as f32;
    let grey = match (samples_out, out_photometric.as_str(), &palette) {
        (1, _, Some(_)) => GreyConversion::Palette,
        (1, "MONOCHROME1", _) => GreyConversion::Inverted,
        (1, _, _) => GreyConversion::AsStored,
        (3, "YBR_FULL" | "YBR_FULL_422", _) => GreyConversion::LumaChannel,
        (3, "RGB", _) => GreyConversion::Luma,
        _ => {
            return Err(Error::DType {
                path: path.to_path_buf(),
                found: format!("photometric interpretation {out_photometric} with {samples_out} samples"),
                expected: "MONOCHROME1/2, PALETTE COLOR, RGB or YBR_FULL(_422)".into(),
            });
        }
    };
    let plane = rows * cols;
    let frames = Array3::from_shape_fn((n_frames, rows, cols), |(k, r, c)| {
        let p = r * cols + c;
        let base = k * per_frame;
        match grey {
            GreyConversion::AsStored => sample(base + p),
            GreyConversion::Inverted => max_val - sample(base + p),
            GreyConversion::Palette => palette.as_ref().map_or(0.0, |pal| pal.grey(sample(base + p))),
            GreyConversion::LumaChannel => {
                if planar {
                    sample(base + p)
                } else {
                    sample(base + 3 * p)
                }
            }
            GreyConversion::Luma => {
                let (r0, g0, b0) = if planar {
                    (sample(base + p), sample(base + plane + p), sample(base + 2 * plane + p))
                } else {
                    (sample(base + 3 * p), sample(base + 3 * p + 1), sample(base + 3 * p + 2))
                };
                luma(r0, g0, b0)
            }
        }
    });

    let intensity = match text(&obj, tags::PIXEL_INTENSITY_RELATIONSHIP).as_deref() {
        Some("LIN") => Some(Intensity::Linear),
        Some("LOG") => Some(Intensity::Log),
        _ => None,
    };
    let mut meta = DicomMeta {
        sop_class_uid: sop,
        kind,
        modality: text(&obj, tags::MODALITY),
        transfer_syntax,
        photometric,
        grey,
        bits_stored,
        aline_rate_hz: float(&obj, tags::A_LINE_RATE),
        aline_spacing_mm: float(&obj, tags::A_LINE_PIXEL_SPACING),
        pixel_spacing_mm: floats(&obj, tags::PIXEL_SPACING).and_then(|v| (v.len() == 2).then(|| [v[0], v[1]])),
        first_aline_deg: float(&obj, tags::FIRST_A_LINE_LOCATION),
        intensity,
        log_compressed: false,
        seam_line_index: Vec::new(),
        seam_rolled: false,
        z_offset: Vec::new(),
        z_offset_applied: false,
        padded_alines: 0,
        frame_times_ms: frame_times(&obj, n_frames),
        pullback_rate_mm_s: float(&obj, tags::IVUS_PULLBACK_RATE),
        pullback_frames: match (
            int(&obj, tags::IVUS_PULLBACK_START_FRAME_NUMBER),
            int(&obj, tags::IVUS_PULLBACK_STOP_FRAME_NUMBER),
        ) {
            (Some(a), Some(b)) if a >= 0 && b >= 0 => Some((a as u32, b as u32)),
            _ => None,
        },
    };
    if kind != DicomKind::IvoctForProcessing {
        return Ok(DicomImage { frames, layout: Layout::Cartesian, meta });
    }
    let frames = ivoct_processing(path, &obj, frames, &mut meta, opts)?;
    Ok(DicomImage { frames, layout: Layout::Polar, meta })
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
        let centre = match opts.centre {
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
            None => find_catheter_centre(self.frames.mean_axis(Axis(0)).expect("at least one frame").view()),
        };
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
        let sampler = PolarSampler::new(geometry);
        let mut out = Array3::zeros((n, opts.n_alines, geometry.depth()));
        let mut square = Array2::zeros((size, size));
        // The part of the frame inside the square, and where it lands there (square index =
        // frame index - centre + half).
        let span = |centre: isize, len: usize| {
            let lo = (centre - half as isize).max(0);
            let hi = (centre + half as isize + 1).min(len as isize);
            (lo as usize, hi.max(lo) as usize, (lo - centre + half as isize) as usize)
        };
        let (r0, r1, sr) = span(cy, rows);
        let (c0, c1, sc) = span(cx, cols);
        for (k, frame) in self.frames.outer_iter().enumerate() {
            square.slice_mut(s![sr..sr + (r1 - r0), sc..sc + (c1 - c0)]).assign(&frame.slice(s![r0..r1, c0..c1]));
            out.slice_mut(s![k, .., ..]).assign(&sampler.convert(square.view())?);
        }
        Ok((out, centre))
    }
}

/// Finds the catheter centre of a Cartesian IVOCT / IVUS picture: the point around which the
/// nearest bright ring (the catheter sheath) is roundest.
///
/// From each candidate centre (a dark pixel: the catheter's axis), 64 rays go out to the first sample above half-way between the
/// picture's 5th and 99th percentiles (a ray that meets it within 2.5 pixels counts as a
/// miss); the candidate whose ray lengths vary least (mean absolute
/// deviation from their median, over the 80 % of rays nearest it) wins. The search covers the middle 60 % of the picture on a 2-pixel
/// grid, then refines to 0.25 pixels. [`CatheterCentre::is_confident`] says whether to trust
/// the answer; give the centre in [`DicomParams::centre`] when it is not.
pub fn find_catheter_centre(picture: ArrayView2<'_, f32>) -> CatheterCentre {
    let (rows, cols) = picture.dim();
    let mut values: Vec<f32> = picture.iter().copied().filter(|v| v.is_finite()).collect();
    let fallback = CatheterCentre {
        centre: [(cols as f64 - 1.0) / 2.0, (rows as f64 - 1.0) / 2.0],
        sheath_radius: 0.0,
        spread: f64::INFINITY,
        coverage: 0.0,
        given: false,
    };
    if values.len() < 16 || rows < 8 || cols < 8 {
        return fallback;
    }
    values.sort_by(f32::total_cmp);
    let q = |f: f64| values[((values.len() - 1) as f64 * f) as usize];
    let threshold = 0.5 * (q(0.05) + q(0.99));
    if q(0.99) <= q(0.05) {
        return fallback;
    }
    let max_r = 0.45 * rows.min(cols) as f64;
    let score = |cx: f64, cy: f64| -> (f64, f64, f64) {
        // The catheter's axis is dark: a candidate on a bright pixel is none.
        if bilinear(picture, cx, cy).is_none_or(|v| v > threshold) {
            return (f64::INFINITY, 0.0, 0.0);
        }
        let mut radii = Vec::with_capacity(64);
        for i in 0..64 {
            let t = std::f64::consts::TAU * i as f64 / 64.0;
            let (dx, dy) = (t.cos(), t.sin());
            let mut r = 0.5;
            while r < max_r {
                if bilinear(picture, cx + r * dx, cy + r * dy).is_some_and(|v| v > threshold) {
                    // A ring closer than 2.5 pixels is no catheter lumen around this
                    // candidate (a speckle hole in tissue, a pixel beside the sheath).
                    if r >= 2.5 {
                        radii.push(r);
                    }
                    break;
                }
                r += 0.5;
            }
        }
        let coverage = radii.len() as f64 / 64.0;
        if radii.len() < 8 {
            return (f64::INFINITY, 0.0, coverage);
        }
        let med = median(&mut radii.clone());
        // Mean absolute deviation over the middle 80 % of the deviations: robust to a few
        // rays that hit a guide wire or miss the ring, but not to half of them.
        let mut dev: Vec<f64> = radii.iter().map(|r| (r - med).abs()).collect();
        dev.sort_by(f64::total_cmp);
        let keep = &dev[..(dev.len() * 4).div_ceil(5)];
        let mad = keep.iter().sum::<f64>() / keep.len() as f64;
        // Missing rays count against a candidate, so a centre inside the tissue loses.
        (mad + 4.0 * (1.0 - coverage), med, coverage)
    };
    let mut best = (f64::INFINITY, fallback.centre, 0.0, 0.0);
    let (c0, r0) = (fallback.centre[0], fallback.centre[1]);
    let (hx, hy) = (0.3 * cols as f64, 0.3 * rows as f64);
    let consider = |cx: f64, cy: f64, best: &mut (f64, [f64; 2], f64, f64)| {
        let (s, med, cov) = score(cx, cy);
        let d0 = (cx - c0).hypot(cy - r0);
        // Ties go to the candidate nearer the picture's centre.
        if s < best.0 - 1e-9 || (s <= best.0 + 1e-9 && d0 < (best.1[0] - c0).hypot(best.1[1] - r0)) {
            *best = (s, [cx, cy], med, cov);
        }
    };
    let mut y = r0 - hy;
    while y <= r0 + hy {
        let mut x = c0 - hx;
        while x <= c0 + hx {
            consider(x, y, &mut best);
            x += 2.0;
        }
        y += 2.0;
    }
    for step in [0.5, 0.25] {
        let centre = best.1;
        for j in -4..=4 {
            for i in -4..=4 {
                consider(centre[0] + i as f64 * step, centre[1] + j as f64 * step, &mut best);
            }
        }
    }
    let (s, centre, med, cov) = best;
    CatheterCentre { centre, sheath_radius: med, spread: (s - 4.0 * (1.0 - cov)).max(0.0), coverage: cov, given: false }
}

/// [`Error::Format`] for a DICOM file.
fn format_err(path: &Path, reason: impl Into<String>) -> Error {
    Error::Format { format: "DICOM", path: path.to_path_buf(), offset: 0, reason: reason.into() }
}

fn bilinear(a: ArrayView2<'_, f32>, x: f64, y: f64) -> Option<f32> {
    let (rows, cols) = a.dim();
    if !(x >= 0.0 && y >= 0.0 && x <= (cols - 1) as f64 && y <= (rows - 1) as f64) {
        return None;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(cols - 1), (y0 + 1).min(rows - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let top = a[[y0, x0]] * (1.0 - fx) + a[[y0, x1]] * fx;
    let bottom = a[[y1, x0]] * (1.0 - fx) + a[[y1, x1]] * fx;
    Some(top * (1.0 - fy) + bottom * fy)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

fn luma(r: f32, g: f32, b: f32) -> f32 {
    (0.299 * r as f64 + 0.587 * g as f64 + 0.114 * b as f64) as f32
}

/// Padding, seam, Z offset and intensity of IVOCT For Processing frames.
fn ivoct_processing(
    path: &Path,
    obj: &DefaultDicomObject,
    frames: Array3<f32>,
    meta: &mut DicomMeta,
    opts: &DicomParams,
) -> Result<Array3<f32>> {
    let (n, rows, depth) = frames.dim();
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
            "Number of Padded A-lines (0052,0038) differs between frames; this reader needs one value".into()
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
    let apply_z = opts.apply_z_offset && !already;
    let log = opts.log_compress_linear && meta.intensity == Some(Intensity::Linear);
    let mut out = Array3::zeros((n, n_alines, depth));
    for k in 0..n {
        let seam = if opts.roll_seam { seams[k] } else { 0 };
        let z = if apply_z { zs[k] as isize } else { 0 };
        for a in 0..n_alines {
            let src_row = (a + seam) % n_alines;
            for d in 0..depth {
                let sd = d as isize - z;
                if (0..depth as isize).contains(&sd) {
                    let v = frames[[k, src_row, sd as usize]];
                    out[[k, a, d]] = if log { 10.0 * v.max(1.0).log10() } else { v };
                }
            }
        }
    }
    meta.seam_line_index = seams;
    meta.seam_rolled = opts.roll_seam;
    meta.z_offset = zs;
    meta.z_offset_applied = apply_z;
    meta.padded_alines = pad as usize;
    meta.log_compressed = log;
    Ok(out)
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

/// A palette (the red, green and blue lookup tables of `PALETTE COLOR`).
struct Palette {
    first: f32,
    scale: f32,
    rgb: [Vec<f32>; 3],
}

impl Palette {
    fn from_obj(path: &Path, obj: &DefaultDicomObject) -> Result<Self> {
        let fmt = |reason: String| format_err(path, reason);
        let pairs = [
            (tags::RED_PALETTE_COLOR_LOOKUP_TABLE_DESCRIPTOR, tags::RED_PALETTE_COLOR_LOOKUP_TABLE_DATA),
            (tags::GREEN_PALETTE_COLOR_LOOKUP_TABLE_DESCRIPTOR, tags::GREEN_PALETTE_COLOR_LOOKUP_TABLE_DATA),
            (tags::BLUE_PALETTE_COLOR_LOOKUP_TABLE_DESCRIPTOR, tags::BLUE_PALETTE_COLOR_LOOKUP_TABLE_DATA),
        ];
        let mut rgb: [Vec<f32>; 3] = Default::default();
        let (mut first, mut bits) = (0.0, 16);
        for (ch, (desc_tag, data_tag)) in pairs.into_iter().enumerate() {
            let desc = obj
                .get(desc_tag)
                .and_then(|e| e.to_multi_int::<i64>().ok())
                .filter(|d| d.len() == 3)
                .ok_or_else(|| fmt(format!("PALETTE COLOR without a 3-value descriptor {desc_tag}")))?;
            let entries = if desc[0] == 0 { 65536 } else { desc[0].clamp(1, 65536) as usize };
            first = desc[1] as f32;
            bits = if desc[2] == 8 { 8 } else { 16 };
            let data = obj.get(data_tag).ok_or_else(|| fmt(format!("PALETTE COLOR without its table {data_tag}")))?;
            let raw = data.to_bytes().map_err(|e| fmt(format!("palette table {data_tag}: {e}")))?;
            let values: Vec<f32> = if bits == 16 {
                raw.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]]) as f32).collect()
            } else {
                raw.iter().map(|&x| x as f32).collect()
            };
            if values.len() < entries {
                return Err(fmt(format!(
                    "palette table {data_tag} has {} entries, its descriptor says {entries}",
                    values.len()
                )));
            }
            rgb[ch] = values[..entries].to_vec();
        }
        let scale = 255.0 / ((1u32 << bits) - 1) as f32;
        Ok(Self { first, scale, rgb })
    }

    fn grey(&self, index: f32) -> f32 {
        let at = |t: &Vec<f32>| {
            let i = (index - self.first).clamp(0.0, (t.len() - 1) as f32) as usize;
            t[i] * self.scale
        };
        luma(at(&self.rgb[0]), at(&self.rgb[1]), at(&self.rgb[2]))
    }
}

fn text(obj: &InMemDicomObject, tag: dicom_object::Tag) -> Option<String> {
    obj.get(tag)
        .and_then(|e| e.to_str().ok())
        .map(|s| s.trim_matches(|c: char| c == '\0' || c.is_whitespace()).to_string())
        .filter(|s| !s.is_empty())
}

fn int(obj: &InMemDicomObject, tag: dicom_object::Tag) -> Option<i64> {
    obj.get(tag).and_then(|e| e.to_int::<i64>().ok())
}

fn float(obj: &InMemDicomObject, tag: dicom_object::Tag) -> Option<f64> {
    obj.get(tag).and_then(|e| e.to_float64().ok()).filter(|v| v.is_finite())
}

fn floats(obj: &InMemDicomObject, tag: dicom_object::Tag) -> Option<Vec<f64>> {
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

/// What [`write_ivoct`] records beside the pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct IvoctWriteMeta {
    /// The grey value written as 65535 (the largest u16); values are scaled by
    /// `65535 / full_scale`, rounded and clamped to 0..=65535. For frames on 0..1, 1.
    pub full_scale: f32,
    /// A-line Rate (0052,0011), A-lines per second.
    pub aline_rate_hz: Option<f64>,
    /// A-line Pixel Spacing (0052,0014), millimetres.
    pub aline_spacing_mm: Option<f64>,
    /// First A-line Location (0052,0034), degrees (0 = vertical).
    pub first_aline_deg: f64,
    /// Pixel Intensity Relationship (0028,1040) of the values.
    pub intensity: Intensity,
    /// Patient ID (0010,0020) to record; empty by default (an anonymous file).
    pub patient_id: String,
}

impl Default for IvoctWriteMeta {
    fn default() -> Self {
        Self {
            full_scale: 1.0,
            aline_rate_hz: None,
            aline_spacing_mm: None,
            first_aline_deg: 0.0,
            intensity: Intensity::Log,
            patient_id: String::new(),
        }
    }
}

/// Writes a polar stream `(frames, A-lines, depth)` as an IVOCT For Processing file
/// (explicit VR little endian, 16-bit MONOCHROME2, one A-line a row, no padding, seam at
/// row 0, Z offset applied). Refuses to replace an existing file unless `mode` says so, and
/// then replaces it atomically, as every writer here.
pub fn write_ivoct(
    path: impl AsRef<Path>,
    stream: ndarray::ArrayView3<'_, f32>,
    meta: &IvoctWriteMeta,
    mode: super::WriteMode,
) -> Result<()> {
    use dicom_core::value::DataSetSequence;
    use dicom_core::{DataElement, PrimitiveValue, VR};
    use dicom_object::FileMetaTableBuilder;

    let path = path.as_ref();
    let (n, rows, cols) = stream.dim();
    if n == 0 || rows == 0 || cols == 0 {
        return Err(Error::Empty { what: "IVOCT stream", shape: vec![n, rows, cols] });
    }
    if rows > u16::MAX as usize || cols > u16::MAX as usize || n > i32::MAX as usize {
        return Err(Error::param(
            "stream shape",
            format!("{n} x {rows} x {cols}"),
            "DICOM rows and columns fit 16 bits",
        ));
    }
    if !(meta.full_scale.is_finite() && meta.full_scale > 0.0) {
        return Err(Error::param("full_scale", meta.full_scale, "must be finite and > 0"));
    }
    for (name, v) in [("aline_rate_hz", meta.aline_rate_hz), ("aline_spacing_mm", meta.aline_spacing_mm)] {
        if let Some(v) = v.filter(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(Error::param(name, v, "must be finite and > 0"));
        }
    }
    if !(meta.first_aline_deg.is_finite() && (0.0..=360.0).contains(&meta.first_aline_deg)) {
        return Err(Error::param("first_aline_deg", meta.first_aline_deg, "must be in 0..=360 degrees"));
    }
    if let Some(((k, i, j), &value)) = stream.indexed_iter().find(|(_, v)| !v.is_finite()) {
        return Err(Error::NonFinite { what: "IVOCT stream", index: vec![k, i, j], value: f64::from(value) });
    }
    let scale = 65535.0 / meta.full_scale;
    let pixels: Vec<u16> = stream.iter().map(|&v| (v * scale).round().clamp(0.0, 65535.0) as u16).collect();

    // Deterministic UIDs under the ISO "2.25" (UUID-derived) root, from the content, so that
    // writing the same stream twice gives the same file.
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for &p in pixels.iter().step_by(97) {
        hash = (hash ^ p as u64).wrapping_mul(0x0100_0000_01b3);
    }
    let uid = |k: u64| format!("2.25.{}", (hash as u128) << 8 | k as u128);
    let el = |tag, vr, v: PrimitiveValue| DataElement::new(tag, vr, v);
    let text = |s: &str| PrimitiveValue::from(s);
    let mut obj = InMemDicomObject::new_empty();
    obj.put(el(tags::SOP_CLASS_UID, VR::UI, text(IVOCT_PROCESSING)));
    obj.put(el(tags::SOP_INSTANCE_UID, VR::UI, text(&uid(1))));
    obj.put(el(tags::STUDY_INSTANCE_UID, VR::UI, text(&uid(2))));
    obj.put(el(tags::SERIES_INSTANCE_UID, VR::UI, text(&uid(3))));
    obj.put(el(tags::MODALITY, VR::CS, text("IVOCT")));
    obj.put(el(tags::PATIENT_ID, VR::LO, text(&meta.patient_id)));
    obj.put(el(tags::PRESENTATION_INTENT_TYPE, VR::CS, text("FOR PROCESSING")));
    obj.put(el(tags::SAMPLES_PER_PIXEL, VR::US, PrimitiveValue::from(1u16)));
    obj.put(el(tags::PHOTOMETRIC_INTERPRETATION, VR::CS, text("MONOCHROME2")));
    obj.put(el(tags::NUMBER_OF_FRAMES, VR::IS, text(&n.to_string())));
    obj.put(el(tags::ROWS, VR::US, PrimitiveValue::from(rows as u16)));
    obj.put(el(tags::COLUMNS, VR::US, PrimitiveValue::from(cols as u16)));
    obj.put(el(tags::BITS_ALLOCATED, VR::US, PrimitiveValue::from(16u16)));
    obj.put(el(tags::BITS_STORED, VR::US, PrimitiveValue::from(16u16)));
    obj.put(el(tags::HIGH_BIT, VR::US, PrimitiveValue::from(15u16)));
    obj.put(el(tags::PIXEL_REPRESENTATION, VR::US, PrimitiveValue::from(0u16)));
    let relation = match meta.intensity {
        Intensity::Linear => "LIN",
        Intensity::Log => "LOG",
    };
    obj.put(el(tags::PIXEL_INTENSITY_RELATIONSHIP, VR::CS, text(relation)));
    obj.put(el(tags::A_LINES_PER_FRAME, VR::UL, PrimitiveValue::from(rows as u32)));
    if let Some(r) = meta.aline_rate_hz {
        obj.put(el(tags::A_LINE_RATE, VR::FD, PrimitiveValue::from(r)));
    }
    if let Some(d) = meta.aline_spacing_mm {
        obj.put(el(tags::A_LINE_PIXEL_SPACING, VR::FD, PrimitiveValue::from(d)));
    }
    obj.put(el(tags::FIRST_A_LINE_LOCATION, VR::FD, PrimitiveValue::from(meta.first_aline_deg)));
    obj.put(el(tags::OCTZ_OFFSET_APPLIED, VR::CS, text("YES")));
    // Every frame: seam at row 0, no Z offset left to apply, no padding.
    let mut content = InMemDicomObject::new_empty();
    content.put(el(tags::OCTZ_OFFSET_CORRECTION, VR::SS, PrimitiveValue::from(0i16)));
    content.put(el(tags::SEAM_LINE_INDEX, VR::UL, PrimitiveValue::from(0u32)));
    content.put(el(tags::NUMBER_OF_PADDED_A_LINES, VR::UL, PrimitiveValue::from(0u32)));
    let mut shared = InMemDicomObject::new_empty();
    shared.put(DataElement::new(
        tags::INTRAVASCULAR_OCT_FRAME_CONTENT_SEQUENCE,
        VR::SQ,
        DataSetSequence::from(vec![content]),
    ));
    obj.put(DataElement::new(tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE, VR::SQ, DataSetSequence::from(vec![shared])));
    obj.put(el(tags::PIXEL_DATA, VR::OW, PrimitiveValue::U16(pixels.into())));

    let dicom_err = |reason: String| format_err(path, reason);
    let file = obj
        .with_meta(FileMetaTableBuilder::new().transfer_syntax("1.2.840.10008.1.2.1"))
        .map_err(|e| dicom_err(format!("cannot build the file meta group: {e}")))?;
    super::write_file(path, mode, |w| file.write_all(w).map_err(|e| dicom_err(format!("cannot write: {e}"))))
}
