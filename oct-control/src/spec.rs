//! Contact controllers by name: one parser and one builder for the command lines, the
//! experiments and a user's own configuration files.
//!
//! | name | controller |
//! |---|---|
//! | `tracking` | [`AdaptiveContact::tracking`] with [`TrackingParams::stras`] (the default law, 32 Hz) |
//! | `thesis` | [`AdaptiveContact::new`] with [`AdaptiveParams::for_drive`] (eq. 4.6 - 4.9, 8 Hz) |
//! | `fast32` | the thesis' law with [`AdaptiveParams::for_drive_32hz`] (32 Hz, contact-side gain) |
//! | `distance` | the distance-form error without feed-forward |
//! | `distance-ff` | [`AdaptiveParams::distance_feedforward`] |
//! | `fixed:DEG` | [`FixedBending`] of the arm at `DEG` degrees (open loop) |
//!
//! [`ControllerSpec::build`] takes [`Override`]s, `NAME=VALUE` in the units of the
//! parameter struct's own field (SI): for `tracking` the fields of [`TrackingParams`]
//! (`time_constant_periods`, `target_ratio`, `max_force`, `integral_gain`, `feedforward`,
//! `horizon`, `smoothing`, `confident_scale`) and of its estimator (`accel_noise`,
//! `contact_noise`, `reversal_speed`, `initial_scale`, `maneuver_gate`); for the thesis'
//! law the fields of [`AdaptiveParams`] (`kp`, `kd`, `mu`, `leak`, `quality_threshold`,
//! `target_scale`, `pressing_gain`, `pressing_margin`). An unknown name is refused with
//! the names that exist.
//!
//! ```
//! use oct_control::sim::Drive;
//! use oct_control::spec::{ControllerSpec, Override};
//! let spec: ControllerSpec = "thesis".parse()?;
//! assert_eq!(spec.default_rate(), 8.0);
//! let kp: Override = "kp=0.5".parse()?;
//! let controller = spec.build(Drive::Arm, 0.125, &[kp])?;
//! assert!("fixed:39".parse::<ControllerSpec>()?.build(Drive::Endoscope, 0.125, &[]).is_err());
//! # Ok::<(), oct_control::Error>(())
//! ```

use std::fmt;
use std::str::FromStr;

use crate::controller::{
    AdaptiveContact, AdaptiveParams, ContactController, FixedBending, SafetyLimits, TrackingParams,
};
use crate::sim::Drive;
use crate::{Error, Result};

/// A contact controller by name ([module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControllerSpec {
    /// The tracking law (Kalman tissue and stiffness estimate with feed-forward).
    Tracking,
    /// The thesis' eq. 4.6 - 4.9 with the drive's 8 Hz gains.
    Thesis,
    /// The thesis' law with the drive's 32 Hz gains and the contact-side gain.
    Fast32,
    /// The distance-form error, without feed-forward.
    Distance,
    /// The distance-form error with tissue-velocity feed-forward.
    DistanceFf,
    /// Open-loop bending of the arm, in degrees.
    Fixed(f64),
}

/// The names [`ControllerSpec`] parses (`fixed` takes `:DEG`).
pub const CONTROLLER_NAMES: [&str; 6] = ["tracking", "thesis", "fast32", "distance", "distance-ff", "fixed:DEG"];

impl FromStr for ControllerSpec {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        let bad = |expected: String| Error::InvalidParameter { name: "controller", value: s.to_string(), expected };
        Ok(match s {
            "tracking" => Self::Tracking,
            "thesis" => Self::Thesis,
            "fast32" => Self::Fast32,
            "distance" => Self::Distance,
            "distance-ff" => Self::DistanceFf,
            _ => match s.strip_prefix("fixed:") {
                Some(deg) => {
                    let d: f64 = deg.parse().map_err(|_| bad("fixed:DEG with DEG a number of degrees".into()))?;
                    if !(d.is_finite() && (0.0..=180.0).contains(&d)) {
                        return Err(bad("fixed:DEG with DEG in 0 ..= 180".into()));
                    }
                    Self::Fixed(d)
                }
                None => return Err(bad(format!("one of {}", CONTROLLER_NAMES.join(", ")))),
            },
        })
    }
}

impl fmt::Display for ControllerSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Tracking => f.write_str("tracking"),
            Self::Thesis => f.write_str("thesis"),
            Self::Fast32 => f.write_str("fast32"),
            Self::Distance => f.write_str("distance"),
            Self::DistanceFf => f.write_str("distance-ff"),
            Self::Fixed(d) => write!(f, "fixed:{d}"),
        }
    }
}

/// One parameter set by name, `NAME=VALUE` ([module docs](self)).
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// The field name.
    pub name: String,
    /// Its value, in the field's own units.
    pub value: f64,
}

impl FromStr for Override {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        let bad = || Error::InvalidParameter {
            name: "override",
            value: s.to_string(),
            expected: "NAME=VALUE with a finite number, e.g. kp=0.5".into(),
        };
        let (name, value) = s.split_once('=').ok_or_else(bad)?;
        let value: f64 = value.trim().parse().map_err(|_| bad())?;
        if !value.is_finite() {
            return Err(bad());
        }
        Ok(Self { name: name.trim().to_string(), value })
    }
}

