//! The Rust side of a Flower deployment (`federated/flower/`): everything a site or the
//! server computes, on weight folders (`index.json` + one `<name>.npy` per tensor, see
//! `oct_acenet::federated::Weights`). Flower's Python ClientApp only moves these folders.
//!
//! ```text
//! fed-client init      --out DIR [--tiny] [--seed S]
//! fed-client train     --site-dir SITE --task oct|ivus --received DIR --part all|shared --out DIR
//!                      [--local-epochs E] [--stage early|fine-tune] [--train-size N] [--test-size M]
//!                      [--batch B] [--seed S] [--tiny] [--log DIR]
//! fed-client evaluate  --site-dir SITE --received DIR --part all|shared [--out FILE [--overwrite]]
//! fed-client aggregate --global DIR [--part all|shared] --update DIR:N [--update DIR:N ...] --out DIR
//! fed-client compare   A B [--tolerance T] [--part all|shared|local]
//! ```
//!
//! A site folder (`oct_acenet::federated::store::SiteStore`) holds what never leaves the
//! site: its network (`config.json`, `model.bpk`), Adam state (`optimizer.bpk`) and
//! progress (`site.json`). Its private data are generated
//! from the site's seed (a real site would read its own annotated folder). `train` loads the
//! received part into the site's network (the first call, with `--part all`, creates the
//! site from it), trains, and writes the part the strategy sends back plus `update.json`
//! (`num-examples`, losses). `--log DIR` also keeps the network as it started the round.

use std::path::PathBuf;

use burn::prelude::*;
use clap::{Parser, Subcommand};
use oct_acenet::AceNetConfig;
use oct_acenet::data::{SHARED_OBJECTS, Task};
use oct_acenet::federated::{NewSite, Part, Partition, SiteStore, Update, UpdateRecord, Weights, aggregate};
use oct_acenet::train::Stage;
use oct_core::params::in_range;

#[derive(Parser, Debug)]
#[command(about = "Rust trainer and aggregator behind the Flower app of federated ACE-Net")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
    /// Where the networks run: `cpu`, `cuda[:N]` or `wgpu[:N]` (the GPU backends need the `cuda` /
    /// `wgpu` cargo feature).
    #[arg(long, global = true, default_value = "cpu")]
    device: oct_acenet::device::DeviceChoice,
}

/// The device chosen by `--device`, set once at start.
static DEVICE: std::sync::OnceLock<Device> = std::sync::OnceLock::new();

fn device() -> Device {
    DEVICE.get().cloned().unwrap_or_else(Device::flex)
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
        /// Seed of the initial weights.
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
        /// Passes over the site's private training set this round.
        /// [range: 1 to 1000]
        #[arg(long, value_parser = in_range::<usize>(1, MAX_LOCAL_EPOCHS), default_value_t = 1)]
        local_epochs: usize,
        /// `early` or `fine-tune`; by default early for `--part all`, fine-tune for `shared`.
        #[arg(long)]
        stage: Option<String>,
        /// Generated training samples of the site (without `--data`).
        /// [range: 1 to 20000]
        #[arg(long, value_parser = in_range::<usize>(1, MAX_GENERATED_SAMPLES), default_value_t = 96)]
        train_size: usize,
        /// Generated test samples of the site (without `--data`).
        /// [range: 1 to 20000]
        #[arg(long, value_parser = in_range::<usize>(1, MAX_GENERATED_SAMPLES), default_value_t = 24)]
        test_size: usize,
        /// Batch size of local training.
        /// [range: 1 to 1024]
        #[arg(long, value_parser = in_range::<usize>(1, 1024), default_value_t = 8)]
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
        /// Replace an existing `--out` file.
        #[arg(long)]
        overwrite: bool,
    },
    /// FedAvg of weight folders (`DIR:num_examples`), the reference the Flower test checks.
    /// Every update is checked against the server's current global model (`--global`, the
    /// `--part` of it this round averages), never against another update; a folder named
    /// twice (however spelled) counts once.
    Aggregate {
        /// The server's current global model: it defines the tensor names and shapes.
        #[arg(long)]
        global: PathBuf,
        /// The part of the global model this round averages (`all` or `shared`).
        #[arg(long, default_value = "all")]
        part: String,
        #[arg(long = "update", required = true)]
        updates: Vec<String>,
        #[arg(long)]
        out: PathBuf,
    },
    /// Largest absolute difference between two weights folders; exits with 1 when above
    /// `--tolerance`, when the tensor names or shapes differ or when a value is not finite.
    Compare {
        a: PathBuf,
        b: PathBuf,
        /// Largest accepted absolute difference.
        /// [range: 0 to 1e30]
        #[arg(long, value_parser = in_range::<f32>(0.0, 1e30), default_value_t = 0.0)]
        tolerance: f32,
        /// Compare only the tensors of this part (`all`, `shared`, `local`).
        #[arg(long, default_value = "all")]
        part: String,
    },
}

