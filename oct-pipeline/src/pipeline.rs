//! The live loop: [`Pipeline`].
//!
//! Four stages on three threads joined by bounded queues:
//!
//! ```text
//! source --(drop-oldest queue, PipelineParams::queue)--> stabilise --(1)--> segment --(1)--> control
//! [acquisition thread]                                  [thread]           [thread]         [caller's thread]
//! ```
//!
//! While frame `k` is segmented, frame `k + 1` is stabilised and frame `k + 2` acquired.
//! When the loop falls behind a live source ([`FrameSource::is_live`]), the oldest frame not
//! yet stabilised is dropped (the acquisition never waits); a replay as fast as possible or
//! the lock-step simulator waits instead, and loses nothing. A frame whose result reaches the controller after its deadline
//! is not acted on. A dropped, late, failed or low-quality frame gives the robot a safe
//! command: the controller's answer to a failed perception (hold, then back off), never a
//! command computed from a stale frame. With a deadline, the control thread also wakes once
//! per deadline when no result comes at all (a stage stuck) and sends the safe command.

use std::collections::VecDeque;
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use ndarray::{Array2, ArrayView2};
use oct_acenet::{Scored, SurfaceEncoder};
use oct_control::sim::{FrameLog, MetricsSum, PlantTruth};
use oct_control::{
    Command, ContactController, RobotState, TactileEstimate, TactileFilter, TactileParams, TactileState,
};
use oct_core::FrameView;
use oct_denurd::Stabilizer;
use serde::Serialize;

use crate::error::{Error, Result, param};
pub use crate::record::{CommandRecord, FrameRecord, Outcome, RobotRecord, TactileRecord, TruthRecord};
use crate::recorder::Recorder;
use crate::robot::Robot;
use crate::source::{FrameSource, RawFrame};
use crate::stats::{ControlMetrics, Latency, Summary};

/// Which frame the encoder segments when a stabiliser runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Segment {
    /// The NURD-corrected frame (stabilise, then segment).
    Corrected,
    /// The raw frame; the corrected one still goes to the recording (and the en-face). The
    /// tactile reading (the nearest distance, the contact arc as a fraction of the turn)
    /// does not depend on the frame's rotation, and a wrong correction bends the contact
    /// arc where the raw frame does not.
    Raw,
}

impl Default for Segment {
    /// [`Segment::Raw`]: on the control grid's tuning cells (seed 101) through the pipeline
    /// it met the target in 4 of 6 cells at 13.6 mN mean force, against 3 of 6 at 110.8 mN
    /// segmenting the corrected frame (`scan-experiments --grid --tuning --segment
    /// raw|corrected`): under fast radial tissue motion the stabiliser's A-line
    /// warp bends the contact arc.
    fn default() -> Self {
        Self::Raw
    }
}

impl std::str::FromStr for Segment {
    type Err = Error;

    /// `corrected` or `raw`.
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "corrected" => Ok(Self::Corrected),
            "raw" => Ok(Self::Raw),
            _ => Err(Error::InvalidParameter { name: "segment", value: s.into(), expected: "corrected or raw".into() }),
        }
    }
}

/// How the loop runs. `Default` is what [`Pipeline::builder`] uses.
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineParams {
    /// Raw frames that may wait for the stabiliser (>= 1); when one more arrives the
    /// oldest is dropped. Default 2.
    pub queue: usize,
    /// Most time (s) from a frame's arrival to its command; a later result is not acted
    /// on. `None`: two frame periods when the source is live (paced), no deadline for a
    /// replay as fast as possible or the lock-step simulator.
    pub deadline: Option<f64>,
    /// Segmentations whose quality score is below this are not acted on (the controller's
    /// floor, as `oct_control::sim::SimParams::min_quality`). Default 0.5.
    pub min_quality: f32,
    /// Gates of the tactile filter `(d_m / H, contact ratio)`. Default `(0.3, 0.15)`, the
    /// simulator's.
    pub filter_gates: (f64, f64),
    /// Control period (s) the controller is told; `None`: one frame period of the source
    /// (a source without a rate then needs it).
    pub control_period: Option<f64>,
    /// Stop after this many frames (`None`: at the end of the source).
    pub max_frames: Option<u64>,
    /// Which frame the encoder segments when a stabiliser runs. Default:
    /// [`Segment::default`] (see `docs/pipeline.md` for the measurement behind it).
    pub segment: Segment,
}

