//! Tactile perception, controllers, scan loop, regression and simulator.

use oct_control::controller::{
    AdaptiveContact, AdaptiveParams, ContactController, ControlMode, FixedBending, OutOfView, RobotState, SafetyLimits,
};
use oct_control::regression::{ForceModel, regress};
use oct_control::scan::{ScanLoop, ScanParams, ScanPhase};
use oct_control::sim::{Motion, PhantomParams, SimParams, Simulator};
use oct_control::tactile::{TactileEstimate, TactileFilter, TactileParams, TactileState};
use oct_control::{Error, ErrorForm};
use oct_core::{Surface, SurfaceSet};
use oct_robot_kinematics::contact::{ContactParams, SOFT_PHANTOM_MODULUS, STIFF_PHANTOM_MODULUS};
use proptest::prelude::*;

fn set(tissue: Vec<f32>, presence: Vec<f32>) -> SurfaceSet {
    let n = tissue.len();
    SurfaceSet::new(vec![
        Surface::new("sheath", vec![70.0; n], vec![78.0; n], vec![1.0; n]).unwrap(),
        Surface::new("tissue", tissue.clone(), tissue, presence).unwrap(),
    ])
    .unwrap()
}

fn params() -> TactileParams {
    TactileParams::stras(22.5e-6)
}

#[test]
fn tactile_state_measures_distance_contact_and_quality() {
    let n = 200;
    // 20 A-lines on the sheath, the rest 10 px away, and a 1-A-line speck of false contact.
    let t: Vec<f32> = (0..n).map(|i| if (50..70).contains(&i) || i == 150 { 78.0 } else { 88.0 }).collect();
    let s = TactileState::from_surfaces(&set(t, vec![1.0; n]), &params()).unwrap();
    assert_eq!(s.contact_alines, 20, "the 1-A-line speck is dropped");
    assert!((s.contact_ratio - 0.1).abs() < 1e-12);
    assert!((s.contact_arc - 0.1 * std::f64::consts::PI * 3.5e-3).abs() < 1e-12, "c = delta d pi");
    assert_eq!(s.min_distance, 0.0);
    assert!(s.quality && s.visible);
    assert!((s.distance[0] as f64 - 10.0 * 22.5e-6).abs() < 1e-9);

    // No contact: d_m is the smallest gap; eq. 4.5 holds.
    let t: Vec<f32> = (0..n).map(|i| 90.0 + (i as f32 - 100.0).abs() * 0.1).collect();
    let s = TactileState::from_surfaces(&set(t, vec![1.0; n]), &params()).unwrap();
    assert_eq!(s.contact_alines, 0);
    assert!((s.min_distance - 12.0 * 22.5e-6).abs() < 1e-9 && s.min_distance > 0.0);
    assert!(!s.quality && s.visible, "0.27 mm < 0.1 H = 0.4 mm");
    // Far away: not visible. Absent: infinite distance, tissue not found.
    let s = TactileState::from_surfaces(&set(vec![120.0; n], vec![1.0; n]), &params()).unwrap();
    assert!(!s.visible);
    let s = TactileState::from_surfaces(&set(vec![255.0; n], vec![0.0; n]), &params()).unwrap();
    assert!(s.min_distance.is_infinite() && !s.tissue_found());
    // Missing objects and bad parameters are typed errors.
    let only_sheath =
        SurfaceSet::new(vec![Surface::new("sheath", vec![1.0; 8], vec![2.0; 8], vec![1.0; 8]).unwrap()]).unwrap();
    assert!(matches!(TactileState::from_surfaces(&only_sheath, &params()), Err(Error::MissingObject(_))));
    let bad = TactileParams { pixel_size: -1.0, ..params() };
    assert!(matches!(
        TactileState::from_surfaces(&set(vec![90.0; 8], vec![1.0; 8]), &bad),
        Err(Error::InvalidParameter { .. })
    ));
}

