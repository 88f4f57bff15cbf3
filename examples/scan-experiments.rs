//! The thesis' scanning experiments in simulation: Table 4.2 (moving phantom, arm
//! translation, both; two stiffness levels; fixed 13 / 39 / 65 degrees vs adaptive),
//! Table 4.3 (force -> contact-ratio regression) and the speed sweep of fig. 4.15.
//!
//! ```text
//! cargo run --release --example scan-experiments              # all, plots in scan-experiments-out/
//! cargo run --release --example scan-experiments -- --quick   # fewer frames, for a smoke test
//! ```

mod common;

use std::sync::Mutex;

use clap::Parser;
use common::plot::{Axes, CYCLE, Canvas, WHITE};
use oct_acenet::{PathSearchEncoder, PathSearchParams, SurfaceEncoder};
use oct_control::controller::{AdaptiveContact, AdaptiveParams, ContactController, FixedBending, SafetyLimits};
use oct_control::regression::regress;
use oct_control::scan::ScanParams;
use oct_control::sim::{Drive, Motion, SimConfig, SimMetrics, SimResult, Simulator, TissueParams};
use oct_robot_kinematics::contact::{SOFT_PHANTOM_MODULUS, STIFF_PHANTOM_MODULUS};

#[derive(Parser)]
#[command(about = "Table 4.2, Table 4.3 and fig. 4.15 of the thesis, in simulation")]
struct Args {
    /// Frames per Table 4.2 run (650 in sec. 4.6.1).
    #[arg(long, default_value_t = 650)]
    frames: usize,
    /// Frames per speed-sweep run (1000 in sec. 4.6.4).
    #[arg(long, default_value_t = 1000)]
    sweep_frames: usize,
    /// A quick smoke run (120 / 160 frames).
    #[arg(long)]
    quick: bool,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output folder for the plots (a fresh one by default).
    #[arg(long)]
    out: Option<String>,
}

#[derive(Clone, Copy, PartialEq)]
enum Method {
    Fixed(f64),
    Thesis,
    DistanceFf,
    Fast32,
}

impl Method {
    fn name(self) -> String {
        match self {
            Method::Fixed(d) => format!("Fix-{d:.0}°"),
            Method::Thesis => "Adaptive (eq. 4.6-4.9)".into(),
            Method::DistanceFf => "Adaptive, distance + FF".into(),
            Method::Fast32 => "Adaptive at 32 Hz, pressing gain".into(),
        }
    }
}

const SWEEP: [Method; 3] = [Method::Thesis, Method::DistanceFf, Method::Fast32];

#[derive(Clone)]
struct Job {
    key: (usize, usize, usize, usize),
    config: SimConfig,
    method: Method,
}

fn run(job: &Job) -> Result<SimResult, oct_control::Error> {
    let sim = Simulator::new(job.config.clone())?;
    let band = sim.sheath_band();
    let mut enc =
        PathSearchEncoder::new(PathSearchParams { sheath_band: Some(band), tissue_step: 16, ..Default::default() })?;
    let (limits, params) = match job.config.drive {
        Drive::Arm => (SafetyLimits::arm(), AdaptiveParams::arm()),
        Drive::Endoscope => (SafetyLimits::endoscope(), AdaptiveParams::endoscope()),
    };
    let mut ctrl: Box<dyn ContactController> = match job.method {
        Method::Fixed(d) => Box::new(FixedBending::new(d.to_radians(), limits)?),
        Method::Thesis => Box::new(AdaptiveContact::new(params, limits)?),
        Method::DistanceFf => Box::new(AdaptiveContact::new(AdaptiveParams::distance_feedforward(), limits)?),
        Method::Fast32 => {
            let p = match job.config.drive {
                Drive::Arm => AdaptiveParams::arm_32hz(),
                Drive::Endoscope => AdaptiveParams::endoscope_32hz(),
            };
            Box::new(AdaptiveContact::new(p, limits)?)
        }
    };
    let encoder: &mut dyn SurfaceEncoder = &mut enc;
    sim.run(ctrl.as_mut(), Some(encoder))
}

fn run_all(jobs: Vec<Job>) -> Vec<(Job, SimResult)> {
    let queue = Mutex::new(jobs.into_iter().enumerate().collect::<Vec<_>>());
    let done = Mutex::new(Vec::new());
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                loop {
                    let Some((i, job)) = queue.lock().unwrap().pop() else { break };
                    let r = run(&job).unwrap_or_else(|e| panic!("run failed: {e}"));
                    done.lock().unwrap().push((i, job, r));
                }
            });
        }
    });
    let mut v = done.into_inner().unwrap();
    v.sort_by_key(|(i, _, _)| *i);
    v.into_iter().map(|(_, j, r)| (j, r)).collect()
}

