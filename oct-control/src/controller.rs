//! Contact controllers: the fixed-bending baseline and [`AdaptiveContact`], behind one
//! safety layer. `AdaptiveContact` runs the tracking law by default (a Kalman filter on the
//! tissue's motion and the contact stiffness, [`crate::estimate`], with velocity
//! feed-forward; [`TrackingParams`]) or the PD + reference-adaptive controller of
//! sec. 4.4.4 (eq. 4.6 - 4.9; [`AdaptiveParams`]).
//!
//! Bending is signed so that a positive change moves the probe towards the tissue (the
//! `+x` / `T[0]` direction of the kinematic models).

use std::f64::consts::PI;

use oct_core::params::{Check, Checked};

use crate::error::{Error, Result, finite, param};
use crate::estimate::{EstimatorParams, TissueEstimate, TissueEstimator, contact_phi, ratio_for_force};
use crate::tactile::TactileEstimate;

use crate::robot::tissue_offset;
pub use crate::robot::{Command, ControlMode, Drive, RobotState};

/// `bending 0.12 rad at 0.5 rad/s (track)`.
impl std::fmt::Display for Command {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "bending {} rad at {} rad/s ({})", self.bending, self.speed, self.mode)
    }
}

/// Limits every command respects, and the lost-tissue behaviour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyLimits {
    /// Lowest bending (rad).
    pub min_bending: f64,
    /// Highest bending (rad).
    pub max_bending: f64,
    /// Largest bending speed (rad/s).
    pub max_speed: f64,
    /// Force proxy: a contact ratio above this makes the controller bend away, at least at
    /// `force_limit_speed`.
    pub max_contact_ratio: f64,
    /// Frames to hold after the tissue is lost or perception fails, before backing off.
    pub hold_frames: usize,
    /// Speed of the back-off (rad/s, > 0, at most `max_speed`).
    pub backoff_speed: f64,
    /// Smallest speed of the force-limit retreat (rad/s, at most `max_speed`).
    pub force_limit_speed: f64,
    /// What to do when perception works but shows no tissue (it is farther than the
    /// field of view) once the hold is over.
    pub out_of_view: OutOfView,
}

/// Behaviour once the hold is over and the images, although fine, show no tissue.
/// A failed perception (no surfaces at all) always holds, then backs off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OutOfView {
    /// Back off like a perception failure (the conservative choice).
    BackOff,
    /// Approach at most this bending speed (rad/s) with the normal control law, the tissue
    /// being at least `H` away (the thesis' controller sees `d_m = H`).
    Seek(f64),
}

impl SafetyLimits {
    /// [`SafetyLimits::arm`] or [`SafetyLimits::endoscope`], for the bending `drive` moves.
    pub fn for_drive(drive: Drive) -> Self {
        match drive {
            Drive::Arm => Self::arm(),
            Drive::Endoscope => Self::endoscope(),
        }
    }

    /// Limits for the OCT arm bending: 0 - 90 degrees, 90 degrees/s, contact ratio <= 0.35
    /// (retreat at >= 20 degrees/s), hold 2 frames (0.25 s at 8 Hz), back off at 10
    /// degrees/s, seek at up to 45 degrees/s when the tissue is out of view.
    pub fn arm() -> Self {
        Self {
            min_bending: 0.0,
            max_bending: PI / 2.0,
            max_speed: 90f64.to_radians(),
            max_contact_ratio: 0.35,
            hold_frames: 2,
            backoff_speed: 10f64.to_radians(),
            force_limit_speed: 20f64.to_radians(),
            out_of_view: OutOfView::Seek(45f64.to_radians()),
        }
    }

    /// Limits for the main endoscope bending: -60 - 60 degrees, 40 degrees/s, contact
    /// ratio <= 0.35 (retreat at >= 20 degrees/s), hold 2 frames, back off at 5 degrees/s,
    /// seek at up to 20 degrees/s.
    pub fn endoscope() -> Self {
        Self {
            min_bending: -PI / 3.0,
            max_bending: PI / 3.0,
            max_speed: 40f64.to_radians(),
            max_contact_ratio: 0.35,
            hold_frames: 2,
            backoff_speed: 5f64.to_radians(),
            force_limit_speed: 20f64.to_radians(),
            out_of_view: OutOfView::Seek(20f64.to_radians()),
        }
    }

    /// Checks the limits.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }

    /// Clamps a desired speed into a command that respects every limit.
    pub fn command(&self, bending: f64, speed: f64, dt: f64, mode: ControlMode) -> Command {
        let target = (bending + speed * dt).clamp(self.min_bending, self.max_bending);
        let speed = ((target - bending) / dt).clamp(-self.max_speed, self.max_speed);
        Command { bending: target, speed, mode }
    }
}

