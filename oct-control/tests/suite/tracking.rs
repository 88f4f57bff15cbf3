//! The tracking law: the tissue Kalman filter, the stiffness identification, the default
//! controller in the closed loop, and its limits.

use oct_acenet::{PathSearchEncoder, SurfaceEncoder};
use oct_control::controller::{
    AdaptiveContact, AdaptiveLaw, Command, ContactController, ControlMode, FixedBending, RobotState, SafetyLimits,
    TrackingParams,
};
use oct_control::estimate::{EstimatorParams, TissueEstimator, contact_phi, ratio_for_force};
use oct_control::grid::{GridCell, MotionShape, run_cell};
use oct_control::sim::{Drive, Motion, PhantomParams, SimParams, Simulator};
use oct_control::tactile::TactileEstimate;
use oct_robot_kinematics::contact::{ContactParams, SHEATH_FIELD_OF_VIEW, SHEATH_RADIUS};
use proptest::prelude::*;

fn seen(gap: f64, contact_ratio: f64) -> TactileEstimate {
    TactileEstimate {
        distance_ratio: if contact_ratio > 0.0 { 0.0 } else { (gap / SHEATH_FIELD_OF_VIEW).max(1e-9) },
        contact_ratio,
        quality: contact_ratio >= 0.05,
        tissue_found: true,
        perception_ok: true,
        confidence: 1.0,
    }
}

fn robot(x: f64) -> RobotState {
    RobotState { bending: 0.6, axial_position: x, axial_sensitivity: 0.0143, compliance: 1.0 / 60.0 }
}

#[test]
fn the_kalman_filter_tracks_a_known_tissue_velocity_with_the_robots_motion_subtracted() {
    let dt = 1.0 / 32.0;
    let mut est = TissueEstimator::new(EstimatorParams::stras(dt)).unwrap();
    // The tissue moves away at 6 mm/s and then back at 9 mm/s; the probe follows 90 % of
    // that and wobbles, so the gap alone would give a velocity ten times too small.
    let tissue = |t: f64| if t < 3.0 { 0.020 + 6e-3 * t } else { 0.038 - 9e-3 * (t - 3.0) };
    let probe = |t: f64| 0.017 + 0.9 * (tissue(t) - 0.020) + 0.3e-3 * (3.0 * t).sin();
    let mut last = None;
    for k in 1..=192 {
        let t = k as f64 * dt;
        let image = t - dt; // one frame of latency
        let gap = tissue(image) - probe(image) - SHEATH_RADIUS;
        last = est.update(&seen(gap, 0.0), &robot(probe(t)), dt);
        let e = last.unwrap();
        if (2.5..3.0).contains(&t) {
            assert!((e.velocity - 6e-3).abs() < 0.6e-3, "t = {t}: velocity {} m/s, truth 6 mm/s", e.velocity);
            assert!((e.position - tissue(t)).abs() < 0.1e-3, "t = {t}: position off by {}", e.position - tissue(t));
        }
        if (3.4..6.0).contains(&t) {
            // The reversal is picked up within a few frames.
            assert!((e.velocity + 9e-3).abs() < 1.0e-3, "t = {t}: velocity {} m/s, truth -9 mm/s", e.velocity);
        }
    }
    let e = last.unwrap();
    assert!(e.updated && e.position_std < 0.1e-3);
    // Frames whose segmentation failed leave the estimate coasting, not updated.
    let coast = est.update(&TactileEstimate::failed(), &robot(probe(6.1)), dt).unwrap();
    assert!(!coast.updated);
    assert!((coast.velocity - e.velocity).abs() < 1e-9);
}

#[test]
fn a_doubtful_frame_moves_the_estimate_less_than_a_trusted_one() {
    let dt = 1.0 / 32.0;
    let run = |confidence: f64| {
        let mut est = TissueEstimator::new(EstimatorParams::stras(dt)).unwrap();
        for _ in 0..60 {
            est.update(&seen(1e-3, 0.0), &robot(0.017), dt);
        }
        // One frame says the tissue jumped 0.3 mm closer.
        let mut t = seen(0.7e-3, 0.0);
        t.confidence = confidence;
        est.update(&t, &robot(0.017), dt).unwrap().position
    };
    let before = 0.017 + SHEATH_RADIUS + 1e-3;
    let trusted = (run(1.0) - before).abs();
    let doubtful = (run(0.2) - before).abs();
    assert!(trusted > 2.0 * doubtful, "trusted moved {trusted} m, doubtful {doubtful} m");
}

