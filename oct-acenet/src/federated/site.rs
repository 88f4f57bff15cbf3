//! One simulated institution: its private data, network and optimiser.

use crate::data::{SHARED_OBJECTS, Sample, Task};
use crate::learned::AceNetEncoder;
use crate::metrics::ObjectScore;
use crate::net::{AceNet, AceNetConfig};
use crate::train::{Batch, LossParts, Stage, TrainParams, Trainer};
use crate::{Error, Result};
use oct_core::synth::Rng;
use oct_core::text::List;
use serde::{Deserialize, Serialize};
use std::path::Path;

use super::aggregate::Update;
use super::partition::{Part, Partition, Strategy};
use super::weights::Weights;
use burn::module::Module;
use burn::prelude::*;

/// One institution's private data and generation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SiteSpec {
    /// Name (e.g. `oct`).
    pub name: String,
    /// Modality of its images.
    pub task: Task,
    /// Private training samples (generated once from `seed`, augmented every epoch).
    pub train_size: usize,
    /// Private test samples (seeds disjoint from the training ones).
    pub test_size: usize,
    /// Seed of the site's data and augmentation.
    pub seed: u64,
}

impl SiteSpec {
    /// The site's private training and test samples at `(alines, depth)`, labelled with
    /// [`SHARED_OBJECTS`]. Deterministic in the spec.
    pub fn generate(&self, alines: usize, depth: usize) -> Result<(Vec<Sample>, Vec<Sample>)> {
        if self.train_size == 0 {
            return Err(Error::InvalidParameter {
                name: "train_size",
                value: "0".into(),
                expected: "at least 1".into(),
            });
        }
        let base = self.seed.wrapping_mul(1_000_003);
        let gen_range = |first: u64, n: usize| -> Result<Vec<Sample>> {
            self.task.generate_many(alines, depth, first, n)?.into_iter().map(|s| s.into_shared(self.task)).collect()
        };
        let train = gen_range(base, self.train_size)?;
        let test = gen_range(base + 500_000, self.test_size)?;
        Ok((train, test))
    }
}

/// A site's training progress, kept with its model between rounds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SiteProgress {
    /// Local epochs done.
    pub epochs: u64,
    /// Optimisation steps done.
    pub steps: u64,
}

/// One institution: private data, its local network with its optimizer state, local
/// training and evaluation. Images never leave it; [`Site::update`] is what it sends.
pub struct Site {
    /// What the site holds.
    pub spec: SiteSpec,
    trainer: Trainer,
    train: Vec<Sample>,
    test: Vec<Sample>,
    progress: SiteProgress,
    batch: usize,
}

impl Site {
    /// A site with its generated private data ([`SiteSpec::generate`]) and a fresh network
    /// initialised from `init_seed` (a federation then loads the broadcast initial model).
    pub fn new(
        spec: SiteSpec,
        cfg: AceNetConfig,
        params: TrainParams,
        batch: usize,
        init_seed: u64,
        device: &Device,
    ) -> Result<Self> {
        let (train, test) = spec.generate(cfg.alines, cfg.depth)?;
        Self::with_samples(spec, cfg, params, batch, init_seed, train, test, device)
    }

    /// A site with its own samples (e.g. an annotated folder read by
    /// [`crate::data::load_annotated`] with [`SHARED_OBJECTS`]); `spec.train_size` and
    /// `spec.test_size` are set from them.
    ///
    /// Refused: a network or a sample whose objects are not [`SHARED_OBJECTS`], no
    /// training sample, a batch of 0.
    #[allow(clippy::too_many_arguments)]
    pub fn with_samples(
        mut spec: SiteSpec,
        cfg: AceNetConfig,
        params: TrainParams,
        batch: usize,
        init_seed: u64,
        train: Vec<Sample>,
        test: Vec<Sample>,
        device: &Device,
    ) -> Result<Self> {
        if cfg.objects.iter().map(String::as_str).ne(SHARED_OBJECTS) {
            return Err(Error::config(
                "objects",
                cfg.objects.len(),
                format!("a federated network segments {}", List(&SHARED_OBJECTS)),
            ));
        }
        if batch == 0 {
            return Err(Error::InvalidParameter { name: "batch", value: "0".into(), expected: "at least 1".into() });
        }
        if train.is_empty() {
            return Err(Error::InvalidParameter {
                name: "train",
                value: "0".into(),
                expected: "at least one sample".into(),
            });
        }
        for s in train.iter().chain(&test) {
            if s.surfaces.surfaces().iter().map(|x| x.name()).ne(SHARED_OBJECTS) {
                return Err(Error::InvalidParameter {
                    name: "sample",
                    value: List(&s.surfaces.surfaces().iter().map(|x| x.name()).collect::<Vec<_>>()).to_string(),
                    expected: "federated samples are labelled catheter, lumen, tissue (in this order)".into(),
                });
            }
        }
        spec.train_size = train.len();
        spec.test_size = test.len();
        let trainer = Trainer::new(cfg, params, device, init_seed)?;
        Ok(Self { spec, trainer, train, test, progress: SiteProgress::default(), batch })
    }

