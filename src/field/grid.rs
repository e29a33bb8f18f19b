//! Particles to grid: the normalised MPS particle number density of eq. 3 (docs/method.md §2).
//!
//! Every member of a database is splatted onto the same [`Grid2`] (see [`tank_grid`]), whatever
//! its particle count, so members can be compared sample by sample (eq. 5).
//!
//! # The weight and its clamp
//! Eq. 3 sums the MPS weight `W(r) = r_e / r - 1` for `r < r_e` (Koshizuka & Oka 1996). `W` is
//! singular at `r = 0`, and a grid sample can sit exactly on a particle (for instance on the
//! initial lattice), so the distance is clamped from below: `W(r) = r_e / max(r, r_min) - 1` with
//! `r_min =` [`CLAMP_FRACTION`]` · l0 = 0.35 l0`. The fraction is not arbitrary: with it, the
//! value of the sum at a lattice site equals the mean of the sum over the lattice cell (for the
//! default `r_e = 2.1 l0` to 0.1 %, for `r_e` in `[1.2, 4] l0` to 2.5 %), so after normalisation
//! the density is 1 on average inside water *and* at the particles. Over a lattice cell it then
//! ranges over about `[0.91, 1.07]` (guarded by the test `lattice_block_interior_is_one`).
//!
//! # Normalisation
//! `V = Σ W / n0`, where `n0` ([`lattice_n0`]) is the clamped weight summed over the square
//! lattice of spacing `l0` around one particle, **including** its own (clamped) self term: it
//! is exactly the raw sum at a lattice site in the interior of a lattice block. Because it is
//! also the cell mean, the half-plane argument puts the iso-0.5 contour of a block of water
//! about `l0 / 2` above its top particle row (0.44–0.50 l0 for the default radius), which is
//! where the block's volume ends; iso 0.5 separates water from air at any grid resolution.
//!
//! # Walls and floor
//! The grid of [`tank_grid`] is the tank: its left and right columns are the tank walls and
//! its bottom row the floor. Water particles alone would leave the density about 0.5 there
//! (half the neighbourhood is missing; MPS itself puts wall particles there), which is right
//! at the iso level and would make heights in the wall columns and the distance field along
//! the floor erratic. So every particle within `r_e` of a wall or the floor (and inside the
//! tank) is mirrored across it (and across both near a corner), like ghost wall particles:
//! `V ≈ 1` in water right up to the walls and floor. The top of the grid is open, and
//! particles outside the walls are not mirrored (test `water_at_the_walls_and_floor`).
//! When the tank length is not a multiple of the cell the right mirror is the last column,
//! less than one cell short of the wall.
//!
//! # Algorithm
//! Each particle is scattered into the samples within `r_e` of it (a box of
//! `(2 r_e / cell + 1)²` samples), accumulating in f64 in particle order, so one frame is
//! deterministic; frames are independent and run in parallel ([`density_frames`]).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::field::{Fields, Grid2};
use crate::params::{Invalid, check_range};

/// Lower clamp of the particle distance in the weight, as a fraction of the particle spacing
/// `l0`: `W(r) = r_e / max(r, CLAMP_FRACTION · l0) - 1` (see the module docs for why 0.35).
pub const CLAMP_FRACTION: f64 = 0.35;

/// Parameters of the particles-to-grid conversion (eq. 3). TOML schema, every key optional.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct GridParams {
    /// Grid cell size (distance between neighbouring samples) in units of the particle spacing
    /// `l0`. Default 1.0; valid range [0.05, 20].
    pub cell: f64,
    /// MPS influence radius `r_e` of eq. 3 in units of `l0`. Default 2.1; valid range [1, 10].
    pub radius: f64,
    /// Iso level of the normalised density that separates water (above) from air (below).
    /// Dimensionless; default 0.5; valid range [0.01, 0.99].
    pub iso: f64,
}

impl Default for GridParams {
    fn default() -> Self {
        GridParams {
            cell: 1.0,
            radius: 2.1,
            iso: 0.5,
        }
    }
}

