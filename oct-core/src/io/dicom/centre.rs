//! Where the catheter centre of a Cartesian IVOCT / IVUS picture lies.

use ndarray::ArrayView2;

use super::CatheterCentre;

/// Finds the catheter centre of a Cartesian IVOCT / IVUS picture: the point around which the
/// nearest bright ring (the catheter sheath) is roundest.
///
/// From each candidate centre (a dark pixel: the catheter's axis), 64 rays go out to the first sample above half-way between the
/// picture's 5th and 99th percentiles (a ray that meets it within 2.5 pixels counts as a
/// miss); the candidate whose ray lengths vary least (mean absolute
/// deviation from their median, over the 80 % of rays nearest it) wins. The search covers the middle 60 % of the picture on a 2-pixel
/// grid, then refines to 0.25 pixels. [`CatheterCentre::is_confident`] says whether to trust
/// the answer; give the centre in [`DicomParams::centre`](super::DicomParams::centre) when it is not.
pub fn find_catheter_centre(picture: ArrayView2<'_, f32>) -> CatheterCentre {
    let (rows, cols) = picture.dim();
    let mut values: Vec<f32> = picture.iter().copied().filter(|v| v.is_finite()).collect();
    let fallback = CatheterCentre {
        centre: [(cols as f64 - 1.0) / 2.0, (rows as f64 - 1.0) / 2.0],
        sheath_radius: 0.0,
        spread: f64::INFINITY,
        coverage: 0.0,
        given: false,
    };
    if values.len() < 16 || rows < 8 || cols < 8 {
        return fallback;
    }
    values.sort_by(f32::total_cmp);
    let q = |f: f64| values[((values.len() - 1) as f64 * f) as usize];
    let threshold = 0.5 * (q(0.05) + q(0.99));
    if q(0.99) <= q(0.05) {
        return fallback;
    }
    let max_r = 0.45 * rows.min(cols) as f64;
    let score = |cx: f64, cy: f64| -> (f64, f64, f64) {
        // The catheter's axis is dark: a candidate on a bright pixel is none.
        if bilinear(picture, cx, cy).is_none_or(|v| v > threshold) {
            return (f64::INFINITY, 0.0, 0.0);
        }
        let mut radii = Vec::with_capacity(64);
        for i in 0..64 {
            let t = std::f64::consts::TAU * i as f64 / 64.0;
            let (dx, dy) = (t.cos(), t.sin());
            let mut r = 0.5;
            while r < max_r {
                if bilinear(picture, cx + r * dx, cy + r * dy).is_some_and(|v| v > threshold) {
                    // A ring closer than 2.5 pixels is no catheter lumen around this
                    // candidate (a speckle hole in tissue, a pixel beside the sheath).
                    if r >= 2.5 {
                        radii.push(r);
                    }
                    break;
                }
                r += 0.5;
            }
        }
        let coverage = radii.len() as f64 / 64.0;
        if radii.len() < 8 {
            return (f64::INFINITY, 0.0, coverage);
        }
        let med = median(&mut radii.clone());
        // Mean absolute deviation over the middle 80 % of the deviations: robust to a few
        // rays that hit a guide wire or miss the ring, but not to half of them.
        let mut dev: Vec<f64> = radii.iter().map(|r| (r - med).abs()).collect();
        dev.sort_by(f64::total_cmp);
        let keep = &dev[..(dev.len() * 4).div_ceil(5)];
        let mad = keep.iter().sum::<f64>() / keep.len() as f64;
        // Missing rays count against a candidate, so a centre inside the tissue loses.
        (mad + 4.0 * (1.0 - coverage), med, coverage)
    };
    let mut best = (f64::INFINITY, fallback.centre, 0.0, 0.0);
    let (c0, r0) = (fallback.centre[0], fallback.centre[1]);
    let (hx, hy) = (0.3 * cols as f64, 0.3 * rows as f64);
    let consider = |cx: f64, cy: f64, best: &mut (f64, [f64; 2], f64, f64)| {
        let (s, med, cov) = score(cx, cy);
        let d0 = (cx - c0).hypot(cy - r0);
        // Ties go to the candidate nearer the picture's centre.
        if s < best.0 - 1e-9 || (s <= best.0 + 1e-9 && d0 < (best.1[0] - c0).hypot(best.1[1] - r0)) {
            *best = (s, [cx, cy], med, cov);
        }
    };
    let mut y = r0 - hy;
    while y <= r0 + hy {
        let mut x = c0 - hx;
        while x <= c0 + hx {
            consider(x, y, &mut best);
            x += 2.0;
        }
        y += 2.0;
    }
    for step in [0.5, 0.25] {
        let centre = best.1;
        for j in -4..=4 {
            for i in -4..=4 {
                consider(centre[0] + i as f64 * step, centre[1] + j as f64 * step, &mut best);
            }
        }
    }
    let (s, centre, med, cov) = best;
    CatheterCentre { centre, sheath_radius: med, spread: (s - 4.0 * (1.0 - cov)).max(0.0), coverage: cov, given: false }
}

pub(super) fn bilinear(a: ArrayView2<'_, f32>, x: f64, y: f64) -> Option<f32> {
    let (rows, cols) = a.dim();
    if !(x >= 0.0 && y >= 0.0 && x <= (cols - 1) as f64 && y <= (rows - 1) as f64) {
        return None;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(cols - 1), (y0 + 1).min(rows - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let top = a[[y0, x0]] * (1.0 - fx) + a[[y0, x1]] * fx;
    let bottom = a[[y1, x0]] * (1.0 - fx) + a[[y1, x1]] * fx;
    Some(top * (1.0 - fy) + bottom * fy)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}
