//! En-face projection of a frame stream (sec. 2.7.1): each A-line of each frame is reduced
//! to one value over a depth range (the sheath excluded), giving an image whose rows are
//! A-lines (angle) and whose columns are frames (pullback position or time).

use ndarray::{Array2, ArrayView3, Axis};

use crate::Result;
use crate::frame::check_depth_range;

/// How an A-line is reduced to one en-face pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Projection {
    /// Mean over the depth range (the thesis' en-face images).
    #[default]
    Mean,
    /// Maximum over the depth range.
    Max,
}

/// Projects `stream` `(n_frames, n_alines, depth)` over depth samples `start..end` into an
/// `(n_alines, n_frames)` en-face image.
///
/// ```
/// use ndarray::Array3;
/// use oct_core::enface::{project, Projection};
/// let stream = Array3::from_shape_fn((3, 4, 10), |(k, _, d)| (k * 10 + d) as f32);
/// let img = project(stream.view(), 2, 10, Projection::Max)?;
/// assert_eq!(img.dim(), (4, 3));
/// assert_eq!(img[[0, 2]], 29.0);
/// # Ok::<(), oct_core::Error>(())
/// ```
pub fn project(stream: ArrayView3<'_, f32>, start: usize, end: usize, projection: Projection) -> Result<Array2<f32>> {
    let (n_frames, n_alines, depth) = stream.dim();
    check_depth_range(start, end, depth)?;
    let mut out = Array2::zeros((n_alines, n_frames));
    for (k, frame) in stream.axis_iter(Axis(0)).enumerate() {
        out.column_mut(k).assign(&project_frame(frame, start, end, projection)?);
    }
    Ok(out)
}

/// One frame's column of [`project`]: each A-line's projection over depth `start..end`. A
/// long stream's en-face image is built from these one frame at a time, with the same
/// values [`project`] gives.
pub fn project_frame(
    frame: ndarray::ArrayView2<'_, f32>,
    start: usize,
    end: usize,
    projection: Projection,
) -> Result<ndarray::Array1<f32>> {
    check_depth_range(start, end, frame.ncols())?;
    Ok(frame
        .outer_iter()
        .map(|aline| {
            let band = aline.slice(ndarray::s![start..end]);
            match projection {
                Projection::Mean => band.iter().map(|&v| v as f64).sum::<f64>() as f32 / (end - start) as f32,
                Projection::Max => band.iter().copied().fold(f32::NEG_INFINITY, f32::max),
            }
        })
        .collect())
}
