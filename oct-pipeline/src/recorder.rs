//! A session folder written while the loop runs, in bounded memory.
//!
//! ```text
//! DIR/manifest.json   what ran (source, robot, objects, periods), written at the start and
//!                     completed at the end with the summary (or the error that stopped it)
//! DIR/frames.jsonl    one FrameRecord per line: outcome, quality, tactile reading, robot
//!                     state, command, timings, truth (simulator)
//! DIR/corrected.npy   the corrected stream (frames, n_alines, depth) f32, streamed
//! DIR/surfaces.npy    per corrected row (frames, objects, 3, n_alines) f32: upper, lower,
//!                     presence of the frame the encoder saw (the raw one by default:
//!                     `session.segmented`); NaN where the segmentation failed
//! DIR/raw.npy         with Recorder::with_raw: the raw frame of each corrected row
//! ```
//!
//! `corrected.npy` rows are the frames that reached the encoder, in order
//! (`FrameRecord::corrected_row`); [`crate::Replay::open`] on the folder replays them.

use std::io::Write;
use std::path::{Path, PathBuf};

use ndarray::{Array2, Array3};
use oct_core::SurfaceSet;
use oct_core::io::{WriteMode, npy::StreamWriter};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::record::FrameRecord;
use crate::stats::Summary;

/// The corrected stream's file name in a recording.
pub const CORRECTED: &str = "corrected.npy";
/// The surfaces' file name in a recording.
pub const SURFACES: &str = "surfaces.npy";
/// The raw frames' file name in a recording ([`Recorder::with_raw`]).
pub const RAW: &str = "raw.npy";
/// The per-frame records' file name in a recording.
pub const FRAMES: &str = "frames.jsonl";
/// The manifest's file name in a recording.
pub const MANIFEST: &str = "manifest.json";
/// The recording format written in the manifest.
pub const FORMAT: &str = "oct-pipeline session 1";

/// What ran, for the manifest.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SessionInfo {
    /// The frame source.
    pub source: String,
    /// The robot.
    pub robot: String,
    /// The encoder's objects (the order of `surfaces.npy`).
    pub objects: Vec<String>,
    /// `(n_alines, depth)`, when the source knew it.
    pub frame_size: Option<(usize, usize)>,
    /// The control period (s).
    pub control_period_s: f64,
    /// The deadline (s), if any.
    pub deadline_s: Option<f64>,
    /// Whether a stabiliser ran.
    pub stabilised: bool,
    /// Which frame the encoder segmented: `corrected` or `raw` (so `surfaces.npy` belongs
    /// to `corrected.npy`'s rows or to `raw.npy`'s).
    pub segmented: &'static str,
}

#[derive(Serialize)]
struct Manifest<'a> {
    format: &'static str,
    /// The session ran to the end of its source (false while it runs, or when an error
    /// stopped it: `stopped_by` says which).
    complete: bool,
    session: &'a SessionInfo,
    summary: Option<&'a Summary>,
    stopped_by: Option<String>,
    files: Vec<&'static str>,
}

/// Writes a session into a new folder (see the module docs).
pub struct Recorder {
    dir: PathBuf,
    info: Option<SessionInfo>,
    frames: std::io::BufWriter<std::fs::File>,
    corrected: Option<StreamWriter<f32>>,
    surfaces: Option<StreamWriter<f32>>,
    raw: Option<Option<StreamWriter<f32>>>,
    size: Option<(usize, usize)>,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io { path: path.to_path_buf(), source }
}

impl Recorder {
    /// Creates the folder `dir`, which must not exist or be empty (a recording is never
    /// written over another).
    pub fn create(dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        oct_core::io::check_output_dir(&dir, false)?;
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let path = dir.join(FRAMES);
        let file = std::fs::OpenOptions::new().write(true).create_new(true).open(&path).map_err(io(&path))?;
        Ok(Self {
            dir,
            info: None,
            frames: std::io::BufWriter::new(file),
            corrected: None,
            surfaces: None,
            raw: None,
            size: None,
        })
    }

    /// Also records the raw frame of every corrected row (`raw.npy`): the stream before
    /// NURD correction, for an en-face before / after.
    pub fn with_raw(mut self) -> Self {
        self.raw = Some(None);
        self
    }

