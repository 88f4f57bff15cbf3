//! Training and evaluation samples: generated OCT and IVUS scenes with their true surfaces,
//! augmentation, and resampling between a frame's native size and the network's.

use ndarray::Array2;
use oct_core::synth::catheter::{CatheterParams, CatheterSim, NurdLevel, Style};
use oct_core::synth::{IvusParams, IvusScene, OctParams, OctScene, Rng};
use oct_core::{Surface, SurfaceSet};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

mod folders;
mod resample;

use folders::is_turn_range;
pub use folders::*;
use resample::{convolve_at, gaussian_kernel};
pub use resample::{resample, resample_line, resample_surfaces};

/// The two tasks with shipped models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    /// Endoscopic OCT: sheath, mucosa (its upper boundary is the tissue surface),
    /// submucosa, muscularis.
    Oct,
    /// Coronary IVUS: catheter, lumen, vessel wall (intima + media), plaque, calcium.
    Ivus,
}

impl Task {
    /// Parses `oct` or `ivus`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "oct" => Ok(Self::Oct),
            "ivus" => Ok(Self::Ivus),
            _ => Err(Error::InvalidParameter { name: "task", value: s.into(), expected: "oct or ivus".into() }),
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Oct => "oct",
            Self::Ivus => "ivus",
        }
    }

    /// Object names, in the order of the generator's surface set.
    pub fn objects(self) -> &'static [&'static str] {
        match self {
            Self::Oct => &["sheath", "mucosa", "submucosa", "muscularis"],
            Self::Ivus => &["catheter", "lumen", "wall", "plaque", "calcium"],
        }
    }

    /// Draws one scene of `alines x depth` from `seed` with randomised anatomy and
    /// acquisition (the ranges are in the module source), returning the display image and
    /// the true surfaces.
    pub fn generate(self, alines: usize, depth: usize, seed: u64) -> Result<Sample> {
        let mut rng = Rng::derive(seed, 0xACE);
        let scene = match self {
            Self::Oct => {
                let mut p = OctParams {
                    lumen_radius_m: rng.range(0.62e-3, 1.3e-3),
                    fold_amplitude_m: rng.range(0.02e-3, 0.18e-3),
                    polyps: rng.below(3),
                    contact: rng.uniform() < 0.5,
                    ..OctParams::default()
                };
                for l in &mut p.layers {
                    l.thickness_m *= rng.range(0.7, 1.3);
                    l.backscatter *= rng.range(0.6, 1.6);
                }
                p.vessels = rng.below(5);
                p.guide_wire = rng.uniform() < 0.6;
                p.acquisition.noise_floor *= rng.range(0.5, 3.0) as f32;
                p.acquisition.dynamic_range_db = rng.range(42.0, 54.0) as f32;
                OctScene::builder(alines, depth).seed(seed).params(p).build()?.render()?
            }
            Self::Ivus => {
                let mut p = IvusParams {
                    lumen_radius_m: rng.range(1.0e-3, 2.2e-3),
                    eccentricity_m: rng.range(0.0, 0.6e-3),
                    lumen_irregularity_m: rng.range(0.04e-3, 0.2e-3),
                    plaque_half_width_rad: if rng.uniform() < 0.2 { 0.0 } else { rng.range(0.3, 1.6) },
                    plaque_thickness_m: rng.range(0.25e-3, 0.9e-3),
                    calcium_half_width_rad: if rng.uniform() < 0.35 { 0.0 } else { rng.range(0.15, 0.8) },
                    calcium_thickness_m: rng.range(0.08e-3, 0.2e-3),
                    ..IvusParams::default()
                };
                p.acquisition.noise_floor *= rng.range(0.5, 3.0) as f32;
                p.acquisition.dynamic_range_db = rng.range(40.0, 50.0) as f32;
                IvusScene::new(alines, depth, seed, p)?.render()?
            }
        };
        Ok(Sample::new(scene.image, scene.surfaces))
    }

    /// Generates `n` samples from seeds `first_seed..first_seed + n`, in parallel.
    pub fn generate_many(self, alines: usize, depth: usize, first_seed: u64, n: usize) -> Result<Vec<Sample>> {
        (0..n as u64).into_par_iter().map(|i| self.generate(alines, depth, first_seed + i)).collect()
    }

    /// Draws one OCT sample from the catheter simulator (`oct_core::synth::catheter`) in
    /// `style`, with mild NURD, labelled with [`Task::objects`] (sheath, mucosa,
    /// submucosa, muscularis; the mucosa's upper boundary is the tissue surface). Only
    /// [`Task::Oct`] has a catheter source; IVUS gives [`Error::InvalidParameter`].
    ///
    /// ```
    /// use oct_acenet::data::Task;
    /// use oct_core::synth::catheter::Style;
    /// let s = Task::Oct.generate_catheter(128, 96, 1, Style::Random)?;
    /// assert_eq!(s.surfaces.len(), 4);
    /// assert!(Task::Ivus.generate_catheter(128, 96, 1, Style::Random).is_err());
    /// # Ok::<(), oct_acenet::Error>(())
    /// ```
    pub fn generate_catheter(self, alines: usize, depth: usize, seed: u64, style: Style) -> Result<Sample> {
        if self != Self::Oct {
            return Err(Error::InvalidParameter {
                name: "task",
                value: self.name().into(),
                expected: "the catheter simulator makes OCT frames only".into(),
            });
        }
        let params = CatheterParams::from_style(style, NurdLevel::Mild, seed)?;
        let frame = CatheterSim::new(params, alines, depth, seed)?.next_frame()?;
        let kept = self
            .objects()
            .iter()
            .map(|&name| {
                frame.surfaces.get(name).cloned().ok_or(Error::InvalidParameter {
                    name: "catheter object",
                    value: name.into(),
                    expected: "missing from the simulated frame".into(),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Sample::new(frame.image, SurfaceSet::new(kept)?))
    }
}

/// Where a generated training or evaluation sample comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    /// The 2-D scene generator ([`Task::generate`]): `oct_core::synth::OctScene` or
    /// `IvusScene`.
    Generator,
    /// The catheter simulator in one style ([`Task::generate_catheter`], OCT only).
    Catheter(Style),
}

impl Source {
    /// Every source of `task`: the generator, and for OCT the four catheter styles.
    pub fn all(task: Task) -> Vec<Source> {
        let mut v = vec![Source::Generator];
        if task == Task::Oct {
            v.extend(Style::ALL.into_iter().map(Source::Catheter));
        }
        v
    }

    /// The CLI name: `generator`, or the style's name (`random`, `phantom`, `clean`,
    /// `clinical`).
    pub fn name(self) -> &'static str {
        match self {
            Source::Generator => "generator",
            Source::Catheter(s) => s.name(),
        }
    }

    /// Parses a comma-separated list of source names (see [`Source::name`]).
    pub fn parse_list(s: &str) -> Result<Vec<Source>> {
        let v = s.split(',').map(str::trim).filter(|t| !t.is_empty()).map(str::parse).collect::<Result<Vec<_>>>()?;
        if v.is_empty() {
            return Err(Error::InvalidParameter {
                name: "sources",
                value: s.into(),
                expected: "lists no source".into(),
            });
        }
        Ok(v)
    }
}

