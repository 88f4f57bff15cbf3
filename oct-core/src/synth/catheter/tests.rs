use super::*;
use crate::warp;

fn corr(a: ndarray::ArrayView2<'_, f32>, b: ndarray::ArrayView2<'_, f32>) -> f64 {
    let n = a.len() as f64;
    let ma = a.iter().map(|&v| v as f64).sum::<f64>() / n;
    let mb = b.iter().map(|&v| v as f64).sum::<f64>() / n;
    let (mut num, mut va, mut vb) = (0.0, 0.0, 0.0);
    for (&x, &y) in a.iter().zip(b.iter()) {
        let (x, y) = (x as f64 - ma, y as f64 - mb);
        num += x * y;
        va += x * x;
        vb += y * y;
    }
    num / (va * vb).sqrt()
}

fn mse(a: ndarray::ArrayView2<'_, f32>, b: ndarray::ArrayView2<'_, f32>) -> f64 {
    a.iter().zip(b.iter()).map(|(&x, &y)| ((x - y) as f64).powi(2)).sum::<f64>() / a.len() as f64
}

/// A quiet scene: clean style, no noise to speak of, no artefacts, no motion.
fn quiet(nurd: NurdLevel, seed: u64) -> CatheterParams {
    let mut p = CatheterParams::from_style(Style::Clean, nurd, seed).unwrap();
    p.optics.noise_floor = 1e-8;
    p.display.dynamic_range_db = 70.0;
    p
}

/// A concentric (or eccentric) round tube phantom with a plain sheath.
fn tube(ecc_mm: f64) -> CatheterParams {
    let mut p = CatheterParams::phantom();
    p.wall.cross_section = 0.0;
    p.wall.eccentricity_m = ecc_mm * 1e-3;
    p.sheath.irregularity = 0.0;
    p.sheath.offset_m = 0.0;
    p
}

#[test]
fn undistorted_frame_warped_by_the_absolute_truth_is_the_nurd_frame() {
    let (n, w) = (512, 160);
    let mut clean = CatheterSim::new(quiet(NurdLevel::None, 3), n, w, 3).unwrap();
    let mut nurd = CatheterSim::new(quiet(NurdLevel::Strong, 3), n, w, 3).unwrap();
    let mut worst = f64::INFINITY;
    let mut moved = 0.0f32;
    for _ in 0..4 {
        let c = clean.next_frame().unwrap();
        let d = nurd.next_frame().unwrap();
        assert!(c.warp_absolute.as_slice().iter().all(|&v| v.abs() < 1e-3), "--nurd none must be undistorted");
        let p = &d.warp_absolute;
        moved = moved.max(p.as_slice().iter().fold(0.0, |m, &v| m.max(v.abs())));
        let predicted = warp::apply(c.image.view(), p).unwrap();
        let good = corr(predicted.view(), d.image.view());
        // A warp off by 2 A-lines must fit clearly worse (speckle is a few A-lines wide).
        let off = WarpVector::new(p.as_slice().iter().map(|v| v + 2.0).collect()).unwrap();
        let shifted = warp::apply(c.image.view(), &off).unwrap();
        let (e_good, e_bad) = (mse(predicted.view(), d.image.view()), mse(shifted.view(), d.image.view()));
        assert!(e_good < 0.5 * e_bad, "truth MSE {e_good:.5} vs shifted by 2 A-lines {e_bad:.5}");
        worst = worst.min(good);
    }
    assert!(moved > 4.0, "strong NURD should move A-lines by several pixels, got {moved}");
    assert!(worst > 0.9, "warped undistorted frame vs NURD frame: correlation {worst:.3}");
}

#[test]
fn relative_truth_maps_frame_0_onto_frame_k() {
    let (n, w) = (512, 160);
    let mut sim = CatheterSim::new(quiet(NurdLevel::Strong, 5), n, w, 5).unwrap();
    let f0 = sim.next_frame().unwrap();
    assert!(f0.warp_relative.as_slice().iter().all(|&v| v == 0.0));
    for _ in 0..5 {
        let fk = sim.next_frame().unwrap();
        // Composition from the absolute truths.
        let composed = f0.warp_absolute.inverse().compose(&fk.warp_absolute).unwrap();
        for (a, b) in composed.as_slice().iter().zip(fk.warp_relative.as_slice()) {
            assert!(warp::circular_diff(*a, *b, n).abs() < 1e-3);
        }
        let aligned = warp::apply(f0.image.view(), &fk.warp_relative).unwrap();
        let good = corr(aligned.view(), fk.image.view());
        let plain = corr(f0.image.view(), fk.image.view());
        assert!(good > 0.9 && good > plain, "aligned {good:.3}, unaligned {plain:.3}");
    }
}

