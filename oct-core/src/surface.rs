//! Surface sets: per object, per A-line, an upper and a lower boundary depth and a presence
//! probability (sec. 3.3.5). This is the encoding every segmenter produces and the ground
//! truth the synthetic scenes return.

use ndarray::{Array2, Array3, Array4, ArrayView3, s};

use crate::{Error, Result};

/// One object's boundaries over all A-lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Surface {
    name: String,
    upper: Vec<f32>,
    lower: Vec<f32>,
    presence: Vec<f32>,
}

impl Surface {
    /// Builds a surface; the three vectors must have the same non-zero length, be finite,
    /// have presence in `[0, 1]` and `upper <= lower` wherever presence is above 0.
    ///
    /// ```
    /// use oct_core::Surface;
    /// let s = Surface::new("sheath", vec![10.0; 4], vec![12.0; 4], vec![1.0; 4])?;
    /// assert_eq!(s.thickness(0), Some(2.0));
    /// assert!(Surface::new("bad", vec![5.0], vec![4.0], vec![1.0]).is_err());
    /// # Ok::<(), oct_core::Error>(())
    /// ```
    pub fn new(name: impl Into<String>, upper: Vec<f32>, lower: Vec<f32>, presence: Vec<f32>) -> Result<Self> {
        let n = upper.len();
        if n == 0 {
            return Err(Error::Empty { what: "surface", shape: vec![0] });
        }
        for (what, v) in [("surface lower boundary", &lower), ("surface presence", &presence)] {
            if v.len() != n {
                return Err(Error::ShapeMismatch { what, expected: vec![n], got: vec![v.len()] });
            }
        }
        for (what, v) in
            [("surface upper boundary", &upper), ("surface lower boundary", &lower), ("surface presence", &presence)]
        {
            if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                return Err(Error::NonFinite { what, index: vec![i], value: f64::from(*x) });
            }
        }
        if let Some((i, p)) = presence.iter().enumerate().find(|(_, p)| !(0.0..=1.0).contains(*p)) {
            return Err(Error::param("presence", p, format!("A-line {i}: must be in [0, 1]")));
        }
        if let Some(i) = (0..n).find(|&i| presence[i] > 0.0 && upper[i] > lower[i]) {
            return Err(Error::param(
                "surface boundaries",
                format!("upper {} > lower {}", upper[i], lower[i]),
                format!("A-line {i}: the upper boundary must not lie below the lower one"),
            ));
        }
        Ok(Self { name: name.into(), upper, lower, presence })
    }

    /// The object's name ("sheath", "tissue", "lumen", ...).
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Number of A-lines.
    pub fn n_alines(&self) -> usize {
        self.upper.len()
    }
    /// Upper (nearer the probe) boundary depth per A-line.
    pub fn upper(&self) -> &[f32] {
        &self.upper
    }
    /// Lower boundary depth per A-line.
    pub fn lower(&self) -> &[f32] {
        &self.lower
    }
    /// Presence probability per A-line.
    pub fn presence(&self) -> &[f32] {
        &self.presence
    }
    /// Whether the object is present on A-line `i` (presence >= 0.5).
    pub fn is_present(&self, i: usize) -> bool {
        self.presence.get(i).is_some_and(|&p| p >= 0.5)
    }
    /// Thickness `lower - upper` on A-line `i` where present.
    pub fn thickness(&self, i: usize) -> Option<f32> {
        self.is_present(i).then(|| self.lower[i] - self.upper[i])
    }

    /// The object's polar mask `(n_alines, depth)`: pixels `d` with
    /// `upper <= d <= lower` on A-lines where it is present.
    pub fn mask(&self, depth: usize) -> Array2<bool> {
        Array2::from_shape_fn((self.n_alines(), depth), |(i, d)| {
            self.is_present(i) && (d as f32) >= self.upper[i] && (d as f32) <= self.lower[i]
        })
    }
}

/// The surfaces of several objects over the same A-lines.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SurfaceSet {
    surfaces: Vec<Surface>,
}

