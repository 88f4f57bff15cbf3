//! Hostile input to `oct-denurd`, `oct-segment` and `oct-synth`, as a user or attacker would give it.
//! Every case must end in a clear error (exit status 1 or clap's 2), never a panic (101),
//! an abort (a signal) or a silently wrong result, and nothing the user had is replaced.

use std::path::Path;
use std::process::{Command, Output};

use oct_test_support::assert_refused;

fn run(exe: &str, args: &[&str]) -> Output {
    Command::new(exe).args(args).output().unwrap()
}

fn denurd(args: &[&str]) -> Output {
    run(env!("CARGO_BIN_EXE_oct-denurd"), args)
}

fn segment(args: &[&str]) -> Output {
    run(env!("CARGO_BIN_EXE_oct-segment"), args)
}

fn synth(args: &[&str]) -> Output {
    run(env!("CARGO_BIN_EXE_oct-synth"), args)
}

fn s(d: &tempfile::TempDir, name: &str) -> String {
    d.path().join(name).display().to_string()
}

fn write_stream(path: &Path, shape: &[usize]) {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|k| ((k * 7919) % 97) as f32 / 97.0).collect();
    let a = ndarray::ArrayD::from_shape_vec(ndarray::IxDyn(shape), v).unwrap();
    oct_core::io::npy::write(path, a.view(), oct_core::io::WriteMode::CreateNew).unwrap();
}

#[test]
fn denurd_refuses_frames_it_cannot_correct_and_bad_options() {
    let d = tempfile::tempdir().unwrap();
    write_stream(&d.path().join("depth1.npy"), &[6, 256, 1]);
    let e = assert_refused(&denurd(&["--input", &s(&d, "depth1.npy")]), &["depth"]);
    assert!(!e.contains("[3, 1]"), "{e}");
    write_stream(&d.path().join("ok.npy"), &[4, 128, 64]);
    let ok = s(&d, "ok.npy");
    assert_refused(&denurd(&["--input", &ok, "--band=-5:10"]), &["--band", "START", "\"-5\""]);
    assert_refused(&denurd(&["--input", &ok, "--report-frame", "99999"]), &["--report-frame"]);
    assert_refused(&denurd(&["--input", &ok, "--truth", &s(&d, "missing.npy")]), &["--truth"]);
    assert_refused(&denurd(&[]), &["--input"]);
    let mut a = ndarray::Array3::<f32>::zeros((2, 64, 32));
    a[[1, 3, 4]] = 3.4e38;
    oct_core::io::npy::write(d.path().join("huge.npy"), a.view().into_dyn(), oct_core::io::WriteMode::CreateNew)
        .unwrap();
    let e = assert_refused(&denurd(&["--input", &s(&d, "huge.npy")]), &["3.4e38", "finite"]);
    assert!(!e.contains("non-finite"), "{e}");
    // An existing output is refused before the work, and kept.
    std::fs::write(d.path().join("mine.npy"), b"precious").unwrap();
    assert_refused(&denurd(&["--input", &ok, "--output", &s(&d, "mine.npy")]), &["exists", "--overwrite"]);
    assert_eq!(std::fs::read(d.path().join("mine.npy")).unwrap(), b"precious");
}

#[test]
fn segment_refuses_bad_models_inputs_and_existing_outputs_before_the_work() {
    let d = tempfile::tempdir().unwrap();
    write_stream(&d.path().join("ok.npy"), &[2, 96, 64]);
    let ok = s(&d, "ok.npy");
    let out = s(&d, "s.npy");
    assert_refused(
        &segment(&["--input", &ok, "--out", &out, "--model", "no/such/model"]),
        &["no/such/model", "oct-catheter"],
    );
    assert_refused(&segment(&["--input", &ok, "--out", &out, "--model", "guided:classical"]), &["guided"]);
    assert_refused(&segment(&["--input", &ok, "--out", &out, "--batch", "0"]), &["--batch"]);
    assert_refused(&segment(&["--input", &s(&d, "x.txt"), "--out", &out, "--model", "classical"]), &["x.txt"]);
    std::fs::write(d.path().join("s.json"), b"precious").unwrap();
    assert_refused(&segment(&["--input", &ok, "--out", &out, "--model", "classical"]), &["s.json", "exists"]);
    assert_eq!(std::fs::read(d.path().join("s.json")).unwrap(), b"precious");
    assert!(!d.path().join("s.npy").exists(), "nothing written");
    // An existing overlay is refused before the surfaces are written.
    std::fs::create_dir(d.path().join("pics")).unwrap();
    std::fs::write(d.path().join("pics/overlay_001.png"), b"mine").unwrap();
    let out2 = s(&d, "t.npy");
    assert_refused(
        &segment(&["--input", &ok, "--out", &out2, "--model", "classical", "--overlay", &s(&d, "pics")]),
        &["overlay_001.png", "exists"],
    );
    assert!(!d.path().join("t.npy").exists(), "refused before the work");
}

