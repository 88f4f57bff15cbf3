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

mod common;

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use ndarray::{Array2, Axis};
use oct_core::WarpVector;
use oct_core::display::DisplayMap;
use oct_core::io::{WriteMode, png};
use oct_core::metrics::{StackStdStream, warp_mse};
use oct_core::synth::nurd::{NurdGenerator, VideoMode};
use oct_core::synth::oct::Layer;
use oct_core::synth::{NurdParams, OctParams, OctScene};
use oct_denurd::{FusionMode, FusionParams, Stabilizer};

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
}

fn scene_params(name: &str) -> Result<OctParams, String> {
    let d = OctParams::default();
    Ok(match name {
        // Intravascular OCT: smaller lumen, thin wall layers, guide wire, no polyps.
        "vascular" => OctParams {
            lumen_radius_m: 1.1e-3,
            fold_amplitude_m: 0.05e-3,
            polyps: 0,
            contact: false,
            layers: [
                Layer { thickness_m: 0.15e-3, backscatter: 0.05, mu_t: 6e3 },
                Layer { thickness_m: 0.20e-3, backscatter: 0.01, mu_t: 4e3 },
                Layer { thickness_m: 0.60e-3, backscatter: 0.03, mu_t: 5e3 },
            ],
            vessels: 0,
            ..d
        },
        // Airway: wide lumen, strong folds, no wire.
        "airway" => OctParams {
            range_m: 3.0e-3,
            lumen_radius_m: 1.5e-3,
            fold_amplitude_m: 0.25e-3,
            polyps: 0,
            guide_wire: false,
            ..d
        },
        // Capsule / digestive: large lumen, few features, coarse speckle.
        "digestive" => {
            let mut p = OctParams {
                range_m: 3.5e-3,
                lumen_radius_m: 2.0e-3,
                fold_amplitude_m: 0.1e-3,
                polyps: 0,
                vessels: 1,
                guide_wire: false,
                contact: false,
                ..d
            };
            p.acquisition.speckle_sigma_aline = 1.5;
            p.acquisition.speckle_sigma_depth = 1.5;
            p
        }
        // Rectangular phantom tube: one homogeneous material, square-ish lumen.
        "tube" => OctParams {
            lumen_rectangle_m: Some((0.9e-3, 0.7e-3)),
            fold_amplitude_m: 0.0,
            polyps: 0,
            contact: false,
            vessels: 0,
            guide_wire: false,
            thickness_variation: 0.0,
            layers: [Layer { thickness_m: 2e-3, backscatter: 0.03, mu_t: 3e3 }; 3],
            ..d
        },
        "colon" => d,
        other => return Err(format!("unknown scene '{other}' (vascular, airway, digestive, tube, colon)")),
    })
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
            let mut variants = vec![
                Variant {
                    name: "none",
                    stab: None,
                    mse: vec![],
                    sigma: Some(sigmas(band, w)),
                    enface: Some(Array2::zeros((h, nf))),
                },
                Variant { name: "oracle rotation", stab: None, mse: vec![], sigma: None, enface: None },
                Variant {
                    name: "fusion",
                    stab: Some(mk(fusion)?),
                    mse: vec![],
                    sigma: Some(sigmas(band, w)),
                    enface: Some(Array2::zeros((h, nf))),
                },
                Variant {
                    name: "mean-pull fusion",
                    stab: Some(mk(FusionParams { mode: FusionMode::GroupOnly, ..fusion })?),
                    mse: vec![],
                    sigma: None,
                    enface: None,
                },
                Variant {
                    name: "warp only",
                    stab: Some(mk(FusionParams { kp: 1.0, ki: 0.0, adapt: None, ..fusion })?),
                    mse: vec![],
                    sigma: Some(sigmas(band, w)),
                    enface: None,
                },
                Variant {
                    name: "rotation only",
                    stab: Some(mk(FusionParams { kp: 0.0, ki: 0.0, adapt: None, mode: FusionMode::Thesis })?),
                    mse: vec![],
                    sigma: Some(sigmas(band, w)),
                    enface: None,
                },
            ];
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
    println!(
        "{:<20} | {:<28} | {:<28} | {:<28} | {:<28} | {:<28} | {:<28}",
        "scene condition", "none", "oracle rotation", "fusion", "mean-pull fusion", "warp only", "rotation only"
    );
    for r in &mse_rows {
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