impl Check for SafetyLimits {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        param("min_bending", self.min_bending, self.min_bending < self.max_bending, "must be below max_bending")?;
        param("max_bending", self.max_bending, true, "must be finite")?;
        param("max_speed", self.max_speed, self.max_speed > 0.0, "must be positive (rad/s)")?;
        param(
            "max_contact_ratio",
            self.max_contact_ratio,
            self.max_contact_ratio > 0.0 && self.max_contact_ratio <= 0.5,
            "must be in (0, 0.5]",
        )?;
        param(
            "backoff_speed",
            self.backoff_speed,
            self.backoff_speed > 0.0 && self.backoff_speed <= self.max_speed,
            "must be in (0, max_speed]",
        )?;
        param(
            "force_limit_speed",
            self.force_limit_speed,
            self.force_limit_speed > 0.0 && self.force_limit_speed <= self.max_speed,
            "must be in (0, max_speed]",
        )?;
        if let OutOfView::Seek(v) = self.out_of_view {
            param("out_of_view seek speed", v, v > 0.0 && v <= self.max_speed, "must be in (0, max_speed]")?;
        }
        Ok(())
    }
}

/// Tactile estimate + robot state -> bending command, once per processed frame.
///
/// Receiver rule (the workspace's, `docs/architecture.md`): [`ContactController::command`]
/// is called once per frame and takes `&mut self` (controllers keep references, filters and
/// lost-tissue counters); controllers are `Send`, not necessarily `Sync`. The suite every
/// controller should pass is [`crate::conformance::check`].
pub trait ContactController: Send {
    /// The command for this frame; `dt` is the control period (s).
    fn command(&mut self, tactile: &TactileEstimate, robot: &RobotState, dt: f64) -> Result<Command>;
    /// Forgets the controller's state (reference, derivative memory, lost counter).
    fn reset(&mut self);
    /// The limits it respects.
    fn limits(&self) -> &SafetyLimits;
}

fn check_inputs(tactile: &TactileEstimate, robot: &RobotState, dt: f64) -> Result<()> {
    finite("robot.bending", robot.bending)?;
    finite("robot.axial_position", robot.axial_position)?;
    finite("robot.axial_sensitivity", robot.axial_sensitivity)?;
    param("robot.compliance", robot.compliance, robot.compliance >= 0.0, "must be >= 0 (m/N)")?;
    param("tactile.confidence", tactile.confidence, (0.0..=1.0).contains(&tactile.confidence), "must be in [0, 1]")?;
    finite("tactile.distance_ratio", tactile.distance_ratio)?;
    finite("tactile.contact_ratio", tactile.contact_ratio)?;
    param("dt", dt, dt > 0.0, "must be a positive control period (s)")?;
    Ok(())
}

/// The baseline of the experiments: a fixed bending (13, 39 or 65 degrees in Table 4.2),
/// whatever the image shows.
#[derive(Debug, Clone)]
pub struct FixedBending {
    bending: f64,
    limits: Checked<SafetyLimits>,
}

impl FixedBending {
    /// Holds `bending` (rad), which must lie within the limits.
    pub fn new(bending: f64, limits: SafetyLimits) -> Result<Self> {
        let limits = limits.check()?;
        param(
            "bending",
            bending,
            (limits.min_bending..=limits.max_bending).contains(&bending),
            "must lie within the limits",
        )?;
        Ok(Self { bending, limits })
    }
}

impl ContactController for FixedBending {
    fn command(&mut self, tactile: &TactileEstimate, robot: &RobotState, dt: f64) -> Result<Command> {
        check_inputs(tactile, robot, dt)?;
        Ok(self.limits.command(robot.bending, (self.bending - robot.bending) / dt, dt, ControlMode::Fixed))
    }
    fn reset(&mut self) {}
    fn limits(&self) -> &SafetyLimits {
        &self.limits
    }
}

/// Which error the PD acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorForm {
    /// Eq. 4.6 as in the thesis: `e = c_t - (delta - mu d_m / H)` (contact-ratio units),
    /// bending speed `K_p e + K_d de` (rad/s).
    Thesis,
    /// The same target expressed as a distance: the measured axis-to-tissue distance
    /// (`r_s + d_m` apart, `r_s cos(pi delta)` in contact) minus the distance at the target
    /// contact (`r_s cos(pi c_t)`), in metres; the PD output (m/s) is divided by the
    /// model's `dT[0] / d bending`. Linear in the tip position, so one set of gains holds
    /// for the arm and the endoscope and on both sides of first contact (not in the thesis).
    Distance,
}

