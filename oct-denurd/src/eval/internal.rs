//! Internal pullbacks with reference stacks (sec. 2.6), scored against the true beam
//! angles: a ruler recording with the scan's sheath is calibrated into a
//! [`ReferenceStack`], and a scan over the same lens travel is stabilised against the first
//! frame, the uncalibrated stack and the calibrated stack ([`evaluate_internal`]). Every
//! method is scored after the one rotation of the whole video that fits it best
//! ([`AlignedWarpScore`]): a stabiliser aligned to frame 0, or to a stack centred on zero,
//! is right up to that rotation.

use oct_core::WarpVector;
use oct_core::synth::catheter::{CatheterParams, CatheterSim, Style};

use super::videos::CatheterRun;
use super::{AlignedWarpScore, RotationFit, mean_std};
use crate::reference::{Lookup, ReferenceStack, RulerModel};
use crate::{Error, Reference, Result, Stabilizer, StackReference};

/// What [`evaluate_internal`] simulates.
#[derive(Debug, Clone, PartialEq)]
pub struct InternalParams {
    /// A-lines per frame.
    pub alines: usize,
    /// Depth samples per frame.
    pub depth: usize,
    /// Frames of the ruler recording and of the scan (at least 2).
    pub frames: usize,
    /// Base seed.
    pub seed: u64,
    /// Length along the sheath over which its texture changes (m).
    pub sheath_texture_m: f64,
}

/// The calibration of the ruler recording.
#[derive(Debug, Clone, PartialEq)]
pub enum CalibrationScore {
    /// Calibrated: the entries' estimated rotations against the true ones.
    Calibrated {
        /// Population spread of the entries' true group rotations (px).
        spread_px: f64,
        /// The estimated rotations against the truth.
        fit: RotationFit,
        /// [`ReferenceStack::quality`].
        quality: f64,
    },
    /// The ruler was not found ([`Error::RulerNotFound`], in words): only the first frame
    /// and the uncalibrated stack are scored.
    Refused(String),
}

/// The scores of one internal pullback.
#[derive(Debug, Clone)]
pub struct InternalResult {
    /// The calibration.
    pub calibration: CalibrationScore,
    /// No correction at all.
    pub none: AlignedWarpScore,
    /// `first frame`, `uncalibrated stack`, and with a calibration `calibrated stack` and
    /// `calibrated, no absolute` (the entries keep the NURD within them, so this variant
    /// shows what pulling the non-uniform part towards them costs).
    pub methods: Vec<(&'static str, AlignedWarpScore)>,
}

impl InternalResult {
    /// The calibration table's row for `label` (see [`CALIBRATION_HEADER`]): the true
    /// spread of the entries, the calibrated rotation error RMS after the best constant,
    /// that constant, the RMS with the ruler's normal given (px), and the stack's quality.
    pub fn calibration_row(&self, label: &str) -> String {
        match &self.calibration {
            CalibrationScore::Calibrated { spread_px, fit, quality } => format!(
                "{label:<21} | {spread_px:>8.2} | {:>8.3} | {:>+7.2} | {:>8.3} | {quality:>5.2}",
                fit.rms, fit.offset, fit.abs_rms
            ),
            CalibrationScore::Refused(e) => format!("{label:<21} | calibration refused: {e}"),
        }
    }

