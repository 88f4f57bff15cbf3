//! Validation of site updates and the weighted FedAvg aggregation.

use oct_core::text::Shape;

use crate::{Error, Result};
use std::collections::BTreeSet;

use super::weights::{NamedTensor, TensorSpec, Weights};
pub use oct_nn::weights::MAX_WEIGHT_MAGNITUDE;

/// What a site returns after its local epochs.
#[derive(Debug, Clone)]
pub struct Update {
    /// Site name (for error messages).
    pub site: String,
    /// Training samples behind the update (`n_c` of eq. 3.5).
    pub num_examples: u64,
    /// The tensors sent.
    pub weights: Weights,
}

/// A refused update: which site and why.
#[derive(Debug)]
pub struct Refusal {
    /// Site name.
    pub site: String,
    /// The reason ([`Error::BadUpdate`]).
    pub error: Error,
}

/// The result of a round of aggregation.
#[derive(Debug)]
pub struct Aggregation {
    /// The sample-weighted mean of the accepted updates, over the expected tensors.
    pub weights: Weights,
    /// Sites whose updates were averaged, in the order given.
    pub accepted: Vec<String>,
    /// Sites whose updates were refused, with the reason.
    pub refused: Vec<Refusal>,
    /// Sum of the accepted sites' sample counts.
    pub total_examples: u64,
}

/// Most training samples one update may claim (2^40): a claim above it is refused, so the
/// weighted mean cannot overflow or be captured by one site.
pub const MAX_UPDATE_EXAMPLES: u64 = 1 << 40;

/// Checks an update against the expected tensors: exactly these names, these shapes, only
/// finite values no larger than [`MAX_WEIGHT_MAGNITUDE`] in magnitude, a sample count from
/// 1 to [`MAX_UPDATE_EXAMPLES`]. The error ([`Error::BadUpdate`]) names the site
/// and the first tensor at fault.
pub fn validate_update(expected: &[TensorSpec], update: &Update) -> Result<()> {
    let bad = |tensor: &str, reason: String| Error::BadUpdate {
        site: update.site.clone(),
        tensor: Some(tensor.to_string()),
        reason,
    };
    let whole = |reason: String| Error::BadUpdate { site: update.site.clone(), tensor: None, reason };
    if update.num_examples == 0 {
        return Err(whole("it reports 0 training samples".into()));
    }
    if update.num_examples > MAX_UPDATE_EXAMPLES {
        return Err(whole(format!(
            "it reports {} training samples, above the cap of {MAX_UPDATE_EXAMPLES}",
            update.num_examples
        )));
    }
    for spec in expected {
        let Some(t) = update.weights.get(&spec.name) else {
            return Err(bad(&spec.name, "missing".into()));
        };
        if t.shape != spec.shape {
            return Err(bad(&spec.name, format!("shape {}, expected {}", Shape(&t.shape), Shape(&spec.shape))));
        }
        if let Some((i, v)) = t.values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(bad(&spec.name, format!("value {i} is {v}")));
        }
        if let Some((i, v)) = t.values.iter().enumerate().find(|(_, v)| v.abs() > MAX_WEIGHT_MAGNITUDE) {
            return Err(bad(
                &spec.name,
                format!(
                    "value {i} is {v:e}, above {MAX_WEIGHT_MAGNITUDE:e} in magnitude: no float32 network trains from it"
                ),
            ));
        }
    }
    let names: BTreeSet<&str> = expected.iter().map(|s| s.name.as_str()).collect();
    if let Some(extra) = update.weights.tensors().iter().find(|t| !names.contains(t.name.as_str())) {
        return Err(bad(&extra.name, "not expected in this round".into()));
    }
    Ok(())
}

/// FedAvg (eq. 3.5): `W = sum_c n_c / n * W_c` over the valid updates, for every tensor of
/// `expected` (all of them for FedAvg, the shared part for PartialFed). Sums run in `f64`.
///
/// Invalid updates are refused one by one ([`Aggregation::refused`]) and the others are
/// still averaged; duplicate site names are refused after the first. Only when no update
/// is valid is the round an error ([`Error::NoValidUpdates`], listing every refusal).
pub fn aggregate(expected: &[TensorSpec], updates: &[Update]) -> Result<Aggregation> {
    let mut accepted: Vec<&Update> = Vec::new();
    let mut refused = Vec::new();
    let mut seen = BTreeSet::new();
    for u in updates {
        let check = if seen.contains(u.site.as_str()) {
            Err(Error::BadUpdate {
                site: u.site.clone(),
                tensor: None,
                reason: "it is a second update from this site this round".into(),
            })
        } else {
            validate_update(expected, u)
        };
        match check {
            Ok(()) => {
                seen.insert(u.site.as_str());
                accepted.push(u);
            }
            Err(error) => refused.push(Refusal { site: u.site.clone(), error }),
        }
    }
    if accepted.is_empty() {
        let reasons = refused.iter().map(|r| r.error.to_string()).collect::<Vec<_>>().join("; ");
        return Err(Error::NoValidUpdates { reasons });
    }
    // At most 2^40 per update: the sum fits u64 for any realistic number of sites, and
    // saturates rather than wraps beyond.
    let total: u64 = accepted.iter().fold(0u64, |a, u| a.saturating_add(u.num_examples));
    let tensors = expected
        .iter()
        .map(|spec| {
            let n = spec.shape.iter().product::<usize>();
            let mut acc = vec![0f64; n];
            for u in &accepted {
                let w = u.num_examples as f64 / total as f64;
                let t = u.weights.get(&spec.name).expect("validated");
                acc.iter_mut().zip(&t.values).for_each(|(a, &v)| *a += w * v as f64);
            }
            NamedTensor::new(spec.name.clone(), spec.shape.clone(), acc.into_iter().map(|v| v as f32).collect())
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Aggregation {
        weights: Weights::new(tensors)?,
        accepted: accepted.iter().map(|u| u.site.clone()).collect(),
        refused,
        total_examples: total,
    })
}