#[test]
fn filter_rejects_single_frame_outliers_and_keeps_eq_4_5() {
    let p = params();
    let mut f = TactileFilter::new(0.3, 0.15, &p).unwrap();
    let state = |gap_px: f32, contact: usize| {
        let n = 100;
        let t: Vec<f32> = (0..n).map(|i| if i < contact { 78.0 } else { 78.0 + gap_px }).collect();
        TactileState::from_surfaces(&set(t, vec![1.0; n]), &p).unwrap()
    };
    let steady = state(10.0, 10);
    for _ in 0..3 {
        let e = f.update(&steady);
        assert!((e.contact_ratio - 0.1).abs() < 1e-12 && e.distance_ratio == 0.0);
    }
    // One frame of segmentation noise claiming 40 % contact: rejected.
    let e = f.update(&state(10.0, 40));
    assert!((e.contact_ratio - 0.1).abs() < 1e-9, "outlier passed: {}", e.contact_ratio);
    // A real change persists: accepted on its second frame.
    f.update(&state(10.0, 40));
    let e = f.update(&state(10.0, 40));
    assert!((e.contact_ratio - 0.4).abs() < 1e-9);
    // Contact lost: the distance becomes positive again (eq. 4.5), never exactly zero.
    let mut g = TactileFilter::new(0.3, 0.15, &p).unwrap();
    let e = g.update(&state(5.0, 0));
    assert!(e.contact_ratio == 0.0 && e.distance_ratio > 0.0);
    assert!(TactileFilter::new(0.0, 0.1, &p).is_err());
}

fn robot(bending: f64) -> RobotState {
    RobotState { bending, axial_position: 0.011, axial_sensitivity: 0.0143, compliance: 1.0 / 60.0 }
}

fn estimate(distance_ratio: f64, contact_ratio: f64) -> TactileEstimate {
    TactileEstimate {
        distance_ratio,
        contact_ratio,
        quality: contact_ratio >= 0.05,
        tissue_found: true,
        perception_ok: true,
        confidence: 1.0,
    }
}

#[test]
fn reference_adaptation_raises_the_target_when_quality_is_poor_and_leaks_it_when_good() {
    let mut c = AdaptiveContact::new(AdaptiveParams::arm(), SafetyLimits::arm()).unwrap();
    let start = c.target_contact().unwrap();
    for _ in 0..10 {
        c.command(&estimate(0.05, 0.0), &robot(0.6), 0.125).unwrap();
    }
    let raised = c.target_contact().unwrap();
    // c_t,k = alpha c_t,k-1 + (1 - alpha)(1 - S) with S = 0: 1 - (1 - c_0) alpha^10.
    let alpha: f64 = AdaptiveParams::arm().leak;
    assert!((raised - (1.0 - (1.0 - start) * alpha.powi(10))).abs() < 1e-12);
    assert!(raised > start);
    for _ in 0..10 {
        c.command(&estimate(0.0, 0.12), &robot(0.6), 0.125).unwrap();
    }
    assert!((c.target_contact().unwrap() - raised * alpha.powi(10)).abs() < 1e-12, "good quality leaks the target");
}

#[test]
fn the_pd_pushes_towards_the_tissue_when_apart_and_away_when_pressing() {
    for params in [AdaptiveParams::arm(), AdaptiveParams::distance_feedforward()] {
        let mut c = AdaptiveContact::new(AdaptiveParams { feedforward: false, ..params }, SafetyLimits::arm()).unwrap();
        let apart = c.command(&estimate(0.5, 0.0), &robot(0.6), 0.125).unwrap();
        assert!(
            apart.speed > 0.0 && apart.bending > 0.6 && apart.mode == ControlMode::Track,
            "{:?}: {apart:?}",
            params.error
        );
        c.reset();
        let pressing = c.command(&estimate(0.0, 0.3), &robot(0.6), 0.125).unwrap();
        assert!(pressing.speed < 0.0, "{:?}: {pressing:?}", params.error);
    }
}

