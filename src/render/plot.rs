//! Charts: line/marker plots with axes, ticks, legend and title, heat maps, colour bars.
//!
//! The axis machinery here (nice tick steps, tick labels, margins sized to the labels) is
//! shared with the particle and field previews, which draw world coordinates the same way.
//! Everything is drawn in a fixed order on one thread, so output bytes are deterministic.

use super::canvas::{Anchor, Canvas, Svg};
use super::colormap::{self, ValueRange};
use super::font::{self, text_height, text_width};
use super::raster::Rect;
use super::{Chart, Image, Style};

/// Page background.
pub(super) const BACKGROUND: [u8; 3] = [255, 255, 255];
/// Axes, ticks and text.
pub(super) const INK: [u8; 3] = [32, 32, 32];
/// Grid lines.
const GRID: [u8; 3] = [228, 228, 228];
/// Length of a tick mark in pixels (times the text scale).
const TICK: i32 = 4;
/// Padding around blocks of text, in pixels (times the text scale).
const PAD: i32 = 6;
/// Smallest and largest picture side accepted; other sizes are clamped into this range.
pub const MIN_SIDE: u32 = 64;
/// See [`MIN_SIDE`].
pub const MAX_SIDE: u32 = 8192;

/// Text scale for a picture of this size: 1 (5×7 px glyphs) for ordinary sizes, 2 for big ones.
pub(super) fn text_scale(w: u32, h: u32) -> u32 {
    if w.min(h) >= 900 { 2 } else { 1 }
}

/// The title scale: twice the text scale when the title then fits the width, else the text
/// scale.
pub(super) fn title_scale(title: &str, width: u32, scale: u32) -> u32 {
    if text_width(title, 2 * scale) + 2 * PAD as u32 * scale <= width {
        2 * scale
    } else {
        scale
    }
}

/// Draws `title` centred at the top; returns the y just below it (plus padding).
pub(super) fn draw_title(img: &mut impl Canvas, title: &str, scale: u32) -> i32 {
    let pad = PAD * scale as i32;
    if title.is_empty() {
        return pad;
    }
    let width = img.size().0;
    let ts = title_scale(title, width, scale);
    let w = text_width(title, ts) as i32;
    if w + 2 * pad <= width as i32 {
        img.text(width as i32 / 2, pad, title, INK, ts, Anchor::Middle);
    } else {
        img.text(pad, pad, title, INK, ts, Anchor::Start);
    }
    pad + text_height(ts) as i32 + pad
}

/// Height the title block takes, as [`draw_title`] will draw it.
pub(super) fn title_block(title: &str, width: u32, scale: u32) -> i32 {
    let pad = PAD * scale as i32;
    if title.is_empty() {
        // Room for the top tick number, which is centred on the plot's top edge.
        2 * pad
    } else {
        2 * pad + text_height(title_scale(title, width, scale)) as i32
    }
}

/// One axis: a data interval mapped linearly (or log-linearly) onto a pixel interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Axis {
    /// Low end in axis space (log10 of the value for a log axis).
    lo: f64,
    /// High end in axis space.
    hi: f64,
    /// Logarithmic axis.
    log: bool,
    /// Pixel coordinate of `lo`.
    p0: f64,
    /// Pixel coordinate of `hi`.
    p1: f64,
}

impl Axis {
    /// An axis over the resolved interval `range` (value space) from pixel `p0` to `p1`.
    pub(super) fn new(range: (f64, f64), log: bool, p0: f64, p1: f64) -> Axis {
        let (lo, hi) = if log {
            (range.0.log10(), range.1.log10())
        } else {
            range
        };
        Axis {
            lo,
            hi,
            log,
            p0,
            p1,
        }
    }

    /// Pixel coordinate of value `v`; NaN for a value the axis cannot show (non-finite, or
    /// not positive on a log axis).
    pub(super) fn map(&self, v: f64) -> f64 {
        let a = if self.log {
            if v > 0.0 { v.log10() } else { f64::NAN }
        } else {
            v
        };
        if !a.is_finite() {
            return f64::NAN;
        }
        self.p0 + (a - self.lo) / (self.hi - self.lo) * (self.p1 - self.p0)
    }

    /// Tick values and labels, about one per `spacing` pixels.
    pub(super) fn ticks(&self, spacing: f64) -> Vec<(f64, String)> {
        let target = ((self.p1 - self.p0).abs() / spacing)
            .floor()
            .clamp(2.0, 12.0) as usize;
        if self.log {
            log_ticks(self.lo, self.hi, target)
        } else {
            linear_ticks(self.lo, self.hi, target)
        }
    }
}

/// The 1-2-5 step at or above `span / target`, and the 1-2-5 step just below that one.
fn nice_steps(span: f64, target: usize) -> (f64, f64) {
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let norm = raw / mag;
    let (above, below) = if norm <= 1.0 {
        (1.0, 0.5)
    } else if norm <= 2.0 {
        (2.0, 1.0)
    } else if norm <= 5.0 {
        (5.0, 2.0)
    } else {
        (10.0, 5.0)
    };
    (above * mag, below * mag)
}

/// Multiples of a nice step inside [lo, hi], labelled with just enough decimals: the 1-2-5
/// step at or above `(hi - lo) / target`, or the next one below it when that gives a count
/// as near `target` or nearer, without passing it by more than one (a range just wider than
/// two steps would otherwise show two ticks).
fn linear_ticks(lo: f64, hi: f64, target: usize) -> Vec<(f64, String)> {
    let (above, below) = nice_steps(hi - lo, target);
    if !(above.is_finite() && above > 0.0) {
        return Vec::new();
    }
    let count = |step: f64| (hi / step + 1e-9).floor() - (lo / step - 1e-9).ceil() + 1.0;
    let t = target as f64;
    let step = if count(below) <= t + 1.0 && (count(below) - t).abs() <= (count(above) - t).abs() {
        below
    } else {
        above
    };
    let k0 = (lo / step - 1e-9).ceil();
    let k1 = (hi / step + 1e-9).floor();
    if !(k0.is_finite() && k1.is_finite()) || k1 - k0 > 100.0 {
        return Vec::new();
    }
    let values: Vec<f64> = (0..=(k1 - k0) as i64)
        .map(|i| (k0 + i as f64) * step)
        .collect();
    let max_abs = values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    values
        .iter()
        .map(|&v| (v, format_tick(v, step, max_abs)))
        .collect()
}

