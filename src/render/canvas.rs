//! What a chart draws on: a raster [`Image`] or an SVG document ([`Svg`]).
//!
//! The charts lay themselves out once, in pixels, with the embedded font's metrics, and
//! issue the same calls to either surface: a PNG for the pictures that are rasters anyway
//! (previews, composites), an SVG for charts, which stay sharp at any zoom and whose text the
//! browser draws. Coordinates are pixels with pixel centres at +0.5 on both.

use std::fmt::Write as _;

use base64::Engine as _;

use super::Image;
use super::font::{self, draw_text, draw_text_up, text_height, text_width};
use super::raster::{Rect, clip_segment};

/// Where a line of text sits relative to the x it is drawn at.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Anchor {
    /// The text starts at x.
    Start,
    /// The text is centred on x.
    Middle,
    /// The text ends at x.
    End,
}

impl Anchor {
    /// The left edge of a `w`-pixel line anchored at `x`.
    fn left(self, x: i32, w: i32) -> i32 {
        match self {
            Anchor::Start => x,
            Anchor::Middle => x - w / 2,
            Anchor::End => x - w,
        }
    }
}

/// The drawing operations the charts use. Shapes clip to `clip`, intersected with the
/// surface.
pub trait Canvas {
    /// Width and height in pixels.
    fn size(&self) -> (u32, u32);
    /// The whole surface.
    fn bounds(&self) -> Rect {
        let (w, h) = self.size();
        Rect::new(0, 0, w as i32, h as i32)
    }
    /// Fills the `w`×`h` rectangle at (`x`, `y`).
    fn fill_rect(&mut self, x: i32, y: i32, w: i32, h: i32, c: [u8; 3]);
    /// The one-pixel outline just inside `r`.
    fn stroke_rect(&mut self, r: Rect, c: [u8; 3]);
    /// Covers `r` with `c` at opacity `a`, the data beneath still showing.
    fn wash(&mut self, r: Rect, c: [u8; 3], a: f32);
    /// A segment `width` pixels wide with round caps.
    fn segment(&mut self, clip: Rect, a: (f64, f64), b: (f64, f64), width: f64, c: [u8; 3]);
    /// A polyline; a non-finite point breaks it.
    fn polyline(&mut self, clip: Rect, pts: &[(f64, f64)], width: f64, c: [u8; 3]);
    /// A filled disc.
    fn disc(&mut self, clip: Rect, centre: (f64, f64), radius: f64, c: [u8; 3]);
    /// One line of text, its box's top at `y`, anchored at `x`.
    fn text(&mut self, x: i32, y: i32, text: &str, c: [u8; 3], scale: u32, anchor: Anchor);
    /// Text reading upward, in the box [`text_height`] wide and [`text_width`] tall whose
    /// top-left corner is (`x`, `y`).
    fn text_up(&mut self, x: i32, y: i32, text: &str, c: [u8; 3], scale: u32);
    /// `img` scaled to fill `r`, each of its pixels a block (a heat map's cells).
    fn image(&mut self, r: Rect, img: &Image);
}

impl Canvas for Image {
    fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }
    fn fill_rect(&mut self, x: i32, y: i32, w: i32, h: i32, c: [u8; 3]) {
        Image::fill_rect(self, x, y, w, h, c);
    }
    fn stroke_rect(&mut self, r: Rect, c: [u8; 3]) {
        Image::stroke_rect(self, r, c);
    }
    fn wash(&mut self, r: Rect, c: [u8; 3], a: f32) {
        let r = r.intersect(&Canvas::bounds(self));
        for y in r.y0..r.y1 {
            for x in r.x0..r.x1 {
                self.blend(x, y, c, a);
            }
        }
    }
    fn segment(&mut self, clip: Rect, a: (f64, f64), b: (f64, f64), width: f64, c: [u8; 3]) {
        Image::segment(self, clip, a, b, width, c);
    }
    fn polyline(&mut self, clip: Rect, pts: &[(f64, f64)], width: f64, c: [u8; 3]) {
        Image::polyline(self, clip, pts, width, c);
    }
    fn disc(&mut self, clip: Rect, centre: (f64, f64), radius: f64, c: [u8; 3]) {
        Image::disc(self, clip, centre, radius, c);
    }
    fn text(&mut self, x: i32, y: i32, text: &str, c: [u8; 3], scale: u32, anchor: Anchor) {
        let x = anchor.left(x, text_width(text, scale) as i32);
        draw_text(self, x, y, text, c, scale);
    }
    fn text_up(&mut self, x: i32, y: i32, text: &str, c: [u8; 3], scale: u32) {
        draw_text_up(self, x, y, text, c, scale);
    }
    fn image(&mut self, r: Rect, img: &Image) {
        if img.width == 0 || img.height == 0 || r.is_empty() {
            return;
        }
        let (w, h) = (r.width() as i64, r.height() as i64);
        let clip = r.intersect(&Canvas::bounds(self));
        for y in clip.y0..clip.y1 {
            let sy = ((y - r.y0) as i64 * img.height as i64 / h) as u32;
            for x in clip.x0..clip.x1 {
                let sx = ((x - r.x0) as i64 * img.width as i64 / w) as u32;
                self.put(x, y, img.pixel(sx, sy));
            }
        }
    }
}