#[test]
fn pullback_decorrelates_speckle_faster_at_higher_speed() {
    let consecutive = |speed: f64| {
        let mut p = quiet(NurdLevel::None, 8);
        p.pullback_speed_m_s = speed;
        let mut sim = CatheterSim::new(p, 256, 200, 8).unwrap();
        let a = sim.next_frame().unwrap();
        let b = sim.next_frame().unwrap();
        corr(a.image.view(), b.image.view())
    };
    let (c0, c2, c20) = (consecutive(0.0), consecutive(2e-3), consecutive(20e-3));
    assert!(c0 > c2 && c2 > c20, "0 mm/s {c0:.3}, 2 mm/s {c2:.3}, 20 mm/s {c20:.3}");
    assert!(c0 > 0.99, "a static scene rescanned must give the same speckle: {c0:.4}");
}

#[test]
fn speckle_is_fully_developed_and_log_slope_matches_attenuation() {
    let mut p = tube(0.0);
    p.wall.lumen_radius_m = 0.9e-3;
    p.wall.layers[0].thickness_m = 3.0e-3;
    let mu = 2.0e3;
    p.wall.layers[0].mu_t = mu;
    p.optics.rayleigh_m = 10.0;
    p.optics.rolloff_db = 0.0;
    p.optics.noise_floor = 1e-9;
    p.optics.range_m = 2.5e-3;
    let (n, w) = (1024, 500);
    let mut sim = CatheterSim::new(p, n, w, 2).unwrap();
    let f = sim.next_frame().unwrap();
    let dr = sim.pixel_size_m();
    let j0 = ((0.9e-3 + 0.1e-3) / dr) as usize;
    let j1 = w - 20;
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    let (mut contrast, mut cnt) = (0.0, 0);
    for j in j0..j1 {
        let col = f.intensity.column(j);
        let mean = col.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
        let var = col.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n as f64;
        contrast += var.sqrt() / mean;
        cnt += 1;
        xs.push(j as f64 * dr);
        ys.push(col.iter().map(|&v| (v as f64).ln()).sum::<f64>() / n as f64);
    }
    let contrast = contrast / cnt as f64;
    assert!((contrast - 1.0).abs() < 0.1, "speckle contrast {contrast:.3} (fully developed: 1)");
    let (mx, my) = (xs.iter().sum::<f64>() / xs.len() as f64, ys.iter().sum::<f64>() / ys.len() as f64);
    let slope = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum::<f64>()
        / xs.iter().map(|x| (x - mx).powi(2)).sum::<f64>();
    assert!((slope + 2.0 * mu).abs() < 0.05 * 2.0 * mu, "log-intensity slope {slope:.1} /m, expected {}", -2.0 * mu);
}

/// The analytic wall radius of a round tube along `theta`.
fn tube_wall(p: &CatheterParams, theta: f64) -> f64 {
    let (r, e, psi) = (p.wall.lumen_radius_m, p.wall.eccentricity_m, p.wall.eccentricity_rad);
    let dt = theta - psi;
    e * dt.cos() + (r * r - (e * dt.sin()).powi(2)).sqrt()
}

#[test]
fn contact_arc_and_presence_agree_with_the_geometry() {
    // Near wall pressed 0.15 mm into the sheath, far wall beyond the depth range.
    let mut p = tube(0.0);
    let outer = p.sheath.inner_radius_m + p.sheath.thickness_m;
    p.wall.lumen_radius_m = 1.6e-3;
    p.wall.eccentricity_m = 1.6e-3 - outer + 0.15e-3;
    p.optics.range_m = 2.4e-3;
    let (n, w) = (720, 400);
    let mut sim = CatheterSim::new(p.clone(), n, w, 4).unwrap();
    let f = sim.next_frame().unwrap();
    let reach = sim.start_radius_m() + (w - 1) as f64 * sim.pixel_size_m();
    let sheath = f.surfaces.get("sheath").unwrap();
    let tissue = f.surfaces.get("tissue").unwrap();
    let (mut contacts, mut absent) = (0, 0);
    for i in 0..n {
        let theta = f.beam_angles_rad[i];
        let free = tube_wall(&p, theta);
        let expect_contact = free <= outer;
        let expect_present = free.max(outer) <= reach;
        // Exactly at the boundary the two can round either way.
        let margin = (free - outer).abs() > 1e-6 && (free - reach).abs() > 1e-6;
        if margin {
            assert_eq!(f.contact[i], expect_contact, "A-line {i}: contact");
            assert_eq!(tissue.is_present(i), expect_present, "A-line {i}: presence");
        }
        if f.contact[i] {
            contacts += 1;
            assert!((tissue.upper()[i] - sheath.lower()[i]).abs() < 1e-3, "contact: tissue at the sheath");
        } else if tissue.is_present(i) {
            assert!(tissue.upper()[i] > sheath.lower()[i]);
        }
        if !tissue.is_present(i) {
            absent += 1;
        }
    }
    assert!(contacts > n / 20 && absent > n / 20, "contact {contacts}, absent {absent}");
}

