//! The loop across processes, over Zenoh (feature `zenoh`; TCP only, no multicast
//! scouting: peers find each other only through the endpoints given).
//!
//! - [`ZenohRobot`] is a [`Robot`] for the pipeline's process: it publishes each command on
//!   `PREFIX/command` and waits for the robot's state with that command's acknowledgement
//!   on `PREFIX/state`; no acknowledgement within [`TransportParams::ack_timeout`] is an
//!   error, so the pipeline stops commanding a robot that stopped answering (it holds
//!   nothing stale: the robot side holds its last command, and a lab's robot controller
//!   should hold or retreat when commands stop).
//! - [`ZenohRobot::telemetry`] publishes each frame's record (tactile state, quality,
//!   command, timings) on `PREFIX/frame`, its surfaces on `PREFIX/surfaces` and low-rate
//!   previews on `PREFIX/preview`; [`Viewer`] receives them in another process.
//! - [`serve`] is the robot's side: it takes the commands for any [`Robot`] (a lab's
//!   driver, the simulated one) and publishes its state.
//!
//! Messages are JSON ([`CommandMessage`], [`StateMessage`]).

use std::time::{Duration, Instant};

use oct_control::{Command, ControlMode, RobotState};
use serde::{Deserialize, Serialize};
use zenoh::Wait;

use crate::error::{Error, Result};
use crate::record::FrameRecord;
use crate::robot::Robot;

/// Where and how the two sides meet.
#[derive(Debug, Clone, PartialEq)]
pub struct TransportParams {
    /// The robot side's endpoint, `tcp/HOST:PORT` (the robot listens, the pipeline connects).
    pub endpoint: String,
    /// Key prefix of the topics (`PREFIX/command`, `PREFIX/state`, `PREFIX/frame`).
    pub prefix: String,
    /// How long the pipeline waits for a command's acknowledgement.
    pub ack_timeout: Duration,
    /// How long the pipeline waits for the robot's first state.
    pub connect_timeout: Duration,
}

impl TransportParams {
    /// `endpoint` with the prefix `oct`, 250 ms for an acknowledgement and 5 s for the
    /// robot's first state.
    pub fn new(endpoint: impl Into<String>) -> Self {
        Self {
            endpoint: endpoint.into(),
            prefix: "oct".into(),
            ack_timeout: Duration::from_millis(250),
            connect_timeout: Duration::from_secs(5),
        }
    }

    fn check(&self) -> Result<()> {
        let ok = self
            .endpoint
            .strip_prefix("tcp/")
            .is_some_and(|a| a.rsplit_once(':').is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok()));
        crate::error::param("endpoint", &self.endpoint, ok, "tcp/HOST:PORT (only TCP is built in)")?;
        let ok = !self.prefix.is_empty()
            && self.prefix.chars().all(|c| c.is_ascii_alphanumeric() || "-_/".contains(c))
            && !self.prefix.ends_with('/');
        crate::error::param("prefix", &self.prefix, ok, "letters, digits, '-', '_' and inner '/'")?;
        crate::error::param(
            "ack_timeout",
            format!("{:?}", self.ack_timeout),
            !self.ack_timeout.is_zero(),
            "must be positive",
        )?;
        Ok(())
    }

    fn key(&self, topic: &str) -> String {
        format!("{}/{topic}", self.prefix)
    }
}

/// A command on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandMessage {
    /// 1, 2, 3, ... in the order sent.
    pub seq: u64,
    /// Target bending (rad).
    pub bending: f64,
    /// Speed (rad/s).
    pub speed: f64,
    /// `track`, `hold`, `back-off`, `force-limit` or `fixed`.
    pub mode: String,
    /// The control period (s).
    pub dt: f64,
}

/// The robot's state on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateMessage {
    /// The last command applied (0 before the first).
    pub ack: u64,
    /// Controlled bending (rad).
    pub bending: f64,
    /// Axial tip coordinate (m).
    pub axial_position: f64,
    /// Its sensitivity to the bending (m/rad).
    pub axial_sensitivity: f64,
    /// Axial compliance (m/N).
    pub compliance: f64,
}

