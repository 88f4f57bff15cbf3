//! Evaluation of the classical NURD stabiliser on semi-synthetic videos (thesis sec. 2.7.1).
//!
//! ```text
//! cargo run --release --example denurd-eval                     # 5 scenes x 3 conditions x 501 frames
//! cargo run --release --example denurd-eval -- --frames 101 --scenes colon,tube --out eval
//! ```
//! For every scene type (vascular-, airway-, digestive-like, rectangular phantom tube, colon
//! phantom) and condition (noise; noise + bright A-lines; evolving pullback) it generates a
//! video with known warps, runs several stabiliser variants on the same frames in lockstep
//! and prints: warp MSE mean +- std (px^2, vs truth, frames 1..N) like Table 2.2, with the
//! first- and last-100-frame means to show drift; sigma_3 / sigma_10 / sigma_17 before and
//! after like Table 2.3; and writes en-face pictures (raw and fused) per video.
//! Variants: none (P = 0), best single rotation per frame (oracle: the mean of the true warp,
//! i.e. what any rotation-only method could at best reach), fusion (default: eq. 2.10 as
//! printed, kp 0.85, ki 1e-4, adaptive gain), mean-pull fusion (the filter on the mean
//! only), warp only (kp = 1, ki = 0), rotation only (kp = 0). Deterministic for a seed.
//!
//! `--set learned` (or `all`, the default) adds the learned branches (shipped weights, or
//! `--weights DIR` with `warp/` and `rotation/`): CNN fusion with the P1 / P2 / P3 gains of
//! Table 2.2 (kp 0.55 / 0.85 / 0.95, ki 1e-3 / 1e-4 / 1e-5), branch A only (CNN warp + sheath
//! FFT rotation, P2) and branch B only (graph search + CNN rotation, P2), and prints a
//! second table: CNN fusion against graph-search fusion per video.

mod common;

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use ndarray::{Array2, Axis};
use oct_core::WarpVector;
use oct_core::display::DisplayMap;
use oct_core::io::{WriteMode, png};
use oct_core::metrics::StackStdStream;
use oct_denurd::eval::WarpScore;
use oct_denurd::eval::ablations;
use oct_denurd::eval::videos::{CatheterRun, EvalVideo};
use oct_denurd::{FusionParams, Stabilizer};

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
    #[arg(long, default_value_t = 501)]
    frames: usize,
    /// A-lines per frame.
    #[arg(long, default_value_t = 832)]
    alines: usize,
    /// Depth samples.
    #[arg(long, default_value_t = 512)]
    depth: usize,
    /// Scene types, comma-separated: vascular, airway, digestive, tube, colon.
    #[arg(long, default_value = "vascular,airway,digestive,tube,colon")]
    scenes: String,
    /// Conditions, comma-separated: noise, bright, pullback.
    #[arg(long, default_value = "noise,bright,pullback")]
    conditions: String,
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
    #[arg(long, default_value = "random,phantom,clean,clinical")]
    styles: String,
    /// Catheter runs, comma-separated `SPEED:NURD` (mm/s; none, mild, strong, periodic,
    /// stick-slip).
    #[arg(long, default_value = "0:strong,1:strong,5:strong,20:strong,5:periodic,5:stick-slip")]
    runs: String,
    /// Internal pullbacks (`--source internal`), comma-separated `SPEED:NURD`: per --styles
    /// entry and run, a ruler recording is calibrated and a scan with the same sheath is
    /// stabilised three ways (first frame, uncalibrated stack, calibrated stack).
    #[arg(long, default_value = "2:strong,5:strong,2:periodic")]
    internal_runs: String,
    /// Internal pullbacks: length along the sheath over which its texture changes (mm).
    #[arg(long, default_value_t = 1.5)]
    sheath_texture_mm: f64,
    /// Shift every frame in depth by a drift growing linearly to this many samples at the
    /// last frame (an optical path length drift), applied to any source.
    #[arg(long, default_value_t = 0.0)]
    depth_drift: f64,
}

