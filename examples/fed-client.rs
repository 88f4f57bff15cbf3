//! The Rust side of a Flower deployment (`federated/flower/`): everything a site or the
//! server computes, on weight folders (`index.json` + one `<name>.npy` per tensor, see
//! `oct_acenet::federated::Weights`). Flower's Python ClientApp only moves these folders.
//!
//! ```text
//! fed-client init      --out DIR [--tiny] [--seed S]
//! fed-client train     --site-dir SITE --task oct|ivus --received DIR --part all|shared --out DIR
//!                      [--local-epochs E] [--stage early|fine-tune] [--train-size N] [--test-size M]
//!                      [--batch B] [--seed S] [--tiny] [--log DIR]
//! fed-client evaluate  --site-dir SITE --received DIR --part all|shared [--out FILE]
//! fed-client aggregate --update DIR:N [--update DIR:N ...] --out DIR
//! fed-client compare   A B [--tolerance T]
//! ```
//!
//! A site folder holds what never leaves the site: its network (`config.json`, `model.bpk`),
//! Adam state (`optimizer.bpk`) and progress (`site.json`). Its private data are generated
//! from the site's seed (a real site would read its own annotated folder). `train` loads the
//! received part into the site's network (the first call, with `--part all`, creates the
//! site from it), trains, and writes the part the strategy sends back plus `update.json`
//! (`num-examples`, losses). `--log DIR` also keeps the network as it started the round.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::store::ModuleRecord;
use clap::{Parser, Subcommand};
use oct_acenet::AceNetConfig;
use oct_acenet::data::{SHARED_OBJECTS, Task, load_annotated};
use oct_acenet::federated::{Part, Partition, Site, SiteProgress, SiteSpec, Update, Weights, aggregate};
use oct_acenet::learned::{CONFIG_FILE, WEIGHTS_FILE, save_model};
use oct_acenet::train::{Stage, TrainParams};
use serde::{Deserialize, Serialize};

#[derive(Parser, Debug)]
#[command(about = "Rust trainer and aggregator behind the Flower app of federated ACE-Net")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Writes the initial global model (the server's broadcast) as a weights folder.
    Init {
        #[arg(long)]
        out: PathBuf,
        /// Tiny network (64 x 128), for integration tests.
        #[arg(long)]
        tiny: bool,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// One round of local training at a site.
    Train {
        #[arg(long)]
        site_dir: PathBuf,
        /// The site's modality (used when the site folder is created).
        #[arg(long)]
        task: Option<String>,
        /// The weights the server sent.
        #[arg(long)]
        received: PathBuf,
        /// `all` (FedAvg round) or `shared` (PartialFed round): what is loaded and sent back.
        #[arg(long)]
        part: String,
        /// Where the returned weights go (must not exist).
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 1)]
        local_epochs: usize,
        /// `early` or `fine-tune`; by default early for `--part all`, fine-tune for `shared`.
        #[arg(long)]
        stage: Option<String>,
        #[arg(long, default_value_t = 96)]
        train_size: usize,
        #[arg(long, default_value_t = 24)]
        test_size: usize,
        #[arg(long, default_value_t = 8)]
        batch: usize,
        /// Seed of the site's data.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Keep `start/` (the network after loading, before training) under this folder.
        #[arg(long)]
        log: Option<PathBuf>,
        /// Tiny network (must match the server's `init --tiny`).
        #[arg(long)]
        tiny: bool,
        /// Train on this annotated folder (Cartesian PNG + LabelMe JSON with the labels
        /// catheter, lumen, tissue; see docs/formats.md) instead of generated scenes. The
        /// last fifth of the files (sorted by name) is the private test split.
        #[arg(long)]
        data: Option<PathBuf>,
    },
    /// Scores the site's network, with the received part loaded, on its private test split.
    Evaluate {
        #[arg(long)]
        site_dir: PathBuf,
        #[arg(long)]
        received: PathBuf,
        #[arg(long)]
        part: String,
        /// Writes the metrics as JSON here (else stdout).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// FedAvg of weight folders (`DIR:num_examples`), the reference the Flower test checks.
    Aggregate {
        #[arg(long = "update", required = true)]
        updates: Vec<String>,
        #[arg(long)]
        out: PathBuf,
    },
    /// Largest absolute difference between two weights folders over their common tensors;
    /// exits with 1 when above `--tolerance` or when the names differ.
    Compare {
        a: PathBuf,
        b: PathBuf,
        #[arg(long, default_value_t = 0.0)]
        tolerance: f32,
        /// Compare only the tensors of this part (`all`, `shared`, `local`).
        #[arg(long, default_value = "all")]
        part: String,
    },
}

#[derive(Serialize, Deserialize)]
struct SiteFile {
    spec: SiteSpec,
    batch: usize,
    progress: SiteProgress,
    /// The annotated folder the site trains on (`None`: generated scenes).
    #[serde(default)]
    data: Option<PathBuf>,
}

#[derive(Serialize, Deserialize)]
struct UpdateFile {
    #[serde(rename = "num-examples")]
    num_examples: u64,
    site: String,
    loss_total: f32,
    loss_coord_px: f32,
    loss_pixel: f32,
    epochs: u64,
    steps: u64,
}

