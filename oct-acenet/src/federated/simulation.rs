//! The in-process federated experiment of figs. 3.14 and 3.15: every strategy from one
//! broadcast initial model, the same local epochs per round, and each site's model scored
//! after every round on its own modality and on the others ([`simulate`]). A [`Report`]
//! holds the runs, survives as JSON (several processes, one per strategy, merge into one
//! with [`Report::merge`]) and prints the thesis' tables ([`Report::tables`]).
//!
//! Every site holds a private, generated training set of its own modality and a private
//! test split; only weights cross between sites. All strategies start from one broadcast
//! initial model and run the same local epochs per round:
//!
//! - [`Strategy::LocalOnly`]: no communication (the baseline);
//! - [`Strategy::FedAvg`]: every round averages the whole network (eq. 3.5, weighted by
//!   sample counts);
//! - [`Strategy::PartialFed`]: FedAvg for [`SimulationParams::pretrain_rounds`], then
//!   PartialFed-fix (the backbone stays local; the A-line branches, fusion and encoders are
//!   averaged).
//!
//! Rounds before [`SimulationParams::early_rounds`] use ACE-Net's early stage (backbone by
//! the pixel loss only, lr 1e-3), later rounds its fine-tuning (lr 1e-4), in every strategy
//! alike. The `fed-sim` example is the command line over this module.

use oct_core::params::{Check, Checked};
use std::path::Path;

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use super::{Federation, Partition, Refusal, Schedule, Site, SiteSpec, Strategy, Weights};
use crate::data::{SHARED_OBJECTS, Sample, Task};
use crate::metrics::ObjectScore;
use crate::net::AceNetConfig;
use crate::train::{Stage, TrainParams};
use crate::{Error, Result};

/// The settings of one simulated run ([`simulate`]); checked there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimulationParams {
    /// Federated rounds (at least 1).
    pub rounds: usize,
    /// Local epochs per round (at least 1).
    pub local_epochs: usize,
    /// FedAvg rounds before PartialFed ([`Strategy::PartialFed`] only).
    pub pretrain_rounds: usize,
    /// Rounds in ACE-Net's early stage (lr 1e-3), in every strategy; fine-tuning after.
    pub early_rounds: usize,
    /// PartialFed averages the BatchNorm running statistics of the shared part too
    /// ([`Partition::backbone_only`]); by default they stay local like the backbone.
    pub share_bn_stats: bool,
    /// Batch size of local training (at least 1).
    pub batch: usize,
    /// Seed of the sites' fresh networks and augmentation.
    pub seed: u64,
}

impl Default for SimulationParams {
    fn default() -> Self {
        Self {
            rounds: 40,
            local_epochs: 1,
            pretrain_rounds: 8,
            early_rounds: 24,
            share_bn_stats: false,
            batch: 8,
            seed: 1,
        }
    }
}

impl SimulationParams {
    /// Refuses zero rounds, local epochs or batch.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }

    /// The name a run of `strategy` is reported under (`partial-bn` for PartialFed with the
    /// BatchNorm statistics shared).
    pub fn run_name(&self, strategy: Strategy) -> String {
        if strategy == Strategy::PartialFed && self.share_bn_stats {
            "partial-bn".to_string()
        } else {
            strategy.name().to_string()
        }
    }
}

impl Check for SimulationParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        for (name, v) in [("rounds", self.rounds), ("local_epochs", self.local_epochs), ("batch", self.batch)] {
            if v == 0 {
                return Err(Error::InvalidParameter { name, value: "0".into(), expected: "at least 1".into() });
            }
        }
        Ok(())
    }
}

/// Scores of one site's model after one round: on its own modality and on each other one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundRecord {
    /// Round number, from 1.
    pub round: usize,
    /// Site name.
    pub site: String,
    /// Mean total training loss of the round's local epochs.
    pub loss_total: f32,
    /// Its coordinate part (px).
    pub loss_coord_px: f32,
    /// Its pixel part.
    pub loss_pixel: f32,
    /// On the site's own test split, after the aggregation.
    pub own: Vec<ObjectScore>,
    /// On the other modalities' test splits, pooled (empty when there is none).
    pub cross: Vec<ObjectScore>,
    /// On its own modality after the round's local epochs, before the aggregation (what a
    /// site would keep if it stopped after local training). Equal to `own` for local-only.
    #[serde(default)]
    pub own_local: Vec<ObjectScore>,
}

