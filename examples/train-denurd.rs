//! Trains a De-NURD branch on semi-synthetic data generated online (thesis sec. 2.6).
//!
//! ```text
//! cargo run --release --example train-denurd -- --branch a --out runs/warp --minutes 55
//! cargo run --release --example train-denurd -- --branch b --out runs/rotation --minutes 55
//! cargo run --release --example train-denurd -- --branch a --out runs/warp --minutes 80 --resume
//! cargo run --release --example train-denurd -- --branch b --out runs/rot-cath --source mixed --hold-out clinical
//! ```
//! Every clip (5 frames of 832 x 512 with known warps) is generated once and never reused
//! after the small-data-set stage. The staged schedule (Table 2.1) runs on fractions of
//! `--minutes`. Every `--val-every` seconds the network is scored on a fixed validation set
//! (its own scene seeds), a checkpoint is written to `OUT/checkpoint/` and the best network
//! so far to `OUT/config.json` + `OUT/model.bpk`. At the end: `history.csv`, `curves.png`,
//! `manifest.json` (command, seed, git revision, time, validation errors).
//! `--resume` continues from `OUT/checkpoint/` with the optimiser state and the clip
//! counter (the budget `--minutes` is the total, resumed time included).

mod common;

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

use burn::prelude::*;
use burn::store::ModuleRecord;
use clap::Parser;
use common::plot::{Axes, CYCLE, Canvas, WHITE};
use oct_core::synth::Rng;
use oct_core::synth::catheter::Style;
use oct_denurd::cnn::nets::{RotationNetConfig, WarpNetConfig};
use oct_denurd::cnn::train::{
    Branch, ClipSource, DataSpec, Samples, Schedule, TRAIN_SEED_OFFSET, Trainee, VALIDATION_SEED_OFFSET, generate_clip,
    optimizer, rotation_samples, rotation_set, warp_samples, warp_set,
};
use oct_denurd::cnn::{ModelConfig, save_model};
use serde::{Deserialize, Serialize};

/// `--branch`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum BranchArg {
    /// Warp vector from the correlation matrix.
    #[value(alias = "A")]
    A,
    /// Group rotation.
    #[value(alias = "B")]
    B,
}

