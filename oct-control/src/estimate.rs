//! Tissue-motion and contact-stiffness estimation from the tactile feedback (not in the
//! thesis; docs/control.md, "Tracking controller").
//!
//! Everything is measured along the probe's axial direction `x` (`T^0[0]`):
//!
//! - `x_f`: the unloaded probe axis (the kinematic model's tip, [`RobotState::axial_position`]);
//! - `x_t`: the tissue's undeformed surface, moving;
//! - `s = x_t - x_f`: the *free gap*, axis to undeformed surface;
//! - `y`: the axis-to-surface distance the image shows: `r_s + d_m` apart, `r_s cos(pi delta)`
//!   in contact (the sheath of radius `r_s` indents the tissue over the contact arc).
//!
//! Apart, `y = s`. In contact the probe is pushed back by its compliance: `y = s + F C`,
//! with `C` the probe's axial compliance (m/N, eq. 4.1) and `F` the contact force. The
//! force follows the sheath-on-layer law of sec. 4.4.3 (`oct_robot_kinematics::contact`)
//! up to the tissue's unknown modulus: `F = kappa phi(delta)` with
//! `phi(delta) = 2 (1 - cos pi delta) sin pi delta` and the *contact scale*
//! `kappa = E l_c r_s^2 / d_p` (N). So every frame gives a linear measurement
//!
//! `z = x_f + y = x_t + C phi(delta) kappa`,
//!
//! from which [`TissueEstimator`], a Kalman filter on `[x_t, v_t, kappa]`, finds the tissue's
//! position and velocity (a constant-velocity model with white acceleration) and identifies
//! the contact stiffness `kappa` (a random walk whose variance grows in proportion to
//! `kappa^2`: the forgetting). Frames apart pin `x_t`, frames in contact at different
//! indentations pin `kappa`. The robot's own motion is subtracted through `x_f`, so `v_t` is
//! the tissue's velocity, not the probe's. Each measurement's noise is divided by the
//! square of the segmentation's confidence, so a doubtful frame moves the estimate less.
//! A frame that does not fit (normalised innovation above the gate) counts with its noise
//! scaled up (a Huber weight); when the next frame misses on the same side, or at once when
//! the miss is against the current motion (the tissue slowing down or turning back), it is
//! taken as a change of the tissue's velocity (a trapezoid's reversal): the velocity's
//! variance is raised before the update, so the filter follows within two or three frames
//! instead of the many a constant-velocity model needs.

use oct_core::params::{Check, Checked};
use std::f64::consts::PI;

use crate::error::{Result, param};
use crate::robot::{RobotState, tissue_offset};
use crate::tactile::TactileEstimate;

/// Settings of [`TissueEstimator`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorParams {
    /// Sheath radius `r_s` (m).
    pub sheath_radius: f64,
    /// Imaging range beyond the sheath `H` (m): a tissue not seen is farther than this.
    pub field_of_view: f64,
    /// Spectral density of the tissue's acceleration (m^2/s^3).
    pub accel_noise: f64,
    /// Random-walk density of the contact scale, relative (1/s): the forgetting of the
    /// stiffness (the variance of `kappa` grows by `scale_noise kappa^2 dt`).
    pub scale_noise: f64,
    /// Noise of a measured gap (m) apart from the tissue.
    pub distance_noise: f64,
    /// Noise of a measured contact ratio (dimensionless).
    pub ratio_noise: f64,
    /// Smallest noise of a surface position measured in contact (m): a segmentation cannot
    /// tell contact from a gap thinner than the sheath reflection's tail.
    pub contact_noise: f64,
    /// Normalised innovation squared above which a frame is taken as a velocity change.
    pub maneuver_gate: f64,
    /// Tissue speed (m/s) above which a miss against the motion is taken as a reversal at
    /// once, without waiting for a second frame.
    pub reversal_speed: f64,
    /// Smallest contact scale `kappa` (N).
    pub min_scale: f64,
    /// Contact scale `kappa` before any contact (N); its prior standard deviation is as
    /// large.
    pub initial_scale: f64,
    /// Time from a B-scan to the controller call that receives it (s): the estimator pairs
    /// each measurement with the probe position at the image time.
    pub latency: f64,
}

