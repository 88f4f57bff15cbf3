//! The thesis' scanning experiments in simulation: Table 4.2 (moving phantom, arm
//! translation, both; two stiffness levels; fixed 13 / 39 / 65 degrees vs adaptive),
//! Table 4.3 (force -> contact-ratio regression) and the speed sweep of fig. 4.15.
//!
//! ```text
//! cargo run --release --example scan-experiments              # all, plots in scan-experiments-out/
//! cargo run --release --example scan-experiments -- --quick   # fewer frames, for a smoke test
//! cargo run --release --example scan-experiments -- --grid    # the default controller over the grid, through the pipeline
//! cargo run --release --example scan-experiments -- --grid --direct   # ... through the simulator's own loop
//! ```

mod common;

use clap::Parser;
use common::plot::{Axes, BLACK, CYCLE, Canvas, WHITE};
use oct_acenet::SurfaceEncoder;
use oct_control::experiments::{self as exp, SWEEP_SPEEDS_MM_S};
use oct_control::grid::{self, CellResult, FORCE_TARGET_MN, Grid, GridCell, VISIBLE_TARGET};
use oct_control::{sim::Simulator, spec::ControllerSpec};
use oct_core::params::in_range;

#[derive(Parser)]
#[command(about = "Table 4.2, Table 4.3 and fig. 4.15 of the thesis, in simulation")]
struct Args {
    /// Frames per Table 4.2 run (650 in sec. 4.6.1).
    /// [range: 1 to 100000]
    #[arg(long, value_parser = in_range::<usize>(1, 100000), default_value_t = 650)]
    frames: usize,
    /// Frames per speed-sweep run (1000 in sec. 4.6.4).
    /// [range: 1 to 100000]
    #[arg(long, value_parser = in_range::<usize>(1, 100000), default_value_t = 1000)]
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
    /// Run the grid of docs/control.md (`oct_control::grid::Grid::report`) instead of the
    /// thesis' tables: per-cell CSV, a heat map and the worst cell.
    #[arg(long)]
    grid: bool,
    /// Grid: the tuning cells (seed 101) instead of the reported grid.
    #[arg(long)]
    tuning: bool,
    /// Grid: control rate (Hz), one frame of latency.
    /// [range: 0.5 to 1000]
    #[arg(long, value_parser = in_range::<f64>(0.5, 1000.0), default_value_t = 32.0)]
    rate: f64,
    /// Grid: controller (`tracking`, the default law; `thesis`; `fast32`; any name of
    /// `oct_control::spec`).
    #[arg(long, default_value = "tracking")]
    controller: ControllerSpec,
    /// Grid: the true surfaces in the loop instead of the classical segmentation.
    #[arg(long)]
    truth: bool,
    /// Grid: shortest simulated time per cell (s); every cell covers two motion cycles.
    /// [range: 0.1 to 36000]
    #[arg(long, value_parser = in_range::<f64>(0.1, 36000.0), default_value_t = 20.0)]
    min_seconds: f64,
    /// Grid: only cells up to this speed (mm/s).
    /// [range: 0 to 100]
    #[arg(long, value_parser = in_range::<f64>(0.0, 100.0))]
    max_speed: Option<f64>,
    /// Grid: the simulator's own loop (no NURD, no stabiliser; the reports before
    /// 2026-12-24) instead of the live pipeline, which runs by default (motor NURD,
    /// stabiliser, the classical encoder, threads in lock step). `--truth` implies it.
    #[arg(long)]
    direct: bool,
    /// Grid through the pipeline: which frame the encoder segments, `corrected` or `raw`
    /// (default: the pipeline's).
    #[arg(long)]
    segment: Option<oct_pipeline::Segment>,
}

fn main() {
    common::exit_on_error(real_main());
}

/// `--out`, which must not exist yet, or a fresh folder named after `default`.
fn out_dir(given: &Option<String>, default: &str) -> Result<std::path::PathBuf, Box<dyn std::error::Error>> {
    match given {
        Some(d) if std::path::Path::new(d).exists() => Err(format!("{d} exists; choose a new --out folder").into()),
        Some(d) => Ok(std::fs::create_dir_all(d).map(|_| d.into()).map_err(|e| format!("--out {d}: {e}"))?),
        None => Ok(oct_core::io::fresh_dir(default)?),
    }
}

