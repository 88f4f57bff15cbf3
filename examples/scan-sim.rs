//! Closed-loop contact scanning of a moving soft phantom, in simulation: B-scans are
//! synthesised from the geometry, segmented, turned into tactile feedback, and the
//! contact controller bends the OCT arm (or the endoscope) to follow the tissue.
//!
//! ```text
//! cargo run --release --example scan-sim -- --controller adaptive --tissue-speed 3.6 \
//!     --tissue-range 12 --tissue-modulus 569.2 --arm-translation off --frames 650 --seed 1 --json
//! cargo run --release --example scan-sim -- --controller fixed --bend-deg 65 --out scan-sim-out
//! ```

mod common;

use std::path::Path;

use clap::Parser;
use common::plot::{Axes, CYCLE, Canvas, GREY, WHITE};
use ndarray::Array2;
use oct_acenet::SurfaceEncoder;
use oct_control::controller::{
    AdaptiveContact, AdaptiveParams, ContactController, FixedBending, SafetyLimits, TrackingParams,
};
use oct_control::scan::ScanParams;
use oct_control::sim::{Drive, Motion, SimConfig, SimResult, Simulator, TissueParams};
use oct_control::tactile::TactileParams;
use oct_core::io::{WriteMode, png};

/// `--controller`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum ControllerArg {
    /// The adaptive contact controller (its law set by `--variant`).
    Adaptive,
    /// Open-loop bending.
    Fixed,
}

/// `--variant` of the adaptive controller.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Variant {
    /// Kalman tissue and stiffness estimation with feed-forward (the default).
    Tracking,
    /// Eq. 4.6 - 4.9 at 8 Hz.
    Thesis,
    /// The thesis' law at 32 Hz with a contact-side gain.
    Fast32,
    /// Distance-form error.
    Distance,
    /// Distance form + tissue-velocity feed-forward.
    DistanceFf,
}

/// `--motion` of the tissue.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum MotionArg {
    /// The thesis' stage.
    Trapezoid,
    /// Breathing-like.
    Sinusoid,
}

/// `--drive`: which bending the controller drives.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum DriveArg {
    /// The OCT arm.
    Arm,
    /// The endoscope.
    Endoscope,
}

