//! Parameters of the catheter simulator, the named styles and the `random` style's
//! distributions (SI units: m, s, rad; intensities linear, the strongest specular
//! reflector about 1).

use crate::params::{Check, Checked};
use std::f64::consts::{PI, TAU};

use super::super::oct::Layer;
use super::super::{Rng, in_range, positive};
use super::motor::MotorNurd;
use crate::{Error, Result};

/// What the catheter looks at.
#[derive(Debug, Clone, PartialEq)]
pub enum SceneKind {
    /// A lumen (oesophagus, colon, airway, vessel): a tube of varying radius and
    /// cross-section with bends, folds, polyps and lesions, a layered wall with vessels and
    /// glands.
    Lumen,
    /// A tube phantom: a round or slightly elliptic tube of homogeneous scattering material
    /// (`wall.layers[0]`, its thickness the tube wall), eccentric to the probe.
    TubePhantom,
    /// A flat phantom: a plane of homogeneous material at `distance_m` from the probe axis,
    /// its normal at angle `normal_rad`; optional periodic marks (a ruler) with pitch
    /// `ruler_pitch_m` along the plane.
    FlatPhantom {
        /// Distance of the plane from the probe axis (m).
        distance_m: f64,
        /// Direction of the plane's normal, seen from the probe (rad).
        normal_rad: f64,
        /// Pitch of the ruler marks along the plane (m), if any.
        ruler_pitch_m: Option<f64>,
    },
}

/// The wall (or phantom material) and its features.
#[derive(Debug, Clone, PartialEq)]
pub struct WallParams {
    /// Mean lumen (or tube) radius (m).
    pub lumen_radius_m: f64,
    /// Relative variation of the radius along the pullback (period `radius_period_m`).
    pub radius_variation: f64,
    /// Period of that variation along the pullback (m).
    pub radius_period_m: f64,
    /// Amplitude of the non-circular cross-section (harmonics 2 - 4), relative to the radius.
    pub cross_section: f64,
    /// Distance of the lumen centre from the probe axis (m): the probe's eccentricity.
    pub eccentricity_m: f64,
    /// Direction of the lumen centre seen from the probe (rad).
    pub eccentricity_rad: f64,
    /// Amplitude of the lumen centreline's bends (m), with period `bend_period_m`.
    pub bend_amplitude_m: f64,
    /// Period of the bends along the pullback (m).
    pub bend_period_m: f64,
    /// Height of the mucosal folds, towards the probe (m).
    pub fold_amplitude_m: f64,
    /// Number of folds around the circumference.
    pub fold_count: u32,
    /// Polyps in a scene length.
    pub polyps: usize,
    /// Polyp height towards the probe (m).
    pub polyp_height_m: f64,
    /// Polyp radius (Gaussian sigma, m).
    pub polyp_width_m: f64,
    /// Lesions in a scene length: arcs where the mucosa / submucosa boundary vanishes.
    pub lesions: usize,
    /// Lesion half-width (rad) around the circumference.
    pub lesion_width_rad: f64,
    /// Mucosa, submucosa, muscularis propria (intima, media, adventitia for a vessel).
    pub layers: [Layer; 3],
    /// Backscatter and attenuation below the muscularis.
    pub deep: Layer,
    /// Relative variation of the layer thicknesses.
    pub thickness_variation: f64,
    /// How visible the layers are: 1 as given, 0 all layers at their mean backscatter.
    pub layer_contrast: f64,
    /// Vessels (3-D tubes in the submucosa) in a scene length.
    pub vessels: usize,
    /// Vessel radius range (m).
    pub vessel_radius_m: (f64, f64),
    /// Glands (small ellipsoids in the mucosa) in a scene length.
    pub glands: usize,
    /// Backscatter of the lumen content (flush, residual blood).
    pub lumen_backscatter: f64,
    /// Attenuation of the lumen content (1/m): a grey lumen dims with depth like tissue.
    pub lumen_mu_t: f64,
    /// Specular reflection of the tissue surface at normal incidence.
    pub surface_reflection: f64,
    /// A specular reflector under the first surface, `(distance below the surface along
    /// the beam m, reflection)`: the back wall of a phantom or a plate behind it, far
    /// brighter than the faint first layer above it (the first surface, not the strongest,
    /// is the tissue surface).
    pub buried_reflector: Option<(f64, f64)>,
    /// Length of the scene along the pullback (m); features repeat after it.
    pub scene_length_m: f64,
}

/// The sheath and what rotates inside it.
#[derive(Debug, Clone, PartialEq)]
pub struct SheathParams {
    /// Inner radius (m).
    pub inner_radius_m: f64,
    /// Wall thickness (m).
    pub thickness_m: f64,
    /// Offset of the sheath centre from the rotation axis (m).
    pub offset_m: f64,
    /// Volume backscatter of the sheath material (speckled).
    pub backscatter: f64,
    /// Specular reflection of each of its two surfaces.
    pub reflection: f64,
    /// Attenuation of the sheath material (1/m).
    pub mu_t: f64,
    /// Relative modulation of its backscatter around the circumference (fixed texture).
    pub texture: f64,
    /// Relative variation of its thickness around the circumference.
    pub irregularity: f64,
    /// Length along the sheath over which its texture changes (m): the texture at lens
    /// position `z` blends independent textures drawn every `texture_length_m`. 0: one
    /// texture along the whole sheath. Matters in an internal pullback, where the beam
    /// scans a different part of the fixed sheath as the lens moves.
    pub texture_length_m: f64,
    /// Reflections of the rotating optics inside the sheath `(radius m, intensity)`: they
    /// turn with the beam, so they stay at constant depth and are not distorted by NURD.
    pub reflections: Vec<(f64, f64)>,
    /// Speckled volume bands inside the catheter that turn with the beam, `(start radius
    /// m, end radius m, backscatter)`: the catheter / optics band next to the probe, a
    /// fluid-filled gap below the sheath. They stay at constant depth, like
    /// [`SheathParams::reflections`], and end inside the sheath's inner surface.
    pub inner_bands: Vec<(f64, f64, f64)>,
}

