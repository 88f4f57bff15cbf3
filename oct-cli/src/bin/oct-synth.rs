//! `oct-synth`: writes a synthetic OCT (or IVUS) stream distorted by known NURD, its true
//! warps and pictures.
//!
//! ```text
//! oct-synth --frames 100 --alines 832 --depth 512 --seed 1 \
//!     --mode pullback --out video.npy --truth warp.npy --png pics
//! oct-synth                # a small sample in a fresh folder
//! oct-synth --kind catheter --frames 100 --alines 832 --depth 512 \
//!     --seed 1 --pullback-speed 2 --nurd mild --style random --out V.npy --truth T.npy \
//!     --truth-absolute TA.npy --surfaces S.npy --png pics
//! ```
//! `--kind catheter` runs the physically grounded catheter simulator
//! (`oct_core::synth::catheter`): frames are streamed to disk as they are made, surfaces are
//! per frame `[N, objects, 3, H]` with the object names in a sidecar `S.json`, `--truth`
//! holds the warps relative to frame 0 and `--truth-absolute` those against the true beam
//! angles; `--contact C.npy` writes the contact arcs as u8 `[N, H]`.
//! Outputs: the raw stream as NPY `[N, H, W]` (f32 in [0, 1], or u8 with `--dtype u8`;
//! `.tif` writes a multi-page TIFF instead), the true warps as f32 NPY `[N, H]` (frame 0 all
//! zeros, `raw[i] = true[(i + P[i]) mod H]`), optionally the frame-0 surfaces as f32 NPY
//! `[objects, 3, H]` (upper, lower, presence), and PNGs: Cartesian B-scans of the clean
//! and the distorted first / last frames, en-face images before and after distortion.

use std::path::PathBuf;
use std::time::Instant;

#[path = "../progress.rs"]
mod progress;

use clap::{Parser, ValueEnum};
use ndarray::{Array2, Array3, Axis};
use oct_core::display::DisplayMap;
use oct_core::enface::{Projection, project};
use oct_core::io::{WriteMode, npy, png, tiff};
use oct_core::params::in_range;
use oct_core::synth::catheter::{self, CatheterParams, CatheterSim, NurdLevel, Style};
use oct_core::synth::nurd::{NurdGenerator, VideoMode};
use oct_core::synth::{IvusParams, IvusScene, NurdParams, OctScene};
use oct_core::{ScanConverter, ScanGeometry, SurfaceSet};

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq)]
enum Kind {
    Oct,
    Ivus,
    Catheter,
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq)]
enum StyleArg {
    Random,
    Phantom,
    Clean,
    Clinical,
    /// The traits of real catheter frames (held out of training).
    Lab,
    /// The tissue system of `lab` alone.
    LabTissue,
    /// The tube-phantom system of `lab` alone.
    LabPhantom,
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq)]
enum NurdArg {
    None,
    Mild,
    Strong,
    Periodic,
    StickSlip,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Mode {
    Noise,
    Speckle,
    Pullback,
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq)]
enum OutType {
    F32,
    U8,
}

