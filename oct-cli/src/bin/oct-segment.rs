//! `oct-segment`: segments polar OCT / IVUS frames with ACE-Net or a classical encoder and
//! writes per-A-line surfaces with a quality score per frame.
//!
//! ```text
//! oct-segment --input frames.npy --model ivus --out surfaces.npy --overlay pics
//! oct-segment --input stack.tif --model path/to/model-folder --out s.npy
//! oct-segment --input my-pngs/ --model classical --out s.npy --overlay pics
//! oct-segment --input frames.npy --model classical --out s.npy --labelme prelabels   # correct, then train-acenet --data prelabels
//! ```
//!
//! `--input` is NPY `[n, n_alines, depth]` or `[n_alines, depth]`, a TIFF stack, a PNG, a
//! folder of PNGs (sorted by name; polar = rows are depth and columns A-lines, Cartesian =
//! square scan-converted views, see `--layout`) or an IVOCT / IVUS DICOM file
//! (`oct_core::io::frames`): u8 and u16 data are scaled to [0, 1], f32 data are taken as
//! display values in [0, 1]. `--model` is one of `oct_acenet::ModelSpec`'s names: `oct`,
//! `ivus`, `oct-catheter` (the shipped networks), `classical`, `classical-ivus` (the path
//! searches), `guided:M` or a model folder. `SURFACES.npy` is f32
//! `[n, n_objects, 3, n_alines]` (upper, lower, presence) at the input's native A-line and
//! depth resolution; `SURFACES.json` beside it names the objects and gives each frame's
//! source and quality (`oct_acenet::quality`, `null` where the model has no sheath and
//! tissue surface). Overlays (`oct_core::display::surface_overlay`) show each frame in polar
//! and Cartesian views with every object's upper (solid) and lower (dotted) boundary where
//! it is present, in the colours the output lists. For OCT models the output also reports
//! tissue identification per sector (sec. 4.7): `H` healthy (submucosa under the surface),
//! `S` suspicious, `-` no tissue.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Parser;
use oct_core::params::in_range;

#[path = "../progress.rs"]
mod progress;
use oct_acenet::metrics::{PRESENCE_THRESHOLD, SheathTissue, score};
use oct_acenet::quality::{self, FrameQuality};
use oct_acenet::tissue::{TissueParams, identify};
use oct_acenet::{ModelSpec, encode_all};
use oct_core::display::{PALETTE, surface_overlay};
use oct_core::io::frames::{self, FrameParams, PngLayout};
use oct_core::io::{WriteMode, npy, png};
use oct_core::{FrameView, NonFinitePolicy, PolarFrame, SurfaceSet};

/// How PNG inputs are read (`--layout`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Layout {
    /// Square pictures are Cartesian, others polar.
    Auto,
    /// Rows are depth, columns A-lines.
    Polar,
    /// A Cartesian view around the catheter.
    Cartesian,
}

