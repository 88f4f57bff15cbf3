//! Every Correlator, WarpEstimator and RotationEstimator of ours passes its conformance
//! suite, and deliberately broken ones fail it.

#[cfg(feature = "nn")]
use oct_denurd::cnn::{CnnRotationEstimator, CnnWarpEstimator};
use oct_denurd::conformance::{correlator, rotation, warp};
use oct_denurd::{
    ConsensusRotation, CorrelationMatrix, CorrelationParams, Correlator, FastCorrelator, GraphSearch,
    ReferenceCorrelator, Result, RotationEstimate, RotationEstimator, RotationInput, SheathRotation, WarpEstimate,
    WarpEstimator,
};

#[test]
fn our_correlators_conform() {
    for normalize_rows in [false, true] {
        let params = CorrelationParams { normalize_rows, ..CorrelationParams::default() };
        let r = correlator::check(&mut FastCorrelator::new(params).unwrap(), &Default::default()).unwrap();
        assert!(r.max_reference_error <= 1e-4 && r.shifts >= 5);
        correlator::check(&mut ReferenceCorrelator::new(params).unwrap(), &Default::default()).unwrap();
    }
    let params = CorrelationParams { window: 31, patch: 5, normalize_rows: true };
    correlator::check(&mut FastCorrelator::new(params).unwrap(), &Default::default()).unwrap();
}

#[test]
fn our_warp_estimators_conform() {
    let r = warp::check(&mut GraphSearch::default(), &Default::default()).unwrap();
    assert!(r.worst_mean_error < 0.75);
    #[cfg(feature = "nn")]
    warp::check(&mut CnnWarpEstimator::shipped().unwrap(), &Default::default()).unwrap();
}

#[test]
fn our_rotation_estimators_conform() {
    let r = rotation::check(&mut SheathRotation::default(), &Default::default()).unwrap();
    assert!(r.rotations > 40 && r.max_error <= 1.0);
    rotation::check(&mut ConsensusRotation::default(), &Default::default()).unwrap();
    #[cfg(feature = "nn")]
    rotation::check(&mut CnnRotationEstimator::shipped().unwrap(), &Default::default()).unwrap();
}

/// Off by one column: what a wrong `w / 2` convention gives.
struct ShiftedCorrelator(FastCorrelator);

impl Correlator for ShiftedCorrelator {
    fn params(&self) -> CorrelationParams {
        self.0.params()
    }
    fn correlate(&mut self, a: oct_core::FrameView<'_>, b: oct_core::FrameView<'_>) -> Result<CorrelationMatrix> {
        let m = self.0.correlate(a, b)?;
        let (p, v) = (m.params(), m.values());
        let w = p.window;
        CorrelationMatrix::new(ndarray::Array2::from_shape_fn(v.dim(), |(i, j)| v[[i, (j + 1) % w]]), p)
    }
}

/// Pearson without the zero-variance guard: NaN for a flat patch.
struct Unguarded(FastCorrelator);

impl Correlator for Unguarded {
    fn params(&self) -> CorrelationParams {
        self.0.params()
    }
    fn correlate(&mut self, a: oct_core::FrameView<'_>, b: oct_core::FrameView<'_>) -> Result<CorrelationMatrix> {
        let m = self.0.correlate(a, b)?;
        let first = a.array()[[0, 0]];
        if a.array().iter().all(|v| *v == first) {
            // Its NaN is refused where the matrix is made: the suite sees the error.
            let p = m.params();
            return CorrelationMatrix::new(m.into_values().mapv(|_| f32::NAN), p);
        }
        Ok(m)
    }
}

/// Reports the peak's column instead of its shift (forgets `w / 2`).
struct ColumnNotShift;

impl WarpEstimator for ColumnNotShift {
    fn estimate(&mut self, m: &CorrelationMatrix) -> Result<WarpEstimate> {
        let e = GraphSearch::default().estimate(m)?;
        let half = (m.params().window / 2) as f32;
        let warp = oct_core::WarpVector::new(e.warp.as_slice().iter().map(|v| v + half).collect())?;
        Ok(WarpEstimate { warp, quality: e.quality })
    }
}

/// Answers its first estimate forever.
struct Frozen(SheathRotation, Option<RotationEstimate>);

impl RotationEstimator for Frozen {
    fn estimate(&mut self, input: &RotationInput<'_>) -> Result<RotationEstimate> {
        if self.1.is_none() {
            self.1 = Some(self.0.estimate(input)?);
        }
        Ok(self.1.unwrap())
    }
}

/// Always no warp.
struct ZeroWarp;

impl WarpEstimator for ZeroWarp {
    fn estimate(&mut self, m: &CorrelationMatrix) -> Result<WarpEstimate> {
        Ok(WarpEstimate { warp: oct_core::WarpVector::zeros(m.n_alines())?, quality: 1.0 })
    }
}

/// The sign convention backwards.
struct Negated(SheathRotation);

impl RotationEstimator for Negated {
    fn estimate(&mut self, input: &RotationInput<'_>) -> Result<RotationEstimate> {
        let e = self.0.estimate(input)?;
        Ok(RotationEstimate { rotation: -e.rotation, ..e })
    }
}

/// Never looks at the previous corrected frame, so it cannot see one of the wrong shape.
struct IgnoresPrevious(SheathRotation);

impl RotationEstimator for IgnoresPrevious {
    fn estimate(&mut self, input: &RotationInput<'_>) -> Result<RotationEstimate> {
        self.0.estimate(&RotationInput { previous_corrected: None, ..*input })
    }
}

#[test]
fn broken_implementations_fail() {
    let fast = FastCorrelator::new(CorrelationParams::default()).unwrap();
    let e = correlator::check(&mut ShiftedCorrelator(fast), &Default::default()).unwrap_err();
    assert_eq!(e.check, "reference");
    let e = correlator::check(&mut Unguarded(fast), &Default::default()).unwrap_err();
    assert_eq!(e.check, "zero variance");
    let e = warp::check(&mut ZeroWarp, &Default::default()).unwrap_err();
    assert_eq!(e.check, "known warp");
    let e = warp::check(&mut ColumnNotShift, &Default::default()).unwrap_err();
    assert_eq!(e.check, "known warp");
    let e = rotation::check(&mut Negated(SheathRotation::default()), &Default::default()).unwrap_err();
    assert_eq!(e.check, "pure rotation");
    let e = rotation::check(&mut Frozen(SheathRotation::default(), None), &Default::default()).unwrap_err();
    assert_eq!(e.check, "pure rotation");
    let e = rotation::check(&mut IgnoresPrevious(SheathRotation::default()), &Default::default()).unwrap_err();
    assert_eq!((e.check, e.detail.contains("previous corrected frame")), ("shape mismatch", true), "{e}");
}
