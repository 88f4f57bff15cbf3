//! `oct-denurd`: corrects NURD in a polar OCT stream, frame by frame (online, causal).
//!
//! ```text
//! oct-denurd --input video.npy --output corrected.npy --warp-out warp.npy \
//!     [--estimator gs|cnn|cnn-a|cnn-b] [--weights DIR] [--kp 0.85 --ki 1e-4] \
//!     [--window 64 --patch 3] [--band A:B] [--reference N] [--report DIR] [--timings] \
//!     [--truth true_warp.npy]
//! ```
//! Estimators: `gs` graph search + sheath FFT rotation (classical); `cnn` both learned
//! branches (the shipped weights, or `--weights DIR` holding `warp/` and `rotation/` model
//! folders as written by `train-denurd`); `cnn-a` learned warp + sheath FFT rotation; `cnn-b`
//! graph search + learned rotation. `--rotation consensus` lets many depth bands vote
//! (`oct_denurd::ConsensusRotation`); `--band A:B` fixes the sheath FFT's band; `--thesis` runs eq. 2.10 - 2.11
//! as printed (sheath FFT, no absolute warp, no loop check, no innovation gate). The
//! summary line counts the frames of each innovation-gate mode.
//! Input: NPY (u8, u16 or f32) `[n_frames, n_alines, depth]`, a TIFF stack, or an IVOCT /
//! IVUS DICOM file. Outputs:
//! the corrected stream (f32 NPY, same shape, same value scale as the input) and the final
//! warp `P̂_k` of every frame (f32 NPY `[n_frames, n_alines]`, the workspace's convention: raw
//! A-line `i` shows true position `i + P[i]`; frame 0 zeros with the default reference).
//! `--report DIR`: en-face before / after, the correlation matrix of one frame with the
//! estimated path, three consecutive frames as RGB before / after (fig. 2.14 style).
//! `--timings`: one JSON line of per-frame medians at the end.
//! The summary compares the frame-to-frame change of the input and of the corrected stream;
//! when the correction made it larger (worse than doing nothing), a warning is printed and
//! the exit status is 3.

use std::path::{Path, PathBuf};
use std::time::Instant;

#[path = "../progress.rs"]
mod progress;

use burn::prelude::Device;
use clap::Parser;
use ndarray::{Array2, Array3, Axis};
use oct_core::WarpVector;
use oct_core::display::{DisplayMap, rgb_frames};
use oct_core::enface::{Projection, project_frame};
use oct_core::io::{self, StreamParams, WriteMode, npy, png};
use oct_core::metrics::{FrameChange, warp_mse};
use oct_core::params::in_range;
use oct_denurd::cnn::{CnnRotationEstimator, CnnWarpEstimator};
use oct_denurd::{
    ConsensusRotation, CorrelationMatrix, CorrelationParams, FusionParams, GateMode, GraphSearch, Reference,
    RotationEstimator, SheathRotation, Stabilizer, WarpEstimator,
};

/// Which estimators correct the stream (`--estimator`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Estimators {
    /// Graph search + sheath FFT.
    Gs,
    /// Both learned branches.
    Cnn,
    /// Learned warp + sheath FFT.
    CnnA,
    /// Graph search + learned rotation.
    CnnB,
}

/// The classical rotation (`--rotation`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Rotation {
    /// The sheath band, else the best band.
    Sheath,
    /// Many bands vote.
    Consensus,
}

