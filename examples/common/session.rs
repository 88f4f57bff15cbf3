//! The picture of one recorded pipeline session (`oct_pipeline::Recorder`'s folder): en-face
//! before and after NURD correction, one B-scan with its surfaces, force and bending over
//! time, and the latency of every frame against the deadline.

use std::path::Path;

use ndarray::{Array2, Array4, s};
use oct_core::io::FrameReader;
use oct_core::io::npy;

use super::AnyResult;
use super::plot::{Axes, BLACK, CYCLE, Canvas, GREY, WHITE};

/// Per frame, per A-line, the brightest sample deeper than `start`: the en-face row.
fn enface(path: &Path, start: &[usize], rows: usize) -> Result<Option<Array2<f32>>, oct_core::Error> {
    if !path.exists() {
        return Ok(None);
    }
    let mut r = npy::NpyReader::open(path)?;
    let (n, d) = r.frame_size();
    let total = r.frames();
    let step = total.div_ceil(rows.max(1)).max(1);
    let mut out = Array2::<f32>::zeros((total.div_ceil(step), n));
    while let Some(f) = r.next_frame()? {
        let k = r.position() - 1;
        if k % step != 0 {
            continue;
        }
        let s = start.get(k).copied().unwrap_or(0).min(d - 1);
        for (i, row) in f.view().rows().into_iter().enumerate() {
            out[[k / step, i]] = row.iter().skip(s).fold(0.0f32, |m, &v| if v.is_finite() { m.max(v) } else { m });
        }
    }
    Ok(Some(out))
}

/// Draws `img` (values in [0, 1], rows down) into the rectangle at `(x, y)` of `w` x `h`.
fn blit(c: &mut Canvas, img: &Array2<f32>, x: f64, y: f64, w: usize, h: usize) {
    let (rows, cols) = img.dim();
    for py in 0..h {
        for px in 0..w {
            let v = img[[(py * rows / h).min(rows - 1), (px * cols / w).min(cols - 1)]];
            let g = (v.clamp(0.0, 1.0) * 255.0) as u8;
            c.set(x as i64 + px as i64, y as i64 + py as i64, [g, g, g]);
        }
    }
}

