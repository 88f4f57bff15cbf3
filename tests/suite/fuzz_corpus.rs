//! Replays the committed fuzz corpus (`fuzz/corpus/<target>/`, written by
//! `fuzz/make_corpus.py`: the inputs that once panicked, aborted, hung or were trusted)
//! through the same entry points as the cargo-fuzz targets, on the stable toolchain.

#[path = "../../fuzz/harness.rs"]
#[allow(dead_code)]
mod harness;

use std::path::PathBuf;

fn replay(target: &str, f: fn(&[u8]), at_least: usize) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus").join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e} (run python3 fuzz/make_corpus.py)", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert!(files.len() >= at_least, "{}: {} files, expected at least {at_least}", dir.display(), files.len());
    for p in files {
        let data = std::fs::read(&p).unwrap();
        let r = std::panic::catch_unwind(|| f(&data));
        assert!(r.is_ok(), "{} broke an invariant", p.display());
    }
}

#[test]
fn npy_corpus() {
    replay("npy", harness::npy, 4);
}

#[test]
fn tiff_corpus() {
    replay("tiff", harness::tiff, 3);
}

#[test]
fn png_corpus() {
    replay("png", harness::png, 2);
}

#[test]
fn raw_corpus() {
    replay("raw", harness::raw, 1);
}

#[test]
fn labelme_corpus() {
    replay("labelme", harness::labelme, 4);
}

#[test]
fn model_config_corpus() {
    replay("model_config", harness::model_config, 3);
}

#[test]
fn weights_dir_corpus() {
    replay("weights_dir", harness::weights_dir, 3);
}

#[test]
fn fed_update_corpus() {
    replay("fed_update", harness::fed_update, 4);
}

#[test]
fn dicom_corpus() {
    replay("dicom", harness::dicom, 3);
}

#[test]
fn stabilizer_corpus() {
    replay("stabilizer", harness::stabilizer, 3);
}

/// Found by the `dicom` target: a few KB whose element headers claim 800-900 MB. dicom-rs
/// allocates at the declared length, so each cost 0.8-0.9 GB and about a second (a 30 s
/// timeout under ASan); the length pass refuses them first, naming the element.
#[test]
fn dicom_length_claims_past_the_file_are_refused_before_parsing() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/dicom");
    // The third: a tag whose two VR bytes are no VR, which dicom-rs reads as UN (a 4-byte
    // length: the text "Phan", 1.85 GB), found by the target after the first fix.
    // The fourth: a meta group length that covers the pixel data, so dicom-rs starts the data
    // set after it, in bytes claiming 3 GB (found after the second fix). The fifth, below: a
    // UL of 2 bytes, after which dicom-rs reads every header 2 bytes out of line (3.3 GB).
    // The sixth: a (FFFE,FFFF) tag, no item, which dicom-rs reads as a 4.26 GB UN element.
    for name in [
        "element_claims_900mb.dcm",
        "element_claims_800mb_slow.dcm",
        "unknown_vr_read_as_un.dcm",
        "meta_length_covers_pixels.dcm",
        "group_fffe_element.dcm",
    ] {
        let e = oct_core::io::dicom::read(dir.join(name)).expect_err(name).to_string();
        assert!(e.contains("declares") && e.contains("bytes, but the file has"), "{name}: {e}");
        let r = oct_core::io::open_frames(dir.join(name), &oct_core::io::StreamParams::default());
        let e = r.map(|_| ()).expect_err(name).to_string();
        assert!(e.contains("declares"), "{name}: {e}");
    }
}

#[test]
fn dicom_numeric_values_of_a_broken_length_are_refused_before_parsing() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/dicom/ul_of_two_bytes.dcm");
    for e in [
        oct_core::io::dicom::read(&p).map(|_| ()).unwrap_err().to_string(),
        oct_core::io::open_frames(&p, &oct_core::io::StreamParams::default()).map(|_| ()).unwrap_err().to_string(),
    ] {
        assert!(e.contains("(0028,0102): a UL value of 2 bytes is not a whole number of 4-byte values"), "{e}");
    }
}
