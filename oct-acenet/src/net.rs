//! The ACE-Net architecture (sec. 3.3) in Burn.
//!
//! Tensors follow the axis order of `docs/architecture.md`: `[batch, channel, a_line, depth]`, so the
//! "horizontal" axis of the thesis (A-lines, `W`) is axis 2 and depth (`H`) is axis 3.
//!
//! ```text
//! frame (A x D) --circular pad--> x (1 x A' x D)
//!   backbone: a (1,2)-strided stem, 3 levels down (stride 2), FPN top-down path with 1x1
//!             laterals -> f0 (n0 x A' x D/2)
//!             1x1 pixel encoder + sigmoid -> I0 (N x A' x D/2)        [pixel loss, eq. 3.1]
//!   A-line feature extractor: K parallel branches on [f0, I0, depth ramp],
//!             same 3x3 kernels, depth stride 2 in every layer, A-line stride 1 in branch 1,
//!             2 in the first (k-1) layers of branch k; a last layer spans the remaining depth
//!             -> f_k (nx x A'/s_k x 1)
//!   auxiliary encoder (shared, training only): (3,1) conv -> c_k (2N x A'/s_k)  [eq. 3.2]
//!   fusion: transposed conv (s_k,1) expands f_k to A', concatenation, (3,1) conv -> f4
//!   coordinate encoder: (3,1) conv, linear -> c (2N x A')          [eq. 3.2]
//!   presence encoder:  (3,1) conv, sigmoid -> p (N x A')           [eq. 3.3]
//! crop the circular padding -> c, p for the frame's A-lines
//! ```
//!
//! Coordinates are predicted as fractions of the network's input depth. The depth ramp
//! channel (a CoordConv input) gives the convolutions the absolute position that a
//! coordinate regression needs; the thesis gets it from the depth-spanning last layer alone.

use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Initializer, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::{leaky_relu, sigmoid};
use oct_core::params::{Check, Checked};
use oct_nn::{Cbr, LEAKY_SLOPE as SLOPE, he};
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Size and variant of an ACE-Net.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AceNetConfig {
    /// Object names, in output order.
    pub objects: Vec<String>,
    /// A-lines of the network input (frames are resampled to it).
    pub alines: usize,
    /// Depth samples of the network input (frames are resampled to it).
    pub depth: usize,
    /// A-lines copied from the other end on each side (sec. 3.6); a multiple of 8 and of
    /// the coarsest branch factor.
    pub seam_pad: usize,
    /// Channels of the first backbone level (doubled at each level).
    pub backbone_width: usize,
    /// Channels of the backbone's output `f0`.
    pub n0: usize,
    /// Channels of the A-line features `f_k`.
    pub nx: usize,
    /// Number of parallel A-line branches (1 to 4). The first never reduces the A-line
    /// axis; the others reduce it by 4, 8 and 16 (see [`AceNetConfig::factors`]).
    pub branches: usize,
    /// Use the backbone (ablation: `false` feeds the image straight to the A-line branches).
    pub backbone: bool,
    /// Use the presence encoder (ablation: `false` reports every object present everywhere).
    pub presence: bool,
    /// Use the auxiliary encoder during training (ablation).
    pub auxiliary: bool,
}

/// One network variant of the ablation study (Table 3.4): the full network, or the full
/// network less one part. The names are those of `train-acenet --ablation` and of the
/// model folders `acenet-eval --ablation` reads.
///
/// ```
/// use oct_acenet::{Ablation, AceNetConfig};
/// let a: Ablation = "one-branch".parse().unwrap();
/// let cfg = a.apply(AceNetConfig::small(&["catheter", "lumen"]));
/// assert_eq!((cfg.branches, cfg.presence), (1, true));
/// assert!("no-sheath".parse::<Ablation>().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Ablation {
    /// Every part.
    #[default]
    Full,
    /// Without the presence encoder.
    NoPresence,
    /// Only the first A-line branch.
    OneBranch,
    /// Without the backbone.
    NoBackbone,
    /// Without the auxiliary encoder.
    NoAux,
}

