//! `ModelSpec`: every name parses and prints back, bad names are refused with the name,
//! and the opened encoders are the ones named; `encode_all` says which batch failed.

use burn::prelude::Device;
use oct_acenet::data::Task;
use oct_acenet::{Error, ModelSpec, SurfaceEncoder, encode_all};
use oct_core::FrameView;

#[test]
fn names_parse_and_print_back() {
    for name in ["oct", "ivus", "oct-catheter", "classical", "classical-ivus", "guided:oct", "guided:some/folder"] {
        let spec: ModelSpec = name.parse().unwrap();
        assert_eq!(spec.to_string(), name);
    }
    assert_eq!("ivus".parse::<ModelSpec>().unwrap(), ModelSpec::Shipped(Task::Ivus));
    assert_eq!(
        "guided:oct-catheter".parse::<ModelSpec>().unwrap(),
        ModelSpec::Guided(Box::new(ModelSpec::ShippedCatheter))
    );
    assert!(!"classical-ivus".parse::<ModelSpec>().unwrap().is_learned());
    assert!("models/x".parse::<ModelSpec>().unwrap().is_learned());
}

#[test]
fn bad_names_are_refused_naming_them() {
    for name in ["", "guided:", "guided:classical", "guided:guided:oct"] {
        match name.parse::<ModelSpec>() {
            Err(Error::InvalidParameter { name: "model", value, .. }) => assert_eq!(value, name),
            other => panic!("{name:?}: {other:?}"),
        }
    }
    let dev = Device::flex();
    let missing = "no/such/model/folder".parse::<ModelSpec>().unwrap();
    let msg = missing.open(&dev, 16).err().expect("a missing folder").to_string();
    assert!(msg.contains("no/such/model/folder") && msg.contains("oct-catheter"), "{msg}");
    // A guide needs a sheath and a tissue surface: the IVUS model has none.
    match "guided:ivus".parse::<ModelSpec>().unwrap().open(&dev, 16) {
        Err(Error::InvalidParameter { name: "model", expected, .. }) => {
            assert!(expected.contains("catheter"), "{expected}")
        }
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("guided:ivus opened"),
    }
}

#[test]
fn opened_encoders_are_the_named_ones() {
    let dev = Device::flex();
    let objects = |n: &str| n.parse::<ModelSpec>().unwrap().open(&dev, 16).unwrap().objects();
    assert_eq!(objects("classical"), ["sheath", "tissue"]);
    assert_eq!(objects("classical-ivus"), ["catheter", "lumen", "wall", "plaque", "calcium"]);
    assert_eq!(objects("ivus"), ["catheter", "lumen", "wall", "plaque", "calcium"]);
    assert_eq!(objects("oct"), ["sheath", "mucosa", "submucosa", "muscularis"]);
    assert_eq!(objects("guided:oct"), ["sheath", "tissue"]);
}

#[test]
fn encode_all_batches_and_names_the_failed_batch() {
    let mut enc = "oct".parse::<ModelSpec>().unwrap().open(&Device::flex(), 16).unwrap();
    let frames: Vec<_> = (0..5).map(|s| Task::Oct.generate(96, 64, s).unwrap().image).collect();
    let views: Vec<_> = frames.iter().map(|f| FrameView::try_from(f).unwrap()).collect();
    let batched = encode_all(&mut enc, &views, 2).unwrap();
    assert_eq!(batched.len(), 5);
    for (b, f) in batched.iter().zip(&views) {
        let single = enc.encode(*f).unwrap();
        for (x, y) in b.surfaces().iter().zip(single.surfaces()) {
            let d = oct_test_support::max_abs_diff(x.upper(), y.upper());
            assert!(d < 1e-3, "{}: batched differs by {d}", x.name());
        }
    }
    // Frame 3 of another size: its batch (frames 2 and 3) is refused.
    let mut bad = frames.clone();
    bad[3] = Task::Oct.generate(96, 48, 3).unwrap().image;
    let views: Vec<_> = bad.iter().map(|f| FrameView::try_from(f).unwrap()).collect();
    let (first, err) = encode_all(&mut enc, &views, 2).unwrap_err();
    assert_eq!(first, 2, "the batch of frames 2 and 3 failed");
    assert!(matches!(err, Error::FrameShape { .. }), "{err}");
}

/// `open_acenet` gives the network of a learned name, and refuses the others by name.
#[test]
fn open_acenet_takes_learned_names_only() {
    let dev = Device::flex();
    let net = "ivus".parse::<ModelSpec>().unwrap().open_acenet(&dev).unwrap();
    assert_eq!(net.config().objects, Task::Ivus.objects().iter().map(|s| s.to_string()).collect::<Vec<_>>());
    for name in ["classical", "classical-ivus", "guided:oct"] {
        match name.parse::<ModelSpec>().unwrap().open_acenet(&dev) {
            Err(Error::InvalidParameter { name: "model", value, .. }) => assert_eq!(value, name),
            Err(e) => panic!("{name}: {e}"),
            Ok(_) => panic!("{name} opened as a network"),
        }
    }
}
