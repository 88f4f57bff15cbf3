//! The Rust half of the Python package's equality tests.
//!
//! `oct-py/tests/data/*.npy` hold what the Rust API gives on one small NURD video: the
//! video itself, the stabiliser's corrected frames and warps, the classical and ACE-Net
//! surfaces and an arm pose. This test recomputes them through the Rust API and checks the
//! files; `oct-py/tests/test_equality.py` checks that the Python package gives the same on
//! the same input. Together: Python == Rust.
//!
//! Regenerate the files (after a deliberate change of behaviour) with
//! `OCT_WRITE_PY_FIXTURES=1 cargo test --test suite python_fixtures`.

use std::path::PathBuf;

use ndarray::{Array1, Array2, Array3, Array4, ArrayD, Axis};
use oct_acenet::data::Task;
use oct_acenet::{AceNetEncoder, PathSearchEncoder, PathSearchParams, SurfaceEncoder};
use oct_core::io::{WriteMode, npy};
use oct_core::synth::nurd::NurdGenerator;
use oct_core::synth::{NurdParams, OctScene, VideoMode};
use oct_core::{FrameView, SurfaceSet};
use oct_denurd::{CorrelationParams, FusionParams, GraphSearch, SheathRotation, Stabilizer};
use oct_robot_kinematics::{ArmParams, ContinuumModel};

const FRAMES: usize = 4;
const ALINES: usize = 96;
const DEPTH: usize = 64;
const SEED: u64 = 7;
/// The arm configuration of `arm_pose.npy`.
const ARM_Q: [f64; 3] = [0.3, 0.2, 0.01];

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("oct-py/tests/data")
}

fn video() -> Array3<f32> {
    let scene = OctScene::builder(ALINES, DEPTH).seed(SEED).build().unwrap();
    let generator = NurdGenerator::new(&scene, VideoMode::Speckle, FRAMES, NurdParams::default(), SEED).unwrap();
    let mut out = Array3::<f32>::zeros((FRAMES, ALINES, DEPTH));
    for (k, f) in generator.enumerate() {
        out.index_axis_mut(Axis(0), k).assign(&f.unwrap().raw);
    }
    out
}

fn surfaces(sets: &[SurfaceSet]) -> Array4<f32> {
    SurfaceSet::stack(sets).expect("one stream's sets")
}

/// Name -> array, as the Rust API computes them.
fn compute() -> Vec<(&'static str, ArrayD<f32>)> {
    let raw = video();
    // The Python Stabilizer's defaults.
    let mut stab = Stabilizer::builder()
        .correlation(CorrelationParams { window: 64, patch: 3, normalize_rows: true })
        .warp_estimator(Box::new(GraphSearch::default()))
        .rotation_estimator(Box::new(SheathRotation::default()))
        .fusion(FusionParams { kp: 0.85, ki: 1e-4, ..FusionParams::default() })
        .build()
        .unwrap();
    let mut corrected = Array3::<f32>::zeros(raw.dim());
    let mut warps = Array2::<f32>::zeros((FRAMES, ALINES));
    for (k, f) in raw.outer_iter().enumerate() {
        let c = stab.push(f).unwrap();
        corrected.index_axis_mut(Axis(0), k).assign(&c.frame);
        warps.row_mut(k).assign(&Array1::from(c.warp.into_vec()));
    }
    let mut classical = PathSearchEncoder::new(PathSearchParams::default()).unwrap();
    let classical: Vec<SurfaceSet> =
        raw.outer_iter().map(|f| classical.encode(FrameView::new(f).unwrap()).unwrap()).collect();
    let mut net = AceNetEncoder::shipped(Task::Oct).unwrap();
    let views: Vec<_> = raw.outer_iter().map(|f| FrameView::new(f).unwrap()).collect();
    let learned = net.encode_batch(&views).unwrap();
    let arm = ArmParams::stras().build().unwrap();
    let h = arm.forward(&ARM_Q).unwrap().to_homogeneous();
    let pose = Array2::from_shape_fn((4, 4), |(r, c)| h[r][c] as f32);
    vec![
        ("video", raw.into_dyn()),
        ("stabilized", corrected.into_dyn()),
        ("warps", warps.into_dyn()),
        ("classical_surfaces", surfaces(&classical).into_dyn()),
        ("oct_surfaces", surfaces(&learned).into_dyn()),
        ("arm_pose", pose.into_dyn()),
    ]
}

#[test]
fn python_fixtures_are_what_the_rust_api_gives() {
    let outputs = compute();
    if std::env::var_os("OCT_WRITE_PY_FIXTURES").is_some() {
        std::fs::create_dir_all(dir()).unwrap();
        for (name, a) in &outputs {
            npy::write(dir().join(format!("{name}.npy")), a.view(), WriteMode::Overwrite).unwrap();
        }
        return;
    }
    for (name, a) in &outputs {
        let path = dir().join(format!("{name}.npy"));
        let stored = npy::read_f32(&path, a.ndim()).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(stored.shape(), a.shape(), "{name}: shape");
        let worst = oct_test_support::max_abs_diff(stored.iter(), a.iter());
        assert!(worst <= 1e-4, "{name}: differs from the Rust API by up to {worst}");
    }
}
