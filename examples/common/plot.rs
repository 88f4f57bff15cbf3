//! The examples' figures: an RGB canvas drawn by `plotters` (bitmap backend, antialiased
//! lines and DejaVu Sans text through `ab_glyph`, so no system font is needed), and axes with
//! ticks, grid, legend and labels laid out on it.

use ndarray::Array3;
use oct_core::io::{WriteMode, png};
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::FontStyle;

/// An RGB colour.
pub type Rgb = [u8; 3];

pub const WHITE: Rgb = [255, 255, 255];
pub const BLACK: Rgb = [0, 0, 0];
pub const GREY: Rgb = [170, 170, 170];
pub const LIGHT: Rgb = [225, 225, 225];
/// A colour-blind-safe cycle (Okabe-Ito).
pub const CYCLE: [Rgb; 6] =
    [[0, 114, 178], [213, 94, 0], [0, 158, 115], [204, 121, 167], [230, 159, 0], [86, 180, 233]];

/// The font family every figure uses (DejaVu Sans, embedded by the `dejavu` crate).
const FONT: &str = "sans-serif";

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The embedded DejaVu Sans is a valid TrueType font; a failure would only lose text.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

/// Pixel height of text at `scale` (1: tick labels, 2: titles).
fn font_px(scale: usize) -> f64 {
    11.0 * scale.max(1) as f64
}

fn colour(c: Rgb) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// Pixels, row-major RGB, origin top left.
pub struct Canvas {
    pub w: usize,
    pub h: usize,
    buf: Vec<u8>,
}

impl Canvas {
    pub fn new(w: usize, h: usize, bg: Rgb) -> Self {
        register_font();
        let buf = bg.iter().copied().cycle().take(w * h * 3).collect();
        Self { w, h, buf }
    }

    /// Runs `draw` on a plotters drawing area over the canvas.
    fn area(&mut self, draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>)) {
        let (w, h) = (self.w as u32, self.h as u32);
        let root = BitMapBackend::with_buffer(&mut self.buf, (w, h)).into_drawing_area();
        draw(&root);
        let _ = root.present();
    }

    pub fn set(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = 3 * (y as usize * self.w + x as usize);
            self.buf[i..i + 3].copy_from_slice(&c);
        }
    }

    /// A filled disc of radius `r` px.
    pub fn disc(&mut self, cx: f64, cy: f64, r: f64, c: Rgb) {
        self.area(|a| {
            let _ = a.draw(&Circle::new((cx.round() as i32, cy.round() as i32), r.max(0.5), colour(c).filled()));
        });
    }

    /// A line of `width` px; `dash` = Some((on, off)) in px draws it dashed.
    pub fn line(&mut self, a: (f64, f64), b: (f64, f64), c: Rgb, width: f64, dash: Option<(f64, f64)>) {
        let pts = [(a.0.round() as i32, a.1.round() as i32), (b.0.round() as i32, b.1.round() as i32)];
        let style = colour(c).stroke_width(width.round().max(1.0) as u32);
        self.area(|area| {
            let _ = match dash {
                None => area.draw(&PathElement::new(pts, style)),
                Some((on, off)) => area.draw(&DashedPathElement::new(
                    pts,
                    on.round().max(1.0) as u32,
                    off.round().max(1.0) as u32,
                    style,
                )),
            };
        });
    }

    /// Text at `scale` (1: labels, 2: titles), top-left at (x, y).
    pub fn text(&mut self, x: f64, y: f64, s: &str, c: Rgb, scale: usize) {
        let col = colour(c);
        let style = TextStyle::from((FONT, font_px(scale)).into_font()).color(&col);
        self.area(|a| {
            let _ = a.draw(&Text::new(s.to_string(), (x.round() as i32, y.round() as i32), style));
        });
    }

    /// Width in px of `s` at `scale`.
    pub fn text_width(s: &str, scale: usize) -> f64 {
        register_font();
        (FONT, font_px(scale)).into_font().box_size(s).map_or(0.0, |(w, _)| w as f64)
    }

    /// Text turned a quarter to the left (an axis label), centred on (x, y).
    pub fn text_vertical(&mut self, x: f64, y: f64, s: &str, c: Rgb) {
        let font = (FONT, font_px(1)).into_font().transform(FontTransform::Rotate270);
        let col = colour(c);
        let style = TextStyle::from(font).color(&col);
        let half = Self::text_width(s, 1) / 2.0;
        self.area(|a| {
            let _ = a.draw(&Text::new(s.to_string(), (x.round() as i32, (y + half).round() as i32), style));
        });
    }

    pub fn save(&self, path: &std::path::Path) -> Result<(), oct_core::Error> {
        let px = Array3::from_shape_vec((self.h, self.w, 3), self.buf.clone()).expect("w x h x 3 bytes");
        png::write_rgb(path, px.view(), WriteMode::Overwrite)
    }
}

