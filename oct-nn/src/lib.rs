//! Burn building blocks shared by the networks of the endoscopic-oct crates (the De-NURD
//! branches in `oct-denurd`, ACE-Net in `oct-acenet`): a seeded initialisation that gives
//! the same network whatever other threads do, the convolution-BatchNorm-LeakyReLU block
//! both are made of ([`Cbr`], with [`he`] and [`LEAKY_SLOPE`]), and BatchNorm folding for
//! inference.
//!
//! ```
//! use burn::nn::{Linear, LinearConfig};
//! use burn::prelude::*;
//!
//! let device = Device::flex();
//! let build = || LinearConfig::new(4, 2).init(&device);
//! let a: Linear = oct_nn::initialise(&device, Some(7), build);
//! let b: Linear = oct_nn::initialise(&device, Some(7), build);
//! let largest: f32 = (a.weight.val() - b.weight.val()).abs().max().into_scalar();
//! assert_eq!(largest, 0.0);
//! ```
#![deny(missing_docs)]

pub mod device;
pub mod weights;

use burn::module::{Module, ModuleVisitor, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Initializer};
use burn::prelude::*;
use burn::tensor::activation::leaky_relu;

/// Negative slope of every LeakyReLU of the networks (the thesis' public code: 0.1).
pub const LEAKY_SLOPE: f64 = 0.1;

/// He (Kaiming) normal initialisation for layers followed by a LeakyReLU (gain `sqrt 2`).
pub fn he() -> Initializer {
    Initializer::KaimingNormal { gain: 2f64.sqrt(), fan_out_only: false }
}

/// Convolution (no bias, [`he`] initialised), BatchNorm before the activation, LeakyReLU
/// of slope [`LEAKY_SLOPE`]: the block of both crates' networks. Its record holds `conv`
/// and `norm`, the names the shipped weights use.
#[derive(Module, Debug)]
pub struct Cbr {
    conv: Conv2d,
    /// `None` once folded into `conv` for inference ([`Cbr::folded`]).
    norm: Option<BatchNorm>,
}

impl Cbr {
    /// The block of the convolution `config` (its kernel, stride and padding; the bias and
    /// initialiser are set here) with a BatchNorm of its output channels.
    pub fn new(config: Conv2dConfig, device: &Device) -> Self {
        let channels = config.channels[1];
        Self {
            conv: config.with_bias(false).with_initializer(he()).init(device),
            norm: Some(BatchNormConfig::new(channels).init(device)),
        }
    }

    /// `leaky_relu(norm(conv(x)))`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        leaky_relu(normalise(self.norm.as_ref(), self.conv.forward(x)), LEAKY_SLOPE)
    }

    /// The block with its BatchNorm folded into the convolution ([`fold_batchnorm`]); for
    /// inference only.
    pub fn folded(&self) -> Self {
        Self { conv: fold_optional(&self.conv, self.norm.as_ref()), norm: None }
    }
}

/// `norm(x)` when there is a BatchNorm, `x` when there is none (a layer whose BatchNorm is
/// optional, or was folded away for inference).
pub fn normalise(norm: Option<&BatchNorm>, x: Tensor<4>) -> Tensor<4> {
    match norm {
        Some(bn) => bn.forward(x),
        None => x,
    }
}

/// [`fold_batchnorm`] when `conv` is followed by a BatchNorm, a copy of `conv` when not: the
/// convolution of inference either way (the BatchNorm slot becomes `None`).
pub fn fold_optional(conv: &Conv2d, norm: Option<&BatchNorm>) -> Conv2d {
    match norm {
        Some(bn) => fold_batchnorm(conv, bn),
        None => conv.clone(),
    }
}

/// Runs `f` while holding the one process-wide lock of code that seeds Burn's generator
/// and then draws from it.
///
/// Burn's backends keep their random generator in a global: `device.seed(s)` followed by a
/// network's initialisation gives the weights of seed `s` only if no other thread draws in
/// between. [`initialise`] seeds and draws inside this section, seeded or not, so a seed
/// gives the same network however many threads build networks at once. Code of your own
/// that draws from Burn's generator while a seeded initialisation may run should take the
/// section as well.
///
/// The section is not reentrant: `f` must not call it (nor [`initialise`]) again. A panic
/// inside `f` does not poison it for later callers.
pub fn global_section<T>(f: impl FnOnce() -> T) -> T {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _held = LOCK.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    f()
}

/// The network `build` makes on `device`, with every parameter drawn now, inside
/// [`global_section`], after seeding the device's generator with `seed` when one is given.
///
/// Burn defers a layer's random initialisation to the parameter's first use (a forward
/// pass, a save); drawing everything inside the section is what keeps those draws away
/// from other threads. Parameters are drawn in the module's visiting order, which for the
/// crates' networks is the order of their first forward pass. The device's generator is
/// left seeded.
pub fn initialise<M: Module>(device: &Device, seed: Option<u64>, build: impl FnOnce() -> M) -> M {
    global_section(|| {
        if let Some(s) = seed {
            device.seed(s);
        }
        let module = build();
        materialise(&module);
        module
    })
}

/// Draws every lazily initialised parameter of `module` now.
fn materialise<M: Module>(module: &M) {
    struct Touch;
    impl ModuleVisitor for Touch {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let _ = param.val();
        }
        fn visit_int<const D: usize>(&mut self, param: &Param<Tensor<D, Int>>) {
            let _ = param.val();
        }
        fn visit_bool<const D: usize>(&mut self, param: &Param<Tensor<D, Bool>>) {
            let _ = param.val();
        }
    }
    module.visit(&mut Touch);
}

