//! Entry points shared by the fuzz targets (`fuzz/fuzz_targets/`, nightly, cargo-fuzz) and
//! the stable replay test (`tests/suite/fuzz_corpus.rs`): each takes arbitrary bytes, feeds them
//! to one reader, and panics only when an invariant breaks (a reader that panics, or an
//! accepted result above the budget it was given).

use std::path::PathBuf;

use oct_acenet::AceNetConfig;
use oct_acenet::federated::{TensorSpec, Update, Weights, aggregate};
use oct_acenet::labelme::Annotation;
use oct_core::NonFinitePolicy;
use oct_core::ScanGeometry;
use oct_core::io::raw::RawSpec;
use oct_core::io::{DType, Endian, ReadLimits, StreamParams, dicom, npy, open_frames, png, raw, tiff};

/// Budgets small enough that a fuzzer never needs gigabytes.
pub fn limits() -> ReadLimits {
    ReadLimits {
        max_bytes: 64 << 20,
        max_image_bytes: 64 << 20,
        max_shapes: 200,
        max_vertices: 20_000,
        ..ReadLimits::default()
    }
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("oct-fuzz-{}-{:?}", std::process::id(), std::thread::current().id()));
    std::fs::create_dir_all(&d).expect("scratch folder");
    d.join(name)
}

fn within(elements: usize) {
    assert!(elements as u64 * 4 <= limits().max_bytes, "accepted {elements} elements above the budget");
}

/// Frames [`frame_by_frame`] reads at most: a valid 1000-page stream is 1000 reads, which
/// is its cost by design, not a finding (a shared-strip TIFF took 43 s under ASan).
const MAX_FRAMES_READ: usize = 32;

/// The frame reader of `path` ([`open_frames`]): every frame it yields (up to
/// [`MAX_FRAMES_READ`]) has the size its [`oct_core::io::StreamInfo`] announced and finite
/// values, and there are no more frames than announced. The reader may refuse the file at
/// open or at any frame.
fn frame_by_frame(path: &std::path::Path) {
    let params = StreamParams {
        policy: NonFinitePolicy::Reject,
        limits: limits(),
        dicom: dicom::DicomParams { limits: limits(), ..dicom::DicomParams::default() },
    };
    let Ok(mut reader) = open_frames(path, &params) else { return };
    let info = reader.info().clone();
    assert!(info.frame_size.0 as u64 * info.frame_size.1 as u64 * 4 <= limits().max_bytes, "frame above the budget");
    let mut seen = 0usize;
    while seen < MAX_FRAMES_READ
        && let Ok(Some(frame)) = reader.next_frame()
    {
        seen += 1;
        assert!(seen <= info.frames, "more frames than the {} announced", info.frames);
        assert_eq!((frame.n_alines(), frame.depth()), info.frame_size, "frame {seen} is not the announced size");
        assert!(frame.view().iter().all(|v| v.is_finite()), "frame {seen} holds a non-finite value");
    }
}

/// NPY reader: the whole file, then frame by frame.
pub fn npy(data: &[u8]) {
    let p = scratch("x.npy");
    std::fs::write(&p, data).expect("write");
    if let Ok(a) = npy::read_with_limits(&p, limits()) {
        within(a.shape().iter().product());
    }
    frame_by_frame(&p);
}

/// TIFF reader: the whole file, then frame by frame.
pub fn tiff(data: &[u8]) {
    let p = scratch("x.tif");
    std::fs::write(&p, data).expect("write");
    if let Ok(a) = tiff::read_with_limits(&p, limits()) {
        within(a.shape().iter().product());
    }
    frame_by_frame(&p);
}

/// DICOM reader (`io::dicom`): the whole file, then frame by frame. Cartesian frames are
/// converted to 64 A-lines so a fuzzed image never costs a large polar resampling.
pub fn dicom(data: &[u8]) {
    let p = scratch("x.dcm");
    std::fs::write(&p, data).expect("write");
    let opts = dicom::DicomParams { limits: limits(), n_alines: 64, ..dicom::DicomParams::default() };
    if let Ok(img) = dicom::read_with(&p, &opts) {
        within(img.frames.len());
        assert!(img.frames.iter().all(|v| v.is_finite()), "a decoded DICOM frame holds a non-finite value");
    }
    frame_by_frame(&p);
}

/// The stabiliser over a short stream of small frames with fuzzed settings: header bytes
/// give the frame size (8-71 A-lines x 8-39 samples), the correlation window (below the
/// A-lines) and patch,
/// the loop check, the absolute warp and the frame count; the rest are the pixels (byte
/// 255 is NaN, which `push` must refuse). Every corrected frame keeps its shape and is
/// finite, and every warp is finite.
pub fn stabilizer(data: &[u8]) {
    use oct_denurd::{CorrelationParams, Stabilizer};
    if data.len() < 6 {
        return;
    }
    let (h, pixels) = data.split_at(6);
    let n = 8 + h[0] as usize % 64;
    let depth = 8 + h[1] as usize % 32;
    let window = 1 + h[2] as usize % (n - 1);
    let patch = 1 + h[3] as usize % 5;
    let loop_check = (h[4] % 4 != 0).then_some(1 + h[4] as usize % 5);
    let frames = 1 + (h[5] as usize % 4);
    let Ok(mut s) = Stabilizer::builder()
        .correlation(CorrelationParams { window, patch, normalize_rows: h[5] & 0x10 != 0 })
        .loop_check(loop_check)
        .absolute_warp(h[5] & 0x20 != 0)
        .parallel(false)
        .build()
    else {
        return;
    };
    for k in 0..frames {
        let frame = ndarray::Array2::from_shape_fn((n, depth), |(i, j)| {
            let b = pixels.get((k * n * depth + i * depth + j) % pixels.len().max(1)).copied().unwrap_or(0);
            if b == 255 { f32::NAN } else { b as f32 / 254.0 }
        });
        match s.push(frame.view()) {
            Ok(c) => {
                assert_eq!(c.frame.dim(), (n, depth), "a corrected frame changed shape");
                assert!(c.frame.iter().all(|v| v.is_finite()), "a corrected frame holds a non-finite value");
                assert!(c.warp.as_slice().iter().all(|v| v.is_finite()), "a warp holds a non-finite value");
            }
            // A stream of finite frames of one valid size is always corrected; only a
            // non-finite pixel is refused.
            Err(e) => {
                assert!(frame.iter().any(|v| v.is_nan()), "a finite {n} x {depth} frame {k} was refused: {e}");
                return;
            }
        }
    }
}

