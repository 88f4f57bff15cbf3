//! A site's folder between federated rounds: the on-disk protocol of the Flower app's
//! Rust side (`fed-client`), and of any other transport that keeps sites in folders.
//!
//! A site folder holds what never leaves the site:
//!
//! | file | content |
//! |---|---|
//! | `config.json`, `model.bpk` | the site's network (an ACE-Net model folder, [`AceNetEncoder::load`]) |
//! | `optimizer.bpk` | its Adam state |
//! | `site.json` | a [`SiteRecord`]: the [`SiteSpec`], batch size, [`SiteProgress`], data folder |
//!
//! [`SiteStore::open`] restores a site from its folder, or creates it on the first round
//! from the received model ([`NewSite`]); [`SiteStore::save`] writes it back, each file
//! replaced atomically (written beside, then renamed), so a crash mid-save leaves the
//! previous round's state readable. What a site sends back is an [`UpdateRecord`] beside
//! the weights it shares.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::{Part, Partition, Site, SiteProgress, SiteSpec, Weights};
use crate::data::{SHARED_OBJECTS, Task, load_annotated};
use crate::learned::{AceNetEncoder, save_model};
use crate::net::AceNetConfig;
use crate::train::TrainParams;
use crate::{Error, Result};

/// The site's progress file in its folder.
pub const SITE_FILE: &str = "site.json";
/// The site's optimizer state in its folder.
pub const OPTIMIZER_FILE: &str = "optimizer.bpk";

/// Initialisation seed of a new site's network: irrelevant, the first round loads the
/// received model over it.
const NEW_SITE_INIT_SEED: u64 = 0;

/// `site.json`: what a site folder records besides its network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SiteRecord {
    /// The site's data and generation settings.
    pub spec: SiteSpec,
    /// Training batch size.
    pub batch: usize,
    /// Local epochs and steps done.
    pub progress: SiteProgress,
    /// The annotated folder the site trains on (`None`: generated scenes).
    #[serde(default)]
    pub data: Option<PathBuf>,
}

/// `update.json`: what a site reports with the weights it sends back (the Flower app reads
/// `num-examples` as the FedAvg weight).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdateRecord {
    /// Training samples behind the update (the FedAvg weight).
    #[serde(rename = "num-examples")]
    pub num_examples: u64,
    /// The site's name.
    pub site: String,
    /// Mean total loss of the round.
    pub loss_total: f32,
    /// Mean coordinate loss (px).
    pub loss_coord_px: f32,
    /// Mean pixel loss.
    pub loss_pixel: f32,
    /// Local epochs done in total.
    pub epochs: u64,
    /// Optimisation steps done in total.
    pub steps: u64,
}

/// How a site is created on its first round.
#[derive(Debug, Clone, PartialEq)]
pub struct NewSite {
    /// Modality of the site's images (needed to create a site).
    pub task: Option<Task>,
    /// An annotated folder to train on ([`load_annotated`]); `None` generates scenes.
    pub data: Option<PathBuf>,
    /// The tiny network ([`AceNetConfig::tiny`]) instead of the small one.
    pub tiny: bool,
    /// Generated training samples.
    pub train_size: usize,
    /// Generated test samples.
    pub test_size: usize,
    /// Training batch size.
    pub batch: usize,
    /// Seed of the generated data.
    pub seed: u64,
}

/// A site's folder ([module docs](self)).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SiteStore {
    dir: PathBuf,
}

impl SiteStore {
    /// The store in `dir` (nothing is read or created yet).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Whether the folder already holds a site (its `site.json`).
    pub fn exists(&self) -> bool {
        self.dir.join(SITE_FILE).exists()
    }

    /// The site's record (`site.json`).
    pub fn record(&self) -> Result<SiteRecord> {
        read_json(&self.dir.join(SITE_FILE))
    }