/// An optional guide wire beside the catheter: a bright reflection and a shadow behind it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuideWire {
    /// Distance of its centre from the rotation axis (m).
    pub offset_m: f64,
    /// Direction of its centre (rad).
    pub angle_rad: f64,
    /// Its radius (m).
    pub radius_m: f64,
    /// Specular reflection of its surface.
    pub reflection: f64,
}

/// Smooth tissue motion: breathing (radial and lateral) and a peristaltic wave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionParams {
    /// Radial breathing amplitude (m).
    pub radial_m: f64,
    /// Lateral breathing amplitude of the lumen centre (m).
    pub lateral_m: f64,
    /// Breathing frequency (Hz).
    pub frequency_hz: f64,
    /// Depth of a peristaltic contraction wave (m), 0 for none.
    pub peristalsis_m: f64,
    /// Speed of that wave along the pullback axis (m/s).
    pub peristalsis_speed_m_s: f64,
}

/// Optics and detection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpticsParams {
    /// A-line rate (Hz); one frame of `n` A-lines takes `n / rate` seconds.
    pub aline_rate_hz: f64,
    /// Radius of depth sample 0 (m).
    pub start_radius_m: f64,
    /// Radius covered by the depth axis (m): sample `d` lies at `start + d range / depth`.
    pub range_m: f64,
    /// Axial resolution (FWHM of the axial point-spread function, m).
    pub axial_res_m: f64,
    /// Lateral resolution: the speckle grain around the circumference (m).
    pub lateral_res_m: f64,
    /// Elevational resolution: the speckle grain along the pullback (m).
    pub elevational_res_m: f64,
    /// Radius of the focus (m).
    pub focus_radius_m: f64,
    /// Rayleigh range of the confocal profile (m).
    pub rayleigh_m: f64,
    /// Sensitivity roll-off over the whole depth range (dB).
    pub rolloff_db: f64,
    /// Mean power of the complex Gaussian detection noise (linear intensity).
    pub noise_floor: f64,
}

/// Intensity to display value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compression {
    /// `10 log10 I` over a dynamic range.
    Log,
    /// Linear intensity (usually with a gamma below 1).
    Linear,
}

/// The display mapping: compression, window, gamma, quantisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisplayParams {
    /// Log or linear.
    pub compression: Compression,
    /// Displayed range in dB above the window's low end (log), or the ratio of the window's
    /// top to the noise floor in dB (linear).
    pub dynamic_range_db: f64,
    /// Display value of the mean noise floor (log), in `[0, 0.5]`: 0.2 is a grey floor.
    pub floor_level: f64,
    /// Gamma applied to the value in `[0, 1]`.
    pub gamma: f64,
    /// Quantise to this many bits (8: an 8-bit console export), or none.
    pub bits: Option<u8>,
}

/// Acquisition artefacts, tied to the A-line index (not to the beam angle).
#[derive(Debug, Clone, PartialEq)]
pub struct ArtefactParams {
    /// Mean number of bright A-lines per frame.
    pub bright_alines: f64,
    /// Intensity gain of a bright A-line.
    pub bright_gain: f64,
    /// Mean number of vertical streaks per frame.
    pub streaks: f64,
    /// Largest streak width (A-lines).
    pub streak_width: usize,
    /// Streak intensity, in multiples of the noise floor.
    pub streak_level: f64,
    /// Ghost / mirror lines `(radius m, intensity)` at constant depth.
    pub ghost_lines: Vec<(f64, f64)>,
    /// Intensity of a DC line at depth sample 0 (0: none).
    pub dc_line: f64,
}

/// Everything the catheter simulator needs; see [`CatheterParams::from_style`].
#[derive(Debug, Clone, PartialEq)]
pub struct CatheterParams {
    /// Scene type.
    pub scene: SceneKind,
    /// Wall or phantom.
    pub wall: WallParams,
    /// Sheath and rotating optics.
    pub sheath: SheathParams,
    /// Optional guide wire.
    pub guide_wire: Option<GuideWire>,
    /// Tissue motion.
    pub motion: MotionParams,
    /// Optics and detection.
    pub optics: OpticsParams,
    /// Display mapping.
    pub display: DisplayParams,
    /// Artefacts.
    pub artefacts: ArtefactParams,
    /// NURD of the motor.
    pub nurd: MotorNurd,
    /// Pullback speed (m/s).
    pub pullback_speed_m_s: f64,
    /// Lens position at the first A-line (m).
    pub pullback_start_m: f64,
    /// Internal pullback: the lens moves inside a fixed sheath (the sheath's texture seen by
    /// the beam changes with the lens position); otherwise the sheath moves with the lens.
    pub internal_pullback: bool,
}

/// Named appearance styles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Style {
    /// Thin double-ring sheath, black floor, clear layers, no artefacts.
    Clean,
    /// Thick bright speckled sheath with catheter reflections, grey floor, wide contact arc,
    /// tissue leaving the view, faint layers, streaks, 8-bit.
    Clinical,
    /// A tube phantom of homogeneous material.
    Phantom,
    /// Every appearance parameter drawn from wide distributions (`docs/simulator.md`).
    Random,
    /// The traits measured on two real catheter frames, combined: a catheter band next to
    /// the probe and a dark gap, a thin bright eccentric sheath line, a grey lumen with
    /// low-contrast stand-off tissue, a contact arc with steep flanks and the far wall out
    /// of view; one seed in three a tube phantom whose faint first layer lies above a
    /// saturating reflector, with a grey band above the sheath. Held out of every training
    /// mixture ([`Style::ALL`] does not hold it): a look the shipped models never saw.
    Lab,
    /// The tissue system of [`Style::Lab`] alone (every seed a tissue frame): one catheter
    /// system with its scenes drawn per seed, to measure how a calibration or a fine-tune
    /// from one of its frames transfers to its other frames.
    LabTissue,
    /// The tube-phantom system of [`Style::Lab`] alone (every seed a phantom frame).
    LabPhantom,
}