impl EstimatorParams {
    /// The simulated STRAS-like probe (1.75 mm sheath radius, 4 mm range) with one frame
    /// of `latency`.
    pub fn stras(latency: f64) -> Self {
        Self {
            sheath_radius: oct_robot_kinematics::contact::SHEATH_RADIUS,
            field_of_view: oct_robot_kinematics::contact::SHEATH_FIELD_OF_VIEW,
            accel_noise: 5e-4,
            scale_noise: 0.05,
            distance_noise: 40e-6,
            ratio_noise: 0.03,
            contact_noise: 150e-6,
            maneuver_gate: 9.0,
            reversal_speed: 2e-3,
            min_scale: 0.01,
            initial_scale: 0.3,
            latency,
        }
    }

    /// Checks the settings.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }
}

impl Check for EstimatorParams {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        param("sheath_radius", self.sheath_radius, self.sheath_radius > 0.0, "must be positive (m)")?;
        param("field_of_view", self.field_of_view, self.field_of_view > 0.0, "must be positive (m)")?;
        param("accel_noise", self.accel_noise, self.accel_noise > 0.0, "must be positive (m^2/s^3)")?;
        param("scale_noise", self.scale_noise, self.scale_noise >= 0.0, "must be >= 0 (1/s)")?;
        param("distance_noise", self.distance_noise, self.distance_noise > 0.0, "must be positive (m)")?;
        param("ratio_noise", self.ratio_noise, self.ratio_noise > 0.0, "must be positive")?;
        param("contact_noise", self.contact_noise, self.contact_noise > 0.0, "must be positive (m)")?;
        param("maneuver_gate", self.maneuver_gate, self.maneuver_gate > 0.0, "must be positive")?;
        param("reversal_speed", self.reversal_speed, self.reversal_speed >= 0.0, "must be >= 0 (m/s)")?;
        param("min_scale", self.min_scale, self.min_scale > 0.0, "must be positive (N)")?;
        param("initial_scale", self.initial_scale, self.initial_scale >= self.min_scale, "must be >= min_scale (N)")?;
        param("latency", self.latency, (0.0..=1.0).contains(&self.latency), "must be in [0, 1] s")?;
        Ok(())
    }
}

/// What the estimator knows after a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TissueEstimate {
    /// Tissue surface position `x_t` now (m, in the robot's axial coordinate), predicted
    /// over the latency.
    pub position: f64,
    /// Tissue velocity `v_t` (m/s, + = away from the probe).
    pub velocity: f64,
    /// Free gap `s = x_t - x_f` now (m).
    pub free_gap: f64,
    /// Contact scale `kappa = E l_c r_s^2 / d_p` (N): the force is `kappa phi(delta)`.
    pub contact_scale: f64,
    /// Standard deviation of `kappa` (N).
    pub contact_scale_std: f64,
    /// Contact force `kappa phi(delta)` (N) at the image time.
    pub force: f64,
    /// Standard deviation of `x_t` (m).
    pub position_std: f64,
    /// Whether the last frame updated the estimate (false: coasting on the prediction).
    pub updated: bool,
    /// Whether the last frame was taken as a change of the tissue's velocity.
    pub maneuver: bool,
}

/// The Kalman filter on `[x_t, v_t, kappa]` (module docs).
#[derive(Debug, Clone)]
pub struct TissueEstimator {
    params: Checked<EstimatorParams>,
    x: [f64; 3],
    p: [[f64; 3]; 3],
    initialised: bool,
    outlier: Option<f64>,
    clock: f64,
    history: Vec<(f64, f64)>,
    last: Option<TissueEstimate>,
}

impl TissueEstimator {
    /// An estimator with checked settings.
    pub fn new(params: EstimatorParams) -> Result<Self> {
        let params = params.check()?;
        Ok(Self {
            params,
            x: [0.0, 0.0, params.initial_scale],
            p: [[0.0; 3]; 3],
            initialised: false,
            outlier: None,
            clock: 0.0,
            history: Vec::new(),
            last: None,
        })
    }

    /// The settings.
    pub fn params(&self) -> &EstimatorParams {
        &self.params
    }

    /// The last estimate, `None` before the tissue was first seen.
    pub fn estimate(&self) -> Option<&TissueEstimate> {
        self.last.as_ref()
    }

    /// Forgets everything.
    pub fn reset(&mut self) {
        *self = Self::new(self.params.into_inner()).expect("checked at construction");
    }

    /// Probe axis position at time `t` from the history (linear between calls).
    fn probe_at(&self, t: f64) -> f64 {
        let h = &self.history;
        match h.iter().position(|&(ti, _)| ti >= t) {
            Some(0) => h[0].1,
            Some(k) => {
                let (t0, x0) = h[k - 1];
                let (t1, x1) = h[k];
                if t1 - t0 <= 0.0 { x1 } else { x0 + (x1 - x0) * (t - t0) / (t1 - t0) }
            }
            None => h.last().map_or(0.0, |&(_, x)| x),
        }
    }

