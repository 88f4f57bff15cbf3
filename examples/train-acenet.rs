//! Trains ACE-Net (thesis sec. 3.3.6) on generated OCT or IVUS scenes, on the CPU.
//!
//! ```text
//! cargo run --release --example train-acenet -- --task oct --out acenet-oct --minutes 40
//! cargo run --release --example train-acenet -- --task ivus --out acenet-ivus --minutes 40 --seed 2
//! cargo run --release --example train-acenet -- --task oct --out acenet-oct --resume --minutes 10
//! # the shipped OCT model: every source but the held-out clinical style, appearance augmentation
//! cargo run --release --example train-acenet -- --task oct --out acenet-oct --minutes 50 \
//!     --sources generator,random,clean,phantom --native-alines 256:900 --native-depth 256:800 --appearance
//! # fine-tuning a shipped model on a lab's annotated frames
//! cargo run --release --example train-acenet -- --task oct --init oct --data my-frames --out my-model --minutes 5
//! ```
//!
//! Every batch is drawn fresh from the scene generators (the seed fixes the stream, no
//! sample repeats) and augmented. The first `--stage1` fraction of the time budget is the
//! early stage (backbone trained by the pixel loss only, lr 1e-3), the rest fine-tuning of
//! everything (lr 1e-4). Every `--val-every` steps the network is scored on a fixed
//! validation set (seeds disjoint from training and from `acenet-eval`'s test set), and a
//! checkpoint is written. The output folder gets `config.json` + `model.bpk` (a model folder
//! that `acenet --model DIR` loads), `manifest.json`, `history.csv` and `curves.png`.
//!
//! Ablations (Table 3.4): `--no-presence`, `--one-branch`, `--no-backbone`, `--no-aux`.

mod common;

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::prelude::*;
use clap::Parser;
use common::plot::{Axes, CYCLE, Canvas, WHITE};
use oct_acenet::data::{Mixture, Sample, Source, Supervision, Task};
use oct_acenet::learned::{CONFIG_FILE, WEIGHTS_FILE, save_model};
use oct_acenet::train::{Batch, Stage, TrainParams, Trainer};
use oct_acenet::{AceNet, AceNetConfig, AceNetEncoder, SurfaceEncoder};
use oct_core::synth::Rng;
use serde::{Deserialize, Serialize};

/// Seeds of the validation set (training draws from `seed << 32`).
pub const VALIDATION_SEED: u64 = 7 << 56;

