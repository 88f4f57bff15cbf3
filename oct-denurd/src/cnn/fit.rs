//! The budgeted training run of sec. 2.6 for either branch, with validation, checkpoints,
//! the best network so far, and resume: [`BranchTrainer::fit`].
//!
//! The run follows the staged [`Schedule`] over fractions of the budget. The first stage
//! (`SDS`) cycles through a small fixed set of [`FitParams::sds_clips`] clips; the later
//! ones take fresh clips, generated one at a time on a background thread and never reused.
//! Validation on a fixed set of [`FitParams::val_clips`] clips (their own scene seeds)
//! happens every [`FitParams::val_every_seconds`] and / or
//! [`FitParams::val_every_steps`], and at the end. Each validation writes a checkpoint
//! folder:
//!
//! | file | what |
//! |---|---|
//! | `config.json`, `model.bpk` | the network as it is (a model folder the estimators load) |
//! | `optim.bpk` | the Adam state |
//! | `state.json` | [`Progress`]: steps, time, the next clip, the best validation, the history |
//!
//! and, when the validation error is the lowest so far, the network to the `best` folder.
//! [`BranchTrainer::resume`] restores the checkpoint; the clip stream continues at
//! [`Progress::next_clip`], the first clip not yet drawn (the unused samples of a partly
//! used clip are not replayed, so a resumed run is not bit-identical to an uninterrupted
//! one).
//!
//! ```no_run
//! use oct_denurd::cnn::fit::{Budget, BranchTrainer, FitParams, Progress};
//! use oct_denurd::cnn::nets::WarpNetConfig;
//! use oct_denurd::cnn::train::Branch;
//! use oct_denurd::cnn::ModelConfig;
//!
//! # fn main() -> oct_denurd::Result<()> {
//! let device = burn::prelude::Device::flex();
//! let mut t = BranchTrainer::new(ModelConfig::Warp(WarpNetConfig::default()), &device, 1)?;
//! let plan = FitParams { budget: Budget::minutes(55.0), ..FitParams::new(Branch::A) };
//! let progress = t.fit(&plan, "run/checkpoint".as_ref(), "run".as_ref(), Progress::new(&plan), |_| {})?;
//! println!("best validation {:.3}", progress.best_val);
//! # Ok(()) }
//! ```

use oct_core::params::{Check, Checked};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::Instant;

use burn::optim::ModuleOptimizer;
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::estimators::{ModelConfig, read_folder, save_model};
use super::train::{
    Branch, DataParams, Samples, Schedule, Stage, StepLoss, TRAIN_SEED_OFFSET, Trainee, VALIDATION_SEED_OFFSET,
    generate_clip, optimizer, rotation_samples, rotation_set, warp_samples, warp_set,
};
use crate::{Error, Result};
use oct_core::io::{WriteMode, write_json};
use oct_core::synth::Rng;

/// The Adam state's file in a checkpoint folder.
pub const OPTIMIZER_FILE: &str = "optim.bpk";
/// The progress file in a checkpoint folder.
pub const PROGRESS_FILE: &str = "state.json";

/// When a run stops (one type for both trainers, from `oct-core`).
pub use oct_core::budget::Budget;

/// How [`BranchTrainer::fit`] runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitParams {
    /// When to stop.
    pub budget: Budget,
    /// The staged schedule over fractions of the budget (must be the trained branch's).
    pub schedule: Schedule,
    /// Frame size, clip length and clip source.
    pub data: DataParams,
    /// Seed of the clip streams (and, in the examples, of the initialisation).
    pub seed: u64,
    /// Clips of the fixed validation set.
    pub val_clips: u64,
    /// Clips of the small fixed data set of the `SDS` stage.
    pub sds_clips: u64,
    /// Seconds between validations (the first 20 s after the start).
    pub val_every_seconds: Option<f64>,
    /// Steps between validations.
    pub val_every_steps: Option<u64>,
}

