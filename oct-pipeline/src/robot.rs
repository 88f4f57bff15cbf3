//! The robot side of the loop: [`Robot`], which a lab implements for its hardware.

use oct_control::{Command, RobotState};

use crate::error::Result;

/// The robot the controller drives.
///
/// The pipeline calls [`Robot::state`] before each command (the controller needs the
/// bending, the axial position and its sensitivity, the compliance) and then
/// [`Robot::apply`] with the command, from its control thread, once per frame.
///
/// A hardware implementation sends the command to its controller and waits for the
/// acknowledgement within its own timeout; an error (refused, timed out, link down) makes
/// the pipeline stop commanding at once and return [`crate::Error::Robot`] naming the frame,
/// so a robot that stops answering is never sent a stale command afterwards.
///
/// ```
/// use oct_control::{Command, RobotState};
/// use oct_pipeline::Robot;
///
/// /// A robot that only records what it was told.
/// struct Log(Vec<Command>);
///
/// impl Robot for Log {
///     fn state(&mut self) -> oct_pipeline::Result<RobotState> {
///         let bending = self.0.last().map_or(0.6, |c| c.bending);
///         Ok(RobotState { bending, axial_position: 0.0, axial_sensitivity: 0.01, compliance: 0.0 })
///     }
///     fn apply(&mut self, command: &Command, _dt: f64) -> oct_pipeline::Result<()> {
///         self.0.push(*command);
///         Ok(())
///     }
///     fn describe(&self) -> String {
///         "a log".into()
///     }
/// }
/// ```
pub trait Robot: Send {
    /// The robot's state now.
    fn state(&mut self) -> Result<RobotState>;
    /// Puts `command` into effect; `dt` is the control period (s).
    fn apply(&mut self, command: &Command, dt: f64) -> Result<()>;
    /// What it is, for the manifest and the status line.
    fn describe(&self) -> String;
}

/// No hardware: every command is taken at once and the bending follows it exactly (for a
/// replay whose commands are to be seen and recorded, not sent). The axial position and
/// sensitivity are those a caller gives; the compliance is the STRAS-like arm's.
#[derive(Debug, Clone, PartialEq)]
pub struct DryRun {
    state: RobotState,
}

impl DryRun {
    /// Starts at `bending` (rad), with the axial sensitivity `axial_sensitivity` (m/rad).
    pub fn new(bending: f64, axial_sensitivity: f64) -> Self {
        Self { state: RobotState { bending, axial_position: 0.0, axial_sensitivity, compliance: 1.0 / 60.0 } }
    }
}

impl Robot for DryRun {
    fn state(&mut self) -> Result<RobotState> {
        Ok(self.state)
    }

    fn apply(&mut self, command: &Command, _dt: f64) -> Result<()> {
        for (name, v) in [("command.bending", command.bending), ("command.speed", command.speed)] {
            crate::error::param(name, v, v.is_finite(), "must be finite")?;
        }
        self.state.axial_position += self.state.axial_sensitivity * (command.bending - self.state.bending);
        self.state.bending = command.bending;
        Ok(())
    }

    fn describe(&self) -> String {
        "dry run (no robot: commands recorded, not sent)".into()
    }
}
