//! Fitting the classical encoder to a new catheter system from one annotated frame.
//!
//! The classical encoder ([`PathSearchEncoder`]) has options that help some systems and
//! hurt others: choosing the sheath among rings by geometry finds an eccentric thin sheath
//! line under a bright catheter band, but picks wrong rings in frames that have no such
//! band; a cap on edge scores finds a faint first surface above a saturating reflector,
//! but costs accuracy where the strongest edge is the surface. No default suits every
//! system. A lab's annotated frame says which suit *its* system.
//!
//! [`calibrate`] runs every candidate of a [`CalibrationGrid`] (a few hundred parameter
//! sets, each a plain classical encoder) on the annotated A-lines, keeps the one with the
//! lowest [`cost`], and scores it and the defaults on the held-out A-lines. A handful of
//! discrete choices fitted to hundreds of annotated A-lines does not memorise a frame the
//! way a network's 0.1 M weights do, and the held-out score says whether it transferred.
//!
//! The result is saved as a model folder ([`Calibration::save`]: `classical.json`, the
//! parameters, and `manifest.json`, the fit) that every `--model` option opens
//! (`oct_acenet::ModelSpec`).
//!
//! ```
//! use oct_acenet::calibrate::{calibrate, CalibrationGrid};
//! use oct_acenet::data::{Sample, Task};
//! use oct_core::synth::catheter::Style;
//! let frame = Task::Oct.generate_catheter(256, 192, 7, Style::Clean)?;
//! let (train, val) = frame.split_alines(0.5, 1.0)?;
//! let grid = CalibrationGrid { edge_window: vec![5], aline_smoothing: vec![3], ..CalibrationGrid::default() };
//! let cal = calibrate(&[train], &[val], &grid)?;
//! assert!(cal.validation.unwrap().sheath_px < 3.0);
//! # Ok::<(), oct_acenet::Error>(())
//! ```

use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::data::Sample;
use crate::metrics::{PRESENCE_THRESHOLD, SheathTissue};
use crate::{Error, PathSearchEncoder, PathSearchParams, Result, SurfaceEncoder};
use oct_core::FrameView;
use oct_core::io::{WriteMode, write_json};

/// The file of a calibrated classical model folder that holds its parameters.
pub const CLASSICAL_FILE: &str = "classical.json";

/// The values [`calibrate`] tries: every combination of the lists (each list non-empty).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationGrid {
    /// [`PathSearchParams::sheath_band`]; [`calibrate`] adds the bands the annotations
    /// mark ([`annotated_band`], widened by 0.25 and 1 span) when every training frame has
    /// one depth.
    pub sheath_band: Vec<Option<(usize, usize)>>,
    /// [`PathSearchParams::sheath_by_geometry`].
    pub sheath_by_geometry: Vec<bool>,
    /// [`PathSearchParams::contact_vs_lumen`].
    pub contact_vs_lumen: Vec<bool>,
    /// [`PathSearchParams::jump_cost`].
    pub jump_cost: Vec<Option<f32>>,
    /// [`PathSearchParams::score_cap`].
    pub score_cap: Vec<Option<f32>>,
    /// [`PathSearchParams::first_surface`].
    pub first_surface: Vec<f32>,
    /// [`PathSearchParams::edge_window`].
    pub edge_window: Vec<usize>,
    /// [`PathSearchParams::aline_smoothing`].
    pub aline_smoothing: Vec<usize>,
    /// [`PathSearchParams::presence_z`].
    pub presence_z: Vec<f32>,
}

impl Default for CalibrationGrid {
    /// 2 x 2 x 2 x 2 x 2 x 3 x 2 x 2 = 384 candidates around the defaults: every option of
    /// the encoder on and off, three edge windows, two lateral smoothings, two presence
    /// thresholds (1152 with the two annotated sheath bands [`calibrate`] adds).
    fn default() -> Self {
        Self {
            sheath_band: vec![None],
            sheath_by_geometry: vec![false, true],
            contact_vs_lumen: vec![false, true],
            jump_cost: vec![None, Some(8.0)],
            score_cap: vec![None, Some(6.0)],
            first_surface: vec![0.0, 1.0],
            edge_window: vec![5, 9, 15],
            aline_smoothing: vec![3, 9],
            presence_z: vec![3.0, 5.0],
        }
    }
}

