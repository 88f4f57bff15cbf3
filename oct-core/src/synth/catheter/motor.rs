//! The rotation of the beam: a motor turning at a constant mean rate, and NURD as the
//! difference between the motor angle and the angle of the distal optics.
//!
//! With `omega0 = 2 pi f_A / n` (one turn per frame of `n` A-lines at A-line rate `f_A`),
//! the beam angle at time `t` is
//!
//! ```text
//! theta(t) = omega0 t + D(t) - phi_p(omega0 t) - phi_s(t)
//! ```
//!
//! - `D(t)`: random drift of the motor phase (synchronisation error, speed variation): its
//!   rate is an Ornstein-Uhlenbeck process with standard deviation `drift_std` (relative
//!   to `omega0`) and correlation time `drift_tau_s`, plus white jitter;
//! - `phi_p`: the periodic wind-up of the torque coil in a bent catheter, a function of the
//!   motor angle, `sum_k a_k sin(k theta + p_k)` (the within-frame stretch and shrink that
//!   repeats every turn);
//! - `phi_s(t)`: stick-slip. At random (rate `stick_rate` per turn) the distal tip sticks:
//!   its speed drops to `(1 - stick_depth) omega0` while the coil winds up, until the
//!   wind-up reaches `stick_windup_rad`; then it slips, turning at `(1 + slip_gain) omega0`
//!   until the wind-up is gone (slow, then a snap).
//!
//! The distal speed is kept above `0.05 omega0`, so `theta` is strictly increasing, as a
//! physical rotation is, and every warp it produces is invertible.

use crate::params::{Check, Checked};
use std::f64::consts::TAU;

use super::super::{Rng, in_range};
use crate::{Error, Result, WarpVector};

/// The parameters of the NURD part of the motor model (angles in radians).
#[derive(Debug, Clone, PartialEq)]
pub struct MotorNurd {
    /// Periodic wind-up harmonics `(k, amplitude rad, phase rad)` of the bent coil.
    pub periodic: Vec<(u32, f64, f64)>,
    /// Mean number of stick events per turn.
    pub stick_rate: f64,
    /// Relative speed drop of the distal tip while it sticks, in `[0, 0.95]`.
    pub stick_depth: f64,
    /// Wind-up (rad) at which a stick releases.
    pub stick_windup_rad: f64,
    /// Relative excess speed while slipping.
    pub slip_gain: f64,
    /// Standard deviation of the relative speed drift (OU process).
    pub drift_std: f64,
    /// Correlation time of the drift (s).
    pub drift_tau_s: f64,
    /// Standard deviation of the white per-A-line phase jitter (rad).
    pub jitter_rad: f64,
}

impl MotorNurd {
    /// No NURD: the beam turns uniformly.
    pub fn none() -> Self {
        Self {
            periodic: Vec::new(),
            stick_rate: 0.0,
            stick_depth: 0.0,
            stick_windup_rad: 0.0,
            slip_gain: 1.0,
            drift_std: 0.0,
            drift_tau_s: 0.05,
            jitter_rad: 0.0,
        }
    }

    /// Mild NURD: a few A-lines of periodic wind-up, rare small sticks, slow drift
    /// (magnitudes for 832 A-lines: about 3 - 6 A-lines of within-frame distortion).
    pub fn mild(rng: &mut Rng) -> Self {
        Self {
            periodic: periodic(rng, 0.006, 0.03),
            stick_rate: 0.15,
            stick_depth: 0.3,
            stick_windup_rad: 0.02,
            slip_gain: 1.5,
            drift_std: 0.002,
            drift_tau_s: 0.05,
            jitter_rad: 0.0002,
        }
    }

    /// Strong NURD: 10 - 25 A-lines of periodic wind-up, frequent deep sticks with snaps,
    /// fast drift.
    pub fn strong(rng: &mut Rng) -> Self {
        Self {
            periodic: periodic(rng, 0.05, 0.12),
            stick_rate: 0.6,
            stick_depth: 0.7,
            stick_windup_rad: 0.12,
            slip_gain: 3.0,
            drift_std: 0.008,
            drift_tau_s: 0.03,
            jitter_rad: 0.0008,
        }
    }

    /// Periodic NURD only: the wind-up harmonics of [`MotorNurd::strong`], with its drift
    /// and jitter but no sticks.
    pub fn periodic_only(rng: &mut Rng) -> Self {
        Self { stick_rate: 0.0, stick_depth: 0.0, stick_windup_rad: 0.0, slip_gain: 1.0, ..Self::strong(rng) }
    }

    /// Stick-slip NURD only: the sticks and snaps of [`MotorNurd::strong`], with its drift and
    /// jitter but no periodic wind-up.
    pub fn stick_slip(rng: &mut Rng) -> Self {
        Self { periodic: Vec::new(), ..Self::strong(rng) }
    }

