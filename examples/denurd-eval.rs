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

use burn::prelude::Device;
use clap::Parser;
use ndarray::{Array2, Axis};
use oct_core::WarpVector;
use oct_core::display::DisplayMap;
use oct_core::io::{WriteMode, png};
use oct_core::metrics::{StackStdStream, warp_mse};
use oct_core::synth::nurd::{NurdGenerator, VideoMode};
use oct_core::synth::{NurdParams, OctParams, OctScene};
use oct_denurd::cnn::{CnnRotationEstimator, CnnWarpEstimator};
use oct_denurd::{FusionMode, FusionParams, RotationEstimator, Stabilizer, WarpEstimator};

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
    #[arg(long, default_value = "all")]
    set: String,
    /// Folder with `warp/` and `rotation/` model folders (default: the shipped weights).
    #[arg(long)]
    weights: Option<PathBuf>,
}

fn cnn_warp(w: &Option<PathBuf>) -> Result<Box<dyn WarpEstimator>, Box<dyn std::error::Error>> {
    Ok(Box::new(match w {
        Some(d) => CnnWarpEstimator::load(d.join("warp"), &Device::flex())?,
        None => CnnWarpEstimator::shipped()?,
    }))
}

fn cnn_rotation(w: &Option<PathBuf>) -> Result<Box<dyn RotationEstimator>, Box<dyn std::error::Error>> {
    Ok(Box::new(match w {
        Some(d) => CnnRotationEstimator::load(d.join("rotation"), &Device::flex())?,
        None => CnnRotationEstimator::shipped()?,
    }))
}

fn scene_params(name: &str) -> Result<OctParams, String> {
    OctParams::preset(name).map_err(|e| e.to_string())
}

struct Variant {
    name: &'static str,
    stab: Option<Stabilizer>,
    mse: Vec<f64>,
    sigma: Option<[StackStdStream; 3]>,
    enface: Option<Array2<f32>>,
}

fn sigmas(start: usize, end: usize) -> [StackStdStream; 3] {
    [3, 10, 17].map(|n| StackStdStream::new(n, start, end, 2).expect("valid band"))
}

