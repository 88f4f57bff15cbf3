//! Synthetic scenes: speckle statistics, attenuation, determinism, ground truth, NURD.

use ndarray::{Array2, s};
use oct_core::synth::nurd::{NoiseParams, NurdGenerator, VideoMode, random_warp, rotation_sample, warp_pair};
use oct_core::synth::{IvusParams, IvusScene, NurdParams, OctParams, OctScene, Rng};
use oct_core::{Error, warp};

fn homogeneous(mu_t: f64, seed: u64) -> oct_core::synth::SceneImage {
    let mut p = OctParams::homogeneous(0.5, mu_t);
    p.acquisition.noise_floor = 1e-9;
    OctScene::builder(832, 512).seed(seed).params(p).build().unwrap().render().unwrap()
}

#[test]
fn speckle_is_fully_developed() {
    let sc = homogeneous(0.0, 11);
    // Away from the depth edges, where the PSF is truncated.
    let region = sc.intensity.slice(s![.., 20..490]);
    let mean = sc.mean_intensity.slice(s![.., 20..490]);
    let norm: Vec<f64> = region.iter().zip(mean.iter()).map(|(&i, &m)| (i / m) as f64).collect();
    let n = norm.len() as f64;
    let (mi, vi) = stats(norm.iter().copied());
    let amp: Vec<f64> = norm.iter().map(|v| v.sqrt()).collect();
    let (ma, va) = stats(amp.iter().copied());
    let ratio = ma / va.sqrt();
    let contrast = vi.sqrt() / mi;
    assert!((ratio - 1.913).abs() < 0.03, "amplitude mean/std {ratio} over {n} px");
    assert!((contrast - 1.0).abs() < 0.03, "intensity contrast {contrast}");
    assert!((mi - 1.0).abs() < 0.03, "speckle keeps the mean intensity: {mi}");
    let log_std = stats(amp.iter().map(|a| 20.0 * a.log10())).1.sqrt();
    assert!((log_std - 5.57).abs() < 0.15, "log-amplitude std {log_std} dB");
}

fn stats(v: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = v.clone().count() as f64;
    let m = v.clone().sum::<f64>() / n;
    (m, v.map(|x| (x - m).powi(2)).sum::<f64>() / n)
}

#[test]
fn log_intensity_slope_matches_attenuation() {
    let mu_t = 3.0e3; // 1/m
    let sc = homogeneous(mu_t, 5);
    let dz = 2.5e-3 / 512.0;
    // Mean log intensity per depth over all A-lines; the speckle offset of E[log] is constant.
    let (d0, d1) = (20usize, 300usize);
    let xs: Vec<f64> = (d0..d1).map(|d| d as f64).collect();
    let ys: Vec<f64> = (d0..d1)
        .map(|d| sc.intensity.column(d).iter().map(|&v| 10.0 * (v as f64).log10()).sum::<f64>() / 832.0)
        .collect();
    let (mx, my) = (xs.iter().sum::<f64>() / xs.len() as f64, ys.iter().sum::<f64>() / ys.len() as f64);
    let slope = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum::<f64>()
        / xs.iter().map(|x| (x - mx).powi(2)).sum::<f64>();
    let expected = -8.686 * mu_t * dz; // dB per pixel
    assert!((slope / expected - 1.0).abs() < 0.03, "slope {slope} dB/px, expected {expected}");
}

#[test]
fn same_seed_same_image_other_seed_other_image() {
    let a = OctScene::builder(256, 128).seed(42).build().unwrap().render().unwrap();
    let b = OctScene::builder(256, 128).seed(42).build().unwrap().render().unwrap();
    let c = OctScene::builder(256, 128).seed(43).build().unwrap().render().unwrap();
    assert_eq!(a.image, b.image);
    assert_eq!(a.surfaces, b.surfaces);
    assert_ne!(a.image, c.image);
    let i1 = IvusScene::new(128, 128, 7, IvusParams::default()).unwrap().render().unwrap();
    let i2 = IvusScene::new(128, 128, 7, IvusParams::default()).unwrap().render().unwrap();
    assert_eq!(i1.image, i2.image);
}