impl FitParams {
    /// The shipped models' plan for `branch`: Table 2.1's schedule, 832 x 512 generator clips,
    /// 55 minutes, 16 validation and 8 small-set clips, validation every 90 s.
    pub fn new(branch: Branch) -> Self {
        Self {
            budget: Budget::minutes(55.0),
            schedule: Schedule::table_2_1(branch),
            data: DataParams::default(),
            seed: 1,
            val_clips: 16,
            sds_clips: 8,
            val_every_seconds: Some(90.0),
            val_every_steps: None,
        }
    }

    /// Checks the plan.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(self.clone())
    }

    fn val_offset(&self) -> u64 {
        VALIDATION_SEED_OFFSET + self.seed * 10_000
    }

    fn train_offset(&self) -> u64 {
        TRAIN_SEED_OFFSET + self.seed * 100_000
    }
}

impl Check for FitParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        self.budget.check()?;
        if self.schedule.stages.is_empty()
            || self.schedule.stages.iter().any(|s| s.batch == 0 || s.lr.is_nan() || s.lr <= 0.0)
        {
            return Err(Error::param("schedule", "", "needs stages, each with batch >= 1 and lr > 0"));
        }
        if self.val_clips == 0 {
            return Err(Error::param("val_clips", 0, "must be >= 1"));
        }
        if self.sds_clips == 0 && self.schedule.has_sds() {
            return Err(Error::param("sds_clips", 0, "the SDS stage needs at least one clip"));
        }
        match (self.val_every_seconds, self.val_every_steps) {
            (None, None) => return Err(Error::param("val_every", "never", "give seconds, steps or both")),
            (Some(s), _) if !(s > 0.0 && s.is_finite()) => {
                return Err(Error::param("val_every_seconds", s, "must be positive"));
            }
            (_, Some(0)) => return Err(Error::param("val_every_steps", 0, "must be >= 1")),
            _ => {}
        }
        self.data.check_values()
    }
}

/// One validation of the history.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// Steps done.
    pub step: u64,
    /// Minutes trained.
    pub minutes: f64,
    /// Stage name.
    pub stage: String,
    /// Samples seen.
    pub samples: u64,
    /// Mean optimised loss since the previous record (NaN before the first step).
    pub train_loss: f32,
    /// Mean main loss since the previous record.
    pub train_main: f32,
    /// Validation error: branch A the warp MSE (px²), branch B the mean rotation error (px).
    pub val: f32,
}

/// Where a run stands: what a checkpoint stores besides the network and the optimiser.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Steps done.
    pub step: u64,
    /// Seconds trained.
    pub seconds: f64,
    /// The next online clip of the training stream.
    pub next_clip: u64,
    /// Samples seen.
    pub samples: u64,
    /// Lowest validation error so far.
    pub best_val: f32,
    /// Every validation.
    pub history: Vec<Record>,
}

impl Progress {
    /// A new run of `plan` (online clips start after the small data set's).
    pub fn new(plan: &FitParams) -> Self {
        Self { step: 0, seconds: 0.0, next_clip: plan.sds_clips, samples: 0, best_val: f32::INFINITY, history: vec![] }
    }

    /// The history as CSV.
    pub fn to_csv(&self) -> String {
        let mut csv = String::from("step,minutes,stage,samples,train_loss,train_main,val\n");
        for r in &self.history {
            csv += &format!(
                "{},{:.3},{},{},{},{},{}\n",
                r.step, r.minutes, r.stage, r.samples, r.train_loss, r.train_main, r.val
            );
        }
        csv
    }

    /// Minutes at which the best validation was reached.
    pub fn best_at_minutes(&self) -> Option<f64> {
        self.history.iter().find(|r| r.val == self.best_val).map(|r| r.minutes)
    }
}