#[derive(Parser, Debug)]
#[command(about = "Online NURD correction of a polar OCT stream")]
struct Args {
    /// Where the networks run: cpu, cuda[:N] or wgpu[:N] (the GPU backends need the `cuda` /
    /// `wgpu` cargo feature).
    #[arg(long, default_value = "cpu")]
    device: oct_acenet::device::DeviceChoice,
    /// Input stream (.npy, .tif or .dcm: IVOCT or IVUS DICOM).
    #[arg(long)]
    input: PathBuf,
    /// Corrected stream: f32 NPY, or an IVOCT For Processing DICOM file when it ends in
    /// `.dcm` (16-bit, the input's full scale at 65535).
    #[arg(long)]
    output: Option<PathBuf>,
    /// Final warps (f32 NPY [frames, A-lines]).
    #[arg(long)]
    warp_out: Option<PathBuf>,
    /// Estimators: gs (graph search + sheath FFT), cnn (both learned branches), cnn-a
    /// (learned warp + sheath FFT), cnn-b (graph search + learned rotation).
    #[arg(long, value_enum, default_value_t = Estimators::Gs)]
    estimator: Estimators,
    /// Folder with `warp/` and / or `rotation/` model folders (default: the shipped weights).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Proportional fusion gain.
    /// [range: 0 to 1]
    #[arg(long, value_parser = in_range::<f32>(0.0, 1.0), default_value_t = 0.85)]
    kp: f32,
    /// Integral fusion gain.
    /// [range: 0 to 1]
    #[arg(long, value_parser = in_range::<f32>(0.0, 1.0), default_value_t = 1e-4)]
    ki: f32,
    /// Correlation window w (shifts).
    /// [range: 1 to 4096]
    #[arg(long, value_parser = in_range::<usize>(1, 4096), default_value_t = 64)]
    window: usize,
    /// Correlation patch h (A-lines).
    /// [range: 1 to 64]
    #[arg(long, value_parser = in_range::<usize>(1, 64), default_value_t = 3)]
    patch: usize,
    /// Sheath band for the rotation, START:END (the sheath FFT only; default: searched).
    #[arg(long)]
    band: Option<String>,
    /// Classical rotation: sheath (the sheath band, else the best band; default) or
    /// consensus (many bands vote).
    #[arg(long, value_enum, default_value_t = Rotation::Sheath)]
    rotation: Rotation,
    /// The fusion as printed in the thesis: sheath FFT rotation, no absolute warp, no loop
    /// check, no innovation gate (for comparison).
    #[arg(long)]
    thesis: bool,
    /// Use frame N of the input as the reference (default: the first frame).
    /// [range: 0 to 100000000]
    #[arg(long, value_parser = in_range::<usize>(0, 100000000))]
    reference: Option<usize>,
    /// Internal pullback: a reference stack calibrated by `denurd-calibrate`; frame `k` is
    /// compared with the entry at lens position `--start + k * --pullback-speed / --frame-rate`.
    #[arg(long, conflicts_with = "reference")]
    reference_stack: Option<PathBuf>,
    /// With --reference-stack: pullback speed (mm/s).
    /// [range: 0.001 to 200]
    #[arg(long, value_parser = in_range::<f64>(0.001, 200.0), requires = "reference_stack")]
    pullback_speed: Option<f64>,
    /// With --reference-stack: frame rate (Hz).
    /// [range: 0.1 to 100000]
    #[arg(long, value_parser = in_range::<f64>(0.1, 100000.0), requires = "reference_stack")]
    frame_rate: Option<f64>,
    /// With --reference-stack: lens position of frame 0 (mm).
    /// [range: -1000 to 1000]
    #[arg(long, value_parser = in_range::<f64>(-1000.0, 1000.0), default_value_t = 0.0)]
    start: f64,
    /// With --reference-stack: blend the two entries around the lens position instead of
    /// taking the nearest.
    #[arg(long)]
    interpolate: bool,
    /// Folder for report pictures.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Frame shown in the report's correlation matrix (default: the middle one).
    /// [range: 1 to 100000000]
    #[arg(long, value_parser = in_range::<usize>(1, 100000000))]
    report_frame: Option<usize>,
    /// Print per-frame median timings as one JSON line.
    #[arg(long)]
    timings: bool,
    /// True warps (f32 NPY [frames, A-lines]), to print the warp MSE.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Replace existing output files.
    #[arg(long)]
    overwrite: bool,
}

