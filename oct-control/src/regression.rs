// Small dense linear algebra reads clearest with indices.
#![allow(clippy::needless_range_loop)]
//! Force -> contact-ratio regression (sec. 4.6.3, Table 4.3): a log fit, a cubic
//! polynomial and a network with 8 hidden neurons, on a seeded 70 / 15 / 15 split.

use crate::error::{Error, Result};

/// A fitted model `delta = f(force)`, force in N.
pub trait ForceModel {
    /// Predicted contact ratio for a force (N).
    fn predict(&self, force: f64) -> f64;
}

/// `delta = a + b ln(1 + F / F0)` with `F0` = 1 mN.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogFit {
    /// Intercept.
    pub a: f64,
    /// Slope on the log term.
    pub b: f64,
}

const F0: f64 = 1e-3;

impl ForceModel for LogFit {
    fn predict(&self, force: f64) -> f64 {
        self.a + self.b * (1.0 + force.max(0.0) / F0).ln()
    }
}

/// `delta = sum_k c_k (F / scale)^k`, k = 0..=3.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolynomialFit {
    /// Coefficients, constant first.
    pub coefficients: [f64; 4],
    /// Force scale (N).
    pub scale: f64,
}

impl ForceModel for PolynomialFit {
    fn predict(&self, force: f64) -> f64 {
        let x = force / self.scale;
        self.coefficients.iter().rev().fold(0.0, |acc, c| acc * x + c)
    }
}

/// A 1 - 8 - 1 network with tanh hidden units, on standardised input and output.
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkFit {
    w1: [f64; 8],
    b1: [f64; 8],
    w2: [f64; 8],
    b2: f64,
    x_mean: f64,
    x_std: f64,
    y_mean: f64,
    y_std: f64,
    /// Training epochs run before the best validation error.
    pub best_epoch: usize,
}

impl NetworkFit {
    fn forward_std(&self, x: f64) -> f64 {
        let mut y = self.b2;
        for k in 0..8 {
            y += self.w2[k] * (self.w1[k] * x + self.b1[k]).tanh();
        }
        y
    }
}

impl ForceModel for NetworkFit {
    fn predict(&self, force: f64) -> f64 {
        self.forward_std((force - self.x_mean) / self.x_std) * self.y_std + self.y_mean
    }
}

/// RMSE of one model on the training and test parts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitScore {
    /// RMSE on the 70 % training part (contact-ratio units).
    pub rmse_train: f64,
    /// RMSE on the 15 % test part.
    pub rmse_test: f64,
}

/// The three fits and their scores.
#[derive(Debug, Clone)]
pub struct RegressionReport {
    /// Samples in the training, validation and test parts.
    pub split: (usize, usize, usize),
    /// Log fit and its score.
    pub log: (LogFit, FitScore),
    /// Cubic fit and its score.
    pub polynomial: (PolynomialFit, FitScore),
    /// NN-8 fit and its score (validation part used for early stopping).
    pub network: (NetworkFit, FitScore),
}

fn rmse(model: &dyn ForceModel, x: &[f64], y: &[f64]) -> f64 {
    let s: f64 = x.iter().zip(y).map(|(&f, &d)| (model.predict(f) - d).powi(2)).sum();
    (s / x.len().max(1) as f64).sqrt()
}

/// Least squares with a design of `m <= 4` columns, by a column-pivoted Householder QR
/// (faer): the error grows with the design's condition number, not with its square as it
/// does through the normal equations.
fn least_squares(rows: &[[f64; 4]], m: usize, y: &[f64]) -> Result<[f64; 4]> {
    use faer::linalg::solvers::SolveLstsq;
    let singular =
        || Error::Fit { what: "least squares", reason: "the design is singular (too few distinct forces)".into() };
    let n = rows.len().min(y.len());
    if m == 0 || n < m {
        return Err(singular());
    }
    let a = faer::Mat::from_fn(n, m, |i, j| rows[i][j]);
    let b = faer::Mat::from_fn(n, 1, |i, _| y[i]);
    let qr = a.col_piv_qr();
    let r = qr.thin_R();
    let largest = r[(0, 0)].abs();
    if !(largest.is_finite() && largest > 0.0)
        || (0..m).any(|i| r[(i, i)].abs() <= largest * 1e-10 || r[(i, i)].is_nan())
    {
        return Err(singular());
    }
    let sol = qr.solve_lstsq(&b);
    let mut x = [0.0f64; 4];
    for (i, v) in x.iter_mut().enumerate().take(m) {
        *v = sol[(i, 0)];
    }
    if x.iter().any(|v| !v.is_finite()) {
        return Err(singular());
    }
    Ok(x)
}

