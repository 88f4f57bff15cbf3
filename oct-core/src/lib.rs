//! # oct-core
//!
//! The data model and toolbox shared by the endoscopic-OCT crates: polar B-scans and
//! frame streams over `ndarray`, polar <-> Cartesian scan conversion, A-line warping in one
//! sign convention, en-face projection, file I/O (NPY, TIFF stacks, raw, PNG), credible
//! synthetic OCT and IVUS scenes with ground-truth surfaces, a NURD generator with known
//! warps, evaluation metrics, and the trainers' shared [`budget::Budget`].
//!
//! Features: `dicom` (default) reads DICOM IVOCT / IVUS input; `serde` derives
//! `Serialize` / `Deserialize` for [`budget::Budget`] and adds `io::write_json`.
//!
//! Conventions (one meaning everywhere; see `docs/architecture.md`):
//! - a polar frame is `(n_alines, depth)`, axis 0 circular, depth sample 0 at the probe;
//! - a stream is `(n_frames, n_alines, depth)`;
//! - a warp vector `P` means `raw[i] = true[(i + P[i]) mod n]`.
//!
//! ```
//! use oct_core::{synth::OctScene, warp, WarpVector};
//! let scene = OctScene::builder(256, 128).seed(3).build()?.render()?;
//! let p = WarpVector::constant(256, 4.0)?;
//! let raw = warp::apply(scene.image.view(), &p)?;
//! let back = warp::correct(raw.view(), &p)?;
//! assert!((back[[10, 60]] - scene.image[[10, 60]]).abs() < 1e-5);
//! # Ok::<(), oct_core::Error>(())
//! ```
#![deny(missing_docs)]

pub mod budget;
pub mod conformance;
pub mod display;
pub mod enface;
mod error;
mod frame;
pub mod geometry;
pub mod io;
pub mod metrics;
pub mod params;
pub mod path;
mod surface;
pub mod synth;
pub mod text;
pub mod warp;

pub use error::{Error, Result};
pub use frame::{FrameStream, FrameView, MAX_PIXEL_MAGNITUDE, NonFinitePolicy, PolarFrame};
pub use geometry::{PolarSampler, ScanConverter, ScanGeometry};
pub use surface::{Surface, SurfaceSet};
pub use warp::WarpVector;