fn videos(args: &Args) -> Result<Vec<EvalVideo>, Box<dyn std::error::Error>> {
    let (h, w, nf) = (args.alines, args.depth, args.frames);
    let mut out = match args.source {
        Source::Synth => {
            let scenes: Vec<&str> = args.scenes.split(',').collect();
            let conditions: Vec<&str> = args.conditions.split(',').collect();
            EvalVideo::synth_all(&scenes, &conditions, h, w, nf, args.seed)?
        }
        Source::Catheter => {
            let mut out = Vec::new();
            for style in args.styles.split(',') {
                for run in args.runs.split(',') {
                    let run: CatheterRun = run.parse().map_err(|e| format!("--runs: {e}"))?;
                    out.push(EvalVideo::catheter(style, &run, h, w, nf, args.seed)?);
                }
            }
            out
        }
        Source::Internal => return Err("internal pullbacks are evaluated by their own path".into()),
    };
    if args.depth_drift != 0.0 {
        out = out.into_iter().map(|v| v.with_depth_drift(args.depth_drift, nf)).collect();
    }
    Ok(out)
}

struct Variant {
    name: &'static str,
    stab: Option<Stabilizer>,
    /// Warp MSE and group-rotation error per frame (the latter's drift is the en-face drift).
    score: WarpScore,
    sigma: Option<[StackStdStream; 3]>,
    enface: Option<Array2<f32>>,
}

fn sigmas(start: usize, end: usize) -> [StackStdStream; 3] {
    [3, 10, 17].map(|n| StackStdStream::new(n, start, end, 2).expect("valid band"))
}