fn real_main() -> Result<(), Box<dyn std::error::Error>> {
    let a = Args::parse();
    if a.grid {
        return run_grid(&a);
    }
    let (frames, sweep_frames) = if a.quick { (120, 160) } else { (a.frames, a.sweep_frames) };
    let out = out_dir(&a.out, "scan-experiments-out")?;
    let started = std::time::Instant::now();
    let table = exp::table_4_2(frames, a.seed)?;
    print!("{}{}", exp::table_4_2_markdown(&table, frames), exp::table_4_3_markdown(&table, a.seed));
    let sweep = exp::speed_sweep(sweep_frames, a.seed)?;
    print!("{}", exp::speed_sweep_markdown(&sweep, sweep_frames));
    let (speeds, curves) = (SWEEP_SPEEDS_MM_S, exp::sweep_curves(&sweep));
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

fn run_grid(a: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let (cells, seed) = if a.tuning { (Grid::tuning(), 101) } else { (Grid::report().cells(), a.seed) };
    let cells: Vec<GridCell> =
        cells.into_iter().filter(|c| a.max_speed.is_none_or(|v| c.speed <= v * 1e-3 + 1e-12)).collect();
    let out = out_dir(&a.out, "scan-grid-out")?;
    let started = std::time::Instant::now();
    // Perfect perception bypasses the pipeline, which always segments.
    let pipeline = !a.direct && !a.truth;
    let runs: Vec<CellResult> = {
        use rayon::prelude::*;
        let judge = |cell: &GridCell| -> Result<CellResult, oct_control::Error> {
            let mut enc = match a.truth {
                true => None,
                false => Some(Simulator::new(cell.config(a.rate, 1.0, seed))?.classical_encoder()?),
            };
            if pipeline {
                return grid::judge_cell_with(cell, a.controller, a.rate, a.min_seconds, seed, |config, ctrl| {
                    let rig = oct_pipeline::sim::SimRigParams::new(config);
                    let mut p = oct_pipeline::PipelineParams::default();
                    p.segment = a.segment.unwrap_or(p.segment);
                    let summary = oct_pipeline::sim::run_session(rig, ctrl, None, true, p).map_err(|e| {
                        oct_control::Error::InvalidParameter {
                            name: "pipeline",
                            value: cell.label(),
                            expected: e.to_string(),
                        }
                    })?;
                    Ok(summary.sim_metrics.expect("the simulated source has a truth"))
                });
            }
            let encoder = enc.as_mut().map(|e| e as &mut dyn SurfaceEncoder);
            grid::judge_cell(cell, a.controller, a.rate, a.min_seconds, seed, encoder)
        };
        let label = |c: &GridCell, e: oct_control::Error| format!("{}: {e}", c.label());
        if pipeline {
            // One cell at a time: each pipeline runs its own threads, and its stages use the
            // rayon pool, which a pipeline blocked inside a rayon task would starve.
            cells.iter().map(|c| judge(c).map_err(|e| label(c, e))).collect::<Result<_, _>>()?
        } else {
            cells.par_iter().map(|c| judge(c).map_err(|e| label(c, e))).collect::<Result<_, _>>()?
        }
    };
    let csv_path = out.join("grid.csv");
    oct_core::io::write_text(&csv_path, &grid::results_csv(&runs), oct_core::io::WriteMode::CreateNew)?;
    println!(
        "## Grid: {} cells, controller {}, encoder {}{}, {} Hz with one frame of latency, seed {seed}{}\n",
        runs.len(),
        a.controller.label(),
        if a.truth { "truth" } else { "classical" },
        if pipeline {
            format!(
                " through the pipeline (motor NURD, stabiliser, segmenting the {} frame)",
                match a.segment.unwrap_or_default() {
                    oct_pipeline::Segment::Corrected => "corrected",
                    oct_pipeline::Segment::Raw => "raw",
                }
            )
        } else {
            String::new()
        },
        a.rate,
        if a.tuning { " (tuning cells)" } else { "" }
    );
    print!("{}", grid::summary(&runs));
    let png = out.join("grid.png");
    heat_map(&runs, &Grid::report(), &png)?;
    println!("\nwrote {} and {} in {:.0} s", csv_path.display(), png.display(), started.elapsed().as_secs_f64());
    Ok(())
}

/// One panel per (drive, motion, translation) of [`Grid::panels`]; rows modulus x range,
/// columns speed; the colour is the visible rate (red below 0.8, green at the target), the
/// text the force.
fn heat_map(runs: &[CellResult], g: &Grid, path: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
    let (cw, ch) = (64.0, 22.0);
    let (pw, ph) = (150.0 + cw * g.speeds.len() as f64, 60.0 + ch * (g.moduli.len() * g.ranges.len()) as f64);
    let panels = g.panels(runs);
    let (ncol, nrow) = (4usize, panels.len().div_ceil(4));
    let mut c = Canvas::new((pw * ncol as f64 + 20.0) as usize, (ph * nrow as f64 + 70.0) as usize, WHITE);
    let title = "visible rate (colour) and mean force in mN (text) per cell; grey frame: beyond the drive's reach";
    c.text(10.0, 8.0, title, BLACK, 2);
    for (k, panel) in panels.iter().enumerate() {
        let (x0, y0) = (10.0 + pw * (k % ncol) as f64, 40.0 + ph * (k / ncol) as f64);
        c.text(x0, y0, &panel.title, BLACK, 1);
        for (j, &v) in g.speeds.iter().enumerate() {
            c.text(x0 + 130.0 + cw * j as f64, y0 + 14.0, &format!("{:.0}mm/s", v * 1e3), BLACK, 1);
        }
        for (row, (label, cells)) in panel.rows.iter().enumerate() {
            let y = y0 + 28.0 + ch * row as f64;
            c.text(x0, y + 6.0, label, BLACK, 1);
            for (j, r) in cells.iter().enumerate() {
                let Some(r) = r else { continue };
                let x = x0 + 126.0 + cw * j as f64;
                let vis = r.metrics.visible_rate;
                let t = ((vis - 0.8) / (VISIBLE_TARGET - 0.8)).clamp(0.0, 1.0);
                let mut col = [(230.0 - 150.0 * t) as u8, (90.0 + 130.0 * t) as u8, 90u8];
                if vis >= VISIBLE_TARGET && r.metrics.force_mean_mn > FORCE_TARGET_MN {
                    col = [240, 200, 60];
                }
                for yy in 0..(ch as i64 - 2) {
                    for xx in 0..(cw as i64 - 2) {
                        let edge = yy < 2 || xx < 2 || yy >= ch as i64 - 4 || xx >= cw as i64 - 4;
                        c.set(x as i64 + xx, y as i64 + yy, if edge && !r.reachable { [120; 3] } else { col });
                    }
                }
                c.text(x + 6.0, y + 6.0, &format!("{:.2}/{:.0}", vis, r.metrics.force_mean_mn), BLACK, 1);
            }
        }
    }
    let legend = "green: visible >= 0.95 at <= 50 mN; yellow: visible but pressing harder; red: visible < 0.8";
    c.text(10.0, ph * nrow as f64 + 46.0, legend, BLACK, 1);
    c.save(path)?;
    Ok(())
}