#[test]
fn force_proxy_lost_tissue_and_failed_perception() {
    let limits = SafetyLimits::arm();
    let mut c = AdaptiveContact::new(AdaptiveParams::arm(), limits).unwrap();
    let f = c.command(&estimate(0.0, 0.45), &robot(0.8), 0.125).unwrap();
    assert_eq!(f.mode, ControlMode::ForceLimit);
    assert!(f.speed <= -limits.force_limit_speed + 1e-12);
    // Perception fails: hold for hold_frames, then back off.
    c.reset();
    for k in 0..limits.hold_frames + 3 {
        let cmd = c.command(&TactileEstimate::failed(), &robot(0.8), 0.125).unwrap();
        if k < limits.hold_frames {
            assert_eq!(cmd.mode, ControlMode::Hold);
            assert_eq!(cmd.bending, 0.8);
        } else {
            assert_eq!(cmd.mode, ControlMode::BackOff);
            assert!((cmd.speed + limits.backoff_speed).abs() < 1e-12);
        }
    }
    // Tissue out of view in good images: hold, then seek (default) or back off.
    let gone = TactileEstimate {
        distance_ratio: 1.0,
        contact_ratio: 0.0,
        quality: false,
        tissue_found: false,
        perception_ok: true,
        confidence: 1.0,
    };
    let mut seek = AdaptiveContact::new(AdaptiveParams::arm(), limits).unwrap();
    let mut back =
        AdaptiveContact::new(AdaptiveParams::arm(), SafetyLimits { out_of_view: OutOfView::BackOff, ..limits })
            .unwrap();
    for _ in 0..=limits.hold_frames {
        seek.command(&gone, &robot(0.5), 0.125).unwrap();
        back.command(&gone, &robot(0.5), 0.125).unwrap();
    }
    let s = seek.command(&gone, &robot(0.5), 0.125).unwrap();
    let b = back.command(&gone, &robot(0.5), 0.125).unwrap();
    let OutOfView::Seek(cap) = limits.out_of_view else { panic!() };
    assert!(s.speed > 0.0 && s.speed <= cap + 1e-12, "{s:?}");
    assert_eq!(b.mode, ControlMode::BackOff);
    // Tissue back in view: tracking resumes.
    assert_eq!(seek.command(&estimate(0.1, 0.0), &robot(0.5), 0.125).unwrap().mode, ControlMode::Track);
    // Non-finite input is refused.
    assert!(matches!(c.command(&estimate(f64::NAN, 0.0), &robot(0.5), 0.125), Err(Error::NonFinite { .. })));
    assert!(matches!(c.command(&estimate(0.1, 0.0), &robot(f64::INFINITY), 0.125), Err(Error::NonFinite { .. })));
    assert!(matches!(c.command(&estimate(0.1, 0.0), &robot(0.5), 0.0), Err(Error::InvalidParameter { .. })));
    assert!(AdaptiveContact::new(AdaptiveParams { leak: 1.0, ..AdaptiveParams::arm() }, limits).is_err());
    assert!(FixedBending::new(2.0, limits).is_err(), "a fixed bending outside the limits is refused");
}

proptest! {
    #[test]
    fn no_command_ever_leaves_the_limits(
        d in 0.0f64..1.0, c in 0.0f64..0.5, bend in -1.0f64..2.5, found in any::<bool>(), ok in any::<bool>(),
        kp in 0.0f64..50.0, kd in 0.0f64..50.0, steps in 1usize..12, ff in any::<bool>(), distance in any::<bool>(),
        pressing in 0.1f64..20.0, margin in 0.0f64..0.3,
    ) {
        let limits = SafetyLimits::arm();
        let params = AdaptiveParams {
            kp,
            kd,
            feedforward: ff,
            pressing_gain: pressing,
            pressing_margin: margin,
            error: if distance { ErrorForm::Distance } else { ErrorForm::Thesis },
            ..AdaptiveParams::arm()
        };
        let mut ctrl = AdaptiveContact::new(params, limits).unwrap();
        let mut fixed = FixedBending::new(0.6, limits).unwrap();
        let mut b = bend;
        for k in 0..steps {
            let t = TactileEstimate { distance_ratio: (d + 0.1 * k as f64) % 1.0, contact_ratio: c, quality: c >= 0.05, tissue_found: found, perception_ok: ok, confidence: 1.0 };
            let r = RobotState { bending: b, axial_position: 0.01 + 1e-3 * k as f64, axial_sensitivity: 0.0143, compliance: 1.0 / 60.0 };
            for cmd in [ctrl.command(&t, &r, 0.125).unwrap(), fixed.command(&t, &r, 0.125).unwrap()] {
                prop_assert!(cmd.bending >= limits.min_bending && cmd.bending <= limits.max_bending);
                prop_assert!(cmd.speed.abs() <= limits.max_speed + 1e-12);
                prop_assert!(cmd.bending.is_finite() && cmd.speed.is_finite());
            }
            b = ctrl.command(&t, &r, 0.125).unwrap().bending;
        }
    }
}