/// Formats a tick value so that neighbouring ticks `step` apart read differently.
pub(super) fn format_tick(v: f64, step: f64, max_abs: f64) -> String {
    // A tick that should be zero can come out as ±1e-17 from k * step.
    let v = if v.abs() < step * 1e-6 { 0.0 } else { v };
    let step_exp = step.abs().log10().floor() as i32;
    if max_abs >= 1e5 || (step < 1e-3 && max_abs < 1e-2) {
        let digits = ((max_abs.log10().floor() as i32) - step_exp).clamp(0, 6) as usize;
        if v == 0.0 {
            return "0".to_string();
        }
        return format!("{v:.digits$e}");
    }
    // Steps like 2.5 need one decimal more than their magnitude.
    let mut decimals = (-step_exp).max(0) as usize;
    let scaled = step / 10f64.powi(step_exp);
    if (scaled - scaled.round()).abs() > 1e-6 {
        decimals += 1;
    }
    format!("{v:.decimals$}")
}

/// Decade ticks, or 1-2-5 ticks inside a short log range, or linear ticks as a last resort.
fn log_ticks(lo: f64, hi: f64, target: usize) -> Vec<(f64, String)> {
    // `lo` and `hi` are decimal logarithms of f64 values, so finite ones lie within ±324;
    // anything else has no ticks (and would make the decade loops below endless).
    if !(lo.is_finite() && hi.is_finite()) || hi < lo {
        return Vec::new();
    }
    let d0 = (lo - 1e-9).ceil() as i64;
    let d1 = (hi + 1e-9).floor() as i64;
    // Plain numbers when every decade shown reads well as one, powers of ten otherwise, so
    // the labels of one axis share a style.
    let plain = d0 >= -3 && d1 <= 4;
    let label = |v: f64, e: i64| {
        if plain {
            format_tick(v, 10f64.powi(e.min(0) as i32), v)
        } else {
            format!("1e{e}")
        }
    };
    if d1 - d0 + 1 >= 2 {
        let every = ((d1 - d0 + 1) as usize).div_ceil(target.max(2)).max(1) as i64;
        return (d0..=d1)
            .filter(|d| (d - d0) % every == 0)
            .map(|d| (10f64.powi(d as i32), label(10f64.powi(d as i32), d)))
            .collect();
    }
    // Less than a decade: plain linear steps read best (0.1–0.4 as 0.1, 0.2, 0.3, 0.4, where
    // 1, 2 and 5 times the powers of ten give only 0.1 and 0.2).
    if hi - lo < 1.0 {
        let linear = linear_ticks(10f64.powf(lo), 10f64.powf(hi), target);
        if linear.len() >= 2 {
            return linear;
        }
    }
    let mut out = Vec::new();
    for d in (lo.floor() as i64)..=(hi.ceil() as i64) {
        for m in [1.0, 2.0, 5.0] {
            let v = m * 10f64.powi(d as i32);
            let a = v.log10();
            if a >= lo - 1e-9 && a <= hi + 1e-9 {
                let s = 10f64.powi(d as i32);
                out.push((v, format_tick(v, s, v)));
            }
        }
    }
    if out.len() >= 2 {
        return out;
    }
    linear_ticks(10f64.powf(lo), 10f64.powf(hi), target)
}

/// The shown interval for one axis: `requested` when usable, else the data's extent plus a
/// small margin, widened around a single value; `(1, 10)` or `(0, 1)` with no data.
pub(super) fn resolve_range(
    requested: Option<(f64, f64)>,
    data: impl Iterator<Item = f64>,
    log: bool,
) -> (f64, f64) {
    let usable =
        |lo: f64, hi: f64| lo.is_finite() && hi.is_finite() && hi > lo && (!log || lo > 0.0);
    if let Some((lo, hi)) = requested
        && usable(lo, hi)
    {
        return (lo, hi);
    }
    let to_axis = |v: f64| if log { v.log10() } else { v };
    let from_axis = |a: f64| if log { 10f64.powf(a) } else { a };
    let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in data {
        let a = to_axis(v);
        if a.is_finite() {
            min = min.min(a);
            max = max.max(a);
        }
    }
    if min > max {
        return if log { (1.0, 10.0) } else { (0.0, 1.0) };
    }
    let (lo, hi) = if max > min {
        let m = 0.03 * (max - min);
        (min - m, max + m)
    } else {
        let pad = if log || min == 0.0 {
            0.5
        } else {
            min.abs() * 0.1
        };
        (min - pad, max + pad)
    };
    let (lo, hi) = (from_axis(lo), from_axis(hi));
    if usable(lo, hi) {
        (lo, hi)
    } else if log {
        (1.0, 10.0)
    } else {
        (0.0, 1.0)
    }
}

/// What an axes frame shows: labels and the two value intervals.
pub(super) struct Frame<'a> {
    /// Label under the x axis (may be empty).
    pub x_label: &'a str,
    /// Label left of the y axis, drawn reading upward (may be empty).
    pub y_label: &'a str,
    /// Shown x interval (value space).
    pub x: (f64, f64),
    /// Shown y interval (value space).
    pub y: (f64, f64),
    /// Logarithmic x axis.
    pub log_x: bool,
    /// Logarithmic y axis.
    pub log_y: bool,
    /// Pixels between the box and the ends of the shown intervals: a chart's markers at the
    /// data's extremes stay whole inside the box (0: the intervals span the box, as a
    /// picture of the tank does).
    pub inset: f64,
}

/// Pixel spacing aimed at between x ticks and between y ticks, times the text scale.
const X_TICK_SPACING: f64 = 90.0;
const Y_TICK_SPACING: f64 = 50.0;

