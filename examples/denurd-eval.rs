//! Evaluation of the NURD stabiliser on semi-synthetic videos with known warps (thesis sec.
//! 2.7.1): the variants of `oct_denurd::eval::lockstep::variants` (no correction, the oracle
//! rotation, the default fusion and its ablations, and with `--set learned` or `all` the CNN
//! branches with the P1 / P2 / P3 gains of Table 2.2) run in lockstep on the same frames.
//!
//! ```text
//! cargo run --release --example denurd-eval                     # 5 scenes x 3 conditions x 501 frames
//! cargo run --release --example denurd-eval -- --frames 101 --scenes colon,tube --out eval
//! cargo run --release --example denurd-eval -- --source internal --styles phantom,clinical
//! ```
//! Prints the tables of `lockstep::report` (warp MSE, learned against classical, en-face
//! drift, sigma_3 / sigma_10 / sigma_17) and writes en-face pictures per video; with
//! `--source internal`, those of `eval::internal::report`. Deterministic for a seed.

mod common;

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use oct_core::display::DisplayMap;
use oct_core::io::{WriteMode, png};
use oct_core::params::in_range;
use oct_denurd::FusionParams;
use oct_denurd::eval::lockstep;
use oct_denurd::eval::videos::{CatheterRun, EvalVideo};

/// Which variants run (`--set`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Set {
    /// The classical estimators.
    Classical,
    /// The learned branches.
    Learned,
    /// Both.
    All,
}

/// Where the evaluation videos come from (`--source`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Source {
    /// The 2-D generator's scenes and conditions.
    Synth,
    /// The catheter simulator (--styles x --runs).
    Catheter,
    /// Internal pullbacks with reference stacks (--styles x --internal-runs).
    Internal,
}