impl CalibrationGrid {
    /// Every combination, the defaults' values first in each list; an empty list is
    /// [`Error::InvalidParameter`] naming it.
    pub fn candidates(&self) -> Result<Vec<PathSearchParams>> {
        let lens = [
            ("sheath_band", self.sheath_band.len()),
            ("sheath_by_geometry", self.sheath_by_geometry.len()),
            ("contact_vs_lumen", self.contact_vs_lumen.len()),
            ("jump_cost", self.jump_cost.len()),
            ("score_cap", self.score_cap.len()),
            ("first_surface", self.first_surface.len()),
            ("edge_window", self.edge_window.len()),
            ("aline_smoothing", self.aline_smoothing.len()),
            ("presence_z", self.presence_z.len()),
        ];
        if let Some((name, _)) = lens.iter().find(|(_, l)| *l == 0) {
            return Err(Error::InvalidParameter {
                name: "calibration grid",
                value: (*name).to_string(),
                expected: "at least one value in every list".into(),
            });
        }
        let mut out = Vec::new();
        for &band in &self.sheath_band {
            for &g in &self.sheath_by_geometry {
                for &c in &self.contact_vs_lumen {
                    for &j in &self.jump_cost {
                        for &s in &self.score_cap {
                            for &f in &self.first_surface {
                                for &w in &self.edge_window {
                                    for &a in &self.aline_smoothing {
                                        for &z in &self.presence_z {
                                            let p = PathSearchParams {
                                                sheath_band: band,
                                                sheath_by_geometry: g,
                                                contact_vs_lumen: c,
                                                jump_cost: j,
                                                score_cap: s,
                                                first_surface: f,
                                                edge_window: w,
                                                aline_smoothing: a,
                                                presence_z: z,
                                                ..PathSearchParams::default()
                                            };
                                            p.check()?;
                                            out.push(p);
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
        Ok(out)
    }
}

/// How far a result is from an annotation on the A-lines it supervises
/// ([`Sample::supervises`]) and the boundaries it marks (the sheath's outer line, the
/// tissue surface, the presence), in native pixels.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LineAgreement {
    /// Mean absolute error of the sheath's outer boundary (px; 0 when not annotated).
    pub sheath_px: f64,
    /// Mean absolute error of the tissue surface where both see tissue (px).
    pub tissue_px: f64,
    /// Fraction of A-lines whose tissue presence agrees.
    pub presence: f64,
    /// A-lines compared.
    pub alines: usize,
    /// Fraction of the compared A-lines where both see tissue (the tissue error's share).
    #[serde(default)]
    pub both: f64,
    /// The frames' depth (px), which scales the presence term of [`cost`].
    #[serde(default)]
    pub depth: usize,
}

impl std::fmt::Display for LineAgreement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "sheath {:.2} px, tissue {:.2} px, presence {:.3} ({} A-lines)",
            self.sheath_px, self.tissue_px, self.presence, self.alines
        )
    }
}

/// The number [`calibrate`] minimises, a mean error per A-line (px): the sheath error,
/// plus the tissue error on the A-lines where both see tissue, plus a quarter of the depth
/// for every A-line whose presence is wrong (calling tissue absent must not be a cheap
/// way out of a hard surface).
pub fn cost(a: &LineAgreement) -> f64 {
    a.sheath_px + a.tissue_px * a.both + 0.25 * a.depth as f64 * (1.0 - a.presence)
}

/// Compares `pred` with the annotation of `sample` on its supervised A-lines, for the
/// boundaries the annotation marks. A sample without a sheath and a tissue (or mucosa)
/// surface, or of another A-line count, is [`Error::InvalidParameter`].
pub fn line_agreement(pred: &SheathTissue, sample: &Sample) -> Result<LineAgreement> {
    let bad = |why: String| Error::InvalidParameter { name: "sample", value: "annotation".into(), expected: why };
    let truth = SheathTissue::from_set(&sample.surfaces)
        .ok_or_else(|| bad("a sheath (or catheter) and a tissue (or mucosa) surface".into()))?;
    let n = truth.sheath.len();
    if pred.sheath.len() != n {
        return Err(bad(format!("{n} A-lines, the result has {}", pred.sheath.len())));
    }
    let index = |names: &[&str]| {
        sample.surfaces.surfaces().iter().position(|s| names.contains(&s.name())).map(|j| sample.supervision.known(j))
    };
    let sheath_known = index(&SheathTissue::SHEATH_NAMES).is_some_and(|k| k.lower);
    let tissue_known = index(&SheathTissue::TISSUE_NAMES).unwrap_or(crate::data::Known::NONE);
    let (mut sheath, mut tissue, mut both, mut agree, mut lines) = (0.0, 0.0, 0usize, 0usize, 0usize);
    for i in (0..n).filter(|&i| sample.supervises(i)) {
        lines += 1;
        if sheath_known {
            sheath += (pred.sheath[i] - truth.sheath[i]).abs() as f64;
        }
        let (p, t) = (pred.presence[i] >= PRESENCE_THRESHOLD, truth.presence[i] >= 0.5);
        if tissue_known.presence {
            agree += usize::from(p == t);
        }
        if tissue_known.upper && p && t {
            tissue += (pred.tissue[i] - truth.tissue[i]).abs() as f64;
            both += 1;
        }
    }
    if lines == 0 {
        return Err(bad("at least one supervised A-line".into()));
    }
    Ok(LineAgreement {
        sheath_px: sheath / lines as f64,
        tissue_px: if both > 0 { tissue / both as f64 } else { 0.0 },
        presence: if tissue_known.presence { agree as f64 / lines as f64 } else { 1.0 },
        alines: lines,
        both: both as f64 / lines as f64,
        depth: sample.image.ncols(),
    })
}

/// The agreement of `params` on `samples`, averaged over the frames.
pub fn score_params(params: &PathSearchParams, samples: &[Sample]) -> Result<LineAgreement> {
    let mut enc = PathSearchEncoder::new(params.clone())?;
    let mut sum = LineAgreement::default();
    for s in samples {
        let set = enc.encode(FrameView::try_from(&s.image)?)?;
        let pred = SheathTissue::from_set(&set).expect("the classical encoder gives a sheath and a tissue");
        let a = line_agreement(&pred, s)?;
        sum.sheath_px += a.sheath_px;
        sum.tissue_px += a.tissue_px;
        sum.presence += a.presence;
        sum.alines += a.alines;
        sum.both += a.both;
        sum.depth = sum.depth.max(a.depth);
    }
    let k = samples.len().max(1) as f64;
    Ok(LineAgreement {
        sheath_px: sum.sheath_px / k,
        tissue_px: sum.tissue_px / k,
        presence: sum.presence / k,
        both: sum.both / k,
        ..sum
    })
}

/// What [`calibrate`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// The chosen parameters.
    pub params: PathSearchParams,
    /// Their agreement on the annotated (training) A-lines.
    pub fit: LineAgreement,
    /// Their agreement on the held-out A-lines (`None` without validation samples).
    pub validation: Option<LineAgreement>,
    /// The default parameters on the training A-lines.
    pub default_fit: LineAgreement,
    /// The default parameters on the held-out A-lines.
    pub default_validation: Option<LineAgreement>,
    /// Candidates tried.
    pub candidates: usize,
}

/// Tries every candidate of `grid` on `train` (in parallel), keeps the lowest [`cost`]
/// (ties: the earlier candidate, so the defaults win a tie), and scores it and the
/// defaults on `val`. No training sample, or a sample without a sheath and tissue
/// annotation, is [`Error::InvalidParameter`].
pub fn calibrate(train: &[Sample], val: &[Sample], grid: &CalibrationGrid) -> Result<Calibration> {
    if train.is_empty() {
        return Err(Error::InvalidParameter {
            name: "train",
            value: "0 frames".into(),
            expected: "at least one annotated frame".into(),
        });
    }
    let mut grid = grid.clone();
    for widen in [0.25, 1.0] {
        if let Some(band) = annotated_band(train, widen)
            && !grid.sheath_band.contains(&Some(band))
        {
            grid.sheath_band.push(Some(band));
        }
    }
    let candidates = grid.candidates()?;
    let scored: Vec<(usize, f64, LineAgreement)> = candidates
        .par_iter()
        .enumerate()
        .map(|(k, p)| score_params(p, train).map(|a| (k, cost(&a), a)))
        .collect::<Result<_>>()?;
    let (best, _, fit) =
        scored.iter().copied().min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0))).expect("at least one candidate");
    let params = candidates[best].clone();
    let default = PathSearchParams::default();
    let on_val = |p: &PathSearchParams| (!val.is_empty()).then(|| score_params(p, val)).transpose();
    Ok(Calibration {
        validation: on_val(&params)?,
        default_fit: score_params(&default, train)?,
        default_validation: on_val(&default)?,
        params,
        fit,
        candidates: candidates.len(),
    })
}

/// The depth band the training annotations put the sheath's outer boundary in, widened by
/// `widen` times its span plus 6 px each way (an eccentric sheath seen on half a turn
/// swings further on the other half): `None` when the frames differ in depth or mark no
/// sheath.
pub fn annotated_band(train: &[Sample], widen: f32) -> Option<(usize, usize)> {
    let depth = train.first()?.image.ncols();
    if train.iter().any(|s| s.image.ncols() != depth) {
        return None;
    }
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for s in train {
        let j = s.surfaces.surfaces().iter().position(|x| SheathTissue::SHEATH_NAMES.contains(&x.name()))?;
        if !s.supervision.known(j).lower {
            continue;
        }
        let sheath = &s.surfaces.surfaces()[j];
        for i in (0..sheath.n_alines()).filter(|&i| s.supervises(i)) {
            lo = lo.min(sheath.lower()[i]);
            hi = hi.max(sheath.lower()[i]);
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return None;
    }
    let m = widen * (hi - lo) + 6.0;
    let (a, b) = ((lo - m).max(0.0) as usize, ((hi + m).ceil() as usize).min(depth.saturating_sub(1)));
    (a < b).then_some((a, b))
}

impl Calibration {
    /// Writes the model folder `dir`: [`CLASSICAL_FILE`] (the parameters, what
    /// [`load_params`] reads) and `manifest.json` (this calibration and `provenance`,
    /// e.g. the command and the data). Existing files are replaced only with
    /// [`WriteMode::Overwrite`].
    pub fn save(&self, dir: &Path, provenance: &serde_json::Value, mode: WriteMode) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.to_path_buf(), source })?;
        write_json(dir.join(CLASSICAL_FILE), &self.params, mode)?;
        let manifest =
            serde_json::json!({ "kind": "classical (calibrated)", "calibration": self, "provenance": provenance });
        write_json(dir.join("manifest.json"), &manifest, mode)?;
        Ok(())
    }
}

/// Whether `dir` is a calibrated classical model folder (it holds [`CLASSICAL_FILE`]).
pub fn is_classical_folder(dir: &Path) -> bool {
    dir.join(CLASSICAL_FILE).is_file()
}

/// Reads the parameters of a calibrated classical model folder, checked. Errors name the
/// file: unreadable, not JSON, an unknown field, a value out of range.
pub fn load_params(dir: &Path) -> Result<PathSearchParams> {
    let path = dir.join(CLASSICAL_FILE);
    let model_error = |path: &Path, reason: String| Error::Model { path: path.display().to_string(), reason };
    let text = oct_core::io::read_text_bounded(&path, 1 << 20, "max_text_bytes")
        .map_err(|e| model_error(&path, e.to_string()))?;
    let p: PathSearchParams = serde_json::from_str(&text)
        .map_err(|e| model_error(&path, format!("not classical encoder parameters: {e}")))?;
    p.check().map_err(|e| model_error(&path, e.to_string()))?;
    Ok(p)
}
