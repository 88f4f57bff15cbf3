//! The budgeted training loop of sec. 3.3.6, with validation, checkpoints and resume:
//! [`Trainer::fit`].
//!
//! A run draws fresh batches from a [`TrainingData`] (generated scenes, never repeated, or
//! a user's annotated frames), augments them, and spends the first
//! [`FitParams::stage1_fraction`] of the budget in [`Stage::Early`] and the rest in
//! [`Stage::FineTune`]. Every [`FitParams::val_every`] steps it scores the network on a
//! fixed validation set and writes a checkpoint folder:
//!
//! | file | what |
//! |---|---|
//! | `config.json`, `model.bpk` | the network (a model folder [`AceNetEncoder::load`] reads) |
//! | `optimizer.bpk` | the Adam state |
//! | `progress.json` | [`Progress`]: steps, samples drawn, minutes, the validation history |
//!
//! [`Trainer::resume`] restores all three, so a resumed run draws the batches an
//! uninterrupted one would have drawn: the sample stream is indexed by
//! [`Progress::samples`].
//!
//! ```no_run
//! use oct_acenet::data::{Mixture, Source, Task};
//! use oct_acenet::fit::{Budget, FitParams, Progress, TrainingData};
//! use oct_acenet::train::{TrainParams, Trainer};
//! use oct_acenet::AceNetConfig;
//!
//! # fn main() -> oct_acenet::Result<()> {
//! let device = burn::prelude::Device::default();
//! let cfg = AceNetConfig::small(Task::Oct.objects());
//! let data = TrainingData::Generated {
//!     task: Task::Oct,
//!     mixture: Mixture { sources: vec![Source::Generator], alines: (256, 256), depth: (256, 256) },
//! };
//! let val = data.validation_set(32)?;
//! let mut trainer = Trainer::new(cfg, TrainParams::default(), &device, 1)?;
//! let plan = FitParams { budget: Budget::minutes(30.0), ..FitParams::default() };
//! let (progress, validation) =
//!     trainer.fit(&plan, &data, &val, "ckpt".as_ref(), Progress::default(), |_| {})?;
//! println!("{} steps, Dice {:?}", progress.step, validation.dice);
//! # Ok(()) }
//! ```

use oct_core::params::{Check, Checked};
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::data::{Layout, Mixture, Sample, Supervision, Task};
use crate::labelme::PolarLabels;
use crate::learned::{AceNetEncoder, save_model};
use crate::net::{AceNet, AceNetConfig};
use crate::train::{Batch, Stage, TrainParams, Trainer};
use crate::{Error, Result, SurfaceEncoder};
use oct_core::FrameView;
use oct_core::io::{WriteMode, write_json, write_text};
use oct_core::synth::Rng;

/// Seeds of the validation set of generated data (training draws from `seed << 32`).
pub const VALIDATION_SEED: u64 = 7 << 56;

/// The Adam state's file in a checkpoint folder.
pub const OPTIMIZER_FILE: &str = "optimizer.bpk";
/// The progress file in a checkpoint folder.
pub const PROGRESS_FILE: &str = "progress.json";
/// Largest `progress.json` read (a validation record is about 200 bytes).
const MAX_PROGRESS_BYTES: u64 = 64 << 20;

/// Where training batches come from.
#[derive(Debug, Clone)]
pub enum TrainingData {
    /// Scenes generated on the fly: sample `k` of a run seeded `s` is drawn with seed
    /// `(s << 32) + k`, so no sample repeats.
    Generated {
        /// OCT or IVUS.
        task: Task,
        /// Sources and native sizes.
        mixture: Mixture,
    },
    /// A user's annotated frames, drawn with replacement.
    Frames(Vec<Sample>),
}

pub use crate::data::Holdout;

