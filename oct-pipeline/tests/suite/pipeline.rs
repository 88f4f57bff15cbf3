//! The live loop end to end: closed loop through the simulated catheter, the safe
//! commands on late, failed, stuck and low-quality frames, the drop policy, a robot that
//! stops answering, the recording and its replay, and flat memory over a long replay.

use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, Instant};

use ndarray::Array2;
use oct_acenet::{Scored, SurfaceEncoder};
use oct_control::sim::{Motion, PhantomParams, Plant, SimParams};
use oct_control::spec::ControllerSpec;
use oct_control::{Command, ContactController, ControlMode, RobotState};
use oct_core::io::{WriteMode, npy};
use oct_core::{FrameView, Surface, SurfaceSet};
use oct_pipeline::{
    Error, FrameRecord, Outcome, Pipeline, PipelineParams, PushSource, Recorder, Replay, Robot, Summary, sim,
};

/// Tests run one at a time against the memory test (it reads the process's resident
/// size), in parallel with each other.
static MEMORY: RwLock<()> = RwLock::new(());

/// The thesis' Table 4.2 condition (3.6 mm/s over 12 mm, 26.25 kPa) at 32 Hz.
fn table_4_2(frames: usize, seed: u64) -> SimParams {
    let motion = Motion::Trapezoid { range: 12e-3, speed: 3.6e-3, dwell: 0.0 };
    let mut p = SimParams::thesis(PhantomParams::with_modulus(26.25e3, motion), frames, seed);
    p.frame_rate = 32.0;
    p.latency = 1.0 / 32.0;
    p
}

fn controller(p: &SimParams) -> Box<dyn ContactController> {
    let spec: ControllerSpec = "tracking".parse().unwrap();
    spec.build(p.drive, 1.0 / p.frame_rate, &[]).unwrap()
}

fn is_safe(c: &Command) -> bool {
    matches!(c.mode, ControlMode::Hold | ControlMode::BackOff)
}

/// A robot that logs every command and fails from its `fail_after`-th on.
struct Logged<R> {
    inner: R,
    log: Arc<Mutex<Vec<Command>>>,
    fail_after: Option<usize>,
}

impl<R: Robot> Robot for Logged<R> {
    fn state(&mut self) -> oct_pipeline::Result<RobotState> {
        self.inner.state()
    }
    fn apply(&mut self, command: &Command, dt: f64) -> oct_pipeline::Result<()> {
        let mut log = self.log.lock().unwrap();
        if self.fail_after.is_some_and(|n| log.len() >= n) {
            return Err(Error::InvalidParameter {
                name: "link",
                value: "down".into(),
                expected: "no answer from the robot controller within 5 ms".into(),
            });
        }
        log.push(*command);
        drop(log);
        self.inner.apply(command, dt)
    }
    fn describe(&self) -> String {
        format!("logged {}", self.inner.describe())
    }
}

/// A robot with no physics: the bending moves to the command at once.
struct Ideal(f64);

impl Robot for Ideal {
    fn state(&mut self) -> oct_pipeline::Result<RobotState> {
        Ok(RobotState { bending: self.0, axial_position: 0.0, axial_sensitivity: 0.01, compliance: 1.0 / 60.0 })
    }
    fn apply(&mut self, command: &Command, _dt: f64) -> oct_pipeline::Result<()> {
        self.0 = command.bending;
        Ok(())
    }
    fn describe(&self) -> String {
        "ideal".into()
    }
}

/// Wraps an encoder: sleeps, fails or lowers the quality on chosen frames.
struct Faulty<E> {
    inner: E,
    frame: usize,
    sleep: Box<dyn Fn(usize) -> Duration + Send>,
    fail: Box<dyn Fn(usize) -> bool + Send>,
    quality: Option<f32>,
}

impl<E: SurfaceEncoder> Faulty<E> {
    fn new(inner: E) -> Self {
        Self { inner, frame: 0, sleep: Box::new(|_| Duration::ZERO), fail: Box::new(|_| false), quality: None }
    }
}

