//! Signed distance fields of the water surface (docs/method.md §5): the per-slice fields that are
//! linearly interpolated between slices and meshed with marching cubes.
//!
//! The surface is the iso contour of the normalised density `V` (eq. 3), reconstructed by
//! marching squares with linear interpolation along cell edges, so it is sub-cell accurate.
//! Each sample gets the exact Euclidean distance to the nearest contour segment, with the sign
//! of `V - iso`: positive in water (`V >= iso`), negative in air.
//!
//! # Narrow band
//! Distances are exact up to `band` cells from the contour and clamped to `±band · cell`
//! beyond: every segment is scattered into the samples of its bounding box grown by the band,
//! so the cost grows with the surface length, not the grid area. A frame without water is
//! `-band · cell` everywhere, a frame all water `+band · cell`.
//!
//! # Grid border
//! The grid border is not a surface: water touching the border is not closed there, a border
//! sample in water is as positive as its distance to the real (interpolated) contour makes it.
//! Where the border is physical (the tank walls and floor) this is what the interpolation
//! between slices wants; a renderer that needs closed volumes closes them itself.
//!
//! # Saddles
//! A cell whose diagonal corners are both in water and both in air is resolved by the mean of
//! its four corners (the bilinear centre value): if the centre is water the two water corners
//! are joined, otherwise the two air corners are.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::field::{Fields, Grid2};
use crate::params::{Invalid, check_range};

/// Parameters of the signed distance conversion. TOML schema, every key optional.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SdfParams {
    /// Half width of the narrow band in grid cells: distances are exact up to `band` cells
    /// from the surface and clamped to `±band · cell` beyond. Default 4; valid range [1, 64].
    pub band: f64,
}

impl Default for SdfParams {
    fn default() -> Self {
        SdfParams { band: 4.0 }
    }
}

impl SdfParams {
    /// Checks the range documented on [`SdfParams::band`].
    pub fn validate(&self) -> Result<(), Invalid> {
        check_range("band", self.band, 1.0, 64.0)
    }
}

/// A straight piece of the iso contour, in world coordinates.
type Segment = [[f64; 2]; 2];

