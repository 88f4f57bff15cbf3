//! The closed-loop simulator as a frame source and a robot: one [`oct_control::sim::Plant`]
//! (the robot, its actuators, the moving phantom, the contact mechanics and the imaging of
//! `oct_control::sim`) shared by a [`SimCamera`] and a [`SimRobot`], with the catheter
//! simulator's motor NURD (`oct_core::synth::catheter::MotorWarps`) on every frame, so the
//! stabiliser and the encoder are in the loop.
//!
//! Time is simulated and runs in lock step with the loop: the camera renders frame `k`
//! only when the robot has taken the commands of frames up to `k - in_flight`
//! ([`SimRigParams::in_flight`]), so a run gives the same frames and commands however fast
//! the machine is, and the commands take effect `in_flight - 1` frame periods after their
//! frame (one frame, the thesis' latency, with the default 2). Optionally the camera also
//! paces itself at the frame rate in wall-clock time ([`SimRigParams::realtime`]).

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use oct_control::sim::{Plant, SimParams};
use oct_control::{Command, RobotState, TactileParams};
use oct_core::synth::catheter::{MotorNurd, MotorWarps};
use oct_core::warp;

use crate::error::{Error, Result, param};
use crate::robot::Robot;
use crate::source::{FrameSource, RawFrame};

/// How the simulated rig runs.
#[derive(Debug, Clone, PartialEq)]
pub struct SimRigParams {
    /// The simulated world: phantom, motion, robot, image size, frames, frame rate, seed
    /// (`SimParams::latency` is not used: the latency is the loop's, see `in_flight`).
    pub sim: SimParams,
    /// The motor's NURD on every frame (`MotorNurd::none()` for none).
    pub nurd: MotorNurd,
    /// Frames in flight between the camera and the robot (>= 1): 2 lets the stabiliser
    /// and the encoder work on consecutive frames at once and gives one frame period of
    /// latency.
    pub in_flight: usize,
    /// Also pace the frames at the frame rate in wall-clock time (a live demonstration);
    /// off: as fast as the loop runs.
    pub realtime: bool,
    /// How long the camera waits for the loop's command before it reports the loop stuck.
    pub wait: Duration,
}

impl SimRigParams {
    /// `sim` with mild motor NURD drawn from `sim.seed`, two frames in flight, not paced,
    /// 10 s of patience.
    pub fn new(sim: SimParams) -> Self {
        let nurd = MotorNurd::mild(&mut oct_core::synth::Rng::new(sim.seed ^ 0x4E55_5244));
        Self { sim, nurd, in_flight: 2, realtime: false, wait: Duration::from_secs(10) }
    }
}

struct Shared {
    plant: Plant,
    /// Frames rendered and commands taken, and the frames the camera will render.
    rendered: u64,
    applied: u64,
    frames: u64,
    /// The camera or the robot has gone: the other stops waiting.
    closed: bool,
}

struct Rig {
    state: Mutex<Shared>,
    cond: Condvar,
}

impl Rig {
    fn lock(&self) -> MutexGuard<'_, Shared> {
        // A panic while holding the lock leaves the plant as it was: keep going.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Builds the camera and the robot of one simulated rig.
pub fn rig(params: SimRigParams) -> Result<(SimCamera, SimRobot)> {
    param("in_flight", params.in_flight, params.in_flight >= 1, "must be at least 1 frame")?;
    param("wait", format!("{:?}", params.wait), !params.wait.is_zero(), "must be positive")?;
    let plant = Plant::new(params.sim.clone())?;
    let (n, d) = params.sim.image;
    let aline_rate = n as f64 * params.sim.frame_rate;
    let motor = MotorWarps::new(params.nurd.clone(), n, aline_rate, params.sim.seed ^ 0x6D6F_746F)?;
    let rig = Arc::new(Rig {
        state: Mutex::new(Shared { plant, rendered: 0, applied: 0, frames: params.sim.frames as u64, closed: false }),
        cond: Condvar::new(),
    });
    let camera = SimCamera {
        rig: rig.clone(),
        motor,
        frames: params.sim.frames as u64,
        in_flight: params.in_flight as u64,
        rate: params.sim.frame_rate,
        realtime: params.realtime,
        wait: params.wait,
        size: (n, d),
        start: None,
    };
    let robot = SimRobot { rig, drive: params.sim.drive, in_flight: params.in_flight as u64, wait: params.wait };
    Ok((camera, robot))
}

/// The simulated catheter: renders the phantom as the probe sees it now, through the
/// motor's NURD.
pub struct SimCamera {
    rig: Arc<Rig>,
    motor: MotorWarps,
    frames: u64,
    in_flight: u64,
    rate: f64,
    realtime: bool,
    wait: Duration,
    size: (usize, usize),
    start: Option<Instant>,
}

impl SimCamera {
    /// The tactile reading of the simulated catheter (its pixel size and field of view).
    pub fn tactile_params(&self) -> TactileParams {
        self.rig.lock().plant.tactile_params().clone()
    }

