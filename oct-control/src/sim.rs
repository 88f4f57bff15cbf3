//! A closed-loop simulator of the thesis' experiments (sec. 4.5 - 4.6): a flat soft
//! phantom moving along the probe's axial direction, the STRAS-like endoscope with its
//! compliant OCT arm, contact mechanics between sheath and tissue, actuator limits and
//! latency, B-scans synthesised from the geometry by oct-core and segmented by a
//! [`SurfaceEncoder`], and the metrics of sec. 4.6.
//!
//! Geometry: the tissue surface is a plane normal to `x` of `F^0` (the axial tip
//! coordinate `T^0[0]`). Its undeformed position is `x_c + m(t) + tilt (z - z_ref)`: `m(t)`
//! the platform motion, `tilt` the slope the arm translation scans along. The probe axis
//! sits at the unloaded tip position `x_free` of the kinematic model; the contact force `F`
//! pushes it back by `F |c_x|` (the arm's compliance, eq. 4.1), and the sheath indents the
//! tissue by `r_s - h` where `h = x_t - x_free + F |c_x|` is the axis-to-surface distance.
//! `F` solves `F = F_contact(indentation)` (monotonic, bisection). In the B-scan the
//! surface is the line at distance `h` from the axis, pressed onto the sheath over the
//! contact arc. The B-scan is taken as the cross-section normal to the probe with the
//! probe parallel to the tissue (the probe's tilt is not drawn).

use oct_core::params::{Check, Checked};
use std::f64::consts::{PI, TAU};
use std::time::Instant;

use ndarray::Array2;
use oct_acenet::SurfaceEncoder;
use oct_core::synth::{OctParams, OctScene, ScattererField};
use oct_core::{FrameView, Surface, SurfaceSet};
use oct_robot_kinematics::contact::{ContactModel, ContactParams, SHEATH_FIELD_OF_VIEW, SHEATH_RADIUS};
use oct_robot_kinematics::serial::joint;
use oct_robot_kinematics::{ArmMount, ArmParams, ContinuumModel, EndoscopeParams, EndoscopeWithArm};

use crate::controller::ContactController;
use crate::error::{Error, Result, param};
pub use crate::robot::Drive;
use crate::robot::{Command, ControlMode, RobotState};
use crate::scan::{ScanParams, ScanTranslation};
use crate::tactile::{TactileEstimate, TactileFilter, TactileParams, TactileState};

/// Platform motion along the axial direction (+ = away from the probe).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// No motion.
    Static,
    /// Constant-speed ramps between `-range/2` and `+range/2` with `dwell` s at each end:
    /// the programmable stage of sec. 4.5 (3.6 mm/s over 12 mm is 9 cycles/min).
    Trapezoid {
        /// Peak-to-peak range (m).
        range: f64,
        /// Ramp speed (m/s).
        speed: f64,
        /// Pause at each end (s).
        dwell: f64,
    },
    /// `range/2 sin(2 speed t / range)`: peak speed `speed`.
    Sinusoid {
        /// Peak-to-peak range (m).
        range: f64,
        /// Peak speed (m/s).
        speed: f64,
    },
}

impl Motion {
    /// Checks the values (the rules are its [`Check`] implementation), naming the first
    /// one out of range.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }

    /// Displacement at time `t` (s), starting at 0 and moving away from the probe.
    pub fn displacement(&self, t: f64) -> f64 {
        match *self {
            Motion::Static => 0.0,
            Motion::Sinusoid { range, speed } => 0.5 * range * (2.0 * speed / range * t).sin(),
            Motion::Trapezoid { range, speed, dwell } => {
                let ramp = range / speed; // full ramp time
                let period = 2.0 * (ramp + dwell);
                // Phase so that t = 0 is mid-ramp going up.
                let u = (t + ramp / 2.0).rem_euclid(period);
                let a = 0.5 * range;
                if u < ramp {
                    -a + speed * u
                } else if u < ramp + dwell {
                    a
                } else if u < 2.0 * ramp + dwell {
                    a - speed * (u - ramp - dwell)
                } else {
                    -a
                }
            }
        }
    }