impl TrainingData {
    /// A user's annotated frames from the folder `dir` ([`crate::data::load_folder`] at the
    /// network's `alines` x `depth`): the training data and the validation frames, held out
    /// as `holdout` says (`None`: [`Holdout::default_for`] the folder's file count). No
    /// training frame left is [`Error::InvalidParameter`].
    pub fn from_folder(
        dir: &Path,
        task: Task,
        layout: crate::data::Layout,
        labels: &crate::labelme::PolarLabels,
        holdout: Option<Holdout>,
        alines: usize,
        depth: usize,
    ) -> Result<(Self, Vec<Sample>)> {
        let all = crate::data::load_folder(dir, task.objects(), layout, labels, alines, depth)?;
        let (train, val) = crate::data::hold_out(all, holdout)?;
        if train.is_empty() {
            return Err(Error::InvalidParameter {
                name: "data",
                value: dir.display().to_string(),
                expected: "a folder with at least 2 annotated frames, or an A-line hold-out (--val-alines) for one"
                    .into(),
            });
        }
        Ok((TrainingData::Frames(train), val))
    }

    /// A fixed validation set of `n` generated frames (seeds from [`VALIDATION_SEED`],
    /// disjoint from every training stream); for [`TrainingData::Frames`], hold frames out
    /// yourself (see [`split_every`]).
    pub fn validation_set(&self, n: usize) -> Result<Vec<Sample>> {
        match self {
            TrainingData::Generated { task, mixture } => mixture.draw_many(*task, VALIDATION_SEED, n),
            TrainingData::Frames(_) => Err(Error::InvalidParameter {
                name: "validation_set",
                value: "annotated frames".into(),
                expected: "hold frames out of the folder instead (split_every)".into(),
            }),
        }
    }

    /// The `n` samples of the stream starting at `first`, not yet augmented.
    fn draw(&self, first: u64, n: usize, rng: &mut Rng) -> Result<Vec<Sample>> {
        match self {
            TrainingData::Generated { task, mixture } => mixture.draw_many(*task, first, n),
            TrainingData::Frames(frames) => {
                if frames.is_empty() {
                    return Err(Error::InvalidParameter {
                        name: "TrainingData::Frames",
                        value: "0 frames".into(),
                        expected: "needs at least one annotated frame".into(),
                    });
                }
                Ok((0..n).map(|_| frames[rng.below(frames.len())].clone()).collect())
            }
        }
    }
}

/// What a training run learns from, as a trainer's command line names it: generated
/// scenes or a folder of annotated frames. [`DataSource::open`] gives the
/// [`TrainingData`] and the validation frames.
#[derive(Debug, Clone)]
pub enum DataSource {
    /// Scenes from a [`Mixture`], validated on `validation_frames` frames of the fixed
    /// validation seeds ([`TrainingData::validation_set`]).
    Generated {
        /// Sources and native sizes.
        mixture: Mixture,
        /// Validation frames.
        validation_frames: usize,
    },
    /// A folder of annotated frames, held out as `holdout` says
    /// ([`TrainingData::from_folder`]).
    Folder {
        /// The folder.
        dir: PathBuf,
        /// How its frames are drawn.
        layout: Layout,
        /// Label map of polar annotations.
        labels: PolarLabels,
        /// What validates (`None`: [`Holdout::default_for`] the folder).
        holdout: Option<Holdout>,
    },
}

impl DataSource {
    /// The training data and the validation frames for `task` at the network's `alines` x
    /// `depth`; a mixture is checked for the task first ([`Mixture::check_for`]).
    pub fn open(&self, task: Task, alines: usize, depth: usize) -> Result<(TrainingData, Vec<Sample>)> {
        match self {
            DataSource::Generated { mixture, validation_frames } => {
                mixture.check_for(task)?;
                let data = TrainingData::Generated { task, mixture: mixture.clone() };
                let val = data.validation_set(*validation_frames)?;
                Ok((data, val))
            }
            DataSource::Folder { dir, layout, labels, holdout } => {
                TrainingData::from_folder(dir, task, *layout, labels, *holdout, alines, depth)
            }
        }
    }

