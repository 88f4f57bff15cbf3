//! File I/O: round trips, refusals to overwrite, hostile and truncated input.

use std::path::PathBuf;

use ndarray::{Array2, Array3, ArrayD, IxDyn};
use oct_core::io::raw::RawSpec;
use oct_core::io::{self, ArrayData, DType, Endian, ReadLimits, WriteMode, npy, png, raw, tiff};
use oct_core::{Error, NonFinitePolicy};
use proptest::prelude::*;

/// A fresh path `name` inside a temporary folder that is removed when the guard drops.
fn tmp(name: &str) -> (tempfile::TempDir, PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join(name);
    (t, p)
}

fn npy_bytes(header: &str, data: &[u8]) -> Vec<u8> {
    let mut h = header.as_bytes().to_vec();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(b' ');
    }
    h.push(b'\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(&h);
    out.extend_from_slice(data);
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn npy_round_trip_all_types(a in 1usize..6, b in 1usize..9, c in 1usize..7, seed in any::<u32>()) {
        let f = ArrayD::from_shape_fn(IxDyn(&[a, b, c]), |i| (i[0] * 100 + i[1] * 10 + i[2]) as f32 * 0.5 + seed as f32);
        let (_tmp_p, p) = tmp(&format!("rt-{a}-{b}-{c}-{seed}.npy"));
        npy::write(&p, f.view(), WriteMode::CreateNew).unwrap();
        prop_assert_eq!(npy::read(&p).unwrap(), ArrayData::F32(f.clone()));
        let u = f.mapv(|v| (v as u32 % 65536) as u16);
        npy::write(&p, u.view(), WriteMode::Overwrite).unwrap();
        prop_assert_eq!(npy::read(&p).unwrap(), ArrayData::U16(u));
        let u8s = Array2::from_shape_fn((a, b), |(i, j)| (i * 7 + j) as u8).into_dyn();
        npy::write(&p, u8s.view(), WriteMode::Overwrite).unwrap();
        prop_assert_eq!(npy::read(&p).unwrap(), ArrayData::U8(u8s));
        std::fs::remove_file(&p).unwrap();
    }
}

#[test]
fn writers_never_overwrite_unless_asked() {
    let (_tmp_p, p) = tmp("keep.npy");
    std::fs::write(&p, b"precious").unwrap();
    let a = Array2::<f32>::zeros((2, 2)).into_dyn();
    assert!(matches!(npy::write(&p, a.view(), WriteMode::CreateNew), Err(Error::WouldOverwrite { .. })));
    let s = Array3::<u8>::zeros((1, 2, 2));
    assert!(matches!(tiff::write(&p, s.view(), WriteMode::CreateNew), Err(Error::WouldOverwrite { .. })));
    assert!(matches!(
        png::write_gray(&p, Array2::<u8>::zeros((2, 2)).view(), WriteMode::CreateNew),
        Err(Error::WouldOverwrite { .. })
    ));
    assert!(matches!(
        raw::write(&p, a.view(), Endian::Little, WriteMode::CreateNew),
        Err(Error::WouldOverwrite { .. })
    ));
    assert_eq!(std::fs::read(&p).unwrap(), b"precious");
    npy::write(&p, a.view(), WriteMode::Overwrite).unwrap();
    assert_eq!(npy::read(&p).unwrap().shape(), &[2, 2]);
    // No temporary file is left behind.
    let leftovers = std::fs::read_dir(p.parent().unwrap())
        .unwrap()
        .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().starts_with(".keep.npy.tmp-"))
        .count();
    assert_eq!(leftovers, 0);
}

#[test]
fn npy_hostile_headers_are_refused_before_allocating() {
    // Claims 10^12 f32 elements in a 200-byte file.
    let (_tmp_p, p) = tmp("huge.npy");
    std::fs::write(&p, npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (1000000, 1000000), }", &[0; 16]))
        .unwrap();
    assert!(matches!(npy::read(&p), Err(Error::TooLarge { claimed, .. }) if claimed == 4_000_000_000_000));
    // Overflowing shape product.
    std::fs::write(&p, npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (18446744073709551615, 18446744073709551615, 18446744073709551615), }", &[])).unwrap();
    assert!(matches!(npy::read(&p), Err(Error::Format { .. } | Error::TooLarge { .. })));
    // Within limits but truncated: says how much is missing and from where.
    std::fs::write(&p, npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (4, 4), }", &[0; 20])).unwrap();
    match npy::read(&p) {
        Err(Error::Truncated { offset, needed, available, .. }) => {
            assert_eq!((offset, needed, available), (npy::read_header(&p).unwrap().data_offset, 64, 20))
        }
        other => panic!("expected Truncated, got {other:?}"),
    }
    // A small explicit limit.
    std::fs::write(&p, npy_bytes("{'descr': '|u1', 'fortran_order': False, 'shape': (4, 4), }", &[0; 16])).unwrap();
    assert!(npy::read(&p).is_ok());
    assert!(matches!(
        npy::read_with_limits(&p, ReadLimits { max_bytes: 15, ..ReadLimits::default() }),
        Err(Error::TooLarge { .. })
    ));
}