impl<E: SurfaceEncoder> SurfaceEncoder for Faulty<E> {
    fn objects(&self) -> Vec<String> {
        self.inner.objects()
    }
    fn encode(&mut self, frame: FrameView<'_>) -> oct_acenet::Result<SurfaceSet> {
        Ok(self.encode_scored(frame)?.surfaces)
    }
    fn encode_scored(&mut self, frame: FrameView<'_>) -> oct_acenet::Result<Scored> {
        let k = self.frame;
        self.frame += 1;
        std::thread::sleep((self.sleep)(k));
        if (self.fail)(k) {
            return Err(oct_acenet::Error::InvalidParameter {
                name: "frame",
                value: k.to_string(),
                expected: "a frame the test encoder does not refuse".into(),
            });
        }
        let mut s = self.inner.encode_scored(frame)?;
        if let (Some(q), Some(fq)) = (self.quality, s.quality.as_mut()) {
            fq.score = q;
        }
        Ok(s)
    }
}

/// Runs `frames` frames of the Table 4.2 condition through `encoder` (wrapping the
/// classical one), with `params`; returns the summary, every record and every command.
fn run_sim(
    frames: usize,
    params: PipelineParams,
    wrap: impl FnOnce(oct_acenet::PathSearchEncoder) -> Box<dyn SurfaceEncoder>,
    fail_after: Option<usize>,
) -> (oct_pipeline::Result<Summary>, Vec<FrameRecord>, Vec<Command>) {
    let p = table_4_2(frames, 3);
    let (camera, robot) = sim::rig(sim::SimRigParams::new(p.clone())).unwrap();
    let encoder = wrap(camera.classical_encoder().unwrap());
    let tactile = camera.tactile_params();
    let log = Arc::new(Mutex::new(Vec::new()));
    let robot = Logged { inner: robot, log: log.clone(), fail_after };
    let mut records = Vec::new();
    let summary = Pipeline::builder(Box::new(camera), encoder, tactile, controller(&p), Box::new(robot))
        .stabilizer(oct_denurd::Stabilizer::builder().build().unwrap())
        .params(params)
        .on_frame(|r, _| records.push(r.clone()))
        .build()
        .unwrap()
        .run();
    let commands = log.lock().unwrap().clone();
    (summary, records, commands)
}

#[test]
fn closed_loop_through_stabiliser_and_encoder_keeps_the_tissue_in_view() {
    let _g = MEMORY.read().unwrap_or_else(|e| e.into_inner());
    // A seed the controller was not tuned on (its tuning cells use seed 101).
    let p = table_4_2(480, 7);
    let (camera, robot) = sim::rig(sim::SimRigParams::new(p.clone())).unwrap();
    let encoder = camera.classical_encoder().unwrap();
    let tactile = camera.tactile_params();
    let summary = Pipeline::builder(Box::new(camera), Box::new(encoder), tactile, controller(&p), Box::new(robot))
        .stabilizer(oct_denurd::Stabilizer::builder().build().unwrap())
        .build()
        .unwrap()
        .run()
        .unwrap();
    let m = summary.control_metrics.expect("the simulator knows the truth");
    assert_eq!((summary.frames_in, summary.commands), (480, 480));
    assert_eq!(summary.dropped, 0, "the lock-step simulator never falls behind");
    // The target is >= 0.95 visible at <= 50 mN (measured: docs/pipeline.md).
    assert!(m.visible_rate >= 0.95, "visible {}", m.visible_rate);
    assert!(m.force_mean_mn <= 50.0, "force {} mN", m.force_mean_mn);
}

/// Fast radial motion (10 mm/s over 18 mm, 40 kPa; one of the held-out conditions of the
/// control issue): segmenting the raw frame (the default) keeps the force low where
/// segmenting the corrected frame pressed at over 100 mN (the stabiliser's A-line warp
/// bent the contact arc; docs/pipeline.md).
#[test]
fn segmenting_the_raw_frame_keeps_the_force_low_under_fast_radial_motion() {
    let _g = MEMORY.read().unwrap_or_else(|e| e.into_inner());
    let motion = Motion::Trapezoid { range: 18e-3, speed: 10e-3, dwell: 0.0 };
    let mut p = SimParams::thesis(PhantomParams::with_modulus(40e3, motion), 800, 1);
    p.frame_rate = 32.0;
    let run = |segment| {
        let params = oct_pipeline::PipelineParams { segment, ..Default::default() };
        let s = sim::run_session(sim::SimRigParams::new(p.clone()), controller(&p), None, true, params).unwrap();
        s.control_metrics.unwrap()
    };
    assert_eq!(oct_pipeline::PipelineParams::default().segment, oct_pipeline::Segment::Raw);
    let raw = run(oct_pipeline::Segment::Raw);
    eprintln!("raw: visible {:.3} at {:.1} mN", raw.visible_rate, raw.force_mean_mn);
    assert!(raw.visible_rate >= 0.93 && raw.force_mean_mn <= 20.0, "{raw:?}");
}

