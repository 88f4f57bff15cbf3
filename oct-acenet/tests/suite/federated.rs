//! Federated aggregation, partitions, weight folders and sites.

use burn::prelude::*;
use oct_acenet::data::{SHARED_OBJECTS, Task};
use oct_acenet::federated::{
    MAX_WEIGHT_MAGNITUDE, NamedTensor, Part, Partition, Schedule, Site, SiteSpec, Strategy, Update, Weights, aggregate,
    validate_update,
};
use oct_acenet::train::{Stage, TrainParams};
use oct_acenet::{AceNetConfig, Error};
use proptest::prelude::*;

fn tiny() -> AceNetConfig {
    AceNetConfig::tiny(&SHARED_OBJECTS)
}

/// The tiny network of seed `seed`.
fn model(seed: u64) -> oct_acenet::AceNet {
    tiny().init_seeded(&Device::flex(), seed).unwrap()
}

fn w(name: &str, v: &[f32]) -> Weights {
    Weights::new(vec![NamedTensor::new(name, vec![v.len()], v.to_vec()).unwrap()]).unwrap()
}

fn upd(site: &str, n: u64, weights: Weights) -> Update {
    Update { site: site.into(), num_examples: n, weights }
}

#[test]
fn weights_round_trip_through_a_model() {
    let a = Weights::from_model(&model(1)).unwrap();
    let b = Weights::from_model(&model(2)).unwrap();
    assert!(a.len() > 20, "every parameter and BatchNorm statistic: {}", a.len());
    assert!(a.max_abs_diff(&b).unwrap() > 1e-3, "two seeds give different weights");
    let loaded = a.apply_to(model(2), Part::All, &Partition::default()).unwrap();
    assert!(Weights::from_model(&loaded).unwrap() == a);
}

#[test]
fn the_default_partition_keeps_the_backbone_local() {
    let p = Partition::default();
    let a = Weights::from_model(&model(1)).unwrap();
    let local = a.select(Part::Local, &p);
    let shared = a.select(Part::Shared, &p);
    assert!(!local.is_empty() && !shared.is_empty());
    assert_eq!(local.len() + shared.len(), a.len());
    assert!(local.tensors().iter().all(|t| t.name.starts_with("backbone.")
        || t.name.ends_with(".running_mean")
        || t.name.ends_with(".running_var")));
    assert!(shared.tensors().iter().all(|t| !t.name.starts_with("backbone.") && !t.name.contains("running_")));
    let strict = Partition::backbone_only();
    assert!(a.select(Part::Shared, &strict).tensors().iter().any(|t| t.name == "fuse_norm.running_mean"));
    assert!(shared.tensors().iter().any(|t| t.name.starts_with("coords")));
    assert!(shared.tensors().iter().any(|t| t.name.starts_with("branches.")));
    // Loading only the shared part leaves the backbone exactly as it was.
    let m2 = model(2);
    let before = Weights::from_model(&m2).unwrap();
    let after = Weights::from_model(&a.apply_to(m2.clone(), Part::Shared, &p).unwrap()).unwrap();
    assert!(after.select(Part::Local, &p) == before.select(Part::Local, &p));
    assert!(after.select(Part::Shared, &p) == shared);
    // ... and a shared-only folder is enough for it.
    let after2 = Weights::from_model(&shared.apply_to(m2.clone(), Part::Shared, &p).unwrap()).unwrap();
    assert!(after2 == after);
    // but not for a full load.
    assert!(matches!(shared.apply_to(m2, Part::All, &p), Err(Error::Model { .. })));
}

#[test]
fn apply_refuses_a_shape_that_differs() {
    let mut other = tiny();
    other.nx = 12;
    let dev = Device::flex();
    let wrong = Weights::from_model(&other.init(&dev).unwrap()).unwrap();
    let err = wrong.apply_to(model(1), Part::All, &Partition::default()).unwrap_err();
    assert!(err.to_string().contains("shape"), "{err}");
}

