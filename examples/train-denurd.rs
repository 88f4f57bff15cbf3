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

use clap::Parser;
use common::plot::{Axes, Canvas, WHITE};
use oct_core::params::in_range;
use oct_core::synth::catheter::Style;
use oct_denurd::cnn::fit::{BranchTrainer, Budget, FitEvent, FitParams, Manifest, Record, Start};
use oct_denurd::cnn::train::{Branch, ClipSource};

#[derive(Parser, Debug)]
#[command(about = "Train a De-NURD branch (a: warp vector, b: group rotation) on generated data")]
struct Args {
    /// Where the networks run: cpu, cuda[:N] or wgpu[:N] (the GPU backends need the `cuda` /
    /// `wgpu` cargo feature).
    #[arg(long, default_value = "cpu")]
    device: oct_acenet::device::DeviceChoice,
    /// Branch: a (warp vector from the correlation matrix) or b (group rotation).
    #[arg(long)]
    branch: Branch,
    /// Output folder (must be new or empty unless --resume).
    #[arg(long)]
    out: PathBuf,
    /// Training budget in minutes (total, including a resumed run's time).
    /// [range: 0.01 to 100000]
    #[arg(long, value_parser = in_range::<f64>(0.01, 100000.0), default_value_t = 55.0)]
    minutes: f64,
    /// Seed (network initialisation and training stream).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Continue from OUT/checkpoint.
    #[arg(long)]
    resume: bool,
    /// Validation clips (4 pairs each).
    /// [range: 1 to 100000]
    #[arg(long, value_parser = in_range::<u64>(1, 100000), default_value_t = 16)]
    val_clips: u64,
    /// Seconds between validations and checkpoints.
    /// [range: 1 to 86400]
    #[arg(long, value_parser = in_range::<f64>(1.0, 86400.0), default_value_t = 90.0)]
    val_every: f64,
    /// Clips of the small fixed data set (SDS stage).
    /// [range: 1 to 100000]
    #[arg(long, value_parser = in_range::<u64>(1, 100000), default_value_t = 8)]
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
    /// [range: 0.000001 to 1000]
    #[arg(long, value_parser = in_range::<f64>(0.000001, 1000.0), default_value_t = 1.0)]
    lr_scale: f64,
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
    ax.series(&mut c, &[("train (mean since last point)", &tr, 1.5), ("validation", &va, 2.0)]);
    c.save(path)?;
    Ok(())
}

fn main() {
    common::exit_on_error(run(Args::parse()));
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let branch = args.branch;
    let mut plan = FitParams {
        budget: Budget::minutes(args.minutes),
        seed: args.seed,
        val_clips: args.val_clips,
        sds_clips: args.sds_clips,
        val_every_seconds: Some(args.val_every),
        ..FitParams::new(branch)
    };
    plan.data.source = args.source.parse::<ClipSource>()?;
    for name in args.hold_out.split(',').filter(|s| !s.is_empty()) {
        plan.data.hold_out(name.parse::<Style>()?);
    }
    plan.schedule.scale_lr(args.lr_scale)?;
    plan.check()?;
    let ckpt = args.out.join("checkpoint");
    oct_core::io::check_output_dir(&args.out, args.resume)
        .map_err(|e| format!("--out: {e} (--resume continues it; or choose a new folder)"))?;
    let device = args.device.device()?;
    let model = branch.default_model();
    let start = match (&args.init, args.resume) {
        (_, true) => Start::Resume(&ckpt),
        (Some(dir), false) => Start::From(dir),
        (None, false) => Start::Fresh { seed: args.seed },
    };
    let (mut trainer, progress) = BranchTrainer::start(start, &model, &plan, &device)?;
    eprintln!("starting at step {} ({:.1} min) from {start:?}", progress.step, progress.seconds / 60.0);
    let bar = common::budget_bar(args.minutes);
    let mut last_print = f64::NEG_INFINITY;
    let progress = trainer.fit(&plan, &ckpt, &args.out, progress, |e| match e {
        FitEvent::Step { stage, step, seconds, loss, last_val, data_wait } if seconds - last_print >= 2.0 => {
            last_print = seconds;
            bar.set_position(seconds.min(args.minutes * 60.0) as u64);
            bar.set_message(format!(
                "{} step {step} loss {:.4} main {:.4} val {last_val:.4} (data wait {data_wait:.0} s)",
                stage.name, loss.total, loss.main
            ));
        }
        FitEvent::Validated { record, best } => {
            bar.println(format!(
                "validation @ step {}: {:.4}{}",
                record.step,
                record.val,
                if best { " (best)" } else { "" }
            ));
        }
        _ => {}
    })?;
    bar.finish();
    oct_core::io::write_text(args.out.join("history.csv"), &progress.to_csv(), oct_core::io::WriteMode::Overwrite)?;
    plot(&progress.history, branch, &args.out.join("curves.png"))?;
    let best_at = progress.best_at_minutes();
    let manifest = Manifest {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        git_revision: common::git_revision(),
        held_out_styles: args.hold_out.clone(),
        init: args.init.as_ref().map(|d| d.display().to_string()),
        lr_scale: args.lr_scale,
        ..Manifest::of_run(&plan, &model, &progress)
    };
    manifest.write(&args.out)?;
    println!(
        "best validation {:.4} at {:.1} min; model in {}",
        progress.best_val,
        best_at.unwrap_or(0.0),
        args.out.display()
    );
    Ok(())
}