#[derive(Parser, Debug)]
#[command(about = "Train ACE-Net on generated OCT or IVUS scenes")]
struct Args {
    /// Where the networks run: cpu, cuda[:N] or wgpu[:N] (the GPU backends need the `cuda` /
    /// `wgpu` cargo feature).
    #[arg(long, default_value = "cpu")]
    device: common::device::DeviceChoice,
    /// `oct` or `ivus`.
    #[arg(long, default_value = "oct")]
    task: String,
    /// Generated sources, comma-separated, drawn with equal probability: `generator` (the
    /// 2-D scene generator) and, for OCT, the catheter-simulator styles `random`,
    /// `phantom`, `clean`, `clinical`. Leave a style out to evaluate on it unseen.
    #[arg(long, default_value = "generator")]
    sources: String,
    /// Native A-line count range `MIN:MAX` of generated frames (resampled to the network).
    #[arg(long, default_value = "256:256")]
    native_alines: String,
    /// Native depth range `MIN:MAX` of generated frames.
    #[arg(long, default_value = "256:256")]
    native_depth: String,
    /// Add the appearance augmentation (blur, grey floor, noise, streaks, gamma,
    /// quantisation; `Sample::augment_appearance`) to the geometric one.
    #[arg(long)]
    appearance: bool,
    /// Start from a model instead of a fresh network: `oct`, `ivus` (the shipped ones) or
    /// `oct-catheter` or
    /// a model folder. Training then runs the fine-tuning stage only (lr 1e-4), unless
    /// `--stage1` is given explicitly.
    #[arg(long)]
    init: Option<String>,
    /// Output folder (model, manifest, curves, checkpoints).
    #[arg(long)]
    out: PathBuf,
    /// Training time budget in minutes (both stages together).
    #[arg(long, default_value_t = 30.0)]
    minutes: f64,
    /// Seed of the training stream and of the initialisation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Batch size.
    #[arg(long, default_value_t = 8)]
    batch: usize,
    /// Fraction of the budget spent in the early stage (default 0.6, or 0 with `--init`).
    #[arg(long)]
    stage1: Option<f64>,
    /// Adam learning rate of the early stage (default 1e-3).
    #[arg(long)]
    lr_stage1: Option<f64>,
    /// Adam learning rate of the fine-tuning stage (default 1e-4).
    #[arg(long)]
    lr_stage2: Option<f64>,
    /// Steps between validations and checkpoints.
    #[arg(long, default_value_t = 100)]
    val_every: usize,
    /// Validation frames.
    #[arg(long, default_value_t = 32)]
    val_frames: usize,
    /// Continue from the checkpoint in `--out` (the budget counts from the checkpoint's time).
    #[arg(long)]
    resume: bool,
    /// Replace what is in `--out`.
    #[arg(long)]
    overwrite: bool,
    /// Train on a folder of annotated frames instead of generated scenes: LabelMe
    /// `NAME.json` over Cartesian or polar images (see `--layout`, `--labels`); every 10th
    /// file is held out for validation.
    #[arg(long)]
    data: Option<PathBuf>,
    /// How the `--data` files are drawn: `auto` (per file), `polar` (rows = depth, columns
    /// = A-lines, one linestrip per boundary) or `cartesian`.
    #[arg(long, default_value = "auto")]
    layout: String,
    /// Label map of polar `--data` annotations, e.g. `1=sheath,2=tissue` (default: labels
    /// are object names).
    #[arg(long)]
    labels: Option<String>,
    /// Ablation: no presence encoder.
    #[arg(long)]
    no_presence: bool,
    /// Ablation: only the first A-line branch.
    #[arg(long)]
    one_branch: bool,
    /// Ablation: no backbone.
    #[arg(long)]
    no_backbone: bool,
    /// Ablation: no auxiliary encoder.
    #[arg(long)]
    no_aux: bool,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct Record {
    step: usize,
    minutes: f64,
    stage: String,
    train_total: f32,
    train_coord_px: f32,
    val_coord_px: f32,
    val_dice: Vec<f64>,
    val_mbd: Vec<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Progress {
    step: usize,
    samples: u64,
    minutes: f64,
    history: Vec<Record>,
}

#[derive(Debug, Serialize)]
struct Manifest<'a> {
    command: String,
    task: &'a str,
    seed: u64,
    git_revision: String,
    machine: String,
    minutes_budget: f64,
    minutes_trained: f64,
    steps: usize,
    samples: u64,
    batch: usize,
    stage1_fraction: f64,
    sources: String,
    appearance: bool,
    init: Option<String>,
    params: &'a TrainParams,
    parameters: usize,
    config: &'a AceNetConfig,
    validation: Validation,
}

#[derive(Debug, Clone, Serialize)]
struct Validation {
    frames: usize,
    source: String,
    objects: Vec<String>,
    jaccard: Vec<f64>,
    dice: Vec<f64>,
    mbd_px: Vec<f64>,
}

fn validate(
    model: &AceNet,
    cfg: &AceNetConfig,
    val: &[Sample],
    source: &str,
    device: &Device,
) -> Result<Validation, Box<dyn std::error::Error>> {
    let mut enc = AceNetEncoder::new(cfg.clone(), model.clone(), device)?;
    if val.iter().any(|s| s.supervision != Supervision::Full) {
        // Partial annotations: mean |error| of each annotated boundary where the truth
        // sees the object (native px); no masks to score.
        let mut err = vec![(0.0f64, 0usize); cfg.n_objects()];
        for s in val {
            let pred = enc.encode(s.image.view())?;
            for (j, (p, t)) in pred.surfaces().iter().zip(s.surfaces.surfaces()).enumerate() {
                let k = s.supervision.known(j);
                for i in 0..t.n_alines() {
                    if !t.is_present(i) {
                        continue;
                    }
                    for (on, a, b) in [(k.upper, p.upper()[i], t.upper()[i]), (k.lower, p.lower()[i], t.lower()[i])] {
                        if on {
                            err[j].0 += (a - b).abs() as f64;
                            err[j].1 += 1;
                        }
                    }
                }
            }
        }
        return Ok(Validation {
            frames: val.len(),
            source: format!("{source} (partial annotations: mbd_px = mean boundary error of the annotated boundaries)"),
            objects: cfg.objects.clone(),
            jaccard: Vec::new(),
            dice: Vec::new(),
            mbd_px: err.iter().map(|(s, c)| if *c > 0 { s / *c as f64 } else { 0.0 }).collect(),
        });
    }
    let scores = enc.mean_scores(val)?;
    let ji = scores.iter().map(|o| o.jaccard).collect();
    let dsc = scores.iter().map(|o| o.dice).collect();
    let mbd = scores.iter().map(|o| o.mbd).collect();
    Ok(Validation {
        frames: val.len(),
        source: source.to_string(),
        objects: cfg.objects.clone(),
        jaccard: ji,
        dice: dsc,
        mbd_px: mbd,
    })
}

fn plot(history: &[Record], objects: &[String], path: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let mut c = Canvas::new(1000, 420, WHITE);
    let xmax = history.last().map_or(1.0, |r| r.step as f64).max(1.0);
    let ymax = history.iter().map(|r| r.train_coord_px.max(r.val_coord_px) as f64).fold(1.0, f64::max).min(60.0);
    let left = Axes { left: 70.0, top: 40.0, width: 380.0, height: 320.0, x: (0.0, xmax), y: (0.0, ymax) };
    left.draw(&mut c, "coordinate error", "step", "px");
    let tr: Vec<_> = history.iter().map(|r| (r.step as f64, r.train_coord_px as f64)).collect();
    let va: Vec<_> = history.iter().map(|r| (r.step as f64, r.val_coord_px as f64)).collect();
    left.polyline(&mut c, &tr, CYCLE[0], 1.5, None);
    left.polyline(&mut c, &va, CYCLE[1], 2.0, None);
    left.legend(&mut c, 0, "train L_c", CYCLE[0], None);
    left.legend(&mut c, 1, "validation L_c", CYCLE[1], None);
    let right = Axes { left: 570.0, top: 40.0, width: 380.0, height: 320.0, x: (0.0, xmax), y: (0.0, 1.0) };
    right.draw(&mut c, "validation Dice", "step", "DSC");
    for (j, name) in objects.iter().enumerate() {
        let pts: Vec<_> =
            history.iter().filter(|r| r.val_dice.len() > j).map(|r| (r.step as f64, r.val_dice[j])).collect();
        right.polyline(&mut c, &pts, CYCLE[j % CYCLE.len()], 2.0, None);
        right.legend(&mut c, j, name, CYCLE[j % CYCLE.len()], None);
    }
    c.save(path)?;
    Ok(())
}

/// Parses `MIN:MAX` (or a single number) into an inclusive range.
fn parse_range(s: &str) -> Result<(usize, usize), Box<dyn std::error::Error>> {
    let (a, b) = s.split_once(':').unwrap_or((s, s));
    let (a, b): (usize, usize) = (a.trim().parse()?, b.trim().parse()?);
    if a < 32 || a > b || b > 4096 {
        return Err(format!("size range {s}: needs 32 <= MIN <= MAX <= 4096").into());
    }
    Ok((a, b))
}

fn main() {
    if let Err(e) = real_main() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn real_main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let task = Task::parse(&args.task)?;
    if args.batch == 0 || args.batch > 64 {
        return Err("--batch must be 1 to 64".into());
    }
    if args.val_every == 0 {
        return Err("--val-every 0: validation and checkpoints happen every N steps; N must be >= 1".into());
    }
    let stage1 = args.stage1.unwrap_or(if args.init.is_some() { 0.0 } else { 0.6 });
    if !(args.minutes > 0.0 && args.minutes.is_finite() && (0.0..=1.0).contains(&stage1)) {
        return Err("--minutes must be positive and --stage1 in [0, 1]".into());
    }
    let ckpt = args.out.join("checkpoint");
    if args.out.exists() && !args.out.is_dir() {
        return Err(format!("--out {}: exists and is not a folder", args.out.display()).into());
    }
    let has_content = args.out.exists()
        && std::fs::read_dir(&args.out).map_err(|e| format!("--out {}: {e}", args.out.display()))?.next().is_some();
    if has_content && !args.resume && !args.overwrite {
        return Err(format!(
            "{} is not empty: pass --resume to continue or --overwrite to start over",
            args.out.display()
        )
        .into());
    }
    std::fs::create_dir_all(&ckpt).map_err(|e| format!("--out: cannot create {}: {e}", ckpt.display()))?;

    if args.init.is_some() && (args.resume || args.no_presence || args.one_branch || args.no_backbone || args.no_aux) {
        return Err("--init takes the model's own configuration: no --resume or ablation flags with it".into());
    }
    let mut cfg = AceNetConfig::small(task.objects());
    cfg.presence = !args.no_presence;
    cfg.backbone = !args.no_backbone;
    cfg.auxiliary = !args.no_aux;
    if args.one_branch {
        cfg.branches = 1;
    }
    let mut params = TrainParams::default();
    if let Some(lr) = args.lr_stage1 {
        params.lr_stage1 = lr;
    }
    if let Some(lr) = args.lr_stage2 {
        params.lr_stage2 = lr;
    }
    if !(params.lr_stage1 > 0.0 && params.lr_stage1 < 1.0 && params.lr_stage2 > 0.0 && params.lr_stage2 < 1.0) {
        return Err("--lr-stage1 / --lr-stage2 must be in (0, 1)".into());
    }
    let device = args.device.device()?;
    let (mut trainer, mut progress) = if args.resume {
        let enc = AceNetEncoder::load(&ckpt, &device)?;
        if enc.config() != &cfg {
            return Err("the checkpoint's configuration differs from the flags given".into());
        }
        let mut t = Trainer::from_model(cfg.clone(), enc.model().clone(), params.clone(), &device);
        let opt = ckpt.join("optimizer.bpk");
        if opt.exists() {
            t.load_optimizer(&opt)?;
        }
        let p: Progress = serde_json::from_str(&std::fs::read_to_string(ckpt.join("progress.json"))?)?;
        println!("resuming at step {} ({:.1} min)", p.step, p.minutes);
        (t, p)
    } else if let Some(init) = &args.init {
        let enc = match init.as_str() {
            "oct" | "ivus" => AceNetEncoder::shipped(Task::parse(init)?)?,
            "oct-catheter" => AceNetEncoder::shipped_catheter()?,
            dir => AceNetEncoder::load(dir, &device)?,
        };
        if enc.config().objects != cfg.objects {
            return Err(format!(
                "--init {init}: its objects {:?} are not the task's {:?}",
                enc.config().objects,
                cfg.objects
            )
            .into());
        }
        cfg = enc.config().clone();
        println!("starting from {init}");
        (
            Trainer::from_model(cfg.clone(), enc.model().clone(), params.clone(), &device),
            Progress { step: 0, samples: 0, minutes: 0.0, history: Vec::new() },
        )
    } else {
        (
            Trainer::new(cfg.clone(), params.clone(), &device, args.seed)?,
            Progress { step: 0, samples: 0, minutes: 0.0, history: Vec::new() },
        )
    };
    println!(
        "ACE-Net {} ({} parameters), batch {}, {:.1} min budget, validation on {} frames",
        task.name(),
        trainer.model.num_params(),
        args.batch,
        args.minutes,
        args.val_frames
    );
    let val_source = match &args.data {
        Some(d) => format!("every 10th file of {}", d.display()),
        None => format!("generated ({}), seeds {VALIDATION_SEED}..", args.sources),
    };
    // Training source: generated scenes (never repeated), or the user's annotated folder.
    let sources = Source::parse_list(&args.sources)?;
    if task == Task::Ivus && sources.iter().any(|s| *s != Source::Generator) {
        return Err("--sources: IVUS has only the `generator` source".into());
    }
    let mixture =
        Mixture { sources, alines: parse_range(&args.native_alines)?, depth: parse_range(&args.native_depth)? };
    let generate = |first: u64, n: usize| mixture.draw_many(task, first, n);
    let (val, user_train) = match &args.data {
        Some(dir) => {
            let labels = match &args.labels {
                Some(m) => oct_acenet::labelme::PolarLabels::parse(m)?,
                None => oct_acenet::labelme::PolarLabels::identity(),
            };
            let all = oct_acenet::data::load_folder(
                dir,
                task.objects(),
                args.layout.parse()?,
                &labels,
                cfg.alines,
                cfg.depth,
            )?;
            let (mut val, mut train) = (Vec::new(), Vec::new());
            for (k, s) in all.into_iter().enumerate() {
                if k % 10 == 0 { val.push(s) } else { train.push(s) }
            }
            if train.is_empty() {
                return Err(format!("{}: too few annotated frames (need at least 2)", dir.display()).into());
            }
            println!("{}: {} training and {} validation frames", dir.display(), train.len(), val.len());
            (val, Some(train))
        }
        None => (generate(VALIDATION_SEED, args.val_frames)?, None),
    };
    let started = Instant::now();
    let base_minutes = progress.minutes;
    let now_minutes = || base_minutes + started.elapsed().as_secs_f64() / 60.0;
    let mut last_train = (0f32, 0f32);
    let mut acc = (0f32, 0f32, 0usize);
    let bar = common::budget_bar(args.minutes);
    loop {
        let minutes = now_minutes();
        if minutes >= args.minutes {
            break;
        }
        let stage = if minutes < stage1 * args.minutes { Stage::Early } else { Stage::FineTune };
        // Fresh, never repeated samples: seeds (seed << 32) + sample counter.
        let first = (args.seed << 32) + progress.samples;
        let mut rng = Rng::derive(first, 0xA06);
        let drawn = match &user_train {
            Some(train) => (0..args.batch).map(|_| train[rng.below(train.len())].clone()).collect(),
            None => generate(first, args.batch)?,
        };
        let samples = drawn
            .into_iter()
            .map(|s| s.augment(&mut rng).map(|s| if args.appearance { s.augment_appearance(&mut rng) } else { s }))
            .collect::<Result<Vec<_>, _>>()?;
        progress.samples += args.batch as u64;
        let batch = Batch::new(&samples, &cfg, trainer.device())?;
        let parts = trainer.step(&batch, stage);
        progress.step += 1;
        acc = (acc.0 + parts.total, acc.1 + parts.coord_px, acc.2 + 1);
        if progress.step.is_multiple_of(10) {
            last_train = (acc.0 / acc.2 as f32, acc.1 / acc.2 as f32);
            acc = (0.0, 0.0, 0);
            bar.set_position((minutes * 60.0) as u64);
            bar.set_message(format!(
                "{:>5} steps | {:?} | loss {:7.3} | L_c {:6.2} px",
                progress.step, stage, last_train.0, last_train.1
            ));
        }
        if progress.step.is_multiple_of(args.val_every) {
            let model = trainer.inference_model();
            let v = validate(&model, &cfg, &val, &val_source, &device)?;
            let vb = Batch::new(&val[..val.len().min(16)], &cfg, trainer.device())?;
            let vl = trainer.evaluate(&vb);
            let rec = Record {
                step: progress.step,
                minutes,
                stage: format!("{stage:?}"),
                train_total: last_train.0,
                train_coord_px: last_train.1,
                val_coord_px: vl.coord_px,
                val_dice: v.dice.clone(),
                val_mbd: v.mbd_px.clone(),
            };
            println!(
                "\nvalidation @ {}: L_c {:.2} px | Dice {} | MBD {}",
                progress.step,
                vl.coord_px,
                v.dice.iter().map(|d| format!("{d:.3}")).collect::<Vec<_>>().join(" "),
                v.mbd_px.iter().map(|d| format!("{d:.2}")).collect::<Vec<_>>().join(" ")
            );
            progress.history.push(rec);
            progress.minutes = now_minutes();
            save_model(&cfg, &model, &ckpt, true)?;
            trainer.save_optimizer(&ckpt.join("optimizer.bpk"))?;
            std::fs::write(ckpt.join("progress.json"), serde_json::to_string(&progress)?)?;
            plot(&progress.history, &cfg.objects, &args.out.join("curves.png"))?;
        }
    }
    progress.minutes = now_minutes();
    bar.finish();
    let model = trainer.inference_model();
    let v = validate(&model, &cfg, &val, &val_source, &device)?;
    save_model(&cfg, &model, &args.out, true)?;
    trainer.save_optimizer(&ckpt.join("optimizer.bpk"))?;
    save_model(&cfg, &model, &ckpt, true)?;
    std::fs::write(ckpt.join("progress.json"), serde_json::to_string(&progress)?)?;
    let mut csv = String::from("step,minutes,stage,train_total,train_coord_px,val_coord_px");
    for o in &cfg.objects {
        csv += &format!(",dice_{o},mbd_{o}");
    }
    csv.push('\n');
    for r in &progress.history {
        csv += &format!(
            "{},{:.3},{},{},{},{}",
            r.step, r.minutes, r.stage, r.train_total, r.train_coord_px, r.val_coord_px
        );
        for (d, m) in r.val_dice.iter().zip(&r.val_mbd) {
            csv += &format!(",{d:.4},{m:.3}");
        }
        csv.push('\n');
    }
    std::fs::write(args.out.join("history.csv"), csv)?;
    plot(&progress.history, &cfg.objects, &args.out.join("curves.png"))?;
    let manifest = Manifest {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        task: task.name(),
        seed: args.seed,
        git_revision: common::git_revision(),
        machine: format!("{} CPU threads (rayon), flex backend", rayon::current_num_threads()),
        minutes_budget: args.minutes,
        minutes_trained: progress.minutes,
        steps: progress.step,
        samples: progress.samples,
        batch: args.batch,
        stage1_fraction: stage1,
        sources: args.sources.clone(),
        appearance: args.appearance,
        init: args.init.clone(),
        params: &params,
        parameters: model.num_params(),
        config: &cfg,
        validation: v.clone(),
    };
    std::fs::write(args.out.join("manifest.json"), serde_json::to_string_pretty(&manifest)?)?;
    println!("final validation ({} frames):", v.frames);
    for (j, o) in cfg.objects.iter().enumerate() {
        match (v.jaccard.get(j), v.dice.get(j)) {
            (Some(ji), Some(dsc)) => println!("  {o:<12} JI {ji:.3}  DSC {dsc:.3}  MBD {:.2} px", v.mbd_px[j]),
            _ => println!("  {o:<12} annotated-boundary error {:.2} px", v.mbd_px[j]),
        }
    }
    println!(
        "wrote {}/{{{CONFIG_FILE}, {WEIGHTS_FILE}, manifest.json, history.csv, curves.png}} after {} steps, {:.1} min",
        args.out.display(),
        progress.step,
        progress.minutes
    );
    Ok(())
}
