//! The command lines on a small generated stream: outputs of the promised shapes, and a
//! correction that beats doing nothing.

use std::process::Command;

use ndarray::Axis;
use oct_core::io::npy;

/// The workspace's bundled sample: 16 frames of 832 x 256 with NURD, and its true warps.
const SAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/data/sample_oct.npy");
const SAMPLE_WARP: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/data/sample_oct_warp.npy");

#[test]
fn denurd_corrects_the_sample_and_segment_reads_the_result_back() {
    let d = tempfile::tempdir().unwrap();
    let p = |n: &str| d.path().join(n).display().to_string();
    let out = Command::new(env!("CARGO_BIN_EXE_oct-denurd"))
        .args(["--input", SAMPLE, "--output", &p("c.npy"), "--warp-out", &p("w.npy")])
        .args(["--truth", SAMPLE_WARP, "--report", &p("report")])
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    let c = npy::read_f32(d.path().join("c.npy"), 3).unwrap();
    assert_eq!(c.shape(), &[16, 832, 256]);
    assert_eq!(npy::read_f32(d.path().join("w.npy"), 2).unwrap().shape(), &[16, 832]);
    for f in ["enface_before.png", "enface_after.png", "rgb_before.png", "rgb_after.png"] {
        assert!(d.path().join("report").join(f).exists(), "{f}");
    }
    // "uncorrected A px^2, corrected B px^2": B must be below A.
    let line = log.lines().find(|l| l.starts_with("warp MSE")).expect("a warp MSE line");
    let nums: Vec<f64> = line.split_whitespace().filter_map(|w| w.parse().ok()).collect();
    assert!(nums.len() >= 2 && nums[1] < 0.1 * nums[0], "{line}");

    let out = Command::new(env!("CARGO_BIN_EXE_oct-segment"))
        .args(["--input", &p("c.npy"), "--model", "classical", "--out", &p("s.npy"), "--overlay", &p("pics")])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = npy::read_f32(d.path().join("s.npy"), 4).unwrap();
    assert_eq!(s.shape(), &[16, 2, 3, 832]);
    let side: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("s.json")).unwrap()).unwrap();
    assert_eq!(side["objects"], serde_json::json!(["sheath", "tissue"]));
    assert_eq!(side["frames"].as_array().unwrap().len(), 16);
    assert!(s.index_axis(Axis(0), 0).iter().all(|v| v.is_finite()));
    assert!(d.path().join("pics/overlay_007.png").exists());
}

#[test]
fn synth_writes_a_stream_with_its_truth_that_denurd_corrects() {
    let d = tempfile::tempdir().unwrap();
    let p = |n: &str| d.path().join(n).display().to_string();
    let out = Command::new(env!("CARGO_BIN_EXE_oct-synth"))
        .args(["--frames", "6", "--alines", "256", "--depth", "96", "--seed", "3"])
        .args(["--out", &p("v.npy"), "--truth", &p("w.npy"), "--surfaces", &p("s.npy")])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(npy::read_f32(d.path().join("v.npy"), 3).unwrap().shape(), &[6, 256, 96]);
    let truth = npy::read_f32(d.path().join("w.npy"), 2).unwrap();
    assert_eq!(truth.shape(), &[6, 256]);
    assert!(truth.index_axis(Axis(0), 0).iter().all(|&v| v == 0.0), "frame 0 is the reference");
    assert!(truth.iter().any(|&v| v.abs() > 0.5), "the later frames carry NURD");
    let out = Command::new(env!("CARGO_BIN_EXE_oct-denurd"))
        .args(["--input", &p("v.npy"), "--truth", &p("w.npy")])
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{log}{}", String::from_utf8_lossy(&out.stderr));
    let line = log.lines().find(|l| l.starts_with("warp MSE")).expect("a warp MSE line");
    let nums: Vec<f64> = line.split_whitespace().filter_map(|w| w.parse().ok()).collect();
    assert!(nums[1] < nums[0], "{line}");
}
