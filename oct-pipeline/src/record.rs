//! What the loop did with each frame: [`FrameRecord`] and its parts, one line of a
//! recording's `frames.jsonl`, handed to the per-frame callback and published to a viewer.

use oct_control::sim::PlantTruth;
use oct_control::{Command, RobotState};
use serde::Serialize;

/// What happened to one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    /// Its perception was acted on.
    Acted,
    /// Dropped before stabilisation (the loop was behind): safe command.
    Dropped,
    /// Its result came after the deadline: safe command.
    Late,
    /// Its segmentation scored below the quality floor: safe command.
    LowQuality,
    /// A stage failed on it (bad frame, stabiliser or encoder error, no tissue object):
    /// safe command.
    Failed,
    /// No result within the deadline at all: a safe command from the watchdog (no frame).
    Watchdog,
}

impl Outcome {
    /// Whether the frame's command was a safe one.
    pub fn is_safe(self) -> bool {
        self != Self::Acted
    }
}

/// The robot state of a record, serialisable.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RobotRecord {
    /// Controlled bending (rad).
    pub bending: f64,
    /// Axial tip coordinate (m).
    pub axial_position: f64,
    /// Its sensitivity to the bending (m/rad).
    pub axial_sensitivity: f64,
    /// Axial compliance (m/N).
    pub compliance: f64,
}

impl From<RobotState> for RobotRecord {
    fn from(r: RobotState) -> Self {
        Self {
            bending: r.bending,
            axial_position: r.axial_position,
            axial_sensitivity: r.axial_sensitivity,
            compliance: r.compliance,
        }
    }
}

/// A command of a record, serialisable.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CommandRecord {
    /// Target bending (rad).
    pub bending: f64,
    /// Speed (rad/s).
    pub speed: f64,
    /// Why (`track`, `hold`, `back-off`, ...).
    pub mode: &'static str,
}

impl From<Command> for CommandRecord {
    fn from(c: Command) -> Self {
        Self { bending: c.bending, speed: c.speed, mode: c.mode.name() }
    }
}

/// The tactile reading of a record.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TactileRecord {
    /// Measured `d_m` (m; `null` in JSON when no tissue is seen).
    pub min_distance: Option<f64>,
    /// Measured contact ratio.
    pub contact_ratio: f64,
    /// Filtered `d_m / H`.
    pub filtered_distance_ratio: f64,
    /// Filtered contact ratio.
    pub filtered_contact_ratio: f64,
    /// Whether the tissue was seen.
    pub tissue_found: bool,
}

/// The truth of a simulated frame, in mm, mN and degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TruthRecord {
    /// Contact force (mN).
    pub force_mn: f64,
    /// Sheath-to-tissue gap (mm).
    pub gap_mm: f64,
    /// Contact ratio.
    pub contact_ratio: f64,
    /// Platform displacement (mm).
    pub tissue_mm: f64,
    /// Controlled bending (degrees).
    pub bending_deg: f64,
}

impl From<PlantTruth> for TruthRecord {
    fn from(t: PlantTruth) -> Self {
        Self {
            force_mn: t.force * 1e3,
            gap_mm: t.true_gap * 1e3,
            contact_ratio: t.true_ratio,
            tissue_mm: t.tissue_displacement * 1e3,
            bending_deg: t.bending.to_degrees(),
        }
    }
}

/// Everything the loop did with one frame (one line of a recording's `frames.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameRecord {
    /// Frame index (`null` for a watchdog command).
    pub index: Option<u64>,
    /// Acquisition time (s, the source's clock).
    pub time_s: Option<f64>,
    /// What happened.
    pub outcome: Outcome,
    /// Why a stage failed, in words.
    pub error: Option<String>,
    /// Row of this frame in the recording's `corrected.npy` and `surfaces.npy`.
    pub corrected_row: Option<u64>,
    /// The stabiliser's group rotation (A-lines) and its confidence.
    pub rotation: Option<(f32, f32)>,
    /// The segmentation's quality score.
    pub quality: Option<f32>,
    /// The tactile reading (acted frames).
    pub tactile: Option<TactileRecord>,
    /// The robot state the command was computed from.
    pub robot: RobotRecord,
    /// The command sent.
    pub command: CommandRecord,
    /// Stabiliser time (ms).
    pub stabilise_ms: Option<f64>,
    /// Segmentation time (ms).
    pub segment_ms: Option<f64>,
    /// Tactile reading, controller and robot time (ms).
    pub control_ms: f64,
    /// Arrival to command (ms).
    pub end_to_end_ms: Option<f64>,
    /// The simulator's truth.
    pub truth: Option<TruthRecord>,
}
