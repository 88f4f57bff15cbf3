//! Every numeric option of the command lines states its range in `--help` and refuses
//! 0, -1, NaN, infinities and 1e308 where they fall outside it, naming the option
//! (`oct_test_support::check_numeric_options`). An option added without a range, or a
//! range in the help that the parser does not enforce, fails here.

use std::path::Path;

use oct_test_support::check_numeric_options;

fn check(exe: &str, seeds: &[&str], not_numeric: &[&str], at_least: usize) {
    let n = check_numeric_options(Path::new(exe), &[], seeds, not_numeric);
    assert!(n >= at_least, "{exe}: {n} numeric options checked, expected at least {at_least}");
}

#[test]
fn oct_denurd_numeric_options_are_ranged() {
    let paths = ["input", "output", "warp-out", "weights", "reference-stack", "report", "truth"];
    let names = ["device", "estimator", "band", "rotation"];
    check(env!("CARGO_BIN_EXE_oct-denurd"), &[], &[&paths[..], &names[..]].concat(), 9);
}

#[test]
fn oct_segment_numeric_options_are_ranged() {
    let not = ["device", "input", "model", "out", "overlay", "layout", "truth", "labelme"];
    check(env!("CARGO_BIN_EXE_oct-segment"), &[], &not, 5);
}

#[test]
fn oct_synth_numeric_options_are_ranged() {
    let not = [
        "mode",
        "kind",
        "nurd",
        "style",
        "truth-absolute",
        "contact",
        "out",
        "truth",
        "surfaces",
        "png",
        "labelme",
        "dtype",
    ];
    check(env!("CARGO_BIN_EXE_oct-synth"), &["seed", "sheath-seed"], &not, 13);
}

#[test]
fn oct_run_numeric_options_are_ranged() {
    let not = [
        "source",
        "robot",
        "connect",
        "prefix",
        "controller",
        "set",
        "encoder",
        "segment",
        "record",
        "drive",
        "nurd",
        "image",
    ];
    check(env!("CARGO_BIN_EXE_oct-run"), &["seed"], &not, 10);
}

#[test]
fn oct_robot_numeric_options_are_ranged() {
    check(env!("CARGO_BIN_EXE_oct-robot"), &[], &["listen", "prefix", "drive", "log"], 4);
}
