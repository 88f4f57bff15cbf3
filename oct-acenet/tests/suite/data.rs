//! Invariants of the training data path: augmentation keeps image and surfaces together,
//! resampling is the identity at the same size, batches hold the targets they were given.

use burn::prelude::*;
use ndarray::Array2;
use oct_acenet::AceNetConfig;
use oct_acenet::data::{Sample, Task, resample, resample_line, resample_surfaces};
use oct_acenet::train::Batch;
use oct_core::synth::Rng;
use oct_core::{Surface, SurfaceSet};
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn augmentation_moves_surfaces_with_the_image(seed in 0u64..1000, n in 16usize..96) {
        let depth = 64;
        let mut r = Rng::new(seed);
        let upper: Vec<f32> = (0..n).map(|_| r.below(depth - 1) as f32).collect();
        let presence: Vec<f32> = (0..n).map(|_| if r.uniform() < 0.8 { 1.0 } else { 0.0 }).collect();
        let mut image = Array2::from_elem((n, depth), 0.2f32);
        for i in 0..n {
            image[[i, upper[i] as usize]] = 1.0;
        }
        let surf = Surface::new("x", upper.clone(), upper.iter().map(|u| u + 1.0).collect(), presence).unwrap();
        let s = Sample::new(image, SurfaceSet::new(vec![surf]).unwrap());
        let before: f32 = s.surfaces.get("x").unwrap().presence().iter().sum();
        let a = s.augment(&mut Rng::new(seed + 1)).unwrap();
        let x = a.surfaces.get("x").unwrap();
        for i in 0..n {
            let row = a.image.row(i);
            let argmax = row.iter().enumerate().max_by(|p, q| p.1.total_cmp(q.1)).unwrap().0;
            prop_assert_eq!(argmax as f32, x.upper()[i]);
            prop_assert_eq!(x.lower()[i], x.upper()[i] + 1.0);
        }
        // A permutation of A-lines: the multiset of presences is kept.
        prop_assert_eq!(before, x.presence().iter().sum::<f32>());
    }

    #[test]
    fn resampling_to_the_same_size_is_the_identity(n in 8usize..64, d in 8usize..64, seed in 0u64..100) {
        let mut r = Rng::new(seed);
        let f = Array2::from_shape_fn((n, d), |_| r.uniform() as f32);
        prop_assert_eq!(resample(f.view(), n, d), f.clone());
        let v: Vec<f32> = (0..n).map(|_| r.uniform() as f32).collect();
        prop_assert_eq!(resample_line(&v, n), v);
    }

    #[test]
    fn resampling_keeps_constants_and_scales_depths(n in 8usize..64, m in 8usize..200, d in 16usize..128, d2 in 16usize..512, c in 0.0f32..1.0) {
        let f = Array2::from_elem((n, d), c);
        let g = resample(f.view(), m, d2);
        prop_assert!(g.iter().all(|&v| (v - c).abs() < 1e-5));
        let y = (d / 2) as f32;
        let set = SurfaceSet::new(vec![Surface::new("x", vec![y; n], vec![y; n], vec![1.0; n]).unwrap()]).unwrap();
        let r = resample_surfaces(&set, d, m, d2).unwrap();
        let s = r.get("x").unwrap();
        prop_assert_eq!(s.n_alines(), m);
        prop_assert!(s.upper().iter().all(|&u| (u - y * d2 as f32 / d as f32).abs() < 1e-3));
    }
}

#[test]
fn a_batch_holds_the_targets_of_its_samples() {
    let cfg = AceNetConfig { alines: 64, depth: 128, seam_pad: 8, ..AceNetConfig::small(Task::Ivus.objects()) };
    let s = Task::Ivus.generate_many(64, 128, 3, 2).unwrap();
    let b = Batch::new(&s, &cfg, &Device::flex()).unwrap();
    assert_eq!(b.x.dims(), [2, 1, 64, 128]);
    assert_eq!(b.coords.dims(), [2, 10, 64]);
    assert_eq!(b.masks.dims(), [2, 5, 64, 64]);
    let c = b.coords.into_data().try_to_vec::<f32>().unwrap();
    let p = b.presence.into_data().try_to_vec::<f32>().unwrap();
    for (k, sample) in s.iter().enumerate() {
        for (j, surf) in sample.surfaces.surfaces().iter().enumerate() {
            for i in 0..64 {
                assert!((c[(k * 10 + 2 * j) * 64 + i] * 128.0 - surf.upper()[i]).abs() < 1e-3);
                assert!((c[(k * 10 + 2 * j + 1) * 64 + i] * 128.0 - surf.lower()[i]).abs() < 1e-3);
                assert_eq!(p[(k * 5 + j) * 64 + i], surf.presence()[i]);
            }
        }
    }
    // Auxiliary targets at each branch's A-line factor.
    let factors: Vec<usize> = b.aux.iter().map(|a| a.2).collect();
    assert_eq!(factors, cfg.factors());
    assert_eq!(b.aux[2].0.dims(), [2, 10, 8]);
}
