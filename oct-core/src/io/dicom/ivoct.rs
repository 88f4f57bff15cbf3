//! The IVOCT For Processing steps: padding, seam, Z offset and intensity, frame by frame.

use std::path::Path;

use dicom_dictionary_std::tags;
use dicom_object::{DefaultDicomObject, InMemDicomObject};
use ndarray::{Array2, ArrayView2};

use super::{DicomMeta, DicomParams, Intensity, format_err, int, text};
use crate::Result;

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