fn stats(v: &[f64]) -> (f64, f64) {
    let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
    let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len().max(1) as f64).sqrt();
    (m, s)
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
    let out = match &args.out {
        Some(d) => {
            common::ensure_dir(d)?;
            d.clone()
        }
        None => common::fresh_dir("denurd-eval-out")?,
    };
    let (h, w, nf) = (args.alines, args.depth, args.frames);
    let (classical, learned) = match args.set.as_str() {
        "classical" => (true, false),
        "learned" => (false, true),
        "all" => (true, true),
        other => return Err(format!("--set {other}: classical, learned or all").into()),
    };
    let mut names: Vec<&'static str> = Vec::new();
    let mut versus = Vec::new();
    let mut mse_rows = Vec::new();
    let mut sigma_rows = Vec::new();
    let t_all = Instant::now();
    for scene_name in args.scenes.split(',') {
        let params = scene_params(scene_name)?;
        let scene = OctScene::builder(h, w).seed(args.seed).params(params).build()?;
        let band = ((scene.params().sheath_outer_m / scene.pixel_size_m()).ceil() as usize + 4).min(w - 2);
        for cond in args.conditions.split(',') {
            let (mode, nurd) = match cond {
                "noise" => (VideoMode::Noise, NurdParams::default()),
                "bright" => (VideoMode::Speckle, NurdParams { bright_alines: 6, ..NurdParams::default() }),
                "pullback" => (VideoMode::Pullback, NurdParams::default()),
                other => return Err(format!("unknown condition '{other}' (noise, bright, pullback)").into()),
            };
            let video_seed = args.seed ^ 0xE7A1 ^ (scene_name.len() as u64 * 7919 + cond.len() as u64 * 104_729);
            let video = NurdGenerator::new(&scene, mode, nf, nurd, video_seed)?;
            let mk = |f: FusionParams| Stabilizer::builder().fusion(f).build();
            let fusion = FusionParams::default();
            let learned_mk = |a: bool, b: bool, f: FusionParams| -> Result<Stabilizer, Box<dyn std::error::Error>> {
                let mut bld = Stabilizer::builder().fusion(f);
                if a {
                    bld = bld.warp_estimator(cnn_warp(&args.weights)?);
                }
                if b {
                    bld = bld.rotation_estimator(cnn_rotation(&args.weights)?);
                }
                Ok(bld.build()?)
            };
            let plain = |name, stab| Variant { name, stab, mse: vec![], sigma: None, enface: None };
            let mut variants = vec![Variant {
                name: "none",
                stab: None,
                mse: vec![],
                sigma: Some(sigmas(band, w)),
                enface: Some(Array2::zeros((h, nf))),
            }];
            if classical || learned {
                variants.push(Variant {
                    name: "fusion",
                    stab: Some(mk(fusion)?),
                    mse: vec![],
                    sigma: Some(sigmas(band, w)),
                    enface: Some(Array2::zeros((h, nf))),
                });
            }
            if classical {
                variants.push(plain("oracle rotation", None));
                variants
                    .push(plain("mean-pull fusion", Some(mk(FusionParams { mode: FusionMode::GroupOnly, ..fusion })?)));
                variants.push(Variant {
                    name: "warp only",
                    stab: Some(mk(FusionParams { kp: 1.0, ki: 0.0, adapt: None, ..fusion })?),
                    mse: vec![],
                    sigma: Some(sigmas(band, w)),
                    enface: None,
                });
                variants.push(Variant {
                    name: "rotation only",
                    stab: Some(mk(FusionParams { kp: 0.0, ki: 0.0, adapt: None, mode: FusionMode::Thesis })?),
                    mse: vec![],
                    sigma: Some(sigmas(band, w)),
                    enface: None,
                });
            }
            if learned {
                let p = |kp, ki| FusionParams { kp, ki, ..fusion };
                variants.push(Variant {
                    name: "CNN fusion P2",
                    stab: Some(learned_mk(true, true, p(0.85, 1e-4))?),
                    mse: vec![],
                    sigma: Some(sigmas(band, w)),
                    enface: Some(Array2::zeros((h, nf))),
                });
                variants.push(plain("CNN fusion P1", Some(learned_mk(true, true, p(0.55, 1e-3))?)));
                variants.push(plain("CNN fusion P3", Some(learned_mk(true, true, p(0.95, 1e-5))?)));
                variants.push(plain("CNN A only", Some(learned_mk(true, false, p(0.85, 1e-4))?)));
                variants.push(plain("CNN B only", Some(learned_mk(false, true, p(0.85, 1e-4))?)));
            }
            if names.is_empty() {
                names = variants.iter().map(|v| v.name).collect();
            }
            let t0 = Instant::now();
            for (k, frame) in video.enumerate() {
                let f = frame?;
                for v in variants.iter_mut() {
                    let (est, corrected) = match (&mut v.stab, v.name) {
                        (Some(s), _) => {
                            let c = s.push(f.raw.view())?;
                            (c.warp, c.frame)
                        }
                        (None, "none") => (WarpVector::zeros(h)?, f.raw.clone()),
                        (None, _) => (WarpVector::constant(h, f.warp.mean())?, f.raw.clone()),
                    };
                    if k > 0 {
                        v.mse.push(warp_mse(&est, &f.warp)?);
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
                let (m, s) = stats(&v.mse);
                let first = stats(&v.mse[..v.mse.len().min(100)]).0;
                let last = stats(&v.mse[v.mse.len().saturating_sub(100)..]).0;
                row += &format!(" | {m:>7.2} ± {s:<6.2} ({first:.1}→{last:.1})");
            }
            mse_rows.push(row);
            let mean_of = |name: &str| variants.iter().find(|v| v.name == name).map(|v| stats(&v.mse).0);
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
        "\nsigma_3 sigma_10 sigma_17 (eq. 2.12, mean over windows, depth band after the sheath, every 2nd sample)"
    );
    for r in &sigma_rows {
        println!("{r}");
    }
    println!("\npictures in {}/; total {:.0} s", out.display(), t_all.elapsed().as_secs_f64());
    Ok(())
}