impl Default for PipelineParams {
    fn default() -> Self {
        Self {
            queue: 2,
            deadline: None,
            min_quality: 0.5,
            filter_gates: (0.3, 0.15),
            control_period: None,
            max_frames: None,
            segment: Segment::default(),
        }
    }
}

/// Running counters, handed to the per-frame callback (a status line).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Progress {
    /// Frames handled so far (acted or safe).
    pub frames: u64,
    /// Frames per second so far.
    pub fps: f64,
    /// Mean end-to-end latency so far (ms).
    pub latency_ms: f64,
    /// Frames dropped so far.
    pub dropped: u64,
    /// Deadline misses so far.
    pub deadline_misses: u64,
    /// Fraction of frames in which the perception saw the tissue within `0.1 H`.
    pub perceived_visible: f64,
    /// Mean true force so far (mN), when the source knows it.
    pub force_mn: Option<f64>,
}

struct Stamped {
    raw: RawFrame,
    arrival: Instant,
}

/// The bounded drop-oldest queue between acquisition and stabilisation.
struct DropQueue {
    inner: Mutex<QueueState>,
    cond: Condvar,
}

struct QueueState {
    items: VecDeque<Stamped>,
    cap: usize,
    closed: bool,
    /// Indices of the frames dropped, not yet reported to the control thread.
    dropped: Vec<u64>,
    error: Option<Error>,
}

impl DropQueue {
    fn new(cap: usize) -> Self {
        Self {
            inner: Mutex::new(QueueState {
                items: VecDeque::with_capacity(cap + 1),
                cap,
                closed: false,
                dropped: Vec::new(),
                error: None,
            }),
            cond: Condvar::new(),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, QueueState> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Queues a frame; when full, drops the oldest waiting one (`live`) or waits for room (a
    /// replay as fast as possible, the lock-step simulator: nothing is lost). False once
    /// closed.
    fn push(&self, item: Stamped, live: bool) -> bool {
        let mut q = self.lock();
        while !live && !q.closed && q.items.len() >= q.cap {
            q = self.cond.wait(q).unwrap_or_else(|e| e.into_inner());
        }
        if q.closed {
            return false;
        }
        if q.items.len() >= q.cap
            && let Some(old) = q.items.pop_front()
        {
            q.dropped.push(old.raw.index);
        }
        q.items.push_back(item);
        drop(q);
        self.cond.notify_all();
        true
    }

    fn pop(&self) -> Option<Stamped> {
        let mut q = self.lock();
        loop {
            if let Some(item) = q.items.pop_front() {
                drop(q);
                self.cond.notify_all();
                return Some(item);
            }
            if q.closed {
                return None;
            }
            q = self.cond.wait(q).unwrap_or_else(|e| e.into_inner());
        }
    }

    fn close(&self, error: Option<Error>) {
        let mut q = self.lock();
        q.closed = true;
        if q.error.is_none() {
            q.error = error;
        }
        drop(q);
        self.cond.notify_all();
    }

    /// Indices dropped since the last call (bounded: at most the frames dropped between two
    /// results, and the queue drops only when the loop is behind).
    fn take_dropped(&self) -> Vec<u64> {
        std::mem::take(&mut self.lock().dropped)
    }

    fn take_error(&self) -> Option<Error> {
        self.lock().error.take()
    }
}

struct Stabilised {
    index: u64,
    time_s: f64,
    arrival: Instant,
    truth: Option<PlantTruth>,
    frame: std::result::Result<Array2<f32>, String>,
    rotation: Option<(f32, f32)>,
    stabilise_s: Option<f64>,
    /// The raw frame, kept when the encoder segments it or the recorder records it.
    raw: Option<Array2<f32>>,
}

struct Segmented {
    stab: Stabilised,
    scored: Option<std::result::Result<Scored, String>>,
    segment_s: Option<f64>,
}

type FrameCallback<'a> = Box<dyn FnMut(&FrameRecord, &Progress) + Send + 'a>;
type ImageCallback<'a> = Box<dyn FnMut(u64, ArrayView2<'_, f32>, Option<&oct_core::SurfaceSet>) + Send + 'a>;

/// Builds a [`Pipeline`].
pub struct PipelineBuilder<'a> {
    source: Box<dyn FrameSource>,
    stabilizer: Option<Stabilizer>,
    encoder: Box<dyn SurfaceEncoder>,
    tactile: TactileParams,
    controller: Box<dyn ContactController>,
    robot: Box<dyn Robot>,
    params: PipelineParams,
    recorder: Option<Recorder>,
    on_frame: Option<FrameCallback<'a>>,
    on_image: Option<ImageCallback<'a>>,
}

impl<'a> PipelineBuilder<'a> {
    /// NURD correction before segmentation (the default: none, frames go to the encoder as
    /// they come). `oct_denurd::Stabilizer::builder().build()` is the default stabiliser.
    pub fn stabilizer(mut self, s: Stabilizer) -> Self {
        self.stabilizer = Some(s);
        self
    }