#[test]
fn npy_malformed_files_say_what_and_where() {
    let (_tmp_p, p) = tmp("bad.npy");
    for (bytes, needle) in [
        (b"\x93NUMPX\x01\x00\x00\x00".to_vec(), "magic"),
        (b"\x93NUM".to_vec(), "preamble"),
        (npy_bytes("{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }", &[0; 16]), "'<f8'"),
        (npy_bytes("{'descr': '<f4', 'fortran_order': Maybe, 'shape': (2,), }", &[0; 8]), "fortran_order"),
        (npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (2, -1), }", &[0; 8]), "-1"),
        (npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (2,), 'x': 1}", &[0; 8]), "'x'"),
        (npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }", &[0; 9]), "trailing"),
        (b"\x93NUMPY\x09\x00\x00\x00".to_vec(), "version"),
        (b"\x93NUMPY\x01\x00\xff\xff".to_vec(), "ends first"),
    ] {
        std::fs::write(&p, &bytes).unwrap();
        let e = npy::read(&p).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains(needle) && msg.contains("bad.npy"), "{msg} should mention {needle}");
    }
}

#[test]
fn npy_big_endian_and_fortran_order_are_read_correctly() {
    let (_tmp_p, p) = tmp("be.npy");
    let vals = [1.5f32, -2.0, 3.25, 4.0, 5.0, 6.0];
    let data: Vec<u8> = vals.iter().flat_map(|v| v.to_be_bytes()).collect();
    std::fs::write(&p, npy_bytes("{'descr': '>f4', 'fortran_order': True, 'shape': (2, 3), }", &data)).unwrap();
    let a = match npy::read(&p).unwrap() {
        ArrayData::F32(a) => a,
        other => panic!("{other:?}"),
    };
    // Fortran order: element (i, j) is at j * 2 + i.
    assert_eq!(a.shape(), &[2, 3]);
    assert_eq!(a[[0, 1]], 3.25);
    assert_eq!(a[[1, 0]], -2.0);
    assert_eq!(a[[1, 2]], 6.0);
}

#[test]
fn tiff_stacks_round_trip_in_all_types() {
    let s = Array3::from_shape_fn((3, 5, 7), |(k, i, j)| (k * 35 + i * 7 + j) as f32 + 0.25);
    let (_tmp_p, p) = tmp("stack.tif");
    tiff::write(&p, s.view(), WriteMode::CreateNew).unwrap();
    assert_eq!(tiff::read(&p).unwrap(), ArrayData::F32(s.clone().into_dyn()));
    let s16 = s.mapv(|v| (v * 100.0) as u16);
    tiff::write(&p, s16.view(), WriteMode::Overwrite).unwrap();
    assert_eq!(tiff::read(&p).unwrap(), ArrayData::U16(s16.into_dyn()));
    let s8 = s.mapv(|v| v as u8);
    tiff::write(&p, s8.view(), WriteMode::Overwrite).unwrap();
    assert_eq!(tiff::read(&p).unwrap(), ArrayData::U8(s8.into_dyn()));
    let stream = io::read_stream(&p, NonFinitePolicy::Reject).unwrap();
    assert_eq!((stream.n_frames(), stream.n_alines(), stream.depth()), (3, 5, 7));
}

