//! Built-in picture kernels: RGB images and their PNG encoding, line charts and heat maps,
//! particle and field previews, a shaded preview of a water mesh, and contact sheets.
//!
//! Everything is drawn by wavedb's own small raster toolkit ([`raster`]) with an embedded
//! font ([`font`]), so pictures render identically on any machine, with no external program,
//! system library or installed font; charts are also written as SVG through the same drawing
//! calls ([`canvas`]). Every kernel is pure and deterministic: the
//! same inputs give the same bytes for any rayon thread count (the mesh shader parallelises
//! over independent bands of rows and writes each output row from exactly one band).
//!
//! Submodules: [`raster`] (pixels, anti-aliased lines and discs), [`font`] (text),
//! [`canvas`] (the surface a chart draws on: a raster or SVG),
//! [`colormap`] (sequential and diverging maps), [`plot`] (axes, line charts, heat maps),
//! [`preview`] (particles and 2D fields), [`shade`] (camera and z-buffered mesh shading),
//! [`figures`] (the previews and plots the pipeline's outputs show as).

pub mod canvas;
pub mod colormap;
pub mod figures;
pub mod font;
pub mod plot;
pub mod preview;
pub mod raster;
pub mod shade;

#[cfg(test)]
mod gallery;

/// Version of the drawing shared by every picture (lettering, legends, layout), for the
/// [`crate::stages::Kind::files_version`] of kinds whose files are pictures of a stored
/// output: bumping it redraws their files in existing output directories.
/// 1: a lowercase `l` and a digit `1` unlike each other; legends placed off the data.
/// 2: a chart whose data reach every corner gets room above them for its legend.
/// 3: a log axis spanning less than a decade is labelled in linear steps.
/// 4: a chart's markers at its range's ends drawn whole (the data inset from the box); a
/// linear axis takes the smaller 1-2-5 step when its tick count is nearer the target; the
/// metric panels and the previews name their quantities and units.
/// 5: lettering in Inter (anti-aliased, most European scripts and mathematical
/// symbols) instead of a 5×7 bitmap font; charts written as SVG.
pub const DRAWING_VERSION: u32 = 5;

pub use canvas::{Canvas, Svg};
pub use plot::{heatmap, heatmap_svg, line_chart, line_chart_svg};
pub use preview::{field, particles};
pub use shade::{Camera, shade_mesh};

use font::{text_height, text_width};

/// An 8-bit RGB picture.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major pixels, 3 bytes (R, G, B) each, `width * height * 3` bytes.
    pub rgb: Vec<u8>,
}

impl Image {
    /// A `w`×`h` image filled with `background`.
    pub fn new(w: u32, h: u32, background: [u8; 3]) -> Image {
        let rgb = background.repeat(w as usize * h as usize);
        Image {
            width: w,
            height: h,
            rgb,
        }
    }

    /// The image as PNG bytes (8-bit RGB, no metadata chunks), identical for identical
    /// pixels. A buffer shorter than `width * height * 3` is padded with black, a longer one
    /// truncated; an image without pixels encodes as a single white pixel, since PNG cannot
    /// hold an empty image.
    pub fn to_png(&self) -> Vec<u8> {
        let (w, h, data) = if self.width == 0 || self.height == 0 {
            (1, 1, vec![255u8; 3])
        } else {
            let n = self.width as usize * self.height as usize * 3;
            let mut data = self.rgb.clone();
            data.resize(n, 0);
            (self.width, self.height, data)
        };
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, w, h);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            // Fixed settings: the bytes must not depend on library defaults changing. The
            // fast (fdeflate) mode encodes a 480 x 360 preview in 0.9 ms against 11 ms for
            // `Balanced`, for files about 14% larger; previews are re-encoded on every edit.
            enc.set_compression(png::Compression::Fast);
            enc.set_filter(png::Filter::Adaptive);
            // Writing into a Vec cannot fail for a well-formed header and a buffer of the
            // exact size, both guaranteed above.
            let mut writer = enc
                .write_header()
                .expect("png header for a non-empty image");
            writer
                .write_image_data(&data)
                .expect("png data of the exact size");
            writer.finish().expect("png trailer");
        }
        out
    }
}

/// How a [`Series`] is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    /// A polyline through the points.
    Line,
    /// A filled disc at each point.
    Markers,
    /// Both.
    LineMarkers,
}

