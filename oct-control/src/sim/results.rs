//! What a run gives: per-frame logs, kept frames, the sec. 4.6 metrics.

use super::plant::PlantTruth;
use crate::error::{Error, Result};
use crate::robot::ControlMode;
use crate::tactile::{TactileParams, TactileState};
use ndarray::Array2;
use oct_core::SurfaceSet;

/// Ground truth and perception of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameLog {
    /// Time (s).
    pub time: f64,
    /// Platform displacement (m).
    pub tissue_displacement: f64,
    /// Contact force (N).
    pub force: f64,
    /// True contact ratio.
    pub true_ratio: f64,
    /// True sheath-to-tissue gap (m), 0 in contact.
    pub true_gap: f64,
    /// Measured contact ratio (this frame, unfiltered).
    pub measured_ratio: f64,
    /// Measured `d_m` (m, inf when no tissue seen).
    pub measured_distance: f64,
    /// Controlled bending (rad).
    pub bending: f64,
    /// Arm translation (m).
    pub translation: f64,
    /// Mode of the command active at the end of the frame.
    pub mode: ControlMode,
    /// Perception + control time of this frame, excluding B-scan rendering and segmentation (s).
    pub control_seconds: f64,
    /// B-scan rendering + segmentation time (s).
    pub perception_seconds: f64,
    /// Quality of this frame's segmentation (`None` with ground-truth perception, an
    /// encoder error or a result without sheath and tissue).
    pub quality: Option<f32>,
}

impl FrameLog {
    /// The log of a frame from the plant's truth and what the perception measured
    /// (`None`: nothing, the segmentation failed or was not trusted).
    pub fn from_truth(
        truth: &PlantTruth,
        measured: Option<&TactileState>,
        mode: ControlMode,
        control_seconds: f64,
        perception_seconds: f64,
        quality: Option<f32>,
    ) -> Self {
        Self {
            time: truth.time,
            tissue_displacement: truth.tissue_displacement,
            force: truth.force,
            true_ratio: truth.true_ratio,
            true_gap: truth.true_gap,
            measured_ratio: measured.map_or(0.0, |m| m.contact_ratio),
            measured_distance: measured.map_or(f64::INFINITY, |m| m.min_distance),
            bending: truth.bending,
            translation: truth.translation,
            mode,
            control_seconds,
            perception_seconds,
            quality,
        }
    }
}

/// A kept B-scan with what the encoder found.
#[derive(Debug, Clone)]
pub struct KeptFrame {
    /// Frame index.
    pub index: usize,
    /// The B-scan (display-scaled).
    pub image: Array2<f32>,
    /// The encoder's surfaces.
    pub surfaces: SurfaceSet,
}

impl KeptFrame {
    /// The polar B-scan as RGB `(depth, n_alines, 3)` (depth down, A-lines across) with
    /// the reading drawn: the sheath's outer boundary (`tactile.sheath_object`'s lower
    /// boundary) in red, and where `tactile.tissue_object` is present its surface two pixels
    /// below, green off contact and orange in contact (the surface at or above the sheath).
    ///
    /// Refuses a frame whose surfaces lack either object, naming it.
    pub fn picture(&self, tactile: &TactileParams) -> Result<ndarray::Array3<u8>> {
        let (n, d) = self.image.dim();
        let get = |name: &str| {
            self.surfaces.get(name).ok_or_else(|| Error::EncoderObjects {
                missing: name.to_string(),
                objects: self.surfaces.surfaces().iter().map(|s| s.name().to_string()).collect(),
            })
        };
        let (sheath, tissue) = (get(&tactile.sheath_object)?, get(&tactile.tissue_object)?);
        let mut rgb = ndarray::Array3::<u8>::zeros((d, n, 3));
        for i in 0..n {
            for z in 0..d {
                rgb.slice_mut(ndarray::s![z, i, ..]).fill((self.image[[i, z]].clamp(0.0, 1.0) * 255.0) as u8);
            }
            let mut put = |z: usize, c: [u8; 3]| {
                if z < d {
                    rgb.slice_mut(ndarray::s![z, i, ..]).assign(&ndarray::ArrayView1::from(&c));
                }
            };
            let s = sheath.lower()[i].round() as usize;
            put(s, [230, 40, 40]);
            if tissue.is_present(i) {
                let t = tissue.upper()[i].round() as usize;
                let c = if t <= s { [255, 150, 0] } else { [40, 220, 60] };
                put(t + 1, c);
                put(t + 2, c);
            }
        }
        Ok(rgb)
    }
}

/// The metrics of sec. 4.6.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimMetrics {
    /// Frames with the true gap below `0.1 H` (contact included).
    pub visible_rate: f64,
    /// Frames with the true contact ratio above 0.05.
    pub good_quality_rate: f64,
    /// Mean force (mN).
    pub force_mean_mn: f64,
    /// Standard deviation of the force (mN).
    pub force_std_mn: f64,
    /// Frames with force below 100 mN.
    pub low_force_rate: f64,
    /// Frames the perception called visible.
    pub perceived_visible_rate: f64,
    /// RMS error of the measured contact ratio against the truth.
    pub ratio_rmse: f64,
    /// Mean perception + control time per frame without rendering and segmentation (us).
    pub control_us: f64,
    /// Mean rendering + segmentation time per frame (ms).
    pub perception_ms: f64,
}

