//! How well interpolating two members' signed distance fields reproduces a member simulated
//! between them (docs/study-interpolation.md): the ground truth the interpolation between
//! slices (docs/method.md §5) is judged against.
//!
//! For three members swept at equal steps, the outer two are blended at w = 1/2 and the
//! result compared, frame by frame, with the middle member's own field:
//! - the distance between the two water surfaces (zero contours, by marching squares),
//!   both ways: each contour segment's midpoint to the nearest segment of the other surface,
//!   weighted by the segment's length; mean and 95th percentile;
//! - the water area (samples with a positive distance, times the cell's area);
//! - the connected water pieces (4-connected samples in water).

use crate::field::sdf::{contour_segments, dist2_to_segment};
use crate::field::{Fields, Grid2};
use crate::mesh::stack::{self, Blend, SliceStack};
use crate::mesh::warp;
use rayon::prelude::*;

type Segment = [[f64; 2]; 2];

/// Distances, weighted by length, from `from`'s segments to the nearest of `to`'s. A surface
/// that the other lacks entirely is `far` away.
fn one_way(from: &[Segment], to: &[Segment], far: f64, out: &mut Vec<(f64, f64)>) {
    for s in from {
        let len = ((s[1][0] - s[0][0]).powi(2) + (s[1][1] - s[0][1]).powi(2)).sqrt();
        if len <= 0.0 {
            continue;
        }
        let mid = [(s[0][0] + s[1][0]) / 2.0, (s[0][1] + s[1][1]) / 2.0];
        let d = to
            .iter()
            .map(|t| dist2_to_segment(mid, t))
            .fold(f64::INFINITY, f64::min)
            .sqrt()
            .min(far);
        out.push((d, len));
    }
}

/// Length-weighted mean and 95th percentile of `(distance, length)` pairs; NaN when empty.
fn mean_p95(mut v: Vec<(f64, f64)>) -> (f64, f64) {
    let total: f64 = v.iter().map(|p| p.1).sum();
    if total <= 0.0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = v.iter().map(|p| p.0 * p.1).sum::<f64>() / total;
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut acc = 0.0;
    let mut p95 = v.last().map_or(f64::NAN, |p| p.0);
    for (d, l) in &v {
        acc += l;
        if acc >= 0.95 * total {
            p95 = *d;
            break;
        }
    }
    (mean, p95)
}

/// Samples in water (a positive distance) and their 4-connected pieces.
fn water(grid: &Grid2, phi: &[f32]) -> (usize, usize) {
    let (nx, ny) = (grid.nx, grid.ny);
    let wet: Vec<bool> = phi.iter().map(|&v| v > 0.0).collect();
    let mut seen = vec![false; wet.len()];
    let (mut pieces, mut stack) = (0, Vec::new());
    for start in 0..wet.len().min(nx * ny) {
        if !wet[start] || seen[start] {
            continue;
        }
        pieces += 1;
        seen[start] = true;
        stack.push(start);
        while let Some(k) = stack.pop() {
            let (i, j) = (k % nx, k / nx);
            let mut visit = |n: usize| {
                if wet[n] && !seen[n] {
                    seen[n] = true;
                    stack.push(n);
                }
            };
            if i > 0 {
                visit(k - 1);
            }
            if i + 1 < nx {
                visit(k + 1);
            }
            if j > 0 {
                visit(k - nx);
            }
            if j + 1 < ny {
                visit(k + nx);
            }
        }
    }
    (wet.iter().filter(|&&w| w).count(), pieces)
}

/// One frame's comparison of a field with the truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameError {
    /// Length-weighted mean distance between the surfaces, both ways (m).
    pub mean: f64,
    /// Its 95th percentile (m).
    pub p95: f64,
    /// Water area of the field over the truth's, minus 1.
    pub area_rel: f64,
    /// Connected water pieces of the field minus the truth's.
    pub pieces: i64,
}

/// Compares the field `phi` with the truth `truth` on `grid`; `far` caps a distance to a
/// surface the other field lacks (the narrow band's half width suits).
pub fn compare_frame(grid: &Grid2, phi: &[f32], truth: &[f32], far: f64) -> FrameError {
    compare_with(grid, phi, &Truth::of(grid, truth), far)
}

/// The truth's surface and water, found once for every field compared with it.
struct Truth {
    segments: Vec<Segment>,
    water: (usize, usize),
}

