//! Frame-by-frame readers against the whole-stream readers: the same frames, for every
//! format, element type, byte order and axis order, and streams longer than the limits
//! allow to be read whole.

use std::path::PathBuf;

use ndarray::{Array3, Axis};
use oct_core::io::{self, FrameReader, ReadLimits, StreamParams, WriteMode, npy, tiff};
use oct_core::{Error, NonFinitePolicy};
use proptest::prelude::*;

fn tmp(name: &str) -> (tempfile::TempDir, PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join(name);
    (t, p)
}

/// Every frame of `r`, stacked.
fn drain(mut r: Box<dyn FrameReader>) -> Array3<f32> {
    let (n, (a, d)) = (r.info().frames, r.info().frame_size);
    let mut out = Array3::zeros((n, a, d));
    for k in 0..n {
        assert_eq!(r.position(), k);
        let f = r.next_frame().unwrap().expect("a frame per StreamInfo::frames");
        out.index_axis_mut(Axis(0), k).assign(&f.view());
    }
    assert!(r.next_frame().unwrap().is_none(), "no frame after the last");
    out
}

/// An `.npy` file of `(n, a, d)` values `v(k, i, j)` written by hand, in any dtype, byte
/// order and axis order.
fn npy_file(path: &std::path::Path, descr: &str, fortran: bool, n: usize, a: usize, d: usize) -> Array3<f32> {
    let value = |k: usize, i: usize, j: usize| ((k * 31 + i * 7 + j * 3) % 200) as f32;
    let want = Array3::from_shape_fn((n, a, d), |(k, i, j)| value(k, i, j));
    let mut data = Vec::new();
    let mut put = |v: f32| match descr {
        "|u1" => data.push(v as u8),
        "<u2" => data.extend_from_slice(&(v as u16 * 300).to_le_bytes()),
        ">u2" => data.extend_from_slice(&(v as u16 * 300).to_be_bytes()),
        "<f4" => data.extend_from_slice(&(v * 0.5).to_le_bytes()),
        ">f4" => data.extend_from_slice(&(v * 0.5).to_be_bytes()),
        _ => unreachable!(),
    };
    if fortran {
        for j in 0..d {
            for i in 0..a {
                for k in 0..n {
                    put(value(k, i, j));
                }
            }
        }
    } else {
        want.iter().for_each(|&v| put(v));
    }
    let header = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': ({n}, {a}, {d}), }}",
        if fortran { "True" } else { "False" }
    );
    let mut h = header.into_bytes();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(b' ');
    }
    h.push(b'\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(&h);
    out.extend_from_slice(&data);
    std::fs::write(path, out).unwrap();
    let scale = match descr {
        "<u2" | ">u2" => 300.0,
        "<f4" | ">f4" => 0.5,
        _ => 1.0,
    };
    want.mapv(|v| v * scale)
}

#[test]
fn npy_frames_match_the_whole_read_in_every_dtype_byte_order_and_axis_order() {
    for descr in ["|u1", "<u2", ">u2", "<f4", ">f4"] {
        for fortran in [false, true] {
            let (_t, p) = tmp("s.npy");
            let want = npy_file(&p, descr, fortran, 7, 5, 3);
            let whole = io::read_stream(&p, NonFinitePolicy::Reject).unwrap().into_inner();
            assert_eq!(whole, want, "{descr} fortran={fortran}: the whole-stream reader");
            let got = drain(io::open_frames(&p, &StreamParams::default()).unwrap());
            assert_eq!(got, want, "{descr} fortran={fortran}: the frame reader");
            // Fortran order in batches of one, two and three frames (a batch boundary
            // inside the stream).
            for frames in 1..=3 {
                let r = npy::NpyReader::open(&p).unwrap().with_fortran_batch(frames * 5 * 3 * descr_size(descr));
                assert_eq!(drain(Box::new(r)), want, "{descr} fortran={fortran} batch {frames}");
            }
        }
    }
}

