//! Federated training of ACE-Net across sites that never share images (sec. 3.5).
//!
//! Only weights travel. This module holds the semantics; the transport is either the
//! in-process simulation ([`simulation`], the `fed-sim` example) or Flower (`federated/flower/`, driving
//! the `fed-client` binary of the `oct-fed-client` crate).
//!
//! - [`Weights`]: a model's parameters as named `f32` tensors, in module order, read from
//!   and written into an [`AceNet`](crate::AceNet) ([`Weights::from_model`], [`Weights::apply_to`]) and
//!   to / from a folder of NPY files ([`Weights::save_dir`], [`Weights::load_dir`]).
//! - [`Partition`]: which tensors stay at a site (PartialFed-fix: the backbone, the "top
//!   model") and which are shared (the A-line branches, fusion, encoders: the "bottom
//!   model").
//! - [`aggregate`]: FedAvg weighted by sample counts (eq. 3.5), over the tensors of a
//!   [`TensorSpec`] list; every update is validated first (names, shapes, finite values,
//!   a positive sample count) and a bad one is refused with an error naming the site and
//!   the tensor, while the other sites' updates are still averaged.
//! - [`Schedule`]: full FedAvg for the pre-training rounds, PartialFed for the fine-tuning
//!   rounds.
//! - [`Site`]: one institution: its private train / test split, its local network and
//!   optimizer state, local epochs, and evaluation.
//! - [`Federation`]: sites in one process, one round at a time ([`Federation::round`]:
//!   local epochs, then the aggregation loaded back into every site).
//! - [`simulation`]: the in-process experiment of figs. 3.14 / 3.15 (every strategy from
//!   one initial model, each site scored on its own and the other modalities every round),
//!   and its [`simulation::Report`] of tables.
//! - [`store`]: a site's folder between rounds ([`SiteStore`]: open or create, save
//!   atomically), the on-disk protocol of the Flower app's `fed-client`.
//!
//! ```
//! use oct_acenet::federated::{aggregate, NamedTensor, Update, Weights};
//! let w = |v: f32| Weights::new(vec![NamedTensor::new("fuse.weight", vec![2], vec![v, 2.0 * v])?]);
//! let updates = [
//!     Update { site: "oct".into(), num_examples: 300, weights: w(1.0)? },
//!     Update { site: "ivus".into(), num_examples: 100, weights: w(5.0)? },
//! ];
//! let agg = aggregate(&w(0.0)?.spec(), &updates)?;
//! // (300 * 1 + 100 * 5) / 400 = 2
//! assert_eq!(agg.weights.get("fuse.weight").unwrap().values, vec![2.0, 4.0]);
//! # Ok::<(), oct_acenet::Error>(())
//! ```

mod aggregate;
pub mod federation;
mod partition;
pub mod simulation;
mod site;
pub mod store;
mod weights;

pub use aggregate::{
    Aggregation, MAX_UPDATE_EXAMPLES, MAX_WEIGHT_MAGNITUDE, Refusal, Update, aggregate, validate_update,
};
pub use federation::{Federation, RoundOutcome};
pub use partition::{BN_STATISTICS, Part, Partition, Schedule, Strategy};
pub use site::{Site, SiteProgress, SiteSpec};
pub use store::{NewSite, SiteRecord, SiteStore, UpdateRecord};
pub use weights::{INDEX_FILE, NamedTensor, TensorSpec, Weights, check_name};
