//! The two networks (sec. 2.4.1, 2.4.2) in Burn. Tensors are `[batch, channel, a_line, x]`
//! (the axis order of `docs/architecture.md`), where `x` is the correlation window (branch A) or depth (B).
//!
//! ```text
//! branch A   M (1 x L x w), L = A-lines with circular seam padding
//!   sub-branch 1: Cbr (5,3) -> Cbr (5,3) -> Cbr (3,3), A-line stride 1 -> 1x1 logits over w
//!                 -> soft-argmax over the window axis                  -> P' (L)
//!   sub-branch 2: Cbr (4,3) s(2,1) -> Cbr (4,3) s(2,1) (channels x3) -> Cbr (3,3)
//!                 -> 1x1 to 4 logits rows per segment of 4 A-lines -> reshape to L x w
//!                 -> soft-argmax                                        -> P'' (L)
//!   [P', P''] -> (3,1) convolution                                      -> P̄ (L)
//! branch B   [F̃_k rolled by the prior, F̂_{k-1}, F_0] sheath crops (3 x L x D)
//!   shared features: Cbr (3,3) -> Cbr (3,3) per image (f channels)
//!   cost volumes: mean_c f_new[i] f_ref[i + d], mean_c f_new[i] f_prev[i + d], |d| <= R
//!   (1,D) Cbr collapses depth -> encoder Cbr (5,1), Cbr (5,1) s2, Cbr (5,1) s2
//!   decoder: up x2 + skip + Cbr (3,1), twice; at each of the 3 scales a 1x1 conv to
//!   2R+1 logits, average pooling over the A-lines, soft-argmax -> r''', r'', r'
//!   fully connected 3 -> 1                                              -> Δr
//! ```
//!
//! Both heads end in a soft-argmax over explicit shift hypotheses instead of a free
//! regression: the output is a sub-pixel shift inside the searched range by construction,
//! which is what lets the small networks here train on a CPU in an hour (the thesis'
//! free-regression heads needed 48 GPU hours). The estimate is the local soft-argmax
//! (the softmax over the entries within [`LOCAL_RADIUS`] of the peak); training also
//! supervises the global one, whose gradient reaches a peak in the wrong place.

use burn::module::Param;
use burn::nn::conv::Conv2d;
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use oct_core::params::{Check, Checked};
use serde::{Deserialize, Serialize};

use super::blocks::{cbr, linear_conv, local_soft_argmax, soft_argmax, up2_alines};
use oct_nn::Cbr;

/// Half-width (entries) of the local soft-argmax of every head.
pub const LOCAL_RADIUS: f32 = 3.0;
use crate::{Error, Result};

/// Size of branch A.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct WarpNetConfig {
    /// Correlation window `w` the network reads (must equal the correlator's).
    pub window: usize,
    /// A-lines copied circularly from the other end on each side (a multiple of 4).
    pub seam_pad: usize,
    /// Channels of sub-branch 1.
    pub width1: usize,
    /// Channels of the first layer of sub-branch 2 (the second has three times as many).
    pub width2: usize,
}

impl Default for WarpNetConfig {
    fn default() -> Self {
        Self { window: 64, seam_pad: 16, width1: 8, width2: 4 }
    }
}

impl WarpNetConfig {
    /// Checks the sizes.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }

    /// A freshly initialised network (He initialisation; the final 3x1 convolution starts
    /// as the mean of the two sub-branches), every parameter drawn at once
    /// ([`oct_nn::initialise`]).
    pub fn init(&self, device: &Device) -> Result<WarpNet> {
        self.check()?;
        Ok(oct_nn::initialise(device, None, || self.layers(device)))
    }

    /// The network of seed `seed`: the same weights for the same seed and device kind,
    /// whatever other threads initialise meanwhile ([`oct_nn::initialise`]). The device's
    /// generator is left seeded.
    pub fn init_seeded(&self, device: &Device, seed: u64) -> Result<WarpNet> {
        self.check()?;
        Ok(oct_nn::initialise(device, Some(seed), || self.layers(device)))
    }