    /// Cycles per minute.
    pub fn cycles_per_minute(&self) -> f64 {
        match *self {
            Motion::Static => 0.0,
            Motion::Sinusoid { range, speed } => 60.0 * (2.0 * speed / range) / TAU,
            Motion::Trapezoid { range, speed, dwell } => 60.0 / (2.0 * (range / speed + dwell)),
        }
    }
}

impl Check for Motion {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        match *self {
            Motion::Static => Ok(()),
            Motion::Trapezoid { range, speed, dwell } => {
                param("motion range", range, range > 0.0, "must be positive (m)")?;
                param("motion speed", speed, speed > 0.0, "must be positive (m/s)")?;
                param("motion dwell", dwell, dwell >= 0.0, "must be >= 0 (s)")?;
                Ok(())
            }
            Motion::Sinusoid { range, speed } => {
                param("motion range", range, range > 0.0, "must be positive (m)")?;
                param("motion speed", speed, speed > 0.0, "must be positive (m/s)")?;
                Ok(())
            }
        }
    }
}

/// The phantom.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhantomParams {
    /// Young's modulus (Pa): 26.25 kPa or 569.2 kPa in the thesis.
    pub modulus: f64,
    /// Layer thickness `d_p` (m).
    pub thickness: f64,
    /// Axial contact length along the probe `l_c` (m).
    pub contact_length: f64,
    /// Slope of the surface along the arm's translation (dx/dz): what makes the arm
    /// translation alone change the distance (sec. 4.6.2).
    pub tilt: f64,
    /// Platform motion.
    pub motion: Motion,
}

impl PhantomParams {
    /// A phantom of modulus `modulus` (Pa) with the contact model's assumed geometry
    /// (10 mm thick, 10 mm axial contact) and a 0.15 slope.
    pub fn with_modulus(modulus: f64, motion: Motion) -> Self {
        let c = ContactParams::stras(modulus);
        Self { modulus, thickness: c.tissue_thickness, contact_length: c.contact_length, tilt: 0.15, motion }
    }
}

/// Most frames one [`Simulator`] run may have (the result keeps a log and an en-face row
/// per frame).
pub const MAX_FRAMES: usize = 100_000;

/// Everything a run needs.
#[derive(Debug, Clone, PartialEq)]
pub struct SimParams {
    /// Frames to simulate.
    pub frames: usize,
    /// OCT processing / control rate (Hz): 8 in the thesis.
    pub frame_rate: f64,
    /// Seed of speckle and noise.
    pub seed: u64,
    /// Which bending is controlled.
    pub drive: Drive,
    /// The phantom.
    pub tissue: PhantomParams,
    /// Time from a B-scan to its command taking effect (s).
    pub latency: f64,
    /// Arm translation scan (Algorithm 1), or none.
    pub scan: Option<ScanParams>,
    /// Arm bending at which the sheath just touches the tissue's mean position (rad).
    pub reference_bending: f64,
    /// Arm bending at the start (rad); also the fixed arm bending when the endoscope drives.
    pub initial_arm_bending: f64,
    /// B-scan size `(n_alines, depth)`.
    pub image: (usize, usize),
    /// Gates of the tactile filter: `(d_m / H, contact ratio)` per frame.
    pub filter_gates: (f64, f64),
    /// Actuator integration steps per frame.
    pub substeps: usize,
    /// Frames whose B-scans and surfaces are kept in the result (for pictures).
    pub keep_frames: Vec<usize>,
    /// Segmentations whose quality ([`oct_acenet::quality`]) falls below this are not
    /// acted on: the frame counts as a failed perception (the tactile filter coasts, as
    /// for an encoder error). 0 acts on every frame.
    pub min_quality: f32,
    /// How the segmented surfaces are read as tactile information; `None` is
    /// [`SimParams::default_tactile`]. Start from that one to change the reading (object
    /// names, contact tolerance, quality threshold): its geometry (`pixel_size`,
    /// `field_of_view`, `sheath_radius`) is the simulated catheter's, and
    /// [`Simulator::new`] refuses a different one.
    pub tactile: Option<TactileParams>,
}