fn main() {
    if let Err(e) = real_main() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn real_main() -> Result<(), Box<dyn std::error::Error>> {
    let a = Args::parse();
    let (frames, sweep_frames) = if a.quick { (120, 160) } else { (a.frames, a.sweep_frames) };
    let out = match &a.out {
        Some(d) => {
            let p = std::path::PathBuf::from(d);
            if p.exists() {
                return Err(format!("{d} exists; choose a new --out folder").into());
            }
            std::fs::create_dir_all(&p)?;
            p
        }
        None => common::fresh_dir("scan-experiments-out")?,
    };
    let started = std::time::Instant::now();
    let stiffness = [("softer", SOFT_PHANTOM_MODULUS), ("stiffer", STIFF_PHANTOM_MODULUS)];
    let conditions = ["Moving phantom only", "Arm translation only", "Moving phantom + arm translation"];
    let methods = [
        Method::Fixed(13.0),
        Method::Fixed(39.0),
        Method::Fixed(65.0),
        Method::Thesis,
        Method::DistanceFf,
        Method::Fast32,
    ];
    let moving = Motion::Trapezoid { range: 0.012, speed: 0.0036, dwell: 0.0 };

    // Table 4.2.
    let mut jobs = Vec::new();
    for (si, &(_, e)) in stiffness.iter().enumerate() {
        for ci in 0..3 {
            for (mi, &m) in methods.iter().enumerate() {
                let motion = if ci == 1 { Motion::Static } else { moving };
                let fast = m == Method::Fast32;
                let mut cfg = SimConfig::thesis(
                    TissueParams::with_modulus(e, motion),
                    if fast { 4 * frames } else { frames },
                    a.seed,
                );
                if fast {
                    cfg.frame_rate = 32.0;
                    cfg.latency = 1.0 / 32.0;
                }
                if ci > 0 {
                    cfg.scan = Some(ScanParams::thesis(0.0));
                }
                if let Method::Fixed(d) = m {
                    cfg.initial_arm_bending = d.to_radians();
                }
                jobs.push(Job { key: (si, ci, mi, 0), config: cfg, method: m });
            }
        }
    }
    let table = run_all(jobs);
    println!(
        "## Table 4.2 (simulated): {:.2} s per run ({frames} frames at 8 Hz, 4x as many at 32 Hz), 3.6 mm/s over 12 mm (9 cycles/min), arm translation 13 mm at 1.13 mm/s, arm bending, classical segmentation in the loop\n",
        frames as f64 / 8.0
    );
    for (ci, cname) in conditions.iter().enumerate() {
        println!("### {cname}\n");
        println!(
            "| stiffness | method | F-mean (mN) | F-STD (mN) | visible rate | good quality rate | low force rate |"
        );
        println!("|---|---|---|---|---|---|---|");
        for (si, (sname, _)) in stiffness.iter().enumerate() {
            for (mi, m) in methods.iter().enumerate() {
                let (_, r) = table.iter().find(|(j, _)| j.key == (si, ci, mi, 0)).expect("every job ran");
                let x = r.metrics;
                println!(
                    "| {sname} | {} | {:.1} | {:.1} | {:.3} | {:.3} | {:.3} |",
                    m.name(),
                    x.force_mean_mn,
                    x.force_std_mn,
                    x.visible_rate,
                    x.good_quality_rate,
                    x.low_force_rate
                );
            }
        }
        println!();
    }

    // Table 4.3: regression on the runs' (force, measured contact ratio) pairs.
    println!("## Table 4.3 (simulated): force -> measured contact ratio, test RMSE on a seeded 70/15/15 split\n");
    println!("| data set | stiffness | samples | log | polynomial | NN-8 |");
    println!("|---|---|---|---|---|---|");
    for (set, pick) in [
        (
            "fixed bending (13°, 39°)",
            &(|m: Method| matches!(m, Method::Fixed(d) if d < 50.0)) as &dyn Fn(Method) -> bool,
        ),
        ("closed loop", &|m: Method| m == Method::Thesis),
        ("mixed", &|m: Method| matches!(m, Method::Fixed(d) if d < 50.0) || m == Method::Thesis),
    ] {
        for (si, (sname, _)) in stiffness.iter().enumerate() {
            let (mut f, mut d) = (Vec::new(), Vec::new());
            for (j, r) in &table {
                if j.key.0 == si && pick(j.method) {
                    for fr in &r.frames {
                        f.push(fr.force);
                        d.push(fr.measured_ratio);
                    }
                }
            }
            match regress(&f, &d, a.seed) {
                Ok(rep) => println!(
                    "| {set} | {sname} | {} | {:.4} | {:.4} | {:.4} |",
                    f.len(),
                    rep.log.1.rmse_test,
                    rep.polynomial.1.rmse_test,
                    rep.network.1.rmse_test
                ),
                Err(e) => println!("| {set} | {sname} | {} | - | - | - ({e}) |", f.len()),
            }
        }
    }
    println!();

    // Fig. 4.15: speed sweep over 30 mm with the endoscope bending.
    let speeds = [3.6, 7.2, 10.8, 14.4, 18.0];
    let mut jobs = Vec::new();
    for (si, &(_, e)) in stiffness.iter().enumerate() {
        for tr in 0..2 {
            for (vi, &v) in speeds.iter().enumerate() {
                for (mi, m) in SWEEP.into_iter().enumerate() {
                    let motion = Motion::Trapezoid { range: 0.030, speed: v * 1e-3, dwell: 0.0 };
                    let fast = m == Method::Fast32;
                    let frames = if fast { 4 * sweep_frames } else { sweep_frames };
                    let mut cfg = SimConfig::thesis(TissueParams::with_modulus(e, motion), frames, a.seed);
                    if fast {
                        cfg.frame_rate = 32.0;
                        cfg.latency = 1.0 / 32.0;
                    }
                    cfg.drive = Drive::Endoscope;
                    if tr == 1 {
                        cfg.scan = Some(ScanParams::thesis(0.0));
                    }
                    jobs.push(Job { key: (si, tr, vi, mi), config: cfg, method: m });
                }
            }
        }
    }
    let sweep = run_all(jobs);
    println!(
        "## Fig. 4.15 (simulated): speed sweep over 30 mm, endoscope bending, 125 s per run ({sweep_frames} frames at 8 Hz)\n"
    );
    println!(
        "| stiffness | arm translation | method | speed (mm/s) | F-mean (mN) | F-STD (mN) | visible rate | good quality rate |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let mut curves: Vec<(String, Vec<SimMetrics>)> = Vec::new();
    for (si, (sname, _)) in stiffness.iter().enumerate() {
        for tr in 0..2 {
            for (mi, m) in SWEEP.into_iter().enumerate() {
                let mut ms = Vec::new();
                for (vi, &v) in speeds.iter().enumerate() {
                    let (_, r) = sweep.iter().find(|(j, _)| j.key == (si, tr, vi, mi)).expect("every job ran");
                    let x = r.metrics;
                    println!(
                        "| {sname} | {} | {} | {v:.1} | {:.1} | {:.1} | {:.3} | {:.3} |",
                        if tr == 1 { "on" } else { "off" },
                        m.name(),
                        x.force_mean_mn,
                        x.force_std_mn,
                        x.visible_rate,
                        x.good_quality_rate
                    );
                    ms.push(x);
                }
                let label = ["8 HZ", "8 HZ DIST+FF", "32 HZ"][mi];
                curves.push((format!("{} {}{}", sname.to_uppercase(), label, if tr == 1 { " +TA" } else { "" }), ms));
            }
        }
    }
    // Plot: visible rate and force against speed.
    let mut c = Canvas::new(1200, 520, WHITE);
    let left = Axes { left: 80.0, top: 50.0, width: 480.0, height: 380.0, x: (0.0, 20.0), y: (0.0, 1.0) };
    left.draw(&mut c, "VISIBLE RATE", "TISSUE SPEED (MM/S)", "RATE");
    let fmax = curves.iter().flat_map(|(_, m)| m.iter().map(|x| x.force_mean_mn)).fold(50.0f64, f64::max) * 1.1;
    let right = Axes { left: 680.0, top: 50.0, width: 480.0, height: 380.0, x: (0.0, 20.0), y: (0.0, fmax) };
    right.draw(&mut c, "MEAN FORCE", "TISSUE SPEED (MM/S)", "MN");
    for (k, (name, ms)) in curves.iter().enumerate() {
        let col = CYCLE[k % CYCLE.len()];
        let dash = if k >= CYCLE.len() { Some((6.0, 4.0)) } else { None };
        let vis: Vec<(f64, f64)> = speeds.iter().zip(ms).map(|(&v, m)| (v, m.visible_rate)).collect();
        let frc: Vec<(f64, f64)> = speeds.iter().zip(ms).map(|(&v, m)| (v, m.force_mean_mn)).collect();
        left.polyline(&mut c, &vis, col, 2.0, dash);
        right.polyline(&mut c, &frc, col, 2.0, dash);
        for &(x, y) in &vis {
            let (px, py) = left.px(x, y);
            c.disc(px, py, 3.0, col);
        }
        right.legend(&mut c, k, name, col, dash);
    }
    let plot = out.join("speed_sweep.png");
    c.save(&plot)?;
    println!("wrote {}; total {:.0} s", plot.display(), started.elapsed().as_secs_f64());
    Ok(())
}
