//! `oct-robot`: the simulated STRAS-like robot in its own process, commanded over Zenoh by
//! `oct-run --robot zenoh` (`oct_pipeline::transport`).
//!
//! ```text
//! oct-robot --listen tcp/127.0.0.1:7447 --log commands.jsonl
//! oct-run --source scan.npy --rate 30 --robot zenoh --connect tcp/127.0.0.1:7447
//! ```
//!
//! It applies each command in the order sent, moves the controlled bending for one control
//! period under its speed limit, publishes its state with the command's acknowledgement,
//! and publishes its state every `--heartbeat-ms` while idle. When the commands stop for
//! `--hold-after-ms` (the pipeline died or lost its link), it holds on its own. It ends `--idle-s` after the
//! last command (or when killed). A lab's own robot driver does the same through
//! `oct_pipeline::transport::serve`.

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use oct_control::sim::{Drive, Motion, PhantomParams, SimParams};
use oct_core::params::in_range;
use oct_pipeline::{sim, transport};

#[derive(Parser, Debug)]
#[command(about = "A simulated robot commanded over Zenoh by oct-run --robot zenoh")]
struct Args {
    /// The endpoint to listen at.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    listen: String,
    /// The topics' key prefix.
    #[arg(long, default_value = "oct")]
    prefix: String,
    /// Which bending the commands drive: `arm` or `endoscope`.
    #[arg(long, default_value = "arm")]
    drive: Drive,
    /// The control rate (Hz) the robot moves at between commands.
    /// [range: 0.5 to 1000]
    #[arg(long, value_parser = in_range::<f64>(0.5, 1000.0), default_value_t = 32.0)]
    rate: f64,
    /// State every this many ms while no command comes.
    /// [range: 1 to 60000]
    #[arg(long, value_parser = in_range::<f64>(1.0, 60000.0), default_value_t = 50.0)]
    heartbeat_ms: f64,
    /// Hold on its own when no command has come for this many ms (the pipeline stopped).
    /// [range: 1 to 600000]
    #[arg(long, value_parser = in_range::<f64>(1.0, 600000.0), default_value_t = 100.0)]
    hold_after_ms: f64,
    /// End this many seconds after the last command.
    /// [range: 0 to 86400]
    #[arg(long, value_parser = in_range::<f64>(0.0, 86400.0), default_value_t = 5.0)]
    idle_s: f64,
    /// Write every command applied here (JSON lines; a new file).
    #[arg(long)]
    log: Option<PathBuf>,
}

fn main() {
    if let Err(e) = run(Args::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run(a: Args) -> Result<(), Box<dyn std::error::Error>> {
    for (flag, v, lo, hi) in [
        ("--rate", a.rate, 0.0, 1000.0),
        ("--heartbeat-ms", a.heartbeat_ms, 0.0, 60_000.0),
        ("--hold-after-ms", a.hold_after_ms, 0.0, 60_000.0),
        ("--idle-s", a.idle_s, 0.0, 86_400.0),
    ] {
        if !(v.is_finite() && v > lo && v <= hi) {
            return Err(format!("{flag} {v}: must be in ({lo}, {hi}]").into());
        }
    }
    let mut log = match &a.log {
        Some(p) => {
            oct_core::io::check_writable(p, oct_core::io::WriteMode::CreateNew).map_err(|e| format!("--log: {e}"))?;
            Some(std::io::BufWriter::new(std::fs::OpenOptions::new().write(true).create_new(true).open(p)?))
        }
        None => None,
    };
    let mut p = SimParams::thesis(PhantomParams::with_modulus(26.25e3, Motion::Static), 1, 1);
    p.frame_rate = a.rate;
    p.drive = a.drive;
    let mut robot = sim::PlantRobot::new(p)?;
    let mut t = transport::TransportParams::new(&a.listen);
    t.prefix = a.prefix.clone();
    eprintln!("oct-robot: listening at {} (prefix {})", a.listen, a.prefix);
    let mut log_error = None;
    let served = transport::serve(
        &t,
        &mut robot,
        transport::ServeParams {
            heartbeat: Duration::from_secs_f64(a.heartbeat_ms * 1e-3),
            hold_after: Duration::from_secs_f64(a.hold_after_ms * 1e-3),
            idle: Duration::from_secs_f64(a.idle_s),
        },
        |cmd| {
            if let Some(w) = log.as_mut()
                && log_error.is_none()
            {
                let line = serde_json::to_string(cmd).expect("a command serialises");
                if let Err(e) = writeln!(w, "{line}").and_then(|_| w.flush()) {
                    log_error = Some(e);
                }
            }
        },
    )?;
    if let Some(e) = log_error {
        return Err(format!("--log: {e}").into());
    }
    eprintln!(
        "oct-robot: {} commands applied ({} out of order, ignored), {} holds on its own",
        served.commands, served.out_of_order, served.holds
    );
    Ok(())
}