impl Style {
    /// The styles the learned models train on, in the order the CLI lists them.
    pub const ALL: [Style; 4] = [Style::Random, Style::Phantom, Style::Clean, Style::Clinical];

    /// Every style: [`Style::ALL`] and the held-out [`Style::Lab`] with its two systems.
    pub const EVERY: [Style; 7] =
        [Style::Random, Style::Phantom, Style::Clean, Style::Clinical, Style::Lab, Style::LabTissue, Style::LabPhantom];

    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Style::Clean => "clean",
            Style::Clinical => "clinical",
            Style::Phantom => "phantom",
            Style::Random => "random",
            Style::Lab => "lab",
            Style::LabTissue => "lab-tissue",
            Style::LabPhantom => "lab-phantom",
        }
    }
}

impl std::str::FromStr for Style {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Style::EVERY.into_iter().find(|st| st.name() == s).ok_or_else(|| {
            let names: Vec<&str> = Style::EVERY.iter().map(|s| s.name()).collect();
            Error::param("style", s, format!("must be one of {}", names.join(", ")))
        })
    }
}

/// How much NURD the motor has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NurdLevel {
    /// Uniform rotation.
    None,
    /// [`MotorNurd::mild`].
    Mild,
    /// [`MotorNurd::strong`].
    Strong,
    /// [`MotorNurd::periodic_only`]: the strong wind-up harmonics without sticks.
    Periodic,
    /// [`MotorNurd::stick_slip`]: strong sticks and snaps without periodic wind-up.
    StickSlip,
}

impl std::str::FromStr for NurdLevel {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "none" => Ok(Self::None),
            "mild" => Ok(Self::Mild),
            "strong" => Ok(Self::Strong),
            "periodic" => Ok(Self::Periodic),
            "stick-slip" => Ok(Self::StickSlip),
            _ => Err(Error::param("nurd", s, "must be one of none, mild, strong, periodic, stick-slip")),
        }
    }
}

impl NurdLevel {
    /// The motor parameters for this level, drawn from `rng`.
    pub fn motor(self, rng: &mut Rng) -> MotorNurd {
        match self {
            Self::None => MotorNurd::none(),
            Self::Mild => MotorNurd::mild(rng),
            Self::Strong => MotorNurd::strong(rng),
            Self::Periodic => MotorNurd::periodic_only(rng),
            Self::StickSlip => MotorNurd::stick_slip(rng),
        }
    }

    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Mild => "mild",
            Self::Strong => "strong",
            Self::Periodic => "periodic",
            Self::StickSlip => "stick-slip",
        }
    }
}

const MM: f64 = 1e-3;
const UM: f64 = 1e-6;

fn layer(t_mm: f64, backscatter: f64, mu_per_mm: f64) -> Layer {
    Layer { thickness_m: t_mm * MM, backscatter, mu_t: mu_per_mm * 1e3 }
}

impl Default for CatheterParams {
    /// The `clean` style.
    fn default() -> Self {
        Self {
            scene: SceneKind::Lumen,
            wall: WallParams {
                lumen_radius_m: 1.3 * MM,
                radius_variation: 0.1,
                radius_period_m: 12.0 * MM,
                cross_section: 0.06,
                eccentricity_m: 0.3 * MM,
                eccentricity_rad: 0.8,
                bend_amplitude_m: 0.15 * MM,
                bend_period_m: 15.0 * MM,
                fold_amplitude_m: 0.12 * MM,
                fold_count: 9,
                polyps: 2,
                polyp_height_m: 0.3 * MM,
                polyp_width_m: 0.35 * MM,
                lesions: 1,
                lesion_width_rad: 0.5,
                layers: [layer(0.3, 0.04, 5.0), layer(0.35, 0.008, 3.0), layer(0.6, 0.03, 6.0)],
                deep: layer(1.0, 0.004, 6.0),
                thickness_variation: 0.2,
                layer_contrast: 1.0,
                vessels: 4,
                vessel_radius_m: (40.0 * UM, 100.0 * UM),
                glands: 6,
                lumen_backscatter: 0.0,
                lumen_mu_t: 0.0,
                surface_reflection: 0.05,
                buried_reflector: None,
                scene_length_m: 20.0 * MM,
            },
            sheath: SheathParams {
                inner_radius_m: 0.40 * MM,
                thickness_m: 0.05 * MM,
                offset_m: 0.0,
                backscatter: 0.002,
                reflection: 1.0,
                mu_t: 0.5e3,
                texture: 0.1,
                texture_length_m: 0.0,
                irregularity: 0.02,
                reflections: Vec::new(),
                inner_bands: Vec::new(),
            },
            guide_wire: None,
            motion: MotionParams {
                radial_m: 0.0,
                lateral_m: 0.0,
                frequency_hz: 0.3,
                peristalsis_m: 0.0,
                peristalsis_speed_m_s: 0.0,
            },
            optics: OpticsParams {
                aline_rate_hz: 50_000.0,
                start_radius_m: 0.0,
                range_m: 2.6 * MM,
                axial_res_m: 8.0 * UM,
                lateral_res_m: 18.0 * UM,
                elevational_res_m: 20.0 * UM,
                focus_radius_m: 1.2 * MM,
                rayleigh_m: 1.5 * MM,
                rolloff_db: 4.0,
                noise_floor: 3e-5,
            },
            display: DisplayParams {
                compression: Compression::Log,
                dynamic_range_db: 48.0,
                floor_level: 0.03,
                gamma: 1.0,
                bits: None,
            },
            artefacts: ArtefactParams {
                bright_alines: 0.0,
                bright_gain: 4.0,
                streaks: 0.0,
                streak_width: 4,
                streak_level: 20.0,
                ghost_lines: Vec::new(),
                dc_line: 0.0,
            },
            nurd: MotorNurd::none(),
            pullback_speed_m_s: 0.0,
            pullback_start_m: 0.0,
            internal_pullback: false,
        }
    }
}