#[test]
fn the_simulated_loop_is_deterministic() {
    let _g = MEMORY.read().unwrap_or_else(|e| e.into_inner());
    let run = || run_sim(200, PipelineParams::default(), |e| Box::new(e), None);
    let (a, _, ca) = run();
    let (b, _, cb) = run();
    assert_eq!(ca, cb, "same commands in the same order");
    assert_eq!(a.unwrap().control_metrics, b.unwrap().control_metrics);
}

#[test]
fn a_late_result_is_not_acted_on() {
    let _g = MEMORY.read().unwrap_or_else(|e| e.into_inner());
    let params = PipelineParams { deadline: Some(0.005), ..Default::default() };
    let (summary, records, commands) = run_sim(
        12,
        params,
        |e| {
            let mut f = Faulty::new(e);
            f.sleep = Box::new(|_| Duration::from_millis(30));
            Box::new(f)
        },
        None,
    );
    let summary = summary.unwrap();
    let late: Vec<_> = records.iter().filter(|r| r.outcome == Outcome::Late).collect();
    assert_eq!(late.len(), 12, "every frame is late: {records:?}");
    assert!(summary.deadline_misses >= 12);
    assert!(summary.frames_acted == 0);
    assert!(commands.iter().all(is_safe), "{commands:?}");
}

#[test]
fn a_stuck_stage_gets_a_safe_command_every_deadline() {
    let _g = MEMORY.read().unwrap_or_else(|e| e.into_inner());
    // A live acquisition (frames pushed at 100 Hz) and a robot that answers at once.
    let (frames, tactile) = plant_frames(20);
    let (source, handle) = PushSource::new(64, Some(100.0)).unwrap();
    let plant = Plant::new(table_4_2(1, 5)).unwrap();
    let mut enc = Faulty::new(plant.classical_encoder().unwrap());
    enc.sleep = Box::new(|k| if k == 5 { Duration::from_millis(400) } else { Duration::ZERO });
    let pusher = std::thread::spawn(move || {
        for (k, f) in frames.into_iter().enumerate() {
            let _ = handle.push(k as f64 / 100.0, f);
            std::thread::sleep(Duration::from_millis(10));
        }
    });
    let log = Arc::new(Mutex::new(Vec::new()));
    let robot = Logged { inner: Ideal(39f64.to_radians()), log: log.clone(), fail_after: None };
    let mut records = Vec::new();
    Pipeline::builder(Box::new(source), Box::new(enc), tactile, controller(&table_4_2(1, 5)), Box::new(robot))
        .params(PipelineParams { deadline: Some(0.02), ..Default::default() })
        .on_frame(|r, _| records.push(r.clone()))
        .build()
        .unwrap()
        .run()
        .unwrap();
    pusher.join().unwrap();
    let commands = log.lock().unwrap().clone();
    let watchdog = records.iter().filter(|r| r.outcome == Outcome::Watchdog).count();
    // 400 ms stuck at a 20 ms deadline: one safe command per deadline (scheduling allows
    // half of them to be lost).
    assert!(watchdog >= 10, "{watchdog} watchdog commands");
    for (r, c) in records.iter().zip(&commands) {
        if r.outcome == Outcome::Watchdog {
            assert!(is_safe(c), "{c:?}");
        }
    }
}

#[test]
fn failed_and_low_quality_frames_get_safe_commands_and_the_loop_goes_on() {
    let _g = MEMORY.read().unwrap_or_else(|e| e.into_inner());
    let (summary, records, commands) = run_sim(
        60,
        PipelineParams::default(),
        |e| {
            let mut f = Faulty::new(e);
            f.fail = Box::new(|k| (20..26).contains(&k));
            Box::new(f)
        },
        None,
    );
    let summary = summary.unwrap();
    assert_eq!(summary.stage_failures, 6);
    for (r, c) in records.iter().zip(&commands) {
        if r.outcome == Outcome::Failed {
            assert!(is_safe(c), "frame {:?}: {c:?}", r.index);
            assert!(r.error.as_deref().is_some_and(|e| e.contains("encoder")), "{:?}", r.error);
        }
    }
    assert!(records[40..].iter().all(|r| r.outcome == Outcome::Acted), "the loop recovers");

    let (summary, records, commands) = run_sim(
        10,
        PipelineParams::default(),
        |e| {
            let mut f = Faulty::new(e);
            f.quality = Some(0.2);
            Box::new(f)
        },
        None,
    );
    assert_eq!(summary.unwrap().low_quality, 10);
    assert!(records.iter().all(|r| r.outcome == Outcome::LowQuality && r.quality == Some(0.2)));
    assert!(commands.iter().all(is_safe));
}

