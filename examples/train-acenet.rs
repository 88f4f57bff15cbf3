//! Trains ACE-Net (thesis sec. 3.3.6) on generated OCT or IVUS scenes, on the CPU.
//!
//! ```text
//! cargo run --release --example train-acenet -- --task oct --out acenet-oct --minutes 40
//! cargo run --release --example train-acenet -- --task oct --out acenet-oct --resume --minutes 10
//! # the shipped OCT model: every source but the held-out clinical style, appearance augmentation
//! cargo run --release --example train-acenet -- --task oct --out acenet-oct --minutes 50 \
//!     --sources generator,random,clean,phantom --native-alines 256:900 --native-depth 256:800 --appearance
//! # fine-tuning a shipped model on a lab's annotated frames
//! cargo run --release --example train-acenet -- --task oct --init oct --data my-frames --out my-model --minutes 5
//! # an ablation of Table 3.4 (the model folder names `acenet-eval --ablation` reads)
//! cargo run --release --example train-acenet -- --task ivus --out abl/no-aux --ablation no-aux --minutes 6
//! ```
//!
//! The loop is `oct_acenet::fit::Trainer::fit` (stages, validation, checkpoints: docs/acenet.md).
//! `--out` gets a model folder (`config.json`, `model.bpk`), `manifest.json`, `history.csv`
//! and `curves.png`.

mod common;

use std::path::{Path, PathBuf};

use burn::module::Module;
use clap::Parser;
use common::plot::{Axes, Canvas, WHITE};
use oct_acenet::data::{Layout, Mixture, Source, Task, parse_size_range};
use oct_acenet::fit::{Budget, DataSource, FitEvent, FitParams, Manifest, Record, Start, Validation};
use oct_acenet::labelme::PolarLabels;
use oct_acenet::learned::{CONFIG_FILE, WEIGHTS_FILE};
use oct_acenet::train::{TrainParams, Trainer};
use oct_acenet::{Ablation, AceNetConfig, ModelSpec};

#[derive(Parser, Debug)]
#[command(about = "Train ACE-Net on generated OCT or IVUS scenes")]
struct Args {
    /// cpu, cuda[:N] or wgpu[:N] (the GPU backends need the `cuda` / `wgpu` feature).
    #[arg(long, default_value = "cpu")]
    device: oct_acenet::device::DeviceChoice,
    /// `oct` or `ivus`.
    #[arg(long, default_value = "oct", value_parser = Task::parse)]
    task: Task,
    /// Generated sources, comma-separated, equally likely: `generator` and, for OCT, the
    /// catheter styles `random`, `phantom`, `clean`, `clinical` (leave one out to test on).
    #[arg(long, default_value = "generator")]
    sources: String,
    /// Native A-line count range `MIN:MAX` of generated frames (resampled to the network).
    #[arg(long, default_value = "256:256", value_parser = parse_size_range)]
    native_alines: (usize, usize),
    /// Native depth range `MIN:MAX` of generated frames.
    #[arg(long, default_value = "256:256", value_parser = parse_size_range)]
    native_depth: (usize, usize),
    /// Add the appearance augmentation (`Sample::augment_appearance`) to the geometric one.
    #[arg(long)]
    appearance: bool,
    /// Start from a model: `oct`, `ivus`, `oct-catheter` (shipped) or a model folder, in its
    /// own configuration; then only the fine-tuning stage runs, unless `--stage1` is given.
    #[arg(long, conflicts_with_all = ["resume", "ablation"])]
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
    /// Adam learning rate of the early stage.
    #[arg(long, default_value_t = TrainParams::default().lr_stage1)]
    lr_stage1: f64,
    /// Adam learning rate of the fine-tuning stage.
    #[arg(long, default_value_t = TrainParams::default().lr_stage2)]
    lr_stage2: f64,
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
    /// Train on a folder of LabelMe-annotated frames (Cartesian or polar) instead of
    /// generated scenes; every 10th file is held out for validation.
    #[arg(long)]
    data: Option<PathBuf>,
    /// How the `--data` files are drawn: `auto` (per file), `polar` or `cartesian`.
    #[arg(long, default_value = "auto")]
    layout: Layout,
    /// Label map of polar `--data` annotations, e.g. `1=sheath,2=tissue` (default: names).
    #[arg(long, value_parser = PolarLabels::parse)]
    labels: Option<PolarLabels>,
    /// Variant of Table 3.4: full, no-presence, one-branch, no-backbone or no-aux.
    #[arg(long, default_value = "full")]
    ablation: Ablation,
}

