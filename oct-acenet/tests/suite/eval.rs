//! `eval::evaluate_encoder`: a perfect encoder scores perfectly, renames and surface
//! columns are applied, missing objects are `n/a`, and bad input is refused.

use oct_acenet::data::{Sample, Task};
use oct_acenet::eval::{EvalColumns, evaluate_encoder, markdown_table};
use oct_acenet::{Error, SurfaceEncoder};
use oct_core::{FrameView, Surface, SurfaceSet};

/// Returns the truth of the frame it is shown (looked up by its pixels), with its objects
/// renamed and, optionally, one dropped and every depth shifted.
struct Oracle {
    samples: Vec<Sample>,
    rename: Vec<(String, String)>,
    drop: Option<String>,
    shift: f32,
}

impl SurfaceEncoder for Oracle {
    fn objects(&self) -> Vec<String> {
        self.samples[0].surfaces.surfaces().iter().map(|s| s.name().to_string()).collect()
    }
    fn encode(&mut self, frame: FrameView<'_>) -> oct_acenet::Result<SurfaceSet> {
        let s = self.samples.iter().find(|s| s.image.view() == frame.array()).expect("a test frame");
        let d = (frame.depth() - 1) as f32;
        let out = s
            .surfaces
            .surfaces()
            .iter()
            .filter(|t| self.drop.as_deref() != Some(t.name()))
            .map(|t| {
                let name = self.rename.iter().find(|(a, _)| a == t.name()).map_or(t.name(), |(_, b)| b.as_str());
                let mv = |v: &[f32]| v.iter().map(|x| (x + self.shift).min(d)).collect::<Vec<_>>();
                Surface::new(name, mv(t.upper()), mv(t.lower()), t.presence().to_vec())
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(SurfaceSet::new(out)?)
    }
}

#[test]
fn a_perfect_encoder_scores_one_and_zero_and_a_shifted_one_does_not() {
    let test = Task::Oct.generate_many(96, 128, 77, 3).unwrap();
    let cols = EvalColumns::for_task(Task::Oct);
    assert_eq!(cols.names().last().map(String::as_str), Some("tissue surface"));
    let mut oracle = Oracle { samples: test.clone(), rename: vec![], drop: None, shift: 0.0 };
    let row = evaluate_encoder("oracle", &mut oracle, &[], &cols, &test).unwrap();
    assert_eq!(row.cells.len(), cols.names().len());
    for (name, c) in cols.names().iter().zip(&row.cells) {
        let c = c.expect("every column scored");
        assert_eq!(c.frames, 3);
        assert!(c.mbd.abs() < 1e-9, "{name}: MBD {}", c.mbd);
        if name == "tissue surface" {
            assert!(c.jaccard.is_nan() && c.dice.is_nan(), "a line has no region scores");
        } else {
            assert!((c.jaccard - 1.0).abs() < 1e-9 && (c.dice - 1.0).abs() < 1e-9, "{name}: {c:?}");
        }
    }
    // Renamed objects are mapped back; a dropped one is n/a; a 3 px shift costs about 3 px.
    let renamed: Vec<(String, String)> = vec![("mucosa".into(), "layer-1".into())];
    let mut shifted = Oracle { samples: test.clone(), rename: renamed, drop: Some("muscularis".into()), shift: 3.0 };
    let row = evaluate_encoder("shifted", &mut shifted, &[("layer-1", "mucosa")], &cols, &test).unwrap();
    let names = cols.names();
    let at = |n: &str| row.cells[names.iter().position(|c| c == n).unwrap()];
    assert!(at("muscularis").is_none());
    let m = at("mucosa").expect("renamed back");
    assert!(m.jaccard < 0.99 && m.mbd > 2.0 && m.mbd < 4.0, "{m:?}");
    let s = at("tissue surface").expect("from the mucosa");
    assert!(s.mbd > 2.0 && s.mbd < 4.0, "{s:?}");
    let table = markdown_table("OCT", &cols, &[row]);
    assert!(table.contains("| shifted |") && table.contains(" n/a |") && table.contains(" - / - / "), "{table}");
}

#[test]
fn empty_sets_and_truths_without_the_surface_object_are_refused() {
    let test = Task::Oct.generate_many(96, 128, 78, 1).unwrap();
    let cols = EvalColumns::for_task(Task::Oct);
    let mut oracle = Oracle { samples: test.clone(), rename: vec![], drop: None, shift: 0.0 };
    assert!(matches!(
        evaluate_encoder("x", &mut oracle, &[], &cols, &[]),
        Err(Error::InvalidParameter { name: "samples", .. })
    ));
    let wrong = EvalColumns { objects: vec!["sheath".into()], surfaces: vec![("s".into(), "nothing".into())] };
    let err = evaluate_encoder("x", &mut oracle, &[], &wrong, &test).unwrap_err();
    assert!(err.to_string().contains("nothing"), "{err}");
}

/// `agreement_report`: one row per encoder, one column per set; the oracle agrees to 0 px
/// and a shifted oracle by its shift, and every frame reaches the callback.
#[test]
fn agreement_report_has_a_row_per_encoder_and_a_column_per_set() {
    use oct_acenet::eval::agreement_report;
    let a = Task::Oct.generate_many(96, 128, 81, 2).unwrap();
    let b = Task::Oct.generate_many(96, 128, 91, 2).unwrap();
    let all: Vec<Sample> = a.iter().chain(&b).cloned().collect();
    let oracle = |shift| Oracle { samples: all.clone(), rename: vec![], drop: None, shift };
    let mut encoders: Vec<(String, Box<dyn SurfaceEncoder>)> =
        vec![("exact".into(), Box::new(oracle(0.0))), ("shifted".into(), Box::new(oracle(2.0)))];
    let sets = vec![("first".to_string(), a), ("second".to_string(), b)];
    let mut seen = 0;
    let report = agreement_report(&mut encoders, &sets, |_, _, _| seen += 1).unwrap();
    assert_eq!(seen, 8, "2 encoders x 2 sets x 2 frames");
    let lines: Vec<&str> = report.lines().collect();
    assert_eq!(lines[0], "| encoder | first | second |");
    assert!(lines[2].starts_with("| exact | 0.0 / 0.0 / 1.000"), "{}", lines[2]);
    assert!(lines[3].starts_with("| shifted | 2.0 / 2.0"), "{}", lines[3]);
    assert!(report.contains("quality calibration"));
}