    /// Checks the parameters.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(self.clone())
    }
}

impl Check for MotorNurd {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        let rng = in_range;
        let slope: f64 = self.periodic.iter().map(|&(k, a, _)| k as f64 * a.abs()).sum();
        for &(k, a, p) in &self.periodic {
            if !(1..=64).contains(&k) {
                return Err(Error::param("motor.periodic harmonic", k, "must be in 1..=64"));
            }
            rng("motor.periodic amplitude", a, -1.0, 1.0)?;
            rng("motor.periodic phase", p, -1e3, 1e3)?;
        }
        if slope >= 0.9 {
            return Err(Error::param(
                "motor.periodic",
                slope,
                "sum of k |a_k| must stay below 0.9 (the beam would turn backwards)",
            ));
        }
        rng("motor.stick_rate", self.stick_rate, 0.0, 20.0)?;
        rng("motor.stick_depth", self.stick_depth, 0.0, 0.95)?;
        rng("motor.stick_windup_rad", self.stick_windup_rad, 0.0, 1.0)?;
        rng("motor.slip_gain", self.slip_gain, 0.05, 50.0)?;
        rng("motor.drift_std", self.drift_std, 0.0, 0.5)?;
        rng("motor.drift_tau_s", self.drift_tau_s, 1e-5, 1e3)?;
        rng("motor.jitter_rad", self.jitter_rad, 0.0, 0.1)?;
        Ok(())
    }
}

fn periodic(rng: &mut Rng, lo: f64, hi: f64) -> Vec<(u32, f64, f64)> {
    let total = rng.range(lo, hi);
    (1..=3u32).map(|k| (k, total * rng.range(0.4, 1.0) / k as f64, rng.range(0.0, TAU))).collect()
}

/// The running motor: call [`Motor::angles`] once per frame, in order.
#[derive(Debug, Clone)]
pub(crate) struct Motor {
    nurd: MotorNurd,
    n: usize,
    dt: f64,
    omega0: f64,
    /// Motor phase drift `D` (rad) and its relative rate.
    drift: f64,
    drift_rate: f64,
    /// Stick-slip wind-up (rad) and state.
    windup: f64,
    state: Stick,
    /// A-lines acquired so far, and the last beam angle.
    count: u64,
    last: f64,
    rng: Rng,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Stick {
    Free,
    Stuck,
    Slipping,
}

impl Motor {
    pub fn new(nurd: MotorNurd, n_alines: usize, aline_rate_hz: f64, seed: u64) -> Self {
        let dt = 1.0 / aline_rate_hz;
        Self {
            nurd,
            n: n_alines,
            dt,
            omega0: TAU / (n_alines as f64 * dt),
            drift: 0.0,
            drift_rate: 0.0,
            windup: 0.0,
            state: Stick::Free,
            count: 0,
            last: f64::NEG_INFINITY,
            rng: Rng::new(seed),
        }
    }