fn log_uniform(rng: &mut Rng, lo: f64, hi: f64) -> f64 {
    (rng.range(lo.ln(), hi.ln())).exp()
}

impl CatheterParams {
    /// Parameters for `style` with NURD `nurd`, drawn from `seed`. The style's draws, the
    /// NURD's and the scene's use separate streams of the seed, so the same seed with
    /// another NURD level gives the same scene and appearance.
    ///
    /// ```
    /// use oct_core::synth::catheter::{CatheterParams, NurdLevel, SceneKind, Style};
    /// let p = CatheterParams::from_style(Style::Phantom, NurdLevel::None, 1)?;
    /// assert_eq!(p.scene, SceneKind::TubePhantom);
    /// # Ok::<(), oct_core::Error>(())
    /// ```
    pub fn from_style(style: Style, nurd: NurdLevel, seed: u64) -> Result<Self> {
        let mut rng = Rng::derive(seed, 0xC0FF_EE01);
        let mut p = match style {
            Style::Clean => Self::default(),
            Style::Clinical => Self::clinical(),
            Style::Phantom => Self::phantom(),
            Style::Random => Self::random(&mut rng),
            Style::Lab => Self::lab(&mut rng),
            Style::LabTissue => Self::lab_system(&mut rng, false),
            Style::LabPhantom => Self::lab_system(&mut rng, true),
        };
        p.nurd = nurd.motor(&mut Rng::derive(seed, 0xC0FF_EE02));
        p.check()?;
        Ok(p)
    }

    /// The same catheter in an internal pullback: the sheath stays fixed while the lens
    /// moves inside it at `speed_m_s`, and the sheath's texture changes over
    /// `texture_length_m` along its length, so the sheath the beam sees changes with the lens
    /// position (thesis sec. 2.5).
    ///
    /// ```
    /// use oct_core::synth::catheter::{CatheterParams, NurdLevel, Style};
    /// let p = CatheterParams::from_style(Style::Clinical, NurdLevel::Strong, 3)?.internal_pullback(2e-3, 1.5e-3);
    /// assert!(p.internal_pullback && p.sheath.texture_length_m == 1.5e-3);
    /// p.check()?;
    /// # Ok::<(), oct_core::Error>(())
    /// ```
    pub fn internal_pullback(mut self, speed_m_s: f64, texture_length_m: f64) -> Self {
        self.internal_pullback = true;
        self.pullback_speed_m_s = speed_m_s;
        self.sheath.texture_length_m = texture_length_m;
        self
    }

    /// A reference recording with this catheter (sheath, optics, display, motor and its
    /// NURD, pullback) against a ruler: a flat plate at `distance_m` from the rotation axis,
    /// its normal at `normal_rad`, with periodic marks of pitch `pitch_m` on its surface. No
    /// tissue motion, guide wire or artefact lines. Pair it with
    /// [`CatheterSim::with_sheath_seed`](super::CatheterSim::with_sheath_seed) to record the
    /// sheath a later scan sees.
    pub fn ruler_recording(&self, distance_m: f64, normal_rad: f64, pitch_m: f64) -> Self {
        let mut p = self.clone();
        p.scene = SceneKind::FlatPhantom { distance_m, normal_rad, ruler_pitch_m: Some(pitch_m) };
        p.wall.layers[0] = layer(1.0, 0.03, 2.0);
        p.wall.surface_reflection = 0.05;
        p.wall.lumen_backscatter = 0.0;
        p.guide_wire = None;
        p.motion = MotionParams {
            radial_m: 0.0,
            lateral_m: 0.0,
            frequency_hz: 0.5,
            peristalsis_m: 0.0,
            peristalsis_speed_m_s: 0.0,
        };
        p.artefacts.bright_alines = 0.0;
        p.artefacts.streaks = 0.0;
        p.artefacts.ghost_lines.clear();
        p
    }

    /// The `clinical` style.
    pub fn clinical() -> Self {
        let mut p = Self::default();
        p.wall.lumen_radius_m = 2.0 * MM;
        p.wall.eccentricity_m = 1.45 * MM;
        p.wall.eccentricity_rad = 2.0;
        p.wall.fold_amplitude_m = 0.08 * MM;
        p.wall.layer_contrast = 0.25;
        p.wall.layers = [layer(0.35, 0.05, 4.0), layer(0.4, 0.02, 3.0), layer(0.7, 0.03, 5.0)];
        p.wall.surface_reflection = 0.02;
        p.sheath = SheathParams {
            inner_radius_m: 0.45 * MM,
            thickness_m: 0.15 * MM,
            offset_m: 0.01 * MM,
            backscatter: 0.15,
            reflection: 0.1,
            mu_t: 1.5e3,
            texture: 0.4,
            texture_length_m: 0.0,
            irregularity: 0.03,
            reflections: vec![(0.18 * MM, 0.01), (0.30 * MM, 0.004)],
            inner_bands: Vec::new(),
        };
        p.optics.start_radius_m = 0.1 * MM;
        p.optics.range_m = 2.8 * MM;
        p.optics.noise_floor = 1e-4;
        p.display = DisplayParams {
            compression: Compression::Log,
            dynamic_range_db: 36.0,
            floor_level: 0.2,
            gamma: 1.0,
            bits: Some(8),
        };
        p.artefacts = ArtefactParams {
            bright_alines: 0.5,
            bright_gain: 4.0,
            streaks: 1.0,
            streak_width: 4,
            streak_level: 30.0,
            ghost_lines: vec![(1.6 * MM, 0.002)],
            dc_line: 0.0,
        };
        p
    }

    /// The `phantom` style: a tube phantom.
    pub fn phantom() -> Self {
        let mut p = Self { scene: SceneKind::TubePhantom, ..Self::default() };
        p.wall.lumen_radius_m = 1.4 * MM;
        p.wall.eccentricity_m = 0.45 * MM;
        p.wall.cross_section = 0.02;
        p.wall.radius_variation = 0.0;
        p.wall.bend_amplitude_m = 0.0;
        p.wall.layers[0] = layer(1.5, 0.03, 2.5);
        p.wall.surface_reflection = 0.1;
        p.sheath.thickness_m = 0.08 * MM;
        p.sheath.backscatter = 0.02;
        p.sheath.reflection = 0.5;
        p.optics.noise_floor = 5e-5;
        p.display.floor_level = 0.1;
        p.display.dynamic_range_db = 42.0;
        p.display.bits = Some(8);
        p
    }

