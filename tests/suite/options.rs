//! Every numeric option of the example programs states its range in `--help` and refuses
//! 0, -1, NaN, infinities and 1e308 where they fall outside it, naming the option
//! (`oct_test_support::check_numeric_options`; the command lines' own are in
//! `oct-cli/tests/suite/options.rs` and `oct-fed-client/tests/suite/hostile.rs`). The
//! `acenet`, `denurd` and `gallery` examples take no options (a model name, nothing).

use oct_test_support::check_numeric_options;

use crate::hostile_cli::example;

fn check(name: &str, seeds: &[&str], not_numeric: &[&str], at_least: usize) {
    let n = check_numeric_options(&example(name), &[], seeds, not_numeric);
    assert!(n >= at_least, "{name}: {n} numeric options checked, expected at least {at_least}");
}

#[test]
fn denurd_examples_numeric_options_are_ranged() {
    check("denurd-calibrate", &[], &["input", "out"], 7);
    let not = ["scenes", "conditions", "out", "set", "weights", "source", "styles", "runs", "internal-runs"];
    check("denurd-eval", &["seed"], &not, 6);
    check("train-denurd", &["seed"], &["device", "branch", "out", "source", "hold-out", "init"], 6);
    check("scan-view", &[], &["input", "truth", "out", "band"], 1);
}

#[test]
fn acenet_examples_numeric_options_are_ranged() {
    let not = ["oct-model", "ivus-model", "ablation", "out", "models", "sources", "native-alines", "native-depth"];
    check("acenet-eval", &["first-seed"], &not, 3);
    let not = [
        "device",
        "task",
        "sources",
        "native-alines",
        "native-depth",
        "init",
        "out",
        "data",
        "val-alines",
        "layout",
        "labels",
        "ablation",
        "unlabelled",
        "teacher",
    ];
    check("train-acenet", &["seed"], &not, 9);
    check("fed-sim", &["seed"], &["sites", "strategy", "out", "merge"], 8);
}

#[test]
fn control_examples_numeric_options_are_ranged() {
    check("kinematics-demo", &[], &["mount", "figure"], 5);
    check("scan-experiments", &["seed"], &["out", "controller", "segment"], 6);
    let not =
        ["controller", "set", "motion", "arm-translation", "drive", "encoder", "csv", "out", "through", "segment"];
    check("scan-sim", &["seed"], &not, 7);
    check("pipeline-view", &[], &["out"], 0);
}