/// What a branch run's `manifest.json` records: how the network was trained and what it
/// scored on its validation clips. [`Manifest::of_run`] fills in what the plan and the
/// progress know; the caller adds the provenance (command line, revision, held-out styles,
/// start, learning-rate scale) and [`Manifest::write`]s it.
#[derive(Debug, Clone, Serialize)]
pub struct Manifest {
    /// `a` or `b`.
    pub branch: String,
    /// The command line that trained it.
    pub command: String,
    /// Seed of the clip streams.
    pub seed: u64,
    /// The source revision.
    pub git_revision: String,
    /// `RAYON_NUM_THREADS` of the run (`default` when unset).
    pub rayon_threads: String,
    /// Minutes trained (a resumed run's time included).
    pub minutes: f64,
    /// Optimisation steps.
    pub steps: u64,
    /// Training samples seen.
    pub samples_seen: u64,
    /// Clips generated (the small fixed set's included).
    pub clips_generated: u64,
    /// Frame size, clip length and source.
    pub data: DataParams,
    /// Catheter styles left out of training (comma-separated, empty for none).
    pub held_out_styles: String,
    /// The model folder it started from, if any.
    pub init: Option<String>,
    /// The factor on every stage's learning rate.
    pub lr_scale: f64,
    /// The staged schedule.
    pub schedule: Schedule,
    /// The network's configuration.
    pub model: ModelConfig,
    /// The validation.
    pub validation: ManifestValidation,
    /// Which network the model folder holds.
    pub shipped_file: String,
}

/// The validation part of a [`Manifest`].
#[derive(Debug, Clone, Serialize)]
pub struct ManifestValidation {
    /// Validation clips.
    pub clips: u64,
    /// The first validation scene seed.
    pub seed_offset: u64,
    /// What the numbers are ([`Branch::metric`]).
    pub metric: String,
    /// The lowest validation error.
    pub best: f32,
    /// When it was reached.
    pub best_at_minutes: Option<f64>,
    /// The last validation error.
    #[serde(rename = "final")]
    pub last: Option<f32>,
}

impl Manifest {
    /// The manifest of a finished run of `plan` on `model`: the plan, the network's
    /// configuration and what `progress` counted. The provenance fields are left empty
    /// (`lr_scale` 1), for the caller to fill in with struct update syntax.
    pub fn of_run(plan: &FitParams, model: &ModelConfig, progress: &Progress) -> Self {
        let branch = model.branch();
        Manifest {
            branch: branch.to_string(),
            command: String::new(),
            seed: plan.seed,
            git_revision: String::new(),
            rayon_threads: std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into()),
            minutes: progress.seconds / 60.0,
            steps: progress.step,
            samples_seen: progress.samples,
            clips_generated: progress.next_clip,
            data: plan.data,
            held_out_styles: String::new(),
            init: None,
            lr_scale: 1.0,
            schedule: plan.schedule.clone(),
            model: model.clone(),
            validation: ManifestValidation {
                clips: plan.val_clips,
                seed_offset: plan.val_offset(),
                metric: branch.metric().into(),
                best: progress.best_val,
                best_at_minutes: progress.best_at_minutes(),
                last: progress.history.last().map(|r| r.val),
            },
            shipped_file: "model.bpk = the best validation checkpoint".into(),
        }
    }

    /// Writes `manifest.json` (pretty JSON) into `dir`, replacing one that is there.
    pub fn write(&self, dir: &Path) -> Result<()> {
        Ok(write_json(dir.join("manifest.json"), self, WriteMode::Overwrite)?)
    }
}

/// What [`BranchTrainer::fit`] reports while it runs.
#[derive(Debug)]
pub enum FitEvent<'a> {
    /// After every step.
    Step {
        /// The stage.
        stage: &'a Stage,
        /// Steps done.
        step: u64,
        /// Seconds trained.
        seconds: f64,
        /// The step's losses.
        loss: StepLoss,
        /// The last validation error (NaN before the first).
        last_val: f32,
        /// Seconds spent waiting for generated clips so far.
        data_wait: f64,
    },
    /// After each validation, once the checkpoint is written.
    Validated {
        /// The history's new record.
        record: &'a Record,
        /// Whether it is the best so far (and was written to the best folder).
        best: bool,
    },
}

/// A branch network with its Adam state, on an autodiff device.
pub struct BranchTrainer {
    trainee: Trainee,
    optim: ModuleOptimizer,
    model: ModelConfig,
    device: Device,
}

fn autodiff(device: &Device) -> Device {
    if device.is_autodiff() { device.clone() } else { device.clone().autodiff() }
}