impl Frame<'_> {
    /// Space needed below the plot area (ticks, numbers, x label).
    pub(super) fn bottom_margin(&self, scale: u32) -> i32 {
        let s = scale as i32;
        let th = text_height(scale) as i32;
        let mut m = TICK * s + 3 * s + th + PAD * s;
        if !self.x_label.is_empty() {
            m += th + PAD * s;
        }
        m
    }

    /// Space needed left of a plot area `plot_h` pixels tall (y label, tick numbers, ticks).
    pub(super) fn left_margin(&self, plot_h: i32, scale: u32) -> i32 {
        let s = scale as i32;
        let y = Axis::new(self.y, self.log_y, plot_h as f64, 0.0);
        let widest = y
            .ticks(Y_TICK_SPACING * scale as f64)
            .iter()
            .map(|(_, l)| text_width(l, scale) as i32)
            .max()
            .unwrap_or(0);
        let mut m = PAD * s + widest + 3 * s + TICK * s;
        if !self.y_label.is_empty() {
            m += text_height(scale) as i32 + PAD * s;
        }
        m
    }

    /// Draws grid lines inside `plot`, returning the axes for mapping data.
    pub(super) fn grid(&self, img: &mut impl Canvas, plot: Rect, scale: u32) -> (Axis, Axis) {
        let (xa, ya) = self.axes(plot);
        for (v, _) in xa.ticks(X_TICK_SPACING * scale as f64) {
            let px = xa.map(v).floor() as i32;
            if px > plot.x0 && px < plot.x1 - 1 {
                img.fill_rect(px, plot.y0, 1, plot.height(), GRID);
            }
        }
        for (v, _) in ya.ticks(Y_TICK_SPACING * scale as f64) {
            let py = ya.map(v).floor() as i32;
            if py > plot.y0 && py < plot.y1 - 1 {
                img.fill_rect(plot.x0, py, plot.width(), 1, GRID);
            }
        }
        (xa, ya)
    }

    /// The axes for `plot`: x left to right, y bottom to top (pixel edges of the area, less
    /// the inset).
    pub(super) fn axes(&self, plot: Rect) -> (Axis, Axis) {
        let i = self.inset;
        (
            Axis::new(self.x, self.log_x, plot.x0 as f64 + i, plot.x1 as f64 - i),
            Axis::new(self.y, self.log_y, plot.y1 as f64 - i, plot.y0 as f64 + i),
        )
    }

    /// Draws the box, ticks, tick numbers and axis labels around `plot`.
    pub(super) fn decorate(&self, img: &mut impl Canvas, plot: Rect, scale: u32) {
        let s = scale as i32;
        let th = text_height(scale) as i32;
        let (xa, ya) = self.axes(plot);
        img.stroke_rect(
            Rect {
                x0: plot.x0 - 1,
                y0: plot.y0 - 1,
                x1: plot.x1 + 1,
                y1: plot.y1 + 1,
            },
            INK,
        );
        let mut widest = 0;
        for (v, label) in ya.ticks(Y_TICK_SPACING * scale as f64) {
            let py = ya.map(v).floor() as i32;
            if py < plot.y0 - 1 || py > plot.y1 {
                continue;
            }
            img.fill_rect(plot.x0 - 1 - TICK * s, py, TICK * s, s, INK);
            widest = widest.max(text_width(&label, scale) as i32);
            let x = plot.x0 - 1 - TICK * s - 3 * s;
            img.text(x, py - font::middle(scale), &label, INK, scale, Anchor::End);
        }
        let mut last_right = i32::MIN;
        for (v, label) in xa.ticks(X_TICK_SPACING * scale as f64) {
            let px = xa.map(v).floor() as i32;
            if px < plot.x0 - 1 || px > plot.x1 {
                continue;
            }
            img.fill_rect(px, plot.y1 + 1, s, TICK * s, INK);
            let w = text_width(&label, scale) as i32;
            let x = px - w / 2;
            // Skip a number that would overprint its left neighbour.
            if x > last_right + 2 * s {
                let y = plot.y1 + 1 + TICK * s + 3 * s;
                img.text(px, y, &label, INK, scale, Anchor::Middle);
                last_right = x + w;
            }
        }
        if !self.x_label.is_empty() {
            let y = plot.y1 + 1 + TICK * s + 3 * s + th + PAD * s;
            let x = plot.x0 + plot.width() / 2;
            img.text(x, y, self.x_label, INK, scale, Anchor::Middle);
        }
        if !self.y_label.is_empty() {
            let h = text_width(self.y_label, scale) as i32;
            let x = plot.x0 - 1 - TICK * s - 3 * s - widest - PAD * s - th;
            let y = plot.y0 + (plot.height() - h) / 2;
            img.text_up(x.max(0), y, self.y_label, INK, scale);
        }
    }
}

/// Draws a vertical colour bar in `bar` with tick numbers to its right.
pub(super) fn colorbar(
    img: &mut impl Canvas,
    bar: Rect,
    range: ValueRange,
    diverging: bool,
    scale: u32,
) {
    let s = scale as i32;
    let h = bar.height().max(1);
    let mut strip = Image::new(1, h as u32, BACKGROUND);
    for y in 0..h {
        // Row centre → value, top = hi.
        let f = 1.0 - (y as f64 + 0.5) / h as f64;
        let v = range.lo + f * (range.hi - range.lo);
        let c = if diverging {
            colormap::diverging(range.diverging_unit(v))
        } else {
            colormap::sequential(range.unit(v))
        };
        strip.put(0, y, c);
    }
    img.image(bar, &strip);
    img.stroke_rect(
        Rect {
            x0: bar.x0 - 1,
            y0: bar.y0 - 1,
            x1: bar.x1 + 1,
            y1: bar.y1 + 1,
        },
        INK,
    );
    let axis = Axis::new((range.lo, range.hi), false, bar.y1 as f64, bar.y0 as f64);
    for (v, label) in axis.ticks(Y_TICK_SPACING * scale as f64) {
        let py = axis.map(v).floor() as i32;
        if py < bar.y0 - 1 || py > bar.y1 {
            continue;
        }
        img.fill_rect(bar.x1 + 1, py, TICK * s, s, INK);
        img.text(
            bar.x1 + 1 + TICK * s + 3 * s,
            py - font::middle(scale),
            &label,
            INK,
            scale,
            Anchor::Start,
        );
    }
}

