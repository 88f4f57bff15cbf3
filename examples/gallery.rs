//! Renders the README picture: a synthetic OCT frame and an IVUS frame, scan-converted,
//! side by side, with the ground-truth surfaces drawn over them.
//!
//! ```text
//! cargo run --release --example gallery -- docs/img/scenes.png
//! ```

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

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "gallery.png".into());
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