/// PNG reader.
pub fn png(data: &[u8]) {
    let p = scratch("x.png");
    std::fs::write(&p, data).expect("write");
    if let Ok(a) = png::read_gray_with_limits(&p, limits()) {
        assert!(a.len() as u64 <= limits().max_image_bytes);
    }
}

/// Raw reader: the first 8 bytes state the shape (two u16 dims), type and offset.
pub fn raw(data: &[u8]) {
    if data.len() < 8 {
        return;
    }
    let (h, rest) = data.split_at(8);
    let d0 = u16::from_le_bytes([h[0], h[1]]) as usize;
    let d1 = u16::from_le_bytes([h[2], h[3]]) as usize;
    let dtype = [DType::U8, DType::U16, DType::F32][h[4] as usize % 3];
    let endian = if h[5] % 2 == 0 { Endian::Little } else { Endian::Big };
    let offset = h[6] as u64;
    let p = scratch("x.raw");
    std::fs::write(&p, rest).expect("write");
    let spec = RawSpec { shape: vec![d0, d1], dtype, endian, offset };
    if let Ok(a) = raw::read_with_limits(&p, &spec, limits()) {
        within(a.shape().iter().product());
    }
}

/// LabelMe JSON, then both encodings (Cartesian polygons and polar contours).
pub fn labelme(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(a) = Annotation::parse_with_limits(text, "fuzz.json", limits()) else { return };
    if a.width == a.height
        && (16..=512).contains(&a.width)
        && let Ok(g) = ScanGeometry::builder(64, a.width / 2).output_size(a.width).build()
    {
        let labels: Vec<&str> = a.shapes.iter().map(|s| s.label.as_str()).collect();
        let _ = a.to_surfaces(&g, &labels);
    }
    let _ = a.polar_boundaries(&oct_acenet::labelme::PolarLabels::identity(), 2.0, "fuzz.json");
}

/// An ACE-Net `config.json`: parsing and validation only (a valid config would build a
/// network, which is not what is fuzzed).
pub fn model_config(data: &[u8]) {
    if let Ok(cfg) = serde_json::from_slice::<AceNetConfig>(data)
        && cfg.check().is_ok()
    {
        assert!(cfg.alines <= oct_acenet::net::MAX_ALINES && cfg.depth <= oct_acenet::net::MAX_DEPTH);
    }
}

/// A weights folder: the bytes are split at the first NUL into `index.json` and one tensor
/// file, named after the index's first tensor.
pub fn weights_dir(data: &[u8]) {
    let dir = scratch("weights");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("folder");
    let (index, tensor) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[][..]),
    };
    std::fs::write(dir.join("index.json"), index).expect("write");
    if let Ok(v) = serde_json::from_slice::<serde_json::Value>(index)
        && let Some(name) = v["tensors"][0]["name"].as_str()
        && oct_acenet::federated::check_name(name).is_ok()
    {
        std::fs::write(dir.join(format!("{name}.npy")), tensor).expect("write");
    }
    if let Ok(w) = Weights::load_dir(&dir) {
        assert!(w.tensors().iter().all(|t| t.values.iter().all(|v| v.is_finite())));
    }
}

/// A federated round: the first 8 bytes are the claimed sample count (u64, little-endian),
/// the rest a folder as in [`weights_dir`], checked against a fixed server schema and
/// averaged with an honest update, which must always be accepted.
pub fn fed_update(data: &[u8]) {
    if data.len() < 8 {
        return;
    }
    let (count, folder) = data.split_at(8);
    let n = u64::from_le_bytes(count.try_into().expect("8 bytes"));
    weights_dir(folder);
    let dir = scratch("weights");
    let expected = vec![TensorSpec { name: "fuse.weight".into(), shape: vec![2] }];
    let honest = Weights::new(vec![
        oct_acenet::federated::NamedTensor::new("fuse.weight", vec![2], vec![1.0, 2.0]).expect("tensor"),
    ])
    .expect("weights");
    let mut ups = vec![Update { site: "honest".into(), num_examples: 10, weights: honest }];
    if let Ok(w) = Weights::load_dir_expecting(&dir, &expected) {
        ups.insert(0, Update { site: "fuzz".into(), num_examples: n, weights: w });
    }
    let agg = aggregate(&expected, &ups).expect("the honest update is always valid");
    assert!(agg.accepted.contains(&"honest".to_string()));
    assert!(agg.weights.get("fuse.weight").expect("tensor").values.iter().all(|v| v.is_finite()));
}