type Res<T> = Result<T, Box<dyn std::error::Error>>;

/// Most local epochs in one round.
const MAX_LOCAL_EPOCHS: usize = 1000;
/// Most generated samples a site holds (train or test).
const MAX_GENERATED_SAMPLES: usize = 20_000;

fn parse_part(s: &str) -> Res<Part> {
    match s {
        "all" => Ok(Part::All),
        "shared" => Ok(Part::Shared),
        "local" => Ok(Part::Local),
        _ => Err(format!("--part {s:?}: all, shared or local").into()),
    }
}

fn main() {
    if let Err(e) = real_main() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn real_main() -> Res<()> {
    let cli = Cli::parse();
    let _ = DEVICE.set(cli.device.device()?);
    let partition = Partition::default();
    match cli.cmd {
        Cmd::Init { out, tiny, seed } => {
            let cfg = if tiny { AceNetConfig::tiny(&SHARED_OBJECTS) } else { AceNetConfig::small(&SHARED_OBJECTS) };
            let dev = device();
            let w = Weights::from_model(&cfg.init_seeded(&dev, seed)?)?;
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
            if local_epochs == 0 {
                return Err("--local-epochs 0: the update would be the received weights, sent as trained".into());
            }
            if local_epochs > MAX_LOCAL_EPOCHS {
                return Err(format!("--local-epochs {local_epochs}: at most {MAX_LOCAL_EPOCHS} per round").into());
            }
            for (flag, v) in [("--train-size", train_size), ("--test-size", test_size)] {
                if v == 0 || v > MAX_GENERATED_SAMPLES {
                    return Err(format!(
                        "{flag} {v}: 1 to {MAX_GENERATED_SAMPLES} generated samples (each is held in memory; \
                         train on a larger set with --data DIR)"
                    )
                    .into());
                }
            }
            if batch == 0 || batch > 256 {
                return Err(format!("--batch {batch}: 1 to 256").into());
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
            std::fs::create_dir_all(&site_dir).map_err(|e| format!("--site-dir {}: {e}", site_dir.display()))?;
            let task = task.as_deref().map(Task::parse).transpose()?;
            let new = NewSite { task, data: data.clone(), tiny, train_size, test_size, batch, seed };
            let store = SiteStore::new(&site_dir);
            let (mut site, batch) = store.open(&global, part, &new, &device())?;
            site.load_global(&global, part, &partition)
                .map_err(|e| format!("--received {}: {e}", received.display()))?;
            if let Some(log) = &log {
                site.weights()?.save_dir(log.join("start"), true)?;
            }
            let loss = site.train_epochs(local_epochs, stage)?;
            let data = match data {
                Some(d) => Some(std::fs::canonicalize(&d).map_err(|e| format!("--data {}: {e}", d.display()))?),
                None => store.record().ok().and_then(|r| r.data),
            };
            store.save(&site, batch, data)?;
            let sent = site.weights()?.select(part, &partition);
            sent.save_dir(&out, false)?;
            let p = site.progress();
            let meta = UpdateRecord {
                num_examples: site.num_examples(),
                site: site.spec.name.clone(),
                loss_total: loss.total,
                loss_coord_px: loss.coord_px,
                loss_pixel: loss.pixel,
                epochs: p.epochs,
                steps: p.steps,
            };
            let p = out.join("update.json");
            std::fs::write(&p, serde_json::to_string_pretty(&meta)?).map_err(|e| format!("{}: {e}", p.display()))?;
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
        Cmd::Evaluate { site_dir, received, part, out, overwrite } => {
            let part = parse_part(&part)?;
            if let Some(p) = &out
                && p.exists()
                && !overwrite
            {
                return Err(format!("--out {}: exists; pass --overwrite to replace it", p.display()).into());
            }
            let global = Weights::load_dir(&received)?;
            let new = NewSite { task: None, data: None, tiny: false, train_size: 1, test_size: 1, batch: 1, seed: 1 };
            let (mut site, _) = SiteStore::new(&site_dir).open(&global, Part::Shared, &new, &device())?;
            site.load_global(&global, part, &partition)
                .map_err(|e| format!("--received {}: {e}", received.display()))?;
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
                Some(p) => std::fs::write(&p, text).map_err(|e| format!("--out {}: {e}", p.display()))?,
                None => println!("{text}"),
            }
        }
        Cmd::Aggregate { global, part, updates, out } => {
            let part = parse_part(&part)?;
            if part == Part::Local {
                return Err("--part local: the server never averages the sites' local parts".into());
            }
            if out.exists() {
                return Err(format!("--out {}: exists; the global model goes to a new folder", out.display()).into());
            }
            let expected = Weights::load_dir(&global)
                .map_err(|e| format!("--global {}: {e}", global.display()))?
                .select(part, &partition)
                .spec();
            let mut ups = Vec::new();
            let mut unreadable = Vec::new();
            for u in &updates {
                let (dir, n) = u.rsplit_once(':').ok_or_else(|| format!("--update {u:?}: DIR:num_examples"))?;
                let n: u64 = n.parse().map_err(|_| format!("--update {u:?}: num_examples is not a count"))?;
                // The canonical path names the site, so one folder spelled two ways is one site.
                let site =
                    std::fs::canonicalize(dir).map_err(|e| format!("--update {u:?}: {e}"))?.display().to_string();
                match Weights::load_dir_expecting(dir, &expected) {
                    Ok(weights) => ups.push(Update { site, num_examples: n, weights }),
                    Err(e) => unreadable.push(format!("update {site} refused: {e}")),
                }
            }
            for r in &unreadable {
                eprintln!("{r}");
            }
            if ups.is_empty() {
                return Err(format!("no valid update: {}", unreadable.join("; ")).into());
            }
            let agg = aggregate(&expected, &ups)?;
            for r in &agg.refused {
                eprintln!("{}", r.error);
            }
            agg.weights.save_dir(&out, false)?;
            println!(
                "{}: FedAvg of {} updates ({} samples), {} refused",
                out.display(),
                agg.accepted.len(),
                agg.total_examples,
                agg.refused.len() + unreadable.len()
            );
        }
        Cmd::Compare { a, b, tolerance, part } => {
            if !(tolerance.is_finite() && tolerance >= 0.0) {
                return Err(format!("--tolerance {tolerance}: a finite number >= 0").into());
            }
            let part = parse_part(&part)?;
            let wa = Weights::load_dir(&a)?.select(part, &partition);
            let wb = Weights::load_dir(&b)?.select(part, &partition);
            match wa.compare(&wb) {
                Err(e) => {
                    println!("not comparable: {e}");
                    std::process::exit(1);
                }
                Ok(d) => {
                    println!("max |a - b| = {d:e} over {} tensors ({part:?})", wa.len());
                    if d > tolerance {
                        std::process::exit(1);
                    }
                }
            }
        }
    }
    Ok(())
}
