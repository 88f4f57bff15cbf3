//! The thesis' scanning experiments in simulation (sec. 4.6): Table 4.2 (moving phantom,
//! arm translation, both; two stiffness levels; fixed 13 / 39 / 65 degrees against the
//! adaptive laws), Table 4.3 (force -> contact-ratio regression on those runs) and the
//! speed sweep of fig. 4.15 (endoscope bending over 30 mm). The runs go in parallel on
//! the rayon pool and come back in a fixed order, so the tables are deterministic for a
//! seed. The `scan-experiments` example prints them and plots the sweep.

use std::fmt::Write as _;

use oct_robot_kinematics::contact::{SOFT_PHANTOM_MODULUS, STIFF_PHANTOM_MODULUS};
use rayon::prelude::*;

use crate::Result;
use crate::regression::regress;
use crate::scan::ScanParams;
use crate::sim::{Drive, Motion, PhantomParams, SimParams, SimResult, Simulator};
use crate::spec::ControllerSpec;

/// The two phantoms: name and Young's modulus (Pa).
pub const STIFFNESS: [(&str, f64); 2] = [("softer", SOFT_PHANTOM_MODULUS), ("stiffer", STIFF_PHANTOM_MODULUS)];

/// The three conditions of Table 4.2.
pub const CONDITIONS: [&str; 3] = ["Moving phantom only", "Arm translation only", "Moving phantom + arm translation"];

/// The controllers of Table 4.2, in its row order.
pub const TABLE_CONTROLLERS: [ControllerSpec; 6] = [
    ControllerSpec::Fixed(13.0),
    ControllerSpec::Fixed(39.0),
    ControllerSpec::Fixed(65.0),
    ControllerSpec::Thesis,
    ControllerSpec::DistanceFf,
    ControllerSpec::Fast32,
];

/// The controllers of the speed sweep.
pub const SWEEP_CONTROLLERS: [ControllerSpec; 3] =
    [ControllerSpec::Thesis, ControllerSpec::DistanceFf, ControllerSpec::Fast32];

/// The speeds of the sweep (mm/s).
pub const SWEEP_SPEEDS_MM_S: [f64; 5] = [3.6, 7.2, 10.8, 14.4, 18.0];

/// One run of an experiment.
#[derive(Debug, Clone)]
pub struct Run {
    /// Index into [`STIFFNESS`].
    pub stiffness: usize,
    /// Table 4.2: index into [`CONDITIONS`]; the sweep: 1 with the arm translation, else 0.
    pub condition: usize,
    /// Index into [`SWEEP_SPEEDS_MM_S`] (0 in Table 4.2).
    pub speed: usize,
    /// The controller.
    pub controller: ControllerSpec,
    /// What the simulator gave.
    pub result: SimResult,
}

struct Job {
    key: (usize, usize, usize),
    config: SimParams,
    controller: ControllerSpec,
}

/// A 32 Hz law runs 4 times as many frames as an 8 Hz one, for the same duration.
fn at_rate(cfg: &mut SimParams, controller: ControllerSpec) {
    if controller == ControllerSpec::Fast32 {
        cfg.frames *= 4;
        cfg.frame_rate = 32.0;
        cfg.latency = 1.0 / 32.0;
    }
}

fn run_all(jobs: Vec<Job>) -> Result<Vec<Run>> {
    jobs.into_par_iter()
        .map(|job| {
            let sim = Simulator::new(job.config.clone())?;
            let mut enc = sim.classical_encoder()?;
            let mut ctrl = job.controller.build(job.config.drive, job.config.latency, &[])?;
            let result = sim.run(ctrl.as_mut(), Some(&mut enc))?;
            let (stiffness, condition, speed) = job.key;
            Ok(Run { stiffness, condition, speed, controller: job.controller, result })
        })
        .collect()
}

/// Table 4.2: every stiffness x condition x controller, `frames` frames at 8 Hz (4 times as
/// many at 32 Hz), 3.6 mm/s over 12 mm, the arm bending, the classical segmentation in
/// the loop.
pub fn table_4_2(frames: usize, seed: u64) -> Result<Vec<Run>> {
    let moving = Motion::Trapezoid { range: 0.012, speed: 0.0036, dwell: 0.0 };
    let mut jobs = Vec::new();
    for (si, &(_, e)) in STIFFNESS.iter().enumerate() {
        for ci in 0..CONDITIONS.len() {
            for &m in &TABLE_CONTROLLERS {
                let motion = if ci == 1 { Motion::Static } else { moving };
                let mut cfg = SimParams::thesis(PhantomParams::with_modulus(e, motion), frames, seed);
                at_rate(&mut cfg, m);
                if ci > 0 {
                    cfg.scan = Some(ScanParams::thesis(0.0));
                }
                if let Some(bending) = m.initial_arm_bending() {
                    cfg.initial_arm_bending = bending;
                }
                jobs.push(Job { key: (si, ci, 0), config: cfg, controller: m });
            }
        }
    }
    run_all(jobs)
}