#[derive(Parser, Debug)]
#[command(about = "Segment polar OCT / IVUS frames with ACE-Net or a classical encoder")]
struct Args {
    /// Where the networks run: `cpu`, `cuda[:N]` or `wgpu[:N]` (the GPU backends need the `cuda` /
    /// `wgpu` cargo feature).
    #[arg(long, default_value = "cpu")]
    device: oct_acenet::device::DeviceChoice,
    /// Frames: .npy, .tif / .tiff, .png (or a folder of them) or .dcm (IVOCT / IVUS DICOM).
    #[arg(long)]
    input: PathBuf,
    /// `classical` (the OCT path search: sheath and tissue surface; the default, as it
    /// scores best on every held-out style, docs/acenet.md), `classical-ivus`, `oct`,
    /// `ivus`, `oct-catheter` (the shipped networks; `oct` also finds the submucosa and
    /// muscularis), a model folder (a network: config.json + model.bpk; or a calibrated
    /// classical encoder: classical.json, from `train-acenet --classical`), or `guided:M`
    /// (OCT model `M` refined by the path search within `--corridor` px).
    #[arg(long, default_value_t = ModelSpec::default_oct())]
    model: ModelSpec,
    /// Output NPY; `.json` beside it gets the sidecar.
    #[arg(long)]
    out: PathBuf,
    /// Folder for overlay PNGs.
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// Most frames to draw overlays for.
    /// [range: 0 to 10000]
    #[arg(long, value_parser = in_range::<usize>(0, 10000), default_value_t = 8)]
    max_overlays: usize,
    /// Replace existing output files.
    #[arg(long)]
    overwrite: bool,
    /// How PNG inputs are read: `auto` (square = Cartesian, else polar), `polar` or
    /// `cartesian`.
    #[arg(long, value_enum, default_value_t = Layout::Auto)]
    layout: Layout,
    /// A-lines of the polar frame sampled from a Cartesian PNG (its depth is half the
    /// image side).
    /// [range: 8 to 16384]
    #[arg(long, value_parser = in_range::<usize>(8, 16384), default_value_t = 832)]
    cartesian_alines: usize,
    /// Corridor (px) of `--model guided:M`.
    /// [range: 1 to 1024]
    #[arg(long, value_parser = in_range::<usize>(1, 1024), default_value_t = 16)]
    corridor: usize,
    /// Frames per forward pass.
    /// [range: 1 to 1024]
    #[arg(long, value_parser = in_range::<usize>(1, 1024), default_value_t = 4)]
    batch: usize,
    /// True surfaces `[n_objects, 3, n_alines]` of the first frame, to score against.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Pre-label: write every frame into this folder as a polar LabelMe annotation
    /// (`frame_NNNN.png`, rows = depth and columns = A-lines, and `frame_NNNN.json` with
    /// the linestrips `sheath` = the sheath's outer boundary and `tissue` = the tissue
    /// surface, drawn along the bottom where the tissue is absent), so a lab corrects the
    /// labels in LabelMe instead of drawing them; `train-acenet --data DIR` reads the
    /// folder back. Each file's `flags` say whether the frame's quality is below 0.7
    /// (`check_first`). OCT models with a sheath and a tissue surface only.
    #[arg(long)]
    labelme: Option<PathBuf>,
    /// A-lines between the points of a pre-labelled contour (`--labelme`).
    /// [range: 1 to 1024]
    #[arg(long, value_parser = in_range::<usize>(1, 1024), default_value_t = 4)]
    labelme_step: usize,
}