    /// Replaces the network (e.g. one restored from the site's folder) and the progress.
    pub fn restore(&mut self, model: AceNet, progress: SiteProgress) {
        let dev = self.trainer.device().clone();
        self.trainer.model = model.to_device(&dev).train();
        self.progress = progress;
    }

    /// Restores the optimizer state saved with [`Site::save_optimizer`].
    pub fn load_optimizer(&mut self, path: &Path) -> Result<()> {
        self.trainer.load_optimizer(path)
    }

    /// Saves the optimizer state (it stays at the site).
    pub fn save_optimizer(&self, path: &Path) -> Result<()> {
        self.trainer.save_optimizer(path)
    }

    /// The network configuration.
    pub fn config(&self) -> &AceNetConfig {
        &self.trainer.cfg
    }

    /// The network without autodiff.
    pub fn model(&self) -> AceNet {
        self.trainer.inference_model()
    }

    /// Progress so far.
    pub fn progress(&self) -> SiteProgress {
        self.progress
    }

    /// The private test split.
    pub fn test_set(&self) -> &[Sample] {
        &self.test
    }

    /// `n_c`: the number of private training samples.
    pub fn num_examples(&self) -> u64 {
        self.train.len() as u64
    }

    /// The current weights.
    pub fn weights(&self) -> Result<Weights> {
        Weights::from_model(&self.model())
    }

    /// What the site sends after a round of `strategy` (`None` for local-only).
    pub fn update(&self, strategy: Strategy, partition: &Partition) -> Result<Option<Update>> {
        let Some(part) = strategy.part() else { return Ok(None) };
        Ok(Some(Update {
            site: self.spec.name.clone(),
            num_examples: self.num_examples(),
            weights: self.weights()?.select(part, partition),
        }))
    }

    /// Loads the `part` of global weights into the local network (the rest stays as the
    /// site trained it); the optimizer state is kept.
    pub fn load_global(&mut self, global: &Weights, part: Part, partition: &Partition) -> Result<()> {
        let model = global.apply_to(self.trainer.model.clone(), part, partition)?;
        self.trainer.model = model;
        Ok(())
    }

    /// `epochs` passes over the private training set in a fresh augmented order each, in
    /// batches; returns the mean loss parts. Zero epochs is refused: the update would be
    /// the received weights, sent back as trained.
    pub fn train_epochs(&mut self, epochs: usize, stage: Stage) -> Result<LossParts> {
        if epochs == 0 {
            return Err(Error::InvalidParameter {
                name: "epochs",
                value: "0".into(),
                expected: "at least one local epoch: an untrained update would be sent as trained".into(),
            });
        }
        let mut sum = LossParts::default();
        let mut n = 0usize;
        for _ in 0..epochs {
            let mut rng = Rng::derive(self.spec.seed, 0xFED0_0000 + self.progress.epochs);
            let mut order: Vec<usize> = (0..self.train.len()).collect();
            for i in (1..order.len()).rev() {
                order.swap(i, rng.below(i + 1));
            }
            for chunk in order.chunks(self.batch) {
                let samples =
                    chunk.iter().map(|&i| self.train[i].clone().augment(&mut rng)).collect::<Result<Vec<_>>>()?;
                let batch = Batch::new(&samples, &self.trainer.cfg, self.trainer.device())?;
                let p = self.trainer.step(&batch, stage);
                if !p.total.is_finite() {
                    return Err(Error::model(
                        format!("<site {}>", self.spec.name),
                        format!("training diverged at step {} (loss {})", self.progress.steps, p.total),
                    ));
                }
                sum.total += p.total;
                sum.coord_px += p.coord_px;
                sum.aux_px += p.aux_px;
                sum.presence += p.presence;
                sum.pixel += p.pixel;
                sum.order_px += p.order_px;
                n += 1;
                self.progress.steps += 1;
            }
            self.progress.epochs += 1;
        }
        let k = n.max(1) as f32;
        Ok(LossParts {
            total: sum.total / k,
            coord_px: sum.coord_px / k,
            aux_px: sum.aux_px / k,
            presence: sum.presence / k,
            pixel: sum.pixel / k,
            order_px: sum.order_px / k,
        })
    }

    /// Scores the current network on `samples` (per object, means over the samples).
    pub fn evaluate(&self, samples: &[Sample]) -> Result<Vec<ObjectScore>> {
        AceNetEncoder::new(self.trainer.cfg.clone(), self.model(), &self.trainer.device().clone().inner())?
            .mean_scores(samples)
    }
}
