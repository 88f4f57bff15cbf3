//! Evaluation videos with known warps (sec. 2.7.1): the 2-D generator's scenes under three
//! conditions, and the catheter simulator's styles over pullback runs. Every frame comes
//! with its true warp relative to frame 0, so a stabiliser's estimate can be scored
//! ([`super::WarpScore`]). Deterministic in the seed; the videos are generated lazily, one
//! frame at a time.
//!
//! ```
//! use oct_denurd::eval::videos::{CatheterRun, EvalVideo};
//! let run: CatheterRun = "5:strong".parse()?;
//! let mut v = EvalVideo::catheter("phantom", &run, 64, 96, 3, 1)?;
//! assert_eq!((v.scene.as_str(), v.condition.as_str()), ("phantom", "5mm_s-strong"));
//! let (frame, warp) = v.frames.next().unwrap()?;
//! assert_eq!((frame.dim(), warp.len()), ((64, 96), 64));
//! assert!(warp.as_slice().iter().all(|&w| w == 0.0)); // frame 0 is the reference
//! # Ok::<(), oct_denurd::Error>(())
//! ```

use ndarray::Array2;
use oct_core::WarpVector;
use oct_core::synth::catheter::{CatheterParams, CatheterSim, NurdLevel, Style};
use oct_core::synth::nurd::{NurdGenerator, VideoMode};
use oct_core::synth::{NurdParams, OctParams, OctScene};

use crate::{Error, Result};

/// A raw frame and its true warp relative to frame 0.
pub type LabelledFrame = (Array2<f32>, WarpVector);

/// The conditions of the 2-D generator's videos ([`EvalVideo::synth_all`]).
pub const CONDITIONS: [&str; 3] = ["noise", "bright", "pullback"];

/// One evaluation video.
pub struct EvalVideo {
    /// The scene type or catheter style.
    pub scene: String,
    /// The condition (`noise`, `bright`, `pullback`; for a catheter `SPEEDmm_s-NURD`), with
    /// `-driftD` appended by [`EvalVideo::with_depth_drift`].
    pub condition: String,
    /// First depth sample past the sheath (for the sigma_n metrics and the en-face band).
    pub band: usize,
    /// Depth samples of every frame.
    pub depth: usize,
    /// The frames with their true warps, generated on demand.
    pub frames: Box<dyn Iterator<Item = Result<LabelledFrame>>>,
}

impl std::fmt::Debug for EvalVideo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EvalVideo")
            .field("scene", &self.scene)
            .field("condition", &self.condition)
            .field("band", &self.band)
            .field("depth", &self.depth)
            .finish_non_exhaustive()
    }
}

/// A catheter pullback run, `SPEED:NURD`: the pullback speed (mm/s) and the NURD level
/// (`none`, `mild`, `strong`, `periodic`, `stick-slip`).
#[derive(Debug, Clone, PartialEq)]
pub struct CatheterRun {
    /// The entry as written (it seeds the video).
    pub entry: String,
    /// Pullback speed (mm/s, finite).
    pub speed_mm_s: f64,
    /// The NURD level.
    pub nurd: NurdLevel,
}

impl std::str::FromStr for CatheterRun {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        let bad = |expected: &str| Error::InvalidParameter {
            name: "catheter run",
            value: s.to_string(),
            expected: expected.to_string(),
        };
        let (speed, nurd) = s.split_once(':').ok_or_else(|| bad("SPEED:NURD, e.g. 5:strong"))?;
        let speed_mm_s: f64 = speed.parse().map_err(|_| bad("SPEED:NURD with SPEED in mm/s, e.g. 5:strong"))?;
        if !speed_mm_s.is_finite() {
            return Err(bad("a finite speed (mm/s)"));
        }
        Ok(Self { entry: s.to_string(), speed_mm_s, nurd: nurd.parse()? })
    }
}

impl CatheterRun {
    /// The NURD level's name as written.
    pub fn nurd_name(&self) -> &str {
        self.entry.split_once(':').map_or("", |(_, n)| n)
    }
}

