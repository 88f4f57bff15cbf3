//! Test helpers shared by the workspace's tests: command-line refusals and option ranges
//! (`tests/suite/hostile_cli.rs`, `oct-cli/tests`, `oct-fed-client/tests`) and the one
//! NaN-aware comparison, [`max_abs_diff`]. Not published; a dev-dependency only.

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

/// One option of a program's `--help`.
#[derive(Debug, Clone, PartialEq)]
pub struct HelpOption {
    /// The long name, without the dashes.
    pub name: String,
    /// Whether it takes a value (`--name <VALUE>`).
    pub takes_value: bool,
    /// Its help text, lines joined by spaces.
    pub help: String,
}

/// The options of a clap `--help` text (both layouts: help beside the option, or on the
/// lines below it).
pub fn help_options(help: &str) -> Vec<HelpOption> {
    let mut out: Vec<HelpOption> = Vec::new();
    for line in help.lines() {
        let t = line.trim_start();
        let head = t.strip_prefix("-").and_then(|r| {
            // `-x, --name` or `--name`
            let r = match r.strip_prefix('-') {
                Some(long) => long,
                None => r.split_once(", --").map(|(_, n)| n)?,
            };
            Some(r)
        });
        match head {
            Some(rest) if line.starts_with("  ") => {
                let name: String = rest.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '-').collect();
                let after = &rest[name.len()..];
                let takes_value = after.trim_start().starts_with('<') || after.starts_with('=');
                let help = after.split_once("  ").map_or("", |(_, h)| h.trim()).to_string();
                out.push(HelpOption { name, takes_value, help });
            }
            _ => {
                if let Some(last) = out.last_mut()
                    && !t.is_empty()
                    && line.starts_with("   ")
                {
                    if !last.help.is_empty() {
                        last.help.push(' ');
                    }
                    last.help.push_str(t);
                }
            }
        }
    }
    out
}

/// The `[range: LO to HI]` a help text states, if any.
pub fn stated_range(help: &str) -> Option<(f64, f64)> {
    let (_, rest) = help.split_once("[range: ")?;
    let (inner, _) = rest.split_once(']')?;
    let (lo, hi) = inner.split_once(" to ")?;
    Some((lo.trim().parse().ok()?, hi.trim().parse().ok()?))
}

/// Checks every numeric option of `program` (with `subcommand` words before the options):
///
/// - every option that takes a value either states `[range: LO to HI]` in its help, or is
///   named in `seeds` (any `u64`) or in `not_numeric` (paths, names, specs), and the two
///   lists name only options that exist;
/// - for a ranged option, each of `LO`, `HI`, `0`, `-1`, `nan`, `inf`, `-inf` and `1e308`
///   is accepted at parse time when inside the stated range, and refused with clap's
///   status 2 and a message naming the option when outside;
/// - a seed takes `0` and `u64::MAX` and refuses `-1`, `nan`, `1.5` and `1e308`, naming
///   the option.
///
/// Acceptance is seen without running the program: the value is followed by an unknown
/// flag, which clap reports only once the value before it was taken.
///
/// Returns the number of options checked.
pub fn check_numeric_options(
    program: &std::path::Path,
    subcommand: &[&str],
    seeds: &[&str],
    not_numeric: &[&str],
) -> usize {
    use std::process::Command;
    const PROBE: &str = "--zz-not-an-option";
    let who = format!("{} {}", program.display(), subcommand.join(" "));
    let out = Command::new(program).args(subcommand).arg("--help").output().expect("run --help");
    assert!(out.status.success(), "{who} --help: {:?}", out.status);
    let help = String::from_utf8_lossy(&out.stdout).to_string();
    let options = help_options(&help);
    for listed in seeds.iter().chain(not_numeric) {
        assert!(options.iter().any(|o| o.name == *listed), "{who}: --{listed} is listed but not in --help");
    }
    let parse = |opt: &str, v: &str| -> (Option<i32>, String) {
        let o = Command::new(program).args(subcommand).arg(format!("--{opt}={v}")).arg(PROBE).output().expect("run");
        (o.status.code(), String::from_utf8_lossy(&o.stderr).to_string() + &String::from_utf8_lossy(&o.stdout))
    };
    let accepted = |opt: &str, v: &str| {
        let (code, msg) = parse(opt, v);
        assert!(msg.contains(PROBE), "{who}: --{opt}={v} is inside the stated range but was refused ({code:?}): {msg}");
    };
    let refused = |opt: &str, v: &str| {
        let (code, msg) = parse(opt, v);
        assert!(!msg.contains(PROBE), "{who}: --{opt}={v} is outside the stated range but was accepted");
        assert_eq!(code, Some(2), "{who}: --{opt}={v}: {msg}");
        assert!(msg.contains(&format!("--{opt}")), "{who}: --{opt}={v}: the message does not name the option: {msg}");
        assert!(!msg.contains("panicked") && !msg.contains(" { "), "{who}: --{opt}={v}: {msg}");
    };
    let mut checked = 0;
    for o in options.iter().filter(|o| o.takes_value) {
        let range = stated_range(&o.help);
        let name = o.name.as_str();
        if seeds.contains(&name) || not_numeric.contains(&name) {
            assert!(range.is_none(), "{who}: --{name} states a range but is listed as a seed or not numeric");
            if seeds.contains(&name) {
                for v in ["0", "18446744073709551615"] {
                    accepted(name, v);
                }
                for v in ["-1", "nan", "1.5", "1e308"] {
                    refused(name, v);
                }
                checked += 1;
            }
            continue;
        }
        let Some((lo, hi)) = range else {
            panic!("{who}: --{name} takes a value but its help states no `[range: LO to HI]` ({:?})", o.help)
        };
        assert!(lo <= hi, "{who}: --{name}: range {lo} to {hi}");
        for v in [
            format!("{lo}"),
            format!("{hi}"),
            "0".into(),
            "-1".into(),
            "nan".into(),
            "inf".into(),
            "-inf".into(),
            "1e308".into(),
        ] {
            let x: f64 = v.parse().expect("a number");
            if x >= lo && x <= hi { accepted(name, &v) } else { refused(name, &v) }
        }
        checked += 1;
    }
    checked
}

