//! Writing IVOCT For Processing files.

use std::path::Path;

use dicom_dictionary_std::tags;
use dicom_object::InMemDicomObject;

use super::{IVOCT_PROCESSING, Intensity, format_err};
use crate::{Error, Result};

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
/// then replaces it atomically, as every writer here. [`IvoctWriter`] writes the same file
/// frame by frame.
pub fn write_ivoct(
    path: impl AsRef<Path>,
    stream: ndarray::ArrayView3<'_, f32>,
    meta: &IvoctWriteMeta,
    mode: crate::io::WriteMode,
) -> Result<()> {
    let (n, rows, cols) = stream.dim();
    let mut w = IvoctWriter::create(path, n, (rows, cols), meta, mode)?;
    for f in stream.outer_iter() {
        w.write(f)?;
    }
    w.finish()
}

/// Writes an IVOCT For Processing file frame by frame (the file [`write_ivoct`] writes), so
/// a long stream never has to be held in memory.
///
/// The header is written when the writer is made, with placeholder UIDs of the final
/// length; [`IvoctWriter::finish`] writes the UIDs, which are derived from the pixels (so
/// that writing the same stream twice gives the same file). A writer dropped before
/// `finish` removes its file. One DICOM pixel data element holds at most 4 GiB (about
/// 5 000 frames of 832 x 512): a longer stream is refused when the writer is made.
///
/// ```
/// use ndarray::Array2;
/// use oct_core::io::WriteMode;
/// use oct_core::io::dicom::{IvoctWriteMeta, IvoctWriter, read};
/// let dir = tempfile::tempdir()?;
/// let path = dir.path().join("corrected.dcm");
/// let mut w = IvoctWriter::create(&path, 3, (16, 8), &IvoctWriteMeta::default(), WriteMode::CreateNew)?;
/// for k in 0..3 {
///     w.write(Array2::from_elem((16, 8), k as f32 / 4.0).view())?;
/// }
/// w.finish()?;
/// assert_eq!(read(&path)?.frames.dim(), (3, 16, 8));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct IvoctWriter {
    path: std::path::PathBuf,
    file: Option<crate::io::AtomicFile>,
    header: Vec<u8>,
    frames: usize,
    size: (usize, usize),
    written: usize,
    scale: f32,
    hash: u64,
    /// Samples written so far (the UID hash takes every 97th).
    samples: u64,
    buf: Vec<u8>,
}

impl std::fmt::Debug for IvoctWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IvoctWriter").field("path", &self.path).field("written", &self.written).finish()
    }
}

const HASH_START: u64 = 0xcbf2_9ce4_8422_2325;

/// UID `k` of a file whose pixels hash to `hash`: under the ISO "2.25" (UUID-derived) root,
/// always 39 digits (the top bit of the 128-bit number is set), so the placeholders the
/// header is first written with have the final length.
fn uid(hash: u64, k: u64) -> String {
    format!("2.25.{}", (1u128 << 127) | ((hash as u128) << 8) | k as u128)
}