    /// The loop's settings.
    pub fn params(mut self, p: PipelineParams) -> Self {
        self.params = p;
        self
    }

    /// Writes the session into a recording while it runs.
    pub fn recorder(mut self, r: Recorder) -> Self {
        self.recorder = Some(r);
        self
    }

    /// Called on the control thread after every command, with the frame's record and the
    /// running counters (a status line, a live plot). Keep it short: it is inside the loop.
    pub fn on_frame(mut self, f: impl FnMut(&FrameRecord, &Progress) + Send + 'a) -> Self {
        self.on_frame = Some(Box::new(f));
        self
    }

    /// Called on the control thread after the command of every frame that reached the
    /// encoder, with its index, the frame the encoder saw and its surfaces (`None` when the
    /// segmentation failed): a live view, or `transport::Telemetry`'s surfaces and previews.
    pub fn on_image(
        mut self,
        f: impl FnMut(u64, ArrayView2<'_, f32>, Option<&oct_core::SurfaceSet>) + Send + 'a,
    ) -> Self {
        self.on_image = Some(Box::new(f));
        self
    }

    /// Checks the settings and the stages against each other.
    pub fn build(self) -> Result<Pipeline<'a>> {
        let p = &self.params;
        param("queue", p.queue, p.queue >= 1, "must be at least 1 frame")?;
        if let Some(d) = p.deadline {
            param("deadline", d, d.is_finite() && d > 0.0, "must be a positive time (s)")?;
        }
        param("min_quality", p.min_quality, (0.0..=1.0).contains(&p.min_quality), "must be in [0, 1]")?;
        let rate = self.source.frame_rate();
        let dt = match (p.control_period, rate) {
            (Some(dt), _) => dt,
            (None, Some(r)) => 1.0 / r,
            (None, None) => {
                return Err(Error::InvalidParameter {
                    name: "control_period",
                    value: "none".into(),
                    expected: format!("a period (s): the source ({}) has no frame rate", self.source.describe()),
                });
            }
        };
        param("control_period", dt, dt.is_finite() && dt > 0.0, "must be a positive time (s)")?;
        let deadline = match p.deadline {
            Some(d) => Some(d),
            None if self.source.is_live() => rate.map(|r| 2.0 / r),
            None => None,
        };
        let objects = self.encoder.objects();
        for name in [&self.tactile.sheath_object, &self.tactile.tissue_object] {
            if !objects.contains(name) {
                return Err(oct_control::Error::EncoderObjects { missing: name.clone(), objects }.into());
            }
        }
        let filter = TactileFilter::new(p.filter_gates.0, p.filter_gates.1, &self.tactile)?;
        Ok(Pipeline {
            source: self.source,
            stabilizer: self.stabilizer,
            encoder: self.encoder,
            tactile: self.tactile,
            filter,
            controller: self.controller,
            robot: self.robot,
            params: self.params,
            dt,
            deadline: deadline.map(Duration::from_secs_f64),
            recorder: self.recorder,
            on_frame: self.on_frame,
            on_image: self.on_image,
        })
    }
}

/// The live loop from raw frames to robot commands (see the module docs for the threads
/// and the drop policy).
pub struct Pipeline<'a> {
    source: Box<dyn FrameSource>,
    stabilizer: Option<Stabilizer>,
    encoder: Box<dyn SurfaceEncoder>,
    tactile: TactileParams,
    filter: TactileFilter,
    controller: Box<dyn ContactController>,
    robot: Box<dyn Robot>,
    params: PipelineParams,
    dt: f64,
    deadline: Option<Duration>,
    recorder: Option<Recorder>,
    on_frame: Option<FrameCallback<'a>>,
    on_image: Option<ImageCallback<'a>>,
}