/// `conv` with the inference-mode BatchNorm `norm` that follows it folded in:
/// `w' = w g / sqrt(v + eps)`, `b' = (b - m) g / sqrt(v + eps) + beta`, from the running
/// mean `m` and variance `v`. The result gives `norm(conv(x))` of inference up to
/// rounding; it is for inference only (its record no longer matches the unfolded
/// network's).
pub fn fold_batchnorm(conv: &Conv2d, norm: &BatchNorm) -> Conv2d {
    let w = conv.weight.val();
    let [co, _, _, _] = w.dims();
    let device = w.device();
    let scale = norm.gamma.val() / (norm.running_var.value() + norm.epsilon).sqrt();
    let w = w * scale.clone().reshape([co, 1, 1, 1]);
    let b0 = conv.bias.as_ref().map_or_else(|| Tensor::zeros([co], &device), |b| b.val());
    let b = (b0 - norm.running_mean.value()) * scale + norm.beta.val();
    let mut folded = conv.clone();
    folded.weight = Param::from_tensor(w);
    folded.bias = Some(Param::from_tensor(b));
    folded
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn the_global_section_survives_a_panic_and_excludes_other_threads() {
        assert!(std::panic::catch_unwind(|| global_section(|| panic!("inside"))).is_err());
        assert_eq!(global_section(|| 1), 1);
        // Four threads each add to a shared counter with a read, a pause and a write;
        // inside the section no update is lost.
        let counter = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let threads: Vec<_> = (0..4)
            .map(|_| {
                let c = counter.clone();
                std::thread::spawn(move || {
                    for _ in 0..50 {
                        global_section(|| {
                            let v = c.load(std::sync::atomic::Ordering::Relaxed);
                            std::thread::yield_now();
                            c.store(v + 1, std::sync::atomic::Ordering::Relaxed);
                        });
                    }
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap();
        }
        assert_eq!(counter.load(std::sync::atomic::Ordering::Relaxed), 200);
    }

    #[test]
    fn a_seed_gives_one_module_while_another_thread_draws() {
        let cfg = Conv2dConfig::new([3, 8], [3, 3]);
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let drawn = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let busy = {
            let (stop, drawn, cfg) = (stop.clone(), drawn.clone(), cfg.clone());
            std::thread::spawn(move || {
                let device = Device::flex();
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    // Another user of the generator, through the section, and a network
                    // whose lazy layers draw on first use.
                    let conv = initialise(&device, None, || cfg.init(&device));
                    let _ = conv.forward(Tensor::zeros([1, 3, 4, 4], &device));
                    drawn.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            })
        };
        let device = Device::flex();
        // Seeded initialisations until the other thread has drawn a few times meanwhile.
        let one = |k: usize| values(initialise(&device, Some(20 + k as u64 % 2), || cfg.init(&device)).weight.val());
        let mut runs = vec![one(0)];
        let before = drawn.load(std::sync::atomic::Ordering::Relaxed);
        while runs.len() < 40 || drawn.load(std::sync::atomic::Ordering::Relaxed) < before + 20 {
            runs.push(one(runs.len()));
            assert!(runs.len() < 100_000, "the other thread never drew");
        }
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        busy.join().unwrap();
        for (k, w) in runs.iter().enumerate() {
            assert_eq!(w, &runs[k % 2], "seed {}, run {k}", 20 + k % 2);
        }
        assert_ne!(runs[0], runs[1], "two seeds gave one module");
    }

    #[test]
    fn a_folded_block_gives_the_block_of_inference() {
        let device = Device::flex();
        let block = initialise(&device, Some(5), || Cbr::new(Conv2dConfig::new([2, 3], [3, 3]), &device));
        let x: Vec<f32> = (0..96).map(|i| ((i * 17 % 13) as f32 - 6.0) / 3.0).collect();
        let x = Tensor::<4>::from_data(TensorData::new(x, [2, 2, 6, 4]), &device);
        let (a, b) = (values(block.forward(x.clone())), values(block.folded().forward(x)));
        assert!(a.iter().any(|v| *v < 0.0) && a.iter().any(|v| *v > 0.0), "both sides of the LeakyReLU");
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-5 * (1.0 + p.abs()), "{p} vs {q}");
        }
        assert!(block.folded().norm.is_none() && block.norm.is_some());
    }

    #[test]
    fn folding_gives_the_batchnorm_of_the_convolution() {
        let device = Device::flex();
        let conv = initialise(&device, Some(3), || Conv2dConfig::new([2, 4], [3, 1]).init(&device));
        let mut norm: BatchNorm = BatchNormConfig::new(4).init(&device);
        let v = |x: Vec<f32>| Tensor::<1>::from_data(TensorData::new(x, [4]), &device);
        norm.gamma = Param::from_tensor(v(vec![1.5, -0.5, 2.0, 0.25]));
        norm.beta = Param::from_tensor(v(vec![0.1, -0.2, 0.3, 0.0]));
        norm.running_mean = burn::module::RunningState::new(v(vec![0.5, -1.0, 0.0, 2.0]));
        norm.running_var = burn::module::RunningState::new(v(vec![0.25, 4.0, 1.0, 0.01]));
        let x: Vec<f32> = (0..120).map(|i| ((i * 37 % 23) as f32 - 11.0) / 5.0).collect();
        let x = Tensor::<4>::from_data(TensorData::new(x, [2, 2, 6, 5]), &device);
        let want = values(norm.forward(conv.forward(x.clone())));
        let got = values(fold_batchnorm(&conv, &norm).forward(x));
        assert_eq!(want.len(), got.len());
        for (a, b) in want.iter().zip(&got) {
            assert!((a - b).abs() < 1e-4 * (1.0 + a.abs()), "{a} vs {b}");
        }
    }
}
