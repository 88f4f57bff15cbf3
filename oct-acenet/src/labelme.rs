//! LabelMe annotations (the thesis' labelling tool), read from JSON and encoded per A-line:
//!
//! - on the **Cartesian** image: polygons and line strips ([`Annotation::to_surfaces`],
//!   through [`crate::encoding`]);
//! - on the **polar** (rectangular) image, rows = depth and columns = A-lines, the way the
//!   thesis' own set is drawn: one `linestrip` per boundary across all A-lines, labels
//!   often numeric strings mapped to names ([`PolarLabels`], e.g. `1=sheath,2=tissue`). A
//!   contour that runs along the image bottom means the object is absent on those
//!   A-lines ([`Annotation::polar_boundaries`]). The image is embedded as base64
//!   `imageData` (PNG) or named by `imagePath` beside the file ([`Annotation::image`]).
//!
//! Only what the encoding needs is read: `imageWidth`, `imageHeight` and `shapes` with
//! `label`, `points` and `shape_type` (`polygon`, `linestrip` or `line`). Anything else in the
//! file is ignored; anything wrong in what is read is an [`Error::Annotation`] naming the
//! shape. Points on or past the image edge (up to one image size out) are clamped to it,
//! as annotators drag contours past the edge: on a polar image, a contour dragged below
//! the last row marks the object absent there.

use std::path::Path;

use ndarray::Array2;
use oct_core::text::OneOf;
use oct_core::{ScanGeometry, Surface, SurfaceSet};
use serde::Deserialize;

use crate::encoding::{encode_mask, encode_polyline, polygons_mask};
use crate::{Error, Result};

use oct_core::io::ReadLimits;

