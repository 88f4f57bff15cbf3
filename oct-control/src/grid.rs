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
use crate::sim::{Drive, Motion, PhantomParams, SimMetrics, SimParams, Simulator};
use crate::spec::ControllerSpec;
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

impl MotionShape {
    /// The platform motion of this shape over `range` (m, peak to peak) at peak `speed`
    /// (m/s); [`Motion::Static`] when either is zero.
    pub fn motion(self, range: f64, speed: f64) -> Motion {
        if range == 0.0 || speed == 0.0 {
            return Motion::Static;
        }
        match self {
            MotionShape::Trapezoid => Motion::Trapezoid { range, speed, dwell: 0.0 },
            MotionShape::Sinusoid => Motion::Sinusoid { range, speed },
        }
    }
}

impl std::str::FromStr for MotionShape {
    type Err = Error;

    /// `trapezoid` or `sinusoid`.
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "trapezoid" => Ok(Self::Trapezoid),
            "sinusoid" => Ok(Self::Sinusoid),
            _ => Err(Error::InvalidParameter {
                name: "motion",
                value: s.to_string(),
                expected: "trapezoid or sinusoid".into(),
            }),
        }
    }
}

impl GridCell {
    /// The platform motion.
    pub fn motion(&self) -> Motion {
        self.shape.motion(self.range, self.speed)
    }

    /// Simulated time (s) that covers at least two motion cycles and `min_seconds`.
    pub fn duration(&self, min_seconds: f64) -> f64 {
        let cpm = self.motion().cycles_per_minute();
        min_seconds.max(if cpm > 0.0 { 2.0 * 60.0 / cpm } else { 0.0 })
    }

    /// The simulator's configuration for this cell at `rate` Hz with one frame of latency,
    /// lasting [`GridCell::duration`]`(min_seconds)`.
    pub fn config(&self, rate: f64, min_seconds: f64, seed: u64) -> SimParams {
        let frames = (self.duration(min_seconds) * rate).ceil() as usize;
        let mut c = SimParams::thesis(PhantomParams::with_modulus(self.modulus, self.motion()), frames, seed);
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

/// One panel of the grid's results ([`Grid::panels`]): a drive, a motion shape and the arm
/// translation off or on; rows modulus x range, columns the grid's speeds.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    /// `arm trapezoid +translation` and the like.
    pub title: String,
    /// Per modulus and range: a label (`120kPa 20mm`) and the result of each speed's cell,
    /// `None` where none was run.
    pub rows: Vec<(String, Vec<Option<&'a CellResult>>)>,
}

impl Grid {
    /// The results `runs` of this grid's cells, arranged in panels (drives outermost, then
    /// shapes, then translation off / on) for a table or a heat map.
    pub fn panels<'a>(&self, runs: &'a [CellResult]) -> Vec<Panel<'a>> {
        let mut panels = Vec::new();
        for &drive in &self.drives {
            for &shape in &self.shapes {
                for translation in [false, true] {
                    let title = format!(
                        "{} {} {}",
                        if drive == Drive::Arm { "arm" } else { "endoscope" },
                        if shape == MotionShape::Trapezoid { "trapezoid" } else { "sinusoid" },
                        if translation { "+translation" } else { "" }
                    );
                    let mut rows = Vec::new();
                    for &modulus in &self.moduli {
                        for &range in &self.ranges {
                            let key = |speed| GridCell { speed, range, modulus, translation, drive, shape };
                            let cells = self.speeds.iter().map(|&v| runs.iter().find(|r| r.cell == key(v))).collect();
                            rows.push((format!("{:.0}kPa {:.0}mm", modulus * 1e-3, range * 1e3), cells));
                        }
                    }
                    panels.push(Panel { title, rows });
                }
            }
        }
        panels
    }
}

/// Refuses a non-positive rate or a negative duration.
fn check_run(rate: f64, min_seconds: f64) -> Result<()> {
    if rate.is_nan() || rate <= 0.0 || min_seconds.is_nan() || min_seconds < 0.0 {
        return Err(Error::InvalidParameter {
            name: "rate / min_seconds",
            value: format!("{rate} / {min_seconds}"),
            expected: "the rate must be positive (Hz) and the duration >= 0 (s)".into(),
        });
    }
    Ok(())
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
    check_run(rate, min_seconds)?;
    let sim = Simulator::new(cell.config(rate, min_seconds, seed))?;
    Ok(sim.run(controller, encoder)?.metrics)
}

/// The grid's target visible rate: a controller meets the target in a cell when the tissue
/// is visible at least this often ...
pub const VISIBLE_TARGET: f64 = 0.95;
/// ... at a mean force of at most this (mN).
pub const FORCE_TARGET_MN: f64 = 50.0;

