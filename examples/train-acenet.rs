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

use burn::module::Module;
use clap::Parser;
use common::plot::{Axes, CYCLE, Canvas, WHITE};
use oct_acenet::data::{Mixture, Source, Task, parse_size_range};
use oct_acenet::fit::{Budget, FitEvent, FitParams, Manifest, Record, Start, TrainingData};
use oct_acenet::learned::{CONFIG_FILE, WEIGHTS_FILE, save_model};
use oct_acenet::train::{TrainParams, Trainer};
use oct_acenet::{AceNetConfig, ModelSpec};

#[derive(Parser, Debug)]
#[command(about = "Train ACE-Net on generated OCT or IVUS scenes")]
struct Args {
    /// Where the networks run: cpu, cuda[:N] or wgpu[:N] (the GPU backends need the `cuda` /
    /// `wgpu` cargo feature).
    #[arg(long, default_value = "cpu")]
    device: oct_acenet::device::DeviceChoice,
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

fn plot(history: &[Record], objects: &[String], path: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let mut c = Canvas::new(1000, 420, WHITE);
    let xmax = history.last().map_or(1.0, |r| r.step as f64).max(1.0);
    let ymax = history.iter().map(|r| r.train_coord_px.max(r.val_coord_px) as f64).fold(1.0, f64::max).min(60.0);
    let left = Axes { left: 70.0, top: 40.0, width: 380.0, height: 320.0, x: (0.0, xmax), y: (0.0, ymax) };
    left.draw(&mut c, "coordinate error", "step", "px");
    let tr: Vec<_> = history.iter().map(|r| (r.step as f64, r.train_coord_px as f64)).collect();
    let va: Vec<_> = history.iter().map(|r| (r.step as f64, r.val_coord_px as f64)).collect();
    left.series(&mut c, &[("train L_c", &tr, 1.5), ("validation L_c", &va, 2.0)]);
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

fn main() {
    if let Err(e) = real_main() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn real_main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let task = Task::parse(&args.task)?;
    if args.val_every == 0 {
        return Err("--val-every 0: validation and checkpoints happen every N steps; N must be >= 1".into());
    }
    let plan = FitParams {
        budget: Budget::minutes(args.minutes),
        stage1_fraction: args.stage1.unwrap_or(if args.init.is_some() { 0.0 } else { 0.6 }),
        batch: args.batch,
        val_every: args.val_every,
        seed: args.seed,
        appearance: args.appearance,
    };
    plan.check()?;
    let ckpt = args.out.join("checkpoint");
    oct_core::io::check_output_dir(&args.out, args.resume || args.overwrite)
        .map_err(|e| format!("--out: {e} (--resume continues, --overwrite starts over)"))?;
    if args.init.is_some() && (args.resume || args.no_presence || args.one_branch || args.no_backbone || args.no_aux) {
        return Err("--init takes the model's own configuration: no --resume or ablation flags with it".into());
    }
    let mut cfg = AceNetConfig::small(task.objects());
    cfg.presence = !args.no_presence;
    cfg.backbone = !args.no_backbone;
    cfg.auxiliary = !args.no_aux;
    cfg.branches = if args.one_branch { 1 } else { cfg.branches };
    let defaults = TrainParams::default();
    let params = TrainParams {
        lr_stage1: args.lr_stage1.unwrap_or(defaults.lr_stage1),
        lr_stage2: args.lr_stage2.unwrap_or(defaults.lr_stage2),
        ..defaults
    };
    params.check()?;
    let device = args.device.device()?;
    let start = match (&args.init, args.resume) {
        (_, true) => Start::Resume(&ckpt),
        (Some(init), false) => Start::From(Box::new(init.parse::<ModelSpec>()?.open_acenet(&device)?)),
        (None, false) => Start::Fresh { seed: args.seed },
    };
    let (mut trainer, progress) = Trainer::start(start, cfg, params.clone(), &device)?;
    let cfg = trainer.cfg.clone();
    if args.resume {
        println!("resuming at step {} ({:.1} min)", progress.step, progress.minutes);
    }
    let (data, val) = match &args.data {
        Some(dir) => {
            let labels = match &args.labels {
                Some(m) => oct_acenet::labelme::PolarLabels::parse(m)?,
                None => oct_acenet::labelme::PolarLabels::identity(),
            };
            let layout = args.layout.parse()?;
            let (data, val) = TrainingData::from_folder(dir, task, layout, &labels, cfg.alines, cfg.depth)?;
            println!("{}: {} validation frames held out", dir.display(), val.len());
            (data, val)
        }
        None => {
            let mixture = Mixture {
                sources: Source::parse_list(&args.sources)?,
                alines: parse_size_range(&args.native_alines)?,
                depth: parse_size_range(&args.native_depth)?,
            };
            mixture.check(task)?;
            let data = TrainingData::Generated { task, mixture };
            let val = data.validation_set(args.val_frames)?;
            (data, val)
        }
    };
    let (objects, n) = (cfg.objects.clone(), trainer.model.num_params());
    println!(
        "ACE-Net {} ({n} parameters), batch {}, {:.1} min budget, {} validation frames",
        task.name(),
        args.batch,
        args.minutes,
        val.len()
    );
    let bar = common::budget_bar(args.minutes);
    let curves = args.out.join("curves.png");
    let (progress, mut v) = trainer.fit(&plan, &data, &val, &ckpt, progress, |e| match e {
        FitEvent::Steps { step, stage, minutes, loss, coord_px, .. } => {
            bar.set_position((minutes * 60.0) as u64);
            bar.set_message(format!("{step:>5} steps | {stage:?} | loss {loss:7.3} | L_c {coord_px:6.2} px"));
        }
        FitEvent::Validated { record, progress, .. } => {
            let fmt = |v: &[f64], p: usize| v.iter().map(|d| format!("{d:.p$}")).collect::<Vec<_>>().join(" ");
            let (dice, mbd) = (fmt(&record.val_dice, 3), fmt(&record.val_mbd, 2));
            println!("\nvalidation @ {}: L_c {:.2} px | Dice {dice} | MBD {mbd}", record.step, record.val_coord_px);
            if let Err(e) = plot(&progress.history, &objects, &curves) {
                eprintln!("warning: {}: {e}", curves.display());
            }
        }
    })?;
    bar.finish();
    if let Some(d) = &args.data {
        v.source = format!("every 10th file of {}: {}", d.display(), v.source);
    } else {
        v.source = format!("{} ({})", v.source, args.sources);
    }
    let model = trainer.inference_model();
    save_model(&cfg, &model, &args.out, true)?;
    std::fs::write(args.out.join("history.csv"), progress.to_csv(&cfg.objects))?;
    plot(&progress.history, &cfg.objects, &curves)?;
    let manifest = Manifest {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        task: task.name().into(),
        git_revision: common::git_revision(),
        machine: format!("{} CPU threads (rayon), flex backend", rayon::current_num_threads()),
        minutes_trained: progress.minutes,
        steps: progress.step,
        samples: progress.samples,
        plan,
        sources: args.sources.clone(),
        init: args.init.clone(),
        params,
        parameters: model.num_params(),
        config: cfg.clone(),
        validation: v,
    };
    manifest.write(&args.out)?;
    print!("final validation ({} frames):\n{}", manifest.validation.frames, manifest.validation);
    let out = args.out.display();
    println!(
        "wrote {out}/{{{CONFIG_FILE}, {WEIGHTS_FILE}, manifest.json, history.csv, curves.png}} after {} steps, {:.1} min",
        progress.step, progress.minutes
    );
    Ok(())
}
