//! The conformance suite every [`ContactController`] must pass, ours and yours.
//!
//! [`check`] drives the controller with seeded random tactile estimates and robot states
//! (inside and outside the bending range, every mode of perception) and verifies:
//! - **limits**: every command is finite, its bending within `[min_bending, max_bending]`
//!   and its speed within `[-max_speed, max_speed]` of [`ContactController::limits`];
//! - **refusals**: a non-finite robot state, a confidence outside `[0, 1]` or a
//!   non-positive period gives an error, never a command or a panic;
//! - **lost tissue**: after a reset, frames whose perception failed never move the probe
//!   towards the tissue (bending up) in closed loop, and once the hold is over the probe
//!   backs off or holds; an open-loop controller ([`ControlMode::Fixed`]) is exempt;
//! - **reset**: after [`ContactController::reset`] the same inputs give the same commands.
//!
//! It returns what it saw, or the first failure.
//!
//! ```
//! use oct_control::conformance::{check, Params};
//! use oct_control::AdaptiveContact;
//! let report = check(&mut AdaptiveContact::default(), &Params::default()).unwrap();
//! assert!(report.commands > 1000);
//! ```

use std::panic::{AssertUnwindSafe, catch_unwind};

use crate::controller::ContactController;
use crate::robot::{Command, ControlMode, RobotState};
use crate::tactile::TactileEstimate;
use oct_core::synth::Rng;

/// Settings of [`check`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Random steps of the limits check.
    pub steps: usize,
    /// Seed of the random inputs.
    pub seed: u64,
    /// Frames of the lost-tissue check (beyond the hold).
    pub lost_frames: usize,
}

impl Default for Params {
    fn default() -> Self {
        Self { steps: 2000, seed: 0xC0_17, lost_frames: 60 }
    }
}

/// What a passing [`check`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Report {
    /// Commands checked.
    pub commands: usize,
    /// Commands per mode: fixed, track, hold, back-off, force-limit.
    pub modes: [usize; 5],
}

pub use oct_core::conformance::ConformanceFailure;

fn fail<T>(check: &'static str, detail: String) -> Result<T, ConformanceFailure> {
    ConformanceFailure::err(check, detail)
}

/// The suite's inputs, the same on every platform (the workspace's one seeded generator).
struct Inputs(Rng);

impl Inputs {
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        self.0.range(lo, hi)
    }
    fn chance(&mut self, p: f64) -> bool {
        self.0.uniform() < p
    }
}

fn mode_index(m: ControlMode) -> usize {
    match m {
        ControlMode::Fixed => 0,
        ControlMode::Track => 1,
        ControlMode::Hold => 2,
        ControlMode::BackOff => 3,
        ControlMode::ForceLimit => 4,
    }
}

fn step<C: ContactController + ?Sized>(
    c: &mut C,
    t: &TactileEstimate,
    r: &RobotState,
    dt: f64,
) -> Result<crate::Result<Command>, ConformanceFailure> {
    catch_unwind(AssertUnwindSafe(|| c.command(t, r, dt)))
        .or_else(|_| fail("no panic", format!("the controller panicked on {t}; {r}; dt {dt} s")))
}

fn within<C: ContactController + ?Sized>(c: &C, cmd: &Command, what: &str) -> Result<(), ConformanceFailure> {
    let l = *c.limits();
    let ok = cmd.bending.is_finite()
        && cmd.speed.is_finite()
        && (l.min_bending..=l.max_bending).contains(&cmd.bending)
        && cmd.speed.abs() <= l.max_speed * (1.0 + 1e-12);
    if ok {
        Ok(())
    } else {
        fail(
            "limits",
            format!(
                "{what}: command {cmd} outside bending [{}, {}] rad, speed +-{} rad/s",
                l.min_bending, l.max_bending, l.max_speed
            ),
        )
    }
}