#[test]
fn a_robot_that_stops_answering_stops_the_commands_with_a_clear_error() {
    let _g = MEMORY.read().unwrap_or_else(|e| e.into_inner());
    let (summary, records, commands) = run_sim(60, PipelineParams::default(), |e| Box::new(e), Some(15));
    let e = summary.unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, Error::Robot { frame: 15, .. }), "{e:?}");
    assert!(text.contains("frame 15") && text.contains("stopped commanding") && text.contains("no answer"), "{text}");
    assert_eq!(commands.len(), 15, "no command after the failure");
    assert_eq!(records.len(), 15);
}

/// `n` B-scans of the simulated catheter with the tissue `h` m from the axis.
fn plant_frames(n: usize) -> (Vec<Array2<f32>>, oct_control::TactileParams) {
    let p = table_4_2(n, 5);
    let plant = Plant::new(p).unwrap();
    let frames = (0..n).map(|k| plant.render(1.9e-3 + 1e-5 * k as f64, k).unwrap()).collect();
    (frames, plant.tactile_params().clone())
}

#[test]
fn falling_behind_drops_the_oldest_frames_and_never_acts_on_a_stale_one() {
    let _g = MEMORY.read().unwrap_or_else(|e| e.into_inner());
    let (frames, tactile) = plant_frames(40);
    let (source, handle) = PushSource::new(64, Some(200.0)).unwrap();
    let plant = Plant::new(table_4_2(1, 5)).unwrap();
    let mut enc = Faulty::new(plant.classical_encoder().unwrap());
    enc.sleep = Box::new(|_| Duration::from_millis(15));
    let pusher = std::thread::spawn(move || {
        for (k, f) in frames.into_iter().enumerate() {
            handle.push(k as f64 / 200.0, f).unwrap();
            std::thread::sleep(Duration::from_millis(5));
        }
    });
    let mut records = Vec::new();
    let summary = Pipeline::builder(
        Box::new(source),
        Box::new(enc),
        tactile,
        controller(&table_4_2(1, 5)),
        Box::new(Ideal(39f64.to_radians())),
    )
    // No deadline: this test is about the drop policy alone.
    .params(PipelineParams { deadline: Some(10.0), ..Default::default() })
    .on_frame(|r, _| records.push(r.clone()))
    .build()
    .unwrap()
    .run()
    .unwrap();
    pusher.join().unwrap();
    assert!(summary.dropped >= 5, "{summary}");
    assert_eq!(summary.frames_in, 40, "every frame is accounted for: {summary}");
    let acted: Vec<u64> = records.iter().filter(|r| r.outcome == Outcome::Acted).filter_map(|r| r.index).collect();
    assert!(acted.windows(2).all(|w| w[0] < w[1]), "in order: {acted:?}");
    for r in &records {
        if r.outcome == Outcome::Dropped {
            assert!(matches!(r.command.mode, "hold" | "back-off"), "{r:?}");
            // A dropped frame is never acted on later.
            assert!(!acted.contains(&r.index.unwrap()));
        }
    }
}

