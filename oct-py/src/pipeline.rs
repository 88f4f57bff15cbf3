//! `endoscopic_oct.Pipeline`: the live loop of `oct-pipeline` (replay or the simulated
//! catheter and robot), with a per-frame callback and a summary.

use std::path::PathBuf;

use oct_control::sim::{Motion, PhantomParams, SimParams};
use oct_control::spec::ControllerSpec;
use oct_pipeline::{DryRun, FrameSource, PipelineParams, Recorder, Replay, Robot, Segment, sim};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::PyResultExt;

/// The parts of one session: source, robot, encoder, tactile reading, drive.
type Stages = (
    Box<dyn FrameSource>,
    Box<dyn Robot>,
    Box<dyn oct_acenet::SurfaceEncoder>,
    oct_control::TactileParams,
    oct_control::sim::Drive,
);

/// The live loop: frames -> NURD correction -> segmentation -> tactile state -> contact
/// controller -> robot, on its own threads (`docs/pipeline.md`).
///
/// `source`: "sim" (the closed-loop simulator: the thesis' phantom and robot with the
/// catheter's motor NURD, in lock step) or a stream file / recording folder to replay (its
/// commands go to a dry-run robot). `controller`: a name of `oct_control::spec`
/// ("tracking", "thesis", "fixed:39", ...). `frames`: frames to simulate (default 650) or at
/// most to replay. `rate`: the frame rate (Hz; the controller's own by default for the
/// simulator; a replay is paced at it when given). `segment`: "raw" (the default) or
/// "corrected". `tissue_speed` (mm/s), `tissue_range` (mm), `tissue_modulus` (kPa): the
/// simulated phantom (default the thesis' Table 4.2 condition). `record`: a new folder for
/// the session's recording.
///
/// `run(on_frame=None)` runs it with the GIL released (taken back for each callback, which
/// gets one frame's record as a dict: outcome, quality, tactile, robot, command, timings,
/// truth) and returns the summary as a dict (frames, fps, latencies in ms, control metrics).
#[pyclass(module = "endoscopic_oct")]
pub struct Pipeline {
    source: String,
    controller: ControllerSpec,
    frames: Option<usize>,
    rate: Option<f64>,
    segment: Segment,
    stabilise: bool,
    tissue: (f64, f64, f64),
    seed: u64,
    record: Option<PathBuf>,
    used: bool,
}

#[pymethods]
impl Pipeline {
    #[new]
    #[pyo3(signature = (source = "sim", controller = "tracking", frames = None, rate = None, segment = "raw", stabilise = true, tissue_speed = 3.6, tissue_range = 12.0, tissue_modulus = 26.25, seed = 1, record = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        source: &str,
        controller: &str,
        frames: Option<usize>,
        rate: Option<f64>,
        segment: &str,
        stabilise: bool,
        tissue_speed: f64,
        tissue_range: f64,
        tissue_modulus: f64,
        seed: u64,
        record: Option<PathBuf>,
    ) -> PyResult<Self> {
        let controller: ControllerSpec = controller.parse().py()?;
        let segment: Segment = segment.parse().py()?;
        if let Some(r) = rate
            && !(r.is_finite() && r > 0.0 && r <= 1000.0)
        {
            return Err(PyValueError::new_err(format!("rate {r}: must be in (0, 1000] Hz")));
        }
        for (name, v) in
            [("tissue_speed", tissue_speed), ("tissue_range", tissue_range), ("tissue_modulus", tissue_modulus)]
        {
            if !(v.is_finite() && v > 0.0) {
                return Err(PyValueError::new_err(format!("{name} {v}: must be positive")));
            }
        }
        if frames == Some(0) {
            return Err(PyValueError::new_err("frames 0: must be at least 1"));
        }
        Ok(Self {
            source: source.to_string(),
            controller,
            frames,
            rate,
            segment,
            stabilise,
            tissue: (tissue_speed, tissue_range, tissue_modulus),
            seed,
            record,
            used: false,
        })
    }

    /// Runs the session; see the class docs.
    #[pyo3(signature = (on_frame = None))]
    fn run<'py>(&mut self, py: Python<'py>, on_frame: Option<Bound<'py, PyAny>>) -> PyResult<Bound<'py, PyDict>> {
        if self.used {
            return Err(PyValueError::new_err("this Pipeline has run: make a new one for another session"));
        }
        self.used = true;
        let rate = self.rate.unwrap_or(self.controller.default_rate());
        let (source, robot, encoder, tactile, drive): Stages = if self.source == "sim" {
            let (speed, range, modulus) = self.tissue;
            let motion = Motion::Trapezoid { range: range * 1e-3, speed: speed * 1e-3, dwell: 0.0 };
            let mut p = SimParams::thesis(
                PhantomParams::with_modulus(modulus * 1e3, motion),
                self.frames.unwrap_or(650),
                self.seed,
            );
            p.frame_rate = rate;
            if let Some(b) = self.controller.initial_arm_bending() {
                p.initial_arm_bending = b;
            }
            let drive = p.drive;
            let (camera, robot) = sim::rig(sim::SimRigParams::new(p)).py()?;
            let encoder = Box::new(camera.classical_encoder().py()?);
            let tactile = camera.tactile_params();
            (Box::new(camera), Box::new(robot), encoder, tactile, drive)
        } else {
            let mut replay = Replay::open(&self.source).py()?;
            if let Some(r) = self.rate {
                replay = replay.at_rate(r).py()?;
            }
            let encoder = Box::new(oct_acenet::PathSearchEncoder::new(oct_acenet::PathSearchParams::default()).py()?);
            let tactile = replay.assumed_tactile();
            (
                Box::new(replay),
                Box::new(DryRun::new(39f64.to_radians(), 0.01)),
                encoder,
                tactile,
                oct_control::sim::Drive::Arm,
            )
        };
        let controller = self.controller.build(drive, 1.0 / rate, &[]).py()?;
        let params = PipelineParams {
            control_period: Some(1.0 / rate),
            max_frames: self.frames.map(|f| f as u64),
            segment: self.segment,
            ..Default::default()
        };
        let mut b = oct_pipeline::Pipeline::builder(source, encoder, tactile, controller, robot).params(params);
        if self.stabilise {
            b = b.stabilizer(oct_denurd::Stabilizer::builder().build().py()?);
        }
        if let Some(dir) = &self.record {
            b = b.recorder(Recorder::create(dir).py()?.with_raw());
        }
        let mut callback_error: Option<PyErr> = None;
        let summary = {
            let cb = on_frame.as_ref().map(|f| f.clone().unbind());
            let error = &mut callback_error;
            let pipeline = b
                .on_frame(move |rec, _| {
                    let Some(cb) = cb.as_ref() else { return };
                    if error.is_some() {
                        return;
                    }
                    let text = serde_json::to_string(rec).unwrap_or_default();
                    let r = Python::attach(|py| -> PyResult<()> {
                        let dict = py.import("json")?.call_method1("loads", (text,))?;
                        cb.call1(py, (dict,))?;
                        Ok(())
                    });
                    if let Err(e) = r {
                        *error = Some(e);
                    }
                })
                .build()
                .py()?;
            py.detach(move || pipeline.run())
        };
        if let Some(e) = callback_error {
            return Err(e);
        }
        let summary = summary.py()?;
        let text = serde_json::to_string(&summary).map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(py.import("json")?.call_method1("loads", (text,))?.cast_into::<PyDict>()?)
    }
}