#[test]
fn scan_loop_turns_at_both_limits() {
    let ctrl = FixedBending::new(0.5, SafetyLimits::arm()).unwrap();
    let p = ScanParams::thesis(0.002);
    let mut scan = ScanLoop::new(p, ctrl).unwrap();
    let t = estimate(0.0, 0.1);
    let mut pos = p.proximal;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut last_passes = 0;
    for _ in 0..(8.0 * 60.0) as usize {
        let cmd = scan.step(pos, &t, &robot(0.5), 0.125).unwrap();
        pos = cmd.translation;
        lo = lo.min(pos);
        hi = hi.max(pos);
        last_passes = cmd.passes;
    }
    assert!((hi - p.distal).abs() < 1e-12 && (lo - p.proximal).abs() < 1e-12);
    // 60 s at 1.13 mm/s over 13 mm: 67.8 mm of travel, 5 one-way passes completed.
    assert_eq!(last_passes, 5);
    assert!(scan.phase() == ScanPhase::ToDistal || scan.phase() == ScanPhase::ToProximal);
    assert!(ScanParams { proximal: 0.01, distal: 0.0, speed: 1e-3 }.check().is_err());
    let mut t = oct_control::scan::ScanTranslation::new(p).unwrap();
    assert!(t.step(f64::NAN, 0.125).is_err() && t.step(0.0, 0.0).is_err());
}

#[test]
fn regression_recovers_a_known_relation_and_refuses_bad_data() {
    // delta = 0.02 + 0.05 ln(1 + F / 1 mN), with deterministic noise.
    let forces: Vec<f64> = (0..400).map(|i| 0.2 * ((i * 37 % 400) as f64 / 400.0)).collect();
    let truth = |f: f64| 0.02 + 0.05 * (1.0 + f / 1e-3).ln();
    let ratios: Vec<f64> =
        forces.iter().enumerate().map(|(i, &f)| truth(f) + 0.004 * ((i as f64 * 1.7).sin())).collect();
    let r = regress(&forces, &ratios, 3).unwrap();
    assert_eq!(r.split, (280, 60, 60));
    assert!((r.log.0.a - 0.02).abs() < 2e-3 && (r.log.0.b - 0.05).abs() < 1e-3, "{:?}", r.log.0);
    for (name, s) in [("log", r.log.1), ("poly", r.polynomial.1), ("nn", r.network.1)] {
        assert!(s.rmse_test < 0.02, "{name}: {s:?}");
    }
    assert!(r.log.1.rmse_test < 0.0035, "the true model fits to the noise level");
    assert!((r.network.0.predict(0.1) - truth(0.1)).abs() < 0.01);
    assert!(regress(&forces[..10], &ratios[..10], 1).is_err());
    assert!(regress(&forces, &ratios[..399], 1).is_err());
    let mut bad = ratios.clone();
    bad[5] = f64::NAN;
    assert!(regress(&forces, &bad, 1).is_err());
}

fn static_config(modulus: f64, frames: usize) -> SimParams {
    SimParams::thesis(PhantomParams::with_modulus(modulus, Motion::Static), frames, 5)
}

#[test]
fn the_controller_converges_on_a_static_surface() {
    for modulus in [SOFT_PHANTOM_MODULUS, STIFF_PHANTOM_MODULUS] {
        let mut cfg = static_config(modulus, 160);
        cfg.initial_arm_bending = 20f64.to_radians(); // start 6 mm away
        let mut ctrl = AdaptiveContact::new(AdaptiveParams::arm(), SafetyLimits::arm()).unwrap();
        let r = Simulator::new(cfg).unwrap().run(&mut ctrl, None).unwrap();
        let tail = &r.frames[100..];
        let visible = tail.iter().filter(|f| f.true_gap < 0.4e-3).count();
        assert_eq!(visible, tail.len(), "E = {modulus}: lost the static tissue");
        let mean_ratio = tail.iter().map(|f| f.true_ratio).sum::<f64>() / tail.len() as f64;
        assert!(mean_ratio > 0.02 && mean_ratio < 0.2, "E = {modulus}: contact ratio {mean_ratio}");
        let fmax = tail.iter().map(|f| f.force).fold(0.0, f64::max);
        assert!(fmax < 0.15, "E = {modulus}: force {fmax} N");
    }
}

