//! Federated ACE-Net across an OCT site and an IVUS site, simulated in one process
//! (thesis sec. 3.5, figs. 3.14 and 3.15). Deterministic for a given seed.
//!
//! ```text
//! cargo run --release --example fed-sim -- --sites oct,ivus --rounds 40 --local-epochs 1 --strategy all
//! ```
//!
//! The experiment is `oct_acenet::federated::simulation` (strategies, schedule and tables
//! are described there); this program prints its tables and writes `tables.txt`,
//! `results.json` and `curves.png` into `--out`.

mod common;

use std::path::PathBuf;
use std::time::Instant;

use burn::prelude::*;
use clap::Parser;
use common::plot::{Axes, CYCLE, Canvas, WHITE};
use oct_acenet::AceNetConfig;
use oct_acenet::data::SHARED_OBJECTS;
use oct_acenet::federated::simulation::{
    Report, RoundProgress, RoundRecord, RunResult, SimulationParams, header, mean_dice, simulate, sites_from_list,
};
use oct_acenet::federated::{SiteSpec, Strategy, Weights};
use oct_core::params::in_range;

#[derive(Parser, Debug)]
#[command(about = "Simulated federated training of ACE-Net across OCT and IVUS sites")]
struct Args {
    /// Sites, by modality, comma-separated (`oct`, `ivus`; a modality may repeat).
    #[arg(long, default_value = "oct,ivus")]
    sites: String,
    /// Federated rounds.
    /// [range: 1 to 10000]
    #[arg(long, value_parser = in_range::<usize>(1, 10000), default_value_t = 40)]
    rounds: usize,
    /// Local epochs per round (passes over a site's private training set).
    /// [range: 1 to 1000]
    #[arg(long, value_parser = in_range::<usize>(1, 1000), default_value_t = 1)]
    local_epochs: usize,
    /// `fedavg`, `partial`, `local-only` (comma-separated), or `all` (the three).
    #[arg(long, default_value = "all")]
    strategy: String,
    /// FedAvg pre-training rounds before PartialFed (strategy `partial`).
    /// [range: 0 to 10000]
    #[arg(long, value_parser = in_range::<usize>(0, 10000), default_value_t = 8)]
    pretrain_rounds: usize,
    /// Rounds in ACE-Net's early stage (lr 1e-3), in every strategy; fine-tuning after.
    /// [range: 0 to 10000]
    #[arg(long, value_parser = in_range::<usize>(0, 10000), default_value_t = 24)]
    early_rounds: usize,
    /// PartialFed averages the BatchNorm running statistics of the shared part too (the
    /// thesis' PartialFed-fix to the letter); by default they stay local like the backbone.
    #[arg(long)]
    share_bn_stats: bool,
    /// Private training samples per site.
    /// [range: 1 to 100000]
    #[arg(long, value_parser = in_range::<usize>(1, 100000), default_value_t = 96)]
    train_size: usize,
    /// Private test samples per site.
    /// [range: 1 to 100000]
    #[arg(long, value_parser = in_range::<usize>(1, 100000), default_value_t = 24)]
    test_size: usize,
    /// Batch size of local training.
    /// [range: 1 to 1024]
    #[arg(long, value_parser = in_range::<usize>(1, 1024), default_value_t = 8)]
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
    common::exit_on_error(real_main());
}

fn real_main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let specs = sites_from_list(&args.sites, args.train_size, args.test_size, args.seed)?;
    let params = SimulationParams {
        rounds: args.rounds,
        local_epochs: args.local_epochs,
        pretrain_rounds: args.pretrain_rounds,
        early_rounds: args.early_rounds,
        share_bn_stats: args.share_bn_stats,
        batch: args.batch,
        seed: args.seed,
    };
    params.check()?;
    let strategies = match args.strategy.as_str() {
        "all" => vec![Strategy::LocalOnly, Strategy::FedAvg, Strategy::PartialFed],
        list => list.split(',').map(|s| Strategy::parse(s.trim())).collect::<Result<_, _>>()?,
    };
    let out = match &args.out {
        Some(p) => {
            std::fs::create_dir_all(p)?;
            p.clone()
        }
        None => oct_core::io::fresh_dir("fed-sim-out")?,
    };
    if let Some(list) = &args.merge {
        let reports = list.split(',').map(|d| Report::load(&PathBuf::from(d.trim()).join("results.json")));
        return finish(Report::merge(reports.collect::<Result<Vec<_>, _>>()?)?, &out);
    }
    let cfg = if args.tiny { AceNetConfig::tiny(&SHARED_OBJECTS) } else { AceNetConfig::small(&SHARED_OBJECTS) };
    // The broadcast initial model, one for every strategy.
    let dev = Device::flex();
    let init = Weights::from_model(&cfg.init_seeded(&dev, args.seed)?)?;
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
    let mut runs = Vec::new();
    for &strategy in &strategies {
        let t0 = Instant::now();
        let on_round = |p: &RoundProgress<'_>| {
            for r in p.refused {
                eprintln!("  round {}: {}", p.round - 1, r.error);
            }
            let (name, n) = (strategy.name(), args.rounds);
            let mut line = format!("{name:>10} round {:>3}/{n} ({:?}, {:?})", p.round, p.strategy, p.stage);
            for r in p.records {
                let (own, cross) = (mean_dice(&r.own), mean_dice(&r.cross));
                line += &format!(" | {} loss {:.3} DSC own {own:.3} cross {cross:.3}", r.site, r.loss_total);
            }
            println!("{line} [{:.0} s]", t0.elapsed().as_secs_f64());
        };
        runs.push(simulate(strategy, &params, &specs, &cfg, &init, &dev, on_round)?);
    }
    let header = header(&params, &specs, &runs, args.tiny.then_some("tiny network"));
    finish(Report { header, sites: specs, runs }, &out)
}

fn finish(report: Report, out: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
    let text = report.tables();
    print!("{text}");
    std::fs::write(out.join("tables.txt"), text.as_bytes())?;
    report.save(&out.join("results.json"))?;
    plot(&report.runs, &report.sites, &out.join("curves.png"))?;
    println!("wrote {}/{{tables.txt, results.json, curves.png}}", out.display());
    Ok(())
}