#[test]
fn a_recording_replays() {
    let _g = MEMORY.read().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("session");
    let p = table_4_2(40, 11);
    let (camera, robot) = sim::rig(sim::SimRigParams::new(p.clone())).unwrap();
    let encoder = camera.classical_encoder().unwrap();
    let tactile = camera.tactile_params();
    let summary =
        Pipeline::builder(Box::new(camera), Box::new(encoder), tactile.clone(), controller(&p), Box::new(robot))
            .stabilizer(oct_denurd::Stabilizer::builder().build().unwrap())
            .recorder(Recorder::create(&session).unwrap())
            .build()
            .unwrap()
            .run()
            .unwrap();
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(session.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["complete"], true);
    assert_eq!(manifest["summary"]["frames_in"], 40);
    assert_eq!(manifest["session"]["objects"], serde_json::json!(["sheath", "tissue"]));
    let lines = std::fs::read_to_string(session.join("frames.jsonl")).unwrap();
    let recs: Vec<serde_json::Value> = lines.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(recs.len(), 40);
    assert_eq!(recs[39]["corrected_row"], 39);
    assert!(recs.iter().all(|r| r["truth"]["force_mn"].is_number() && r["command"]["mode"].is_string()));
    let corrected = npy::read(session.join("corrected.npy")).unwrap().into_f32();
    assert_eq!(corrected.shape(), &[40, 256, 256]);
    assert_eq!(npy::read(session.join("surfaces.npy")).unwrap().shape(), &[40, 2, 3, 256]);

    // The folder replays: the same corrected frames, through the loop again.
    let mut replay = Replay::open(&session).unwrap();
    assert_eq!(replay.frames(), 40);
    use oct_pipeline::FrameSource;
    let first = replay.next_frame().unwrap().unwrap();
    assert_eq!(first.image.into_dyn(), corrected.index_axis(ndarray::Axis(0), 0));
    let plant = Plant::new(p.clone()).unwrap();
    let again = Pipeline::builder(
        Box::new(Replay::open(&session).unwrap()),
        Box::new(plant.classical_encoder().unwrap()),
        tactile,
        controller(&p),
        Box::new(Ideal(39f64.to_radians())),
    )
    .params(PipelineParams { control_period: Some(1.0 / 32.0), ..Default::default() })
    .build()
    .unwrap()
    .run()
    .unwrap();
    assert_eq!((again.frames_in, again.frames_acted), (40, summary.frames_acted));

    // A recording is never written over another.
    let e = Recorder::create(&session).err().unwrap().to_string();
    assert!(e.contains("session"), "{e}");
}

#[test]
fn bad_settings_and_mismatched_stages_are_refused() {
    let _g = MEMORY.read().unwrap_or_else(|e| e.into_inner());
    let p = table_4_2(10, 1);
    let build = |params: PipelineParams, tactile: Option<oct_control::TactileParams>| {
        let (camera, robot) = sim::rig(sim::SimRigParams::new(p.clone())).unwrap();
        let encoder = camera.classical_encoder().unwrap();
        let tactile = tactile.unwrap_or_else(|| camera.tactile_params());
        Pipeline::builder(Box::new(camera), Box::new(encoder), tactile, controller(&p), Box::new(robot))
            .params(params)
            .build()
            .err()
            .map(|e| e.to_string())
    };
    assert!(build(PipelineParams { queue: 0, ..Default::default() }, None).unwrap().contains("`queue`"));
    assert!(build(PipelineParams { deadline: Some(-1.0), ..Default::default() }, None).unwrap().contains("`deadline`"));
    assert!(build(PipelineParams { min_quality: 2.0, ..Default::default() }, None).unwrap().contains("`min_quality`"));
    let plant = Plant::new(p.clone()).unwrap();
    let other = oct_control::TactileParams { tissue_object: "mucosa".into(), ..plant.tactile_params().clone() };
    assert!(build(PipelineParams::default(), Some(other)).unwrap().contains("mucosa"));
    // A source without a rate needs a control period.
    let (source, _h) = PushSource::new(1, None).unwrap();
    let e = Pipeline::builder(
        Box::new(source),
        Box::new(plant.classical_encoder().unwrap()),
        plant.tactile_params().clone(),
        controller(&p),
        Box::new(Ideal(0.6)),
    )
    .build()
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("control_period") && e.contains("no frame rate"), "{e}");
}

/// A cheap encoder for the long replay: a fixed sheath and tissue.
struct Fixed;

impl SurfaceEncoder for Fixed {
    fn objects(&self) -> Vec<String> {
        vec!["sheath".into(), "tissue".into()]
    }
    fn encode_scored(&mut self, frame: FrameView<'_>) -> oct_acenet::Result<Scored> {
        Ok(Scored { surfaces: self.encode(frame)?, quality: None })
    }
    fn encode(&mut self, frame: FrameView<'_>) -> oct_acenet::Result<SurfaceSet> {
        let n = frame.n_alines();
        Ok(SurfaceSet::new(vec![
            Surface::new("sheath", vec![10.0; n], vec![20.0; n], vec![1.0; n])?,
            Surface::new("tissue", vec![30.0; n], vec![30.0; n], vec![1.0; n])?,
        ])?)
    }
}

