//! Tissue identification (sec. 4.7) on generated truth and edge cases.

use oct_acenet::Error;
use oct_acenet::data::Task;
use oct_acenet::tissue::{SectorClass, TissueParams, identify};
use oct_core::{Surface, SurfaceSet};

#[test]
fn layered_generated_tissue_is_healthy_wherever_it_is_in_view() {
    for seed in 0..6 {
        let s = Task::Oct.generate(512, 256, seed).unwrap();
        let sectors = identify(&s.surfaces, &TissueParams::default()).unwrap();
        assert_eq!(sectors.len(), 16);
        assert_eq!(sectors.first().unwrap().start, 0);
        assert_eq!(sectors.last().unwrap().end, 512);
        assert!(sectors.iter().all(|x| x.class != SectorClass::Suspicious), "seed {seed}: {sectors:?}");
        assert!(sectors.iter().filter(|x| x.class == SectorClass::Healthy).count() >= 14);
    }
}

#[test]
fn a_lost_submucosa_is_suspicious_and_missing_tissue_is_not_classified() {
    let n = 160;
    let mucosa_p: Vec<f32> = (0..n).map(|i| if i < 140 { 1.0 } else { 0.0 }).collect();
    let sub_p: Vec<f32> = (0..n).map(|i| if (40..80).contains(&i) { 0.0 } else { 1.0 }).collect();
    let set = SurfaceSet::new(vec![
        Surface::new("mucosa", vec![50.0; n], vec![70.0; n], mucosa_p).unwrap(),
        Surface::new("submucosa", vec![70.0; n], vec![90.0; n], sub_p).unwrap(),
    ])
    .unwrap();
    let s = identify(&set, &TissueParams { sectors: 8, ..TissueParams::default() }).unwrap();
    let codes: String = s.iter().map(|x| x.class.code()).collect();
    assert_eq!(codes, "HHSSHHH-");
    assert!((s[2].layered_fraction - 0.0).abs() < 1e-6 && (s[7].tissue_fraction - 0.0).abs() < 1e-6);
    assert!(matches!(
        identify(&set, &TissueParams { sectors: 0, ..TissueParams::default() }),
        Err(Error::InvalidParameter { .. })
    ));
    assert!(matches!(
        identify(&set, &TissueParams { min_layered: 1.5, ..TissueParams::default() }),
        Err(Error::InvalidParameter { .. })
    ));
    let p = TissueParams { layer_object: "muscularis".into(), ..TissueParams::default() };
    assert!(matches!(identify(&set, &p), Err(Error::InvalidParameter { .. })));
}