/// Gains and settings of [`AdaptiveContact`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveParams {
    /// `K_p` of eq. 4.7 (rad/s per unit error).
    pub kp: f64,
    /// `K_d` of eq. 4.7 (rad/s per unit error change).
    pub kd: f64,
    /// `mu` of eq. 4.6: weight of the distance `d_m / H` against the contact ratio.
    pub mu: f64,
    /// Quality threshold `delta_s` of eq. 4.8.
    pub quality_threshold: f64,
    /// Leakage `alpha` of eq. 4.9 (per frame, in [0, 1)).
    pub leak: f64,
    /// Initial target `c_t` (normalised, in [0, 1] like eq. 4.9's `1 - S`).
    pub initial_target: f64,
    /// Contact ratio a target `c_t = 1` stands for: eq. 4.9 keeps `c_t` in [0, 1] while
    /// the contact ratio cannot exceed 0.5, so `c_t` is read as a fraction of this
    /// (default 0.15, three times the quality threshold; docs/control.md).
    pub target_scale: f64,
    /// Which error the PD acts on.
    pub error: ErrorForm,
    /// Gain multiplier while pressing harder than the target (negative error). The probe's
    /// compliance absorbs part of every bending change in contact, so the contact side of
    /// the loop is slower and tolerates a larger gain (1 = the thesis' symmetric PD).
    pub pressing_gain: f64,
    /// Error (below zero) where the pressing gain starts: errors between `-pressing_margin`
    /// and 0 use the normal gain, so the loop does not chatter at first contact, where the
    /// contact ratio jumps from 0 within micrometres of indentation (0 = from zero error).
    pub pressing_margin: f64,
    /// Add a feed-forward bending speed from the tissue's estimated axial velocity (not in
    /// the thesis; see docs/control.md). The thesis' controller is `false`.
    pub feedforward: bool,
    /// Smoothing of the velocity estimate (0 = none, towards 1 = heavy).
    pub feedforward_smoothing: f64,
    /// Imaging range `H` beyond the sheath (m), to turn `d_m / H` into metres.
    pub field_of_view: f64,
    /// Sheath radius (m), to turn the contact ratio into an indentation.
    pub sheath_radius: f64,
}

impl AdaptiveParams {
    /// The thesis' controller (eq. 4.6 - 4.9) for the OCT arm at 8 Hz, gains tuned in the
    /// simulator (docs/control.md).
    pub fn arm() -> Self {
        Self {
            kp: 1.5,
            kd: 0.5,
            mu: 1.0,
            error: ErrorForm::Thesis,
            pressing_gain: 1.0,
            pressing_margin: 0.0,
            quality_threshold: 0.05,
            leak: 0.9,
            initial_target: 0.3,
            target_scale: 0.5,
            feedforward: false,
            feedforward_smoothing: 0.5,
            field_of_view: oct_robot_kinematics::contact::SHEATH_FIELD_OF_VIEW,
            sheath_radius: oct_robot_kinematics::contact::SHEATH_RADIUS,
        }
    }

    /// The thesis' controller for the main endoscope at 8 Hz (it moves the tip about 4.6
    /// times as far per radian as the arm at 39 degrees, so the gains are smaller).
    pub fn endoscope() -> Self {
        Self { kp: 0.33, kd: 0.11, ..Self::arm() }
    }

    /// The thesis' controller for the OCT arm at 32 Hz processing, with a contact-side
    /// gain twice the approach gain (docs/control.md). Not the thesis' rate or symmetric PD.
    pub fn arm_32hz() -> Self {
        Self { kp: 4.0, kd: 0.0, pressing_gain: 2.0, ..Self::arm() }
    }

    /// The thesis' controller for the main endoscope at 32 Hz processing: a four times
    /// faster loop allows a larger gain, and a contact-side gain three times the approach
    /// gain makes it press no harder on the stiff phantom than on the soft one
    /// (docs/control.md). Not the thesis' rate or symmetric PD.
    pub fn endoscope_32hz() -> Self {
        Self { kp: 1.0, kd: 0.0, pressing_gain: 3.0, ..Self::arm() }
    }

    /// The thesis' controller for `drive` at 8 Hz: [`AdaptiveParams::arm`] or
    /// [`AdaptiveParams::endoscope`].
    pub fn for_drive(drive: Drive) -> Self {
        match drive {
            Drive::Arm => Self::arm(),
            Drive::Endoscope => Self::endoscope(),
        }
    }