fn resident_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status.lines().find(|l| l.starts_with("VmRSS:"))?.split_whitespace().nth(1)?.parse().ok()
}

#[test]
fn memory_stays_flat_over_a_10000_frame_replay_with_recording() {
    let _g = MEMORY.write().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (n, a, d) = (10_000usize, 96usize, 48usize);
    let file = dir.path().join("long.npy");
    let mut w = npy::StreamWriter::<u8>::open_ended(&file, &[a, d], WriteMode::CreateNew).unwrap();
    let frame = Array2::from_shape_fn((a, d), |(i, z)| ((i * 7 + z * 3) % 200) as u8 + 20);
    for _ in 0..n {
        w.write(frame.view().into_dyn()).unwrap();
    }
    w.finish().unwrap();
    let tactile = Plant::new(table_4_2(1, 1)).unwrap().tactile_params().clone();
    let tactile = oct_control::TactileParams { pixel_size: 20e-6, ..tactile };
    let mut at = [None; 2];
    let started = Instant::now();
    let summary = Pipeline::builder(
        Box::new(Replay::open(&file).unwrap()),
        Box::new(Fixed),
        tactile,
        controller(&table_4_2(1, 1)),
        Box::new(Ideal(0.6)),
    )
    .stabilizer(oct_denurd::Stabilizer::builder().build().unwrap())
    .params(PipelineParams { control_period: Some(1.0 / 32.0), ..Default::default() })
    .recorder(Recorder::create(dir.path().join("rec")).unwrap())
    .on_frame(|r, _| match r.index {
        Some(0 | 1) if r.outcome != Outcome::Acted => panic!("{r:?}"),
        Some(1000) => at[0] = resident_kib(),
        Some(9999) => at[1] = resident_kib(),
        _ => {}
    })
    .build()
    .unwrap()
    .run()
    .unwrap();
    assert_eq!((summary.frames_in, summary.frames_acted), (10_000, 10_000), "{summary}");
    let shape = npy::read_header(dir.path().join("rec").join("corrected.npy")).unwrap().shape;
    assert_eq!(shape, vec![10_000, a, d]);
    if let [Some(early), Some(late)] = at {
        // 9000 more frames of 18 KiB each would be 166 MB if anything kept them.
        assert!(late < early + 16 * 1024, "resident {early} KiB at frame 1000, {late} KiB at frame 9999");
    }
    eprintln!("10 000 frames in {:.1} s, resident {at:?} KiB", started.elapsed().as_secs_f64());
}

mod conformance {
    use super::*;
    use oct_pipeline::conformance;
    use oct_pipeline::{DryRun, FrameSource, RawFrame};

    #[test]
    fn our_sources_pass() {
        let _g = MEMORY.read().unwrap_or_else(|e| e.into_inner());
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("s.npy");
        let frames = ndarray::Array3::<f32>::from_shape_fn((5, 96, 48), |(k, i, z)| ((k + i + z) % 7) as f32 / 7.0);
        npy::write(&file, frames.view().into_dyn(), WriteMode::CreateNew).unwrap();
        let r = conformance::source(&mut Replay::open(&file).unwrap(), 100).unwrap();
        assert_eq!((r.frames, r.ended), (5, true));
        let r = conformance::source(&mut Replay::open(&file).unwrap().at_rate(500.0).unwrap(), 100).unwrap();
        assert_eq!(r.frames, 5);

        let (mut source, handle) = PushSource::new(3, Some(30.0)).unwrap();
        for k in 0..3 {
            handle.push(k as f64 / 30.0, Array2::from_elem((96, 48), 0.5)).unwrap();
        }
        // A full queue refuses at once and counts it.
        assert_eq!(handle.push(0.1, Array2::from_elem((96, 48), 0.5)), Err(oct_pipeline::PushError::Full));
        assert_eq!(handle.clone().refused(), 1);
        drop(handle);
        let r = conformance::source(&mut source, 100).unwrap();
        assert_eq!((r.frames, r.ended), (3, true));

        let (mut camera, mut robot) = sim::rig(sim::SimRigParams::new(table_4_2(6, 2))).unwrap();
        // The lock-step camera renders a frame once the robot has taken the commands due:
        // a robot side answers one command per frame beside it.
        let commands = std::thread::spawn(move || {
            for _ in 0..6 {
                let s = robot.state().unwrap();
                robot.apply(&Command { bending: s.bending, speed: 0.0, mode: ControlMode::Hold }, 1.0 / 32.0).unwrap();
            }
        });
        let r = conformance::source(&mut camera, 100).unwrap();
        assert_eq!((r.frames, r.ended), (6, true));
        commands.join().unwrap();
    }

