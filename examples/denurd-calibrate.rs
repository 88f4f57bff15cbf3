//! Calibrates a reference sheath stack against a ruler, for internal pullbacks (thesis sec.
//! 2.5): the lens moves inside a fixed sheath, so every lens position needs its own sheath
//! reference, and the recording of those references has NURD of its own.
//!
//! ```text
//! # record a ruler stack with the simulator (or use your own recording, .npy or .tif)
//! cargo run --release -p oct-cli --bin oct-synth -- --kind catheter --style clinical --nurd strong \
//!     --internal-pullback --pullback-speed 2 --ruler --sheath-seed 7 --frames 200 \
//!     --alines 512 --depth 512 --out ruler.npy
//! cargo run --release --example denurd-calibrate -- --input ruler.npy --pitch 0.3 \
//!     --pullback-speed 2 --frame-rate 97.65625 --out stack/
//! ```
//! Entry `k` was recorded at lens position `start + k * speed / rate`. The ruler (a flat
//! plate with marks at `--pitch`) is traced below the sheath in every entry, and every
//! entry's rotation is solved for at once (`oct_denurd::reference`). Writes
//! `STACK_DIR/stack.npy` (the calibrated entries), `STACK_DIR/stack.json` (positions,
//! rotations, residuals, flags, the fitted ruler, the quality) and
//! `STACK_DIR/calibration.png`: the traced ruler of a few entries before and after, and every
//! entry's rotation and residual. Exit status 2 when the ruler is not found in enough
//! entries (nothing is written then). Use the stack with
//! `denurd --reference-stack STACK_DIR --pullback-speed MM_PER_S --frame-rate HZ`.

mod common;

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Parser;
use common::plot::{Axes, BLACK, CYCLE, Canvas, GREY, WHITE};
use ndarray::Array2;
use oct_core::NonFinitePolicy;
use oct_core::io::{self, WriteMode};
use oct_core::params::in_range;
use oct_denurd::Pullback;
use oct_denurd::reference::{Calibration, ReferenceStack, RulerModel};

#[derive(Parser, Debug)]
#[command(about = "Calibrate a reference sheath stack against a ruler (internal pullback)")]
struct Args {
    /// The ruler recording: a stream (.npy or .tif, [entries, A-lines, depth]).
    #[arg(long)]
    input: PathBuf,
    /// Pitch of the ruler's marks (mm).
    /// [range: 0.01 to 100]
    #[arg(long, value_parser = in_range::<f64>(0.01, 100.0))]
    pitch: f64,
    /// Output folder for the calibrated stack.
    #[arg(long)]
    out: PathBuf,
    /// Pullback speed of the recording (mm/s).
    /// [range: 0.001 to 200]
    #[arg(long, value_parser = in_range::<f64>(0.001, 200.0))]
    pullback_speed: f64,
    /// Frame rate of the recording (Hz).
    /// [range: 0.1 to 100000]
    #[arg(long, value_parser = in_range::<f64>(0.1, 100000.0))]
    frame_rate: f64,
    /// Lens position of the first entry (mm).
    /// [range: -1000 to 1000]
    #[arg(long, value_parser = in_range::<f64>(-1000.0, 1000.0), default_value_t = 0.0)]
    start: f64,
    /// Direction of the ruler's normal (degrees), if known: fixes the stack's absolute
    /// orientation (default: rotations centred on zero).
    /// [range: -360 to 360]
    #[arg(long, value_parser = in_range::<f64>(-360.0, 360.0))]
    normal_deg: Option<f64>,
    /// First depth sample to look for the ruler in (default: just below the sheath).
    /// [range: 0 to 16384]
    #[arg(long, value_parser = in_range::<usize>(0, 16384))]
    min_depth: Option<usize>,
    /// Least share of entries whose own ruler must calibrate them.
    /// [range: 0 to 1]
    #[arg(long, value_parser = in_range::<f64>(0.0, 1.0), default_value_t = 0.8)]
    min_quality: f64,
    /// Replace an existing stack in --out.
    #[arg(long)]
    overwrite: bool,
}

fn main() {
    match run(Args::parse()) {
        Ok(()) => {}
        Err(e) => {
            eprintln!("error: {e}");
            let ruler = matches!(e.downcast_ref::<oct_denurd::Error>(), Some(oct_denurd::Error::RulerNotFound { .. }));
            std::process::exit(if ruler { 2 } else { 1 });
        }
    }
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let pullback = Pullback::from_mm(args.start, args.pullback_speed, args.frame_rate)?;
    let mode = if args.overwrite { WriteMode::Overwrite } else { WriteMode::CreateNew };
    let outputs = ["stack.npy", "stack.json", "calibration.png"].map(|f| args.out.join(f));
    if let Some(p) = outputs.iter().find(|p| !args.overwrite && p.exists()) {
        return Err(format!("{} exists: pass --overwrite to replace it", p.display()).into());
    }
    let stream = io::read_stream(&args.input, NonFinitePolicy::Reject)?;
    let frames: Vec<Array2<f32>> = stream.frames().map(|f| f.to_owned()).collect();
    let positions: Vec<f64> = (0..frames.len()).map(|k| pullback.position(k)).collect();
    let (normal_rad, min_depth, min_quality) = (args.normal_deg.map(f64::to_radians), args.min_depth, args.min_quality);
    let model = RulerModel { normal_rad, min_depth, min_quality, ..RulerModel::new(args.pitch * 1e-3) };
    let t0 = Instant::now();
    let cal = ReferenceStack::calibrate(&frames, &positions, &model)?;
    let secs = t0.elapsed().as_secs_f64();
    let stack = &cal.stack;
    stack.save(&args.out, mode)?;
    picture(&cal, &frames, &args.out.join("calibration.png"))?;
    let rot: Vec<f64> = stack.entries().iter().map(|e| e.rotation_px).collect();
    let res: Vec<f64> = stack.entries().iter().filter(|e| e.calibrated).map(|e| e.residual_px).collect();
    let (lo, hi) = rot.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, &r| (a.0.min(r), a.1.max(r)));
    let ruler = stack.ruler().expect("calibrated");
    println!(
        "{} entries ({} x {}), {:.3} mm apart, calibrated in {secs:.2} s: quality {:.2} ({} of {} entries fit their own ruler)",
        stack.len(),
        stack.frame_shape().0,
        stack.frame_shape().1,
        pullback.speed_m_s * pullback.frame_period_s * 1e3,
        stack.quality(),
        stack.entries().iter().filter(|e| e.calibrated).count(),
        stack.len()
    );
    println!(
        "rotations {lo:+.2} .. {hi:+.2} A-lines; contour residual {:.2} px RMS (mean of calibrated entries); ruler at {:.1} px, normal {:.1} deg; searched below depth {}",
        res.iter().sum::<f64>() / res.len().max(1) as f64,
        ruler.distance_px - ruler.start_px,
        ruler.normal_rad.to_degrees(),
        cal.min_depth
    );
    println!("wrote {}/stack.npy, stack.json, calibration.png", args.out.display());
    Ok(())
}