/// A fixed bending that feeds a tissue estimator on the side: the estimator sees the same
/// frames a controller would.
struct Observe {
    inner: FixedBending,
    est: TissueEstimator,
}

impl ContactController for Observe {
    fn command(&mut self, t: &TactileEstimate, r: &RobotState, dt: f64) -> oct_control::Result<Command> {
        self.est.update(t, r, dt);
        self.inner.command(t, r, dt)
    }
    fn reset(&mut self) {
        self.est.reset();
    }
    fn limits(&self) -> &SafetyLimits {
        self.inner.limits()
    }
}

#[test]
fn the_stiffness_estimate_converges_on_a_phantom_of_known_modulus() {
    // Stiffer phantoms are underestimated in this setting (120 kPa by 26 %, 400 kPa about 3x):
    // there the contact ratio hardly moves with the force (docs/control.md).
    for modulus in [30e3, 60e3] {
        // The tissue swings 1.6 mm about the probe at a fixed bending: in and out of contact.
        let motion = Motion::Sinusoid { range: 1.6e-3, speed: 2e-3 };
        let mut cfg = SimParams::thesis(PhantomParams::with_modulus(modulus, motion), 640, 3);
        cfg.frame_rate = 32.0;
        cfg.latency = 1.0 / 32.0;
        cfg.reference_bending = 39f64.to_radians();
        cfg.initial_arm_bending = 40f64.to_radians();
        let mut obs = Observe {
            inner: FixedBending::new(40f64.to_radians(), SafetyLimits::arm()).unwrap(),
            est: TissueEstimator::new(EstimatorParams::stras(1.0 / 32.0)).unwrap(),
        };
        let r = Simulator::new(cfg.clone()).unwrap().run(&mut obs, None).unwrap();
        assert!(r.frames.iter().any(|f| f.force > 0.0) && r.frames.iter().any(|f| f.true_gap > 0.0));
        let c = ContactParams::stras(modulus);
        let truth = modulus * c.contact_length * c.sheath_radius * c.sheath_radius / c.tissue_thickness;
        let e = obs.est.estimate().unwrap();
        let rel = (e.contact_scale - truth).abs() / truth;
        assert!(rel < 0.25, "E = {modulus} Pa: kappa {} N, truth {truth} N", e.contact_scale);
        // The data, not the prior, set it: its uncertainty fell below the prior's.
        let prior = EstimatorParams::stras(1.0 / 32.0).initial_scale;
        assert!(e.contact_scale_std < prior, "E = {modulus} Pa: kappa std {}", e.contact_scale_std);
    }
}

#[test]
fn contact_phi_and_its_inverse_agree() {
    for delta in [0.01, 0.05, 0.1, 0.2, 0.4] {
        let f = 0.5 * contact_phi(delta);
        assert!((ratio_for_force(f, 0.5) - delta).abs() < 1e-9);
    }
    assert_eq!(ratio_for_force(0.0, 1.0), 0.0);
    assert_eq!(ratio_for_force(10.0, 1.0), 0.5);
}

fn classical(cell: &GridCell) -> PathSearchEncoder {
    Simulator::new(cell.config(32.0, 1.0, 0)).unwrap().classical_encoder().unwrap()
}

#[test]
fn the_default_controller_keeps_the_tissue_in_view_at_low_force_on_two_cells() {
    // Two cells of the reported grid, a few seconds each, classical segmentation in the loop.
    let cells = [
        GridCell {
            speed: 9e-3,
            range: 10e-3,
            modulus: 120e3,
            translation: false,
            drive: Drive::Arm,
            shape: MotionShape::Sinusoid,
        },
        GridCell {
            speed: 9e-3,
            range: 20e-3,
            modulus: 600e3,
            translation: true,
            drive: Drive::Endoscope,
            shape: MotionShape::Sinusoid,
        },
    ];
    for cell in cells {
        let mut ctrl = AdaptiveContact::tracking(TrackingParams::stras(1.0 / 32.0), cell.limits()).unwrap();
        let mut enc = classical(&cell);
        let m = run_cell(&cell, 32.0, 6.0, 1, &mut ctrl, Some(&mut enc as &mut dyn SurfaceEncoder)).unwrap();
        assert!(m.visible_rate >= 0.95, "{}: visible {}", cell.label(), m.visible_rate);
        assert!(m.force_mean_mn <= 50.0, "{}: force {} mN", cell.label(), m.force_mean_mn);
    }
}