/// Width a colour bar of width `bar_w` needs with its numbers, plus the gap before it.
pub(super) fn colorbar_width(range: ValueRange, bar_h: i32, bar_w: i32, scale: u32) -> i32 {
    let s = scale as i32;
    let axis = Axis::new((range.lo, range.hi), false, bar_h as f64, 0.0);
    let widest = axis
        .ticks(Y_TICK_SPACING * scale as f64)
        .iter()
        .map(|(_, l)| text_width(l, scale) as i32)
        .max()
        .unwrap_or(0);
    2 * PAD * s + bar_w + 1 + TICK * s + 3 * s + widest + PAD * s
}

/// Line width and marker radius for a chart at text `scale`.
fn pen(scale: u32) -> (f64, f64) {
    (1.0 + scale as f64, 2.5 * scale as f64 + 0.5)
}

/// Pixels a line chart keeps its data from the box: a marker's radius and a line's width.
fn data_inset(scale: u32) -> f64 {
    let (lw, mr) = pen(scale);
    mr + lw
}

/// A line chart: axes with ticks and numbers, optional vertical lines, the series (polylines
/// and/or markers), a legend of the named series and the title. Non-finite points, and points
/// not positive on a log axis, are skipped (they break a line). Sizes are clamped into
/// [`MIN_SIDE`]..=[`MAX_SIDE`]; with no data the axes span (0, 1).
pub fn line_chart(chart: &Chart) -> Image {
    chart_on(chart, |w, h| Image::new(w, h, BACKGROUND))
}

/// [`line_chart`] as an SVG document: the same layout, drawn as vector shapes and text.
pub fn line_chart_svg(chart: &Chart) -> Svg {
    chart_on(chart, |w, h| Svg::new(w, h, BACKGROUND))
}

fn chart_on<C: Canvas>(chart: &Chart, new: impl Fn(u32, u32) -> C) -> C {
    let w = chart.width.clamp(MIN_SIDE, MAX_SIDE);
    let h = chart.height.clamp(MIN_SIDE, MAX_SIDE);
    let mut img = new(w, h);
    let crowded = draw_line_chart(&mut img, chart, None);
    // When the legend covers data in every corner and the y range is the data's own, the
    // range grows upward until the top band above the data holds the legend.
    match crowded {
        Some(band) if chart.y_range.is_none() => {
            let mut img = new(w, h);
            draw_line_chart(&mut img, chart, Some(band));
            img
        }
        _ => img,
    }
}

/// Draws [`line_chart`] on `img`, with `band` pixels of headroom above the data when given.
/// Returns, when its legend covers data, the headroom that would free the top corners.
fn draw_line_chart(img: &mut impl Canvas, chart: &Chart, band: Option<i32>) -> Option<i32> {
    let (w, h) = img.size();
    let scale = text_scale(w, h);
    let s = scale as i32;

    let xs = chart
        .series
        .iter()
        .flat_map(|se| se.points.iter().filter(|p| p.1.is_finite()).map(|p| p.0))
        .chain(chart.vlines.iter().map(|v| v.0));
    let x = resolve_range(chart.x_range, xs, chart.log_x);
    let ys = chart
        .series
        .iter()
        .flat_map(|se| se.points.iter().filter(|p| p.0.is_finite()).map(|p| p.1));
    let mut frame = Frame {
        x_label: &chart.x_label,
        y_label: &chart.y_label,
        x,
        y: resolve_range(chart.y_range, ys, chart.log_y),
        log_x: chart.log_x,
        log_y: chart.log_y,
        inset: data_inset(scale),
    };
    let top = title_block(&chart.title, w, scale);
    let bottom = frame.bottom_margin(scale);
    let plot_h = (h as i32 - top - bottom).max(8);
    if let Some(band) = band {
        // The old top maps `band` pixels below the plot's top edge (on the axis's own scale:
        // log10 for a log axis). A range of hundreds of decades can grow past f64: it then
        // stays as it was.
        let (lo, hi) = frame.y;
        let grow = plot_h as f64 / (plot_h - band) as f64;
        let top = if chart.log_y {
            10f64.powf(lo.log10() + (hi.log10() - lo.log10()) * grow)
        } else {
            lo + (hi - lo) * grow
        };
        if top.is_finite() {
            frame.y.1 = top;
        }
    }
    let left = frame.left_margin(plot_h, scale);
    // The last x number is centred on its tick, which may sit at the right edge.
    let guess = Axis::new(x, chart.log_x, left as f64, w as f64 - 20.0);
    let last = guess
        .ticks(X_TICK_SPACING * scale as f64)
        .last()
        .map_or(0, |t| text_width(&t.1, scale));
    let right = PAD * s + (last as i32 / 2).max(text_width("0", scale) as i32);
    let plot_w = (w as i32 - left - right).max(8);
    let plot = Rect::new(left, top, plot_w, plot_h);

    let (xa, ya) = frame.grid(img, plot, scale);
    let (lw, mr) = pen(scale);
    for &(vx, color) in &chart.vlines {
        let px = xa.map(vx);
        if px.is_finite() {
            img.segment(plot, (px, plot.y0 as f64), (px, plot.y1 as f64), lw, color);
        }
    }
    let mut drawn = Vec::new();
    for se in &chart.series {
        let pts: Vec<(f64, f64)> = se
            .points
            .iter()
            .map(|&(px, py)| (xa.map(px), ya.map(py)))
            .collect();
        if matches!(se.style, Style::Line | Style::LineMarkers) {
            img.polyline(plot, &pts, lw, se.color);
        }
        if matches!(se.style, Style::Markers | Style::LineMarkers) {
            for &p in &pts {
                img.disc(plot, p, mr, se.color);
            }
        }
        drawn.push((se.style, pts));
    }
    frame.decorate(img, plot, scale);
    let crowded = legend(img, plot, chart, &drawn, scale);
    draw_title(img, &chart.title, scale);
    crowded
}