    #[test]
    fn our_robots_pass() {
        let _g = MEMORY.read().unwrap_or_else(|e| e.into_inner());
        let (lo, hi) = (0.0, 90f64.to_radians());
        let r = conformance::robot(&mut DryRun::new(0.6, 0.01), lo, hi, 1.0 / 32.0).unwrap();
        assert_eq!(r.commands, 15);
        conformance::robot(&mut sim::PlantRobot::new(table_4_2(1, 1)).unwrap(), lo, hi, 1.0 / 32.0).unwrap();
        // The lock-step robot answers once its camera has rendered the frames due.
        let (mut camera, mut robot) = sim::rig(sim::SimRigParams::new(table_4_2(100, 1))).unwrap();
        let frames = std::thread::spawn(move || while let Ok(Some(_)) = camera.next_frame() {});
        conformance::robot(&mut robot, lo, hi, 1.0 / 32.0).unwrap();
        drop(robot);
        frames.join().unwrap();
        conformance::robot(&mut Ideal(0.6), lo, hi, 1.0 / 32.0).expect_err("Ideal takes a NaN target");
    }

    /// Repeats its first index.
    struct Stuck(u64);

    impl FrameSource for Stuck {
        fn next_frame(&mut self) -> oct_pipeline::Result<Option<RawFrame>> {
            self.0 += 1;
            Ok((self.0 < 5).then(|| RawFrame { index: 0, time_s: 0.0, image: Array2::zeros((8, 8)), truth: None }))
        }
        fn frame_rate(&self) -> Option<f64> {
            None
        }
        fn frame_size(&self) -> Option<(usize, usize)> {
            Some((8, 8))
        }
        fn describe(&self) -> String {
            "stuck".into()
        }
    }

    /// Announces one size, delivers another, and comes back after its end.
    struct Liar(u64);

    impl FrameSource for Liar {
        fn next_frame(&mut self) -> oct_pipeline::Result<Option<RawFrame>> {
            self.0 += 1;
            Ok((!self.0.is_multiple_of(3)).then(|| RawFrame {
                index: self.0,
                time_s: 0.0,
                image: Array2::zeros((8, 9)),
                truth: None,
            }))
        }
        fn frame_rate(&self) -> Option<f64> {
            None
        }
        fn frame_size(&self) -> Option<(usize, usize)> {
            Some((8, 8))
        }
        fn describe(&self) -> String {
            "liar".into()
        }
    }

    /// Ends, then delivers again.
    struct Zombie(u64);

    impl FrameSource for Zombie {
        fn next_frame(&mut self) -> oct_pipeline::Result<Option<RawFrame>> {
            self.0 += 1;
            Ok((self.0 != 3).then(|| RawFrame {
                index: self.0,
                time_s: self.0 as f64,
                image: Array2::zeros((8, 8)),
                truth: None,
            }))
        }
        fn frame_rate(&self) -> Option<f64> {
            Some(30.0)
        }
        fn frame_size(&self) -> Option<(usize, usize)> {
            None
        }
        fn describe(&self) -> String {
            "zombie".into()
        }
    }

    /// Drifts under a hold.
    struct Drifting(f64);

    impl Robot for Drifting {
        fn state(&mut self) -> oct_pipeline::Result<RobotState> {
            Ok(RobotState { bending: self.0, axial_position: 0.0, axial_sensitivity: 0.01, compliance: 0.0 })
        }
        fn apply(&mut self, c: &Command, _dt: f64) -> oct_pipeline::Result<()> {
            if !c.bending.is_finite() || !c.speed.is_finite() {
                return Err(Error::InvalidParameter {
                    name: "command",
                    value: "NaN".into(),
                    expected: "finite".into(),
                });
            }
            self.0 = c.bending + 1e-3;
            Ok(())
        }
        fn describe(&self) -> String {
            "drifting".into()
        }
    }