/// Table 4.2 as markdown, one table per condition, from [`table_4_2`]'s runs.
pub fn table_4_2_markdown(runs: &[Run], frames: usize) -> String {
    let mut t = format!(
        "## Table 4.2 (simulated): {:.2} s per run ({frames} frames at 8 Hz, 4x as many at 32 Hz), 3.6 mm/s over 12 mm (9 cycles/min), arm translation 13 mm at 1.13 mm/s, arm bending, classical segmentation in the loop\n\n",
        frames as f64 / 8.0
    );
    for (ci, cname) in CONDITIONS.iter().enumerate() {
        let _ = writeln!(t, "### {cname}\n");
        t += "| stiffness | method | F-mean (mN) | F-STD (mN) | visible rate | good quality rate | low force rate |\n";
        t += "|---|---|---|---|---|---|---|\n";
        for (si, (sname, _)) in STIFFNESS.iter().enumerate() {
            for r in runs.iter().filter(|r| r.stiffness == si && r.condition == ci) {
                let x = r.result.metrics;
                let _ = writeln!(
                    t,
                    "| {sname} | {} | {:.1} | {:.1} | {:.3} | {:.3} | {:.3} |",
                    r.controller.label(),
                    x.force_mean_mn,
                    x.force_std_mn,
                    x.visible_rate,
                    x.good_quality_rate,
                    x.low_force_rate
                );
            }
        }
        t.push('\n');
    }
    t
}

/// Table 4.3 as markdown: the force -> measured contact-ratio fits on [`table_4_2`]'s
/// runs (fixed 13 and 39 degrees, the closed loop of the thesis' law, and both), test RMSE
/// on a 70 / 15 / 15 split seeded by `seed`.
pub fn table_4_3_markdown(runs: &[Run], seed: u64) -> String {
    let mut t = String::from(
        "## Table 4.3 (simulated): force -> measured contact ratio, test RMSE on a seeded 70/15/15 split\n\n",
    );
    t += "| data set | stiffness | samples | log | polynomial | NN-8 |\n|---|---|---|---|---|---|\n";
    let low_fixed = |m: ControllerSpec| matches!(m, ControllerSpec::Fixed(d) if d < 50.0);
    let sets: [(&str, &dyn Fn(ControllerSpec) -> bool); 3] = [
        ("fixed bending (13°, 39°)", &low_fixed),
        ("closed loop", &|m| m == ControllerSpec::Thesis),
        ("mixed", &|m| low_fixed(m) || m == ControllerSpec::Thesis),
    ];
    for (set, pick) in sets {
        for (si, (sname, _)) in STIFFNESS.iter().enumerate() {
            let (mut f, mut d) = (Vec::new(), Vec::new());
            for r in runs.iter().filter(|r| r.stiffness == si && pick(r.controller)) {
                for fr in &r.result.frames {
                    f.push(fr.force);
                    d.push(fr.measured_ratio);
                }
            }
            let _ = match regress(&f, &d, seed) {
                Ok(rep) => writeln!(
                    t,
                    "| {set} | {sname} | {} | {:.4} | {:.4} | {:.4} |",
                    f.len(),
                    rep.log.1.rmse_test,
                    rep.polynomial.1.rmse_test,
                    rep.network.1.rmse_test
                ),
                Err(e) => writeln!(t, "| {set} | {sname} | {} | - | - | - ({e}) |", f.len()),
            };
        }
    }
    t.push('\n');
    t
}

