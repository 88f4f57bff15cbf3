//! DICOM input against pydicom's own decode of the same files.
//!
//! The fixtures in `tests/data/dicom` and their `*_expected.npy` are written by
//! `tests/data/dicom/make_fixtures.py` (pydicom 3.0.2, numpy, Pillow).
#![cfg(feature = "dicom")]

use std::path::PathBuf;

use ndarray::{Array3, Axis};
use oct_core::io::dicom::{self, DicomKind, DicomParams, GreyConversion, Intensity, Layout};
use oct_core::io::{self, ReadLimits, npy};
use oct_core::{Error, NonFinitePolicy};

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/dicom").join(name)
}

fn expected(name: &str) -> Array3<f32> {
    npy::read(data(name)).unwrap().into_f32().into_dimensionality().unwrap()
}

fn max_abs_diff(a: &Array3<f32>, b: &Array3<f32>) -> f32 {
    assert_eq!(a.dim(), b.dim());
    oct_test_support::max_abs_diff(a.iter(), b.iter()) as f32
}

#[test]
fn ivoct_for_processing_matches_pydicom_after_padding_seam_and_z_offset() {
    let img = dicom::read(data("ivoct_processing.dcm")).unwrap();
    assert_eq!(img.layout, Layout::Polar);
    assert_eq!(img.meta.kind, DicomKind::IvoctForProcessing);
    assert_eq!(img.frames.dim(), (3, 64, 48));
    assert_eq!(max_abs_diff(&img.frames, &expected("ivoct_processing_expected.npy")), 0.0);
    let m = &img.meta;
    assert_eq!(m.seam_line_index, vec![5, 17, 40]);
    assert_eq!(m.z_offset, vec![3, -2, 0]);
    assert!(m.seam_rolled && m.z_offset_applied);
    assert_eq!(m.padded_alines, 8);
    assert_eq!(m.intensity, Some(Intensity::Log));
    assert!(!m.log_compressed);
    assert_eq!(m.aline_rate_hz, Some(50000.0));
    assert_eq!(m.aline_spacing_mm, Some(0.0125));
    assert_eq!(m.first_aline_deg, Some(90.0));
    assert_eq!(m.grey, GreyConversion::AsStored);
    let text = m.summary(None);
    assert!(text.contains("IvoctForProcessing") && text.contains("50000 Hz") && text.contains("0.0125 mm"), "{text}");
    assert!(text.contains("removed 8 padded A-lines, seam rolled true, Z offsets applied true"), "{text}");
    assert!(!text.contains("catheter centre"), "{text}");
}

#[test]
fn ivoct_steps_can_be_turned_off() {
    let opts = DicomParams { roll_seam: false, apply_z_offset: false, ..Default::default() };
    let img = dicom::read_with(data("ivoct_processing.dcm"), &opts).unwrap();
    let want = expected("ivoct_processing_expected.npy");
    // Frame 2 has no Z offset: without the roll it is the expected frame rolled back.
    let mut rolled = want.index_axis(Axis(0), 2).to_owned();
    for a in 0..64 {
        rolled.row_mut((a + 40) % 64).assign(&want.slice(ndarray::s![2, a, ..]));
    }
    assert_eq!(img.frames.index_axis(Axis(0), 2), rolled);
    assert_ne!(img.frames.index_axis(Axis(0), 0), want.index_axis(Axis(0), 0));
    assert!(!img.meta.seam_rolled && !img.meta.z_offset_applied);
}

#[test]
fn ivoct_for_presentation_keeps_pixels_and_finds_the_catheter() {
    let img = dicom::read(data("ivoct_presentation.dcm")).unwrap();
    assert_eq!(img.layout, Layout::Cartesian);
    assert_eq!(img.meta.kind, DicomKind::IvoctForPresentation);
    assert_eq!(max_abs_diff(&img.frames, &expected("ivoct_presentation_expected.npy")), 0.0);
    assert_eq!(img.meta.pixel_spacing_mm, Some([0.02, 0.02]));
    let (stream, centre) = img.to_polar(NonFinitePolicy::Reject, &DicomParams::default()).unwrap();
    let c = centre.unwrap();
    // The script draws the sheath (radius 7) around column 52, row 41.
    assert!((c.centre[0] - 52.0).abs() <= 1.0 && (c.centre[1] - 41.0).abs() <= 1.0, "{c:?}");
    assert!(c.is_confident() && !c.given, "{c:?}");
    assert!((c.sheath_radius - 7.0).abs() < 2.5, "{c:?}");
    let text = img.meta.summary(Some(&c));
    assert!(text.contains("catheter centre [") && text.contains("(found;") && !text.contains("DOUBTFUL"), "{text}");
    let doubtful = oct_core::io::dicom::CatheterCentre { coverage: 0.3, ..c };
    assert!(img.meta.summary(Some(&doubtful)).contains("found, DOUBTFUL"));
    assert_eq!(stream.n_frames(), 2);
    assert_eq!(stream.n_alines(), 512);
    // Around the right centre the sheath is a straight band: the brightest of the first 12
    // samples sits at the same depth on every A-line, give or take a sample.
    let f = stream.frame(0).unwrap();
    let peaks: Vec<usize> =
        (0..512).map(|a| (0..12).max_by(|&i, &j| f[[a, i]].total_cmp(&f[[a, j]])).unwrap()).collect();
    let (lo, hi) = (peaks.iter().min().unwrap(), peaks.iter().max().unwrap());
    assert!(hi - lo <= 2, "sheath depth varies from {lo} to {hi}");
}