impl Truth {
    fn of(grid: &Grid2, truth: &[f32]) -> Truth {
        Truth {
            segments: contour_segments(grid, truth, 0.0),
            water: water(grid, truth),
        }
    }
}

fn compare_with(grid: &Grid2, phi: &[f32], truth: &Truth, far: f64) -> FrameError {
    let (a, b) = (contour_segments(grid, phi, 0.0), &truth.segments);
    let mut d = Vec::with_capacity(a.len() + b.len());
    one_way(&a, b, far, &mut d);
    one_way(b, &a, far, &mut d);
    let (mean, p95) = mean_p95(d);
    let ((wa, pa), (wb, pb)) = (water(grid, phi), truth.water);
    FrameError {
        mean,
        p95,
        area_rel: if wb > 0 {
            wa as f64 / wb as f64 - 1.0
        } else {
            f64::NAN
        },
        pieces: pa as i64 - pb as i64,
    }
}

/// The linear blend `(1 - w) φ_a + w φ_b` of two frames (the `mesh` stage's interpolation
/// between slices, docs/method.md §5).
pub fn blend(a: &[f32], b: &[f32], w: f64) -> Vec<f32> {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| ((1.0 - w) * x as f64 + w * y as f64) as f32)
        .collect()
}

/// The warped blend ([`crate::mesh::warp`], the `mesh` stage's `interpolation = "warp"`) of
/// two frames at w, registered afresh.
pub fn warped(grid: &Grid2, a: &[f32], b: &[f32], w: f64) -> Vec<f32> {
    let flow = warp::register(grid, a, b, &warp::WarpParams::default());
    let mut out = vec![0.0; grid.len()];
    warp::blend(grid, a, b, &flow, w, &mut out);
    out
}

/// The half-way field between `low` and `high` that passes through the members `inner`
/// (fractions in (0, 1) from `low`, increasing, with their frames), warped between each two
/// neighbours by `blend`: what the `mesh` stage's `through = "members"` makes half way
/// between two slices ([`crate::mesh::stack::through_planes`], the same code). Without
/// `inner` it is [`blend`]'s or [`warped`]'s blend at w = 1/2.
pub fn through_half(
    grid: &Grid2,
    low: &[f32],
    high: &[f32],
    inner: &[(f64, &[f32])],
    blend: Blend,
) -> Vec<f32> {
    let z = [0.0, 1.0];
    let stack = SliceStack {
        grid: *grid,
        z: &z,
        slices: vec![low, high],
        z_cells: 2,
    };
    let mut planes = stack::through_planes(
        &stack,
        &[inner.to_vec()],
        blend,
        &warp::WarpParams::default(),
        &crate::node::NoAux,
    );
    planes.swap_remove(1)
}

/// Number of values [`triple`] gives.
pub const TRIPLE_VALUES: usize = 18;