#[derive(Parser, Debug)]
#[command(about = "Evaluate the classical NURD stabiliser on semi-synthetic videos")]
struct Args {
    /// Frames per video (the thesis: 501).
    /// [range: 2 to 100000]
    #[arg(long, value_parser = in_range::<usize>(2, 100000), default_value_t = 501)]
    frames: usize,
    /// A-lines per frame.
    /// [range: 8 to 16384]
    #[arg(long, value_parser = in_range::<usize>(8, 16384), default_value_t = 832)]
    alines: usize,
    /// Depth samples.
    /// [range: 8 to 16384]
    #[arg(long, value_parser = in_range::<usize>(8, 16384), default_value_t = 512)]
    depth: usize,
    /// Scene types, comma-separated: vascular, airway, digestive, tube, colon.
    #[arg(long, value_delimiter = ',', default_value = "vascular,airway,digestive,tube,colon")]
    scenes: Vec<String>,
    /// Conditions, comma-separated: noise, bright, pullback.
    #[arg(long, value_delimiter = ',', default_value = "noise,bright,pullback")]
    conditions: Vec<String>,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder for en-face pictures (default: a fresh `denurd-eval-out`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Variants: classical, learned or all.
    #[arg(long, value_enum, default_value_t = Set::All)]
    set: Set,
    /// Folder with `warp/` and `rotation/` model folders (default: the shipped weights).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Video source: synth (the 2-D generator: --scenes x --conditions), catheter (the
    /// catheter simulator: --styles x --runs) or internal (internal pullbacks with reference
    /// stacks: --styles x --internal-runs).
    #[arg(long, value_enum, default_value_t = Source::Synth)]
    source: Source,
    /// Catheter styles, comma-separated: random, phantom, clean, clinical.
    #[arg(long, value_delimiter = ',', default_value = "random,phantom,clean,clinical")]
    styles: Vec<String>,
    /// Catheter runs, comma-separated `SPEED:NURD` (mm/s; none, mild, strong, periodic,
    /// stick-slip).
    #[arg(long, value_delimiter = ',', default_value = "0:strong,1:strong,5:strong,20:strong,5:periodic,5:stick-slip")]
    runs: Vec<CatheterRun>,
    /// Internal pullbacks (`--source internal`), comma-separated `SPEED:NURD`: per --styles
    /// entry and run, a ruler recording is calibrated and a scan with the same sheath is
    /// stabilised three ways (first frame, uncalibrated stack, calibrated stack).
    #[arg(long, value_delimiter = ',', default_value = "2:strong,5:strong,2:periodic")]
    internal_runs: Vec<CatheterRun>,
    /// Internal pullbacks: length along the sheath over which its texture changes (mm).
    /// [range: 0.01 to 1000]
    #[arg(long, value_parser = in_range::<f64>(0.01, 1000.0), default_value_t = 1.5)]
    sheath_texture_mm: f64,
    /// Shift every frame in depth by a drift growing linearly to this many samples at the
    /// last frame (an optical path length drift), applied to any source.
    /// [range: -1000 to 1000]
    #[arg(long, value_parser = in_range::<f64>(-1000.0, 1000.0), default_value_t = 0.0)]
    depth_drift: f64,
}

fn videos(args: &Args) -> Result<Vec<EvalVideo>, Box<dyn std::error::Error>> {
    let (h, w, nf, seed) = (args.alines, args.depth, args.frames, args.seed);
    fn strs(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    let out = match args.source {
        Source::Synth => EvalVideo::synth_all(&strs(&args.scenes), &strs(&args.conditions), h, w, nf, seed)?,
        Source::Catheter => EvalVideo::catheter_all(&strs(&args.styles), &args.runs, h, w, nf, seed)?,
        Source::Internal => return Err("internal pullbacks are evaluated by their own path".into()),
    };
    let drift = args.depth_drift;
    Ok(if drift != 0.0 { out.into_iter().map(|v| v.with_depth_drift(drift, nf)).collect() } else { out })
}

fn main() {
    common::exit_on_error(run(Args::parse()));
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    if args.frames < 20 {
        return Err("--frames must be at least 20 (sigma_17 needs 17)".into());
    }
    if args.source == Source::Internal {
        return run_internal(&args);
    }
    let out = match &args.out {
        Some(d) => {
            std::fs::create_dir_all(d)?;
            d.clone()
        }
        None => oct_core::io::fresh_dir("denurd-eval-out")?,
    };
    let (classical, learned) = (args.set != Set::Learned, args.set != Set::Classical);
    let mut results = Vec::new();
    let t_all = Instant::now();
    for video in videos(&args)? {
        let methods = lockstep::variants(classical, learned, FusionParams::default(), args.weights.as_deref())?;
        let r = lockstep::run(video, methods)?;
        for v in &r.variants {
            if let Some(e) = &v.enface {
                let name = format!("enface_{}_{}_{}.png", r.scene, r.condition, v.name.replace(' ', "_"));
                png::write_mapped(out.join(name), e.view(), &DisplayMap::default(), WriteMode::Overwrite)?;
            }
        }
        eprintln!("{}/{}: {} frames in {:.1} s", r.scene, r.condition, r.frames, r.seconds);
        results.push(r);
    }
    print!("{}", lockstep::report(&results, args.frames));
    println!("\npictures in {}/; total {:.0} s", out.display(), t_all.elapsed().as_secs_f64());
    Ok(())
}

/// Internal pullbacks: a ruler recording per style and run, calibrated; a scan with the same
/// sheath, stabilised against the first frame, the uncalibrated stack and the calibrated
/// stack. Truth: the warps against the true beam angles; every method is scored after the
/// one rotation of the whole video that fits it best (a stabiliser aligned to frame 0, or to
/// a stack centred on zero, is right up to that rotation).
fn run_internal(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    use oct_denurd::eval::internal::{InternalParams, evaluate_internal};
    let nf = args.frames;
    let setup = InternalParams {
        alines: args.alines,
        depth: args.depth,
        frames: nf,
        seed: args.seed,
        sheath_texture_m: args.sheath_texture_mm * 1e-3,
    };
    let mut results = Vec::new();
    let t_all = Instant::now();
    for style in &args.styles {
        for run in &args.internal_runs {
            let t0 = Instant::now();
            results.push((format!("{style:<9} {:<11}", run.entry), evaluate_internal(style, run, &setup)?));
            let secs = t0.elapsed().as_secs_f64();
            eprintln!("{style}/{}: {nf} frames recorded, calibrated and scanned in {secs:.1} s", run.entry);
        }
    }
    print!("{}", oct_denurd::eval::internal::report(&results, nf));
    println!("\ntotal {:.0} s", t_all.elapsed().as_secs_f64());
    Ok(())
}