impl Ablation {
    /// Every variant, in the table's order.
    pub const ALL: [Ablation; 5] =
        [Ablation::Full, Ablation::NoPresence, Ablation::OneBranch, Ablation::NoBackbone, Ablation::NoAux];

    /// The variant's name (`full`, `no-presence`, `one-branch`, `no-backbone`, `no-aux`).
    pub fn name(self) -> &'static str {
        match self {
            Ablation::Full => "full",
            Ablation::NoPresence => "no-presence",
            Ablation::OneBranch => "one-branch",
            Ablation::NoBackbone => "no-backbone",
            Ablation::NoAux => "no-aux",
        }
    }

    /// The row label of the ablation table.
    pub fn label(self) -> &'static str {
        match self {
            Ablation::Full => "ACE-Net (small)",
            Ablation::NoPresence => "w/o presence encoder",
            Ablation::OneBranch => "f1 only (one branch)",
            Ablation::NoBackbone => "w/o backbone",
            Ablation::NoAux => "w/o auxiliary encoder",
        }
    }

    /// `cfg` with the part this variant leaves out switched off.
    pub fn apply(self, mut cfg: AceNetConfig) -> AceNetConfig {
        match self {
            Ablation::Full => {}
            Ablation::NoPresence => cfg.presence = false,
            Ablation::OneBranch => cfg.branches = 1,
            Ablation::NoBackbone => cfg.backbone = false,
            Ablation::NoAux => cfg.auxiliary = false,
        }
        cfg
    }
}

impl std::fmt::Display for Ablation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Ablation {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        Ablation::ALL.into_iter().find(|a| a.name() == s).ok_or_else(|| Error::InvalidParameter {
            name: "ablation",
            value: s.to_string(),
            expected: "one of full, no-presence, one-branch, no-backbone, no-aux".into(),
        })
    }
}

/// Most A-lines a network's input may have.
pub const MAX_ALINES: usize = 4096;
/// Most depth samples a network's input may have.
pub const MAX_DEPTH: usize = 4096;
/// Most input pixels (A-lines x depth) of a network: 2048 x 2048.
pub const MAX_INPUT_PIXELS: usize = 1 << 22;

impl AceNetConfig {
    /// The small default configuration for `objects` at 256 x 256.
    pub fn small(objects: &[&str]) -> Self {
        Self {
            objects: objects.iter().map(|s| s.to_string()).collect(),
            alines: 256,
            depth: 256,
            seam_pad: 16,
            backbone_width: 4,
            n0: 4,
            nx: 32,
            branches: 3,
            backbone: true,
            presence: true,
            auxiliary: true,
        }
    }

    /// A tiny configuration (64 A-lines x 128 depth, a few thousand parameters) for tests and
    /// integration runs where only the plumbing matters, not the accuracy.
    pub fn tiny(objects: &[&str]) -> Self {
        Self { alines: 64, depth: 128, seam_pad: 8, backbone_width: 2, n0: 2, nx: 8, ..Self::small(objects) }
    }

    /// Number of objects `N`.
    pub fn n_objects(&self) -> usize {
        self.objects.len()
    }

    /// A-line reduction factor of each branch: 1, 4, 8, 16.
    pub fn factors(&self) -> Vec<usize> {
        (0..self.branches).map(|k| if k == 0 { 1 } else { 1 << (k + 1) }).collect()
    }

    /// Number of depth-reducing layers in every branch (the first quarters the depth, the
    /// others halve it, until 8 samples or less are left).
    fn depth_layers(&self) -> usize {
        let mut d = self.depth / 4;
        let mut n = 1;
        while d > 8 {
            d /= 2;
            n += 1;
        }
        n
    }

    /// Checks that the sizes fit together and stay within [`MAX_ALINES`], [`MAX_DEPTH`] and
    /// [`MAX_INPUT_PIXELS`] (so a hostile `config.json` cannot make a loader allocate or
    /// compute without bound).
    pub fn check(&self) -> Result<Checked<Self>> {
        Checked::new(self.clone())
    }