#[test]
fn a_given_centre_is_used_and_an_outside_one_refused() {
    let img = dicom::read(data("ivoct_presentation.dcm")).unwrap();
    let opts = DicomParams { centre: Some([52.0, 41.0]), n_alines: 64, depth: Some(30), ..Default::default() };
    let (stream, c) = img.to_polar(NonFinitePolicy::Reject, &opts).unwrap();
    assert!(c.unwrap().given);
    assert_eq!((stream.n_alines(), stream.depth()), (64, 30));
    let bad = DicomParams { centre: Some([500.0, 41.0]), ..Default::default() };
    let err = img.to_polar(NonFinitePolicy::Reject, &bad).unwrap_err();
    assert!(matches!(err, Error::InvalidParameter { name: "centre", .. }), "{err}");
}

#[test]
fn ivus_ybr_jpeg_matches_pydicom_within_decoder_rounding() {
    let img = dicom::read(data("ivus_ybr_jpeg.dcm")).unwrap();
    assert_eq!(img.meta.kind, DicomKind::Ultrasound);
    assert_eq!(img.meta.photometric, "YBR_FULL_422");
    assert_eq!(img.meta.grey, GreyConversion::Luma);
    let want = expected("ivus_ybr_jpeg_expected.npy");
    let diff = max_abs_diff(&img.frames, &want);
    let mean = (&img.frames - &want).mapv(f32::abs).mean().unwrap();
    // Two JPEG decoders (libjpeg-turbo in Pillow, and dicom-rs's) may round the inverse DCT
    // differently by a grey level or two; the grey pictures must otherwise agree.
    assert!(diff <= 3.0 && mean <= 0.5, "max {diff}, mean {mean}");
    assert_eq!(img.meta.pullback_rate_mm_s, Some(0.5));
    assert_eq!(img.meta.pullback_frames, Some((1, 6)));
    let t = img.meta.frame_times_ms.as_ref().unwrap();
    assert_eq!(t.len(), 6);
    assert!((t[5] - 5.0 * 33.3).abs() < 1e-9);
    // The script draws the lumen (radius 12 to 16) around column 40, row 32.
    let (_, c) = img.to_polar(NonFinitePolicy::Reject, &DicomParams::default()).unwrap();
    let c = c.unwrap();
    assert!((c.centre[0] - 40.0).abs() <= 1.5 && (c.centre[1] - 32.0).abs() <= 1.5, "{c:?}");
}

#[test]
fn rgb_planar_and_palette_match_pydicom() {
    let img = dicom::read(data("us_rgb_planar.dcm")).unwrap();
    assert!(max_abs_diff(&img.frames, &expected("us_rgb_planar_expected.npy")) < 1e-3);
    assert_eq!(img.meta.frame_times_ms, Some(vec![0.0, 40.0]));
    let img = dicom::read(data("us_palette.dcm")).unwrap();
    assert_eq!(img.meta.grey, GreyConversion::Palette);
    assert!(max_abs_diff(&img.frames, &expected("us_palette_expected.npy")) < 1e-3);
}

#[test]
fn read_stream_opens_dcm_by_extension() {
    let s = io::read_stream(data("ivoct_processing.dcm"), NonFinitePolicy::Reject).unwrap();
    assert_eq!((s.n_frames(), s.n_alines(), s.depth()), (3, 64, 48));
    let s = io::read_stream(data("ivus_ybr_jpeg.dcm"), NonFinitePolicy::Reject).unwrap();
    assert_eq!((s.n_frames(), s.n_alines()), (6, 512));
}