    /// The layers with their parameters not yet drawn, for a record to fill (loading a
    /// model folder draws nothing from the device's generator).
    pub(crate) fn skeleton(&self, device: &Device) -> Result<WarpNet> {
        self.check()?;
        Ok(self.layers(device))
    }

    fn layers(&self, device: &Device) -> WarpNet {
        let (c1, c2) = (self.width1, self.width2);
        let mut fuse = linear_conv(2, 1, [3, 1], device);
        let mut w = vec![0.0f32; 6];
        w[1] = 0.5;
        w[4] = 0.5;
        fuse.weight = Param::from_tensor(Tensor::<4>::from_data(TensorData::new(w, [1, 2, 3, 1]), device));
        fuse.bias = Some(Param::from_tensor(Tensor::zeros([1], device)));
        WarpNet {
            s1: vec![
                cbr(1, c1, [5, 3], [1, 1], false, device),
                cbr(c1, c1, [5, 3], [1, 1], false, device),
                cbr(c1, c1, [3, 3], [1, 1], false, device),
            ],
            head1: linear_conv(c1, 1, [1, 1], device),
            s2: vec![
                cbr(1, c2, [4, 3], [2, 1], false, device),
                cbr(c2, 3 * c2, [4, 3], [2, 1], false, device),
                cbr(3 * c2, 3 * c2, [3, 3], [1, 1], false, device),
            ],
            head2: linear_conv(3 * c2, 4, [1, 1], device),
            fuse,
            window: self.window,
        }
    }
}

impl Check for WarpNetConfig {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        if !(4..=256).contains(&self.window) {
            return Err(Error::param("window", self.window, "the network reads windows of 4 to 256 shifts"));
        }
        if !self.seam_pad.is_multiple_of(4) || self.seam_pad > 128 {
            return Err(Error::param("seam_pad", self.seam_pad, "a multiple of 4, at most 128"));
        }
        for (n, v) in [("width1", self.width1), ("width2", self.width2)] {
            if !(1..=128).contains(&v) {
                return Err(Error::param(n, v, "1 to 128 channels"));
            }
        }
        Ok(())
    }
}

/// Branch A: correlation matrix -> relative warp (see the module docs).
#[derive(Module, Debug)]
pub struct WarpNet {
    s1: Vec<Cbr>,
    head1: Conv2d,
    s2: Vec<Cbr>,
    head2: Conv2d,
    fuse: Conv2d,
    window: usize,
}

/// What branch A returns, each `[B, L]` in A-line pixels (padding rows included).
#[derive(Debug, Clone)]
pub struct WarpNetOutput {
    /// The fused estimate `P̄`.
    pub warp: Tensor<2>,
    /// Sub-branch 1 (stride 1) `P'`.
    pub sub1: Tensor<2>,
    /// Sub-branch 2 (stride 2, per-segment paths) `P''`.
    pub sub2: Tensor<2>,
    /// Global soft-argmax of both sub-branches (training only: it carries the gradient that
    /// moves a misplaced peak, which the local one cannot see).
    pub global: [Tensor<2>; 2],
    /// Per-row scores over the window `[B, L, w]`: the mean of both sub-branches' log-softmax
    /// (the learned costs a continuity-aware path search runs on).
    pub scores: Tensor<3>,
}

