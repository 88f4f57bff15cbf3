//! Contact controllers: the fixed-bending baseline and the PD + reference-adaptive
//! controller of sec. 4.4.4 (eq. 4.6 - 4.9), behind one safety layer.
//!
//! Bending is signed so that a positive change moves the probe towards the tissue (the
//! `+x` / `T[0]` direction of the kinematic models).

use std::f64::consts::PI;

use crate::error::{Error, Result, finite, param};
use crate::tactile::TactileEstimate;

/// What the controller knows about the robot this frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotState {
    /// Current value of the controlled bending (rad).
    pub bending: f64,
    /// Axial tip coordinate `T[0]` of the unloaded probe at the current configuration (m),
    /// from a `ContinuumModel`.
    pub axial_position: f64,
    /// `dT[0] / d bending` at the current configuration (m/rad), from the model's Jacobian.
    pub axial_sensitivity: f64,
}

/// Why the command is what it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlMode {
    /// Open-loop fixed bending.
    Fixed,
    /// Closed-loop contact regulation.
    Track,
    /// Tissue lost or perception failed: holding the bending.
    Hold,
    /// Tissue lost for longer than the hold: bending away at the back-off speed.
    BackOff,
    /// Contact ratio above the force-proxy limit: bending away (at least at the force-limit speed).
    ForceLimit,
}

/// A bending command: target and the speed to move at. Always inside the limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Target bending (rad), within `[min_bending, max_bending]`.
    pub bending: f64,
    /// Commanded bending speed (rad/s), within `[-max_speed, max_speed]`.
    pub speed: f64,
    /// Why.
    pub mode: ControlMode,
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
    pub fn check(&self) -> Result<()> {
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

    /// Clamps a desired speed into a command that respects every limit.
    pub fn command(&self, bending: f64, speed: f64, dt: f64, mode: ControlMode) -> Command {
        let target = (bending + speed * dt).clamp(self.min_bending, self.max_bending);
        let speed = ((target - bending) / dt).clamp(-self.max_speed, self.max_speed);
        Command { bending: target, speed, mode }
    }
}

/// Tactile estimate + robot state -> bending command, once per processed frame.
pub trait ContactController {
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
    limits: SafetyLimits,
}

