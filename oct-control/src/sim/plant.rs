//! The plant: tissue motion, the endoscope and its arm, contact, actuator limits and
//! latency, and the B-scan it shows.

use super::SimParams;
use crate::error::{Result, param};
pub use crate::robot::Drive;
use crate::robot::{Command, ControlMode, RobotState};
use crate::scan::ScanTranslation;
use crate::tactile::TactileParams;
use ndarray::Array2;
use oct_core::params::Checked;
use oct_core::synth::{OctParams, OctScene, ScattererField};
use oct_core::{Surface, SurfaceSet};
use oct_robot_kinematics::contact::{ContactModel, ContactParams, SHEATH_FIELD_OF_VIEW, SHEATH_RADIUS};
use oct_robot_kinematics::serial::joint;
use oct_robot_kinematics::{ArmMount, ArmParams, ContinuumModel, EndoscopeParams, EndoscopeWithArm};
use std::f64::consts::{PI, TAU};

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
/// [`Simulator`](super::Simulator) runs a controller against it with a fixed latency; the live pipeline
/// (`oct-pipeline`) drives it as a robot and a frame source.
///
/// Time advances only through [`Plant::advance`]; a command set by [`Plant::apply`] moves
/// the controlled joint towards its target at its speed from then on.
pub struct Plant {
    pub(super) config: Checked<SimParams>,
    pub(super) robot: EndoscopeWithArm,
    pub(super) contact: ContactModel,
    pub(super) scene: OctScene,
    pub(super) sheath_speckle: Array2<f32>,
    pub(super) tissue_speckle: Vec<Array2<f32>>,
    pub(super) tactile: TactileParams,
    pub(super) q: Vec<f64>,
    pub(super) x_center: f64,
    pub(super) z_ref: f64,
    pub(super) time: f64,
    pub(super) frame: usize,
    pub(super) active: Command,
    pub(super) translation_target: f64,
    pub(super) scan: Option<ScanTranslation>,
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

    /// See [`Simulator::reach`](super::Simulator::reach).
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

    pub(super) fn controlled_joint(&self) -> usize {
        match self.config.drive {
            Drive::Arm => joint::BETA_A,
            Drive::Endoscope => joint::BETA_E,
        }
    }

    /// Axial compliance of the probe at the current configuration (m/N, `|c_x|`).
    pub(super) fn axial_compliance(&self) -> Result<f64> {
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
    pub(super) fn physics(&self) -> Result<(f64, f64, oct_robot_kinematics::contact::ContactState)> {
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
    pub(super) fn surface_radii(&self, h: f64) -> Vec<f64> {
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
