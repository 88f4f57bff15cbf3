//! A grid of closed-loop conditions for judging a contact controller away from the
//! conditions it was tuned on: tissue speed, motion range, modulus, arm translation, drive
//! and motion shape (`scan-experiments --grid`, docs/control.md).
//!
//! [`Grid::report`] is the grid the documentation reports; [`Grid::tuning`] holds the
//! cells the defaults were tuned on, none of which is a cell of the reported grid, and
//! they are run with another seed.

use crate::controller::{ContactController, SafetyLimits};
use crate::error::{Error, Result};
use crate::scan::ScanParams;
use crate::sim::{Drive, Motion, SimConfig, SimMetrics, Simulator, TissueParams};
use oct_acenet::SurfaceEncoder;

/// Shape of the platform motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MotionShape {
    /// Constant-speed ramps that turn back at once (the programmable stage of sec. 4.5).
    Trapezoid,
    /// A sinusoid of the same peak speed.
    Sinusoid,
}

/// One condition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridCell {
    /// Peak tissue speed (m/s).
    pub speed: f64,
    /// Peak-to-peak motion range (m).
    pub range: f64,
    /// Young's modulus of the phantom (Pa).
    pub modulus: f64,
    /// Arm translation scan (Algorithm 1, 13 mm at 1.13 mm/s) on.
    pub translation: bool,
    /// Which bending the controller drives.
    pub drive: Drive,
    /// Motion shape.
    pub shape: MotionShape,
}

impl GridCell {
    /// The platform motion.
    pub fn motion(&self) -> Motion {
        match self.shape {
            MotionShape::Trapezoid => Motion::Trapezoid { range: self.range, speed: self.speed, dwell: 0.0 },
            MotionShape::Sinusoid => Motion::Sinusoid { range: self.range, speed: self.speed },
        }
    }

    /// Simulated time (s) that covers at least two motion cycles and `min_seconds`.
    pub fn duration(&self, min_seconds: f64) -> f64 {
        let cpm = self.motion().cycles_per_minute();
        min_seconds.max(if cpm > 0.0 { 2.0 * 60.0 / cpm } else { 0.0 })
    }

    /// The simulator's configuration for this cell at `rate` Hz with one frame of latency,
    /// lasting [`GridCell::duration`]`(min_seconds)`.
    pub fn config(&self, rate: f64, min_seconds: f64, seed: u64) -> SimConfig {
        let frames = (self.duration(min_seconds) * rate).ceil() as usize;
        let mut c = SimConfig::thesis(TissueParams::with_modulus(self.modulus, self.motion()), frames, seed);
        c.frame_rate = rate;
        c.latency = 1.0 / rate;
        c.drive = self.drive;
        c.scan = self.translation.then(|| ScanParams::thesis(0.0));
        c
    }

    /// The safety limits of the drive.
    pub fn limits(&self) -> SafetyLimits {
        match self.drive {
            Drive::Arm => SafetyLimits::arm(),
            Drive::Endoscope => SafetyLimits::endoscope(),
        }
    }

    /// Whether the drive can bring the sheath onto the tissue at both ends of its motion
    /// within its bending limits ([`Simulator::reach`]); the arm's bending cannot follow a
    /// long range.
    pub fn reachable(&self) -> Result<bool> {
        let sim = Simulator::new(self.config(32.0, 1.0, 0))?;
        let l = self.limits();
        let (lo, hi) = sim.reach(l.min_bending, l.max_bending)?;
        Ok(lo <= -0.5 * self.range && hi >= 0.5 * self.range)
    }

    /// A short label, e.g. `16mm/s 25mm 120kPa trans arm trap`.
    pub fn label(&self) -> String {
        format!(
            "{:.0}mm/s {:.0}mm {:.0}kPa {} {} {}",
            self.speed * 1e3,
            self.range * 1e3,
            self.modulus * 1e-3,
            if self.translation { "trans" } else { "fixed" },
            match self.drive {
                Drive::Arm => "arm",
                Drive::Endoscope => "endo",
            },
            match self.shape {
                MotionShape::Trapezoid => "trap",
                MotionShape::Sinusoid => "sin",
            }
        )
    }
}

/// The axes of a grid; [`Grid::cells`] is their product.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// Peak tissue speeds (m/s).
    pub speeds: Vec<f64>,
    /// Motion ranges (m).
    pub ranges: Vec<f64>,
    /// Moduli (Pa).
    pub moduli: Vec<f64>,
    /// Arm translation off / on.
    pub translation: Vec<bool>,
    /// Drives.
    pub drives: Vec<Drive>,
    /// Motion shapes.
    pub shapes: Vec<MotionShape>,
}

impl Grid {
    /// The reported grid: 2, 9, 16, 20 mm/s; 10, 20, 30 mm; 20, 120, 600 kPa; translation
    /// off / on; both drives; both shapes (288 cells, 216 up to 16 mm/s).
    pub fn report() -> Self {
        Self {
            speeds: vec![2e-3, 9e-3, 16e-3, 20e-3],
            ranges: vec![10e-3, 20e-3, 30e-3],
            moduli: vec![20e3, 120e3, 600e3],
            translation: vec![false, true],
            drives: vec![Drive::Arm, Drive::Endoscope],
            shapes: vec![MotionShape::Trapezoid, MotionShape::Sinusoid],
        }
    }

    /// The cells the tracking law's defaults were tuned on (with seed 101); none lies on
    /// the reported grid's speed or modulus values.
    pub fn tuning() -> Vec<GridCell> {
        let c = |speed: f64, range: f64, modulus: f64, translation, drive, shape| GridCell {
            speed: speed * 1e-3,
            range: range * 1e-3,
            modulus: modulus * 1e3,
            translation,
            drive,
            shape,
        };
        use Drive::{Arm, Endoscope};
        use MotionShape::{Sinusoid, Trapezoid};
        vec![
            c(3.0, 10.0, 500.0, false, Arm, Trapezoid),
            c(12.0, 20.0, 60.0, true, Arm, Trapezoid),
            c(14.0, 12.0, 25.0, false, Endoscope, Sinusoid),
            c(6.0, 15.0, 300.0, false, Endoscope, Trapezoid),
            c(13.0, 24.0, 250.0, true, Endoscope, Trapezoid),
            c(9.0, 14.0, 35.0, true, Arm, Sinusoid),
        ]
    }

    /// Every combination of the axes.
    pub fn cells(&self) -> Vec<GridCell> {
        let mut out = Vec::new();
        for &shape in &self.shapes {
            for &drive in &self.drives {
                for &translation in &self.translation {
                    for &modulus in &self.moduli {
                        for &range in &self.ranges {
                            for &speed in &self.speeds {
                                out.push(GridCell { speed, range, modulus, translation, drive, shape });
                            }
                        }
                    }
                }
            }
        }
        out
    }
}

/// Runs one cell with `controller` and `encoder` (`None`: the true surfaces).
pub fn run_cell(
    cell: &GridCell,
    rate: f64,
    min_seconds: f64,
    seed: u64,
    controller: &mut dyn ContactController,
    encoder: Option<&mut dyn SurfaceEncoder>,
) -> Result<SimMetrics> {
    if rate.is_nan() || rate <= 0.0 || min_seconds.is_nan() || min_seconds < 0.0 {
        return Err(Error::InvalidParameter {
            name: "rate / min_seconds",
            value: format!("{rate} / {min_seconds}"),
            expected: "the rate must be positive (Hz) and the duration >= 0 (s)".into(),
        });
    }
    let sim = Simulator::new(cell.config(rate, min_seconds, seed))?;
    Ok(sim.run(controller, encoder)?.metrics)
}
