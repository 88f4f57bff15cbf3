//! The conformance suites of the pipeline's two traits, ours and yours: [`source`] for a
//! [`FrameSource`], [`robot`] for a [`Robot`]. Each returns what it saw, or the first
//! failed check with what it saw.

pub use oct_core::conformance::ConformanceFailure;

use std::panic::{AssertUnwindSafe, catch_unwind};

use oct_control::{Command, ControlMode, RobotState};

use crate::robot::Robot;
use crate::source::FrameSource;

/// What a passing [`source`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SourceReport {
    /// Frames read.
    pub frames: usize,
    /// Whether the stream ended within the frames read.
    pub ended: bool,
}

/// Checks a source by reading at most `max_frames` frames:
/// - **order**: indices strictly increase, times are finite and never go back;
/// - **size**: every frame is non-empty, all of one size, the size `frame_size` announced;
/// - **rate**: a frame rate, if any, is finite and positive; `describe` says something;
/// - **end**: once `next_frame` has returned `None` it keeps returning `None`;
/// - no call panics (an error is an answer; the suite stops at it and reports it).
pub fn source(src: &mut dyn FrameSource, max_frames: usize) -> Result<SourceReport, ConformanceFailure> {
    if let Some(r) = src.frame_rate()
        && !(r.is_finite() && r > 0.0)
    {
        return ConformanceFailure::err("rate", format!("frame rate {r}"));
    }
    if src.describe().trim().is_empty() {
        return ConformanceFailure::err("describe", "an empty description");
    }
    let announced = src.frame_size();
    let mut report = SourceReport::default();
    let mut last: Option<(u64, f64)> = None;
    let mut size = announced;
    for _ in 0..max_frames {
        let next = catch_unwind(AssertUnwindSafe(|| src.next_frame()))
            .map_err(|_| ConformanceFailure { check: "no panic", detail: "next_frame panicked".into() })?;
        let frame = match next {
            Ok(Some(f)) => f,
            Ok(None) => {
                report.ended = true;
                break;
            }
            Err(e) => return ConformanceFailure::err("error", format!("after {} frames: {e}", report.frames)),
        };
        let dim = frame.image.dim();
        if dim.0 == 0 || dim.1 == 0 {
            return ConformanceFailure::err("size", format!("frame {} is {} x {}", frame.index, dim.0, dim.1));
        }
        if let Some(s) = size
            && s != dim
        {
            return ConformanceFailure::err(
                "size",
                format!("frame {} is {} x {}, not {} x {}", frame.index, dim.0, dim.1, s.0, s.1),
            );
        }
        size = Some(dim);
        if !frame.time_s.is_finite() {
            return ConformanceFailure::err("order", format!("frame {} at time {}", frame.index, frame.time_s));
        }
        if let Some((k, t)) = last {
            if frame.index <= k {
                return ConformanceFailure::err("order", format!("frame {} after frame {k}", frame.index));
            }
            if frame.time_s < t {
                return ConformanceFailure::err(
                    "order",
                    format!("frame {} at {} s after {t} s", frame.index, frame.time_s),
                );
            }
        }
        last = Some((frame.index, frame.time_s));
        report.frames += 1;
    }
    if report.ended {
        for _ in 0..2 {
            match catch_unwind(AssertUnwindSafe(|| src.next_frame())) {
                Ok(Ok(None)) => {}
                Ok(Ok(Some(f))) => return ConformanceFailure::err("end", format!("frame {} after the end", f.index)),
                Ok(Err(e)) => return ConformanceFailure::err("end", format!("an error after the end: {e}")),
                Err(_) => return ConformanceFailure::err("no panic", "next_frame panicked after the end"),
            }
        }
    }
    Ok(report)
}

/// What a passing [`robot`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotReport {
    /// Commands applied.
    pub commands: usize,
    /// The largest change of the bending under a hold (rad).
    pub hold_drift: f64,
}