fn descr_size(descr: &str) -> usize {
    match descr {
        "|u1" => 1,
        "<u2" | ">u2" => 2,
        _ => 4,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// Any shape, order and batch: the frame reader gives the frames the whole read does.
    #[test]
    fn frame_reader_equals_whole_read(n in 1usize..9, a in 1usize..6, d in 1usize..6, fortran: bool,
                                      batch in 1usize..200, dtype in 0usize..5) {
        let descr = ["|u1", "<u2", ">u2", "<f4", ">f4"][dtype];
        let (_t, p) = tmp("p.npy");
        let want = npy_file(&p, descr, fortran, n, a, d);
        let r = npy::NpyReader::open(&p).unwrap().with_fortran_batch(batch);
        prop_assert_eq!(drain(Box::new(r)), want);
    }
}

#[test]
fn tiff_frames_match_the_whole_read() {
    let (_t, p) = tmp("s.tif");
    let stack = Array3::from_shape_fn((6, 9, 4), |(k, i, j)| (k * 40 + i * 3 + j) as u16);
    tiff::write(&p, stack.view(), WriteMode::CreateNew).unwrap();
    let got = drain(io::open_frames(&p, &StreamParams::default()).unwrap());
    assert_eq!(got, stack.mapv(f32::from));
    assert_eq!(io::read_stream(&p, NonFinitePolicy::Reject).unwrap().into_inner(), got);
    // The bundled Deflate stack and ImageJ float stack too.
    let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    for name in ["deflate_u8.tif", "imagej_f32.tif"] {
        let whole = tiff::read(data.join(name)).unwrap().into_f32();
        let got = drain(io::open_frames(data.join(name), &StreamParams::default()).unwrap());
        assert_eq!(got.into_dyn(), whole, "{name}");
    }
}

/// A stream larger than `ReadLimits::max_bytes` is refused whole and read frame by frame.
#[test]
fn a_stream_beyond_the_limits_is_read_frame_by_frame() {
    let (_t, p) = tmp("long.npy");
    let (n, a, d) = (300, 32, 24);
    let mut w = npy::StreamWriter::<u8>::create(&p, &[n, a, d], WriteMode::CreateNew).unwrap();
    for k in 0..n {
        w.write(ndarray::Array2::from_elem((a, d), (k % 251) as u8).view().into_dyn()).unwrap();
    }
    w.finish().unwrap();
    // Ten frames' worth, counted as f32.
    let limits = ReadLimits { max_bytes: 10 * (a * d * 4) as u64, ..ReadLimits::default() };
    let whole = io::read_stream_with_limits(&p, NonFinitePolicy::Reject, limits).unwrap_err();
    assert!(matches!(whole, Error::TooLarge { .. }), "{whole}");
    let params = StreamParams { limits, ..StreamParams::default() };
    let mut r = io::open_frames(&p, &params).unwrap();
    let mut seen = 0;
    while let Some(f) = r.next_frame().unwrap() {
        assert_eq!(f.view()[[a - 1, d - 1]], (seen % 251) as f32);
        seen += 1;
    }
    assert_eq!(seen, n);
    // A limit below one frame refuses at open, naming the limit.
    let tiny =
        StreamParams { limits: ReadLimits { max_bytes: 100, ..ReadLimits::default() }, ..StreamParams::default() };
    assert!(matches!(io::open_frames(&p, &tiny).unwrap_err(), Error::TooLarge { .. }));
}

#[test]
fn a_bad_frame_is_named_by_its_index() {
    let (_t, p) = tmp("nan.npy");
    let mut s = Array3::<f32>::zeros((4, 3, 2));
    s[[2, 1, 0]] = f32::NAN;
    npy::write(&p, s.view().into_dyn(), WriteMode::CreateNew).unwrap();
    let mut r = io::open_frames(&p, &StreamParams::default()).unwrap();
    r.next_frame().unwrap();
    r.next_frame().unwrap();
    let e = r.next_frame().unwrap_err().to_string();
    assert!(e.contains("nan.npy") && e.contains("(2, 1, 0)"), "{e}");
    // Replace fills it instead.
    let mut r = io::open_frames(&p, &StreamParams::with_policy(NonFinitePolicy::Replace(0.25))).unwrap();
    let f = (0..3).map(|_| r.next_frame().unwrap().unwrap()).last().unwrap();
    assert_eq!(f.view()[[1, 0]], 0.25);
}

#[cfg(feature = "dicom")]
#[test]
fn dicom_frames_and_metadata_match_the_whole_read() {
    use oct_core::io::dicom::{self, DicomParams, DicomReader};
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/dicom");
    let mut streamed = 0;
    for name in
        ["ivoct_processing.dcm", "ivoct_presentation.dcm", "ivus_ybr_jpeg.dcm", "us_rgb_planar.dcm", "us_palette.dcm"]
    {
        let p = dir.join(name);
        let opts = DicomParams::default();
        let (whole, meta, centre) = dicom::read_stream(&p, NonFinitePolicy::Reject, &opts).unwrap();
        let r = DicomReader::open(&p, &opts).unwrap();
        streamed += usize::from(r.is_streamed());
        assert_eq!(r.meta(), &meta, "{name}");
        assert_eq!(r.centre(), centre.as_ref(), "{name}");
        assert_eq!(drain(Box::new(r)), whole.into_inner(), "{name}");
    }
    // The uncompressed fixtures are read in place; the JPEG one is decoded whole.
    assert!(streamed >= 3, "{streamed} of 5 fixtures read in place");
    // A file written by write_ivoct is read in place.
    let (_t, p) = tmp("w.dcm");
    let s = Array3::from_shape_fn((5, 16, 12), |(k, i, j)| ((k + i + j) % 7) as f32 / 7.0);
    dicom::write_ivoct(&p, s.view(), &dicom::IvoctWriteMeta::default(), WriteMode::CreateNew).unwrap();
    let r = DicomReader::open(&p, &DicomParams::default()).unwrap();
    assert!(r.is_streamed());
    let (whole, _, _) = dicom::read_stream(&p, NonFinitePolicy::Reject, &DicomParams::default()).unwrap();
    assert_eq!(drain(Box::new(r)), whole.into_inner());
}

#[test]
fn stack_writers_write_frame_by_frame_and_leave_nothing_when_interrupted() {
    let (t, p) = tmp("w.tif");
    let stack = Array3::from_shape_fn((4, 6, 5), |(k, i, j)| (k * 30 + i * 5 + j) as f32 / 8.0);
    let units = tiff::ImageJMeta::polar(0.005, 6, Some(0.01));
    let mut w = tiff::StackWriter::<f32>::create(&p, 4, (6, 5), Some(&units), WriteMode::CreateNew).unwrap();
    for f in stack.outer_iter() {
        w.write(f).unwrap();
    }
    // A fifth page is refused, and a page of the wrong size.
    assert!(w.write(stack.index_axis(Axis(0), 0)).is_err());
    w.finish().unwrap();
    assert_eq!(tiff::read(&p).unwrap().into_f32(), stack.clone().into_dyn());
    assert_eq!(tiff::read_imagej_meta(&p).unwrap().map(|m| m.unit), Some(units.unit.clone()));
    // Existing files are not replaced without Overwrite; with it, atomically.
    assert!(matches!(
        tiff::StackWriter::<f32>::create(&p, 4, (6, 5), None, WriteMode::CreateNew).unwrap_err(),
        Error::WouldOverwrite { .. }
    ));
    let mut w = tiff::StackWriter::<f32>::create(&p, 4, (6, 5), None, WriteMode::Overwrite).unwrap();
    w.write(stack.index_axis(Axis(0), 0)).unwrap();
    assert!(w.write(ndarray::Array2::zeros((5, 5)).view()).is_err());
    drop(w); // interrupted: the old file stays, no temporary is left
    assert_eq!(tiff::read(&p).unwrap().shape(), &[4, 6, 5]);
    assert_eq!(std::fs::read_dir(t.path()).unwrap().count(), 1);
    // Too few pages at finish is an error and removes the new file.
    let q = t.path().join("short.tif");
    let mut w = tiff::StackWriter::<u8>::create(&q, 3, (2, 2), None, WriteMode::CreateNew).unwrap();
    w.write(ndarray::Array2::zeros((2, 2)).view()).unwrap();
    assert!(w.finish().is_err());
    assert!(!q.exists());
}

#[cfg(feature = "dicom")]
#[test]
fn the_dicom_writer_streams_and_its_uids_follow_the_pixels() {
    use oct_core::io::dicom::{IvoctWriteMeta, IvoctWriter, read};
    let (t, p) = tmp("a.dcm");
    let s = Array3::from_shape_fn((6, 10, 7), |(k, i, j)| ((k * 3 + i + j) % 11) as f32 / 11.0);
    let mut w = IvoctWriter::create(&p, 6, (10, 7), &IvoctWriteMeta::default(), WriteMode::CreateNew).unwrap();
    for f in s.outer_iter() {
        w.write(f).unwrap();
    }
    w.finish().unwrap();
    let back = read(&p).unwrap().frames;
    assert_eq!(back.dim(), s.dim());
    let err = oct_test_support::max_abs_diff(back.iter().map(|a| a / 65535.0), s.iter());
    assert!(err < 1e-4, "{err}");
    // The same stream gives the same bytes; another stream other UIDs.
    let q = t.path().join("b.dcm");
    oct_core::io::dicom::write_ivoct(&q, s.view(), &IvoctWriteMeta::default(), WriteMode::CreateNew).unwrap();
    assert_eq!(std::fs::read(&p).unwrap(), std::fs::read(&q).unwrap());
    let r = t.path().join("c.dcm");
    oct_core::io::dicom::write_ivoct(&r, (s.clone() * 0.5).view(), &IvoctWriteMeta::default(), WriteMode::CreateNew)
        .unwrap();
    assert_ne!(std::fs::read(&p).unwrap()[..1000], std::fs::read(&r).unwrap()[..1000]);
    // A non-finite value names its frame; an interrupted writer leaves no file.
    let z = t.path().join("nan.dcm");
    let mut w = IvoctWriter::create(&z, 2, (10, 7), &IvoctWriteMeta::default(), WriteMode::CreateNew).unwrap();
    w.write(s.index_axis(Axis(0), 0)).unwrap();
    let mut bad = s.index_axis(Axis(0), 1).to_owned();
    bad[[3, 4]] = f32::INFINITY;
    let e = w.write(bad.view()).unwrap_err().to_string();
    assert!(e.contains("[1, 3, 4]") || e.contains("(1, 3, 4)"), "{e}");
    drop(w);
    assert!(!z.exists());
    // A stream over 4 GiB of pixels is refused up front.
    let e = IvoctWriter::create(
        t.path().join("big.dcm"),
        6000,
        (832, 512),
        &IvoctWriteMeta::default(),
        WriteMode::CreateNew,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("4 GiB"), "{e}");
}

#[test]
fn raw_frames_match_the_whole_read() {
    use oct_core::io::raw::{self, RawReader, RawSpec};
    let (_t, p) = tmp("s.raw");
    let s = Array3::from_shape_fn((5, 4, 3), |(k, i, j)| (k * 12 + i * 3 + j) as u16 * 7);
    raw::write(&p, s.view().into_dyn(), io::Endian::Big, WriteMode::CreateNew).unwrap();
    let spec = RawSpec { shape: vec![5, 4, 3], dtype: io::DType::U16, endian: io::Endian::Big, offset: 0 };
    let r = RawReader::open(&p, &spec, NonFinitePolicy::Reject, ReadLimits::default()).unwrap();
    assert_eq!(drain(Box::new(r)), s.mapv(f32::from));
    let wrong = RawSpec { shape: vec![4, 4, 3], ..spec };
    assert!(RawReader::open(&p, &wrong, NonFinitePolicy::Reject, ReadLimits::default()).is_err());
}

/// An uncompressed TIFF page whose strip declares fewer bytes than the page needs (issue
/// 47's case: 1000 of 212 992) is refused naming the page, by both readers.
#[test]
fn a_tiff_strip_shorter_than_its_page_is_refused() {
    let (w, h) = (256u16, 832u16);
    let entries: [(u16, u16, u32); 8] = [
        (256, 3, u32::from(w)),
        (257, 3, u32::from(h)),
        (258, 3, 8),
        (259, 3, 1),
        (262, 3, 1),
        (273, 4, 110),
        (278, 3, u32::from(h)),
        (279, 4, 1000),
    ];
    let mut f = b"II".to_vec();
    f.extend_from_slice(&42u16.to_le_bytes());
    f.extend_from_slice(&8u32.to_le_bytes());
    f.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    for (tag, ty, v) in entries {
        f.extend_from_slice(&tag.to_le_bytes());
        f.extend_from_slice(&ty.to_le_bytes());
        f.extend_from_slice(&1u32.to_le_bytes());
        if ty == 3 {
            f.extend_from_slice(&(v as u16).to_le_bytes());
            f.extend_from_slice(&[0, 0]);
        } else {
            f.extend_from_slice(&v.to_le_bytes());
        }
    }
    f.extend_from_slice(&0u32.to_le_bytes());
    assert_eq!(f.len(), 110);
    f.extend(std::iter::repeat_n(7u8, usize::from(w) * usize::from(h)));
    let (_t, p) = tmp("short-strip.tif");
    std::fs::write(&p, &f).unwrap();
    let e = tiff::read(&p).unwrap_err().to_string();
    assert!(e.contains("short-strip.tif") && e.contains("page 0") && e.contains("1000") && e.contains("212992"), "{e}");
    let mut r = io::open_frames(&p, &StreamParams::default()).unwrap();
    let e = r.next_frame().unwrap_err().to_string();
    assert!(e.contains("page 0") && e.contains("1000"), "{e}");
    // Declaring the whole page makes the same file readable.
    f[110 - 4 - 12 + 8..110 - 4 - 12 + 12].copy_from_slice(&212_992u32.to_le_bytes());
    std::fs::write(&p, &f).unwrap();
    assert_eq!(tiff::read(&p).unwrap().shape(), &[1, 832, 256]);
}

/// Every prefix of a real file, and the file with bytes overwritten along its header, fails
/// with a typed error or reads, through the frame readers too: no panic, no hang, and a
/// prefix that reads gives the whole file's frames (it lost only metadata no frame needs,
/// such as a trailing resolution tag) rather than frames made from what was left.
#[test]
fn frame_readers_refuse_cut_and_damaged_files_cleanly() {
    let (t, _) = tmp("x");
    let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let mut inputs = vec![data.join("deflate_u8.tif"), data.join("imagej_f32.tif"), data.join("numpy_be_u16.npy")];
    if cfg!(feature = "dicom") {
        inputs.extend(
            ["ivoct_processing.dcm", "ivoct_presentation.dcm", "us_palette.dcm"].map(|n| data.join("dicom").join(n)),
        );
    }
    let read_all = |p: &std::path::Path| -> Result<Vec<ndarray::Array2<f32>>, Error> {
        let mut r = io::open_frames(p, &StreamParams::default())?;
        let mut out = Vec::new();
        while let Some(f) = r.next_frame()? {
            out.push(f.into_inner());
        }
        Ok(out)
    };
    for input in inputs {
        let bytes = std::fs::read(&input).unwrap();
        let ext = input.extension().unwrap().to_str().unwrap().to_string();
        let whole = read_all(&input).unwrap_or_else(|e| panic!("{}: {e}", input.display()));
        assert!(!whole.is_empty());
        let step = (bytes.len() / 40).max(1);
        let mut refused = 0;
        for cut in (0..bytes.len()).step_by(step) {
            let p = t.path().join(format!("cut-{cut}.{ext}"));
            std::fs::write(&p, &bytes[..cut]).unwrap();
            match read_all(&p) {
                Ok(frames) => assert!(frames == whole, "{}: a {cut}-byte prefix read other frames", input.display()),
                Err(_) => refused += 1,
            }
        }
        assert!(refused >= 30, "{}: only {refused} of about 40 prefixes refused", input.display());
        for at in (0..bytes.len().min(2048)).step_by(29) {
            let mut b = bytes.clone();
            b[at] ^= 0xA5;
            let p = t.path().join(format!("flip-{at}.{ext}"));
            std::fs::write(&p, &b).unwrap();
            let _ = read_all(&p);
        }
    }
}