#[derive(Deserialize)]
struct RawFile {
    #[serde(rename = "imageWidth")]
    image_width: usize,
    #[serde(rename = "imageHeight")]
    image_height: usize,
    shapes: Vec<RawShape>,
    #[serde(rename = "imagePath", default)]
    image_path: Option<String>,
    #[serde(rename = "imageData", default)]
    image_data: Option<String>,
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
    /// Vertices `[col, row]` in image pixels, clamped to the image.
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
    /// `imagePath`: the image file, relative to the JSON's folder.
    pub image_path: Option<String>,
    /// `imageData`: the image itself, base64.
    pub image_data: Option<String>,
    /// Where the annotation came from (the file, or the `origin` given to
    /// [`Annotation::parse`]), named in errors.
    pub origin: String,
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
        Self::parse_with_limits(text, origin, ReadLimits::default())
    }

    /// [`Annotation::parse`] refusing more than [`ReadLimits::max_shapes`] shapes or
    /// [`ReadLimits::max_vertices`] vertices in all.
    pub fn parse_with_limits(text: &str, origin: &str, limits: ReadLimits) -> Result<Self> {
        let bad = |reason: String| Error::Annotation { file: origin.to_string(), reason };
        let raw: RawFile = serde_json::from_str(text).map_err(|e| bad(format!("not LabelMe JSON: {e}")))?;
        if raw.shapes.len() > limits.max_shapes {
            return Err(bad(format!(
                "{} shapes, more than the {} allowed (raise `ReadLimits::max_shapes`)",
                raw.shapes.len(),
                limits.max_shapes
            )));
        }
        let vertices: usize = raw.shapes.iter().map(|s| s.points.len()).sum();
        if vertices > limits.max_vertices {
            return Err(bad(format!(
                "{vertices} vertices, more than the {} allowed (raise `ReadLimits::max_vertices`)",
                limits.max_vertices
            )));
        }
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
            // Annotators drag a contour onto and past the image edge (the thesis' own
            // file reaches row 785 of a 770-row image, meaning "absent there"): points
            // up to one image size outside are clamped to the edge; farther, or not
            // finite, is a coordinate error.
            let margin = w.max(h);
            if let Some(p) = s.points.iter().find(|p| {
                !(p[0].is_finite() && p[1].is_finite())
                    || p[0] < -margin
                    || p[1] < -margin
                    || p[0] > w - 1.0 + margin
                    || p[1] > h - 1.0 + margin
            }) {
                return Err(bad(format!(
                    "shape {k} (`{}`): point ({}, {}) lies far outside the {w} x {h} image (more than {margin} px past its edge)",
                    s.label, p[0], p[1]
                )));
            }
            let points: Vec<[f64; 2]> =
                s.points.iter().map(|p| [p[0].clamp(0.0, w - 1.0), p[1].clamp(0.0, h - 1.0)]).collect();
            shapes.push(Shape { label: s.label, kind, points });
        }
        Ok(Self {
            width: raw.image_width,
            height: raw.image_height,
            shapes,
            image_path: raw.image_path.filter(|p| !p.is_empty()),
            image_data: raw.image_data.filter(|d| !d.is_empty()),
            origin: origin.to_string(),
        })
    }

    /// Reads a LabelMe JSON file with default [`ReadLimits`] (at most 16 MiB, a regular
    /// file: a link to a device is refused, not read).
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        Self::read_with_limits(path, ReadLimits::default())
    }

    /// Reads a LabelMe JSON file under `limits` ([`ReadLimits::max_text_bytes`],
    /// [`ReadLimits::max_shapes`], [`ReadLimits::max_vertices`]).
    pub fn read_with_limits(path: impl AsRef<Path>, limits: ReadLimits) -> Result<Self> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let bad = |reason: String| Error::Annotation { file: name.clone(), reason };
        let text = oct_core::io::read_text_bounded(path, limits.max_text_bytes, "max_text_bytes")
            .map_err(|e| bad(e.to_string()))?;
        let mut a = Self::parse_with_limits(&text, &name, limits)?;
        a.origin = name;
        Ok(a)
    }

    /// Encodes the objects `labels` (in that order) for the polar frame of `geometry`.
    /// Several polygons with one label are united; several polylines keep the nearest
    /// crossing; a label with no shape is absent on every A-line. A shape whose label is not
    /// in `labels` is an error (a typo would otherwise drop an object silently).
    pub fn to_surfaces(&self, geometry: &ScanGeometry, labels: &[&str]) -> Result<SurfaceSet> {
        let size = geometry.size();
        if self.width != size || self.height != size {
            return Err(Error::Annotation {
                file: self.origin.clone(),
                reason: format!(
                    "image is {} x {}, the geometry's Cartesian image {size} x {size}",
                    self.width, self.height
                ),
            });
        }
        if let Some(s) = self.shapes.iter().find(|s| !labels.contains(&s.label.as_str())) {
            return Err(Error::Annotation {
                file: self.origin.clone(),
                reason: format!("unknown label `{}` (expected {})", s.label, OneOf(labels)),
            });
        }
        let (n, depth) = (geometry.n_alines(), geometry.depth());
        let mut out = Vec::with_capacity(labels.len());
        for &label in labels {
            let shapes: Vec<&Shape> = self.shapes.iter().filter(|s| s.label == label).collect();
            let surface = if shapes.iter().all(|s| s.kind == ShapeKind::Polygon) {
                let polys: Vec<&[[f64; 2]]> = shapes.iter().map(|s| s.points.as_slice()).collect();
                let mask = if polys.is_empty() {
                    Array2::from_elem((n, depth), false)
                } else {
                    polygons_mask(&polys, geometry)?
                };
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
                    file: self.origin.clone(),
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

/// Maps the labels of a polar annotation to object names and says which boundary each
/// contour is: `"1=sheath,2=tissue"`, or `"sheath=sheath:lower"`. A contour's side is
/// `lower` for `sheath` / `catheter` (the outer boundary) and `upper` otherwise (a
/// surface), unless `:upper` or `:lower` is given. A label not in the map keeps its own
/// name when the map is empty ([`PolarLabels::identity`]).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct PolarLabels {
    map: Vec<(String, String, Side)>,
}

/// Which boundary of an object a contour marks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The boundary nearer the probe.
    Upper,
    /// The boundary farther from the probe.
    Lower,
}

fn default_side(name: &str) -> Side {
    if matches!(name, "sheath" | "catheter") { Side::Lower } else { Side::Upper }
}

impl PolarLabels {
    /// No map: labels are object names.
    pub fn identity() -> Self {
        Self::default()
    }

    /// Parses `LABEL=NAME[:upper|:lower]` pairs, comma-separated.
    ///
    /// ```
    /// use oct_acenet::labelme::{PolarLabels, Side};
    /// let m = PolarLabels::parse("1=sheath,2=tissue")?;
    /// assert_eq!(m.resolve("1"), Some(("sheath".to_string(), Side::Lower)));
    /// assert_eq!(m.resolve("2"), Some(("tissue".to_string(), Side::Upper)));
    /// assert_eq!(m.resolve("3"), None);
    /// assert!(PolarLabels::parse("1=sheath:middle").is_err());
    /// # Ok::<(), oct_acenet::Error>(())
    /// ```
    pub fn parse(s: &str) -> Result<Self> {
        let bad = |value: &str, reason: &'static str| Error::InvalidParameter {
            name: "labels",
            value: value.to_string(),
            expected: reason.into(),
        };
        let mut map = Vec::new();
        for pair in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (label, target) =
                pair.split_once('=').ok_or_else(|| bad(pair, "each entry is LABEL=NAME[:upper|:lower]"))?;
            let (name, side) = match target.split_once(':') {
                None => (target.trim(), default_side(target.trim())),
                Some((n, "upper")) => (n.trim(), Side::Upper),
                Some((n, "lower")) => (n.trim(), Side::Lower),
                Some(_) => return Err(bad(pair, "the side must be upper or lower")),
            };
            if label.trim().is_empty() || name.is_empty() {
                return Err(bad(pair, "empty label or name"));
            }
            if map.iter().any(|(l, _, _): &(String, String, Side)| l == label.trim()) {
                return Err(bad(pair, "this label is mapped twice"));
            }
            map.push((label.trim().to_string(), name.to_string(), side));
        }
        Ok(Self { map })
    }

    /// The object name and side of `label`: from the map, or the label itself (with its
    /// default side) when the map is empty; `None` for a label the map does not list.
    pub fn resolve(&self, label: &str) -> Option<(String, Side)> {
        if self.map.is_empty() {
            return Some((label.to_string(), default_side(label)));
        }
        self.map.iter().find(|(l, _, _)| l == label).map(|(_, n, s)| (n.clone(), *s))
    }
}

