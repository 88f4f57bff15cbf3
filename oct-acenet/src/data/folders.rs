//! Annotated folders (polar or Cartesian LabelMe frames), their hold-outs, and
//! pseudo-labels for unannotated frames.

use super::{Known, Sample, Supervision};
use crate::{Error, Result};
use ndarray::{Array2, ArrayView2};
use oct_core::text::List;
use oct_core::{Surface, SurfaceSet};

/// How the frames of an annotated folder are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// Per file: polar when [`crate::labelme::Annotation::looks_polar`], else Cartesian.
    Auto,
    /// Rectangular images, rows = depth, columns = A-lines.
    Polar,
    /// Square scan-converted images, the probe at the centre.
    Cartesian,
}

impl std::str::FromStr for Layout {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "auto" => Ok(Self::Auto),
            "polar" => Ok(Self::Polar),
            "cartesian" => Ok(Self::Cartesian),
            _ => Err(Error::InvalidParameter {
                name: "layout",
                value: s.into(),
                expected: "auto, polar or cartesian".into(),
            }),
        }
    }
}

/// Which part of a folder of annotated frames validates.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Holdout {
    /// Every `n`-th file (from the first) is held out whole.
    EveryNth(usize),
    /// On every file, the contiguous A-line range `from..to` (fractions of the turn) is
    /// held out and the rest trains ([`Sample::split_alines`]): one annotated frame is
    /// enough.
    Alines {
        /// Start of the held-out range (fraction of the turn).
        from: f64,
        /// End of the held-out range.
        to: f64,
    },
}

impl Holdout {
    /// What `fit::TrainingData::from_folder` does when not told: every 10th file for a folder
    /// of two files or more, the last quarter of the A-lines for a single file.
    pub fn default_for(files: usize) -> Self {
        if files >= 2 { Holdout::EveryNth(10) } else { Holdout::Alines { from: 0.75, to: 1.0 } }
    }

    /// Parses `FROM:TO` fractions of the turn (`0.75:1`), the `--val-alines` syntax.
    pub fn parse_alines(s: &str) -> Result<Self> {
        let bad = || Error::InvalidParameter {
            name: "val_alines",
            value: s.to_string(),
            expected: "FROM:TO, fractions of the turn with 0 <= FROM < TO <= 1 (e.g. 0.5:1)".into(),
        };
        let (a, b) = s.split_once(':').ok_or_else(bad)?;
        let (from, to): (f64, f64) = (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
        if !is_turn_range(from, to) {
            return Err(bad());
        }
        Ok(Holdout::Alines { from, to })
    }
}

impl std::fmt::Display for Holdout {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Holdout::EveryNth(n) => write!(f, "every {n}th file"),
            Holdout::Alines { from, to } => write!(f, "A-lines {from}:{to} of the turn of every file"),
        }
    }
}

/// Splits `samples` into (validation, training): every `every`-th one (from the first) is
/// held out.
pub fn split_every(samples: Vec<Sample>, every: usize) -> (Vec<Sample>, Vec<Sample>) {
    let every = every.max(1);
    let (mut val, mut train) = (Vec::new(), Vec::new());
    for (k, s) in samples.into_iter().enumerate() {
        if k % every == 0 { val.push(s) } else { train.push(s) }
    }
    (val, train)
}

/// Whether `from..to` is an A-line range of the turn: fractions with `0 <= from < to <= 1`.
pub(super) fn is_turn_range(from: f64, to: f64) -> bool {
    from.is_finite() && to.is_finite() && (0.0..1.0).contains(&from) && to > from && to <= 1.0
}

/// Splits annotated frames into (training, validation) as `holdout` says (`None`:
/// [`Holdout::default_for`] their count): whole files, or an A-line range of every file
/// ([`Sample::split_alines`]).
pub fn hold_out(samples: Vec<Sample>, holdout: Option<Holdout>) -> Result<(Vec<Sample>, Vec<Sample>)> {
    match holdout.unwrap_or(Holdout::default_for(samples.len())) {
        Holdout::EveryNth(n) => {
            let (val, train) = split_every(samples, n);
            Ok((train, val))
        }
        Holdout::Alines { from, to } => {
            let (mut train, mut val) = (Vec::new(), Vec::new());
            for s in samples {
                let (t, v) = s.split_alines(from, to)?;
                train.push(t);
                val.push(v);
            }
            Ok((train, val))
        }
    }
}