fn main() {
    if let Err(e) = run(Args::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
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
    let (h, w, nf) = (args.alines, args.depth, args.frames);
    let (classical, learned) = match args.set {
        Set::Classical => (true, false),
        Set::Learned => (false, true),
        Set::All => (true, true),
    };
    let mut names: Vec<&'static str> = Vec::new();
    let mut versus = Vec::new();
    let mut mse_rows = Vec::new();
    let mut sigma_rows = Vec::new();
    let mut drift_rows = Vec::new();
    let t_all = Instant::now();
    for video in videos(&args)? {
        let EvalVideo { scene, condition, band, frames: video, .. } = video;
        let (scene_name, cond) = (scene.as_str(), condition.as_str());
        {
            // Sigma and en-face are tracked for a few variants only (memory and time).
            let sigma_of = ["none", "fusion", "warp only", "rotation only", "CNN fusion P2"];
            let enface_of = ["none", "fusion", "CNN fusion P2"];
            let variant = |name: &'static str, stab: Option<Stabilizer>| Variant {
                name,
                stab,
                score: WarpScore::default(),
                sigma: sigma_of.contains(&name).then(|| sigmas(band, w)),
                enface: enface_of.contains(&name).then(|| Array2::zeros((h, nf))),
            };
            let fusion = FusionParams::default();
            let mut variants = vec![variant("none", None)];
            if classical {
                let mut list = ablations::classical(fusion)?.into_iter();
                let (name, stab) = list.next().expect("the default comes first");
                variants.push(variant(name, Some(stab)));
                variants.push(variant("oracle rotation", None));
                variants.extend(list.map(|(n, s)| variant(n, Some(s))));
            } else {
                variants.push(variant("fusion", Some(Stabilizer::builder().fusion(fusion).build()?)));
            }
            if learned {
                let list = ablations::learned(fusion, args.weights.as_deref())?;
                variants.extend(list.into_iter().map(|(n, s)| variant(n, Some(s))));
            }
            if names.is_empty() {
                names = variants.iter().map(|v| v.name).collect();
            }
            let t0 = Instant::now();
            for (k, frame) in video.enumerate() {
                let (raw, truth) = frame?;
                for v in variants.iter_mut() {
                    let (est, corrected) = match (&mut v.stab, v.name) {
                        (Some(s), _) => {
                            let c = s.push(raw.view())?;
                            (c.warp, c.frame)
                        }
                        (None, "none") => (WarpVector::zeros(h)?, raw.clone()),
                        (None, _) => (WarpVector::constant(h, truth.mean())?, raw.clone()),
                    };
                    if k > 0 {
                        v.score.push(&est, &truth)?;
                    }
                    if let Some(s) = &mut v.sigma {
                        for x in s.iter_mut() {
                            x.push(corrected.view())?;
                        }
                    }
                    if let Some(e) = &mut v.enface {
                        let col = corrected.slice(ndarray::s![.., band..]).mean_axis(Axis(1)).expect("non-empty band");
                        e.column_mut(k).assign(&col);
                    }
                }
            }
            let secs = t0.elapsed().as_secs_f64();
            let mut row = format!("{scene_name:<10} {cond:<9}");
            for v in &variants {
                let m = v.score.mse_summary(100);
                row += &format!(" | {:>7.2} ± {:<6.2} ({:.1}→{:.1})", m.mean, m.std, m.first, m.last);
            }
            mse_rows.push(row);
            let mut drow = format!("{scene_name:<10} {cond:<9}");
            for v in variants.iter().filter(|v| !v.score.is_empty()) {
                let r = v.score.rotation_summary(50);
                drow += &format!(" | {:<13} {:>5.2} ({:>+6.2}→{:>+6.2})", v.name, r.mean_abs, r.first, r.last);
            }
            drift_rows.push(drow);
            let mean_of = |name: &str| variants.iter().find(|v| v.name == name).map(|v| v.score.mse_summary(100).mean);
            if let (Some(g), Some(c)) = (mean_of("fusion"), mean_of("CNN fusion P2")) {
                let a = mean_of("CNN A only").unwrap_or(f64::NAN);
                let b = mean_of("CNN B only").unwrap_or(f64::NAN);
                let best = ["CNN fusion P1", "CNN fusion P2", "CNN fusion P3"]
                    .iter()
                    .filter_map(|n| mean_of(n).map(|m| (m, *n)))
                    .fold((f64::INFINITY, ""), |acc, x| if x.0 < acc.0 { x } else { acc });
                versus.push(format!(
                    "{scene_name:<10} {cond:<9} | {g:>8.2} | {c:>8.2} | {:>+8.2} | {a:>8.2} | {b:>8.2} | {:>8.2} {}",
                    c - g,
                    best.0,
                    best.1
                ));
            }
            let mut srow = format!("{scene_name:<10} {cond:<9}");
            for v in variants.iter().filter(|v| v.sigma.is_some()) {
                let s = v.sigma.as_ref().expect("filtered");
                srow += &format!(
                    " | {:<13} {:.4} {:.4} {:.4}",
                    v.name,
                    s[0].mean().unwrap_or(f64::NAN),
                    s[1].mean().unwrap_or(f64::NAN),
                    s[2].mean().unwrap_or(f64::NAN)
                );
            }
            sigma_rows.push(srow);
            for v in variants.iter().filter(|v| v.enface.is_some()) {
                let name = out.join(format!("enface_{scene_name}_{cond}_{}.png", v.name.replace(' ', "_")));
                png::write_mapped(
                    &name,
                    v.enface.as_ref().expect("filtered").view(),
                    &DisplayMap::default(),
                    WriteMode::Overwrite,
                )?;
            }
            eprintln!("{scene_name}/{cond}: {nf} frames in {secs:.1} s");
        }
    }
    println!("\nWarp MSE vs truth, px^2, mean ± std over frames 1..{} (mean of first 100 → last 100 frames)", nf - 1);
    let mut header = format!("{:<20}", "scene condition");
    for n in &names {
        header += &format!(" | {n:<28}");
    }
    println!("{header}");
    for r in &mse_rows {
        println!("{r}");
    }
    if !versus.is_empty() {
        println!(
            "\nLearned vs classical, warp MSE px^2 (mean over frames); fusion = graph search + sheath FFT, P2 gains"
        );
        println!(
            "{:<20} | {:>8} | {:>8} | {:>8} | {:>8} | {:>8} | best CNN gains",
            "scene condition", "GS fus.", "CNN fus.", "diff", "A only", "B only"
        );
        for r in &versus {
            println!("{r}");
        }
    }
    println!(
        "\nEn-face drift: group-rotation error (estimated - true mean warp, px): mean |error| (mean error of the first 50 → last 50 frames)"
    );
    for r in &drift_rows {
        println!("{r}");
    }
    println!(
        "\nsigma_3 sigma_10 sigma_17 (eq. 2.12, mean over windows, depth band after the sheath, every 2nd sample)"
    );
    for r in &sigma_rows {
        println!("{r}");
    }
    println!("\npictures in {}/; total {:.0} s", out.display(), t_all.elapsed().as_secs_f64());
    Ok(())
}