impl WarpNet {
    /// `m [B, 1, L, w]` with `L` a multiple of 4 -> estimates for all `L` rows.
    pub fn forward(&self, m: Tensor<4>) -> WarpNetOutput {
        let [b, _, l, w] = m.dims();
        let centre = (w / 2) as f32;
        let mut x = m.clone();
        for c in &self.s1 {
            x = c.forward(x);
        }
        let logits1 = self.head1.forward(x); // [B,1,L,w]
        let ls1 = burn::tensor::activation::log_softmax(logits1.clone(), 3);
        let g1 = soft_argmax(logits1.clone(), 3, centre);
        let p1 = local_soft_argmax(logits1, 3, centre, LOCAL_RADIUS); // [B,1,L,1]
        let mut y = m;
        for c in &self.s2 {
            y = c.forward(y);
        }
        let seg = self.head2.forward(y); // [B,4,L/4,w]: row 4s + k of segment s in channel k
        let seg = seg.swap_dims(1, 2).reshape([b, 1, l, w]);
        let ls2 = burn::tensor::activation::log_softmax(seg.clone(), 3);
        let g2 = soft_argmax(seg.clone(), 3, centre);
        let p2 = local_soft_argmax(seg, 3, centre, LOCAL_RADIUS);
        let both = Tensor::cat(vec![p1.clone(), p2.clone()], 1); // [B,2,L,1]
        let p = self.fuse.forward(both);
        WarpNetOutput {
            warp: p.reshape([b, l]),
            sub1: p1.reshape([b, l]),
            sub2: p2.reshape([b, l]),
            global: [g1.reshape([b, l]), g2.reshape([b, l])],
            scores: ((ls1 + ls2) * 0.5).reshape([b, l, w]),
        }
    }

    /// Parameter counts per part: `sub-branch 1`, `sub-branch 2`, `fusion` (BatchNorm running
    /// statistics excluded).
    pub fn param_counts(&self) -> Vec<(&'static str, usize)> {
        vec![
            ("sub-branch 1", self.s1.iter().map(|c| c.num_params()).sum::<usize>() + self.head1.num_params()),
            ("sub-branch 2", self.s2.iter().map(|c| c.num_params()).sum::<usize>() + self.head2.num_params()),
            ("fusion", self.fuse.num_params()),
        ]
    }

    /// The window the network was built for.
    pub fn window(&self) -> usize {
        self.window
    }

    /// The same network with BatchNorm folded into the convolutions (inference only; not
    /// for training or saving).
    pub fn folded(&self) -> Self {
        Self {
            s1: self.s1.iter().map(Cbr::folded).collect(),
            head1: self.head1.clone(),
            s2: self.s2.iter().map(Cbr::folded).collect(),
            head2: self.head2.clone(),
            fuse: self.fuse.clone(),
            window: self.window,
        }
    }
}

/// Size of branch B.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RotationNetConfig {
    /// Fraction of the depth range, from the probe, cropped as the sheath region (the thesis:
    /// 0.2 of the polar image).
    pub crop_fraction: f32,
    /// Depth rows the crop is area-resampled to.
    pub crop_rows: usize,
    /// Residual rotations `-R..=R` (A-line pixels) the cost volumes test.
    pub radius: usize,
    /// A-lines copied circularly on each side (a multiple of 4, at least `radius`).
    pub seam_pad: usize,
    /// Channels of the shared feature layers.
    pub features: usize,
    /// Channels of the encoder's first level (the others: x4/3, x2).
    pub width: usize,
}

impl Default for RotationNetConfig {
    fn default() -> Self {
        Self { crop_fraction: 0.25, crop_rows: 8, radius: 8, seam_pad: 16, features: 8, width: 24 }
    }
}

impl RotationNetConfig {
    /// Number of shift hypotheses `2R + 1`.
    pub fn hypotheses(&self) -> usize {
        2 * self.radius + 1
    }