    /// The `random` style: every appearance parameter drawn from the wide distributions of
    /// `docs/simulator.md`.
    pub fn random(rng: &mut Rng) -> Self {
        let mut p = Self::default();
        let u = rng.uniform();
        // Sheath and optics first: the scene is placed around them.
        let inner = rng.range(0.30, 0.60) * MM;
        let thick = log_uniform(rng, 0.03, 0.20) * MM;
        let n_refl = rng.below(4);
        p.sheath = SheathParams {
            inner_radius_m: inner,
            thickness_m: thick,
            offset_m: rng.range(0.0, 0.04) * MM,
            backscatter: log_uniform(rng, 0.001, 0.3),
            reflection: log_uniform(rng, 0.01, 2.0),
            mu_t: rng.range(0.2, 3.0) * 1e3,
            texture: rng.range(0.0, 0.8),
            texture_length_m: 0.0,
            irregularity: rng.range(0.0, 0.12),
            reflections: (0..n_refl).map(|_| (rng.range(0.05, 0.9) * inner, log_uniform(rng, 1e-3, 0.3))).collect(),
            inner_bands: Vec::new(),
        };
        let outer = inner + thick;
        p.optics = OpticsParams {
            aline_rate_hz: rng.range(20_000.0, 200_000.0),
            start_radius_m: rng.range(0.0, 0.7) * inner,
            range_m: rng.range(2.0, 5.0) * MM,
            axial_res_m: rng.range(5.0, 15.0) * UM,
            lateral_res_m: rng.range(10.0, 40.0) * UM,
            elevational_res_m: rng.range(10.0, 50.0) * UM,
            focus_radius_m: rng.range(0.5, 3.0) * MM,
            rayleigh_m: rng.range(0.3, 3.0) * MM,
            rolloff_db: rng.range(0.0, 15.0),
            noise_floor: 10f64.powf(rng.range(-5.5, -3.5)),
        };
        let reach = p.optics.start_radius_m + p.optics.range_m;
        // Geometry: the near wall anywhere from pressed 0.3 mm into the sheath to mid-range,
        // the far wall possibly beyond the range (tissue leaving the view).
        let radius = rng.range(outer + 0.2 * MM, 1.3 * reach);
        let near = rng.range(outer - 0.3 * MM, (outer + 0.5 * reach).min(radius - 0.05 * MM));
        p.wall.lumen_radius_m = radius;
        p.wall.eccentricity_m = (radius - near).clamp(0.0, radius - 0.05 * MM);
        p.wall.eccentricity_rad = rng.range(0.0, TAU);
        p.wall.radius_variation = rng.range(0.0, 0.25);
        p.wall.radius_period_m = rng.range(5.0, 30.0) * MM;
        p.wall.cross_section = rng.range(0.0, 0.15);
        p.wall.bend_amplitude_m = rng.range(0.0, 0.4) * MM;
        p.wall.bend_period_m = rng.range(8.0, 40.0) * MM;
        p.wall.fold_amplitude_m = rng.range(0.0, 0.3) * MM;
        p.wall.fold_count = 4 + rng.below(21) as u32;
        p.wall.polyps = rng.below(4);
        p.wall.polyp_height_m = rng.range(0.1, 0.6) * MM;
        p.wall.polyp_width_m = rng.range(0.15, 0.6) * MM;
        p.wall.lesions = rng.below(3);
        p.wall.lesion_width_rad = rng.range(0.2, 1.2);
        let mb = log_uniform(rng, 0.005, 0.1);
        p.wall.layers = [
            Layer { thickness_m: rng.range(0.1, 0.5) * MM, backscatter: mb, mu_t: rng.range(2.0, 10.0) * 1e3 },
            Layer {
                thickness_m: rng.range(0.1, 0.6) * MM,
                backscatter: mb * rng.range(0.1, 1.2),
                mu_t: rng.range(1.0, 8.0) * 1e3,
            },
            Layer {
                thickness_m: rng.range(0.3, 1.0) * MM,
                backscatter: mb * rng.range(0.3, 1.5),
                mu_t: rng.range(2.0, 10.0) * 1e3,
            },
        ];
        p.wall.deep = Layer { thickness_m: 1.0 * MM, backscatter: mb * rng.range(0.05, 0.5), mu_t: 6e3 };
        p.wall.thickness_variation = rng.range(0.0, 0.4);
        p.wall.layer_contrast = rng.range(0.05, 1.0);
        p.wall.vessels = rng.below(9);
        p.wall.glands = rng.below(21);
        p.wall.lumen_backscatter = if rng.uniform() < 0.3 { log_uniform(rng, 1e-5, 1e-3) } else { 0.0 };
        p.wall.surface_reflection = log_uniform(rng, 1e-3, 0.2);
        p.scene = if u < 0.7 {
            SceneKind::Lumen
        } else if u < 0.85 {
            p.wall.layers[0].thickness_m = rng.range(0.8, 3.0) * MM;
            p.wall.layers[0].mu_t = rng.range(0.5, 6.0) * 1e3;
            SceneKind::TubePhantom
        } else {
            p.wall.layers[0].thickness_m = rng.range(0.8, 3.0) * MM;
            p.wall.layers[0].mu_t = rng.range(0.5, 6.0) * 1e3;
            SceneKind::FlatPhantom {
                distance_m: rng.range(outer - 0.2 * MM, outer + 0.4 * reach),
                normal_rad: rng.range(0.0, TAU),
                ruler_pitch_m: (rng.uniform() < 0.3).then(|| rng.range(0.1, 0.5) * MM),
            }
        };
        p.guide_wire = (rng.uniform() < 0.3).then(|| {
            let r = rng.range(0.06, 0.2) * MM;
            GuideWire {
                offset_m: outer + r + rng.range(0.0, 0.2) * MM,
                angle_rad: rng.range(0.0, TAU),
                radius_m: r,
                reflection: log_uniform(rng, 0.1, 3.0),
            }
        });
        p.motion = MotionParams {
            radial_m: rng.range(0.0, 0.1) * MM,
            lateral_m: rng.range(0.0, 0.15) * MM,
            frequency_hz: rng.range(0.2, 1.5),
            peristalsis_m: if rng.uniform() < 0.2 { rng.range(0.05, 0.3) * MM } else { 0.0 },
            peristalsis_speed_m_s: rng.range(-20.0, 20.0) * MM,
        };
        let log = rng.uniform() < 0.85;
        p.display = DisplayParams {
            compression: if log { Compression::Log } else { Compression::Linear },
            dynamic_range_db: rng.range(25.0, 55.0),
            floor_level: rng.range(0.0, 0.3),
            gamma: if log { rng.range(0.6, 1.5) } else { rng.range(0.25, 0.6) },
            bits: (rng.uniform() < 0.7).then_some(8),
        };
        p.artefacts = ArtefactParams {
            bright_alines: rng.range(0.0, 2.0),
            bright_gain: rng.range(2.0, 10.0),
            streaks: rng.range(0.0, 2.0),
            streak_width: 1 + rng.below(6),
            streak_level: log_uniform(rng, 3.0, 100.0),
            ghost_lines: (0..rng.below(3)).map(|_| (rng.range(0.0, reach), log_uniform(rng, 1e-4, 1e-2))).collect(),
            dc_line: if rng.uniform() < 0.3 { log_uniform(rng, 1e-3, 0.1) } else { 0.0 },
        };
        p
    }