#[test]
fn same_seed_same_frames_whatever_the_thread_count() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let p = CatheterParams::from_style(Style::Random, NurdLevel::Mild, 21).unwrap();
            let mut sim = CatheterSim::new(p, 300, 180, 21).unwrap();
            (0..2).map(|_| sim.next_frame().unwrap()).collect::<Vec<_>>()
        })
    };
    let (a, b) = (run(1), run(3));
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.image, y.image);
        assert_eq!(x.warp_absolute, y.warp_absolute);
        assert_eq!(x.surfaces, y.surfaces);
    }
    let p = CatheterParams::from_style(Style::Random, NurdLevel::Mild, 22).unwrap();
    let other = CatheterSim::new(p, 300, 180, 22).unwrap().next_frame().unwrap();
    assert_ne!(other.image, a[0].image);
}

#[test]
fn clinical_style_has_a_grey_floor_and_clean_a_black_one() {
    let floor = |style: Style| {
        let p = CatheterParams::from_style(style, NurdLevel::None, 1).unwrap();
        let mut sim = CatheterSim::new(p, 256, 300, 1).unwrap();
        let f = sim.next_frame().unwrap();
        // Median of the top rows inside the catheter, below the first sample: noise only.
        let sheath = f.surfaces.get("sheath").unwrap();
        let mut v: Vec<f32> = Vec::new();
        for i in 0..256 {
            let top = (sheath.upper()[i] as usize).saturating_sub(3);
            v.extend(f.image.row(i).iter().take(top).filter(|&&x| x < 0.6));
        }
        v.sort_by(f32::total_cmp);
        v[v.len() / 2]
    };
    let (clinical, clean) = (floor(Style::Clinical), floor(Style::Clean));
    assert!((0.1..0.3).contains(&clinical), "clinical floor {clinical}");
    assert!(clean < 0.05, "clean floor {clean}");
}

#[test]
fn random_styles_cover_the_real_frame_traits() {
    let (mut contact, mut leaves, mut grey, mut thick, mut phantoms) = (0, 0, 0, 0, 0);
    for seed in 0..24 {
        let p = CatheterParams::from_style(Style::Random, NurdLevel::Mild, seed).unwrap();
        let mut sim = CatheterSim::new(p.clone(), 128, 160, seed).unwrap();
        let f = sim.next_frame().unwrap();
        assert!(f.image.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v)));
        contact += f.contact.iter().any(|&c| c) as usize;
        let t = f.surfaces.get("tissue").unwrap();
        leaves += (0..128).any(|i| !t.is_present(i)) as usize;
        grey += (p.display.floor_level > 0.15) as usize;
        thick += (p.sheath.thickness_m > 0.1e-3) as usize;
        phantoms += (p.scene != SceneKind::Lumen) as usize;
    }
    for (what, count) in [
        ("contact", contact),
        ("leaves view", leaves),
        ("grey floor", grey),
        ("thick sheath", thick),
        ("phantom", phantoms),
    ] {
        assert!(count >= 2, "{what}: only {count} of 24 random draws");
    }
}

#[test]
fn absurd_parameters_get_named_errors() {
    let mut p = CatheterParams::default();
    p.optics.range_m = -1.0;
    let e = CatheterSim::new(p, 256, 256, 0).unwrap_err().to_string();
    assert!(e.contains("optics.range_m"), "{e}");
    let mut p = CatheterParams::default();
    p.nurd.periodic = vec![(2, 0.6, 0.0)];
    assert!(CatheterSim::new(p, 256, 256, 0).unwrap_err().to_string().contains("motor.periodic"));
    assert!(CatheterSim::new(CatheterParams::default(), 4, 256, 0).is_err());
    assert!("weird".parse::<Style>().is_err() && "mild".parse::<NurdLevel>().is_ok());
}