impl GridParams {
    /// Checks the ranges documented on each field.
    pub fn validate(&self) -> Result<(), Invalid> {
        check_range("cell", self.cell, 0.05, 20.0)?;
        check_range("radius", self.radius, 1.0, 10.0)?;
        check_range("iso", self.iso, 0.01, 0.99)?;
        Ok(())
    }
}

/// The grid shared by all members of a tank of size `tank = [length, height]` (metres) with
/// particle spacing `l0` (metres): origin at the tank's lower-left corner `(0, 0)`, cell
/// `params.cell · l0`, and as many samples as fit inside `[0, length] × [0, height]` (never
/// more: when the length is not a multiple of the cell, the last column lies less than one
/// cell short of the wall). A rounding tolerance of 1e-9 cells keeps e.g. 1.6 / 0.01 at 161
/// columns.
///
/// The grid depends only on the scene and the parameters, never on the particles, which is
/// what makes members with different particle counts line up. Parameters are assumed
/// validated; a non-finite or non-positive cell or tank size gives one sample along that axis.
pub fn tank_grid(tank: [f64; 2], l0: f64, params: &GridParams) -> Grid2 {
    let cell = params.cell * l0;
    let samples = |len: f64| -> usize {
        if !(cell.is_finite() && cell > 0.0 && len.is_finite() && len > 0.0) {
            return 1;
        }
        // Float-to-int `as` saturates, so an absurd ratio cannot wrap.
        ((len / cell + 1e-9).floor() as usize).saturating_add(1)
    };
    Grid2 {
        origin: [0.0, 0.0],
        cell,
        nx: samples(tank[0]),
        ny: samples(tank[1]),
    }
}

/// The clamped MPS weight of eq. 3 at distance `r`, for influence radius `re` and clamp
/// distance `r_min` (all in the same unit): `re / max(r, r_min) - 1` for `r < re`, else 0.
pub fn weight(r: f64, re: f64, r_min: f64) -> f64 {
    if r < re { re / r.max(r_min) - 1.0 } else { 0.0 }
}

/// The normalisation `n0` of eq. 3 for influence radius `radius` (in units of `l0`): the
/// clamped weight summed over all sites of the unit square lattice within `radius` of the
/// origin, **including** the origin itself (clamped self term). It equals the raw density at
/// a particle in the interior of a lattice block, and the cell mean of the raw density to
/// within 2.5 % for radii in [1.2, 4] (test `n0_matches_the_cell_mean`).
pub fn lattice_n0(radius: f64) -> f64 {
    let k = radius.ceil().clamp(0.0, 1e4) as i64;
    let mut n0 = 0.0;
    for j in -k..=k {
        for i in -k..=k {
            n0 += weight(((i * i + j * j) as f64).sqrt(), radius, CLAMP_FRACTION);
        }
    }
    n0
}

/// Inclusive index range of the samples along one axis whose coordinate lies strictly within
/// `re` of `p`, or `None` when no sample does. `origin` and `cell` describe the axis.
fn axis_range(p: f64, re: f64, origin: f64, cell: f64, n: usize) -> Option<(usize, usize)> {
    let lo = ((p - re - origin) / cell).ceil().max(0.0);
    let hi = ((p + re - origin) / cell).floor().min(n as f64 - 1.0);
    // NaN bounds (from a NaN position) compare as unordered and give no range.
    if lo
        .partial_cmp(&hi)
        .is_none_or(|o| o == std::cmp::Ordering::Greater)
    {
        return None;
    }
    Some((lo as usize, hi as usize))
}

/// The solid boundaries of a tank grid: its left and right columns and its bottom row.
struct Walls {
    left: f64,
    right: f64,
    floor: f64,
}

impl Walls {
    fn of(grid: &Grid2) -> Self {
        Walls {
            left: grid.origin[0],
            right: grid.x(grid.nx.saturating_sub(1)),
            floor: grid.origin[1],
        }
    }

    /// `px` and its mirror images across the left and right walls, for a particle inside the
    /// tank within `re` of a wall (particles outside the walls are not mirrored).
    fn images_x(&self, px: f64, re: f64) -> ([f64; 3], usize) {
        let mut out = [px, 0.0, 0.0];
        let mut n = 1;
        if px >= self.left && px < self.left + re {
            out[n] = 2.0 * self.left - px;
            n += 1;
        }
        if px <= self.right && px > self.right - re {
            out[n] = 2.0 * self.right - px;
            n += 1;
        }
        (out, n)
    }