fn mode_from(name: &str) -> Option<ControlMode> {
    [ControlMode::Fixed, ControlMode::Track, ControlMode::Hold, ControlMode::BackOff, ControlMode::ForceLimit]
        .into_iter()
        .find(|m| m.name() == name)
}

fn zerr(what: &str) -> impl FnOnce(zenoh::Error) -> Error + '_ {
    move |e| Error::Source { frame: 0, message: format!("zenoh: {what}: {e}") }
}

fn config(p: &TransportParams, listen: bool) -> Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v).map_err(|e| Error::InvalidParameter {
            name: "zenoh configuration",
            value: format!("{k} = {v}"),
            expected: e.to_string(),
        })
    };
    // Only the endpoints given: no multicast scouting on the network.
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    let ep = serde_json::to_string(&[&p.endpoint]).expect("a string list");
    if listen {
        set(&mut c, "mode", "\"peer\"".into())?;
        set(&mut c, "listen/endpoints", ep)?;
    } else {
        set(&mut c, "mode", "\"client\"".into())?;
        set(&mut c, "connect/endpoints", ep)?;
    }
    Ok(c)
}

/// The pipeline's side: a [`Robot`] in another process (see the module docs).
pub struct ZenohRobot {
    params: TransportParams,
    session: zenoh::Session,
    commands: zenoh::pubsub::Publisher<'static>,
    states: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    last: StateMessage,
    seq: u64,
}

impl ZenohRobot {
    /// Connects to the robot at `params.endpoint` and waits for its first state.
    pub fn connect(params: TransportParams) -> Result<Self> {
        params.check()?;
        let session = zenoh::open(config(&params, false)?).wait().map_err(|e| Error::Robot {
            frame: 0,
            message: format!("cannot reach the robot at {}: {e}", params.endpoint),
        })?;
        let commands =
            session.declare_publisher(params.key("command")).wait().map_err(zerr("declaring the command publisher"))?;
        let states =
            session.declare_subscriber(params.key("state")).wait().map_err(zerr("subscribing to the robot state"))?;
        let mut me = Self {
            params,
            session,
            commands,
            states,
            last: StateMessage { ack: 0, bending: 0.0, axial_position: 0.0, axial_sensitivity: 0.0, compliance: 0.0 },
            seq: 0,
        };
        let timeout = me.params.connect_timeout;
        me.wait_for(0, timeout).map_err(|e| Error::Robot {
            frame: 0,
            message: format!(
                "no state from the robot at {} within {:.1} s ({e})",
                me.params.endpoint,
                timeout.as_secs_f64()
            ),
        })?;
        Ok(me)
    }

    /// Waits until a state acknowledging `seq` arrives (any state for 0).
    fn wait_for(&mut self, seq: u64, timeout: Duration) -> std::result::Result<(), String> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.states.recv_timeout(left) {
                Ok(Some(sample)) => {
                    let bytes = sample.payload().to_bytes();
                    let msg: StateMessage =
                        serde_json::from_slice(&bytes).map_err(|e| format!("a state message that is not one: {e}"))?;
                    let done = msg.ack >= seq;
                    self.last = msg;
                    if done {
                        return Ok(());
                    }
                }
                Ok(None) => return Err("timed out".into()),
                Err(e) => return Err(format!("the subscription ended: {e}")),
            }
            if Instant::now() >= deadline {
                return Err("timed out".into());
            }
        }
    }

    /// The publishers of what a viewer in another process shows ([`Telemetry`]).
    pub fn telemetry(&self) -> Result<Telemetry> {
        let declare = |topic: &str| {
            self.session
                .declare_publisher(self.params.key(topic))
                .wait()
                .map_err(zerr("declaring a telemetry publisher"))
        };
        Ok(Telemetry { frames: declare("frame")?, surfaces: declare("surfaces")?, previews: declare("preview")? })
    }
}

