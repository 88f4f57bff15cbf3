//! Timing counters in constant memory: [`Latency`] (a log-spaced histogram with its
//! quantiles) and the run's [`Summary`].

use serde::Serialize;

/// Bins per decade of the latency histogram (about 6 % wide).
const PER_DECADE: f64 = 40.0;
/// Its range: 1 us to 100 s.
const LOW_S: f64 = 1e-6;
const DECADES: usize = 8;

/// A latency histogram: constant memory however many frames, quantiles within one bin
/// (about 6 %).
#[derive(Debug, Clone, PartialEq)]
pub struct Latency {
    bins: Vec<u64>,
    count: u64,
    sum: f64,
    max: f64,
}

impl Default for Latency {
    fn default() -> Self {
        Self { bins: vec![0; DECADES * PER_DECADE as usize + 1], count: 0, sum: 0.0, max: 0.0 }
    }
}

impl Latency {
    /// Adds one duration (s); negative or non-finite values count as 0.
    pub fn add(&mut self, seconds: f64) {
        let s = if seconds.is_finite() { seconds.max(0.0) } else { 0.0 };
        let bin =
            if s <= LOW_S { 0 } else { (((s / LOW_S).log10() * PER_DECADE).ceil() as usize).min(self.bins.len() - 1) };
        self.bins[bin] += 1;
        self.count += 1;
        self.sum += s;
        self.max = self.max.max(s);
    }

    /// Durations added.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Mean (s), 0 when empty.
    pub fn mean(&self) -> f64 {
        if self.count == 0 { 0.0 } else { self.sum / self.count as f64 }
    }

    /// Largest (s).
    pub fn max(&self) -> f64 {
        self.max
    }

    /// The `q` quantile (s, `q` in `[0, 1]`): the upper edge of the bin that holds it
    /// (never above the largest value seen), 0 when empty.
    pub fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &c) in self.bins.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return (LOW_S * 10f64.powf(i as f64 / PER_DECADE)).min(self.max);
            }
        }
        self.max
    }

    /// `mean / p50 / p99 / max` in ms, for a report.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            mean_ms: self.mean() * 1e3,
            p50_ms: self.quantile(0.5) * 1e3,
            p99_ms: self.quantile(0.99) * 1e3,
            max_ms: self.max * 1e3,
        }
    }
}

/// A latency in milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencySummary {
    /// Mean.
    pub mean_ms: f64,
    /// Median (within one histogram bin, about 6 %).
    pub p50_ms: f64,
    /// 99th percentile (within one bin).
    pub p99_ms: f64,
    /// Largest.
    pub max_ms: f64,
}

impl std::fmt::Display for LatencySummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "mean {:.2} ms, p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            self.mean_ms, self.p50_ms, self.p99_ms, self.max_ms
        )
    }
}

/// What a finished run did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Frames the source delivered.
    pub frames_in: u64,
    /// Frames that reached the controller with a perception it acted on.
    pub frames_acted: u64,
    /// Frames dropped before stabilisation because the loop was behind.
    pub dropped: u64,
    /// Frames whose result came after the deadline (acted on as failed perception), plus
    /// watchdog periods with no result at all.
    pub deadline_misses: u64,
    /// Frames whose segmentation scored below the quality floor.
    pub low_quality: u64,
    /// Frames a stage failed on (bad frame, stabiliser or encoder error).
    pub stage_failures: u64,
    /// Commands sent to the robot (one per frame, plus one per watchdog period).
    pub commands: u64,
    /// Safe commands among them (failed, late, low-quality or dropped frames).
    pub safe_commands: u64,
    /// Wall-clock seconds from the first frame to the last command.
    pub wall_s: f64,
    /// Frames per second through the whole loop.
    pub fps: f64,
    /// Arrival to command, per frame.
    pub end_to_end: LatencySummary,
    /// Stabiliser time per frame.
    pub stabilise: LatencySummary,
    /// Segmentation (with its quality score) per frame.
    pub segment: LatencySummary,
    /// Tactile reading, controller and robot per frame.
    pub control: LatencySummary,
    /// The metrics of sec. 4.6 against the source's truth, when it has one (the simulator).
    pub control_metrics: Option<ControlMetrics>,
    /// The same as `oct_control`'s metrics (what `oct_control::grid` judges a cell by;
    /// `control_us` is the tactile reading, controller and robot time, `perception_ms` the
    /// stabiliser and segmentation time).
    #[serde(skip)]
    pub sim_metrics: Option<oct_control::sim::SimMetrics>,
}

/// The sec. 4.6 metrics of a simulated run (`oct_control::sim::SimMetrics`, serialisable).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ControlMetrics {
    /// Frames with the true gap below `0.1 H` (contact included).
    pub visible_rate: f64,
    /// Frames with the true contact ratio above 0.05.
    pub good_quality_rate: f64,
    /// Mean force (mN).
    pub force_mean_mn: f64,
    /// Standard deviation of the force (mN).
    pub force_std_mn: f64,
    /// Largest force (mN).
    pub force_max_mn: f64,
    /// Frames with force below 100 mN.
    pub low_force_rate: f64,
    /// Frames the perception called visible.
    pub perceived_visible_rate: f64,
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{} frames in {:.2} s: {:.1} frames/s; dropped {}, deadline misses {}, low quality {}, stage failures {}, safe commands {} of {}",
            self.frames_in,
            self.wall_s,
            self.fps,
            self.dropped,
            self.deadline_misses,
            self.low_quality,
            self.stage_failures,
            self.safe_commands,
            self.commands
        )?;
        writeln!(f, "end to end: {}", self.end_to_end)?;
        writeln!(f, "stabilise:  {}", self.stabilise)?;
        writeln!(f, "segment:    {}", self.segment)?;
        write!(f, "control:    {}", self.control)?;
        if let Some(m) = &self.control_metrics {
            write!(
                f,
                "\ncontrol (truth): visible {:.3}, good quality {:.3}, force {:.1} +- {:.1} mN (max {:.1}), low force {:.3}, perceived visible {:.3}",
                m.visible_rate,
                m.good_quality_rate,
                m.force_mean_mn,
                m.force_std_mn,
                m.force_max_mn,
                m.low_force_rate,
                m.perceived_visible_rate
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_within_one_bin() {
        let mut l = Latency::default();
        for k in 1..=1000 {
            l.add(k as f64 * 1e-3); // 1 ms .. 1 s
        }
        let ratio = 10f64.powf(1.0 / PER_DECADE);
        for (q, want) in [(0.5, 0.5), (0.99, 0.99), (0.01, 0.01)] {
            let got = l.quantile(q);
            assert!(got >= want - 1e-12 && got <= want * ratio + 1e-12, "q {q}: {got} vs {want}");
        }
        assert_eq!(l.count(), 1000);
        assert!((l.mean() - 0.5005).abs() < 1e-9);
        assert_eq!(l.quantile(1.0), 1.0);
        assert_eq!(Latency::default().quantile(0.5), 0.0);
    }
}