#[test]
fn simulated_force_and_contact_agree_with_the_contact_model() {
    let mut cfg = static_config(STIFF_PHANTOM_MODULUS, 40);
    cfg.initial_arm_bending = 50f64.to_radians();
    let mut fixed = FixedBending::new(50f64.to_radians(), SafetyLimits::arm()).unwrap();
    let r = Simulator::new(cfg.clone()).unwrap().run(&mut fixed, None).unwrap();
    let model = ContactParams {
        tissue_modulus: STIFF_PHANTOM_MODULUS,
        tissue_thickness: cfg.tissue.thickness,
        contact_length: cfg.tissue.contact_length,
        ..ContactParams::stras(STIFF_PHANTOM_MODULUS)
    }
    .build()
    .unwrap();
    let last = r.frames.last().unwrap();
    assert!(last.force > 0.05, "pressed 11 degrees past touching: {} N", last.force);
    // The contact ratio and the force are one point of the contact model.
    let arc = last.true_ratio * model.circumference();
    assert!((model.force(arc).unwrap() - last.force).abs() < 1e-6 * last.force.max(1e-3));
    // And the probe deflection F / k_a is what makes up the rest of the overtravel:
    // a stiffer probe would press harder at the same bending.
    assert!(last.true_gap == 0.0);
    let mut fixed2 = FixedBending::new(40f64.to_radians(), SafetyLimits::arm()).unwrap();
    let mut cfg2 = cfg;
    cfg2.initial_arm_bending = 40f64.to_radians();
    let r2 = Simulator::new(cfg2).unwrap().run(&mut fixed2, None).unwrap();
    assert!(r2.frames.last().unwrap().force < last.force, "less bending, less force");
}

#[test]
fn fixed_bending_shows_the_trade_off_on_moving_tissue() {
    let motion = Motion::Trapezoid { range: 0.012, speed: 0.0036, dwell: 0.0 };
    let mut out = Vec::new();
    for deg in [13.0f64, 39.0, 65.0] {
        let mut cfg = SimParams::thesis(PhantomParams::with_modulus(SOFT_PHANTOM_MODULUS, motion), 200, 2);
        cfg.initial_arm_bending = deg.to_radians();
        let mut f = FixedBending::new(deg.to_radians(), SafetyLimits::arm()).unwrap();
        out.push(Simulator::new(cfg).unwrap().run(&mut f, None).unwrap().metrics);
    }
    // Low angles lose the tissue, high angles press hard.
    assert!(out[0].visible_rate < out[1].visible_rate && out[1].visible_rate < out[2].visible_rate);
    assert!(out[0].force_mean_mn < out[1].force_mean_mn && out[1].force_mean_mn < out[2].force_mean_mn);
    assert!(out[2].visible_rate > 0.95 && out[2].force_mean_mn > 100.0);
}

#[test]
fn simulator_refuses_absurd_settings() {
    let ok = static_config(SOFT_PHANTOM_MODULUS, 10);
    assert!(Simulator::new(SimParams { frames: 0, ..ok.clone() }).is_err());
    assert!(Simulator::new(SimParams { frame_rate: -8.0, ..ok.clone() }).is_err());
    assert!(Simulator::new(SimParams { latency: f64::NAN, ..ok.clone() }).is_err());
    let bad_motion = PhantomParams { motion: Motion::Trapezoid { range: -1.0, speed: 0.01, dwell: 0.0 }, ..ok.tissue };
    assert!(Simulator::new(SimParams { tissue: bad_motion, ..ok.clone() }).is_err());
    assert!(Simulator::new(SimParams { image: (4, 4), ..ok }).is_err());
}