#[test]
fn the_default_is_the_tracking_law_and_the_thesis_law_stays_available() {
    let c = AdaptiveContact::default();
    assert!(matches!(c.law(), AdaptiveLaw::Tracking(_)));
    assert!(c.target_contact().is_none());
    let thesis = AdaptiveContact::new(oct_control::AdaptiveParams::arm(), SafetyLimits::arm()).unwrap();
    assert!(matches!(thesis.law(), AdaptiveLaw::Thesis(_)));
    assert!(thesis.target_contact().is_some());
    // Bad settings are refused with the field named.
    let bad = TrackingParams { target_ratio: 0.7, ..TrackingParams::default() };
    let e = AdaptiveContact::tracking(bad, SafetyLimits::arm()).unwrap_err().to_string();
    assert!(e.contains("target_ratio"), "{e}");
    let bad = TrackingParams { time_constant_periods: 0.1, ..TrackingParams::default() };
    assert!(AdaptiveContact::tracking(bad, SafetyLimits::arm()).is_err());
    // The tracking law needs a bending that moves the tip axially.
    let mut c = AdaptiveContact::default();
    let r = RobotState { axial_sensitivity: 0.0, ..robot(0.017) };
    assert!(c.command(&seen(1e-3, 0.0), &r, 1.0 / 32.0).is_err());
    // And a compliance that is not negative.
    let r = RobotState { compliance: -1.0, ..robot(0.017) };
    assert!(AdaptiveContact::default().command(&seen(1e-3, 0.0), &r, 1.0 / 32.0).is_err());
}

#[test]
fn the_tracking_law_approaches_a_distant_tissue_and_retreats_from_a_deep_contact() {
    let dt = 1.0 / 32.0;
    let mut c = AdaptiveContact::default();
    let mut cmd = c.command(&seen(2e-3, 0.0), &robot(0.017), dt).unwrap();
    for _ in 0..5 {
        cmd = c.command(&seen(2e-3, 0.0), &robot(0.017), dt).unwrap();
    }
    assert!(cmd.speed > 0.0 && cmd.mode == ControlMode::Track, "{cmd:?}");
    let mut c = AdaptiveContact::default();
    for _ in 0..6 {
        cmd = c.command(&seen(0.0, 0.3), &robot(0.017), dt).unwrap();
    }
    assert!(cmd.speed < 0.0, "{cmd:?}");
    // Beyond the force proxy the safety layer takes over.
    let cmd = c.command(&seen(0.0, 0.45), &robot(0.017), dt).unwrap();
    assert_eq!(cmd.mode, ControlMode::ForceLimit);
}