/// One line of [`Axes::series`]: its label, its points (data coordinates) and its width.
pub type Series<'a> = (&'a str, &'a [(f64, f64)], f64);

/// A data rectangle mapped onto a pixel rectangle.
#[derive(Clone, Copy)]
pub struct Axes {
    pub left: f64,
    pub top: f64,
    pub width: f64,
    pub height: f64,
    pub x: (f64, f64),
    pub y: (f64, f64),
}

fn nice_step(span: f64, target: usize) -> f64 {
    let raw = span / target as f64;
    let mag = 10f64.powf(raw.log10().floor());
    for m in [1.0, 2.0, 5.0, 10.0] {
        if m * mag >= raw {
            return m * mag;
        }
    }
    10.0 * mag
}

fn fmt_tick(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 { 0 } else { (-step.log10().floor()) as usize };
    let v = if v.abs() < step * 1e-6 { 0.0 } else { v };
    format!("{v:.decimals$}")
}

impl Axes {
    /// Pixel position of a data point.
    pub fn px(&self, x: f64, y: f64) -> (f64, f64) {
        (
            self.left + (x - self.x.0) / (self.x.1 - self.x.0) * self.width,
            self.top + (1.0 - (y - self.y.0) / (self.y.1 - self.y.0)) * self.height,
        )
    }

    /// Frame, grid, tick labels, axis labels and title.
    pub fn draw(&self, c: &mut Canvas, title: &str, xlabel: &str, ylabel: &str) {
        let xs = nice_step(self.x.1 - self.x.0, 6);
        let ys = nice_step(self.y.1 - self.y.0, 6);
        let mut v = (self.x.0 / xs).ceil() * xs;
        while v <= self.x.1 + 1e-9 * xs {
            let (px, _) = self.px(v, self.y.0);
            c.line((px, self.top), (px, self.top + self.height), LIGHT, 1.0, None);
            let label = fmt_tick(v, xs);
            c.text(px - Canvas::text_width(&label, 1) / 2.0, self.top + self.height + 5.0, &label, BLACK, 1);
            v += xs;
        }
        let mut v = (self.y.0 / ys).ceil() * ys;
        while v <= self.y.1 + 1e-9 * ys {
            let (_, py) = self.px(self.x.0, v);
            c.line((self.left, py), (self.left + self.width, py), LIGHT, 1.0, None);
            let label = fmt_tick(v, ys);
            c.text(self.left - Canvas::text_width(&label, 1) - 5.0, py - 3.0, &label, BLACK, 1);
            v += ys;
        }
        let (l, t, r, b) = (self.left, self.top, self.left + self.width, self.top + self.height);
        for (a, z) in [((l, t), (r, t)), ((r, t), (r, b)), ((r, b), (l, b)), ((l, b), (l, t))] {
            c.line(a, z, BLACK, 1.0, None);
        }
        c.text(l + (self.width - Canvas::text_width(title, 2)) / 2.0, t - 22.0, title, BLACK, 2);
        c.text(l + (self.width - Canvas::text_width(xlabel, 1)) / 2.0, b + 18.0, xlabel, BLACK, 1);
        c.text_vertical(l - 58.0, t + self.height / 2.0, ylabel, BLACK);
    }

    /// A polyline in data coordinates, clipped to the axes.
    pub fn polyline(&self, c: &mut Canvas, pts: &[(f64, f64)], col: Rgb, width: f64, dash: Option<(f64, f64)>) {
        for w in pts.windows(2) {
            let inside = |p: &(f64, f64)| p.0 >= self.x.0 && p.0 <= self.x.1 && p.1 >= self.y.0 && p.1 <= self.y.1;
            if inside(&w[0]) && inside(&w[1]) {
                c.line(self.px(w[0].0, w[0].1), self.px(w[1].0, w[1].1), col, width, dash);
            }
        }
    }

    /// A legend entry (line sample + text) at row `k`, top-left inside the axes.
    pub fn legend(&self, c: &mut Canvas, k: usize, label: &str, col: Rgb, dash: Option<(f64, f64)>) {
        let y = self.top + 10.0 + 14.0 * k as f64;
        let x = self.left + 10.0;
        c.line((x, y + 3.0), (x + 24.0, y + 3.0), col, 2.0, dash);
        c.text(x + 30.0, y, label, BLACK, 1);
    }

    /// Lines in the colour cycle, then a legend entry for each.
    pub fn series(&self, c: &mut Canvas, lines: &[Series<'_>]) {
        for (k, (_, pts, width)) in lines.iter().enumerate() {
            self.polyline(c, pts, CYCLE[k % CYCLE.len()], *width, None);
        }
        for (k, (label, _, _)) in lines.iter().enumerate() {
            self.legend(c, k, label, CYCLE[k % CYCLE.len()], None);
        }
    }
}