    /// These parameters with the traits of real catheter frames (`docs/simulator.md`,
    /// "Real-frame traits") drawn from `rng`, each with its own probability: an eccentric
    /// sheath (35 %), a catheter band next to the probe with a grey gap (40 %), a grey
    /// lumen (25 %) and a saturating reflector under the first surface (20 %). The
    /// `random` style does not draw them (its frames, and every number measured on them,
    /// stay as they were); `CatheterParams::random(rng).with_real_frame_traits(rng)` does.
    pub fn with_real_frame_traits(mut self, rng: &mut Rng) -> Self {
        let mucosa_backscatter = self.wall.layers[0].backscatter;
        let nf = self.optics.noise_floor;
        // An eccentric sheath: its depth varies by up to 60 % of its radius around a turn.
        if rng.uniform() < 0.35 {
            self.sheath.offset_m = rng.range(0.1, 0.35) * self.sheath.inner_radius_m;
        }
        // A catheter / optics band next to the probe, and a grey fluid gap below it.
        let inside = self.sheath.inner_radius_m - self.sheath.offset_m;
        let start = self.optics.start_radius_m;
        let (u_band, u_gap) = (rng.uniform(), rng.uniform());
        if u_band < 0.4 && inside > start + 0.05 * MM {
            let span = inside - start;
            let a = start + rng.range(0.0, 0.15) * span;
            let b = (a + rng.range(0.05, 0.3) * span).min(start + 0.9 * span);
            self.sheath.inner_bands.push((a, b, nf * log_uniform(rng, 3.0, 100.0)));
            if u_gap < 0.5 {
                self.sheath.inner_bands.push((b, start + 0.98 * span, nf * log_uniform(rng, 0.3, 5.0)));
            }
        }
        // A grey lumen: stand-off tissue barely brighter than the lumen above it.
        if rng.uniform() < 0.25 {
            self.wall.lumen_backscatter = mucosa_backscatter * rng.range(0.3, 0.9);
            self.wall.lumen_mu_t = rng.range(0.5, 3.0) * 1e3;
        }
        // The first surface is faint, a saturating reflector lies under it.
        if rng.uniform() < 0.2 {
            self.wall.buried_reflector = Some((rng.range(0.1, 0.4) * self.optics.range_m, log_uniform(rng, 0.3, 10.0)));
        }
        self
    }

    /// The `lab` style ([`Style::Lab`]): the traits of two real catheter frames, with the
    /// geometry drawn from `rng` (one draw in three a tube phantom).
    pub fn lab(rng: &mut Rng) -> Self {
        let phantom = rng.uniform() < 1.0 / 3.0;
        Self::lab_system(rng, phantom)
    }