/// Two cells where the default law misses the target (issue 43), as known failures: the
/// gap is recorded with its measured value, guarded against getting 2x worse, and the test
/// fails too when the gap closes, so a fix updates it rather than passing unnoticed.
/// Classical segmentation in the loop, two motion cycles, seed 1, 32 Hz (measured
/// 2026-12-24; the 2026-12-15 grid, 20 s per cell: 0.834 visible at 26.6 mN and 0.948 at
/// 100.5 mN).
#[test]
fn known_failures_reversal_and_stiff_tissue_cells() {
    // (cell, measured visible, measured mean force mN)
    let cells = [
        // A 16 mm/s trapezoid: the probe learns of each reversal 2-3 frames late.
        (
            GridCell {
                speed: 16e-3,
                range: 10e-3,
                modulus: 20e3,
                translation: false,
                drive: Drive::Arm,
                shape: MotionShape::Trapezoid,
            },
            MEASURED_REVERSAL,
        ),
        // 600 kPa at 9 mm/s: force spikes on the approach.
        (
            GridCell {
                speed: 9e-3,
                range: 10e-3,
                modulus: 600e3,
                translation: false,
                drive: Drive::Arm,
                shape: MotionShape::Trapezoid,
            },
            MEASURED_STIFF,
        ),
    ];
    for (cell, (visible, force)) in cells {
        let mut ctrl = AdaptiveContact::tracking(TrackingParams::stras(1.0 / 32.0), cell.limits()).unwrap();
        let mut enc = classical(&cell);
        let m = run_cell(&cell, 32.0, 1.0, 1, &mut ctrl, Some(&mut enc as &mut dyn SurfaceEncoder)).unwrap();
        eprintln!("{}: visible {:.4}, force {:.2} mN", cell.label(), m.visible_rate, m.force_mean_mn);
        // Not 2x worse: the missed fraction and the force at most doubled.
        assert!(
            1.0 - m.visible_rate <= 2.0 * (1.0 - visible),
            "{}: visible {} (measured {visible})",
            cell.label(),
            m.visible_rate
        );
        assert!(m.force_mean_mn <= 2.0 * force, "{}: force {} mN (measured {force})", cell.label(), m.force_mean_mn);
        // Still a failure (visible below 0.95 or force above 50 mN): when it is fixed, say so here.
        assert!(
            m.visible_rate < 0.95 || m.force_mean_mn > 50.0,
            "{}: now meets the target ({} visible, {} mN): turn this known failure into a guard",
            cell.label(),
            m.visible_rate,
            m.force_mean_mn
        );
    }
}

/// Measured (visible, force mN) of the two known-failure cells.
const MEASURED_REVERSAL: (f64, f64) = (0.8000, 28.20);
const MEASURED_STIFF: (f64, f64) = (0.9301, 102.40);

proptest! {
    #[test]
    fn no_tracking_command_leaves_the_limits(
        d in 0.0f64..1.0, c in prop_oneof![Just(0.0f64), 0.0f64..0.5, Just(0.5)], approach in any::<bool>(),
        bend in -1.2f64..2.5, found in any::<bool>(), ok in any::<bool>(),
        steps in 1usize..16, sens in prop_oneof![-0.05f64..-1e-4, 1e-4f64..0.05], conf in 0.0f64..=1.0,
        compliance in 0.0f64..0.1, rate in 4.0f64..100.0, arm in any::<bool>(), x0 in -0.05f64..0.05,
        target in 0.02f64..0.3, tau in 0.5f64..5.0, ki in 0.0f64..50.0,
    ) {
        let limits = if arm { SafetyLimits::arm() } else { SafetyLimits::endoscope() };
        let p = TrackingParams { target_ratio: target, min_target_ratio: 0.01, time_constant_periods: tau, integral_gain: ki, ..TrackingParams::stras(1.0 / rate) };
        let mut ctrl = AdaptiveContact::tracking(p, limits).unwrap();
        let dt = 1.0 / rate;
        let mut b = bend;
        for k in 0..steps {
            // Half the cases approach: no contact at all (ratio exactly 0) and a distance
            // to close, the branch a continuous contact ratio never reaches; the others are
            // in contact, from exactly 0 (touching) up to the force proxy's 0.5.
            let contact_ratio = if approach { 0.0 } else { (c + 0.07 * k as f64) % 0.5 };
            let t = TactileEstimate {
                distance_ratio: if approach { (d + 0.13 * k as f64) % 1.0 } else { 0.0 },
                contact_ratio,
                quality: contact_ratio >= 0.05,
                tissue_found: found || k % 3 == 0,
                perception_ok: ok || k % 2 == 0,
                confidence: conf,
            };
            let r = RobotState { bending: b, axial_position: x0 + 1e-3 * k as f64, axial_sensitivity: sens, compliance };
            let cmd = ctrl.command(&t, &r, dt).unwrap();
            prop_assert!(cmd.bending >= limits.min_bending && cmd.bending <= limits.max_bending, "{cmd:?}");
            prop_assert!(cmd.speed.abs() <= limits.max_speed + 1e-12, "{cmd:?}");
            prop_assert!(cmd.bending.is_finite() && cmd.speed.is_finite());
            b = cmd.bending;
        }
    }
}