    /// Builds a freshly initialised network (He initialisation) on `device`, every
    /// parameter drawn at once ([`oct_nn::initialise`]).
    pub fn init(&self, device: &Device) -> Result<AceNet> {
        self.check()?;
        Ok(oct_nn::initialise(device, None, || self.layers(device)))
    }

    /// The network of seed `seed`: the same weights for the same seed and device kind,
    /// whatever other threads initialise meanwhile ([`oct_nn::initialise`]). The device's
    /// generator is left seeded.
    pub fn init_seeded(&self, device: &Device, seed: u64) -> Result<AceNet> {
        self.check()?;
        Ok(oct_nn::initialise(device, Some(seed), || self.layers(device)))
    }

    /// The layers with their parameters not yet drawn, for a record to fill (loading a
    /// model folder draws nothing from the device's generator).
    pub(crate) fn skeleton(&self, device: &Device) -> Result<AceNet> {
        self.check()?;
        Ok(self.layers(device))
    }

    fn layers(&self, device: &Device) -> AceNet {
        let n = self.n_objects();
        let w = self.backbone_width;
        let backbone = self.backbone.then(|| Backbone {
            c0: cbr(1, w, [1, 2], device),
            c1: cbr(w, 2 * w, [2, 2], device),
            c2: cbr(2 * w, 4 * w, [2, 2], device),
            c3: cbr(4 * w, 4 * w, [2, 2], device),
            l0: conv(w, self.n0, [1, 1], [1, 1], device),
            l1: conv(2 * w, self.n0, [1, 1], [1, 1], device),
            l2: conv(4 * w, self.n0, [1, 1], [1, 1], device),
            l3: conv(4 * w, self.n0, [1, 1], [1, 1], device),
            smooth: conv(self.n0, self.n0, [1, 1], [1, 1], device),
            pixel: conv(self.n0, n, [1, 1], [1, 1], device),
        });
        let in_ch = if self.backbone { self.n0 + n + 1 } else { 2 };
        let layers = self.depth_layers();
        let last_depth = self.depth >> (layers + 1);
        let widths: Vec<usize> = (0..layers).map(|i| (8 << i).min(self.nx).max(8)).collect();
        let branches = self
            .factors()
            .iter()
            .enumerate()
            .map(|(k, _)| {
                let mut convs = Vec::new();
                let mut c = in_ch;
                for (i, &wi) in widths.iter().enumerate() {
                    let sa = if k > 0 && i <= k { 2 } else { 1 };
                    // The first layer brings the depth to a quarter of the frame's (f0 is
                    // already at half depth); it is the most expensive layer.
                    let sd = if i == 0 && !self.backbone { 4 } else { 2 };
                    convs.push(cbr(c, wi, [sa, sd], device));
                    c = wi;
                }
                Branch {
                    convs,
                    collapse: Conv2dConfig::new([c, self.nx], [1, last_depth]).with_initializer(he()).init(device),
                    norm: Some(BatchNormConfig::new(self.nx).init(device)),
                }
            })
            .collect();
        let expand = self
            .factors()
            .iter()
            .skip(1)
            .map(|&s| {
                ConvTranspose2dConfig::new([self.nx, self.nx], [s, 1])
                    .with_stride([s, 1])
                    .with_initializer(he())
                    .init(device)
            })
            .collect();
        let fuse_in = self.nx * self.branches;
        AceNet {
            backbone,
            branches,
            expand,
            fuse: Conv2dConfig::new([fuse_in, self.nx], [3, 1])
                .with_padding(PaddingConfig2d::Explicit(1, 0, 1, 0))
                .with_initializer(he())
                .init(device),
            fuse_norm: Some(BatchNormConfig::new(self.nx).init(device)),
            auxiliary: self.auxiliary.then(|| line_conv(self.nx, 2 * n, device)),
            coords: line_conv(self.nx, 2 * n, device),
            presence: self.presence.then(|| line_conv(self.nx, n, device)),
        }
    }
}

impl Check for AceNetConfig {
    type Error = crate::Error;

