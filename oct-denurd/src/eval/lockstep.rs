//! Several stabiliser variants on the same frames in lockstep (sec. 2.7.1): each frame of an
//! [`EvalVideo`] goes through every variant, and each variant keeps its warp score, its
//! sigma_n stack statistics (eq. 2.12) and its en-face projection. The rows of the
//! evaluation's tables (Table 2.2 and 2.3 style) come from [`VideoResult`].
//!
//! ```
//! use oct_denurd::eval::lockstep::{self, Method};
//! use oct_denurd::eval::videos::EvalVideo;
//! use oct_denurd::Stabilizer;
//!
//! let video = EvalVideo::synth_all(&["tube"], &["noise"], 128, 64, 6, 1)?.remove(0);
//! let methods = vec![
//!     ("none", Method::Uncorrected),
//!     ("fusion", Method::Stabilizer(Box::new(Stabilizer::builder().build()?))),
//! ];
//! let result = lockstep::run(video, methods)?;
//! assert_eq!(result.frames, 6);
//! assert_eq!(result.variants[0].score.len(), 5); // scored from frame 1 on
//! assert!(result.variants[1].enface.is_some()); // "fusion" keeps its en-face view
//! # Ok::<(), oct_denurd::Error>(())
//! ```

use std::path::Path;
use std::time::Instant;

use ndarray::{Array1, Array2, Axis, s};
use oct_core::WarpVector;
use oct_core::metrics::StackStdStream;

use super::WarpScore;
use super::ablations;
use super::videos::EvalVideo;
use crate::{FusionParams, Result, Stabilizer};

/// How a variant turns a frame into its estimate and corrected frame.
pub enum Method {
    /// A stabiliser: its warp and its corrected frame.
    Stabilizer(Box<Stabilizer>),
    /// No correction (P = 0): a zero warp and the raw frame.
    Uncorrected,
    /// The best single rotation per frame (the mean of the true warp: what any
    /// rotation-only method could at best reach), with the raw frame.
    OracleRotation,
}

impl std::fmt::Debug for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Method::Stabilizer(_) => "Stabilizer",
            Method::Uncorrected => "Uncorrected",
            Method::OracleRotation => "OracleRotation",
        })
    }
}

/// The variants whose sigma_3 / sigma_10 / sigma_17 are tracked (memory and time).
pub const SIGMA_TRACKED: [&str; 5] = ["none", "fusion", "warp only", "rotation only", "CNN fusion P2"];
/// The variants whose en-face projection is kept.
pub const ENFACE_TRACKED: [&str; 3] = ["none", "fusion", "CNN fusion P2"];

/// The evaluation's variants in table order: `none`, then with `classical` the default
/// `fusion`, `oracle rotation` and the ablations of [`ablations::classical`] (without it
/// `fusion` alone), then with `learned` the variants of `ablations::learned` on `weights`
/// (or the shipped weights; the `nn` feature).
pub fn variants(
    classical: bool,
    learned: bool,
    fusion: FusionParams,
    weights: Option<&Path>,
) -> Result<Vec<(&'static str, Method)>> {
    let mut out = vec![("none", Method::Uncorrected)];
    if classical {
        let mut list = ablations::classical(fusion)?.into_iter();
        if let Some((name, stab)) = list.next() {
            out.push((name, Method::Stabilizer(Box::new(stab))));
        }
        out.push(("oracle rotation", Method::OracleRotation));
        out.extend(list.map(|(n, s)| (n, Method::Stabilizer(Box::new(s)))));
    } else {
        out.push(("fusion", Method::Stabilizer(Box::new(Stabilizer::builder().fusion(fusion).build()?))));
    }
    if learned {
        #[cfg(feature = "nn")]
        {
            let list = ablations::learned(fusion, weights)?;
            out.extend(list.into_iter().map(|(n, s)| (n, Method::Stabilizer(Box::new(s)))));
        }
        #[cfg(not(feature = "nn"))]
        {
            let _ = weights;
            return Err(crate::Error::InvalidParameter {
                name: "learned",
                value: "true".into(),
                expected: "the learned variants need oct-denurd's `nn` feature".into(),
            });
        }
    }
    Ok(out)
}

/// One variant's scores on one video.
#[derive(Debug, Clone)]
pub struct VariantResult {
    /// The variant's name.
    pub name: &'static str,
    /// Warp MSE and group-rotation error of frames 1.. (frame 0 is the reference).
    pub score: WarpScore,
    /// Mean sigma_3, sigma_10, sigma_17 over their windows, for the [`SIGMA_TRACKED`]
    /// variants (`None` inside where the video was shorter than the window).
    pub sigma: Option<[Option<f64>; 3]>,
    /// En-face projection (A-lines x frames, the mean over the band past the sheath) of the
    /// corrected frames, for the [`ENFACE_TRACKED`] variants.
    pub enface: Option<Array2<f32>>,
}

