//! The picture of a recorded pipeline session: en-face before and after NURD correction,
//! one B-scan with its surfaces, force and bending over time, and the latency per frame.
//!
//! ```text
//! cargo run --release -p oct-cli --bin oct-run -- --frames 650 --record run1 --record-raw
//! cargo run --release --example pipeline-view -- run1            # writes run1/session.png
//! ```

mod common;

use std::path::PathBuf;

use clap::Parser;

#[derive(Parser, Debug)]
#[command(about = "Draw a recorded oct-pipeline session (en face, B-scan, force, bending, latency)")]
struct Args {
    /// The recording folder (`oct-run --record DIR`).
    dir: PathBuf,
    /// The picture to write (default DIR/session.png; never over an existing file).
    #[arg(long)]
    out: Option<PathBuf>,
}

fn main() {
    common::exit_on_error(run(Args::parse()));
}

fn run(a: Args) -> common::AnyResult {
    let out = a.out.unwrap_or_else(|| a.dir.join("session.png"));
    oct_core::io::check_writable(&out, oct_core::io::WriteMode::CreateNew).map_err(|e| format!("--out: {e}"))?;
    common::session::session_figure(&a.dir, &out)?;
    println!("wrote {}", out.display());
    Ok(())
}