    /// Adds one frame: `tactile` (taken `latency` ago), the robot now, and the control
    /// period `dt` (s). Inputs are checked by the controller that owns the estimator.
    pub fn update(&mut self, tactile: &TactileEstimate, robot: &RobotState, dt: f64) -> Option<TissueEstimate> {
        let p = self.params;
        let r = p.sheath_radius;
        self.clock += dt;
        self.history.push((self.clock, robot.axial_position));
        let keep = self.clock - p.latency - 2.0 * dt;
        let drop = self.history.iter().take_while(|&&(t, _)| t < keep).count();
        if drop > 0 && self.history.len() > 2 {
            self.history.drain(..drop.min(self.history.len() - 2));
        }
        let x_f_img = self.probe_at(self.clock - p.latency);
        let conf = tactile.confidence.clamp(0.05, 1.0);
        let c = robot.compliance;
        // What the image shows: z = x_f + y = x_t + C phi(delta) kappa.
        let seen = tactile.perception_ok && tactile.tissue_found && tactile.distance_ratio < 1.0;
        let phi_now = if seen { contact_phi(tactile.contact_ratio) } else { 0.0 };
        let measurement = if seen {
            if tactile.contact_ratio > 0.0 {
                let a = PI * tactile.contact_ratio.min(0.5);
                // The ratio's noise moves both y and the force term.
                let dz = r * PI * a.sin() + c * self.x[2] * contact_phi_slope(tactile.contact_ratio);
                let sigma = (dz * p.ratio_noise).hypot(p.contact_noise);
                Some((x_f_img + tissue_offset(tactile, r, p.field_of_view), sigma / conf, [1.0, 0.0, c * phi_now]))
            } else {
                let y = tissue_offset(tactile, r, p.field_of_view);
                Some((x_f_img + y, p.distance_noise / conf, [1.0, 0.0, 0.0]))
            }
        } else {
            None
        };
        if !self.initialised {
            let (z, sigma, h) = measurement?;
            let k = self.x[2];
            self.x = [z - h[2] * k, 0.0, k];
            let v0 = 0.02f64; // m/s: the tissue's speed is unknown at first sight
            let sk = p.initial_scale;
            self.p = [
                [sigma * sigma + (h[2] * sk).powi(2), 0.0, -h[2] * sk * sk],
                [0.0, v0 * v0, 0.0],
                [-h[2] * sk * sk, 0.0, sk * sk],
            ];
            self.initialised = true;
            return Some(self.publish(robot, phi_now, true, false));
        }
        self.predict(dt);
        let mut maneuver = false;
        let mut updated = false;
        let out_of_view = tactile.perception_ok && !seen;
        let obs = match measurement {
            Some(m) => Some(m),
            // Fine images without tissue: it is at least `r + H` away.
            None if out_of_view && self.x[0] - x_f_img < r + p.field_of_view => {
                Some((x_f_img + r + p.field_of_view, 4.0 * p.distance_noise, [1.0, 0.0, 0.0]))
            }
            None => None,
        };
        if let Some((z, sigma, hj)) = obs {
            let pred = hj[0] * self.x[0] + hj[2] * self.x[2];
            let nu = z - pred;
            let rr = sigma * sigma;
            let s_cov = quad(&self.p, &hj) + rr;
            let mut rr = rr;
            if nu * nu / s_cov > p.maneuver_gate && seen {
                // A miss against the current motion (the tissue slowing down or turning
                // back) is taken at once; any other needs a second frame on the same side.
                let decelerating = self.x[1].abs() > p.reversal_speed && nu * self.x[1] < 0.0;
                if decelerating || self.outlier.is_some_and(|prev| prev * nu > 0.0) {
                    // A velocity change: open the velocity's variance so the update moves it.
                    let jump = nu / dt.max(1e-3);
                    self.p[1][1] += jump * jump;
                    maneuver = true;
                    self.outlier = None;
                } else {
                    // One frame off: a segmentation outlier until the next frame agrees.
                    // It still counts, with its noise scaled to the innovation (Huber).
                    rr *= (nu * nu / s_cov) / p.maneuver_gate;
                    self.outlier = Some(nu);
                }
            } else {
                self.outlier = None;
            }
            self.correct(nu, &hj, rr);
            updated = true;
        }
        self.x[2] = self.x[2].max(p.min_scale);
        Some(self.publish(robot, phi_now, updated, maneuver))
    }