/// One boundary read off a polar annotation: a depth on every A-line (column).
#[derive(Debug, Clone, PartialEq)]
pub struct PolarBoundary {
    /// Object name (after [`PolarLabels`]).
    pub name: String,
    /// Which boundary of the object.
    pub side: Side,
    /// Depth (px, rows) per A-line.
    pub depth: Vec<f32>,
    /// Whether the object is seen on each A-line (false where the contour runs along the
    /// image bottom).
    pub present: Vec<bool>,
}

impl Annotation {
    /// Reads the boundaries of a polar annotation: every shape must be a `linestrip` (or
    /// `line`); its points are interpolated linearly over the columns, and a contour
    /// within `bottom_tolerance` px of the last row marks the object absent there. A label
    /// drawn as several strips is one boundary (the shallower where they overlap). A
    /// column no strip covers is interpolated across the 0 / 360 degree seam when the gap
    /// is at most 2 % of the width; a wider gap is an error, as are polygons, labels the
    /// map does not list, and two labels resolving to the same boundary. `origin` names the
    /// file in errors.
    pub fn polar_boundaries(
        &self,
        labels: &PolarLabels,
        bottom_tolerance: f32,
        origin: &str,
    ) -> Result<Vec<PolarBoundary>> {
        let bad = |reason: String| Error::Annotation { file: origin.to_string(), reason };
        let (w, h) = (self.width, self.height);
        let mut out: Vec<(PolarBoundary, Vec<bool>)> = Vec::new();
        for (k, s) in self.shapes.iter().enumerate() {
            if s.kind != ShapeKind::Polyline {
                return Err(bad(format!(
                    "shape {k} (`{}`) is a polygon; a polar annotation has one linestrip per boundary",
                    s.label
                )));
            }
            let (name, side) = labels
                .resolve(&s.label)
                .ok_or_else(|| bad(format!("shape {k}: label `{}` is not in the label map", s.label)))?;
            let mut pts = s.points.clone();
            pts.sort_by(|a, b| a[0].total_cmp(&b[0]));
            let entry = match out.iter_mut().position(|(b, _)| b.name == name && b.side == side) {
                Some(i) => &mut out[i],
                None => {
                    out.push((
                        PolarBoundary {
                            name: name.clone(),
                            side,
                            depth: vec![f32::INFINITY; w],
                            present: vec![false; w],
                        },
                        vec![false; w],
                    ));
                    out.last_mut().expect("pushed")
                }
            };
            for c in 0..w {
                let x = c as f64;
                let Some(j) = pts.windows(2).position(|p| p[0][0] <= x + 0.5 && x - 0.5 <= p[1][0]) else { continue };
                let (a, b) = (pts[j], pts[j + 1]);
                let t = if b[0] > a[0] { ((x - a[0]) / (b[0] - a[0])).clamp(0.0, 1.0) } else { 0.0 };
                let y = (a[1] + t * (b[1] - a[1])) as f32;
                let (depth, covered) = (&mut entry.0.depth, &mut entry.1);
                if !covered[c] || y < depth[c] {
                    depth[c] = y;
                }
                covered[c] = true;
            }
        }
        if let Some(names) = labels_twice(labels, &self.shapes) {
            return Err(bad(format!("labels {names} map to the same boundary")));
        }
        let max_gap = (w / 50).max(1);
        let bottom = (h as f32 - 1.0) - bottom_tolerance;
        out.into_iter()
            .map(|(mut b, covered)| {
                let Some(first) = covered.iter().position(|&c| c) else {
                    return Err(bad(format!("`{}`: no point inside the image", b.name)));
                };
                // Longest run of uncovered columns, circularly.
                let mut gap = 0;
                let mut run = 0;
                for k in 0..w {
                    if covered[(first + 1 + k) % w] {
                        run = 0;
                    } else {
                        run += 1;
                        gap = gap.max(run);
                    }
                }
                if gap > max_gap {
                    return Err(bad(format!(
                        "`{}` leaves {gap} of {w} A-lines uncovered; a polar contour must run across all of them (at most {max_gap} missing at the seam)",
                        b.name
                    )));
                }
                for c in 0..w {
                    if !covered[c] {
                        let prev = (1..w).map(|k| (c + w - k) % w).find(|&i| covered[i]).expect("one covered");
                        let next = (1..w).map(|k| (c + k) % w).find(|&i| covered[i]).expect("one covered");
                        let (dp, dn) = ((c + w - prev) % w, (next + w - c) % w);
                        let t = dp as f32 / (dp + dn) as f32;
                        b.depth[c] = b.depth[prev] * (1.0 - t) + b.depth[next] * t;
                    }
                }
                for c in 0..w {
                    b.present[c] = b.depth[c] < bottom;
                    b.depth[c] = b.depth[c].clamp(0.0, h as f32 - 1.0);
                }
                Ok(b)
            })
            .collect()
    }

