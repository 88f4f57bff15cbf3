//! Hostile input to the example programs, as a user or attacker would give it: absurd
//! counts, bad options, untrusted federated updates, outputs that exist. Every case must
//! end in a clear error (exit status 1 or clap's 2), never a panic (101), an abort (a
//! signal) or a silently wrong result. Each is a regression test for a found defect.
//!
//! The programs are the workspace's examples, which `cargo test` builds beside the tests
//! (`target/<profile>/examples/`).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use oct_acenet::federated::{NamedTensor, Weights};

fn example(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().and_then(Path::parent).unwrap();
    let p = profile_dir.join("examples").join(name);
    assert!(
        p.exists(),
        "{} is not built: run `cargo test` (which builds the examples) or `cargo build --examples`",
        p.display()
    );
    p
}

fn run(name: &str, args: &[&str]) -> Output {
    Command::new(example(name)).args(args).output().unwrap()
}

/// Fails unless the program exited with a clear error: status 1 or 2, a message holding
/// every needle, no panic and no Debug-formatted error.
fn assert_refused(out: &Output, needles: &[&str]) -> String {
    let err = String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    assert!(matches!(out.status.code(), Some(1) | Some(2)), "status {:?}: {err}", out.status);
    assert!(!err.contains("panicked"), "{err}");
    assert!(!err.contains(" { "), "Debug-formatted error: {err}");
    for n in needles {
        assert!(err.contains(n), "expected {n:?} in: {err}");
    }
    err
}

/// `name` inside the folder `d`, as a string for a command line.
fn s(d: &tempfile::TempDir, name: &str) -> String {
    d.path().join(name).display().to_string()
}

fn weights(names: &[(&str, Vec<f32>)]) -> Weights {
    Weights::new(names.iter().map(|(n, v)| NamedTensor::new(*n, vec![v.len()], v.clone()).unwrap()).collect()).unwrap()
}

#[test]
fn synth_and_scan_sim_refuse_absurd_frame_counts_at_once() {
    for frames in ["1000000000", "18446744073709551615"] {
        assert_refused(&run("synth", &["--frames", frames, "--out", "/nonexistent/x.npy"]), &["--frames"]);
        assert_refused(&run("scan-sim", &["--frames", frames]), &["--frames"]);
    }
    // Within the frame bound but too large to write: the bound says how to raise it.
    let e = assert_refused(
        &run("synth", &["--frames", "100000", "--alines", "832", "--depth", "512", "--out", "/nonexistent/x.npy"]),
        &["--max-output-gib"],
    );
    assert!(e.contains("GiB"), "{e}");
}

#[test]
fn outputs_are_checked_before_the_work() {
    let d = tempfile::tempdir().unwrap();
    // scan-sim: a CSV in a folder that does not exist is refused before simulating.
    let csv = d.path().join("missing/run.csv").display().to_string();
    assert_refused(&run("scan-sim", &["--frames", "100000", "--csv", &csv]), &["--csv", "does not exist"]);
    // synth: an existing truth file is refused before generating.
    std::fs::write(d.path().join("truth.npy"), b"precious").unwrap();
    assert_refused(
        &run("synth", &["--frames", "20000", "--out", &s(&d, "v.npy"), "--truth", &s(&d, "truth.npy")]),
        &["exists"],
    );
    assert_eq!(std::fs::read(d.path().join("truth.npy")).unwrap(), b"precious");
    assert!(!d.path().join("v.npy").exists(), "no stream was started");
}

fn write_stream(path: &Path, shape: &[usize]) {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|k| ((k * 7919) % 97) as f32).collect();
    let a = ndarray::ArrayD::from_shape_vec(ndarray::IxDyn(shape), v).unwrap();
    oct_core::io::npy::write(path, a.view(), oct_core::io::WriteMode::CreateNew).unwrap();
}

