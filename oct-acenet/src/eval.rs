//! Scoring any [`SurfaceEncoder`] on annotated samples, as the thesis' tables do
//! (sec. 3.4.2): mean JI / DSC / MBD per object, zero-thickness surface columns scored by
//! MBD alone, and the time per frame; [`markdown_table`] prints rows side by side.
//!
//! ```
//! use oct_acenet::data::Task;
//! use oct_acenet::eval::{EvalColumns, evaluate_encoder, markdown_table};
//! use oct_acenet::{PathSearchEncoder, PathSearchParams};
//!
//! let test = Task::Oct.generate_many(128, 128, 9 << 56, 2)?;
//! let mut enc = PathSearchEncoder::new(PathSearchParams::default())?;
//! let cols = EvalColumns::for_task(Task::Oct);
//! // The classical encoder's `tissue` is the tissue surface.
//! let row = evaluate_encoder("classical", &mut enc, &[("tissue", "tissue surface")], &cols, &test)?;
//! assert!(row.cells[0].is_some(), "the sheath is scored");
//! println!("{}", markdown_table("OCT", &cols, &[row]));
//! # Ok::<(), oct_acenet::Error>(())
//! ```

use std::fmt::Write as _;
use std::time::Instant;

use oct_core::{FrameView, Surface, SurfaceSet};

use crate::data::{Sample, Task};
use crate::metrics::{PRESENCE_THRESHOLD, score};
use crate::{Error, Result, SurfaceEncoder};

/// What [`evaluate_encoder`] scores, in column order: objects first, then surfaces.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalColumns {
    /// Objects scored by JI / DSC / MBD, by their name in the truth.
    pub objects: Vec<String>,
    /// Surface columns `(column, object)`: the upper boundary of `object` alone, as a
    /// zero-thickness surface, scored by MBD only (region scores of a line mean nothing).
    /// An encoder may report the column itself (after renaming) or the object.
    pub surfaces: Vec<(String, String)>,
}

impl EvalColumns {
    /// The task's objects; for OCT also the tissue surface (the mucosa's upper boundary).
    pub fn for_task(task: Task) -> Self {
        let objects = task.objects().iter().map(|s| s.to_string()).collect();
        let surfaces =
            if task == Task::Oct { vec![("tissue surface".to_string(), "mucosa".to_string())] } else { Vec::new() };
        Self { objects, surfaces }
    }

    /// Column names, in order.
    pub fn names(&self) -> Vec<String> {
        self.objects.iter().cloned().chain(self.surfaces.iter().map(|(c, _)| c.clone())).collect()
    }
}

/// Means over the frames where both the prediction and the truth have the column.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanScores {
    /// Jaccard index (NaN for a surface column).
    pub jaccard: f64,
    /// Dice coefficient (NaN for a surface column).
    pub dice: f64,
    /// Mean boundary distance (px, with the depth-H penalty).
    pub mbd: f64,
    /// Frames scored.
    pub frames: usize,
}

/// One encoder's row.
#[derive(Debug, Clone, PartialEq)]
pub struct EncoderScores {
    /// The encoder's label.
    pub method: String,
    /// Per column of [`EvalColumns::names`]; `None` where the encoder never reported it.
    pub cells: Vec<Option<MeanScores>>,
    /// Mean encoding time per frame (ms), after one warm-up frame.
    pub ms_per_frame: f64,
}

/// The upper boundary of `s` alone, as a zero-thickness surface named `name`.
fn surface_only(s: &Surface, name: &str) -> Result<Surface> {
    Ok(Surface::new(name, s.upper().to_vec(), s.upper().to_vec(), s.presence().to_vec())?)
}