    /// `py` and its mirror image across the floor when within `re` above it.
    fn images_y(&self, py: f64, re: f64) -> ([f64; 2], usize) {
        if py >= self.floor && py < self.floor + re {
            ([py, 2.0 * self.floor - py], 2)
        } else {
            ([py, 0.0], 1)
        }
    }
}

/// Eq. 3 for one frame into `out` (length `grid.len()`), using `acc` as f64 scratch.
fn density_into(
    grid: &Grid2,
    x: &[f32],
    y: &[f32],
    l0: f64,
    params: &GridParams,
    acc: &mut Vec<f64>,
    out: &mut [f32],
) {
    let count = x.len().min(y.len());
    let re = params.radius * l0;
    let usable = count > 0
        && l0.is_finite()
        && l0 > 0.0
        && re.is_finite()
        && re > 0.0
        && grid.cell.is_finite()
        && grid.cell > 0.0;
    if !usable {
        // No particle (or nothing meaningful to splat): all air, without touching the grid.
        out.fill(0.0);
        return;
    }
    let r_min = CLAMP_FRACTION * l0;
    let re2 = re * re;
    let (nx, ny, c) = (grid.nx, grid.ny, grid.cell);
    let [ox, oy] = grid.origin;
    acc.clear();
    acc.resize(grid.len(), 0.0);
    let walls = Walls::of(grid);
    let mut splat = |px: f64, py: f64| {
        let (Some((i0, i1)), Some((j0, j1))) =
            (axis_range(px, re, ox, c, nx), axis_range(py, re, oy, c, ny))
        else {
            return;
        };
        for j in j0..=j1 {
            let dy = oy + j as f64 * c - py;
            let dy2 = dy * dy;
            if dy2 >= re2 {
                continue;
            }
            let row = &mut acc[j * nx..(j + 1) * nx];
            for i in i0..=i1 {
                let dx = ox + i as f64 * c - px;
                let r2 = dx * dx + dy2;
                if r2 < re2 {
                    row[i] += re / r2.sqrt().max(r_min) - 1.0;
                }
            }
        }
    };
    for p in 0..count {
        let (px, py) = (x[p] as f64, y[p] as f64);
        if !(px.is_finite() && py.is_finite()) {
            continue;
        }
        // The particle, then its mirror images across the walls and the floor (fixed order).
        let (xs, nxs) = walls.images_x(px, re);
        let (ys, nys) = walls.images_y(py, re);
        for &iy in &ys[..nys] {
            for &ix in &xs[..nxs] {
                splat(ix, iy);
            }
        }
    }
    let inv_n0 = 1.0 / lattice_n0(params.radius);
    for (o, a) in out.iter_mut().zip(acc.iter()) {
        *o = (a * inv_n0) as f32;
    }
}

/// Eq. 3 for one frame: the normalised particle number density `V` at every sample of `grid`
/// (in [`Grid2::index`] order) from particle positions `x`, `y` (metres) with spacing `l0`.
///
/// About 1 inside water, 0 in air (see the module docs for the clamp and the normalisation).
/// The left, right and bottom edges of the grid act as tank walls (particles near them are
/// mirrored across them, see the module docs). Particles with a non-finite coordinate are
/// skipped; particles farther than `r_e` from the
/// grid do not contribute; if `x` and `y` differ in length only the common prefix is used.
/// A frame without particles is all zeros and costs only the fill.
pub fn density(grid: &Grid2, x: &[f32], y: &[f32], l0: f64, params: &GridParams) -> Vec<f32> {
    let mut out = vec![0.0f32; grid.len()];
    let mut acc = Vec::new();
    density_into(grid, x, y, l0, params, &mut acc, &mut out);
    out
}

