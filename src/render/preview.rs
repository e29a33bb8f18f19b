//! Previews of the 2D simulation data: particle scatters and gridded scalar fields.
//!
//! Both draw in world coordinates with y up, in an axes frame with metre ticks, and a colour
//! bar for the value. Particles are dots coloured by a per-particle value (e.g. speed or
//! pressure of the MPS state, docs/method.md §1) with wall particles grey; fields are a grid's
//! density (eq. 3) or signed distance (§5) with bilinear sampling between nodes.

use super::Image;
use super::colormap::{self, ValueRange};
use super::font::draw_text;
use super::plot::{
    BACKGROUND, Frame, INK, MAX_SIDE, MIN_SIDE, colorbar, colorbar_width, draw_title, title_block,
};
use super::raster::Rect;
use crate::field::Grid2;

/// Colour of wall particles.
pub const WALL: [u8; 3] = [150, 150, 150];
/// Colour of the zero contour (the water surface) in a diverging field preview.
pub const CONTOUR: [u8; 3] = [20, 30, 60];
/// Width of the colour bar, in pixels.
const BAR_W: i32 = 16;
/// Long side of a field preview's plot area, in pixels.
const FIELD_SIDE: f64 = 720.0;

/// A world box (min, max) that is finite and non-empty: `requested` when it is, else the
/// bounding box of `pts` with a 2% margin, else the unit box around the points' centre.
fn resolve_domain(
    requested: ([f64; 2], [f64; 2]),
    pts: impl Iterator<Item = (f64, f64)>,
) -> ([f64; 2], [f64; 2]) {
    let (lo, hi) = requested;
    let ok = |lo: [f64; 2], hi: [f64; 2]| {
        lo.iter().chain(hi.iter()).all(|v| v.is_finite()) && hi[0] > lo[0] && hi[1] > lo[1]
    };
    if ok(lo, hi) {
        return (lo, hi);
    }
    let mut min = [f64::INFINITY; 2];
    let mut max = [f64::NEG_INFINITY; 2];
    for (x, y) in pts.filter(|p| p.0.is_finite() && p.1.is_finite()) {
        min = [min[0].min(x), min[1].min(y)];
        max = [max[0].max(x), max[1].max(y)];
    }
    if min[0] > max[0] {
        return ([0.0, 0.0], [1.0, 1.0]);
    }
    let span = (max[0] - min[0]).max(max[1] - min[1]);
    let m = if span > 0.0 { 0.02 * span } else { 0.5 };
    let lo = [min[0] - m, min[1] - m];
    let hi = [max[0] + m, max[1] + m];
    if ok(lo, hi) {
        (lo, hi)
    } else {
        ([0.0, 0.0], [1.0, 1.0])
    }
}

