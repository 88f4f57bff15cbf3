//! A progress bar for the long commands: frames done, frames/s and time left on a terminal's
//! standard error, nothing when it is not a terminal (a pipe, a log file, CI).

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A bar over `frames` frames labelled `what`; hidden unless standard error is a terminal.
pub fn frames_bar(frames: usize, what: &str) -> ProgressBar {
    let bar = ProgressBar::with_draw_target(Some(frames as u64), ProgressDrawTarget::stderr());
    if let Ok(style) = ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} frames  {per_sec}  {eta} left") {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(what.to_string());
    bar
}
