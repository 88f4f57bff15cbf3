//! `io::frames::read_frames`: every input kind gives named polar frames on 0..=1, and
//! what cannot be segmented is refused naming the file.

use ndarray::{Array2, Array3};
use oct_core::io::frames::{FrameParams, PngLayout, read_frames};
use oct_core::io::{WriteMode, npy, png, tiff};
use oct_core::{Error, NonFinitePolicy};

fn ramp(n: usize, h: usize, w: usize) -> Array3<u8> {
    Array3::from_shape_fn((n, h, w), |(k, i, d)| ((k * 7 + i * 3 + d) % 256) as u8)
}

#[test]
fn stacks_are_scaled_and_named_per_frame() {
    let d = tempfile::tempdir().unwrap();
    let a = ramp(3, 20, 12);
    let p = d.path().join("s.npy");
    npy::write(&p, a.view().into_dyn(), WriteMode::CreateNew).unwrap();
    let f = read_frames(&p, &FrameParams::default()).unwrap();
    assert_eq!(f.frames.len(), 3);
    assert_eq!(f.frame_size(), (20, 12));
    assert_eq!(f.names[2], format!("{}[2]", p.display()));
    assert!((f.frames[1].view()[[4, 5]] - f32::from(a[[1, 4, 5]]) / 255.0).abs() < 1e-7);
    // u16 TIFF: divided by 65535.
    let t = d.path().join("s.tif");
    let a16 = a.mapv(|v| u16::from(v) * 200);
    tiff::write(&t, a16.view(), WriteMode::CreateNew).unwrap();
    let f = read_frames(&t, &FrameParams::default()).unwrap();
    assert!((f.frames[2].view()[[3, 3]] - f32::from(a16[[2, 3, 3]]) / 65535.0).abs() < 1e-7);
    // A single 2-D f32 frame is one frame, unscaled.
    let one = d.path().join("one.npy");
    let f32frame = Array2::from_shape_fn((16, 9), |(i, j)| (i + j) as f32 * 0.5);
    npy::write(&one, f32frame.view().into_dyn(), WriteMode::CreateNew).unwrap();
    let f = read_frames(&one, &FrameParams::default()).unwrap();
    assert_eq!(f.frames.iter().map(|p| p.view().to_owned()).collect::<Vec<_>>(), vec![f32frame]);
}

#[test]
fn pngs_are_polar_or_cartesian_and_folders_are_sorted() {
    let d = tempfile::tempdir().unwrap();
    // Polar: rows depth, columns A-lines.
    let img = Array2::from_shape_fn((10, 24), |(r, c)| (r * 20 + c) as u8);
    let p = d.path().join("b.png");
    png::write_gray(&p, img.view(), WriteMode::CreateNew).unwrap();
    let f = read_frames(&p, &FrameParams::default()).unwrap();
    assert_eq!(f.frame_size(), (24, 10));
    assert_eq!(f.frames[0].view()[[5, 3]], f32::from(img[[3, 5]]) / 255.0);
    // A square picture is Cartesian by default: cartesian_alines x side / 2.
    let sq = Array2::from_elem((64, 64), 128u8);
    let q = d.path().join("a.png");
    png::write_gray(&q, sq.view(), WriteMode::CreateNew).unwrap();
    let opts = FrameParams { cartesian_alines: 90, ..FrameParams::default() };
    assert_eq!(read_frames(&q, &opts).unwrap().frame_size(), (90, 32));
    let polar = FrameParams { png_layout: PngLayout::Polar, ..opts };
    assert_eq!(read_frames(&q, &polar).unwrap().frame_size(), (64, 64));
    // A folder of pictures of two sizes is refused naming the odd one (sorted: a, b).
    let msg = read_frames(d.path(), &polar).unwrap_err().to_string();
    assert!(msg.contains("b.png") && msg.contains("first picture"), "{msg}");
    std::fs::remove_file(&p).unwrap();
    let c = d.path().join("c.png");
    png::write_gray(&c, sq.view(), WriteMode::CreateNew).unwrap();
    let f = read_frames(d.path(), &polar).unwrap();
    assert_eq!(f.names, vec![q.display().to_string(), c.display().to_string()]);
}

#[test]
fn what_cannot_be_segmented_is_refused_naming_the_file() {
    let d = tempfile::tempdir().unwrap();
    let empty = d.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let msg = read_frames(&empty, &FrameParams::default()).unwrap_err().to_string();
    assert!(msg.contains("empty") && msg.contains(".png"), "{msg}");
    let txt = d.path().join("x.txt");
    std::fs::write(&txt, "hello").unwrap();
    assert!(matches!(read_frames(&txt, &FrameParams::default()), Err(Error::InvalidParameter { name: "path", .. })));
    let p4 = d.path().join("four.npy");
    npy::write(&p4, ndarray::Array4::<u8>::zeros((1, 2, 8, 8)).view().into_dyn(), WriteMode::CreateNew).unwrap();
    assert!(read_frames(&p4, &FrameParams::default()).unwrap_err().to_string().contains("4 dimensions"));
    let nan = d.path().join("nan.npy");
    let mut a = Array3::<f32>::zeros((2, 8, 8));
    a[[1, 2, 3]] = f32::NAN;
    npy::write(&nan, a.view().into_dyn(), WriteMode::CreateNew).unwrap();
    match read_frames(&nan, &FrameParams::default()) {
        Err(Error::InFile { path, source }) => {
            assert_eq!(path, nan);
            assert!(matches!(*source, Error::NonFinite { ref index, .. } if index == &[1, 2, 3]), "{source}");
        }
        other => panic!("{other:?}"),
    }
    // Finite but beyond the supported magnitude: refused by the reader, with the stack index.
    let huge = d.path().join("huge.npy");
    let mut h = Array3::<f32>::zeros((3, 8, 8));
    h[[2, 4, 5]] = 1e20;
    npy::write(&huge, h.view().into_dyn(), WriteMode::CreateNew).unwrap();
    match read_frames(&huge, &FrameParams::default()) {
        Err(Error::InFile { source, .. }) => {
            assert!(matches!(*source, Error::OutOfRange { ref index, .. } if index == &[2, 4, 5]), "{source}");
        }
        other => panic!("{other:?}"),
    }
    let keep = FrameParams { policy: NonFinitePolicy::Replace(0.25), ..FrameParams::default() };
    assert_eq!(read_frames(&nan, &keep).unwrap().frames[1].view()[[2, 3]], 0.25);
    let tiny = d.path().join("tiny.png");
    png::write_gray(&tiny, Array2::<u8>::zeros((4, 30)).view(), WriteMode::CreateNew).unwrap();
    assert!(read_frames(&tiny, &FrameParams::default()).unwrap_err().to_string().contains("8 x 8"));
    let bad = FrameParams { cartesian_alines: 3, ..FrameParams::default() };
    assert!(matches!(read_frames(&tiny, &bad), Err(Error::InvalidParameter { name: "cartesian_alines", .. })));
}