/// The control thread's running state.
struct Tally {
    start: Instant,
    frames_in: u64,
    acted: u64,
    dropped: u64,
    misses: u64,
    low_quality: u64,
    failures: u64,
    commands: u64,
    safe: u64,
    perceived_visible: u64,
    end_to_end: Latency,
    stabilise: Latency,
    segment: Latency,
    control: Latency,
    truth: Option<MetricsSum>,
    force_max: f64,
    corrected_rows: u64,
}

impl Pipeline<'_> {
    /// A loop from `source` through `encoder` (read as `tactile` says) and `controller` to
    /// `robot`, with [`PipelineParams::default`] and no stabiliser, recorder or callback.
    pub fn builder<'a>(
        source: Box<dyn FrameSource>,
        encoder: Box<dyn SurfaceEncoder>,
        tactile: TactileParams,
        controller: Box<dyn ContactController>,
        robot: Box<dyn Robot>,
    ) -> PipelineBuilder<'a> {
        PipelineBuilder {
            source,
            stabilizer: None,
            encoder,
            tactile,
            controller,
            robot,
            params: PipelineParams::default(),
            recorder: None,
            on_frame: None,
            on_image: None,
        }
    }

    /// The control period (s) the controller is told.
    pub fn control_period(&self) -> f64 {
        self.dt
    }

    /// The per-frame deadline in force, if any.
    pub fn deadline(&self) -> Option<Duration> {
        self.deadline
    }

    /// Runs until the source ends (or `max_frames`), then finishes the recording and
    /// returns the counters. The control loop runs on the calling thread and waits on the
    /// other stages; do not call it from inside a rayon task (the stabiliser and the
    /// simulator's rendering use the rayon pool, which a blocked worker would starve): run
    /// several pipelines from plain threads. A failed source, a robot error or a dead stage stops the loop
    /// with an error after no further command; the recording written so far is finished
    /// and kept.
    pub fn run(self) -> Result<Summary> {
        let Pipeline {
            source,
            mut stabilizer,
            mut encoder,
            tactile,
            mut filter,
            mut controller,
            mut robot,
            params,
            dt,
            deadline,
            mut recorder,
            mut on_frame,
            mut on_image,
        } = self;
        if let Some(r) = recorder.as_mut() {
            r.begin(&crate::recorder::SessionInfo {
                source: source.describe(),
                robot: robot.describe(),
                objects: encoder.objects(),
                frame_size: source.frame_size(),
                control_period_s: dt,
                deadline_s: deadline.map(|d| d.as_secs_f64()),
                stabilised: stabilizer.is_some(),
                segmented: match (stabilizer.is_some(), params.segment) {
                    (true, Segment::Corrected) => "corrected",
                    _ => "raw",
                },
            })?;
        }
        let queue = Arc::new(DropQueue::new(params.queue));
        let acquisition = spawn_acquisition(source, queue.clone(), params.max_frames);
        let visible_gap = tactile.visible_fraction * tactile.field_of_view;
        let mut t = Tally {
            start: Instant::now(),
            frames_in: 0,
            acted: 0,
            dropped: 0,
            misses: 0,
            low_quality: 0,
            failures: 0,
            commands: 0,
            safe: 0,
            perceived_visible: 0,
            end_to_end: Latency::default(),
            stabilise: Latency::default(),
            segment: Latency::default(),
            control: Latency::default(),
            truth: None,
            force_max: 0.0,
            corrected_rows: 0,
        };
        let outcome = std::thread::scope(|scope| -> Result<()> {
            let (tx_s, rx_s) = mpsc::sync_channel::<Stabilised>(1);
            let q = queue.clone();
            let stab = stabilizer.as_mut();
            let segment_raw = params.segment == Segment::Raw && stab.is_some();
            let keep_raw = segment_raw || recorder.as_ref().is_some_and(Recorder::records_raw);
            let stab_thread = scope.spawn(move || stabilise_stage(&q, stab, keep_raw, &tx_s));
            let (tx_e, rx_e) = mpsc::sync_channel::<Segmented>(1);
            let enc = encoder.as_mut();
            let seg_thread = scope.spawn(move || segment_stage(&rx_s, enc, segment_raw, &tx_e));
            let mut ctx = Control {
                filter: &mut filter,
                controller: controller.as_mut(),
                robot: robot.as_mut(),
                tactile: &tactile,
                params: &params,
                dt,
                deadline,
                recorder: recorder.as_mut(),
                on_frame: on_frame.as_mut(),
                on_image: on_image.as_mut(),
                visible_gap,
            };
            let r = control_loop(&mut ctx, &rx_e, &queue, &mut t);
            // Stop the other stages: no more frames in, nothing more taken out.
            queue.close(None);
            drop(rx_e);
            let died = [("stabilisation", stab_thread.join().is_err()), ("segmentation", seg_thread.join().is_err())]
                .into_iter()
                .find(|s| s.1)
                .map(|s| s.0);
            r?;
            match died {
                Some(stage) => Err(Error::StageDied { stage }),
                None => Ok(()),
            }
        });
        let source_error = queue.take_error();
        if outcome.is_ok() && source_error.is_none() {
            // The source ended: its thread is done or about to be.
            let _ = acquisition.join();
        }
        let summary = summarise(&t);
        if let Some(r) = recorder {
            r.finish(&summary, outcome.as_ref().err().or(source_error.as_ref()).map(|e| e.to_string()))?;
        }
        outcome?;
        if let Some(e) = source_error {
            return Err(e);
        }
        Ok(summary)
    }
}

