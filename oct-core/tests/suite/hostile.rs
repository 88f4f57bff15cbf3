//! Hostile input to the readers: budgets of the decoded result, files that are not
//! regular, arbitrary bytes. Each test is a regression test for a defect found by feeding
//! the example programs crafted files; none of these may panic, abort or allocate what the
//! file claims.

use ndarray::Array2;
use oct_core::io::raw::RawSpec;
use oct_core::io::{self, DType, Endian, ReadLimits, WriteMode, npy, png, raw, tiff};
use oct_core::{Error, FrameStream, NonFinitePolicy, PolarFrame};
use proptest::prelude::*;

/// A little-endian TIFF of `pages` u8 pages of `w x h` whose directories all point at the
/// same `w * h`-byte strip: a small file that claims `pages * w * h` pixels.
fn shared_strip_tiff(w: u32, h: u32, pages: u32) -> Vec<u8> {
    let strip = (w * h) as usize;
    let mut b = b"II\x2a\x00".to_vec();
    let first_ifd = 8 + strip as u32;
    b.extend_from_slice(&first_ifd.to_le_bytes());
    b.extend(std::iter::repeat_n(7u8, strip));
    let entries = 8u32;
    let ifd_len = 2 + 12 * entries + 4;
    for k in 0..pages {
        let next = if k + 1 == pages { 0 } else { first_ifd + (k + 1) * ifd_len };
        let tags: [(u16, u16, u32); 8] = [
            (256, 4, w),
            (257, 4, h),
            (258, 3, 8),
            (259, 3, 1),
            (262, 3, 1),
            (273, 4, 8),
            (278, 4, h),
            (279, 4, w * h),
        ];
        b.extend_from_slice(&(entries as u16).to_le_bytes());
        for (tag, ty, val) in tags {
            b.extend_from_slice(&tag.to_le_bytes());
            b.extend_from_slice(&ty.to_le_bytes());
            b.extend_from_slice(&1u32.to_le_bytes());
            if ty == 3 {
                b.extend_from_slice(&(val as u16).to_le_bytes());
                b.extend_from_slice(&[0, 0]);
            } else {
                b.extend_from_slice(&val.to_le_bytes());
            }
        }
        b.extend_from_slice(&next.to_le_bytes());
    }
    b
}

#[test]
fn tiff_pages_sharing_one_strip_are_budgeted_as_a_whole_before_decoding() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("shared.tif");
    // 4 pages read fine, with the shared strip's pixels on each.
    std::fs::write(&p, shared_strip_tiff(64, 64, 4)).unwrap();
    let a = tiff::read(&p).unwrap();
    assert_eq!(a.shape(), &[4, 64, 64]);
    // 3000 pages of 1024 x 1024 from a 3 MB file: 3 G pixels, 12 GB as f32.
    std::fs::write(&p, shared_strip_tiff(1024, 1024, 3000)).unwrap();
    assert!(std::fs::metadata(&p).unwrap().len() < 4 << 20);
    match tiff::read(&p) {
        Err(Error::TooLarge { claimed, field, .. }) => {
            assert_eq!(claimed, 3000 * 1024 * 1024 * 4);
            assert_eq!(field, "max_bytes");
        }
        other => panic!("expected TooLarge, got {other:?}"),
    }
    // The page limit is the user's to raise.
    std::fs::write(&p, shared_strip_tiff(8, 8, 20)).unwrap();
    let few = ReadLimits { max_pages: 10, ..ReadLimits::default() };
    let e = tiff::read_with_limits(&p, few).unwrap_err().to_string();
    assert!(e.contains("more than 10 pages") && e.contains("max_pages"), "{e}");
    assert_eq!(tiff::read_with_limits(&p, ReadLimits { max_pages: 20, ..few }).unwrap().shape(), &[20, 8, 8]);
}

#[test]
fn tiff_errors_give_the_page_directory_offset() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("mixed.tif");
    // Page 1 is 8 x 4 where page 0 is 8 x 8: the error names page 1's directory offset.
    let mut b = shared_strip_tiff(8, 8, 2);
    let first_ifd = 8 + 64;
    let ifd_len = 2 + 12 * 8 + 4;
    let page1 = first_ifd + ifd_len;
    // Second entry of page 1 (ImageLength) value at +2 + 12 + 8.
    let at = page1 + 2 + 12 + 8;
    b[at..at + 4].copy_from_slice(&4u32.to_le_bytes());
    std::fs::write(&p, &b).unwrap();
    match tiff::read(&p) {
        Err(Error::Format { offset, reason, .. }) => {
            assert_eq!(offset, page1 as u64, "{reason}");
            assert!(reason.contains("page 1"), "{reason}");
        }
        other => panic!("expected Format, got {other:?}"),
    }
}