impl SurfaceSet {
    /// Builds a set; all surfaces must cover the same number of A-lines and have distinct
    /// names.
    pub fn new(surfaces: Vec<Surface>) -> Result<Self> {
        if let Some(first) = surfaces.first() {
            for s in &surfaces {
                if s.n_alines() != first.n_alines() {
                    return Err(Error::ShapeMismatch {
                        what: "surface A-lines in a set",
                        expected: vec![first.n_alines()],
                        got: vec![s.n_alines()],
                    });
                }
            }
            for (i, s) in surfaces.iter().enumerate() {
                if surfaces[..i].iter().any(|t| t.name == s.name) {
                    return Err(Error::param("surface name", &s.name, "appears twice in the set"));
                }
            }
        }
        Ok(Self { surfaces })
    }

    /// The surfaces in order.
    pub fn surfaces(&self) -> &[Surface] {
        &self.surfaces
    }
    /// Number of objects.
    pub fn len(&self) -> usize {
        self.surfaces.len()
    }
    /// True if the set has no objects.
    pub fn is_empty(&self) -> bool {
        self.surfaces.is_empty()
    }
    /// The surface named `name`.
    pub fn get(&self, name: &str) -> Option<&Surface> {
        self.surfaces.iter().find(|s| s.name == name)
    }
    /// Number of A-lines (0 for an empty set).
    pub fn n_alines(&self) -> usize {
        self.surfaces.first().map_or(0, Surface::n_alines)
    }

    /// The set as one array `(n_objects, 3, n_alines)`: rows upper, lower, presence, in
    /// the order of [`SurfaceSet::surfaces`] (the layout the examples and the Python
    /// package write to NPY).
    pub fn to_array(&self) -> Array3<f32> {
        let mut out = Array3::<f32>::zeros((self.len(), 3, self.n_alines()));
        for (o, surf) in self.surfaces.iter().enumerate() {
            for (r, row) in [surf.upper(), surf.lower(), surf.presence()].into_iter().enumerate() {
                for (dst, &v) in out.slice_mut(s![o, r, ..]).iter_mut().zip(row) {
                    *dst = v;
                }
            }
        }
        out
    }

    /// The inverse of [`SurfaceSet::to_array`]: `names[o]` names row block `o` of
    /// `(n_objects, 3, n_alines)`; refuses a wrong shape and what [`Surface::new`] and
    /// [`SurfaceSet::new`] refuse.
    pub fn from_array(names: &[impl AsRef<str>], array: ArrayView3<'_, f32>) -> Result<Self> {
        let (n_obj, rows, n) = array.dim();
        if rows != 3 || n_obj != names.len() {
            return Err(Error::ShapeMismatch {
                what: "surface array (objects, [upper, lower, presence], A-lines)",
                expected: vec![names.len(), 3, n],
                got: array.shape().to_vec(),
            });
        }
        let list = names
            .iter()
            .zip(array.outer_iter())
            .map(|(name, a)| Surface::new(name.as_ref(), a.row(0).to_vec(), a.row(1).to_vec(), a.row(2).to_vec()))
            .collect::<Result<Vec<_>>>()?;
        Self::new(list)
    }

    /// Sets of one stream as one array `(n_frames, n_objects, 3, n_alines)`; every set
    /// must have the first one's object names and A-line count (a `ShapeMismatch` names
    /// the first that does not). An empty slice gives `(0, 0, 3, 0)`.
    pub fn stack(sets: &[SurfaceSet]) -> Result<Array4<f32>> {
        let Some(first) = sets.first() else { return Ok(Array4::zeros((0, 0, 3, 0))) };
        let mut out = Array4::<f32>::zeros((sets.len(), first.len(), 3, first.n_alines()));
        for (k, set) in sets.iter().enumerate() {
            let same_names =
                set.len() == first.len() && set.surfaces.iter().zip(&first.surfaces).all(|(a, b)| a.name == b.name);
            if !same_names || set.n_alines() != first.n_alines() {
                return Err(Error::ShapeMismatch {
                    what: if same_names {
                        "A-lines of a surface set in a stack"
                    } else {
                        "objects of a surface set in a stack"
                    },
                    expected: vec![k, first.len(), first.n_alines()],
                    got: vec![k, set.len(), set.n_alines()],
                });
            }
            out.slice_mut(s![k, .., .., ..]).assign(&set.to_array());
        }
        Ok(out)
    }
}