type Res<T> = Result<T, Box<dyn std::error::Error>>;

fn parse_part(s: &str) -> Res<Part> {
    match s {
        "all" => Ok(Part::All),
        "shared" => Ok(Part::Shared),
        "local" => Ok(Part::Local),
        _ => Err(format!("--part {s:?}: all, shared or local").into()),
    }
}

fn read_json<T: for<'de> Deserialize<'de>>(p: &Path) -> Res<T> {
    let text = std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?;
    Ok(serde_json::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))?)
}

/// How a site is created on its first round.
struct NewSite<'a> {
    task: Option<&'a str>,
    data: Option<&'a Path>,
    tiny: bool,
    train_size: usize,
    test_size: usize,
    batch: usize,
    seed: u64,
}

/// The site's network and private data: an annotated folder, or generated scenes.
fn make_site(spec: SiteSpec, cfg: AceNetConfig, batch: usize, data: Option<&Path>) -> Res<Site> {
    let dev = Device::flex();
    Ok(match data {
        None => Site::new(spec, cfg, TrainParams::default(), batch, NEW_SITE_INIT_SEED, &dev)?,
        Some(dir) => {
            let mut all = load_annotated(dir, &SHARED_OBJECTS, cfg.alines, cfg.depth)?;
            if all.len() < 2 {
                return Err(format!("{}: needs at least 2 annotated images (train + test)", dir.display()).into());
            }
            let test = all.split_off(all.len() - (all.len() / 5).max(1));
            Site::with_samples(spec, cfg, TrainParams::default(), batch, NEW_SITE_INIT_SEED, all, test, &dev)?
        }
    })
}

/// Initialisation seed of a new site's network: irrelevant, the first round loads the
/// broadcast model over it.
const NEW_SITE_INIT_SEED: u64 = 0;

/// Opens the site folder, or creates it from `received` on the first round; returns the
/// site and its batch size.
fn open_site(dir: &Path, received: &Weights, part: Part, new: &NewSite) -> Res<(Site, usize)> {
    let dev = Device::flex();
    let partition = Partition::default();
    let site_file = dir.join("site.json");
    if site_file.exists() {
        let sf: SiteFile = read_json(&site_file)?;
        let cfg: AceNetConfig = read_json(&dir.join(CONFIG_FILE))?;
        let mut site = make_site(sf.spec, cfg.clone(), sf.batch, sf.data.as_deref())?;
        let w = dir.join(WEIGHTS_FILE);
        let record = ModuleRecord::load(&w).map_err(|e| format!("{}: {e}", w.display()))?;
        let model = cfg.init(&dev)?.try_load_record(record).map_err(|e| format!("{}: {e}", w.display()))?;
        site.restore(model, sf.progress);
        let opt = dir.join("optimizer.bpk");
        if opt.exists() {
            site.load_optimizer(&opt)?;
        }
        return Ok((site, sf.batch));
    }
    if part != Part::All {
        return Err(format!(
            "{}: no site state yet, so the first round must send the whole model (--part all)",
            dir.display()
        )
        .into());
    }
    let task = Task::parse(new.task.ok_or("--task is needed to create a site")?)?;
    let cfg = if new.tiny { AceNetConfig::tiny(&SHARED_OBJECTS) } else { AceNetConfig::small(&SHARED_OBJECTS) };
    let name = dir.file_name().map_or_else(|| task.name().to_string(), |n| n.to_string_lossy().to_string());
    let spec = SiteSpec { name, task, train_size: new.train_size, test_size: new.test_size, seed: new.seed };
    let mut site = make_site(spec, cfg, new.batch, new.data)?;
    site.load_global(received, Part::All, &partition)
        .map_err(|e| format!("the received model does not fit this site's network (--tiny {}): {e}", new.tiny))?;
    Ok((site, new.batch))
}

fn save_site(site: &Site, batch: usize, data: Option<PathBuf>, dir: &Path) -> Res<()> {
    save_model(site.config(), &site.model(), dir, true)?;
    site.save_optimizer(&dir.join("optimizer.bpk"))?;
    let sf = SiteFile { spec: site.spec.clone(), batch, progress: site.progress(), data };
    std::fs::write(dir.join("site.json"), serde_json::to_string_pretty(&sf)?)?;
    Ok(())
}