/// How much of the drawn data (markers, and lines sampled every few pixels) falls inside
/// `r`, grown by `margin` pixels.
fn data_inside(r: Rect, margin: f64, drawn: &[(Style, Vec<(f64, f64)>)]) -> usize {
    let inside = |(x, y): (f64, f64)| {
        x >= r.x0 as f64 - margin
            && x < r.x1 as f64 + margin
            && y >= r.y0 as f64 - margin
            && y < r.y1 as f64 + margin
    };
    let mut n = 0;
    for (style, pts) in drawn {
        let pts: Vec<(f64, f64)> = pts
            .iter()
            .copied()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .collect();
        // A marker weighs as much as a line's whole sample run: hiding one hides a value.
        n += 16 * pts.iter().filter(|&&p| inside(p)).count();
        if matches!(style, Style::Line | Style::LineMarkers) {
            for w in pts.windows(2) {
                let (a, b) = (w[0], w[1]);
                // Every 4 pixels, at most 256 samples (a segment may reach far off the plot).
                let steps = ((b.0 - a.0).hypot(b.1 - a.1) / 4.0).clamp(1.0, 256.0) as usize;
                n += (0..steps)
                    .map(|k| k as f64 / steps as f64)
                    .filter(|&t| inside((a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))))
                    .count();
            }
        }
    }
    n
}

/// The legend of the named series, in a boxed panel in the corner of the plot area that
/// covers the least of the data (top right, top left, bottom right, bottom left: the first of
/// those on a tie). When that corner still covers data, returns the height in pixels of a
/// band at the top of the plot that would hold the panel clear of the data, if it takes less
/// than two thirds of the plot.
fn legend(
    img: &mut impl Canvas,
    plot: Rect,
    chart: &Chart,
    drawn: &[(Style, Vec<(f64, f64)>)],
    scale: u32,
) -> Option<i32> {
    let s = scale as i32;
    let named: Vec<_> = chart
        .series
        .iter()
        .filter(|se| !se.name.is_empty())
        .collect();
    if named.is_empty() {
        return None;
    }
    let th = text_height(scale) as i32;
    let row = th + 3 * s;
    let swatch = 20 * s;
    let widest = named
        .iter()
        .map(|se| text_width(&se.name, scale) as i32)
        .max()
        .unwrap_or(0);
    let bw = PAD * s + swatch + PAD * s + widest + PAD * s;
    let bh = PAD * s + row * named.len() as i32 - 3 * s + PAD * s;
    let (right, left) = ((plot.x1 - bw - PAD * s).max(plot.x0), plot.x0 + PAD * s);
    let (high, low) = (plot.y0 + PAD * s, (plot.y1 - bh - PAD * s).max(plot.y0));
    let (_, mr) = pen(scale);
    let (panel, covered) = [(right, high), (left, high), (right, low), (left, low)]
        .into_iter()
        .map(|(x, y)| {
            let r = Rect::new(x, y, bw, bh);
            (r, data_inside(r, mr, drawn))
        })
        .min_by_key(|&(_, n)| n)
        .expect("four corners");
    let (x0, y0) = (panel.x0, panel.y0);
    img.wash(panel, BACKGROUND, 0.85);
    img.stroke_rect(panel, [170, 170, 170]);
    let (lw, mr) = pen(scale);
    for (i, se) in named.iter().enumerate() {
        let ty = y0 + PAD * s + i as i32 * row;
        let cy = ty as f64 + font::middle(scale) as f64;
        let sx0 = (x0 + PAD * s) as f64;
        let sx1 = sx0 + swatch as f64;
        if matches!(se.style, Style::Line | Style::LineMarkers) {
            img.segment(img.bounds(), (sx0, cy), (sx1, cy), lw, se.color);
        }
        if matches!(se.style, Style::Markers | Style::LineMarkers) {
            img.disc(img.bounds(), ((sx0 + sx1) * 0.5, cy), mr, se.color);
        }
        let x = x0 + PAD * s + swatch + PAD * s;
        img.text(x, ty, &se.name, INK, scale, Anchor::Start);
    }
    // Room for the panel at the top, if the plot is tall enough to give it.
    let band = PAD * s + bh + PAD * s + mr.ceil() as i32 + 1;
    (covered > 0 && 3 * band < 2 * plot.height()).then_some(band)
}

/// A heat map of a `rows`×`cols` matrix (`values` row-major, row 0 at the top) with the
/// sequential colour map, row labels at the left, column labels below (turned upward when
/// they do not fit a cell), the value printed in each cell when it fits, a colour bar and
/// the title. Missing or non-finite values draw grey; with no cell the picture says so.
pub fn heatmap(
    values: &[f64],
    rows: usize,
    cols: usize,
    title: &str,
    row_labels: &[String],
    col_labels: &[String],
) -> Image {
    let m = Matrix {
        values,
        rows,
        cols,
        row_labels,
        col_labels,
    };
    draw_heatmap(&m, title, |w, h| Image::new(w, h, BACKGROUND))
}

/// [`heatmap`] as an SVG document: the cells as one embedded block picture, the numbers,
/// labels and colour bar's ticks as text.
pub fn heatmap_svg(
    values: &[f64],
    rows: usize,
    cols: usize,
    title: &str,
    row_labels: &[String],
    col_labels: &[String],
) -> Svg {
    let m = Matrix {
        values,
        rows,
        cols,
        row_labels,
        col_labels,
    };
    draw_heatmap(&m, title, |w, h| Svg::new(w, h, BACKGROUND))
}

/// A heat map's data.
struct Matrix<'a> {
    values: &'a [f64],
    rows: usize,
    cols: usize,
    row_labels: &'a [String],
    col_labels: &'a [String],
}