impl Robot for ZenohRobot {
    fn state(&mut self) -> Result<RobotState> {
        // The newest state that has arrived.
        while let Ok(Some(sample)) = self.states.try_recv() {
            if let Ok(msg) = serde_json::from_slice::<StateMessage>(&sample.payload().to_bytes()) {
                self.last = msg;
            }
        }
        let s = &self.last;
        Ok(RobotState {
            bending: s.bending,
            axial_position: s.axial_position,
            axial_sensitivity: s.axial_sensitivity,
            compliance: s.compliance,
        })
    }

    fn apply(&mut self, command: &Command, dt: f64) -> Result<()> {
        for (name, v) in [("command.bending", command.bending), ("command.speed", command.speed), ("dt", dt)] {
            crate::error::param(name, v, v.is_finite(), "must be finite")?;
        }
        self.seq += 1;
        let msg = CommandMessage {
            seq: self.seq,
            bending: command.bending,
            speed: command.speed,
            mode: command.mode.name().into(),
            dt,
        };
        let text = serde_json::to_vec(&msg).expect("a command serialises");
        self.commands.put(text).wait().map_err(zerr("publishing a command"))?;
        let timeout = self.params.ack_timeout;
        self.wait_for(self.seq, timeout).map_err(|e| Error::Robot {
            frame: 0,
            message: format!(
                "the robot at {} did not acknowledge command {} within {} ms ({e})",
                self.params.endpoint,
                self.seq,
                timeout.as_millis()
            ),
        })
    }

    fn describe(&self) -> String {
        format!("robot over Zenoh at {} (prefix {})", self.params.endpoint, self.params.prefix)
    }
}

/// Publishes what a viewer shows ([`ZenohRobot::telemetry`]): each frame's record on
/// `PREFIX/frame`, its surfaces on `PREFIX/surfaces` ([`SurfacesMessage`]) and a low-rate
/// preview on `PREFIX/preview` ([`PreviewMessage`]). Best effort: a viewer that is not
/// there costs nothing.
pub struct Telemetry {
    frames: zenoh::pubsub::Publisher<'static>,
    surfaces: zenoh::pubsub::Publisher<'static>,
    previews: zenoh::pubsub::Publisher<'static>,
}

/// A frame's surfaces on the wire (depth samples, per A-line).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurfacesMessage {
    /// Frame index.
    pub index: u64,
    /// Object names, in the order of the arrays.
    pub objects: Vec<String>,
    /// Per object, the upper boundary of every A-line.
    pub upper: Vec<Vec<f32>>,
    /// Per object, the lower boundary.
    pub lower: Vec<Vec<f32>>,
    /// Per object, the presence in `[0, 1]`.
    pub presence: Vec<Vec<f32>>,
}

/// A preview on the wire: the frame the encoder saw, subsampled to at most
/// [`PREVIEW_SIDE`] per axis, as display bytes (`0..=255`, row-major `(rows, cols)` with rows
/// the A-lines).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PreviewMessage {
    /// Frame index.
    pub index: u64,
    /// A-lines kept.
    pub rows: usize,
    /// Depth samples kept.
    pub cols: usize,
    /// `rows * cols` bytes.
    pub pixels: Vec<u8>,
}

/// Largest side of a preview.
pub const PREVIEW_SIDE: usize = 128;

impl Telemetry {
    /// Publishes one record.
    pub fn publish(&self, rec: &FrameRecord) -> Result<()> {
        let text = serde_json::to_vec(rec).map_err(|e| Error::Source { frame: 0, message: e.to_string() })?;
        self.frames.put(text).wait().map_err(zerr("publishing a frame record"))
    }