#[test]
fn image_is_log_compressed_into_unit_range() {
    let sc = OctScene::builder(832, 512).seed(1).build().unwrap().render().unwrap();
    assert!(sc.image.iter().all(|v| (0.0..=1.0).contains(v)));
    let acq = OctParams::default().acquisition;
    let (i, d) = (100, 300);
    let db = 10.0 * sc.intensity[[i, d]].log10();
    let expect = ((db - (acq.top_db - acq.dynamic_range_db)) / acq.dynamic_range_db).clamp(0.0, 1.0);
    assert!((sc.image[[i, d]] - expect).abs() < 1e-5);
}

#[test]
fn oct_surfaces_match_what_was_drawn() {
    let scene = OctScene::builder(832, 512).seed(3).build().unwrap();
    let sc = scene.render().unwrap();
    let m = &sc.mean_intensity;
    let sheath = sc.surfaces.get("sheath").unwrap();
    let mucosa = sc.surfaces.get("mucosa").unwrap();
    let sub = sc.surfaces.get("submucosa").unwrap();
    let mus = sc.surfaces.get("muscularis").unwrap();
    let p = scene.params();
    let contact = scene.contact_mask(0.0);
    assert!(contact.iter().any(|&c| c), "the default scene has a contact arc");
    let (mut checked, mut shadowed) = (0, 0);
    for i in 0..832 {
        // Sheath reflections peak at its boundaries.
        let up = sheath.upper()[i].round() as usize;
        assert!(m[[i, up]] > 0.5 * p.sheath_reflection as f32, "sheath peak at A-line {i}");
        // Layers stack without gaps.
        assert_eq!(mucosa.lower()[i], sub.upper()[i]);
        assert_eq!(sub.lower()[i], mus.upper()[i]);
        if !mucosa.is_present(i) {
            shadowed += 1;
            // Shadow: nothing beyond the wire.
            assert!(m.row(i).slice(s![mucosa.upper()[i].ceil() as usize..]).iter().all(|&v| v < 1e-3));
            continue;
        }
        if contact[i] {
            assert!((mucosa.upper()[i] - sheath.lower()[i]).abs() < 1e-3, "contact: tissue on the sheath");
            continue;
        }
        // Lumen is empty just above the tissue surface and tissue starts at it.
        let s0 = mucosa.upper()[i];
        let above = (s0.floor() as usize).saturating_sub(3);
        if above as f32 > sheath.lower()[i] + 8.0 {
            assert!(m[[i, above]] < 1e-4, "lumen at A-line {i}, depth {above}: {}", m[[i, above]]);
            assert!(m[[i, s0.ceil() as usize + 1]] > 1e-3, "tissue below the surface at A-line {i}");
            checked += 1;
        }
    }
    assert!(checked > 400 && shadowed > 0, "checked {checked}, shadowed {shadowed}");
}

#[test]
fn ivus_surfaces_and_calcium_shadow() {
    let scene = IvusScene::new(512, 512, 9, IvusParams::default()).unwrap();
    let sc = scene.render().unwrap();
    let names: Vec<&str> = sc.surfaces.surfaces().iter().map(|s| s.name()).collect();
    assert_eq!(names, ["catheter", "lumen", "wall", "plaque", "calcium"]);
    let cal = sc.surfaces.get("calcium").unwrap();
    let plaque = sc.surfaces.get("plaque").unwrap();
    let n_cal = (0..512).filter(|&i| cal.is_present(i)).count();
    assert!(n_cal > 0 && n_cal < 512);
    for i in 0..512 {
        if cal.is_present(i) {
            assert!(plaque.is_present(i), "calcium lies in plaque");
            let behind = cal.lower()[i].ceil() as usize + 1;
            assert!(sc.mean_intensity.row(i).slice(s![behind..]).iter().all(|&v| v == 0.0), "acoustic shadow");
            let edge = cal.upper()[i].ceil() as usize;
            let before = sc.mean_intensity[[i, edge - 2]];
            assert!(sc.mean_intensity[[i, edge]] > 5.0 * before && before > 0.0, "bright calcium edge over plaque");
        }
    }
}