fn spawn_acquisition(
    mut source: Box<dyn FrameSource>,
    queue: Arc<DropQueue>,
    max: Option<u64>,
) -> std::thread::JoinHandle<()> {
    std::thread::Builder::new()
        .name("oct-pipeline acquisition".into())
        .spawn(move || {
            let mut n = 0u64;
            let live = source.is_live();
            loop {
                if max.is_some_and(|m| n >= m) {
                    queue.close(None);
                    return;
                }
                match source.next_frame() {
                    Ok(Some(raw)) => {
                        n += 1;
                        if !queue.push(Stamped { raw, arrival: Instant::now() }, live) {
                            return;
                        }
                    }
                    Ok(None) => {
                        queue.close(None);
                        return;
                    }
                    Err(e) => {
                        queue.close(Some(e));
                        return;
                    }
                }
            }
        })
        .expect("spawning a thread")
}

fn stabilise_stage(
    queue: &DropQueue,
    mut stabilizer: Option<&mut Stabilizer>,
    keep_raw: bool,
    tx: &mpsc::SyncSender<Stabilised>,
) {
    while let Some(Stamped { raw, arrival }) = queue.pop() {
        let t0 = Instant::now();
        let kept = (keep_raw && stabilizer.is_some()).then(|| raw.image.clone());
        let (frame, rotation, secs) = match stabilizer.as_deref_mut() {
            Some(s) => match s.push(raw.image.view()) {
                Ok(c) => {
                    (Ok(c.frame), Some((c.rotation.rotation, c.rotation.confidence)), Some(t0.elapsed().as_secs_f64()))
                }
                Err(e) => (Err(format!("stabiliser: {e}")), None, Some(t0.elapsed().as_secs_f64())),
            },
            None => {
                let checked = FrameView::new(raw.image.view()).map(|_| ()).map_err(|e| e.to_string());
                (checked.map(|()| raw.image), None, None)
            }
        };
        let item = Stabilised {
            index: raw.index,
            time_s: raw.time_s,
            arrival,
            truth: raw.truth,
            frame,
            rotation,
            stabilise_s: secs,
            raw: kept,
        };
        if tx.send(item).is_err() {
            return;
        }
    }
}