/// One data series of a [`Chart`].
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend entry; an empty name keeps the series out of the legend.
    pub name: String,
    /// Colour of the line and markers.
    pub color: [u8; 3],
    /// Data points (x, y); non-finite points are skipped.
    pub points: Vec<(f64, f64)>,
    /// Line, markers or both.
    pub style: Style,
}

/// A line chart description for [`line_chart`].
#[derive(Clone, Debug, PartialEq)]
pub struct Chart {
    /// Title above the plot (may be empty).
    pub title: String,
    /// Label under the x axis.
    pub x_label: String,
    /// Label left of the y axis (drawn reading upward).
    pub y_label: String,
    /// Series drawn in order (later ones on top).
    pub series: Vec<Series>,
    /// Shown x interval; `None` (or an unusable interval) fits the data and the vlines.
    pub x_range: Option<(f64, f64)>,
    /// Shown y interval; `None` (or an unusable interval) fits the data.
    pub y_range: Option<(f64, f64)>,
    /// Vertical lines across the plot at these x values, in these colours (e.g. the
    /// cross-section plane of the paper's Fig. 7).
    pub vlines: Vec<(f64, [u8; 3])>,
    /// Logarithmic x axis (non-positive x values are skipped).
    pub log_x: bool,
    /// Logarithmic y axis (non-positive y values are skipped).
    pub log_y: bool,
    /// Picture width in pixels, clamped into [`plot::MIN_SIDE`]..=[`plot::MAX_SIDE`].
    pub width: u32,
    /// Picture height in pixels, clamped likewise.
    pub height: u32,
}

impl Default for Chart {
    /// An empty 640×400 chart with automatic linear axes.
    fn default() -> Chart {
        Chart {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            series: Vec::new(),
            x_range: None,
            y_range: None,
            vlines: Vec::new(),
            log_x: false,
            log_y: false,
            width: 640,
            height: 400,
        }
    }
}

/// Background of a contact sheet.
const SHEET_BACKGROUND: [u8; 3] = [255, 255, 255];
/// Gap between contact-sheet cells, in pixels.
const SHEET_GAP: i32 = 6;

/// A contact sheet: `cells` laid out row by row, `columns` per row (0 counts as 1), each
/// centred in a slot as large as the largest cell, with `row_labels` left of the rows (e.g.
/// the blend weight α of eq. 8 per row of the paper's Fig. 7), `column_labels` above the
/// columns (e.g. frames) and `title` on top. Missing labels are blank, extra ones ignored.
/// With no cell the sheet holds just the title.
pub fn compose_grid(
    cells: &[Image],
    columns: usize,
    row_labels: &[String],
    column_labels: &[String],
    title: &str,
) -> Image {
    let sheet = Sheet {
        columns,
        row_labels,
        column_labels,
        title,
    };
    sheet.compose(
        cells.iter().collect(),
        |c| (c.width, c.height),
        |img: &mut Image, x, y, c| img.blit(c, x, y),
    )
}

/// [`compose_grid`] for SVG charts, without labels: `cells` left to right in rows of
/// `columns`, each in a slot the size of the largest, under `title`.
pub fn compose_svg(cells: Vec<Svg>, columns: usize, title: &str) -> Svg {
    let sheet = Sheet {
        columns,
        row_labels: &[],
        column_labels: &[],
        title,
    };
    sheet.compose(cells, Svg::size, |svg: &mut Svg, x, y, c| {
        svg.embed(x, y, c)
    })
}

/// The layout of a contact sheet, whatever its cells are drawn on.
struct Sheet<'a> {
    columns: usize,
    row_labels: &'a [String],
    column_labels: &'a [String],
    title: &'a str,
}

