//! Segments polar OCT / IVUS frames with ACE-Net or the classical encoder and writes
//! per-A-line surfaces with a quality score per frame.
//!
//! ```text
//! cargo run --release --example acenet                     # the bundled OCT sample
//! cargo run --release --example acenet -- --input frames.npy --model ivus --out surfaces.npy --overlay pics
//! cargo run --release --example acenet -- --input stack.tif --model path/to/model-folder --out s.npy
//! cargo run --release --example acenet -- --input my-pngs/ --model classical --out s.npy --overlay pics
//! ```
//!
//! `FRAMES` is NPY `[n, n_alines, depth]` or `[n_alines, depth]`, a TIFF stack, a PNG, or a
//! folder of PNGs (sorted by name; polar = rows are depth and columns A-lines, Cartesian =
//! square scan-converted views, see `--layout`): u8 and u16 data are scaled to [0, 1], f32
//! data are taken as display values in [0, 1]. `--model` is `oct`, `ivus`, `oct-catheter`
//! (the shipped networks), `classical` (the path search, sheath + tissue) or a model folder.
//! `SURFACES.npy` is f32 `[n, n_objects, 3, n_alines]` (upper, lower, presence) at the
//! input's native A-line and depth resolution; `SURFACES.json` beside it names the objects
//! and gives each frame's source and quality (`oct_acenet::quality`, `null` where the
//! model has no sheath and tissue surface). Overlays show each frame in polar and
//! Cartesian views with every object's upper (solid) and lower (dotted) boundary where it
//! is present. For OCT models the output also reports tissue identification per sector
//! (sec. 4.7): `H` healthy (submucosa under the surface), `S` suspicious, `-` no tissue.

mod common;

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use common::plot::{CYCLE, Canvas, WHITE};
use common::report_dicom;
use ndarray::{Array2, Axis};
use oct_acenet::data::Task;
use oct_acenet::metrics::SheathTissue;
use oct_acenet::metrics::{PRESENCE_THRESHOLD, score};
use oct_acenet::quality::{self, FrameQuality};
use oct_acenet::tissue::{TissueParams, identify};
use oct_acenet::{
    AceNetEncoder, Error as AceError, GuidedEncoder, PathSearchEncoder, PathSearchParams, SurfaceEncoder,
};
use oct_core::NonFinitePolicy;
use oct_core::io::{self, ArrayData, WriteMode, npy, tiff};
use oct_core::{ScanGeometry, Surface, SurfaceSet};

const SAMPLE: &str = "examples/data/sample_oct.npy";
const SAMPLE_TRUTH: &str = "examples/data/sample_oct_surfaces.npy";

/// How PNG inputs are drawn (`--layout`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum PngLayout {
    /// Square pictures are Cartesian, others polar.
    Auto,
    /// Rows are A-lines.
    Polar,
    /// A Cartesian view around the catheter.
    Cartesian,
}

#[derive(Parser, Debug)]
#[command(about = "Segment polar OCT / IVUS frames with ACE-Net")]
struct Args {
    /// Where the networks run: cpu, cuda[:N] or wgpu[:N] (the GPU backends need the `cuda` /
    /// `wgpu` cargo feature).
    #[arg(long, default_value = "cpu")]
    device: oct_acenet::device::DeviceChoice,
    /// Frames: .npy, .tif / .tiff, .png (or a folder of them) or .dcm (IVOCT / IVUS DICOM); default: the bundled OCT sample.
    #[arg(long)]
    input: Option<PathBuf>,
    /// `oct`, `ivus`, `oct-catheter` (the shipped models), `classical`, a model folder
    /// (config.json + model.bpk), or `guided:M` (OCT model `M` refined by the path search
    /// within `--corridor` px, `oct_acenet::GuidedEncoder`).
    #[arg(long, default_value = "oct")]
    model: String,
    /// Output NPY (default: surfaces.npy in a fresh `acenet-out` folder).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Folder for overlay PNGs (default with no --out: the output folder).
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// Most frames to draw overlays for.
    #[arg(long, default_value_t = 8)]
    max_overlays: usize,
    /// Replace existing output files.
    #[arg(long)]
    overwrite: bool,
    /// How PNG inputs are drawn: `auto` (square = Cartesian, else polar), `polar` or
    /// `cartesian`.
    #[arg(long, value_enum, default_value_t = PngLayout::Auto)]
    layout: PngLayout,
    /// A-lines of the polar frame sampled from a Cartesian PNG (its depth is half the
    /// image side).
    #[arg(long, default_value_t = 832)]
    cartesian_alines: usize,
    /// Corridor (px) of `--model guided:M`.
    #[arg(long, default_value_t = 16)]
    corridor: usize,
    /// Frames per forward pass.
    #[arg(long, default_value_t = 4)]
    batch: usize,
    /// Draw the A-line encoding of a generated IVUS frame's true surfaces (upper, lower and
    /// presence per object) to this PNG and exit.
    #[arg(long)]
    encoding_figure: Option<PathBuf>,
    /// True surfaces `[n_objects, 3, n_alines]` of the first frame, to score against
    /// (default for the bundled sample: its truth).
    #[arg(long)]
    truth: Option<PathBuf>,
}