    /// Checks the sizes.
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(*self)
    }

    /// A freshly initialised network (He initialisation; the fully connected layer starts as
    /// the mean of the three scales), every parameter drawn at once
    /// ([`oct_nn::initialise`]).
    pub fn init(&self, device: &Device) -> Result<RotationNet> {
        self.check()?;
        Ok(oct_nn::initialise(device, None, || self.layers(device)))
    }

    /// The network of seed `seed`, as [`WarpNetConfig::init_seeded`].
    pub fn init_seeded(&self, device: &Device, seed: u64) -> Result<RotationNet> {
        self.check()?;
        Ok(oct_nn::initialise(device, Some(seed), || self.layers(device)))
    }

    /// The layers with their parameters not yet drawn, for a record to fill (loading a
    /// model folder draws nothing from the device's generator).
    pub(crate) fn skeleton(&self, device: &Device) -> Result<RotationNet> {
        self.check()?;
        Ok(self.layers(device))
    }

    fn layers(&self, device: &Device) -> RotationNet {
        let (f, w1) = (self.features, self.width);
        let (w2, w3) = (w1 * 4 / 3, w1 * 2);
        let h = self.hypotheses();
        let mut fc = LinearConfig::new(3, 1).init(device);
        fc.weight = Param::from_tensor(Tensor::<2>::from_data(TensorData::new(vec![1.0f32 / 3.0; 3], [3, 1]), device));
        fc.bias = Some(Param::from_tensor(Tensor::zeros([1], device)));
        RotationNet {
            feat: vec![cbr(1, f, [3, 3], [1, 1], false, device), cbr(f, f, [3, 3], [1, 1], false, device)],
            collapse: cbr(2 * h, w1, [1, self.crop_rows], [1, 1], true, device),
            e1: cbr(w1, w1, [5, 1], [1, 1], false, device),
            e2: cbr(w1, w2, [5, 1], [2, 1], false, device),
            e3: cbr(w2, w3, [5, 1], [2, 1], false, device),
            d2: cbr(w3 + w2, w2, [3, 1], [1, 1], false, device),
            d1: cbr(w2 + w1, w1, [3, 1], [1, 1], false, device),
            head3: linear_conv(w3, h, [1, 1], device),
            head2: linear_conv(w2, h, [1, 1], device),
            head1: linear_conv(w1, h, [1, 1], device),
            fc,
            radius: self.radius,
        }
    }
}

impl Check for RotationNetConfig {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        if !(self.crop_fraction.is_finite() && self.crop_fraction > 0.0 && self.crop_fraction <= 1.0) {
            return Err(Error::param("crop_fraction", self.crop_fraction, "in (0, 1]"));
        }
        if !(2..=256).contains(&self.crop_rows) {
            return Err(Error::param("crop_rows", self.crop_rows, "2 to 256 rows"));
        }
        if !(1..=64).contains(&self.radius) {
            return Err(Error::param("radius", self.radius, "1 to 64 A-lines"));
        }
        if !self.seam_pad.is_multiple_of(4) || self.seam_pad < self.radius || self.seam_pad > 128 {
            return Err(Error::param("seam_pad", self.seam_pad, "a multiple of 4 in radius..=128"));
        }
        for (n, v) in [("features", self.features), ("width", self.width)] {
            if !(1..=128).contains(&v) {
                return Err(Error::param(n, v, "1 to 128 channels"));
            }
        }
        Ok(())
    }
}

/// Branch B: sheath crops -> residual group rotation (see the module docs).
#[derive(Module, Debug)]
pub struct RotationNet {
    feat: Vec<Cbr>,
    collapse: Cbr,
    e1: Cbr,
    e2: Cbr,
    e3: Cbr,
    d2: Cbr,
    d1: Cbr,
    head3: Conv2d,
    head2: Conv2d,
    head1: Conv2d,
    fc: Linear,
    radius: usize,
}

/// What branch B returns, each `[B]` in A-line pixels.
#[derive(Debug, Clone)]
pub struct RotationNetOutput {
    /// The final estimate `Δr` (fully connected layer over the three scales).
    pub rotation: Tensor<1>,
    /// Per-scale estimates, finest first (`r'''`, `r''`, `r'`).
    pub scales: [Tensor<1>; 3],
    /// The same scales by global soft-argmax (training only).
    pub global: [Tensor<1>; 3],
}

/// `x` shifted along the A-line axis: `out[i] = x[(i + d) mod L]`.
fn roll_alines(x: Tensor<4>, d: isize) -> Tensor<4> {
    let [b, c, l, w] = x.dims();
    let s = d.rem_euclid(l as isize) as usize;
    if s == 0 {
        return x;
    }
    Tensor::cat(vec![x.clone().slice([0..b, 0..c, s..l, 0..w]), x.slice([0..b, 0..c, 0..s, 0..w])], 2)
}