/// Writes `out` (PNG) from the recording in `dir`.
pub fn session_figure(dir: &Path, out: &Path) -> AnyResult {
    let text = std::fs::read_to_string(dir.join("frames.jsonl")).map_err(|e| format!("{}: {e}", dir.display()))?;
    let recs: Vec<serde_json::Value> = text.lines().map(serde_json::from_str).collect::<Result<_, _>>()?;
    let manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json"))?)?;
    let deadline_ms = manifest["session"]["deadline_s"].as_f64().map(|s| s * 1e3);
    // The sheath's outer boundary per corrected row (object 0's lower boundary, median).
    let surfaces: Option<Array4<f32>> = match dir.join("surfaces.npy") {
        p if p.exists() => Some(npy::read_f32(p, 4)?.into_dimensionality()?),
        _ => None,
    };
    let start: Vec<usize> = surfaces
        .as_ref()
        .map(|s| {
            (0..s.dim().0)
                .map(|k| {
                    let mut lower: Vec<f32> =
                        s.slice(s![k, 0, 1, ..]).iter().copied().filter(|v| v.is_finite()).collect();
                    lower.sort_by(f32::total_cmp);
                    lower.get(lower.len() / 2).map_or(0, |&v| v as usize + 6)
                })
                .collect()
        })
        .unwrap_or_default();
    let raw = enface(&dir.join("raw.npy"), &start, 240)?;
    let corrected = enface(&dir.join("corrected.npy"), &start, 240)?;

    let mut c = Canvas::new(1400, 1000, WHITE);
    let name = dir.file_name().map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into_owned());
    c.text(20.0, 10.0, &format!("pipeline session {name}"), BLACK, 2);
    let (ew, eh) = (420usize, 240usize);
    for (k, (title, img)) in
        [("EN FACE, RAW (MOTOR NURD)", &raw), ("EN FACE, CORRECTED", &corrected)].into_iter().enumerate()
    {
        let x = 40.0 + k as f64 * (ew as f64 + 40.0);
        c.text(x, 44.0, title, BLACK, 1);
        match img {
            Some(img) => blit(&mut c, img, x, 62.0, ew, eh),
            None => c.text(x, 120.0, "(not recorded: oct-run --record-raw)", GREY, 1),
        }
    }
    c.text(40.0, 62.0 + eh as f64 + 6.0, "A-LINE ACROSS, FRAME DOWN", GREY, 1);
    // One B-scan with its surfaces: the middle corrected row.
    if let Some(s) = &surfaces
        && s.dim().0 > 0
    {
        let k = s.dim().0 / 2;
        // The surfaces belong to the frame the encoder saw.
        let seen = match manifest["session"]["segmented"].as_str() {
            Some("raw") if dir.join("raw.npy").exists() => "raw",
            _ => "corrected",
        };
        let mut r = npy::NpyReader::open(dir.join(format!("{seen}.npy")))?;
        let mut frame = None;
        while let Some(f) = r.next_frame()? {
            if r.position() - 1 == k {
                frame = Some(f.into_inner());
                break;
            }
        }
        if let Some(f) = frame {
            let (n, d) = f.dim();
            let (x, y, w, h) = (960.0, 62.0, 400usize, 240usize);
            let title = format!("B-SCAN {k} ({}, POLAR), SHEATH RED, TISSUE GREEN", seen.to_uppercase());
            c.text(x, 44.0, &title, BLACK, 1);
            blit(&mut c, &f.t().to_owned(), x, y, w, h);
            let objects = s.dim().1;
            for (o, col) in [(0usize, [230u8, 40, 40]), (1, [40, 220, 60])] {
                if o >= objects {
                    continue;
                }
                let row = if o == 0 { 1 } else { 0 };
                for i in 0..n {
                    let (z, p) = (s[[k, o, row, i]], s[[k, o, 2, i]]);
                    if z.is_finite() && (o == 0 || p >= 0.5) {
                        let px = x + i as f64 * w as f64 / n as f64;
                        let py = y + z as f64 * h as f64 / d as f64;
                        c.disc(px, py, 1.2, col);
                    }
                }
            }
        }
    }
    // Force and bending over time.
    let series = |f: &dyn Fn(&serde_json::Value) -> Option<f64>| -> Vec<(f64, f64)> {
        recs.iter().filter_map(|r| Some((r["time_s"].as_f64()?, f(r)?))).collect()
    };
    let force = series(&|r| r["truth"]["force_mn"].as_f64());
    let bending =
        series(&|r| r["truth"]["bending_deg"].as_f64().or(r["robot"]["bending"].as_f64().map(f64::to_degrees)));
    let t_end = force.last().or(bending.last()).map_or(1.0, |p| p.0).max(1e-3);
    let fmax = force.iter().map(|p| p.1).fold(10.0f64, f64::max) * 1.1;
    let top = Axes { left: 90.0, top: 360.0, width: 560.0, height: 240.0, x: (0.0, t_end), y: (0.0, fmax) };
    top.draw(&mut c, "CONTACT FORCE (TRUTH)", "TIME (S)", "MN");
    top.polyline(&mut c, &force, CYCLE[1], 1.5, None);
    let (blo, bhi) = bending.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| (l.min(p.1), h.max(p.1)));
    let pad = ((bhi - blo) * 0.1).max(1.0);
    let right =
        Axes { left: 780.0, top: 360.0, width: 560.0, height: 240.0, x: (0.0, t_end), y: (blo - pad, bhi + pad) };
    right.draw(&mut c, "CONTROLLED BENDING", "TIME (S)", "DEGREES");
    right.polyline(&mut c, &bending, CYCLE[0], 1.5, None);
    // Latency per frame.
    let lat: Vec<(f64, f64)> =
        recs.iter().filter_map(|r| Some((r["index"].as_f64()?, r["end_to_end_ms"].as_f64()?))).collect();
    let n_frames = lat.last().map_or(1.0, |p| p.0).max(1.0);
    let lmax = lat.iter().map(|p| p.1).fold(deadline_ms.unwrap_or(1.0), f64::max) * 1.15;
    let bottom = Axes { left: 90.0, top: 690.0, width: 1250.0, height: 240.0, x: (0.0, n_frames), y: (0.0, lmax) };
    bottom.draw(&mut c, "END-TO-END LATENCY (ARRIVAL TO COMMAND)", "FRAME", "MS");
    bottom.polyline(&mut c, &lat, CYCLE[2], 1.0, None);
    bottom.legend(&mut c, 0, "LATENCY", CYCLE[2], None);
    if let Some(d) = deadline_ms {
        bottom.polyline(&mut c, &[(0.0, d), (n_frames, d)], GREY, 1.0, Some((6.0, 4.0)));
        bottom.legend(&mut c, 1, "DEADLINE", GREY, Some((6.0, 4.0)));
    }
    let safe = recs.iter().filter(|r| r["outcome"].as_str().is_some_and(|o| o != "acted")).count();
    c.text(
        90.0,
        965.0,
        &format!(
            "{} frames, {safe} safe commands; {}",
            recs.len(),
            manifest["session"]["source"].as_str().unwrap_or("")
        ),
        BLACK,
        1,
    );
    c.save(out)?;
    Ok(())
}
