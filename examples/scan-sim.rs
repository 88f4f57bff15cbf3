//! Closed-loop contact scanning of a moving soft phantom, in simulation: B-scans are
//! synthesised from the geometry, segmented, turned into tactile feedback, and the
//! contact controller bends the OCT arm (or the endoscope) to follow the tissue.
//!
//! ```text
//! cargo run --release --example scan-sim -- --controller tracking --tissue-speed 3.6 \
//!     --tissue-range 12 --tissue-modulus 569.2 --arm-translation off --frames 650 --seed 1 --json
//! cargo run --release --example scan-sim -- --controller fixed:65 --out scan-sim-out   # or thesis --set kp=0.5
//! ```
//!
//! By default (`--through pipeline`) every frame goes through the live loop of
//! `oct-pipeline`: the catheter's motor NURD, the stabiliser, the encoder, the tactile
//! filter and the controller, on their threads, in lock step with the simulated time, so
//! the numbers include what the stabiliser and the encoder get wrong. `--through direct` is
//! the simulator's own loop (NURD-free frames, no stabiliser: the numbers of the earlier
//! reports, and `--encoder truth`). With the pipeline, `--out` is a recording folder with
//! raw frames and `session.png`.

mod common;

use std::path::Path;

use clap::Parser;
use clap::builder::BoolishValueParser;
use common::plot::{Axes, CYCLE, Canvas, GREY, WHITE};
use ndarray::Array2;
use oct_acenet::SurfaceEncoder;
use oct_control::grid::MotionShape;
use oct_control::scan::ScanParams;
use oct_control::sim::{Drive, MAX_FRAMES, PhantomParams, SimParams, SimResult, Simulator};
use oct_control::spec::{ControllerSpec, Override};
use oct_control::tactile::TactileParams;
use oct_core::io::{WriteMode, check_writable, png, write_text};
use oct_core::params::in_range;

/// `--through`: which loop runs the frames.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Through {
    /// The live pipeline (motor NURD, stabiliser, encoder, controller on their threads).
    Pipeline,
    /// The simulator's own loop (no NURD, no stabiliser).
    Direct,
}

/// `--encoder`: what perceives the tissue.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum EncoderArg {
    /// The classical path search.
    Classical,
    /// Perfect perception.
    Truth,
    /// The shipped OCT ACE-Net.
    Acenet,
}