    /// The thesis' controller for `drive` at 32 Hz: [`AdaptiveParams::arm_32hz`] or
    /// [`AdaptiveParams::endoscope_32hz`].
    pub fn for_drive_32hz(drive: Drive) -> Self {
        match drive {
            Drive::Arm => Self::arm_32hz(),
            Drive::Endoscope => Self::endoscope_32hz(),
        }
    }

    /// The distance-form controller with tissue-velocity feed-forward (gains in 1/s and
    /// dimensionless, the same for any drive; docs/control.md).
    pub fn distance_feedforward() -> Self {
        Self { kp: 2.0, kd: 0.0, error: ErrorForm::Distance, feedforward: true, ..Self::arm() }
    }

    /// Checks the parameters.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }
}

impl Check for AdaptiveParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        param("kp", self.kp, self.kp >= 0.0, "must be >= 0")?;
        param("kd", self.kd, self.kd >= 0.0, "must be >= 0")?;
        param("mu", self.mu, self.mu >= 0.0, "must be >= 0")?;
        param(
            "pressing_gain",
            self.pressing_gain,
            self.pressing_gain > 0.0 && self.pressing_gain <= 20.0,
            "must be in (0, 20]",
        )?;
        param(
            "quality_threshold",
            self.quality_threshold,
            (0.0..=0.5).contains(&self.quality_threshold),
            "must be in [0, 0.5]",
        )?;
        param("leak", self.leak, (0.0..1.0).contains(&self.leak), "must be in [0, 1)")?;
        param("initial_target", self.initial_target, (0.0..=1.0).contains(&self.initial_target), "must be in [0, 1]")?;
        param(
            "target_scale",
            self.target_scale,
            self.target_scale > 0.0 && self.target_scale <= 0.5,
            "must be in (0, 0.5]",
        )?;
        param(
            "feedforward_smoothing",
            self.feedforward_smoothing,
            (0.0..1.0).contains(&self.feedforward_smoothing),
            "must be in [0, 1)",
        )?;
        param("field_of_view", self.field_of_view, self.field_of_view > 0.0, "must be positive (m)")?;
        param("sheath_radius", self.sheath_radius, self.sheath_radius > 0.0, "must be positive (m)")?;
        Ok(())
    }
}

/// Gains and settings of the tracking law ([`AdaptiveContact::tracking`]; not in the thesis).
///
/// The law works in metres along the probe's axial direction (module [`crate::estimate`]):
/// from the estimated tissue position `x_t`, velocity `v_t` and contact scale `kappa`,
///
/// - target contact ratio `delta* = target_ratio`, lowered (not below `min_target_ratio`)
///   where the identified contact law, once `kappa` is known to within `confident_scale`,
///   says `kappa phi(delta*)` would exceed `max_force`;
/// - target free gap `s* = r_s cos(pi delta*) - C kappa phi(delta*)`: the axis-to-surface
///   distance at that contact minus the probe's deflection under its force;
/// - tip speed `u = v_t + (s - s*) / tau + k_i integral(s - s*)`, with `s` predicted half a
///   period ahead and `tau = max(min_time_constant, time_constant_periods (dt + latency))`,
///   so the loop's bandwidth follows the frame rate and the latency;
/// - bending speed `u / (dT[0] / d bending)` from the kinematic model, so the gains are the
///   same for the arm and the endoscope.
///
/// In contact the free-gap error includes `C kappa (phi(delta) - phi(delta*))`: the gain
/// on the contact ratio is scheduled on the identified stiffness. The integral stops while
/// the command saturates (anti-windup).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingParams {
    /// The tissue and stiffness estimator.
    pub estimator: EstimatorParams,
    /// Contact ratio to keep.
    pub target_ratio: f64,
    /// Contact ratio the force cap never lowers the target below.
    pub min_target_ratio: f64,
    /// Force cap (N) on the target, applied once the stiffness is identified; at most 1 N.
    pub max_force: f64,
    /// Relative standard deviation of `kappa` below which it is trusted for the force cap.
    pub confident_scale: f64,
    /// Closed-loop time constant in control periods plus latency.
    pub time_constant_periods: f64,
    /// Smallest closed-loop time constant (s).
    pub min_time_constant: f64,
    /// Integral gain (1/s^2 of the time constant's units: tip m/s per m s of error).
    pub integral_gain: f64,
    /// Feed-forward of the estimated tissue velocity (1 = all of it).
    pub feedforward: f64,
    /// 0: the proportional law above. `N > 0`: a model-predictive controller instead, over
    /// `N` control periods of the kinematic model (module docs of [`crate::controller`]).
    pub horizon: usize,
    /// Model-predictive controller: weight of the tip's speed changes against the free-gap
    /// error (both in metres per period).
    pub smoothing: f64,
}