impl RotationNet {
    /// `x [B, 3, L, D]` (newest rolled by the prior, previous corrected, reference; `L` a
    /// multiple of 4) and the padding `pad` on each side of the `n` real A-lines.
    pub fn forward(&self, x: Tensor<4>, pad: usize, n: usize) -> RotationNetOutput {
        let [b, _, l, d] = x.dims();
        let mut f = x.reshape([b * 3, 1, l, d]);
        for c in &self.feat {
            f = c.forward(f);
        }
        let fc = f.dims()[1];
        let f = f.reshape([b, 3, fc, l, d]);
        let part = |k: usize| f.clone().slice([0..b, k..k + 1, 0..fc, 0..l, 0..d]).reshape([b, fc, l, d]);
        let (newest, prev, reference) = (part(0), part(1), part(2));
        let r = self.radius as isize;
        let mut costs = Vec::with_capacity(2 * (2 * r as usize + 1));
        for other in [&reference, &prev] {
            for s in -r..=r {
                costs.push((newest.clone() * roll_alines(other.clone(), s)).mean_dim(1));
            }
        }
        let cost = Tensor::cat(costs, 1); // [B, 2(2R+1), L, D]
        let c0 = self.collapse.forward(cost); // [B, w1, L, 1]
        let e1 = self.e1.forward(c0);
        let e2 = self.e2.forward(e1.clone());
        let e3 = self.e3.forward(e2.clone());
        let d2 = self.d2.forward(Tensor::cat(vec![up2_alines(e3.clone()), e2], 1));
        let d1 = self.d1.forward(Tensor::cat(vec![up2_alines(d2.clone()), e1], 1));
        let centre = self.radius as f32;
        let pooled = |logits: Tensor<4>, s: usize| {
            let [bb, h, _, _] = logits.dims();
            let (lo, hi) = (pad / s, (pad + n).div_ceil(s));
            let v = logits.slice([0..bb, 0..h, lo..hi, 0..1]).mean_dim(2); // [B,h,1,1]
            (
                local_soft_argmax(v.clone(), 1, centre, LOCAL_RADIUS).reshape([bb]),
                soft_argmax(v, 1, centre).reshape([bb]),
            )
        };
        let (r3, g3) = pooled(self.head3.forward(e3), 4);
        let (r2, g2) = pooled(self.head2.forward(d2), 2);
        let (r1, g1) = pooled(self.head1.forward(d1), 1);
        let stacked = Tensor::stack::<2>(vec![r1.clone(), r2.clone(), r3.clone()], 1); // [B,3]
        let rotation = self.fc.forward(stacked).reshape([b]);
        RotationNetOutput { rotation, scales: [r1, r2, r3], global: [g1, g2, g3] }
    }

    /// Parameter counts per part: `features`, `depth collapse`, `encoder`, `decoder`,
    /// `scale heads`, `fully connected`.
    pub fn param_counts(&self) -> Vec<(&'static str, usize)> {
        vec![
            ("features", self.feat.iter().map(|c| c.num_params()).sum()),
            ("depth collapse", self.collapse.num_params()),
            ("encoder", self.e1.num_params() + self.e2.num_params() + self.e3.num_params()),
            ("decoder", self.d2.num_params() + self.d1.num_params()),
            ("scale heads", self.head3.num_params() + self.head2.num_params() + self.head1.num_params()),
            ("fully connected", self.fc.num_params()),
        ]
    }

    /// Largest residual the network can report.
    pub fn radius(&self) -> usize {
        self.radius
    }

    /// The same network with BatchNorm folded (inference only).
    pub fn folded(&self) -> Self {
        Self {
            feat: self.feat.iter().map(Cbr::folded).collect(),
            collapse: self.collapse.folded(),
            e1: self.e1.folded(),
            e2: self.e2.folded(),
            e3: self.e3.folded(),
            d2: self.d2.folded(),
            d1: self.d1.folded(),
            head3: self.head3.clone(),
            head2: self.head2.clone(),
            head1: self.head1.clone(),
            fc: self.fc.clone(),
            radius: self.radius,
        }
    }
}