impl SimMetrics {
    /// The five metrics of Table 4.2 as one JSON object on one line (`visible_rate`,
    /// `good_quality_rate`, `force_mean_mN`, `force_std_mN`, `low_force_rate`).
    pub fn table_json(&self) -> String {
        format!(
            "{{\"visible_rate\": {:.4}, \"good_quality_rate\": {:.4}, \"force_mean_mN\": {:.3}, \"force_std_mN\": {:.3}, \"low_force_rate\": {:.4}}}",
            self.visible_rate, self.good_quality_rate, self.force_mean_mn, self.force_std_mn, self.low_force_rate
        )
    }
}

/// Two lines: the metrics of sec. 4.6 with the perception's own, then the time per frame.
impl std::fmt::Display for SimMetrics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "visible {:.3}  good quality {:.3}  force {:.1} +- {:.1} mN  low force {:.3}  (perceived visible {:.3}, contact-ratio RMSE {:.4})",
            self.visible_rate,
            self.good_quality_rate,
            self.force_mean_mn,
            self.force_std_mn,
            self.low_force_rate,
            self.perceived_visible_rate,
            self.ratio_rmse
        )?;
        write!(
            f,
            "time per frame: perception + control {:.1} us, rendering + segmentation {:.2} ms",
            self.control_us, self.perception_ms
        )
    }
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct SimResult {
    /// One log per frame.
    pub frames: Vec<FrameLog>,
    /// Per frame, the maximum intensity beyond the sheath of every A-line (en-face rows).
    pub enface: Array2<f32>,
    /// The kept B-scans.
    pub kept: Vec<KeptFrame>,
    /// Metrics over all frames.
    pub metrics: SimMetrics,
}

impl SimResult {
    /// The frame log as CSV with a header line, one row per frame, in millimetres, mN and
    /// degrees: `time_s, tissue_mm, force_mN, true_ratio, measured_ratio, true_gap_mm,
    /// measured_distance_mm, bending_deg, translation_mm, mode`.
    pub fn frames_csv(&self) -> String {
        let mut text = String::from(
            "time_s,tissue_mm,force_mN,true_ratio,measured_ratio,true_gap_mm,measured_distance_mm,bending_deg,translation_mm,mode\n",
        );
        for f in &self.frames {
            text += &format!(
                "{:.4},{:.4},{:.3},{:.4},{:.4},{:.4},{:.4},{:.3},{:.4},{:?}\n",
                f.time,
                f.tissue_displacement * 1e3,
                f.force * 1e3,
                f.true_ratio,
                f.measured_ratio,
                f.true_gap * 1e3,
                f.measured_distance * 1e3,
                f.bending.to_degrees(),
                f.translation * 1e3,
                f.mode
            );
        }
        text
    }
}

/// The sec. 4.6 metrics of a run.
pub fn metrics(frames: &[FrameLog], visible_gap: f64) -> SimMetrics {
    let mut sum = MetricsSum::new(visible_gap);
    frames.iter().for_each(|f| sum.add(f));
    sum.metrics()
}

/// The sec. 4.6 metrics accumulated frame by frame, in constant memory (a live loop of
/// any length): [`MetricsSum::add`] each frame's log, [`MetricsSum::metrics`] at any time.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricsSum {
    visible_gap: f64,
    n: usize,
    visible: usize,
    good: usize,
    low: usize,
    perceived: usize,
    force: f64,
    force_sq: f64,
    ratio_sq: f64,
    control_s: f64,
    perception_s: f64,
}

impl MetricsSum {
    /// No frames yet; a frame is visible when its true gap is below `visible_gap` (m).
    pub fn new(visible_gap: f64) -> Self {
        Self {
            visible_gap,
            n: 0,
            visible: 0,
            good: 0,
            low: 0,
            perceived: 0,
            force: 0.0,
            force_sq: 0.0,
            ratio_sq: 0.0,
            control_s: 0.0,
            perception_s: 0.0,
        }
    }

    /// Adds one frame.
    pub fn add(&mut self, f: &FrameLog) {
        self.n += 1;
        self.visible += usize::from(f.true_gap < self.visible_gap);
        self.good += usize::from(f.true_ratio > 0.05);
        self.low += usize::from(f.force < 0.1);
        self.perceived += usize::from(f.measured_distance < self.visible_gap);
        self.force += f.force;
        self.force_sq += f.force * f.force;
        self.ratio_sq += (f.measured_ratio - f.true_ratio).powi(2);
        self.control_s += f.control_seconds;
        self.perception_s += f.perception_seconds;
    }

    /// Frames added.
    pub fn frames(&self) -> usize {
        self.n
    }

    /// The metrics of the frames added so far (zeros before the first).
    pub fn metrics(&self) -> SimMetrics {
        let n = self.n.max(1) as f64;
        let mean = self.force / n;
        let var = (self.force_sq / n - mean * mean).max(0.0);
        SimMetrics {
            visible_rate: self.visible as f64 / n,
            good_quality_rate: self.good as f64 / n,
            force_mean_mn: mean * 1e3,
            force_std_mn: var.sqrt() * 1e3,
            low_force_rate: self.low as f64 / n,
            perceived_visible_rate: self.perceived as f64 / n,
            ratio_rmse: (self.ratio_sq / n).sqrt(),
            control_us: self.control_s / n * 1e6,
            perception_ms: self.perception_s / n * 1e3,
        }
    }
}
