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

use oct_core::{Surface, SurfaceSet};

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
    enc.encode(first.image.view())?; // warm-up
    for s in samples {
        let t0 = Instant::now();
        let pred = enc.encode(s.image.view())?;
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