fn plot(history: &[Record], objects: &[String], path: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let mut c = Canvas::new(1000, 420, WHITE);
    let xmax = history.last().map_or(1.0, |r| r.step as f64).max(1.0);
    let ymax = history.iter().map(|r| r.train_coord_px.max(r.val_coord_px) as f64).fold(1.0, f64::max).min(60.0);
    let left = Axes { left: 70.0, top: 40.0, width: 380.0, height: 320.0, x: (0.0, xmax), y: (0.0, ymax) };
    left.draw(&mut c, "coordinate error", "step", "px");
    let line = |f: fn(&Record) -> f32| history.iter().map(|r| (r.step as f64, f(r) as f64)).collect::<Vec<_>>();
    let (tr, va) = (line(|r| r.train_coord_px), line(|r| r.val_coord_px));
    left.series(&mut c, &[("train L_c", &tr, 1.5), ("validation L_c", &va, 2.0)]);
    let right = Axes { left: 570.0, top: 40.0, width: 380.0, height: 320.0, x: (0.0, xmax), y: (0.0, 1.0) };
    right.draw(&mut c, "validation Dice", "step", "DSC");
    let dice = |j: usize| history.iter().filter_map(|r| Some((r.step as f64, *r.val_dice.get(j)?))).collect();
    let pts: Vec<Vec<_>> = (0..objects.len()).map(dice).collect();
    right.series(&mut c, &objects.iter().zip(&pts).map(|(o, p)| (o.as_str(), &p[..], 2.0)).collect::<Vec<_>>());
    c.save(path)?;
    Ok(())
}

fn main() {
    common::exit_on_error(real_main());
}

fn real_main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let task = args.task;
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
    let (ckpt, curves) = (args.out.join("checkpoint"), args.out.join("curves.png"));
    oct_core::io::check_output_dir(&args.out, args.resume || args.overwrite)
        .map_err(|e| format!("--out: {e} (--resume continues, --overwrite starts over)"))?;
    let params = TrainParams { lr_stage1: args.lr_stage1, lr_stage2: args.lr_stage2, ..TrainParams::default() };
    let device = args.device.device()?;
    let start = match (&args.init, args.resume) {
        (_, true) => Start::Resume(&ckpt),
        (Some(init), false) => Start::From(Box::new(init.parse::<ModelSpec>()?.open_acenet(&device)?)),
        (None, false) => Start::Fresh { seed: args.seed },
    };
    let cfg = args.ablation.apply(AceNetConfig::small(task.objects()));
    let (mut trainer, progress) = Trainer::start(start, cfg, params, &device)?;
    let resumed = if args.resume { format!(", resumed at step {}", progress.step) } else { String::new() };
    let source = match args.data.clone() {
        Some(dir) => DataSource::Folder { dir, layout: args.layout, labels: args.labels.clone().unwrap_or_default() },
        None => {
            let (sources, alines, depth) = (Source::parse_list(&args.sources)?, args.native_alines, args.native_depth);
            DataSource::Generated { mixture: Mixture { sources, alines, depth }, validation_frames: args.val_frames }
        }
    };
    let (data, val) = source.open(task, trainer.cfg.alines, trainer.cfg.depth)?;
    let (objects, n, frames, what) = (trainer.cfg.objects.clone(), trainer.model.num_params(), val.len(), task.name());
    let (b, m) = (args.batch, args.minutes);
    println!("ACE-Net {what} ({n} parameters), batch {b}, {m:.1} min budget, {frames} validation frames{resumed}");
    let bar = common::budget_bar(args.minutes);
    let (progress, v) = trainer.fit(&plan, &data, &val, &ckpt, progress, |e| match e {
        FitEvent::Steps { step, stage, minutes, loss, coord_px, .. } => {
            bar.set_position((minutes * 60.0) as u64);
            bar.set_message(format!("{step:>5} steps | {stage:?} | loss {loss:7.3} | L_c {coord_px:6.2} px"));
        }
        FitEvent::Validated { record, progress, .. } => {
            println!("\nvalidation @ {}: {record}", record.step);
            if let Err(e) = plot(&progress.history, &objects, &curves) {
                eprintln!("warning: {}: {e}", curves.display());
            }
        }
    })?;
    bar.finish();
    let validation = Validation { source: source.describe(&v.source), ..v };
    let manifest = Manifest {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        git_revision: common::git_revision(),
        machine: format!("{} CPU threads (rayon), flex backend", rayon::current_num_threads()),
        sources: args.sources.clone(),
        init: args.init.clone(),
        ..Manifest::of_run(task, &plan, &trainer, &progress, validation)
    };
    trainer.write_model_folder(&args.out, &progress, &manifest)?;
    plot(&progress.history, &objects, &curves)?;
    let (out, steps, minutes, v) = (args.out.display(), progress.step, progress.minutes, &manifest.validation);
    print!("final validation ({} frames):\n{v}wrote {out}/{{{CONFIG_FILE}, {WEIGHTS_FILE}, ", v.frames);
    println!("manifest.json, history.csv, curves.png}}: {steps} steps, {minutes:.1} min");
    Ok(())
}