    /// `validation` (the source [`Trainer::fit`] recorded) with where the frames came from:
    /// the generated sources, or the folder they were held out of.
    pub fn describe(&self, validation: &str) -> String {
        match self {
            DataSource::Generated { mixture, .. } => {
                let names: Vec<_> = mixture.sources.iter().map(|s| s.name()).collect();
                format!("{validation} ({})", names.join(","))
            }
            DataSource::Folder { dir, holdout, .. } => match holdout {
                Some(h) => format!("{h} of {}: {validation}", dir.display()),
                None => format!(
                    "held out of {} (every 10th file, or A-lines 0.75:1 of a single file): {validation}",
                    dir.display()
                ),
            },
        }
    }
}

pub use crate::data::split_every;

/// When a run stops (one type for both trainers, from `oct-core`).
pub use oct_core::budget::Budget;

/// How [`Trainer::fit`] runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitParams {
    /// When to stop.
    pub budget: Budget,
    /// Fraction of the budget spent in [`Stage::Early`] (0.6; 0 to fine-tune a trained
    /// network).
    pub stage1_fraction: f64,
    /// Samples per step.
    pub batch: usize,
    /// Steps between validations and checkpoints.
    pub val_every: usize,
    /// Seed of the sample stream and of the augmentation.
    pub seed: u64,
    /// Add the appearance augmentation ([`Sample::augment_appearance`]) to the geometric
    /// one.
    pub appearance: bool,
}

impl Default for FitParams {
    fn default() -> Self {
        Self {
            budget: Budget::minutes(30.0),
            stage1_fraction: 0.6,
            batch: 8,
            val_every: 100,
            seed: 1,
            appearance: false,
        }
    }
}

impl FitParams {
    /// Checks the plan.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(self.clone())
    }
}

impl Check for FitParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        let bad =
            |name, value: String, reason: &str| Err(Error::InvalidParameter { name, value, expected: reason.into() });
        self.budget.check()?;
        if !(0.0..=1.0).contains(&self.stage1_fraction) {
            return bad("stage1_fraction", self.stage1_fraction.to_string(), "must be in [0, 1]");
        }
        if self.batch == 0 || self.batch > 64 {
            return bad("batch", self.batch.to_string(), "must be 1 to 64");
        }
        if self.val_every == 0 {
            return bad("val_every", "0".into(), "validation and checkpoints happen every N steps; N >= 1");
        }
        Ok(())
    }
}

/// One validation of the history.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// Steps done.
    pub step: usize,
    /// Minutes trained.
    pub minutes: f64,
    /// `Early` or `FineTune`.
    pub stage: String,
    /// Mean training loss over the last 10 steps (those since the last multiple of 10 when
    /// there are any).
    pub train_total: f32,
    /// Mean training coordinate error over the same steps (px of the network input).
    pub train_coord_px: f32,
    /// Validation coordinate error (px, first 16 validation frames).
    pub val_coord_px: f32,
    /// Validation Dice per object (empty with partial annotations).
    pub val_dice: Vec<f64>,
    /// Validation mean boundary distance per object (native px).
    pub val_mbd: Vec<f64>,
}

/// Where a run stands: what a checkpoint stores besides the network and the optimiser.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Optimisation steps done.
    pub step: usize,
    /// Samples drawn (the index of the next one in the stream).
    pub samples: u64,
    /// Minutes trained.
    pub minutes: f64,
    /// Every validation so far.
    pub history: Vec<Record>,
}

impl Progress {
    /// The history as CSV, one row per validation, with a Dice and an MBD column per object.
    pub fn to_csv(&self, objects: &[String]) -> String {
        let mut csv = String::from("step,minutes,stage,train_total,train_coord_px,val_coord_px");
        for o in objects {
            csv += &format!(",dice_{o},mbd_{o}");
        }
        csv.push('\n');
        for r in &self.history {
            csv += &format!(
                "{},{:.3},{},{},{},{}",
                r.step, r.minutes, r.stage, r.train_total, r.train_coord_px, r.val_coord_px
            );
            for (d, m) in r.val_dice.iter().zip(&r.val_mbd) {
                csv += &format!(",{d:.4},{m:.3}");
            }
            csv.push('\n');
        }
        csv
    }
}