fn segment_stage(
    rx: &mpsc::Receiver<Stabilised>,
    encoder: &mut dyn SurfaceEncoder,
    segment_raw: bool,
    tx: &mpsc::SyncSender<Segmented>,
) {
    while let Ok(stab) = rx.recv() {
        let input = if segment_raw { stab.raw.as_ref() } else { stab.frame.as_ref().ok() };
        let (scored, secs) = match input {
            Some(f) => {
                let t0 = Instant::now();
                let r =
                    FrameView::new(f.view()).map_err(oct_acenet::Error::from).and_then(|v| encoder.encode_scored(v));
                (Some(r.map_err(|e| format!("encoder: {e}"))), Some(t0.elapsed().as_secs_f64()))
            }
            None => (None, None),
        };
        if tx.send(Segmented { stab, scored, segment_s: secs }).is_err() {
            return;
        }
    }
}

struct Control<'c, 'a> {
    filter: &'c mut TactileFilter,
    controller: &'c mut dyn ContactController,
    robot: &'c mut dyn Robot,
    tactile: &'c TactileParams,
    params: &'c PipelineParams,
    dt: f64,
    deadline: Option<Duration>,
    recorder: Option<&'c mut Recorder>,
    on_frame: Option<&'c mut FrameCallback<'a>>,
    on_image: Option<&'c mut ImageCallback<'a>>,
    visible_gap: f64,
}

impl Control<'_, '_> {
    /// Asks the robot for its state, the controller for a command, and sends it.
    fn command(&mut self, estimate: &TactileEstimate, frame: Option<u64>) -> Result<(RobotState, Command)> {
        let robot_err = |e: Error| {
            let message = match e {
                Error::Robot { message, .. } => message,
                other => other.to_string(),
            };
            Error::Robot { frame: frame.unwrap_or(u64::MAX), message }
        };
        let state = self.robot.state().map_err(robot_err)?;
        let command = self.controller.command(estimate, &state, self.dt)?;
        self.robot.apply(&command, self.dt).map_err(robot_err)?;
        Ok((state, command))
    }
}

fn control_loop(
    c: &mut Control<'_, '_>,
    rx: &mpsc::Receiver<Segmented>,
    queue: &DropQueue,
    t: &mut Tally,
) -> Result<()> {
    loop {
        let item = match c.deadline {
            Some(d) => match rx.recv_timeout(d) {
                Ok(item) => Some(item),
                Err(mpsc::RecvTimeoutError::Timeout) => None,
                Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(()),
            },
            None => match rx.recv() {
                Ok(item) => Some(item),
                Err(_) => return Ok(()),
            },
        };
        // Frames dropped before stabilisation: a safe command each, in order.
        for index in queue.take_dropped() {
            t.dropped += 1;
            t.frames_in += 1;
            safe_record(c, t, Some(index), Outcome::Dropped, None)?;
        }
        let Some(item) = item else {
            t.misses += 1;
            safe_record(c, t, None, Outcome::Watchdog, Some("no result within the deadline".into()))?;
            continue;
        };
        t.frames_in += 1;
        handle(c, t, item)?;
    }
}