    /// The classical encoder set up for the simulated catheter (`Plant::classical_encoder`).
    pub fn classical_encoder(&self) -> Result<oct_acenet::PathSearchEncoder> {
        Ok(self.rig.lock().plant.classical_encoder()?)
    }
}

impl Drop for SimCamera {
    fn drop(&mut self) {
        self.rig.lock().closed = true;
        self.rig.cond.notify_all();
    }
}

impl FrameSource for SimCamera {
    fn next_frame(&mut self) -> Result<Option<RawFrame>> {
        let mut s = self.rig.lock();
        let k = s.rendered;
        if k >= self.frames {
            return Ok(None);
        }
        let deadline = Instant::now() + self.wait;
        while s.applied + self.in_flight < k + 1 && !s.closed {
            let now = Instant::now();
            if now >= deadline {
                return Err(Error::Source {
                    frame: k,
                    message: format!(
                        "the simulated robot took no command for {:.1} s (commands up to frame {} of {k} needed)",
                        self.wait.as_secs_f64(),
                        (k + 1).saturating_sub(self.in_flight)
                    ),
                });
            }
            s = self.rig.cond.wait_timeout(s, deadline - now).unwrap_or_else(|e| e.into_inner()).0;
        }
        if s.closed {
            return Ok(None);
        }
        let (truth, image) = s.plant.next_frame()?;
        s.rendered += 1;
        drop(s);
        self.rig.cond.notify_all();
        let raw = warp::apply(image.view(), &self.motor.next_warp()?)?;
        if self.realtime {
            let start = *self.start.get_or_insert_with(Instant::now);
            let due = start + Duration::from_secs_f64(k as f64 / self.rate);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        Ok(Some(RawFrame { index: k, time_s: truth.time, image: raw, truth: Some(truth) }))
    }

    fn frame_rate(&self) -> Option<f64> {
        Some(self.rate)
    }

    fn is_live(&self) -> bool {
        self.realtime
    }

    fn frame_size(&self) -> Option<(usize, usize)> {
        Some(self.size)
    }

    fn describe(&self) -> String {
        format!(
            "simulated catheter ({} x {}, {} Hz, {} frames, motor NURD, {} in flight{})",
            self.size.0,
            self.size.1,
            self.rate,
            self.frames,
            self.in_flight,
            if self.realtime { ", paced" } else { "" }
        )
    }
}

/// The simulated robot: the plant's controlled bending (arm or endoscope, as
/// `SimParams::drive` says) under the commands it is given.
///
/// In lock step the state a command is computed from is the plant's right after the frame
/// `in_flight - 1` periods after the command's own frame (the moment the command takes
/// effect): [`Robot::state`] waits for the camera to get there, so a run does not depend on
/// how the threads were scheduled.
pub struct SimRobot {
    rig: Arc<Rig>,
    drive: oct_control::sim::Drive,
    in_flight: u64,
    wait: Duration,
}

impl Drop for SimRobot {
    fn drop(&mut self) {
        self.rig.lock().closed = true;
        self.rig.cond.notify_all();
    }
}

impl Robot for SimRobot {
    fn state(&mut self) -> Result<RobotState> {
        let mut s = self.rig.lock();
        // The next command belongs to frame `applied`; it takes effect when the camera
        // renders frame `applied + in_flight`, so it sees the plant after the frame before
        // that one: `applied + in_flight` frames rendered.
        let due = s.applied + self.in_flight;
        let deadline = Instant::now() + self.wait;
        while s.rendered < due.min(s.frames) && !s.closed {
            let now = Instant::now();
            if now >= deadline {
                return Err(Error::Robot {
                    frame: s.applied,
                    message: format!(
                        "the simulated camera rendered no frame for {:.1} s ({due} frames needed)",
                        self.wait.as_secs_f64()
                    ),
                });
            }
            s = self.rig.cond.wait_timeout(s, deadline - now).unwrap_or_else(|e| e.into_inner()).0;
        }
        Ok(s.plant.robot_state()?)
    }

    fn apply(&mut self, command: &Command, dt: f64) -> Result<()> {
        let mut s = self.rig.lock();
        s.plant.apply(*command, dt)?;
        s.applied += 1;
        drop(s);
        self.rig.cond.notify_all();
        Ok(())
    }

    fn describe(&self) -> String {
        format!("simulated STRAS-like robot ({} bending)", self.drive)
    }
}

/// Runs one closed-loop session on the simulated rig: the default stabiliser (when
/// `stabilise`), `encoder` (`None`: the classical encoder set up for the simulated catheter,
/// reading `sheath` and `tissue`; a learned one reads `mucosa` when it has no `tissue`),
/// `controller`, with `pipeline` (`PipelineParams::default()` is what `scan-sim` and the
/// control grid run).
pub fn run_session(
    params: SimRigParams,
    controller: Box<dyn oct_control::ContactController>,
    encoder: Option<Box<dyn oct_acenet::SurfaceEncoder>>,
    stabilise: bool,
    pipeline: crate::PipelineParams,
) -> Result<crate::Summary> {
    let (camera, robot) = rig(params)?;
    let encoder = match encoder {
        Some(e) => e,
        None => Box::new(camera.classical_encoder()?),
    };
    let tactile = crate::tactile_for(camera.tactile_params(), &encoder.objects());
    let mut b =
        crate::Pipeline::builder(Box::new(camera), encoder, tactile, controller, Box::new(robot)).params(pipeline);
    if stabilise {
        b = b.stabilizer(oct_denurd::Stabilizer::builder().build()?);
    }
    b.build()?.run()
}

/// The simulated robot alone (no camera): the plant's controlled bending under the
/// commands, moving for one control period after each (what `oct-robot` serves to a
/// pipeline in another process).
pub struct PlantRobot {
    plant: Plant,
}

impl PlantRobot {
    /// The robot of `params` (its frame rate is the control rate it moves at).
    pub fn new(params: SimParams) -> Result<Self> {
        Ok(Self { plant: Plant::new(params)? })
    }
}

impl Robot for PlantRobot {
    fn state(&mut self) -> Result<RobotState> {
        Ok(self.plant.robot_state()?)
    }

    fn apply(&mut self, command: &Command, dt: f64) -> Result<()> {
        self.plant.apply(*command, dt)?;
        self.plant.advance()?;
        Ok(())
    }

    fn describe(&self) -> String {
        format!("simulated STRAS-like robot alone ({} bending)", self.plant.config().drive)
    }
}