/// An SVG document being drawn. Shapes clipped to a rectangle go into a nested `<svg>`
/// viewport of that rectangle, which clips them without ids; consecutive shapes with the
/// same clip share one.
pub struct Svg {
    width: u32,
    height: u32,
    body: String,
    /// The clip of the open nested viewport, if one is open.
    open: Option<Rect>,
}

/// A number as SVG text: at most two decimals, no trailing zeros.
fn num(v: f64) -> String {
    let s = format!("{:.2}", v);
    let s = s.trim_end_matches('0').trim_end_matches('.');
    match s {
        "-0" | "" => "0".into(),
        _ => s.into(),
    }
}

fn hex(c: [u8; 3]) -> String {
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// Text for an SVG text node: markup escaped, and control characters (which XML cannot
/// hold) drawn as the box the raster draws for them.
fn text_node(s: &str) -> String {
    let s: String = s
        .chars()
        .map(|c| if c.is_control() { '\u{25A1}' } else { c })
        .collect();
    crate::vtk::xml_attr(&s)
}

impl Svg {
    /// A `w`×`h` document filled with `background`.
    pub fn new(w: u32, h: u32, background: [u8; 3]) -> Svg {
        let mut s = Svg {
            width: w,
            height: h,
            body: String::new(),
            open: None,
        };
        s.fill_rect(0, 0, w as i32, h as i32, background);
        s
    }

    /// Closes any nested viewport, then opens one for `clip` unless it is the whole surface.
    fn clip_to(&mut self, clip: Option<Rect>) {
        let clip = clip.filter(|c| *c != Canvas::bounds(self));
        if self.open == clip {
            return;
        }
        if self.open.take().is_some() {
            self.body.push_str("</svg>\n");
        }
        if let Some(r) = clip {
            let _ = writeln!(
                self.body,
                r#"<svg x="{0}" y="{1}" width="{2}" height="{3}" viewBox="{0} {1} {2} {3}">"#,
                r.x0,
                r.y0,
                r.width().max(0),
                r.height().max(0)
            );
            self.open = Some(r);
        }
    }

    /// Draws `child` with its top-left corner at (`x`, `y`).
    pub fn embed(&mut self, x: i32, y: i32, child: Svg) {
        self.clip_to(None);
        let (w, h) = (child.width, child.height);
        let body = child.into_body();
        let _ = writeln!(
            self.body,
            r#"<svg x="{x}" y="{y}" width="{w}" height="{h}" viewBox="0 0 {w} {h}">"#
        );
        self.body.push_str(&body);
        self.body.push_str("</svg>\n");
    }

    fn into_body(mut self) -> String {
        self.clip_to(None);
        self.body
    }

    /// The finished document.
    pub fn finish(self) -> String {
        let (w, h) = (self.width, self.height);
        let body = self.into_body();
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" \
             viewBox=\"0 0 {w} {h}\" font-family=\"{}\" \
             style=\"font-feature-settings:'cv05' 1,'cv08' 1\">\n{body}</svg>\n",
            font::FAMILY
        )
    }

    fn em(scale: u32) -> String {
        num(font::em_px(scale) as f64)
    }
}