/// The traced ruler of up to 6 entries before (raw) and after (rotated by the calibration),
/// with the fitted curve; and every entry's rotation and residual.
fn picture(cal: &Calibration, frames: &[Array2<f32>], path: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let stack = &cal.stack;
    let (n, depth) = stack.frame_shape();
    let mut c = Canvas::new(1500, 520, WHITE);
    let mut picks: Vec<usize> = (0..6).map(|j| j * (frames.len() - 1) / 5).collect();
    picks.dedup();
    let ruler = *stack.ruler().expect("calibrated");
    let yr = (depth as f64, 0.0);
    // Both panels are turned so that the fitted ruler's normal is in the middle.
    let m0 = ruler.normal_rad * n as f64 / std::f64::consts::TAU;
    let centre = |x: f64| (x - m0 + n as f64 / 2.0).rem_euclid(n as f64);
    for (panel, title) in [(0usize, "RULER AS RECORDED"), (1, "RULER AFTER CALIBRATION")] {
        let (left, x) = (70.0 + panel as f64 * 470.0, (0.0, n as f64));
        let ax = Axes { left, top: 40.0, width: 400.0, height: 420.0, x, y: yr };
        ax.draw(&mut c, title, "A-LINE (TURNED: RULER NORMAL AT THE CENTRE)", "DEPTH (PX)");
        for (j, &k) in picks.iter().enumerate() {
            let cont = &cal.contours[k];
            let shift = if panel == 1 { stack.entries()[k].rotation_px } else { 0.0 };
            let col = CYCLE[j % CYCLE.len()];
            for i in 0..n {
                if cont.strength[i] > 0.0 {
                    let x = centre(i as f64 + shift);
                    let (px, py) = ax.px(x, cont.depth[i] as f64);
                    c.disc(px, py, 1.2, col);
                }
            }
            ax.legend(&mut c, j, &format!("ENTRY {k}"), col, None);
        }
        if panel == 1 {
            let mut pts: Vec<(f64, f64)> =
                (0..n).filter_map(|m| ruler.depth_at(m as f64, n).map(|d| (centre(m as f64), d))).collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            ax.polyline(&mut c, &pts, BLACK, 1.0, None);
            ax.legend(&mut c, picks.len(), "FITTED RULER", BLACK, None);
        }
    }
    let e = stack.entries();
    let (lo, hi) =
        e.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, x| (a.0.min(x.rotation_px), a.1.max(x.rotation_px)));
    let rmax = e.iter().filter(|x| x.residual_px.is_finite()).map(|x| x.residual_px).fold(1.0, f64::max);
    let span = (hi - lo).max(1.0);
    let ax = Axes {
        left: 1030.0,
        top: 40.0,
        width: 430.0,
        height: 420.0,
        x: (0.0, (e.len().max(2) - 1) as f64),
        y: ((lo - 0.1 * span).min(0.0), (hi + 0.1 * span).max(rmax * 1.1)),
    };
    ax.draw(&mut c, "PER ENTRY", "ENTRY", "A-LINES / PX");
    let rot: Vec<(f64, f64)> = e.iter().enumerate().map(|(k, x)| (k as f64, x.rotation_px)).collect();
    ax.polyline(&mut c, &rot, CYCLE[0], 2.0, None);
    let res: Vec<(f64, f64)> = e
        .iter()
        .enumerate()
        .filter(|(_, x)| x.residual_px.is_finite())
        .map(|(k, x)| (k as f64, x.residual_px))
        .collect();
    ax.polyline(&mut c, &res, CYCLE[1], 1.5, None);
    for (k, x) in e.iter().enumerate() {
        if !x.calibrated {
            let (px, py) = ax.px(k as f64, x.rotation_px);
            c.disc(px, py, 3.0, GREY);
        }
    }
    ax.legend(&mut c, 0, "ROTATION (A-LINES)", CYCLE[0], None);
    ax.legend(&mut c, 1, "CONTOUR RESIDUAL (PX RMS)", CYCLE[1], None);
    ax.legend(&mut c, 2, "GREY DOT: NOT CALIBRATED BY ITS OWN RULER", GREY, None);
    c.text(70.0, 490.0, &format!("QUALITY {:.2}", stack.quality()), BLACK, 2);
    c.save(path)?;
    Ok(())
}