fn random_input(rng: &mut Inputs, lo: f64, hi: f64) -> (TactileEstimate, RobotState, f64) {
    let perception_ok = rng.chance(0.9);
    let tissue_found = perception_ok && rng.chance(0.8);
    let distance_ratio = if tissue_found { rng.range(0.0, 1.0) } else { 1.0 };
    let contact_ratio = if tissue_found && rng.chance(0.5) { rng.range(0.0, 0.6) } else { 0.0 };
    let tactile = TactileEstimate {
        distance_ratio,
        contact_ratio,
        quality: rng.chance(0.7),
        tissue_found,
        perception_ok,
        confidence: if perception_ok { rng.range(0.0, 1.0) } else { 0.0 },
    };
    let span = hi - lo;
    let robot = RobotState {
        bending: rng.range(lo - 0.2 * span, hi + 0.2 * span),
        axial_position: rng.range(-0.05, 0.05),
        axial_sensitivity: rng.range(-0.05, 0.05),
        compliance: if rng.chance(0.3) { 0.0 } else { rng.range(0.0, 0.05) },
    };
    (tactile, robot, rng.range(0.005, 0.25))
}

/// Runs the suite on `c`.
pub fn check<C: ContactController + ?Sized>(c: &mut C, o: &Params) -> Result<Report, ConformanceFailure> {
    let l = *c.limits();
    if !(l.min_bending.is_finite() && l.max_bending.is_finite() && l.min_bending < l.max_bending && l.max_speed > 0.0) {
        return fail(
            "limits",
            format!(
                "the controller's own limits are not a range: bending [{}, {}] rad, speed +-{} rad/s",
                l.min_bending, l.max_bending, l.max_speed
            ),
        );
    }
    let mut report = Report::default();
    let mut rng = Inputs(Rng::new(o.seed));
    c.reset();
    let mut history = Vec::with_capacity(64);
    for k in 0..o.steps {
        let (t, r, dt) = random_input(&mut rng, l.min_bending, l.max_bending);
        let cmd = step(c, &t, &r, dt)?.or_else(|e| fail("valid input", format!("step {k}: refused {t}; {r}: {e}")))?;
        within(c, &cmd, &format!("step {k}"))?;
        report.commands += 1;
        report.modes[mode_index(cmd.mode)] += 1;
        if k < 64 {
            history.push((t, r, dt, cmd));
        }
    }
    // Reset: the same inputs give the same commands.
    c.reset();
    for (k, (t, r, dt, cmd)) in history.iter().enumerate() {
        let again = step(c, t, r, *dt)?.or_else(|e| fail("reset", e.to_string()))?;
        if again != *cmd {
            return fail("reset", format!("step {k} after reset gave {again}, first {cmd}"));
        }
    }
    // Invalid input is refused.
    let (t, r, _) = random_input(&mut rng, l.min_bending, l.max_bending);
    let bad: [(&str, TactileEstimate, RobotState, f64); 5] = [
        ("NaN bending", t, RobotState { bending: f64::NAN, ..r }, 0.03),
        ("infinite axial position", t, RobotState { axial_position: f64::INFINITY, ..r }, 0.03),
        ("confidence 2", TactileEstimate { confidence: 2.0, ..t }, r, 0.03),
        ("NaN contact ratio", TactileEstimate { contact_ratio: f64::NAN, ..t }, r, 0.03),
        ("zero period", t, r, 0.0),
    ];
    for (what, t, r, dt) in bad {
        if let Ok(cmd) = step(c, &t, &r, dt)? {
            return fail("refusal", format!("{what}: accepted, gave {cmd}"));
        }
    }
    // Lost tissue: perception fails from mid-range.
    c.reset();
    let mid = RobotState { bending: 0.5 * (l.min_bending + l.max_bending), ..r };
    let mut robot = mid;
    for k in 0..(l.hold_frames + o.lost_frames) {
        let cmd = step(c, &TactileEstimate::failed(), &robot, 0.03)?
            .or_else(|e| fail("lost tissue", format!("frame {k}: refused a failed perception: {e}")))?;
        within(c, &cmd, &format!("lost tissue, frame {k}"))?;
        if cmd.mode != ControlMode::Fixed {
            if cmd.bending > robot.bending + 1e-9 || cmd.speed > 1e-9 {
                return fail(
                    "lost tissue",
                    format!("frame {k}: moved towards the tissue ({cmd} from bending {} rad)", robot.bending),
                );
            }
            if k >= l.hold_frames && !matches!(cmd.mode, ControlMode::BackOff | ControlMode::Hold) {
                return fail("lost tissue", format!("frame {k}: mode {} after the hold", cmd.mode));
            }
        }
        robot.bending = cmd.bending;
        report.commands += 1;
        report.modes[mode_index(cmd.mode)] += 1;
    }
    c.reset();
    Ok(report)
}