#[test]
fn pressing_gain_only_scales_the_contact_side() {
    let base = AdaptiveParams { kd: 0.0, ..AdaptiveParams::arm() };
    let boosted = AdaptiveParams { pressing_gain: 3.0, ..base };
    let mut a = AdaptiveContact::new(base, SafetyLimits::arm()).unwrap();
    let mut b = AdaptiveContact::new(boosted, SafetyLimits::arm()).unwrap();
    // Apart: positive error, same command.
    let ca = a.command(&estimate(0.3, 0.0), &robot(0.6), 0.125).unwrap();
    let cb = b.command(&estimate(0.3, 0.0), &robot(0.6), 0.125).unwrap();
    assert!((ca.speed - cb.speed).abs() < 1e-12);
    // Pressing: negative error, three times the speed away.
    a.reset();
    b.reset();
    let ca = a.command(&estimate(0.0, 0.3), &robot(0.6), 0.125).unwrap();
    let cb = b.command(&estimate(0.0, 0.3), &robot(0.6), 0.125).unwrap();
    assert!(ca.speed < 0.0 && (cb.speed - 3.0 * ca.speed).abs() < 1e-9, "{} vs {}", ca.speed, cb.speed);
    assert!(AdaptiveContact::new(AdaptiveParams { pressing_gain: 0.0, ..base }, SafetyLimits::arm()).is_err());
    assert!(AdaptiveContact::new(AdaptiveParams::endoscope_32hz(), SafetyLimits::endoscope()).is_ok());
}

#[test]
fn contact_edges_are_refined_past_the_resolution_limit() {
    // A flat surface pressed 20 um into the 1.75 mm sheath, seen on 256 A-lines at 22.5 um/px;
    // gaps under 4 px are invisible (they merge with the sheath reflection) and read as contact.
    let (n, px, r, h) = (256usize, 22.5e-6f64, 1.75e-3f64, 1.73e-3f64);
    let true_ratio = (h / r).acos() / std::f64::consts::PI;
    let sheath_px = (r / px) as f32;
    let tissue: Vec<f32> = (0..n)
        .map(|i| {
            let c = (std::f64::consts::TAU * (i as f64 - 64.0) / n as f64).cos();
            if c <= 0.05 {
                return 255.0;
            }
            let gap_px = ((h / c - r).max(0.0) / px) as f32;
            if gap_px < 4.0 { sheath_px } else { sheath_px + gap_px }
        })
        .map(|t: f32| t.min(255.0))
        .collect();
    let presence: Vec<f32> = tissue.iter().map(|&t| if t < 255.0 { 1.0 } else { 0.0 }).collect();
    let set = SurfaceSet::new(vec![
        Surface::new("sheath", vec![sheath_px - 8.0; n], vec![sheath_px; n], vec![1.0; n]).unwrap(),
        Surface::new("tissue", tissue.clone(), tissue, presence).unwrap(),
    ])
    .unwrap();
    let raw = TactileState::from_surfaces(&set, &TactileParams { refine_edges: 0, ..params() }).unwrap();
    let refined = TactileState::from_surfaces(&set, &params()).unwrap();
    let (e_raw, e_ref) = ((raw.contact_ratio - true_ratio).abs(), (refined.contact_ratio - true_ratio).abs());
    assert!(raw.contact_ratio > true_ratio + 0.02, "raw {} vs true {true_ratio}", raw.contact_ratio);
    assert!(
        e_ref < 0.5 * e_raw && e_ref < 0.012,
        "refined {} vs true {true_ratio} (raw {})",
        refined.contact_ratio,
        raw.contact_ratio
    );
}

/// An encoder that reports the tissue touching the sheath all round, whatever the image.
/// A made-up contact on every A-line, with the tissue layer named `tissue` (or, as the
/// shipped OCT ACE-Net names it, `mucosa`).
struct ContactEverywhere {
    tissue: &'static str,
}

impl oct_acenet::SurfaceEncoder for ContactEverywhere {
    fn objects(&self) -> Vec<String> {
        vec!["sheath".into(), self.tissue.into()]
    }
    fn encode(&mut self, frame: oct_core::FrameView<'_>) -> oct_acenet::Result<SurfaceSet> {
        let n = frame.n_alines();
        Ok(SurfaceSet::new(vec![
            Surface::new("sheath", vec![20.0; n], vec![30.0; n], vec![1.0; n])?,
            Surface::new(self.tissue, vec![30.0; n], vec![30.0; n], vec![1.0; n])?,
        ])?)
    }
}

