//! `endoscopic_oct.ContinuumModel` and `endoscopic_oct.ContactController`: kinematics and
//! one contact-control step, for lab scripts.

use ndarray::{Array2, ArrayView3};
use numpy::{IntoPyArray, PyArray2};
use oct_control::tactile::{TactileEstimate, TactileFilter, TactileParams, TactileState};
use oct_control::{
    AdaptiveContact, AdaptiveParams, ControlMode, FixedBending, RobotState, SafetyLimits, TrackingParams,
};
use oct_robot_kinematics::{ArmParams, EndoscopeParams, JointKind, TipState};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert;
use crate::errors::PyResultExt;
use crate::segment::surface_set;

enum Model {
    Endoscope(oct_robot_kinematics::Endoscope),
    Arm(oct_robot_kinematics::OctArm),
}

impl Model {
    fn get(&self) -> &dyn oct_robot_kinematics::ContinuumModel {
        match self {
            Model::Endoscope(m) => m,
            Model::Arm(m) => m,
        }
    }
}

fn kind_name(k: JointKind) -> &'static str {
    match k {
        JointKind::Bending => "bending",
        JointKind::BendingPlane => "bending-plane",
        JointKind::Rotation => "rotation",
        JointKind::Translation => "translation",
        _ => "other",
    }
}

/// A continuum model with the STRAS-like parameters of the thesis: "endoscope" (the
/// flexible endoscope's bending section) or "arm" (the compliant OCT arm, with
/// `tip_force` in N along its compliance direction).
///
/// Joints are in the order of `joints` (angles in rad, lengths in m); poses are 4 x 4
/// homogeneous matrices in the model's base frame (m); Jacobians 6 x dof, linear rows
/// first.
#[pyclass(module = "endoscopic_oct", frozen)]
pub struct ContinuumModel {
    name: String,
    model: Model,
}

impl ContinuumModel {
    fn state(&self, q: &Bound<'_, PyAny>) -> PyResult<TipState> {
        let m = self.model.get();
        let q = convert::vector(q, "q", Some(m.dof()))?;
        m.tip_state(&q).py()
    }
}

/// A pose and a Jacobian, as NumPy arrays.
type PoseJacobian<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

fn pose_array<'py>(py: Python<'py>, s: &TipState) -> Bound<'py, PyArray2<f64>> {
    let h = s.pose.to_homogeneous();
    Array2::from_shape_fn((4, 4), |(r, c)| h[r][c]).into_pyarray(py)
}

fn jacobian_array<'py>(py: Python<'py>, s: &TipState) -> Bound<'py, PyArray2<f64>> {
    let j = &s.jacobian;
    Array2::from_shape_fn((6, j.dof()), |(r, c)| if r < 3 { j.linear(c)[r] } else { j.angular(c)[r - 3] })
        .into_pyarray(py)
}

#[pymethods]
impl ContinuumModel {
    #[new]
    #[pyo3(signature = (name = "arm", tip_force = 0.0))]
    fn new(name: &str, tip_force: f64) -> PyResult<Self> {
        let model = match name {
            "endoscope" => {
                if tip_force != 0.0 {
                    return Err(PyValueError::new_err("tip_force applies to the compliant 'arm' model"));
                }
                Model::Endoscope(EndoscopeParams::stras().build().py()?)
            }
            "arm" => Model::Arm(ArmParams::stras().build().py()?.with_tip_force(tip_force).py()?),
            other => return Err(PyValueError::new_err(format!("model '{other}': expected 'endoscope' or 'arm'"))),
        };
        Ok(Self { name: name.to_string(), model })
    }

    /// The joints: a list of `(name, kind, min, max)`.
    #[getter]
    fn joints(&self) -> Vec<(String, &'static str, f64, f64)> {
        self.model.get().joints().iter().map(|j| (j.name.to_string(), kind_name(j.kind), j.min, j.max)).collect()
    }

    /// Number of joints.
    #[getter]
    fn dof(&self) -> usize {
        self.model.get().dof()
    }

    /// A configuration inside the limits to start from.
    fn home(&self) -> Vec<f64> {
        self.model.get().home().as_slice().to_vec()
    }

    /// Tip pose at `q`: a 4 x 4 homogeneous matrix (float64).
    fn forward<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(pose_array(py, &self.state(q)?))
    }

    /// Geometric Jacobian at `q`: 6 x dof (float64; rows vx, vy, vz, wx, wy, wz).
    fn jacobian<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(jacobian_array(py, &self.state(q)?))
    }

    /// `(pose, jacobian)` at `q`, in one evaluation.
    fn tip_state<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> PyResult<PoseJacobian<'py>> {
        let s = self.state(q)?;
        Ok((pose_array(py, &s), jacobian_array(py, &s)))
    }

    fn __repr__(&self) -> String {
        format!("ContinuumModel('{}', dof={})", self.name, self.model.get().dof())
    }
}

enum Law {
    Adaptive(Box<AdaptiveContact>),
    Fixed(FixedBending),
}

impl Law {
    fn get(&mut self) -> &mut dyn oct_control::ContactController {
        match self {
            Law::Adaptive(c) => c.as_mut(),
            Law::Fixed(c) => c,
        }
    }
}

fn mode_name(m: ControlMode) -> &'static str {
    match m {
        ControlMode::Fixed => "fixed",
        ControlMode::Track => "track",
        ControlMode::Hold => "hold",
        ControlMode::BackOff => "back-off",
        ControlMode::ForceLimit => "force-limit",
    }
}