impl std::str::FromStr for Source {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        if s == "generator" {
            return Ok(Source::Generator);
        }
        s.parse::<Style>().map(Source::Catheter).map_err(|_| {
            let names: Vec<&str> = Style::EVERY.iter().map(|s| s.name()).collect();
            Error::InvalidParameter {
                name: "source",
                value: s.into(),
                expected: format!("must be one of generator, {}", names.join(", ")),
            }
        })
    }
}

impl std::fmt::Display for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Parses a native frame-size range `MIN:MAX` (or one number for both), as [`Mixture`]
/// takes it: refused unless `32 <= MIN <= MAX <= 4096`.
///
/// ```
/// assert_eq!(oct_acenet::data::parse_size_range("512:1024")?, (512, 1024));
/// assert_eq!(oct_acenet::data::parse_size_range("256")?, (256, 256));
/// assert!(oct_acenet::data::parse_size_range("900:300").is_err());
/// # Ok::<(), oct_acenet::Error>(())
/// ```
pub fn parse_size_range(s: &str) -> Result<(usize, usize)> {
    let bad = || Error::InvalidParameter {
        name: "size range",
        value: s.to_string(),
        expected: "MIN:MAX with 32 <= MIN <= MAX <= 4096".into(),
    };
    let (a, b) = s.split_once(':').unwrap_or((s, s));
    let (a, b): (usize, usize) = (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
    if a < 32 || a > b || b > 4096 {
        return Err(bad());
    }
    Ok((a, b))
}

/// A training distribution: samples drawn from several [`Source`]s, each at a random
/// native frame size, so the network sees the speckle grain and the box-averaging of
/// frames much larger than its input (real frames are 500 - 1000 A-lines by 500 - 800
/// depth samples).
#[derive(Debug, Clone, PartialEq)]
pub struct Mixture {
    /// The sources, drawn with equal probability.
    pub sources: Vec<Source>,
    /// Inclusive range of the native number of A-lines.
    pub alines: (usize, usize),
    /// Inclusive range of the native depth.
    pub depth: (usize, usize),
}

impl Mixture {
    /// Checks the mixture for `task`: at least one source, ordered size ranges, and for
    /// IVUS only the [`Source::Generator`] (the catheter styles are OCT scenes).
    pub fn check_for(&self, task: Task) -> Result<()> {
        let names = self.sources.iter().map(|s| s.name()).collect::<Vec<_>>().join(",");
        if self.sources.is_empty() || self.alines.0 > self.alines.1 || self.depth.0 > self.depth.1 {
            let ((a0, a1), (d0, d1)) = (self.alines, self.depth);
            return Err(Error::InvalidParameter {
                name: "mixture",
                value: format!("sources `{names}`, A-lines {a0}:{a1}, depth {d0}:{d1}"),
                expected: "needs at least one source and ordered size ranges".into(),
            });
        }
        if task == Task::Ivus && self.sources.iter().any(|s| *s != Source::Generator) {
            return Err(Error::InvalidParameter {
                name: "sources",
                value: names,
                expected: "only `generator` for IVUS (the catheter styles are OCT scenes)".into(),
            });
        }
        Ok(())
    }

    /// Draws sample `seed`: a source, a native size, then the scene (same seed, same sample).
    pub fn draw(&self, task: Task, seed: u64) -> Result<(Source, Sample)> {
        self.check_for(task)?;
        let mut rng = Rng::derive(seed, 0x5EC);
        let source = self.sources[rng.below(self.sources.len())];
        let a = self.alines.0 + rng.below(self.alines.1 - self.alines.0 + 1);
        let d = self.depth.0 + rng.below(self.depth.1 - self.depth.0 + 1);
        Ok((source, task.draw(source, a, d, seed)?))
    }

    /// Draws samples `first..first + n` in parallel.
    pub fn draw_many(&self, task: Task, first: u64, n: usize) -> Result<Vec<Sample>> {
        (0..n as u64).into_par_iter().map(|i| self.draw(task, first + i).map(|s| s.1)).collect()
    }
}

impl Task {
    /// One sample of `alines x depth` from `source`.
    pub fn draw(self, source: Source, alines: usize, depth: usize, seed: u64) -> Result<Sample> {
        match source {
            Source::Generator => self.generate(alines, depth, seed),
            Source::Catheter(style) => self.generate_catheter(alines, depth, seed, style),
        }
    }
}

/// The objects every modality has (sec. 3.5.3: "tissue, lumen, and catheter"), the label
/// set of federated training across OCT and IVUS sites.
pub const SHARED_OBJECTS: [&str; 3] = ["catheter", "lumen", "tissue"];

impl Task {
    /// Draws one scene like [`Task::generate`], labelled with [`SHARED_OBJECTS`]
    /// (see [`Sample::into_shared`]).
    pub fn generate_shared(self, alines: usize, depth: usize, seed: u64) -> Result<Sample> {
        self.generate(alines, depth, seed)?.into_shared(self)
    }
}

/// A frame and its true surfaces.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Display image `(n_alines, depth)`.
    pub image: Array2<f32>,
    /// True surfaces, one per object.
    pub surfaces: SurfaceSet,
    /// Which of the surfaces' numbers are known (all of them for generated samples).
    pub supervision: Supervision,
    /// The A-lines whose targets the losses and the validation use (`None`: every A-line).
    /// [`Sample::split_alines`] holds a contiguous range of one annotated frame out this
    /// way, so that a single file can train and validate.
    pub supervised_alines: Option<Vec<bool>>,
}