/// The pre-labels of `--labelme`: one polar LabelMe file and its PNG per frame.
fn write_labelme(
    dir: &Path,
    first: usize,
    views: &[FrameView<'_>],
    results: &[SurfaceSet],
    quality: &[Option<FrameQuality>],
    step: usize,
    mode: WriteMode,
) -> Result<(), Box<dyn std::error::Error>> {
    std::fs::create_dir_all(dir).map_err(|e| format!("--labelme {}: {e}", dir.display()))?;
    for (j, (f, set)) in views.iter().zip(results).enumerate() {
        let k = first + j;
        let st = SheathTissue::from_set(set)
            .ok_or("--labelme needs a model with a sheath and a tissue surface (an OCT model)")?;
        let (na, nd) = f.dim();
        let stem = format!("frame_{k:04}");
        let img = f.array().mapv(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8);
        png::write_gray(dir.join(format!("{stem}.png")), img.t(), mode)?;
        let sheath_seen = vec![true; na];
        let tissue_seen: Vec<bool> = st.presence.iter().map(|&p| p >= PRESENCE_THRESHOLD).collect();
        let json = oct_acenet::labelme::polar_json(
            na,
            nd,
            &[("sheath", &st.sheath, &sheath_seen), ("tissue", &st.tissue, &tissue_seen)],
            step,
            Some(&format!("{stem}.png")),
            None,
        );
        let mut v: serde_json::Value = serde_json::from_str(&json)?;
        let q = quality.get(j).copied().flatten();
        v["flags"] = serde_json::json!({ "check_first": q.is_none_or(|q| q.score < 0.7) });
        oct_core::io::write_text(dir.join(format!("{stem}.json")), &serde_json::to_string_pretty(&v)?, mode)?;
    }
    Ok(())
}

fn main() {
    if let Err(e) = run(Args::parse()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

/// Refuses an existing file unless `--overwrite`.
fn check_new(p: &Path, overwrite: bool) -> Result<(), String> {
    if let Some(parent) = p.parent().filter(|q| !q.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| format!("{}: cannot create its folder: {e}", p.display()))?;
    }
    let mode = if overwrite { WriteMode::Overwrite } else { WriteMode::CreateNew };
    oct_core::io::check_writable(p, mode).map_err(|e| match e {
        oct_core::Error::WouldOverwrite { .. } => format!("{} exists; pass --overwrite to replace it", p.display()),
        other => other.to_string(),
    })
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    if args.batch == 0 || args.batch > 256 {
        return Err(format!("--batch {}: 1 to 256 frames per forward pass", args.batch).into());
    }
    let side = args.out.with_extension("json");
    for p in [&args.out, &side] {
        check_new(p, args.overwrite)?;
    }
    let device = if args.model.is_learned() { args.device.device()? } else { burn::prelude::Device::flex() };
    let mut enc = args.model.open(&device, args.corridor)?;
    let objects = enc.objects();
    let png_layout = match args.layout {
        Layout::Auto => PngLayout::Auto,
        Layout::Polar => PngLayout::Polar,
        Layout::Cartesian => PngLayout::Cartesian,
    };
    let opts = FrameParams { png_layout, cartesian_alines: args.cartesian_alines, policy: NonFinitePolicy::Reject };
    let mut input = frames::open(&args.input, &opts)?;
    if let Some((meta, centre)) = input.dicom() {
        println!("{}", meta.summary(centre));
    }
    let n = input.len();
    let (na, nd) = input.frame_size();
    println!(
        "{}: {n} frames of {na} A-lines x {nd} depth; model {} ({})",
        args.input.display(),
        args.model,
        objects.join(", ")
    );
    let truth = match &args.truth {
        Some(t) => {
            let a = npy::read_f32(t, 3)?.into_dimensionality::<ndarray::Ix3>()?;
            Some((t, SurfaceSet::from_array(&objects, a.view()).map_err(|e| format!("--truth {}: {e}", t.display()))?))
        }
        None => None,
    };
    if let Some(dir) = &args.overlay {
        for k in 0..n.min(args.max_overlays) {
            check_new(&dir.join(format!("overlay_{k:03}.png")), args.overwrite)?;
        }
    }
    if let Some(dir) = &args.labelme {
        if !objects.iter().any(|o| o == "sheath") || !objects.iter().any(|o| o == "tissue" || o == "mucosa") {
            return Err(format!(
                "--labelme: model {} has no sheath and tissue surface ({})",
                args.model,
                objects.join(", ")
            )
            .into());
        }
        if args.labelme_step == 0 {
            return Err("--labelme-step 0: points every N A-lines, N >= 1".into());
        }
        for k in 0..n {
            for ext in ["png", "json"] {
                check_new(&dir.join(format!("frame_{k:04}.{ext}")), args.overwrite)?;
            }
        }
    }
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| format!("--out {}: {e}", args.out.display()))?;
    }
    if let Some(dir) = &args.overlay {
        std::fs::create_dir_all(dir).map_err(|e| format!("--overlay {}: {e}", dir.display()))?;
    }

    // Frames are read, segmented, scored and written one batch at a time: memory is one
    // batch however long the stream. The first frame warms the encoder up untimed.
    let mode = if args.overwrite { WriteMode::Overwrite } else { WriteMode::CreateNew };
    let mut out = npy::StreamWriter::<f32>::create(&args.out, &[n, objects.len(), 3, na], mode)?;
    let mut names: Vec<String> = Vec::with_capacity(n);
    let mut quality: Vec<Option<FrameQuality>> = Vec::with_capacity(n);
    let mut first_set: Option<SurfaceSet> = None;
    let mut sectors: Vec<String> = Vec::new();
    let (mut secs, mut secs_q) = (0.0f64, 0.0f64);
    let bar = progress::frames_bar(n, "oct-segment");
    let mut batch: Vec<(String, PolarFrame)> = Vec::with_capacity(args.batch);
    let mut done = 0usize;
    loop {
        batch.clear();
        for f in input.by_ref().take(args.batch) {
            batch.push(f?);
        }
        if batch.is_empty() {
            break;
        }
        // The reader checked every frame.
        let views: Vec<FrameView<'_>> = batch.iter().map(|(_, f)| f.checked()).collect();
        if done == 0 {
            enc.encode(views[0]).map_err(|e| format!("{}: {e}", batch[0].0))?;
        }
        let started = Instant::now();
        let results = encode_all(&mut enc, &views, args.batch).map_err(|(k, e)| format!("{}: {e}", batch[k].0))?;
        secs += started.elapsed().as_secs_f64();
        let tq = Instant::now();
        let q: Vec<Option<FrameQuality>> = views
            .iter()
            .zip(&results)
            .map(|(f, set)| SheathTissue::from_set(set).map(|st| quality::assess(*f, &st)).transpose())
            .collect::<Result<_, _>>()?;
        secs_q += tq.elapsed().as_secs_f64();
        out.write(SurfaceSet::stack(&results)?.view().into_dyn())?;
        if objects.iter().any(|o| o == "submucosa") && objects.iter().any(|o| o == "mucosa") {
            for (j, set) in results.iter().enumerate().filter(|(j, _)| done + j < 16) {
                let sec = identify(set, &TissueParams::default())?;
                let codes: String = sec.iter().map(|s| s.class.code()).collect();
                let layered: f32 = sec.iter().map(|s| s.layered_fraction).sum::<f32>() / sec.len() as f32;
                sectors.push(format!("  frame {:>3}: {codes}  (mean layered fraction {layered:.2})", done + j));
            }
        }
        if let Some(dir) = &args.labelme {
            write_labelme(dir, done, &views, &results, &q, args.labelme_step, mode)?;
        }
        if let Some(dir) = &args.overlay {
            for (j, (f, set)) in views.iter().zip(&results).enumerate().filter(|(j, _)| done + j < args.max_overlays) {
                let p = dir.join(format!("overlay_{:03}.png", done + j));
                let pic = surface_overlay(f.array(), set, 512, 30, PRESENCE_THRESHOLD)?;
                png::write_rgb(&p, pic.view(), mode)?;
            }
        }
        if first_set.is_none() {
            first_set = results.into_iter().next();
        }
        names.extend(batch.iter().map(|(name, _)| name.clone()));
        quality.extend(q);
        done += views.len();
        bar.inc(views.len() as u64);
    }
    bar.finish_and_clear();
    out.finish()?;
    let ms = secs * 1e3 / n as f64;
    let ms_q = secs_q * 1e3 / n as f64;
    let per_frame: Vec<serde_json::Value> = names
        .iter()
        .zip(&quality)
        .enumerate()
        .map(|(k, (n, q))| serde_json::json!({"index": k, "source": n, "quality": q}))
        .collect();
    let sidecar = serde_json::json!({
        "surfaces": args.out.file_name().map(|f| f.to_string_lossy().to_string()),
        "shape": [n, objects.len(), 3, na],
        "objects": objects,
        "rows": ["upper", "lower", "presence"],
        "model": args.model.to_string(),
        "frames": per_frame,
    });
    oct_core::io::write_text(&side, &serde_json::to_string_pretty(&sidecar)?, mode)?;
    println!(
        "wrote {} [{n}, {}, 3, {na}] and {}; {ms:.1} ms per frame to segment (batch {}), {ms_q:.1} ms to score",
        args.out.display(),
        objects.len(),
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
    if !sectors.is_empty() {
        println!("tissue identification, 16 sectors (H healthy, S suspicious, - no tissue):");
        sectors.iter().for_each(|l| println!("{l}"));
    }
    if let (Some((t, truth)), Some(first)) = (truth, &first_set) {
        println!("frame 0 against {}:", t.display());
        for (o, sc) in objects.iter().zip(score(first, &truth, nd, PRESENCE_THRESHOLD)?) {
            println!("  {o:<12} JI {:.3}  DSC {:.3}  MBD {:.2} px", sc.jaccard, sc.dice, sc.mbd);
        }
    }
    if let Some(dir) = &args.labelme {
        println!(
            "pre-labels in {}: frame_NNNN.png + .json (sheath, tissue); correct them in LabelMe, then \
             train-acenet --data {} (frames flagged check_first scored below 0.7)",
            dir.display(),
            dir.display()
        );
    }
    if let Some(dir) = &args.overlay {
        let legend: Vec<String> =
            objects.iter().enumerate().map(|(j, o)| format!("{o} {:?}", PALETTE[j % PALETTE.len()])).collect();
        println!("overlays in {} (colours RGB: {})", dir.display(), legend.join(", "));
    }
    Ok(())
}