fn finite_state(s: &RobotState) -> bool {
    [s.bending, s.axial_position, s.axial_sensitivity, s.compliance].iter().all(|v| v.is_finite())
        && s.compliance >= 0.0
}

/// Checks a robot with commands around its current bending, `dt` apart, within
/// `[min_bending, max_bending]`:
/// - **state**: every state is finite, the compliance not negative;
/// - **modes**: a command of every mode within the limits is taken;
/// - **hold**: a hold at the current bending (speed 0) leaves the bending where it is
///   (within `1e-6` rad over ten periods);
/// - **refusal**: a non-finite target or speed is refused with an error, never applied and
///   never a panic;
/// - no call panics.
pub fn robot(
    r: &mut dyn Robot,
    min_bending: f64,
    max_bending: f64,
    dt: f64,
) -> Result<RobotReport, ConformanceFailure> {
    if r.describe().trim().is_empty() {
        return ConformanceFailure::err("describe", "an empty description");
    }
    let mut report = RobotReport::default();
    let state = |r: &mut dyn Robot, when: &str| -> Result<RobotState, ConformanceFailure> {
        let s = catch_unwind(AssertUnwindSafe(|| r.state()))
            .map_err(|_| ConformanceFailure { check: "no panic", detail: format!("state panicked {when}") })?
            .map_err(|e| ConformanceFailure { check: "state", detail: format!("{when}: {e}") })?;
        if !finite_state(&s) {
            return ConformanceFailure::err("state", format!("{when}: {s}"));
        }
        Ok(s)
    };
    let apply = |r: &mut dyn Robot, c: Command| catch_unwind(AssertUnwindSafe(|| r.apply(&c, dt)));
    let s0 = state(r, "at the start")?;
    let mid = s0.bending.clamp(min_bending, max_bending);
    let modes =
        [ControlMode::Track, ControlMode::Hold, ControlMode::BackOff, ControlMode::ForceLimit, ControlMode::Fixed];
    for (k, mode) in modes.into_iter().enumerate() {
        let target = (mid + 0.01 * (k as f64 - 2.0)).clamp(min_bending, max_bending);
        match apply(r, Command { bending: target, speed: 0.2, mode }) {
            Ok(Ok(())) => report.commands += 1,
            Ok(Err(e)) => return ConformanceFailure::err("modes", format!("{mode} to {target} rad refused: {e}")),
            Err(_) => return ConformanceFailure::err("no panic", format!("apply panicked on {mode}")),
        }
        state(r, "after a command")?;
    }
    let here = state(r, "before a hold")?.bending;
    for _ in 0..10 {
        match apply(r, Command { bending: here, speed: 0.0, mode: ControlMode::Hold }) {
            Ok(Ok(())) => report.commands += 1,
            Ok(Err(e)) => return ConformanceFailure::err("hold", format!("a hold refused: {e}")),
            Err(_) => return ConformanceFailure::err("no panic", "apply panicked on a hold"),
        }
        let b = state(r, "during a hold")?.bending;
        report.hold_drift = report.hold_drift.max((b - here).abs());
    }
    if report.hold_drift > 1e-6 {
        return ConformanceFailure::err("hold", format!("the bending moved {} rad under a hold", report.hold_drift));
    }
    for (what, c) in [
        ("a NaN target", Command { bending: f64::NAN, speed: 0.1, mode: ControlMode::Track }),
        ("an infinite speed", Command { bending: here, speed: f64::INFINITY, mode: ControlMode::Track }),
    ] {
        match apply(r, c) {
            Ok(Err(_)) => {}
            Ok(Ok(())) => return ConformanceFailure::err("refusal", format!("{what} was applied")),
            Err(_) => return ConformanceFailure::err("no panic", format!("apply panicked on {what}")),
        }
        let after = state(r, &format!("after {what}"))?.bending;
        if (after - here).abs() > 1e-6 {
            return ConformanceFailure::err("refusal", format!("{what} moved the bending from {here} to {after}"));
        }
    }
    Ok(report)
}