impl SimParams {
    /// The thesis' setting: 8 Hz, one frame of latency, 256 x 256 B-scans, tissue touching
    /// at 39 degrees of arm bending, arm drive, no translation.
    pub fn thesis(tissue: PhantomParams, frames: usize, seed: u64) -> Self {
        Self {
            frames,
            frame_rate: 8.0,
            seed,
            drive: Drive::Arm,
            tissue,
            latency: 0.125,
            scan: None,
            reference_bending: 39f64.to_radians(),
            initial_arm_bending: 39f64.to_radians(),
            image: (256, 256),
            filter_gates: (0.3, 0.15),
            substeps: 10,
            keep_frames: Vec::new(),
            min_quality: 0.5,
            tactile: None,
        }
    }

    /// Depth of one sample of the simulated B-scans (m): the imaged range (sheath radius
    /// plus field of view) over `image.1` samples.
    pub fn pixel_size(&self) -> f64 {
        (SHEATH_RADIUS + SHEATH_FIELD_OF_VIEW) / self.image.1.max(1) as f64
    }

    /// The tactile reading used when [`SimParams::tactile`] is `None`:
    /// [`TactileParams::stras`] at [`SimParams::pixel_size`], reading the objects `sheath`
    /// and `tissue` (those of `oct_acenet::PathSearchEncoder`).
    pub fn default_tactile(&self) -> TactileParams {
        TactileParams::stras(self.pixel_size())
    }

    /// The tactile reading a run uses: [`SimParams::tactile`], or the default.
    pub fn tactile_params(&self) -> TactileParams {
        self.tactile.clone().unwrap_or_else(|| self.default_tactile())
    }

    /// Checks the values (the rules are its [`Check`] implementation), naming the first
    /// one out of range.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(self.clone())
    }
}

impl Check for SimParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        if self.frames == 0 || self.frames > MAX_FRAMES {
            return Err(Error::InvalidParameter {
                name: "frames",
                value: self.frames.to_string(),
                expected:
                    "1 to MAX_FRAMES (100 000: 3.5 h at 8 Hz; the result holds every frame's log and en-face row)"
                        .into(),
            });
        }
        param(
            "frame_rate",
            self.frame_rate,
            self.frame_rate > 0.0 && self.frame_rate <= 1000.0,
            "must be in (0, 1000] Hz",
        )?;
        param("latency", self.latency, self.latency >= 0.0 && self.latency <= 10.0, "must be in [0, 10] s")?;
        param("min_quality", self.min_quality as f64, (0.0..=1.0).contains(&self.min_quality), "must be in [0, 1]")?;
        param("tissue.modulus", self.tissue.modulus, self.tissue.modulus > 0.0, "must be positive (Pa)")?;
        param("tissue.tilt", self.tissue.tilt, self.tissue.tilt.abs() < 10.0, "must be finite, |tilt| < 10")?;
        self.tissue.motion.check()?;
        if let Some(s) = self.scan {
            s.check()?;
        }
        if self.substeps == 0 {
            return Err(Error::InvalidParameter {
                name: "substeps",
                value: "0".into(),
                expected: "must be >= 1".into(),
            });
        }
        if self.image.0 < 16 || self.image.1 < 64 {
            return Err(Error::InvalidParameter {
                name: "image",
                value: format!("{} x {}", self.image.0, self.image.1),
                expected: "needs at least 16 A-lines and 64 depth samples".into(),
            });
        }
        if let Some(t) = &self.tactile {
            t.check()?;
            let d = self.default_tactile();
            let same = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
            for (name, got, want) in [
                ("tactile.pixel_size", t.pixel_size, d.pixel_size),
                ("tactile.field_of_view", t.field_of_view, d.field_of_view),
                ("tactile.sheath_radius", t.sheath_radius, d.sheath_radius),
            ] {
                if !same(got, want) {
                    return Err(Error::InvalidParameter {
                        name,
                        value: format!("{got} m (the simulated catheter has {want} m)"),
                        expected: "must be the simulated catheter's: start from SimParams::default_tactile".into(),
                    });
                }
            }
        }
        Ok(())
    }
}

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