/// On or off.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum OnOff {
    /// On.
    On,
    /// Off.
    Off,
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
    /// `adaptive` (eq. 4.6 - 4.9) or `fixed` (open-loop bending).
    #[arg(long, value_enum, default_value_t = ControllerArg::Adaptive)]
    controller: ControllerArg,
    /// Fixed arm bending for `--controller fixed` (degrees).
    #[arg(long, default_value_t = 39.0)]
    bend_deg: f64,
    /// Tissue ramp speed (mm/s).
    #[arg(long, default_value_t = 3.6)]
    tissue_speed: f64,
    /// Tissue motion range, peak to peak (mm).
    #[arg(long, default_value_t = 12.0)]
    tissue_range: f64,
    /// Tissue Young's modulus (kPa): 26.25 (softer) or 569.2 (stiffer) in the thesis.
    #[arg(long, default_value_t = 26.25)]
    tissue_modulus: f64,
    /// `trapezoid` (the thesis' stage) or `sinusoid`.
    #[arg(long, value_enum, default_value_t = MotionArg::Trapezoid)]
    motion: MotionArg,
    /// Arm translation scan (13 mm at 1.13 mm/s): on or off.
    #[arg(long, value_enum, default_value_t = OnOff::Off)]
    arm_translation: OnOff,
    /// Which bending the controller drives: `arm` or `endoscope`.
    #[arg(long, value_enum, default_value_t = DriveArg::Arm)]
    drive: DriveArg,
    /// Adaptive controller variant: `tracking` (the default: Kalman tissue and stiffness
    /// estimation with feed-forward), `thesis` (eq. 4.6 - 4.9 at 8 Hz), `fast32` (the
    /// thesis' law at 32 Hz with a contact-side gain), `distance` (distance-form error) or
    /// `distance-ff` (distance form + tissue-velocity feed-forward).
    #[arg(long, value_enum, default_value_t = Variant::Tracking)]
    variant: Variant,

    /// Tracking law: closed-loop time constant in periods plus latency.
    #[arg(long)]
    time_constant: Option<f64>,
    /// Tracking law: contact ratio to keep.
    #[arg(long)]
    target_ratio: Option<f64>,
    /// Tracking law: integral gain.
    #[arg(long)]
    ki: Option<f64>,
    /// Tracking law: the estimator's acceleration noise (m^2/s^3).
    #[arg(long)]
    accel_noise: Option<f64>,
    /// Tracking law: force cap on the target (mN).
    #[arg(long)]
    max_force: Option<f64>,
    /// Tracking law: the estimator's contact-position noise floor (um).
    #[arg(long)]
    contact_noise: Option<f64>,
    /// Tracking law: share of the estimated tissue velocity fed forward.
    #[arg(long)]
    feedforward: Option<f64>,
    /// Tracking law: speed (mm/s) above which a miss against the motion is a reversal at once.
    #[arg(long)]
    reversal_speed: Option<f64>,
    /// Tracking law: model-predictive horizon in periods (0 = the proportional law).
    #[arg(long)]
    horizon: Option<usize>,
    /// Tracking law: model-predictive smoothing weight.
    #[arg(long)]
    smoothing: Option<f64>,
    /// Tracking law: the estimator's initial contact scale kappa (N).
    #[arg(long)]
    initial_scale: Option<f64>,
    /// Tracking law: relative std of kappa below which the force cap applies.
    #[arg(long)]
    confident_scale: Option<f64>,
    /// Tracking law: the estimator's manoeuvre gate (normalised innovation squared).
    #[arg(long)]
    maneuver_gate: Option<f64>,
    /// Override K_p of eq. 4.7 (rad/s per unit error).
    #[arg(long)]
    kp: Option<f64>,
    /// Override K_d of eq. 4.7.
    #[arg(long)]
    kd: Option<f64>,
    /// Override the leakage alpha of eq. 4.9.
    #[arg(long)]
    leak: Option<f64>,
    /// Override the contact ratio that c_t = 1 stands for.
    #[arg(long)]
    target_scale: Option<f64>,
    /// Override the gain multiplier while pressing too hard.
    #[arg(long)]
    pressing_gain: Option<f64>,
    /// Override the error beyond which the pressing gain applies.
    #[arg(long)]
    pressing_margin: Option<f64>,
    /// Override the controller's quality threshold delta_s (eq. 4.8).
    #[arg(long)]
    quality_threshold: Option<f64>,
    /// Override mu of eq. 4.6.
    #[arg(long)]
    mu: Option<f64>,
    /// Control / OCT processing rate (Hz); 8 in the thesis, 32 for `--variant fast32`.
    #[arg(long)]
    rate: Option<f64>,
    /// Processing latency (s); one frame at 8 Hz by default.
    #[arg(long)]
    latency: Option<f64>,
    /// Frames (at the control rate).
    #[arg(long, default_value_t = 650)]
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
    /// Write plots, the en-face image and B-scans here (must not exist).
    #[arg(long)]
    out: Option<String>,
}