/// What [`pseudo_label`] made of a lab's unannotated frames.
#[derive(Debug, Clone)]
pub struct PseudoLabels {
    /// The kept frames as training samples: the teacher's sheath outer boundary and
    /// tissue surface and presence ([`Supervision::Partial`], as a polar annotation).
    pub samples: Vec<Sample>,
    /// Indices (into the frames given) of the kept frames, with their quality.
    pub kept: Vec<(usize, f32)>,
    /// Indices of the dropped frames, with their quality (`None`: the teacher reports
    /// none, or no sheath and tissue).
    pub dropped: Vec<(usize, Option<f32>)>,
}

/// Pseudo-labels for adaptation without annotations (`train-acenet --unlabelled`): the
/// `teacher` (the classical encoder, or a calibrated one) segments each frame with its
/// quality score ([`crate::SurfaceEncoder::encode_scored`]); frames scoring at least
/// `min_quality` become samples supervising, for `objects` (a task's), the sheath's outer
/// boundary and the tissue surface (`tissue`, or `mucosa`'s upper boundary) with its
/// presence, and nothing else. Frames below the threshold stay out of the loss
/// altogether. A `min_quality` outside `[0, 1]`, or `objects` without a sheath and a
/// tissue or mucosa, is [`Error::InvalidParameter`].
pub fn pseudo_label(
    frames: &[ArrayView2<'_, f32>],
    teacher: &mut dyn crate::SurfaceEncoder,
    objects: &[&str],
    min_quality: f32,
) -> Result<PseudoLabels> {
    use crate::metrics::SheathTissue;
    if !(0.0..=1.0).contains(&min_quality) {
        return Err(Error::InvalidParameter {
            name: "min_quality",
            value: min_quality.to_string(),
            expected: "a quality threshold in [0, 1]".into(),
        });
    }
    let sheath_j = objects.iter().position(|o| SheathTissue::SHEATH_NAMES.contains(o));
    let tissue_j = objects.iter().position(|o| *o == "tissue").or_else(|| objects.iter().position(|o| *o == "mucosa"));
    let (Some(sj), Some(tj)) = (sheath_j, tissue_j) else {
        return Err(Error::InvalidParameter {
            name: "objects",
            value: List(objects).to_string(),
            expected: "a sheath and a tissue (or mucosa) to pseudo-label".into(),
        });
    };
    let mut out = PseudoLabels { samples: Vec::new(), kept: Vec::new(), dropped: Vec::new() };
    for (k, f) in frames.iter().enumerate() {
        let scored = teacher.encode_scored(oct_core::FrameView::new(*f)?)?;
        let st = SheathTissue::from_set(&scored.surfaces);
        let q = scored.quality.map(|q| q.score);
        let (Some(st), Some(q)) = (st, q) else {
            out.dropped.push((k, q));
            continue;
        };
        if q < min_quality {
            out.dropped.push((k, Some(q)));
            continue;
        }
        let n = f.nrows();
        let mut surfaces = Vec::with_capacity(objects.len());
        let mut known = Vec::with_capacity(objects.len());
        for (j, name) in objects.iter().enumerate() {
            let (depth, presence, k) = if j == sj {
                (st.sheath.clone(), vec![1.0; n], Known { upper: false, lower: true, presence: true, region: false })
            } else if j == tj {
                let p: Vec<f32> = st
                    .presence
                    .iter()
                    .map(|&p| if p >= crate::metrics::PRESENCE_THRESHOLD { 1.0 } else { 0.0 })
                    .collect();
                (st.tissue.clone(), p, Known { upper: true, lower: false, presence: true, region: false })
            } else {
                (vec![0.0; n], vec![0.0; n], Known::NONE)
            };
            surfaces.push(Surface::new(*name, depth.clone(), depth, presence)?);
            known.push(k);
        }
        out.samples.push(Sample {
            image: f.to_owned(),
            surfaces: SurfaceSet::new(surfaces)?,
            supervision: Supervision::Partial(known),
            supervised_alines: None,
        });
        out.kept.push((k, q));
    }
    Ok(out)
}

/// Loads a folder of annotated frames, polar or Cartesian ([`Layout`]): every `NAME.json`
/// (LabelMe), sorted by name, with its image (embedded, `imagePath`, or `NAME.png`).
///
/// - Cartesian files are read as by [`load_annotated`], resampled to `alines x depth`.
/// - Polar files keep their native size (columns = A-lines, rows = depth; the network
///   resamples). Their contours ([`crate::labelme::Annotation::polar_boundaries`], names
///   through `labels`) supervise one boundary each: `sheath` its outer boundary, `tissue`
///   the upper boundary of `mucosa` when the objects have no `tissue`, any other name
///   that object's upper boundary (or `NAME:lower`). What a file does not mark is left out
///   of the losses ([`Supervision::Partial`]), not taken as absent.
///
/// Errors name the file: contour and image errors, and a name that is not one of
/// `objects`.
pub fn load_folder(
    dir: &std::path::Path,
    objects: &[&str],
    layout: Layout,
    labels: &crate::labelme::PolarLabels,
    alines: usize,
    depth: usize,
) -> Result<Vec<Sample>> {
    let io = |source| Error::Io { path: dir.to_path_buf(), source };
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
            let polar = match layout {
                Layout::Polar => true,
                Layout::Cartesian => false,
                Layout::Auto => ann.looks_polar(),
            };
            if polar {
                polar_sample(&ann, json, objects, labels)
            } else {
                cartesian_sample(&ann, json, objects, alines, depth)
            }
        })
        .collect()
}