/// A minimal little-endian TIFF whose one IFD claims `w x h` f32 pixels at offset 8.
fn tiny_tiff(w: u32, h: u32, data_len: usize) -> Vec<u8> {
    let ifd_off = 8 + data_len as u32;
    let mut b = b"II\x2a\x00".to_vec();
    b.extend_from_slice(&ifd_off.to_le_bytes());
    b.extend(std::iter::repeat_n(0u8, data_len));
    let entries: [(u16, u16, u32, u32); 9] = [
        (256, 4, 1, w),                                     // ImageWidth
        (257, 4, 1, h),                                     // ImageLength
        (258, 3, 1, 32),                                    // BitsPerSample
        (259, 3, 1, 1),                                     // Compression none
        (262, 3, 1, 1),                                     // BlackIsZero
        (273, 4, 1, 8),                                     // StripOffsets
        (278, 4, 1, h),                                     // RowsPerStrip
        (279, 4, 1, w.saturating_mul(h).saturating_mul(4)), // StripByteCounts
        (339, 3, 1, 3),                                     // SampleFormat float
    ];
    b.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    for (tag, ty, count, val) in entries {
        b.extend_from_slice(&tag.to_le_bytes());
        b.extend_from_slice(&ty.to_le_bytes());
        b.extend_from_slice(&count.to_le_bytes());
        if ty == 3 {
            b.extend_from_slice(&(val as u16).to_le_bytes());
            b.extend_from_slice(&[0, 0]);
        } else {
            b.extend_from_slice(&val.to_le_bytes());
        }
    }
    b.extend_from_slice(&0u32.to_le_bytes());
    b
}

#[test]
fn tiff_hostile_and_truncated_files_are_refused() {
    let (_tmp_p, p) = tmp("hostile.tif");
    std::fs::write(&p, tiny_tiff(2, 2, 16)).unwrap();
    assert_eq!(tiff::read(&p).unwrap().shape(), &[1, 2, 2]);
    // Claims 60000 x 60000 f32 (14.4 GB) in a tiny file.
    std::fs::write(&p, tiny_tiff(60_000, 60_000, 16)).unwrap();
    assert!(matches!(tiff::read(&p), Err(Error::TooLarge { .. })));
    // Claims 4000 x 4000 f32 (64 MB, within the limits) in a 140-byte file: no codec
    // expands that much, and the message says so rather than "truncated".
    std::fs::write(&p, tiny_tiff(4000, 4000, 16)).unwrap();
    let e = tiff::read(&p).unwrap_err().to_string();
    assert!(e.contains("compression bomb") && e.contains("hostile.tif"), "{e}");
    // Claims 64 x 64 but holds 16 bytes of pixels.
    std::fs::write(&p, tiny_tiff(64, 64, 16)).unwrap();
    let e = tiff::read(&p).unwrap_err();
    assert!(matches!(e, Error::Format { .. } | Error::Truncated { .. }), "{e}");
    // Not a TIFF at all.
    std::fs::write(&p, b"GIF89a....").unwrap();
    assert!(matches!(tiff::read(&p), Err(Error::Format { .. })));
    let full = {
        let s = Array3::<u16>::ones((2, 8, 8));
        let (_tmp_q, q) = tmp("full.tif");
        tiff::write(&q, s.view(), WriteMode::CreateNew).unwrap();
        std::fs::read(&q).unwrap()
    };
    std::fs::write(&p, &full[..full.len() / 2]).unwrap();
    assert!(tiff::read(&p).is_err());
}

#[test]
fn raw_files_need_the_exact_stated_size() {
    let (_tmp_p, p) = tmp("frames.raw");
    let a = Array3::from_shape_fn((2, 3, 4), |(k, i, j)| (k * 12 + i * 4 + j) as u16 * 300).into_dyn();
    for endian in [Endian::Little, Endian::Big] {
        raw::write(&p, a.view(), endian, WriteMode::Overwrite).unwrap();
        let spec = RawSpec { shape: vec![2, 3, 4], dtype: DType::U16, endian, offset: 0 };
        assert_eq!(raw::read(&p, &spec).unwrap(), ArrayData::U16(a.clone()));
    }
    let wrong = RawSpec { shape: vec![2, 3, 5], dtype: DType::U16, endian: Endian::Big, offset: 0 };
    assert!(matches!(raw::read(&p, &wrong), Err(Error::Truncated { needed: 60, available: 48, .. })));
    let small = RawSpec { shape: vec![2, 3, 3], dtype: DType::U16, endian: Endian::Big, offset: 0 };
    assert!(matches!(raw::read(&p, &small), Err(Error::Format { .. })));
    let f32s = RawSpec { shape: vec![2, 3, 2], dtype: DType::F32, endian: Endian::Big, offset: 0 };
    assert!(raw::read(&p, &f32s).is_ok(), "same byte count, different type: allowed, caller's statement");
    let huge = RawSpec { shape: vec![1 << 20, 1 << 20], dtype: DType::F32, endian: Endian::Big, offset: 0 };
    assert!(matches!(raw::read(&p, &huge), Err(Error::TooLarge { .. })));
    assert!(raw::read(&p, &RawSpec { shape: vec![0], ..wrong }).is_err());
}