/// One strategy's run: every site's record of every round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    /// The strategy's report name ([`SimulationParams::run_name`]).
    pub strategy: String,
    /// Local epochs per round of this run (curves are drawn against epochs).
    #[serde(default)]
    pub local_epochs: usize,
    /// Records in round order, the sites in order within a round.
    pub rounds: Vec<RoundRecord>,
    /// Wall time of the run (s).
    pub seconds: f64,
}

impl RunResult {
    /// The last record of `site`.
    pub fn last(&self, site: &str) -> Option<&RoundRecord> {
        self.rounds.iter().rev().find(|x| x.site == site)
    }
}

/// The mean Dice coefficient of `scores` (0 for none).
pub fn mean_dice(scores: &[ObjectScore]) -> f64 {
    scores.iter().map(|o| o.dice).sum::<f64>() / scores.len().max(1) as f64
}

/// Sites from a comma-separated list of modalities (`oct,ivus`; a repeated modality is
/// numbered: `oct,oct` gives `oct` and `oct2`), each with `train_size` / `test_size`
/// private samples and its own seed derived from `seed`. Refused: an unknown modality,
/// fewer than two sites.
pub fn sites_from_list(list: &str, train_size: usize, test_size: usize, seed: u64) -> Result<Vec<SiteSpec>> {
    let mut specs: Vec<SiteSpec> = Vec::new();
    for (i, name) in list.split(',').map(str::trim).enumerate() {
        let task = Task::parse(name)?;
        let n = specs.iter().filter(|s| s.task == task).count();
        let name = if n == 0 { name.to_string() } else { format!("{name}{}", n + 1) };
        specs.push(SiteSpec { name, task, train_size, test_size, seed: seed * 101 + i as u64 });
    }
    if specs.len() < 2 {
        return Err(Error::InvalidParameter {
            name: "sites",
            value: list.to_string(),
            expected: "at least two sites (a federation)".into(),
        });
    }
    Ok(specs)
}

/// The test samples a site did not see: every other modality's test split, pooled.
fn cross_set(tests: &[(Task, Vec<Sample>)], task: Task) -> Vec<Sample> {
    tests.iter().filter(|(t, _)| *t != task).flat_map(|(_, s)| s.iter().cloned()).collect()
}

/// One finished round of [`simulate`], as its progress callback sees it.
#[derive(Debug)]
pub struct RoundProgress<'a> {
    /// Round number, from 1.
    pub round: usize,
    /// The round's strategy (FedAvg in PartialFed's pre-training rounds).
    pub strategy: Strategy,
    /// The ACE-Net stage of its local epochs.
    pub stage: Stage,
    /// Every site's record of the round, in site order.
    pub records: &'a [RoundRecord],
    /// Updates the aggregation refused (the others were averaged).
    pub refused: &'a [Refusal],
}