    fn check_values(&self) -> Result<()> {
        let bad = |name: &'static str, value: usize, why: String| Err(Error::config(name, value, why));
        if self.objects.is_empty() || self.objects.len() > 16 {
            return bad("objects", self.objects.len(), "1 to 16 objects".into());
        }
        if self.branches == 0 || self.branches > 4 {
            return bad("branches", self.branches, "1 to 4 branches".into());
        }
        if self.alines > MAX_ALINES {
            return bad("alines", self.alines, format!("at most {MAX_ALINES} (`MAX_ALINES`)"));
        }
        if self.depth > MAX_DEPTH {
            return bad("depth", self.depth, format!("at most {MAX_DEPTH} (`MAX_DEPTH`)"));
        }
        if self.alines * self.depth > MAX_INPUT_PIXELS {
            return bad(
                "alines",
                self.alines,
                format!("with depth {}: at most {MAX_INPUT_PIXELS} input pixels (`MAX_INPUT_PIXELS`)", self.depth),
            );
        }
        let coarsest = self.factors().last().copied().unwrap_or(1);
        if self.alines < 32 || !self.alines.is_multiple_of(coarsest.max(8)) {
            return bad("alines", self.alines, format!("at least 32 and a multiple of {}", coarsest.max(8)));
        }
        if self.seam_pad > self.alines / 2 || !self.seam_pad.is_multiple_of(coarsest.max(8)) {
            return bad(
                "seam_pad",
                self.seam_pad,
                format!("at most half the A-lines and a multiple of {}", coarsest.max(8)),
            );
        }
        if self.depth < 32 || !self.depth.is_power_of_two() {
            return bad("depth", self.depth, "a power of two >= 32".into());
        }
        if self.depth_layers() < self.branches {
            return bad(
                "depth",
                self.depth,
                format!("too shallow for {} branches: each needs a depth-halving layer", self.branches),
            );
        }
        for (name, v) in [("backbone_width", self.backbone_width), ("n0", self.n0), ("nx", self.nx)] {
            if v == 0 || v > 256 {
                return bad(name, v, "1 to 256 channels".into());
            }
        }
        Ok(())
    }
}

fn conv(cin: usize, cout: usize, kernel: [usize; 2], stride: [usize; 2], device: &Device) -> Conv2d {
    let pad = [kernel[0] / 2, kernel[1] / 2];
    Conv2dConfig::new([cin, cout], kernel)
        .with_stride(stride)
        .with_padding(PaddingConfig2d::Explicit(pad[0], pad[1], pad[0], pad[1]))
        .with_initializer(he())
        .init(device)
}

/// Nearest-neighbour 2x up-sampling of both spatial axes (the FPN top-down path).
fn up2(x: Tensor<4>) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    x.reshape([b, c, h, 1, w, 1]).expand([b, c, h, 2, w, 2]).reshape([b, c, 2 * h, 2 * w])
}

/// A `(3, 1)` convolution along the A-line axis with linear output.
fn line_conv(cin: usize, cout: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([cin, cout], [3, 1])
        .with_padding(PaddingConfig2d::Explicit(1, 0, 1, 0))
        .with_initializer(Initializer::KaimingNormal { gain: 1.0, fan_out_only: false })
        .init(device)
}

/// 3 x 3 convolution ("same" padding, `stride`), BatchNorm, LeakyReLU ([`Cbr`]).
fn cbr(cin: usize, cout: usize, stride: [usize; 2], device: &Device) -> Cbr {
    let conv =
        Conv2dConfig::new([cin, cout], [3, 3]).with_stride(stride).with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1));
    Cbr::new(conv, device)
}

/// Down- and up-sampling backbone with lateral shortcuts (sec. 3.3.2).
#[derive(Module, Debug)]
pub struct Backbone {
    c0: Cbr,
    c1: Cbr,
    c2: Cbr,
    c3: Cbr,
    l0: Conv2d,
    l1: Conv2d,
    l2: Conv2d,
    l3: Conv2d,
    smooth: Conv2d,
    pixel: Conv2d,
}