/// A seed that depends on the base seed and the lengths of two names (the evaluation's
/// published numbers were made with it).
fn video_seed(seed: u64, salt: u64, a: &str, b: &str) -> u64 {
    seed ^ salt ^ (a.len() as u64 * 7919 + b.len() as u64 * 104_729)
}

impl EvalVideo {
    /// Every `(scene, condition)` pair of the 2-D generator (`scenes` are
    /// [`OctParams::preset`] names, `conditions` from [`CONDITIONS`]) at `alines x depth`,
    /// `frames` long. The scene is built once per scene type.
    pub fn synth_all(
        scenes: &[&str],
        conditions: &[&str],
        alines: usize,
        depth: usize,
        frames: usize,
        seed: u64,
    ) -> Result<Vec<Self>> {
        let mut out = Vec::new();
        for &scene_name in scenes {
            let scene = OctScene::builder(alines, depth).seed(seed).params(OctParams::preset(scene_name)?).build()?;
            let band = ((scene.params().sheath_outer_m / scene.pixel_size_m()).ceil() as usize + 4).min(depth - 2);
            for &cond in conditions {
                let (mode, nurd) = match cond {
                    "noise" => (VideoMode::Noise, NurdParams::default()),
                    "bright" => (VideoMode::Speckle, NurdParams { bright_alines: 6, ..NurdParams::default() }),
                    "pullback" => (VideoMode::Pullback, NurdParams::default()),
                    other => {
                        return Err(Error::InvalidParameter {
                            name: "condition",
                            value: other.to_string(),
                            expected: format!("one of {}", CONDITIONS.join(", ")),
                        });
                    }
                };
                let generator =
                    NurdGenerator::new(&scene, mode, frames, nurd, video_seed(seed, 0xE7A1, scene_name, cond))?;
                out.push(Self {
                    scene: scene_name.to_string(),
                    condition: cond.to_string(),
                    band,
                    depth,
                    frames: Box::new(generator.map(|f| f.map(|f| (f.raw, f.warp)).map_err(Error::from))),
                });
            }
        }
        Ok(out)
    }

    /// A catheter-simulator video per style and run, styles outermost (see
    /// [`EvalVideo::catheter`]).
    pub fn catheter_all(
        styles: &[&str],
        runs: &[CatheterRun],
        alines: usize,
        depth: usize,
        frames: usize,
        seed: u64,
    ) -> Result<Vec<Self>> {
        let mut out = Vec::with_capacity(styles.len() * runs.len());
        for style in styles {
            for run in runs {
                out.push(Self::catheter(style, run, alines, depth, frames, seed)?);
            }
        }
        Ok(out)
    }

    /// A catheter-simulator video of `style` ([`Style`] name) over `run`, `frames` long;
    /// the warps are relative to the first frame's beam angles.
    pub fn catheter(
        style: &str,
        run: &CatheterRun,
        alines: usize,
        depth: usize,
        frames: usize,
        seed: u64,
    ) -> Result<Self> {
        let parsed: Style = style.parse()?;
        let seed = video_seed(seed, 0xCA7, style, &run.entry);
        let mut params = CatheterParams::from_style(parsed, run.nurd, seed)?;
        params.pullback_speed_m_s = run.speed_mm_s * 1e-3;
        let mut sim = CatheterSim::new(params, alines, depth, seed)?;
        let first = sim.next_frame()?;
        let sheath = first.surfaces.get("sheath").ok_or_else(|| Error::InvalidParameter {
            name: "style",
            value: style.to_string(),
            expected: "a catheter style whose frames have a sheath surface".into(),
        })?;
        let band = (sheath.lower().iter().fold(0.0f32, |a, &b| a.max(b)).ceil() as usize + 4).min(depth - 2);
        let inv0 = first.warp_absolute.inverse();
        let head = std::iter::once(Ok((first.image, WarpVector::zeros(alines)?)));
        let rest = (1..frames).map(move |_| {
            let f = sim.next_frame()?;
            Ok((f.image, inv0.compose(&f.warp_absolute)?))
        });
        Ok(Self {
            scene: style.to_string(),
            condition: format!("{}mm_s-{}", run.speed_mm_s, run.nurd_name()),
            band,
            depth,
            frames: Box::new(head.chain(rest)),
        })
    }