    /// Publishes a frame's surfaces.
    pub fn publish_surfaces(&self, index: u64, set: &oct_core::SurfaceSet) -> Result<()> {
        let msg = SurfacesMessage {
            index,
            objects: set.surfaces().iter().map(|s| s.name().to_string()).collect(),
            upper: set.surfaces().iter().map(|s| s.upper().to_vec()).collect(),
            lower: set.surfaces().iter().map(|s| s.lower().to_vec()).collect(),
            presence: set.surfaces().iter().map(|s| s.presence().to_vec()).collect(),
        };
        let text = serde_json::to_vec(&msg).map_err(|e| Error::Source { frame: index, message: e.to_string() })?;
        self.surfaces.put(text).wait().map_err(zerr("publishing surfaces"))
    }

    /// Publishes a preview of `frame` (display values, clamped to `[0, 1]`).
    pub fn publish_preview(&self, index: u64, frame: ndarray::ArrayView2<'_, f32>) -> Result<()> {
        let (n, d) = frame.dim();
        let (si, sd) = (n.div_ceil(PREVIEW_SIDE).max(1), d.div_ceil(PREVIEW_SIDE).max(1));
        let (rows, cols) = (n.div_ceil(si), d.div_ceil(sd));
        let mut pixels = Vec::with_capacity(rows * cols);
        for i in (0..n).step_by(si) {
            for z in (0..d).step_by(sd) {
                let v = frame[[i, z]];
                pixels.push(if v.is_finite() { (v.clamp(0.0, 1.0) * 255.0).round() as u8 } else { 0 });
            }
        }
        let msg = PreviewMessage { index, rows, cols, pixels };
        let text = serde_json::to_vec(&msg).map_err(|e| Error::Source { frame: index, message: e.to_string() })?;
        self.previews.put(text).wait().map_err(zerr("publishing a preview"))
    }
}

/// One message a [`Viewer`] received.
#[derive(Debug, Clone, PartialEq)]
pub enum Shown {
    /// A frame's record (as JSON: [`FrameRecord`]'s fields).
    Frame(serde_json::Value),
    /// A frame's surfaces.
    Surfaces(SurfacesMessage),
    /// A preview.
    Preview(PreviewMessage),
}

/// A viewer in another process: subscribes to what [`Telemetry`] publishes, through the
/// robot side's endpoint.
pub struct Viewer {
    _session: zenoh::Session,
    rx: std::sync::mpsc::Receiver<Shown>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Viewer {
    /// Connects to `params.endpoint` (the robot side) and subscribes.
    pub fn connect(params: &TransportParams) -> Result<Self> {
        params.check()?;
        let session = zenoh::open(config(params, false)?)
            .wait()
            .map_err(|e| Error::Source { frame: 0, message: format!("cannot reach {}: {e}", params.endpoint) })?;
        let (tx, rx) = std::sync::mpsc::channel();
        let mut subs = Vec::new();
        for topic in ["frame", "surfaces", "preview"] {
            let tx = tx.clone();
            let sub = session
                .declare_subscriber(params.key(topic))
                .callback(move |sample| {
                    let bytes = sample.payload().to_bytes();
                    let shown = match topic {
                        "frame" => serde_json::from_slice(&bytes).ok().map(Shown::Frame),
                        "surfaces" => serde_json::from_slice(&bytes).ok().map(Shown::Surfaces),
                        _ => serde_json::from_slice(&bytes).ok().map(Shown::Preview),
                    };
                    if let Some(s) = shown {
                        let _ = tx.send(s);
                    }
                })
                .wait()
                .map_err(zerr("subscribing for the viewer"))?;
            subs.push(sub);
        }
        Ok(Self { _session: session, rx, _subs: subs })
    }

    /// The next message, waiting at most `timeout`; `None` when none came.
    pub fn next(&self, timeout: Duration) -> Option<Shown> {
        self.rx.recv_timeout(timeout).ok()
    }
}

/// What [`serve`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Served {
    /// Commands applied.
    pub commands: u64,
    /// Commands that arrived out of order or twice (ignored).
    pub out_of_order: u64,
    /// Holds the robot side applied on its own after commands stopped.
    pub holds: u64,
}