fn main() -> Res<()> {
    let cli = Cli::parse();
    let partition = Partition::default();
    match cli.cmd {
        Cmd::Init { out, tiny, seed } => {
            let cfg = if tiny { AceNetConfig::tiny(&SHARED_OBJECTS) } else { AceNetConfig::small(&SHARED_OBJECTS) };
            let dev = Device::flex();
            dev.seed(seed);
            let w = Weights::from_model(&cfg.init(&dev)?)?;
            w.save_dir(&out, false)?;
            println!("{}: {} tensors, {} values", out.display(), w.len(), w.num_values());
        }
        Cmd::Train {
            site_dir,
            task,
            received,
            part,
            out,
            local_epochs,
            stage,
            train_size,
            test_size,
            batch,
            seed,
            log,
            tiny,
            data,
        } => {
            let part = parse_part(&part)?;
            if part == Part::Local {
                return Err("--part local: a site never sends its local part".into());
            }
            if out.exists() {
                return Err(format!("{}: exists; the returned weights go to a new folder", out.display()).into());
            }
            let stage = match stage.as_deref() {
                None if part == Part::All => Stage::Early,
                None => Stage::FineTune,
                Some("early") => Stage::Early,
                Some("fine-tune") => Stage::FineTune,
                Some(s) => return Err(format!("--stage {s:?}: early or fine-tune").into()),
            };
            let global = Weights::load_dir(&received)?;
            std::fs::create_dir_all(&site_dir)?;
            let new =
                NewSite { task: task.as_deref(), data: data.as_deref(), tiny, train_size, test_size, batch, seed };
            let (mut site, batch) = open_site(&site_dir, &global, part, &new)?;
            site.load_global(&global, part, &partition)?;
            if let Some(log) = &log {
                site.weights()?.save_dir(log.join("start"), true)?;
            }
            let loss = site.train_epochs(local_epochs, stage)?;
            let data = match data {
                Some(d) => Some(std::fs::canonicalize(&d)?),
                None => read_json::<SiteFile>(&site_dir.join("site.json")).ok().and_then(|f| f.data),
            };
            save_site(&site, batch, data, &site_dir)?;
            let sent = site.weights()?.select(part, &partition);
            sent.save_dir(&out, false)?;
            let p = site.progress();
            let meta = UpdateFile {
                num_examples: site.num_examples(),
                site: site.spec.name.clone(),
                loss_total: loss.total,
                loss_coord_px: loss.coord_px,
                loss_pixel: loss.pixel,
                epochs: p.epochs,
                steps: p.steps,
            };
            std::fs::write(out.join("update.json"), serde_json::to_string_pretty(&meta)?)?;
            println!(
                "site {}: {} epochs ({:?}), loss {:.3} (L_c {:.2} px), sent {} tensors",
                site.spec.name,
                local_epochs,
                stage,
                loss.total,
                loss.coord_px,
                sent.len()
            );
        }
        Cmd::Evaluate { site_dir, received, part, out } => {
            let part = parse_part(&part)?;
            let global = Weights::load_dir(&received)?;
            let new = NewSite { task: None, data: None, tiny: false, train_size: 1, test_size: 1, batch: 1, seed: 1 };
            let (mut site, _) = open_site(&site_dir, &global, Part::Shared, &new)?;
            site.load_global(&global, part, &partition)?;
            let scores = site.evaluate(site.test_set())?;
            let n = scores.len().max(1) as f64;
            let mut m = serde_json::Map::new();
            m.insert("num-examples".into(), (site.test_set().len() as u64).into());
            m.insert("dice".into(), (scores.iter().map(|s| s.dice).sum::<f64>() / n).into());
            m.insert("jaccard".into(), (scores.iter().map(|s| s.jaccard).sum::<f64>() / n).into());
            m.insert("mbd".into(), (scores.iter().map(|s| s.mbd).sum::<f64>() / n).into());
            for s in &scores {
                m.insert(format!("dice-{}", s.name), s.dice.into());
            }
            let text = serde_json::to_string_pretty(&m)?;
            match out {
                Some(p) => std::fs::write(p, text)?,
                None => println!("{text}"),
            }
        }
        Cmd::Aggregate { updates, out } => {
            let ups = updates
                .iter()
                .map(|u| {
                    let (dir, n) = u.rsplit_once(':').ok_or_else(|| format!("--update {u:?}: DIR:num_examples"))?;
                    let n: u64 = n.parse().map_err(|_| format!("--update {u:?}: num_examples is not a count"))?;
                    Ok(Update { site: dir.to_string(), num_examples: n, weights: Weights::load_dir(dir)? })
                })
                .collect::<Res<Vec<_>>>()?;
            let spec = ups[0].weights.spec();
            let agg = aggregate(&spec, &ups)?;
            for r in &agg.refused {
                eprintln!("{}", r.error);
            }
            agg.weights.save_dir(&out, false)?;
            println!("{}: FedAvg of {} updates ({} samples)", out.display(), agg.accepted.len(), agg.total_examples);
        }
        Cmd::Compare { a, b, tolerance, part } => {
            let part = parse_part(&part)?;
            let wa = Weights::load_dir(&a)?.select(part, &partition);
            let wb = Weights::load_dir(&b)?.select(part, &partition);
            let (na, nb): (Vec<_>, Vec<_>) =
                (wa.spec().into_iter().map(|s| s.name).collect(), wb.spec().into_iter().map(|s| s.name).collect());
            if na != nb {
                println!("names differ: {} vs {} tensors", na.len(), nb.len());
                std::process::exit(1);
            }
            let d = wa.max_abs_diff(&wb).unwrap_or(0.0);
            println!("max |a - b| = {d:e} over {} tensors ({part:?})", wa.len());
            if d > tolerance {
                std::process::exit(1);
            }
        }
    }
    Ok(())
}
