//! ACE-Net against the classical baselines on fixed held-out generated OCT and IVUS frames
//! (a table like thesis Table 3.1), and the ablation of Table 3.4.
//!
//! ```text
//! cargo run --release --example acenet-eval                       # shipped models, 48 frames each
//! cargo run --release --example acenet-eval -- --frames 100 --out docs/acenet-eval.txt
//! cargo run --release --example acenet-eval -- --ablation runs/ablation   # + Table 3.4
//! ```
//!
//! The test frames are 256 x 256, drawn from seeds `TEST_SEED..` that neither training
//! (`seed << 32 ..`) nor validation (`7 << 56 ..`) uses. Scores are means over frames of
//! the per-frame JI, DSC and MBD (px, absent = H penalty) with presence binarised at 0.6.
//! `tissue surface` is the mucosa's upper boundary alone (the classical OCT baseline gives
//! the surface, not the layer). Times are single-frame `encode` calls on this machine.
//!
//! `--ablation DIR` expects model folders `DIR/{full,no-presence,one-branch,no-backbone,no-aux}`
//! trained with the same `train-acenet --task ivus` budget (the flags of the same names).

mod common;

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use burn::prelude::*;
use clap::Parser;
use oct_acenet::data::Task;
use oct_acenet::eval::{EvalColumns, evaluate_encoder as evaluate, markdown_table};
use oct_acenet::metrics::PRESENCE_THRESHOLD;
use oct_acenet::{AceNetEncoder, IvusPathSearchEncoder, PathSearchEncoder, PathSearchParams, SurfaceEncoder};
use oct_core::io::WriteMode;
use oct_core::params::in_range;

/// First seed of the test frames.
const TEST_SEED: u64 = 9 << 56;

#[derive(Parser, Debug)]
#[command(about = "Evaluate ACE-Net and the classical baselines on held-out generated frames")]
struct Args {
    /// Test frames per modality.
    /// [range: 1 to 100000]
    #[arg(long, value_parser = in_range::<usize>(1, 100000), default_value_t = 48)]
    frames: usize,
    /// OCT model folder (default: the shipped model).
    #[arg(long)]
    oct_model: Option<PathBuf>,
    /// IVUS model folder (default: the shipped model).
    #[arg(long)]
    ivus_model: Option<PathBuf>,
    /// Folder of ablation models (see the module docs).
    #[arg(long)]
    ablation: Option<PathBuf>,
    /// Also write the report to this file (refuses to replace one unless --overwrite).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace `--out`.
    #[arg(long)]
    overwrite: bool,
    /// Instead of the tables above: the sheath / tissue-surface / presence agreement of the
    /// classical encoder and every OCT model (`--oct-model` or shipped, plus `--models`),
    /// per source (the 2-D generator and each catheter-simulator style), on frames of
    /// realistic native size (`--native-alines`, `--native-depth`).
    #[arg(long)]
    styles: bool,
    /// Extra OCT models for `--styles`: `NAME=MODEL` pairs, comma-separated, `MODEL` any
    /// `oct_acenet::ModelSpec` name (`oct-catheter`, a folder, `guided:M` with the
    /// `--corridor`).
    #[arg(long)]
    models: Option<String>,
    /// Sources for `--styles` (default: all).
    #[arg(long, default_value = "generator,random,phantom,clean,clinical")]
    sources: String,
    /// Native A-line range `MIN:MAX` of the `--styles` frames.
    #[arg(long, default_value = "512:1024")]
    native_alines: String,
    /// Native depth range `MIN:MAX` of the `--styles` frames.
    #[arg(long, default_value = "384:800")]
    native_depth: String,
    /// First seed of the `--styles` frames (default: the test seeds; any other value is for
    /// choosing parameters away from them).
    #[arg(long, default_value_t = TEST_SEED)]
    first_seed: u64,
    /// Only the classical encoder in `--styles`.
    #[arg(long)]
    classical_only: bool,
    /// Corridor (px) of the `guided:` models.
    /// [range: 1 to 1024]
    #[arg(long, value_parser = in_range::<usize>(1, 1024), default_value_t = 16)]
    corridor: usize,
    /// Print every frame's agreement in `--styles` (stderr).
    #[arg(long)]
    verbose: bool,
}

/// The model in `dir`, or the shipped one of `task`.
fn load(dir: &Option<PathBuf>, task: Task, dev: &Device) -> Result<AceNetEncoder, oct_acenet::Error> {
    dir.as_ref().map_or_else(|| AceNetEncoder::shipped(task), |d| AceNetEncoder::load(d, dev))
}