/// What an annotation says about one object: each flag marks a target the training
/// losses may use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Known {
    /// The upper boundary (where present).
    pub upper: bool,
    /// The lower boundary (where present).
    pub lower: bool,
    /// The presence on every A-line.
    pub presence: bool,
    /// The region between the boundaries (the pixel loss).
    pub region: bool,
}

impl Known {
    /// Everything known.
    pub const ALL: Known = Known { upper: true, lower: true, presence: true, region: true };
    /// Nothing known (an object the annotation does not mention).
    pub const NONE: Known = Known { upper: false, lower: false, presence: false, region: false };
}

/// The targets of a sample that training may use.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Supervision {
    /// Every boundary, presence and region of every object (generated samples, full
    /// annotations).
    #[default]
    Full,
    /// Per object, in the order of the sample's surfaces (a lab's polar annotation marks,
    /// say, the sheath's outer boundary and the tissue surface only).
    Partial(Vec<Known>),
}

impl Supervision {
    /// What is known of object `j`.
    pub fn known(&self, j: usize) -> Known {
        match self {
            Supervision::Full => Known::ALL,
            Supervision::Partial(v) => v.get(j).copied().unwrap_or(Known::NONE),
        }
    }
}

impl Sample {
    /// A fully supervised sample.
    pub fn new(image: Array2<f32>, surfaces: SurfaceSet) -> Self {
        Self { image, surfaces, supervision: Supervision::Full, supervised_alines: None }
    }