    /// One of the two systems of [`Self::lab`]: the tube phantom or the tissue frame, with
    /// the geometry drawn from `rng`.
    pub fn lab_system(rng: &mut Rng, phantom: bool) -> Self {
        let mut p = Self::default();
        p.optics.start_radius_m = 0.0;
        p.optics.range_m = rng.range(2.6, 3.0) * MM;
        p.optics.axial_res_m = 7.0 * UM;
        p.optics.focus_radius_m = rng.range(0.4, 0.7) * MM;
        p.optics.rayleigh_m = rng.range(1.0, 1.6) * MM;
        p.optics.rolloff_db = 6.0;
        p.optics.noise_floor = 1e-4;
        let nf = p.optics.noise_floor;
        // A thin bright sheath line at 8 - 16 % of the depth, eccentric to the probe.
        let inner = rng.range(0.26, 0.32) * MM;
        p.sheath = SheathParams {
            inner_radius_m: inner,
            thickness_m: rng.range(0.012, 0.02) * MM,
            offset_m: rng.range(0.25, 0.4) * inner,
            backscatter: 20.0 * nf,
            reflection: rng.range(0.012, 0.03),
            mu_t: 1.0e3,
            texture: 0.2,
            texture_length_m: 0.0,
            irregularity: 0.02,
            reflections: Vec::new(),
            inner_bands: Vec::new(),
        };
        let inside = inner - p.sheath.offset_m;
        let r = p.optics.range_m;
        if phantom {
            // A flat grey band above the sheath; a dark floor.
            p.sheath.inner_bands.push((0.01 * r, 0.97 * inside, 8.0 * nf));
            p.scene = SceneKind::TubePhantom;
            p.wall.lumen_radius_m = rng.range(1.0, 1.3) * MM;
            p.wall.eccentricity_m = p.wall.lumen_radius_m - rng.range(0.5, 0.9) * MM;
            p.wall.cross_section = 0.03;
            p.wall.radius_variation = 0.0;
            p.wall.bend_amplitude_m = 0.0;
            // A faint speckled first layer, a saturating reflector about 0.5 mm under it.
            p.wall.layers[0] = layer(1.5, 6.0 * nf, 0.5);
            p.wall.surface_reflection = 0.0;
            p.wall.buried_reflector = Some((rng.range(0.4, 0.6) * MM, rng.range(2.0, 6.0)));
            p.wall.lumen_backscatter = 0.0;
            p.display.floor_level = rng.range(0.03, 0.06);
        } else {
            // The catheter band at 1 - 3 % of the depth, a grey gap below it.
            p.sheath.inner_bands.push((0.01 * r, 0.03 * r, 60.0 * nf));
            p.sheath.inner_bands.push((0.03 * r, 0.97 * inside, 3.0 * nf));
            // A lumen pressed onto the sheath on one side, its far wall out of view.
            let radius = rng.range(1.4, 1.9) * MM;
            let near = inner + p.sheath.thickness_m - rng.range(0.02, 0.12) * MM;
            p.wall.lumen_radius_m = radius;
            p.wall.eccentricity_m = radius - near;
            p.wall.fold_amplitude_m = rng.range(0.03, 0.1) * MM;
            p.wall.polyps = 1;
            p.wall.layer_contrast = 0.3;
            let mb = 40.0 * nf;
            p.wall.layers = [layer(0.35, mb, 4.0), layer(0.4, 0.5 * mb, 3.0), layer(0.7, 0.7 * mb, 5.0)];
            p.wall.deep = layer(1.0, 0.2 * mb, 6.0);
            // A grey lumen: stand-off tissue barely brighter than the lumen above it.
            p.wall.lumen_backscatter = rng.range(0.4, 0.6) * mb;
            p.wall.lumen_mu_t = rng.range(1.0, 2.0) * 1e3;
            p.wall.surface_reflection = 0.002;
            p.display.floor_level = rng.range(0.08, 0.13);
        }
        p.wall.eccentricity_rad = rng.range(0.0, TAU);
        p.display.compression = Compression::Log;
        p.display.dynamic_range_db = rng.range(38.0, 44.0);
        p.display.bits = Some(8);
        p.artefacts.bright_alines = 0.3;
        p
    }

    /// Checks every parameter (ranges that keep the simulation physical and its cost
    /// bounded).
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(self.clone())
    }
}