/// Every variant's scores on one video.
#[derive(Debug, Clone)]
pub struct VideoResult {
    /// The scene type or catheter style.
    pub scene: String,
    /// The condition.
    pub condition: String,
    /// Frames run.
    pub frames: usize,
    /// Wall-clock seconds of the run (all variants).
    pub seconds: f64,
    /// The variants, in the order given.
    pub variants: Vec<VariantResult>,
}

struct Running {
    name: &'static str,
    method: Method,
    score: WarpScore,
    sigma: Option<[StackStdStream; 3]>,
    enface: Option<Vec<Array1<f32>>>,
}

/// Runs every variant on every frame of `video`. The first frame's error (a stabiliser
/// estimate or a model load) ends the run.
pub fn run(video: EvalVideo, methods: Vec<(&'static str, Method)>) -> Result<VideoResult> {
    let EvalVideo { scene, condition, band, depth, frames } = video;
    let mut running = Vec::with_capacity(methods.len());
    for (name, method) in methods {
        let sigma = if SIGMA_TRACKED.contains(&name) {
            let [a, b, c] = [3, 10, 17].map(|n| StackStdStream::new(n, band, depth, 2));
            Some([a?, b?, c?])
        } else {
            None
        };
        let enface = ENFACE_TRACKED.contains(&name).then(Vec::new);
        running.push(Running { name, method, score: WarpScore::default(), sigma, enface });
    }
    let t0 = Instant::now();
    let mut n = 0;
    for (k, frame) in frames.enumerate() {
        let (raw, truth) = frame?;
        for v in running.iter_mut() {
            let (est, corrected) = match &mut v.method {
                Method::Stabilizer(s) => {
                    let c = s.push(raw.view())?;
                    (c.warp, c.frame)
                }
                Method::Uncorrected => (WarpVector::zeros(raw.nrows())?, raw.clone()),
                Method::OracleRotation => (WarpVector::constant(raw.nrows(), truth.mean())?, raw.clone()),
            };
            if k > 0 {
                v.score.push(&est, &truth)?;
            }
            if let Some(st) = &mut v.sigma {
                for x in st.iter_mut() {
                    x.push(corrected.view())?;
                }
            }
            if let Some(e) = &mut v.enface {
                let band_view = corrected.slice(s![.., band.min(corrected.ncols().saturating_sub(1))..]);
                e.push(band_view.mean_axis(Axis(1)).unwrap_or_else(|| Array1::zeros(corrected.nrows())));
            }
        }
        n = k + 1;
    }
    let variants = running
        .into_iter()
        .map(|v| VariantResult {
            name: v.name,
            score: v.score,
            sigma: v.sigma.map(|st| st.map(|x| x.mean())),
            enface: v.enface.map(|cols| {
                let h = cols.first().map_or(0, |c| c.len());
                Array2::from_shape_fn((h, cols.len()), |(i, j)| cols[j][i])
            }),
        })
        .collect();
    Ok(VideoResult { scene, condition, frames: n, seconds: t0.elapsed().as_secs_f64(), variants })
}

impl VideoResult {
    fn label(&self) -> String {
        format!("{:<10} {:<9}", self.scene, self.condition)
    }

    fn mean_mse(&self, name: &str) -> Option<f64> {
        self.variants.iter().find(|v| v.name == name).map(|v| v.score.mse_summary(100).mean)
    }

    /// The Table 2.2 row: per variant the warp MSE mean ± std (mean of the first 100 → last
    /// 100 frames), px^2. Columns follow [`mse_header`].
    pub fn mse_row(&self) -> String {
        let mut row = self.label();
        for v in &self.variants {
            let m = v.score.mse_summary(100);
            row += &format!(" | {:>7.2} ± {:<6.2} ({:.1}→{:.1})", m.mean, m.std, m.first, m.last);
        }
        row
    }

    /// The en-face drift row: per scored variant its mean |group-rotation error| (mean
    /// error of the first 50 → last 50 frames), px.
    pub fn drift_row(&self) -> String {
        let mut row = self.label();
        for v in self.variants.iter().filter(|v| !v.score.is_empty()) {
            let r = v.score.rotation_summary(50);
            row += &format!(" | {:<13} {:>5.2} ({:>+6.2}→{:>+6.2})", v.name, r.mean_abs, r.first, r.last);
        }
        row
    }

    /// The Table 2.3 row: sigma_3 sigma_10 sigma_17 of every tracked variant.
    pub fn sigma_row(&self) -> String {
        let mut row = self.label();
        for v in &self.variants {
            if let Some(s) = &v.sigma {
                let [a, b, c] = s.map(|x| x.unwrap_or(f64::NAN));
                row += &format!(" | {:<13} {a:.4} {b:.4} {c:.4}", v.name);
            }
        }
        row
    }

    /// The learned-against-classical row (see [`versus_header`]) where both `fusion` and
    /// `CNN fusion P2` ran.
    pub fn versus_row(&self) -> Option<String> {
        let (g, c) = (self.mean_mse("fusion")?, self.mean_mse("CNN fusion P2")?);
        let a = self.mean_mse("CNN A only").unwrap_or(f64::NAN);
        let b = self.mean_mse("CNN B only").unwrap_or(f64::NAN);
        let best = ["CNN fusion P1", "CNN fusion P2", "CNN fusion P3"]
            .iter()
            .filter_map(|n| self.mean_mse(n).map(|m| (m, *n)))
            .fold((f64::INFINITY, ""), |acc, x| if x.0 < acc.0 { x } else { acc });
        Some(format!(
            "{} | {g:>8.2} | {c:>8.2} | {:>+8.2} | {a:>8.2} | {b:>8.2} | {:>8.2} {}",
            self.label(),
            c - g,
            best.0,
            best.1
        ))
    }
}

/// The header of [`VideoResult::mse_row`] for these variant names.
pub fn mse_header(names: &[&str]) -> String {
    let mut header = format!("{:<20}", "scene condition");
    for n in names {
        header += &format!(" | {n:<28}");
    }
    header
}

/// The header of [`VideoResult::versus_row`].
pub fn versus_header() -> String {
    format!(
        "{:<20} | {:>8} | {:>8} | {:>8} | {:>8} | {:>8} | best CNN gains",
        "scene condition", "GS fus.", "CNN fus.", "diff", "A only", "B only"
    )
}

/// The evaluation's four tables over `results` (videos of `frames` frames each): warp MSE
/// (Table 2.2 style), learned against classical where both ran, en-face drift, and
/// sigma_n (Table 2.3 style), each with its title line.
pub fn report(results: &[VideoResult], frames: usize) -> String {
    let mut out = String::new();
    let mut line = |l: String| {
        out.push_str(&l);
        out.push('\n');
    };
    let last = frames.saturating_sub(1);
    line(format!("\nWarp MSE vs truth, px^2, mean ± std over frames 1..{last} (mean of first 100 → last 100 frames)"));
    let names: Vec<&str> = results.first().map(|r| r.variants.iter().map(|v| v.name).collect()).unwrap_or_default();
    line(mse_header(&names));
    results.iter().for_each(|r| line(r.mse_row()));
    let versus: Vec<String> = results.iter().filter_map(VideoResult::versus_row).collect();
    if !versus.is_empty() {
        line(
            "\nLearned vs classical, warp MSE px^2 (mean over frames); fusion = graph search + sheath FFT, P2 gains"
                .into(),
        );
        line(versus_header());
        versus.into_iter().for_each(&mut line);
    }
    line(
        "\nEn-face drift: group-rotation error (estimated - true mean warp, px): mean |error| (mean error of the \
         first 50 → last 50 frames)"
            .into(),
    );
    results.iter().for_each(|r| line(r.drift_row()));
    line(
        "\nsigma_3 sigma_10 sigma_17 (eq. 2.12, mean over windows, depth band after the sheath, every 2nd sample)"
            .into(),
    );
    results.iter().for_each(|r| line(r.sigma_row()));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn video(frames: usize) -> EvalVideo {
        EvalVideo::synth_all(&["tube"], &["noise"], 128, 64, frames, 3).expect("video").remove(0)
    }

    #[test]
    fn every_variant_sees_every_frame_and_the_oracle_beats_none() {
        let r = run(video(8), variants(true, false, FusionParams::default(), None).expect("variants")).expect("run");
        assert_eq!(r.frames, 8);
        assert!(r.variants.iter().all(|v| v.score.len() == 7));
        let none = r.mean_mse("none").expect("none");
        let oracle = r.mean_mse("oracle rotation").expect("oracle");
        assert!(oracle < none, "oracle {oracle} vs none {none}");
        let e = r.variants[0].enface.as_ref().expect("none keeps its en-face");
        assert_eq!(e.dim(), (128, 8));
        assert!(r.versus_row().is_none(), "no learned variant ran");
        assert_eq!(r.mse_row().matches(" | ").count(), r.variants.len());
        let text = report(std::slice::from_ref(&r), 8);
        assert!(text.contains("frames 1..7") && text.contains(&r.sigma_row()) && !text.contains("Learned vs"));
    }

    #[test]
    fn sigma_windows_longer_than_the_video_are_nan_in_the_row() {
        let r = run(video(5), vec![("none", Method::Uncorrected)]).expect("run");
        let s = r.variants[0].sigma.expect("tracked");
        assert!(s[0].is_some() && s[1].is_none() && s[2].is_none());
        assert!(r.sigma_row().ends_with("NaN NaN"), "{}", r.sigma_row());
    }
}