/// Whether `m` meets the grid's target ([`VISIBLE_TARGET`] at [`FORCE_TARGET_MN`]).
pub fn meets_target(m: &SimMetrics) -> bool {
    m.visible_rate >= VISIBLE_TARGET && m.force_mean_mn <= FORCE_TARGET_MN
}

/// One cell judged by [`judge_cell`].
#[derive(Debug, Clone, PartialEq)]
pub struct CellResult {
    /// The cell.
    pub cell: GridCell,
    /// [`GridCell::reachable`].
    pub reachable: bool,
    /// The controller's metrics.
    pub metrics: SimMetrics,
    /// Fixed 13 / 39 / 65 degrees of arm bending in the same cell (arm cells only).
    pub fixed: Vec<(f64, SimMetrics)>,
}

impl CellResult {
    /// Whether the controller presses less than every fixed bending that sees the tissue at
    /// least as often (`None` for endoscope cells, which have no fixed baseline).
    pub fn below_fixed(&self) -> Option<bool> {
        if self.fixed.is_empty() {
            return None;
        }
        Some(
            self.fixed
                .iter()
                .filter(|(_, f)| f.visible_rate >= self.metrics.visible_rate)
                .all(|(_, f)| f.force_mean_mn > self.metrics.force_mean_mn),
        )
    }
}

/// Runs `controller` on `cell` at `rate` Hz with one frame of latency ([`run_cell`]), and on
/// arm cells the fixed bendings of 13, 39 and 65 degrees as the baseline (a fixed bending
/// ignores the images, so it runs on the true surfaces).
pub fn judge_cell(
    cell: &GridCell,
    controller: ControllerSpec,
    rate: f64,
    min_seconds: f64,
    seed: u64,
    encoder: Option<&mut dyn SurfaceEncoder>,
) -> Result<CellResult> {
    judge_cell_with(cell, controller, rate, min_seconds, seed, |config, mut ctrl| {
        Ok(Simulator::new(config)?.run(ctrl.as_mut(), encoder)?.metrics)
    })
}

/// As [`judge_cell`], with the controller's run left to `run` (given the cell's
/// configuration and the controller built for it): the live pipeline runs it through the
/// stabiliser and the encoder (`scan-experiments --grid`). The fixed baselines run here, on
/// the true surfaces.
pub fn judge_cell_with(
    cell: &GridCell,
    controller: ControllerSpec,
    rate: f64,
    min_seconds: f64,
    seed: u64,
    run: impl FnOnce(SimParams, Box<dyn ContactController>) -> Result<SimMetrics>,
) -> Result<CellResult> {
    check_run(rate, min_seconds)?;
    let ctrl = controller.build(cell.drive, 1.0 / rate, &[])?;
    let metrics = run(cell.config(rate, min_seconds, seed), ctrl)?;
    let mut fixed = Vec::new();
    if cell.drive == Drive::Arm {
        for deg in [13.0f64, 39.0, 65.0] {
            let mut cfg = cell.config(rate, min_seconds, seed);
            cfg.initial_arm_bending = deg.to_radians();
            let mut f = ControllerSpec::Fixed(deg).build(Drive::Arm, 1.0 / rate, &[])?;
            fixed.push((deg, Simulator::new(cfg)?.run(f.as_mut(), None)?.metrics));
        }
    }
    Ok(CellResult { cell: *cell, reachable: cell.reachable()?, metrics, fixed })
}

/// One CSV row per judged cell, with a header: the cell, reachability, the controller's
/// metrics, whether it meets the target, each fixed bending's visible rate and force, and
/// [`CellResult::below_fixed`].
pub fn results_csv(runs: &[CellResult]) -> String {
    let mut csv = String::from(
        "speed_mm_s,range_mm,modulus_kpa,translation,drive,motion,reachable,visible,force_mean_mn,force_std_mn,good_quality,ratio_rmse,meets_target,fix13_visible,fix13_force_mn,fix39_visible,fix39_force_mn,fix65_visible,fix65_force_mn,below_fixed\n",
    );
    for r in runs {
        let (m, c) = (r.metrics, r.cell);
        let label = c.label();
        let parts: Vec<&str> = label.split(' ').collect();
        csv.push_str(&format!(
            "{:.1},{:.1},{:.1},{},{},{},{},{:.4},{:.2},{:.2},{:.4},{:.4},{}",
            c.speed * 1e3,
            c.range * 1e3,
            c.modulus * 1e-3,
            c.translation,
            parts[4],
            parts[5],
            r.reachable,
            m.visible_rate,
            m.force_mean_mn,
            m.force_std_mn,
            m.good_quality_rate,
            m.ratio_rmse,
            meets_target(&m)
        ));
        for k in 0..3 {
            match r.fixed.get(k) {
                Some((_, f)) => csv.push_str(&format!(",{:.4},{:.2}", f.visible_rate, f.force_mean_mn)),
                None => csv.push_str(",,"),
            }
        }
        csv.push_str(&format!(",{}\n", r.below_fixed().map_or("".into(), |b| b.to_string())));
    }
    csv
}