    /// The scan table's row for `label` (see [`SCAN_HEADER`]): warp MSE after the best
    /// single rotation (px^2) of no correction and of every method, with each method's
    /// mean |group-rotation error| of the first 50 → last 50 frames.
    pub fn scan_row(&self, label: &str) -> String {
        let mut row = format!("{label:<21} | {:>9.1}", self.none.mse());
        for (_, score) in &self.methods {
            let (a, b) = score.drift(50);
            row += &format!(" | {:>8.2} ({a:>5.2}→{b:>5.2})", score.mse());
        }
        row
    }
}

/// The header of [`InternalResult::calibration_row`].
pub const CALIBRATION_HEADER: &str = "style run             |   spread |      RMS |   const |  abs RMS | qual.";

/// The header of [`InternalResult::scan_row`].
pub const SCAN_HEADER: &str = "style run             |      none | first frame             | uncalibrated stack      \
     | calibrated stack        | calibrated, no absolute";

/// The two tables of the internal-pullback evaluation over `results` (label and result,
/// videos of `frames` frames): the reference calibration and the scans, each with its title.
pub fn report(results: &[(String, InternalResult)], frames: usize) -> String {
    let mut out = String::from(
        "\nReference calibration (ruler recordings, NURD of their own): true group-rotation spread of the entries, \
         calibrated rotation error RMS after the best constant and its constant, RMS with the ruler's normal given (px), \
         quality\n",
    );
    out += CALIBRATION_HEADER;
    out.push('\n');
    for (label, r) in results {
        out += &r.calibration_row(label);
        out.push('\n');
    }
    out += &format!(
        "\nInternal pullbacks, warp MSE vs the true beam angles after the best single rotation of the video (px^2), \
         frames 1..{}; in brackets mean |group-rotation error| of the first 50 → last 50 frames (px)\n",
        frames.saturating_sub(1)
    );
    out += SCAN_HEADER;
    out.push('\n');
    for (label, r) in results {
        out += &r.scan_row(label);
        out.push('\n');
    }
    out
}

/// Records, calibrates and scans one internal pullback of `style` over `run`.
pub fn evaluate_internal(style: &str, run: &CatheterRun, setup: &InternalParams) -> Result<InternalResult> {
    let InternalParams { alines: h, depth: w, frames: nf, .. } = *setup;
    if nf < 2 {
        return Err(Error::InvalidParameter { name: "frames", value: nf.to_string(), expected: "at least 2".into() });
    }
    let parsed: Style = style.parse()?;
    let seed = setup.seed ^ 0x1A7E ^ (style.len() as u64 * 7919 + run.entry.len() as u64 * 104_729);
    let sheath_seed = seed ^ 0x5EA7;
    let base = CatheterParams::from_style(parsed, run.nurd, seed)?
        .internal_pullback(run.speed_mm_s * 1e-3, setup.sheath_texture_m);
    let outer = base.sheath.inner_radius_m + base.sheath.thickness_m;
    let normal = 60f64.to_radians();
    let ruler = base.ruler_recording(outer + 0.3 * base.optics.range_m, normal, 0.3e-3);
    // The reference recording, over the same lens travel as the scan.
    let mut rec = CatheterSim::new(ruler, h, w, seed ^ 0x2121)?.with_sheath_seed(sheath_seed);
    let (mut frames, mut positions, mut truth_rot) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..nf {
        let f = rec.next_frame()?;
        positions.push(f.pullback_m);
        truth_rot.push(f.rotation_px() as f64);
        frames.push(f.image);
    }
    let mut model = RulerModel::new(0.3e-3);
    model.normal_rad = Some(normal);
    let (calibration, stack) = match ReferenceStack::calibrate(&frames, &positions, &model) {
        Ok(cal) => {
            let est: Vec<f64> = cal.stack.entries().iter().map(|e| e.rotation_px).collect();
            let fit = RotationFit::new(&est, &truth_rot, h)?;
            let spread_px = mean_std(&truth_rot).1;
            let quality = cal.stack.quality();
            (CalibrationScore::Calibrated { spread_px, fit, quality }, Some(cal.stack))
        }
        Err(e @ Error::RulerNotFound { .. }) => (CalibrationScore::Refused(e.to_string()), None),
        Err(e) => return Err(e),
    };
    let uncal = ReferenceStack::uncalibrated(frames, positions)?;
    let stack_ref = |stack: ReferenceStack| {
        Reference::Calibrated(Box::new(StackReference { stack, lookup: Lookup::Nearest, pullback: None }))
    };
    let mut methods = vec![
        ("first frame", Stabilizer::builder().build()?),
        ("uncalibrated stack", Stabilizer::builder().reference(stack_ref(uncal)).build()?),
    ];
    if let Some(stack) = stack {
        let no_abs = Stabilizer::builder().reference(stack_ref(stack.clone())).absolute_warp(false).build()?;
        methods.push(("calibrated stack", Stabilizer::builder().reference(stack_ref(stack)).build()?));
        methods.push(("calibrated, no absolute", no_abs));
    }
    let mut scores = vec![AlignedWarpScore::default(); methods.len()];
    let mut none = AlignedWarpScore::default();
    let mut scan = CatheterSim::new(base, h, w, seed)?.with_sheath_seed(sheath_seed);
    for k in 0..nf {
        let f = scan.next_frame()?;
        for ((_, stab), score) in methods.iter_mut().zip(scores.iter_mut()) {
            let c = stab.push_at_position(f.image.view(), f.pullback_m)?;
            if k > 0 {
                score.push(&c.warp, &f.warp_absolute)?;
            }
        }
        if k > 0 {
            none.push(&WarpVector::zeros(h)?, &f.warp_absolute)?;
        }
    }
    let methods = methods.into_iter().map(|(n, _)| n).zip(scores).collect();
    Ok(InternalResult { calibration, none, methods })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The headers line up with the rows' columns.
    #[test]
    fn headers_match_the_row_layout() {
        let cal = format!(
            "{:<21} | {:>8} | {:>8} | {:>7} | {:>8} | {:>5}",
            "style run", "spread", "RMS", "const", "abs RMS", "qual."
        );
        assert_eq!(CALIBRATION_HEADER, cal);
        let scan = format!(
            "{:<21} | {:>9} | {:<23} | {:<23} | {:<23} | {:<23}",
            "style run", "none", "first frame", "uncalibrated stack", "calibrated stack", "calibrated, no absolute"
        );
        assert_eq!(SCAN_HEADER, scan);
    }

    /// A short phantom pullback: the calibration finds the ruler and every method beats no
    /// correction.
    #[test]
    fn a_short_internal_pullback_is_calibrated_and_scored() {
        let setup = InternalParams { alines: 96, depth: 96, frames: 6, seed: 1, sheath_texture_m: 1.5e-3 };
        let r = evaluate_internal("phantom", &"2:strong".parse().unwrap(), &setup).unwrap();
        let names: Vec<&str> = r.methods.iter().map(|(n, _)| *n).collect();
        match &r.calibration {
            CalibrationScore::Calibrated { fit, .. } => {
                assert!(fit.rms.is_finite());
                assert_eq!(names.len(), 4);
            }
            CalibrationScore::Refused(why) => assert_eq!(names.len(), 2, "{why}"),
        }
        assert!(r.none.mse() > 0.0);
        assert!(r.methods.iter().all(|(_, s)| s.mse() < r.none.mse()), "{:?}", r.methods);
        let short = InternalParams { frames: 1, ..setup };
        assert!(evaluate_internal("phantom", &"2:strong".parse().unwrap(), &short).is_err());
    }
}