#[derive(Parser, Debug)]
#[command(about = "Simulated contact-regulated OCT scanning of moving soft tissue")]
struct Args {
    /// `tracking` (the default law), `thesis` (eq. 4.6 - 4.9 at 8 Hz), `fast32`, `distance`,
    /// `distance-ff` or `fixed:DEG` (open-loop arm bending): `oct_control::spec`.
    #[arg(long, default_value = "tracking")]
    controller: ControllerSpec,
    /// A controller parameter by its field name, in SI units (repeatable), e.g.
    /// `--set kp=0.5` or `--set max_force=0.08`: the names are in `oct_control::spec`.
    #[arg(long = "set", value_name = "NAME=VALUE")]
    overrides: Vec<Override>,
    /// Tissue ramp speed (mm/s).
    /// [range: 0 to 100]
    #[arg(long, value_parser = in_range::<f64>(0.0, 100.0), default_value_t = 3.6)]
    tissue_speed: f64,
    /// Tissue motion range, peak to peak (mm).
    /// [range: 0 to 100]
    #[arg(long, value_parser = in_range::<f64>(0.0, 100.0), default_value_t = 12.0)]
    tissue_range: f64,
    /// Tissue Young's modulus (kPa): 26.25 (softer) or 569.2 (stiffer) in the thesis.
    /// [range: 1 to 10000]
    #[arg(long, value_parser = in_range::<f64>(1.0, 10000.0), default_value_t = 26.25)]
    tissue_modulus: f64,
    /// `trapezoid` (the thesis' stage) or `sinusoid`.
    #[arg(long, default_value = "trapezoid")]
    motion: MotionShape,
    /// Arm translation scan (13 mm at 1.13 mm/s): on or off.
    #[arg(long, default_value = "off", action = clap::ArgAction::Set, value_parser = BoolishValueParser::new())]
    arm_translation: bool,
    /// Which bending the controller drives: `arm` or `endoscope`.
    #[arg(long, default_value = "arm")]
    drive: Drive,
    /// Control / OCT processing rate (Hz); the controller's own by default (8 in the
    /// thesis, 32 for `tracking` and `fast32`).
    /// [range: 0.5 to 1000]
    #[arg(long, value_parser = in_range::<f64>(0.5, 1000.0))]
    rate: Option<f64>,
    /// Processing latency (s); one frame at 8 Hz by default.
    /// [range: 0 to 10]
    #[arg(long, value_parser = in_range::<f64>(0.0, 10.0))]
    latency: Option<f64>,
    /// Frames (at the control rate).
    /// [range: 1 to 100000]
    #[arg(long, value_parser = in_range::<usize>(1, 100000), default_value_t = 650)]
    frames: usize,
    /// Seed of speckle and noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// `classical` (path search), `truth` (perfect perception) or `acenet`.
    #[arg(long, value_enum, default_value_t = EncoderArg::Classical)]
    encoder: EncoderArg,
    /// Print the metrics as one JSON line, last.
    #[arg(long)]
    json: bool,
    /// Write every frame (time, tissue, force, ratios, gap, bending, mode) as CSV here.
    #[arg(long)]
    csv: Option<String>,
    /// Write plots, the en-face image and B-scans here (must not exist); with the pipeline,
    /// the session's recording and `session.png`.
    #[arg(long)]
    out: Option<String>,
    /// `pipeline` (the live loop, the default) or `direct` (the simulator's own loop).
    #[arg(long, value_enum, default_value_t = Through::Pipeline)]
    through: Through,
    /// With the pipeline: which frame the encoder segments, `raw` (the default) or `corrected`.
    #[arg(long)]
    segment: Option<oct_pipeline::Segment>,
}

fn main() {
    common::exit_on_error(run(Args::parse()));
}

fn run(a: Args) -> Result<(), Box<dyn std::error::Error>> {
    // Outputs are checked before minutes of simulation, not after.
    for (flag, path) in [("--csv", &a.csv), ("--out", &a.out)] {
        if let Some(p) = path {
            check_writable(Path::new(p), WriteMode::CreateNew).map_err(|e| format!("{flag}: {e}"))?;
        }
    }
    if a.frames == 0 || a.frames > MAX_FRAMES {
        return Err(format!("--frames {}: 1 to {MAX_FRAMES} (3.5 h of scanning at 8 Hz per run)", a.frames).into());
    }
    let motion = a.motion.motion(a.tissue_range * 1e-3, a.tissue_speed * 1e-3);
    let tissue = PhantomParams::with_modulus(a.tissue_modulus * 1e3, motion);
    let mut config = SimParams::thesis(tissue, a.frames, a.seed);
    config.drive = a.drive;
    config.scan = a.arm_translation.then(|| ScanParams::thesis(0.0));
    let rate = a.rate.unwrap_or(a.controller.default_rate());
    config.frame_rate = rate;
    config.latency = a.latency.unwrap_or(1.0 / rate);
    config.keep_frames = (0..4).map(|k| k * a.frames / 4 + a.frames / 8).collect();
    if let Some(bending) = a.controller.initial_arm_bending() {
        config.initial_arm_bending = bending;
    }
    let mut controller = a.controller.build(config.drive, config.latency, &a.overrides)?;
    // The shipped OCT ACE-Net calls the tissue layer `mucosa`: the tactile reading follows.
    if a.encoder == EncoderArg::Acenet {
        config.tactile = Some(TactileParams { tissue_object: "mucosa".into(), ..config.default_tactile() });
    }
    if a.through == Through::Pipeline {
        return through_pipeline(&a, config, controller);
    }
    let sim = Simulator::new(config.clone())?;
    let mut classical = sim.classical_encoder()?;
    let mut acenet = None;
    let encoder: Option<&mut dyn SurfaceEncoder> = match a.encoder {
        EncoderArg::Classical => Some(&mut classical),
        EncoderArg::Truth => None,
        EncoderArg::Acenet => {
            eprintln!("note: the shipped OCT ACE-Net never saw this probe (sheath radius 1.75 mm, 5.75 mm range)");
            Some(acenet.insert(oct_acenet::AceNetEncoder::shipped(oct_acenet::data::Task::Oct)?))
        }
    };
    let started = std::time::Instant::now();
    let result = sim.run(controller.as_mut(), encoder)?;
    let m = result.metrics;
    println!(
        "{} controller, {} drive, tissue {:.2} mm/s over {:.1} mm ({:.1} cycles/min), {:.2} kPa, translation {}, {} frames, encoder {}",
        a.controller,
        a.drive,
        a.tissue_speed,
        a.tissue_range,
        motion.cycles_per_minute(),
        a.tissue_modulus,
        if a.arm_translation { "on" } else { "off" },
        a.frames,
        common::cli_name(&a.encoder)
    );
    println!("{m}; run {:.1} s", started.elapsed().as_secs_f64());
    if let Some(path) = &a.csv {
        write_text(path, &result.frames_csv(), WriteMode::CreateNew)?;
    }
    if let Some(dir) = &a.out {
        let dir = Path::new(dir);
        std::fs::create_dir(dir).map_err(|e| format!("--out {}: {e}", dir.display()))?;
        write_outputs(dir, &result, &config.tactile_params())?;
        println!("wrote {}", dir.display());
    }
    if a.json {
        println!("{}", m.table_json());
    }
    Ok(())
}

