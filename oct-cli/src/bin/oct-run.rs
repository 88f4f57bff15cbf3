//! `oct-run`: the live loop from raw catheter frames to robot commands (`oct_pipeline`).
//!
//! ```text
//! oct-run --source sim                              # closed loop, simulated catheter and robot
//! oct-run --source sim --frames 2000 --record run1  # ... recorded into run1/
//! oct-run --source scan.npy --rate 30 --timings     # a replay at 30 frames/s, commands not sent
//! oct-run --source run1                             # a recording replays
//! oct-robot --listen tcp/127.0.0.1:7447 &            # a robot in another process ...
//! oct-run --source scan.npy --rate 30 --robot zenoh --connect tcp/127.0.0.1:7447
//! ```
//!
//! `--source sim` runs the closed-loop simulator: the thesis' phantom and STRAS-like robot
//! (`oct_control::sim`), the catheter's motor NURD on every frame, in lock step with the
//! loop (as fast as it runs; `--realtime` paces it at `--rate`). `--source FILE` replays an
//! NPY / TIFF / DICOM stream or a recording folder; its commands go to a dry-run robot and
//! are recorded, not sent. On a terminal a status line shows the frame rate, the latency,
//! dropped frames, the perceived visibility, the true force (simulator) and the mode; the
//! summary is printed at the end (`--json`: as one JSON line).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use oct_acenet::ModelSpec;
use oct_acenet::metrics::SheathTissue;
use oct_control::TactileParams;
use oct_control::sim::{Drive, Motion, PhantomParams, SimParams};
use oct_control::spec::{ControllerSpec, Override};
use oct_core::params::in_range;
use oct_core::synth::catheter::MotorNurd;
use oct_pipeline::{DryRun, FrameSource, Pipeline, PipelineParams, Recorder, Replay, Robot, sim, transport};

/// `--robot`: where the commands go.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum RobotArg {
    /// The simulated robot (`--source sim`), or a dry run for a replay.
    Auto,
    /// A robot in another process or machine, over Zenoh (`--connect`).
    Zenoh,
}

/// `--nurd`: the simulated motor's NURD.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Nurd {
    /// None.
    None,
    /// Mild (periodic wind-up, rare small sticks, slow drift).
    Mild,
    /// Strong.
    Strong,
}

#[derive(Parser, Debug)]
#[command(about = "The live loop: raw OCT frames -> NURD correction -> segmentation -> contact control -> robot")]
struct Args {
    /// `sim` (the closed-loop simulator) or a stream to replay: .npy, .tif / .tiff, .dcm,
    /// or a recording folder.
    #[arg(long, default_value = "sim")]
    source: String,
    /// `auto` (the simulated robot with `--source sim`, a dry run for a replay) or `zenoh`
    /// (a robot in another process: `oct-robot`, or a lab's driver speaking
    /// `oct_pipeline::transport`).
    #[arg(long, value_enum, default_value_t = RobotArg::Auto)]
    robot: RobotArg,
    /// With `--robot zenoh`: the robot's endpoint.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    connect: String,
    /// With `--robot zenoh`: the topics' key prefix.
    #[arg(long, default_value = "oct")]
    prefix: String,
    /// With `--robot zenoh`: publish a preview of every N-th frame (`PREFIX/preview`, at most
    /// 128 x 128); 0 for none. Records and surfaces go out for every frame.
    /// [range: 0 to 1000000]
    #[arg(long, value_parser = in_range::<usize>(0, 1000000), default_value_t = 10)]
    preview_every: usize,
    /// With `--robot zenoh`: how long to wait for each command's acknowledgement (ms);
    /// default two frame periods at `--rate` (at least 50 ms), 250 ms without a rate.
    /// [range: 1 to 600000]
    #[arg(long, value_parser = in_range::<f64>(1.0, 600000.0))]
    ack_timeout_ms: Option<f64>,
    /// `tracking` (the default law), `thesis`, `fast32`, `distance`, `distance-ff` or
    /// `fixed:DEG`: `oct_control::spec`.
    #[arg(long, default_value = "tracking")]
    controller: ControllerSpec,
    /// A controller parameter by its field name, in SI units (repeatable), e.g. `--set kp=0.5`.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    overrides: Vec<Override>,
    /// The segmentation: `classical` (the path search; with `--source sim` set up for the
    /// simulated catheter), or any other `oct_acenet::ModelSpec` name (`oct`, `oct-catheter`,
    /// `guided:oct-catheter`, a model folder).
    #[arg(long, default_value = "classical")]
    encoder: ModelSpec,
    /// No NURD correction (frames go to the encoder as they come).
    #[arg(long)]
    no_stabilizer: bool,
    /// Which frame the encoder segments when the stabiliser runs: `corrected` or `raw`
    /// (the corrected one is still recorded); default the pipeline's (`docs/pipeline.md`).
    #[arg(long)]
    segment: Option<oct_pipeline::Segment>,
    /// Frame rate (Hz): the simulator's (default the controller's own, 32 Hz for `tracking`),
    /// or the replay's pace (default: as fast as possible, control period 1/32 s).
    /// [range: 0.5 to 1000]
    #[arg(long, value_parser = in_range::<f64>(0.5, 1000.0))]
    rate: Option<f64>,
    /// Frames (simulator: default 650; replay: at most this many).
    /// [range: 1 to 100000]
    #[arg(long, value_parser = in_range::<usize>(1, 100000))]
    frames: Option<usize>,
    /// Write the session into this new folder (manifest, frames.jsonl, corrected.npy, surfaces.npy).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Also record the raw frames (`raw.npy`, before NURD correction).
    #[arg(long, requires = "record")]
    record_raw: bool,
    /// Per-frame deadline from arrival to command (ms); default two frame periods for a
    /// paced source, none otherwise.
    /// [range: 0.1 to 600000]
    #[arg(long, value_parser = in_range::<f64>(0.1, 600000.0))]
    deadline_ms: Option<f64>,
    /// Segmentations scoring below this are not acted on.
    /// [range: 0 to 1]
    #[arg(long, value_parser = in_range::<f32>(0.0, 1.0), default_value_t = 0.5)]
    min_quality: f32,
    /// Simulator: pace the frames at the rate in wall-clock time.
    #[arg(long)]
    realtime: bool,
    /// Simulator: tissue ramp speed (mm/s); the default is the thesis' Table 4.2 condition.
    /// [range: 0 to 100]
    #[arg(long, value_parser = in_range::<f64>(0.0, 100.0), default_value_t = 3.6)]
    tissue_speed: f64,
    /// Simulator: tissue motion range, peak to peak (mm).
    /// [range: 0 to 100]
    #[arg(long, value_parser = in_range::<f64>(0.0, 100.0), default_value_t = 12.0)]
    tissue_range: f64,
    /// Simulator: tissue Young's modulus (kPa).
    /// [range: 1 to 10000]
    #[arg(long, value_parser = in_range::<f64>(1.0, 10000.0), default_value_t = 26.25)]
    tissue_modulus: f64,
    /// Simulator: which bending the controller drives (`arm` or `endoscope`).
    #[arg(long, default_value = "arm")]
    drive: Drive,
    /// Simulator: the motor's NURD.
    #[arg(long, value_enum, default_value_t = Nurd::Mild)]
    nurd: Nurd,
    /// Simulator: B-scan size, A-lines and depth samples (`832x512`).
    #[arg(long, default_value = "256x256")]
    image: String,
    /// Simulator: seed of speckle, noise and NURD.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print the per-stage timings with the summary.
    #[arg(long)]
    timings: bool,
    /// Print the summary as one JSON line.
    #[arg(long)]
    json: bool,
}