    /// Whether raw frames are recorded.
    pub fn records_raw(&self) -> bool {
        self.raw.is_some()
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn manifest(&self, summary: Option<&Summary>, stopped_by: Option<String>) -> Result<()> {
        let Some(info) = &self.info else { return Ok(()) };
        let m = Manifest {
            format: FORMAT,
            complete: summary.is_some() && stopped_by.is_none(),
            session: info,
            summary,
            stopped_by,
            files: if self.raw.is_some() {
                vec![MANIFEST, FRAMES, CORRECTED, SURFACES, RAW]
            } else {
                vec![MANIFEST, FRAMES, CORRECTED, SURFACES]
            },
        };
        oct_core::io::write_json(self.dir.join(MANIFEST), &m, WriteMode::Overwrite)?;
        Ok(())
    }

    /// Writes the manifest of a session that starts (called by the pipeline).
    pub fn begin(&mut self, info: &SessionInfo) -> Result<()> {
        self.info = Some(info.clone());
        self.manifest(None, None)
    }

    /// Appends one frame (called by the pipeline after its command): its record, and the
    /// corrected frame with its surfaces (and its raw frame, [`Recorder::with_raw`]) when it
    /// reached the encoder.
    pub fn frame(
        &mut self,
        rec: &FrameRecord,
        frame: Option<(&Array2<f32>, Option<&SurfaceSet>)>,
        raw: Option<&Array2<f32>>,
    ) -> Result<()> {
        let path = self.dir.join(FRAMES);
        let line = serde_json::to_string(rec).map_err(|e| Error::Io { path: path.clone(), source: e.into() })?;
        writeln!(self.frames, "{line}").map_err(io(&path))?;
        let Some((image, surfaces)) = frame else { return Ok(()) };
        let dim = image.dim();
        let size = *self.size.get_or_insert(dim);
        if size != dim {
            return Err(Error::InvalidParameter {
                name: "recorded frame",
                value: format!("{} x {}", dim.0, dim.1),
                expected: format!("the session's first frame size, {} x {}", size.0, size.1),
            });
        }
        let objects = self.info.as_ref().map_or(0, |i| i.objects.len());
        if self.corrected.is_none() {
            self.corrected =
                Some(StreamWriter::open_ended(self.dir.join(CORRECTED), &[dim.0, dim.1], WriteMode::CreateNew)?);
            self.surfaces =
                Some(StreamWriter::open_ended(self.dir.join(SURFACES), &[objects, 3, dim.0], WriteMode::CreateNew)?);
            if let Some(slot) = self.raw.as_mut() {
                *slot = Some(StreamWriter::open_ended(self.dir.join(RAW), &[dim.0, dim.1], WriteMode::CreateNew)?);
            }
        }
        if let Some(Some(w)) = self.raw.as_mut() {
            match raw {
                Some(r) if r.dim() == dim => w.write(r.view().into_dyn())?,
                _ => w.write(Array2::from_elem(dim, f32::NAN).view().into_dyn())?,
            }
        }
        if let Some(w) = self.corrected.as_mut() {
            w.write(image.view().into_dyn())?;
        }
        let s = match surfaces {
            Some(s) if s.len() == objects && s.n_alines() == dim.0 => s.to_array(),
            _ => Array3::from_elem((objects, 3, dim.0), f32::NAN),
        };
        if let Some(w) = self.surfaces.as_mut() {
            w.write(s.view().into_dyn())?;
        }
        Ok(())
    }

    /// Closes the files and completes the manifest with the summary and, when the loop was
    /// stopped by an error, that error.
    pub fn finish(mut self, summary: &Summary, stopped_by: Option<String>) -> Result<()> {
        let path = self.dir.join(FRAMES);
        self.frames.flush().map_err(io(&path))?;
        if let Some(w) = self.corrected.take() {
            w.finish()?;
        }
        if let Some(w) = self.surfaces.take() {
            w.finish()?;
        }
        if let Some(Some(w)) = self.raw.take() {
            w.finish()?;
        }
        self.manifest(Some(summary), stopped_by)
    }
}
