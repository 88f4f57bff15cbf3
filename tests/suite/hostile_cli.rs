//! Hostile input to the example programs, as a user or attacker would give it: absurd
//! counts, bad options, outputs that exist (the `fed-client` binary's own cases are in
//! `oct-fed-client/tests/suite/hostile.rs`, the `oct-denurd`, `oct-segment` and `oct-synth` command lines' in
//! `oct-cli/tests/suite/hostile.rs`). Every case must
//! end in a clear error (exit status 1 or clap's 2), never a panic (101), an abort (a
//! signal) or a silently wrong result. Each is a regression test for a found defect.
//!
//! The programs are the workspace's examples, which `cargo test` builds beside the tests
//! (`target/<profile>/examples/`).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use oct_test_support::assert_refused;

pub(crate) fn example(name: &str) -> PathBuf {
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

/// `name` inside the folder `d`, as a string for a command line.
fn s(d: &tempfile::TempDir, name: &str) -> String {
    d.path().join(name).display().to_string()
}

#[test]
fn scan_sim_refuses_absurd_frame_counts_and_missing_folders_at_once() {
    for frames in ["1000000000", "18446744073709551615"] {
        assert_refused(&run("scan-sim", &["--frames", frames]), &["--frames"]);
    }
    let d = tempfile::tempdir().unwrap();
    // A CSV in a folder that does not exist is refused before simulating.
    let csv = d.path().join("missing/run.csv").display().to_string();
    assert_refused(&run("scan-sim", &["--frames", "100000", "--csv", &csv]), &["--csv", "does not exist"]);
}

#[test]
fn zero_intervals_are_refused_before_any_output() {
    let d = tempfile::tempdir().unwrap();
    assert_refused(
        &run("train-acenet", &["--task", "oct", "--val-every", "0", "--minutes", "1", "--out", &s(&d, "train")]),
        &["--val-every", "0 is outside 1 to"],
    );
    assert!(!d.path().join("train").exists(), "refused before creating its output");
}