/// The errors of a triple, over every frame the three share, against the middle member: the
/// linear blend of the outer two at w = 1/2 (mean and 95th percentile distance, |area ratio
/// − 1|, |pieces difference|), the same four for the warped blend
/// ([`crate::mesh::warp`]), the nearer outer member itself (mean distance, |area ratio − 1|:
/// what choosing a neighbour without interpolating gives), the largest excess of the
/// warped mean distance over the linear one in any frame; then the same four for the field
/// that passes through the members `inner` between the outer two ([`through_half`]; the
/// middle member is not among them, so it is judged against a simulation it never saw), and
/// its largest excess over the linear blend in any frame; and the mean and 95th percentile
/// distance of the same field blended linearly between the members. Each value but the two
/// excesses is the mean over frames.
pub fn triple(
    low: &Fields,
    mid: &Fields,
    high: &Fields,
    inner: &[(f64, &Fields)],
) -> Option<[f64; TRIPLE_VALUES]> {
    let g = &mid.grid;
    if low.grid != *g || high.grid != *g || inner.iter().any(|(_, f)| f.grid != *g) {
        return None;
    }
    let frames = inner.iter().fold(
        low.frames().min(mid.frames()).min(high.frames()),
        |n, (_, f)| n.min(f.frames()),
    );
    if frames == 0 {
        return None;
    }
    let far = mid.data.iter().fold(0f32, |m, v| m.max(v.abs())) as f64;
    // Per frame, the means: linear, warped, nearest, through warped, through linear.
    let per_frame: Vec<[f64; 16]> = (0..frames)
        .into_par_iter()
        .map(|t| {
            let e = frame_errors(g, low.frame(t), mid.frame(t), high.frame(t), far);
            let inner: Vec<(f64, &[f32])> = inner.iter().map(|(w, f)| (*w, f.frame(t))).collect();
            let through = |blend: Blend| {
                let f = through_half(g, low.frame(t), high.frame(t), &inner, blend);
                compare_frame(g, &f, mid.frame(t), far)
            };
            let (th, tl) = (through(Blend::Warp), through(Blend::Linear));
            [
                e.linear.mean,
                e.linear.p95,
                e.linear.area_rel.abs(),
                e.linear.pieces.unsigned_abs() as f64,
                e.warp.mean,
                e.warp.p95,
                e.warp.area_rel.abs(),
                e.warp.pieces.unsigned_abs() as f64,
                e.nearest.mean,
                e.nearest.area_rel.abs(),
                th.mean,
                th.p95,
                th.area_rel.abs(),
                th.pieces.unsigned_abs() as f64,
                tl.mean,
                tl.p95,
            ]
        })
        .collect();
    let mean = |k: usize| {
        let v: Vec<f64> = per_frame
            .iter()
            .map(|f| f[k])
            .filter(|v| v.is_finite())
            .collect();
        match v.is_empty() {
            true => f64::NAN,
            false => v.iter().sum::<f64>() / v.len() as f64,
        }
    };
    let worst = |k: usize| {
        per_frame
            .iter()
            .map(|f| f[k] - f[0])
            .filter(|v| v.is_finite())
            .fold(f64::NAN, f64::max)
    };
    let mut out = [f64::NAN; TRIPLE_VALUES];
    for (k, o) in out.iter_mut().enumerate().take(10) {
        *o = mean(k);
    }
    out[10] = worst(4);
    for k in 0..4 {
        out[11 + k] = mean(10 + k);
    }
    out[15] = worst(10);
    out[16] = mean(14);
    out[17] = mean(15);
    Some(out)
}

/// One frame of a triple, each way of filling the middle against the middle member.
#[derive(Clone, Copy, Debug)]
pub struct TripleFrame {
    /// The linear blend at w = 1/2.
    pub linear: FrameError,
    /// The warped blend at w = 1/2.
    pub warp: FrameError,
    /// The nearer outer member itself.
    pub nearest: FrameError,
}