/// Internal pullbacks: a ruler recording per style and run, calibrated; a scan with the same
/// sheath, stabilised against the first frame, the uncalibrated stack and the calibrated
/// stack. Truth: the warps against the true beam angles; every method is scored after the
/// one rotation of the whole video that fits it best (a stabiliser aligned to frame 0, or to
/// a stack centred on zero, is right up to that rotation).
fn run_internal(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    use oct_denurd::eval::internal::{CalibrationScore, InternalSetup, evaluate_internal};
    let nf = args.frames;
    let setup = InternalSetup {
        alines: args.alines,
        depth: args.depth,
        frames: nf,
        seed: args.seed,
        sheath_texture_m: args.sheath_texture_mm * 1e-3,
    };
    let (mut rows, mut cal_rows) = (Vec::new(), Vec::new());
    let t_all = Instant::now();
    for style in args.styles.split(',') {
        for run in args.internal_runs.split(',') {
            let parsed: CatheterRun = run.parse().map_err(|e| format!("--internal-runs: {e}"))?;
            let t0 = Instant::now();
            let r = evaluate_internal(style, &parsed, &setup)?;
            cal_rows.push(match &r.calibration {
                CalibrationScore::Calibrated { spread_px, fit, quality } => format!(
                    "{style:<9} {run:<11} | {spread_px:>8.2} | {:>8.3} | {:>+7.2} | {:>8.3} | {quality:>5.2}",
                    fit.rms, fit.offset, fit.abs_rms
                ),
                CalibrationScore::Refused(e) => format!("{style:<9} {run:<11} | calibration refused: {e}"),
            });
            let mut row = format!("{style:<9} {run:<11} | {:>9.1}", r.none.mse());
            for (_, score) in &r.methods {
                let (a, b) = score.drift(50);
                row += &format!(" | {:>8.2} ({a:>5.2}→{b:>5.2})", score.mse());
            }
            rows.push(row);
            eprintln!(
                "{style}/{run}: {nf} frames recorded, calibrated and scanned in {:.1} s",
                t0.elapsed().as_secs_f64()
            );
        }
    }
    println!(
        "\nReference calibration (ruler recordings, NURD of their own): true group-rotation spread of the entries, \
         calibrated rotation error RMS after the best constant and its constant, RMS with the ruler's normal given (px), quality"
    );
    println!(
        "{:<21} | {:>8} | {:>8} | {:>7} | {:>8} | {:>5}",
        "style run", "spread", "RMS", "const", "abs RMS", "qual."
    );
    for r in &cal_rows {
        println!("{r}");
    }
    println!(
        "\nInternal pullbacks, warp MSE vs the true beam angles after the best single rotation of the video (px^2), \
         frames 1..{}; in brackets mean |group-rotation error| of the first 50 → last 50 frames (px)",
        nf - 1
    );
    println!(
        "{:<21} | {:>9} | {:<23} | {:<23} | {:<23} | {:<23}",
        "style run", "none", "first frame", "uncalibrated stack", "calibrated stack", "calibrated, no absolute"
    );
    for r in &rows {
        println!("{r}");
    }
    println!("\ntotal {:.0} s", t_all.elapsed().as_secs_f64());
    Ok(())
}
