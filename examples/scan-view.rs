//! Looks at a polar OCT stream: Cartesian views, en-face projections and stability
//! metrics; with the true warps, also what a perfect NURD correction would give.
//!
//! ```text
//! cargo run --release --example scan-view                 # the bundled sample scan
//! cargo run --release --example scan-view -- --input video.npy --truth warp.npy --out view
//! ```
//! Reads NPY, multi-page TIFF or DICOM streams `[frames, A-lines, depth]` frame by frame, so
//! a pullback of any length fits (u8 data is scaled to [0, 1]). Writes PNGs into a fresh folder (or `--out`) and prints sigma_3 / sigma_10
//! (eq. 2.12, mean over windows) and the en-face max-intensity drift.

mod common;

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use ndarray::{Array2, Axis};
use oct_core::display::{DisplayMap, Window};
use oct_core::enface::{Projection, project_frame};
use oct_core::io::{self, WriteMode, npy, png};
use oct_core::metrics::{StackStdStream, enface_drift};
use oct_core::params::in_range;
use oct_core::{ScanConverter, ScanGeometry, WarpVector, warp};

#[derive(Parser, Debug)]
#[command(about = "Cartesian views, en-face images and stability metrics of a polar OCT stream")]
struct Args {
    /// Stream file (.npy, .tif or .dcm: IVOCT or IVUS DICOM). Default: the bundled sample.
    #[arg(long)]
    input: Option<PathBuf>,
    /// True warps (.npy [frames, A-lines]); default: the sample's when the input is the sample.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Output folder (default: a fresh `scan-view-out` folder).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Depth band for en-face and metrics, `START:END` (default: last three quarters).
    #[arg(long)]
    band: Option<String>,
    /// Cartesian picture side (pixels); at the largest, 4096, the bundled sample takes 4 s and
    /// 340 MB.
    /// [range: 16 to 4096]
    #[arg(long, value_parser = in_range::<usize>(16, 4096), default_value_t = 1024)]
    size: usize,
    /// Replace existing pictures in `--out`.
    #[arg(long)]
    overwrite: bool,
}

const SAMPLE: &str = "examples/data/sample_oct.npy";
const SAMPLE_TRUTH: &str = "examples/data/sample_oct_warp.npy";