#[test]
fn the_simulator_does_not_act_on_segmentations_the_image_does_not_support() {
    let cfg = static_config(SOFT_PHANTOM_MODULUS, 6);
    let mut ctrl = AdaptiveContact::new(AdaptiveParams::arm(), SafetyLimits::arm()).unwrap();
    let r =
        Simulator::new(cfg.clone()).unwrap().run(&mut ctrl, Some(&mut ContactEverywhere { tissue: "tissue" })).unwrap();
    for f in &r.frames {
        let q = f.quality.expect("a sheath + tissue result is scored");
        assert!(q < cfg.min_quality, "a made-up contact scored {q}");
        assert!(f.measured_distance.is_infinite() && f.measured_ratio == 0.0, "acted on a rejected frame");
    }
    // With the floor off, the same frames are acted on.
    let cfg = SimParams { min_quality: 0.0, ..cfg };
    let mut ctrl = AdaptiveContact::new(AdaptiveParams::arm(), SafetyLimits::arm()).unwrap();
    let r = Simulator::new(cfg).unwrap().run(&mut ctrl, Some(&mut ContactEverywhere { tissue: "tissue" })).unwrap();
    assert!(r.frames.iter().all(|f| f.measured_ratio > 0.5));
    assert!(Simulator::new(SimParams { min_quality: 1.5, ..static_config(SOFT_PHANTOM_MODULUS, 2) }).is_err());
}

#[test]
fn the_simulator_reads_the_tactile_objects_its_config_names() {
    let cfg = SimParams { min_quality: 0.0, ..static_config(SOFT_PHANTOM_MODULUS, 4) };
    let ctrl = || AdaptiveContact::new(AdaptiveParams::arm(), SafetyLimits::arm()).unwrap();
    // The default reading wants `tissue`: an encoder without it is refused, by name.
    let err = Simulator::new(cfg.clone())
        .unwrap()
        .run(&mut ctrl(), Some(&mut ContactEverywhere { tissue: "mucosa" }))
        .unwrap_err();
    match &err {
        Error::EncoderObjects { missing, objects } => {
            assert_eq!(missing, "tissue");
            assert!(objects.contains(&"mucosa".to_string()));
        }
        e => panic!("wrong error: {e}"),
    }
    // Reading `mucosa` as the tissue, the same frames are acted on.
    let tactile = TactileParams { tissue_object: "mucosa".into(), ..cfg.default_tactile() };
    let named = SimParams { tactile: Some(tactile.clone()), ..cfg.clone() };
    let r = Simulator::new(named.clone())
        .unwrap()
        .run(&mut ctrl(), Some(&mut ContactEverywhere { tissue: "mucosa" }))
        .unwrap();
    assert!(r.frames.iter().all(|f| f.measured_ratio > 0.5));
    // The truth path names its surfaces as the reading does, so it still perceives.
    let r = Simulator::new(named).unwrap().run(&mut ctrl(), None).unwrap();
    assert!(r.frames.iter().all(|f| f.measured_distance.is_finite()));
    // A reading with another catheter's geometry is refused, naming the field.
    let wrong = TactileParams { pixel_size: tactile.pixel_size * 2.0, ..tactile };
    let err = Simulator::new(SimParams { tactile: Some(wrong), ..cfg.clone() }).err().expect("refused");
    assert!(err.to_string().contains("tactile.pixel_size"), "{err}");
    assert_eq!(cfg.tactile_params(), cfg.default_tactile());
}