impl TrackingParams {
    /// The defaults for the simulated STRAS-like probe with `latency` (s) from B-scan to
    /// command, for either drive.
    pub fn stras(latency: f64) -> Self {
        Self {
            estimator: EstimatorParams::stras(latency),
            target_ratio: 0.09,
            min_target_ratio: 0.04,
            max_force: 0.04,
            confident_scale: 0.3,
            time_constant_periods: 0.75,
            min_time_constant: 0.03,
            integral_gain: 0.0,
            feedforward: 0.7,
            horizon: 0,
            smoothing: 1.0,
        }
    }

    /// Checks the settings.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }
}

impl Check for TrackingParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        self.estimator.check()?;
        param(
            "target_ratio",
            self.target_ratio,
            self.target_ratio > 0.0 && self.target_ratio < 0.5,
            "must be in (0, 0.5)",
        )?;
        param(
            "min_target_ratio",
            self.min_target_ratio,
            self.min_target_ratio > 0.0 && self.min_target_ratio <= self.target_ratio,
            "must be in (0, target_ratio]",
        )?;
        param(
            "max_force",
            self.max_force,
            self.max_force > 0.0 && self.max_force <= 1.0,
            "must be in (0, 1] N (contact forces are tens of mN)",
        )?;
        param("confident_scale", self.confident_scale, self.confident_scale > 0.0, "must be positive")?;
        param(
            "time_constant_periods",
            self.time_constant_periods,
            self.time_constant_periods >= 0.5,
            "must be >= 0.5 (a faster loop is unstable with the latency)",
        )?;
        param("min_time_constant", self.min_time_constant, self.min_time_constant > 0.0, "must be positive (s)")?;
        param("integral_gain", self.integral_gain, self.integral_gain >= 0.0, "must be >= 0")?;
        param("feedforward", self.feedforward, (0.0..=1.5).contains(&self.feedforward), "must be in [0, 1.5]")?;
        param("horizon", self.horizon as f64, self.horizon <= MAX_HORIZON, "must be at most 16 periods")?;
        param("smoothing", self.smoothing, self.smoothing >= 0.0, "must be >= 0")?;
        Ok(())
    }
}

impl Default for TrackingParams {
    /// [`TrackingParams::stras`] with one 32 Hz frame of latency.
    fn default() -> Self {
        Self::stras(1.0 / 32.0)
    }
}

/// Which control law an [`AdaptiveContact`] runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AdaptiveLaw {
    /// Eq. 4.6 - 4.9 (the thesis' PD + reference adaptation), with its variants.
    Thesis(AdaptiveParams),
    /// Tissue and stiffness estimation with velocity feed-forward (the default).
    Tracking(TrackingParams),
}

#[derive(Debug, Clone)]
enum LawState {
    Thesis {
        params: Checked<AdaptiveParams>,
        target: f64,
        previous_error: Option<f64>,
        tissue_position: Option<f64>,
        tissue_velocity: f64,
    },
    Tracking {
        params: Checked<TrackingParams>,
        estimator: Box<TissueEstimator>,
        integral: f64,
        last_tip: f64,
    },
}

/// The contact controller, behind one safety layer. Two laws ([`AdaptiveLaw`]):
///
/// **Tracking** (the default, [`AdaptiveContact::default`], [`AdaptiveContact::tracking`]):
/// a Kalman filter estimates the tissue's position and velocity and the contact
/// stiffness ([`TissueEstimator`]); the command feeds the tissue velocity forward and
/// closes the loop on the free gap at a bandwidth set by the frame rate and latency, with
/// the target indentation set by the identified stiffness ([`TrackingParams`]).
///
/// **Thesis** ([`AdaptiveContact::new`], eq. 4.6 - 4.9):
///
/// - `S = [delta >= delta_s]` (eq. 4.8); `c_t,k = alpha c_t,k-1 + (1 - alpha)(1 - S)` (eq. 4.9):
///   poor quality raises the target contact, good quality lets it leak away;
/// - `e_k = c_t,k - (delta_k - mu d_m,k / H)` (eq. 4.6, in contact-ratio units);
/// - `v_k = K_p e_k + K_d (e_k - e_k-1)` (eq. 4.7); `beta* = beta_k + v_k dt`;
///
/// then, for both, the safety layer: speed and bending limits, the contact-ratio force
/// proxy, and hold-then-back-off (or seek) when the tissue is lost or perception fails.
#[derive(Debug, Clone)]
pub struct AdaptiveContact {
    limits: Checked<SafetyLimits>,
    lost: usize,
    law: LawState,
}