/// Contact control from segmented B-scans, one frame at a time (thesis ch. 4).
///
/// `drive`: "arm" or "endoscope" (which limits and gains); `law`: "tracking" (the default
/// law: a Kalman estimate of the tissue's motion and stiffness), "thesis" (the PD +
/// reference-adaptive law of eq. 4.6 - 4.9) or "fixed" (hold `fixed_bending` rad whatever
/// the image shows); `pixel_size_m`: metres per depth sample of the segmented frames;
/// `latency_s`: B-scan to command latency (the tracking law's prediction).
#[pyclass(module = "endoscopic_oct")]
pub struct ContactController {
    tactile: TactileParams,
    filter: TactileFilter,
    law: Law,
}

#[pymethods]
impl ContactController {
    #[new]
    #[pyo3(signature = (drive = "arm", law = "tracking", pixel_size_m = 5e-6, latency_s = 1.0 / 32.0, fixed_bending = 0.5))]
    fn new(drive: &str, law: &str, pixel_size_m: f64, latency_s: f64, fixed_bending: f64) -> PyResult<Self> {
        let (limits, adaptive) = match drive {
            "arm" => (SafetyLimits::arm(), AdaptiveParams::arm()),
            "endoscope" => (SafetyLimits::endoscope(), AdaptiveParams::endoscope()),
            other => return Err(PyValueError::new_err(format!("drive '{other}': expected 'arm' or 'endoscope'"))),
        };
        let law = match law {
            "tracking" => {
                Law::Adaptive(Box::new(AdaptiveContact::tracking(TrackingParams::stras(latency_s), limits).py()?))
            }
            "thesis" => Law::Adaptive(Box::new(AdaptiveContact::new(adaptive, limits).py()?)),
            "fixed" => Law::Fixed(FixedBending::new(fixed_bending, limits).py()?),
            other => {
                return Err(PyValueError::new_err(format!("law '{other}': expected 'tracking', 'thesis' or 'fixed'")));
            }
        };
        let tactile = TactileParams::stras(pixel_size_m);
        let filter = TactileFilter::new(0.3, 0.15, &tactile).py()?;
        Ok(Self { tactile, filter, law })
    }

    /// One control step.
    ///
    /// `surfaces`: one frame's surfaces `(n_obj, 3, n_alines)` (as `segment` returns per
    /// frame) with `objects` naming them (a "sheath" and a "tissue" object are read), or
    /// `None` when the segmentation failed (the controller holds, then backs off);
    /// `bending` (rad), `axial_position` (m), `axial_sensitivity` (m/rad) and `compliance`
    /// (m/N, 0 if unknown) describe the robot now (from a `ContinuumModel`); `dt`: the
    /// control period (s); `confidence`: how far the segmentation is trusted, in [0, 1] (the
    /// segmenter's quality score). Returns a dict: `bending` (target, rad), `speed` (rad/s),
    /// `mode` ("track", "hold", "back-off", "force-limit", "fixed"), and what the image said:
    /// `distance_ratio`, `contact_ratio`, `tissue_found`, `quality`.
    #[pyo3(signature = (surfaces, objects, bending, axial_position, axial_sensitivity, compliance = 0.0, dt = 1.0 / 32.0, confidence = 1.0))]
    #[allow(clippy::too_many_arguments)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        surfaces: Option<&Bound<'py, PyAny>>,
        objects: Vec<String>,
        bending: f64,
        axial_position: f64,
        axial_sensitivity: f64,
        compliance: f64,
        dt: f64,
        confidence: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let estimate = match surfaces {
            Some(surfaces) => {
                let (s, _) = convert::array_f32(surfaces, "surfaces")?;
                let shape = s.shape().to_vec();
                let s = s.into_dimensionality::<ndarray::Ix3>().map_err(|_| {
                    PyValueError::new_err(format!(
                        "surfaces: expected one frame's (n_obj, 3, n_alines), got shape {}",
                        convert::shape_str(&shape)
                    ))
                })?;
                let set = surface_set(ArrayView3::from(&s), &objects)?;
                let state = TactileState::from_surfaces(&set, &self.tactile).py()?;
                TactileEstimate { confidence, ..self.filter.update(&state) }
            }
            None => TactileEstimate::failed(),
        };
        let robot = RobotState { bending, axial_position, axial_sensitivity, compliance };
        let cmd = self.law.get().command(&estimate, &robot, dt).py()?;
        let d = PyDict::new(py);
        d.set_item("bending", cmd.bending)?;
        d.set_item("speed", cmd.speed)?;
        d.set_item("mode", mode_name(cmd.mode))?;
        d.set_item("distance_ratio", estimate.distance_ratio)?;
        d.set_item("contact_ratio", estimate.contact_ratio)?;
        d.set_item("tissue_found", estimate.tissue_found)?;
        d.set_item("quality", estimate.quality)?;
        Ok(d)
    }

    /// Forgets the controller's and the tactile filter's state.
    fn reset(&mut self) {
        self.filter.reset();
        self.law.get().reset();
    }

    /// The limits every command respects: `(min_bending, max_bending, max_speed)`.
    #[getter]
    fn limits(&mut self) -> (f64, f64, f64) {
        let l = self.law.get().limits();
        (l.min_bending, l.max_bending, l.max_speed)
    }
}