#[test]
fn png_pictures_decode_with_their_size() {
    let (_tmp_p, p) = tmp("pic.png");
    let img = Array2::from_shape_fn((30, 50), |(i, j)| (i * j) as f32);
    png::write_mapped(&p, img.view(), &oct_core::display::DisplayMap::default(), WriteMode::CreateNew).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    // IHDR: width and height, big-endian, at bytes 16..24.
    assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 50);
    assert_eq!(u32::from_be_bytes(bytes[20..24].try_into().unwrap()), 30);
}

#[test]
fn streams_from_files_apply_the_non_finite_policy() {
    let (_tmp_p, p) = tmp("nan.npy");
    let mut a = Array2::<f32>::zeros((3, 4));
    a[[1, 2]] = f32::NAN;
    npy::write(&p, a.view().into_dyn(), WriteMode::CreateNew).unwrap();
    // The content error comes wrapped with the file it is in.
    match io::read_stream(&p, NonFinitePolicy::Reject) {
        Err(Error::InFile { path, source }) => {
            assert_eq!(path, p);
            assert!(matches!(*source, Error::NonFinite { ref index, .. } if index == &vec![0, 1, 2]), "{source:?}");
        }
        other => panic!("{other:?}"),
    }
    let s = io::read_stream(&p, NonFinitePolicy::Replace(0.5)).unwrap();
    assert_eq!(s.frame(0).unwrap()[[1, 2]], 0.5);
    assert!(io::read_stream(tmp("x.bmp").1, NonFinitePolicy::Reject).is_err());
}

/// Files written by NumPy 2.4 and tifffile 2026.3 (`imagej=True` writes the ImageJ / Fiji
/// hyperstack layout). Regenerate with the Python lines in `tests/data/README.md`.
#[test]
fn files_from_numpy_and_imagej_writers_are_read() {
    let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let be = npy::read(data.join("numpy_be_u16.npy")).unwrap();
    let expect = ArrayD::from_shape_fn(IxDyn(&[2, 3, 4]), |i| (i[0] * 12 + i[1] * 4 + i[2]) as u16);
    assert_eq!(be, ArrayData::U16(expect));
    let fo = npy::read(data.join("numpy_fortran_f32.npy")).unwrap();
    assert_eq!(fo, ArrayData::F32(ArrayD::from_shape_fn(IxDyn(&[3, 4]), |i| (i[0] * 4 + i[1]) as f32)));
    let ij = tiff::read(data.join("imagej_f32.tif")).unwrap();
    assert_eq!(ij, ArrayData::F32(ArrayD::from_shape_fn(IxDyn(&[2, 5, 7]), |i| (i[0] * 35 + i[1] * 7 + i[2]) as f32)));
    let z = tiff::read(data.join("deflate_u8.tif")).unwrap();
    assert_eq!(
        z,
        ArrayData::U8(ArrayD::from_shape_fn(IxDyn(&[5, 16, 9]), |i| ((i[0] * 144 + i[1] * 9 + i[2]) % 251) as u8))
    );
}