impl Backbone {
    /// `x [B,1,A,D]` -> (`f0 [B,n0,A,D]`, pixel map `[B,N,A,D]` in (0,1)).
    fn forward(&self, x: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
        let c0 = self.c0.forward(x);
        let c1 = self.c1.forward(c0.clone());
        let c2 = self.c2.forward(c1.clone());
        let c3 = self.c3.forward(c2.clone());
        let p3 = self.l3.forward(c3);
        let p2 = up2(p3) + self.l2.forward(c2);
        let p1 = up2(p2) + self.l1.forward(c1);
        let p0 = up2(p1) + self.l0.forward(c0);
        let f0 = leaky_relu(self.smooth.forward(p0), SLOPE);
        let pixel = sigmoid(self.pixel.forward(f0.clone()));
        (f0, pixel)
    }
}

/// One A-line feature branch (sec. 3.3.3).
#[derive(Module, Debug)]
pub struct Branch {
    convs: Vec<Cbr>,
    collapse: Conv2d,
    norm: Option<BatchNorm>,
}

impl Branch {
    fn forward(&self, mut x: Tensor<4>) -> Tensor<4> {
        for c in &self.convs {
            x = c.forward(x);
        }
        leaky_relu(oct_nn::normalise(self.norm.as_ref(), self.collapse.forward(x)), SLOPE)
    }
}

/// ACE-Net: backbone, A-line feature extractor, fusion, coordinate and presence encoders.
#[derive(Module, Debug)]
pub struct AceNet {
    backbone: Option<Backbone>,
    branches: Vec<Branch>,
    expand: Vec<ConvTranspose2d>,
    fuse: Conv2d,
    fuse_norm: Option<BatchNorm>,
    auxiliary: Option<Conv2d>,
    coords: Conv2d,
    presence: Option<Conv2d>,
}

/// What one forward pass returns (all cropped to the frame's A-lines).
#[derive(Debug, Clone)]
pub struct AceNetOutput {
    /// Coordinates `[B, 2N, A]` as fractions of depth: upper of object `j` at `2j`, lower at `2j+1`.
    pub coords: Tensor<3>,
    /// Presence probabilities `[B, N, A]` (`None` without presence encoder).
    pub presence: Option<Tensor<3>>,
    /// Pixel side output `[B, N, A, D / 2]` (`None` without backbone): the backbone works at
    /// full A-line and half depth resolution.
    pub pixel: Option<Tensor<4>>,
    /// Auxiliary coordinates per branch: `([B, 2N, A / s_k], s_k)` (training only).
    pub auxiliary: Vec<(Tensor<3>, usize)>,
}

impl AceNet {
    /// Parameter counts per part, in data-flow order: `backbone`, `branch 1..K`,
    /// `expansion`, `fusion`, `auxiliary encoder`, `coordinate encoder`, `presence encoder`
    /// (BatchNorm running statistics excluded).
    pub fn param_counts(&self) -> Vec<(String, usize)> {
        let mut v = vec![("backbone".to_string(), self.backbone.as_ref().map_or(0, |b| b.num_params()))];
        for (k, b) in self.branches.iter().enumerate() {
            v.push((format!("branch {}", k + 1), b.num_params()));
        }
        v.push(("expansion".into(), self.expand.iter().map(|e| e.num_params()).sum()));
        v.push(("fusion".into(), self.fuse.num_params() + self.fuse_norm.as_ref().map_or(0, |n| n.num_params())));
        v.push(("auxiliary encoder".into(), self.auxiliary.as_ref().map_or(0, |a| a.num_params())));
        v.push(("coordinate encoder".into(), self.coords.num_params()));
        v.push(("presence encoder".into(), self.presence.as_ref().map_or(0, |p| p.num_params())));
        v
    }