/// The grid's summary in words: for cells up to 16 mm/s and for all, over the reachable
/// and over every cell, the mean visible rate and force, how many meet the target, the
/// worst cells and the comparison with the fixed bendings; then the cells up to 16 mm/s
/// that miss the target.
pub fn summary(runs: &[CellResult]) -> String {
    let mut text = String::new();
    for (name, limit) in [("up to 16 mm/s", 16e-3 + 1e-9), ("all speeds", f64::INFINITY)] {
        let sel: Vec<&CellResult> = runs.iter().filter(|r| r.cell.speed <= limit).collect();
        let reach: Vec<&CellResult> = sel.iter().copied().filter(|r| r.reachable).collect();
        for (what, set) in [("reachable", &reach), ("every", &sel)] {
            let (Some(worst_v), Some(worst_f)) = (
                set.iter().min_by(|x, y| x.metrics.visible_rate.total_cmp(&y.metrics.visible_rate)),
                set.iter().max_by(|x, y| x.metrics.force_mean_mn.total_cmp(&y.metrics.force_mean_mn)),
            ) else {
                continue;
            };
            let n = set.len() as f64;
            let vis = set.iter().map(|r| r.metrics.visible_rate).sum::<f64>() / n;
            let force = set.iter().map(|r| r.metrics.force_mean_mn).sum::<f64>() / n;
            let ok = set.iter().filter(|r| meets_target(&r.metrics)).count();
            let below: Vec<bool> = set.iter().filter_map(|r| r.below_fixed()).collect();
            text += &format!(
                "- {name}, {what} cell ({}): visible mean {vis:.3}, force mean {force:.1} mN; {ok} / {} meet visible >= {VISIBLE_TARGET} at <= {FORCE_TARGET_MN} mN; worst visible {:.3} ({}), worst force {:.1} mN ({}); below every fixed bending of equal visibility in {} / {} arm cells\n",
                set.len(),
                set.len(),
                worst_v.metrics.visible_rate,
                worst_v.cell.label(),
                worst_f.metrics.force_mean_mn,
                worst_f.cell.label(),
                below.iter().filter(|&&b| b).count(),
                below.len()
            );
        }
    }
    let failing: Vec<&CellResult> =
        runs.iter().filter(|r| r.cell.speed <= 16e-3 + 1e-9 && !meets_target(&r.metrics)).collect();
    if !failing.is_empty() {
        text += "\nCells up to 16 mm/s that miss the target (visible / force mN, reachable):\n";
        for r in failing {
            text += &format!(
                "  {:<40} {:.3} / {:.1}  {}\n",
                r.cell.label(),
                r.metrics.visible_rate,
                r.metrics.force_mean_mn,
                if r.reachable { "reachable" } else { "beyond the drive's reach" }
            );
        }
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metrics(visible_rate: f64) -> SimMetrics {
        SimMetrics {
            visible_rate,
            good_quality_rate: 0.0,
            force_mean_mn: 10.0,
            force_std_mn: 0.0,
            low_force_rate: 1.0,
            perceived_visible_rate: visible_rate,
            ratio_rmse: 0.0,
            control_us: 0.0,
            perception_ms: 0.0,
        }
    }

    #[test]
    fn panels_put_every_result_in_its_cell_and_leave_the_rest_empty() {
        let g = Grid::report();
        let cells = g.cells();
        // Every other cell run, its visible rate its index, so each can be told apart.
        let runs: Vec<CellResult> = cells
            .iter()
            .enumerate()
            .filter(|(k, _)| k % 2 == 0)
            .map(|(k, c)| CellResult { cell: *c, reachable: true, metrics: metrics(k as f64), fixed: Vec::new() })
            .collect();
        let panels = g.panels(&runs);
        assert_eq!(panels.len(), g.drives.len() * g.shapes.len() * 2);
        assert_eq!(panels[0].title, "arm trapezoid ");
        assert!(panels[1].title.ends_with("+translation"));
        let mut seen = 0;
        for p in &panels {
            assert_eq!(p.rows.len(), g.moduli.len() * g.ranges.len());
            for (_, row) in &p.rows {
                assert_eq!(row.len(), g.speeds.len());
                for (j, r) in row.iter().enumerate() {
                    if let Some(r) = r {
                        let k = r.metrics.visible_rate as usize;
                        assert_eq!(cells[k], r.cell);
                        assert_eq!(r.cell.speed, g.speeds[j]);
                        seen += 1;
                    }
                }
            }
        }
        assert_eq!(seen, runs.len());
        assert_eq!(panels[0].rows[1].0, "20kPa 20mm");
    }
}