    /// Whether the targets of A-line `i` are used (see [`Sample::supervised_alines`]).
    pub fn supervises(&self, i: usize) -> bool {
        self.supervised_alines.as_ref().is_none_or(|m| m.get(i).copied().unwrap_or(false))
    }

    /// Splits one annotated frame into a training sample and a validation sample by
    /// A-lines: the contiguous range `from..to` (fractions of the turn, `0 <= from < to
    /// <= 1`) is held out for validation, the rest trains. Both keep the whole image (the
    /// network sees every A-line); only the targets are masked. A range outside `[0, 1]`,
    /// empty, or leaving fewer than 8 A-lines on either side is
    /// [`Error::InvalidParameter`].
    pub fn split_alines(self, from: f64, to: f64) -> Result<(Self, Self)> {
        let n = self.image.nrows();
        let bad = |why: &str| Error::InvalidParameter {
            name: "val_alines",
            value: format!("{from}:{to}"),
            expected: why.into(),
        };
        if !is_turn_range(from, to) {
            return Err(bad("fractions of the turn FROM:TO with 0 <= FROM < TO <= 1"));
        }
        let (a, b) = ((from * n as f64).round() as usize, (to * n as f64).round() as usize);
        let held: Vec<bool> = (0..n).map(|i| (a..b).contains(&i) && self.supervises(i)).collect();
        let kept: Vec<bool> = (0..n).map(|i| !held[i] && self.supervises(i)).collect();
        for (m, what) in [(&held, "validation"), (&kept, "training")] {
            if m.iter().filter(|&&v| v).count() < 8 {
                return Err(bad(&format!("at least 8 A-lines for {what} (the frame has {n})")));
            }
        }
        let mut val = self.clone();
        val.supervised_alines = Some(held);
        let mut train = self;
        train.supervised_alines = Some(kept);
        Ok((train, val))
    }

