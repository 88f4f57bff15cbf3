//! Helpers shared by the examples (included with `mod common;`).
#![allow(dead_code)]

pub mod plot;
pub mod session;

/// What an example's body returns.
pub type AnyResult = Result<(), Box<dyn std::error::Error>>;

/// The end of every example's `main`: on failure prints `error: ...` with the message in
/// words (a `main` that returned the error would print its `Debug` form) and exits with
/// status 1.
pub fn exit_on_error(result: AnyResult) {
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

/// Display value in [0, 1] to u8.
pub fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// The source revision for manifests: `git rev-parse --short HEAD` of this repository (run
/// in the source folder, so a copied binary still finds it), with `-dirty` when the work
/// tree has uncommitted changes; `unknown` without git.
pub fn git_revision() -> String {
    let root = env!("CARGO_MANIFEST_DIR");
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .current_dir(root)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match git(&["rev-parse", "--short", "HEAD"]) {
        Some(rev) => match git(&["status", "--porcelain", "--untracked-files=no"]) {
            Some(s) if !s.is_empty() => format!("{rev}-dirty"),
            _ => rev,
        },
        None => "unknown".into(),
    }
}

/// The command-line spelling of a `clap::ValueEnum` value (for messages and reports).
pub fn cli_name<T: clap::ValueEnum>(v: &T) -> String {
    v.to_possible_value().map_or_else(String::new, |p| p.get_name().to_string())
}

/// A progress bar over `frames` frames (frames/s, time left), drawn on stderr when it is a
/// terminal and hidden otherwise.
pub fn frames_bar(frames: usize, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(frames as u64);
    let style = indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} frames  {per_sec}  {eta} left")
        .expect("a valid template")
        .progress_chars("=> ");
    bar.set_style(style);
    bar.set_message(what.to_string());
    bar
}

/// A progress bar over a training budget of `minutes` (positions in seconds), drawn on
/// stderr when it is a terminal and hidden otherwise.
pub fn budget_bar(minutes: f64) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new((minutes * 60.0).round().max(1.0) as u64);
    let style = indicatif::ProgressStyle::with_template("[{bar:30}] {elapsed_precise} of the budget  {msg}")
        .expect("a valid template")
        .progress_chars("#>.");
    bar.set_style(style);
    bar
}