impl Default for AdaptiveContact {
    /// The tracking law with [`TrackingParams::default`] on the OCT arm's limits.
    fn default() -> Self {
        Self::tracking(TrackingParams::default(), SafetyLimits::arm()).expect("the defaults are valid")
    }
}

impl AdaptiveContact {
    /// The thesis' law (eq. 4.6 - 4.9) with checked parameters and limits.
    pub fn new(params: AdaptiveParams, limits: SafetyLimits) -> Result<Self> {
        let (params, limits) = (params.check()?, limits.check()?);
        Ok(Self {
            limits,
            lost: 0,
            law: LawState::Thesis {
                params,
                target: params.initial_target,
                previous_error: None,
                tissue_position: None,
                tissue_velocity: 0.0,
            },
        })
    }

    /// The tracking law with checked parameters and limits.
    pub fn tracking(params: TrackingParams, limits: SafetyLimits) -> Result<Self> {
        let (params, limits) = (params.check()?, limits.check()?);
        let estimator = Box::new(TissueEstimator::new(params.estimator)?);
        Ok(Self { limits, lost: 0, law: LawState::Tracking { params, estimator, integral: 0.0, last_tip: 0.0 } })
    }

    /// Either law.
    pub fn with_law(law: AdaptiveLaw, limits: SafetyLimits) -> Result<Self> {
        match law {
            AdaptiveLaw::Thesis(p) => Self::new(p, limits),
            AdaptiveLaw::Tracking(p) => Self::tracking(p, limits),
        }
    }

    /// The law and its parameters.
    pub fn law(&self) -> AdaptiveLaw {
        match &self.law {
            LawState::Thesis { params, .. } => AdaptiveLaw::Thesis(*params.get()),
            LawState::Tracking { params, .. } => AdaptiveLaw::Tracking(*params.get()),
        }
    }

    /// The current normalised target `c_t` of the thesis' law (the contact-ratio target is
    /// `target_scale c_t`); `None` for the tracking law.
    pub fn target_contact(&self) -> Option<f64> {
        match &self.law {
            LawState::Thesis { target, .. } => Some(*target),
            LawState::Tracking { .. } => None,
        }
    }

    /// The current estimate of the tissue's axial velocity (m/s): the Kalman filter's for
    /// the tracking law, the feed-forward's for the thesis' law (0 without feed-forward).
    pub fn tissue_velocity(&self) -> f64 {
        match &self.law {
            LawState::Thesis { tissue_velocity, .. } => *tissue_velocity,
            LawState::Tracking { estimator, .. } => estimator.estimate().map_or(0.0, |e| e.velocity),
        }
    }

    /// The tracking law's last tissue and stiffness estimate.
    pub fn tissue_estimate(&self) -> Option<&TissueEstimate> {
        match &self.law {
            LawState::Thesis { .. } => None,
            LawState::Tracking { estimator, .. } => estimator.estimate(),
        }
    }
}

// The law's state is four plain values of the enum variant; a struct for them would only
// be unpacked here.
#[allow(clippy::too_many_arguments)]
fn thesis_speed(
    p: &AdaptiveParams,
    target: &mut f64,
    previous_error: &mut Option<f64>,
    tissue_position: &mut Option<f64>,
    tissue_velocity: &mut f64,
    tactile: &TactileEstimate,
    robot: &RobotState,
    dt: f64,
) -> Result<f64> {
    // Eq. 4.8 - 4.9.
    let s = if tactile.contact_ratio >= p.quality_threshold { 1.0 } else { 0.0 };
    *target = p.leak * *target + (1.0 - p.leak) * (1.0 - s);
    // Eq. 4.6 - 4.7.
    let sens = robot.axial_sensitivity;
    let offset = tissue_offset(tactile, p.sheath_radius, p.field_of_view);
    let (e, to_speed) = match p.error {
        ErrorForm::Thesis => (p.target_scale * *target - (tactile.contact_ratio - p.mu * tactile.distance_ratio), 1.0),
        ErrorForm::Distance => {
            need_sensitivity(sens)?;
            let goal = p.sheath_radius * (PI * (p.target_scale * *target).min(0.5)).cos();
            (offset - goal, 1.0 / sens)
        }
    };
    let de = previous_error.map_or(0.0, |prev| e - prev);
    *previous_error = Some(e);
    // Piecewise-linear in the error: the pressing gain only beyond the margin.
    let shaped =
        if e < -p.pressing_margin { -p.pressing_margin + p.pressing_gain * (e + p.pressing_margin) } else { e };
    let gain = if e < -p.pressing_margin { p.pressing_gain } else { 1.0 };
    let mut speed = (p.kp * shaped + gain * p.kd * de) * to_speed;
    if p.feedforward && tactile.distance_ratio < 1.0 {
        let x = robot.axial_position + offset;
        if let Some(prev) = *tissue_position {
            let v = (x - prev) / dt;
            *tissue_velocity = p.feedforward_smoothing * *tissue_velocity + (1.0 - p.feedforward_smoothing) * v;
        }
        *tissue_position = Some(x);
        if robot.axial_sensitivity.abs() > 1e-6 {
            speed += *tissue_velocity / robot.axial_sensitivity;
        }
    } else {
        *tissue_position = None;
    }
    Ok(speed)
}