fn safe_record(
    c: &mut Control<'_, '_>,
    t: &mut Tally,
    index: Option<u64>,
    outcome: Outcome,
    error: Option<String>,
) -> Result<()> {
    let t0 = Instant::now();
    let (state, command) = c.command(&TactileEstimate::failed(), index)?;
    t.commands += 1;
    t.safe += 1;
    let rec = FrameRecord {
        index,
        time_s: None,
        outcome,
        error,
        corrected_row: None,
        rotation: None,
        quality: None,
        tactile: None,
        robot: state.into(),
        command: command.into(),
        stabilise_ms: None,
        segment_ms: None,
        control_ms: t0.elapsed().as_secs_f64() * 1e3,
        end_to_end_ms: None,
        truth: None,
    };
    emit(c, t, &rec, None, None)
}

fn handle(c: &mut Control<'_, '_>, t: &mut Tally, item: Segmented) -> Result<()> {
    let t0 = Instant::now();
    let Segmented { stab, scored, segment_s } = item;
    if let Some(s) = stab.stabilise_s {
        t.stabilise.add(s);
    }
    if let Some(s) = segment_s {
        t.segment.add(s);
    }
    let late = c.deadline.is_some_and(|d| stab.arrival.elapsed() > d);
    let mut quality = None;
    let mut error: Option<String>;
    let mut measured: Option<TactileState> = None;
    let mut surfaces = None;
    let outcome = match scored {
        None => {
            error = stab.frame.as_ref().err().cloned();
            Outcome::Failed
        }
        Some(Err(e)) => {
            error = Some(e);
            Outcome::Failed
        }
        Some(Ok(s)) => {
            // Segmenting the raw frame, a stabiliser error only costs the recording its row.
            error = stab.frame.as_ref().err().cloned();
            quality = s.quality.map(|q| q.score);
            let reading = TactileState::from_surfaces(&s.surfaces, c.tactile);
            surfaces = Some(s.surfaces);
            if late {
                Outcome::Late
            } else if quality.is_some_and(|q| q < c.params.min_quality) {
                Outcome::LowQuality
            } else {
                match reading {
                    Ok(m) => {
                        measured = Some(m);
                        Outcome::Acted
                    }
                    Err(e) => {
                        error = Some(format!("tactile reading: {e}"));
                        Outcome::Failed
                    }
                }
            }
        }
    };
    match outcome {
        Outcome::Late => t.misses += 1,
        Outcome::LowQuality => t.low_quality += 1,
        Outcome::Failed => t.failures += 1,
        _ => {}
    }
    let estimate = match &measured {
        Some(m) => {
            let mut e = c.filter.update(m);
            e.confidence = quality.map_or(1.0, |q| f64::from(q).clamp(0.0, 1.0));
            e
        }
        None => TactileEstimate::failed(),
    };
    let (state, command) = c.command(&estimate, Some(stab.index))?;
    let end_to_end = stab.arrival.elapsed().as_secs_f64();
    t.end_to_end.add(end_to_end);
    t.commands += 1;
    if outcome.is_safe() {
        t.safe += 1;
    } else {
        t.acted += 1;
    }
    if measured.as_ref().is_some_and(|m| m.min_distance < c.visible_gap) {
        t.perceived_visible += 1;
    }
    let control_s = t0.elapsed().as_secs_f64();
    t.control.add(control_s);
    if let Some(truth) = stab.truth {
        let sum = t.truth.get_or_insert_with(|| MetricsSum::new(c.visible_gap));
        let perception_s = stab.stabilise_s.unwrap_or(0.0) + segment_s.unwrap_or(0.0);
        sum.add(&FrameLog::from_truth(&truth, measured.as_ref(), command.mode, control_s, perception_s, quality));
        t.force_max = t.force_max.max(truth.force);
    }
    let corrected_row = stab.frame.as_ref().ok().map(|_| {
        t.corrected_rows += 1;
        t.corrected_rows - 1
    });
    let rec = FrameRecord {
        index: Some(stab.index),
        time_s: Some(stab.time_s),
        outcome,
        error,
        corrected_row: if c.recorder.is_some() { corrected_row } else { None },
        rotation: stab.rotation,
        quality,
        tactile: measured.as_ref().map(|m| TactileRecord {
            min_distance: m.min_distance.is_finite().then_some(m.min_distance),
            contact_ratio: m.contact_ratio,
            filtered_distance_ratio: estimate.distance_ratio,
            filtered_contact_ratio: estimate.contact_ratio,
            tissue_found: m.tissue_found(),
        }),
        robot: state.into(),
        command: command.into(),
        stabilise_ms: stab.stabilise_s.map(|s| s * 1e3),
        segment_ms: segment_s.map(|s| s * 1e3),
        control_ms: control_s * 1e3,
        end_to_end_ms: Some(end_to_end * 1e3),
        truth: stab.truth.map(TruthRecord::from),
    };
    let corrected = stab.frame.ok();
    // Without a stabiliser the corrected frame is the raw one.
    let raw = stab.raw.as_ref().or(corrected.as_ref());
    emit(c, t, &rec, corrected.as_ref().map(|f| (f, surfaces.as_ref())), raw)
}

