//! Federated ACE-Net across an OCT site and an IVUS site, simulated in one process
//! (thesis sec. 3.5, figs. 3.14 and 3.15). Deterministic for a given seed.
//!
//! ```text
//! cargo run --release --example fed-sim -- --sites oct,ivus --rounds 40 --local-epochs 1 --strategy all
//! ```
//!
//! Every site holds a private, generated training set of its own modality (`--train-size`)
//! and a private test split; only weights cross between sites. All strategies start from one
//! broadcast initial model and run the same local epochs per round:
//!
//! - `local-only`: no communication (the baseline);
//! - `fedavg`: every round averages the whole network (eq. 3.5, weighted by sample counts);
//! - `partial`: FedAvg for `--pretrain-rounds`, then PartialFed-fix (the backbone stays
//!   local, the A-line branches, fusion and encoders are averaged).
//!
//! Rounds before `--early-rounds` use ACE-Net's early stage (backbone by the pixel loss
//! only, lr 1e-3), later rounds its fine-tuning (lr 1e-4), in every strategy alike.
//!
//! Prints the cross-domain table (each site's model on the other modality, fig. 3.14) and
//! the local table (each site on its own modality, fig. 3.15), writes `curves.png`,
//! `results.json` and `tables.txt` into `--out`.

mod common;

use std::io::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use burn::prelude::*;
use clap::Parser;
use common::plot::{Axes, CYCLE, Canvas, WHITE};
use oct_acenet::AceNetConfig;
use oct_acenet::data::{SHARED_OBJECTS, Sample, Task};
use oct_acenet::federated::{Federation, Partition, Schedule, Site, SiteSpec, Strategy, Weights};
use oct_acenet::metrics::ObjectScore;
use oct_acenet::train::TrainParams;
use serde::{Deserialize, Serialize};

/// Which strategies run (`--strategy`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum StrategyArg {
    /// FedAvg: every weight averaged.
    Fedavg,
    /// PartialFed: the shared encoder averaged, the heads kept at the sites.
    Partial,
    /// Each site trains alone.
    LocalOnly,
    /// The three, for both tables.
    All,
}

#[derive(Parser, Debug)]
#[command(about = "Simulated federated training of ACE-Net across OCT and IVUS sites")]
struct Args {
    /// Sites, by modality, comma-separated (`oct`, `ivus`; a modality may repeat).
    #[arg(long, default_value = "oct,ivus")]
    sites: String,
    /// Federated rounds.
    #[arg(long, default_value_t = 40)]
    rounds: usize,
    /// Local epochs per round (passes over a site's private training set).
    #[arg(long, default_value_t = 1)]
    local_epochs: usize,
    /// `fedavg`, `partial`, `local-only`, or `all` (the three, for both tables).
    #[arg(long, value_enum, default_value_t = StrategyArg::All)]
    strategy: StrategyArg,
    /// FedAvg pre-training rounds before PartialFed (strategy `partial`).
    #[arg(long, default_value_t = 8)]
    pretrain_rounds: usize,
    /// Rounds in ACE-Net's early stage (lr 1e-3), in every strategy; fine-tuning after.
    #[arg(long, default_value_t = 24)]
    early_rounds: usize,
    /// PartialFed averages the BatchNorm running statistics of the shared part too (the
    /// thesis' PartialFed-fix to the letter); by default they stay local like the backbone.
    #[arg(long)]
    share_bn_stats: bool,
    /// Private training samples per site.
    #[arg(long, default_value_t = 96)]
    train_size: usize,
    /// Private test samples per site.
    #[arg(long, default_value_t = 24)]
    test_size: usize,
    /// Batch size of local training.
    #[arg(long, default_value_t = 8)]
    batch: usize,
    /// Seed of the data, the initial model and the augmentation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Use the tiny network (64 x 128) instead of the small one (256 x 256): plumbing checks only.
    #[arg(long)]
    tiny: bool,
    /// Output folder (a fresh `fed-sim-out[-N]` by default).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Instead of training, merge the `results.json` of earlier runs (comma-separated
    /// folders, e.g. one process per strategy) into one set of tables and curves.
    #[arg(long)]
    merge: Option<String>,
}

/// What `results.json` holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Report {
    header: String,
    sites: Vec<SiteSpec>,
    runs: Vec<RunResult>,
}