impl Sheet<'_> {
    /// Lays `cells` (of `size`) out and draws each with `place` at its slot's top-left.
    fn compose<C: NewSheet, T>(
        &self,
        cells: Vec<T>,
        size: impl Fn(&T) -> (u32, u32),
        mut place: impl FnMut(&mut C, i32, i32, T),
    ) -> C {
        let (row_labels, column_labels, title) = (self.row_labels, self.column_labels, self.title);
        let columns = self.columns.max(1).min(cells.len().max(1));
        let rows = cells.len().div_ceil(columns);
        let slot_w = cells.iter().map(|c| size(c).0).max().unwrap_or(0) as i32;
        let slot_h = cells.iter().map(|c| size(c).1).max().unwrap_or(0) as i32;
        // Labels grow with the cells so that they stay legible next to big renders.
        let scale = if slot_w.min(slot_h) >= 300 { 2 } else { 1 };
        let pad = SHEET_GAP * scale as i32;
        let th = text_height(scale) as i32;

        let row_w = font::widest(row_labels, rows, scale);
        let left = pad + if row_w > 0 { row_w + pad } else { 0 };
        let has_col_labels = column_labels.iter().take(columns).any(|l| !l.is_empty());
        let col_block = if has_col_labels { th + pad } else { 0 };
        let grid_w = columns as i32 * slot_w + (columns as i32 - 1) * SHEET_GAP;
        let grid_h = rows as i32 * slot_h + (rows as i32 - 1).max(0) * SHEET_GAP;

        let title_scale = 2 * scale;
        let width = (left + grid_w + pad)
            .max(text_width(title, title_scale) as i32 + 2 * pad)
            .max(1);
        let title_block = if title.is_empty() {
            pad
        } else {
            pad + text_height(title_scale) as i32 + pad
        };
        let height = (title_block + col_block + grid_h + pad).max(1);
        let mut img = C::new_sheet(width as u32, height as u32);

        if !title.is_empty() {
            img.sheet_title(width, pad, title, title_scale);
        }
        let top = title_block + col_block;
        for (c, label) in column_labels.iter().take(columns).enumerate() {
            let lw = text_width(label, scale) as i32;
            let x = left + c as i32 * (slot_w + SHEET_GAP) + (slot_w - lw) / 2;
            img.text(
                x,
                title_block,
                label,
                plot::INK,
                scale,
                canvas::Anchor::Start,
            );
        }
        for (r, label) in row_labels.iter().take(rows).enumerate() {
            let y = top + r as i32 * (slot_h + SHEET_GAP) + slot_h / 2 - font::middle(scale);
            img.text(left - pad, y, label, plot::INK, scale, canvas::Anchor::End);
        }
        for (i, cell) in cells.into_iter().enumerate() {
            let (r, c) = ((i / columns) as i32, (i % columns) as i32);
            let (w, h) = size(&cell);
            let x = left + c * (slot_w + SHEET_GAP) + (slot_w - w as i32) / 2;
            let y = top + r * (slot_h + SHEET_GAP) + (slot_h - h as i32) / 2;
            place(&mut img, x, y, cell);
        }
        img
    }
}

/// A surface a contact sheet is drawn on: its background, and its title centred at the top.
trait NewSheet: Canvas {
    fn new_sheet(w: u32, h: u32) -> Self;
    fn sheet_title(&mut self, width: i32, top: i32, title: &str, scale: u32);
}

impl NewSheet for Image {
    fn new_sheet(w: u32, h: u32) -> Self {
        Image::new(w, h, SHEET_BACKGROUND)
    }
    fn sheet_title(&mut self, width: i32, top: i32, title: &str, scale: u32) {
        let x = (width - text_width(title, scale) as i32) / 2;
        self.text(x, top, title, plot::INK, scale, canvas::Anchor::Start);
    }
}

