//! The streaming command lines give byte for byte what the whole-stream library path gives:
//! on the bundled sample and on a 600-frame stream.

use std::path::Path;
use std::process::Command;

use ndarray::{Array2, Array3, Axis};
use oct_core::NonFinitePolicy;
use oct_core::io::{self, WriteMode, npy};
use oct_denurd::{CorrelationParams, FusionParams, GraphSearch, Reference, SheathRotation, Stabilizer};

const SAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/data/sample_oct.npy");

/// The whole stream corrected in memory with the settings `oct-denurd` uses by default,
/// written as the command writes it: the corrected stream and the warps.
fn whole_stream_path(input: &Path, out: &Path, warps_out: &Path) {
    let raw = io::read_stream(input, NonFinitePolicy::Reject).unwrap().into_inner();
    let (n, h, w) = raw.dim();
    let mut stab = Stabilizer::builder()
        .correlation(CorrelationParams { window: 64, patch: 3, normalize_rows: true })
        .warp_estimator(Box::new(GraphSearch::default()))
        .rotation_estimator(Box::new(SheathRotation::default()))
        .fusion(FusionParams { kp: 0.85, ki: 1e-4, ..FusionParams::default() })
        .absolute_warp(true)
        .loop_check(Some(oct_denurd::stabilizer::LOOP_PERIOD))
        .reference(Reference::FirstFrame)
        .build()
        .unwrap();
    let mut fixed = Array3::<f32>::zeros((n, h, w));
    let mut warps = Array2::<f32>::zeros((n, h));
    for k in 0..n {
        let o = stab.push(raw.index_axis(Axis(0), k)).unwrap();
        fixed.index_axis_mut(Axis(0), k).assign(&o.frame);
        warps.row_mut(k).assign(&ndarray::ArrayView1::from(o.warp.as_slice()));
    }
    npy::write(out, fixed.view().into_dyn(), WriteMode::CreateNew).unwrap();
    npy::write(warps_out, warps.view().into_dyn(), WriteMode::CreateNew).unwrap();
}

fn denurd(input: &Path, out: &Path, warps: &Path) {
    let run = Command::new(env!("CARGO_BIN_EXE_oct-denurd"))
        .arg("--input")
        .arg(input)
        .arg("--output")
        .arg(out)
        .arg("--warp-out")
        .arg(warps)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
}

fn assert_same_bytes(a: &Path, b: &Path) {
    let (x, y) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    assert!(x == y, "{} and {} differ ({} vs {} bytes)", a.display(), b.display(), x.len(), y.len());
}

#[test]
fn streamed_correction_equals_the_whole_stream_path_on_the_sample() {
    let d = tempfile::tempdir().unwrap();
    let p = |n: &str| d.path().join(n);
    denurd(Path::new(SAMPLE), &p("c.npy"), &p("w.npy"));
    whole_stream_path(Path::new(SAMPLE), &p("c_whole.npy"), &p("w_whole.npy"));
    assert_same_bytes(&p("c.npy"), &p("c_whole.npy"));
    assert_same_bytes(&p("w.npy"), &p("w_whole.npy"));
}

#[test]
fn streamed_correction_equals_the_whole_stream_path_on_600_frames() {
    let d = tempfile::tempdir().unwrap();
    let p = |n: &str| d.path().join(n);
    let synth = Command::new(env!("CARGO_BIN_EXE_oct-synth"))
        .args(["--frames", "600", "--alines", "128", "--depth", "64", "--seed", "5", "--dtype", "u8"])
        .arg("--out")
        .arg(p("long.npy"))
        .output()
        .unwrap();
    assert!(synth.status.success(), "{}", String::from_utf8_lossy(&synth.stderr));
    denurd(&p("long.npy"), &p("c.npy"), &p("w.npy"));
    whole_stream_path(&p("long.npy"), &p("c_whole.npy"), &p("w_whole.npy"));
    assert_same_bytes(&p("c.npy"), &p("c_whole.npy"));
    assert_same_bytes(&p("w.npy"), &p("w_whole.npy"));
    // And segmentation of the corrected stream, batch by batch, equals one pass over all
    // frames.
    let seg = Command::new(env!("CARGO_BIN_EXE_oct-segment"))
        .args(["--model", "classical", "--batch", "7"])
        .arg("--input")
        .arg(p("c.npy"))
        .arg("--out")
        .arg(p("s.npy"))
        .output()
        .unwrap();
    assert!(seg.status.success(), "{}", String::from_utf8_lossy(&seg.stderr));
    let frames = oct_core::io::frames::read_frames(p("c.npy"), &Default::default()).unwrap();
    let mut enc = oct_acenet::ModelSpec::default_oct().open(&burn::prelude::Device::flex(), 16).unwrap();
    let views: Vec<_> = frames.frames.iter().map(oct_core::PolarFrame::checked).collect();
    let sets = oct_acenet::encode_all(&mut enc, &views, 600).unwrap();
    let whole = oct_core::SurfaceSet::stack(&sets).unwrap();
    npy::write(p("s_whole.npy"), whole.view().into_dyn(), WriteMode::CreateNew).unwrap();
    assert_same_bytes(&p("s.npy"), &p("s_whole.npy"));
}

#[test]
fn synth_streams_tiff_for_both_kinds_and_refuses_other_extensions() {
    let d = tempfile::tempdir().unwrap();
    let p = |n: &str| d.path().join(n);
    for (kind, name) in [("oct", "a.tif"), ("catheter", "b.tif")] {
        let run = Command::new(env!("CARGO_BIN_EXE_oct-synth"))
            .args(["--kind", kind, "--frames", "5", "--alines", "64", "--depth", "48", "--seed", "2", "--dtype", "u8"])
            .arg("--out")
            .arg(p(name))
            .output()
            .unwrap();
        assert!(run.status.success(), "{kind}: {}", String::from_utf8_lossy(&run.stderr));
        let r = io::open_frames(p(name), &io::StreamParams::default()).unwrap();
        assert_eq!((r.info().frames, r.info().frame_size, r.info().dtype), (5, (64, 48), io::DType::U8), "{kind}");
    }
    let run = Command::new(env!("CARGO_BIN_EXE_oct-synth"))
        .args(["--frames", "3", "--alines", "64", "--depth", "48"])
        .arg("--out")
        .arg(p("8.xyz"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && err.contains("8.xyz") && err.contains(".npy"), "{err}");
    assert!(!p("8.xyz").exists());
}