struct Pending {
    at: f64,
    estimate: TactileEstimate,
}

/// The ground truth of the plant at the end of a frame period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantTruth {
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
    /// Distance from the probe axis to the tissue surface line (m).
    pub surface_distance: f64,
    /// Controlled bending (rad).
    pub bending: f64,
    /// Arm translation (m).
    pub translation: f64,
}

/// The simulated world without a controller: the robot (endoscope and compliant arm),
/// its actuators, the moving phantom, the contact mechanics and the imaging. The
/// [`Simulator`] runs a controller against it with a fixed latency; the live pipeline
/// (`oct-pipeline`) drives it as a robot and a frame source.
///
/// Time advances only through [`Plant::advance`]; a command set by [`Plant::apply`] moves
/// the controlled joint towards its target at its speed from then on.
pub struct Plant {
    config: Checked<SimParams>,
    robot: EndoscopeWithArm,
    contact: ContactModel,
    scene: OctScene,
    sheath_speckle: Array2<f32>,
    tissue_speckle: Vec<Array2<f32>>,
    tactile: TactileParams,
    q: Vec<f64>,
    x_center: f64,
    z_ref: f64,
    time: f64,
    frame: usize,
    active: Command,
    translation_target: f64,
    scan: Option<ScanTranslation>,
}

impl Plant {
    /// Sets up the robot, the phantom and the imaging for `config`.
    pub fn new(config: SimParams) -> Result<Self> {
        let config = config.check()?;
        let robot = EndoscopeWithArm::endoscope_with_arm(
            EndoscopeParams::stras().build()?,
            ArmParams::stras().build()?,
            ArmMount::Channel { channel_offset: [0.0; 3] },
        )?;
        let t = config.tissue;
        let contact = ContactParams {
            sheath_radius: SHEATH_RADIUS,
            tissue_modulus: t.modulus,
            tissue_thickness: t.thickness,
            contact_length: t.contact_length,
            law: Default::default(),
        }
        .build()?;
        let (n, d) = config.image;
        let scene_params = OctParams {
            range_m: SHEATH_RADIUS + SHEATH_FIELD_OF_VIEW,
            sheath_inner_m: SHEATH_RADIUS - 0.2e-3,
            sheath_outer_m: SHEATH_RADIUS,
            guide_wire: false,
            polyps: 0,
            contact: false,
            ..OctParams::default()
        };
        let scene = OctScene::builder(n, d).params(scene_params).seed(config.seed).build()?;
        let acq = scene.params().acquisition;
        let sheath_speckle =
            ScattererField::new(n, d, config.seed ^ 0x5A).intensity(acq.speckle_sigma_aline, acq.speckle_sigma_depth);
        let tissue_speckle = (0..6)
            .map(|k| {
                ScattererField::new(n, d, config.seed.wrapping_add(100 + k))
                    .intensity(acq.speckle_sigma_aline, acq.speckle_sigma_depth)
            })
            .collect();
        debug_assert!((scene.pixel_size_m() - config.pixel_size()).abs() <= 1e-12);
        let tactile = config.tactile_params();

        let mut q = robot.home().to_vec();
        q[joint::BETA_A] = config.reference_bending;
        if let Some(s) = config.scan {
            q[joint::T_K] = s.proximal;
        }
        let reference = robot.forward(&q)?.translation;
        let x_center = reference[0] + SHEATH_RADIUS;
        let z_ref = reference[2];
        q[joint::BETA_A] = config.initial_arm_bending;
        let scan = config.scan.map(ScanTranslation::new).transpose()?;
        let bending = match config.drive {
            Drive::Arm => q[joint::BETA_A],
            Drive::Endoscope => q[joint::BETA_E],
        };
        let translation_target = q[joint::T_K];
        Ok(Self {
            config,
            robot,
            contact,
            scene,
            sheath_speckle,
            tissue_speckle,
            tactile,
            q,
            x_center,
            z_ref,
            time: 0.0,
            frame: 0,
            active: Command { bending, speed: 0.0, mode: ControlMode::Hold },
            translation_target,
            scan,
        })
    }

