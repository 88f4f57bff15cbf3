//! # oct-pipeline
//!
//! The live loop of robotic endoscopic OCT, from raw catheter frames to robot commands:
//!
//! ```text
//! FrameSource -> Stabilizer (NURD) -> SurfaceEncoder (+ quality) -> TactileFilter
//!             -> ContactController -> Robot          (+ Recorder, counters)
//! ```
//!
//! - [`FrameSource`]: [`Replay`] of an NPY / TIFF / DICOM stream or a recording, paced or as
//!   fast as possible; [`PushSource`] with a [`PushHandle`] for an acquisition callback;
//!   [`sim::SimCamera`], the simulated catheter in closed loop.
//! - [`Robot`]: what a lab implements for its hardware; [`sim::SimRobot`] drives the
//!   simulated robot and phantom of `oct_control::sim` (one simulator, one physics).
//! - [`Pipeline`]: the stages on their own threads, bounded queues, the drop policy, the
//!   deadline and safe commands, and the counters of [`Summary`].
//! - [`Recorder`]: the session folder written while it runs.
//! - [`conformance`]: the suites a [`FrameSource`] and a [`Robot`] of yours should pass.
//! - `transport` (feature `zenoh`): the robot (and a viewer) in another process.
//!
//! See `docs/pipeline.md` for the data flow, the threading and drop policy, the latency
//! budget, the recording format and how to plug in an acquisition and a robot.
//!
//! ```no_run
//! use oct_control::spec::ControllerSpec;
//! use oct_pipeline::{Pipeline, sim};
//!
//! let mut params = oct_control::sim::SimParams::thesis(
//!     oct_control::sim::PhantomParams::with_modulus(26.25e3, oct_control::sim::Motion::Static),
//!     200,
//!     1,
//! );
//! params.frame_rate = 32.0;
//! let (camera, robot) = sim::rig(sim::SimRigParams::new(params.clone()))?;
//! let encoder = camera.classical_encoder()?;
//! let tactile = camera.tactile_params();
//! let spec: ControllerSpec = "tracking".parse()?;
//! let controller = spec.build(params.drive, 1.0 / 32.0, &[])?;
//! let summary = Pipeline::builder(Box::new(camera), Box::new(encoder), tactile, controller, Box::new(robot))
//!     .stabilizer(oct_denurd::Stabilizer::builder().build()?)
//!     .build()?
//!     .run()?;
//! println!("{summary}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod conformance;
pub mod error;
pub mod pipeline;
pub mod record;
pub mod recorder;
pub mod robot;
pub mod sim;
pub mod source;
pub mod stats;
#[cfg(feature = "zenoh")]
pub mod transport;

pub use error::{Error, Result};
pub use pipeline::{FrameRecord, Outcome, Pipeline, PipelineBuilder, PipelineParams, Progress, Segment};
pub use recorder::Recorder;
pub use robot::{DryRun, Robot};
pub use source::{FrameSource, PushError, PushHandle, PushSource, RawFrame, Replay, tactile_for};
pub use stats::{Latency, Summary};