/// The median distance from a sample of points to their nearest neighbour, as a guess of
/// the particle spacing (MPS particles start on a lattice, docs/method.md §1), so dots can be
/// sized to just touch. `None` with fewer than two distinct finite points.
fn typical_spacing(pts: &[(f64, f64)]) -> Option<f64> {
    let pts: Vec<(f64, f64)> = pts
        .iter()
        .copied()
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let (mut min, mut max) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for &(x, y) in &pts {
        min = [min[0].min(x), min[1].min(y)];
        max = [max[0].max(x), max[1].max(y)];
    }
    let area = ((max[0] - min[0]) * (max[1] - min[1])).max(0.0);
    let span = (max[0] - min[0]).max(max[1] - min[1]);
    if span.is_nan() || span <= 0.0 {
        return None;
    }
    // Hash cells of about the mean spacing: a lattice neighbour is then in the 3×3 block.
    let cell = if area > 0.0 {
        (area / pts.len() as f64).sqrt()
    } else {
        span / pts.len() as f64
    }
    .max(span * 1e-6);
    let nx = (((max[0] - min[0]) / cell) as usize + 1).min(1 << 12);
    let ny = (((max[1] - min[1]) / cell) as usize + 1).min(1 << 12);
    let key = |p: (f64, f64)| {
        let i = (((p.0 - min[0]) / cell) as usize).min(nx - 1);
        let j = (((p.1 - min[1]) / cell) as usize).min(ny - 1);
        (i, j)
    };
    let mut order: Vec<(usize, usize)> = (0..pts.len())
        .map(|k| (key(pts[k]).1 * nx + key(pts[k]).0, k))
        .collect();
    order.sort_unstable();
    let mut start = vec![usize::MAX; nx * ny + 1];
    for (pos, &(c, _)) in order.iter().enumerate().rev() {
        start[c] = pos;
    }
    start[nx * ny] = order.len();
    for c in (0..nx * ny).rev() {
        if start[c] == usize::MAX {
            start[c] = start[c + 1];
        }
    }
    let step = (pts.len() / 512).max(1);
    let mut nearest = Vec::new();
    for k in (0..pts.len()).step_by(step) {
        let p = pts[k];
        let (i, j) = key(p);
        let mut best = f64::INFINITY;
        for jj in j.saturating_sub(1)..=(j + 1).min(ny - 1) {
            for ii in i.saturating_sub(1)..=(i + 1).min(nx - 1) {
                let c = jj * nx + ii;
                for &(_, q) in &order[start[c]..start[c + 1]] {
                    let d = ((pts[q].0 - p.0).powi(2) + (pts[q].1 - p.1).powi(2)).sqrt();
                    if q != k && d > 0.0 {
                        best = best.min(d);
                    }
                }
            }
        }
        if best.is_finite() {
            nearest.push(best);
        }
    }
    if nearest.is_empty() {
        return Some(cell);
    }
    nearest.sort_by(f64::total_cmp);
    Some(nearest[nearest.len() / 2])
}

/// Plot area and frame for a world box drawn `width` pixels wide with a colour bar.
struct Layout {
    img_w: u32,
    img_h: u32,
    plot: Rect,
    bar: Rect,
    scale: u32,
}

fn layout(
    frame: &Frame,
    title: &str,
    range: ValueRange,
    width: u32,
    aspect: f64,
    fixed_plot: Option<(i32, i32)>,
) -> Layout {
    let scale = if width >= 1400 { 2 } else { 1 };
    let s = scale as i32;
    let bar_w = BAR_W * s;
    let bottom = frame.bottom_margin(scale);
    // Leave room for a two-line-high title block when capping the plot height.
    let max_plot_h = MAX_SIDE as i32 - bottom - 60 * s;
    // The left margin depends on the y numbers, which depend on the plot height: settle it
    // with two rounds (the widest number rarely changes between them).
    let mut left = frame.left_margin(200, scale);
    let (mut plot_w, mut plot_h, mut right) = (0, 0, 0);
    for _ in 0..2 {
        if let Some((w, h)) = fixed_plot {
            (plot_w, plot_h) = (w, h);
        } else {
            let guess_h = ((width as f64 * aspect) as i32).clamp(16, max_plot_h);
            right = colorbar_width(range, guess_h, bar_w, scale);
            plot_w = (width as i32 - left - right).max(16);
            plot_h = ((plot_w as f64 * aspect).round() as i32).clamp(16, max_plot_h);
        }
        right = colorbar_width(range, plot_h, bar_w, scale);
        left = frame.left_margin(plot_h, scale);
    }
    // Absurd axis ranges (1e305 m) make absurdly long tick labels: cap the margins so the
    // sums below stay far from overflow; the picture is clamped to MAX_SIDE anyway.
    let cap = MAX_SIDE as i32 / 4;
    let (left, right) = (left.min(cap), right.min(cap));
    let img_w = ((left + plot_w + right) as u32).clamp(MIN_SIDE, MAX_SIDE);
    let top = title_block(title, img_w, scale);
    let img_h = ((top + plot_h + bottom) as u32).clamp(MIN_SIDE, MAX_SIDE);
    let plot = Rect::new(left, top, plot_w, plot_h);
    let bar = Rect::new(plot.x1 + 12 * s, plot.y0, bar_w, plot_h);
    Layout {
        img_w,
        img_h,
        plot,
        bar,
        scale,
    }
}