/// The speed sweep of fig. 4.15: every stiffness x arm translation (off, on) x speed x
/// sweep controller, over 30 mm with the endoscope bending, `frames` frames at 8 Hz.
pub fn speed_sweep(frames: usize, seed: u64) -> Result<Vec<Run>> {
    let mut jobs = Vec::new();
    for (si, &(_, e)) in STIFFNESS.iter().enumerate() {
        for tr in 0..2 {
            for (vi, &v) in SWEEP_SPEEDS_MM_S.iter().enumerate() {
                for m in SWEEP_CONTROLLERS {
                    let motion = Motion::Trapezoid { range: 0.030, speed: v * 1e-3, dwell: 0.0 };
                    let mut cfg = SimParams::thesis(PhantomParams::with_modulus(e, motion), frames, seed);
                    at_rate(&mut cfg, m);
                    cfg.drive = Drive::Endoscope;
                    if tr == 1 {
                        cfg.scan = Some(ScanParams::thesis(0.0));
                    }
                    jobs.push(Job { key: (si, tr, vi), config: cfg, controller: m });
                }
            }
        }
    }
    run_all(jobs)
}

/// The sweep as curves over [`SWEEP_SPEEDS_MM_S`] (fig. 4.15): per stiffness, without and
/// with the arm translation (`+TA`), and controller, a label and the metrics in speed order.
pub fn sweep_curves(runs: &[Run]) -> Vec<(String, Vec<crate::sim::SimMetrics>)> {
    let mut curves = Vec::new();
    for (si, (sname, _)) in STIFFNESS.iter().enumerate() {
        for tr in 0..2 {
            for (mi, m) in SWEEP_CONTROLLERS.into_iter().enumerate() {
                let mut picked: Vec<&Run> =
                    runs.iter().filter(|r| (r.stiffness, r.condition, r.controller) == (si, tr, m)).collect();
                picked.sort_by_key(|r| r.speed);
                let label = ["8 HZ", "8 HZ DIST+FF", "32 HZ"][mi];
                let ta = if tr == 1 { " +TA" } else { "" };
                curves.push((
                    format!("{} {label}{ta}", sname.to_uppercase()),
                    picked.iter().map(|r| r.result.metrics).collect(),
                ));
            }
        }
    }
    curves
}

/// The sweep as markdown, from [`speed_sweep`]'s runs.
pub fn speed_sweep_markdown(runs: &[Run], frames: usize) -> String {
    let mut t = format!(
        "## Fig. 4.15 (simulated): speed sweep over 30 mm, endoscope bending, 125 s per run ({frames} frames at 8 Hz)\n\n"
    );
    t += "| stiffness | arm translation | method | speed (mm/s) | F-mean (mN) | F-STD (mN) | visible rate | good quality rate |\n";
    t += "|---|---|---|---|---|---|---|---|\n";
    for (si, (sname, _)) in STIFFNESS.iter().enumerate() {
        for tr in 0..2 {
            for m in SWEEP_CONTROLLERS {
                for (vi, v) in SWEEP_SPEEDS_MM_S.iter().enumerate() {
                    let Some(r) =
                        runs.iter().find(|r| (r.stiffness, r.condition, r.speed, r.controller) == (si, tr, vi, m))
                    else {
                        continue;
                    };
                    let x = r.result.metrics;
                    let _ = writeln!(
                        t,
                        "| {sname} | {} | {} | {v:.1} | {:.1} | {:.1} | {:.3} | {:.3} |",
                        if tr == 1 { "on" } else { "off" },
                        m.label(),
                        x.force_mean_mn,
                        x.force_std_mn,
                        x.visible_rate,
                        x.good_quality_rate
                    );
                }
            }
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A few frames of each experiment: every run is there once, in the tables' order, and
    /// the tables have a row per run.
    #[test]
    fn short_experiments_fill_their_tables() {
        let runs = table_4_2(6, 1).unwrap();
        assert_eq!(runs.len(), STIFFNESS.len() * CONDITIONS.len() * TABLE_CONTROLLERS.len());
        assert_eq!(runs[3].controller, ControllerSpec::Thesis);
        assert_eq!(runs[5].result.frames.len(), 24, "the 32 Hz law runs 4x the frames");
        let t = table_4_2_markdown(&runs, 6);
        assert_eq!(t.matches("| softer | Fix-39° |").count(), 3, "{t}");
        let r = table_4_3_markdown(&runs, 1);
        assert_eq!(r.matches("| closed loop |").count(), 2, "{r}");
        let sweep = speed_sweep(4, 1).unwrap();
        assert_eq!(sweep.len(), 2 * 2 * SWEEP_SPEEDS_MM_S.len() * SWEEP_CONTROLLERS.len());
        assert!(
            sweep.iter().all(|r| r.result.frames.len() == if r.controller == ControllerSpec::Fast32 { 16 } else { 4 })
        );
        let s = speed_sweep_markdown(&sweep, 4);
        assert_eq!(s.lines().filter(|l| l.starts_with("| s")).count() - 1, sweep.len(), "{s}");
    }
}
