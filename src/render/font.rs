//! Picture lettering: Inter, embedded and rasterised with `ab_glyph`.
//!
//! Pictures must render on machines without any font installed (CI has none), so the font
//! lives in the binary (`assets/fonts`: a subset of Inter covering Latin, Greek,
//! Cyrillic, punctuation, arrows and mathematical operators, with its licence). A character
//! outside it draws as a hollow box (U+25A1), so a missing glyph is visible, never silent.
//!
//! Text is laid out on one line from a box's top-left corner: the box is [`text_width`] wide
//! and [`text_height`] tall, with the baseline [`baseline`] pixels below its top. The same
//! metrics lay out the SVG charts, whose text the browser draws.

use std::sync::LazyLock;

use ab_glyph::{Font, FontRef, GlyphId, PxScale, ScaleFont, point};

use super::Image;

/// The embedded font file.
static FONT_DATA: &[u8] = include_bytes!("../../assets/fonts/Inter-wavedb.otf");

/// The font's family name, for SVG text (the browser falls back to a sans-serif face).
pub const FAMILY: &str = "Inter, 'DejaVu Sans', Verdana, Arial, sans-serif";

/// The parsed font. The file is part of the binary, so failing to parse it is a build defect
/// that the unit tests catch.
static FONT: LazyLock<FontRef<'static>> =
    LazyLock::new(|| FontRef::try_from_slice(FONT_DATA).expect("the embedded font parses"));

/// Line height (ascent to descent) in pixels at text scale 1: an em of about 11.6 px.
const LINE_PX: f32 = 14.0;

/// Drawn for a character the font does not hold.
const MISSING: char = '\u{25A1}';

fn scaled(scale: u32) -> ab_glyph::PxScaleFont<&'static FontRef<'static>> {
    FONT.as_scaled(PxScale::from(LINE_PX * scale.max(1) as f32))
}

/// True when the font draws `c` (otherwise it draws as a box).
pub fn has_glyph(c: char) -> bool {
    FONT.glyph_id(c).0 != 0
}

fn glyph_id(c: char) -> GlyphId {
    let id = FONT.glyph_id(c);
    if id.0 == 0 {
        FONT.glyph_id(MISSING)
    } else {
        id
    }
}

/// Each character's glyph and pen position from the start of the line, with the line's
/// advance width (kerning applied).
fn layout(text: &str, scale: u32) -> (Vec<(GlyphId, f32)>, f32) {
    let sf = scaled(scale);
    let mut x = 0.0f32;
    let mut prev: Option<GlyphId> = None;
    let mut out = Vec::with_capacity(text.len());
    for c in text.chars() {
        let id = glyph_id(c);
        if let Some(p) = prev {
            x += sf.kern(p, id);
        }
        // Whole-pixel pen positions keep stems crisp at label sizes.
        out.push((id, x.round()));
        x += sf.h_advance(id);
        prev = Some(id);
    }
    (out, x)
}

/// Width in pixels of `text` at integer `scale`.
pub fn text_width(text: &str, scale: u32) -> u32 {
    layout(text, scale).1.ceil().max(0.0) as u32
}

/// The widest of the first `n` labels at `scale` (0 for none), for the margin a column of
/// labels needs.
pub fn widest(labels: &[String], n: usize, scale: u32) -> i32 {
    labels
        .iter()
        .take(n)
        .map(|l| text_width(l, scale) as i32)
        .max()
        .unwrap_or(0)
}

/// Height in pixels of one line of text at `scale`, descenders included.
pub fn text_height(scale: u32) -> u32 {
    (LINE_PX * scale.max(1) as f32).ceil() as u32
}

/// The em size in pixels at `scale`: the CSS `font-size` that draws this font with these
/// metrics.
pub fn em_px(scale: u32) -> f32 {
    let upm = FONT.units_per_em().unwrap_or(2048.0);
    LINE_PX * scale.max(1) as f32 * upm / FONT.height_unscaled()
}

/// Pixels from the top of a line's box to its baseline.
pub fn baseline(scale: u32) -> i32 {
    scaled(scale).ascent().round() as i32
}

/// Height of capitals and digits in pixels at `scale`.
pub fn cap_height(scale: u32) -> i32 {
    // The ink of an `H` drawn 1000 px tall (ascent to descent), as a fraction of that.
    static CAP: LazyLock<f32> = LazyLock::new(|| {
        let g = FONT
            .glyph_id('H')
            .with_scale_and_position(PxScale::from(1000.0), point(0.0, 0.0));
        FONT.outline_glyph(g)
            .map_or(0.7, |o| -o.px_bounds().min.y / 1000.0)
    });
    (*CAP * LINE_PX * scale.max(1) as f32).round() as i32
}