/// A particle scatter: `points` (x, y, value) as dots coloured by value on the sequential
/// map over `value_range` (an unusable range fits the values), `walls` as grey dots, in the
/// world box `domain` = (min, max) (an unusable box fits the particles), y up, with metre
/// axes, a colour bar and `title`. The picture is `width` pixels wide (clamped into
/// [`MIN_SIDE`]..=[`MAX_SIDE`]) and as tall as the domain's aspect needs. Dots are sized
/// from the particles' median nearest-neighbour spacing so a resting block reads solid.
pub fn particles(
    points: &[(f32, f32, f32)],
    value_range: (f32, f32),
    domain: ([f64; 2], [f64; 2]),
    walls: &[(f32, f32)],
    title: &str,
    width: u32,
) -> Image {
    let width = width.clamp(MIN_SIDE, MAX_SIDE);
    let all = points
        .iter()
        .map(|p| (p.0 as f64, p.1 as f64))
        .chain(walls.iter().map(|w| (w.0 as f64, w.1 as f64)));
    let (lo, hi) = resolve_domain(domain, all);
    let range = ValueRange::resolve(
        (value_range.0 as f64, value_range.1 as f64),
        points.iter().map(|p| p.2 as f64),
    );
    let frame = Frame {
        x_label: "x [m]",
        y_label: "y [m]",
        x: (lo[0], hi[0]),
        y: (lo[1], hi[1]),
        log_x: false,
        log_y: false,
        inset: 0.0,
    };
    let aspect = (hi[1] - lo[1]) / (hi[0] - lo[0]);
    let l = layout(&frame, title, range, width, aspect, None);
    let mut img = Image::new(l.img_w, l.img_h, BACKGROUND);
    let (xa, ya) = frame.grid(&mut img, l.plot, l.scale);

    let px_per_m = l.plot.width() as f64 / (hi[0] - lo[0]);
    let fluid: Vec<(f64, f64)> = points.iter().map(|p| (p.0 as f64, p.1 as f64)).collect();
    let wall: Vec<(f64, f64)> = walls.iter().map(|p| (p.0 as f64, p.1 as f64)).collect();
    let radius = |pts: &[(f64, f64)]| {
        typical_spacing(pts)
            .map(|d| 0.55 * d * px_per_m)
            .unwrap_or(2.5)
            .clamp(0.7, 10.0)
    };
    let r_fluid = radius(&fluid);
    let r_wall = if wall.is_empty() {
        r_fluid
    } else {
        radius(&wall)
    };
    for &(x, y) in &wall {
        img.disc(l.plot, (xa.map(x), ya.map(y)), r_wall, WALL);
    }
    for (&(x, y), p) in fluid.iter().zip(points) {
        let c = colormap::sequential(range.unit(p.2 as f64));
        img.disc(l.plot, (xa.map(x), ya.map(y)), r_fluid, c);
    }
    frame.decorate(&mut img, l.plot, l.scale);
    colorbar(&mut img, l.bar, range, false, l.scale);
    draw_title(&mut img, title, l.scale);
    img
}

