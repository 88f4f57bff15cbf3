//! Segments the bundled OCT sample with the shipped ACE-Net, scores frame 0 against the
//! sample's true surfaces, and writes the surfaces and two overlays into a fresh
//! `acenet-out/`.
//!
//! ```text
//! cargo run --release --example acenet              # the shipped OCT model
//! cargo run --release --example acenet -- classical # or any oct_acenet::ModelSpec name
//! ```
//! For your own frames (NPY, TIFF, PNG folders, DICOM), other models and the quality and
//! tissue reports: the `oct-segment` command line (`cargo install --path oct-cli`).

mod common;

use oct_acenet::metrics::{PRESENCE_THRESHOLD, score};
use oct_acenet::{ModelSpec, encode_all};
use oct_core::display::{PALETTE, surface_overlay};
use oct_core::io::frames::{FrameParams, read_frames};
use oct_core::io::{WriteMode, npy, png};
use oct_core::{FrameView, SurfaceSet};

fn main() {
    common::exit_on_error(run());
}

fn run() -> common::AnyResult {
    let model: ModelSpec = std::env::args().nth(1).as_deref().unwrap_or("oct").parse()?;
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/data");
    let input = read_frames(data.join("sample_oct.npy"), &FrameParams::default())?;
    let mut encoder = model.open(&burn::prelude::Device::flex(), 16)?;
    let objects = encoder.objects();
    let views: Vec<FrameView<'_>> = input.frames.iter().map(|f| f.checked()).collect();
    let (na, nd) = input.frame_size();
    println!("segmenting {} frames ({na} A-lines x {nd} depth) with {model}: {}", views.len(), objects.join(", "));

    let started = std::time::Instant::now();
    let sets = encode_all(&mut encoder, &views, 4).map_err(|(k, e)| format!("{}: {e}", input.names[k]))?;
    println!("{:.1} ms per frame", started.elapsed().as_secs_f64() * 1e3 / views.len() as f64);

    // The truth names the shipped OCT model's objects; other models are scored on the
    // objects they share with it.
    let truth_names = ["sheath", "mucosa", "submucosa", "muscularis"];
    let t = npy::read_f32(data.join("sample_oct_surfaces.npy"), 3)?.into_dimensionality::<ndarray::Ix3>()?;
    let truth = SurfaceSet::from_array(&truth_names, t.view())?;
    let shared: Vec<_> = sets[0].surfaces().iter().filter(|s| truth.get(s.name()).is_some()).cloned().collect();
    let mine = SurfaceSet::new(shared)?;
    let truth =
        SurfaceSet::new(mine.surfaces().iter().map(|s| truth.get(s.name()).cloned().expect("shared")).collect())?;
    println!("frame 0 against the sample's true surfaces:");
    for (s, sc) in mine.surfaces().iter().zip(score(&mine, &truth, nd, PRESENCE_THRESHOLD)?) {
        println!("  {:<12} JI {:.3}  DSC {:.3}  MBD {:.2} px", s.name(), sc.jaccard, sc.dice, sc.mbd);
    }

    let dir = oct_core::io::fresh_dir("acenet-out")?;
    npy::write(dir.join("surfaces.npy"), SurfaceSet::stack(&sets)?.view().into_dyn(), WriteMode::CreateNew)?;
    for k in 0..2.min(sets.len()) {
        let pic = surface_overlay(views[k].array(), &sets[k], 512, 30, PRESENCE_THRESHOLD)?;
        png::write_rgb(dir.join(format!("overlay_{k:03}.png")), pic.view(), WriteMode::CreateNew)?;
    }
    let legend: Vec<String> = objects.iter().zip(PALETTE.iter().cycle()).map(|(o, c)| format!("{o} {c:?}")).collect();
    println!(
        "wrote surfaces.npy [{}, {}, 3, {na}] and 2 overlays in {} ({})",
        sets.len(),
        objects.len(),
        dir.display(),
        legend.join(", ")
    );
    Ok(())
}