/// The run through the live pipeline.
fn through_pipeline(
    a: &Args,
    config: SimParams,
    controller: Box<dyn oct_control::ContactController>,
) -> Result<(), Box<dyn std::error::Error>> {
    use oct_pipeline::{Pipeline, Recorder, sim};
    if a.encoder == EncoderArg::Truth {
        return Err("--encoder truth bypasses perception, which the pipeline does not: add --through direct".into());
    }
    let mut rig = sim::SimRigParams::new(config.clone());
    // Commands take effect `in_flight - 1` frame periods after their frame.
    rig.in_flight = (config.latency * config.frame_rate).round().max(0.0) as usize + 1;
    let (camera, robot) = sim::rig(rig)?;
    let encoder: Box<dyn SurfaceEncoder> = match a.encoder {
        EncoderArg::Acenet => {
            eprintln!("note: the shipped OCT ACE-Net never saw this probe (sheath radius 1.75 mm, 5.75 mm range)");
            Box::new(oct_acenet::AceNetEncoder::shipped(oct_acenet::data::Task::Oct)?)
        }
        _ => Box::new(camera.classical_encoder()?),
    };
    let tactile = config.tactile_params();
    let mut rows = String::from(
        "time_s,tissue_mm,force_mN,true_ratio,measured_ratio,true_gap_mm,bending_deg,mode,outcome,latency_ms\n",
    );
    let params = oct_pipeline::PipelineParams { segment: a.segment.unwrap_or_default(), ..Default::default() };
    let mut b = Pipeline::builder(Box::new(camera), encoder, tactile, controller, Box::new(robot))
        .params(params)
        .stabilizer(oct_denurd::Stabilizer::builder().build()?);
    if let Some(dir) = &a.out {
        b = b.recorder(Recorder::create(dir)?.with_raw());
    }
    let started = std::time::Instant::now();
    let summary = b
        .on_frame(|r, _| {
            if let (Some(t), Some(time)) = (&r.truth, r.time_s) {
                rows += &format!(
                    "{time:.4},{:.4},{:.3},{:.4},{:.4},{:.4},{:.3},{},{:?},{:.3}\n",
                    t.tissue_mm,
                    t.force_mn,
                    t.contact_ratio,
                    r.tactile.map_or(0.0, |m| m.contact_ratio),
                    t.gap_mm,
                    t.bending_deg,
                    r.command.mode,
                    r.outcome,
                    r.end_to_end_ms.unwrap_or(f64::NAN)
                );
            }
        })
        .build()?
        .run()?;
    let m = summary.sim_metrics.ok_or("the simulated source gave no truth")?;
    println!(
        "{} controller, {} drive, tissue {:.2} mm/s over {:.1} mm, {:.2} kPa, translation {}, {} frames, encoder {}, through the pipeline (motor NURD, stabiliser)",
        a.controller,
        a.drive,
        a.tissue_speed,
        a.tissue_range,
        a.tissue_modulus,
        if a.arm_translation { "on" } else { "off" },
        a.frames,
        common::cli_name(&a.encoder)
    );
    println!("{m}; run {:.1} s", started.elapsed().as_secs_f64());
    println!(
        "pipeline: {:.1} frames/s, end to end {}, dropped {}, safe commands {} of {}",
        summary.fps, summary.end_to_end, summary.dropped, summary.safe_commands, summary.commands
    );
    if let Some(path) = &a.csv {
        write_text(path, &rows, WriteMode::CreateNew)?;
    }
    if let Some(dir) = &a.out {
        let png = Path::new(dir).join("session.png");
        common::session::session_figure(Path::new(dir), &png)?;
        println!("wrote {} and {}", dir, png.display());
    }
    if a.json {
        println!("{}", m.table_json());
    }
    Ok(())
}