/// The sheath band's texture per A-line: the mean over its depth samples, smoothed over 15
/// A-lines (speckle averages out, the texture stays).
fn sheath_profile(sim: &CatheterSim, f: &CatheterFrame) -> ndarray::Array2<f32> {
    let s = &sim.params().sheath;
    let lo = ((s.inner_radius_m - sim.start_radius_m()) / sim.pixel_size_m()).ceil().max(0.0) as usize;
    let hi = ((s.inner_radius_m + s.thickness_m - sim.start_radius_m()) / sim.pixel_size_m()).floor() as usize;
    let n = f.intensity.nrows();
    let raw: Vec<f32> = (0..n).map(|i| f.intensity.row(i).slice(ndarray::s![lo..hi]).mean().unwrap_or(0.0)).collect();
    ndarray::Array2::from_shape_fn((n, 1), |(i, _)| (0..15).map(|d| raw[(i + n + d - 7) % n]).sum::<f32>() / 15.0)
}

#[test]
fn internal_pullback_sheath_texture_changes_along_the_sheath() {
    // Two frames 4 mm apart along the sheath: the same texture without a texture length,
    // an unrelated one with a 1 mm texture length.
    let run = |length: f64| {
        let mut p = CatheterParams::from_style(Style::Clinical, NurdLevel::None, 3).unwrap();
        p.sheath.texture = 0.8;
        let period = 256.0 / p.optics.aline_rate_hz;
        let p = p.internal_pullback(4e-3 / period, length);
        let mut sim = CatheterSim::new(p, 256, 128, 3).unwrap();
        let a = sim.next_frame().unwrap();
        let b = sim.next_frame().unwrap();
        corr(sheath_profile(&sim, &a).view(), sheath_profile(&sim, &b).view())
    };
    let (fixed, varying) = (run(0.0), run(1e-3));
    eprintln!("sheath texture correlation 4 mm apart: fixed {fixed:.3}, over 1 mm {varying:.3}");
    // Measured 0.729 (fixed) and -0.081 (over 1 mm) on 2026-12-24. The limit was 0.7
    // when written, lowered to 0.6 by a later commit; the code meets 0.7 again.
    assert!(fixed > 0.7, "fixed texture: {fixed:.2}");
    assert!(varying < 0.4 && varying < fixed - 0.4, "texture over 1 mm: {varying:.2} vs {fixed:.2}");
}

#[test]
fn a_sheath_seed_shares_the_sheath_between_scenes() {
    let profile = |scene_seed: u64, sheath_seed: u64| {
        let p = CatheterParams::from_style(Style::Clinical, NurdLevel::None, scene_seed).unwrap();
        let mut sim = CatheterSim::new(p, 256, 128, scene_seed).unwrap().with_sheath_seed(sheath_seed);
        let f = sim.next_frame().unwrap();
        sheath_profile(&sim, &f)
    };
    // Clinical style: the same sheath geometry for every scene seed; the seed draws texture,
    // speckle and thickness.
    let same = corr(profile(1, 7).view(), profile(2, 7).view());
    let other = corr(profile(1, 7).view(), profile(2, 8).view());
    assert!(same > 0.9, "one sheath seed, two scenes: {same:.2}");
    assert!(other < 0.5 && other < same - 0.4, "two sheath seeds: {other:.2}");
}

#[test]
fn a_ruler_recording_is_a_flat_plate_seen_from_the_probe() {
    let base = CatheterParams::from_style(Style::Clinical, NurdLevel::None, 4).unwrap();
    let d = 1.2e-3;
    let p = base.ruler_recording(d, 1.0, 0.3e-3);
    p.check().unwrap();
    assert!(p.guide_wire.is_none() && p.motion.radial_m == 0.0);
    let mut sim = CatheterSim::new(p, 256, 256, 4).unwrap();
    let f = sim.next_frame().unwrap();
    let tissue = f.surfaces.get("tissue").unwrap();
    // Where present, the surface is at radius d / cos(theta - normal).
    let mut checked = 0;
    for i in 0..256 {
        if !tissue.is_present(i) {
            continue;
        }
        let th = std::f64::consts::TAU * i as f64 / 256.0;
        let r = sim.start_radius_m() + tissue.upper()[i] as f64 * sim.pixel_size_m();
        let want = d / (th - 1.0).cos();
        assert!((r - want).abs() < 2.0 * sim.pixel_size_m(), "A-line {i}: {r} vs {want}");
        checked += 1;
    }
    assert!(checked > 40, "{checked} A-lines see the plate");
}