fn main() {
    common::exit_on_error(run(Args::parse()));
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let (input, truth) = match args.input {
        Some(p) => (p, args.truth),
        None => (root.join(SAMPLE), args.truth.or(Some(root.join(SAMPLE_TRUTH)))),
    };
    // Read frame by frame: memory is a few frames and the en-face images, however long the
    // stream.
    let mut reader = io::open_frames(&input, &io::StreamParams::default())?;
    let (scale, dtype) = match reader.dicom() {
        Some((meta, centre)) => {
            println!("{}", meta.summary(centre));
            (1.0 / meta.full_scale(), format!("DICOM, {} bits", meta.bits_stored))
        }
        None => {
            let dtype = reader.info().dtype;
            (if dtype == io::DType::U8 { 1.0 / 255.0 } else { 1.0 }, dtype.to_string())
        }
    };
    let n = reader.info().frames;
    let (h, w) = reader.info().frame_size;
    println!("input    {} ({n} frames x {h} A-lines x {w} depth, {dtype})", input.display());
    if h < 8 || w < 8 {
        return Err(format!(
            "--input {}: frames of {h} x {w} (A-lines x depth); at least 8 x 8 are needed",
            input.display()
        )
        .into());
    }
    let band = match &args.band {
        Some(b) => {
            let (a, c) = b.split_once(':').ok_or_else(|| format!("--band {b:?}: expected START:END depth samples"))?;
            let num = |v: &str| -> Result<usize, String> {
                v.trim()
                    .parse()
                    .map_err(|_| format!("--band {b:?}: {v:?} is not a depth sample index (a whole number >= 0)"))
            };
            let (a, c) = (num(a)?, num(c)?);
            if a >= c || c > w {
                return Err(format!("--band {b:?}: needs START < END <= {w} (the depth)").into());
            }
            (a, c)
        }
        None => (w / 4, w),
    };
    let truth = match truth.filter(|p| p.exists()) {
        Some(tp) => {
            let t = npy::read_f32(&tp, 2).map_err(|e| format!("--truth: {e}"))?;
            if t.shape() != [n, h] {
                return Err(format!("truth {} has shape {:?}, expected [{n}, {h}]", tp.display(), t.shape()).into());
            }
            Some((tp, t))
        }
        None => None,
    };
    let out = match args.out {
        Some(d) => {
            std::fs::create_dir_all(&d).map_err(|e| format!("--out {}: {e}", d.display()))?;
            d
        }
        None => oct_core::io::fresh_dir("scan-view-out")?,
    };
    let mode = if args.overwrite { WriteMode::Overwrite } else { WriteMode::CreateNew };
    let conv = ScanConverter::new(ScanGeometry::builder(h, w).output_size(args.size).build()?);
    let fixed = DisplayMap { log: false, window: Window::Fixed(0.0, 1.0) };
    let stats = || -> Result<[StackStdStream; 2], oct_core::Error> {
        Ok([StackStdStream::new(3, band.0, band.1, 1)?, StackStdStream::new(10.min(n.max(2)), band.0, band.1, 1)?])
    };
    let (mut raw_stats, mut fixed_stats) = (stats()?, stats()?);
    let mut enface = Array2::<f32>::zeros((h, n));
    let mut enface_fixed = truth.as_ref().map(|_| Array2::<f32>::zeros((h, n)));
    let (mut conv_ms, mut corr_ms) = (0.0, 0.0);
    let bar = common::frames_bar(n, "scan-view");
    for k in 0..n {
        bar.inc(1);
        let f = reader.next_frame()?.ok_or_else(|| format!("{}: ended at frame {k} of {n}", input.display()))?;
        let raw = f.into_inner().mapv_into(|v| v * scale);
        if k == 0 || k + 1 == n {
            let t = Instant::now();
            let cart = conv.convert(raw.view())?;
            if k == 0 {
                conv_ms = t.elapsed().as_secs_f64() * 1e3;
                png::write_mapped(out.join("cartesian_first.png"), cart.view(), &fixed, mode)?;
            }
            if k + 1 == n {
                png::write_mapped(out.join("cartesian_last.png"), cart.view(), &fixed, mode)?;
            }
        }
        enface.column_mut(k).assign(&project_frame(raw.view(), band.0, band.1, Projection::Mean)?);
        raw_stats.iter_mut().try_for_each(|s| s.push(raw.view()))?;
        if let (Some((_, truth)), Some(e)) = (&truth, &mut enface_fixed) {
            let t = Instant::now();
            let p = WarpVector::new(truth.index_axis(Axis(0), k).iter().copied().collect())?;
            let c = warp::correct(raw.view(), &p)?;
            corr_ms += t.elapsed().as_secs_f64() * 1e3 / n as f64;
            e.column_mut(k).assign(&project_frame(c.view(), band.0, band.1, Projection::Mean)?);
            fixed_stats.iter_mut().try_for_each(|s| s.push(c.view()))?;
        }
    }
    bar.finish_and_clear();
    png::write_mapped(out.join("enface_raw.png"), enface.view(), &DisplayMap::default(), mode)?;
    println!(
        "band     depth {}..{}; Cartesian {s}x{s} (one conversion {conv_ms:.2} ms)",
        band.0,
        band.1,
        s = args.size
    );
    let report = |name: &str, s: &[StackStdStream; 2], e: &Array2<f32>| -> Result<(), Box<dyn std::error::Error>> {
        let mean = |st: &StackStdStream| st.mean().unwrap_or(f64::NAN);
        println!(
            "{name:<20} sigma_3 {:.4}  sigma_10 {:.4}  en-face drift {:.2} px/frame",
            mean(&s[0]),
            mean(&s[1]),
            enface_drift(e.view())?
        );
        Ok(())
    };
    if n >= 3 {
        println!("metrics over {n} frames (lower is steadier):");
        report("raw", &raw_stats, &enface)?;
    }
    if let (Some((tp, _)), Some(e)) = (&truth, &enface_fixed) {
        png::write_mapped(out.join("enface_corrected_by_truth.png"), e.view(), &DisplayMap::default(), mode)?;
        if n >= 3 {
            report("corrected by truth", &fixed_stats, e)?;
        }
        println!("truth    {} (oracle correction {corr_ms:.2} ms/frame)", tp.display());
    }
    println!("pictures {}/ (cartesian_first, cartesian_last, enface_raw[, enface_corrected_by_truth])", out.display());
    Ok(())
}