#[test]
fn npy_stream_writer_round_trips_and_refuses_short_or_long_streams() {
    let (_tmp_p, p) = tmp("stream.npy");
    let frames: Vec<Array2<f32>> =
        (0..3).map(|k| Array2::from_shape_fn((4, 5), |(i, j)| (k * 100 + i * 10 + j) as f32)).collect();
    let mut w = npy::StreamWriter::<f32>::create(&p, &[3, 4, 5], WriteMode::CreateNew).unwrap();
    for f in &frames {
        w.write(f.view().into_dyn()).unwrap();
    }
    // One more frame than promised is refused, the stream stays usable.
    assert!(matches!(w.write(frames[0].view().into_dyn()), Err(Error::ShapeMismatch { .. })));
    w.finish().unwrap();
    let back = npy::read(&p).unwrap().to_f32();
    assert_eq!(back.shape(), &[3, 4, 5]);
    assert_eq!(back[[2, 3, 4]], 234.0);
    // An existing file is not replaced without Overwrite.
    assert!(matches!(
        npy::StreamWriter::<u8>::create(&p, &[1], WriteMode::CreateNew),
        Err(Error::WouldOverwrite { .. })
    ));
    // A short stream fails at finish and leaves no file; an overwrite that fails keeps the
    // old file.
    let (_tmp_q, q) = tmp("stream-short.npy");
    let mut w = npy::StreamWriter::<u8>::create(&q, &[2, 3], WriteMode::CreateNew).unwrap();
    w.write(Array2::<u8>::zeros((1, 3)).view().into_dyn()).unwrap();
    assert!(w.finish().is_err());
    assert!(!q.exists());
    let mut w = npy::StreamWriter::<f32>::create(&p, &[7], WriteMode::Overwrite).unwrap();
    w.write(ndarray::Array1::<f32>::zeros(2).view().into_dyn()).unwrap();
    drop(w);
    assert_eq!(npy::read(&p).unwrap().shape(), &[3, 4, 5]);
}

#[test]
fn imagej_metadata_round_trips_and_bad_units_are_refused() {
    use oct_core::io::tiff::{ImageJMeta, read_imagej_meta, write_imagej};
    let dir = tempfile::tempdir().unwrap();
    let stack = Array3::from_shape_fn((3, 4, 5), |(k, i, j)| (k * 20 + i * 5 + j) as f32 * 0.25);
    let meta = ImageJMeta { pixel_height: 1.0, ..ImageJMeta::polar(0.0125, 360, Some(0.03125)) };
    let p = dir.path().join("stack.tif");
    write_imagej(&p, stack.view(), &meta, WriteMode::CreateNew).unwrap();
    // Pixels as the plain writer's, metadata back as written.
    assert_eq!(tiff::read(&p).unwrap(), ArrayData::F32(stack.clone().into_dyn()));
    let back = read_imagej_meta(&p).unwrap().expect("an ImageJ description");
    assert_eq!(back.unit, "mm");
    assert_eq!(back.y_unit.as_deref(), Some("deg"));
    assert_eq!(back.frame_interval_s, Some(0.03125));
    assert!((back.pixel_width - 0.0125).abs() < 1e-9 && (back.pixel_height - 1.0).abs() < 1e-9, "{back:?}");
    // The description is the ImageJ hyperstack header Fiji looks for.
    let bytes = std::fs::read(&p).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    assert!(text.contains("ImageJ=1.11a\nimages=3\nframes=3\nunit=mm\nyunit=deg\n"), "no ImageJ header");
    assert!(text.contains("min=0\nmax=14.75\n"));
    // A plain TIFF has no ImageJ metadata.
    let q = dir.path().join("plain.tif");
    tiff::write(&q, stack.view(), WriteMode::CreateNew).unwrap();
    assert_eq!(read_imagej_meta(&q).unwrap(), None);
    // Bad metadata is refused before anything is written.
    let r = dir.path().join("bad.tif");
    for bad in [
        ImageJMeta { pixel_width: 0.0, ..meta.clone() },
        ImageJMeta { unit: "m m\nimages=9".into(), ..meta.clone() },
        ImageJMeta { frame_interval_s: Some(f64::NAN), ..meta.clone() },
    ] {
        assert!(matches!(
            write_imagej(&r, stack.view(), &bad, WriteMode::CreateNew),
            Err(Error::InvalidParameter { .. })
        ));
        assert!(!r.exists());
    }
    // The same refusal to overwrite as every writer.
    assert!(matches!(write_imagej(&p, stack.view(), &meta, WriteMode::CreateNew), Err(Error::WouldOverwrite { .. })));
}

/// `write_json` writes what serde reads back, refuses to replace a file unless asked, and
/// replaces it atomically when asked.
#[cfg(feature = "serde")]
#[test]
fn json_is_written_new_or_replaced_on_request() {
    use oct_core::budget::Budget;
    use oct_core::io::write_json;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("budget.json");
    write_json(&path, &Budget::steps(12), WriteMode::CreateNew).unwrap();
    let back: Budget = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(back, Budget::steps(12));
    assert!(matches!(write_json(&path, &Budget::steps(3), WriteMode::CreateNew), Err(Error::WouldOverwrite { .. })));
    write_json(&path, &Budget::minutes(2.0), WriteMode::Overwrite).unwrap();
    let back: Budget = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(back, Budget::minutes(2.0));
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file left");
}