/// Scores of one site's model after one round: on its own modality and on each other one.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RoundRecord {
    round: usize,
    site: String,
    /// Mean training loss parts of the round's local epochs.
    loss_total: f32,
    loss_coord_px: f32,
    loss_pixel: f32,
    own: Vec<ObjectScore>,
    cross: Vec<ObjectScore>,
    /// On its own modality after the round's local epochs, before the aggregation (what a
    /// site would keep if it stopped after local training). Equal to `own` for local-only.
    #[serde(default)]
    own_local: Vec<ObjectScore>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct RunResult {
    strategy: String,
    /// Local epochs per round of this run (curves are drawn against epochs).
    #[serde(default)]
    local_epochs: usize,
    rounds: Vec<RoundRecord>,
    seconds: f64,
}

fn mean_dice(s: &[ObjectScore]) -> f64 {
    s.iter().map(|o| o.dice).sum::<f64>() / s.len().max(1) as f64
}

/// The test samples a site did not see: every other modality's test split, pooled.
fn cross_set(tests: &[(Task, Vec<Sample>)], task: Task) -> Vec<Sample> {
    tests.iter().filter(|(t, _)| *t != task).flat_map(|(_, s)| s.iter().cloned()).collect()
}

fn run(
    strategy: Strategy,
    args: &Args,
    specs: &[SiteSpec],
    cfg: &AceNetConfig,
    init: &Weights,
) -> Result<RunResult, Box<dyn std::error::Error>> {
    let t0 = Instant::now();
    let dev = Device::flex();
    let partition = if args.share_bn_stats { Partition::backbone_only() } else { Partition::default() };
    let sites = specs
        .iter()
        .map(|s| Site::new(s.clone(), cfg.clone(), TrainParams::default(), args.batch, args.seed, &dev))
        .collect::<Result<Vec<_>, _>>()?;
    let mut fed = Federation::new(sites, partition)?;
    fed.broadcast(init)?;
    let tests: Vec<(Task, Vec<Sample>)> = fed.sites().iter().map(|s| (s.spec.task, s.test_set().to_vec())).collect();
    let schedule = Schedule {
        pretrain_rounds: args.pretrain_rounds.min(args.rounds),
        finetune_rounds: args.rounds.saturating_sub(args.pretrain_rounds),
    };
    let mut records = Vec::new();
    for round in 0..args.rounds {
        let stage = Schedule::stage(round, args.early_rounds);
        let this = match strategy {
            Strategy::PartialFed => schedule.strategy(round),
            s => s,
        };
        let outcome = fed.round(this, stage, args.local_epochs, true)?;
        for r in outcome.aggregation.iter().flat_map(|a| &a.refused) {
            eprintln!("  round {round}: {}", r.error);
        }
        let (losses, mut own_local) = (outcome.losses, outcome.local_scores.into_iter());
        let sites = fed.sites();
        let mut line =
            format!("{:>10} round {:>3}/{} ({:?}, {:?})", strategy.name(), round + 1, args.rounds, this, stage);
        for (s, l) in sites.iter().zip(&losses) {
            let own = s.evaluate(s.test_set())?;
            let own_local = own_local.next().unwrap_or_else(|| own.clone());
            let cross_samples = cross_set(&tests, s.spec.task);
            let cross = if cross_samples.is_empty() { Vec::new() } else { s.evaluate(&cross_samples)? };
            line += &format!(
                " | {} loss {:.3} DSC own {:.3} cross {:.3}",
                s.spec.name,
                l.total,
                mean_dice(&own),
                mean_dice(&cross)
            );
            records.push(RoundRecord {
                round: round + 1,
                site: s.spec.name.clone(),
                loss_total: l.total,
                loss_coord_px: l.coord_px,
                loss_pixel: l.pixel,
                own,
                cross,
                own_local,
            });
        }
        println!("{line} [{:.0} s]", t0.elapsed().as_secs_f64());
    }
    let name = if strategy == Strategy::PartialFed && args.share_bn_stats {
        "partial-bn".to_string()
    } else {
        strategy.name().to_string()
    };
    Ok(RunResult {
        strategy: name,
        local_epochs: args.local_epochs,
        rounds: records,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

fn last<'a>(r: &'a RunResult, site: &str) -> Option<&'a RoundRecord> {
    r.rounds.iter().rev().find(|x| x.site == site)
}

fn table(
    title: &str,
    results: &[RunResult],
    specs: &[SiteSpec],
    pick: fn(&RoundRecord) -> &Vec<ObjectScore>,
    what: fn(&SiteSpec) -> String,
) -> String {
    let mut t = format!("\n{title}\n");
    t += &format!("{:<8} {:<20} {:<11}", "site", "tested on", "strategy");
    for o in SHARED_OBJECTS {
        t += &format!(" {:>22}", format!("{o} JI/DSC/MBD"));
    }
    t += &format!(" {:>9}\n", "mean DSC");
    for s in specs {
        for r in results {
            let Some(rec) = last(r, &s.name) else { continue };
            let sc = pick(rec);
            if sc.is_empty() {
                continue;
            }
            t += &format!("{:<8} {:<20} {:<11}", s.name, what(s), r.strategy);
            for o in sc {
                t += &format!(" {:>22}", format!("{:.3}/{:.3}/{:.2}", o.jaccard, o.dice, o.mbd));
            }
            t += &format!(" {:>9.3}\n", mean_dice(sc));
        }
    }
    t
}

fn plot(results: &[RunResult], specs: &[SiteSpec], path: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
    let w = 480.0;
    let mut c = Canvas::new(1200, 860, WHITE);
    let epochs = |r: &RunResult, x: &RoundRecord| (x.round * r.local_epochs.max(1)) as f64;
    let xmax = results.iter().flat_map(|r| r.rounds.iter().map(|x| epochs(r, x))).fold(1.0, f64::max);
    // (title, y label, value of a record, y range; (0, 0) = fit)
    type Panel = (&'static str, &'static str, fn(&RoundRecord) -> f64, (f64, f64));
    let panels: [Panel; 4] = [
        ("own modality", "mean DSC", |r| mean_dice(&r.own), (0.0, 1.0)),
        ("other modality", "mean DSC", |r| mean_dice(&r.cross), (0.0, 1.0)),
        ("pixel loss L_I (backbone)", "L_I", |r| r.loss_pixel as f64, (0.0, 0.0)),
        ("coordinate loss L_c", "px", |r| r.loss_coord_px as f64, (0.0, 0.0)),
    ];
    for (k, (title, ylabel, f, yr)) in panels.iter().enumerate() {
        let ymax = if yr.1 > 0.0 {
            yr.1
        } else {
            results.iter().flat_map(|r| r.rounds.iter().map(f)).fold(1e-6, f64::max) * 1.05
        };
        let ax = Axes {
            left: 80.0 + (k % 2) as f64 * (w + 80.0),
            top: 50.0 + (k / 2) as f64 * 410.0,
            width: w,
            height: 320.0,
            x: (0.0, xmax.max(2.0)),
            y: (0.0, ymax),
        };
        ax.draw(&mut c, title, "local epochs", ylabel);
        let mut row = 0;
        for (ri, r) in results.iter().enumerate() {
            for (si, s) in specs.iter().enumerate() {
                let pts: Vec<_> = r.rounds.iter().filter(|x| x.site == s.name).map(|x| (epochs(r, x), f(x))).collect();
                let dash = if si == 0 { None } else { Some((6.0, 4.0)) };
                ax.polyline(&mut c, &pts, CYCLE[ri % CYCLE.len()], 2.0, dash);
                ax.legend(&mut c, row, &format!("{} @ {}", r.strategy, s.name), CYCLE[ri % CYCLE.len()], dash);
                row += 1;
            }
        }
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
    if args.rounds == 0 || args.local_epochs == 0 {
        return Err("--rounds and --local-epochs must be at least 1".into());
    }
    let strategies: Vec<Strategy> = match args.strategy {
        StrategyArg::All => vec![Strategy::LocalOnly, Strategy::FedAvg, Strategy::PartialFed],
        StrategyArg::Fedavg => vec![Strategy::FedAvg],
        StrategyArg::Partial => vec![Strategy::PartialFed],
        StrategyArg::LocalOnly => vec![Strategy::LocalOnly],
    };
    let mut specs: Vec<SiteSpec> = Vec::new();
    for (i, name) in args.sites.split(',').map(str::trim).enumerate() {
        let task = Task::parse(name)?;
        let n = specs.iter().filter(|s| s.task == task).count();
        let name = if n == 0 { name.to_string() } else { format!("{name}{}", n + 1) };
        specs.push(SiteSpec {
            name,
            task,
            train_size: args.train_size,
            test_size: args.test_size,
            seed: args.seed * 101 + i as u64,
        });
    }
    if specs.len() < 2 {
        return Err("a federation needs at least two --sites".into());
    }
    let cfg = if args.tiny { AceNetConfig::tiny(&SHARED_OBJECTS) } else { AceNetConfig::small(&SHARED_OBJECTS) };
    if let Some(list) = &args.merge {
        let mut merged: Option<Report> = None;
        for dir in list.split(',') {
            let path = PathBuf::from(dir.trim()).join("results.json");
            let r: Report =
                serde_json::from_str(&std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?)
                    .map_err(|e| format!("{}: {e}", path.display()))?;
            match &mut merged {
                None => merged = Some(r),
                Some(m) => {
                    if m.sites != r.sites {
                        return Err(format!("{}: other sites than the first run", path.display()).into());
                    }
                    if !m.header.contains(&r.header) {
                        m.header = format!("{}\n{}", m.header, r.header);
                    }
                    m.runs.extend(r.runs);
                }
            }
        }
        let report = merged.ok_or("--merge needs at least one folder")?;
        let out = match &args.out {
            Some(p) => {
                std::fs::create_dir_all(p)?;
                p.clone()
            }
            None => oct_core::io::fresh_dir("fed-sim-out")?,
        };
        return finish(report, &out);
    }
    let out = match &args.out {
        Some(p) => {
            std::fs::create_dir_all(p)?;
            p.clone()
        }
        None => oct_core::io::fresh_dir("fed-sim-out")?,
    };
    // The broadcast initial model, one for every strategy.
    let dev = Device::flex();
    dev.seed(args.seed);
    let init = Weights::from_model(&cfg.init(&dev)?)?;
    println!(
        "sites {} | {} train / {} test samples each | {} rounds x {} local epochs, batch {} | network {}x{} ({} values)",
        specs.iter().map(|s| format!("{} ({})", s.name, s.task.name())).collect::<Vec<_>>().join(", "),
        args.train_size,
        args.test_size,
        args.rounds,
        args.local_epochs,
        args.batch,
        cfg.alines,
        cfg.depth,
        init.num_values()
    );
    let mut results = Vec::new();
    for s in &strategies {
        results.push(run(*s, &args, &specs, &cfg, &init)?);
    }
    let header = format!(
        "fed-sim {}: sites {}, {} rounds ({} FedAvg pre-training for `partial`, {} early-stage), {} local epochs, \
         {} train / {} test per site, batch {}, seed {}{}{}",
        results.iter().map(|r| r.strategy.as_str()).collect::<Vec<_>>().join(","),
        args.sites,
        args.rounds,
        args.pretrain_rounds,
        args.early_rounds,
        args.local_epochs,
        args.train_size,
        args.test_size,
        args.batch,
        args.seed,
        if args.tiny { ", tiny network" } else { "" },
        if args.share_bn_stats { ", BatchNorm statistics shared" } else { "" }
    );
    finish(Report { header, sites: specs, runs: results }, &out)
}

fn finish(report: Report, out: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
    let (results, specs) = (&report.runs, &report.sites);
    let mut text = format!("{}\n", report.header);
    text += &table(
        "Cross-domain (fig. 3.14): each site's final model on the other modality's test split",
        results,
        specs,
        |r| &r.cross,
        |s| {
            let others: Vec<&str> = ["oct", "ivus"].into_iter().filter(|t| *t != s.task.name()).collect();
            others.join("+")
        },
    );
    text += &table(
        "Local (fig. 3.15): each site's final model on its own modality's test split",
        results,
        specs,
        |r| &r.own,
        |s| s.task.name().to_string(),
    );
    text += &table(
        "Local, before the last aggregation: each site's model after its last local epochs, on its own modality",
        results,
        specs,
        |r| if r.own_local.is_empty() { &r.own } else { &r.own_local },
        |s| s.task.name().to_string(),
    );
    text += "\nMBD in pixels of the 256-deep (tiny: 128) frames; presence at 0.6.\n";
    for r in results {
        text += &format!("{}: {:.0} s\n", r.strategy, r.seconds);
    }
    print!("{text}");
    std::fs::File::create(out.join("tables.txt"))?.write_all(text.as_bytes())?;
    std::fs::write(out.join("results.json"), serde_json::to_string_pretty(&report)?)?;
    plot(results, specs, &out.join("curves.png"))?;
    println!("wrote {}/{{tables.txt, results.json, curves.png}}", out.display());
    Ok(())
}