    /// Beam angles (rad, unwrapped, nominal `2 pi (k n + i) / n`) and acquisition times (s)
    /// of the next frame's A-lines.
    pub fn angles(&mut self) -> (Vec<f64>, Vec<f64>) {
        let nu = &self.nurd;
        let mut theta = Vec::with_capacity(self.n);
        let mut times = Vec::with_capacity(self.n);
        let a = (-self.dt / nu.drift_tau_s).exp();
        let b = nu.drift_std * (1.0 - a * a).sqrt();
        let p_stick = nu.stick_rate / self.n as f64;
        for _ in 0..self.n {
            let t = self.count as f64 * self.dt;
            let motor = self.omega0 * t;
            let periodic: f64 = nu.periodic.iter().map(|&(k, amp, p)| amp * (k as f64 * motor + p).sin()).sum();
            let jitter = if nu.jitter_rad > 0.0 { nu.jitter_rad * self.rng.normal() } else { 0.0 };
            theta.push(motor + self.drift - periodic - self.windup + jitter);
            times.push(t);
            // Advance one A-line period.
            if nu.drift_std > 0.0 {
                self.drift_rate = a * self.drift_rate + b * self.rng.normal();
                self.drift += self.omega0 * self.dt * self.drift_rate;
            }
            let step = self.omega0 * self.dt;
            match self.state {
                Stick::Free => {
                    if p_stick > 0.0 && nu.stick_windup_rad > 0.0 && self.rng.uniform() < p_stick {
                        self.state = Stick::Stuck;
                    }
                }
                Stick::Stuck => {
                    self.windup += nu.stick_depth * step;
                    if self.windup >= nu.stick_windup_rad {
                        self.state = Stick::Slipping;
                    }
                }
                Stick::Slipping => {
                    self.windup -= nu.slip_gain * step;
                    if self.windup <= 0.0 {
                        self.windup = 0.0;
                        self.state = Stick::Free;
                    }
                }
            }
            self.count += 1;
        }
        // Keep the beam strictly turning forwards (jitter and periodic wind-up together).
        let min_step = 0.05 * self.omega0 * self.dt;
        for t in theta.iter_mut() {
            if *t < self.last + min_step {
                *t = self.last + min_step;
            }
            self.last = *t;
        }
        (theta, times)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn warp_amplitude(nurd: MotorNurd) -> f64 {
        let n = 832;
        let mut m = Motor::new(nurd, n, 50_000.0, 1);
        let mut worst: f64 = 0.0;
        for k in 0..20 {
            let (th, _) = m.angles();
            for (i, t) in th.iter().enumerate() {
                let nominal = TAU * (k * n + i) as f64 / n as f64;
                worst = worst.max(((t - nominal) * n as f64 / TAU).abs());
            }
        }
        worst
    }

    #[test]
    fn none_is_uniform_and_levels_are_ordered() {
        assert!(warp_amplitude(MotorNurd::none()) < 1e-6);
        let mild = warp_amplitude(MotorNurd::mild(&mut Rng::new(2)));
        let strong = warp_amplitude(MotorNurd::strong(&mut Rng::new(2)));
        assert!(mild > 0.5 && mild < strong, "mild {mild}, strong {strong}");
    }

    #[test]
    fn beam_turns_forwards() {
        let mut m = Motor::new(MotorNurd::strong(&mut Rng::new(5)), 512, 40_000.0, 3);
        let mut last = f64::NEG_INFINITY;
        for _ in 0..30 {
            let (th, _) = m.angles();
            for t in th {
                assert!(t > last);
                last = t;
            }
        }
    }

    #[test]
    fn refuses_a_backward_turning_coil() {
        let mut n = MotorNurd::none();
        n.periodic = vec![(3, 0.4, 0.0)];
        assert!(n.check().is_err());
        n.periodic = vec![(3, 0.1, 0.0)];
        assert!(n.check().is_ok());
    }
}

/// The warp of frame `k` against the true beam angles from its A-lines' unwrapped angles
/// `theta` (rad, nominal `2 pi (k n + i) / n`): `raw[i] = undistorted[(i + P[i]) mod n]`,
/// with whole turns of the mean taken out.
pub(crate) fn absolute_warp(theta: &[f64], k: usize) -> Result<WarpVector> {
    let n = theta.len();
    let nf = n as f64;
    let mut abs: Vec<f64> =
        theta.iter().enumerate().map(|(i, &t)| (t - TAU * (k * n + i) as f64 / nf) * nf / TAU).collect();
    let mean = abs.iter().sum::<f64>() / nf;
    let wrap = nf * (mean / nf).round();
    abs.iter_mut().for_each(|v| *v -= wrap);
    WarpVector::new(abs.iter().map(|&v| v as f32).collect())
}

/// The motor alone, for a renderer that draws its frames at the true beam angles: frame by
/// frame, the warp the motor's NURD puts on them (the convention of
/// [`super::CatheterFrame::warp_absolute`]). Apply it with [`crate::warp::apply`] to get the
/// raw frame the catheter would deliver.
///
/// ```
/// use oct_core::synth::{Rng, catheter::{MotorNurd, MotorWarps}};
/// let mut motor = MotorWarps::new(MotorNurd::mild(&mut Rng::new(3)), 256, 256.0 * 30.0, 7)?;
/// let w0 = motor.next_warp()?;
/// let w1 = motor.next_warp()?;
/// assert_eq!((w0.len(), w1.len()), (256, 256));
/// assert!(w1.as_slice().iter().zip(w0.as_slice()).any(|(a, b)| a != b));
/// # Ok::<(), oct_core::Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct MotorWarps {
    motor: Motor,
    frame: usize,
}

impl MotorWarps {
    /// A motor with `nurd` turning once per frame of `n_alines` A-lines acquired at
    /// `aline_rate_hz`; `seed` draws its drift, sticks and jitter.
    pub fn new(nurd: MotorNurd, n_alines: usize, aline_rate_hz: f64, seed: u64) -> Result<Self> {
        let nurd = nurd.check()?.into_inner();
        if n_alines < 2 {
            return Err(Error::param("n_alines", n_alines, "must be at least 2"));
        }
        if !(aline_rate_hz.is_finite() && aline_rate_hz > 0.0) {
            return Err(Error::param("aline_rate_hz", aline_rate_hz, "must be a positive rate (Hz)"));
        }
        Ok(Self { motor: Motor::new(nurd, n_alines, aline_rate_hz, seed), frame: 0 })
    }

    /// The warp of the next frame.
    pub fn next_warp(&mut self) -> Result<WarpVector> {
        let (theta, _) = self.motor.angles();
        let w = absolute_warp(&theta, self.frame)?;
        self.frame += 1;
        Ok(w)
    }
}
