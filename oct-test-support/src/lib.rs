//! Test helpers shared by the workspace's command-line tests (`tests/suite/hostile_cli.rs`,
//! `oct-cli/tests`, `oct-fed-client/tests`). Not published; a dev-dependency only.

use std::process::Output;

/// Fails unless the program exited with a clear error: status 1 or 2 (clap's), a message
/// on stderr or stdout holding every needle, no panic and no Debug-formatted error
/// (` { `). Returns the message, for further checks.
pub fn assert_refused(out: &Output, needles: &[&str]) -> String {
    let err = String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    assert!(matches!(out.status.code(), Some(1) | Some(2)), "status {:?}: {err}", out.status);
    assert!(!err.contains("panicked"), "{err}");
    assert!(!err.contains(" { "), "Debug-formatted error: {err}");
    for n in needles {
        assert!(err.contains(n), "expected {n:?} in: {err}");
    }
    err
}