/// A PNG whose IHDR claims `w x h` of `bit_depth` / `color`, with a few bytes of data.
fn png_header(w: u32, h: u32, bit_depth: u8, color: u8) -> Vec<u8> {
    let mut b = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut chunk = b"IHDR".to_vec();
    chunk.extend_from_slice(&w.to_be_bytes());
    chunk.extend_from_slice(&h.to_be_bytes());
    chunk.extend_from_slice(&[bit_depth, color, 0, 0, 0]);
    b.extend_from_slice(&13u32.to_be_bytes());
    b.extend_from_slice(&chunk);
    b.extend_from_slice(&crc32(&chunk).to_be_bytes());
    // A few bytes of zlib stream: enough for the decoder to start, far from the claim.
    let idat = b"IDAT\x78\x9c\x63\x00\x00";
    b.extend_from_slice(&5u32.to_be_bytes());
    b.extend_from_slice(idat);
    b.extend_from_slice(&crc32(idat).to_be_bytes());
    b.extend_from_slice(&0u32.to_be_bytes());
    b.extend_from_slice(b"IEND");
    b.extend_from_slice(&crc32(b"IEND").to_be_bytes());
    b
}

fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xffff_ffffu32;
    for &byte in data {
        c ^= byte as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xedb8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

#[test]
fn png_headers_claiming_huge_pictures_are_refused_before_decoding() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("huge.png");
    // 65535^2 RGBA16 in 60 bytes: 34 GB of decoder buffer.
    std::fs::write(&p, png_header(65535, 65535, 16, 6)).unwrap();
    assert!(std::fs::metadata(&p).unwrap().len() < 100);
    match png::read_gray(&p) {
        Err(Error::TooLarge { field, .. }) => assert_eq!(field, "max_image_bytes"),
        other => panic!("expected TooLarge, got {other:?}"),
    }
    // A valid 30000^2 grey picture is refused from its header, before its pixels.
    std::fs::write(&p, png_header(30000, 30000, 8, 0)).unwrap();
    assert!(matches!(png::read_gray(&p), Err(Error::TooLarge { .. })));
    // A real picture within limits reads, and a tight user limit refuses it.
    let q = d.path().join("ok.png");
    png::write_gray(&q, Array2::<u8>::from_elem((40, 50), 9).view(), WriteMode::CreateNew).unwrap();
    assert_eq!(png::read_gray(&q).unwrap().dim(), (40, 50));
    let tight = ReadLimits { max_image_bytes: 1000, ..ReadLimits::default() };
    assert!(matches!(png::read_gray_with_limits(&q, tight), Err(Error::TooLarge { .. })));
}

#[cfg(unix)]
#[test]
fn readers_refuse_devices_and_links_to_them() {
    let d = tempfile::tempdir().unwrap();
    let link = d.path().join("zeros.npy");
    std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
    for r in [
        npy::read(&link).map(|_| ()),
        tiff::read(&link).map(|_| ()),
        png::read_gray(&link).map(|_| ()),
        raw::read(&link, &RawSpec { shape: vec![4], dtype: DType::U8, endian: Endian::Little, offset: 0 }).map(|_| ()),
        io::read_bounded(&link, 1 << 20, "max_text_bytes").map(|_| ()),
    ] {
        match r {
            Err(Error::NotAFile { path, .. }) => assert_eq!(path, link),
            other => panic!("expected NotAFile, got {other:?}"),
        }
    }
    // A folder is refused the same way.
    assert!(matches!(npy::read(d.path()), Err(Error::NotAFile { kind: "folder", .. })));
}

#[test]
fn bounded_reads_refuse_files_above_the_limit() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("big.json");
    std::fs::write(&p, vec![b' '; 5000]).unwrap();
    assert_eq!(io::read_bounded(&p, 5000, "max_text_bytes").unwrap().len(), 5000);
    let e = io::read_text_bounded(&p, 4999, "max_text_bytes").unwrap_err();
    assert!(matches!(e, Error::TooLarge { claimed: 5000, limit: 4999, .. }), "{e}");
    assert!(e.to_string().contains("max_text_bytes"));
    std::fs::write(&p, [0xffu8, 0xfe, b'a']).unwrap();
    assert!(matches!(io::read_text_bounded(&p, 100, "max_text_bytes"), Err(Error::Format { offset: 0, .. })));
}

#[test]
fn npy_budget_counts_the_f32_result_not_the_file() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("u8.npy");
    let a = ndarray::ArrayD::<u8>::zeros(ndarray::IxDyn(&[10, 10]));
    npy::write(&p, a.view(), WriteMode::CreateNew).unwrap();
    // 100 u8 elements are 100 bytes in the file but 400 as f32.
    let limits = |b| ReadLimits { max_bytes: b, ..ReadLimits::default() };
    assert!(npy::read_with_limits(&p, limits(400)).is_ok());
    assert!(matches!(npy::read_with_limits(&p, limits(399)), Err(Error::TooLarge { claimed: 400, .. })));
}