    /// The same video with every frame shifted in depth by a drift growing linearly to
    /// `drift` samples at frame `frames - 1` (an optical path length drift); the band moves
    /// with it and the condition gains `-drift{drift}`. The warps are unchanged.
    pub fn with_depth_drift(mut self, drift: f64, frames: usize) -> Self {
        let band = (self.band as f64 + drift.max(0.0)).ceil().min(self.depth.saturating_sub(2) as f64) as usize;
        let last = frames.saturating_sub(1).max(1) as f64;
        let frames = std::mem::replace(&mut self.frames, Box::new(std::iter::empty()));
        self.frames = Box::new(
            frames
                .enumerate()
                .map(move |(k, f)| f.map(|(img, warp)| (depth_shift(&img, drift * k as f64 / last), warp))),
        );
        self.condition += &format!("-drift{drift}");
        self.band = band;
        self
    }
}

/// `out[i, z] = img[i, z - shift]` (linear interpolation, edge values repeated).
fn depth_shift(img: &Array2<f32>, shift: f64) -> Array2<f32> {
    let (n, d) = img.dim();
    let mut out = Array2::<f32>::zeros((n, d));
    for z in 0..d {
        let src = (z as f64 - shift).clamp(0.0, (d - 1) as f64);
        let j = src.floor() as usize;
        let f = (src - j as f64) as f32;
        let j1 = (j + 1).min(d - 1);
        for i in 0..n {
            out[[i, z]] = img[[i, j]] * (1.0 - f) + img[[i, j1]] * f;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_parse_and_refuse() {
        let r: CatheterRun = "2.5:stick-slip".parse().unwrap();
        assert_eq!((r.speed_mm_s, r.nurd_name()), (2.5, "stick-slip"));
        for bad in ["5", "x:strong", "inf:strong", "5:wobbly", ""] {
            assert!(bad.parse::<CatheterRun>().is_err(), "{bad}");
        }
    }

    #[test]
    fn synth_videos_have_known_warps_and_refuse_unknown_names() {
        let mut v = EvalVideo::synth_all(&["tube"], &["noise", "bright"], 64, 96, 3, 2).unwrap();
        assert_eq!(v.len(), 2);
        assert_eq!(v[1].condition, "bright");
        let frames: Vec<_> = v.remove(0).frames.collect::<Result<_>>().unwrap();
        assert_eq!(frames.len(), 3);
        assert!(frames[0].1.as_slice().iter().all(|&w| w == 0.0));
        assert!(frames[2].1.as_slice().iter().any(|&w| w != 0.0), "a NURD video has non-zero warps");
        assert!(EvalVideo::synth_all(&["tube"], &["fog"], 64, 96, 3, 2).is_err());
        assert!(EvalVideo::synth_all(&["mars"], &["noise"], 64, 96, 3, 2).is_err());
        assert!(EvalVideo::catheter("mars", &"5:strong".parse().unwrap(), 64, 96, 3, 2).is_err());
    }

    /// The drift moves the picture in depth by the stated amount at the last frame, and
    /// leaves the warps alone.
    #[test]
    fn depth_drift_shifts_the_frames() {
        let run: CatheterRun = "5:strong".parse().unwrap();
        let plain: Vec<_> =
            EvalVideo::catheter("phantom", &run, 32, 80, 3, 4).unwrap().frames.collect::<Result<_>>().unwrap();
        let v = EvalVideo::catheter("phantom", &run, 32, 80, 3, 4).unwrap().with_depth_drift(6.0, 3);
        assert!(v.condition.ends_with("-drift6"));
        let drifted: Vec<_> = v.frames.collect::<Result<_>>().unwrap();
        assert_eq!(plain[0].0, drifted[0].0, "no drift at frame 0");
        assert_eq!(plain[2].1, drifted[2].1, "warps unchanged");
        let (a, b) = (&plain[2].0, &drifted[2].0);
        for z in 10..70 {
            assert!((a[[5, z]] - b[[5, z + 6]]).abs() < 1e-6, "depth {z}");
        }
    }
}