#[derive(Parser, Debug)]
#[command(about = "Train a De-NURD branch (a: warp vector, b: group rotation) on generated data")]
struct Args {
    /// Where the networks run: cpu, cuda[:N] or wgpu[:N] (the GPU backends need the `cuda` /
    /// `wgpu` cargo feature).
    #[arg(long, default_value = "cpu")]
    device: common::device::DeviceChoice,
    /// Branch: a (warp vector from the correlation matrix) or b (group rotation).
    #[arg(long, value_enum)]
    branch: BranchArg,
    /// Output folder (must be new or empty unless --resume).
    #[arg(long)]
    out: PathBuf,
    /// Training budget in minutes (total, including a resumed run's time).
    #[arg(long, default_value_t = 55.0)]
    minutes: f64,
    /// Seed (network initialisation and training stream).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Continue from OUT/checkpoint.
    #[arg(long)]
    resume: bool,
    /// Validation clips (4 pairs each).
    #[arg(long, default_value_t = 16)]
    val_clips: u64,
    /// Seconds between validations and checkpoints.
    #[arg(long, default_value_t = 90.0)]
    val_every: f64,
    /// Clips of the small fixed data set (SDS stage).
    #[arg(long, default_value_t = 8)]
    sds_clips: u64,
    /// Where clips come from: generator (the 2-D warp generator), catheter (the catheter
    /// simulator) or mixed (every other clip from each). Validation uses the same source.
    #[arg(long, default_value = "generator")]
    source: String,
    /// Catheter styles held out of training and validation, comma-separated (random,
    /// phantom, clean, clinical): evaluate on them afterwards.
    #[arg(long, default_value = "")]
    hold_out: String,
    /// Start from this model folder (`config.json` + `model.bpk` of the same branch, e.g.
    /// `oct-denurd/models/warp`) instead of a random initialisation: fine-tuning.
    #[arg(long)]
    init: Option<PathBuf>,
    /// Multiplies every stage's learning rate (e.g. 0.3 when fine-tuning with --init).
    #[arg(long, default_value_t = 1.0)]
    lr_scale: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Record {
    step: u64,
    minutes: f64,
    stage: String,
    samples: u64,
    train_loss: f32,
    train_main: f32,
    val: f32,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct State {
    step: u64,
    seconds: f64,
    next_clip: u64,
    samples: u64,
    best_val: f32,
    history: Vec<Record>,
}

fn plot(history: &[Record], branch: Branch, path: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let mut c = Canvas::new(620, 420, WHITE);
    let xmax = history.last().map_or(1.0, |r| r.minutes).max(1e-3);
    let ymax = history.iter().map(|r| r.train_main.max(r.val) as f64).fold(0.1, f64::max).min(20.0);
    let ax = Axes { left: 70.0, top: 40.0, width: 500.0, height: 320.0, x: (0.0, xmax), y: (0.0, ymax) };
    let (title, unit) = match branch {
        Branch::A => ("branch A: warp MSE", "px^2"),
        Branch::B => ("branch B: rotation MAE", "px"),
    };
    ax.draw(&mut c, title, "minutes", unit);
    let tr: Vec<_> = history.iter().map(|r| (r.minutes, r.train_main as f64)).collect();
    let va: Vec<_> = history.iter().map(|r| (r.minutes, r.val as f64)).collect();
    ax.polyline(&mut c, &tr, CYCLE[0], 1.5, None);
    ax.polyline(&mut c, &va, CYCLE[1], 2.0, None);
    ax.legend(&mut c, 0, "train (mean since last point)", CYCLE[0], None);
    ax.legend(&mut c, 1, "validation", CYCLE[1], None);
    c.save(path)?;
    Ok(())
}

fn main() {
    if let Err(e) = run(Args::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let branch = match args.branch {
        BranchArg::A => Branch::A,
        BranchArg::B => Branch::B,
    };
    if !(args.minutes.is_finite() && args.minutes > 0.0 && args.minutes <= 10_000.0) {
        return Err("--minutes must be in (0, 10000]".into());
    }
    if args.val_clips == 0 || !(args.val_every.is_finite() && args.val_every > 0.0) {
        return Err("--val-clips must be >= 1 and --val-every > 0".into());
    }
    let ckpt = args.out.join("checkpoint");
    if !args.resume && args.out.exists() && std::fs::read_dir(&args.out)?.next().is_some() {
        return Err(format!(
            "{} is not empty; pass --resume to continue it or choose a new folder",
            args.out.display()
        )
        .into());
    }
    std::fs::create_dir_all(&ckpt)?;
    let mut spec = DataSpec { source: args.source.parse::<ClipSource>()?, ..DataSpec::default() };
    for name in args.hold_out.split(',').filter(|s| !s.is_empty()) {
        let style: Style = name.parse()?;
        let k = Style::ALL.iter().position(|&s| s == style).expect("listed in ALL");
        spec.catheter_styles[k] = false;
    }
    spec.validate()?;
    let device = args.device.device()?.autodiff();
    device.seed(args.seed);
    if !(args.lr_scale.is_finite() && args.lr_scale > 0.0 && args.lr_scale <= 10.0) {
        return Err("--lr-scale must be in (0, 10]".into());
    }
    let mut schedule = Schedule::table_2_1(branch);
    for st in schedule.stages.iter_mut() {
        st.lr *= args.lr_scale;
    }
    let (mut trainee, model_cfg) = match branch {
        Branch::A => {
            let c = WarpNetConfig::default();
            (Trainee::A(c, c.init(&device)?), ModelConfig::Warp(c))
        }
        Branch::B => {
            let c = RotationNetConfig::default();
            (Trainee::B(c, c.init(&device)?), ModelConfig::Rotation(c))
        }
    };
    if let (Some(dir), false) = (&args.init, args.resume) {
        let saved: ModelConfig = serde_json::from_str(
            &std::fs::read_to_string(dir.join("config.json")).map_err(|e| format!("--init {}: {e}", dir.display()))?,
        )?;
        if saved != model_cfg {
            return Err(format!("--init {} holds {saved:?}, this run trains {model_cfg:?}", dir.display()).into());
        }
        let rec = ModuleRecord::load(dir.join("model.bpk"))?;
        trainee = match trainee {
            Trainee::A(c, n) => Trainee::A(c, n.try_load_record(rec)?),
            Trainee::B(c, n) => Trainee::B(c, n.try_load_record(rec)?),
        };
        eprintln!("initialised from {}", dir.display());
    }
    let mut optim = optimizer();
    let mut state = State {
        step: 0,
        seconds: 0.0,
        next_clip: args.sds_clips,
        samples: 0,
        best_val: f32::INFINITY,
        history: vec![],
    };
    if args.resume {
        let text = std::fs::read_to_string(ckpt.join("state.json"))
            .map_err(|e| format!("--resume: {}: {e}", ckpt.join("state.json").display()))?;
        state = serde_json::from_str(&text)?;
        let cfg_text = std::fs::read_to_string(ckpt.join("config.json"))?;
        let saved: ModelConfig = serde_json::from_str(&cfg_text)?;
        if saved != model_cfg {
            return Err(format!("checkpoint holds {saved:?}, this run trains {model_cfg:?}").into());
        }
        let rec = ModuleRecord::load(ckpt.join("model.bpk"))?;
        trainee = match trainee {
            Trainee::A(c, n) => Trainee::A(c, n.try_load_record(rec)?),
            Trainee::B(c, n) => Trainee::B(c, n.try_load_record(rec)?),
        };
        let orec = burn::optim::OptimizerRecord::load(ckpt.join("optim.bpk"))?;
        optim = optimizer().load_record(orec);
        eprintln!("resumed at step {} ({:.1} min)", state.step, state.seconds / 60.0);
    }
    // Fixed sets: validation (own seeds) and the small data set.
    let t0 = Instant::now();
    let val_offset = VALIDATION_SEED_OFFSET + args.seed * 10_000;
    let train_offset = TRAIN_SEED_OFFSET + args.seed * 100_000;
    let (val, sds) = match &trainee {
        Trainee::A(c, _) => (
            Samples::A(warp_set(&spec, c, val_offset, 0, args.val_clips, 1)?),
            Samples::A(warp_set(&spec, c, train_offset, 0, args.sds_clips, 3)?),
        ),
        Trainee::B(c, _) => (
            Samples::B(rotation_set(&spec, c, val_offset, 0, args.val_clips, 1.0)?),
            Samples::B(rotation_set(&spec, c, train_offset, 0, args.sds_clips, 0.0)?),
        ),
    };
    eprintln!(
        "validation set: {} samples, small data set: {} samples ({:.1} s)",
        val.len(),
        sds.len(),
        t0.elapsed().as_secs_f64()
    );

    // Online generation in a background thread: one clip at a time, never reused.
    let (tx, rx) = mpsc::sync_channel::<(u64, Samples)>(3);
    let first_clip = state.next_clip;
    let gen_trainee_cfg = model_cfg.clone();
    let delta_for = {
        let sch = schedule.clone();
        let budget = args.minutes * 60.0;
        let start = state.seconds;
        let clock = Instant::now();
        move || sch.at((start + clock.elapsed().as_secs_f64()) / budget).delta_max
    };
    std::thread::spawn(move || {
        let mut i = first_clip;
        loop {
            let mut rng = Rng::derive(train_offset + i, 0xD47A);
            let made = generate_clip(&spec, train_offset, i).and_then(|clip| match &gen_trainee_cfg {
                ModelConfig::Warp(c) => warp_samples(&clip, &spec, c, 2, &mut rng).map(Samples::A),
                ModelConfig::Rotation(c) => rotation_samples(&clip, c, delta_for(), &mut rng).map(Samples::B),
            });
            match made {
                Ok(s) => {
                    if tx.send((i, s)).is_err() {
                        return;
                    }
                }
                Err(e) => {
                    eprintln!("generation of clip {i} failed: {e}");
                    return;
                }
            }
            i += 1;
        }
    });

    let budget = args.minutes * 60.0;
    let clock = Instant::now();
    let start_seconds = state.seconds;
    let mut pool_a = Vec::new();
    let mut pool_b = Vec::new();
    let mut sds_pos = 0usize;
    let mut last_val = clock.elapsed().as_secs_f64() - args.val_every + 20.0;
    let mut last_print = 0.0;
    let bar = common::budget_bar(args.minutes);
    let (mut acc_total, mut acc_main, mut acc_n) = (0.0f64, 0.0f64, 0u64);
    let mut last_val_value = f32::NAN;
    let mut gen_wait = 0.0f64;
    loop {
        let now = start_seconds + clock.elapsed().as_secs_f64();
        let fraction = now / budget;
        let done = fraction >= 1.0;
        let stage = *schedule.at(fraction.min(0.999_999));
        if done || clock.elapsed().as_secs_f64() - last_val >= args.val_every {
            last_val = clock.elapsed().as_secs_f64();
            let v = trainee.validate(&val)?;
            last_val_value = v;
            let rec = Record {
                step: state.step,
                minutes: now / 60.0,
                stage: stage.name.to_string(),
                samples: state.samples,
                train_loss: if acc_n > 0 { (acc_total / acc_n as f64) as f32 } else { f32::NAN },
                train_main: if acc_n > 0 { (acc_main / acc_n as f64) as f32 } else { f32::NAN },
                val: v,
            };
            (acc_total, acc_main, acc_n) = (0.0, 0.0, 0);
            state.history.push(rec);
            state.seconds = now;
            let save = |dir: &Path| -> Result<(), Box<dyn std::error::Error>> {
                match &trainee {
                    Trainee::A(_, n) => save_model(&model_cfg, &n.valid(), dir, true)?,
                    Trainee::B(_, n) => save_model(&model_cfg, &n.valid(), dir, true)?,
                }
                Ok(())
            };
            save(&ckpt)?;
            optim.to_record().save(ckpt.join("optim.bpk"))?;
            if v < state.best_val {
                state.best_val = v;
                save(&args.out)?;
            }
            std::fs::write(ckpt.join("state.json"), serde_json::to_string(&state)?)?;
            if done {
                break;
            }
        }
        // The batch: the small fixed set first, then fresh clips.
        let samples = if stage.name == "SDS" {
            let n = sds.len();
            let idx: Vec<usize> = (0..stage.batch).map(|k| (sds_pos + k) % n).collect();
            sds_pos += stage.batch;
            match &sds {
                Samples::A(v) => Samples::A(idx.iter().map(|&i| v[i].clone()).collect()),
                Samples::B(v) => Samples::B(idx.iter().map(|&i| v[i].clone()).collect()),
            }
        } else {
            let need = stage.batch;
            let tw = Instant::now();
            while pool_a.len() + pool_b.len() < need {
                let (i, s) = rx.recv().map_err(|_| "the data generator stopped")?;
                state.next_clip = i + 1;
                match s {
                    Samples::A(v) => pool_a.extend(v),
                    Samples::B(v) => pool_b.extend(v),
                }
            }
            gen_wait += tw.elapsed().as_secs_f64();
            if !pool_a.is_empty() {
                Samples::A(pool_a.drain(..need).collect())
            } else {
                Samples::B(pool_b.drain(..need).collect())
            }
        };
        let loss = trainee.step(&mut optim, &samples, &stage, &device)?;
        state.step += 1;
        state.samples += samples.len() as u64;
        acc_total += loss.total as f64;
        acc_main += loss.main as f64;
        acc_n += 1;
        let el = clock.elapsed().as_secs_f64();
        if el - last_print >= 2.0 {
            last_print = el;
            bar.set_position(now.min(budget) as u64);
            bar.set_message(format!(
                "{} step {} loss {:.4} main {:.4} val {:.4} (data wait {:.0} s)",
                stage.name, state.step, loss.total, loss.main, last_val_value, gen_wait
            ));
        }
    }
    bar.finish();
    // History, curves, manifest.
    let mut csv = String::from("step,minutes,stage,samples,train_loss,train_main,val\n");
    for r in &state.history {
        csv += &format!(
            "{},{:.3},{},{},{},{},{}\n",
            r.step, r.minutes, r.stage, r.samples, r.train_loss, r.train_main, r.val
        );
    }
    std::fs::write(args.out.join("history.csv"), csv)?;
    plot(&state.history, branch, &args.out.join("curves.png"))?;
    let best_at = state.history.iter().filter(|r| r.val == state.best_val).map(|r| r.minutes).next();
    let manifest = serde_json::json!({
        "branch": common::cli_name(&args.branch),
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "seed": args.seed,
        "git_revision": common::git_revision(),
        "rayon_threads": std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into()),
        "minutes": state.seconds / 60.0,
        "steps": state.step,
        "samples_seen": state.samples,
        "clips_generated": state.next_clip,
        "data": spec,
        "held_out_styles": args.hold_out,
        "init": args.init.as_ref().map(|d| d.display().to_string()),
        "lr_scale": args.lr_scale,
        "schedule": schedule,
        "model": model_cfg,
        "validation": {
            "clips": args.val_clips,
            "samples": val.len(),
            "seed_offset": val_offset,
            "metric": match branch { Branch::A => "warp MSE px^2 (central 256 rows of each crop)", Branch::B => "mean |residual rotation error| px" },
            "best": state.best_val,
            "best_at_minutes": best_at,
            "final": state.history.last().map(|r| r.val),
        },
        "shipped_file": "model.bpk = the best validation checkpoint",
    });
    std::fs::write(args.out.join("manifest.json"), serde_json::to_string_pretty(&manifest)?)?;
    println!(
        "best validation {:.4} at {:.1} min; model in {}",
        state.best_val,
        best_at.unwrap_or(0.0),
        args.out.display()
    );
    Ok(())
}