#[test]
fn hostile_dicom_is_refused_with_a_typed_error() {
    let dir = tempfile::tempdir().unwrap();
    // Not DICOM at all.
    let p = dir.path().join("text.dcm");
    std::fs::write(&p, b"hello, this is not a DICOM file at all, not even close to one......").unwrap();
    assert!(matches!(dicom::read(&p), Err(Error::Format { format: "DICOM", .. })));
    // Truncated in the middle of the pixel data.
    let bytes = std::fs::read(data("ivoct_processing.dcm")).unwrap();
    let p = dir.path().join("cut.dcm");
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let err = dicom::read(&p).unwrap_err();
    assert!(matches!(err, Error::Format { .. } | Error::Truncated { .. }), "{err}");
    // Within the file limit but above the decoded-array limit.
    let limits = ReadLimits { max_bytes: 30_000, ..Default::default() };
    let err =
        dicom::read_with(data("ivoct_processing.dcm"), &DicomParams { limits, ..Default::default() }).unwrap_err();
    assert!(matches!(err, Error::TooLarge { field: "max_bytes", .. }), "{err}");
    // Above the file limit.
    let limits = ReadLimits { max_bytes: 1000, ..Default::default() };
    let err =
        dicom::read_with(data("ivoct_processing.dcm"), &DicomParams { limits, ..Default::default() }).unwrap_err();
    assert!(matches!(err, Error::TooLarge { .. }), "{err}");
    // A folder.
    assert!(matches!(dicom::read(dir.path()), Err(Error::NotAFile { .. })));
    // Every prefix of a real file fails cleanly (no panic).
    for cut in (0..bytes.len()).step_by(997) {
        let p = dir.path().join(format!("prefix-{cut}.dcm"));
        std::fs::write(&p, &bytes[..cut]).unwrap();
        assert!(dicom::read(&p).is_err());
    }
}

/// pydicom's bundled `examples_ybr_color.dcm` (30 frames, JPEG baseline, YBR_FULL_422), when
/// `OCT_PYDICOM_EXAMPLE` names it and `OCT_PYDICOM_EXAMPLE_EXPECTED` the grey decode that
/// `make_fixtures.py --pydicom-example OUT.npy` writes. Not committed (see the script), so
/// the test is ignored unless asked for: `OCT_PYDICOM_EXAMPLE=.. OCT_PYDICOM_EXAMPLE_EXPECTED=..
/// cargo test -p oct-core --test suite dicom::pydicom_example -- --ignored`. Asked for
/// without the files, it fails.
#[test]
#[ignore = "needs pydicom's examples_ybr_color.dcm (OCT_PYDICOM_EXAMPLE, OCT_PYDICOM_EXAMPLE_EXPECTED)"]
fn pydicom_example() {
    let (Ok(file), Ok(want)) = (std::env::var("OCT_PYDICOM_EXAMPLE"), std::env::var("OCT_PYDICOM_EXAMPLE_EXPECTED"))
    else {
        panic!("set OCT_PYDICOM_EXAMPLE and OCT_PYDICOM_EXAMPLE_EXPECTED (see the doc comment)");
    };
    let img = dicom::read(&file).unwrap();
    let want: Array3<f32> = npy::read(&want).unwrap().into_f32().into_dimensionality().unwrap();
    let diff = max_abs_diff(&img.frames, &want);
    let mean = (&img.frames - &want).mapv(f32::abs).mean().unwrap();
    eprintln!("{file}: {:?}, max {diff}, mean {mean}", img.frames.dim());
    assert!(diff <= 3.0 && mean <= 0.5, "max {diff}, mean {mean}");
}

#[test]
fn written_ivoct_reads_back_with_its_metadata() {
    use oct_core::io::WriteMode;
    use oct_core::io::dicom::{IvoctWriteMeta, write_ivoct};
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("corrected.dcm");
    let stream = Array3::from_shape_fn((3, 40, 24), |(k, i, j)| ((k * 7 + i * 3 + j) % 50) as f32 / 50.0);
    let meta = IvoctWriteMeta {
        aline_rate_hz: Some(40_000.0),
        aline_spacing_mm: Some(0.01),
        first_aline_deg: 45.0,
        ..Default::default()
    };
    write_ivoct(&p, stream.view(), &meta, WriteMode::CreateNew).unwrap();
    let img = dicom::read(&p).unwrap();
    assert_eq!(img.layout, Layout::Polar);
    assert_eq!(img.meta.kind, DicomKind::IvoctForProcessing);
    let want = stream.mapv(|v| (v * 65535.0).round());
    assert_eq!(max_abs_diff(&img.frames, &want), 0.0);
    assert_eq!(img.meta.aline_rate_hz, Some(40_000.0));
    assert_eq!(img.meta.aline_spacing_mm, Some(0.01));
    assert_eq!(img.meta.first_aline_deg, Some(45.0));
    assert_eq!(img.meta.seam_line_index, vec![0, 0, 0]);
    assert!(!img.meta.z_offset_applied, "the file says the Z offset is applied already");
    // Nothing is replaced without asking; bad input is refused before writing.
    assert!(matches!(write_ivoct(&p, stream.view(), &meta, WriteMode::CreateNew), Err(Error::WouldOverwrite { .. })));
    let mut bad = stream.clone();
    bad[[1, 2, 3]] = f32::NAN;
    let q = dir.path().join("nan.dcm");
    assert!(matches!(write_ivoct(&q, bad.view(), &meta, WriteMode::CreateNew), Err(Error::NonFinite { .. })));
    assert!(!q.exists());
}