/// Scores of a network on a validation set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Validation {
    /// Frames scored.
    pub frames: usize,
    /// Where they came from (for the manifest).
    pub source: String,
    /// Object names.
    pub objects: Vec<String>,
    /// Jaccard index per object (empty with partial annotations).
    pub jaccard: Vec<f64>,
    /// Dice per object (empty with partial annotations).
    pub dice: Vec<f64>,
    /// Mean boundary distance per object (native px); with partial annotations the mean
    /// error of the annotated boundaries where the truth sees the object.
    pub mbd_px: Vec<f64>,
}

/// What a trained model folder's `manifest.json` records: how the model was trained and
/// what it scored on its validation frames. [`Manifest::write`] writes it.
#[derive(Debug, Clone, Serialize)]
pub struct Manifest {
    /// The command line that trained it.
    pub command: String,
    /// `oct` or `ivus`.
    pub task: String,
    /// The source revision.
    pub git_revision: String,
    /// Where it ran (threads, backend).
    pub machine: String,
    /// Minutes trained (a resumed run's time included).
    pub minutes_trained: f64,
    /// Optimiser steps.
    pub steps: usize,
    /// Training samples drawn.
    pub samples: u64,
    /// The training plan.
    pub plan: FitParams,
    /// The generated sources (or the data folder's description).
    pub sources: String,
    /// The model it started from, if any.
    pub init: Option<String>,
    /// Loss weights and learning rates.
    pub params: TrainParams,
    /// Trainable parameters.
    pub parameters: usize,
    /// The network's configuration.
    pub config: AceNetConfig,
    /// The final validation.
    pub validation: Validation,
}

impl Manifest {
    /// The manifest of a finished run of `trainer` on `task`: its plan, parameters,
    /// configuration, progress and final `validation`. The provenance (`command`,
    /// `git_revision`, `machine`, `sources`, `init`) is left empty for the caller to fill
    /// in, e.g. with struct update syntax.
    pub fn of_run(
        task: Task,
        plan: &FitParams,
        trainer: &Trainer,
        progress: &Progress,
        validation: Validation,
    ) -> Self {
        Manifest {
            command: String::new(),
            task: task.name().into(),
            git_revision: String::new(),
            machine: String::new(),
            minutes_trained: progress.minutes,
            steps: progress.step,
            samples: progress.samples,
            plan: plan.clone(),
            sources: String::new(),
            init: None,
            params: trainer.params().clone(),
            parameters: trainer.model.num_params(),
            config: trainer.cfg.clone(),
            validation,
        }
    }

    /// Writes `manifest.json` (pretty JSON) into `dir`, replacing one that is there.
    pub fn write(&self, dir: &Path) -> Result<()> {
        Ok(write_json(dir.join("manifest.json"), self, WriteMode::Overwrite)?)
    }
}

/// `L_c` (px), then Dice and MBD per object: `L_c 3.21 px | Dice 0.912 0.871 | MBD 1.20 2.31`.
impl std::fmt::Display for Record {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let list = |v: &[f64], p: usize| v.iter().map(|d| format!("{d:.p$}")).collect::<Vec<_>>().join(" ");
        let (dice, mbd) = (list(&self.val_dice, 3), list(&self.val_mbd, 2));
        write!(f, "L_c {:.2} px | Dice {dice} | MBD {mbd}", self.val_coord_px)
    }
}

/// One line per object: `JI`, `DSC` and `MBD` (px), or with partial annotations the
/// annotated-boundary error.
impl std::fmt::Display for Validation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (j, o) in self.objects.iter().enumerate() {
            let mbd = self.mbd_px.get(j).copied().unwrap_or(f64::NAN);
            match (self.jaccard.get(j), self.dice.get(j)) {
                (Some(ji), Some(dsc)) => writeln!(f, "  {o:<12} JI {ji:.3}  DSC {dsc:.3}  MBD {mbd:.2} px")?,
                _ => writeln!(f, "  {o:<12} annotated-boundary error {mbd:.2} px")?,
            }
        }
        Ok(())
    }
}