    /// The same network with every BatchNorm folded into its convolution: identical
    /// inference outputs (up to rounding), fewer passes over the activations. Use it on a
    /// non-autodiff device only; the folded network is not for training nor for saving (its
    /// record no longer matches [`AceNetConfig::init`]).
    pub fn fold_batchnorm(&self) -> Self {
        let bb = self.backbone.as_ref().map(|b| Backbone {
            c0: b.c0.folded(),
            c1: b.c1.folded(),
            c2: b.c2.folded(),
            c3: b.c3.folded(),
            smooth: b.smooth.clone(),
            l0: b.l0.clone(),
            l1: b.l1.clone(),
            l2: b.l2.clone(),
            l3: b.l3.clone(),
            pixel: b.pixel.clone(),
        });
        let branches = self
            .branches
            .iter()
            .map(|br| {
                let collapse = oct_nn::fold_optional(&br.collapse, br.norm.as_ref());
                Branch { convs: br.convs.iter().map(Cbr::folded).collect(), collapse, norm: None }
            })
            .collect();
        Self {
            backbone: bb,
            branches,
            expand: self.expand.clone(),
            fuse: oct_nn::fold_optional(&self.fuse, self.fuse_norm.as_ref()),
            fuse_norm: None,
            auxiliary: self.auxiliary.clone(),
            coords: self.coords.clone(),
            presence: self.presence.clone(),
        }
    }

    /// Forward pass on frames `[B, 1, A, D]` (A and D as in the config, not padded).
    ///
    /// `detach_backbone` stops the coordinate and presence losses at `f0` (first training
    /// stage, sec. 3.3.6); `with_aux` also evaluates the auxiliary encoder.
    pub fn forward(&self, cfg: &AceNetConfig, x: Tensor<4>, detach_backbone: bool, with_aux: bool) -> AceNetOutput {
        let [b, _, a, d] = x.dims();
        let pad = cfg.seam_pad;
        let x = if pad > 0 {
            Tensor::cat(
                vec![x.clone().slice([0..b, 0..1, a - pad..a, 0..d]), x.clone(), x.slice([0..b, 0..1, 0..pad, 0..d])],
                2,
            )
        } else {
            x
        };
        let ap = a + 2 * pad;
        let device = x.device();
        let ramp = |n: usize| {
            Tensor::<1>::from_data(
                TensorData::new((0..n).map(|i| i as f32 / n as f32).collect::<Vec<_>>(), [n]),
                &device,
            )
            .reshape([1, 1, 1, n])
            .expand([b, 1, ap, n])
        };
        let (features, pixel) = match &self.backbone {
            Some(bb) => {
                let (f0, pix) = bb.forward(x);
                let feats = Tensor::cat(vec![f0, pix.clone(), ramp(d / 2)], 1);
                let feats = if detach_backbone { feats.detach() } else { feats };
                (feats, Some(pix))
            }
            None => (Tensor::cat(vec![x, ramp(d)], 1), None),
        };
        let crop3 = |t: Tensor<3>, s: usize| {
            let [bb, c, n] = t.dims();
            let _ = n;
            t.slice([0..bb, 0..c, pad / s..(pad + a) / s])
        };
        let factors = cfg.factors();
        let mut feats = Vec::with_capacity(self.branches.len());
        let mut auxiliary = Vec::new();
        for (k, br) in self.branches.iter().enumerate() {
            let f = br.forward(features.clone());
            if with_aux && let Some(aux) = &self.auxiliary {
                let c: Tensor<3> = aux.forward(f.clone()).squeeze_dim(3);
                auxiliary.push((crop3(c, factors[k]), factors[k]));
            }
            let f = if k == 0 { f } else { self.expand[k - 1].forward(f) };
            feats.push(f);
        }
        let f4 =
            leaky_relu(oct_nn::normalise(self.fuse_norm.as_ref(), self.fuse.forward(Tensor::cat(feats, 1))), SLOPE);
        let coords = crop3(self.coords.forward(f4.clone()).squeeze_dim(3), 1);
        let presence = self.presence.as_ref().map(|p| crop3(sigmoid(p.forward(f4).squeeze_dim(3)), 1));
        let pixel = pixel.map(|p| {
            let [_, n, _, dh] = p.dims();
            p.slice([0..b, 0..n, pad..pad + a, 0..dh])
        });
        AceNetOutput { coords, presence, pixel, auxiliary }
    }
}