fn need_sensitivity(sens: f64) -> Result<()> {
    if sens.abs() < 1e-6 {
        return Err(Error::InvalidParameter {
            name: "robot.axial_sensitivity",
            value: sens.to_string(),
            expected: "the distance and tracking laws need a bending that moves the tip axially".into(),
        });
    }
    Ok(())
}

/// The tracking law's bending speed (rad/s) and whether the integral may run.
fn tracking_speed(
    p: &TrackingParams,
    est: &TissueEstimate,
    integral: f64,
    last_tip: f64,
    u_max: f64,
    robot: &RobotState,
    dt: f64,
) -> Result<(f64, f64)> {
    need_sensitivity(robot.axial_sensitivity)?;
    let r = p.estimator.sheath_radius;
    // The target contact, lowered where the identified contact law (once its scale is
    // known to within `confident_scale`) says it would press harder than the force cap.
    let confident = robot.compliance > 0.0 && est.contact_scale_std < p.confident_scale * est.contact_scale;
    let ratio = if confident && est.contact_scale * contact_phi(p.target_ratio) > p.max_force {
        ratio_for_force(p.max_force, est.contact_scale).max(p.min_target_ratio)
    } else {
        p.target_ratio
    };
    // Free gap at that contact: y* minus the probe's deflection F* C.
    let goal = r * (PI * ratio).cos() - robot.compliance * est.contact_scale * contact_phi(ratio);
    let tau = p.min_time_constant.max(p.time_constant_periods * (dt + p.estimator.latency));
    let gap = est.free_gap + p.feedforward * est.velocity * 0.5 * dt;
    let error = gap - goal;
    let tip = if p.horizon > 0 {
        predictive_tip(p, est.free_gap - goal, p.feedforward * est.velocity, last_tip, u_max, dt)
    } else {
        p.feedforward * est.velocity + error / tau + p.integral_gain * integral
    };
    Ok((tip / robot.axial_sensitivity, error))
}

/// Longest horizon of the model-predictive variant.
pub const MAX_HORIZON: usize = 16;

/// The model-predictive variant: tip speeds `u_0 .. u_N-1` (one per period, `u_0` now)
/// minimising `sum_k e_k^2 + smoothing sum_k (dt (u_k - u_k-1))^2` with the free-gap error
/// `e_k = e_0 + k v dt - dt sum_{j<k} u_j` (the tissue at the estimated velocity `v`, the
/// tip as the kinematic model moves it) and `|u_k| <= u_max`. A convex quadratic
/// programme in `N` unknowns, solved by projected Gauss-Seidel (exact minimisation along
/// each coordinate, clipped to the bound, until nothing moves); only `u_0` is applied.
fn predictive_tip(p: &TrackingParams, e0: f64, v: f64, last_tip: f64, u_max: f64, dt: f64) -> f64 {
    let n = p.horizon.min(MAX_HORIZON);
    // Work in metres per period: x_j = dt u_j.
    let mut h = [[0.0f64; MAX_HORIZON]; MAX_HORIZON];
    let mut g = [0.0f64; MAX_HORIZON];
    // Tracking term: e_k = a_k - sum_{j<k} x_j for k = 1..=n.
    for k in 1..=n {
        let a = e0 + k as f64 * v * dt;
        for i in 0..k {
            g[i] -= a;
            for v in h[i].iter_mut().take(k) {
                *v += 1.0;
            }
        }
    }
    // Smoothing term: (x_j - x_j-1)^2 with x_-1 the last command.
    let w = p.smoothing;
    let prev = last_tip * dt;
    for j in 0..n {
        h[j][j] += w * if j + 1 < n { 2.0 } else { 1.0 };
        if j + 1 < n {
            h[j][j + 1] -= w;
            h[j + 1][j] -= w;
        }
    }
    g[0] -= w * prev;
    let bound = u_max * dt;
    let mut x = [0.0f64; MAX_HORIZON];
    for xi in x.iter_mut().take(n) {
        *xi = (v * dt).clamp(-bound, bound);
    }
    for _ in 0..200 {
        let mut change = 0.0f64;
        for i in 0..n {
            let grad = (0..n).map(|j| h[i][j] * x[j]).sum::<f64>() + g[i];
            let next = (x[i] - grad / h[i][i].max(1e-12)).clamp(-bound, bound);
            change = change.max((next - x[i]).abs());
            x[i] = next;
        }
        if change < 1e-9 * bound.max(1e-12) {
            break;
        }
    }
    x[0] / dt
}