    #[test]
    fn broken_implementations_fail() {
        let e = conformance::source(&mut Stuck(0), 10).unwrap_err();
        assert_eq!(e.check, "order", "{e:?}");
        let e = conformance::source(&mut Liar(0), 10).unwrap_err();
        assert_eq!(e.check, "size", "{e:?}");
        let e = conformance::source(&mut Zombie(0), 10).unwrap_err();
        assert_eq!(e.check, "end", "{e:?}");
        let e = conformance::robot(&mut Drifting(0.5), 0.0, 1.5, 0.03).unwrap_err();
        assert_eq!(e.check, "hold", "{e:?}");
        let e = conformance::robot(&mut Ideal(0.5), 0.0, 1.5, 0.03).unwrap_err();
        assert_eq!(e.check, "refusal", "{e:?}");
    }
}

/// The robot side, the pipeline and a viewer as three Zenoh sessions over loopback TCP:
/// commands acknowledged in order, and the viewer sees records, surfaces and previews.
#[cfg(feature = "zenoh")]
#[test]
fn a_viewer_sees_records_surfaces_and_previews_over_zenoh() {
    use oct_pipeline::transport::{ServeParams, Shown, TransportParams, Viewer, ZenohRobot, serve};
    let _g = MEMORY.read().unwrap_or_else(|e| e.into_inner());
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let mut params = TransportParams::new(format!("tcp/127.0.0.1:{port}"));
    params.prefix = format!("test-{port}");
    let served = {
        let params = params.clone();
        std::thread::spawn(move || {
            let mut robot = sim::PlantRobot::new(table_4_2(1, 1)).unwrap();
            let serve_params = ServeParams { idle: Duration::from_millis(500), ..Default::default() };
            serve(&params, &mut robot, serve_params, |_| {}).unwrap()
        })
    };
    // The robot side listens first; the others connect (retry while it starts).
    let start = Instant::now();
    let robot = loop {
        match ZenohRobot::connect(params.clone()) {
            Ok(r) => break r,
            Err(e) if start.elapsed() < Duration::from_secs(20) => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => panic!("{e}"),
        }
    };
    let viewer = Viewer::connect(&params).unwrap();
    let telemetry = robot.telemetry().unwrap();
    std::thread::sleep(Duration::from_millis(200)); // the viewer's subscriptions propagate
    let (frames, tactile) = plant_frames(12);
    // Pushed all at once, without a rate: not a live source, so nothing is dropped.
    let (source, handle) = PushSource::new(16, None).unwrap();
    for (k, f) in frames.into_iter().enumerate() {
        handle.push(k as f64 / 30.0, f).unwrap();
    }
    drop(handle);
    let plant = Plant::new(table_4_2(1, 5)).unwrap();
    let telemetry = &telemetry;
    let summary = Pipeline::builder(
        Box::new(source),
        Box::new(plant.classical_encoder().unwrap()),
        tactile,
        controller(&table_4_2(1, 5)),
        Box::new(robot),
    )
    .params(PipelineParams { control_period: Some(1.0 / 30.0), ..Default::default() })
    .on_frame(move |r, _| telemetry.publish(r).unwrap())
    .on_image(move |k, frame, surfaces| {
        if let Some(s) = surfaces {
            telemetry.publish_surfaces(k, s).unwrap();
        }
        if k % 4 == 0 {
            telemetry.publish_preview(k, frame).unwrap();
        }
    })
    .build()
    .unwrap()
    .run()
    .unwrap();
    assert_eq!(summary.commands, 12);
    let served = served.join().unwrap();
    assert_eq!((served.commands, served.out_of_order), (12, 0));
    let (mut records, mut surfaces, mut previews) = (0, 0, 0);
    while let Some(m) = viewer.next(Duration::from_millis(500)) {
        match m {
            Shown::Frame(r) => {
                assert!(r["command"]["mode"].is_string());
                records += 1;
            }
            Shown::Surfaces(s) => {
                assert_eq!(s.objects, ["sheath", "tissue"]);
                assert_eq!(s.upper[0].len(), 256);
                surfaces += 1;
            }
            Shown::Preview(p) => {
                assert_eq!((p.rows, p.cols, p.pixels.len()), (128, 128, 128 * 128));
                previews += 1;
            }
        }
    }
    assert_eq!((records, surfaces, previews), (12, 12, 3));
}