/// Scores `enc` on `samples`: `rename` maps the encoder's object names onto the truth's
/// (or onto a surface column) before scoring.
pub fn evaluate_encoder(
    method: &str,
    enc: &mut dyn SurfaceEncoder,
    rename: &[(&str, &str)],
    columns: &EvalColumns,
    samples: &[Sample],
) -> Result<EncoderScores> {
    let first = samples.first().ok_or_else(|| Error::InvalidParameter {
        name: "samples",
        value: "0".into(),
        expected: "at least one annotated sample".into(),
    })?;
    let names = columns.names();
    let mut sums = vec![(0.0, 0.0, 0.0, 0usize); names.len()];
    let mut secs = 0.0;
    enc.encode(FrameView::try_from(&first.image)?)?; // warm-up
    for s in samples {
        let t0 = Instant::now();
        let pred = enc.encode(FrameView::try_from(&s.image)?)?;
        secs += t0.elapsed().as_secs_f64();
        let mut pred_s: Vec<Surface> = pred
            .surfaces()
            .iter()
            .map(|p| {
                let name = rename.iter().find(|(a, _)| *a == p.name()).map_or(p.name(), |(_, b)| *b);
                Surface::new(name, p.upper().to_vec(), p.lower().to_vec(), p.presence().to_vec())
            })
            .collect::<Result<_, _>>()?;
        let mut truth_s: Vec<Surface> = s.surfaces.surfaces().to_vec();
        for (column, object) in &columns.surfaces {
            if let Some(m) = pred_s.iter().find(|p| p.name() == object) {
                let t = surface_only(m, column)?;
                pred_s.push(t);
            }
            let m = s.surfaces.get(object).ok_or_else(|| Error::InvalidParameter {
                name: "samples",
                value: format!("a truth without `{object}`"),
                expected: format!("every truth to hold `{object}` for the `{column}` column"),
            })?;
            truth_s.push(surface_only(m, column)?);
        }
        let pred = SurfaceSet::new(pred_s)?;
        for (j, col) in names.iter().enumerate() {
            let (Some(p), Some(t)) = (pred.get(col), truth_s.iter().find(|t| t.name() == col)) else { continue };
            let sc = score(
                &SurfaceSet::new(vec![p.clone()])?,
                &SurfaceSet::new(vec![t.clone()])?,
                s.image.ncols(),
                PRESENCE_THRESHOLD,
            )?;
            sums[j].0 += sc[0].jaccard;
            sums[j].1 += sc[0].dice;
            sums[j].2 += sc[0].mbd;
            sums[j].3 += 1;
        }
    }
    let cells = sums
        .iter()
        .enumerate()
        .map(|(j, &(a, b, c, n))| {
            let surface = j >= columns.objects.len();
            (n > 0).then(|| {
                let k = n as f64;
                let (jaccard, dice) = if surface { (f64::NAN, f64::NAN) } else { (a / k, b / k) };
                MeanScores { jaccard, dice, mbd: c / k, frames: n }
            })
        })
        .collect();
    Ok(EncoderScores { method: method.into(), cells, ms_per_frame: secs * 1e3 / samples.len() as f64 })
}

/// A markdown table of `rows` under a `### title` heading: `JI / DSC / MBD` per column
/// (`- / - / MBD` for a surface column, `n/a` where not reported) and ms per frame.
pub fn markdown_table(title: &str, columns: &EvalColumns, rows: &[EncoderScores]) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "\n### {title}\n");
    let mut head = String::from("| method |");
    let mut rule = String::from("|---|");
    for c in columns.names() {
        head += &format!(" {c} JI / DSC / MBD |");
        rule += "---|";
    }
    head += " ms / frame |";
    rule += "---|";
    let _ = writeln!(out, "{head}\n{rule}");
    for r in rows {
        let mut line = format!("| {} |", r.method);
        for c in &r.cells {
            line += &match c {
                Some(m) if m.jaccard.is_nan() => format!(" - / - / {:.2} |", m.mbd),
                Some(m) => format!(" {:.3} / {:.3} / {:.2} |", m.jaccard, m.dice, m.mbd),
                None => " n/a |".into(),
            };
        }
        line += &format!(" {:.1} |", r.ms_per_frame);
        let _ = writeln!(out, "{line}");
    }
    out
}

/// One frame of [`sheath_tissue_agreement`]: how far the encoder's sheath and tissue are from
/// the truth, and the quality it reported (`None` when it reports none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameAgreement {
    /// The agreement ([`crate::metrics::agreement`], presence at [`PRESENCE_THRESHOLD`]).
    pub agreement: crate::metrics::Agreement,
    /// [`crate::quality::FrameQuality::score`], when the encoder scores its frames.
    pub quality: Option<f32>,
}

/// Scores `enc` on every sample by its sheath and tissue surfaces
/// ([`crate::metrics::SheathTissue`]), frame by frame, with the quality it reports
/// ([`SurfaceEncoder::encode_scored`]): the measure for frames whose other layers are not
/// annotated, and the data of a quality calibration ([`quality_calibration`]). Refused: a
/// truth or a result without a sheath and a tissue surface, naming the sample.
pub fn sheath_tissue_agreement(enc: &mut dyn SurfaceEncoder, samples: &[Sample]) -> Result<Vec<FrameAgreement>> {
    use crate::metrics::{SheathTissue, agreement};
    let missing = |k: usize, what: &str| Error::InvalidParameter {
        name: "samples",
        value: format!("sample {k}"),
        expected: format!("{what} with a sheath (or catheter) and a tissue (or mucosa) surface"),
    };
    samples
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let scored = enc.encode_scored(FrameView::try_from(&s.image)?)?;
            let truth = SheathTissue::from_set(&s.surfaces).ok_or_else(|| missing(k, "a truth"))?;
            let pred = SheathTissue::from_set(&scored.surfaces).ok_or_else(|| missing(k, "an encoder result"))?;
            let agreement = agreement(&pred, &truth, PRESENCE_THRESHOLD)?;
            Ok(FrameAgreement { agreement, quality: scored.quality.map(|q| q.score) })
        })
        .collect()
}