    /// The annotated image as 8-bit grey `(rows, cols)`: the embedded `imageData` (base64
    /// PNG) if there is one, else `imagePath` resolved beside `json_path`, else a PNG of
    /// the JSON's own name. Errors name the file; a size other than the annotation's is
    /// one.
    pub fn image(&self, json_path: &Path) -> Result<Array2<u8>> {
        use base64::Engine as _;
        let name = json_path.display().to_string();
        let bad = |reason: String| Error::Annotation { file: name.clone(), reason };
        let img = if let Some(data) = &self.image_data {
            let bytes = base64::engine::general_purpose::STANDARD
                .decode(data.trim())
                .map_err(|e| bad(format!("imageData is not base64: {e}")))?;
            if !bytes.starts_with(b"\x89PNG") {
                return Err(bad("imageData is not a PNG (only PNG images are read)".into()));
            }
            oct_core::io::png::decode_gray(&bytes, json_path).map_err(|e| bad(format!("imageData: {e}")))?
        } else {
            let dir = json_path.parent().unwrap_or(Path::new("."));
            let path = match &self.image_path {
                Some(p) => dir.join(p),
                None => json_path.with_extension("png"),
            };
            oct_core::io::png::read_gray(&path).map_err(|e| bad(format!("image {}: {e}", path.display())))?
        };
        if img.dim() != (self.height, self.width) {
            return Err(bad(format!(
                "image is {} x {}, the annotation says {} x {}",
                img.ncols(),
                img.nrows(),
                self.width,
                self.height
            )));
        }
        Ok(img)
    }