impl ContactController for AdaptiveContact {
    fn command(&mut self, tactile: &TactileEstimate, robot: &RobotState, dt: f64) -> Result<Command> {
        check_inputs(tactile, robot, dt)?;
        // The estimator sees every frame, also those the safety layer acts on.
        let tracked = match &mut self.law {
            LawState::Tracking { estimator, .. } => estimator.update(tactile, robot, dt),
            LawState::Thesis { .. } => None,
        };
        let mut seek_cap = None;
        if !tactile.perception_ok || !tactile.tissue_found {
            self.lost += 1;
            if let LawState::Thesis { previous_error, tissue_position, tissue_velocity, .. } = &mut self.law {
                *previous_error = None;
                *tissue_position = None;
                *tissue_velocity = 0.0;
            }
            if self.lost <= self.limits.hold_frames {
                return Ok(self.limits.command(robot.bending, 0.0, dt, ControlMode::Hold));
            }
            match (tactile.perception_ok, self.limits.out_of_view) {
                (true, OutOfView::Seek(v)) => seek_cap = Some(v),
                _ => {
                    return Ok(self.limits.command(
                        robot.bending,
                        -self.limits.backoff_speed,
                        dt,
                        ControlMode::BackOff,
                    ));
                }
            }
        } else {
            self.lost = 0;
        }
        let limits = self.limits;
        let speed = match &mut self.law {
            LawState::Thesis { params, target, previous_error, tissue_position, tissue_velocity } => {
                thesis_speed(params, target, previous_error, tissue_position, tissue_velocity, tactile, robot, dt)?
            }
            LawState::Tracking { params, integral, last_tip, .. } => match tracked {
                Some(est) => {
                    let u_max = limits.max_speed * robot.axial_sensitivity.abs();
                    let (speed, error) = tracking_speed(params, &est, *integral, *last_tip, u_max, robot, dt)?;
                    *last_tip = speed * robot.axial_sensitivity;
                    // Anti-windup: integrate only while the command is not saturated.
                    let free = (robot.bending + speed * dt) > limits.min_bending
                        && (robot.bending + speed * dt) < limits.max_bending
                        && speed.abs() < limits.max_speed;
                    if free && params.integral_gain > 0.0 && seek_cap.is_none() {
                        *integral += error * dt;
                    }
                    speed
                }
                // Never seen: approach as the thesis' law would with d_m = H.
                None => seek_cap.unwrap_or(0.0),
            },
        };
        if tactile.contact_ratio > self.limits.max_contact_ratio {
            // Away at least at the force-limit speed, faster if the control law asks for it.
            let away = speed.min(-self.limits.force_limit_speed);
            return Ok(self.limits.command(robot.bending, away, dt, ControlMode::ForceLimit));
        }
        if let Some(cap) = seek_cap {
            return Ok(self.limits.command(robot.bending, speed.clamp(-cap, cap), dt, ControlMode::Track));
        }
        Ok(self.limits.command(robot.bending, speed, dt, ControlMode::Track))
    }

    fn reset(&mut self) {
        self.lost = 0;
        match &mut self.law {
            LawState::Thesis { params, target, previous_error, tissue_position, tissue_velocity } => {
                *target = params.initial_target;
                *previous_error = None;
                *tissue_position = None;
                *tissue_velocity = 0.0;
            }
            LawState::Tracking { estimator, integral, last_tip, .. } => {
                estimator.reset();
                *integral = 0.0;
                *last_tip = 0.0;
            }
        }
    }

    fn limits(&self) -> &SafetyLimits {
        &self.limits
    }
}