/// Scores `model` on `val`: JI, DSC and MBD per object, or, when any frame is only partly
/// annotated or holds only some A-lines out ([`Sample::supervised_alines`]), the mean error
/// of the annotated boundaries on those A-lines.
pub fn validate(
    model: &AceNet,
    cfg: &AceNetConfig,
    val: &[Sample],
    source: &str,
    device: &Device,
) -> Result<Validation> {
    let mut enc = AceNetEncoder::new(cfg.clone(), model.clone(), device)?;
    let mut v = Validation {
        frames: val.len(),
        source: source.to_string(),
        objects: cfg.objects.clone(),
        jaccard: Vec::new(),
        dice: Vec::new(),
        mbd_px: Vec::new(),
    };
    if val.iter().any(|s| s.supervision != Supervision::Full || s.supervised_alines.is_some()) {
        let mut err = vec![(0.0f64, 0usize); cfg.n_objects()];
        for s in val {
            let pred = enc.encode(FrameView::try_from(&s.image)?)?;
            for (j, (p, t)) in pred.surfaces().iter().zip(s.surfaces.surfaces()).enumerate() {
                let k = s.supervision.known(j);
                for i in (0..t.n_alines()).filter(|&i| t.is_present(i) && s.supervises(i)) {
                    for (on, a, b) in [(k.upper, p.upper()[i], t.upper()[i]), (k.lower, p.lower()[i], t.lower()[i])] {
                        if on {
                            err[j].0 += (a - b).abs() as f64;
                            err[j].1 += 1;
                        }
                    }
                }
            }
        }
        v.source = format!("{source} (partial annotations: mbd_px = mean boundary error of the annotated boundaries)");
        v.mbd_px = err.iter().map(|(s, c)| if *c > 0 { s / *c as f64 } else { 0.0 }).collect();
        return Ok(v);
    }
    let scores = enc.mean_scores(val)?;
    v.jaccard = scores.iter().map(|o| o.jaccard).collect();
    v.dice = scores.iter().map(|o| o.dice).collect();
    v.mbd_px = scores.iter().map(|o| o.mbd).collect();
    Ok(v)
}

/// What [`Trainer::fit`] reports while it runs.
#[derive(Debug)]
pub enum FitEvent<'a> {
    /// Every 10 steps: the means over those steps.
    Steps {
        /// Steps done.
        step: usize,
        /// Stage of the last step.
        stage: Stage,
        /// Minutes trained.
        minutes: f64,
        /// Fraction of the budget spent.
        fraction: f64,
        /// Mean total loss.
        loss: f32,
        /// Mean coordinate error (px of the network input).
        coord_px: f32,
    },
    /// After each validation, once the checkpoint is written.
    Validated {
        /// The history's new record.
        record: &'a Record,
        /// The scores.
        validation: &'a Validation,
        /// The whole run so far.
        progress: &'a Progress,
    },
}