/// [`TripleFrame`] of one frame: `low`, `mid` and `high` are the three members' fields at it.
pub fn frame_errors(grid: &Grid2, low: &[f32], mid: &[f32], high: &[f32], far: f64) -> TripleFrame {
    let truth = Truth::of(grid, mid);
    let lin = compare_with(grid, &blend(low, high, 0.5), &truth, far);
    let wp = compare_with(grid, &warped(grid, low, high, 0.5), &truth, far);
    let lo = compare_with(grid, low, &truth, far);
    let hi = compare_with(grid, high, &truth, far);
    TripleFrame {
        linear: lin,
        warp: wp,
        nearest: if hi.mean < lo.mean { hi } else { lo },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A signed distance field of water below the line y = h (positive below), exact.
    fn level(grid: &Grid2, h: f64) -> Vec<f32> {
        let mut v = Vec::with_capacity(grid.len());
        for j in 0..grid.ny {
            for _ in 0..grid.nx {
                v.push((h - grid.y(j)) as f32);
            }
        }
        v
    }

    /// Water inside a disc (positive inside), exact.
    fn disc(grid: &Grid2, c: [f64; 2], r: f64) -> Vec<f32> {
        let mut v = Vec::with_capacity(grid.len());
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let d = ((grid.x(i) - c[0]).powi(2) + (grid.y(j) - c[1]).powi(2)).sqrt();
                v.push((r - d) as f32);
            }
        }
        v
    }

    fn grid() -> Grid2 {
        Grid2 {
            origin: [0.0, 0.0],
            cell: 0.01,
            nx: 101,
            ny: 61,
        }
    }

    /// One frame of still water at level `h`.
    fn still(g: &Grid2, h: f64) -> Fields {
        Fields {
            grid: *g,
            times: vec![0.0],
            data: level(g, h),
        }
    }

    /// Levels h(p) = 0.1 + 0.16 p², members at p = 0, 1/4, 1/2, 3/4, 1, the middle one
    /// judged: the outer two blended half way give 0.18 (0.04 from the middle's 0.14); through
    /// the members at 1/4 and 3/4, linearly, (0.11 + 0.19) / 2 = 0.15, 0.01 off; and the
    /// warped blend of levels is the linear one (a translation normal to a plane).
    #[test]
    fn the_field_through_the_members_between_is_judged_against_the_middle_one() {
        let g = grid();
        let h = |p: f64| 0.1 + 0.16 * p * p;
        let f: Vec<Fields> = [0.0, 0.25, 0.5, 0.75, 1.0]
            .iter()
            .map(|&p| still(&g, h(p)))
            .collect();
        let e = triple(&f[0], &f[2], &f[4], &[(0.25, &f[1]), (0.75, &f[3])]).unwrap();
        let near = |got: f64, want: f64| (got - want).abs() < 2e-4;
        assert!(near(e[0], 0.04) && near(e[1], 0.04), "linear {e:?}");
        assert!(
            near(e[16], 0.01) && near(e[17], 0.01),
            "through, linear {e:?}"
        );
        assert!(
            near(e[11], 0.01) && near(e[12], 0.01),
            "through, warped {e:?}"
        );
        // 15 rows of water (y = 0 … 0.14 below 0.15) against 14 (y < 0.14), one piece each.
        assert!((e[13] - 1.0 / 14.0).abs() < 1e-9 && e[14] == 0.0, "{e:?}");
        // With no member between, the field through them is the warped blend.
        let plain = triple(&f[0], &f[2], &f[4], &[]).unwrap();
        assert_eq!(plain[11..15], plain[4..8]);
    }

    #[test]
    fn levels_a_known_distance_apart_measure_that_distance() {
        let g = grid();
        let e = compare_frame(&g, &level(&g, 0.203), &level(&g, 0.2), 1.0);
        assert!((e.mean - 0.003).abs() < 1e-6, "{e:?}");
        assert!((e.p95 - 0.003).abs() < 1e-6, "{e:?}");
        // 21 rows of water (y = 0 to 0.2) against 21: the same samples.
        assert_eq!(e.pieces, 0);
        let same = compare_frame(&g, &level(&g, 0.2), &level(&g, 0.2), 1.0);
        assert!(same.mean < 1e-9 && same.area_rel == 0.0, "{same:?}");
    }

    #[test]
    fn a_blend_of_two_levels_is_the_level_between_them() {
        // Linear blending is exact for a translation normal to a plane: the case where the
        // paper's interpolation has nothing to get wrong.
        let g = grid();
        let b = blend(&level(&g, 0.15), &level(&g, 0.25), 0.5);
        let e = compare_frame(&g, &b, &level(&g, 0.2), 1.0);
        assert!(e.mean < 1e-6, "{e:?}");
    }

    #[test]
    fn a_blend_of_two_drops_apart_is_not_the_drop_between_them() {
        // Two drops 0.4 m apart, blended half way: the linear blend's zero set is where
        // r - |p - a| + r - |p - b| = 0, two shrunken lobes or nothing, never the drop at
        // the midpoint. The cross-fade the interpolation issue describes.
        let g = grid();
        let (a, m, b) = (
            disc(&g, [0.3, 0.3], 0.1),
            disc(&g, [0.5, 0.3], 0.1),
            disc(&g, [0.7, 0.3], 0.1),
        );
        let e = compare_frame(&g, &blend(&a, &b, 0.5), &m, 0.2);
        assert!(e.mean > 0.05, "{e:?}");
        assert!(e.area_rel < -0.9, "the water vanishes: {e:?}");
        // A drop moved by d = 1 cm: a point at angle θ on one circle lies |d cos θ| from the
        // other (to first order in d/r), so the mean is 2d/π and the largest d.
        let near = compare_frame(&g, &disc(&g, [0.51, 0.3], 0.1), &m, 0.2);
        let d = 0.01;
        assert!(
            (near.mean - 2.0 * d / std::f64::consts::PI).abs() < 2e-4,
            "{near:?}"
        );
        assert!(near.p95 > 0.9 * d && near.p95 <= 1.01 * d, "{near:?}");
        // Two drops against one: one piece more.
        let two: Vec<f32> = a.iter().zip(&b).map(|(x, y)| x.max(*y)).collect();
        assert_eq!(compare_frame(&g, &two, &m, 0.2).pieces, 1);
    }
}