fn draw_heatmap<C: Canvas>(m: &Matrix, title: &str, new: impl Fn(u32, u32) -> C) -> C {
    let Matrix {
        values,
        rows,
        cols,
        row_labels,
        col_labels,
    } = *m;
    let scale = 1u32;
    let s = scale as i32;
    let th = text_height(scale) as i32;
    let cells = rows.saturating_mul(cols);
    if rows == 0 || cols == 0 || cells > (MAX_SIDE as usize).pow(2) {
        let mut img = new(320, 120);
        let y = draw_title(&mut img, title, scale);
        img.text(PAD, y, "no data", INK, scale, Anchor::Start);
        return img;
    }
    let value = |r: usize, c: usize| values.get(r * cols + c).copied().unwrap_or(f64::NAN);
    let range = ValueRange::resolve((f64::NAN, f64::NAN), values.iter().take(cells).copied());
    let cell = (480 / rows.max(cols) as i32).clamp(1, 48);
    let grid_w = cell * cols as i32;
    let grid_h = cell * rows as i32;

    let row_w = font::widest(row_labels, rows, scale);
    let col_w = font::widest(col_labels, cols, scale);
    let col_upright = col_w <= cell - 2;
    let col_block = if col_labels.is_empty() {
        0
    } else if col_upright {
        th + PAD * s
    } else {
        col_w + PAD * s
    };
    let left = PAD * s + if row_w > 0 { row_w + PAD * s } else { 0 };
    let bar_w = 16 * s;
    let right = colorbar_width(range, grid_h, bar_w, scale);
    let mut width = (left + grid_w + right) as u32;
    let title_h = title_block(title, width.max(MIN_SIDE), scale);
    width = width
        .max(text_width(title, scale) + 2 * PAD as u32)
        .clamp(MIN_SIDE, MAX_SIDE);
    let height =
        ((title_h + grid_h + PAD * s + col_block + PAD * s) as u32).clamp(MIN_SIDE, MAX_SIDE);
    let mut img = new(width, height);
    let top = draw_title(&mut img, title, scale);

    // One pixel per cell, drawn as blocks.
    let mut block = Image::new(cols as u32, rows as u32, BACKGROUND);
    for r in 0..rows {
        for c in 0..cols {
            block.put(
                c as i32,
                r as i32,
                colormap::sequential(range.unit(value(r, c))),
            );
        }
    }
    img.image(Rect::new(left, top, grid_w, grid_h), &block);
    let decimals = if range.hi.abs().max(range.lo.abs()) < 10.0 {
        2
    } else {
        0
    };
    let show_numbers = rows * cols <= 900;
    let cap = font::cap_height(scale);
    for r in 0..rows {
        for c in 0..cols {
            let v = value(r, c);
            if !(show_numbers && v.is_finite()) {
                continue;
            }
            let label = format!("{v:.decimals$}");
            let lw = text_width(&label, scale) as i32;
            if lw + 2 <= cell && cap + 4 <= cell {
                let color = colormap::sequential(range.unit(v));
                let luma =
                    0.2126 * color[0] as f64 + 0.7152 * color[1] as f64 + 0.0722 * color[2] as f64;
                let ink = if luma > 140.0 {
                    [0, 0, 0]
                } else {
                    [255, 255, 255]
                };
                let (x, y) = (left + c as i32 * cell, top + r as i32 * cell);
                let y = y + cell / 2 - font::middle(scale);
                img.text(x + cell / 2, y, &label, ink, scale, Anchor::Middle);
            }
        }
    }
    img.stroke_rect(Rect::new(left - 1, top - 1, grid_w + 2, grid_h + 2), INK);
    for (r, label) in row_labels.iter().take(rows).enumerate() {
        let y = top + r as i32 * cell + cell / 2 - font::middle(scale);
        img.text(left - PAD * s, y, label, INK, scale, Anchor::End);
    }
    for (c, label) in col_labels.iter().take(cols).enumerate() {
        let y0 = top + grid_h + PAD * s;
        if col_upright {
            let x = left + c as i32 * cell + cell / 2;
            img.text(x, y0, label, INK, scale, Anchor::Middle);
        } else {
            let x = left + c as i32 * cell + (cell - th) / 2;
            // Reading upward, each label ends next to the grid.
            img.text_up(x, y0, label, INK, scale);
        }
    }
    let bar = Rect::new(left + grid_w + 2 * PAD * s, top, bar_w, grid_h);
    colorbar(&mut img, bar, range, false, scale);
    img
}

#[cfg(test)]
mod tests {
    use super::super::Series;
    use super::*;

    /// The chart drawn as a raster, with the headroom its legend asks for.
    fn draw(c: &Chart, band: Option<i32>) -> (Image, Option<i32>) {
        let mut img = Image::new(c.width, c.height, BACKGROUND);
        let crowded = draw_line_chart(&mut img, c, band);
        (img, crowded)
    }

    fn chart(series: Vec<Series>) -> Chart {
        Chart {
            title: "test".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series,
            x_range: Some((0.0, 10.0)),
            y_range: Some((0.0, 10.0)),
            vlines: vec![],
            log_x: false,
            log_y: false,
            width: 400,
            height: 300,
        }
    }

    /// Recomputes the plot area `line_chart` uses for `c`, and its data axes.
    fn plot_area(c: &Chart) -> (Rect, (Axis, Axis)) {
        let scale = text_scale(c.width, c.height);
        let frame = Frame {
            x_label: &c.x_label,
            y_label: &c.y_label,
            x: c.x_range.unwrap(),
            y: c.y_range.unwrap(),
            log_x: c.log_x,
            log_y: c.log_y,
            inset: data_inset(scale),
        };
        let top = title_block(&c.title, c.width, scale);
        let plot_h = c.height as i32 - top - frame.bottom_margin(scale);
        let left = frame.left_margin(plot_h, scale);
        let guess = Axis::new(
            c.x_range.unwrap(),
            c.log_x,
            left as f64,
            c.width as f64 - 20.0,
        );
        let last = guess
            .ticks(X_TICK_SPACING)
            .last()
            .map_or(0, |t| text_width(&t.1, scale));
        let right = PAD + (last as i32 / 2).max(text_width("0", scale) as i32);
        let plot = Rect::new(left, top, c.width as i32 - left - right, plot_h);
        (plot, frame.axes(plot))
    }