    /// Relabels a sample of `task` with [`SHARED_OBJECTS`]:
    ///
    /// - `catheter`: the OCT sheath or the IVUS catheter;
    /// - `lumen`: from the probe's outer wall to the tissue surface (OCT: sheath to mucosa;
    ///   IVUS: the lumen object), absent where the tissue is not seen or touches the probe;
    /// - `tissue`: OCT mucosa to muscularis (the whole imaged wall), IVUS the vessel wall.
    ///
    /// A sample without the objects of `task`, or with partial supervision, gives
    /// [`Error::InvalidParameter`].
    pub fn into_shared(self, task: Task) -> Result<Self> {
        if self.supervision != Supervision::Full {
            return Err(Error::InvalidParameter {
                name: "sample",
                value: "partial supervision".into(),
                expected: "relabelling needs every boundary of the task's objects".into(),
            });
        }
        let get = |name: &'static str| {
            self.surfaces.get(name).ok_or(Error::InvalidParameter {
                name: "sample",
                value: name.into(),
                expected: "the sample lacks this object of its task".into(),
            })
        };
        let (probe, lumen, tissue) = match task {
            Task::Oct => {
                let (sheath, mucosa, muscularis) = (get("sheath")?, get("mucosa")?, get("muscularis")?);
                let n = sheath.n_alines();
                let probe = Surface::new(
                    "catheter",
                    sheath.upper().to_vec(),
                    sheath.lower().to_vec(),
                    sheath.presence().to_vec(),
                )?;
                let present = |i: usize| mucosa.presence()[i];
                let lumen_pr: Vec<f32> = (0..n)
                    .map(|i| if mucosa.upper()[i] - sheath.lower()[i] > 0.5 { present(i) } else { 0.0 })
                    .collect();
                let lumen = Surface::new("lumen", sheath.lower().to_vec(), mucosa.upper().to_vec(), lumen_pr)?;
                let tissue = Surface::new(
                    "tissue",
                    mucosa.upper().to_vec(),
                    muscularis.lower().to_vec(),
                    mucosa.presence().to_vec(),
                )?;
                (probe, lumen, tissue)
            }
            Task::Ivus => {
                let (cath, lum, wall) = (get("catheter")?, get("lumen")?, get("wall")?);
                let rename = |s: &Surface, name: &str| {
                    Surface::new(name, s.upper().to_vec(), s.lower().to_vec(), s.presence().to_vec())
                };
                (rename(cath, "catheter")?, rename(lum, "lumen")?, rename(wall, "tissue")?)
            }
        };
        Ok(Self::new(self.image, SurfaceSet::new(vec![probe, lumen, tissue])?))
    }

    /// Augmentation of sec. 3.6: a circular rotation of the A-lines, a mirror, and a random
    /// gain / offset / gamma of the display values. Geometry-preserving, so the surfaces
    /// follow exactly.
    pub fn augment(mut self, rng: &mut Rng) -> Result<Self> {
        let n = self.image.nrows();
        let shift = rng.below(n);
        let flip = rng.uniform() < 0.5;
        let map = |i: usize| {
            let j = (i + shift) % n;
            if flip { n - 1 - j } else { j }
        };
        let src = self.image.clone();
        for i in 0..n {
            self.image.row_mut(i).assign(&src.row(map(i)));
        }
        let gain = rng.range(0.8, 1.2) as f32;
        let offset = rng.range(-0.08, 0.08) as f32;
        let gamma = rng.range(0.8, 1.25) as f32;
        self.image.mapv_inplace(|v| (v.clamp(0.0, 1.0).powf(gamma) * gain + offset).clamp(0.0, 1.0));
        let surfaces = self
            .surfaces
            .surfaces()
            .iter()
            .map(|s| {
                let pick = |v: &[f32]| (0..n).map(|i| v[map(i)]).collect::<Vec<_>>();
                Surface::new(s.name(), pick(s.upper()), pick(s.lower()), pick(s.presence()))
            })
            .collect::<std::result::Result<Vec<_>, _>>()?;
        self.surfaces = SurfaceSet::new(surfaces)?;
        if let Some(m) = &self.supervised_alines {
            let src = m.clone();
            self.supervised_alines = Some((0..n).map(|i| src.get(map(i)).copied().unwrap_or(false)).collect());
        }
        Ok(self)
    }
}