/// Eq. 3 for a sequence of frames `(time, x, y)`, in parallel over frames (each frame is
/// computed serially, so the result is bit-identical for any thread count).
pub fn density_frames(
    grid: &Grid2,
    frames: &[(f64, &[f32], &[f32])],
    l0: f64,
    params: &GridParams,
) -> Fields {
    let n = grid.len();
    let mut data = vec![0.0f32; n * frames.len()];
    if n > 0 {
        data.par_chunks_mut(n)
            .zip(frames.par_iter())
            .for_each_init(Vec::new, |acc, (out, (_, x, y))| {
                density_into(grid, x, y, l0, params, acc, out)
            });
    }
    Fields {
        grid: *grid,
        times: frames.iter().map(|f| f.0).collect(),
        data,
    }
}

/// Test helpers shared by the field and features tests: particles on a lattice.
#[cfg(test)]
pub(crate) mod testing {
    /// Particles at `(x0 + (i + 0.5) l0, y0 + (j + 0.5) l0)` for `i < cols`, `j < rows`: a
    /// block of water `[x0, x0 + cols l0] × [y0, y0 + rows l0]`.
    pub fn block(x0: f64, y0: f64, cols: usize, rows: usize, l0: f64) -> (Vec<f32>, Vec<f32>) {
        let mut x = Vec::with_capacity(cols * rows);
        let mut y = Vec::with_capacity(cols * rows);
        for j in 0..rows {
            for i in 0..cols {
                x.push((x0 + (i as f64 + 0.5) * l0) as f32);
                y.push((y0 + (j as f64 + 0.5) * l0) as f32);
            }
        }
        (x, y)
    }
}

#[cfg(test)]
mod tests {
    use super::testing::block;
    use super::*;
    use proptest::prelude::*;

    const L0: f64 = 0.01;

    fn params(cell: f64) -> GridParams {
        GridParams {
            cell,
            ..GridParams::default()
        }
    }

    #[test]
    fn defaults_validate_and_bad_values_name_their_key() {
        assert_eq!(GridParams::default().validate(), Ok(()));
        let bad = GridParams {
            radius: 0.5,
            ..GridParams::default()
        };
        assert_eq!(bad.validate().unwrap_err().path, "radius");
        let bad = GridParams {
            iso: f64::NAN,
            ..GridParams::default()
        };
        assert_eq!(bad.validate().unwrap_err().path, "iso");
        let bad = GridParams {
            cell: 0.0,
            ..GridParams::default()
        };
        assert_eq!(bad.validate().unwrap_err().path, "cell");
        let parsed: GridParams = toml::from_str("cell = 0.5").unwrap();
        assert_eq!(parsed, params(0.5));
        assert!(toml::from_str::<GridParams>("cells = 0.5").is_err());
    }

    #[test]
    fn tank_grid_covers_the_tank_and_no_more() {
        let g = tank_grid([1.6, 0.6], 0.01, &params(1.0));
        assert_eq!((g.nx, g.ny), (161, 61));
        assert_eq!(g.origin, [0.0, 0.0]);
        assert!((g.x(g.nx - 1) - 1.6).abs() < 1e-12);
        // A spacing that does not divide the tank: last sample inside, less than a cell short.
        let g = tank_grid([1.6, 0.6], 0.007, &params(1.0));
        let last = g.x(g.nx - 1);
        assert!(last <= 1.6 && 1.6 - last < g.cell, "{last}");
        let last = g.y(g.ny - 1);
        assert!(last <= 0.6 && 0.6 - last < g.cell, "{last}");
        // Degenerate input: one sample, no panic.
        let g = tank_grid([f64::NAN, -1.0], 0.01, &params(1.0));
        assert_eq!((g.nx, g.ny), (1, 1));
    }

    /// The clamp fraction makes the lattice-site value equal the cell mean (the continuum
    /// integral of the clamped weight per l0²) for a range of radii.
    #[test]
    fn n0_matches_the_cell_mean() {
        for re in [1.2, 1.5, 2.1, 2.5, 3.1, 4.0] {
            let rc = CLAMP_FRACTION;
            let pi = std::f64::consts::PI;
            let mean = pi * rc * rc * (re / rc - 1.0)
                + 2.0 * pi * (re * (re - rc) - (re * re - rc * rc) / 2.0);
            let n0 = lattice_n0(re);
            assert!(
                (n0 / mean - 1.0).abs() < 0.025,
                "re {re}: n0 {n0} mean {mean}"
            );
        }
        // Default radius: 4 neighbours at l0, 4 at √2 l0, 4 at 2 l0 and the clamped self term.
        let re: f64 = 2.1;
        let expect = 4.0 * (re - 1.0)
            + 4.0 * (re / 2f64.sqrt() - 1.0)
            + 4.0 * (re / 2.0 - 1.0)
            + (re / CLAMP_FRACTION - 1.0);
        assert!((lattice_n0(re) - expect).abs() < 1e-12);
    }