/// How [`serve`] runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServeParams {
    /// A state every this while no command comes (so a pipeline that connects later sees
    /// one).
    pub heartbeat: Duration,
    /// Hold (bending where it is, speed 0) when no command has come for this long: the
    /// robot's own answer to a pipeline that stopped. Default 100 ms.
    pub hold_after: Duration,
    /// Return this long after the last command (once one came).
    pub idle: Duration,
}

impl Default for ServeParams {
    fn default() -> Self {
        Self {
            heartbeat: Duration::from_millis(50),
            hold_after: Duration::from_millis(100),
            idle: Duration::from_secs(5),
        }
    }
}

/// The robot's side: listens at `params.endpoint`, applies each command to `robot` in the
/// order sent and publishes the state after each (and every `heartbeat` while idle). When
/// commands stop for `hold_after`, it holds on its own, once, and `on_command` sees that
/// hold with the last command's sequence number. `on_command` sees each applied command (a
/// log, a display). Returns after `idle` without a command once at least one came, or on an
/// error of `robot`.
pub fn serve(
    params: &TransportParams,
    robot: &mut dyn Robot,
    serve: ServeParams,
    mut on_command: impl FnMut(&CommandMessage),
) -> Result<Served> {
    let ServeParams { heartbeat, hold_after, idle } = serve;
    params.check()?;
    let session = zenoh::open(config(params, true)?)
        .wait()
        .map_err(|e| Error::Robot { frame: 0, message: format!("cannot listen at {}: {e}", params.endpoint) })?;
    let states =
        session.declare_publisher(params.key("state")).wait().map_err(zerr("declaring the state publisher"))?;
    let commands = session.declare_subscriber(params.key("command")).wait().map_err(zerr("subscribing to commands"))?;
    let mut served = Served { commands: 0, out_of_order: 0, holds: 0 };
    let mut ack = 0u64;
    let mut last_command = Instant::now();
    let mut held = true;
    let mut dt = 0.0;
    let publish = |robot: &mut dyn Robot, ack: u64| -> Result<()> {
        let s = robot.state()?;
        let msg = StateMessage {
            ack,
            bending: s.bending,
            axial_position: s.axial_position,
            axial_sensitivity: s.axial_sensitivity,
            compliance: s.compliance,
        };
        states.put(serde_json::to_vec(&msg).expect("a state serialises")).wait().map_err(zerr("publishing the state"))
    };
    publish(robot, ack)?;
    loop {
        let wait = if held { heartbeat } else { heartbeat.min(hold_after.saturating_sub(last_command.elapsed())) };
        match commands.recv_timeout(wait.max(Duration::from_millis(1))) {
            Ok(Some(sample)) => {
                let Ok(msg) = serde_json::from_slice::<CommandMessage>(&sample.payload().to_bytes()) else { continue };
                let Some(mode) = mode_from(&msg.mode) else { continue };
                if msg.seq <= ack {
                    served.out_of_order += 1;
                    continue;
                }
                robot.apply(&Command { bending: msg.bending, speed: msg.speed, mode }, msg.dt)?;
                ack = msg.seq;
                dt = msg.dt;
                served.commands += 1;
                last_command = Instant::now();
                held = false;
                on_command(&msg);
                publish(robot, ack)?;
            }
            Ok(None) => {
                if !held && last_command.elapsed() >= hold_after {
                    let bending = robot.state()?.bending;
                    robot.apply(&Command { bending, speed: 0.0, mode: ControlMode::Hold }, dt.max(1e-3))?;
                    held = true;
                    served.holds += 1;
                    on_command(&CommandMessage { seq: ack, bending, speed: 0.0, mode: "hold".into(), dt });
                }
                if served.commands > 0 && last_command.elapsed() >= idle {
                    return Ok(served);
                }
                publish(robot, ack)?;
            }
            Err(e) => return Err(zerr("the command subscription")(e)),
        }
    }
}