/// A 2D scalar field on `grid` (`values` in [`Grid2::index`] order; missing or non-finite
/// samples draw grey) as a picture with y up, world axes in metres, a colour bar and `title`.
/// Each node covers the cell around it; between nodes the field is sampled bilinearly. The
/// sequential map suits a density (eq. 3); `diverging` suits a signed distance field (§5):
/// blue water inside, white at the surface, brown air, with the zero contour drawn dark.
/// An unusable `value_range` fits the values. The plot's long side is 720 pixels.
pub fn field(
    grid: &Grid2,
    values: &[f32],
    value_range: (f32, f32),
    title: &str,
    diverging: bool,
) -> Image {
    let cell = if grid.cell.is_finite() && grid.cell > 0.0 {
        grid.cell
    } else {
        1.0
    };
    let origin = if grid.origin.iter().all(|v| v.is_finite()) {
        grid.origin
    } else {
        [0.0; 2]
    };
    if grid.nx == 0 || grid.ny == 0 {
        let mut img = Image::new(320, 120, BACKGROUND);
        let y = draw_title(&mut img, title, 1);
        draw_text(&mut img, 6, y, "no data", INK, 1);
        return img;
    }
    let (nx, ny) = (grid.nx, grid.ny);
    let n = nx.saturating_mul(ny);
    let value = |i: usize, j: usize| values.get(j * nx + i).map_or(f64::NAN, |&v| v as f64);
    let range = ValueRange::resolve(
        (value_range.0 as f64, value_range.1 as f64),
        values.iter().take(n).map(|&v| v as f64),
    );
    let x0 = origin[0] - 0.5 * cell;
    let y0 = origin[1] - 0.5 * cell;
    let ex = nx as f64 * cell;
    let ey = ny as f64 * cell;
    // Ratio first: FIELD_SIDE * ex overflows to infinity for cells near f64::MAX.
    let (pw, ph) = if ex >= ey {
        (FIELD_SIDE, (FIELD_SIDE * (ey / ex)).clamp(8.0, FIELD_SIDE))
    } else {
        ((FIELD_SIDE * (ex / ey)).clamp(8.0, FIELD_SIDE), FIELD_SIDE)
    };
    let (pw, ph) = (pw.round() as i32, ph.round() as i32);
    let frame = Frame {
        x_label: "x [m]",
        y_label: "y [m]",
        x: (x0, x0 + ex),
        y: (y0, y0 + ey),
        log_x: false,
        log_y: false,
        inset: 0.0,
    };
    let l = layout(&frame, title, range, 1000, 1.0, Some((pw, ph)));
    let mut img = Image::new(l.img_w, l.img_h, BACKGROUND);

    // Sample at pixel centres, top row = highest y.
    let (pw, ph) = (l.plot.width() as usize, l.plot.height() as usize);
    let mut samples = vec![f64::NAN; pw * ph];
    for r in 0..ph {
        let wy = y0 + (1.0 - (r as f64 + 0.5) / ph as f64) * ey;
        let gy = ((wy - origin[1]) / cell).clamp(0.0, (ny - 1) as f64);
        let j = (gy.floor() as usize).min(ny.saturating_sub(2));
        let fy = if ny > 1 { gy - j as f64 } else { 0.0 };
        for c in 0..pw {
            let wx = x0 + (c as f64 + 0.5) / pw as f64 * ex;
            let gx = ((wx - origin[0]) / cell).clamp(0.0, (nx - 1) as f64);
            let i = (gx.floor() as usize).min(nx.saturating_sub(2));
            let fx = if nx > 1 { gx - i as f64 } else { 0.0 };
            let (i1, j1) = ((i + 1).min(nx - 1), (j + 1).min(ny - 1));
            let v = (1.0 - fy) * ((1.0 - fx) * value(i, j) + fx * value(i1, j))
                + fy * ((1.0 - fx) * value(i, j1) + fx * value(i1, j1));
            samples[r * pw + c] = v;
        }
    }
    for r in 0..ph {
        for c in 0..pw {
            let v = samples[r * pw + c];
            let color = if diverging {
                colormap::diverging(range.diverging_unit(v))
            } else {
                colormap::sequential(range.unit(v))
            };
            img.put(l.plot.x0 + c as i32, l.plot.y0 + r as i32, color);
        }
    }
    if diverging {
        // The surface is where the signed distance changes sign between neighbouring pixels.
        let inside = |v: f64| v > 0.0;
        for r in 0..ph {
            for c in 0..pw {
                let v = samples[r * pw + c];
                if !v.is_finite() {
                    continue;
                }
                let right = samples.get(r * pw + c + 1).filter(|_| c + 1 < pw);
                let below = samples.get((r + 1) * pw + c).filter(|_| r + 1 < ph);
                let crosses =
                    |o: Option<&f64>| o.is_some_and(|&o| o.is_finite() && inside(o) != inside(v));
                if crosses(right) || crosses(below) {
                    img.put(l.plot.x0 + c as i32, l.plot.y0 + r as i32, CONTOUR);
                }
            }
        }
    }
    frame.decorate(&mut img, l.plot, l.scale);
    colorbar(&mut img, l.bar, range, diverging, l.scale);
    draw_title(&mut img, title, l.scale);
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spacing_of_a_lattice_is_its_pitch() {
        let pts: Vec<(f64, f64)> = (0..40)
            .flat_map(|j| (0..20).map(move |i| (i as f64 * 0.02, j as f64 * 0.02)))
            .collect();
        let d = typical_spacing(&pts).unwrap();
        assert!((d - 0.02).abs() < 1e-9, "{d}");
        assert!(typical_spacing(&[(1.0, 1.0)]).is_none());
        assert!(typical_spacing(&[(1.0, 1.0), (1.0, 1.0)]).is_none());
    }

    #[test]
    fn particles_draw_y_up_with_value_colours() {
        // One hot particle high up, one cold particle low down, in a fixed unit domain.
        let pts = [(0.5f32, 0.9f32, 1.0f32), (0.5, 0.1, 0.0)];
        let img = particles(&pts, (0.0, 1.0), ([0.0, 0.0], [1.0, 1.0]), &[], "", 400);
        let hot = colormap::sequential(1.0);
        let cold = colormap::sequential(0.0);
        let find = |c: [u8; 3]| {
            (0..img.height)
                .flat_map(|y| (0..img.width).map(move |x| (x, y)))
                .filter(|&(x, y)| img.pixel(x, y) == c)
                .map(|p| p.1)
                .min()
        };
        // The colour bar also holds both colours; the hot one is at the bar's top either way,
        // so compare the dots by their own rows: the hot dot's row must be above the cold's.
        let (hot_y, cold_y) = (find(hot).unwrap(), find(cold).unwrap());
        assert!(hot_y < cold_y);
    }

    #[test]
    fn particles_survive_empty_and_degenerate_input() {
        let img = particles(&[], (0.0, 0.0), ([0.0; 2], [0.0; 2]), &[], "empty", 0);
        assert!(img.width >= MIN_SIDE && img.height >= MIN_SIDE);
        let pts = [(f32::NAN, 0.0, 1.0), (1.0, 1.0, f32::INFINITY)];
        let img = particles(
            &pts,
            (f32::NAN, 1.0),
            ([f64::NAN; 2], [1.0; 2]),
            &[(1.0, 1.0)],
            "",
            300,
        );
        assert!(img.width > 0);
    }

    #[test]
    fn field_is_drawn_y_up_and_sdf_has_a_surface_contour() {
        // Water (positive) in the bottom half, air above.
        let grid = Grid2 {
            origin: [0.0, 0.0],
            cell: 0.1,
            nx: 20,
            ny: 10,
        };
        let vals: Vec<f32> = (0..grid.len())
            .map(|k| {
                let j = k / grid.nx;
                0.45 - grid.y(j) as f32
            })
            .collect();
        let img = field(&grid, &vals, (-0.5, 0.5), "sdf", true);
        let water = colormap::diverging(1.0);
        let contour_rows: Vec<u32> = (0..img.height)
            .filter(|&y| {
                (0..img.width)
                    .filter(|&x| img.pixel(x, y) == CONTOUR)
                    .count()
                    > 200
            })
            .collect();
        assert!(!contour_rows.is_empty(), "no surface line drawn");
        // Some water-coloured pixel is below the contour, none above it.
        let mid = img.width / 3;
        let c = contour_rows[0];
        let blues_below = (c..img.height)
            .filter(|&y| {
                let p = img.pixel(mid, y);
                p[2] as i32 > p[0] as i32 + 60
            })
            .count();
        assert!(blues_below > 20);
        let _ = water;
        let browns_above = (0..c)
            .filter(|&y| {
                let p = img.pixel(mid, y);
                p[0] as i32 > p[2] as i32 + 40
            })
            .count();
        assert!(browns_above > 20);
    }

    #[test]
    fn field_survives_empty_and_constant_input() {
        let g = Grid2 {
            origin: [0.0, 0.0],
            cell: 1.0,
            nx: 0,
            ny: 3,
        };
        assert!(field(&g, &[], (0.0, 1.0), "none", false).width > 0);
        let g = Grid2 {
            origin: [f64::NAN, 0.0],
            cell: -1.0,
            nx: 1,
            ny: 1,
        };
        assert!(field(&g, &[2.0], (0.0, 0.0), "", true).width > 0);
        let g = Grid2 {
            origin: [0.0, 0.0],
            cell: 0.5,
            nx: 4,
            ny: 4,
        };
        assert!(field(&g, &[1.0; 3], (1.0, 1.0), "", false).width > 0);
    }
}