impl Trainer {
    /// Trains until `plan.budget` is spent, starting from `progress` (the default for a new
    /// run, or what [`Trainer::resume`] returned). Every `plan.val_every` steps it validates
    /// on `val` and writes a checkpoint to `checkpoint_dir`; at the end it writes a last one
    /// and returns the progress and the final validation. `val_source` says where `val`
    /// came from (kept in the scores).
    pub fn fit(
        &mut self,
        plan: &FitParams,
        data: &TrainingData,
        val: &[Sample],
        checkpoint_dir: &Path,
        mut progress: Progress,
        mut on_event: impl FnMut(FitEvent<'_>),
    ) -> Result<(Progress, Validation)> {
        plan.check()?;
        if val.is_empty() {
            return Err(Error::InvalidParameter {
                name: "val",
                value: "0 frames".into(),
                expected: "needs at least one validation frame".into(),
            });
        }
        let source = match data {
            TrainingData::Generated { .. } => format!("generated, seeds {VALIDATION_SEED}.."),
            TrainingData::Frames(_) => "held-out annotated frames".to_string(),
        };
        let started = Instant::now();
        let base_minutes = progress.minutes;
        let now = || base_minutes + started.elapsed().as_secs_f64() / 60.0;
        let device = self.device().clone();
        let inner = device.clone().inner();
        let (mut last, mut acc) = ((0f32, 0f32), (0f32, 0f32, 0usize));
        while !plan.budget.spent(progress.step as u64, now()) {
            let minutes = now();
            let fraction = plan.budget.fraction(progress.step as u64, minutes);
            let stage = if fraction < plan.stage1_fraction { Stage::Early } else { Stage::FineTune };
            let first = (plan.seed << 32) + progress.samples;
            let mut rng = Rng::derive(first, 0xA06);
            let samples = data
                .draw(first, plan.batch, &mut rng)?
                .into_iter()
                .map(|s| s.augment(&mut rng).map(|s| if plan.appearance { s.augment_appearance(&mut rng) } else { s }))
                .collect::<Result<Vec<_>>>()?;
            progress.samples += plan.batch as u64;
            let parts = self.step(&Batch::new(&samples, &self.cfg, &device)?, stage);
            progress.step += 1;
            acc = (acc.0 + parts.total, acc.1 + parts.coord_px, acc.2 + 1);
            if progress.step.is_multiple_of(10) {
                last = (acc.0 / acc.2 as f32, acc.1 / acc.2 as f32);
                acc = (0.0, 0.0, 0);
                let (loss, coord_px) = last;
                on_event(FitEvent::Steps { step: progress.step, stage, minutes, fraction, loss, coord_px });
            }
            if progress.step.is_multiple_of(plan.val_every) {
                let model = self.inference_model();
                let v = validate(&model, &self.cfg, val, &source, &inner)?;
                let vl = self.evaluate(&Batch::new(&val[..val.len().min(16)], &self.cfg, &device)?);
                // The mean of the last 10 steps, or of those since the last full 10.
                let train = if acc.2 > 0 { (acc.0 / acc.2 as f32, acc.1 / acc.2 as f32) } else { last };
                progress.history.push(Record {
                    step: progress.step,
                    minutes,
                    stage: format!("{stage:?}"),
                    train_total: train.0,
                    train_coord_px: train.1,
                    val_coord_px: vl.coord_px,
                    val_dice: v.dice.clone(),
                    val_mbd: v.mbd_px.clone(),
                });
                progress.minutes = now();
                self.write_checkpoint(checkpoint_dir, &model, &progress)?;
                let record = progress.history.last().expect("just pushed");
                on_event(FitEvent::Validated { record, validation: &v, progress: &progress });
            }
        }
        progress.minutes = now();
        let model = self.inference_model();
        self.write_checkpoint(checkpoint_dir, &model, &progress)?;
        let v = validate(&model, &self.cfg, val, &source, &inner)?;
        Ok((progress, v))
    }

    /// Writes a checkpoint folder (network, Adam state, `progress`) to `dir`, replacing the
    /// one there.
    pub fn save_checkpoint(&self, dir: &Path, progress: &Progress) -> Result<()> {
        self.write_checkpoint(dir, &self.inference_model(), progress)
    }

    /// Writes the model folder `out` of a finished run: the inference network
    /// (`config.json`, `model.bpk`; see [`AceNetEncoder::load`]), `history.csv`
    /// ([`Progress::to_csv`]) and `manifest.json`, replacing what is there.
    pub fn write_model_folder(&self, out: &Path, progress: &Progress, manifest: &Manifest) -> Result<()> {
        save_model(&self.cfg, &self.inference_model(), out, true)?;
        write_text(out.join("history.csv"), &progress.to_csv(&self.cfg.objects), WriteMode::Overwrite)?;
        manifest.write(out)
    }

    /// [`Trainer::save_checkpoint`] with the inference copy of the network already made.
    fn write_checkpoint(&self, dir: &Path, model: &AceNet, progress: &Progress) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| io_error(dir, e))?;
        save_model(&self.cfg, model, dir, true)?;
        self.save_optimizer(&dir.join(OPTIMIZER_FILE))?;
        // An overwrite goes through a temporary file and a rename, so an interrupted write
        // leaves the previous progress.
        Ok(write_json(dir.join(PROGRESS_FILE), progress, WriteMode::Overwrite)?)
    }

    /// Restores a checkpoint written by [`Trainer::fit`] or [`Trainer::save_checkpoint`]:
    /// the trainer (network, configuration, Adam state when saved, `params`) and the
    /// progress to pass to [`Trainer::fit`].
    pub fn resume(dir: &Path, params: TrainParams, device: &Device) -> Result<(Self, Progress)> {
        let enc = AceNetEncoder::load(dir, device)?;
        let mut t = Trainer::from_model(enc.config().clone(), enc.model().clone(), params, device);
        let opt = dir.join(OPTIMIZER_FILE);
        if opt.exists() {
            t.load_optimizer(&opt)?;
        }
        let path = dir.join(PROGRESS_FILE);
        let file = std::fs::File::open(&path).map_err(|e| io_error(&path, e))?;
        let len = file.metadata().map_err(|e| io_error(&path, e))?.len();
        if len > MAX_PROGRESS_BYTES {
            return Err(Error::model(&path, format!("{len} bytes, more than a progress file holds")));
        }
        let progress: Progress = serde_json::from_reader(std::io::BufReader::new(file))
            .map_err(|e| Error::model(&path, format!("not a progress file: {e}")))?;
        Ok((t, progress))
    }
}