fn polar_sample(
    ann: &crate::labelme::Annotation,
    json: &std::path::Path,
    objects: &[&str],
    labels: &crate::labelme::PolarLabels,
) -> Result<Sample> {
    use crate::labelme::Side;
    let file = json.display().to_string();
    let img = ann.image(json)?;
    let (depth, n) = img.dim();
    if n < 8 || depth < 8 {
        return Err(Error::Annotation { file, reason: format!("a {n} x {depth} image is too small (8 x 8 at least)") });
    }
    let image = Array2::from_shape_fn((n, depth), |(i, d)| img[[d, i]] as f32 / 255.0);
    let bounds = ann.polar_boundaries(labels, 1.5, &file)?;
    let resolve = |name: &str| -> Option<usize> {
        objects
            .iter()
            .position(|o| *o == name)
            .or_else(|| if name == "tissue" { objects.iter().position(|o| *o == "mucosa") } else { None })
    };
    let mut upper: Vec<Option<&crate::labelme::PolarBoundary>> = vec![None; objects.len()];
    let mut lower = upper.clone();
    for b in &bounds {
        let j = resolve(&b.name).ok_or_else(|| Error::Annotation {
            file: file.clone(),
            reason: format!("contour `{}` is none of the objects {}", b.name, List(objects)),
        })?;
        match b.side {
            Side::Upper => upper[j] = Some(b),
            Side::Lower => lower[j] = Some(b),
        }
    }
    let mut surfaces = Vec::with_capacity(objects.len());
    let mut known = Vec::with_capacity(objects.len());
    for (j, name) in objects.iter().enumerate() {
        let (u, l) = (upper[j], lower[j]);
        let pick = |b: Option<&crate::labelme::PolarBoundary>, other: Option<&crate::labelme::PolarBoundary>| {
            b.or(other).map_or(vec![0.0; n], |b| b.depth.clone())
        };
        let presence: Vec<f32> = match u.or(l) {
            Some(b) => b.present.iter().map(|&p| if p { 1.0 } else { 0.0 }).collect(),
            None => vec![0.0; n],
        };
        let (up, lo) = (pick(u, l), pick(l, u));
        let (up, lo): (Vec<f32>, Vec<f32>) = up.iter().zip(&lo).map(|(&a, &b)| (a.min(b), a.max(b))).unzip();
        surfaces.push(Surface::new(*name, up, lo, presence)?);
        known.push(Known {
            upper: u.is_some(),
            lower: l.is_some(),
            presence: u.is_some() || l.is_some(),
            region: u.is_some() && l.is_some(),
        });
    }
    Ok(Sample {
        image,
        surfaces: SurfaceSet::new(surfaces)?,
        supervision: Supervision::Partial(known),
        supervised_alines: None,
    })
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
    load_folder(dir, objects, Layout::Cartesian, &crate::labelme::PolarLabels::identity(), alines, depth)
}

fn cartesian_sample(
    ann: &crate::labelme::Annotation,
    json: &std::path::Path,
    objects: &[&str],
    alines: usize,
    depth: usize,
) -> Result<Sample> {
    let png = json.with_extension("png");
    let file = png.display().to_string();
    let img = oct_core::io::png::read_gray(&png)
        .map_err(|e| Error::Annotation { file: file.clone(), reason: format!("image for {}: {e}", json.display()) })?;
    let (h, w) = img.dim();
    if h != w || (w, h) != (ann.width, ann.height) {
        return Err(Error::Annotation {
            file,
            reason: format!("image is {w}x{h}; needs a square image of the annotation's {}x{}", ann.width, ann.height),
        });
    }
    let geometry = oct_core::ScanGeometry::builder(alines, depth).output_size(w).build()?;
    let cart = img.mapv(|v| v as f32 / 255.0);
    let image = oct_core::PolarSampler::new(geometry).convert(cart.view())?;
    let surfaces = ann.to_surfaces(&geometry, objects)?;
    Ok(Sample::new(image, surfaces))
}