/// The mean of the frames' agreement: sheath px, tissue px, presence, and the mean quality
/// (NaN when a frame has none, or there is no frame).
pub fn mean_agreement(frames: &[FrameAgreement]) -> (f64, f64, f64, f64) {
    let k = frames.len() as f64;
    let sum = |f: &dyn Fn(&FrameAgreement) -> f64| frames.iter().map(f).sum::<f64>() / k;
    (
        sum(&|f| f.agreement.sheath_px),
        sum(&|f| f.agreement.tissue_px),
        sum(&|f| f.agreement.presence),
        sum(&|f| f.quality.map_or(f64::NAN, f64::from)),
    )
}

/// Whether the quality score means what it says: the frames binned by quality (0 - 0.5,
/// 0.5 - 0.7, 0.7 - 0.85, 0.85 - 0.95, 0.95 - 1), with the mean agreement per bin, as a
/// markdown table. Frames without a quality are left out; empty bins are not printed.
pub fn quality_calibration(frames: &[FrameAgreement]) -> String {
    let mut t = String::from("| quality | frames | sheath px | tissue px | presence |\n|---|---|---|---|---|\n");
    for (lo, hi) in [(0.0, 0.5), (0.5, 0.7), (0.7, 0.85), (0.85, 0.95), (0.95, 1.01)] {
        let sel: Vec<FrameAgreement> =
            frames.iter().filter(|f| f.quality.is_some_and(|q| (lo..hi).contains(&f64::from(q)))).copied().collect();
        if sel.is_empty() {
            continue;
        }
        let (sh, ti, pr, _) = mean_agreement(&sel);
        let _ = writeln!(t, "| {lo:.2} - {:.2} | {} | {sh:.1} | {ti:.1} | {pr:.3} |", f64::min(hi, 1.0), sel.len());
    }
    t
}

/// The sheath / tissue agreement table of several encoders over several test sets, then
/// the [`quality_calibration`] over every frame and encoder: one row per encoder, one
/// column per set, each cell `sheath px / tissue px / presence (q mean quality)`.
/// `on_frame` sees every frame's score (encoder name, sample, agreement), e.g. to log it.
pub fn agreement_report(
    encoders: &mut [(String, Box<dyn SurfaceEncoder>)],
    sets: &[(String, Vec<Sample>)],
    mut on_frame: impl FnMut(&str, &Sample, &FrameAgreement),
) -> Result<String> {
    let mut report = String::from("| encoder |");
    sets.iter().for_each(|(name, _)| report += &format!(" {name} |"));
    report += "\n|---|";
    sets.iter().for_each(|_| report += "---|");
    report.push('\n');
    let mut all = Vec::new();
    for (name, enc) in encoders.iter_mut() {
        let _ = write!(report, "| {name} |");
        for (_, frames) in sets {
            let scored = sheath_tissue_agreement(enc.as_mut(), frames)?;
            frames.iter().zip(&scored).for_each(|(f, s)| on_frame(name, f, s));
            let (sh, ti, pr, q) = mean_agreement(&scored);
            let _ = write!(report, " {sh:.1} / {ti:.1} / {pr:.3} (q {q:.2}) |");
            all.extend(scored);
        }
        report.push('\n');
    }
    report += "\nquality calibration (all encoders and sources): ";
    report += &quality_calibration(&all);
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::Agreement;

    fn frame(q: Option<f32>, sheath_px: f64) -> FrameAgreement {
        FrameAgreement {
            agreement: Agreement { sheath_px, tissue_px: 2.0, presence: 0.9, tissue_alines: 8 },
            quality: q,
        }
    }

    #[test]
    fn calibration_bins_by_quality() {
        let frames = [frame(Some(0.2), 10.0), frame(Some(0.3), 20.0), frame(Some(0.97), 1.0), frame(None, 99.0)];
        let t = quality_calibration(&frames);
        assert!(t.contains("| 0.00 - 0.50 | 2 | 15.0 | 2.0 | 0.900 |"), "{t}");
        assert!(t.contains("| 0.95 - 1.00 | 1 | 1.0 |"), "{t}");
        assert_eq!(t.lines().count(), 4, "header, rule and two bins: {t}");
        let (sh, _, _, q) = mean_agreement(&frames[..3]);
        assert!((sh - 31.0 / 3.0).abs() < 1e-12 && (q - 1.47 / 3.0).abs() < 1e-6);
        assert!(mean_agreement(&frames).3.is_nan(), "a frame without quality");
    }

    #[test]
    fn agreement_of_the_classical_encoder_on_generated_frames() {
        let samples = Task::Oct.generate_many(128, 128, 11 << 56, 2).unwrap();
        let mut enc = crate::PathSearchEncoder::new(crate::PathSearchParams::default()).unwrap();
        let frames = sheath_tissue_agreement(&mut enc, &samples).unwrap();
        assert_eq!(frames.len(), 2);
        assert!(frames.iter().all(|f| f.agreement.sheath_px < 10.0 && f.quality.is_some()), "{frames:?}");
        // An IVUS truth has no tissue surface: refused, naming the sample.
        let ivus = Task::Ivus.generate_many(128, 128, 11 << 56, 1).unwrap();
        let err = sheath_tissue_agreement(&mut enc, &ivus).unwrap_err().to_string();
        assert!(err.contains("sample 0"), "{err}");
    }
}