/// Pixels from the top of a line's box to the middle of its capitals and digits: a label
/// centred on a tick at `y` has its box's top at `y - middle`.
pub fn middle(scale: u32) -> i32 {
    baseline(scale) - cap_height(scale) / 2
}

/// The coverage of `text` drawn with its box's top-left corner at the origin, as rows of
/// `w` values in [0, 1] over the box grown by `m` pixels on every side.
struct Coverage {
    values: Vec<f32>,
    w: usize,
    h: usize,
    m: i32,
}

fn coverage(text: &str, scale: u32) -> Coverage {
    let (glyphs, width) = layout(text, scale);
    let sf = scaled(scale);
    // Outlines may reach a little past the advance box (italic overhangs, accents).
    let m = 2 * scale.max(1) as i32;
    let w = width.ceil() as usize + 2 * m as usize;
    let h = text_height(scale) as usize + 2 * m as usize;
    let mut values = vec![0.0f32; w * h];
    let base = baseline(scale) as f32;
    for (id, x) in glyphs {
        let g = id.with_scale_and_position(sf.scale(), point(x, base));
        let Some(outline) = FONT.outline_glyph(g) else {
            continue;
        };
        let b = outline.px_bounds();
        let (ox, oy) = (b.min.x as i32 + m, b.min.y as i32 + m);
        outline.draw(|px, py, c| {
            let (x, y) = (ox + px as i32, oy + py as i32);
            if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                let v = &mut values[y as usize * w + x as usize];
                *v = (*v + c).min(1.0);
            }
        });
    }
    Coverage { values, w, h, m }
}

/// Draws `text` with its box's top-left corner at (`x`, `y`), clipped to the image. Returns
/// the x just past the text.
pub fn draw_text(img: &mut Image, x: i32, y: i32, text: &str, color: [u8; 3], scale: u32) -> i32 {
    let cov = coverage(text, scale);
    for r in 0..cov.h {
        for c in 0..cov.w {
            let a = cov.values[r * cov.w + c];
            if a > 0.0 {
                img.blend(x + c as i32 - cov.m, y + r as i32 - cov.m, color, a);
            }
        }
    }
    x + text_width(text, scale) as i32
}