#[test]
fn denurd_refuses_frames_it_cannot_correct_and_bad_options() {
    let d = tempfile::tempdir().unwrap();
    let thin = d.path().join("depth1.npy");
    write_stream(&thin, &[6, 256, 1]);
    let e = assert_refused(&run("denurd", &["--input", &s(&d, "depth1.npy")]), &["depth"]);
    assert!(!e.contains("[3, 1]"), "{e}");
    let ok = d.path().join("ok.npy");
    write_stream(&ok, &[4, 128, 64]);
    assert_refused(&run("denurd", &["--input", &s(&d, "ok.npy"), "--band=-5:10"]), &["--band", "START", "\"-5\""]);
    assert_refused(&run("denurd", &["--input", &s(&d, "ok.npy"), "--report-frame", "99999"]), &["--report-frame"]);
    assert_refused(&run("denurd", &["--input", &s(&d, "ok.npy"), "--truth", &s(&d, "missing.npy")]), &["--truth"]);
    let big = d.path().join("huge.npy");
    let mut a = ndarray::Array3::<f32>::zeros((2, 64, 32));
    a[[1, 3, 4]] = 3.4e38;
    oct_core::io::npy::write(&big, a.view().into_dyn(), oct_core::io::WriteMode::CreateNew).unwrap();
    let e = assert_refused(&run("denurd", &["--input", &s(&d, "huge.npy")]), &["3.4e38", "finite"]);
    assert!(!e.contains("non-finite"), "{e}");
}