impl Canvas for Svg {
    fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }
    fn fill_rect(&mut self, x: i32, y: i32, w: i32, h: i32, c: [u8; 3]) {
        if w <= 0 || h <= 0 {
            return;
        }
        self.clip_to(None);
        let _ = writeln!(
            self.body,
            r#"<rect x="{x}" y="{y}" width="{w}" height="{h}" fill="{}"/>"#,
            hex(c)
        );
    }
    fn stroke_rect(&mut self, r: Rect, c: [u8; 3]) {
        if r.is_empty() {
            return;
        }
        self.clip_to(None);
        let _ = writeln!(
            self.body,
            r#"<rect x="{}" y="{}" width="{}" height="{}" fill="none" stroke="{}"/>"#,
            num(r.x0 as f64 + 0.5),
            num(r.y0 as f64 + 0.5),
            (r.width() - 1).max(0),
            (r.height() - 1).max(0),
            hex(c)
        );
    }
    fn wash(&mut self, r: Rect, c: [u8; 3], a: f32) {
        if r.is_empty() {
            return;
        }
        self.clip_to(None);
        let _ = writeln!(
            self.body,
            r#"<rect x="{}" y="{}" width="{}" height="{}" fill="{}" fill-opacity="{}"/>"#,
            r.x0,
            r.y0,
            r.width(),
            r.height(),
            hex(c),
            num(a as f64)
        );
    }
    fn segment(&mut self, clip: Rect, a: (f64, f64), b: (f64, f64), width: f64, c: [u8; 3]) {
        self.polyline(clip, &[a, b], width, c);
    }
    fn polyline(&mut self, clip: Rect, pts: &[(f64, f64)], width: f64, c: [u8; 3]) {
        let clip = clip.intersect(&Canvas::bounds(self));
        if clip.is_empty() {
            return;
        }
        // Each segment is cut to the clip grown by the pen, as the raster does, so a point
        // far off the axes costs nothing and writes no huge coordinate; the viewport does
        // the exact clipping.
        let pad = width * 0.5 + 2.0;
        let (lo, hi) = (
            (clip.x0 as f64 - pad, clip.y0 as f64 - pad),
            (clip.x1 as f64 + pad, clip.y1 as f64 + pad),
        );
        let finite = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
        let mut d = String::new();
        let mut pen: Option<(f64, f64)> = None;
        for w in pts.windows(2) {
            if !(finite(&w[0]) && finite(&w[1])) {
                pen = None;
                continue;
            }
            let Some((a, b)) = clip_segment(w[0], w[1], lo, hi) else {
                pen = None;
                continue;
            };
            if pen != Some(a) {
                let _ = write!(d, "M{} {}", num(a.0), num(a.1));
            }
            let _ = write!(d, "L{} {}", num(b.0), num(b.1));
            pen = (b == w[1]).then_some(b);
        }
        if d.is_empty() {
            return;
        }
        self.clip_to(Some(clip));
        let _ = writeln!(
            self.body,
            r#"<path d="{d}" fill="none" stroke="{}" stroke-width="{}" stroke-linecap="round" stroke-linejoin="round"/>"#,
            hex(c),
            num(width)
        );
    }
    fn disc(&mut self, clip: Rect, centre: (f64, f64), radius: f64, c: [u8; 3]) {
        let clip = clip.intersect(&Canvas::bounds(self));
        let (x, y) = centre;
        if clip.is_empty() || !x.is_finite() || !y.is_finite() || radius.is_nan() || radius <= 0.0 {
            return;
        }
        let outside = x + radius < clip.x0 as f64
            || x - radius > clip.x1 as f64
            || y + radius < clip.y0 as f64
            || y - radius > clip.y1 as f64;
        if outside {
            return;
        }
        self.clip_to(Some(clip));
        let _ = writeln!(
            self.body,
            r#"<circle cx="{}" cy="{}" r="{}" fill="{}"/>"#,
            num(x),
            num(y),
            num(radius + 0.25),
            hex(c)
        );
    }
    fn text(&mut self, x: i32, y: i32, text: &str, c: [u8; 3], scale: u32, anchor: Anchor) {
        if text.is_empty() {
            return;
        }
        self.clip_to(None);
        let a = match anchor {
            Anchor::Start => "start",
            Anchor::Middle => "middle",
            Anchor::End => "end",
        };
        let _ = writeln!(
            self.body,
            r#"<text x="{x}" y="{}" font-size="{}" fill="{}" text-anchor="{a}">{}</text>"#,
            y + font::baseline(scale),
            Svg::em(scale),
            hex(c),
            text_node(text)
        );
    }
    fn text_up(&mut self, x: i32, y: i32, text: &str, c: [u8; 3], scale: u32) {
        if text.is_empty() {
            return;
        }
        self.clip_to(None);
        let (th, tw) = (text_height(scale) as f64, text_width(text, scale) as f64);
        let (cx, cy) = (x as f64 + th / 2.0, y as f64 + tw / 2.0);
        let _ = writeln!(
            self.body,
            r#"<text x="{0}" y="{1}" font-size="{2}" fill="{3}" text-anchor="middle" transform="rotate(-90 {0} {4})">{5}</text>"#,
            num(cx),
            num(cy - th / 2.0 + font::baseline(scale) as f64),
            Svg::em(scale),
            hex(c),
            num(cy),
            text_node(text)
        );
    }
    fn image(&mut self, r: Rect, img: &Image) {
        if img.width == 0 || img.height == 0 || r.is_empty() {
            return;
        }
        self.clip_to(None);
        let png = base64::engine::general_purpose::STANDARD.encode(img.to_png());
        let _ = writeln!(
            self.body,
            r#"<image x="{}" y="{}" width="{}" height="{}" preserveAspectRatio="none" image-rendering="pixelated" style="image-rendering:pixelated" href="data:image/png;base64,{png}"/>"#,
            r.x0,
            r.y0,
            r.width(),
            r.height()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_short_and_exact_to_a_hundredth() {
        assert_eq!(num(3.0), "3");
        assert_eq!(num(-0.001), "0");
        assert_eq!(num(2.5), "2.5");
        assert_eq!(num(1.23456), "1.23");
        assert_eq!(num(-12.0), "-12");
    }

    #[test]
    fn text_is_escaped_and_control_characters_become_boxes() {
        let mut s = Svg::new(100, 40, [255; 3]);
        s.text(50, 2, "a<b & \"c\"\u{1}", [0; 3], 1, Anchor::Middle);
        let doc = s.finish();
        assert!(
            doc.contains("a&lt;b &amp; &quot;c&quot;\u{25A1}</text>"),
            "{doc}"
        );
        assert!(doc.contains(r#"text-anchor="middle""#));
    }

    #[test]
    fn clipped_shapes_share_a_viewport_and_far_points_are_cut() {
        let mut s = Svg::new(200, 100, [255; 3]);
        let clip = Rect::new(10, 10, 100, 50);
        s.polyline(clip, &[(20.0, 20.0), (1e300, 30.0)], 2.0, [0; 3]);
        s.disc(clip, (50.0, 30.0), 3.0, [0; 3]);
        s.disc(clip, (500.0, 30.0), 3.0, [0; 3]);
        s.polyline(
            clip,
            &[(20.0, 20.0), (f64::NAN, 3.0), (30.0, 30.0)],
            2.0,
            [0; 3],
        );
        let doc = s.finish();
        assert_eq!(doc.matches("viewBox=\"10 10 100 50\"").count(), 1, "{doc}");
        assert_eq!(doc.matches("<circle").count(), 1, "{doc}");
        // The far point is cut at the clip grown by the pen (x1 = 110 + 3).
        assert!(doc.contains("M20 20L113 20"), "{doc}");
        assert_eq!(
            doc.matches("<path").count(),
            1,
            "a broken line draws nothing: {doc}"
        );
        assert!(!doc.contains("e300") && !doc.contains("NaN"));
    }

    #[test]
    fn a_raster_block_image_fills_its_rectangle_cell_by_cell() {
        let mut cells = Image::new(2, 2, [0; 3]);
        cells.put(1, 0, [255, 0, 0]);
        cells.put(0, 1, [0, 255, 0]);
        let mut img = Image::new(10, 10, [255; 3]);
        Canvas::image(&mut img, Rect::new(1, 1, 8, 8), &cells);
        assert_eq!(img.pixel(0, 0), [255; 3]);
        assert_eq!(img.pixel(1, 1), [0; 3]);
        assert_eq!(img.pixel(8, 4), [255, 0, 0]);
        assert_eq!(img.pixel(4, 8), [0, 255, 0]);
        assert_eq!(img.pixel(5, 5), [0; 3]);
        assert_eq!(img.pixel(9, 9), [255; 3]);
    }

    #[test]
    fn anchors_place_raster_text_where_svg_text_anchors_it() {
        let w = text_width("label", 1) as i32;
        assert_eq!(Anchor::Start.left(40, w), 40);
        assert_eq!(Anchor::End.left(40, w), 40 - w);
        assert_eq!(Anchor::Middle.left(40, w), 40 - w / 2);
        let mut img = Image::new(80, 20, [255; 3]);
        img.text(40, 2, "label", [0; 3], 1, Anchor::End);
        let right = (0..80)
            .filter(|&x| (0..20).any(|y| img.pixel(x, y)[0] < 200))
            .max()
            .unwrap();
        assert!((37..40).contains(&right), "ink ends at {right}");
    }
}
