//! Building blocks shared by both branches: convolution + BatchNorm + LeakyReLU
//! ([`oct_nn::Cbr`] with this crate's padding rule), and the soft-argmax that turns logits
//! over shifts into a sub-pixel shift.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Initializer, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::softmax;
use oct_nn::Cbr;

/// A linear convolution (no BatchNorm, no activation), "same" zero padding.
pub(crate) fn linear_conv(cin: usize, cout: usize, kernel: [usize; 2], device: &Device) -> Conv2d {
    Conv2dConfig::new([cin, cout], kernel)
        .with_padding(PaddingConfig2d::Explicit(kernel[0] / 2, kernel[1] / 2, kernel[0] / 2, kernel[1] / 2))
        .with_initializer(Initializer::KaimingNormal { gain: 1.0, fan_out_only: false })
        .init(device)
}

/// Convolution, BatchNorm (before the activation, sec. 2.6.3), LeakyReLU
/// ([`oct_nn::Cbr`]), with `kernel` `(a_line, second axis)` and `stride` likewise; padding
/// keeps `size / stride` (`valid_second` drops the padding along the second axis, to
/// collapse it).
pub(crate) fn cbr(
    cin: usize,
    cout: usize,
    kernel: [usize; 2],
    stride: [usize; 2],
    valid_second: bool,
    device: &Device,
) -> Cbr {
    let (pa, pb) = (kernel[0] / 2, if valid_second { 0 } else { kernel[1] / 2 });
    // Even kernels with stride 2 need asymmetric padding to keep size / stride.
    let (pa_hi, pb_hi) =
        (pa - usize::from(kernel[0].is_multiple_of(2)), pb.saturating_sub(usize::from(kernel[1].is_multiple_of(2))));
    let conv = Conv2dConfig::new([cin, cout], kernel)
        .with_stride(stride)
        .with_padding(PaddingConfig2d::Explicit(pa, pb, pa_hi, pb_hi));
    Cbr::new(conv, device)
}

/// Expected shift under the softmax of `logits` along `axis`, whose entry `j` stands for
/// the shift `j - centre`: a differentiable, sub-pixel argmax. The axis keeps size 1.
pub(crate) fn soft_argmax<const D: usize>(logits: Tensor<D>, axis: usize, centre: f32) -> Tensor<D> {
    let n = logits.dims()[axis];
    let device = logits.device();
    let p = softmax(logits, axis);
    let mut shape = [1usize; D];
    shape[axis] = n;
    let values: Vec<f32> = (0..n).map(|j| j as f32 - centre).collect();
    let shifts = Tensor::<1>::from_data(TensorData::new(values, [n]), &device).reshape(shape);
    (p * shifts).sum_dim(axis)
}

/// Like [`soft_argmax`], but the softmax only spans the entries within `radius` of the
/// largest logit: sub-pixel like a parabola fit around the peak, and not pulled towards
/// the centre by distant secondary peaks as the global expectation is.
pub(crate) fn local_soft_argmax<const D: usize>(logits: Tensor<D>, axis: usize, centre: f32, radius: f32) -> Tensor<D> {
    let n = logits.dims()[axis];
    let device = logits.device();
    let peak = logits.clone().detach().argmax(axis).float();
    let mut shape = [1usize; D];
    shape[axis] = n;
    let values: Vec<f32> = (0..n).map(|j| j as f32).collect();
    let grid = Tensor::<1>::from_data(TensorData::new(values, [n]), &device).reshape(shape);
    let far = (grid.clone() - peak).abs().greater_elem(radius);
    let p = softmax(logits.mask_fill(far, -1e9), axis);
    (p * (grid - centre)).sum_dim(axis)
}

/// Nearest-neighbour 2x up-sampling along the A-line axis (axis 2).
pub(crate) fn up2_alines(x: Tensor<4>) -> Tensor<4> {
    let [b, c, a, d] = x.dims();
    x.reshape([b, c, a, 1, d]).expand([b, c, a, 2, d]).reshape([b, c, 2 * a, d])
}