#[test]
fn fed_client_aggregate_trusts_the_server_schema_not_the_first_update() {
    let d = tempfile::tempdir().unwrap();
    let global = weights(&[("fuse.weight", vec![0.0, 0.0]), ("head.bias", vec![0.0])]);
    global.save_dir(d.path().join("global"), false).unwrap();
    // The attacker's update comes first and holds one tensor of its own.
    weights(&[("fuse.weight", vec![100.0, 100.0]), ("evil", vec![1.0])])
        .save_dir(d.path().join("evil"), false)
        .unwrap();
    weights(&[("fuse.weight", vec![1.0, 2.0]), ("head.bias", vec![3.0])]).save_dir(d.path().join("a"), false).unwrap();
    weights(&[("fuse.weight", vec![3.0, 4.0]), ("head.bias", vec![5.0])]).save_dir(d.path().join("b"), false).unwrap();
    let out = run(
        "fed-client",
        &[
            "aggregate",
            "--global",
            &s(&d, "global"),
            "--update",
            &format!("{}:1000", s(&d, "evil")),
            "--update",
            &format!("{}:10", s(&d, "a")),
            "--update",
            &format!("{}:30", s(&d, "b")),
            "--out",
            &s(&d, "agg"),
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let agg = Weights::load_dir(d.path().join("agg")).unwrap();
    assert_eq!(agg.get("fuse.weight").unwrap().values, vec![2.5, 3.5]);
    assert_eq!(agg.get("head.bias").unwrap().values, vec![4.5]);
    assert!(agg.get("evil").is_none());
    assert!(String::from_utf8_lossy(&out.stderr).contains("evil"));

    // One folder spelled two ways counts once; u64::MAX samples are refused.
    let a2 = format!("{}/../a/.", s(&d, "a"));
    let out = run(
        "fed-client",
        &[
            "aggregate",
            "--global",
            &s(&d, "global"),
            "--update",
            &format!("{}:10", s(&d, "a")),
            "--update",
            &format!("{a2}:10"),
            "--update",
            &format!("{}:18446744073709551615", s(&d, "b")),
            "--out",
            &s(&d, "agg2"),
        ],
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("FedAvg of 1 updates (10 samples)"), "{text}");
    assert_eq!(Weights::load_dir(d.path().join("agg2")).unwrap().get("fuse.weight").unwrap().values, vec![1.0, 2.0]);
}

#[test]
fn fed_client_compare_can_fail() {
    let d = tempfile::tempdir().unwrap();
    weights(&[("fuse.weight", vec![1.0, 2.0])]).save_dir(d.path().join("a"), false).unwrap();
    weights(&[("fuse.weight", vec![1.0, 2.0, 3.0])]).save_dir(d.path().join("shape"), false).unwrap();
    weights(&[("other", vec![1.0, 2.0])]).save_dir(d.path().join("names"), false).unwrap();
    let compare = |b: &str, tol: &str| run("fed-client", &["compare", &s(&d, "a"), &s(&d, b), "--tolerance", tol]);
    assert!(compare("a", "0").status.success());
    assert_eq!(compare("shape", "1").status.code(), Some(1));
    assert_eq!(compare("names", "1").status.code(), Some(1));
    assert_refused(&compare("a", "nan"), &["--tolerance"]);
    // NaN in a folder is refused when it is read.
    let dir = d.path().join("nan");
    weights(&[("fuse.weight", vec![1.0, 2.0])]).save_dir(&dir, false).unwrap();
    let v = ndarray::ArrayD::from_shape_vec(ndarray::IxDyn(&[2]), vec![1.0f32, f32::NAN]).unwrap();
    oct_core::io::npy::write(dir.join("fuse.weight.npy"), v.view(), oct_core::io::WriteMode::Overwrite).unwrap();
    assert_refused(&compare("nan", "1e9"), &["NaN"]);
}

#[test]
fn fed_client_refuses_untrained_updates_and_clobbering() {
    let d = tempfile::tempdir().unwrap();
    weights(&[("fuse.weight", vec![1.0, 2.0])]).save_dir(d.path().join("g"), false).unwrap();
    let base = ["train", "--site-dir", "SITE", "--task", "oct", "--received", "G", "--part", "all", "--out", "OUT"];
    let args = |extra: &[&str]| -> Vec<String> {
        base.iter()
            .map(|a| match *a {
                "SITE" => s(&d, "site"),
                "G" => s(&d, "g"),
                "OUT" => s(&d, "out"),
                other => other.to_string(),
            })
            .chain(extra.iter().map(|s| s.to_string()))
            .collect()
    };
    let a = args(&["--local-epochs", "0"]);
    assert_refused(&run("fed-client", &a.iter().map(String::as_str).collect::<Vec<_>>()), &["--local-epochs 0"]);
    let a = args(&["--train-size", "1000000000"]);
    assert_refused(&run("fed-client", &a.iter().map(String::as_str).collect::<Vec<_>>()), &["--train-size"]);
    std::fs::write(d.path().join("metrics.json"), b"precious").unwrap();
    assert_refused(
        &run(
            "fed-client",
            &[
                "evaluate",
                "--site-dir",
                &s(&d, "site"),
                "--received",
                &s(&d, "g"),
                "--part",
                "all",
                "--out",
                &s(&d, "metrics.json"),
            ],
        ),
        &["--overwrite"],
    );
    assert_eq!(std::fs::read(d.path().join("metrics.json")).unwrap(), b"precious");
}

#[test]
fn os_errors_name_their_path_and_zero_intervals_are_refused() {
    let d = tempfile::tempdir().unwrap();
    weights(&[("fuse.weight", vec![1.0, 2.0])]).save_dir(d.path().join("g"), false).unwrap();
    std::fs::write(d.path().join("file"), b"x").unwrap();
    // A site folder below a regular file: ENOTDIR (os error 20) must come with the path.
    let site = d.path().join("file").join("site").display().to_string();
    let out = s(&d, "out");
    let e = assert_refused(
        &run(
            "fed-client",
            &["train", "--site-dir", &site, "--task", "oct", "--received", &s(&d, "g"), "--part", "all", "--out", &out],
        ),
        &["--site-dir"],
    );
    assert!(e.contains(&site) && !e.contains("Os {"), "{e}");
    assert_refused(
        &run("train-acenet", &["--task", "oct", "--val-every", "0", "--minutes", "1", "--out", &s(&d, "train")]),
        &["--val-every 0"],
    );
    assert!(!d.path().join("train").exists(), "refused before creating its output");
}