/// A frame and the name of where it came from.
type Named = (String, Array2<f32>);

/// Frames and a name for each (the file they came from).
fn load_frames(path: &PathBuf, args: &Args) -> Result<Vec<Named>, Box<dyn std::error::Error>> {
    if path.is_dir() {
        let mut pngs: Vec<PathBuf> = std::fs::read_dir(path)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")))
            .collect();
        pngs.sort();
        if pngs.is_empty() {
            return Err(format!("{}: no .png files in the folder", path.display()).into());
        }
        let frames = pngs.iter().map(|p| load_png(p, args)).collect::<Result<Vec<_>, _>>()?;
        let size = frames[0].1.dim();
        if let Some((name, f)) = frames.iter().find(|f| f.1.dim() != size) {
            return Err(format!(
                "{name}: {:?} A-lines x depth, the folder's first frame {size:?}; SURFACES.npy needs one size",
                f.dim()
            )
            .into());
        }
        return Ok(frames);
    }
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default();
    let data = match ext.as_str() {
        "npy" => npy::read(path)?,
        "tif" | "tiff" => tiff::read(path)?,
        "png" => return Ok(vec![load_png(path, args)?]),
        "dcm" | "dicom" => {
            let opts = io::dicom::DicomOptions::default();
            let (stream, meta, centre) = io::dicom::read_stream(path, NonFinitePolicy::Reject, &opts)?;
            report_dicom(&meta, centre.as_ref());
            let name = path.display().to_string();
            let scale = 1.0 / meta.full_scale();
            return Ok(stream
                .view()
                .outer_iter()
                .enumerate()
                .map(|(k, f)| (format!("{name}[{k}]"), f.mapv(|v| v * scale)))
                .collect());
        }
        _ => {
            return Err(
                format!("{}: expected .npy, .tif, .tiff, .png, .dcm or a folder of PNGs", path.display()).into()
            );
        }
    };
    let scale = match &data {
        ArrayData::U8(_) => 1.0 / 255.0,
        ArrayData::U16(_) => 1.0 / 65535.0,
        ArrayData::F32(_) => 1.0,
    };
    let a = data.to_f32();
    let a = match a.ndim() {
        2 => a.insert_axis(Axis(0)),
        3 => a,
        n => {
            return Err(
                format!("{}: {n}-D array; expected [n, n_alines, depth] or [n_alines, depth]", path.display()).into()
            );
        }
    };
    let a = a.into_dimensionality::<ndarray::Ix3>()?;
    if a.is_empty() {
        return Err(format!("{}: no frames", path.display()).into());
    }
    let name = path.display().to_string();
    Ok(a.outer_iter().enumerate().map(|(k, f)| (format!("{name}[{k}]"), f.mapv(|v| v * scale))).collect())
}

/// One PNG as a polar frame `(n_alines, depth)`.
fn load_png(path: &std::path::Path, args: &Args) -> Result<(String, Array2<f32>), Box<dyn std::error::Error>> {
    let img = oct_core::io::png::read_gray(path)?;
    let (h, w) = img.dim();
    let cartesian = match args.layout {
        PngLayout::Auto => h == w,
        PngLayout::Polar => false,
        PngLayout::Cartesian => true,
    };
    let name = path.display().to_string();
    if cartesian {
        if h != w {
            return Err(format!("{name}: a Cartesian view must be square, this is {w} x {h}").into());
        }
        let geo = ScanGeometry::builder(args.cartesian_alines, (w / 2).max(8)).output_size(w).build()?;
        let cart = img.mapv(|v| v as f32 / 255.0);
        return Ok((name, oct_core::PolarSampler::new(geo).convert(cart.view())?));
    }
    if h < 8 || w < 8 {
        return Err(format!("{name}: {w} x {h} is too small for a polar frame").into());
    }
    Ok((name, Array2::from_shape_fn((w, h), |(i, d)| img[[d, i]] as f32 / 255.0)))
}