/// Where a branch's training run starts ([`BranchTrainer::start`]).
#[derive(Debug, Clone, Copy)]
pub enum Start<'a> {
    /// A fresh network initialised from `seed`.
    Fresh {
        /// The initialisation seed.
        seed: u64,
    },
    /// The checkpoint folder written by [`BranchTrainer::fit`].
    Resume(&'a Path),
    /// A model folder of the same configuration (fine-tuning).
    From(&'a Path),
}

impl BranchTrainer {
    /// A trainer of `model` from `start`, with the progress to pass to
    /// [`BranchTrainer::fit`]; a checkpoint or model folder of another configuration is
    /// refused.
    pub fn start(start: Start<'_>, model: &ModelConfig, plan: &FitParams, device: &Device) -> Result<(Self, Progress)> {
        match start {
            Start::Fresh { seed } => Ok((Self::new(model.clone(), device, seed)?, Progress::new(plan))),
            Start::From(dir) => Ok((Self::from_folder(dir, Some(model), device)?, Progress::new(plan))),
            Start::Resume(dir) => {
                let (t, p) = Self::resume(dir, device)?;
                if t.model_config() != model {
                    let got = format!(
                        "{}, whose network differs: {}",
                        dir.display(),
                        oct_core::text::field_differences(t.model_config(), model)
                    );
                    return Err(Error::param("checkpoint", got, "a checkpoint of the network asked for"));
                }
                Ok((t, p))
            }
        }
    }

    /// A fresh network of `model` on `device` (made autodiff), initialised from `seed`.
    pub fn new(model: ModelConfig, device: &Device, seed: u64) -> Result<Self> {
        let device = autodiff(device);
        let trainee = match &model {
            ModelConfig::Warp(c) => Trainee::A(*c, c.init_seeded(&device, seed)?),
            ModelConfig::Rotation(c) => Trainee::B(*c, c.init_seeded(&device, seed)?),
        };
        Ok(Self { trainee, optim: optimizer(), model, device })
    }

    /// The network of a model folder (`config.json` + `model.bpk`), for fine-tuning, with a
    /// fresh optimiser. `expected` (when given) must be the folder's configuration.
    pub fn from_folder(dir: &Path, expected: Option<&ModelConfig>, device: &Device) -> Result<Self> {
        let (cfg, record, name) = read_folder(dir)?;
        if let Some(e) = expected.filter(|e| **e != cfg) {
            let differs = oct_core::text::field_differences(&cfg, e);
            return Err(Error::model(&name, format!("holds another network than the run trains: {differs}")));
        }
        let device = autodiff(device);
        let trainee = match &cfg {
            ModelConfig::Warp(c) => Trainee::A(
                *c,
                oct_nn::weights::load_into(c.skeleton(&device)?, &record)
                    .map_err(|e| Error::model(&name, e.to_string()))?,
            ),
            ModelConfig::Rotation(c) => Trainee::B(
                *c,
                oct_nn::weights::load_into(c.skeleton(&device)?, &record)
                    .map_err(|e| Error::model(&name, e.to_string()))?,
            ),
        };
        Ok(Self { trainee, optim: optimizer(), model: cfg, device })
    }

    /// Restores a checkpoint folder written by [`BranchTrainer::fit`]: the network, the
    /// Adam state and the progress.
    pub fn resume(dir: &Path, device: &Device) -> Result<(Self, Progress)> {
        let mut t = Self::from_folder(dir, None, device)?;
        let opt = dir.join(OPTIMIZER_FILE);
        let rec = burn::optim::OptimizerRecord::load(&opt).map_err(|e| Error::model(opt.display(), e.to_string()))?;
        t.optim = optimizer().load_record(rec);
        let path = dir.join(PROGRESS_FILE);
        let limits = oct_core::io::ReadLimits::default();
        let text = oct_core::io::read_text_bounded(&path, limits.max_text_bytes, "max_text_bytes")
            .map_err(|e| Error::model(path.display(), e.to_string()))?;
        let progress = serde_json::from_str(&text)
            .map_err(|e| Error::model(path.display(), format!("not a progress file: {e}")))?;
        Ok((t, progress))
    }

    /// The configuration trained.
    pub fn model_config(&self) -> &ModelConfig {
        &self.model
    }

    /// The branch trained.
    pub fn branch(&self) -> Branch {
        self.model.branch()
    }

    /// The network and its configuration.
    pub fn trainee(&self) -> &Trainee {
        &self.trainee
    }

    /// Writes the network (without autodiff) as a model folder.
    pub fn save_model(&self, dir: &Path) -> Result<()> {
        match &self.trainee {
            Trainee::A(_, n) => save_model(&self.model, &n.valid(), dir, true),
            Trainee::B(_, n) => save_model(&self.model, &n.valid(), dir, true),
        }
    }

    /// Writes a checkpoint folder: the network, the Adam state, and `progress` (through a
    /// temporary file, so an interrupted write leaves the previous one).
    pub fn save_checkpoint(&self, dir: &Path, progress: &Progress) -> Result<()> {
        self.save_model(dir)?;
        let opt = dir.join(OPTIMIZER_FILE);
        self.optim.to_record().save(&opt).map_err(|e| Error::model(opt.display(), e.to_string()))?;
        Ok(write_json(dir.join(PROGRESS_FILE), progress, WriteMode::Overwrite)?)
    }

    /// The fixed validation set of `plan`.
    pub fn validation_set(&self, plan: &FitParams) -> Result<Samples> {
        self.fixed_set(plan, plan.val_offset(), plan.val_clips, true)
    }

    fn fixed_set(&self, plan: &FitParams, offset: u64, clips: u64, validation: bool) -> Result<Samples> {
        Ok(match &self.trainee {
            Trainee::A(c, _) => Samples::A(warp_set(&plan.data, c, offset, 0, clips, if validation { 1 } else { 3 })?),
            Trainee::B(c, _) => {
                Samples::B(rotation_set(&plan.data, c, offset, 0, clips, if validation { 1.0 } else { 0.0 })?)
            }
        })
    }

    /// Trains until `plan.budget` is spent, from `progress` ([`Progress::new`] for a new
    /// run, or what [`BranchTrainer::resume`] returned). Checkpoints go to
    /// `checkpoint_dir`, the best network so far to `best_dir`.
    pub fn fit(
        &mut self,
        plan: &FitParams,
        checkpoint_dir: &Path,
        best_dir: &Path,
        mut progress: Progress,
        mut on_event: impl FnMut(FitEvent<'_>),
    ) -> Result<Progress> {
        plan.check()?;
        // Branch B learns from the multi-scale weights only: a schedule without them (branch
        // A's) would train nothing.
        if self.branch() == Branch::B && plan.schedule.stages.iter().any(|st| st.beta.iter().sum::<f32>() <= 0.0) {
            return Err(Error::param("schedule", "beta = 0", "branch B needs multi-scale weights in every stage"));
        }
        let val = self.validation_set(plan)?;
        // The small fixed set, drawn only when a stage uses it.
        let sds = match &self.trainee {
            _ if plan.schedule.has_sds() => self.fixed_set(plan, plan.train_offset(), plan.sds_clips, false)?,
            Trainee::A(..) => Samples::A(Vec::new()),
            Trainee::B(..) => Samples::B(Vec::new()),
        };

        // Online clips on a background thread, one at a time, never reused. The thread reads
        // the budget fraction (for branch B's delta_max) from the training loop.
        let fraction = Arc::new(AtomicU64::new(0f64.to_bits()));
        let (tx, rx) = mpsc::sync_channel::<Result<(u64, Samples)>>(3);
        let generator = {
            let (fraction, spec, model, schedule) =
                (fraction.clone(), plan.data, self.model.clone(), plan.schedule.clone());
            let (offset, first) = (plan.train_offset(), progress.next_clip);
            std::thread::spawn(move || {
                for i in first.. {
                    let mut rng = Rng::derive(offset + i, 0xD47A);
                    let f = f64::from_bits(fraction.load(Ordering::Relaxed));
                    let made = generate_clip(&spec, offset, i).and_then(|clip| match &model {
                        ModelConfig::Warp(c) => warp_samples(&clip, &spec, c, 2, &mut rng).map(Samples::A),
                        ModelConfig::Rotation(c) => {
                            rotation_samples(&clip, c, schedule.at(f.min(0.999_999)).delta_max, &mut rng)
                                .map(Samples::B)
                        }
                    });
                    let failed = made.is_err();
                    if tx.send(made.map(|s| (i, s))).is_err() || failed {
                        return;
                    }
                }
            })
        };

        let clock = Instant::now();
        let start = progress.seconds;
        let (mut pool_a, mut pool_b) = (Vec::new(), Vec::new());
        let mut sds_pos = 0usize;
        let mut last_val_at = (-plan.val_every_seconds.unwrap_or(0.0) + 20.0, progress.step);
        let (mut acc_total, mut acc_main, mut acc_n) = (0.0f64, 0.0f64, 0u64);
        let (mut last_val, mut data_wait) = (f32::NAN, 0.0f64);
        loop {
            let seconds = start + clock.elapsed().as_secs_f64();
            let f = plan.budget.fraction(progress.step, seconds / 60.0);
            fraction.store(f.to_bits(), Ordering::Relaxed);
            let done = f >= 1.0;
            let stage = *plan.schedule.at(f.min(0.999_999));
            let elapsed = clock.elapsed().as_secs_f64();
            let due = plan.val_every_seconds.is_some_and(|s| elapsed - last_val_at.0 >= s)
                || plan.val_every_steps.is_some_and(|n| progress.step - last_val_at.1 >= n);
            if done || due {
                last_val_at = (elapsed, progress.step);
                let v = self.trainee.validate(&val)?;
                last_val = v;
                let mean = |s: f64| if acc_n > 0 { (s / acc_n as f64) as f32 } else { f32::NAN };
                progress.history.push(Record {
                    step: progress.step,
                    minutes: seconds / 60.0,
                    stage: stage.name.to_string(),
                    samples: progress.samples,
                    train_loss: mean(acc_total),
                    train_main: mean(acc_main),
                    val: v,
                });
                (acc_total, acc_main, acc_n) = (0.0, 0.0, 0);
                progress.seconds = seconds;
                let best = v < progress.best_val;
                if best {
                    progress.best_val = v;
                    self.save_model(best_dir)?;
                }
                self.save_checkpoint(checkpoint_dir, &progress)?;
                let record = progress.history.last().expect("just pushed");
                on_event(FitEvent::Validated { record, best });
                if done {
                    break;
                }
            }
            // The batch: the small fixed set first, then fresh clips.
            let samples = if stage.name == "SDS" {
                let idx: Vec<usize> = (0..stage.batch).map(|k| (sds_pos + k) % sds.len()).collect();
                sds_pos += stage.batch;
                match &sds {
                    Samples::A(v) => Samples::A(idx.iter().map(|&i| v[i].clone()).collect()),
                    Samples::B(v) => Samples::B(idx.iter().map(|&i| v[i].clone()).collect()),
                }
            } else {
                let tw = Instant::now();
                while pool_a.len() + pool_b.len() < stage.batch {
                    let (i, s) =
                        rx.recv().map_err(|_| Error::model("<training data>", "the clip generator stopped"))??;
                    progress.next_clip = i + 1;
                    match s {
                        Samples::A(v) => pool_a.extend(v),
                        Samples::B(v) => pool_b.extend(v),
                    }
                }
                data_wait += tw.elapsed().as_secs_f64();
                if pool_a.is_empty() {
                    Samples::B(pool_b.drain(..stage.batch).collect())
                } else {
                    Samples::A(pool_a.drain(..stage.batch).collect())
                }
            };
            let loss = self.trainee.step(&mut self.optim, &samples, &stage, &self.device)?;
            progress.step += 1;
            progress.samples += samples.len() as u64;
            (acc_total, acc_main, acc_n) = (acc_total + loss.total as f64, acc_main + loss.main as f64, acc_n + 1);
            let seconds = start + clock.elapsed().as_secs_f64();
            on_event(FitEvent::Step { stage: &stage, step: progress.step, seconds, loss, last_val, data_wait });
        }
        drop(rx);
        let _ = generator.join();
        Ok(progress)
    }
}