impl FixedBending {
    /// Holds `bending` (rad), which must lie within the limits.
    pub fn new(bending: f64, limits: SafetyLimits) -> Result<Self> {
        limits.check()?;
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

    /// The distance-form controller with tissue-velocity feed-forward (gains in 1/s and
    /// dimensionless, the same for any drive; docs/control.md).
    pub fn distance_feedforward() -> Self {
        Self { kp: 2.0, kd: 0.0, error: ErrorForm::Distance, feedforward: true, ..Self::arm() }
    }

    /// Checks the parameters.
    pub fn check(&self) -> Result<()> {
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

/// The PD + reference-adaptive contact controller (eq. 4.6 - 4.9):
///
/// - `S = [delta >= delta_s]` (eq. 4.8); `c_t,k = alpha c_t,k-1 + (1 - alpha)(1 - S)` (eq. 4.9):
///   poor quality raises the target contact, good quality lets it leak away;
/// - `e_k = c_t,k - (delta_k - mu d_m,k / H)` (eq. 4.6, in contact-ratio units);
/// - `v_k = K_p e_k + K_d (e_k - e_k-1)` (eq. 4.7); `beta* = beta_k + v_k dt`;
///
/// then the safety layer: speed and bending limits, the contact-ratio force proxy, and
/// hold-then-back-off when the tissue is lost or perception fails.
#[derive(Debug, Clone)]
pub struct AdaptiveContact {
    params: AdaptiveParams,
    limits: SafetyLimits,
    target: f64,
    previous_error: Option<f64>,
    lost: usize,
    tissue_position: Option<f64>,
    tissue_velocity: f64,
}

impl AdaptiveContact {
    /// A controller with checked parameters and limits.
    pub fn new(params: AdaptiveParams, limits: SafetyLimits) -> Result<Self> {
        params.check()?;
        limits.check()?;
        Ok(Self {
            params,
            limits,
            target: params.initial_target,
            previous_error: None,
            lost: 0,
            tissue_position: None,
            tissue_velocity: 0.0,
        })
    }

    /// The current normalised target `c_t` (the contact-ratio target is `target_scale c_t`).
    pub fn target_contact(&self) -> f64 {
        self.target
    }

    /// The parameters.
    pub fn params(&self) -> &AdaptiveParams {
        &self.params
    }

    /// The current estimate of the tissue's axial velocity (m/s; feed-forward only).
    pub fn tissue_velocity(&self) -> f64 {
        self.tissue_velocity
    }

    /// Distance from the probe axis to the tissue surface implied by the estimate (m).
    fn tissue_offset(&self, t: &TactileEstimate) -> f64 {
        let r = self.params.sheath_radius;
        if t.contact_ratio > 0.0 {
            r * (PI * t.contact_ratio.min(0.5)).cos()
        } else {
            r + t.distance_ratio * self.params.field_of_view
        }
    }
}

impl ContactController for AdaptiveContact {
    fn command(&mut self, tactile: &TactileEstimate, robot: &RobotState, dt: f64) -> Result<Command> {
        check_inputs(tactile, robot, dt)?;
        let mut seek_cap = None;
        if !tactile.perception_ok || !tactile.tissue_found {
            self.lost += 1;
            self.previous_error = None;
            self.tissue_position = None;
            self.tissue_velocity = 0.0;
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
        let p = self.params;
        // Eq. 4.8 - 4.9.
        let s = if tactile.contact_ratio >= p.quality_threshold { 1.0 } else { 0.0 };
        self.target = p.leak * self.target + (1.0 - p.leak) * (1.0 - s);
        // Eq. 4.6 - 4.7.
        let sens = robot.axial_sensitivity;
        let (e, to_speed) = match p.error {
            ErrorForm::Thesis => {
                (p.target_scale * self.target - (tactile.contact_ratio - p.mu * tactile.distance_ratio), 1.0)
            }
            ErrorForm::Distance => {
                if sens.abs() < 1e-6 {
                    return Err(Error::InvalidParameter {
                        name: "robot.axial_sensitivity",
                        value: sens.to_string(),
                        reason: "the distance form needs a bending that moves the tip axially",
                    });
                }
                let goal = p.sheath_radius * (PI * (p.target_scale * self.target).min(0.5)).cos();
                (self.tissue_offset(tactile) - goal, 1.0 / sens)
            }
        };
        let de = self.previous_error.map_or(0.0, |prev| e - prev);
        self.previous_error = Some(e);
        // Piecewise-linear in the error: the pressing gain only beyond the margin.
        let shaped =
            if e < -p.pressing_margin { -p.pressing_margin + p.pressing_gain * (e + p.pressing_margin) } else { e };
        let gain = if e < -p.pressing_margin { p.pressing_gain } else { 1.0 };
        let mut speed = (p.kp * shaped + gain * p.kd * de) * to_speed;
        if p.feedforward && tactile.distance_ratio < 1.0 {
            let x = robot.axial_position + self.tissue_offset(tactile);
            if let Some(prev) = self.tissue_position {
                let v = (x - prev) / dt;
                self.tissue_velocity =
                    p.feedforward_smoothing * self.tissue_velocity + (1.0 - p.feedforward_smoothing) * v;
            }
            self.tissue_position = Some(x);
            if robot.axial_sensitivity.abs() > 1e-6 {
                speed += self.tissue_velocity / robot.axial_sensitivity;
            }
        } else {
            self.tissue_position = None;
        }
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
        self.target = self.params.initial_target;
        self.previous_error = None;
        self.lost = 0;
        self.tissue_position = None;
        self.tissue_velocity = 0.0;
    }

    fn limits(&self) -> &SafetyLimits {
        &self.limits
    }
}