/// The `--styles` report: per encoder and source, mean sheath px / tissue px / presence
/// agreement (and the mean quality when the encoder reports one).
fn styles(args: &Args, dev: &Device) -> Result<String, Box<dyn std::error::Error>> {
    use oct_acenet::data::{Mixture, Source, parse_size_range};
    use oct_acenet::eval::agreement_report;
    let sources = Source::parse_list(&args.sources)?;
    let (alines, depth) = (parse_size_range(&args.native_alines)?, parse_size_range(&args.native_depth)?);
    let mut encoders: Vec<(String, Box<dyn SurfaceEncoder>)> = Vec::new();
    encoders.push(("classical".into(), Box::new(PathSearchEncoder::new(PathSearchParams::default())?)));
    if !args.classical_only {
        let name = args.oct_model.as_ref().map_or("ACE-Net shipped".into(), |d| d.display().to_string());
        encoders.push((name, Box::new(load(&args.oct_model, Task::Oct, dev)?)));
        if let Some(list) = &args.models {
            for pair in list.split(',').filter(|p| !p.is_empty()) {
                let (name, model) = pair.split_once('=').ok_or("--models takes NAME=MODEL pairs")?;
                encoders.push((name.into(), model.parse::<oct_acenet::ModelSpec>()?.open(dev, args.corridor)?));
            }
        }
    }
    let mut report = format!(
        "# acenet-eval --styles: {} frames per source, native {}..{} A-lines x {}..{} depth, seeds from {}\n\
         sheath = outer boundary, tissue = surface where both see it (px, native); presence = agreement over A-lines\n\n",
        args.frames, alines.0, alines.1, depth.0, depth.1, args.first_seed
    );
    let draw =
        |s: Source| Mixture { sources: vec![s], alines, depth }.draw_many(Task::Oct, args.first_seed, args.frames);
    let sets = sources.iter().map(|&s| Ok((s.to_string(), draw(s)?))).collect::<Result<Vec<_>, oct_acenet::Error>>()?;
    report += &agreement_report(&mut encoders, &sets, |name, f, s| {
        if args.verbose {
            eprintln!("{name} {:?}: {:?} quality {:?}", f.image.dim(), s.agreement, s.quality);
        }
    })?;
    Ok(report)
}

fn main() {
    common::exit_on_error(real_main());
}

fn real_main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    if args.frames == 0 {
        return Err("--frames must be positive".into());
    }
    let mode = if args.overwrite { WriteMode::Overwrite } else { WriteMode::CreateNew };
    if let Some(o) = &args.out {
        oct_core::io::check_writable(o, mode).map_err(|e| format!("--out: {e}"))?;
    }
    let dev = Device::flex();
    let report = if args.styles { styles(&args, &dev)? } else { tables(&args, &dev)? };
    print!("{report}");
    if let Some(o) = &args.out {
        oct_core::io::write_text(o, &report, mode)?;
        println!("wrote {}", o.display());
    }
    Ok(())
}

/// The held-out tables: ACE-Net against the classical baselines on OCT and IVUS, and the
/// ablation with `--ablation`.
fn tables(args: &Args, dev: &Device) -> Result<String, Box<dyn std::error::Error>> {
    let mut report = format!(
        "# acenet-eval: {} held-out generated frames per modality, 256 x 256, seeds from {TEST_SEED}\n\
         (JI, DSC: means over frames; MBD in px with the depth-H penalty; presence at {PRESENCE_THRESHOLD})\n",
        args.frames
    );
    let started = Instant::now();

    let oct = Task::Oct.generate_many(256, 256, TEST_SEED, args.frames)?;
    let mut net = load(&args.oct_model, Task::Oct, dev)?;
    for (task, model) in
        [("OCT", net.model().clone()), ("IVUS", load(&args.ivus_model, Task::Ivus, dev)?.model().clone())]
    {
        let parts = model.param_counts();
        let total: usize = parts.iter().map(|p| p.1).sum();
        let list: Vec<String> = parts.iter().map(|(n, c)| format!("{n} {c}")).collect();
        let _ = writeln!(report, "\n{task} model parameters: {total} ({})", list.join(", "));
    }
    let cols = EvalColumns::for_task(Task::Oct);
    let mut rows = vec![evaluate("ACE-Net (small)", &mut net, &[], &cols, &oct)?];
    let mut classical = PathSearchEncoder::new(PathSearchParams::default())?;
    rows.push(evaluate("classical path search", &mut classical, &[("tissue", "tissue surface")], &cols, &oct)?);
    report += &markdown_table("OCT (sheath, mucosa, submucosa, muscularis)", &cols, &rows);

    let ivus = Task::Ivus.generate_many(256, 256, TEST_SEED, args.frames)?;
    let mut net = load(&args.ivus_model, Task::Ivus, dev)?;
    let cols = EvalColumns::for_task(Task::Ivus);
    let mut rows = vec![evaluate("ACE-Net (small)", &mut net, &[], &cols, &ivus)?];
    let mut classical = IvusPathSearchEncoder::default();
    rows.push(evaluate("classical path search + rules", &mut classical, &[], &cols, &ivus)?);
    report += &markdown_table("IVUS (catheter, lumen, wall, plaque, calcium)", &cols, &rows);

    if let Some(dir) = &args.ablation {
        let mut rows = Vec::new();
        for a in oct_acenet::Ablation::ALL {
            let mut m = AceNetEncoder::load(dir.join(a.name()), dev)?;
            rows.push(evaluate(a.label(), &mut m, &[], &cols, &ivus)?);
        }
        report += &markdown_table(&format!("Ablation on IVUS (models in {})", dir.display()), &cols, &rows);
    }
    let _ = writeln!(report, "\n(total {:.0} s)", started.elapsed().as_secs_f64());
    Ok(report)
}
