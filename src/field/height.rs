//! Water surface height per grid column: `h(a, t)` of docs/method.md §3, the input of eq. 4.
//!
//! The surface is the iso contour of the normalised density `V` (eq. 3). In each column the
//! height is the **highest** iso crossing, so that overturning water (a plunging jet over air)
//! counts at the height of its top, and a splash above the grid counts at the grid top.

use crate::field::Grid2;

/// `h(a)` for every column `a` of one density frame (`frame` in [`Grid2::index`] order), in
/// world units (metres):
/// - the highest `y` where `V` falls from `>= iso` (below) to `< iso` (above), placed by
///   linear interpolation between the two samples (sub-cell);
/// - the grid top `y` when the top sample itself is `>= iso`;
/// - the grid bottom `y` when the column holds no sample `>= iso` (no water).
///
/// NaN samples count as air. Samples missing from a too short `frame` count as air too; an
/// empty grid gives no column.
pub fn column_heights(grid: &Grid2, frame: &[f32], iso: f64) -> Vec<f32> {
    let (nx, ny) = (grid.nx, grid.ny);
    let mut heights = vec![grid.origin[1] as f32; nx];
    if nx == 0 || ny == 0 {
        return heights;
    }
    // Rows are scanned from the top down, all columns at once, so memory is read in order;
    // a column is done at its first (highest) water sample.
    let row = |j: usize| -> &[f32] { frame.get(j * nx..(j + 1) * nx).unwrap_or(&[]) };
    let value = |r: &[f32], i: usize| -> f64 {
        let v = r.get(i).copied().unwrap_or(0.0) as f64;
        if v.is_nan() { f64::NEG_INFINITY } else { v }
    };
    let top = ny - 1;
    let mut done = vec![false; nx];
    let mut left = nx;
    let top_row = row(top);
    for i in 0..nx {
        if value(top_row, i) >= iso {
            heights[i] = grid.y(top) as f32;
            done[i] = true;
            left -= 1;
        }
    }
    for j in (0..top).rev() {
        if left == 0 {
            break;
        }
        let (here, up) = (row(j), row(j + 1));
        for i in 0..nx {
            if done[i] {
                continue;
            }
            let below = value(here, i);
            if below >= iso {
                // below >= iso > above: the crossing lies between this sample and the (air)
                // sample above it, t in [0, 1).
                let above = value(up, i);
                let t = if above.is_finite() {
                    (below - iso) / (below - above)
                } else {
                    0.0
                };
                let t = if t.is_finite() {
                    t.clamp(0.0, 1.0)
                } else {
                    0.0
                };
                heights[i] = (grid.y(j) + t * grid.cell) as f32;
                done[i] = true;
                left -= 1;
            }
        }
    }
    heights
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::grid::testing::block;
    use crate::field::grid::{GridParams, density, tank_grid};
    use proptest::prelude::*;

    proptest! {
        /// On random fields: every sample above the height is air, the sample just below the
        /// height is water, and the height is the grid top exactly when the top sample is water
        /// (the grid bottom when the column has no water at all).
        #[test]
        fn height_is_the_highest_crossing(
            values in proptest::collection::vec(0.0f32..1.2, 5 * 7),
            iso in 0.2f64..0.9,
        ) {
            let g = grid(5, 7);
            let h = column_heights(&g, &values, iso);
            for i in 0..g.nx {
                let col: Vec<f64> = (0..g.ny).map(|j| values[g.index(i, j)] as f64).collect();
                let hi = h[i] as f64;
                let wet: Vec<usize> = (0..g.ny).filter(|&j| col[j] >= iso).collect();
                match wet.last() {
                    None => prop_assert_eq!(h[i], g.y(0) as f32),
                    Some(&j) if j == g.ny - 1 => prop_assert_eq!(h[i], g.y(j) as f32),
                    Some(&j) => {
                        // The crossing lies in [y(j), y(j + 1)), everything above is air.
                        prop_assert!(hi >= g.y(j) - 1e-6 && hi < g.y(j + 1) + 1e-6, "{} {}", hi, j);
                        let t = (hi - g.y(j)) / g.cell;
                        let lerp = col[j] + t * (col[j + 1] - col[j]);
                        prop_assert!((lerp - iso).abs() < 1e-4, "{} {}", lerp, iso);
                    }
                }
            }
        }
    }

    fn grid(nx: usize, ny: usize) -> Grid2 {
        Grid2 {
            origin: [0.5, -1.0],
            cell: 0.1,
            nx,
            ny,
        }
    }

    /// A field linear in y crosses the iso level at an exactly known height.
    #[test]
    fn linear_field_gives_the_exact_crossing() {
        let g = grid(3, 10);
        // V = 1 - (y - y0) / 0.5: the 0.5 crossing is 0.25 above the bottom.
        let frame: Vec<f32> = (0..g.len())
            .map(|k| (1.0 - (g.y(k / g.nx) - g.origin[1]) / 0.5) as f32)
            .collect();
        for h in column_heights(&g, &frame, 0.5) {
            assert!((h as f64 - (-1.0 + 0.25)).abs() < 1e-6, "{h}");
        }
    }

    /// Column 0: water, air, water (overturning): the higher crossing wins. Column 1: top
    /// sample wet → grid top. Column 2: dry → grid bottom. Column 3: NaN counts as air.
    #[test]
    fn highest_crossing_top_and_dry_columns() {
        let g = grid(4, 6);
        let col0 = [1.0, 1.0, 0.0, 0.0, 1.0, 0.0];
        let col1 = [1.0, 0.0, 0.0, 0.0, 0.0, 0.8];
        let col2 = [0.0; 6];
        let col3 = [1.0, f32::NAN, 0.0, 0.0, 0.0, 0.0];
        let mut frame = vec![0.0f32; g.len()];
        for j in 0..6 {
            frame[g.index(0, j)] = col0[j];
            frame[g.index(1, j)] = col1[j];
            frame[g.index(2, j)] = col2[j];
            frame[g.index(3, j)] = col3[j];
        }
        let h = column_heights(&g, &frame, 0.5);
        let close = |a: f32, b: f64| (a as f64 - b).abs() < 1e-6;
        assert!(close(h[0], g.y(4) + 0.05), "{h:?}");
        assert!(close(h[1], g.y(5)), "{h:?}");
        assert!(close(h[2], g.y(0)), "{h:?}");
        assert!(close(h[3], g.y(0)), "{h:?}");
        // A short frame: missing samples are air.
        assert_eq!(column_heights(&g, &[], 0.5), vec![g.y(0) as f32; 4]);
    }

    /// Water at the grid border: a block against the left wall reaches the same height in
    /// the wall column as inside (wall mirroring in the density), and a block taller than
    /// the grid has the grid top as its height.
    #[test]
    fn water_at_the_border() {
        let l0 = 0.01;
        let p = GridParams::default();
        let g = tank_grid([0.3, 0.2], l0, &p);
        let (x, y) = block(0.0, 0.0, 10, 8, l0);
        let h = column_heights(&g, &density(&g, &x, &y, l0, &p), p.iso);
        assert!((h[0] - h[4]).abs() < 0.01 * l0 as f32, "{} {}", h[0], h[4]);
        assert!((h[0] as f64 - 8.0 * l0).abs() < 0.15 * l0, "{}", h[0]);
        let (x, y) = block(0.1, 0.0, 10, 30, l0);
        let h = column_heights(&g, &density(&g, &x, &y, l0, &p), p.iso);
        assert_eq!(h[15], g.y(g.ny - 1) as f32);
        assert_eq!(h[0], 0.0);
    }

    /// A lattice block whose top particle row is at y_top: the iso-0.5 contour sits about
    /// l0/2 above it (0.44–0.50 l0 for r_e = 2.1 l0 with the exact lattice sum, the lower value
    /// between particle columns). Linear interpolation between samples adds to that: measured
    /// worst deviations from y_top + l0/2 are 0.06, 0.07, 0.11 l0 at cells 0.25, 0.6, 1 l0 and
    /// 1.08 l0 = 0.27 cell at the coarse cell of 4 l0. Tolerances: 0.15 l0, and 0.3 cell.
    #[test]
    fn block_height_is_half_a_spacing_above_the_top_row() {
        let l0 = 0.01;
        let rows = 15;
        let (x, y) = block(0.05, 0.0, 30, rows, l0);
        let top_row = (rows as f64 - 0.5) * l0;
        for (cell, tol) in [
            (0.25, 0.15 * l0),
            (0.6, 0.15 * l0),
            (1.0, 0.15 * l0),
            (4.0, 1.2 * l0),
        ] {
            let p = GridParams {
                cell,
                ..GridParams::default()
            };
            let g = tank_grid([0.4, 0.3], l0, &p);
            let v = density(&g, &x, &y, l0, &p);
            let h = column_heights(&g, &v, p.iso);
            let mut checked = 0;
            for i in 0..g.nx {
                let xi = g.x(i);
                if xi > 0.05 + 2.0 * p.radius * l0 && xi < 0.35 - 2.0 * p.radius * l0 {
                    let above = h[i] as f64 - top_row;
                    assert!(
                        (above - 0.5 * l0).abs() <= tol,
                        "cell {cell} column {i}: {above}"
                    );
                    checked += 1;
                }
                if xi > 0.35 + p.radius * l0 + 0.5 * l0 {
                    assert_eq!(h[i], 0.0, "dry column {i}");
                }
            }
            assert!(checked >= 5, "cell {cell}");
        }
    }
}
