//! The scanning loop of Algorithm 1: repeated arm translation between a proximal and a
//! distal limit at speed `V_t`, with the contact controller running every frame.

use crate::controller::ContactController;
use crate::error::{Result, finite, param};
use crate::robot::{Command, RobotState};
use crate::tactile::TactileEstimate;
use oct_core::params::{Check, Checked};

/// Translation limits and speed (sec. 4.5: 13 mm at 1.13 mm/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanParams {
    /// Proximal limit `t_p` (m).
    pub proximal: f64,
    /// Distal limit `t_d` (m), above `proximal`.
    pub distal: f64,
    /// Translation speed `V_t` (m/s).
    pub speed: f64,
}

impl ScanParams {
    /// The thesis' scan: 13 mm from `start` at 1.13 mm/s.
    pub fn thesis(start: f64) -> Self {
        Self { proximal: start, distal: start + 0.013, speed: 1.13e-3 }
    }

    /// Checks the parameters.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }
}

impl Check for ScanParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        param("proximal", self.proximal, true, "must be finite")?;
        param("distal", self.distal, self.distal > self.proximal, "must lie beyond the proximal limit")?;
        param("speed", self.speed, self.speed > 0.0, "must be positive (m/s)")?;
        Ok(())
    }
}

/// Direction of the current pullback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScanPhase {
    /// Moving towards the distal limit.
    ToDistal,
    /// Moving towards the proximal limit.
    ToProximal,
}

/// What the loop asks of the robot this frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanCommand {
    /// Translation set-point `t_{k+1}` (m).
    pub translation: f64,
    /// The contact controller's bending command.
    pub bending: Command,
    /// Pullback direction after this frame.
    pub phase: ScanPhase,
    /// Completed one-way passes so far.
    pub passes: usize,
}

/// The translation half of Algorithm 1 (steps 2 - 8 and 15): the set-point moves at `V_t`
/// and turns around at the limits. [`ScanLoop`] pairs it with a contact controller.
#[derive(Debug, Clone)]
pub struct ScanTranslation {
    params: Checked<ScanParams>,
    phase: ScanPhase,
    passes: usize,
}

impl ScanTranslation {
    /// Starts towards the distal limit.
    pub fn new(params: ScanParams) -> Result<Self> {
        let params = params.check()?;
        Ok(Self { params, phase: ScanPhase::ToDistal, passes: 0 })
    }

    /// The current direction.
    pub fn phase(&self) -> ScanPhase {
        self.phase
    }

    /// Completed one-way passes.
    pub fn passes(&self) -> usize {
        self.passes
    }

    /// The next translation set-point (m) from the measured translation, `dt` s later.
    pub fn step(&mut self, translation: f64, dt: f64) -> Result<f64> {
        finite("translation", translation)?;
        param("dt", dt, dt > 0.0, "must be a positive period (s)")?;
        let p = self.params;
        if self.phase == ScanPhase::ToDistal && translation >= p.distal - 1e-12 {
            self.phase = ScanPhase::ToProximal;
            self.passes += 1;
        } else if self.phase == ScanPhase::ToProximal && translation <= p.proximal + 1e-12 {
            self.phase = ScanPhase::ToDistal;
            self.passes += 1;
        }
        let step = p.speed * dt;
        Ok(match self.phase {
            ScanPhase::ToDistal => (translation + step).min(p.distal),
            ScanPhase::ToProximal => (translation - step).max(p.proximal),
        }
        .clamp(p.proximal, p.distal))
    }
}

/// Algorithm 1 as a state machine a robot program drives frame by frame: give it the
/// translation it measured, the tactile estimate and the robot state; it returns the next
/// translation set-point and the bending command.
///
/// ```
/// use oct_control::controller::{FixedBending, RobotState, SafetyLimits};
/// use oct_control::scan::{ScanLoop, ScanParams, ScanPhase};
/// use oct_control::tactile::TactileEstimate;
/// let ctrl = FixedBending::new(0.5, SafetyLimits::arm())?;
/// let mut scan = ScanLoop::new(ScanParams { proximal: 0.0, distal: 0.002, speed: 0.001 }, ctrl)?;
/// let robot = RobotState { bending: 0.5, axial_position: 0.01, axial_sensitivity: 0.02, compliance: 0.0 };
/// let t = TactileEstimate { distance_ratio: 0.0, contact_ratio: 0.1, quality: true, tissue_found: true, perception_ok: true, confidence: 1.0 };
/// let mut pos = 0.0;
/// for _ in 0..20 {
///     pos = scan.step(pos, &t, &robot, 0.125)?.translation;
/// }
/// // 2.5 s at 1 mm/s over a 2 mm range: out to 2 mm and 0.5 mm back.
/// assert!((pos - 0.0015).abs() < 1e-9 && scan.phase() == ScanPhase::ToProximal);
/// # Ok::<(), oct_control::Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct ScanLoop<C> {
    translation: ScanTranslation,
    controller: C,
}

impl<C: ContactController> ScanLoop<C> {
    /// A loop that starts towards the distal limit.
    pub fn new(params: ScanParams, controller: C) -> Result<Self> {
        Ok(Self { translation: ScanTranslation::new(params)?, controller })
    }

    /// The current direction.
    pub fn phase(&self) -> ScanPhase {
        self.translation.phase()
    }

    /// The contact controller.
    pub fn controller(&self) -> &C {
        &self.controller
    }

    /// One frame: steps 2 - 15 of Algorithm 1.
    pub fn step(
        &mut self,
        translation: f64,
        tactile: &TactileEstimate,
        robot: &RobotState,
        dt: f64,
    ) -> Result<ScanCommand> {
        let next = self.translation.step(translation, dt)?;
        let bending = self.controller.command(tactile, robot, dt)?;
        Ok(ScanCommand {
            translation: next,
            bending,
            phase: self.translation.phase(),
            passes: self.translation.passes(),
        })
    }
}