#[derive(Parser, Debug)]
#[command(about = "Synthetic OCT / IVUS streams with known NURD")]
struct Args {
    /// Number of frames.
    /// [range: 1 to 100000]
    #[arg(long, value_parser = in_range::<usize>(1, 100000), default_value_t = 16)]
    frames: usize,
    /// A-lines per frame.
    /// [range: 8 to 16384]
    #[arg(long, value_parser = in_range::<usize>(8, 16384), default_value_t = 832)]
    alines: usize,
    /// Depth samples per A-line.
    /// [range: 8 to 16384]
    #[arg(long, value_parser = in_range::<usize>(8, 16384), default_value_t = 512)]
    depth: usize,
    /// Seed of everything random.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// What the video shows.
    #[arg(long, value_enum, default_value_t = Mode::Pullback)]
    mode: Mode,
    /// OCT or IVUS scene warped by the 2-D NURD generator (IVUS: noise mode only), or the
    /// catheter simulator.
    #[arg(long, value_enum, default_value_t = Kind::Oct)]
    kind: Kind,
    /// Catheter: pullback speed (mm/s).
    /// [range: 0 to 200]
    #[arg(long, value_parser = in_range::<f64>(0.0, 200.0), default_value_t = 0.0)]
    pullback_speed: f64,
    /// Catheter: NURD of the motor.
    #[arg(long, value_enum, default_value_t = NurdArg::Mild)]
    nurd: NurdArg,
    /// Catheter: appearance style.
    #[arg(long, value_enum, default_value_t = StyleArg::Random)]
    style: StyleArg,
    /// Catheter: internal pullback: the sheath stays fixed while the lens moves inside it
    /// (at --pullback-speed), and its texture changes along its length.
    #[arg(long)]
    internal_pullback: bool,
    /// Catheter, internal pullback: length along the sheath over which its texture changes (mm).
    /// [range: 0.01 to 1000]
    #[arg(long, value_parser = in_range::<f64>(0.01, 1000.0), default_value_t = 1.5)]
    sheath_texture_mm: f64,
    /// Catheter: draw the sheath from this seed instead of --seed, so a ruler recording and a
    /// later scan share one catheter.
    #[arg(long)]
    sheath_seed: Option<u64>,
    /// Catheter: record against a ruler (a flat plate with marks) instead of the style's
    /// scene, to calibrate a reference stack with `denurd-calibrate`.
    #[arg(long)]
    ruler: bool,
    /// Catheter, --ruler: pitch of the marks (mm).
    /// [range: 0.01 to 100]
    #[arg(long, value_parser = in_range::<f64>(0.01, 100.0), default_value_t = 0.3)]
    ruler_pitch_mm: f64,
    /// Catheter, --ruler: distance of the plate from the probe axis (mm; default: the sheath's
    /// outer radius plus 30 % of the depth range).
    /// [range: 0 to 1000]
    #[arg(long, value_parser = in_range::<f64>(0.0, 1000.0))]
    ruler_distance_mm: Option<f64>,
    /// Catheter, --ruler: direction of the plate's normal (degrees).
    /// [range: -360 to 360]
    #[arg(long, value_parser = in_range::<f64>(-360.0, 360.0), default_value_t = 60.0)]
    ruler_normal_deg: f64,
    /// Catheter: output warps against the true beam angles (.npy, [N, H]).
    #[arg(long)]
    truth_absolute: Option<PathBuf>,
    /// Catheter: output contact arcs (.npy u8, [N, H]).
    #[arg(long)]
    contact: Option<PathBuf>,
    /// Maximum non-uniform shift m_s (A-line pixels).
    /// [range: 0 to 1000]
    #[arg(long, value_parser = in_range::<f32>(0.0, 1000.0), default_value_t = 20.0)]
    max_shift: f32,
    /// Maximum group-rotation step per frame (A-line pixels).
    /// [range: 0 to 1000]
    #[arg(long, value_parser = in_range::<f32>(0.0, 1000.0), default_value_t = 2.0)]
    max_rotation_step: f32,
    /// Output stream (.npy or .tif).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Output true warps (.npy).
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Output frame-0 surfaces (.npy, [objects, 3, H]).
    #[arg(long)]
    surfaces: Option<PathBuf>,
    /// Folder for pictures.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Catheter: write every frame as a polar LabelMe annotation into this folder, the way
    /// labs draw them: `s{seed}_f{k}.png` (rows = depth, columns = A-lines) and
    /// `s{seed}_f{k}.json`, label `1` = the sheath's outer boundary, `2` = the tissue
    /// surface (along the bottom where the tissue is out of view); for
    /// `train-acenet --data DIR --labels 1=sheath,2=tissue`.
    #[arg(long)]
    labelme: Option<PathBuf>,
    /// Element type of the stream file.
    #[arg(long, value_enum, default_value_t = OutType::F32)]
    dtype: OutType,
    /// Replace existing output files.
    #[arg(long)]
    overwrite: bool,
    /// Largest stream file this run may write (GiB).
    /// [range: 1 to 1024]
    #[arg(long, value_parser = in_range::<u64>(1, 1024), default_value_t = 64)]
    max_output_gib: u64,
}