#[test]
fn synth_refuses_absurd_counts_and_existing_outputs_at_once() {
    for frames in ["1000000000", "18446744073709551615"] {
        assert_refused(&synth(&["--frames", frames, "--out", "/nonexistent/x.npy"]), &["--frames"]);
    }
    // Within the frame bound but too large to write: the bound says how to raise it.
    let e = assert_refused(
        &synth(&["--frames", "100000", "--alines", "832", "--depth", "512", "--out", "/nonexistent/x.npy"]),
        &["--max-output-gib"],
    );
    assert!(e.contains("GiB"), "{e}");
    // An existing truth file is refused before generating.
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("truth.npy"), b"precious").unwrap();
    assert_refused(
        &synth(&["--frames", "20000", "--out", &s(&d, "v.npy"), "--truth", &s(&d, "truth.npy")]),
        &["exists"],
    );
    assert_eq!(std::fs::read(d.path().join("truth.npy")).unwrap(), b"precious");
    assert!(!d.path().join("v.npy").exists(), "no stream was started");
}

fn oct_run(args: &[&str]) -> Output {
    run(env!("CARGO_BIN_EXE_oct-run"), args)
}

#[test]
fn run_refuses_bad_sources_settings_and_recordings() {
    let d = tempfile::tempdir().unwrap();
    assert_refused(&oct_run(&["--source", &s(&d, "missing.npy")]), &["--source", "missing.npy"]);
    std::fs::write(d.path().join("notes.txt"), b"x").unwrap();
    assert_refused(&oct_run(&["--source", &s(&d, "notes.txt")]), &["--source", ".npy"]);
    assert_refused(&oct_run(&["--frames", "0"]), &["frames"]);
    assert_refused(&oct_run(&["--rate=-1"]), &["--rate"]);
    assert_refused(&oct_run(&["--image", "10x10"]), &["--image", "832x512"]);
    assert_refused(&oct_run(&["--segment", "sideways"]), &["segment", "corrected or raw"]);
    assert_refused(&oct_run(&["--controller", "nonsense"]), &["controller"]);
    assert_refused(&oct_run(&["--robot", "zenoh"]), &["--robot zenoh", "replay a file"]);
    // A recording is never written over another.
    std::fs::create_dir(d.path().join("rec")).unwrap();
    std::fs::write(d.path().join("rec/keep.txt"), b"mine").unwrap();
    assert_refused(&oct_run(&["--frames", "5", "--record", &s(&d, "rec")]), &["--record"]);
    assert_eq!(std::fs::read(d.path().join("rec/keep.txt")).unwrap(), b"mine");
    // A robot that is not there: a clear error naming the endpoint, not a hang.
    write_stream(&d.path().join("ok.npy"), &[3, 96, 64]);
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    assert_refused(
        &oct_run(&["--source", &s(&d, "ok.npy"), "--robot", "zenoh", "--connect", &endpoint]),
        &["--connect", &endpoint],
    );
    assert_refused(&oct_run(&["--source", &s(&d, "ok.npy"), "--robot", "zenoh", "--connect", "udp/x"]), &["endpoint"]);
}

#[test]
fn robot_refuses_bad_settings() {
    let d = tempfile::tempdir().unwrap();
    let robot = env!("CARGO_BIN_EXE_oct-robot");
    assert_refused(&run(robot, &["--rate", "0"]), &["--rate"]);
    assert_refused(&run(robot, &["--listen", "somewhere"]), &["endpoint", "tcp/HOST:PORT"]);
    std::fs::write(d.path().join("log.jsonl"), b"mine").unwrap();
    assert_refused(&run(robot, &["--log", &s(&d, "log.jsonl")]), &["--log"]);
    assert_eq!(std::fs::read(d.path().join("log.jsonl")).unwrap(), b"mine");
}