fn main() {
    if let Err(e) = run(Args::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn parse_image(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("--image {s}: expected A-LINESxDEPTH, e.g. 832x512 (16 to 4096 each)");
    let (a, d) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (a, d): (usize, usize) = (a.trim().parse().map_err(|_| bad())?, d.trim().parse().map_err(|_| bad())?);
    if !(16..=4096).contains(&a) || !(64..=4096).contains(&d) {
        return Err(bad());
    }
    Ok((a, d))
}

fn run(a: Args) -> Result<(), Box<dyn std::error::Error>> {
    if let Some(dir) = &a.record {
        // Checked before any work: a recording is never written over another.
        oct_core::io::check_output_dir(dir, false).map_err(|e| format!("--record: {e}"))?;
    }
    let rate = a.rate.unwrap_or(a.controller.default_rate());
    if !(rate.is_finite() && rate > 0.0 && rate <= 1000.0) {
        return Err(format!("--rate {rate}: must be in (0, 1000] Hz").into());
    }
    let device = burn::prelude::Device::flex();
    let mut telemetry: Option<transport::Telemetry> = None;
    let (source, robot, encoder, tactile, drive): (Box<dyn FrameSource>, Box<dyn Robot>, _, TactileParams, Drive) = if a
        .source
        == "sim"
    {
        if a.robot == RobotArg::Zenoh {
            return Err("--robot zenoh: the simulated catheter images the simulated robot of this process; replay a file (--source FILE) to command a robot elsewhere".into());
        }
        let motion = Motion::Trapezoid { range: a.tissue_range * 1e-3, speed: a.tissue_speed * 1e-3, dwell: 0.0 };
        let mut p = SimParams::thesis(
            PhantomParams::with_modulus(a.tissue_modulus * 1e3, motion),
            a.frames.unwrap_or(650),
            a.seed,
        );
        p.frame_rate = rate;
        p.drive = a.drive;
        p.image = parse_image(&a.image)?;
        if let Some(b) = a.controller.initial_arm_bending() {
            p.initial_arm_bending = b;
        }
        let mut rig = sim::SimRigParams::new(p);
        rig.realtime = a.realtime;
        let mut nurd_rng = oct_core::synth::Rng::new(a.seed ^ 0x4E55_5244);
        rig.nurd = match a.nurd {
            Nurd::None => MotorNurd::none(),
            Nurd::Mild => MotorNurd::mild(&mut nurd_rng),
            Nurd::Strong => MotorNurd::strong(&mut nurd_rng),
        };
        let (camera, robot) = sim::rig(rig)?;
        let encoder: Box<dyn oct_acenet::SurfaceEncoder> = match a.encoder {
            ModelSpec::Classical => Box::new(camera.classical_encoder()?),
            ref other => other.open(&device, 16)?,
        };
        let tactile = camera.tactile_params();
        (Box::new(camera), Box::new(robot), encoder, tactile, a.drive)
    } else {
        let mut replay = Replay::open(&a.source).map_err(|e| format!("--source: {e}"))?;
        if let Some(r) = a.rate {
            replay = replay.at_rate(r)?;
        }
        let (n, d) = replay.frame_size().unwrap_or((0, 0));
        let encoder = a.encoder.open(&device, 16)?;
        // The replayed catheter's geometry is not known: the simulated catheter's.
        let tactile = replay.assumed_tactile();
        let robot: Box<dyn Robot> = match a.robot {
            RobotArg::Auto => {
                eprintln!("replay of {n} x {d} frames: commands go to a dry-run robot (recorded, not sent)");
                Box::new(DryRun::new(39f64.to_radians(), 0.01))
            }
            RobotArg::Zenoh => {
                let ack_ms = a.ack_timeout_ms.unwrap_or(a.rate.map_or(250.0, |r| (2e3 / r).max(50.0)));
                if !(ack_ms.is_finite() && ack_ms > 0.0) {
                    return Err(format!("--ack-timeout-ms {ack_ms}: must be positive").into());
                }
                let mut p = transport::TransportParams::new(&a.connect);
                p.prefix = a.prefix.clone();
                p.ack_timeout = std::time::Duration::from_secs_f64(ack_ms * 1e-3);
                let robot = transport::ZenohRobot::connect(p).map_err(|e| format!("--connect: {e}"))?;
                telemetry = Some(robot.telemetry()?);
                Box::new(robot)
            }
        };
        (Box::new(replay), robot, encoder, tactile, Drive::Arm)
    };
    let objects = encoder.objects();
    let tactile = oct_pipeline::tactile_for(tactile, &objects);
    if !SheathTissue::fits(&objects) {
        return Err(
            format!("--encoder {}: segments {objects:?}, without a sheath and a tissue surface", a.encoder).into()
        );
    }
    let controller = a.controller.build(drive, 1.0 / rate, &a.overrides)?;
    let params = PipelineParams {
        deadline: a.deadline_ms.map(|ms| ms * 1e-3),
        min_quality: a.min_quality,
        control_period: Some(1.0 / rate),
        max_frames: a.frames.map(|f| f as u64),
        segment: a.segment.unwrap_or_default(),
        ..Default::default()
    };
    let mut builder = Pipeline::builder(source, encoder, tactile, controller, robot).params(params);
    if !a.no_stabilizer {
        builder = builder.stabilizer(oct_denurd::Stabilizer::builder().build()?);
    }
    if let Some(dir) = &a.record {
        let r = Recorder::create(dir)?;
        builder = builder.recorder(if a.record_raw { r.with_raw() } else { r });
    }
    let live = std::io::stderr().is_terminal() && !a.json;
    let mut last = Instant::now();
    let telemetry = std::sync::Arc::new(telemetry);
    if telemetry.is_some() {
        let t = telemetry.clone();
        let every = a.preview_every as u64;
        builder = builder.on_image(move |k, frame, surfaces| {
            if let Some(t) = t.as_ref() {
                // Best effort, as the records.
                if let Some(s) = surfaces {
                    let _ = t.publish_surfaces(k, s);
                }
                if every > 0 && k % every == 0 {
                    let _ = t.publish_preview(k, frame);
                }
            }
        });
    }
    builder = builder.on_frame(move |rec, p| {
        if let Some(t) = telemetry.as_ref() {
            // Best effort: a viewer that is not there must not stop the loop.
            let _ = t.publish(rec);
        }
        let mode = rec.command.mode;
        if live && last.elapsed().as_secs_f64() >= 0.25 {
            last = Instant::now();
            let force = p.force_mn.map_or(String::new(), |f| format!("  force {f:5.1} mN"));
            eprint!(
                "\rframe {:6}  {:6.1} frames/s  latency {:6.2} ms  dropped {:4}  late {:4}  visible {:5.1} %{force}  {mode:<11}",
                p.frames,
                p.fps,
                p.latency_ms,
                p.dropped,
                p.deadline_misses,
                100.0 * p.perceived_visible
            );
        }
    });
    let summary = builder.build()?.run();
    if live {
        eprintln!();
    }
    let summary = summary?;
    if a.json {
        println!("{}", serde_json::to_string(&summary)?);
        return Ok(());
    }
    let mut text = summary.to_string();
    if !a.timings {
        // The first line and the control numbers; the stage lines with --timings.
        let stage = ["end to end:", "stabilise:", "segment:", "control:"];
        text = text.lines().filter(|l| !stage.iter().any(|s| l.starts_with(s))).collect::<Vec<_>>().join("\n");
    }
    println!("{text}");
    if let Some(dir) = &a.record {
        println!("recording: {}", dir.display());
    }
    Ok(())
}