#[test]
fn finite_but_absurd_pixels_are_named_as_such() {
    let mut a = Array2::<f32>::zeros((4, 3));
    a[[2, 1]] = 3.4e38;
    let e = PolarFrame::new(a).unwrap_err();
    assert!(matches!(e, Error::OutOfRange { ref index, .. } if index == &vec![2, 1]), "{e:?}");
    let msg = e.to_string();
    assert!(msg.contains("finite") && msg.contains("3.4e38") && !msg.contains("non-finite"), "{msg}");
    let s = ndarray::Array3::<f32>::from_elem((2, 2, 2), -1e20);
    assert!(matches!(FrameStream::new(s), Err(Error::OutOfRange { .. })));
    // Large but plausible values (linear intensity) are fine.
    assert!(PolarFrame::new(Array2::from_elem((4, 3), 1e12)).is_ok());
}

#[test]
fn a_stream_file_of_the_wrong_rank_says_so_in_words() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("four.npy");
    let a = ndarray::ArrayD::<f32>::zeros(ndarray::IxDyn(&[1, 2, 3, 4]));
    npy::write(&p, a.view(), WriteMode::CreateNew).unwrap();
    let e = io::read_stream(&p, NonFinitePolicy::Reject).unwrap_err().to_string();
    assert!(e.contains("4 dimensions") && e.contains("3-D stream") && !e.contains("expected []"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 160, ..ProptestConfig::default() })]

    /// Arbitrary bytes never panic any reader, and whatever is accepted fits the budget.
    #[test]
    fn arbitrary_bytes_never_panic_a_reader(
        bytes in prop::collection::vec(any::<u8>(), 0..600),
        prefix in 0usize..4,
    ) {
        let d = tempfile::tempdir().unwrap();
        let mut data = match prefix {
            0 => b"\x93NUMPY\x01\x00".to_vec(),
            1 => b"II\x2a\x00".to_vec(),
            2 => b"\x89PNG\r\n\x1a\n".to_vec(),
            _ => Vec::new(),
        };
        data.extend_from_slice(&bytes);
        let small = ReadLimits { max_bytes: 1 << 20, max_image_bytes: 1 << 20, ..ReadLimits::default() };
        for name in ["x.npy", "x.tif", "x.png", "x.raw"] {
            let p = d.path().join(name);
            std::fs::write(&p, &data).unwrap();
            let n = match name {
                "x.npy" => npy::read_with_limits(&p, small).map(|a| a.shape().iter().product::<usize>()),
                "x.tif" => tiff::read_with_limits(&p, small).map(|a| a.shape().iter().product::<usize>()),
                "x.png" => png::read_gray_with_limits(&p, small).map(|a| a.len()),
                _ => raw::read_with_limits(
                    &p,
                    &RawSpec { shape: vec![data.len().max(1)], dtype: DType::U8, endian: Endian::Big, offset: 0 },
                    small,
                )
                .map(|a| a.shape().iter().product::<usize>()),
            };
            if let Ok(n) = n {
                prop_assert!(n as u64 * 4 <= small.max_bytes);
            }
        }
    }
}

#[test]
fn an_empty_array_whose_axes_multiply_beyond_isize_is_refused_not_a_panic() {
    // Found by the `npy` fuzz target: shape (0, 2^64 - 1) holds no element, so it passed
    // the size budget, and ndarray then refused the shape with a panic.
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("empty.npy");
    let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (0, 18446744073709551615), }";
    let mut h = header.as_bytes().to_vec();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(b' ');
    }
    h.push(b'\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(h.len() as u16).to_le_bytes());
    bytes.extend_from_slice(&h);
    std::fs::write(&p, bytes).unwrap();
    let e = npy::read(&p).unwrap_err().to_string();
    assert!(e.contains("axis lengths"), "{e}");
    // An ordinary empty array still reads.
    npy::write(
        d.path().join("ok.npy"),
        ndarray::ArrayD::<f32>::zeros(ndarray::IxDyn(&[0, 5])).view(),
        WriteMode::CreateNew,
    )
    .unwrap();
    assert_eq!(npy::read(d.path().join("ok.npy")).unwrap().shape(), &[0, 5]);
}

#[test]
fn messages_name_shapes_and_places_in_words() {
    let mut a = ndarray::Array2::<f32>::zeros((4, 6));
    a[[1, 2]] = f32::NAN;
    let e = oct_core::PolarFrame::new(a).unwrap_err().to_string();
    assert!(e.contains("at index (1, 2)") && !e.contains('['), "{e}");
    let e = oct_core::PolarFrame::new(ndarray::Array2::zeros((0, 6))).unwrap_err().to_string();
    assert!(e.contains("0 x 6") && !e.contains('['), "{e}");
    let w = oct_core::WarpVector::new(vec![0.0; 4]).unwrap();
    let e = oct_core::warp::apply(ndarray::Array2::<f32>::zeros((8, 3)).view(), &w).unwrap_err().to_string();
    assert!(e.contains("expected 4, got 8") && !e.contains('['), "{e}");
}
