//! A small RGB canvas for the examples' figures: lines, dashes, discs, a 5 x 7 pixel font,
//! and axes with ticks. Written so the examples need no plotting dependency or font file.

use ndarray::Array3;
use oct_core::io::{WriteMode, png};

/// An RGB colour.
pub type Rgb = [u8; 3];

pub const WHITE: Rgb = [255, 255, 255];
pub const BLACK: Rgb = [0, 0, 0];
pub const GREY: Rgb = [170, 170, 170];
pub const LIGHT: Rgb = [225, 225, 225];
/// A colour-blind-safe cycle (Okabe-Ito).
pub const CYCLE: [Rgb; 6] =
    [[0, 114, 178], [213, 94, 0], [0, 158, 115], [204, 121, 167], [230, 159, 0], [86, 180, 233]];

/// Pixels, row-major, origin top left.
pub struct Canvas {
    pub w: usize,
    pub h: usize,
    px: Array3<u8>,
}

impl Canvas {
    pub fn new(w: usize, h: usize, bg: Rgb) -> Self {
        let mut px = Array3::zeros((h, w, 3));
        for mut p in px.rows_mut() {
            p.assign(&ndarray::arr1(&bg));
        }
        Self { w, h, px }
    }

    pub fn set(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            for (k, &v) in c.iter().enumerate() {
                self.px[[y as usize, x as usize, k]] = v;
            }
        }
    }

    /// A filled disc of radius `r` px.
    pub fn disc(&mut self, cx: f64, cy: f64, r: f64, c: Rgb) {
        let ri = r.ceil() as i64;
        let (x0, y0) = (cx.round() as i64, cy.round() as i64);
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                let (x, y) = (x0 + dx, y0 + dy);
                if ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt() <= r + 0.25 {
                    self.set(x, y, c);
                }
            }
        }
    }

    /// A line of `width` px; `dash` = Some((on, off)) in px draws it dashed.
    pub fn line(&mut self, a: (f64, f64), b: (f64, f64), c: Rgb, width: f64, dash: Option<(f64, f64)>) {
        let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        let steps = (len * 2.0).ceil().max(1.0) as usize;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            if let Some((on, off)) = dash
                && (t * len) % (on + off) > on
            {
                continue;
            }
            let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
            if width <= 1.0 {
                self.set(x.round() as i64, y.round() as i64, c);
            } else {
                self.disc(x, y, width / 2.0, c);
            }
        }
    }

    /// Text in the 5 x 7 font (upper case), `scale` px per font pixel, top-left at (x, y).
    pub fn text(&mut self, x: f64, y: f64, s: &str, c: Rgb, scale: usize) {
        let mut cx = x.round() as i64;
        let y = y.round() as i64;
        for ch in s.chars() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        for sy in 0..scale {
                            for sx in 0..scale {
                                self.set(cx + (col * scale + sx) as i64, y + (row * scale + sy) as i64, c);
                            }
                        }
                    }
                }
            }
            cx += (6 * scale) as i64;
        }
    }

    /// Width in px of `s` at `scale`.
    pub fn text_width(s: &str, scale: usize) -> f64 {
        (s.chars().count() * 6 * scale) as f64
    }

    pub fn save(&self, path: &std::path::Path) -> Result<(), oct_core::Error> {
        png::write_rgb(path, self.px.view(), WriteMode::Overwrite)
    }
}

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
        // Vertical label, one character per line.
        let n = ylabel.chars().count() as f64;
        for (k, ch) in ylabel.chars().enumerate() {
            let y = t + self.height / 2.0 - n * 5.0 + k as f64 * 10.0;
            c.text(l - 52.0, y, &ch.to_string(), BLACK, 1);
        }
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
}

fn glyph(ch: char) -> [u8; 7] {
    match ch.to_ascii_uppercase() {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' | 'µ' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        '+' => [0, 0x04, 0x04, 0x1F, 0x04, 0x04, 0],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '/' => [0, 0x01, 0x02, 0x04, 0x08, 0x10, 0],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '_' => [0, 0, 0, 0, 0, 0, 0x1F],
        '°' => [0x0C, 0x12, 0x12, 0x0C, 0, 0, 0],
        '<' => [0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02],
        '>' => [0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08],
        '^' => [0x04, 0x0A, 0x11, 0, 0, 0, 0],
        '*' => [0, 0x04, 0x15, 0x0E, 0x15, 0x04, 0],
        '\'' => [0x04, 0x04, 0x08, 0, 0, 0, 0],
        _ => [0; 7],
    }
}