/// A parameter that takes an override: its name and where it is in the struct.
type Field<P> = (&'static str, fn(&mut P) -> &mut f64);

/// The `f64` fields `tracking` takes overrides for (and `horizon`, a whole number).
const TRACKING_FIELDS: [Field<TrackingParams>; 12] = [
    ("time_constant_periods", |p| &mut p.time_constant_periods),
    ("target_ratio", |p| &mut p.target_ratio),
    ("max_force", |p| &mut p.max_force),
    ("integral_gain", |p| &mut p.integral_gain),
    ("feedforward", |p| &mut p.feedforward),
    ("smoothing", |p| &mut p.smoothing),
    ("confident_scale", |p| &mut p.confident_scale),
    ("accel_noise", |p| &mut p.estimator.accel_noise),
    ("contact_noise", |p| &mut p.estimator.contact_noise),
    ("reversal_speed", |p| &mut p.estimator.reversal_speed),
    ("initial_scale", |p| &mut p.estimator.initial_scale),
    ("maneuver_gate", |p| &mut p.estimator.maneuver_gate),
];

/// The fields the thesis' law takes overrides for.
const ADAPTIVE_FIELDS: [Field<AdaptiveParams>; 8] = [
    ("kp", |p| &mut p.kp),
    ("kd", |p| &mut p.kd),
    ("mu", |p| &mut p.mu),
    ("leak", |p| &mut p.leak),
    ("quality_threshold", |p| &mut p.quality_threshold),
    ("target_scale", |p| &mut p.target_scale),
    ("pressing_gain", |p| &mut p.pressing_gain),
    ("pressing_margin", |p| &mut p.pressing_margin),
];

/// Sets `o` in `params` through `fields`; `false` when no field has its name.
fn set_field<P>(params: &mut P, fields: &[Field<P>], o: &Override) -> bool {
    match fields.iter().find(|(name, _)| *name == o.name) {
        Some((_, field)) => {
            *field(params) = o.value;
            true
        }
        None => false,
    }
}

/// The refusal of an override no field has, listing the names that exist.
fn unknown(o: &Override, names: &[&str]) -> Error {
    Error::InvalidParameter {
        name: "override",
        value: o.name.clone(),
        expected: if names.is_empty() {
            "no override: a fixed bending has no parameter".into()
        } else {
            format!("one of {}", names.join(", "))
        },
    }
}

impl ControllerSpec {
    /// The control rate the law was tuned for (Hz): 32 for `tracking` and `fast32`, 8 for
    /// the others.
    pub fn default_rate(&self) -> f64 {
        if matches!(self, Self::Tracking | Self::Fast32) { 32.0 } else { 8.0 }
    }

    /// The name of the thesis' tables (`Fix-39°`, `Adaptive (eq. 4.6-4.9)`, ...).
    pub fn label(&self) -> String {
        match self {
            Self::Tracking => "Adaptive, tracking".into(),
            Self::Thesis => "Adaptive (eq. 4.6-4.9)".into(),
            Self::Fast32 => "Adaptive at 32 Hz, pressing gain".into(),
            Self::Distance => "Adaptive, distance".into(),
            Self::DistanceFf => "Adaptive, distance + FF".into(),
            Self::Fixed(d) => format!("Fix-{d:.0}°"),
        }
    }

    /// The arm bending a run of this controller starts from (rad): the fixed bending's own
    /// angle, `None` for the closed-loop laws.
    pub fn initial_arm_bending(&self) -> Option<f64> {
        match self {
            Self::Fixed(d) => Some(d.to_radians()),
            _ => None,
        }
    }

    /// The thesis-law parameters for `drive` (`None` for `tracking` and `fixed`).
    pub fn adaptive_params(&self, drive: Drive) -> Option<AdaptiveParams> {
        match self {
            Self::Thesis => Some(AdaptiveParams::for_drive(drive)),
            Self::Fast32 => Some(AdaptiveParams::for_drive_32hz(drive)),
            Self::Distance => Some(AdaptiveParams { feedforward: false, ..AdaptiveParams::distance_feedforward() }),
            Self::DistanceFf => Some(AdaptiveParams::distance_feedforward()),
            Self::Tracking | Self::Fixed(_) => None,
        }
    }

    /// The controller for `drive` with `latency` (s; the tracking law's estimator uses it),
    /// the drive's [`SafetyLimits::for_drive`], and `overrides` applied in order. Refused:
    /// a fixed bending of the endoscope (it bends the arm), an unknown override, a value the
    /// controller's own checks refuse.
    pub fn build(&self, drive: Drive, latency: f64, overrides: &[Override]) -> Result<Box<dyn ContactController>> {
        let limits = SafetyLimits::for_drive(drive);
        Ok(match self {
            Self::Tracking => {
                let mut p = TrackingParams::stras(latency);
                for o in overrides {
                    if o.name == "horizon" {
                        if !(o.value >= 0.0 && o.value.fract() == 0.0 && o.value <= 1e6) {
                            return Err(Error::InvalidParameter {
                                name: "horizon",
                                value: o.value.to_string(),
                                expected: "a whole number of periods, 0 ..= 1e6".into(),
                            });
                        }
                        p.horizon = o.value as usize;
                    } else if !set_field(&mut p, &TRACKING_FIELDS, o) {
                        let mut names: Vec<&str> = TRACKING_FIELDS.iter().map(|f| f.0).collect();
                        names.insert(5, "horizon");
                        return Err(unknown(o, &names));
                    }
                }
                Box::new(AdaptiveContact::tracking(p, limits)?)
            }
            Self::Fixed(d) => {
                if drive != Drive::Arm {
                    return Err(Error::InvalidParameter {
                        name: "drive",
                        value: "endoscope".into(),
                        expected: "the arm: a fixed bending bends the OCT arm".into(),
                    });
                }
                if let Some(o) = overrides.first() {
                    return Err(unknown(o, &[]));
                }
                Box::new(FixedBending::new(d.to_radians(), limits)?)
            }
            _ => {
                let mut p = self.adaptive_params(drive).expect("a thesis-law variant");
                for o in overrides {
                    if !set_field(&mut p, &ADAPTIVE_FIELDS, o) {
                        return Err(unknown(o, &ADAPTIVE_FIELDS.map(|f| f.0)));
                    }
                }
                Box::new(AdaptiveContact::new(p, limits)?)
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::RobotState;
    use crate::tactile::TactileEstimate;

    #[test]
    fn names_round_trip() {
        for name in ["tracking", "thesis", "fast32", "distance", "distance-ff", "fixed:39", "fixed:12.5"] {
            let spec: ControllerSpec = name.parse().unwrap();
            assert_eq!(spec.to_string(), name);
        }
        for bad in ["", "pid", "fixed:", "fixed:abc", "fixed:-3", "fixed:inf", "Thesis"] {
            assert!(matches!(bad.parse::<ControllerSpec>(), Err(Error::InvalidParameter { .. })), "{bad}");
        }
        assert_eq!("fixed:39".parse::<ControllerSpec>().unwrap().label(), "Fix-39°");
    }

    #[test]
    fn overrides_parse_and_are_checked_by_name() {
        let o: Override = " kp = 0.5".parse().unwrap();
        assert_eq!(o, Override { name: "kp".into(), value: 0.5 });
        for bad in ["kp", "kp=", "kp=x", "kp=nan", "=1e400"] {
            assert!(bad.parse::<Override>().is_err(), "{bad}");
        }
        let err = ControllerSpec::Tracking.build(Drive::Arm, 0.03, &["kp=1".parse().unwrap()]).err().unwrap();
        assert!(err.to_string().contains("time_constant_periods"), "{err}");
        let err = ControllerSpec::Thesis.build(Drive::Arm, 0.125, &["horizon=3".parse().unwrap()]).err().unwrap();
        assert!(err.to_string().contains("pressing_margin"), "{err}");
        assert!(ControllerSpec::Fixed(39.0).build(Drive::Arm, 0.125, &["kp=1".parse().unwrap()]).is_err());
        assert!(ControllerSpec::Tracking.build(Drive::Arm, 0.03, &["horizon=2.5".parse().unwrap()]).is_err());
        // The controller's own checks still apply to an overridden value.
        assert!(ControllerSpec::Thesis.build(Drive::Arm, 0.125, &["kp=-1".parse().unwrap()]).is_err());
    }

    /// An override changes what the controller does: a larger K_p commands a faster bending
    /// for the same tactile reading (tissue seen, not yet touched).
    #[test]
    fn an_override_reaches_the_controller() {
        let state = RobotState { bending: 0.6, axial_position: 0.0, axial_sensitivity: 1.0, compliance: 0.0 };
        let reading = TactileEstimate {
            distance_ratio: 0.4,
            contact_ratio: 0.0,
            quality: false,
            tissue_found: true,
            perception_ok: true,
            confidence: 1.0,
        };
        let speed = |kp: f64| {
            let o = Override { name: "kp".into(), value: kp };
            let mut c = ControllerSpec::Thesis.build(Drive::Arm, 0.125, &[o]).unwrap();
            let mut last = 0.0;
            for _ in 0..3 {
                last = c.command(&reading, &state, 0.125).unwrap().speed;
            }
            last
        };
        let (slow, fast) = (speed(0.05), speed(0.5));
        assert!(fast.abs() > slow.abs(), "kp 0.5 -> {fast}, kp 0.05 -> {slow}");
    }

    #[test]
    fn every_law_builds_for_its_drives() {
        for spec in ["tracking", "thesis", "fast32", "distance", "distance-ff"] {
            let spec: ControllerSpec = spec.parse().unwrap();
            for drive in [Drive::Arm, Drive::Endoscope] {
                spec.build(drive, 1.0 / spec.default_rate(), &[]).unwrap();
            }
        }
        assert!(ControllerSpec::Fixed(39.0).build(Drive::Endoscope, 0.125, &[]).is_err());
        assert_eq!(ControllerSpec::Fixed(90.0).initial_arm_bending(), Some(std::f64::consts::FRAC_PI_2));
    }
}
