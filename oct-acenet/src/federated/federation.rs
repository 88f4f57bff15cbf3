//! The in-process federation: sites that train locally and share through [`aggregate`],
//! one round at a time ([`Federation::round`]). The transport is a function call here;
//! the Flower app does the same steps across processes with [`super::SiteStore`].

use super::{Aggregation, Part, Partition, Site, Strategy, Weights, aggregate};
use crate::metrics::ObjectScore;
use crate::train::{LossParts, Stage};
use crate::{Error, Result};

/// What one [`Federation::round`] did.
#[derive(Debug)]
pub struct RoundOutcome {
    /// The strategy of the round.
    pub strategy: Strategy,
    /// The ACE-Net training stage of the local epochs.
    pub stage: Stage,
    /// Each site's mean training loss parts over its local epochs, in site order.
    pub losses: Vec<LossParts>,
    /// Each site's scores on its own test split after local training and before the
    /// aggregation (what a site would keep if it stopped there), when asked for and the
    /// round shares anything; empty otherwise.
    pub local_scores: Vec<Vec<ObjectScore>>,
    /// The aggregation (`None` for a local-only round). Refused updates are listed in it;
    /// the accepted ones were averaged and loaded back into every site.
    pub aggregation: Option<Aggregation>,
}

/// Sites and the partition of their networks into shared and local tensors.
pub struct Federation {
    sites: Vec<Site>,
    partition: Partition,
}

impl Federation {
    /// A federation of `sites` (at least one) sharing by `partition`.
    pub fn new(sites: Vec<Site>, partition: Partition) -> Result<Self> {
        if sites.is_empty() {
            return Err(Error::InvalidParameter {
                name: "sites",
                value: "0".into(),
                expected: "at least one site".into(),
            });
        }
        Ok(Self { sites, partition })
    }

    /// The sites, in order.
    pub fn sites(&self) -> &[Site] {
        &self.sites
    }

    /// The partition.
    pub fn partition(&self) -> &Partition {
        &self.partition
    }

    /// Loads the initial model into every site (the first broadcast).
    pub fn broadcast(&mut self, initial: &Weights) -> Result<()> {
        for s in &mut self.sites {
            s.load_global(initial, Part::All, &self.partition)?;
        }
        Ok(())
    }

    /// One round: every site trains `local_epochs` in `stage`; unless the strategy is local
    /// only, the sites' shared parts are averaged by sample count (eq. 3.5) and loaded back
    /// into every site. With `score_local`, each site is also evaluated on its own test split
    /// between its local epochs and the aggregation.
    pub fn round(
        &mut self,
        strategy: Strategy,
        stage: Stage,
        local_epochs: usize,
        score_local: bool,
    ) -> Result<RoundOutcome> {
        let mut losses = Vec::with_capacity(self.sites.len());
        let mut local_scores = Vec::new();
        for s in &mut self.sites {
            losses.push(s.train_epochs(local_epochs, stage)?);
            if score_local && strategy.part().is_some() {
                local_scores.push(s.evaluate(s.test_set())?);
            }
        }
        let aggregation = match strategy.part() {
            None => None,
            Some(part) => {
                let updates =
                    self.sites.iter().map(|s| s.update(strategy, &self.partition)).collect::<Result<Vec<_>>>()?;
                let updates: Vec<_> = updates.into_iter().flatten().collect();
                let expected = self.sites[0].weights()?.select(part, &self.partition).spec();
                let agg = aggregate(&expected, &updates)?;
                for s in &mut self.sites {
                    s.load_global(&agg.weights, part, &self.partition)?;
                }
                Some(agg)
            }
        };
        Ok(RoundOutcome { strategy, stage, losses, local_scores, aggregation })
    }
}