impl NewSheet for Svg {
    fn new_sheet(w: u32, h: u32) -> Self {
        Svg::new(w, h, SHEET_BACKGROUND)
    }
    /// Centred by the browser, whose font may be a little wider or narrower than Inter.
    fn sheet_title(&mut self, width: i32, top: i32, title: &str, scale: u32) {
        self.text(
            width / 2,
            top,
            title,
            plot::INK,
            scale,
            canvas::Anchor::Middle,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(bytes: &[u8]) -> (u32, u32, Vec<u8>) {
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        buf.truncate(info.buffer_size());
        (info.width, info.height, buf)
    }

    #[test]
    fn png_round_trip_keeps_pixels_and_size() {
        let mut img = Image::new(37, 23, [10, 200, 30]);
        for i in 0..img.rgb.len() {
            img.rgb[i] = (i * 7 % 251) as u8;
        }
        let bytes = img.to_png();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let (w, h, px) = decode(&bytes);
        assert_eq!((w, h), (37, 23));
        assert_eq!(px, img.rgb);
        assert_eq!(bytes, img.clone().to_png(), "encoding is deterministic");
    }

    #[test]
    fn png_of_malformed_images_still_decodes() {
        let (w, h, px) = decode(&Image::new(0, 5, [0; 3]).to_png());
        assert_eq!((w, h, px), (1, 1, vec![255; 3]));
        let mut short = Image::new(4, 4, [9; 3]);
        short.rgb.truncate(10);
        let (_, _, px) = decode(&short.to_png());
        assert_eq!(px.len(), 48);
        assert_eq!(&px[..9], &[9; 9]);
        assert_eq!(px[47], 0);
    }

    #[test]
    fn contact_sheet_places_cells_in_rows_and_columns() {
        let colors = [
            [255, 0, 0],
            [0, 255, 0],
            [0, 0, 255],
            [255, 255, 0],
            [0, 255, 255],
        ];
        let cells: Vec<Image> = colors.iter().map(|&c| Image::new(40, 30, c)).collect();
        let rows = vec!["α = 1.0".to_string(), "α = 0.7".to_string()];
        let cols: Vec<String> = (0..3).map(|i| format!("t{i}")).collect();
        let sheet = compose_grid(&cells, 3, &rows, &cols, "sheet");
        // Find each cell's colour; cell 3 (row 1, col 0) is below cell 0 and left of cell 4.
        let find = |c: [u8; 3]| {
            (0..sheet.height)
                .flat_map(|y| (0..sheet.width).map(move |x| (x, y)))
                .find(|&(x, y)| sheet.pixel(x, y) == c)
                .unwrap()
        };
        let p: Vec<(u32, u32)> = colors.iter().map(|&c| find(c)).collect();
        assert_eq!(p[0].1, p[1].1);
        assert_eq!(p[1].1, p[2].1);
        assert!(p[0].0 < p[1].0 && p[1].0 < p[2].0);
        assert_eq!(p[3].0, p[0].0);
        assert_eq!(p[3].1, p[0].1 + 30 + SHEET_GAP as u32);
        assert_eq!(p[4].0, p[1].0);
        // Row labels sit left of the first column, and the sheet is not wider than needed.
        assert!(p[0].0 > text_width("α = 1.0", 1));
        assert!(sheet.width < 3 * 40 + 2 * SHEET_GAP as u32 + 100);
    }

    #[test]
    fn contact_sheet_of_nothing_renders() {
        let sheet = compose_grid(&[], 0, &[], &[], "");
        assert!(sheet.width > 0 && sheet.height > 0);
        let sheet = compose_grid(&[], 4, &["r".into()], &["c".into()], "title only");
        assert!(sheet.width > text_width("title only", 2));
        let one = compose_grid(&[Image::new(5, 5, [0; 3])], 0, &[], &[], "");
        assert_eq!(one.pixel(SHEET_GAP as u32, SHEET_GAP as u32), [0; 3]);
    }

    /// Digests of one picture from every kernel, for determinism checks.
    fn all_kernel_digests() -> Vec<blake3::Hash> {
        use crate::field::Grid2;
        let chart = Chart {
            title: "t".into(),
            series: vec![Series {
                name: "s".into(),
                color: [200, 0, 0],
                points: (0..50)
                    .map(|i| (i as f64, (i as f64 * 0.2).sin()))
                    .collect(),
                style: Style::LineMarkers,
            }],
            vlines: vec![(10.0, [0, 160, 0])],
            ..Chart::default()
        };
        let m: Vec<f64> = (0..36).map(|i| (i as f64 * 0.37).cos()).collect();
        let pts: Vec<(f32, f32, f32)> = (0..400)
            .map(|i| ((i % 20) as f32 * 0.05, (i / 20) as f32 * 0.05, i as f32))
            .collect();
        let grid = Grid2 {
            origin: [0.0, 0.0],
            cell: 0.1,
            nx: 30,
            ny: 12,
        };
        let sdf: Vec<f32> = (0..grid.len())
            .map(|k| 0.6 - grid.y(k / grid.nx) as f32 + 0.1 * (grid.x(k % grid.nx) as f32).sin())
            .collect();
        let mesh = shade::testmesh::sphere([0.0; 3], 1.0, 16, 32);
        let cam = Camera::looking_at_box([-1.0; 3], [1.0; 3], 160, 120);
        let pictures = vec![
            line_chart(&chart),
            heatmap(&m, 6, 6, "h", &[], &[]),
            particles(
                &pts,
                (0.0, 400.0),
                ([0.0, 0.0], [1.0, 1.0]),
                &[(0.0, 0.0)],
                "p",
                300,
            ),
            field(&grid, &sdf, (-1.0, 1.0), "f", true),
            field(&grid, &sdf, (0.0, 0.0), "f", false),
            shade_mesh(&mesh, &cam, Some(([-1.0; 3], [1.0; 3])), "m"),
        ];
        let sheet = compose_grid(&pictures, 3, &["a".into(), "b".into()], &[], "all");
        pictures
            .iter()
            .chain([&sheet])
            .map(|p| blake3::hash(&p.to_png()))
            .collect()
    }

    #[test]
    fn every_kernel_gives_the_same_bytes_across_runs_and_thread_counts() {
        let on = |threads| crate::testing::on_threads(threads, all_kernel_digests);
        let one = on(1);
        assert_eq!(one, on(2));
        assert_eq!(one, all_kernel_digests());
    }

    mod props {
        use super::super::*;
        use proptest::prelude::*;

        /// Any f64, weighted towards the awkward ones.
        fn wild() -> impl Strategy<Value = f64> {
            prop_oneof![
                4 => -10.0f64..10.0,
                1 => Just(f64::NAN),
                1 => Just(f64::INFINITY),
                1 => Just(f64::NEG_INFINITY),
                1 => Just(0.0),
                1 => any::<f64>(),
            ]
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(48))]

            #[test]
            fn line_chart_never_panics_and_keeps_its_size(
                pts in prop::collection::vec((wild(), wild()), 0..20),
                xr in prop::option::of((wild(), wild())),
                yr in prop::option::of((wild(), wild())),
                vx in wild(),
                log_x in any::<bool>(),
                log_y in any::<bool>(),
                w in 0u32..300,
                h in 0u32..200,
            ) {
                let chart = Chart {
                    title: "p".into(),
                    x_label: "x".into(),
                    y_label: "y".into(),
                    series: vec![Series { name: "s".into(), color: [1, 2, 3], points: pts, style: Style::LineMarkers }],
                    x_range: xr,
                    y_range: yr,
                    vlines: vec![(vx, [0, 0, 0])],
                    log_x,
                    log_y,
                    width: w,
                    height: h,
                };
                let img = line_chart(&chart);
                prop_assert_eq!(img.width, w.clamp(plot::MIN_SIDE, plot::MAX_SIDE));
                prop_assert_eq!(img.height, h.clamp(plot::MIN_SIDE, plot::MAX_SIDE));
                prop_assert_eq!(img.rgb.len(), (img.width * img.height * 3) as usize);
            }

            #[test]
            fn drawing_outside_the_clip_changes_nothing(
                a in (wild(), wild()), b in (wild(), wild()), width in 0.0f64..6.0,
            ) {
                let mut img = Image::new(30, 30, [255; 3]);
                let clip = raster::Rect::new(10, 10, 10, 10);
                let scale = |p: (f64, f64)| (p.0 * 4.0 + 15.0, p.1 * 4.0 + 15.0);
                img.segment(clip, scale(a), scale(b), width, [0; 3]);
                img.disc(clip, scale(a), width, [0; 3]);
                for y in 0..30 {
                    for x in 0..30 {
                        if !(10..20).contains(&x) || !(10..20).contains(&y) {
                            prop_assert_eq!(img.pixel(x, y), [255; 3]);
                        }
                    }
                }
            }

            #[test]
            fn previews_never_panic(
                pts in prop::collection::vec((wild(), wild(), wild()), 0..12),
                lo in (wild(), wild()), hi in (wild(), wild()), vr in (wild(), wild()),
            ) {
                let p: Vec<(f32, f32, f32)> = pts.iter().map(|&(x, y, v)| (x as f32, y as f32, v as f32)).collect();
                let img = particles(&p, (vr.0 as f32, vr.1 as f32), ([lo.0, lo.1], [hi.0, hi.1]), &[], "p", 200);
                prop_assert!(img.width >= plot::MIN_SIDE);
                let grid = crate::field::Grid2 { origin: [lo.0, lo.1], cell: hi.0, nx: p.len() % 5, ny: 3 };
                let vals: Vec<f32> = p.iter().map(|q| q.2).collect();
                let img = field(&grid, &vals, (vr.0 as f32, vr.1 as f32), "f", p.len().is_multiple_of(2));
                prop_assert!(img.width > 0);
            }
        }
    }
}