/// Display value in [0, 1] to u8.
fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// The stream written frame by frame: NPY or TIFF, f32 or u8.
enum VideoWriter {
    NpyF32(npy::StreamWriter<f32>),
    NpyU8(npy::StreamWriter<u8>),
    TifF32(tiff::StackWriter<f32>),
    TifU8(tiff::StackWriter<u8>),
}

impl VideoWriter {
    fn create(
        path: &std::path::Path,
        dtype: OutType,
        (n, h, w): (usize, usize, usize),
        mode: WriteMode,
    ) -> oct_core::Result<Self> {
        let tif = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("tif") || e.eq_ignore_ascii_case("tiff"));
        Ok(match (tif, dtype) {
            (false, OutType::F32) => Self::NpyF32(npy::StreamWriter::create(path, &[n, h, w], mode)?),
            (false, OutType::U8) => Self::NpyU8(npy::StreamWriter::create(path, &[n, h, w], mode)?),
            (true, OutType::F32) => Self::TifF32(tiff::StackWriter::create(path, n, (h, w), None, mode)?),
            (true, OutType::U8) => Self::TifU8(tiff::StackWriter::create(path, n, (h, w), None, mode)?),
        })
    }

    fn write(&mut self, f: &Array2<f32>) -> oct_core::Result<()> {
        match self {
            Self::NpyF32(w) => w.write(f.view().into_dyn()),
            Self::NpyU8(w) => w.write(f.mapv(to_u8).view().into_dyn()),
            Self::TifF32(w) => w.write(f.view()),
            Self::TifU8(w) => w.write(f.mapv(to_u8).view()),
        }
    }

    fn finish(self) -> oct_core::Result<()> {
        match self {
            Self::NpyF32(w) => w.finish(),
            Self::NpyU8(w) => w.finish(),
            Self::TifF32(w) => w.finish(),
            Self::TifU8(w) => w.finish(),
        }
    }
}

fn main() {
    if let Err(e) = run(Args::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

/// Most frames per run.
const MAX_FRAMES: usize = 100_000;
/// Most A-lines or depth samples per frame.
const MAX_SIDE: usize = 16_384;
/// The pictures `--png` writes (generator kinds).
const PNG_NAMES: [&str; 5] = [
    "cartesian_clean_first.png",
    "cartesian_raw_last.png",
    "polar_raw_last.png",
    "enface_before_distortion.png",
    "enface_after_distortion.png",
];

/// Refuses an existing output before any work is done.
fn check_new(path: &std::path::Path, overwrite: bool) -> Result<(), Box<dyn std::error::Error>> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| format!("{}: cannot create its folder: {e}", path.display()))?;
    }
    let mode = if overwrite { WriteMode::Overwrite } else { WriteMode::CreateNew };
    oct_core::io::check_writable(path, mode).map_err(|e| -> Box<dyn std::error::Error> {
        match e {
            oct_core::Error::WouldOverwrite { .. } => {
                format!("{} exists; pass --overwrite to replace it", path.display()).into()
            }
            other => other.to_string().into(),
        }
    })
}