#[test]
fn the_simulators_classical_encoder_and_drive_presets_fit_the_simulated_catheter() {
    use oct_control::sim::Drive;
    assert_eq!(SafetyLimits::for_drive(Drive::Endoscope), SafetyLimits::endoscope());
    assert_eq!(AdaptiveParams::for_drive(Drive::Endoscope), AdaptiveParams::endoscope());
    assert_eq!(AdaptiveParams::for_drive_32hz(Drive::Arm), AdaptiveParams::arm_32hz());
    // The path search set to the simulator's sheath band sees what the truth sees.
    let cfg = static_config(SOFT_PHANTOM_MODULUS, 24);
    let sim = Simulator::new(cfg.clone()).unwrap();
    let mut enc = sim.classical_encoder().unwrap();
    let (lo, hi) = sim.sheath_band();
    let mut ctrl = AdaptiveContact::new(AdaptiveParams::arm(), SafetyLimits::arm()).unwrap();
    let good = sim.run(&mut ctrl, Some(&mut enc)).unwrap();
    // The contact ratio read from its segmentation follows the true one.
    let errs: Vec<f64> = good.frames.iter().map(|f| (f.measured_ratio - f.true_ratio).abs()).collect();
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    assert!(mean < 0.05, "mean contact-ratio error {mean:.3}");
    // And a wrong band (a third of the true radius) does not.
    let wrong =
        oct_acenet::PathSearchParams { sheath_band: Some((lo / 3, hi / 3)), tissue_step: 16, ..Default::default() };
    let mut bad = oct_acenet::PathSearchEncoder::new(wrong).unwrap();
    let mut ctrl = AdaptiveContact::new(AdaptiveParams::arm(), SafetyLimits::arm()).unwrap();
    let r = Simulator::new(cfg.clone()).unwrap().run(&mut ctrl, Some(&mut bad)).unwrap();
    // Its quality says so: every frame falls below the simulator's floor, so none is read
    // (the right band's frames all pass it).
    let trusted = |r: &oct_control::sim::SimResult| {
        r.frames.iter().filter(|f| f.quality.is_some_and(|q| q >= cfg.min_quality)).count()
    };
    assert_eq!(trusted(&good), good.frames.len());
    assert_eq!(trusted(&r), 0, "a wrong sheath band must not pass the quality floor");
    // Read anyway (no quality floor), it reads worse.
    let no_floor = SimParams { min_quality: 0.0, ..cfg };
    let mut ctrl = AdaptiveContact::new(AdaptiveParams::arm(), SafetyLimits::arm()).unwrap();
    let r = Simulator::new(no_floor).unwrap().run(&mut ctrl, Some(&mut bad)).unwrap();
    let bad_mean =
        r.frames.iter().map(|f| (f.measured_ratio - f.true_ratio).abs()).sum::<f64>() / r.frames.len() as f64;
    assert!(bad_mean > 2.0 * mean, "a wrong sheath band reads as well ({bad_mean:.3} vs {mean:.3})");
}

#[test]
fn a_run_writes_its_log_as_csv_and_draws_its_kept_frames() {
    let mut cfg = static_config(SOFT_PHANTOM_MODULUS, 6);
    cfg.keep_frames = vec![2];
    let sim = Simulator::new(cfg.clone()).unwrap();
    let mut enc = sim.classical_encoder().unwrap();
    let mut ctrl = AdaptiveContact::new(AdaptiveParams::arm(), SafetyLimits::arm()).unwrap();
    let r = sim.run(&mut ctrl, Some(&mut enc)).unwrap();
    let csv = r.frames_csv();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 7);
    assert!(lines[0].starts_with("time_s,tissue_mm,force_mN"));
    let force: f64 = lines[3].split(',').nth(2).unwrap().parse().unwrap();
    assert!((force - r.frames[2].force * 1e3).abs() < 1e-3);
    let kept = &r.kept[0];
    let pic = kept.picture(&cfg.tactile_params()).unwrap();
    let (n, d) = kept.image.dim();
    assert_eq!(pic.dim(), (d, n, 3));
    // The sheath line is drawn in red on every A-line.
    let i = n / 2;
    let s = kept.surfaces.get("sheath").unwrap().lower()[i].round() as usize;
    assert_eq!([pic[[s, i, 0]], pic[[s, i, 1]], pic[[s, i, 2]]], [230, 40, 40]);
    let other = TactileParams { tissue_object: "mucosa".into(), ..cfg.default_tactile() };
    assert!(matches!(kept.picture(&other), Err(Error::EncoderObjects { ref missing, .. }) if missing == "mucosa"));
}