    /// Restores the site from its folder, or creates it from `received` on the first round:
    /// a new site needs the whole model (`part` = [`Part::All`]) and `new.task`, and its
    /// network must fit the received model. Returns the site and its batch size.
    pub fn open(&self, received: &Weights, part: Part, new: &NewSite, device: &Device) -> Result<(Site, usize)> {
        if self.exists() {
            let record = self.record()?;
            let saved = AceNetEncoder::load(&self.dir, device)?;
            let mut site =
                make_site(record.spec.clone(), saved.config().clone(), record.batch, record.data.as_deref(), device)?;
            site.restore(saved.model().clone(), record.progress);
            let opt = self.dir.join(OPTIMIZER_FILE);
            if opt.exists() {
                site.load_optimizer(&opt)?;
            }
            return Ok((site, record.batch));
        }
        if part != Part::All {
            return Err(Error::model(
                &self.dir,
                "no site state yet, so the first round must send the whole model (part all)",
            ));
        }
        let Some(task) = new.task else {
            return Err(Error::InvalidParameter {
                name: "task",
                value: "none".into(),
                expected: "a new site needs its modality (oct or ivus)".into(),
            });
        };
        let cfg = if new.tiny { AceNetConfig::tiny(&SHARED_OBJECTS) } else { AceNetConfig::small(&SHARED_OBJECTS) };
        let name = self.dir.file_name().map_or_else(|| task.name().to_string(), |n| n.to_string_lossy().to_string());
        let spec = SiteSpec { name, task, train_size: new.train_size, test_size: new.test_size, seed: new.seed };
        let mut site = make_site(spec, cfg, new.batch, new.data.as_deref(), device)?;
        site.load_global(received, Part::All, &Partition::default()).map_err(|e| {
            Error::model(
                &self.dir,
                format!("the received model does not fit this site's network (tiny {}): {e}", new.tiny),
            )
        })?;
        Ok((site, new.batch))
    }

    /// Writes the site into its folder (network, optimizer, `site.json`), each file
    /// replaced atomically.
    pub fn save(&self, site: &Site, batch: usize, data: Option<PathBuf>) -> Result<()> {
        let staging = self.dir.join(".saving");
        std::fs::create_dir_all(&staging).map_err(|source| io(&staging, source))?;
        save_model(site.config(), &site.model(), &staging, true)?;
        site.save_optimizer(&staging.join(OPTIMIZER_FILE))?;
        let record = SiteRecord { spec: site.spec.clone(), batch, progress: site.progress(), data };
        let text = serde_json::to_string_pretty(&record).map_err(|e| Error::model(SITE_FILE, e.to_string()))?;
        let p = staging.join(SITE_FILE);
        std::fs::write(&p, text).map_err(|source| io(&p, source))?;
        // site.json last: a reader that finds it finds the network it describes.
        for name in [crate::learned::CONFIG_FILE, crate::learned::WEIGHTS_FILE, OPTIMIZER_FILE, SITE_FILE] {
            let (from, to) = (staging.join(name), self.dir.join(name));
            std::fs::rename(&from, &to).map_err(|source| io(&to, source))?;
        }
        std::fs::remove_dir(&staging).map_err(|source| io(&staging, source))
    }
}

/// The site's network and private data: an annotated folder (the last fifth, at least
/// one image, is its test split), or generated scenes.
pub fn make_site(
    spec: SiteSpec,
    cfg: AceNetConfig,
    batch: usize,
    data: Option<&Path>,
    device: &Device,
) -> Result<Site> {
    match data {
        None => Site::new(spec, cfg, TrainParams::default(), batch, NEW_SITE_INIT_SEED, device),
        Some(dir) => {
            let mut all = load_annotated(dir, &SHARED_OBJECTS, cfg.alines, cfg.depth)?;
            if all.len() < 2 {
                return Err(Error::Annotation {
                    file: dir.display().to_string(),
                    reason: format!("needs at least 2 annotated images (train + test), found {}", all.len()),
                });
            }
            let test = all.split_off(all.len() - (all.len() / 5).max(1));
            Site::with_samples(spec, cfg, TrainParams::default(), batch, NEW_SITE_INIT_SEED, all, test, device)
        }
    }
}

/// Reads a JSON file (bounded, as every text file the crates read).
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let limits = oct_core::io::ReadLimits::default();
    let text = oct_core::io::read_text_bounded(path, limits.max_text_bytes, "max_text_bytes")
        .map_err(|e| Error::model(path, e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| Error::model(path, format!("malformed JSON: {e}")))
}

fn io(path: &Path, source: std::io::Error) -> Error {
    Error::Io { path: path.to_path_buf(), source }
}