/// A number [`max_abs_diff`] compares: `f32` or `f64`, by value or by reference.
pub trait Number: Copy {
    /// The value as `f64`.
    fn value(self) -> f64;
}

impl Number for f32 {
    fn value(self) -> f64 {
        f64::from(self)
    }
}
impl Number for f64 {
    fn value(self) -> f64 {
        self
    }
}
impl Number for &f32 {
    fn value(self) -> f64 {
        f64::from(*self)
    }
}
impl Number for &f64 {
    fn value(self) -> f64 {
        *self
    }
}

/// The largest `|a_i - b_i|` of two sequences of one length, for tests: panics when the
/// lengths differ or when either holds a NaN (a NaN never reads as "no difference", as it
/// does in `fold(0.0, f32::max)`). Equal infinities differ by 0, others by infinity.
pub fn max_abs_diff<A, B>(a: A, b: B) -> f64
where
    A: IntoIterator,
    B: IntoIterator,
    A::Item: Number,
    B::Item: Number,
{
    let (mut a, mut b) = (a.into_iter(), b.into_iter());
    let mut worst = 0.0f64;
    let mut i = 0usize;
    loop {
        match (a.next(), b.next()) {
            (None, None) => return worst,
            (Some(x), Some(y)) => {
                let (x, y) = (x.value(), y.value());
                assert!(!x.is_nan() && !y.is_nan(), "element {i} is NaN ({x} vs {y})");
                let d = if x == y { 0.0 } else { (x - y).abs() };
                worst = worst.max(d);
            }
            _ => panic!("the sequences differ in length (one ends at element {i})"),
        }
        i += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_abs_diff_fails_on_nan_and_length() {
        assert_eq!(max_abs_diff(&[1.0f32, 2.0], &[1.5f32, 2.0]), 0.5);
        assert_eq!(max_abs_diff([f64::INFINITY], [f64::INFINITY]), 0.0);
        assert_eq!(max_abs_diff([1.0f32], [f32::INFINITY]), f64::INFINITY);
        for (a, b) in [([f32::NAN, 0.0], [0.0, 0.0]), ([0.0, 0.0], [0.0, f32::NAN])] {
            assert!(std::panic::catch_unwind(|| max_abs_diff(&a, &b)).is_err());
        }
        assert!(std::panic::catch_unwind(|| max_abs_diff(&[0.0f32, 1.0], &[0.0f32])).is_err());
    }

    #[test]
    fn help_options_reads_both_layouts() {
        let help = "Usage: x [OPTIONS]\n\nOptions:\n      --rate <RATE>\n          Frame rate (Hz).\n          [range: 0.5 to 1000]\n\n      --json  Print JSON\n  -s, --seed <SEED>  Seed [default: 1]\n  -h, --help  Print help\n";
        let o = help_options(help);
        let names: Vec<&str> = o.iter().map(|o| o.name.as_str()).collect();
        assert_eq!(names, ["rate", "json", "seed", "help"]);
        assert!(o[0].takes_value && !o[1].takes_value && o[2].takes_value);
        assert_eq!(stated_range(&o[0].help), Some((0.5, 1000.0)));
        assert_eq!(stated_range(&o[2].help), None);
    }
}
