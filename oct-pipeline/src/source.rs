//! Where frames come from: [`FrameSource`], with a file replay ([`Replay`]), a push handle
//! for an acquisition callback ([`PushSource`]) and, in [`crate::sim`], the simulated
//! catheter in closed loop.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use ndarray::Array2;
use oct_control::TactileParams;
use oct_control::sim::PlantTruth;
use oct_core::PolarFrame;
use oct_core::io::{FrameReader, StreamParams, open_frames};

use crate::error::{Error, Result, param};

/// One raw B-scan as the catheter delivered it.
#[derive(Debug, Clone)]
pub struct RawFrame {
    /// Index in the stream (0, 1, 2, ... as delivered; a source never repeats one).
    pub index: u64,
    /// Acquisition time (s) on the source's clock (the stream's time for a replay, the
    /// simulated time for the simulator).
    pub time_s: f64,
    /// The polar frame `(n_alines, depth)` as delivered. The pipeline checks it (finite,
    /// within range, the stream's size) where it enters the stabiliser; a frame that fails
    /// gets a safe command, not a stop.
    pub image: Array2<f32>,
    /// The truth, when the source knows it (the simulator): scored in the summary.
    pub truth: Option<PlantTruth>,
}

/// A stream of raw frames.
///
/// `next_frame` blocks until the next frame is there (a live source) or returns it at
/// once (a replay as fast as possible); `Ok(None)` ends the stream. The pipeline calls it
/// from its own acquisition thread, so a source is `Send`.
pub trait FrameSource: Send {
    /// The next frame, or `None` at the end of the stream.
    fn next_frame(&mut self) -> Result<Option<RawFrame>>;
    /// Frames per second the source delivers at, when it has a rate (a paced replay, an
    /// acquisition): the control period and the default deadline follow from it.
    fn frame_rate(&self) -> Option<f64>;
    /// Whether frames arrive in wall-clock time at [`FrameSource::frame_rate`] (an
    /// acquisition, a paced replay): the pipeline's default deadline then applies. A replay
    /// as fast as possible or the lock-step simulator is not live.
    fn is_live(&self) -> bool {
        self.frame_rate().is_some()
    }
    /// `(n_alines, depth)` of its frames, when known before the first.
    fn frame_size(&self) -> Option<(usize, usize)>;
    /// What it is, for the manifest and the status line.
    fn describe(&self) -> String;
}

/// A stream file replayed frame by frame, paced at a frame rate or as fast as the pipeline
/// takes it.
///
/// `.npy`, `.tif` / `.tiff` or `.dcm` files are read one frame at a time through
/// [`oct_core::io::open_frames`] (memory is one frame however long the file; a compressed
/// DICOM file is decoded whole within [`oct_core::io::ReadLimits`]); a recording folder
/// written by [`crate::Recorder`] replays its `corrected.npy`.
pub struct Replay {
    path: PathBuf,
    data: Box<dyn FrameReader>,
    size: (usize, usize),
    total: usize,
    rate: Option<f64>,
    start: Option<Instant>,
    index: u64,
}

impl Replay {
    /// Opens `path` for a replay as fast as possible.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let file = if path.is_dir() { path.join(crate::recorder::CORRECTED) } else { path.to_path_buf() };
        let ext = file.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default();
        if !matches!(ext.as_str(), "npy" | "tif" | "tiff" | "dcm") {
            return Err(Error::InvalidParameter {
                name: "replay path",
                value: path.display().to_string(),
                expected: "an .npy, .tif / .tiff or .dcm stream, or a recording folder (with corrected.npy)".into(),
            });
        }
        let data = open_frames(&file, &StreamParams::default())?;
        let (size, total) = (data.info().frame_size, data.info().frames);
        if total == 0 {
            return Err(Error::InvalidParameter {
                name: "replay path",
                value: path.display().to_string(),
                expected: "a stream with at least one frame".into(),
            });
        }
        Ok(Self { path: file, data, size, total, rate: None, start: None, index: 0 })
    }

    /// Paces the replay at `hz` frames per second (its acquisition rate): frame `k` is
    /// delivered `k / hz` s after the first.
    pub fn at_rate(mut self, hz: f64) -> Result<Self> {
        param("replay rate", hz, hz.is_finite() && hz > 0.0 && hz <= 10_000.0, "must be in (0, 10000] frames/s")?;
        self.rate = Some(hz);
        Ok(self)
    }

    /// Frames in the file.
    pub fn frames(&self) -> usize {
        self.total
    }

    /// The tactile reading assumed for a file whose probe geometry is not known: the
    /// simulated catheter's (sheath radius plus field of view, 5.75 mm) over the frame's
    /// depth. A lab reading its own probe sets `TactileParams` from its geometry instead.
    pub fn assumed_tactile(&self) -> TactileParams {
        TactileParams::stras(SIMULATED_RANGE_M / self.size.1.max(1) as f64)
    }
}

/// Depth range of the simulated catheter's B-scans (m): sheath radius plus field of view.
const SIMULATED_RANGE_M: f64 = 5.75e-3;