/// Where a training run starts ([`Trainer::start`]).
#[derive(Debug)]
pub enum Start<'a> {
    /// A fresh network initialised from `seed`.
    Fresh {
        /// The initialisation seed.
        seed: u64,
    },
    /// The checkpoint in this folder, which must hold the configuration asked for.
    Resume(&'a Path),
    /// A trained model (fine-tuning): its own configuration replaces the one asked for, and
    /// its objects must be the same.
    From(Box<AceNetEncoder>),
}

impl Trainer {
    /// A trainer of `cfg` from `start`, with the progress to pass to [`Trainer::fit`]:
    /// fresh, resumed (a checkpoint of another configuration is refused) or from a model
    /// (one for other objects is refused). `params` are checked first
    /// ([`TrainParams::check`]).
    pub fn start(
        start: Start<'_>,
        cfg: AceNetConfig,
        params: TrainParams,
        device: &Device,
    ) -> Result<(Self, Progress)> {
        params.check()?;
        let refuse = |name, value: String, expected: String| Err(Error::InvalidParameter { name, value, expected });
        match start {
            Start::Fresh { seed } => Ok((Trainer::new(cfg, params, device, seed)?, Progress::default())),
            Start::Resume(dir) => {
                let (t, p) = Trainer::resume(dir, params, device)?;
                if t.cfg != cfg {
                    let held = format!(
                        "{}, whose network differs: {}",
                        dir.display(),
                        oct_core::text::field_differences(&t.cfg, &cfg)
                    );
                    return refuse("checkpoint", held, "a checkpoint of the network asked for".into());
                }
                Ok((t, p))
            }
            Start::From(enc) => {
                if enc.config().objects != cfg.objects {
                    let expected = format!("a model of the objects {}", cfg.objects.join(", "));
                    return refuse("init", format!("a model of {}", enc.config().objects.join(", ")), expected);
                }
                let t = Trainer::from_model(enc.config().clone(), enc.model().clone(), params, device);
                Ok((t, Progress::default()))
            }
        }
    }
}

fn io_error(path: &Path, source: std::io::Error) -> Error {
    Error::Io { path: path.to_path_buf(), source }
}