impl Sample {
    /// Appearance augmentation for frames from systems the generators did not model:
    /// each with its own probability, a depth blur (axial PSF 0.5 - 2 px), a lateral blur
    /// (1 - 2 A-lines), a grey noise floor (0 - 0.35 of full scale), additive Gaussian
    /// noise (sigma 0.01 - 0.08), bright and dark streak A-lines (1 - 6 of them), a strong
    /// gamma (0.55 - 1.8), 8-bit quantisation and saturation. Geometry is untouched, so the
    /// surfaces stay valid. Applied after [`Sample::augment`] in `train-acenet`.
    pub fn augment_appearance(mut self, rng: &mut Rng) -> Self {
        let (n, depth) = self.image.dim();
        if rng.uniform() < 0.4 {
            let sigma = rng.range(0.5, 2.0) as f32;
            let k = gaussian_kernel(sigma);
            for mut row in self.image.rows_mut() {
                let src = row.to_vec();
                for (d, v) in row.iter_mut().enumerate() {
                    *v = convolve_at(&src, &k, d);
                }
            }
        }
        if rng.uniform() < 0.25 {
            let sigma = rng.range(0.5, 1.2) as f32;
            let k = gaussian_kernel(sigma);
            let half = k.len() / 2;
            let src = self.image.clone();
            for i in 0..n {
                for d in 0..depth {
                    let mut s = 0.0;
                    for (t, w) in k.iter().enumerate() {
                        s += w * src[[(i + n + t - half) % n, d]];
                    }
                    self.image[[i, d]] = s;
                }
            }
        }
        if rng.uniform() < 0.5 {
            let floor = rng.range(0.0, 0.35) as f32;
            self.image.mapv_inplace(|v| floor + (1.0 - floor) * v);
        }
        if rng.uniform() < 0.5 {
            let sigma = rng.range(0.01, 0.08) as f32;
            for v in self.image.iter_mut() {
                *v += sigma * rng.normal() as f32;
            }
        }
        if rng.uniform() < 0.35 {
            for _ in 0..1 + rng.below(6) {
                let i = rng.below(n);
                let bright = rng.uniform() < 0.6;
                let a = rng.range(0.2, 0.6) as f32;
                for v in self.image.row_mut(i) {
                    *v = if bright { *v + a } else { *v * (1.0 - a) };
                }
            }
        }
        let gamma = if rng.uniform() < 0.5 { rng.range(0.55, 1.8) as f32 } else { 1.0 };
        let quantise = rng.uniform() < 0.3;
        self.image.mapv_inplace(|v| {
            let v = v.clamp(0.0, 1.0).powf(gamma);
            if quantise { (v * 255.0).round() / 255.0 } else { v }
        });
        self
    }
}