    #[test]
    fn a_marker_lands_where_its_value_maps() {
        let red = [220, 20, 20];
        let mut c = chart(vec![Series {
            name: String::new(),
            color: red,
            points: vec![(2.5, 7.5)],
            style: Style::Markers,
        }]);
        c.title.clear();
        let img = line_chart(&c);
        let (_, (xa, ya)) = plot_area(&c);
        let (px, py) = (xa.map(2.5), ya.map(7.5));
        assert_eq!(img.pixel(px as u32, py as u32), red);
        // A pixel well away from the marker is not red.
        let far = img.pixel((px + 12.0) as u32, py as u32);
        assert_ne!(far, red);
        // No red pixel anywhere outside the marker's neighbourhood.
        for y in 0..img.height {
            for x in 0..img.width {
                if img.pixel(x, y) == red {
                    assert!((x as f64 - px).abs() < 5.0 && (y as f64 - py).abs() < 5.0);
                }
            }
        }
    }

    #[test]
    fn the_legend_moves_off_the_data() {
        let red = [220, 20, 20];
        // A named series rising to the top-right corner: the legend leaves that corner, so
        // the last marker stays visible, and takes the empty top left.
        let c = chart(vec![Series {
            name: "rising series".into(),
            color: red,
            points: vec![(1.0, 1.0), (5.0, 5.0), (9.7, 9.7)],
            style: Style::LineMarkers,
        }]);
        let img = line_chart(&c);
        let (p, (xa, ya)) = plot_area(&c);
        let at = |x: f64, y: f64| img.pixel(xa.map(x) as u32, ya.map(y) as u32);
        assert_eq!(at(9.7, 9.7), red);
        // The panel's grey frame is drawn near the top-left corner of the plot.
        let frame = [170, 170, 170];
        let near_top_left = (p.y0..p.y0 + 40)
            .any(|y| (p.x0..p.x0 + 40).any(|x| img.pixel(x as u32, y as u32) == frame));
        assert!(near_top_left, "the legend is not in the top-left corner");
        // With no data in the top right, the legend stays there.
        let c = chart(vec![Series {
            name: "falling".into(),
            color: red,
            points: vec![(1.0, 9.0), (9.0, 1.0)],
            style: Style::Markers,
        }]);
        let img = line_chart(&c);
        let near_top_right = (p.y0..p.y0 + 40)
            .any(|y| (p.x1 - 40..p.x1).any(|x| img.pixel(x as u32, y as u32) == frame));
        assert!(near_top_right, "the legend left the empty top-right corner");
    }

    #[test]
    fn data_in_every_corner_make_room_above_for_the_legend() {
        // Two named lines along the top and the bottom of their own range cover all four
        // corners: the automatic y range grows upward until a corner is clear.
        let line = |name: &str, y: f64| Series {
            name: name.into(),
            color: [20, 20, 220],
            points: (0..=20).map(|i| (i as f64 * 0.5, y)).collect(),
            style: Style::Line,
        };
        let mut c = chart(vec![line("high", 9.0), line("low", 1.0)]);
        c.y_range = None;
        let (_, crowded) = draw(&c, None);
        let band = crowded.expect("both lines pass under every corner's panel");
        assert!(band > 0);
        assert_eq!(draw(&c, Some(band)).1, None);
        // The same on a log axis, and never when the range is the caller's.
        c.log_y = true;
        let band = draw(&c, None).1.expect("covered on a log axis too");
        assert_eq!(draw(&c, Some(band)).1, None);
        c.log_y = false;
        c.y_range = Some((0.0, 10.0));
        let (first, crowded) = draw(&c, None);
        assert!(crowded.is_some());
        let fixed = line_chart(&c);
        let same =
            (0..c.height).all(|y| (0..c.width).all(|x| fixed.pixel(x, y) == first.pixel(x, y)));
        assert!(same, "a chart with its own y range was redrawn");
    }

    #[test]
    fn headroom_keeps_a_range_of_many_decades_finite() {
        // 179 decades on a small log axis: growing them by the legend's band would pass f64's
        // largest value (found by the property test in `render::tests`).
        let mut c = chart(vec![Series {
            name: "s".into(),
            color: [1, 2, 3],
            points: vec![(0.0, 0.354), (0.0, 1.5e-179)],
            style: Style::LineMarkers,
        }]);
        (c.x_range, c.y_range, c.log_y, c.width, c.height) = (None, None, true, 0, 123);
        let img = line_chart(&c);
        assert_eq!((img.width, img.height), (MIN_SIDE, MIN_SIDE.max(123)));
    }

    #[test]
    fn non_finite_points_are_ignored() {
        let blue = [20, 20, 220];
        let finite = vec![(1.0, 1.0), (2.0, 3.0), (3.0, 2.0)];
        let mut with_bad = finite.clone();
        with_bad.insert(0, (f64::NAN, 5.0));
        with_bad.push((4.0, f64::INFINITY));
        with_bad.push((f64::NEG_INFINITY, f64::NAN));
        let mk = |pts: Vec<(f64, f64)>| {
            let mut c = chart(vec![Series {
                name: "s".into(),
                color: blue,
                points: pts,
                style: Style::LineMarkers,
            }]);
            c.x_range = None;
            c.y_range = None;
            line_chart(&c)
        };
        assert_eq!(mk(finite), mk(with_bad));
    }

    #[test]
    fn empty_and_degenerate_charts_render() {
        let mut c = chart(vec![]);
        c.x_range = None;
        c.y_range = None;
        c.width = 0;
        c.height = 1_000_000;
        let img = line_chart(&c);
        assert_eq!((img.width, img.height), (MIN_SIDE, MAX_SIDE));
        let mut c = chart(vec![Series {
            name: "one".into(),
            color: [0; 3],
            points: vec![(3.0, 3.0); 4],
            style: Style::Line,
        }]);
        c.x_range = Some((5.0, 5.0));
        c.y_range = Some((f64::NAN, 1.0));
        c.log_x = true;
        c.log_y = true;
        let img = line_chart(&c);
        assert_eq!(img.rgb.len(), (img.width * img.height * 3) as usize);
    }

