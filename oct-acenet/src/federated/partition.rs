//! Which tensors are shared and which stay local, and the federation strategies and schedule.

use crate::train::Stage;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Which tensors a site keeps to itself in PartialFed rounds (PartialFed-fix, sec. 3.5.2).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Partition {
    /// Name prefixes of the local part.
    pub local_prefixes: Vec<String>,
    /// Name suffixes of the local part (any module).
    pub local_suffixes: Vec<String>,
}

/// Suffixes of BatchNorm running statistics.
pub const BN_STATISTICS: [&str; 2] = [".running_mean", ".running_var"];

impl Default for Partition {
    /// ACE-Net's: the backbone (`backbone.`) is the local "top model", and every BatchNorm
    /// running statistic stays local too; the learned weights of the A-line branches,
    /// auxiliary encoder, expansion, fusion, coordinate and presence encoders are shared.
    ///
    /// Running statistics are statistics of a site's own images, not learned weights: their
    /// average over an OCT and an IVUS site describes neither modality (FedBN's argument),
    /// and `fed-sim --share-bn-stats` measures the difference.
    fn default() -> Self {
        Self {
            local_prefixes: vec!["backbone.".into()],
            local_suffixes: BN_STATISTICS.iter().map(|s| s.to_string()).collect(),
        }
    }
}

impl Partition {
    /// The thesis' PartialFed-fix exactly: only the backbone is local; BatchNorm statistics
    /// outside it are averaged with the weights.
    pub fn backbone_only() -> Self {
        Self { local_prefixes: vec!["backbone.".into()], local_suffixes: Vec::new() }
    }

    /// Whether `name` belongs to the local part.
    pub fn is_local(&self, name: &str) -> bool {
        self.local_prefixes.iter().any(|p| name.starts_with(p.as_str()))
            || self.local_suffixes.iter().any(|p| name.ends_with(p.as_str()))
    }

    /// Whether `name` is in `part`.
    pub fn selects(&self, part: Part, name: &str) -> bool {
        match part {
            Part::All => true,
            Part::Shared => !self.is_local(name),
            Part::Local => self.is_local(name),
        }
    }
}

/// A part of the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Part {
    /// Every tensor.
    All,
    /// The shared ("bottom") model.
    Shared,
    /// The local ("top") model.
    Local,
}

/// How a round combines the sites.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Strategy {
    /// Average every tensor; every site loads the whole global model.
    FedAvg,
    /// Average the shared part only; each site keeps its own backbone.
    PartialFed,
    /// No communication: every site trains alone (the baseline).
    LocalOnly,
}

impl Strategy {
    /// Parses `fedavg`, `partial` or `local-only`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "fedavg" => Ok(Self::FedAvg),
            "partial" | "partialfed" => Ok(Self::PartialFed),
            "local-only" | "local" => Ok(Self::LocalOnly),
            _ => Err(Error::InvalidParameter {
                name: "strategy",
                value: s.into(),
                expected: "fedavg, partial or local-only".into(),
            }),
        }
    }

    /// Short name.
    pub fn name(self) -> &'static str {
        match self {
            Self::FedAvg => "fedavg",
            Self::PartialFed => "partial",
            Self::LocalOnly => "local-only",
        }
    }

    /// The part a site sends and loads back in a round of this strategy (`None`: nothing).
    pub fn part(self) -> Option<Part> {
        match self {
            Self::FedAvg => Some(Part::All),
            Self::PartialFed => Some(Part::Shared),
            Self::LocalOnly => None,
        }
    }
}

/// Pre-training rounds of full FedAvg, then fine-tuning rounds of PartialFed (sec. 3.5.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Schedule {
    /// FedAvg rounds first.
    pub pretrain_rounds: usize,
    /// PartialFed rounds after them.
    pub finetune_rounds: usize,
}

impl Schedule {
    /// All rounds.
    pub fn rounds(&self) -> usize {
        self.pretrain_rounds + self.finetune_rounds
    }

    /// The strategy of round `round` (0-based).
    pub fn strategy(&self, round: usize) -> Strategy {
        if round < self.pretrain_rounds { Strategy::FedAvg } else { Strategy::PartialFed }
    }

    /// The ACE-Net training stage of round `round` when the first `early_rounds` rounds are
    /// ACE-Net's early stage (backbone by the pixel loss only, lr 1e-3) and the rest
    /// fine-tuning (lr 1e-4). The ACE-Net stages and the federation's pre-training /
    /// fine-tuning are separate schedules.
    pub fn stage(round: usize, early_rounds: usize) -> Stage {
        if round < early_rounds { Stage::Early } else { Stage::FineTune }
    }
}