    /// The configuration it was built with.
    pub fn config(&self) -> &SimParams {
        &self.config
    }

    /// The tactile parameters of the simulated catheter (pixel size, field of view).
    pub fn tactile_params(&self) -> &TactileParams {
        &self.tactile
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The command in effect.
    pub fn active_command(&self) -> Command {
        self.active
    }

    /// Depth band (px) of the sheath's outer boundary in the simulated B-scans.
    pub fn sheath_band(&self) -> (usize, usize) {
        let px = (SHEATH_RADIUS / self.scene.pixel_size_m()).round() as usize;
        (px.saturating_sub(5), px + 6)
    }

    /// The classical segmentation set up for this simulated catheter: the OCT path search
    /// with the sheath searched in [`Plant::sheath_band`] and a tissue step of 16 px per
    /// A-line (the surfaces `sheath` and `tissue`, what the default tactile reading needs).
    pub fn classical_encoder(&self) -> Result<oct_acenet::PathSearchEncoder> {
        let params = oct_acenet::PathSearchParams {
            sheath_band: Some(self.sheath_band()),
            tissue_step: 16,
            ..Default::default()
        };
        Ok(oct_acenet::PathSearchEncoder::new(params)?)
    }

    /// See [`Simulator::reach`].
    pub fn reach(&self, min_bending: f64, max_bending: f64) -> Result<(f64, f64)> {
        param("min_bending", min_bending, min_bending < max_bending, "must be below max_bending")?;
        param("max_bending", max_bending, true, "must be finite")?;
        let cj = self.controlled_joint();
        let mut q = self.q.clone();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for k in 0..=32 {
            q[cj] = min_bending + (max_bending - min_bending) * k as f64 / 32.0;
            let m = self.robot.forward(&q)?.translation[0] + SHEATH_RADIUS - self.x_center;
            lo = lo.min(m);
            hi = hi.max(m);
        }
        Ok((lo, hi))
    }

    fn controlled_joint(&self) -> usize {
        match self.config.drive {
            Drive::Arm => joint::BETA_A,
            Drive::Endoscope => joint::BETA_E,
        }
    }

    /// Axial compliance of the probe at the current configuration (m/N, `|c_x|`).
    fn axial_compliance(&self) -> Result<f64> {
        let base = self.robot.second_base(&self.q)?;
        Ok(base.rotate_vector(self.robot.second().compliance_direction(&self.q[joint::BETA_A..])?)[0].abs())
    }

    /// What a controller is told about the robot now: the controlled bending, the
    /// unloaded probe's axial position and its sensitivity to the bending (from the
    /// kinematic model), and the axial compliance.
    pub fn robot_state(&self) -> Result<RobotState> {
        let cj = self.controlled_joint();
        let ts = self.robot.tip_state(&self.q)?;
        Ok(RobotState {
            bending: self.q[cj],
            axial_position: ts.pose.translation[0],
            axial_sensitivity: ts.jacobian.linear(cj)[0],
            compliance: self.axial_compliance()?,
        })
    }

    /// Puts `command` into effect now (and steps the arm translation scan, when there is
    /// one, by the control period `dt`). Refuses a command with a non-finite target or
    /// speed.
    pub fn apply(&mut self, command: Command, dt: f64) -> Result<()> {
        for (name, v) in [("command.bending", command.bending), ("command.speed", command.speed)] {
            param(name, v, v.is_finite(), "must be finite")?;
        }
        self.active = command;
        if let Some(scan) = self.scan.as_mut() {
            self.translation_target = scan.step(self.q[joint::T_K], dt)?;
        }
        Ok(())
    }

    /// Moves time on by `dt` (s) without computing the contact: the actuators move
    /// towards the active command at its speed (and the translation towards its target).
    pub fn advance_actuators(&mut self, dt: f64) {
        let cj = self.controlled_joint();
        self.time += dt;
        let speed = self.active.speed.abs().max(1e-9);
        let diff = self.active.bending - self.q[cj];
        self.q[cj] += diff.clamp(-speed * dt, speed * dt);
        if let Some(s) = self.config.scan {
            let td = self.translation_target - self.q[joint::T_K];
            self.q[joint::T_K] += td.clamp(-s.speed * dt * 1.5, s.speed * dt * 1.5);
        }
    }

    /// Moves on by one frame period (in [`SimParams::substeps`] steps) under the active
    /// command and returns the truth at its end.
    pub fn advance(&mut self) -> Result<PlantTruth> {
        let sub = 1.0 / self.config.frame_rate / self.config.substeps as f64;
        for _ in 0..self.config.substeps {
            self.advance_actuators(sub);
        }
        self.truth()
    }

    /// The truth now: force, contact ratio, gap, joints.
    pub fn truth(&self) -> Result<PlantTruth> {
        let (force, h, state) = self.physics()?;
        Ok(PlantTruth {
            time: self.time,
            tissue_displacement: self.config.tissue.motion.displacement(self.time),
            force,
            true_ratio: state.ratio,
            true_gap: (h - SHEATH_RADIUS).max(0.0),
            surface_distance: h,
            bending: self.q[self.controlled_joint()],
            translation: self.q[joint::T_K],
        })
    }

    /// Contact equilibrium at the current time: (force, h, contact state).
    fn physics(&self) -> Result<(f64, f64, oct_robot_kinematics::contact::ContactState)> {
        let free = self.robot.forward(&self.q)?.translation;
        let cx = self.axial_compliance()?;
        let t = &self.config.tissue;
        let x_t = self.x_center + t.motion.displacement(self.time) + t.tilt * (free[2] - self.z_ref);
        let h_free = x_t - free[0];
        let r = SHEATH_RADIUS;
        let comp = cx.abs();
        if h_free >= r {
            return Ok((0.0, h_free, self.contact.contact(0.0)?));
        }
        let f_hi = self.contact.contact(r - h_free)?.force;
        let (mut lo, mut hi) = (0.0f64, f_hi);
        for _ in 0..80 {
            let mid = 0.5 * (lo + hi);
            let ind = (r - h_free - mid * comp).max(0.0);
            if mid - self.contact.contact(ind)?.force < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let force = 0.5 * (lo + hi);
        let h = h_free + force * comp;
        let state = self.contact.contact((r - h).max(0.0))?;
        Ok((state.force, h, state))
    }

    /// Tissue radius per A-line for a surface line at distance `h` (m) from the probe axis.
    fn surface_radii(&self, h: f64) -> Vec<f64> {
        let n = self.config.image.0;
        (0..n)
            .map(|i| {
                let c = (TAU * i as f64 / n as f64 - PI / 2.0).cos();
                if c <= 1e-9 {
                    f64::INFINITY
                } else if h <= 0.0 {
                    SHEATH_RADIUS
                } else {
                    (h / c).max(SHEATH_RADIUS)
                }
            })
            .collect()
    }

    /// The true surfaces (`sheath`, `tissue`) for a surface line at `h` (m) from the axis.
    pub fn truth_surfaces(&self, h: f64) -> Result<SurfaceSet> {
        let radii = self.surface_radii(h);
        let n = radii.len();
        let dz = self.scene.pixel_size_m();
        let last = (self.config.image.1 - 1) as f32;
        let s = (SHEATH_RADIUS / dz) as f32;
        let up: Vec<f32> = radii.iter().map(|&r| ((r / dz) as f32).min(last)).collect();
        let pres: Vec<f32> = up.iter().map(|&u| if u < last { 1.0 } else { 0.0 }).collect();
        Ok(SurfaceSet::new(vec![
            Surface::new(&self.tactile.sheath_object, vec![s - 9.0; n], vec![s; n], vec![1.0; n])?,
            Surface::new(&self.tactile.tissue_object, up.clone(), up, pres)?,
        ])?)
    }

    /// The B-scan `(n_alines, depth)` of frame `frame` for a surface line at `h` (m) from
    /// the axis: speckle and noise from the seed and the frame index, no NURD.
    pub fn render(&self, h: f64, frame: usize) -> Result<Array2<f32>> {
        let radii = self.surface_radii(h);
        let k = frame % self.tissue_speckle.len();
        let img = self.scene.render_surface(
            &radii,
            &self.sheath_speckle,
            &self.tissue_speckle[k],
            self.config.seed ^ (frame as u64 * 7919),
        )?;
        Ok(img.image)
    }

    /// Per A-line, the maximum intensity beyond the sheath (a row of the en-face image).
    pub fn enface_row(&self, image: &Array2<f32>) -> Vec<f32> {
        let start = (SHEATH_RADIUS / self.scene.pixel_size_m()) as usize + 6;
        image.rows().into_iter().map(|row| row.iter().skip(start).fold(0.0f32, |m, &v| m.max(v))).collect()
    }

    /// The next frame index [`Plant::next_frame`] renders.
    pub fn frame(&self) -> usize {
        self.frame
    }

    /// Advances one frame period and renders its B-scan: what a closed-loop frame source
    /// delivers.
    pub fn next_frame(&mut self) -> Result<(PlantTruth, Array2<f32>)> {
        let truth = self.advance()?;
        let image = self.render(truth.surface_distance, self.frame)?;
        self.frame += 1;
        Ok((truth, image))
    }
}

/// The simulator; [`Simulator::run`] is the usual entry point, [`Simulator::step`] advances
/// one frame for programs that drive the loop themselves.
pub struct Simulator {
    plant: Plant,
    filter: TactileFilter,
    pending: Vec<Pending>,
}

impl Simulator {
    /// Sets up the robot, the phantom and the imaging for `config`.
    pub fn new(config: SimParams) -> Result<Self> {
        let plant = Plant::new(config)?;
        let g = plant.config.filter_gates;
        let filter = TactileFilter::new(g.0, g.1, &plant.tactile)?;
        Ok(Self { plant, filter, pending: Vec::new() })
    }

    /// The simulated world this simulator runs.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The tactile parameters of the simulated catheter (pixel size, field of view).
    pub fn tactile_params(&self) -> &TactileParams {
        &self.plant.tactile
    }

    /// Depth band (px) of the sheath's outer boundary in the simulated B-scans.
    pub fn sheath_band(&self) -> (usize, usize) {
        self.plant.sheath_band()
    }

    /// The classical segmentation set up for this simulated catheter: the OCT path search
    /// with the sheath searched in [`Simulator::sheath_band`] and a tissue step of 16 px per
    /// A-line (the surfaces `sheath` and `tissue`, what the default tactile reading needs).
    pub fn classical_encoder(&self) -> Result<oct_acenet::PathSearchEncoder> {
        self.plant.classical_encoder()
    }

    /// The platform displacements (m, lowest and highest) at which the controlled bending,
    /// within `[min_bending, max_bending]` (rad) and the other joints as at the start, can
    /// bring the sheath onto the tissue's surface (the slope along the arm translation
    /// aside). A motion beyond them cannot be followed by any controller.
    pub fn reach(&self, min_bending: f64, max_bending: f64) -> Result<(f64, f64)> {
        self.plant.reach(min_bending, max_bending)
    }

    /// Advances one frame: actuators and tissue move for one period, the B-scan is taken,
    /// segmented by `encoder` (or read from the true geometry when `None`), and `controller`
    /// issues the command that takes effect after the latency.
    pub fn step(
        &mut self,
        controller: &mut dyn ContactController,
        encoder: Option<&mut dyn SurfaceEncoder>,
    ) -> Result<(FrameLog, Option<KeptFrame>, Vec<f32>)> {
        let dt = 1.0 / self.plant.config.frame_rate;
        let sub = dt / self.plant.config.substeps as f64;
        let mut control_seconds = 0.0;
        let mut mode = self.plant.active.mode;
        for _ in 0..self.plant.config.substeps {
            let now = self.plant.time + sub;
            // A processed frame's command is computed when its processing ends, from the
            // robot state at that moment (Algorithm 1, step 12), and takes effect at once.
            while let Some(k) = self.pending.iter().position(|p| p.at <= now + 1e-12) {
                let p = self.pending.remove(k);
                let t1 = Instant::now();
                let robot = self.plant.robot_state()?;
                let command = controller.command(&p.estimate, &robot, dt)?;
                mode = command.mode;
                self.plant.apply(command, dt)?;
                control_seconds += t1.elapsed().as_secs_f64();
            }
            self.plant.advance_actuators(sub);
        }
        let truth = self.plant.truth()?;
        let frame = self.plant.frame;

        let t0 = Instant::now();
        let mut kept = None;
        let mut enface_row = vec![0.0f32; self.plant.config.image.0];
        let mut quality = None;
        let tactile = &self.plant.tactile;
        let perceived = match encoder {
            Some(enc) => {
                // An encoder without the objects the tactile reading needs would fail every
                // frame without a word: refuse it instead.
                let objects = enc.objects();
                for name in [&tactile.sheath_object, &tactile.tissue_object] {
                    if !objects.contains(name) {
                        return Err(Error::EncoderObjects { missing: name.clone(), objects });
                    }
                }
                let image = self.plant.render(truth.surface_distance, frame)?;
                enface_row = self.plant.enface_row(&image);
                match FrameView::try_from(&image).map_err(oct_acenet::Error::from).and_then(|f| enc.encode_scored(f)) {
                    Ok(scored) => {
                        let s = scored.surfaces;
                        quality = scored.quality.map(|q| q.score);
                        if self.plant.config.keep_frames.contains(&frame) {
                            kept = Some(KeptFrame { index: frame, image, surfaces: s.clone() });
                        }
                        // Below the quality floor the segmentation is not trusted.
                        if quality.is_some_and(|q| q < self.plant.config.min_quality) { None } else { Some(s) }
                    }
                    Err(_) => None,
                }
            }
            None => Some(self.plant.truth_surfaces(truth.surface_distance)?),
        };
        let perception_seconds = t0.elapsed().as_secs_f64();

        let t1 = Instant::now();
        let (estimate, measured) = match perceived.as_ref().map(|s| TactileState::from_surfaces(s, tactile)) {
            Some(Ok(m)) => {
                let mut e = self.filter.update(&m);
                e.confidence = quality.map_or(1.0, |q| f64::from(q).clamp(0.0, 1.0));
                (e, Some(m))
            }
            _ => (TactileEstimate::failed(), None),
        };
        self.pending.push(Pending { at: self.plant.time + self.plant.config.latency, estimate });
        control_seconds += t1.elapsed().as_secs_f64();

        let log = FrameLog::from_truth(&truth, measured.as_ref(), mode, control_seconds, perception_seconds, quality);
        self.plant.frame += 1;
        Ok((log, kept, enface_row))
    }

    /// Runs all frames of the configuration.
    pub fn run(
        mut self,
        controller: &mut dyn ContactController,
        mut encoder: Option<&mut dyn SurfaceEncoder>,
    ) -> Result<SimResult> {
        let n = self.plant.config.frames;
        let mut frames = Vec::with_capacity(n);
        let mut kept = Vec::new();
        let mut enface = Array2::<f32>::zeros((n, self.plant.config.image.0));
        for k in 0..n {
            let enc: Option<&mut dyn SurfaceEncoder> = match encoder.as_mut() {
                Some(e) => Some(&mut **e),
                None => None,
            };
            let (log, keep, row) = self.step(controller, enc)?;
            enface.row_mut(k).assign(&ndarray::Array1::from(row));
            frames.push(log);
            if let Some(kf) = keep {
                kept.push(kf);
            }
        }
        let t = &self.plant.tactile;
        let metrics = metrics(&frames, t.visible_fraction * t.field_of_view);
        Ok(SimResult { frames, enface, kept, metrics })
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