    #[test]
    fn linear_ticks_are_nice_and_inside() {
        let t = linear_ticks(0.0, 1.0, 5);
        let labels: Vec<_> = t.iter().map(|t| t.1.as_str()).collect();
        assert_eq!(labels, ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
        let t = linear_ticks(-3.7, 12.2, 4);
        let labels: Vec<_> = t.iter().map(|t| t.1.as_str()).collect();
        assert_eq!(labels, ["0", "5", "10"]);
        let t = linear_ticks(-0.3, 0.3, 6);
        assert!(t.iter().any(|t| t.1 == "0.0"), "{t:?}");
        let t = linear_ticks(0.0, 2e6, 4);
        let labels: Vec<_> = t.iter().map(|t| t.1.as_str()).collect();
        assert_eq!(labels, ["0", "5.0e5", "1.0e6", "1.5e6", "2.0e6"]);
        // Just over two steps of 0.005 wide: the step below gives a count nearer 4.
        let t = linear_ticks(0.0100, 0.0195, 4);
        let labels: Vec<_> = t.iter().map(|t| t.1.as_str()).collect();
        assert_eq!(labels, ["0.010", "0.012", "0.014", "0.016", "0.018"]);
        // A 1.6 m tank with room for 3: 4 ticks rather than 2.
        let t = linear_ticks(0.0, 1.6, 3);
        let labels: Vec<_> = t.iter().map(|t| t.1.as_str()).collect();
        assert_eq!(labels, ["0.0", "0.5", "1.0", "1.5"]);
    }

    #[test]
    fn markers_at_the_extremes_of_the_range_are_drawn_whole() {
        let red = [220, 20, 20];
        let corners = vec![(0.0, 0.0), (10.0, 10.0), (0.0, 10.0), (10.0, 0.0)];
        let mut c = chart(vec![Series {
            name: String::new(),
            color: red,
            points: corners.clone(),
            style: Style::Markers,
        }]);
        c.title.clear();
        let img = line_chart(&c);
        let (_, (xa, ya)) = plot_area(&c);
        let reach = pen(text_scale(c.width, c.height)).1 - 1.0;
        let reddish = |x: f64, y: f64| {
            let p = img.pixel(x.round() as u32, y.round() as u32);
            p[0] > 150 && p[1] < 110 && p[2] < 110
        };
        for (x, y) in corners {
            let (cx, cy) = (xa.map(x), ya.map(y));
            for (dx, dy) in [(reach, 0.0), (-reach, 0.0), (0.0, reach), (0.0, -reach)] {
                assert!(
                    reddish(cx + dx, cy + dy),
                    "marker at ({x}, {y}) cut at ({dx}, {dy})"
                );
            }
        }
    }

    #[test]
    fn log_ticks_mark_decades() {
        let t = log_ticks(-2.0, 3.0, 8);
        let labels: Vec<_> = t.iter().map(|t| t.1.as_str()).collect();
        assert_eq!(labels, ["0.01", "0.1", "1", "10", "100", "1000"]);
        let t = log_ticks(-6.0, 0.0, 8);
        assert!(t.iter().all(|t| t.1.starts_with("1e")), "{t:?}");
        let t = log_ticks(0.1, 0.9, 5);
        assert!(t.len() >= 2, "{t:?}");
        // Less than a decade: linear steps, so 0.3 and 0.4 are labelled too.
        let t = log_ticks(0.095f64.log10(), 0.45f64.log10(), 5);
        let labels: Vec<_> = t.iter().map(|t| t.1.as_str()).collect();
        assert_eq!(labels, ["0.1", "0.2", "0.3", "0.4"]);
        // No range, no ticks.
        for (lo, hi) in [
            (f64::NAN, 1.0),
            (0.0, f64::INFINITY),
            (f64::NEG_INFINITY, 0.0),
            (2.0, 1.0),
        ] {
            assert!(log_ticks(lo, hi, 5).is_empty(), "{lo} {hi}");
        }
    }

    #[test]
    fn ranges_fall_back_sensibly() {
        assert_eq!(
            resolve_range(Some((1.0, 2.0)), std::iter::empty(), false),
            (1.0, 2.0)
        );
        assert_eq!(resolve_range(None, std::iter::empty(), false), (0.0, 1.0));
        assert_eq!(
            resolve_range(Some((-1.0, 2.0)), std::iter::empty(), true),
            (1.0, 10.0)
        );
        let (lo, hi) = resolve_range(None, [4.0, 4.0].into_iter(), false);
        assert!(lo < 4.0 && hi > 4.0);
        let (lo, hi) = resolve_range(None, [0.0, 10.0].into_iter(), false);
        assert!(lo < 0.0 && hi > 10.0 && hi < 11.0);
    }

    #[test]
    fn heatmap_cells_take_their_colour_and_empty_input_renders() {
        let vals: Vec<f64> = (0..4).map(|i| i as f64).collect();
        let img = heatmap(&vals, 2, 2, "", &[], &[]);
        // Corner cells: value 0 is the darkest map colour; the top-left pixel of the cell
        // (away from the printed number) shows it.
        let found = (0..img.height)
            .any(|y| (0..img.width).any(|x| img.pixel(x, y) == colormap::sequential(0.0)));
        assert!(found);
        let found = (0..img.height)
            .any(|y| (0..img.width).any(|x| img.pixel(x, y) == colormap::sequential(1.0)));
        assert!(found);
        let img = heatmap(&[], 0, 5, "empty", &[], &[]);
        assert!(img.width > 0 && img.height > 0);
        let img = heatmap(&[1.0], 3, 3, "short", &["a".into()], &["b".into()]);
        assert!(img.width > 0);
    }
}
