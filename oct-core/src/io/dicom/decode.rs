//! What a file's header says of its frames, and how one frame's stored samples become grey.

use std::path::Path;

use dicom_dictionary_std::tags;
use dicom_object::DefaultDicomObject;
use ndarray::Array2;

use super::{
    DicomKind, DicomMeta, GreyConversion, IVOCT_PRESENTATION, IVOCT_PROCESSING, Intensity, Palette, US_MULTIFRAME,
    float, floats, format_err, frame_times, int, luma, text,
};
use crate::io::ReadLimits;
use crate::{Error, Result};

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
        crate::io::check_axes(path, &[n_frames, rows, cols, samples])?;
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
    pub(super) bytes_per: usize,
    pub(super) bits_stored: u16,
    signed: bool,
    planar: bool,
    pub(super) grey: GreyConversion,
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
