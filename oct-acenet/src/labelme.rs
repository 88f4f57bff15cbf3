//! LabelMe annotations (the thesis' labelling tool): polygons and line strips drawn on the
//! Cartesian image, read from JSON and encoded per A-line ([`crate::encoding`]).
//!
//! Only what the encoding needs is read: `imageWidth`, `imageHeight` and `shapes` with
//! `label`, `points` and `shape_type` (`polygon`, `linestrip` or `line`). Anything else in the
//! file is ignored; anything wrong in what is read is an [`Error::Annotation`] naming the
//! shape.

use std::path::Path;

use ndarray::Array2;
use oct_core::{ScanGeometry, Surface, SurfaceSet};
use serde::Deserialize;

use crate::encoding::{encode_mask, encode_polyline, polygon_mask};
use crate::{Error, Result};

/// Largest annotation file read (bytes).
pub const MAX_FILE_BYTES: u64 = 16 << 20;

#[derive(Deserialize)]
struct RawFile {
    #[serde(rename = "imageWidth")]
    image_width: usize,
    #[serde(rename = "imageHeight")]
    image_height: usize,
    shapes: Vec<RawShape>,
}

#[derive(Deserialize)]
struct RawShape {
    label: String,
    points: Vec<[f64; 2]>,
    #[serde(default = "default_kind")]
    shape_type: String,
}

fn default_kind() -> String {
    "polygon".into()
}

/// Kind of an annotated shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShapeKind {
    /// A closed region.
    Polygon,
    /// An open boundary.
    Polyline,
}

/// One annotated shape.
#[derive(Debug, Clone, PartialEq)]
pub struct Shape {
    /// The object's label.
    pub label: String,
    /// Region or boundary.
    pub kind: ShapeKind,
    /// Vertices `[col, row]` in image pixels.
    pub points: Vec<[f64; 2]>,
}

/// An annotated image.
#[derive(Debug, Clone, PartialEq)]
pub struct Annotation {
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// The shapes, in file order.
    pub shapes: Vec<Shape>,
}