/// The `lab` style shows the traits it is built from: a catheter band at constant depth
/// next to the probe above a darker gap, an eccentric sheath, and (phantom seeds) a
/// saturating reflector deeper than, and brighter than, the faint first surface.
#[test]
fn lab_style_shows_the_real_frame_traits() {
    let (n, depth) = (416, 385);
    let (mut lumens, mut phantoms) = (0, 0);
    for seed in 1..=6u64 {
        let p = CatheterParams::from_style(Style::Lab, NurdLevel::None, seed).unwrap();
        let phantom = p.scene == SceneKind::TubePhantom;
        let f = CatheterSim::new(p, n, depth, seed).unwrap().next_frame().unwrap();
        let sheath = f.surfaces.get("sheath").unwrap();
        let (lo, hi) = sheath.lower().iter().fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        // Eccentric: the sheath's depth changes by a fifth of its mean around one turn.
        assert!(hi - lo > 0.2 * 0.5 * (hi + lo), "seed {seed}: sheath {lo:.0}..{hi:.0} px is not eccentric");
        let mean = |a: usize, b: usize| f.image.slice(ndarray::s![.., a..b]).mean().unwrap();
        if phantom {
            phantoms += 1;
            // The brightest sample of each A-line lies deeper than the first surface.
            let t = f.surfaces.get("tissue").unwrap();
            let deeper = (0..n)
                .filter(|&i| t.is_present(i))
                .filter(|&i| {
                    let row = f.image.row(i);
                    let arg = (0..depth).max_by(|&a, &b| row[a].total_cmp(&row[b])).unwrap();
                    arg as f32 > t.upper()[i] + 10.0
                })
                .count();
            let present = (0..n).filter(|&i| t.is_present(i)).count();
            assert!(deeper * 10 > present * 8, "seed {seed}: the reflector is the brightest on {deeper} of {present}");
        } else {
            lumens += 1;
            // The catheter band at 1 - 3 % of the depth, darker below it.
            let (band, gap) = (mean(depth / 100 + 1, depth * 3 / 100), mean(depth * 4 / 100, depth * 6 / 100));
            assert!(band > gap + 0.1, "seed {seed}: band {band:.3} vs gap {gap:.3}");
        }
    }
    assert!(lumens > 0 && phantoms > 0, "6 seeds draw both scenes ({lumens} lumens, {phantoms} phantoms)");
}

/// `with_real_frame_traits` draws each trait on some seeds and not on others, and the
/// `lab` style is held out of the training styles.
#[test]
fn real_frame_traits_are_drawn() {
    let mut counts = [0usize; 4];
    for seed in 0..60u64 {
        let mut rng = Rng::new(seed);
        let p = CatheterParams::random(&mut rng).with_real_frame_traits(&mut rng);
        p.check().unwrap();
        counts[0] += usize::from(!p.sheath.inner_bands.is_empty());
        counts[1] += usize::from(p.wall.buried_reflector.is_some());
        counts[2] += usize::from(p.wall.lumen_mu_t > 0.0);
        counts[3] += usize::from(p.sheath.offset_m > 0.05 * p.sheath.inner_radius_m);
    }
    for (name, c) in ["inner bands", "buried reflector", "grey lumen", "eccentric sheath"].iter().zip(counts) {
        assert!((3..57).contains(&c), "{name}: drawn on {c} of 60 seeds");
    }
    assert!(!Style::ALL.contains(&Style::Lab) && Style::EVERY.contains(&Style::Lab));
    assert_eq!("lab".parse::<Style>().unwrap(), Style::Lab);
}

/// Inner bands must end inside the sheath, and buried reflectors need a positive depth.
#[test]
fn trait_parameters_are_checked() {
    let mut p = CatheterParams::default();
    p.sheath.inner_bands.push((0.0, 2.0 * p.sheath.inner_radius_m, 1e-3));
    assert!(p.check().is_err());
    let mut p = CatheterParams::default();
    p.wall.buried_reflector = Some((0.0, 1.0));
    assert!(p.check().is_err());
    let mut p = CatheterParams::default();
    p.wall.lumen_mu_t = f64::NAN;
    assert!(p.check().is_err());
}