/// The marching-squares segments of the iso contour of one frame, cell by cell in
/// [`Grid2::index`] order of their lower-left corner.
pub fn contour_segments(grid: &Grid2, frame: &[f32], iso: f64) -> Vec<[[f64; 2]; 2]> {
    let mut segments = Vec::new();
    if grid.nx < 2 || grid.ny < 2 {
        return segments;
    }
    let value = |i: usize, j: usize| -> f64 {
        let v = frame.get(grid.index(i, j)).copied().unwrap_or(0.0) as f64;
        if v.is_nan() { f64::NEG_INFINITY } else { v }
    };
    let c = grid.cell;
    for j in 0..grid.ny - 1 {
        for i in 0..grid.nx - 1 {
            // Corners counter-clockwise from the lower left: 00, 10, 11, 01.
            let v = [
                value(i, j),
                value(i + 1, j),
                value(i + 1, j + 1),
                value(i, j + 1),
            ];
            let wet = v.map(|a| a >= iso);
            if wet.iter().all(|&w| w) || wet.iter().all(|&w| !w) {
                continue;
            }
            let (x0, y0) = (grid.x(i), grid.y(j));
            let corner = |k: usize| -> [f64; 2] {
                match k {
                    0 => [x0, y0],
                    1 => [x0 + c, y0],
                    2 => [x0 + c, y0 + c],
                    _ => [x0, y0 + c],
                }
            };
            // Crossing on edge e, which joins corner e to corner e + 1 (mod 4).
            let crossing = |e: usize| -> Option<[f64; 2]> {
                let (a, b) = (e, (e + 1) % 4);
                if wet[a] == wet[b] {
                    return None;
                }
                // One side is >= iso > the other, so the denominator is not zero; an infinite
                // (NaN-turned-air) corner puts the crossing at the finite corner.
                let t = (iso - v[a]) / (v[b] - v[a]);
                let t = if t.is_finite() {
                    t.clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let t = if v[a].is_finite() { t } else { 1.0 };
                let (pa, pb) = (corner(a), corner(b));
                Some([pa[0] + t * (pb[0] - pa[0]), pa[1] + t * (pb[1] - pa[1])])
            };
            let cross: [Option<[f64; 2]>; 4] = [crossing(0), crossing(1), crossing(2), crossing(3)];
            let count = cross.iter().filter(|p| p.is_some()).count();
            if count == 2 {
                let mut it = cross.iter().flatten();
                if let (Some(&a), Some(&b)) = (it.next(), it.next()) {
                    segments.push([a, b]);
                }
            } else if count == 4 {
                // Saddle: cut off the two corners whose state differs from the centre's.
                // Corner k touches edges k - 1 and k.
                let centre = v.iter().sum::<f64>() / 4.0;
                let centre_wet = centre >= iso;
                for k in 0..4 {
                    if wet[k] != centre_wet
                        && let (Some(a), Some(b)) = (cross[(k + 3) % 4], cross[k])
                    {
                        segments.push([a, b]);
                    }
                }
            }
        }
    }
    segments
}

/// Squared distance from point `p` to segment `s`.
pub fn dist2_to_segment(p: [f64; 2], s: &Segment) -> f64 {
    let [a, b] = *s;
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let (px, py) = (p[0] - a[0], p[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        ((px * dx + py * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (ex, ey) = (px - t * dx, py - t * dy);
    ex * ex + ey * ey
}

/// One frame's signed distance into `out`, using `best` as f64 scratch.
fn signed_distance_into(
    grid: &Grid2,
    frame: &[f32],
    iso: f64,
    band_cells: f64,
    best: &mut Vec<f64>,
    out: &mut [f32],
) {
    let band_cells = if band_cells.is_nan() {
        0.0
    } else {
        band_cells.max(0.0)
    };
    let c = grid.cell;
    let band = band_cells * c;
    let segments = contour_segments(grid, frame, iso);
    best.clear();
    best.resize(grid.len(), band * band);
    let [ox, oy] = grid.origin;
    let range = |lo: f64, hi: f64, origin: f64, n: usize| -> (usize, usize) {
        // Saturating float-to-int casts keep an infinite band inside the grid.
        let a = ((lo - band - origin) / c).floor().max(0.0) as usize;
        let b = ((hi + band - origin) / c)
            .ceil()
            .min(n as f64 - 1.0)
            .max(0.0) as usize;
        (a, b)
    };
    for s in &segments {
        let (i0, i1) = range(s[0][0].min(s[1][0]), s[0][0].max(s[1][0]), ox, grid.nx);
        let (j0, j1) = range(s[0][1].min(s[1][1]), s[0][1].max(s[1][1]), oy, grid.ny);
        for j in j0..=j1 {
            let y = grid.y(j);
            let row = &mut best[j * grid.nx..(j + 1) * grid.nx];
            for i in i0..=i1 {
                let d2 = dist2_to_segment([grid.x(i), y], s);
                if d2 < row[i] {
                    row[i] = d2;
                }
            }
        }
    }
    for (k, o) in out.iter_mut().enumerate() {
        let v = frame.get(k).copied().unwrap_or(0.0) as f64;
        let d = best[k].sqrt().min(band);
        // NaN is air, as in the contour.
        *o = if v >= iso { d as f32 } else { -d as f32 };
    }
}

/// The signed distance (metres) from every sample of one density frame to its iso contour:
/// positive in water (`V >= iso`), negative in air, exact (to the marching-squares contour)
/// within `band_cells` cells and clamped to `±band_cells · cell` beyond. See the module docs
/// for the border and saddle rules. A negative or NaN band counts as 0; a short `frame` is
/// padded with air.
pub fn signed_distance(grid: &Grid2, frame: &[f32], iso: f64, band_cells: f64) -> Vec<f32> {
    let mut out = vec![0.0f32; grid.len()];
    signed_distance_into(grid, frame, iso, band_cells, &mut Vec::new(), &mut out);
    out
}

/// [`signed_distance`] of every frame of `density`, in parallel over frames (each frame
/// serial, so bit-identical for any thread count). Grid and times are kept.
pub fn sdf_frames(density: &Fields, iso: f64, params: &SdfParams) -> Fields {
    let n = density.grid.len();
    let frames = density.frames();
    let mut data = vec![0.0f32; n * frames];
    if n > 0 {
        data.par_chunks_mut(n)
            .enumerate()
            .for_each_init(Vec::new, |best, (t, out)| {
                let frame = density.data.get(t * n..(t + 1) * n).unwrap_or(&[]);
                signed_distance_into(&density.grid, frame, iso, params.band, best, out);
            });
    }
    Fields {
        grid: density.grid,
        times: density.times.clone(),
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(nx: usize, ny: usize) -> Grid2 {
        Grid2 {
            origin: [-0.3, 0.2],
            cell: 0.01,
            nx,
            ny,
        }
    }

    /// V = smooth step across a circle: 0.5 exactly on the circle of radius `r0`.
    fn disk(g: &Grid2, cx: f64, cy: f64, r0: f64, width: f64) -> Vec<f32> {
        let mut v = vec![0.0f32; g.len()];
        for j in 0..g.ny {
            for i in 0..g.nx {
                let r = (g.x(i) - cx).hypot(g.y(j) - cy);
                v[g.index(i, j)] = (0.5 - 0.5 * ((r - r0) / width).tanh()) as f32;
            }
        }
        v
    }

    /// Disk of radius 15.3 cells, smooth step 2 cells wide: error against the analytic
    /// distance (clamped to the band) below 0.1 cell everywhere, sign right everywhere, and
    /// the zero crossings of the SDF along grid edges within 0.1 cell of the circle.
    #[test]
    fn disk_distance_is_sub_cell_accurate() {
        let g = grid(60, 50);
        let (cx, cy, r0) = (g.x(0) + 0.283, g.y(0) + 0.247, 0.153);
        let v = disk(&g, cx, cy, r0, 0.02);
        let band = 4.0;
        let d = signed_distance(&g, &v, 0.5, band);
        let lim = band * g.cell;
        let mut in_band = 0;
        for j in 0..g.ny {
            for i in 0..g.nx {
                let k = g.index(i, j);
                let exact = r0 - (g.x(i) - cx).hypot(g.y(j) - cy);
                let err = (d[k] as f64 - exact.clamp(-lim, lim)).abs();
                assert!(err < 0.1 * g.cell, "({i},{j}): {} vs {exact}", d[k]);
                assert_eq!(d[k] >= 0.0, v[k] >= 0.5, "sign at ({i},{j})");
                if exact.abs() > 0.1 * g.cell {
                    assert_eq!(d[k] > 0.0, exact > 0.0, "analytic sign at ({i},{j})");
                }
                in_band += (exact.abs() < lim) as usize;
                if i + 1 < g.nx {
                    let (a, b) = (d[k] as f64, d[g.index(i + 1, j)] as f64);
                    if (a >= 0.0) != (b >= 0.0) {
                        let x = g.x(i) + a / (a - b) * g.cell;
                        let r = (x - cx).hypot(g.y(j) - cy);
                        assert!((r - r0).abs() < 0.1 * g.cell, "zero at ({x}): r {r}");
                    }
                }
            }
        }
        assert!(in_band > 300, "{in_band}");
    }

    #[test]
    fn no_water_all_water_and_empty_grids() {
        let g = grid(8, 6);
        let band = 3.0;
        let lim = (band * g.cell) as f32;
        assert_eq!(
            signed_distance(&g, &vec![0.0; g.len()], 0.5, band),
            vec![-lim; g.len()]
        );
        assert_eq!(
            signed_distance(&g, &vec![1.0; g.len()], 0.5, band),
            vec![lim; g.len()]
        );
        // Short frame: air.
        assert_eq!(signed_distance(&g, &[], 0.5, band), vec![-lim; g.len()]);
        assert!(signed_distance(&grid(0, 0), &[], 0.5, band).is_empty());
        // One row: no cell, no contour, but signs still right.
        let row = grid(4, 1);
        let d = signed_distance(&row, &[1.0, 0.0, 1.0, 0.0], 0.5, band);
        assert_eq!(d, vec![lim, -lim, lim, -lim]);
    }

    /// Water filling the left part of the grid up to the border: the border is not a surface,
    /// so the border column is as positive as its distance to the real contour (a vertical
    /// line 0.35 cells right of column 5), and a sample exactly at iso is at distance 0.
    #[test]
    fn water_at_the_border_is_not_closed() {
        let g = grid(20, 10);
        let mut v = vec![0.0f32; g.len()];
        for j in 0..g.ny {
            for i in 0..g.nx {
                // Linear ramp across x = 5.35 cells.
                v[g.index(i, j)] = (0.5 - (i as f64 - 5.35) * 0.25).clamp(0.0, 1.0) as f32;
            }
        }
        let d = signed_distance(&g, &v, 0.5, 8.0);
        for j in 0..g.ny {
            for i in 0..g.nx {
                let exact = (5.35 - i as f64) * g.cell;
                let exact = exact.clamp(-8.0 * g.cell, 8.0 * g.cell);
                assert!((d[g.index(i, j)] as f64 - exact).abs() < 1e-6, "({i},{j})");
            }
        }
        let mut v = vec![0.0f32; g.len()];
        v[g.index(3, 3)] = 0.5;
        let d = signed_distance(&g, &v, 0.5, 4.0);
        assert_eq!(d[g.index(3, 3)], 0.0);
        assert!(d[g.index(4, 3)] < 0.0 && (d[g.index(4, 3)] + g.cell as f32).abs() < 1e-6);
    }

    /// Saddle cells: both diagonals' resolutions give a consistent contour (two segments).
    #[test]
    fn saddles_give_two_segments() {
        let g = grid(2, 2);
        for (frame, centre_wet) in [([0.9, 0.0, 0.0, 0.9], false), ([1.0, 0.2, 0.2, 1.0], true)] {
            // Index order: (0,0), (1,0), (0,1), (1,1): wet corners 00 and 11.
            let s = contour_segments(&g, &frame, 0.5);
            assert_eq!(s.len(), 2, "{centre_wet}");
            let d = signed_distance(&g, &frame, 0.5, 4.0);
            assert!(d[0] > 0.0 && d[3] > 0.0 && d[1] < 0.0 && d[2] < 0.0);
        }
    }

    #[test]
    fn frames_keep_grid_and_times_and_agree_with_single_frames() {
        let g = grid(30, 20);
        let a = disk(&g, -0.2, 0.3, 0.05, 0.01);
        let b = disk(&g, -0.1, 0.35, 0.08, 0.01);
        let density = Fields {
            grid: g,
            times: vec![0.0, 0.5, 1.0],
            data: [a.clone(), b.clone(), vec![0.0; g.len()]].concat(),
        };
        let p = SdfParams::default();
        let run = |threads| crate::testing::on_threads(threads, || sdf_frames(&density, 0.5, &p));
        let (one, two) = (run(1), run(2));
        assert_eq!(one, two);
        assert_eq!(one.grid, g);
        assert_eq!(one.times, density.times);
        assert_eq!(one.frame(0), signed_distance(&g, &a, 0.5, 4.0).as_slice());
        assert_eq!(one.frame(1), signed_distance(&g, &b, 0.5, 4.0).as_slice());
        assert!(one.frame(2).iter().all(|&d| d == -(4.0 * g.cell) as f32));
    }

    #[test]
    fn band_validation() {
        assert_eq!(SdfParams::default().validate(), Ok(()));
        assert_eq!(SdfParams { band: 0.5 }.validate().unwrap_err().path, "band");
        assert!(toml::from_str::<SdfParams>("width = 3").is_err());
    }
}
