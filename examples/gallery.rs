//! Renders the README picture: a synthetic OCT frame and an IVUS frame, scan-converted,
//! side by side, with the ground-truth surfaces drawn over them.
//!
//! ```text
//! cargo run --release --example gallery -- docs/img/scenes.png
//! cargo run --release --example gallery -- --catheter docs/img/catheter-gallery.png
//! ```
//! `--catheter` draws 12 frames of the catheter simulator's `random` style (seeds 0 - 11,
//! mild NURD), each as a Cartesian B-scan above its polar frame (depth downwards, A-lines
//! across), with the true tissue surface dotted in the polar frame where it is present.
//! `--encoding FILE` draws the A-line encoding (sec. 3.3.5) of a generated IVUS frame's
//! true surfaces: polar and Cartesian views with every object's upper (solid) and lower
//! (dotted) boundary, and under them one presence strip per object
//! (`cargo run --release --example gallery -- --encoding docs/img/acenet_encoding.png`).

mod common;

use ndarray::{Array2, s};
use oct_core::io::{WriteMode, png};
use oct_core::synth::{IvusParams, IvusScene, OctScene, SceneImage};
use oct_core::{ScanConverter, ScanGeometry};

fn view(scene: &SceneImage, size: usize) -> Result<Array2<u8>, oct_core::Error> {
    let (n, d) = scene.image.dim();
    let g = ScanGeometry::builder(n, d).output_size(size).build()?;
    let cart = ScanConverter::new(g).convert(scene.image.view())?;
    let mut img = cart.mapv(|v| (v.clamp(0.0, 1.0) * 255.0) as u8);
    // Ground truth: upper boundaries as white dots where present.
    for surf in scene.surfaces.surfaces() {
        for i in (0..n).step_by(3) {
            if surf.is_present(i) {
                let (c, r) = g.polar_to_cartesian(i as f64, surf.upper()[i] as f64);
                let (c, r) = (c.round() as usize, r.round() as usize);
                if r < size && c < size {
                    img[[r, c]] = 255;
                }
            }
        }
    }
    Ok(img)
}

/// 12 random-style catheter frames: Cartesian above polar, 4 columns x 3 rows.
fn catheter_gallery(out: &str) -> Result<(), Box<dyn std::error::Error>> {
    use oct_core::synth::catheter::{CatheterParams, CatheterSim, NurdLevel, Style};
    let (tile, polar_h, gap) = (240usize, 150usize, 6usize);
    let (cols, rows) = (4usize, 3usize);
    let cell_h = tile + polar_h + gap;
    let mut canvas = Array2::<u8>::from_elem((rows * cell_h + gap, cols * (tile + gap) + gap), 255);
    for seed in 0..(cols * rows) as u64 {
        let depth = [512usize, 640, 800][seed as usize % 3];
        let params = CatheterParams::from_style(Style::Random, NurdLevel::Mild, seed)?;
        let mut sim = CatheterSim::new(params, 832, depth, seed)?;
        let f = sim.next_frame()?;
        let g = ScanGeometry::builder(832, depth)
            .output_size(tile)
            .probe_offset(sim.start_radius_m() / sim.pixel_size_m())
            .build()?;
        let cart = ScanConverter::new(g).convert(f.image.view())?;
        let (r, c) = ((seed as usize / cols) * cell_h + gap, (seed as usize % cols) * (tile + gap) + gap);
        canvas.slice_mut(s![r..r + tile, c..c + tile]).assign(&cart.mapv(|v| (v.clamp(0.0, 1.0) * 255.0) as u8));
        let tissue = f.surfaces.get("tissue").expect("catheter frames have a tissue surface");
        for y in 0..polar_h {
            for x in 0..tile {
                let (i, j) = (x * 832 / tile, y * depth / polar_h);
                let mut v = (f.image[[i, j]].clamp(0.0, 1.0) * 255.0) as u8;
                let t = tissue.upper()[i] as usize * polar_h / depth;
                if tissue.is_present(i) && x % 3 == 0 && t == y {
                    v = if v > 127 { 0 } else { 255 };
                }
                canvas[[r + tile + 2 + y, c + x]] = v;
            }
        }
    }
    png::write_gray(out, canvas.view(), WriteMode::Overwrite)?;
    println!("wrote {out}");
    Ok(())
}

/// The encoding figure: the overlay of a generated IVUS frame, and a presence strip per object.
fn encoding_figure(out: &str) -> Result<(), Box<dyn std::error::Error>> {
    use common::plot::{Canvas, WHITE};
    use oct_core::display::{PALETTE, surface_overlay};
    // The first seed from 40 whose frame shows both plaque and calcium.
    let shown = |s: &oct_acenet::data::Sample, o: &str| {
        s.surfaces.get(o).is_some_and(|x| x.presence().iter().any(|&p| p > 0.5))
    };
    let mut seed = 40;
    let s = loop {
        let s = oct_acenet::data::Task::Ivus.generate(512, 256, seed)?;
        if (shown(&s, "plaque") && shown(&s, "calcium")) || seed > 80 {
            break s;
        }
        seed += 1;
    };
    let threshold = oct_acenet::metrics::PRESENCE_THRESHOLD;
    let pic = surface_overlay(s.image.view(), &s.surfaces, 512, 30, threshold)?;
    let n_obj = s.surfaces.len();
    let mut c = Canvas::new(pic.dim().1, 552 + 18 * n_obj + 30, WHITE);
    for ((y, x, _), _) in pic.indexed_iter().filter(|((_, _, ch), _)| *ch == 0) {
        c.set(x as i64, (y + 30) as i64, [pic[[y, x, 0]], pic[[y, x, 1]], pic[[y, x, 2]]]);
    }
    let na = s.image.nrows();
    for (j, surf) in s.surfaces.surfaces().iter().enumerate() {
        let col = PALETTE[j % PALETTE.len()];
        c.text(4.0 + 130.0 * j as f64, 8.0, surf.name(), col, 2);
        let y0 = 552.0 + 18.0 * j as f64 + 10.0;
        for x in 0..512usize {
            let on = surf.presence()[x * na / 512] >= threshold;
            for dy in 0..12 {
                c.set(x as i64, (y0 + dy as f64) as i64, if on { col } else { [235, 235, 235] });
            }
        }
        c.text(530.0, y0 + 2.0, &format!("presence of {} (upper: solid, lower: dotted)", surf.name()), col, 1);
    }
    c.text(530.0, 552.0 - 4.0, "A-line (angle) ->", [0, 0, 0], 1);
    c.save(std::path::Path::new(out))?;
    println!("wrote {out}");
    Ok(())
}

fn main() {
    common::exit_on_error(real_main());
}

fn real_main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().is_some_and(|a| a == "--catheter") {
        return catheter_gallery(args.get(1).map_or("catheter-gallery.png", |s| s.as_str()));
    }
    if args.first().is_some_and(|a| a == "--encoding") {
        return encoding_figure(args.get(1).map_or("acenet_encoding.png", |s| s.as_str()));
    }
    let out = args.first().cloned().unwrap_or_else(|| "gallery.png".into());
    let size = 400;
    let oct = OctScene::builder(832, 512).seed(1).build()?.render()?;
    let ivus = IvusScene::new(512, 512, 2, IvusParams::default())?.render()?;
    let mut both = Array2::<u8>::zeros((size, 2 * size + 8));
    both.slice_mut(s![.., ..size]).assign(&view(&oct, size)?);
    both.slice_mut(s![.., size + 8..]).assign(&view(&ivus, size)?);
    png::write_gray(&out, both.view(), WriteMode::Overwrite)?;
    println!("wrote {out}");
    Ok(())
}
