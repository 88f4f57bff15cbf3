//! Every ContactController of ours passes the conformance suite, and broken ones fail it.

use oct_control::conformance::{Params, check};
use oct_control::tactile::TactileEstimate;
use oct_control::{
    AdaptiveContact, AdaptiveParams, Command, ContactController, ControlMode, FixedBending, Result, RobotState,
    SafetyLimits, TrackingParams,
};

#[test]
fn our_controllers_conform() {
    let r = check(&mut AdaptiveContact::default(), &Params::default()).unwrap();
    assert!(r.modes[1] > 0 && r.modes[3] > 0, "{:?}", r.modes);
    for (limits, params) in
        [(SafetyLimits::arm(), AdaptiveParams::arm()), (SafetyLimits::endoscope(), AdaptiveParams::endoscope())]
    {
        check(&mut AdaptiveContact::new(params, limits).unwrap(), &Params::default()).unwrap();
        check(&mut AdaptiveContact::tracking(TrackingParams::stras(0.1), limits).unwrap(), &Params::default()).unwrap();
        let fixed = check(&mut FixedBending::new(0.4, limits).unwrap(), &Params::default()).unwrap();
        assert_eq!(fixed.modes[0], fixed.commands);
    }
}

/// Passes the law's target through without the limits.
struct Unclamped(AdaptiveContact);

impl ContactController for Unclamped {
    fn command(&mut self, t: &TactileEstimate, r: &RobotState, dt: f64) -> Result<Command> {
        let c = self.0.command(t, r, dt)?;
        Ok(Command { bending: r.bending + 3.0 * c.speed * dt, ..c })
    }
    fn reset(&mut self) {
        self.0.reset()
    }
    fn limits(&self) -> &SafetyLimits {
        self.0.limits()
    }
}

/// Keeps approaching when perception fails.
struct Reckless(AdaptiveContact);

impl ContactController for Reckless {
    fn command(&mut self, t: &TactileEstimate, r: &RobotState, dt: f64) -> Result<Command> {
        let c = self.0.command(t, r, dt)?;
        if !t.perception_ok {
            let l = *self.0.limits();
            let bending = (r.bending + 0.01).clamp(l.min_bending, l.max_bending);
            return Ok(Command { bending, speed: (0.01 / dt).min(0.5 * l.max_speed), mode: ControlMode::Track });
        }
        Ok(c)
    }
    fn reset(&mut self) {
        self.0.reset()
    }
    fn limits(&self) -> &SafetyLimits {
        self.0.limits()
    }
}

#[test]
fn broken_controllers_fail() {
    let e = check(&mut Unclamped(AdaptiveContact::default()), &Params::default()).unwrap_err();
    assert_eq!(e.check, "limits", "{e}");
    let e = check(&mut Reckless(AdaptiveContact::default()), &Params::default()).unwrap_err();
    assert_eq!(e.check, "lost tissue", "{e}");
}