/// Bounds on the counts, before anything is allocated or simulated.
fn check_counts(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    if args.frames == 0 || args.frames > MAX_FRAMES {
        return Err(format!(
            "--frames {}: 1 to {MAX_FRAMES} per run (run again with another --seed for more)",
            args.frames
        )
        .into());
    }
    for (flag, v) in [("--alines", args.alines), ("--depth", args.depth)] {
        if !(8..=MAX_SIDE).contains(&v) {
            return Err(format!("{flag} {v}: 8 to {MAX_SIDE}").into());
        }
    }
    let bytes = (args.frames * args.alines * args.depth) as u64 * if args.dtype == OutType::U8 { 1 } else { 4 };
    let max = args.max_output_gib.saturating_mul(1 << 30);
    if args.out.is_some() && bytes > max {
        return Err(format!(
            "--frames {} x --alines {} x --depth {} would write {:.1} GiB, above --max-output-gib {}; raise it to allow this",
            args.frames,
            args.alines,
            args.depth,
            bytes as f64 / (1u64 << 30) as f64,
            args.max_output_gib
        )
        .into());
    }
    Ok(())
}

fn run(mut args: Args) -> Result<(), Box<dyn std::error::Error>> {
    check_counts(&args)?;
    if let Some(o) = &args.out {
        let ext = o.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default();
        if !matches!(ext.as_str(), "npy" | "tif" | "tiff") {
            return Err(format!("--out {}: the stream is written as .npy or .tif / .tiff", o.display()).into());
        }
    }
    if args.out.is_none()
        && args.truth.is_none()
        && args.png.is_none()
        && args.surfaces.is_none()
        && args.labelme.is_none()
    {
        let dir = oct_core::io::fresh_dir("synth-sample")?;
        args.out = Some(dir.join("video.npy"));
        args.truth = Some(dir.join("warp.npy"));
        args.surfaces = Some(dir.join("surfaces.npy"));
        args.png = Some(dir.join("png"));
        println!("no outputs given: writing a sample into {}/", dir.display());
    }
    if args.kind == Kind::Catheter {
        return run_catheter(&args);
    }
    if args.truth_absolute.is_some() || args.contact.is_some() {
        return Err("--truth-absolute and --contact need --kind catheter".into());
    }
    let mode = match args.mode {
        Mode::Noise => VideoMode::Noise,
        Mode::Speckle => VideoMode::Speckle,
        Mode::Pullback => VideoMode::Pullback,
    };
    let params =
        NurdParams { max_shift: args.max_shift, max_rotation_step: args.max_rotation_step, ..NurdParams::default() };
    let t0 = Instant::now();
    let (generator, sheath_end, sample_m) = match args.kind {
        Kind::Oct => {
            let scene = OctScene::builder(args.alines, args.depth).seed(args.seed).build()?;
            let sheath_end = (scene.params().sheath_outer_m / scene.pixel_size_m()).ceil() as usize + 4;
            (NurdGenerator::new(&scene, mode, args.frames, params, args.seed)?, sheath_end, scene.pixel_size_m())
        }
        Kind::Ivus => {
            let scene = IvusScene::new(args.alines, args.depth, args.seed, IvusParams::default())?;
            let sheath_end = (IvusParams::default().catheter_radius_m / scene.pixel_size_m()).ceil() as usize + 4;
            let sample_m = scene.pixel_size_m();
            let s = scene.render()?;
            (
                NurdGenerator::from_image(s.image, s.surfaces, mode, args.frames, params, args.seed)?,
                sheath_end,
                sample_m,
            )
        }
        Kind::Catheter => unreachable!("handled by run_catheter"),
    };
    let (n, h, w) = (args.frames, args.alines, args.depth);
    let mode_w = if args.overwrite { WriteMode::Overwrite } else { WriteMode::CreateNew };
    // Every output is opened (and refused if it exists) before the first frame is made; the
    // stream goes to disk frame by frame, so memory does not grow with --frames.
    let is_tif = args.out.as_ref().is_some_and(|o| o.extension().is_some_and(|e| e == "tif" || e == "tiff"));
    if let Some(t) = &args.truth {
        check_new(t, args.overwrite)?;
    }
    if let Some(p) = &args.surfaces {
        check_new(p, args.overwrite)?;
    }
    if let Some(dir) = &args.png {
        for name in PNG_NAMES {
            check_new(&dir.join(name), args.overwrite)?;
        }
    }
    let mut stream_f32 = match (&args.out, args.dtype, is_tif) {
        (Some(o), OutType::F32, false) => Some(npy::StreamWriter::<f32>::create(o, &[n, h, w], mode_w)?),
        _ => None,
    };
    let mut stream_u8 = match (&args.out, args.dtype, is_tif) {
        (Some(o), OutType::U8, false) => Some(npy::StreamWriter::<u8>::create(o, &[n, h, w], mode_w)?),
        _ => None,
    };
    // Fiji shows a TIFF stack in millimetres along depth and degrees around.
    let units = tiff::ImageJMeta::polar(sample_m * 1e3, h, None);
    let mut tif_f32 = match (&args.out, args.dtype, is_tif) {
        (Some(o), OutType::F32, true) => Some(tiff::StackWriter::<f32>::create(o, n, (h, w), Some(&units), mode_w)?),
        _ => None,
    };
    let mut tif_u8 = match (&args.out, args.dtype, is_tif) {
        (Some(o), OutType::U8, true) => Some(tiff::StackWriter::<u8>::create(o, n, (h, w), Some(&units), mode_w)?),
        _ => None,
    };
    let mut clean_enface = Array2::<f32>::zeros((h, n));
    let mut raw_enface = Array2::<f32>::zeros((h, n));
    let mut warps = Array2::<f32>::zeros((n, h));
    let mut first_clean = None;
    let mut last_raw = None;
    let mut surfaces0: Option<SurfaceSet> = None;
    let band = (sheath_end.min(w - 1), w);
    let bar = progress::frames_bar(n, "oct-synth");
    for (k, frame) in generator.enumerate() {
        bar.inc(1);
        let f = frame?;
        warps.row_mut(k).assign(&ndarray::ArrayView1::from(f.warp.as_slice()));
        let e = project(f.clean.view().insert_axis(Axis(0)), band.0, band.1, Projection::Mean)?;
        clean_enface.column_mut(k).assign(&e.column(0));
        let e = project(f.raw.view().insert_axis(Axis(0)), band.0, band.1, Projection::Mean)?;
        raw_enface.column_mut(k).assign(&e.column(0));
        if let Some(sw) = stream_f32.as_mut() {
            sw.write(f.raw.view().into_dyn())?;
        }
        if let Some(sw) = stream_u8.as_mut() {
            sw.write(f.raw.mapv(to_u8).view().into_dyn())?;
        }
        if let Some(tw) = tif_f32.as_mut() {
            tw.write(f.raw.view())?;
        }
        if let Some(tw) = tif_u8.as_mut() {
            tw.write(f.raw.mapv(to_u8).view())?;
        }
        if k == 0 {
            first_clean = Some(f.clean);
            surfaces0 = Some(f.surfaces);
        }
        last_raw = Some(f.raw);
    }
    bar.finish_and_clear();
    let gen_s = t0.elapsed().as_secs_f64();
    if let Some(sw) = stream_f32 {
        sw.finish()?;
    }
    if let Some(sw) = stream_u8 {
        sw.finish()?;
    }
    if let Some(tw) = tif_f32 {
        tw.finish()?;
    }
    if let Some(tw) = tif_u8 {
        tw.finish()?;
    }
    if let Some(out) = &args.out {
        println!("stream   {} ({n} x {h} x {w}, {:?})", out.display(), args.dtype);
    }
    if let Some(t) = &args.truth {
        npy::write(t, warps.view().into_dyn(), mode_w)?;
        println!("truth    {} ({n} x {h} f32 warps, frame 0 zeros)", t.display());
    }
    if let (Some(p), Some(s)) = (&args.surfaces, &surfaces0) {
        let arr = s.to_array();
        npy::write(p, arr.view().into_dyn(), mode_w)?;
        let names: Vec<&str> = s.surfaces().iter().map(|s| s.name()).collect();
        println!("surfaces {} (objects {:?} x [upper, lower, presence] x {h})", p.display(), names);
    }
    if let Some(dir) = &args.png {
        std::fs::create_dir_all(dir)?;
        let conv = ScanConverter::new(ScanGeometry::builder(h, w).output_size(1024.min(2 * w)).build()?);
        let fixed = DisplayMap { log: false, window: oct_core::display::Window::Fixed(0.0, 1.0) };
        let clean0 = first_clean.expect("at least one frame");
        let last = last_raw.expect("at least one frame");
        png::write_mapped(dir.join(PNG_NAMES[0]), conv.convert(clean0.view())?.view(), &fixed, mode_w)?;
        png::write_mapped(dir.join(PNG_NAMES[1]), conv.convert(last.view())?.view(), &fixed, mode_w)?;
        png::write_mapped(dir.join(PNG_NAMES[2]), last.view(), &fixed, mode_w)?;
        let map = DisplayMap::default();
        png::write_mapped(dir.join(PNG_NAMES[3]), clean_enface.view(), &map, mode_w)?;
        png::write_mapped(dir.join(PNG_NAMES[4]), raw_enface.view(), &map, mode_w)?;
        println!("pictures {}/ (Cartesian clean/raw, polar raw, en-face before/after distortion)", dir.display());
    }
    println!("generated {n} frames of {h} x {w} in {gen_s:.2} s ({:.1} ms/frame)", 1e3 * gen_s / n as f64);
    Ok(())
}