    fn predict(&mut self, dt: f64) {
        let q = self.params.accel_noise;
        let qg = self.params.scale_noise * dt;
        self.x[0] += self.x[1] * dt;
        // P = F P F' + Q with F = [[1, dt, 0], [0, 1, 0], [0, 0, 1]].
        let p = self.p;
        let mut n = p;
        n[0][0] = p[0][0] + dt * (p[1][0] + p[0][1]) + dt * dt * p[1][1];
        n[0][1] = p[0][1] + dt * p[1][1];
        n[1][0] = n[0][1];
        n[0][2] = p[0][2] + dt * p[1][2];
        n[2][0] = n[0][2];
        n[0][0] += q * dt * dt * dt / 3.0;
        n[0][1] += q * dt * dt / 2.0;
        n[1][0] += q * dt * dt / 2.0;
        n[1][1] += q * dt;
        n[2][2] += qg * self.x[2].powi(2);
        self.p = n;
    }

    // 3 x 3 products written out by index read like the formulas.
    #[allow(clippy::needless_range_loop)]
    fn correct(&mut self, nu: f64, h: &[f64; 3], rr: f64) {
        let ph: [f64; 3] = std::array::from_fn(|i| (0..3).map(|j| self.p[i][j] * h[j]).sum());
        let s = (0..3).map(|i| h[i] * ph[i]).sum::<f64>() + rr;
        let k: [f64; 3] = std::array::from_fn(|i| ph[i] / s);
        for (i, ki) in k.iter().enumerate() {
            self.x[i] += ki * nu;
        }
        // Joseph form keeps P symmetric and positive: (I - K H) P (I - K H)' + K R K'.
        let mut a = [[0.0; 3]; 3];
        for (i, row) in a.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = if i == j { 1.0 } else { 0.0 } - k[i] * h[j];
            }
        }
        let mut ap = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                ap[i][j] = (0..3).map(|l| a[i][l] * self.p[l][j]).sum();
            }
        }
        for i in 0..3 {
            for j in 0..3 {
                self.p[i][j] = (0..3).map(|l| ap[i][l] * a[j][l]).sum::<f64>() + k[i] * k[j] * rr;
            }
        }
    }

    fn publish(&mut self, robot: &RobotState, phi: f64, updated: bool, maneuver: bool) -> TissueEstimate {
        let position = self.x[0] + self.x[1] * self.params.latency;
        let est = TissueEstimate {
            position,
            velocity: self.x[1],
            free_gap: position - robot.axial_position,
            contact_scale: self.x[2],
            contact_scale_std: self.p[2][2].max(0.0).sqrt(),
            force: self.x[2] * phi,
            position_std: self.p[0][0].max(0.0).sqrt(),
            updated,
            maneuver,
        };
        self.last = Some(est);
        est
    }
}

/// `phi(delta) = 2 (1 - cos pi delta) sin pi delta`: the force of the sec. 4.4.3 contact law
/// per unit contact scale, for a contact ratio `delta` (0 apart; capped at 0.5).
pub fn contact_phi(delta: f64) -> f64 {
    let a = PI * delta.clamp(0.0, 0.5);
    2.0 * (1.0 - a.cos()) * a.sin()
}

/// `d phi / d delta`.
fn contact_phi_slope(delta: f64) -> f64 {
    let a = PI * delta.clamp(0.0, 0.5);
    PI * 2.0 * (a.sin() * a.sin() + (1.0 - a.cos()) * a.cos())
}

/// The contact ratio whose force is `force` at contact scale `kappa` (N): the inverse of
/// [`contact_phi`] on `[0, 0.5]` (bisection).
pub fn ratio_for_force(force: f64, kappa: f64) -> f64 {
    let want = force / kappa.max(f64::MIN_POSITIVE);
    if want.is_nan() || want <= 0.0 {
        return 0.0;
    }
    if want >= contact_phi(0.5) {
        return 0.5;
    }
    let (mut lo, mut hi) = (0.0f64, 0.5f64);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if contact_phi(mid) < want { lo = mid } else { hi = mid }
    }
    0.5 * (lo + hi)
}

fn quad(p: &[[f64; 3]; 3], h: &[f64; 3]) -> f64 {
    (0..3).map(|i| (0..3).map(|j| h[i] * p[i][j] * h[j]).sum::<f64>()).sum()
}