    /// A 40 × 20 lattice block: V within [0.9, 1.07] (the range of the clamped sum over a
    /// lattice cell, see module docs) at every sample farther than r_e from the block edges,
    /// and 0 farther than r_e outside, at fine, unit and coarse cells.
    #[test]
    fn lattice_block_interior_is_one() {
        let (x, y) = block(0.1, 0.0, 40, 20, L0);
        for cell in [0.25, 1.0, 4.0, 0.7] {
            let p = params(cell);
            let g = tank_grid([0.6, 0.4], L0, &p);
            let v = density(&g, &x, &y, L0, &p);
            let re = p.radius * L0;
            let (mut inside, mut outside) = (0, 0);
            for j in 0..g.ny {
                for i in 0..g.nx {
                    let (sx, sy) = (g.x(i), g.y(j));
                    let val = v[g.index(i, j)];
                    let dist_in = (sx - 0.1).min(0.5 - sx).min(0.2 - sy);
                    if dist_in > re && sy > re {
                        assert!((0.9..=1.07).contains(&val), "cell {cell} ({sx},{sy}) {val}");
                        inside += 1;
                    }
                    let dist_out = (0.1 - sx).max(sx - 0.5).max(sy - 0.2);
                    if dist_out > re + 0.5 * L0 {
                        assert_eq!(val, 0.0);
                        outside += 1;
                    }
                }
            }
            assert!(inside > 0 && outside > 0, "cell {cell}");
        }
    }

    /// Blocks touching the left wall and the floor, and the right wall: V stays within the
    /// interior range [0.9, 1.07] up to the walls and floor (at least r_e from the free
    /// surfaces), and a particle outside a wall is not mirrored.
    #[test]
    fn water_at_the_walls_and_floor() {
        let p = params(1.0);
        let g = tank_grid([0.4, 0.3], L0, &p);
        let (mut x, mut y) = block(0.0, 0.0, 12, 10, L0);
        let (xr, yr) = block(0.4 - 12.0 * L0, 0.0, 12, 10, L0);
        x.extend(xr);
        y.extend(yr);
        let v = density(&g, &x, &y, L0, &p);
        let re = p.radius * L0;
        let mut checked = 0;
        for j in 0..g.ny {
            for i in 0..g.nx {
                let (sx, sy) = (g.x(i), g.y(j));
                let wet_left = sx <= 0.12 - re;
                let wet_right = sx >= 0.28 + re;
                if (wet_left || wet_right) && sy <= 0.1 - re {
                    let val = v[g.index(i, j)];
                    assert!((0.9..=1.07).contains(&val), "({sx},{sy}) {val}");
                    checked += 1;
                }
            }
        }
        assert!(checked > 50);
        // At the wall the value equals the interior one a few columns in (mirror symmetry).
        assert!((v[g.index(0, 3)] - v[g.index(6, 3)]).abs() < 1e-3);
        // Outside the wall: no image, so the sample at the wall sees only the particle.
        let v = density(&g, &[-0.005], &[0.15], L0, &p);
        let expect = weight(0.005, re, CLAMP_FRACTION * L0) / lattice_n0(p.radius);
        assert!((v[g.index(0, 15)] as f64 - expect).abs() < 1e-6);
    }

    #[test]
    fn empty_and_degenerate_frames_are_zero() {
        let p = GridParams::default();
        let g = tank_grid([0.3, 0.2], L0, &p);
        assert_eq!(density(&g, &[], &[], L0, &p), vec![0.0; g.len()]);
        // Non-finite particles and particles far away are ignored.
        let v = density(&g, &[f32::NAN, 5.0], &[0.1, 5.0], L0, &p);
        assert!(v.iter().all(|&a| a == 0.0));
        // Mismatched lengths use the common prefix.
        let a = density(&g, &[0.1, 0.2], &[0.1], L0, &p);
        let b = density(&g, &[0.1], &[0.1], L0, &p);
        assert_eq!(a, b);
        let empty = Grid2 {
            origin: [0.0, 0.0],
            cell: 0.01,
            nx: 0,
            ny: 0,
        };
        let f = density_frames(&empty, &[(0.0, &[0.1], &[0.1])], L0, &p);
        assert!(f.data.is_empty() && f.times == vec![0.0]);
    }