    /// Whether this looks like a polar annotation: every shape a line strip spanning at
    /// least 95 % of the image width, or an image that is not square (a Cartesian view
    /// is).
    pub fn looks_polar(&self) -> bool {
        self.width != self.height
            || (!self.shapes.is_empty()
                && self.shapes.iter().all(|s| {
                    let (lo, hi) =
                        s.points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |m, p| (m.0.min(p[0]), m.1.max(p[0])));
                    s.kind == ShapeKind::Polyline && hi - lo >= 0.95 * (self.width as f64 - 1.0)
                }))
    }
}

fn labels_twice(labels: &PolarLabels, shapes: &[Shape]) -> Option<String> {
    let mut seen: Vec<(&str, String, Side)> = Vec::new();
    for s in shapes {
        let (n, side) = labels.resolve(&s.label)?;
        if let Some((l, _, _)) = seen.iter().find(|(l, nn, ss)| *l != s.label && *nn == n && *ss == side) {
            return Some(format!("`{l}` and `{}`", s.label));
        }
        seen.push((&s.label, n, side));
    }
    None
}

/// Writes a polar LabelMe annotation: one `linestrip` per boundary (`(label, depth per
/// A-line, present per A-line)`, absent A-lines drawn along the last row), points every
/// `step` A-lines plus the last, the image embedded as base64 PNG when `embed_png` holds
/// its bytes, else named by `image_path`. The inverse of [`Annotation::polar_boundaries`]
/// up to the point spacing.
pub fn polar_json(
    width: usize,
    height: usize,
    boundaries: &[(&str, &[f32], &[bool])],
    step: usize,
    image_path: Option<&str>,
    embed_png: Option<&[u8]>,
) -> String {
    use base64::Engine as _;
    let step = step.max(1);
    let bottom = height as f32 - 1.0;
    let shapes: Vec<serde_json::Value> = boundaries
        .iter()
        .map(|(label, depth, present)| {
            let mut cols: Vec<usize> = (0..width).step_by(step).collect();
            if cols.last() != Some(&(width - 1)) {
                cols.push(width - 1);
            }
            let points: Vec<[f64; 2]> =
                cols.iter().map(|&c| [c as f64, if present[c] { depth[c] as f64 } else { bottom as f64 }]).collect();
            serde_json::json!({"label": label, "points": points, "shape_type": "linestrip", "group_id": null, "flags": {}})
        })
        .collect();
    let data = embed_png.map(|b| base64::engine::general_purpose::STANDARD.encode(b));
    serde_json::to_string_pretty(&serde_json::json!({
        "version": "5.4.1",
        "flags": {},
        "shapes": shapes,
        "imagePath": image_path.unwrap_or(""),
        "imageData": data,
        "imageHeight": height,
        "imageWidth": width,
    }))
    .expect("JSON values serialise")
}
