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
//! # one annotated frame of a new system: calibrate the classical encoder on half its A-lines
//! cargo run --release --example train-acenet -- --classical --data my-frame --labels 1=sheath,2=tissue \
//!     --val-alines 0.5:1 --out my-classical
//! # adapt to a lab's unannotated frames, taught by the (calibrated) classical encoder
//! cargo run --release --example train-acenet -- --init oct-catheter --unlabelled my-frames.npy \
//!     --teacher my-classical --out my-adapted --minutes 5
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
use oct_acenet::fit::{Budget, DataSource, FitEvent, FitParams, Holdout, Manifest, Record, Start, Validation};
use oct_acenet::labelme::PolarLabels;
use oct_acenet::learned::{CONFIG_FILE, WEIGHTS_FILE};
use oct_acenet::train::{TrainParams, Trainer};
use oct_acenet::{Ablation, AceNetConfig, ModelSpec};
use oct_core::params::in_range;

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
    /// [range: 0.01 to 100000]
    #[arg(long, value_parser = in_range::<f64>(0.01, 100000.0), default_value_t = 30.0)]
    minutes: f64,
    /// Seed of the training stream and of the initialisation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Batch size.
    /// [range: 1 to 1024]
    #[arg(long, value_parser = in_range::<usize>(1, 1024), default_value_t = 8)]
    batch: usize,
    /// Fraction of the budget spent in the early stage (default 0.6, or 0 with `--init`).
    /// [range: 0 to 1]
    #[arg(long, value_parser = in_range::<f64>(0.0, 1.0))]
    stage1: Option<f64>,
    /// Adam learning rate of the early stage.
    /// [range: 0.00000001 to 1]
    #[arg(long, value_parser = in_range::<f64>(0.00000001, 1.0), default_value_t = TrainParams::default().lr_stage1)]
    lr_stage1: f64,
    /// Adam learning rate of the fine-tuning stage.
    /// [range: 0.00000001 to 1]
    #[arg(long, value_parser = in_range::<f64>(0.00000001, 1.0), default_value_t = TrainParams::default().lr_stage2)]
    lr_stage2: f64,
    /// Steps between validations and checkpoints.
    /// [range: 1 to 1000000]
    #[arg(long, value_parser = in_range::<usize>(1, 1000000), default_value_t = 100)]
    val_every: usize,
    /// Validation frames.
    /// [range: 1 to 100000]
    #[arg(long, value_parser = in_range::<usize>(1, 100000), default_value_t = 32)]
    val_frames: usize,
    /// Continue from the checkpoint in `--out` (the budget counts from the checkpoint's time).
    #[arg(long)]
    resume: bool,
    /// Replace what is in `--out`.
    #[arg(long)]
    overwrite: bool,
    /// Train on a folder of LabelMe-annotated frames (Cartesian or polar) instead of
    /// generated scenes; every 10th file is held out for validation (a single file: its
    /// last quarter of A-lines, see `--val-alines`).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Validate on the A-line range `FROM:TO` (fractions of the turn) of every `--data`
    /// file and train on the rest, e.g. `0.5:1` (one annotated frame is then enough).
    #[arg(long, value_parser = Holdout::parse_alines, requires = "data")]
    val_alines: Option<Holdout>,
    /// How the `--data` files are drawn: `auto` (per file), `polar` or `cartesian`.
    #[arg(long, default_value = "auto")]
    layout: Layout,
    /// Label map of polar `--data` annotations, e.g. `1=sheath,2=tissue` (default: names).
    #[arg(long, value_parser = PolarLabels::parse)]
    labels: Option<PolarLabels>,
    /// Variant of Table 3.4: full, no-presence, one-branch, no-backbone or no-aux.
    #[arg(long, default_value = "full")]
    ablation: Ablation,
    /// Calibrate the classical encoder on `--data` instead of training a network: every
    /// candidate of `oct_acenet::calibrate::CalibrationGrid` on the training A-lines, the
    /// best kept; `--out` gets a model folder (`classical.json`, `manifest.json`) that
    /// `--model` options open. Seconds, not minutes; no network.
    #[arg(long, requires = "data", conflicts_with_all = ["init", "resume"])]
    classical: bool,
    /// Adapt without labels: train on a lab's unannotated frames (any `--input` format of
    /// `oct-segment`: .npy, .tif, .png or a folder of them, .dcm), the targets being the
    /// `--teacher`'s sheath and tissue on the frames whose quality is at least
    /// `--min-quality`; the other frames stay out of the loss. Validation holds out every
    /// 10th kept frame (A-lines 0.75:1 of a single one).
    #[arg(long, conflicts_with_all = ["data", "classical"])]
    unlabelled: Option<PathBuf>,
    /// Teacher of `--unlabelled`: `classical` or a calibrated classical folder (`--classical`).
    #[arg(long, default_value = "classical", requires = "unlabelled")]
    teacher: ModelSpec,
    /// Lowest teacher quality a frame of `--unlabelled` is trained on.
    /// [range: 0 to 1]
    #[arg(long, value_parser = in_range::<f32>(0.0, 1.0), default_value_t = 0.7, requires = "unlabelled")]
    min_quality: f32,
}