fn main() {
    if let Err(e) = run(Args::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn parse_band(b: &str) -> Result<(usize, usize), Box<dyn std::error::Error>> {
    let (a, c) = b.split_once(':').ok_or_else(|| format!("--band {b:?}: expected START:END depth samples"))?;
    let num = |v: &str, what: &str| -> Result<usize, Box<dyn std::error::Error>> {
        v.trim()
            .parse()
            .map_err(|_| format!("--band {b:?}: {what} {v:?} is not a depth sample index (a whole number >= 0)").into())
    };
    let (a, c) = (num(a, "START")?, num(c, "END")?);
    if a >= c {
        return Err(format!("--band {b:?}: START must be below END").into());
    }
    Ok((a, c))
}

/// Exit status when the corrected stream drifts more from frame to frame than the input.
const EXIT_WORSE: i32 = 3;

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The command-line spelling of a `clap::ValueEnum` value.
fn cli_name<T: clap::ValueEnum>(v: &T) -> String {
    v.to_possible_value().map_or_else(String::new, |p| p.get_name().to_string())
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let input = args.input.clone();
    let (learned_warp, learned_rotation) = match args.estimator {
        Estimators::Gs => (false, false),
        Estimators::Cnn => (true, true),
        Estimators::CnnA => (true, false),
        Estimators::CnnB => (false, true),
    };
    if args.weights.is_some() && !(learned_warp || learned_rotation) {
        return Err("--weights needs --estimator cnn, cnn-a or cnn-b".into());
    }
    if let Some(b) = &args.band {
        parse_band(b)?;
    }
    let mode = if args.overwrite { WriteMode::Overwrite } else { WriteMode::CreateNew };
    for (flag, p) in [("--output", &args.output), ("--warp-out", &args.warp_out)] {
        let Some(p) = p else { continue };
        if let Some(parent) = p.parent().filter(|q| !q.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent)
                .map_err(|e| format!("{flag} {}: cannot create its folder: {e}", p.display()))?;
        }
        io::check_writable(p, mode).map_err(|e| match e {
            oct_core::Error::WouldOverwrite { .. } => {
                format!("{flag} {}: exists; pass --overwrite to replace it", p.display())
            }
            other => format!("{flag}: {other}"),
        })?;
    }
    let params = StreamParams::default();
    let reader = io::open_frames(&input, &params)?;
    // DICOM frames are brought to 0..1 by the file's full scale; other inputs keep theirs.
    let dicom_scale = reader.dicom().map(|(meta, centre)| {
        println!("{}", meta.summary(centre));
        1.0 / meta.full_scale()
    });
    let is_dicom = dicom_scale.is_some();
    let scale = dicom_scale.unwrap_or(1.0);
    let n = reader.info().frames;
    let (h, w) = reader.info().frame_size;
    println!("input    {} ({n} frames x {h} A-lines x {w} depth)", input.display());
    // The truth is checked before the work, not after it.
    if let Some(tp) = &args.truth {
        let hdr = npy::read_header(tp).map_err(|e| format!("--truth: {e}"))?;
        if hdr.shape != [n, h] {
            return Err(format!("--truth {}: shape {:?}, the input needs [{n}, {h}]", tp.display(), hdr.shape).into());
        }
    }
    if let Some(r) = args.report_frame
        && (r == 0 || r >= n)
    {
        return Err(format!("--report-frame {r}: 1 to {} (frame 0 has no correlation)", n.saturating_sub(1)).into());
    }
    let reference = match (args.reference, &args.reference_stack) {
        (None, Some(dir)) => {
            let (Some(speed), Some(rate)) = (args.pullback_speed, args.frame_rate) else {
                return Err("--reference-stack needs --pullback-speed MM_PER_S and --frame-rate HZ".into());
            };
            let pullback = oct_denurd::Pullback::from_mm(args.start, speed, rate)?;
            let stack = oct_denurd::ReferenceStack::load(dir, io::ReadLimits::default())?;
            if stack.frame_shape() != (h, w) {
                return Err(format!(
                    "--reference-stack {}: entries are {:?} (A-lines x depth), the input's frames ({h}, {w})",
                    dir.display(),
                    stack.frame_shape()
                )
                .into());
            }
            let last = pullback.position(n.saturating_sub(1));
            stack.locate(pullback.position(0)).and_then(|_| stack.locate(last)).map_err(|e| {
                format!("--reference-stack {}: the scan's lens travel does not fit the stack: {e}", dir.display())
            })?;
            println!(
                "reference stack {} ({} entries, {}, quality {:.2})",
                dir.display(),
                stack.len(),
                if stack.is_calibrated() { "calibrated" } else { "uncalibrated" },
                stack.quality()
            );
            let lookup = if args.interpolate { oct_denurd::Lookup::Linear } else { oct_denurd::Lookup::Nearest };
            Reference::Calibrated(Box::new(oct_denurd::StackReference { stack, lookup, pullback: Some(pullback) }))
        }
        (None, None) => Reference::FirstFrame,
        (Some(k), _) if k < n => {
            let mut r = io::open_frames(&input, &params)?;
            let mut frame = None;
            while r.position() <= k {
                frame = r.next_frame()?;
            }
            let f = frame.expect("k < n frames").into_inner();
            Reference::Frame(if scale == 1.0 { f } else { f.mapv_into(|v| v * scale) })
        }
        (Some(k), _) => return Err(format!("--reference {k}: the input has {n} frames").into()),
    };
    let device = if learned_rotation || learned_warp { args.device.device()? } else { Device::flex() };
    let rotation: Box<dyn RotationEstimator> = if learned_rotation {
        if args.band.is_some() {
            return Err("--band applies to the sheath FFT rotation, not to the learned branch B".into());
        }
        Box::new(match &args.weights {
            Some(d) => CnnRotationEstimator::load(d.join("rotation"), &device)?,
            None => CnnRotationEstimator::shipped_on(&device)?,
        })
    } else {
        match (&args.band, args.rotation, args.thesis) {
            (Some(b), Rotation::Sheath, _) | (Some(b), _, true) => {
                let (a, c) = parse_band(b)?;
                Box::new(SheathRotation::with_band(a, c)?)
            }
            (Some(_), _, false) => return Err("--band applies to --rotation sheath".into()),
            (None, Rotation::Sheath, _) | (None, _, true) => Box::new(SheathRotation::default()),
            (None, Rotation::Consensus, false) => Box::new(ConsensusRotation::default()),
        }
    };
    let warp_estimator: Box<dyn WarpEstimator> = if learned_warp {
        let e = match &args.weights {
            Some(d) => CnnWarpEstimator::load(d.join("warp"), &device)?,
            None => CnnWarpEstimator::shipped_on(&device)?,
        };
        if e.config().window != args.window {
            return Err(format!(
                "--window {}: the warp network was trained on a window of {}",
                args.window,
                e.config().window
            )
            .into());
        }
        Box::new(e)
    } else {
        Box::new(GraphSearch::default())
    };
    println!(
        "estimator {} (warp: {}, rotation: {})",
        cli_name(&args.estimator),
        if learned_warp { "CNN branch A" } else { "graph search" },
        if learned_rotation {
            "CNN branch B"
        } else if args.thesis || args.rotation == Rotation::Sheath {
            "sheath FFT"
        } else {
            "band consensus"
        }
    );
    let fusion = FusionParams { kp: args.kp, ki: args.ki, ..FusionParams::default() };
    let fusion = if args.thesis { FusionParams { gate: None, warp_error: None, ..fusion } } else { fusion };
    let mut stab = Stabilizer::builder()
        .correlation(CorrelationParams { window: args.window, patch: args.patch, normalize_rows: true })
        .warp_estimator(warp_estimator)
        .rotation_estimator(rotation)
        .fusion(fusion)
        .absolute_warp(!args.thesis)
        .loop_check(if args.thesis { None } else { Some(oct_denurd::stabilizer::LOOP_PERIOD) })
        .reference(reference)
        .diagnostics(args.report.is_some())
        .build()?;
    let report_frame = args.report_frame.unwrap_or(n / 2).min(n - 1).max(1.min(n - 1));
    // Outputs are written frame by frame; a run that fails leaves none behind.
    let to_dicom = args.output.as_ref().is_some_and(|o| o.extension().is_some_and(|e| e.eq_ignore_ascii_case("dcm")));
    let out = match &args.output {
        Some(o) if to_dicom => {
            // DICOM inputs were brought to 0..1; for other inputs the input's largest value
            // goes to 65535 (the correction moves samples, it does not amplify them).
            let full_scale = if is_dicom { 1.0 } else { max_abs(&input, &params)?.max(1e-12) };
            let meta = io::dicom::IvoctWriteMeta { full_scale, ..Default::default() };
            Some(Output::Dicom(io::dicom::IvoctWriter::create(o, n, (h, w), &meta, mode)?))
        }
        Some(o) => Some(Output::Npy(npy::StreamWriter::<f32>::create(o, &[n, h, w], mode)?)),
        None => None,
    };
    let warp_out = args.warp_out.as_ref().map(|p| npy::StreamWriter::<f32>::create(p, &[n, h], mode)).transpose()?;
    let truth = match &args.truth {
        Some(tp) => Some(npy::read_f32(tp, 2)?),
        None => None,
    };
    let report = args.report.as_ref().map(|_| Report::new(n, h, w, report_frame));
    let (mut mse_before, mut mse_after) = (0.0, 0.0);
    let mut stage: [Vec<f64>; 5] = Default::default();
    let mut report_matrix = None;
    let mut modes = [0usize; 3];
    let bar = progress::frames_bar(n, "oct-denurd");
    let t_all = Instant::now();
    // Three threads: one reads (and scales) frames ahead, this one corrects them, one writes
    // the outputs and builds the report, so reading and writing overlap the correction.
    // The channels hold a few frames each: memory stays a few frames.
    let name = input.display().to_string();
    let shown = name.clone();
    let mut sink = Sink { out, warp_out, drift_in: FrameChange::default(), drift_out: FrameChange::default(), report };
    let sink = std::thread::scope(|scope| -> Result<Sink, Box<dyn std::error::Error>> {
        let (frame_tx, frame_rx) = std::sync::mpsc::sync_channel::<oct_core::Result<Array2<f32>>>(4);
        let mut reader = reader;
        scope.spawn(move || {
            for _ in 0..n {
                let f = match reader.next_frame() {
                    Ok(Some(f)) if scale == 1.0 => Ok(f.into_inner()),
                    Ok(Some(f)) => Ok(f.into_inner().mapv_into(|v| v * scale)),
                    Ok(None) => Err(oct_core::Error::InvalidParameter {
                        name: "input",
                        value: name.clone(),
                        expected: "as many frames as its header gives (the stream ended early)".into(),
                    }),
                    Err(e) => Err(e),
                };
                let stop = f.is_err();
                if frame_tx.send(f).is_err() || stop {
                    break;
                }
            }
        });
        let (done_tx, done_rx) = std::sync::mpsc::sync_channel::<Done>(4);
        let writer = scope.spawn(move || -> oct_core::Result<Sink> {
            for d in done_rx {
                sink.take(d)?;
            }
            Ok(sink)
        });
        let mut failed: Option<Box<dyn std::error::Error>> = None;
        for k in 0..n {
            let raw = match frame_rx.recv() {
                Ok(Ok(f)) => f,
                Ok(Err(e)) => {
                    failed = Some(e.into());
                    break;
                }
                Err(_) => break, // the writer failed and the reader stopped: its error follows
            };
            let t = Instant::now();
            let out_k = match stab.push(raw.view()) {
                Ok(o) => o,
                Err(e) => {
                    // The stabiliser's refusals concern this file's frames: name it.
                    failed = Some(format!("--input {shown}: {e}").into());
                    break;
                }
            };
            let total = t.elapsed().as_secs_f64() * 1e3;
            if k > 0 {
                let tm = out_k.timings;
                for (v, x) in stage.iter_mut().zip([
                    tm.correlation_ms,
                    tm.warp_estimate_ms,
                    tm.rotation_ms,
                    tm.fusion_warp_ms,
                    total,
                ]) {
                    v.push(x);
                }
            }
            if k == report_frame
                && let (Some(m), Some(p)) = (out_k.correlation.clone(), out_k.relative.clone())
            {
                report_matrix = Some((m, p));
            }
            modes[match out_k.gate {
                GateMode::Fused => 0,
                GateMode::WarpOnly => 1,
                GateMode::RotationOnly => 2,
            }] += 1;
            if let (Some(truth), true) = (&truth, k > 0) {
                let t = WarpVector::new(truth.index_axis(Axis(0), k).iter().copied().collect())?;
                mse_before += warp_mse(&WarpVector::zeros(h)?, &t)?;
                mse_after += warp_mse(&out_k.warp, &t)?;
            }
            let warp = out_k.warp.as_slice().to_vec();
            if done_tx.send(Done { k, raw, fixed: out_k.frame, warp }).is_err() {
                break; // the writer failed: its error follows
            }
            bar.inc(1);
        }
        drop(done_tx);
        drop(frame_rx);
        let sink = writer.join().map_err(|_| "the output writer panicked")??;
        match failed {
            Some(e) => Err(e),
            None => Ok(sink),
        }
    })?;
    let Sink { out, warp_out, drift_in, drift_out, report } = sink;
    bar.finish_and_clear();
    let secs = t_all.elapsed().as_secs_f64();
    println!(
        "corrected {n} frames in {secs:.2} s ({:.1} frames/s); gate: {} fused, {} warp only, {} rotation only",
        n as f64 / secs,
        modes[0],
        modes[1],
        modes[2]
    );
    match out {
        Some(Output::Dicom(wr)) => {
            wr.finish()?;
            let o = args.output.as_ref().expect("an output");
            println!("output   {} (IVOCT For Processing DICOM, u16, {n} x {h} x {w})", o.display());
        }
        Some(Output::Npy(wr)) => {
            wr.finish()?;
            println!("output   {} (f32, {n} x {h} x {w})", args.output.as_ref().expect("an output").display());
        }
        None => {}
    }
    if let Some(wr) = warp_out {
        wr.finish()?;
        println!("warps    {} (f32, {n} x {h})", args.warp_out.as_ref().expect("a warp output").display());
    }
    if let Some(tp) = &args.truth {
        let m = (n - 1).max(1) as f64;
        println!(
            "warp MSE vs {}: uncorrected {:.2} px^2, corrected {:.2} px^2 (frames 1..{})",
            tp.display(),
            mse_before / m,
            mse_after / m,
            n - 1
        );
    }
    if let (Some(dir), Some(r)) = (&args.report, report) {
        std::fs::create_dir_all(dir).map_err(|e| format!("--report {}: {e}", dir.display()))?;
        let written = r.write(dir, report_frame, report_matrix.as_ref())?;
        println!("report   {}/ ({})", dir.display(), written.join(", "));
    }
    let (drift_in, drift_out) = (drift_in.value(), drift_out.value());
    println!("frame-to-frame change (mean squared): input {drift_in:.4e}, corrected {drift_out:.4e}");
    let worse = n >= 2 && drift_out > 1.05 * drift_in;
    if worse {
        eprintln!(
            "WARNING: the corrected stream changes more from frame to frame than the input \
             ({drift_out:.4e} vs {drift_in:.4e}): the correction made it worse and should not be trusted \
             (exit status {EXIT_WORSE})"
        );
    }
    if args.timings {
        let [mut c, mut e, mut r, mut f, mut t] = stage;
        let tot = median(&mut t);
        println!(
            "{{\"frames\": {n}, \"estimator\": \"{}\", \"correlation_ms\": {:.3}, \"warp_estimate_ms\": {:.3}, \"rotation_ms\": {:.3}, \"fusion_warp_ms\": {:.3}, \"total_ms\": {:.3}, \"fps\": {:.1}}}",
            cli_name(&args.estimator),
            median(&mut c),
            median(&mut e),
            median(&mut r),
            median(&mut f),
            tot,
            if tot > 0.0 { 1e3 / tot } else { 0.0 }
        );
    }
    if worse {
        std::process::exit(EXIT_WORSE);
    }
    Ok(())
}

/// Where the corrected stream goes.
enum Output {
    Npy(npy::StreamWriter<f32>),
    Dicom(io::dicom::IvoctWriter),
}

/// One corrected frame on its way to the writer thread.
struct Done {
    k: usize,
    raw: Array2<f32>,
    fixed: Array2<f32>,
    warp: Vec<f32>,
}

/// What the writer thread holds: the outputs, the frame-to-frame change of the input and of
/// the corrected stream, and the report being built.
struct Sink {
    out: Option<Output>,
    warp_out: Option<npy::StreamWriter<f32>>,
    drift_in: FrameChange,
    drift_out: FrameChange,
    report: Option<Report>,
}

impl Sink {
    fn take(&mut self, d: Done) -> oct_core::Result<()> {
        match &mut self.out {
            Some(Output::Npy(wr)) => wr.write(d.fixed.view().into_dyn())?,
            Some(Output::Dicom(wr)) => wr.write(d.fixed.view())?,
            None => {}
        }
        if let Some(wr) = &mut self.warp_out {
            wr.write(ndarray::ArrayView1::from(d.warp.as_slice()).into_dyn())?;
        }
        self.drift_in.push(d.raw.view());
        self.drift_out.push(d.fixed.view());
        if let Some(r) = &mut self.report {
            r.push(d.k, d.raw.view(), d.fixed.view())?;
        }
        Ok(())
    }
}

/// The largest absolute value of the input stream (one pass, frame by frame).
fn max_abs(input: &Path, params: &StreamParams) -> Result<f32, Box<dyn std::error::Error>> {
    let mut r = io::open_frames(input, params)?;
    let mut m = 0.0f32;
    while let Some(f) = r.next_frame()? {
        m = f.view().iter().fold(m, |m, v| m.max(v.abs()));
    }
    Ok(m)
}

/// Report pictures built while the stream passes: the en-face images one column per frame,
/// and the three frames around the report frame, before and after.
struct Report {
    band: (usize, usize),
    before: Array2<f32>,
    after: Array2<f32>,
    /// Frames `k - 1 ..= k + 1` around the report frame, raw and corrected.
    around: Option<(usize, Array3<f32>, Array3<f32>)>,
    /// The grey range (finite values) of the raw and the corrected stream.
    range: [(f32, f32); 2],
}

impl Report {
    fn new(n: usize, h: usize, w: usize, frame: usize) -> Self {
        let around = (n >= 3).then(|| (frame.clamp(1, n - 2), Array3::zeros((3, h, w)), Array3::zeros((3, h, w))));
        let empty = (f32::INFINITY, f32::NEG_INFINITY);
        Self {
            band: (w / 4, w),
            before: Array2::zeros((h, n)),
            after: Array2::zeros((h, n)),
            around,
            range: [empty; 2],
        }
    }

    fn push(
        &mut self,
        k: usize,
        raw: ndarray::ArrayView2<'_, f32>,
        fixed: ndarray::ArrayView2<'_, f32>,
    ) -> oct_core::Result<()> {
        let (a, b) = self.band;
        self.before.column_mut(k).assign(&project_frame(raw, a, b, Projection::Mean)?);
        self.after.column_mut(k).assign(&project_frame(fixed, a, b, Projection::Mean)?);
        for (r, f) in self.range.iter_mut().zip([raw, fixed]) {
            *r = f.iter().filter(|v| v.is_finite()).fold(*r, |(lo, hi), &v| (lo.min(v), hi.max(v)));
        }
        if let Some((c, r, f)) = &mut self.around
            && (*c - 1..=*c + 1).contains(&k)
        {
            r.index_axis_mut(Axis(0), k + 1 - *c).assign(&raw);
            f.index_axis_mut(Axis(0), k + 1 - *c).assign(&fixed);
        }
        Ok(())
    }

    /// Writes the pictures and returns the names of those written: en-face before / after,
    /// the correlation matrix of `frame` with the estimated path, and three consecutive
    /// Cartesian frames as RGB before / after (a stream of three frames or more).
    fn write(
        self,
        dir: &Path,
        frame: usize,
        matrix: Option<&(CorrelationMatrix, WarpVector)>,
    ) -> Result<Vec<String>, Box<dyn std::error::Error>> {
        let map = DisplayMap::default();
        let m = WriteMode::Overwrite;
        let mut written = vec!["enface_before.png".to_string(), "enface_after.png".to_string()];
        png::write_mapped(dir.join(&written[0]), self.before.view(), &map, m)?;
        png::write_mapped(dir.join(&written[1]), self.after.view(), &map, m)?;
        if let Some((mat, path)) = matrix {
            // Scaled 4x horizontally.
            let name = format!("correlation_frame{frame}.png");
            png::write_rgb(dir.join(&name), mat.picture(path, 4)?.view(), m)?;
            written.push(name);
        }
        if let Some((_, raw, fixed)) = &self.around {
            fn three(s: &Array3<f32>) -> [ndarray::ArrayView2<'_, f32>; 3] {
                [0, 1, 2].map(|j| s.index_axis(Axis(0), j))
            }
            png::write_rgb(dir.join("rgb_before.png"), rgb_frames(three(raw), self.range[0], 768)?.view(), m)?;
            png::write_rgb(dir.join("rgb_after.png"), rgb_frames(three(fixed), self.range[1], 768)?.view(), m)?;
            written.extend(["rgb_before.png".to_string(), "rgb_after.png".to_string()]);
        }
        Ok(written)
    }
}