impl IvoctWriter {
    /// Creates `path` for `frames` polar frames of `(rows, cols)` (A-lines x depth).
    pub fn create(
        path: impl AsRef<Path>,
        frames: usize,
        (rows, cols): (usize, usize),
        meta: &IvoctWriteMeta,
        mode: crate::io::WriteMode,
    ) -> Result<Self> {
        use dicom_core::value::DataSetSequence;
        use dicom_core::{DataElement, PrimitiveValue, VR};
        use dicom_object::FileMetaTableBuilder;
        use std::io::Write;

        let path = path.as_ref();
        let n = frames;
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
        let data_len = n as u128 * rows as u128 * cols as u128 * 2;
        if data_len >= u32::MAX as u128 {
            return Err(Error::param(
                "stream shape",
                format!("{n} x {rows} x {cols} ({data_len} bytes of 16-bit pixels)"),
                "one DICOM pixel data element holds at most 4 GiB: write .npy, or split the stream",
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
        let el = |tag, vr, v: PrimitiveValue| DataElement::new(tag, vr, v);
        let text = |s: &str| PrimitiveValue::from(s);
        let mut obj = InMemDicomObject::new_empty();
        obj.put(el(tags::SOP_CLASS_UID, VR::UI, text(IVOCT_PROCESSING)));
        obj.put(el(tags::SOP_INSTANCE_UID, VR::UI, text(&uid(0, 1))));
        obj.put(el(tags::STUDY_INSTANCE_UID, VR::UI, text(&uid(0, 2))));
        obj.put(el(tags::SERIES_INSTANCE_UID, VR::UI, text(&uid(0, 3))));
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

        let dicom_err = |reason: String| format_err(path, reason);
        let file = obj
            .with_meta(FileMetaTableBuilder::new().transfer_syntax("1.2.840.10008.1.2.1"))
            .map_err(|e| dicom_err(format!("cannot build the file meta group: {e}")))?;
        let mut header = Vec::new();
        file.write_all(&mut header).map_err(|e| dicom_err(format!("cannot write: {e}")))?;
        // The pixel data element's header, explicit VR little endian: (7FE0,0010) OW, length.
        header.extend_from_slice(&[0xE0, 0x7F, 0x10, 0x00, b'O', b'W', 0, 0]);
        header.extend_from_slice(&(data_len as u32).to_le_bytes());
        let mut out = crate::io::AtomicFile::create(path, mode)?;
        out.writer().write_all(&header).map_err(|e| Error::io(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            file: Some(out),
            header,
            frames: n,
            size: (rows, cols),
            written: 0,
            scale: 65535.0 / meta.full_scale,
            hash: HASH_START,
            samples: 0,
            buf: Vec::with_capacity(rows * cols * 2),
        })
    }

    /// Frames written so far.
    pub fn written(&self) -> usize {
        self.written
    }

    /// Appends one frame `(rows, cols)`: values are scaled by `65535 / full_scale`, rounded
    /// and clamped to 0..=65535; a non-finite value is refused, naming the frame.
    pub fn write(&mut self, frame: ndarray::ArrayView2<'_, f32>) -> Result<()> {
        use std::io::Write;
        if frame.dim() != self.size {
            return Err(Error::ShapeMismatch {
                what: "IVOCT frame (A-lines x depth)",
                expected: vec![self.size.0, self.size.1],
                got: vec![frame.nrows(), frame.ncols()],
            });
        }
        if self.written >= self.frames {
            return Err(Error::ShapeMismatch {
                what: "IVOCT stream frames",
                expected: vec![self.frames],
                got: vec![self.written + 1],
            });
        }
        let k = self.written;
        if let Some(((i, j), &value)) = frame.indexed_iter().find(|(_, v)| !v.is_finite()) {
            return Err(Error::NonFinite { what: "IVOCT stream", index: vec![k, i, j], value: f64::from(value) });
        }
        self.buf.clear();
        for &v in frame.iter() {
            let p = (v * self.scale).round().clamp(0.0, 65535.0) as u16;
            if self.samples.is_multiple_of(97) {
                self.hash = (self.hash ^ p as u64).wrapping_mul(0x0100_0000_01b3);
            }
            self.samples += 1;
            self.buf.extend_from_slice(&p.to_le_bytes());
        }
        let file = self.file.as_mut().expect("open until finish");
        file.writer().write_all(&self.buf).map_err(|e| Error::io(&self.path, e))?;
        self.written += 1;
        Ok(())
    }

    /// Writes the UIDs into the header and completes the file: every promised frame must
    /// have been written.
    pub fn finish(mut self) -> Result<()> {
        use std::io::{Seek, Write};
        if self.written != self.frames {
            return Err(Error::ShapeMismatch {
                what: "IVOCT stream frames",
                expected: vec![self.frames],
                got: vec![self.written],
            });
        }
        let mut header = std::mem::take(&mut self.header);
        for k in 1..=3 {
            let (from, to) = (uid(0, k), uid(self.hash, k));
            let (from, to) = (from.as_bytes(), to.as_bytes());
            debug_assert_eq!(from.len(), to.len());
            let mut at = 0;
            while let Some(pos) = header[at..].windows(from.len()).position(|w| w == from) {
                header[at + pos..at + pos + from.len()].copy_from_slice(to);
                at += pos + from.len();
            }
        }
        let mut file = self.file.take().expect("open until finish");
        let w = file.writer();
        w.seek(std::io::SeekFrom::Start(0)).and_then(|_| w.write_all(&header)).map_err(|e| Error::io(&self.path, e))?;
        file.finish()
    }
}
