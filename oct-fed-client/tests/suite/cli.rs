//! The `fed-client` binary as the Flower app calls it: exit codes and what it writes.

use std::path::Path;
use std::process::{Command, Output};

fn fed_client(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fed-client")).args(args).output().expect("fed-client runs")
}

fn path(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 temporary path")
}

#[test]
fn init_aggregate_and_compare_through_the_binary() {
    let t = tempfile::tempdir().unwrap();
    let (a, b, c, agg) = (t.path().join("a"), t.path().join("b"), t.path().join("c"), t.path().join("agg"));
    for (dir, seed) in [(&a, "1"), (&b, "1"), (&c, "2")] {
        let o = fed_client(&["init", "--tiny", "--seed", seed, "--out", path(dir)]);
        assert!(o.status.success(), "init: {}", String::from_utf8_lossy(&o.stderr));
        assert!(dir.join("index.json").is_file());
    }
    // The same seed gives the same network, another seed another one.
    assert!(fed_client(&["compare", path(&a), path(&b), "--tolerance", "0"]).status.success());
    let o = fed_client(&["compare", path(&a), path(&c), "--tolerance", "0"]);
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stdout));
    // FedAvg of one update is that update.
    let update = format!("{}:5", path(&c));
    let o = fed_client(&["aggregate", "--global", path(&a), "--update", &update, "--out", path(&agg)]);
    assert!(o.status.success(), "aggregate: {}", String::from_utf8_lossy(&o.stderr));
    assert!(fed_client(&["compare", path(&agg), path(&c), "--tolerance", "1e-6"]).status.success());
    // Nothing is overwritten without asking; a bad device is named.
    let o = fed_client(&["init", "--tiny", "--out", path(&a)]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("error"), "{}", String::from_utf8_lossy(&o.stderr));
    let o = fed_client(&["--device", "tpu:0", "init", "--tiny", "--out", path(&t.path().join("d"))]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("tpu:0"), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!t.path().join("d").exists());
}