impl Check for CatheterParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        let w = &self.wall;
        let range = in_range;
        range("wall.lumen_radius_m", w.lumen_radius_m, 0.05 * MM, 50.0 * MM)?;
        range("wall.radius_variation", w.radius_variation, 0.0, 0.5)?;
        range("wall.radius_period_m", w.radius_period_m, 0.1 * MM, 10.0)?;
        range("wall.cross_section", w.cross_section, 0.0, 0.3)?;
        range("wall.eccentricity_m", w.eccentricity_m, 0.0, 50.0 * MM)?;
        range("wall.eccentricity_rad", w.eccentricity_rad, -1e3, 1e3)?;
        range("wall.bend_amplitude_m", w.bend_amplitude_m, 0.0, 10.0 * MM)?;
        range("wall.bend_period_m", w.bend_period_m, 0.1 * MM, 10.0)?;
        range("wall.fold_amplitude_m", w.fold_amplitude_m, 0.0, 0.5 * w.lumen_radius_m)?;
        range("wall.fold_count", w.fold_count as f64, 1.0, 64.0)?;
        range("wall.polyps", w.polyps as f64, 0.0, 1000.0)?;
        range("wall.polyp_height_m", w.polyp_height_m, 0.0, 0.9 * w.lumen_radius_m)?;
        range("wall.polyp_width_m", w.polyp_width_m, 1.0 * UM, 10.0 * MM)?;
        range("wall.lesions", w.lesions as f64, 0.0, 1000.0)?;
        range("wall.lesion_width_rad", w.lesion_width_rad, 0.0, PI)?;
        for (i, l) in w.layers.iter().chain(std::iter::once(&w.deep)).enumerate() {
            let name = ["wall.layers[0]", "wall.layers[1]", "wall.layers[2]", "wall.deep"][i];
            positive(name, l.thickness_m).map_err(|_| Error::param(name, l.thickness_m, "thickness must be > 0"))?;
            range(name, l.thickness_m, 0.0, 50.0 * MM)?;
            range(name, l.backscatter, 0.0, 10.0)?;
            range(name, l.mu_t, 0.0, 1e6)?;
        }
        range("wall.thickness_variation", w.thickness_variation, 0.0, 0.9)?;
        range("wall.layer_contrast", w.layer_contrast, 0.0, 1.0)?;
        range("wall.vessels", w.vessels as f64, 0.0, 1000.0)?;
        range("wall.glands", w.glands as f64, 0.0, 10_000.0)?;
        range("wall.vessel_radius_m.0", w.vessel_radius_m.0, 1.0 * UM, 5.0 * MM)?;
        range("wall.vessel_radius_m.1", w.vessel_radius_m.1, w.vessel_radius_m.0, 5.0 * MM)?;
        range("wall.lumen_backscatter", w.lumen_backscatter, 0.0, 10.0)?;
        range("wall.lumen_mu_t", w.lumen_mu_t, 0.0, 1e5)?;
        range("wall.surface_reflection", w.surface_reflection, 0.0, 100.0)?;
        if let Some((d, r)) = w.buried_reflector {
            range("wall.buried_reflector distance", d, 1.0 * UM, 50.0 * MM)?;
            range("wall.buried_reflector reflection", r, 0.0, 100.0)?;
        }
        range("wall.scene_length_m", w.scene_length_m, 1.0 * MM, 10.0)?;
        if let SceneKind::FlatPhantom { distance_m, normal_rad, ruler_pitch_m } = &self.scene {
            range("scene.distance_m", *distance_m, 0.0, 50.0 * MM)?;
            range("scene.normal_rad", *normal_rad, -1e3, 1e3)?;
            if let Some(pitch) = ruler_pitch_m {
                range("scene.ruler_pitch_m", *pitch, 10.0 * UM, 50.0 * MM)?;
            }
        }
        let s = &self.sheath;
        range("sheath.inner_radius_m", s.inner_radius_m, 10.0 * UM, 10.0 * MM)?;
        range("sheath.thickness_m", s.thickness_m, 1.0 * UM, 5.0 * MM)?;
        range("sheath.offset_m", s.offset_m, 0.0, 0.5 * s.inner_radius_m)?;
        range("sheath.backscatter", s.backscatter, 0.0, 10.0)?;
        range("sheath.reflection", s.reflection, 0.0, 100.0)?;
        range("sheath.mu_t", s.mu_t, 0.0, 1e6)?;
        range("sheath.texture", s.texture, 0.0, 1.0)?;
        if s.texture_length_m != 0.0 {
            range("sheath.texture_length_m", s.texture_length_m, 10.0 * UM, 10.0)?;
        }
        range("sheath.irregularity", s.irregularity, 0.0, 0.5)?;
        if s.reflections.len() > 16 {
            return Err(Error::param("sheath.reflections", s.reflections.len(), "at most 16 lines"));
        }
        for &(r, a) in &s.reflections {
            range("sheath.reflections radius", r, 0.0, s.inner_radius_m)?;
            range("sheath.reflections intensity", a, 0.0, 100.0)?;
        }
        if s.inner_bands.len() > 16 {
            return Err(Error::param("sheath.inner_bands", s.inner_bands.len(), "at most 16 bands"));
        }
        for &(a, b, beta) in &s.inner_bands {
            range("sheath.inner_bands start", a, 0.0, s.inner_radius_m - s.offset_m)?;
            range("sheath.inner_bands end", b, a, s.inner_radius_m - s.offset_m)?;
            range("sheath.inner_bands backscatter", beta, 0.0, 10.0)?;
        }
        if let Some(g) = &self.guide_wire {
            range("guide_wire.radius_m", g.radius_m, 1.0 * UM, 2.0 * MM)?;
            range("guide_wire.offset_m", g.offset_m, s.inner_radius_m + s.thickness_m + g.radius_m, 50.0 * MM)?;
            range("guide_wire.angle_rad", g.angle_rad, -1e3, 1e3)?;
            range("guide_wire.reflection", g.reflection, 0.0, 100.0)?;
        }
        let m = &self.motion;
        range("motion.radial_m", m.radial_m, 0.0, 0.5 * w.lumen_radius_m)?;
        range("motion.lateral_m", m.lateral_m, 0.0, 10.0 * MM)?;
        range("motion.frequency_hz", m.frequency_hz, 0.0, 100.0)?;
        range("motion.peristalsis_m", m.peristalsis_m, 0.0, 0.5 * w.lumen_radius_m)?;
        range("motion.peristalsis_speed_m_s", m.peristalsis_speed_m_s, -1.0, 1.0)?;
        let o = &self.optics;
        range("optics.aline_rate_hz", o.aline_rate_hz, 100.0, 1e7)?;
        range("optics.start_radius_m", o.start_radius_m, 0.0, 10.0 * MM)?;
        range("optics.range_m", o.range_m, 0.1 * MM, 50.0 * MM)?;
        range("optics.axial_res_m", o.axial_res_m, 0.5 * UM, 1.0 * MM)?;
        range("optics.lateral_res_m", o.lateral_res_m, 0.5 * UM, 1.0 * MM)?;
        range("optics.elevational_res_m", o.elevational_res_m, 0.5 * UM, 1.0 * MM)?;
        range("optics.focus_radius_m", o.focus_radius_m, 0.0, 100.0 * MM)?;
        range("optics.rayleigh_m", o.rayleigh_m, 1.0 * UM, 10.0)?;
        range("optics.rolloff_db", o.rolloff_db, 0.0, 60.0)?;
        range("optics.noise_floor", o.noise_floor, 1e-12, 1.0)?;
        let d = &self.display;
        range("display.dynamic_range_db", d.dynamic_range_db, 1.0, 150.0)?;
        range("display.floor_level", d.floor_level, 0.0, 0.5)?;
        range("display.gamma", d.gamma, 0.05, 5.0)?;
        if let Some(b) = d.bits
            && !(1..=16).contains(&b)
        {
            return Err(Error::param("display.bits", b, "must be in 1..=16"));
        }
        let a = &self.artefacts;
        range("artefacts.bright_alines", a.bright_alines, 0.0, 1000.0)?;
        range("artefacts.bright_gain", a.bright_gain, 0.0, 1e4)?;
        range("artefacts.streaks", a.streaks, 0.0, 1000.0)?;
        range("artefacts.streak_width", a.streak_width as f64, 1.0, 256.0)?;
        range("artefacts.streak_level", a.streak_level, 0.0, 1e8)?;
        if a.ghost_lines.len() > 16 {
            return Err(Error::param("artefacts.ghost_lines", a.ghost_lines.len(), "at most 16 lines"));
        }
        for &(r, v) in &a.ghost_lines {
            range("artefacts.ghost_lines radius", r, 0.0, 100.0 * MM)?;
            range("artefacts.ghost_lines intensity", v, 0.0, 100.0)?;
        }
        range("artefacts.dc_line", a.dc_line, 0.0, 100.0)?;
        self.nurd.check()?;
        range("pullback_speed_m_s", self.pullback_speed_m_s, -1.0, 1.0)?;
        range("pullback_start_m", self.pullback_start_m, -10.0, 10.0)?;
        Ok(())
    }
}