#[test]
fn absurd_scene_parameters_are_refused() {
    assert!(OctScene::builder(4, 512).build().is_err());
    assert!(OctScene::builder(832, 0).build().is_err());
    let p = OctParams { sheath_outer_m: 1.0, ..OctParams::default() };
    assert!(matches!(OctScene::builder(64, 64).params(p).build(), Err(Error::InvalidParameter { .. })));
    let mut p = OctParams::default();
    p.layers[1].mu_t = f64::NAN;
    assert!(OctScene::builder(64, 64).params(p).build().is_err());
    let mut p = OctParams::default();
    p.acquisition.dynamic_range_db = 0.0;
    assert!(OctScene::builder(64, 64).params(p).build().is_err());
    let ip = IvusParams { lumen_radius_m: 0.1e-3, ..IvusParams::default() };
    assert!(IvusScene::new(64, 64, 0, ip).is_err());
}

fn quiet() -> NurdParams {
    NurdParams { noise: NoiseParams { gaussian_std: 0.0, salt_pepper: 0.0, shot: 0.0 }, ..NurdParams::default() }
}

#[test]
fn random_warps_are_bounded_smooth_and_invertible() {
    let p = NurdParams::default();
    let mut rng = Rng::new(4);
    for _ in 0..50 {
        let w = random_warp(832, &p, &mut rng).unwrap();
        let v = w.as_slice();
        assert!(v.iter().all(|x| x.abs() <= p.max_shift));
        assert!((0..832).all(|i| v[(i + 1) % 832] - v[i] > -0.9 - 1e-5), "monotone i + P[i]");
        assert!(v.iter().any(|x| x.abs() > 0.5), "not trivially zero");
    }
    assert!(random_warp(1, &p, &mut rng).is_err());
    let bad = NurdParams { max_shift: f32::NAN, ..NurdParams::default() };
    assert!(random_warp(8, &bad, &mut rng).is_err());
}

#[test]
fn video_truth_reproduces_the_raw_frames() {
    let scene = OctScene::builder(256, 128).seed(2).build().unwrap();
    for mode in [VideoMode::Noise, VideoMode::Pullback] {
        let frames: Vec<_> = NurdGenerator::new(&scene, mode, 6, quiet(), 8).unwrap().map(Result::unwrap).collect();
        assert!(frames[0].warp.as_slice().iter().all(|&v| v == 0.0), "frame 0 is the reference");
        assert_eq!(frames[0].rotation, 0.0);
        for f in &frames {
            let expect = warp::apply(f.clean.view(), &f.warp).unwrap();
            assert!(f.raw.iter().zip(expect.iter()).all(|(a, b)| (a - b).abs() < 1e-6));
            assert!((f.warp.mean() - f.rotation).abs() < 1e-3, "r_k is the mean of P_k");
        }
        assert!(frames[5].warp.as_slice().iter().any(|&v| v.abs() > 0.1));
    }
}

fn corr(a: ndarray::ArrayView2<f32>, b: ndarray::ArrayView2<f32>) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.sum() as f64 / n, b.sum() as f64 / n);
    let mut sab = 0.0;
    let mut saa = 0.0;
    let mut sbb = 0.0;
    for (&x, &y) in a.iter().zip(b.iter()) {
        let (x, y) = (x as f64 - ma, y as f64 - mb);
        sab += x * y;
        saa += x * x;
        sbb += y * y;
    }
    sab / (saa * sbb).sqrt()
}

#[test]
fn pullback_keeps_the_sheath_and_changes_the_tissue() {
    let scene = OctScene::builder(832, 512).seed(6).build().unwrap();
    let sheath_start = (scene.params().sheath_inner_m / scene.pixel_size_m()) as usize - 2;
    let sheath_end = (scene.params().sheath_outer_m / scene.pixel_size_m()) as usize + 2;
    let frames: Vec<_> =
        NurdGenerator::new(&scene, VideoMode::Pullback, 3, quiet(), 1).unwrap().map(Result::unwrap).collect();
    let (a, b) = (&frames[1].clean, &frames[2].clean);
    let sheath = corr(a.slice(s![.., sheath_start..sheath_end]), b.slice(s![.., sheath_start..sheath_end]));
    let tissue = corr(a.slice(s![.., sheath_end + 40..]), b.slice(s![.., sheath_end + 40..]));
    assert!(sheath > 0.99, "sheath correlation {sheath}");
    assert!(tissue < 0.9, "tissue decorrelates: {tissue}");
    assert!(frames[1].surfaces != frames[2].surfaces, "the tissue surface drifts");
    // A static video keeps its clean frame.
    let st: Vec<_> = NurdGenerator::new(&scene, VideoMode::Noise, 3, quiet(), 1).unwrap().map(Result::unwrap).collect();
    assert_eq!(st[1].clean, st[2].clean);
}