/// Runs `strategy` over fresh sites made from `specs`, all starting from `init`, and
/// scores every site after every round; `on_round` sees each round as it ends.
pub fn simulate(
    strategy: Strategy,
    params: &SimulationParams,
    specs: &[SiteSpec],
    cfg: &AceNetConfig,
    init: &Weights,
    device: &Device,
    mut on_round: impl FnMut(&RoundProgress<'_>),
) -> Result<RunResult> {
    params.check()?;
    let t0 = std::time::Instant::now();
    let partition = if params.share_bn_stats { Partition::backbone_only() } else { Partition::default() };
    let sites = specs
        .iter()
        .map(|s| Site::new(s.clone(), cfg.clone(), TrainParams::default(), params.batch, params.seed, device))
        .collect::<Result<Vec<_>>>()?;
    let mut fed = Federation::new(sites, partition)?;
    fed.broadcast(init)?;
    let tests: Vec<(Task, Vec<Sample>)> = fed.sites().iter().map(|s| (s.spec.task, s.test_set().to_vec())).collect();
    let schedule = Schedule {
        pretrain_rounds: params.pretrain_rounds.min(params.rounds),
        finetune_rounds: params.rounds.saturating_sub(params.pretrain_rounds),
    };
    let mut records = Vec::new();
    for round in 0..params.rounds {
        let stage = Schedule::stage(round, params.early_rounds);
        let this = match strategy {
            Strategy::PartialFed => schedule.strategy(round),
            s => s,
        };
        let outcome = fed.round(this, stage, params.local_epochs, true)?;
        let first = records.len();
        let mut own_local = outcome.local_scores.into_iter();
        for (s, l) in fed.sites().iter().zip(&outcome.losses) {
            let own = s.evaluate(s.test_set())?;
            let own_local = own_local.next().unwrap_or_else(|| own.clone());
            let cross_samples = cross_set(&tests, s.spec.task);
            let cross = if cross_samples.is_empty() { Vec::new() } else { s.evaluate(&cross_samples)? };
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
        let refused = outcome.aggregation.as_ref().map_or(&[][..], |a| &a.refused[..]);
        on_round(&RoundProgress { round: round + 1, strategy: this, stage, records: &records[first..], refused });
    }
    Ok(RunResult {
        strategy: params.run_name(strategy),
        local_epochs: params.local_epochs,
        rounds: records,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// The header line of a [`Report`]: the runs, the sites and the settings, in words
/// (`network` names the configuration when it is not the default small one).
pub fn header(params: &SimulationParams, specs: &[SiteSpec], runs: &[RunResult], network: Option<&str>) -> String {
    let names = |v: Vec<&str>| v.join(",");
    let (train, test) = specs.first().map_or((0, 0), |s| (s.train_size, s.test_size));
    format!(
        "fed-sim {}: sites {}, {} rounds ({} FedAvg pre-training for `partial`, {} early-stage), {} local epochs, \
         {train} train / {test} test per site, batch {}, seed {}{}{}",
        names(runs.iter().map(|r| r.strategy.as_str()).collect()),
        names(specs.iter().map(|s| s.name.as_str()).collect()),
        params.rounds,
        params.pretrain_rounds,
        params.early_rounds,
        params.local_epochs,
        params.batch,
        params.seed,
        network.map(|n| format!(", {n}")).unwrap_or_default(),
        if params.share_bn_stats { ", BatchNorm statistics shared" } else { "" }
    )
}

/// What a simulation writes (`results.json`): a header line, the sites and the runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// How the runs were made, in words.
    pub header: String,
    /// The sites, in order.
    pub sites: Vec<SiteSpec>,
    /// One run per strategy.
    pub runs: Vec<RunResult>,
}

impl Report {
    /// Reads a `results.json`; errors name the file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        serde_json::from_str(&text).map_err(|e| Error::model(path, e.to_string()))
    }

    /// Writes it as pretty JSON to `path` (overwriting).
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(|e| Error::model(path, e.to_string()))?;
        std::fs::write(path, text).map_err(|source| Error::Io { path: path.to_path_buf(), source })
    }

    /// One report of the runs of several (e.g. one process per strategy): refused when
    /// they are of other sites than the first, or when there is none.
    pub fn merge(reports: impl IntoIterator<Item = Report>) -> Result<Self> {
        let mut merged: Option<Report> = None;
        for (i, r) in reports.into_iter().enumerate() {
            match &mut merged {
                None => merged = Some(r),
                Some(m) => {
                    if m.sites != r.sites {
                        return Err(Error::InvalidParameter {
                            name: "reports",
                            value: format!("report {i}"),
                            expected: "the sites of the first report".into(),
                        });
                    }
                    if !m.header.contains(&r.header) {
                        m.header = format!("{}\n{}", m.header, r.header);
                    }
                    m.runs.extend(r.runs);
                }
            }
        }
        merged.ok_or_else(|| Error::InvalidParameter {
            name: "reports",
            value: "none".into(),
            expected: "at least one report".into(),
        })
    }

    /// The header, the cross-domain table (fig. 3.14), the local table (fig. 3.15), the
    /// local table before the last aggregation, and each run's time, as text.
    pub fn tables(&self) -> String {
        let mut text = format!("{}\n", self.header);
        let own_task = |s: &SiteSpec| s.task.name().to_string();
        text += &self.table(
            "Cross-domain (fig. 3.14): each site's final model on the other modality's test split",
            |r| &r.cross,
            |s| {
                let others: Vec<&str> = ["oct", "ivus"].into_iter().filter(|t| *t != s.task.name()).collect();
                others.join("+")
            },
        );
        text += &self.table(
            "Local (fig. 3.15): each site's final model on its own modality's test split",
            |r| &r.own,
            own_task,
        );
        text += &self.table(
            "Local, before the last aggregation: each site's model after its last local epochs, on its own modality",
            |r| if r.own_local.is_empty() { &r.own } else { &r.own_local },
            own_task,
        );
        text += "\nMBD in pixels of the 256-deep (tiny: 128) frames; presence at 0.6.\n";
        for r in &self.runs {
            text += &format!("{}: {:.0} s\n", r.strategy, r.seconds);
        }
        text
    }

    fn table(
        &self,
        title: &str,
        pick: fn(&RoundRecord) -> &Vec<ObjectScore>,
        what: impl Fn(&SiteSpec) -> String,
    ) -> String {
        let mut t = format!("\n{title}\n");
        t += &format!("{:<8} {:<20} {:<11}", "site", "tested on", "strategy");
        for o in SHARED_OBJECTS {
            t += &format!(" {:>22}", format!("{o} JI/DSC/MBD"));
        }
        t += &format!(" {:>9}\n", "mean DSC");
        for s in &self.sites {
            for r in &self.runs {
                let Some(rec) = r.last(&s.name) else { continue };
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
}

#[cfg(test)]
mod tests {
    use super::*;

    fn score(name: &str, dice: f64) -> ObjectScore {
        ObjectScore { name: name.into(), jaccard: dice / (2.0 - dice), dice, mbd: 1.0 }
    }

    fn report(strategy: &str, sites: &[SiteSpec]) -> Report {
        let rounds = sites
            .iter()
            .map(|s| RoundRecord {
                round: 1,
                site: s.name.clone(),
                loss_total: 1.0,
                loss_coord_px: 2.0,
                loss_pixel: 0.5,
                own: vec![score("sheath", 0.9), score("tissue", 0.7)],
                cross: vec![score("sheath", 0.5), score("tissue", 0.3)],
                own_local: Vec::new(),
            })
            .collect();
        Report {
            header: format!("run {strategy}"),
            sites: sites.to_vec(),
            runs: vec![RunResult { strategy: strategy.into(), local_epochs: 1, rounds, seconds: 3.0 }],
        }
    }

    #[test]
    fn site_lists_number_repeats_and_refuse_a_lone_site() {
        let s = sites_from_list("oct, oct ,ivus", 4, 2, 3).unwrap();
        let names: Vec<&str> = s.iter().map(|x| x.name.as_str()).collect();
        assert_eq!(names, ["oct", "oct2", "ivus"]);
        assert_eq!(s[2].seed, 3 * 101 + 2);
        assert!(matches!(sites_from_list("oct", 4, 2, 3), Err(Error::InvalidParameter { name: "sites", .. })));
        assert!(sites_from_list("oct,mri", 4, 2, 3).is_err());
    }

    #[test]
    fn reports_merge_print_and_round_trip() {
        let sites = sites_from_list("oct,ivus", 4, 2, 1).unwrap();
        let merged = Report::merge([report("fedavg", &sites), report("local-only", &sites)]).unwrap();
        assert_eq!(merged.runs.len(), 2);
        assert_eq!(merged.header, "run fedavg\nrun local-only");
        let text = merged.tables();
        // Two sites x two runs in each of the three tables, each row with the mean DSC.
        assert_eq!(text.matches(" 0.800\n").count(), 8, "{text}");
        assert_eq!(text.matches(" 0.400\n").count(), 4, "{text}");
        let other = sites_from_list("ivus,oct", 4, 2, 1).unwrap();
        assert!(Report::merge([report("fedavg", &sites), report("fedavg", &other)]).is_err());
        assert!(Report::merge(Vec::new()).is_err());
        let dir = std::env::temp_dir().join(format!("oct-fed-report-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("results.json");
        merged.save(&path).unwrap();
        assert_eq!(Report::load(&path).unwrap(), merged);
        let missing = Report::load(&dir.join("missing.json")).unwrap_err().to_string();
        assert!(missing.contains("missing.json"), "{missing}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn zero_rounds_are_refused() {
        let p = SimulationParams { rounds: 0, ..SimulationParams::default() };
        assert!(matches!(p.check(), Err(Error::InvalidParameter { name: "rounds", .. })));
        assert_eq!(SimulationParams { share_bn_stats: true, ..p }.run_name(Strategy::PartialFed), "partial-bn");
    }
}