fn fit_network(xt: &[f64], yt: &[f64], xv: &[f64], yv: &[f64], seed: u64) -> NetworkFit {
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let std = |v: &[f64], m: f64| (v.iter().map(|a| (a - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt().max(1e-12);
    let (xm, ym) = (mean(xt), mean(yt));
    let (xs, ys) = (std(xt, xm), std(yt, ym));
    let mut rng = oct_core::synth::rng::SplitMix64::new(seed ^ 0xA11CE);
    let mut net = NetworkFit {
        w1: [0.0; 8],
        b1: [0.0; 8],
        w2: [0.0; 8],
        b2: 0.0,
        x_mean: xm,
        x_std: xs,
        y_mean: ym,
        y_std: ys,
        best_epoch: 0,
    };
    for k in 0..8 {
        net.w1[k] = (rng.uniform() * 2.0 - 1.0) * 1.5;
        net.b1[k] = (rng.uniform() * 2.0 - 1.0) * 1.5;
        net.w2[k] = (rng.uniform() * 2.0 - 1.0) * (1.0 / 8f64).sqrt();
    }
    let x: Vec<f64> = xt.iter().map(|v| (v - xm) / xs).collect();
    let y: Vec<f64> = yt.iter().map(|v| (v - ym) / ys).collect();
    // Parameters flattened: w1, b1, w2, b2 (25).
    let mut m = [0.0f64; 25];
    let mut v = [0.0f64; 25];
    let (lr, b1c, b2c, eps) = (0.01, 0.9, 0.999, 1e-8);
    let mut best = net.clone();
    let mut best_val = rmse(&net, xv, yv);
    let mut since = 0;
    for epoch in 1..=6000 {
        let mut g = [0.0f64; 25];
        for (&xi, &yi) in x.iter().zip(&y) {
            let mut h = [0.0f64; 8];
            let mut out = net.b2;
            for k in 0..8 {
                h[k] = (net.w1[k] * xi + net.b1[k]).tanh();
                out += net.w2[k] * h[k];
            }
            let d = 2.0 * (out - yi) / x.len() as f64;
            for k in 0..8 {
                let dh = d * net.w2[k] * (1.0 - h[k] * h[k]);
                g[k] += dh * xi;
                g[8 + k] += dh;
                g[16 + k] += d * h[k];
            }
            g[24] += d;
        }
        let t = epoch as f64;
        for i in 0..25 {
            m[i] = b1c * m[i] + (1.0 - b1c) * g[i];
            v[i] = b2c * v[i] + (1.0 - b2c) * g[i] * g[i];
            let step = lr * (m[i] / (1.0 - b1c.powf(t))) / ((v[i] / (1.0 - b2c.powf(t))).sqrt() + eps);
            match i {
                0..8 => net.w1[i] -= step,
                8..16 => net.b1[i - 8] -= step,
                16..24 => net.w2[i - 16] -= step,
                _ => net.b2 -= step,
            }
        }
        if epoch % 10 == 0 {
            let val = rmse(&net, xv, yv);
            if val < best_val {
                best_val = val;
                best = net.clone();
                best.best_epoch = epoch;
                since = 0;
            } else {
                since += 10;
                if since >= 800 {
                    break;
                }
            }
        }
    }
    best
}

/// Fits the three models to (force in N, contact ratio) pairs on a seeded 70 / 15 / 15
/// split and scores them (Table 4.3's protocol). Needs at least 20 finite pairs.
pub fn regress(forces: &[f64], ratios: &[f64], seed: u64) -> Result<RegressionReport> {
    if forces.len() != ratios.len() {
        return Err(Error::Fit {
            what: "force regression",
            reason: format!("{} forces but {} ratios", forces.len(), ratios.len()),
        });
    }
    if forces.len() < 20 {
        return Err(Error::Fit {
            what: "force regression",
            reason: format!("needs at least 20 pairs, got {}", forces.len()),
        });
    }
    if let Some((i, _)) = forces.iter().zip(ratios).enumerate().find(|(_, (f, r))| !f.is_finite() || !r.is_finite()) {
        return Err(Error::Fit { what: "force regression", reason: format!("pair {i} is not finite") });
    }
    let mut idx: Vec<usize> = (0..forces.len()).collect();
    let mut rng = oct_core::synth::rng::SplitMix64::new(seed);
    for i in (1..idx.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        idx.swap(i, j);
    }
    let n = idx.len();
    let (ntr, nva) = (n * 70 / 100, n * 15 / 100);
    let pick =
        |r: std::ops::Range<usize>| -> (Vec<f64>, Vec<f64>) { idx[r].iter().map(|&i| (forces[i], ratios[i])).unzip() };
    let (xt, yt) = pick(0..ntr);
    let (xv, yv) = pick(ntr..ntr + nva);
    let (xs, ys) = pick(ntr + nva..n);

    let log_rows: Vec<[f64; 4]> = xt.iter().map(|&f| [1.0, (1.0 + f.max(0.0) / F0).ln(), 0.0, 0.0]).collect();
    let c = least_squares(&log_rows, 2, &yt)?;
    let log = LogFit { a: c[0], b: c[1] };
    let scale = xt.iter().fold(0.0f64, |a, f| a.max(f.abs())).max(1e-9);
    let poly_rows: Vec<[f64; 4]> = xt
        .iter()
        .map(|&f| {
            let x = f / scale;
            [1.0, x, x * x, x * x * x]
        })
        .collect();
    let coefficients = least_squares(&poly_rows, 4, &yt)?;
    let poly = PolynomialFit { coefficients, scale };
    let net = fit_network(&xt, &yt, &xv, &yv, seed);
    let score = |m: &dyn ForceModel| FitScore { rmse_train: rmse(m, &xt, &yt), rmse_test: rmse(m, &xs, &ys) };
    Ok(RegressionReport {
        split: (xt.len(), xv.len(), xs.len()),
        log: (log, score(&log)),
        polynomial: (poly, score(&poly)),
        network: (net.clone(), score(&net)),
    })
}