impl Annotation {
    /// Parses LabelMe JSON text; `origin` names it in errors.
    ///
    /// ```
    /// use oct_acenet::labelme::{Annotation, ShapeKind};
    /// let json = r#"{"imageWidth": 64, "imageHeight": 64, "shapes": [
    ///   {"label": "lumen", "points": [[20,20],[44,20],[44,44],[20,44]], "shape_type": "polygon"}]}"#;
    /// let a = Annotation::parse(json, "example.json")?;
    /// assert_eq!(a.shapes[0].kind, ShapeKind::Polygon);
    /// assert!(Annotation::parse("{\"shapes\": 3}", "bad.json").is_err());
    /// # Ok::<(), oct_acenet::Error>(())
    /// ```
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let bad = |reason: String| Error::Annotation { file: origin.to_string(), reason };
        let raw: RawFile = serde_json::from_str(text).map_err(|e| bad(format!("not LabelMe JSON: {e}")))?;
        if raw.image_width == 0 || raw.image_height == 0 || raw.image_width > 1 << 16 || raw.image_height > 1 << 16 {
            return Err(bad(format!("image size {} x {} is out of range", raw.image_width, raw.image_height)));
        }
        let mut shapes = Vec::with_capacity(raw.shapes.len());
        for (k, s) in raw.shapes.into_iter().enumerate() {
            let kind = match s.shape_type.as_str() {
                "polygon" => ShapeKind::Polygon,
                "linestrip" | "line" => ShapeKind::Polyline,
                other => return Err(bad(format!("shape {k} (`{}`): unsupported shape type `{other}`", s.label))),
            };
            let min = if kind == ShapeKind::Polygon { 3 } else { 2 };
            if s.points.len() < min {
                return Err(bad(format!("shape {k} (`{}`): {} points, needs at least {min}", s.label, s.points.len())));
            }
            let (w, h) = (raw.image_width as f64, raw.image_height as f64);
            if let Some(p) = s.points.iter().find(|p| {
                !(p[0].is_finite() && p[1].is_finite())
                    || p[0] < -0.5
                    || p[1] < -0.5
                    || p[0] > w - 0.5
                    || p[1] > h - 0.5
            }) {
                return Err(bad(format!("shape {k} (`{}`): point {p:?} lies outside the {w} x {h} image", s.label)));
            }
            shapes.push(Shape { label: s.label, kind, points: s.points });
        }
        Ok(Self { width: raw.image_width, height: raw.image_height, shapes })
    }

    /// Reads a LabelMe JSON file (at most [`MAX_FILE_BYTES`]).
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let bad = |reason: String| Error::Annotation { file: name.clone(), reason };
        let len = std::fs::metadata(path).map_err(|e| bad(e.to_string()))?.len();
        if len > MAX_FILE_BYTES {
            return Err(bad(format!("{len} bytes is more than the {MAX_FILE_BYTES}-byte limit")));
        }
        let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
        Self::parse(&text, &name)
    }

    /// Encodes the objects `labels` (in that order) for the polar frame of `geometry`.
    /// Several polygons with one label are united; several polylines keep the nearest
    /// crossing; a label with no shape is absent on every A-line. A shape whose label is not
    /// in `labels` is an error (a typo would otherwise drop an object silently).
    pub fn to_surfaces(&self, geometry: &ScanGeometry, labels: &[&str]) -> Result<SurfaceSet> {
        let size = geometry.size();
        if self.width != size || self.height != size {
            return Err(Error::Annotation {
                file: "<annotation>".into(),
                reason: format!(
                    "image is {} x {}, the geometry's Cartesian image {size} x {size}",
                    self.width, self.height
                ),
            });
        }
        if let Some(s) = self.shapes.iter().find(|s| !labels.contains(&s.label.as_str())) {
            return Err(Error::Annotation {
                file: "<annotation>".into(),
                reason: format!("unknown label `{}` (expected one of {labels:?})", s.label),
            });
        }
        let (n, depth) = (geometry.n_alines(), geometry.depth());
        let mut out = Vec::with_capacity(labels.len());
        for &label in labels {
            let shapes: Vec<&Shape> = self.shapes.iter().filter(|s| s.label == label).collect();
            let surface = if shapes.iter().all(|s| s.kind == ShapeKind::Polygon) {
                let mut mask = Array2::from_elem((n, depth), false);
                for s in &shapes {
                    let m = polygon_mask(&s.points, geometry)?;
                    mask.zip_mut_with(&m, |a, &b| *a |= b);
                }
                encode_mask(mask.view(), label)?
            } else if shapes.iter().all(|s| s.kind == ShapeKind::Polyline) {
                let mut best: Option<Surface> = None;
                for s in &shapes {
                    let e = encode_polyline(&s.points, geometry, label)?;
                    best = Some(match best {
                        None => e,
                        Some(b) => nearest(&b, &e)?,
                    });
                }
                best.expect("at least one polyline")
            } else {
                return Err(Error::Annotation {
                    file: "<annotation>".into(),
                    reason: format!("label `{label}` mixes polygons and polylines"),
                });
            };
            out.push(surface);
        }
        Ok(SurfaceSet::new(out)?)
    }
}

fn nearest(a: &Surface, b: &Surface) -> Result<Surface> {
    let n = a.n_alines();
    let mut up = Vec::with_capacity(n);
    let mut pr = Vec::with_capacity(n);
    for i in 0..n {
        let (pa, pb) = (a.is_present(i), b.is_present(i));
        let v = match (pa, pb) {
            (true, true) => a.upper()[i].min(b.upper()[i]),
            (true, false) => a.upper()[i],
            (false, true) => b.upper()[i],
            (false, false) => a.upper()[i],
        };
        up.push(v);
        pr.push(if pa || pb { 1.0 } else { 0.0 });
    }
    Ok(Surface::new(a.name(), up.clone(), up, pr)?)
}