fn main() {
    if let Err(e) = run(Args::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run(a: Args) -> Result<(), Box<dyn std::error::Error>> {
    // Outputs are checked before minutes of simulation, not after.
    if let Some(path) = &a.csv {
        let p = Path::new(path);
        if p.exists() {
            return Err(format!("--csv {path}: exists; choose another file").into());
        }
        if let Some(parent) = p.parent().filter(|q| !q.as_os_str().is_empty())
            && !parent.is_dir()
        {
            return Err(format!("--csv {path}: the folder {} does not exist", parent.display()).into());
        }
    }
    if let Some(dir) = &a.out
        && Path::new(dir).exists()
    {
        return Err(format!("--out {dir}: exists; choose a new folder").into());
    }
    if a.frames == 0 || a.frames > oct_control::sim::MAX_FRAMES {
        return Err(format!(
            "--frames {}: 1 to {} (3.5 h of scanning at 8 Hz per run)",
            a.frames,
            oct_control::sim::MAX_FRAMES
        )
        .into());
    }
    let motion = match a.motion {
        MotionArg::Trapezoid => {
            Motion::Trapezoid { range: a.tissue_range * 1e-3, speed: a.tissue_speed * 1e-3, dwell: 0.0 }
        }
        MotionArg::Sinusoid => Motion::Sinusoid { range: a.tissue_range * 1e-3, speed: a.tissue_speed * 1e-3 },
    };
    let motion = if a.tissue_speed == 0.0 || a.tissue_range == 0.0 { Motion::Static } else { motion };
    let tissue = TissueParams::with_modulus(a.tissue_modulus * 1e3, motion);
    let mut config = SimConfig::thesis(tissue, a.frames, a.seed);
    config.drive = match a.drive {
        DriveArg::Arm => Drive::Arm,
        DriveArg::Endoscope => Drive::Endoscope,
    };
    config.scan = match a.arm_translation {
        OnOff::On => Some(ScanParams::thesis(0.0)),
        OnOff::Off => None,
    };
    let rate = a.rate.unwrap_or(if matches!(a.variant, Variant::Fast32 | Variant::Tracking) { 32.0 } else { 8.0 });
    config.frame_rate = rate;
    config.latency = a.latency.unwrap_or(1.0 / rate);
    config.keep_frames = (0..4).map(|k| k * a.frames / 4 + a.frames / 8).collect();
    let (limits, params) = (SafetyLimits::for_drive(config.drive), AdaptiveParams::for_drive(config.drive));
    let mut controller: Box<dyn ContactController> = match a.controller {
        ControllerArg::Adaptive if a.variant == Variant::Tracking => {
            let mut p = TrackingParams::stras(config.latency);
            p.time_constant_periods = a.time_constant.unwrap_or(p.time_constant_periods);
            p.target_ratio = a.target_ratio.unwrap_or(p.target_ratio);
            p.max_force = a.max_force.map_or(p.max_force, |f| f * 1e-3);
            p.integral_gain = a.ki.unwrap_or(p.integral_gain);
            p.estimator.accel_noise = a.accel_noise.unwrap_or(p.estimator.accel_noise);
            p.estimator.contact_noise = a.contact_noise.map_or(p.estimator.contact_noise, |v| v * 1e-6);
            p.feedforward = a.feedforward.unwrap_or(p.feedforward);
            p.estimator.reversal_speed = a.reversal_speed.map_or(p.estimator.reversal_speed, |v| v * 1e-3);
            p.horizon = a.horizon.unwrap_or(p.horizon);
            p.smoothing = a.smoothing.unwrap_or(p.smoothing);
            p.estimator.initial_scale = a.initial_scale.unwrap_or(p.estimator.initial_scale);
            p.confident_scale = a.confident_scale.unwrap_or(p.confident_scale);
            p.estimator.maneuver_gate = a.maneuver_gate.unwrap_or(p.estimator.maneuver_gate);
            Box::new(AdaptiveContact::tracking(p, limits)?)
        }
        ControllerArg::Adaptive => {
            let base = match a.variant {
                Variant::Thesis | Variant::Tracking => params,
                Variant::Fast32 => AdaptiveParams::for_drive_32hz(config.drive),
                Variant::Distance => AdaptiveParams { feedforward: false, ..AdaptiveParams::distance_feedforward() },
                Variant::DistanceFf => AdaptiveParams::distance_feedforward(),
            };
            let params = base;
            let p = AdaptiveParams {
                kp: a.kp.unwrap_or(params.kp),
                kd: a.kd.unwrap_or(params.kd),
                leak: a.leak.unwrap_or(params.leak),
                mu: a.mu.unwrap_or(params.mu),
                pressing_gain: a.pressing_gain.unwrap_or(params.pressing_gain),
                pressing_margin: a.pressing_margin.unwrap_or(params.pressing_margin),
                quality_threshold: a.quality_threshold.unwrap_or(params.quality_threshold),
                target_scale: a.target_scale.unwrap_or(params.target_scale),
                ..params
            };
            Box::new(AdaptiveContact::new(p, limits)?)
        }
        ControllerArg::Fixed => {
            if config.drive != Drive::Arm {
                return Err("--controller fixed bends the arm; use --drive arm".into());
            }
            config.initial_arm_bending = a.bend_deg.to_radians();
            Box::new(FixedBending::new(a.bend_deg.to_radians(), limits)?)
        }
    };
    // The shipped OCT ACE-Net calls the tissue layer `mucosa`: the tactile reading follows.
    if a.encoder == EncoderArg::Acenet {
        config.tactile = Some(TactileParams { tissue_object: "mucosa".into(), ..config.default_tactile() });
    }
    let sim = Simulator::new(config.clone())?;
    let mut classical = sim.classical_encoder()?;
    let mut acenet = oct_acenet::AceNetEncoder::shipped(oct_acenet::data::Task::Oct)?;
    let encoder: Option<&mut dyn SurfaceEncoder> = match a.encoder {
        EncoderArg::Classical => Some(&mut classical),
        EncoderArg::Truth => None,
        EncoderArg::Acenet => {
            eprintln!(
                "note: the shipped OCT ACE-Net was trained on the 2.5 mm-range catheter scenes (sheath at 0.4 - 0.5 mm); \
                 the simulated probe (sheath radius 1.75 mm, 5.75 mm range) lies outside what it has seen"
            );
            Some(&mut acenet)
        }
    };
    let started = std::time::Instant::now();
    let result = sim.run(controller.as_mut(), encoder)?;
    let m = result.metrics;
    println!(
        "{} controller ({}), {} drive, tissue {:.2} mm/s over {:.1} mm ({:.1} cycles/min), {:.2} kPa, translation {}, {} frames, encoder {}",
        common::cli_name(&a.controller),
        if a.controller == ControllerArg::Fixed {
            format!("{:.0} deg", a.bend_deg)
        } else {
            common::cli_name(&a.variant)
        },
        common::cli_name(&a.drive),
        a.tissue_speed,
        a.tissue_range,
        motion.cycles_per_minute(),
        a.tissue_modulus,
        common::cli_name(&a.arm_translation),
        a.frames,
        common::cli_name(&a.encoder)
    );
    println!(
        "visible {:.3}  good quality {:.3}  force {:.1} +- {:.1} mN  low force {:.3}  (perceived visible {:.3}, contact-ratio RMSE {:.4})",
        m.visible_rate,
        m.good_quality_rate,
        m.force_mean_mn,
        m.force_std_mn,
        m.low_force_rate,
        m.perceived_visible_rate,
        m.ratio_rmse
    );
    println!(
        "time per frame: perception + control {:.1} us, rendering + segmentation {:.2} ms; run {:.1} s",
        m.control_us,
        m.perception_ms,
        started.elapsed().as_secs_f64()
    );
    if let Some(path) = &a.csv {
        if Path::new(path).exists() {
            return Err(format!("{path} exists; choose another --csv file").into());
        }
        let text = result.frames_csv();
        std::fs::write(path, text)?;
    }
    if let Some(dir) = &a.out {
        let dir = Path::new(dir);
        if dir.exists() {
            return Err(format!("{} exists; choose a new --out folder", dir.display()).into());
        }
        std::fs::create_dir_all(dir)?;
        write_outputs(dir, &result, &config.tactile_params())?;
        println!("wrote {}", dir.display());
    }
    if a.json {
        println!(
            "{{\"visible_rate\": {:.4}, \"good_quality_rate\": {:.4}, \"force_mean_mN\": {:.3}, \"force_std_mN\": {:.3}, \"low_force_rate\": {:.4}}}",
            m.visible_rate, m.good_quality_rate, m.force_mean_mn, m.force_std_mn, m.low_force_rate
        );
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
    let e = &r.enface;
    let img: Array2<u8> = e.mapv(|v| (v.clamp(0.0, 1.0) * 255.0) as u8);
    png::write_gray(dir.join("enface.png"), img.view(), WriteMode::CreateNew)?;
    // B-scans (polar) with the segmentation drawn: sheath red, tissue green, contact orange.
    for k in &r.kept {
        let pic = k.picture(tactile)?;
        png::write_rgb(dir.join(format!("bscan_{:04}.png", k.index)), pic.view(), WriteMode::CreateNew)?;
    }
    Ok(())
}
