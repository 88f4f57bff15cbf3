//! Looks at a polar OCT stream: Cartesian views, en-face projections and stability
//! metrics; with the true warps, also what a perfect NURD correction would give.
//!
//! ```text
//! cargo run --release --example scan-view                 # the bundled sample scan
//! cargo run --release --example scan-view -- --input video.npy --truth warp.npy --out view
//! ```
//! Reads NPY or multi-page TIFF streams `[frames, A-lines, depth]` (u8 data is scaled to
//! [0, 1]). Writes PNGs into a fresh folder (or `--out`) and prints sigma_3 / sigma_10
//! (eq. 2.12, mean over windows) and the en-face max-intensity drift.

mod common;

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use ndarray::{Array3, Axis};
use oct_core::display::{DisplayMap, Window};
use oct_core::enface::{Projection, project};
use oct_core::io::{self, WriteMode, npy, png};
use oct_core::metrics::{enface_drift, stack_std};
use oct_core::{NonFinitePolicy, ScanConverter, ScanGeometry, WarpVector, warp};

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
    /// Cartesian output size.
    #[arg(long, default_value_t = 1024)]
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
    let ext = input.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let (stream, scale, dtype) = match ext.as_deref() {
        Some("dcm") | Some("dicom") => {
            let opts = io::dicom::DicomParams::default();
            let (stream, meta, centre) = io::dicom::read_stream(&input, NonFinitePolicy::Reject, &opts)?;
            println!("{}", meta.summary(centre.as_ref()));
            (stream, 1.0 / meta.full_scale(), format!("DICOM, {} bits", meta.bits_stored))
        }
        _ => {
            let data = match ext.as_deref() {
                Some("npy") => npy::read(&input)?,
                _ => io::tiff::read(&input)?,
            };
            let dtype = data.dtype();
            let scale = if dtype == io::DType::U8 { 1.0 / 255.0 } else { 1.0 };
            let stream = data.into_stream(NonFinitePolicy::Reject).map_err(|e| format!("{}: {e}", input.display()))?;
            (stream, scale, dtype.to_string())
        }
    };
    let raw: Array3<f32> = stream.view().mapv(|v| v * scale);
    let (n, h, w) = raw.dim();
    println!("input    {} ({n} frames x {h} A-lines x {w} depth, {dtype})", input.display());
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
    let out = match args.out {
        Some(d) => {
            std::fs::create_dir_all(&d)?;
            d
        }
        None => oct_core::io::fresh_dir("scan-view-out")?,
    };
    let mode = if args.overwrite { WriteMode::Overwrite } else { WriteMode::CreateNew };
    let conv = ScanConverter::new(ScanGeometry::builder(h, w).output_size(args.size).build()?);
    let fixed = DisplayMap { log: false, window: Window::Fixed(0.0, 1.0) };
    let t = Instant::now();
    let first = conv.convert(raw.index_axis(Axis(0), 0))?;
    let conv_ms = t.elapsed().as_secs_f64() * 1e3;
    png::write_mapped(out.join("cartesian_first.png"), first.view(), &fixed, mode)?;
    png::write_mapped(
        out.join("cartesian_last.png"),
        conv.convert(raw.index_axis(Axis(0), n - 1))?.view(),
        &fixed,
        mode,
    )?;
    let enface = project(raw.view(), band.0, band.1, Projection::Mean)?;
    png::write_mapped(out.join("enface_raw.png"), enface.view(), &DisplayMap::default(), mode)?;
    println!(
        "band     depth {}..{}; Cartesian {s}x{s} (one conversion {conv_ms:.2} ms)",
        band.0,
        band.1,
        s = args.size
    );
    let report = |name: &str, s: &Array3<f32>| -> Result<(), Box<dyn std::error::Error>> {
        let mean = |k: usize| -> Result<f64, oct_core::Error> {
            let v = stack_std(s.view(), k.min(n), band.0, band.1)?;
            Ok(v.iter().sum::<f64>() / v.len() as f64)
        };
        let e = project(s.view(), band.0, band.1, Projection::Mean)?;
        println!(
            "{name:<20} sigma_3 {:.4}  sigma_10 {:.4}  en-face drift {:.2} px/frame",
            mean(3)?,
            mean(10)?,
            enface_drift(e.view())?
        );
        Ok(())
    };
    if n >= 3 {
        println!("metrics over {n} frames (lower is steadier):");
        report("raw", &raw)?;
    }
    if let Some(tp) = truth.filter(|p| p.exists()) {
        let truth = npy::read_f32(&tp, 2)?;
        if truth.shape() != [n, h] {
            return Err(format!("truth {} has shape {:?}, expected [{n}, {h}]", tp.display(), truth.shape()).into());
        }
        let t = Instant::now();
        let mut fixed_stream = Array3::<f32>::zeros((n, h, w));
        for k in 0..n {
            let p = WarpVector::new(truth.index_axis(Axis(0), k).iter().copied().collect())?;
            let c = warp::correct(raw.index_axis(Axis(0), k), &p)?;
            fixed_stream.index_axis_mut(Axis(0), k).assign(&c);
        }
        let corr_ms = t.elapsed().as_secs_f64() * 1e3 / n as f64;
        let e = project(fixed_stream.view(), band.0, band.1, Projection::Mean)?;
        png::write_mapped(out.join("enface_corrected_by_truth.png"), e.view(), &DisplayMap::default(), mode)?;
        if n >= 3 {
            report("corrected by truth", &fixed_stream)?;
        }
        println!("truth    {} (oracle correction {corr_ms:.2} ms/frame)", tp.display());
    }
    println!("pictures {}/ (cartesian_first, cartesian_last, enface_raw[, enface_corrected_by_truth])", out.display());
    Ok(())
}