#[test]
fn weight_folders_round_trip_and_refuse_bad_files() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("weights");
    let a = Weights::from_model(&model(3)).unwrap();
    a.save_dir(&dir, false).unwrap();
    assert!(Weights::load_dir(&dir).unwrap() == a);
    // Nothing is overwritten without asking.
    assert!(matches!(a.save_dir(&dir, false), Err(Error::Model { .. })));
    a.save_dir(&dir, true).unwrap();

    let first = &a.tensors()[0].name;
    let npy = dir.join(format!("{first}.npy"));
    let good = std::fs::read(&npy).unwrap();
    // Truncated tensor file.
    std::fs::write(&npy, &good[..good.len() - 3]).unwrap();
    let e = Weights::load_dir(&dir).unwrap_err().to_string();
    assert!(e.contains(first.as_str()), "{e}");
    // Wrong dtype (u8).
    let arr = ndarray::ArrayD::<u8>::zeros(a.tensors()[0].shape.clone());
    oct_core::io::npy::write(&npy, arr.view(), oct_core::io::WriteMode::Overwrite).unwrap();
    let e = Weights::load_dir(&dir).unwrap_err().to_string();
    assert!(e.contains("f32"), "{e}");
    std::fs::write(&npy, &good).unwrap();
    // A hostile name in the index.
    let idx = dir.join("index.json");
    let text = std::fs::read_to_string(&idx).unwrap();
    std::fs::write(&idx, text.replacen(first.as_str(), "../../etc/passwd", 1)).unwrap();
    let e = Weights::load_dir(&dir).unwrap_err().to_string();
    assert!(e.contains("tensor name"), "{e}");
    // A malformed index.
    std::fs::write(&idx, "{").unwrap();
    assert!(Weights::load_dir(&dir).unwrap_err().to_string().contains("malformed"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn fedavg_weights_by_sample_count() {
    let spec = w("coords.weight", &[0.0, 0.0]).spec();
    let agg = aggregate(
        &spec,
        &[upd("a", 3, w("coords.weight", &[1.0, -1.0])), upd("b", 1, w("coords.weight", &[5.0, 3.0]))],
    )
    .unwrap();
    assert_eq!(agg.weights.get("coords.weight").unwrap().values, vec![2.0, 0.0]);
    assert_eq!(agg.accepted, vec!["a", "b"]);
    assert_eq!(agg.total_examples, 4);
}

#[test]
fn a_bad_update_is_refused_by_name_and_the_others_still_count() {
    let spec = w("fuse.weight", &[0.0, 0.0]).spec();
    let good = upd("oct", 10, w("fuse.weight", &[1.0, 2.0]));
    let cases = [
        (upd("nan", 10, w("fuse.weight", &[f32::NAN, 1.0])), "value 0 is NaN"),
        (upd("inf", 10, w("fuse.weight", &[1.0, f32::INFINITY])), "value 1 is inf"),
        (upd("shape", 10, w("fuse.weight", &[1.0, 2.0, 3.0])), "shape 3, expected 2"),
        (upd("missing", 10, w("other.weight", &[1.0, 2.0])), "missing"),
        // Finite but beyond any trained float32 weight: the poisoned update of issue 47.
        (upd("huge", 10, w("fuse.weight", &[3e38, 3e38])), "value 0 is 3e38, above 1e6"),
        (upd("zero", 0, w("fuse.weight", &[1.0, 2.0])), "0 training samples"),
        (upd("oct", 10, w("fuse.weight", &[7.0, 7.0])), "second update"),
    ];
    for (bad, why) in cases {
        let site = bad.site.clone();
        let agg = aggregate(&spec, &[good.clone(), bad]).unwrap();
        assert_eq!(agg.accepted, vec!["oct"], "{site}");
        assert_eq!(agg.weights.get("fuse.weight").unwrap().values, vec![1.0, 2.0], "{site}");
        assert_eq!(agg.refused.len(), 1);
        let msg = agg.refused[0].error.to_string();
        assert!(msg.contains(&format!("site `{site}`")) && msg.contains(why), "{msg}");
        assert!(!msg.contains("tensor `-`"), "{msg}");
    }
    // Just at the magnitude limit is an update like any other.
    let edge = upd("edge", 10, w("fuse.weight", &[MAX_WEIGHT_MAGNITUDE, -MAX_WEIGHT_MAGNITUDE]));
    assert!(validate_update(&spec, &edge).is_ok());
    // An extra tensor is refused too (PartialFed: a backbone must not reach the server's average).
    let mut t = w("fuse.weight", &[1.0, 2.0]).tensors().to_vec();
    t.push(NamedTensor::new("backbone.stem.weight", vec![1], vec![0.5]).unwrap());
    let extra = upd("leaky", 5, Weights::new(t).unwrap());
    let e = validate_update(&spec, &extra).unwrap_err().to_string();
    assert!(e.contains("backbone.stem.weight") && e.contains("not expected"), "{e}");
    // All bad: an error that lists them.
    let e = aggregate(&spec, &[upd("x", 0, w("fuse.weight", &[1.0, 2.0]))]).unwrap_err();
    assert!(matches!(e, Error::NoValidUpdates { .. }), "{e}");
}

#[test]
fn the_schedule_pretrains_with_fedavg_then_fine_tunes_partially() {
    let s = Schedule { pretrain_rounds: 2, finetune_rounds: 3 };
    assert_eq!(s.rounds(), 5);
    let got: Vec<_> = (0..5).map(|r| (s.strategy(r), Schedule::stage(r, 3))).collect();
    assert_eq!(got[1], (Strategy::FedAvg, Stage::Early));
    assert_eq!(got[2], (Strategy::PartialFed, Stage::Early));
    assert_eq!(got[3], (Strategy::PartialFed, Stage::FineTune));
    assert_eq!(Strategy::parse("partial").unwrap(), Strategy::PartialFed);
    assert!(Strategy::parse("fedprox").is_err());
    assert_eq!(Strategy::LocalOnly.part(), None);
}

#[test]
fn shared_labels_map_both_modalities() {
    let oct = Task::Oct.generate(128, 128, 4).unwrap();
    let s = oct.clone().into_shared(Task::Oct).unwrap();
    let names: Vec<_> = s.surfaces.surfaces().iter().map(|x| x.name().to_string()).collect();
    assert_eq!(names, SHARED_OBJECTS);
    let (sheath, mucosa) = (oct.surfaces.get("sheath").unwrap(), oct.surfaces.get("mucosa").unwrap());
    let lumen = s.surfaces.get("lumen").unwrap();
    let tissue = s.surfaces.get("tissue").unwrap();
    for i in 0..128 {
        assert_eq!(lumen.upper()[i], sheath.lower()[i]);
        assert_eq!(lumen.lower()[i], mucosa.upper()[i]);
        assert_eq!(tissue.upper()[i], mucosa.upper()[i]);
        assert_eq!(tissue.lower()[i], oct.surfaces.get("muscularis").unwrap().lower()[i]);
        if mucosa.upper()[i] - sheath.lower()[i] <= 0.5 {
            assert_eq!(lumen.presence()[i], 0.0, "no lumen where the tissue touches the sheath");
        }
    }
    let ivus = Task::Ivus.generate(128, 128, 4).unwrap();
    let s = ivus.clone().into_shared(Task::Ivus).unwrap();
    assert_eq!(s.surfaces.get("tissue").unwrap().lower(), ivus.surfaces.get("wall").unwrap().lower());
    // A sample of one modality cannot be relabelled as the other.
    assert!(ivus.into_shared(Task::Oct).is_err());
}

fn site(task: Task, seed: u64) -> Site {
    let spec = SiteSpec { name: task.name().into(), task, train_size: 8, test_size: 4, seed };
    Site::new(spec, tiny(), TrainParams::default(), 4, 7, &Device::flex()).unwrap()
}

#[test]
fn sites_train_and_partialfed_keeps_each_backbone() {
    let p = Partition::default();
    let mut a = site(Task::Oct, 1);
    let mut b = site(Task::Ivus, 2);
    // The broadcast initial model.
    b.load_global(&a.weights().unwrap(), Part::All, &p).unwrap();
    assert!(a.weights().unwrap() == b.weights().unwrap());
    let before = a.weights().unwrap();
    assert!(a.train_epochs(0, Stage::Early).unwrap_err().to_string().contains("untrained"));
    let l0 = a.train_epochs(1, Stage::Early).unwrap();
    let l1 = a.train_epochs(3, Stage::Early).unwrap();
    assert!(l1.total < l0.total, "local training lowers the loss: {} -> {}", l0.total, l1.total);
    assert_eq!(a.progress().epochs, 4);
    assert_eq!(a.progress().steps, 8);
    b.train_epochs(1, Stage::Early).unwrap();
    assert!(a.weights().unwrap().max_abs_diff(&before).unwrap() > 0.0);

    // A PartialFed round.
    let ua = a.update(Strategy::PartialFed, &p).unwrap().unwrap();
    let ub = b.update(Strategy::PartialFed, &p).unwrap().unwrap();
    assert!(ua.weights.tensors().iter().all(|t| !t.name.starts_with("backbone.")), "the backbone never leaves");
    let spec = a.weights().unwrap().select(Part::Shared, &p).spec();
    let agg = aggregate(&spec, &[ua.clone(), ub.clone()]).unwrap();
    let a_local = a.weights().unwrap().select(Part::Local, &p);
    let b_local = b.weights().unwrap().select(Part::Local, &p);
    a.load_global(&agg.weights, Part::Shared, &p).unwrap();
    b.load_global(&agg.weights, Part::Shared, &p).unwrap();
    assert!(a.weights().unwrap().select(Part::Local, &p) == a_local);
    assert!(b.weights().unwrap().select(Part::Local, &p) == b_local);
    assert!(a_local != b_local, "the two sites trained different backbones");
    assert!(a.weights().unwrap().select(Part::Shared, &p) == agg.weights);
    assert!(b.weights().unwrap().select(Part::Shared, &p) == agg.weights);
    // Training continues after the load (parameter identities kept for the optimizer).
    let l2 = a.train_epochs(1, Stage::FineTune).unwrap();
    assert!(l2.total.is_finite());
    let scores = a.evaluate(a.test_set()).unwrap();
    assert_eq!(scores.len(), 3);
    assert!(scores.iter().all(|s| (0.0..=1.0).contains(&s.dice) && s.mbd >= 0.0));
}

#[test]
fn a_site_needs_the_shared_label_set() {
    let spec = SiteSpec { name: "x".into(), task: Task::Oct, train_size: 2, test_size: 1, seed: 1 };
    let cfg = AceNetConfig::tiny(Task::Oct.objects());
    assert!(matches!(Site::new(spec, cfg, TrainParams::default(), 2, 1, &Device::flex()), Err(Error::Config { .. })));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn fedavg_is_a_convex_combination_independent_of_order(
        vals in proptest::collection::vec((proptest::collection::vec(-100f32..100.0, 3), 1u64..1000), 1..6)
    ) {
        let spec = w("t", &[0.0; 3]).spec();
        let ups: Vec<Update> = vals.iter().enumerate().map(|(i, (v, n))| upd(&format!("s{i}"), *n, w("t", v))).collect();
        let agg = aggregate(&spec, &ups).unwrap();
        let mut rev = ups.clone();
        rev.reverse();
        let agg2 = aggregate(&spec, &rev).unwrap();
        let (x, y) = (&agg.weights.get("t").unwrap().values, &agg2.weights.get("t").unwrap().values);
        for k in 0..3 {
            let lo = vals.iter().map(|(v, _)| v[k]).fold(f32::INFINITY, f32::min);
            let hi = vals.iter().map(|(v, _)| v[k]).fold(f32::NEG_INFINITY, f32::max);
            prop_assert!(x[k] >= lo - 1e-3 && x[k] <= hi + 1e-3);
            prop_assert!((x[k] - y[k]).abs() <= 1e-4 * (1.0 + x[k].abs()));
        }
    }

    /// The aggregate is the sample-weighted mean (eq. 3.5), computed here in f64 from the
    /// updates: with counts drawn far apart (1 to 10^6), an unweighted mean misses it.
    #[test]
    fn fedavg_is_the_sample_weighted_mean(
        vals in proptest::collection::vec((proptest::collection::vec(-100f32..100.0, 3), 0u32..7), 2..6)
    ) {
        let spec = w("t", &[0.0; 3]).spec();
        // Counts 10^0 .. 10^6: unequal on purpose.
        let counts: Vec<u64> = vals.iter().map(|(_, e)| 10u64.pow(*e)).collect();
        let ups: Vec<Update> =
            vals.iter().zip(&counts).enumerate().map(|(i, ((v, _), n))| upd(&format!("s{i}"), *n, w("t", v))).collect();
        let agg = aggregate(&spec, &ups).unwrap();
        let total: u64 = counts.iter().sum();
        prop_assert_eq!(agg.total_examples, total);
        let got = &agg.weights.get("t").unwrap().values;
        for k in 0..3 {
            let want: f64 =
                vals.iter().zip(&counts).map(|((v, _), &n)| f64::from(v[k]) * n as f64).sum::<f64>() / total as f64;
            prop_assert!((f64::from(got[k]) - want).abs() <= 1e-4 * (1.0 + want.abs()), "tensor value {k}: {} vs {want}", got[k]);
        }
    }

    #[test]
    fn fedavg_of_identical_updates_is_the_identity(v in proptest::collection::vec(-1e3f32..1e3, 4), n in proptest::collection::vec(1u64..10_000, 2..5)) {
        let spec = w("t", &[0.0; 4]).spec();
        let ups: Vec<Update> = n.iter().enumerate().map(|(i, &k)| upd(&format!("s{i}"), k, w("t", &v))).collect();
        let agg = aggregate(&spec, &ups).unwrap();
        for (a, b) in agg.weights.get("t").unwrap().values.iter().zip(&v) {
            prop_assert!((a - b).abs() <= 1e-4 * (1.0 + b.abs()));
        }
    }
}

#[test]
fn a_site_with_its_own_samples_checks_their_labels() {
    let spec = SiteSpec { name: "own".into(), task: Task::Ivus, train_size: 0, test_size: 0, seed: 1 };
    let dev = Device::flex();
    let good: Vec<_> = (0..3).map(|k| Task::Ivus.generate_shared(64, 128, k).unwrap()).collect();
    let site = Site::with_samples(
        spec.clone(),
        tiny(),
        TrainParams::default(),
        2,
        1,
        good[..2].to_vec(),
        good[2..].to_vec(),
        &dev,
    )
    .unwrap();
    assert_eq!((site.spec.train_size, site.spec.test_size, site.num_examples()), (2, 1, 2));
    let raw = vec![Task::Ivus.generate(64, 128, 9).unwrap()]; // IVUS labels, not the shared ones
    let e = Site::with_samples(spec.clone(), tiny(), TrainParams::default(), 2, 1, raw, vec![], &dev).err().unwrap();
    assert!(e.to_string().contains("catheter, lumen, tissue"), "{e}");
    assert!(Site::with_samples(spec, tiny(), TrainParams::default(), 2, 1, vec![], vec![], &dev).is_err());
}

#[test]
fn a_site_store_creates_saves_and_restores_a_site() {
    use oct_acenet::federated::{NewSite, SiteStore};
    let tmp = tempfile::tempdir().unwrap();
    let store = SiteStore::new(tmp.path().join("oct"));
    std::fs::create_dir_all(store.dir()).unwrap();
    let dev = Device::flex();
    let received = Weights::from_model(&model(3)).unwrap();
    let new = NewSite { task: Some(Task::Oct), data: None, tiny: true, train_size: 6, test_size: 2, batch: 3, seed: 5 };
    // The first round must send the whole model, and a new site needs its modality.
    assert!(matches!(store.open(&received, Part::Shared, &new, &dev), Err(Error::Model { .. })));
    let no_task = NewSite { task: None, ..new.clone() };
    assert!(matches!(store.open(&received, Part::All, &no_task, &dev), Err(Error::InvalidParameter { .. })));
    assert!(!store.exists());

    let (mut site, batch) = store.open(&received, Part::All, &new, &dev).unwrap();
    assert_eq!((batch, site.spec.name.as_str()), (3, "oct"));
    assert!(site.weights().unwrap() == received, "a new site starts from the received model");
    site.train_epochs(1, Stage::Early).unwrap();
    store.save(&site, batch, None).unwrap();
    assert!(store.exists());
    assert!(!store.dir().join(".saving").exists(), "the staging folder is gone after a save");
    let record = store.record().unwrap();
    assert_eq!(record.progress, site.progress());
    assert_eq!((record.batch, record.spec.train_size), (3, 6));

    // Reopened: the trained network and its progress, whatever the round sends.
    let (again, batch) = store.open(&received, Part::Shared, &new, &dev).unwrap();
    assert_eq!(batch, 3);
    assert_eq!(again.progress(), site.progress());
    let d = again.weights().unwrap().max_abs_diff(&site.weights().unwrap()).unwrap();
    assert!(d < 1e-6, "restored weights differ by {d}");
    assert!(again.weights().unwrap().max_abs_diff(&received).unwrap() > 0.0);

    // A corrupt site.json is a typed error naming the file.
    std::fs::write(store.dir().join("site.json"), "{ not json").unwrap();
    match store.open(&received, Part::Shared, &new, &dev) {
        Err(Error::Model { path, .. }) => assert!(path.ends_with("site.json"), "{path}"),
        other => panic!("expected Error::Model, got {:?}", other.map(|_| ())),
    }
}

#[test]
fn a_federation_round_trains_locally_then_shares_by_strategy() {
    use oct_acenet::federated::Federation;
    let p = Partition::default();
    assert!(matches!(Federation::new(vec![], p.clone()), Err(Error::InvalidParameter { .. })));
    let mut fed = Federation::new(vec![site(Task::Oct, 1), site(Task::Ivus, 2)], p.clone()).unwrap();
    fed.broadcast(&Weights::from_model(&model(4)).unwrap()).unwrap();
    // FedAvg: afterwards every site holds the same whole model.
    let out = fed.round(Strategy::FedAvg, Stage::Early, 1, true).unwrap();
    assert_eq!((out.losses.len(), out.local_scores.len()), (2, 2));
    let agg = out.aggregation.expect("FedAvg aggregates");
    assert!(agg.refused.is_empty());
    assert!(fed.sites()[0].weights().unwrap() == fed.sites()[1].weights().unwrap());
    // PartialFed: the shared part is common, the backbones stay apart.
    fed.round(Strategy::PartialFed, Stage::Early, 1, false).unwrap();
    let (a, b) = (fed.sites()[0].weights().unwrap(), fed.sites()[1].weights().unwrap());
    assert!(a.select(Part::Shared, &p) == b.select(Part::Shared, &p));
    assert!(a.select(Part::Local, &p) != b.select(Part::Local, &p));
    // Local only: nothing is aggregated and the shared parts drift apart.
    let out = fed.round(Strategy::LocalOnly, Stage::Early, 1, true).unwrap();
    assert!(out.aggregation.is_none() && out.local_scores.is_empty());
    let (a, b) = (fed.sites()[0].weights().unwrap(), fed.sites()[1].weights().unwrap());
    assert!(a.select(Part::Shared, &p) != b.select(Part::Shared, &p));
}