#[test]
fn training_pairs_and_arrays_carry_their_truth() {
    let img = OctScene::builder(256, 128).seed(1).build().unwrap().render().unwrap().image;
    let mut rng = Rng::new(3);
    let pair = warp_pair(&img, &quiet(), &mut rng).unwrap();
    assert_eq!(pair.distorted, warp::apply(pair.reference.view(), &pair.warp).unwrap());
    let s = rotation_sample(&img, &quiet(), 35.0, 2.0, &mut rng).unwrap();
    assert!(s.rotation.abs() <= 35.0 && s.delta.abs() <= 2.0);
    assert!((s.warp.mean() - s.rotation).abs() < 1e-3);
    assert_eq!(s.newest, warp::apply(s.reference.view(), &s.warp).unwrap());
    assert_eq!(s.previous_corrected, warp::rotate(s.reference.view(), s.delta).unwrap());
    let mut bad = img.clone();
    bad[[0, 0]] = f32::NAN;
    assert!(warp_pair(&bad, &quiet(), &mut rng).is_err());
}

#[test]
fn noise_modes_change_the_raw_frames() {
    let scene = OctScene::builder(128, 64).seed(2).build().unwrap();
    let f: Vec<_> = NurdGenerator::new(&scene, VideoMode::Speckle, 2, NurdParams::default(), 3)
        .unwrap()
        .map(Result::unwrap)
        .collect();
    let expect = warp::apply(f[1].clean.view(), &f[1].warp).unwrap();
    let diff = f[1].raw.iter().zip(expect.iter()).filter(|(a, b)| (*a - *b).abs() > 1e-6).count();
    assert!(diff > f[1].raw.len() / 2, "noise touched {diff} px");
    let bright = Array2::<f32>::zeros((16, 8));
    let mut b2 = bright.clone();
    oct_core::synth::nurd::add_bright_alines(&mut b2, 3, 0.5, &mut Rng::new(1));
    let rows = b2.outer_iter().filter(|r| r.iter().all(|&v| v > 0.2)).count();
    assert!((1..=3).contains(&rows));
}

#[test]
fn render_surface_places_the_given_tissue_and_refuses_bad_radii() {
    use oct_core::synth::ScattererField;
    let p = OctParams { guide_wire: false, ..OctParams::default() };
    let (n, d) = (128, 256);
    let scene = OctScene::builder(n, d).params(p.clone()).seed(5).build().unwrap();
    let dz = scene.pixel_size_m();
    // Tissue 1.0 mm out on the first half, pressed into the sheath on A-lines 70..80, none beyond.
    let surface: Vec<f64> = (0..n)
        .map(|i| match i {
            0..64 => 1.0e-3,
            70..80 => 0.2e-3,
            _ => f64::INFINITY,
        })
        .collect();
    let speckle = ScattererField::new(n, d, 1).intensity(0.8, 1.0);
    let img = scene.render_surface(&surface, &speckle, &speckle, 9).unwrap();
    let tissue = img.surfaces.get("mucosa").unwrap();
    for i in 0..64 {
        assert!(tissue.is_present(i));
        assert!((tissue.upper()[i] - (1.0e-3 / dz) as f32).abs() < 1e-3);
    }
    for i in 70..80 {
        assert!((tissue.upper()[i] - (p.sheath_outer_m / dz) as f32).abs() < 1e-3, "pressed onto the sheath");
    }
    for i in 96..n {
        assert!(!tissue.is_present(i));
    }
    // Tissue brightens the image where it is, and only there.
    let mean_after = |i: usize| img.mean_intensity.row(i).iter().skip((1.05e-3 / dz) as usize).sum::<f32>();
    assert!(mean_after(10) > 10.0 * mean_after(110).max(1e-9));
    let mut bad = surface.clone();
    bad[3] = f64::NAN;
    assert!(scene.render_surface(&bad, &speckle, &speckle, 9).is_err());
    assert!(scene.render_surface(&surface[..10], &speckle, &speckle, 9).is_err());
}
