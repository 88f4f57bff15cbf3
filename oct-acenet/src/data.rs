//! Training and evaluation samples: generated OCT and IVUS scenes with their true surfaces,
//! augmentation, and resampling between a frame's native size and the network's.

use ndarray::{Array2, ArrayView2};
use oct_core::synth::catheter::{CatheterParams, CatheterSim, NurdLevel, Style};
use oct_core::synth::{IvusParams, IvusScene, OctParams, OctScene, Rng};
use oct_core::{Surface, SurfaceSet};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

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
            _ => Err(Error::InvalidParameter { name: "task", value: s.into(), reason: "oct or ivus" }),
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
        Ok(Sample { image: scene.image, surfaces: scene.surfaces })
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
                reason: "the catheter simulator makes OCT frames only",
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
                    reason: "missing from the simulated frame",
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Sample { image: frame.image, surfaces: SurfaceSet::new(kept)? })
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
}

impl Sample {
    /// Relabels a sample of `task` with [`SHARED_OBJECTS`]:
    ///
    /// - `catheter`: the OCT sheath or the IVUS catheter;
    /// - `lumen`: from the probe's outer wall to the tissue surface (OCT: sheath to mucosa;
    ///   IVUS: the lumen object), absent where the tissue is not seen or touches the probe;
    /// - `tissue`: OCT mucosa to muscularis (the whole imaged wall), IVUS the vessel wall.
    ///
    /// A sample without the objects of `task` gives [`Error::InvalidParameter`].
    pub fn into_shared(self, task: Task) -> Result<Self> {
        let get = |name: &'static str| {
            self.surfaces.get(name).ok_or(Error::InvalidParameter {
                name: "sample",
                value: name.into(),
                reason: "the sample lacks this object of its task",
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
        Ok(Self { image: self.image, surfaces: SurfaceSet::new(vec![probe, lumen, tissue])? })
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
        Ok(self)
    }
}

/// Bilinear resampling of a polar frame to `(alines, depth)`, circular along the A-lines.
///
/// Sample `i` of the output lies at `i * n_in / n_out` of the input on both axes, so a
/// depth coordinate `y` of the output is `y * depth_in / depth_out` in the input. When an
/// axis shrinks, each output sample is the box average of the input samples it covers (no
/// aliasing of the speckle); when it grows, linear interpolation.
pub fn resample(frame: ArrayView2<'_, f32>, alines: usize, depth: usize) -> Array2<f32> {
    let (na, nd) = frame.dim();
    if (na, nd) == (alines, depth) {
        return frame.to_owned();
    }
    let frame = frame.as_standard_layout();
    let src = frame.as_slice().expect("standard layout is contiguous");
    let taps_d = taps(nd, depth, false);
    let taps_a = taps(na, alines, true);
    // Depth first (each A-line), then across A-lines; rows in parallel.
    let mut tmp = vec![0f32; na * depth];
    tmp.par_chunks_mut(depth).enumerate().for_each(|(i, row)| {
        let s = &src[i * nd..(i + 1) * nd];
        for (o, t) in row.iter_mut().zip(&taps_d) {
            *o = t.iter().map(|&(j, w)| s[j] * w).sum();
        }
    });
    let mut out = vec![0f32; alines * depth];
    out.par_chunks_mut(depth).zip(taps_a.par_iter()).for_each(|(row, t)| {
        for &(j, w) in t {
            for (o, &v) in row.iter_mut().zip(&tmp[j * depth..(j + 1) * depth]) {
                *o += w * v;
            }
        }
    });
    Array2::from_shape_vec((alines, depth), out).expect("sizes match")
}

/// Input samples and weights of each of `n_out` output samples (see [`resample`]).
fn taps(n_in: usize, n_out: usize, circular: bool) -> Vec<Vec<(usize, f32)>> {
    let s = n_in as f32 / n_out as f32;
    (0..n_out)
        .map(|k| {
            if s > 1.0 {
                let a = (k as f32 * s) as usize;
                let b = (((k + 1) as f32 * s) as usize).clamp(a + 1, n_in);
                let w = 1.0 / (b - a) as f32;
                (a..b).map(|j| (j, w)).collect()
            } else {
                let x = k as f32 * s;
                let j = (x as usize).min(n_in - 1);
                let f = x - j as f32;
                let next = if circular { (j + 1) % n_in } else { (j + 1).min(n_in - 1) };
                vec![(j, 1.0 - f), (next, f)]
            }
        })
        .collect()
}

/// Circular linear interpolation of a per-A-line vector from `v.len()` to `n` A-lines.
pub fn resample_line(v: &[f32], n: usize) -> Vec<f32> {
    let m = v.len();
    if m == n {
        return v.to_vec();
    }
    (0..n)
        .map(|i| {
            let x = i as f32 * m as f32 / n as f32;
            let j = (x as usize).min(m - 1);
            let f = x - j as f32;
            v[j] * (1.0 - f) + v[(j + 1) % m] * f
        })
        .collect()
}

/// Rescales a surface set to `(alines, depth)` from `(alines_in, depth_in)`.
pub fn resample_surfaces(set: &SurfaceSet, depth_in: usize, alines: usize, depth: usize) -> Result<SurfaceSet> {
    let k = depth as f32 / depth_in as f32;
    let last = depth.saturating_sub(1) as f32;
    let scale = |v: &[f32]| resample_line(v, alines).into_iter().map(|y| (y * k).clamp(0.0, last)).collect();
    let out = set
        .surfaces()
        .iter()
        .map(|s| {
            let p: Vec<f32> = resample_line(s.presence(), alines);
            Surface::new(s.name(), scale(s.upper()), scale(s.lower()), p)
        })
        .collect::<std::result::Result<Vec<_>, _>>()?;
    Ok(SurfaceSet::new(out)?)
}

/// Loads a folder of annotated Cartesian frames for training: every `NAME.json` (LabelMe)
/// with its image `NAME.png` (grey or colour, 8 or 16 bit), sorted by name.
///
/// The images are square Cartesian views with the probe at the centre and the last depth
/// sample at the edge (as [`oct_core::ScanConverter`] draws them). Each is resampled to a
/// polar frame of `alines x depth`, and the shapes labelled with `objects` are encoded per
/// A-line ([`crate::labelme::Annotation::to_surfaces`]): a label with no shape in a file is
/// absent on every A-line of that frame.
///
/// Errors name the file: a JSON without its PNG, an image that is not square or does not
/// match the annotation's size, and every annotation error of [`crate::labelme`].
pub fn load_annotated(dir: &std::path::Path, objects: &[&str], alines: usize, depth: usize) -> Result<Vec<Sample>> {
    let io = |source| Error::Io { path: dir.display().to_string(), source };
    let mut jsons: Vec<std::path::PathBuf> = std::fs::read_dir(dir)
        .map_err(io)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("json")))
        .collect();
    jsons.sort();
    if jsons.is_empty() {
        return Err(Error::Annotation {
            file: dir.display().to_string(),
            reason: "no .json annotations in the folder".into(),
        });
    }
    jsons
        .iter()
        .map(|json| {
            let ann = crate::labelme::Annotation::read(json)?;
            let png = json.with_extension("png");
            let file = png.display().to_string();
            let img = oct_core::io::png::read_gray(&png).map_err(|e| Error::Annotation {
                file: file.clone(),
                reason: format!("image for {}: {e}", json.display()),
            })?;
            let (h, w) = img.dim();
            if h != w || (w, h) != (ann.width, ann.height) {
                return Err(Error::Annotation {
                    file,
                    reason: format!(
                        "image is {w}x{h}; needs a square image of the annotation's {}x{}",
                        ann.width, ann.height
                    ),
                });
            }
            let geometry = oct_core::ScanGeometry::builder(alines, depth).output_size(w).build()?;
            let cart = img.mapv(|v| v as f32 / 255.0);
            let image = oct_core::PolarSampler::new(geometry).convert(cart.view())?;
            let surfaces = ann.to_surfaces(&geometry, objects)?;
            Ok(Sample { image, surfaces })
        })
        .collect()
}
