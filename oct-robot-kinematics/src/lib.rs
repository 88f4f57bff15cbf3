//! # oct-robot-kinematics
//!
//! Continuum kinematics of a robotic flexible endoscope carrying a steerable, compliant
//! OCT arm (thesis sec. 4.4.3, eq. 4.1 - 4.4): the pose of the OCT probe tip from joint
//! values or cable displacements, its geometric Jacobian, inverse kinematics for the axial
//! tip coordinate that tissue following regulates (or the whole pose), and the contact
//! model that links the OCT-measured contact arc to force.
//!
//! - [`ContinuumModel`]: the trait; [`ConstantCurvatureSection`], [`Endoscope`],
//!   [`OctArm`] and [`Serial`] (with [`EndoscopeWithArm`]) implement it.
//! - [`ik`]: projected damped least squares within joint limits; non-convergence is an
//!   [`Error::NoConvergence`] carrying the best joints found.
//! - [`contact`]: sheath / tissue compression force, probe stiffness identification,
//!   Euler-Bernoulli cantilever.
//! - [`conformance`]: the checks every model must pass (also for your own models).
//!
//! Units are SI (m, rad, N, Pa). Poses and Jacobians are plain arrays ([`Pose`],
//! [`Jacobian`]); no third-party type appears in the API.
//!
//! ```
//! use oct_robot_kinematics::{ArmMount, ArmParams, AxialDrive, ContinuumModel, EndoscopeParams,
//!     EndoscopeWithArm, ik::IkParams, serial::joint};
//! let robot = EndoscopeWithArm::endoscope_with_arm(
//!     EndoscopeParams::stras().build()?,
//!     ArmParams::stras().build()?,
//!     ArmMount::Channel { channel_offset: [0.0; 3] },
//! )?;
//! let mut q = robot.home();
//! q[joint::BETA_A] = 39f64.to_radians();
//! let x = robot.forward(&q)?.translation[0];
//! // Follow the tissue 1 mm further out with the arm bending alone.
//! let sol = robot.solve_axial(&q, x + 0.001, AxialDrive::Arm, None, &IkParams::default())?;
//! assert!(sol.joints[joint::BETA_A] > q[joint::BETA_A]);
//! # Ok::<(), oct_robot_kinematics::Error>(())
//! ```
#![deny(missing_docs)]

pub mod arm;
pub mod conformance;
pub mod contact;
pub mod endoscope;
pub mod error;
pub mod ik;
pub mod model;
pub mod pose;
pub mod section;
pub mod serial;

pub use arm::{ArmParams, OctArm};
pub use contact::{CompressionLaw, ContactModel, ContactParams};
pub use endoscope::{Endoscope, EndoscopeParams};
pub use error::{Error, Result};
pub use model::{ContinuumModel, Jacobian, Joint, JointKind, JointVector, MAX_DOF, TipState};
pub use pose::Pose;
pub use section::ConstantCurvatureSection;
pub use serial::{ArmMount, AxialDrive, EndoscopeWithArm, PostureRule, Serial};