/// Draws `text` rotated a quarter turn counter-clockwise (reading bottom to top), as on a
/// y-axis label. (`x`, `y`) is the top-left of the rotated text's box, which is
/// [`text_height`] wide and [`text_width`] tall.
pub fn draw_text_up(img: &mut Image, x: i32, y: i32, text: &str, color: [u8; 3], scale: u32) {
    let cov = coverage(text, scale);
    let total = text_width(text, scale) as i32;
    // Upright (column c, row r) of the box lands at (x + r, y + total - 1 - c).
    for r in 0..cov.h {
        for c in 0..cov.w {
            let a = cov.values[r * cov.w + c];
            if a > 0.0 {
                let (uc, ur) = (c as i32 - cov.m, r as i32 - cov.m);
                img.blend(x + ur, y + total - 1 - uc, color, a);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pixels darker than mid-grey of text drawn black on white.
    fn ink(img: &Image) -> Vec<(u32, u32)> {
        let mut v = Vec::new();
        for y in 0..img.height {
            for x in 0..img.width {
                if img.pixel(x, y)[0] < 128 {
                    v.push((x, y));
                }
            }
        }
        v
    }

    #[test]
    fn the_labels_characters_are_all_in_the_font_and_light_pixels() {
        // Printable ASCII, and the non-ASCII wavedb's labels and users' names plausibly hold.
        let extra = "αβγδΔλμνπρσφωΩ°²³×±≤≥≈–—…→·µéèêëàâäöüßçñøåÆŒłšžřЖжЯя€";
        for c in (0x21u8..0x7f).map(char::from).chain(extra.chars()) {
            assert!(has_glyph(c), "no glyph for {c:?}");
            let mut img = Image::new(40, 30, [255; 3]);
            draw_text(&mut img, 4, 4, &c.to_string(), [0; 3], 1);
            assert!(!ink(&img).is_empty(), "{c:?} lights no pixel");
        }
        assert!(!has_glyph('漢'));
    }

    #[test]
    fn look_alike_characters_differ_in_several_pixels() {
        // `l0` is the particle spacing in every plot: it must not read as `10` (nor `I0`).
        let draw = |c: char| {
            let mut img = Image::new(20, 20, [255; 3]);
            draw_text(&mut img, 4, 2, &c.to_string(), [0; 3], 1);
            img
        };
        for (a, b) in [('l', '1'), ('l', 'I'), ('I', '1'), ('O', '0'), ('l', '|')] {
            let (ia, ib) = (draw(a), draw(b));
            let differ = (0..20)
                .flat_map(|y| (0..20).map(move |x| (x, y)))
                .filter(|&(x, y)| {
                    let (pa, pb) = (ia.pixel(x, y)[0] as i32, ib.pixel(x, y)[0] as i32);
                    (pa - pb).abs() > 100
                })
                .count();
            assert!(differ >= 3, "{a:?} and {b:?} differ in {differ} pixels");
        }
    }

    #[test]
    fn digits_stand_on_the_baseline_inside_their_box() {
        let (x0, y0) = (5, 3);
        let mut img = Image::new(120, 30, [255; 3]);
        let end = draw_text(&mut img, x0, y0, "0123456789", [0; 3], 1);
        let w = text_width("0123456789", 1);
        assert_eq!(end, x0 + w as i32);
        let px = ink(&img);
        assert!(px.len() > 100, "only {} pixels inked", px.len());
        let (top, bottom) = (
            px.iter().map(|p| p.1).min().unwrap() as i32,
            px.iter().map(|p| p.1).max().unwrap() as i32,
        );
        // Digits sit on the baseline and are about a capital high.
        assert!(
            (bottom + 1 - (y0 + baseline(1))).abs() <= 1,
            "bottom {bottom}"
        );
        assert!(
            (bottom + 1 - top - cap_height(1)).abs() <= 1,
            "{top}..{bottom}"
        );
        for &(x, _) in &px {
            assert!((x0 as u32..x0 as u32 + w).contains(&x), "ink at x = {x}");
        }
        // Wider text is wider, and each doubled scale doubles the width to a pixel.
        assert!(text_width("00", 1) > text_width("0", 1));
        assert!((text_width("0123", 2) as i32 - 2 * text_width("0123", 1) as i32).abs() <= 1);
        assert_eq!(text_height(2), 2 * text_height(1));
        assert_eq!(text_width("", 1), 0);
    }

    #[test]
    fn rotated_text_is_the_transpose_of_upright_text() {
        let (w, h) = (text_width("Lg", 1), text_height(1));
        let mut up = Image::new(w, h, [255; 3]);
        draw_text(&mut up, 0, 0, "Lg", [0; 3], 1);
        let mut rot = Image::new(h, w, [255; 3]);
        draw_text_up(&mut rot, 0, 0, "Lg", [0; 3], 1);
        // Upright (col, row) lands at rotated (row, w - 1 - col).
        for row in 0..h {
            for col in 0..w {
                assert_eq!(up.pixel(col, row), rot.pixel(row, w - 1 - col));
            }
        }
        assert!(!ink(&up).is_empty());
    }

    #[test]
    fn unknown_chars_draw_a_box_and_text_is_clipped() {
        let mut boxed = Image::new(30, 30, [255; 3]);
        draw_text(&mut boxed, 4, 4, "漢", [0; 3], 1);
        let mut square = Image::new(30, 30, [255; 3]);
        draw_text(&mut square, 4, 4, "\u{25A1}", [0; 3], 1);
        assert_eq!(boxed.rgb, square.rgb);
        assert!(!ink(&boxed).is_empty());
        // Text running off every edge draws what fits and nothing else.
        let mut img = Image::new(10, 10, [255; 3]);
        draw_text(&mut img, -3, -2, "W", [0; 3], 1);
        draw_text(&mut img, 8, 8, "WW", [0; 3], 3);
        draw_text_up(&mut img, -5, -40, "a long label", [0; 3], 2);
        assert!(!ink(&img).is_empty());
    }

    #[test]
    fn lettering_is_anti_aliased() {
        let mut img = Image::new(60, 20, [255; 3]);
        draw_text(&mut img, 2, 2, "ovals", [0; 3], 1);
        let grey = (0..20)
            .flat_map(|y| (0..60).map(move |x| (x, y)))
            .filter(|&(x, y)| (30..225).contains(&img.pixel(x, y)[0]))
            .count();
        assert!(grey > 10, "{grey} grey pixels");
    }
}
