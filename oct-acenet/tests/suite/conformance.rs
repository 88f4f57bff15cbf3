//! Every SurfaceEncoder of ours passes the conformance suite, and broken ones fail it.

use oct_acenet::conformance::{Params, check};
use oct_acenet::data::Task;
use oct_acenet::{
    AceNetEncoder, GuidedEncoder, IvusPathSearchEncoder, PathSearchEncoder, PathSearchParams, Result, SurfaceEncoder,
};
use oct_core::{FrameView, Surface, SurfaceSet};

#[test]
fn classical_encoders_conform() {
    let r = check(&mut PathSearchEncoder::new(PathSearchParams::default()).unwrap(), &Params::default()).unwrap();
    assert_eq!(r.frames, 6);
    let ivus = Params { task: Task::Ivus, ..Params::default() };
    check(&mut IvusPathSearchEncoder::default(), &ivus).unwrap();
}

#[test]
fn learned_encoders_conform() {
    // ACE-Net is not exactly rotation-equivariant (measured: a median 0.5 - 1.3 px under a
    // third-of-a-turn rotation on most frames, 3.35 px for the faint submucosa of the
    // 97 x 71 frame). 4 px bounds that; the classical encoders give 0.
    let oct = Params { seam_tolerance: 4.0, ..Params::default() };
    let r = check(&mut AceNetEncoder::shipped(Task::Oct).unwrap(), &oct).unwrap();
    assert!(r.max_seam_error > 0.0 && r.max_seam_error <= 4.0);
    let ivus = Params { task: Task::Ivus, seam_tolerance: 4.0, ..Params::default() };
    check(&mut AceNetEncoder::shipped(Task::Ivus).unwrap(), &ivus).unwrap();
    let guided = GuidedEncoder::new(AceNetEncoder::shipped(Task::Oct).unwrap(), PathSearchParams::default(), 12);
    check(&mut guided.unwrap(), &oct).unwrap();
}

/// Segments fine but reads a fixed pixel without checking the size: it panics on a thin
/// frame instead of refusing it.
struct PanicsOnThin(PathSearchEncoder);

impl SurfaceEncoder for PanicsOnThin {
    fn objects(&self) -> Vec<String> {
        self.0.objects()
    }
    fn encode(&mut self, frame: FrameView<'_>) -> Result<SurfaceSet> {
        let _probe = frame.array()[[4, 12]];
        self.0.encode(frame)
    }
}

/// Adds a ramp anchored at A-line 0 (what an encoder that treats the seam as an image edge
/// does): the result depends on where the seam falls.
struct SeamBound(PathSearchEncoder);

impl SurfaceEncoder for SeamBound {
    fn objects(&self) -> Vec<String> {
        self.0.objects()
    }
    fn encode(&mut self, frame: FrameView<'_>) -> Result<SurfaceSet> {
        let set = self.0.encode(frame)?;
        let (n, depth) = frame.dim();
        let ramp = |i: usize| 20.0 * i as f32 / n as f32;
        let d = depth as f32;
        let out = set
            .surfaces()
            .iter()
            .map(|s| {
                let upper: Vec<f32> = (0..n).map(|i| (s.upper()[i] + ramp(i)).min(d)).collect();
                let lower: Vec<f32> = (0..n).map(|i| (s.lower()[i] + ramp(i)).min(d).max(upper[i])).collect();
                Surface::new(s.name(), upper, lower, s.presence().to_vec())
            })
            .collect::<oct_core::Result<Vec<_>>>()?;
        Ok(SurfaceSet::new(out)?)
    }
}

/// Batches by segmenting the first frame only and repeating it (a batching bug that
/// single-frame tests never see).
struct BatchRepeatsFirst(PathSearchEncoder);

impl SurfaceEncoder for BatchRepeatsFirst {
    fn objects(&self) -> Vec<String> {
        self.0.objects()
    }
    fn encode(&mut self, frame: FrameView<'_>) -> Result<SurfaceSet> {
        self.0.encode(frame)
    }
    fn encode_batch(&mut self, frames: &[FrameView<'_>]) -> Result<Vec<SurfaceSet>> {
        let Some(first) = frames.first() else { return Ok(Vec::new()) };
        let set = self.0.encode(*first)?;
        Ok(vec![set; frames.len()])
    }
}

#[test]
fn broken_encoders_fail() {
    let e =
        check(&mut BatchRepeatsFirst(PathSearchEncoder::new(PathSearchParams::default()).unwrap()), &Params::default())
            .unwrap_err();
    assert_eq!(e.check, "encode_batch", "{e}");
    let e = check(&mut PanicsOnThin(PathSearchEncoder::new(PathSearchParams::default()).unwrap()), &Params::default())
        .unwrap_err();
    assert_eq!(e.check, "no panic", "{e}");
    let e = check(&mut SeamBound(PathSearchEncoder::new(PathSearchParams::default()).unwrap()), &Params::default())
        .unwrap_err();
    assert_eq!(e.check, "seam continuity", "{e}");
}