    /// Members with different particle counts on one tank grid: same grid, same layout, and
    /// the larger block's density dominates the smaller one's everywhere.
    #[test]
    fn members_with_different_particle_counts_line_up() {
        let p = GridParams::default();
        let g = tank_grid([0.6, 0.3], L0, &p);
        let (xa, ya) = block(0.0, 0.0, 20, 10, L0);
        let (xb, yb) = block(0.0, 0.0, 30, 25, L0);
        let fa = density_frames(&g, &[(0.0, &xa, &ya), (0.1, &xa, &ya)], L0, &p);
        let fb = density_frames(&g, &[(0.0, &xb, &yb), (0.1, &xb, &yb)], L0, &p);
        assert_eq!(fa.grid, fb.grid);
        assert_eq!(fa.data.len(), fb.data.len());
        assert_eq!(fa.times, fb.times);
        assert!(fa.data.iter().zip(&fb.data).all(|(a, b)| a <= b));
    }

    #[test]
    fn frames_are_bit_identical_across_thread_counts() {
        let p = params(0.5);
        let g = tank_grid([0.5, 0.3], L0, &p);
        let blocks: Vec<_> = (0..6)
            .map(|k| {
                block(
                    0.01 * k as f64,
                    0.003 * k as f64,
                    10 + 3 * k,
                    8 + k,
                    L0 * 0.97,
                )
            })
            .collect();
        let frames: Vec<(f64, &[f32], &[f32])> = blocks
            .iter()
            .enumerate()
            .map(|(k, (x, y))| (k as f64, x.as_slice(), y.as_slice()))
            .collect();
        let run =
            |threads| crate::testing::on_threads(threads, || density_frames(&g, &frames, L0, &p));
        let (a, b) = (run(1), run(2));
        let bits = |f: &Fields| f.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a), bits(&b));
        assert!(a.data.iter().any(|&v| v > 0.5));
    }

    proptest! {
        /// The scattering kernel equals the direct sum of eq. 3 over all particles.
        #[test]
        fn scatter_equals_direct_sum(
            pts in proptest::collection::vec((-0.03f32..0.23, -0.03f32..0.13), 0..40),
            cell in 0.3f64..3.0,
        ) {
            let p = params(cell);
            let g = tank_grid([0.2, 0.1], L0, &p);
            let (x, y): (Vec<f32>, Vec<f32>) = pts.iter().copied().unzip();
            let v = density(&g, &x, &y, L0, &p);
            let re = p.radius * L0;
            let n0 = lattice_n0(p.radius);
            // Mirror images across the walls x = 0, x = x(nx - 1) and the floor y = 0.
            let (left, right) = (0.0, g.x(g.nx - 1));
            let mut images = Vec::new();
            for (&a, &b) in x.iter().zip(&y) {
                let (a, b) = (a as f64, b as f64);
                let mut xs = vec![a];
                if (left..left + re).contains(&a) { xs.push(-a); }
                if a <= right && a > right - re { xs.push(2.0 * right - a); }
                let mut ys = vec![b];
                if (0.0..re).contains(&b) { ys.push(-b); }
                for &yy in &ys { for &xx in &xs { images.push((xx, yy)); } }
            }
            for j in 0..g.ny {
                for i in 0..g.nx {
                    let mut s = 0.0;
                    for &(a, b) in &images {
                        let r = (g.x(i) - a).hypot(g.y(j) - b);
                        s += weight(r, re, CLAMP_FRACTION * L0);
                    }
                    let expect = s / n0;
                    let got = v[g.index(i, j)] as f64;
                    prop_assert!((got - expect).abs() <= 1e-5 * (1.0 + expect), "{got} {expect}");
                }
            }
        }
    }
}