/// `tactile` reading the tissue from what `objects` calls it: its own `tissue_object` if the
/// encoder segments it, else the first of `oct_acenet::metrics::SheathTissue::TISSUE_NAMES`
/// the encoder has (the shipped OCT ACE-Net calls the surface layer `mucosa`).
pub fn tactile_for(mut tactile: TactileParams, objects: &[String]) -> TactileParams {
    if !objects.contains(&tactile.tissue_object)
        && let Some(name) =
            oct_acenet::metrics::SheathTissue::TISSUE_NAMES.iter().find(|n| objects.iter().any(|o| o == *n))
    {
        tactile.tissue_object = (*name).to_string();
    }
    tactile
}

impl FrameSource for Replay {
    fn next_frame(&mut self) -> Result<Option<RawFrame>> {
        let image = self.data.next_frame()?.map(PolarFrame::into_inner);
        let Some(image) = image else { return Ok(None) };
        let k = self.index;
        self.index += 1;
        let time_s = match self.rate {
            Some(hz) => {
                let start = *self.start.get_or_insert_with(Instant::now);
                let due = start + Duration::from_secs_f64(k as f64 / hz);
                let now = Instant::now();
                if due > now {
                    std::thread::sleep(due - now);
                }
                k as f64 / hz
            }
            None => k as f64,
        };
        Ok(Some(RawFrame { index: k, time_s, image, truth: None }))
    }

    fn frame_rate(&self) -> Option<f64> {
        self.rate
    }

    fn frame_size(&self) -> Option<(usize, usize)> {
        Some(self.size)
    }

    fn describe(&self) -> String {
        let pace = self.rate.map_or("as fast as possible".to_string(), |r| format!("at {r} frames/s"));
        format!(
            "replay of {} ({} frames of {} x {}, {pace})",
            self.path.display(),
            self.total,
            self.size.0,
            self.size.1
        )
    }
}

/// The handle an acquisition callback pushes frames through (see [`PushSource::new`]).
/// Cloneable and `Send`; dropping every handle ends the stream.
#[derive(Debug, Clone)]
pub struct PushHandle {
    tx: mpsc::SyncSender<(f64, Array2<f32>)>,
    refused: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

/// Why a push was not taken.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PushError {
    /// The pipeline has not taken the previous frames yet (its input queue is full): the
    /// frame was not queued. The acquisition goes on; [`PushHandle::refused`] counts these
    /// (the pipeline never saw them, so its own drop counter does not).
    #[error("the pipeline's input queue is full: frame not queued")]
    Full,
    /// The pipeline has stopped.
    #[error("the pipeline has stopped")]
    Stopped,
}

impl PushHandle {
    /// Hands over a frame taken at `time_s` (s, the acquisition clock) without blocking.
    /// The frame is checked by the pipeline, not here (a bad frame gets a safe command).
    pub fn push(&self, time_s: f64, frame: Array2<f32>) -> std::result::Result<(), PushError> {
        self.tx.try_send((time_s, frame)).map_err(|e| match e {
            mpsc::TrySendError::Full(_) => {
                self.refused.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                PushError::Full
            }
            mpsc::TrySendError::Disconnected(_) => PushError::Stopped,
        })
    }

    /// Frames refused so far because the queue was full (by every clone of this handle).
    pub fn refused(&self) -> u64 {
        self.refused.load(std::sync::atomic::Ordering::Relaxed)
    }
}

/// Frames pushed by the caller's acquisition (a vendor SDK's callback), through a
/// [`PushHandle`]. A frame pushed while `capacity` frames wait is refused at once
/// ([`PushError::Full`]), so the acquisition thread never blocks.
pub struct PushSource {
    rx: mpsc::Receiver<(f64, Array2<f32>)>,
    rate: Option<f64>,
    size: Option<(usize, usize)>,
    index: u64,
}

impl PushSource {
    /// A source and its handle; `capacity` frames may wait (at least 1), `rate` is the
    /// acquisition's frame rate if known.
    pub fn new(capacity: usize, rate: Option<f64>) -> Result<(Self, PushHandle)> {
        param("push capacity", capacity, capacity >= 1, "must be at least 1 frame")?;
        if let Some(r) = rate {
            param("push rate", r, r.is_finite() && r > 0.0, "must be a positive frame rate")?;
        }
        let (tx, rx) = mpsc::sync_channel(capacity);
        Ok((Self { rx, rate, size: None, index: 0 }, PushHandle { tx, refused: std::sync::Arc::default() }))
    }

    /// Declares the frame size (for the manifest before the first frame).
    pub fn with_frame_size(mut self, n_alines: usize, depth: usize) -> Self {
        self.size = Some((n_alines, depth));
        self
    }
}

impl FrameSource for PushSource {
    fn next_frame(&mut self) -> Result<Option<RawFrame>> {
        let Ok((time_s, image)) = self.rx.recv() else { return Ok(None) };
        let k = self.index;
        self.index += 1;
        Ok(Some(RawFrame { index: k, time_s, image, truth: None }))
    }

    fn frame_rate(&self) -> Option<f64> {
        self.rate
    }

    fn frame_size(&self) -> Option<(usize, usize)> {
        self.size
    }

    fn describe(&self) -> String {
        "frames pushed by the acquisition".into()
    }
}
