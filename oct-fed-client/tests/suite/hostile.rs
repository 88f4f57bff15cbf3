//! Hostile input to the `fed-client` binary, as an untrusted federation peer or a careless
//! operator would give it: updates that disagree with the server's schema, untrained
//! updates, outputs that exist, paths that cannot be folders. Every case must end in a
//! clear error (exit status 1 or clap's 2), never a panic (101), an abort or a silently
//! wrong result. Each is a regression test for a found defect.

use std::process::{Command, Output};

use oct_test_support::assert_refused;

use oct_acenet::federated::{NamedTensor, Weights};

fn fed_client(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fed-client")).args(args).output().unwrap()
}

/// `name` inside the folder `d`, as a string for a command line.
fn s(d: &tempfile::TempDir, name: &str) -> String {
    d.path().join(name).display().to_string()
}

fn weights(names: &[(&str, Vec<f32>)]) -> Weights {
    Weights::new(names.iter().map(|(n, v)| NamedTensor::new(*n, vec![v.len()], v.clone()).unwrap()).collect()).unwrap()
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
    let out = fed_client(&[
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
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let agg = Weights::load_dir(d.path().join("agg")).unwrap();
    assert_eq!(agg.get("fuse.weight").unwrap().values, vec![2.5, 3.5]);
    assert_eq!(agg.get("head.bias").unwrap().values, vec![4.5]);
    assert!(agg.get("evil").is_none());
    assert!(String::from_utf8_lossy(&out.stderr).contains("evil"));

    // One folder spelled two ways counts once; u64::MAX samples are refused.
    let a2 = format!("{}/../a/.", s(&d, "a"));
    let out = fed_client(&[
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
    ]);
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
    let compare = |b: &str, tol: &str| fed_client(&["compare", &s(&d, "a"), &s(&d, b), "--tolerance", tol]);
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
    assert_refused(
        &fed_client(&a.iter().map(String::as_str).collect::<Vec<_>>()),
        &["--local-epochs", "0 is outside 1 to 1000"],
    );
    let a = args(&["--train-size", "1000000000"]);
    assert_refused(&fed_client(&a.iter().map(String::as_str).collect::<Vec<_>>()), &["--train-size"]);
    std::fs::write(d.path().join("metrics.json"), b"precious").unwrap();
    assert_refused(
        &fed_client(&[
            "evaluate",
            "--site-dir",
            &s(&d, "site"),
            "--received",
            &s(&d, "g"),
            "--part",
            "all",
            "--out",
            &s(&d, "metrics.json"),
        ]),
        &["--overwrite"],
    );
    assert_eq!(std::fs::read(d.path().join("metrics.json")).unwrap(), b"precious");
}

#[test]
fn os_errors_name_their_path() {
    let d = tempfile::tempdir().unwrap();
    weights(&[("fuse.weight", vec![1.0, 2.0])]).save_dir(d.path().join("g"), false).unwrap();
    std::fs::write(d.path().join("file"), b"x").unwrap();
    // A site folder below a regular file: ENOTDIR (os error 20) must come with the path.
    let site = d.path().join("file").join("site").display().to_string();
    let out = s(&d, "out");
    let e = assert_refused(
        &fed_client(&[
            "train",
            "--site-dir",
            &site,
            "--task",
            "oct",
            "--received",
            &s(&d, "g"),
            "--part",
            "all",
            "--out",
            &out,
        ]),
        &["--site-dir"],
    );
    assert!(e.contains(&site) && !e.contains("Os {"), "{e}");
}

/// Every numeric option of every subcommand states its range in `--help` and refuses the
/// values outside it, naming the option (`oct_test_support::check_numeric_options`).
#[test]
fn fed_client_numeric_options_are_ranged() {
    let exe = std::path::Path::new(env!("CARGO_BIN_EXE_fed-client"));
    let check = oct_test_support::check_numeric_options;
    assert_eq!(check(exe, &["init"], &["seed"], &["device", "out"]), 1);
    let not = ["device", "site-dir", "task", "received", "part", "out", "stage", "log", "data"];
    assert_eq!(check(exe, &["train"], &["seed"], &not), 5);
    assert_eq!(check(exe, &["evaluate"], &[], &["device", "site-dir", "received", "part", "out"]), 0);
    assert_eq!(check(exe, &["aggregate"], &[], &["device", "global", "part", "update", "out"]), 0);
    assert_eq!(check(exe, &["compare"], &[], &["device", "part"]), 1);
}
