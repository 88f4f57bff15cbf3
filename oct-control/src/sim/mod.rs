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
use std::f64::consts::TAU;
use std::time::Instant;

use ndarray::Array2;
use oct_acenet::SurfaceEncoder;
use oct_core::FrameView;
use oct_robot_kinematics::contact::{ContactParams, SHEATH_FIELD_OF_VIEW, SHEATH_RADIUS};

use crate::controller::ContactController;
use crate::error::{Error, Result, param};
pub use crate::robot::Drive;
use crate::scan::ScanParams;
use crate::tactile::{TactileEstimate, TactileFilter, TactileParams, TactileState};

mod plant;
mod results;

pub use plant::{Plant, PlantTruth};
pub use results::*;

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

struct Pending {
    at: f64,
    estimate: TactileEstimate,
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