fn emit(
    c: &mut Control<'_, '_>,
    t: &Tally,
    rec: &FrameRecord,
    frame: Option<(&Array2<f32>, Option<&oct_core::SurfaceSet>)>,
    raw: Option<&Array2<f32>>,
) -> Result<()> {
    if let Some(r) = c.recorder.as_deref_mut() {
        r.frame(rec, frame, raw)?;
    }
    if let (Some(f), Some(index), Some((corrected, surfaces))) = (c.on_image.as_deref_mut(), rec.index, frame) {
        // The frame the encoder saw, so the surfaces lie on it.
        let seen = match (c.params.segment, raw) {
            (Segment::Raw, Some(r)) => r,
            _ => corrected,
        };
        f(index, seen.view(), surfaces);
    }
    if let Some(f) = c.on_frame.as_deref_mut() {
        let elapsed = t.start.elapsed().as_secs_f64();
        let n = t.frames_in.max(1) as f64;
        let progress = Progress {
            frames: t.frames_in,
            fps: if elapsed > 0.0 { t.frames_in as f64 / elapsed } else { 0.0 },
            latency_ms: t.end_to_end.mean() * 1e3,
            dropped: t.dropped,
            deadline_misses: t.misses,
            perceived_visible: t.perceived_visible as f64 / n,
            force_mn: t.truth.as_ref().map(|s| s.metrics().force_mean_mn),
        };
        f(rec, &progress);
    }
    Ok(())
}

fn summarise(t: &Tally) -> Summary {
    let wall = t.start.elapsed().as_secs_f64();
    Summary {
        frames_in: t.frames_in,
        frames_acted: t.acted,
        dropped: t.dropped,
        deadline_misses: t.misses,
        low_quality: t.low_quality,
        stage_failures: t.failures,
        commands: t.commands,
        safe_commands: t.safe,
        wall_s: wall,
        fps: if wall > 0.0 { t.frames_in as f64 / wall } else { 0.0 },
        end_to_end: t.end_to_end.summary(),
        stabilise: t.stabilise.summary(),
        segment: t.segment.summary(),
        control: t.control.summary(),
        control_metrics: t.truth.as_ref().map(|s| {
            let m = s.metrics();
            ControlMetrics {
                visible_rate: m.visible_rate,
                good_quality_rate: m.good_quality_rate,
                force_mean_mn: m.force_mean_mn,
                force_std_mn: m.force_std_mn,
                force_max_mn: t.force_max * 1e3,
                low_force_rate: m.low_force_rate,
                perceived_visible_rate: m.perceived_visible_rate,
            }
        }),
        sim_metrics: t.truth.as_ref().map(MetricsSum::metrics),
    }
}