fn write_outputs(dir: &Path, r: &SimResult, tactile: &TactileParams) -> Result<(), Box<dyn std::error::Error>> {
    // Force and contact ratio over time.
    let t_end = r.frames.last().map_or(1.0, |f| f.time);
    let fmax = r.frames.iter().map(|f| f.force * 1e3).fold(10.0f64, f64::max) * 1.1;
    let mut c = Canvas::new(1100, 640, WHITE);
    let top = Axes { left: 80.0, top: 40.0, width: 980.0, height: 230.0, x: (0.0, t_end), y: (0.0, fmax) };
    top.draw(&mut c, "CONTACT FORCE", "TIME (S)", "MN");
    let force: Vec<(f64, f64)> = r.frames.iter().map(|f| (f.time, f.force * 1e3)).collect();
    top.polyline(&mut c, &force, CYCLE[1], 1.5, None);
    top.polyline(&mut c, &[(0.0, 100.0), (t_end, 100.0)], GREY, 1.0, Some((6.0, 4.0)));
    let bottom = Axes { left: 80.0, top: 340.0, width: 980.0, height: 230.0, x: (0.0, t_end), y: (0.0, 0.5) };
    bottom.draw(&mut c, "CONTACT RATIO DELTA", "TIME (S)", "DELTA");
    let truth: Vec<(f64, f64)> = r.frames.iter().map(|f| (f.time, f.true_ratio)).collect();
    let meas: Vec<(f64, f64)> = r.frames.iter().map(|f| (f.time, f.measured_ratio)).collect();
    bottom.polyline(&mut c, &truth, CYCLE[0], 1.5, None);
    bottom.polyline(&mut c, &meas, CYCLE[2], 1.0, None);
    bottom.polyline(&mut c, &[(0.0, 0.05), (t_end, 0.05)], GREY, 1.0, Some((6.0, 4.0)));
    bottom.legend(&mut c, 0, "TRUE", CYCLE[0], None);
    bottom.legend(&mut c, 1, "MEASURED (SEGMENTATION)", CYCLE[2], None);
    bottom.legend(&mut c, 2, "QUALITY THRESHOLD 0.05", GREY, Some((6.0, 4.0)));
    c.save(&dir.join("force_delta.png"))?;
    // En-face: frames down, A-lines across.
    let img: Array2<u8> = r.enface.mapv(|v| (v.clamp(0.0, 1.0) * 255.0) as u8);
    png::write_gray(dir.join("enface.png"), img.view(), WriteMode::CreateNew)?;
    // B-scans (polar) with the segmentation drawn: sheath red, tissue green, contact orange.
    for k in &r.kept {
        let pic = k.picture(tactile)?;
        png::write_rgb(dir.join(format!("bscan_{:04}.png", k.index)), pic.view(), WriteMode::CreateNew)?;
    }
    Ok(())
}