/// `--unlabelled`: the teacher's confident frames as training samples, and the validation
/// frames held out of them.
fn pseudo_labelled(
    args: &Args,
    dir: &Path,
) -> Result<(Vec<oct_acenet::data::Sample>, Vec<oct_acenet::data::Sample>), Box<dyn std::error::Error>> {
    use oct_core::io::frames::{FrameParams, read_frames};
    let input =
        read_frames(dir, &FrameParams::default()).map_err(|e| format!("--unlabelled {}: {e}", dir.display()))?;
    let mut teacher = args.teacher.open(&burn::prelude::Device::flex(), 16)?;
    let views: Vec<_> = input.frames.iter().map(|f| f.view()).collect();
    let pl = oct_acenet::data::pseudo_label(&views, &mut teacher, Task::Oct.objects(), args.min_quality)?;
    println!(
        "--unlabelled {}: {} of {} frames kept (teacher {} quality >= {}), {} dropped",
        dir.display(),
        pl.kept.len(),
        input.frames.len(),
        args.teacher,
        args.min_quality,
        pl.dropped.len()
    );
    if pl.samples.is_empty() {
        return Err(format!(
            "--unlabelled {}: no frame reaches quality {} (lower --min-quality, or calibrate a teacher)",
            dir.display(),
            args.min_quality
        )
        .into());
    }
    Ok(oct_acenet::data::hold_out(pl.samples, None)?)
}

/// `--classical`: the calibrated classical encoder's model folder.
fn calibrate_classical(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    use oct_acenet::calibrate::{CalibrationGrid, calibrate};
    let dir = args.data.as_ref().ok_or("--classical needs --data")?;
    oct_core::io::check_output_dir(&args.out, args.overwrite)
        .map_err(|e| format!("--out: {e} (--overwrite replaces it)"))?;
    let labels = args.labels.clone().unwrap_or_default();
    let all = oct_acenet::data::load_folder(dir, Task::Oct.objects(), args.layout, &labels, 256, 256)?;
    let files = all.len();
    let (train, val) = oct_acenet::data::hold_out(all, args.val_alines)?;
    if train.is_empty() {
        return Err(format!("--data {}: no training frame left (one file needs --val-alines)", dir.display()).into());
    }
    let started = std::time::Instant::now();
    let cal = calibrate(&train, &val, &CalibrationGrid::default())?;
    let secs = started.elapsed().as_secs_f64();
    println!(
        "classical calibration on {files} file(s) of {}: {} candidates in {secs:.1} s",
        dir.display(),
        cal.candidates
    );
    println!("  training A-lines:  calibrated {} | default {}", cal.fit, cal.default_fit);
    if let (Some(v), Some(d)) = (&cal.validation, &cal.default_validation) {
        println!("  held-out A-lines:  calibrated {v} | default {d}");
    }
    println!("  parameters: {}", serde_json::to_string(&cal.params)?);
    let provenance = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "git_revision": common::git_revision(),
        "data": dir.display().to_string(),
        "files": files,
        "holdout": args.val_alines.unwrap_or(oct_acenet::data::Holdout::default_for(files)).to_string(),
    });
    let mode = if args.overwrite { oct_core::io::WriteMode::Overwrite } else { oct_core::io::WriteMode::CreateNew };
    cal.save(&args.out, &provenance, mode)?;
    println!(
        "wrote {}/{{classical.json, manifest.json}}: oct-segment --model {}",
        args.out.display(),
        args.out.display()
    );
    Ok(())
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
    if args.classical {
        return calibrate_classical(&args);
    }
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
        _ if args.unlabelled.is_some() => DataSource::Generated {
            mixture: Mixture { sources: vec![Source::Generator], alines: (256, 256), depth: (256, 256) },
            validation_frames: 1,
        },
        Some(dir) => DataSource::Folder {
            dir,
            layout: args.layout,
            labels: args.labels.clone().unwrap_or_default(),
            holdout: args.val_alines,
        },
        None => {
            let (sources, alines, depth) = (Source::parse_list(&args.sources)?, args.native_alines, args.native_depth);
            DataSource::Generated { mixture: Mixture { sources, alines, depth }, validation_frames: args.val_frames }
        }
    };
    let (data, val) = match &args.unlabelled {
        Some(dir) => {
            let (train, val) = pseudo_labelled(&args, dir)?;
            (oct_acenet::fit::TrainingData::Frames(train), val)
        }
        None => source.open(task, trainer.cfg.alines, trainer.cfg.depth)?,
    };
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
    let validation = match &args.unlabelled {
        Some(dir) => Validation {
            source: format!(
                "the teacher's ({}) pseudo-labels held out of {}: {}",
                args.teacher,
                dir.display(),
                v.source
            ),
            ..v
        },
        None => Validation { source: source.describe(&v.source), ..v },
    };
    let manifest = Manifest {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        git_revision: common::git_revision(),
        machine: format!("{} CPU threads (rayon), flex backend", rayon::current_num_threads()),
        sources: match (&args.unlabelled, &args.data) {
            (Some(d), _) => format!("unlabelled {} (teacher {})", d.display(), args.teacher),
            (None, Some(d)) => format!("annotated {}", d.display()),
            (None, None) => args.sources.clone(),
        },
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