fn load_truth(path: &PathBuf, objects: &[String]) -> Result<SurfaceSet, Box<dyn std::error::Error>> {
    let t = npy::read_f32(path, 3)?.into_dimensionality::<ndarray::Ix3>()?;
    if t.shape()[0] != objects.len() || t.shape()[1] != 3 {
        return Err(
            format!("{}: shape {:?}, expected [{}, 3, n_alines]", path.display(), t.shape(), objects.len()).into()
        );
    }
    let surfaces = objects
        .iter()
        .enumerate()
        .map(|(j, o)| {
            Surface::new(
                o.clone(),
                t.slice(ndarray::s![j, 0, ..]).to_vec(),
                t.slice(ndarray::s![j, 1, ..]).to_vec(),
                t.slice(ndarray::s![j, 2, ..]).to_vec(),
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(SurfaceSet::new(surfaces)?)
}

/// Polar view (left, A-lines across) and Cartesian view (right) with the boundaries.
fn overlay(frame: &Array2<f32>, set: &SurfaceSet, path: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
    let mut c = Canvas::new(512 + 512 + 30, 512 + 40, WHITE);
    overlay_into(&mut c, frame, set)?;
    c.save(path)?;
    Ok(())
}

fn overlay_into(c: &mut Canvas, frame: &Array2<f32>, set: &SurfaceSet) -> Result<(), Box<dyn std::error::Error>> {
    let (na, nd) = frame.dim();
    let side = 512usize;
    let pw = 512usize; // polar view width (A-lines resampled), height = side
    // Polar: x = A-line, y = depth.
    for y in 0..side {
        let d = y * nd / side;
        for x in 0..pw {
            let i = x * na / pw;
            let v = common::to_u8(frame[[i, d]]);
            c.set(x as i64, (y + 30) as i64, [v, v, v]);
        }
    }
    let geo = ScanGeometry::builder(na, nd).output_size(side).build()?;
    for row in 0..side {
        for col in 0..side {
            let (a, d) = geo.cartesian_to_polar(col as f64, row as f64);
            if d >= 0.0 && d < nd as f64 {
                let v = common::to_u8(frame[[(a as usize).min(na - 1), d as usize]]);
                c.set((pw + 30 + col) as i64, (row + 30) as i64, [v, v, v]);
            }
        }
    }
    for (j, s) in set.surfaces().iter().enumerate() {
        let col = CYCLE[j % CYCLE.len()];
        for i in 0..na {
            if s.presence()[i] < PRESENCE_THRESHOLD {
                continue;
            }
            for (k, y) in [s.upper()[i], s.lower()[i]].into_iter().enumerate() {
                if k == 1 && i % 3 != 0 {
                    continue; // dotted lower boundary
                }
                let x = i as f64 * pw as f64 / na as f64;
                let yy = 30.0 + y as f64 * side as f64 / nd as f64;
                c.disc(x, yy, 1.0, col);
                let (cc, rr) = geo.polar_to_cartesian(i as f64, y as f64);
                c.disc(pw as f64 + 30.0 + cc, 30.0 + rr, 1.0, col);
            }
        }
        c.text(4.0 + 130.0 * j as f64, 8.0, s.name(), col, 2);
    }
    Ok(())
}

/// The encoding scheme (sec. 3.3.5) on a generated IVUS frame: polar and Cartesian views
/// with each object's boundaries, and under them one presence strip per object.
fn encoding_figure(path: &std::path::Path, overwrite: bool) -> Result<(), Box<dyn std::error::Error>> {
    if path.exists() && !overwrite {
        return Err(format!("{} exists; pass --overwrite to replace it", path.display()).into());
    }
    // The first seed from 40 whose frame shows both plaque and calcium.
    let mut seed = 40;
    let s = loop {
        let s = Task::Ivus.generate(512, 256, seed)?;
        let shown = |o: &str| s.surfaces.get(o).is_some_and(|x| x.presence().iter().any(|&p| p > 0.5));
        if (shown("plaque") && shown("calcium")) || seed > 80 {
            break s;
        }
        seed += 1;
    };
    let na = s.image.nrows();
    let mut c = Canvas::new(512 + 512 + 30, 552 + 18 * s.surfaces.len() + 30, WHITE);
    overlay_into(&mut c, &s.image, &s.surfaces)?;
    for (j, surf) in s.surfaces.surfaces().iter().enumerate() {
        let y0 = 552.0 + 18.0 * j as f64 + 10.0;
        let col = CYCLE[j % CYCLE.len()];
        for x in 0..512usize {
            let i = x * na / 512;
            let on = surf.presence()[i] >= PRESENCE_THRESHOLD;
            for dy in 0..12 {
                c.set(x as i64, (y0 + dy as f64) as i64, if on { col } else { [235, 235, 235] });
            }
        }
        c.text(530.0, y0 + 2.0, &format!("presence of {} (upper: solid, lower: dotted)", surf.name()), col, 1);
    }
    c.text(530.0, 552.0 - 4.0, "A-line (angle) ->", [0, 0, 0], 1);
    c.save(path)?;
    println!("wrote {}", path.display());
    Ok(())
}

/// The encoders `--model` selects (ACE-Net segments batches).
enum Enc {
    Net(Box<AceNetEncoder>),
    Classical(PathSearchEncoder),
    Guided(Box<GuidedEncoder<AceNetEncoder>>),
}

impl Enc {
    fn objects(&self) -> Vec<String> {
        match self {
            Enc::Net(n) => n.objects(),
            Enc::Classical(c) => c.objects(),
            Enc::Guided(g) => g.objects(),
        }
    }
    fn encode(&mut self, f: ndarray::ArrayView2<'_, f32>) -> Result<SurfaceSet, AceError> {
        match self {
            Enc::Net(n) => n.encode(f),
            Enc::Classical(c) => c.encode(f),
            Enc::Guided(g) => g.encode(f),
        }
    }
}

fn main() {
    if let Err(e) = real_main() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn real_main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    if args.batch == 0 || args.batch > 256 {
        return Err(format!("--batch {}: 1 to 256 frames per forward pass", args.batch).into());
    }
    if let Some(p) = &args.encoding_figure {
        return encoding_figure(p, args.overwrite);
    }
    let bundled = args.input.is_none();
    let input = args.input.clone().unwrap_or_else(|| PathBuf::from(SAMPLE));
    let device = if args.model == "classical" { burn::prelude::Device::flex() } else { args.device.device()? };
    let mut enc = match args.model.as_str() {
        "classical" => Enc::Classical(PathSearchEncoder::new(PathSearchParams::default())?),
        "oct" | "ivus" => Enc::Net(Box::new(AceNetEncoder::shipped_on(Task::parse(&args.model)?, &device)?)),
        "oct-catheter" => Enc::Net(Box::new(AceNetEncoder::shipped_catheter_on(&device)?)),
        m if m.starts_with("guided:") => {
            let inner = &m["guided:".len()..];
            let net = match inner {
                "oct" => AceNetEncoder::shipped_on(Task::Oct, &device)?,
                "oct-catheter" => AceNetEncoder::shipped_catheter_on(&device)?,
                dir => AceNetEncoder::load(dir, &device)?,
            };
            Enc::Guided(Box::new(GuidedEncoder::new(net, PathSearchParams::default(), args.corridor)?))
        }
        dir => Enc::Net(Box::new(AceNetEncoder::load(dir, &device)?)),
    };
    let objects = enc.objects();
    let named = load_frames(&input, &args)?;
    let (names, frames): (Vec<String>, Vec<Array2<f32>>) = named.into_iter().unzip();
    let (na, nd) = frames[0].dim();
    println!(
        "{}: {} frames of {na} A-lines x {nd} depth; model {} ({})",
        input.display(),
        frames.len(),
        args.model,
        objects.join(", ")
    );

    let (out, overlay_dir) = match &args.out {
        Some(o) => (o.clone(), args.overlay.clone()),
        None => {
            let dir = common::fresh_dir("acenet-out")?;
            (dir.join("surfaces.npy"), Some(args.overlay.clone().unwrap_or(dir)))
        }
    };
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    let side = out.with_extension("json");
    for p in [&out, &side] {
        if p.exists() && !args.overwrite {
            return Err(format!("{} exists; pass --overwrite to replace it", p.display()).into());
        }
    }

    // Warm-up, then timed segmentation; the quality check is timed apart.
    enc.encode(frames[0].view()).map_err(|e| format!("{}: {e}", names[0]))?;
    let started = Instant::now();
    let mut results = Vec::with_capacity(frames.len());
    for (chunk, nm) in frames.chunks(args.batch).zip(names.chunks(args.batch)) {
        let views: Vec<_> = chunk.iter().map(|f| f.view()).collect();
        let got = match &mut enc {
            Enc::Net(net) => net.encode_batch(&views),
            Enc::Classical(c) => views.iter().map(|v| c.encode(*v)).collect(),
            Enc::Guided(g) => views.iter().map(|v| g.encode(*v)).collect(),
        };
        results.extend(got.map_err(|e: AceError| format!("{}: {e}", nm[0]))?);
    }
    let ms = started.elapsed().as_secs_f64() * 1e3 / frames.len() as f64;
    let tq = Instant::now();
    let quality: Vec<Option<FrameQuality>> = frames
        .iter()
        .zip(&results)
        .map(|(f, set)| SheathTissue::from_set(set).map(|st| quality::assess(f.view(), &st)).transpose())
        .collect::<Result<_, _>>()?;
    let ms_q = tq.elapsed().as_secs_f64() * 1e3 / frames.len() as f64;

    let n_obj = objects.len();
    let arr = SurfaceSet::stack(&results)?;
    let mode = if args.overwrite { WriteMode::Overwrite } else { WriteMode::CreateNew };
    npy::write(&out, arr.view().into_dyn(), mode)?;
    let per_frame: Vec<serde_json::Value> = names
        .iter()
        .zip(&quality)
        .enumerate()
        .map(|(k, (n, q))| serde_json::json!({"index": k, "source": n, "quality": q}))
        .collect();
    let sidecar = serde_json::json!({
        "surfaces": out.file_name().map(|f| f.to_string_lossy().to_string()),
        "shape": [frames.len(), n_obj, 3, na],
        "objects": objects,
        "rows": ["upper", "lower", "presence"],
        "model": args.model,
        "frames": per_frame,
    });
    std::fs::write(&side, serde_json::to_string_pretty(&sidecar)?)?;
    println!(
        "wrote {} [{}, {n_obj}, 3, {na}] and {}; {ms:.1} ms per frame to segment (batch {}), {ms_q:.1} ms to score",
        out.display(),
        frames.len(),
        side.display(),
        args.batch
    );
    let scored: Vec<f32> = quality.iter().flatten().map(|q| q.score).collect();
    if !scored.is_empty() {
        let low = scored.iter().filter(|&&q| q < 0.7).count();
        println!(
            "quality: mean {:.2}, lowest {:.2}; {low} of {} frames below 0.7 (do not act on those)",
            scored.iter().sum::<f32>() / scored.len() as f32,
            scored.iter().copied().fold(f32::INFINITY, f32::min),
            scored.len()
        );
    }

    if objects.iter().any(|o| o == "submucosa") && objects.iter().any(|o| o == "mucosa") {
        println!("tissue identification, 16 sectors (H healthy, S suspicious, - no tissue):");
        for (k, set) in results.iter().enumerate().take(16) {
            let sectors = identify(set, &TissueParams::default())?;
            let codes: String = sectors.iter().map(|s| s.class.code()).collect();
            let layered: f32 = sectors.iter().map(|s| s.layered_fraction).sum::<f32>() / sectors.len() as f32;
            println!("  frame {k:>3}: {codes}  (mean layered fraction {layered:.2})");
        }
    }

    let truth = args.truth.clone().or_else(|| bundled.then(|| PathBuf::from(SAMPLE_TRUTH)));
    if let Some(t) = truth {
        let truth = load_truth(&t, &objects)?;
        println!("frame 0 against {}:", t.display());
        for (o, sc) in objects.iter().zip(score(&results[0], &truth, nd, PRESENCE_THRESHOLD)?) {
            println!("  {o:<12} JI {:.3}  DSC {:.3}  MBD {:.2} px", sc.jaccard, sc.dice, sc.mbd);
        }
    }

    if let Some(dir) = overlay_dir {
        common::ensure_dir(&dir)?;
        for (k, (f, set)) in frames.iter().zip(&results).enumerate().take(args.max_overlays) {
            let p = dir.join(format!("overlay_{k:03}.png"));
            if p.exists() && !args.overwrite && !bundled {
                return Err(format!("{} exists; pass --overwrite to replace it", p.display()).into());
            }
            overlay(f, set, &p)?;
        }
        println!("overlays in {}", dir.display());
    }
    Ok(())
}