/// The catheter simulator, streamed frame by frame to the outputs.
fn run_catheter(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let style = match args.style {
        StyleArg::Random => Style::Random,
        StyleArg::Phantom => Style::Phantom,
        StyleArg::Clean => Style::Clean,
        StyleArg::Clinical => Style::Clinical,
        StyleArg::Lab => Style::Lab,
        StyleArg::LabTissue => Style::LabTissue,
        StyleArg::LabPhantom => Style::LabPhantom,
    };
    let nurd = match args.nurd {
        NurdArg::None => NurdLevel::None,
        NurdArg::Mild => NurdLevel::Mild,
        NurdArg::Strong => NurdLevel::Strong,
        NurdArg::Periodic => NurdLevel::Periodic,
        NurdArg::StickSlip => NurdLevel::StickSlip,
    };
    let mut params = CatheterParams::from_style(style, nurd, args.seed)?;
    params.pullback_speed_m_s = args.pullback_speed * 1e-3;
    if args.internal_pullback {
        params = params.internal_pullback(args.pullback_speed * 1e-3, args.sheath_texture_mm * 1e-3);
    }
    if args.ruler {
        let outer = params.sheath.inner_radius_m + params.sheath.thickness_m;
        let distance = args.ruler_distance_mm.map_or(outer + 0.3 * params.optics.range_m, |d| d * 1e-3);
        params = params.ruler_recording(distance, args.ruler_normal_deg.to_radians(), args.ruler_pitch_mm * 1e-3);
    }
    let mut sim = CatheterSim::new(params, args.alines, args.depth, args.seed)?;
    if let Some(s) = args.sheath_seed {
        sim = sim.with_sheath_seed(s);
    }
    eprintln!(
        "catheter: frame rate {:.3} Hz, lens travel {:.4} mm per frame",
        1.0 / sim.frame_period_s(),
        sim.params().pullback_speed_m_s * sim.frame_period_s() * 1e3
    );
    let (n, h, w) = (args.frames, args.alines, args.depth);
    let mode_w = if args.overwrite { WriteMode::Overwrite } else { WriteMode::CreateNew };
    let mut video = args.out.as_ref().map(|o| VideoWriter::create(o, args.dtype, (n, h, w), mode_w)).transpose()?;
    let mut truth = args.truth.as_ref().map(|p| npy::StreamWriter::<f32>::create(p, &[n, h], mode_w)).transpose()?;
    let mut truth_abs =
        args.truth_absolute.as_ref().map(|p| npy::StreamWriter::<f32>::create(p, &[n, h], mode_w)).transpose()?;
    let n_obj = catheter::OBJECTS.len();
    let mut surf =
        args.surfaces.as_ref().map(|p| npy::StreamWriter::<f32>::create(p, &[n, n_obj, 3, h], mode_w)).transpose()?;
    let mut contact = args.contact.as_ref().map(|p| npy::StreamWriter::<u8>::create(p, &[n, h], mode_w)).transpose()?;
    // The surfaces' JSON sidecar is opened now, so an existing one stops the run before it
    // starts rather than after every frame has been made.
    let sidecar = match &args.surfaces {
        Some(p) => {
            let side = p.with_extension("json");
            let f = if args.overwrite {
                std::fs::File::create(&side)
            } else {
                std::fs::OpenOptions::new().write(true).create_new(true).open(&side)
            };
            Some(f.map_err(|e| format!("{}: {e}", side.display()))?)
        }
        None => None,
    };
    let sheath_end = ((sim.params().sheath.inner_radius_m + sim.params().sheath.thickness_m - sim.start_radius_m())
        / sim.pixel_size_m())
    .ceil()
    .max(0.0) as usize
        + 4;
    let band = (sheath_end.min(w - 1), w);
    let mut enface = Array2::<f32>::zeros((h, n));
    let (mut first, mut last) = (None, None);
    let mut pullback = Vec::with_capacity(n);
    let t0 = Instant::now();
    let mut gen_s = 0.0;
    let bar = progress::frames_bar(n, "oct-synth");
    for k in 0..n {
        bar.inc(1);
        let tg = Instant::now();
        let f = sim.next_frame()?;
        gen_s += tg.elapsed().as_secs_f64();
        if let Some(v) = video.as_mut() {
            v.write(&f.image)?;
        }
        if let Some(t) = truth.as_mut() {
            t.write(ndarray::ArrayView1::from(f.warp_relative.as_slice()).into_dyn())?;
        }
        if let Some(t) = truth_abs.as_mut() {
            t.write(ndarray::ArrayView1::from(f.warp_absolute.as_slice()).into_dyn())?;
        }
        if let Some(s) = surf.as_mut() {
            let mut arr = Array3::<f32>::zeros((n_obj, 3, h));
            for (o, sf) in f.surfaces.surfaces().iter().enumerate() {
                arr.slice_mut(ndarray::s![o, 0, ..]).assign(&ndarray::ArrayView1::from(sf.upper()));
                arr.slice_mut(ndarray::s![o, 1, ..]).assign(&ndarray::ArrayView1::from(sf.lower()));
                arr.slice_mut(ndarray::s![o, 2, ..]).assign(&ndarray::ArrayView1::from(sf.presence()));
            }
            s.write(arr.view().into_dyn())?;
        }
        if let Some(dir) = &args.labelme {
            std::fs::create_dir_all(dir)?;
            let stem = format!("s{}_f{k:04}", args.seed);
            let img = f.image.mapv(to_u8);
            png::write_gray(dir.join(format!("{stem}.png")), img.t(), mode_w)?;
            let (sh, ti) = (f.surfaces.get("sheath").ok_or("no sheath")?, f.surfaces.get("tissue").ok_or("no tissue")?);
            let all = vec![true; h];
            let seen: Vec<bool> = (0..h).map(|i| ti.is_present(i)).collect();
            let json = oct_acenet::labelme::polar_json(
                h,
                w,
                &[("1", sh.lower(), &all), ("2", ti.upper(), &seen)],
                4,
                Some(&format!("{stem}.png")),
                None,
            );
            let path = dir.join(format!("{stem}.json"));
            oct_core::io::write_text(&path, &json, mode_w).map_err(|e| match e {
                oct_core::Error::WouldOverwrite { .. } => {
                    format!("{} exists; pass --overwrite to replace it", path.display())
                }
                other => other.to_string(),
            })?;
        }
        if let Some(c) = contact.as_mut() {
            let v: Vec<u8> = f.contact.iter().map(|&b| b as u8).collect();
            c.write(ndarray::ArrayView1::from(&v[..]).into_dyn())?;
        }
        if args.png.is_some() {
            let e = project(f.image.view().insert_axis(Axis(0)), band.0, band.1, Projection::Mean)?;
            enface.column_mut(k).assign(&e.column(0));
        }
        pullback.push(f.pullback_m);
        if k == 0 {
            first = Some(f.image.clone());
        }
        if k + 1 == n {
            last = Some(f.image);
        }
    }
    bar.finish_and_clear();
    if let Some(v) = video {
        v.finish()?;
    }
    for wr in [truth.map(|t| t.finish()), truth_abs.map(|t| t.finish()), surf.map(|s| s.finish())].into_iter().flatten()
    {
        wr?;
    }
    if let Some(c) = contact {
        c.finish()?;
    }
    let total_s = t0.elapsed().as_secs_f64();
    if let Some(out) = &args.out {
        println!("stream   {} ({n} x {h} x {w}, {:?})", out.display(), args.dtype);
    }
    if let Some(t) = &args.truth {
        println!("truth    {} ({n} x {h} f32 warps relative to frame 0)", t.display());
    }
    if let Some(t) = &args.truth_absolute {
        println!("truth    {} ({n} x {h} f32 warps against the true beam angles)", t.display());
    }
    if let (Some(p), Some(mut f)) = (&args.surfaces, sidecar) {
        let side = p.with_extension("json");
        let json = serde_json::json!({
            "objects": catheter::OBJECTS,
            "axes": ["frame", "object", "upper|lower|presence", "aline"],
            "units": "depth pixels",
            "pixel_size_m": sim.pixel_size_m(),
            "start_radius_m": sim.start_radius_m(),
            "frame_period_s": sim.frame_period_s(),
            "pullback_m": pullback,
            "style": style.name(),
            "seed": args.seed,
        });
        let text = serde_json::to_string_pretty(&json)?;
        std::io::Write::write_all(&mut f, text.as_bytes())?;
        println!("surfaces {} ([{n}, {n_obj}, 3, {h}]; names in {})", p.display(), side.display());
    }
    if let Some(c) = &args.contact {
        println!("contact  {} ({n} x {h} u8)", c.display());
    }
    if let Some(dir) = &args.png {
        std::fs::create_dir_all(dir)?;
        let offset = sim.start_radius_m() / sim.pixel_size_m();
        let conv =
            ScanConverter::new(ScanGeometry::builder(h, w).output_size(1024.min(2 * w)).probe_offset(offset).build()?);
        let fixed = DisplayMap { log: false, window: oct_core::display::Window::Fixed(0.0, 1.0) };
        let first = first.expect("at least one frame");
        let last = last.expect("at least one frame");
        png::write_mapped(dir.join("cartesian_first.png"), conv.convert(first.view())?.view(), &fixed, mode_w)?;
        png::write_mapped(dir.join("cartesian_last.png"), conv.convert(last.view())?.view(), &fixed, mode_w)?;
        png::write_mapped(dir.join("polar_first.png"), first.t(), &fixed, mode_w)?;
        png::write_mapped(dir.join("enface.png"), enface.view(), &DisplayMap::default(), mode_w)?;
        println!("pictures {}/ (Cartesian first/last, polar first, en-face)", dir.display());
    }
    println!(
        "generated {n} frames of {h} x {w} ({} style, NURD {:?}, {} mm/s): {:.1} ms/frame to simulate, {:.1} frames/s including the writes",
        style.name(),
        args.nurd,
        args.pullback_speed,
        1e3 * gen_s / n as f64,
        n as f64 / total_s
    );
    Ok(())
}
