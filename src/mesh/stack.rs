//! The 3D field between slices (docs/method.md §5) and its narrow-band surface extraction.
//!
//! Each slice i at lateral position z_i carries a 2D signed distance field φ_i(x, y) (world
//! units, positive inside water). The 3D field is their linear interpolation along z:
//!
//! ```text
//! φ(x, y, z) = (1 − t) φ_i(x, y) + t φ_{i+1}(x, y),   t = (z − z_i) / (z_{i+1} − z_i)
//! ```
//!
//! sampled at `z_cells` cells per slice interval, so slice i sits exactly at sample
//! k = i · z_cells. At and beyond the outer slices φ equals the outer slice's field. The 3D field
//! is never stored: samples are computed plane by plane while meshing.
//!
//! Narrow band: between two slices each sample is a convex combination of the two slice values
//! at the same (i, j) (and is clamped to lie between them), so a column of cubes between slices
//! s and s + 1 can only hold surface if its 4 corners' values at the two slices do not all
//! share a side. Only those columns are visited; the mesh is identical to the dense pass
//! ([`extract_dense`]), as the test `narrow_band_equals_dense` checks.

use super::Mesh;
use super::marching_cubes::{Band, Field, triangulate};
use crate::field::Grid2;
use rayon::prelude::*;

/// The 3D field of one output frame, built from the slices' 2D distance fields.
///
/// Samples: (i, j) on `grid`, k = 0..[`SliceStack::nz`] along z. With L ≥ 2 slices, sample k
/// lies in slice interval k / z_cells and slice s sits at k = s · z_cells. With a single slice
/// (L = 1) the field is a slab: three samples at z_0 − cell, z_0, z_0 + cell (cell =
/// `grid.cell`), all equal to the slice's field, so the slice sits at k = 1.
#[derive(Clone, Debug)]
pub struct SliceStack<'a> {
    /// The x–y grid of every slice field.
    pub grid: Grid2,
    /// Slice positions along z (world units), strictly increasing, length L ≥ 1.
    pub z: &'a [f64],
    /// Per slice, its SDF frame: `grid.len()` values in [`Grid2::index`] order.
    pub slices: Vec<&'a [f32]>,
    /// Cells along z between two adjacent slices (0 is treated as 1).
    pub z_cells: usize,
}

/// A [`SliceStack`] whose parts do not fit together.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum StackError {
    /// Slice positions and slice fields differ in number.
    #[error("{positions} slice positions but {fields} slice fields: give one position per slice")]
    SliceCount {
        /// Number of positions.
        positions: usize,
        /// Number of fields.
        fields: usize,
    },
    /// A slice field does not cover the grid.
    #[error("slice {slice} holds {len} values but the grid has {expected}: grid the slices alike")]
    SliceLength {
        /// Slice index.
        slice: usize,
        /// Its length.
        len: usize,
        /// `grid.len()`.
        expected: usize,
    },
    /// Positions are not finite and strictly increasing.
    #[error("slice positions must be finite and strictly increasing (at slice {slice})")]
    Positions {
        /// First offending slice.
        slice: usize,
    },
    /// The grid cell is not a positive number.
    #[error("grid cell must be a finite number > 0, got {0}")]
    Cell(f64),
}

/// Where sample k lies relative to the slices.
#[derive(Clone, Copy)]
enum Loc {
    /// Exactly on slice s (or beyond the outer slice s).
    Slice(usize),
    /// Between slices s and s + 1 at fraction t in (0, 1).
    Between(usize, f64),
}

/// Linear interpolation that never leaves [min(a, b), max(a, b)], so the narrow band's side
/// test is exact (module header).
#[inline]
fn lerp(a: f32, b: f32, t: f64) -> f32 {
    let v = (a as f64 + (b as f64 - a as f64) * t) as f32;
    let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
    if v < lo {
        lo
    } else if v > hi {
        hi
    } else {
        v
    }
}

impl<'a> SliceStack<'a> {
    /// Builds a stack after checking that its parts fit together (the fields stay public;
    /// [`extract`] assumes these conditions).
    pub fn new(
        grid: Grid2,
        z: &'a [f64],
        slices: Vec<&'a [f32]>,
        z_cells: usize,
    ) -> Result<Self, StackError> {
        if z.len() != slices.len() {
            return Err(StackError::SliceCount {
                positions: z.len(),
                fields: slices.len(),
            });
        }
        if !(grid.cell.is_finite() && grid.cell > 0.0) {
            return Err(StackError::Cell(grid.cell));
        }
        for (s, f) in slices.iter().enumerate() {
            if f.len() != grid.len() {
                return Err(StackError::SliceLength {
                    slice: s,
                    len: f.len(),
                    expected: grid.len(),
                });
            }
        }
        for s in 0..z.len() {
            if !z[s].is_finite() || (s > 0 && z[s] <= z[s - 1]) {
                return Err(StackError::Positions { slice: s });
            }
        }
        Ok(SliceStack {
            grid,
            z,
            slices,
            z_cells,
        })
    }

    fn zc(&self) -> usize {
        self.z_cells.max(1)
    }

    /// Number of z samples: (L − 1) · z_cells + 1, or 3 for a single slice, 0 without slices.
    pub fn nz(&self) -> usize {
        match self.slices.len() {
            0 => 0,
            1 => 3,
            l => (l - 1) * self.zc() + 1,
        }
    }

    fn locate(&self, k: usize) -> Loc {
        let l = self.slices.len();
        if l <= 1 {
            return Loc::Slice(0);
        }
        let zc = self.zc();
        let (s, r) = (k / zc, k % zc);
        if s >= l - 1 {
            Loc::Slice(l - 1)
        } else if r == 0 {
            Loc::Slice(s)
        } else {
            Loc::Between(s, r as f64 / zc as f64)
        }
    }

    /// φ at sample (i, j, k), `i < grid.nx`, `j < grid.ny`: the slice value exactly at slice
    /// positions, linear in z between, the outer slice's value at and beyond the outer slices.
    pub fn value(&self, i: usize, j: usize, k: usize) -> f32 {
        let idx = self.grid.index(i, j);
        match self.locate(k) {
            Loc::Slice(s) => self.slices[s][idx],
            Loc::Between(s, t) => lerp(self.slices[s][idx], self.slices[s + 1][idx], t),
        }
    }

    /// World z of sample k (beyond the last sample: extrapolated with the outer spacing).
    pub fn z_at(&self, k: usize) -> f64 {
        let l = self.z.len();
        if l == 0 {
            return 0.0;
        }
        if l == 1 {
            return self.z[0] + (k as f64 - 1.0) * self.grid.cell;
        }
        let zc = self.zc();
        let (s, r) = (k / zc, k % zc);
        if r == 0 && s < l {
            return self.z[s];
        }
        // Interval s, or the last interval extrapolated beyond the last slice.
        let s0 = s.min(l - 2);
        let r = (k - s0 * zc) as f64;
        self.z[s0] + (self.z[s0 + 1] - self.z[s0]) * (r / zc as f64)
    }
}

/// The stack as the triangulator's [`Field`], with each sample plane's place among the slices
/// worked out once (it is asked for millions of values).
struct StackField<'s, 'a> {
    stack: &'s SliceStack<'a>,
    locs: Vec<Loc>,
    z: Vec<f64>,
}

impl<'s, 'a> StackField<'s, 'a> {
    fn new(stack: &'s SliceStack<'a>) -> Self {
        let nz = stack.nz();
        StackField {
            stack,
            locs: (0..nz).map(|k| stack.locate(k)).collect(),
            z: (0..nz).map(|k| stack.z_at(k)).collect(),
        }
    }

    #[inline]
    fn loc(&self, k: usize) -> Loc {
        self.locs
            .get(k)
            .copied()
            .unwrap_or_else(|| self.stack.locate(k))
    }
}

impl Field for StackField<'_, '_> {
    fn dims(&self) -> [usize; 3] {
        [self.stack.grid.nx, self.stack.grid.ny, self.locs.len()]
    }
    #[inline]
    fn value(&self, i: usize, j: usize, k: usize) -> f32 {
        let idx = self.stack.grid.index(i, j);
        match self.loc(k) {
            Loc::Slice(s) => self.stack.slices[s][idx],
            Loc::Between(s, t) => lerp(self.stack.slices[s][idx], self.stack.slices[s + 1][idx], t),
        }
    }
    fn fill_indices(&self, k: usize, idx: &[u32], out: &mut [f32]) {
        let slices = &self.stack.slices;
        match self.loc(k) {
            Loc::Slice(s) => {
                for (o, &n) in out.iter_mut().zip(idx) {
                    *o = slices[s][n as usize];
                }
            }
            Loc::Between(s, t) => {
                let (a, b) = (slices[s], slices[s + 1]);
                for (o, &n) in out.iter_mut().zip(idx) {
                    *o = lerp(a[n as usize], b[n as usize], t);
                }
            }
        }
    }
    fn fill_plane(&self, k: usize, out: &mut [f32]) {
        let slices = &self.stack.slices;
        match self.loc(k) {
            Loc::Slice(s) => out.copy_from_slice(slices[s]),
            Loc::Between(s, t) => {
                for ((o, &a), &b) in out.iter_mut().zip(slices[s]).zip(slices[s + 1]) {
                    *o = lerp(a, b, t);
                }
            }
        }
    }
    fn coord(&self, axis: usize, idx: usize) -> f64 {
        match axis {
            0 => self.stack.grid.x(idx),
            1 => self.stack.grid.y(idx),
            _ => self
                .z
                .get(idx)
                .copied()
                .unwrap_or_else(|| self.stack.z_at(idx)),
        }
    }
    fn pad_spacing(&self, axis: usize, high: bool) -> f64 {
        if axis < 2 {
            return self.stack.grid.cell;
        }
        let nz = self.locs.len();
        if high {
            self.coord(2, nz - 1) - self.coord(2, nz - 2)
        } else {
            self.coord(2, 1) - self.coord(2, 0)
        }
    }
}

/// What bounds the values of a cube layer from below or above in the narrow-band test.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum End {
    Pad,
    Slice(usize),
}

/// Meshes φ = 0 of the stack, visiting only cube columns that can hold surface (module header).
///
/// With `close`, outside the stack's domain (beyond the grid, and beyond the outer slices along
/// z by one sample spacing) counts as air, so every piece of water is closed and watertight.
/// Same output as [`extract_dense`], for any rayon thread count. The stack must satisfy the
/// conditions [`SliceStack::new`] checks.
pub fn extract(stack: &SliceStack, close: bool) -> Mesh {
    let (nx, ny, nz) = (stack.grid.nx, stack.grid.ny, stack.nz());
    if nx == 0 || ny == 0 || nz == 0 {
        return Mesh::default();
    }
    let o = close as usize;
    let (nxp, nyp, nzp) = (nx + 2 * o, ny + 2 * o, nz + 2 * o);
    if nxp < 2 || nyp < 2 {
        return Mesh::default();
    }
    let l = stack.slices.len();
    // The two ends of every padded cube layer.
    let ends: Vec<(End, End)> = (0..nzp - 1)
        .map(|pk| {
            if pk < o {
                (End::Pad, End::Slice(0))
            } else if pk - o + 1 >= nz {
                (End::Slice(l - 1), End::Pad)
            } else if l == 1 {
                (End::Slice(0), End::Slice(0))
            } else {
                let s = (pk - o) / stack.zc();
                (End::Slice(s), End::Slice(s + 1))
            }
        })
        .collect();
    let mut groups: Vec<(End, End)> = Vec::new();
    for e in &ends {
        if !groups.contains(e) {
            groups.push(*e);
        }
    }
    // Per slice and padded x–y cell: are any / all of its 4 corners inside (pad nodes are air)?
    let cells_x = nxp - 1;
    let n_cells = cells_x * (nyp - 1);
    let corner_flags: Vec<(Vec<bool>, Vec<bool>)> = stack
        .slices
        .par_iter()
        .map(|f| {
            let mut inside = vec![false; nxp * nyp];
            for j in 0..ny {
                for i in 0..nx {
                    inside[(j + o) * nxp + i + o] = f[stack.grid.index(i, j)] > 0.0;
                }
            }
            let (mut any, mut all) = (vec![false; n_cells], vec![false; n_cells]);
            for pj in 0..nyp - 1 {
                let (r0, r1) = (&inside[pj * nxp..], &inside[(pj + 1) * nxp..]);
                for pi in 0..cells_x {
                    let c = [r0[pi], r0[pi + 1], r1[pi], r1[pi + 1]];
                    any[pj * cells_x + pi] = c[0] | c[1] | c[2] | c[3];
                    all[pj * cells_x + pi] = c[0] & c[1] & c[2] & c[3];
                }
            }
            (any, all)
        })
        .collect();
    let air = (vec![false; n_cells], vec![false; n_cells]);
    let flags = |e: End| match e {
        End::Pad => &air,
        End::Slice(s) => &corner_flags[s],
    };
    // Per group: the active cubes, and the in-domain nodes at their corners.
    let bands: Vec<(Vec<u32>, Vec<u32>, Vec<u32>)> = groups
        .par_iter()
        .map(|&(a, b)| {
            let ((any_a, all_a), (any_b, all_b)) = (flags(a), flags(b));
            let mut cells = Vec::new();
            let mut needed = vec![false; nxp * nyp];
            for c in 0..n_cells {
                if (any_a[c] | any_b[c]) && !(all_a[c] & all_b[c]) {
                    cells.push(c as u32);
                    let (pi, pj) = (c % cells_x, c / cells_x);
                    for p in [pj * nxp + pi, pj * nxp + pi + 1] {
                        needed[p] = true;
                        needed[p + nxp] = true;
                    }
                }
            }
            let (mut nodes, mut real) = (Vec::new(), Vec::new());
            for j in 0..ny {
                for i in 0..nx {
                    let p = (j + o) * nxp + i + o;
                    if needed[p] {
                        nodes.push(p as u32);
                        real.push(stack.grid.index(i, j) as u32);
                    }
                }
            }
            (cells, nodes, real)
        })
        .collect();
    let per_layer: Vec<Band> = ends
        .iter()
        .map(|e| {
            let g = groups
                .iter()
                .position(|x| x == e)
                .expect("every end pair is a group");
            Band {
                cells: &bands[g].0,
                nodes: &bands[g].1,
                real: &bands[g].2,
                group: g,
            }
        })
        .collect();
    triangulate(&StackField::new(stack), close, Some(&per_layer))
}

/// The planes of the stack's field with a C1 blend in z: at every (i, j) the monotone
/// cubic Hermite interpolant through the slices' values (Steffen 1990, "A simple method for
/// monotonic interpolation in one dimension", A&A 239: interior slopes
/// (sign s₋ + sign s₊) · min(|s₋|, |s₊|, |p| / 2), p the slope of the parabola through the
/// three slices; the outer slices take their interval's secant slope). Its slope in z is
/// continuous across interior slices, where the linear blend's jumps (a crease in the
/// surface), and each interval stays between its two slice values, so no surface appears
/// that neither slice has. With two slices it is the linear blend. One plane per z sample,
/// at [`SliceStack::z_at`].
pub fn cubic_planes(stack: &SliceStack) -> Vec<Vec<f32>> {
    cubic_planes_at(stack, &sample_locs(stack))
}

/// [`cubic_planes`] through `stack`'s slices, at the places `locs` among them.
fn cubic_planes_at(stack: &SliceStack, locs: &[Loc]) -> Vec<Vec<f32>> {
    let l = stack.slices.len();
    let n = stack.grid.len();
    let z = stack.z;
    let slopes: Vec<Vec<f32>> = (0..l)
        .map(|s| {
            (0..n)
                .map(|k| {
                    let secant = |a: usize| {
                        (stack.slices[a + 1][k] as f64 - stack.slices[a][k] as f64)
                            / (z[a + 1] - z[a])
                    };
                    if l < 2 {
                        0.0
                    } else if s == 0 {
                        secant(0) as f32
                    } else if s == l - 1 {
                        secant(l - 2) as f32
                    } else {
                        let (sm, sp) = (secant(s - 1), secant(s));
                        let (hm, hp) = (z[s] - z[s - 1], z[s + 1] - z[s]);
                        let p = (sm * hp + sp * hm) / (hm + hp);
                        let m =
                            (sm.signum() + sp.signum()) * sm.abs().min(sp.abs()).min(0.5 * p.abs());
                        if sm == 0.0 || sp == 0.0 {
                            0.0
                        } else {
                            m as f32
                        }
                    }
                })
                .collect()
        })
        .collect();
    planes_at(stack, locs, |s, t, out| {
        let h = z[s + 1] - z[s];
        let (t2, t3) = (t * t, t * t * t);
        let (h00, h10) = (2.0 * t3 - 3.0 * t2 + 1.0, t3 - 2.0 * t2 + t);
        let (h01, h11) = (-2.0 * t3 + 3.0 * t2, t3 - t2);
        let (a, b) = (stack.slices[s], stack.slices[s + 1]);
        let (ma, mb) = (&slopes[s], &slopes[s + 1]);
        for (i, o) in out.iter_mut().enumerate() {
            let (ya, yb) = (a[i] as f64, b[i] as f64);
            let v = h00 * ya + h10 * h * ma[i] as f64 + h01 * yb + h11 * h * mb[i] as f64;
            // Monotone in exact arithmetic; the clamp absorbs rounding.
            *o = (v as f32).clamp(a[i].min(b[i]), a[i].max(b[i]));
        }
    })
}

/// Where each z sample of `stack` lies among its slices.
fn sample_locs(stack: &SliceStack) -> Vec<Loc> {
    (0..stack.nz()).map(|k| stack.locate(k)).collect()
}

/// One plane per place in `locs` among `stack`'s slices: a slice's own field on a slice, and
/// what `between(s, t, plane)` writes for a place at fraction t between slices s and s + 1.
fn planes_at(
    stack: &SliceStack,
    locs: &[Loc],
    between: impl Fn(usize, f64, &mut [f32]),
) -> Vec<Vec<f32>> {
    locs.iter()
        .map(|&loc| match loc {
            Loc::Slice(s) => stack.slices[s].to_vec(),
            Loc::Between(s, t) => {
                let mut out = vec![0.0; stack.grid.len()];
                between(s, t, &mut out);
                out
            }
        })
        .collect()
}

/// Meshes φ = 0 of the stack with the C1 blend in z of [`cubic_planes`].
pub fn extract_cubic(stack: &SliceStack, close: bool) -> Mesh {
    if stack.slices.len() < 3 || stack.grid.is_empty() {
        return extract(stack, close);
    }
    let planes = cubic_planes(stack);
    extract_planes(stack, &planes, close)
}

/// Meshes `planes`, one per z sample of `stack`, as a stack of one cell per interval at the
/// same z positions.
fn extract_planes(stack: &SliceStack, planes: &[Vec<f32>], close: bool) -> Mesh {
    let z: Vec<f64> = (0..planes.len()).map(|k| stack.z_at(k)).collect();
    let dense = SliceStack {
        grid: stack.grid,
        z: &z,
        slices: planes.iter().map(|p| p.as_slice()).collect(),
        z_cells: 1,
    };
    extract(&dense, close)
}

/// How sharply the surface bends across the interior slices of a field sampled in
/// `planes` (one per z sample of `stack`): at each interior slice plane, over the samples
/// within a cell of the surface there, the mean of |∂φ/∂z above − ∂φ/∂z below|, each a
/// one-sided difference over one z sample. For a distance field (|∇φ| = 1) that is the jump
/// of the surface normal's z component, the crease a slice plane leaves. `None` without
/// interior slices or surface on them.
pub fn crease(stack: &SliceStack, planes: &[Vec<f32>]) -> Option<f64> {
    let l = stack.slices.len();
    let zc = stack.zc();
    if l < 3 || planes.len() != stack.nz() {
        return None;
    }
    let (mut sum, mut count) = (0.0, 0usize);
    for s in 1..l - 1 {
        let k = s * zc;
        let (dm, dp) = (
            stack.z_at(k) - stack.z_at(k - 1),
            stack.z_at(k + 1) - stack.z_at(k),
        );
        for i in 0..stack.grid.len() {
            let v = planes[k][i] as f64;
            if v.abs() >= stack.grid.cell {
                continue;
            }
            let below = (v - planes[k - 1][i] as f64) / dm;
            let above = (planes[k + 1][i] as f64 - v) / dp;
            sum += (above - below).abs();
            count += 1;
        }
    }
    (count > 0).then(|| sum / count as f64)
}

/// The planes of the stack's linear field (as [`extract`] samples it), for [`crease`].
pub fn linear_planes(stack: &SliceStack) -> Vec<Vec<f32>> {
    let field = StackField::new(stack);
    (0..stack.nz())
        .map(|k| {
            let mut out = vec![0.0; stack.grid.len()];
            field.fill_plane(k, &mut out);
            out
        })
        .collect()
}

/// Meshes φ = 0 of the stack with the field between slices warped ([`super::warp`]): each
/// pair of adjacent slices is registered, and every sample plane between them is their
/// [`super::warp::blend`] at its fraction t. The planes are made in full (one frame's
/// worth: nz × grid samples) and meshed as a stack of one cell per interval at the same z
/// positions, so at the slices the field is the slices' own. Identical adjacent slices give
/// the linear (constant) field.
///
/// Registrations are looked up and kept through [`super::warp::register_memo`], with
/// `aux` as the store beyond the process.
///
/// With `c1`, the planes are [`super::warp::blend_c1`]'s, C1 across the slices.
pub fn extract_warped(
    stack: &SliceStack,
    close: bool,
    params: &super::warp::WarpParams,
    aux: &dyn crate::node::AuxStore,
    c1: bool,
) -> Mesh {
    if stack.slices.len() < 2 || stack.grid.is_empty() {
        return extract(stack, close);
    }
    extract_planes(stack, &warped_planes(stack, params, aux, c1), close)
}

/// The planes of the warped field of [`extract_warped`], one per z sample.
pub fn warped_planes(
    stack: &SliceStack,
    params: &super::warp::WarpParams,
    aux: &dyn crate::node::AuxStore,
    c1: bool,
) -> Vec<Vec<f32>> {
    if stack.slices.len() < 2 {
        return linear_planes(stack);
    }
    warped_planes_at(stack, None, &sample_locs(stack), params, aux, c1)
}

/// [`warped_planes`] at the places `locs` among `stack`'s slices. `lengths`, one per slice
/// interval, are the intervals' lengths in z relative to each other (for the C1 path's
/// tangents, [`super::warp::blend_c1`]); `None` for evenly spaced slices. [`through_planes`]
/// gives them as fractions of the slice spacing, which `select` keeps even. Only the intervals
/// a place lies in, and with `c1` their neighbours, are registered.
fn warped_planes_at(
    stack: &SliceStack,
    lengths: Option<&[f64]>,
    locs: &[Loc],
    params: &super::warp::WarpParams,
    aux: &dyn crate::node::AuxStore,
    c1: bool,
) -> Vec<Vec<f32>> {
    let intervals = stack.slices.len().saturating_sub(1);
    let mut needed = vec![false; intervals];
    for loc in locs {
        if let Loc::Between(s, _) = *loc {
            let reach = if c1 { 1 } else { 0 };
            for n in s.saturating_sub(reach)..(s + reach + 1).min(intervals) {
                needed[n] = true;
            }
        }
    }
    let flows: Vec<Option<std::sync::Arc<super::warp::Flow>>> = (0..intervals)
        .map(|s| {
            needed[s].then(|| {
                super::warp::register_memo(
                    &stack.grid,
                    stack.slices[s],
                    stack.slices[s + 1],
                    params,
                    aux,
                )
            })
        })
        .collect();
    let ratio = |s: usize, n: usize| lengths.map_or(0.5, |l| l[s] / (l[s] + l[n]));
    let flow = |n: usize| {
        flows[n]
            .as_deref()
            .expect("a needed interval is registered")
    };
    planes_at(stack, locs, |s, t, out| {
        let (a, b) = (stack.slices[s], stack.slices[s + 1]);
        match c1 {
            false => super::warp::blend(&stack.grid, a, b, flow(s), t, out),
            true => super::warp::blend_c1(
                &stack.grid,
                a,
                b,
                flow(s),
                s.checked_sub(1).map(|p| (flow(p), ratio(s, p))),
                (s + 1 < intervals).then(|| (flow(s + 1), ratio(s, s + 1))),
                t,
                out,
            ),
        }
    })
}

/// The field between two slices: how [`through_planes`] fills a sample plane from the two
/// fields around it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Blend {
    /// [`extract`]'s linear blend.
    Linear,
    /// [`cubic_planes`]' monotone cubic.
    Cubic,
    /// [`super::warp::blend`].
    Warp,
    /// [`super::warp::blend_c1`].
    WarpC1,
}

/// Per slice interval of a stack, the members passed through inside it
/// (`mesh.through = "members"`): their fractions t in (0, 1) from the interval's first slice,
/// increasing and at least [`MIN_KNOT_GAP`] apart and from the ends, with their fields.
pub type Knots<'a> = [Vec<(f64, &'a [f32])>];

/// Closest two fractions of [`Knots`] may lie.
pub const MIN_KNOT_GAP: f64 = 1e-6;

/// Meshes φ = 0 of the stack whose field passes through `knots` between its slices: a
/// member at fraction t of an interval is a slice of its own at z_s + t (z_{s+1} − z_s), and
/// `blend` fills the field between each two neighbours of the slices and members together,
/// at the stack's own sample planes (so a member shows its own field only where a sample
/// plane falls on it). Without knots it is the stack's mesh with that blend, the same bytes.
pub fn extract_through(
    stack: &SliceStack,
    knots: &Knots,
    blend: Blend,
    params: &super::warp::WarpParams,
    aux: &dyn crate::node::AuxStore,
    close: bool,
) -> Mesh {
    if knots.iter().all(Vec::is_empty) || stack.slices.len() < 2 || stack.grid.is_empty() {
        return match blend {
            Blend::Linear => extract(stack, close),
            Blend::Cubic => extract_cubic(stack, close),
            Blend::Warp => extract_warped(stack, close, params, aux, false),
            Blend::WarpC1 => extract_warped(stack, close, params, aux, true),
        };
    }
    extract_planes(
        stack,
        &through_planes(stack, knots, blend, params, aux),
        close,
    )
}

/// The planes of [`extract_through`]'s field, one per z sample of `stack`. `knots` holds one
/// list per slice interval.
pub fn through_planes(
    stack: &SliceStack,
    knots: &Knots,
    blend: Blend,
    params: &super::warp::WarpParams,
    aux: &dyn crate::node::AuxStore,
) -> Vec<Vec<f32>> {
    let l = stack.slices.len();
    assert_eq!(
        knots.len(),
        l.saturating_sub(1),
        "one list of knots per slice interval"
    );
    // The slices and members in order along z, with each interval's length in units of the
    // slice spacing, and where each slice went.
    let (mut z, mut slices, mut lengths, mut first) = (vec![], vec![], vec![], vec![]);
    for s in 0..l {
        first.push(z.len());
        z.push(stack.z[s]);
        slices.push(stack.slices[s]);
        if s + 1 < l {
            let mut prev = 0.0;
            for &(t, f) in &knots[s] {
                z.push(stack.z[s] + t * (stack.z[s + 1] - stack.z[s]));
                slices.push(f);
                lengths.push(t - prev);
                prev = t;
            }
            lengths.push(1.0 - prev);
        }
    }
    let locs: Vec<Loc> = sample_locs(stack)
        .into_iter()
        .map(|loc| match loc {
            Loc::Slice(s) => Loc::Slice(first[s]),
            Loc::Between(s, t) => {
                let ks = &knots[s];
                let j = ks.partition_point(|&(kt, _)| kt < t);
                if ks.get(j).is_some_and(|&(kt, _)| kt == t) {
                    return Loc::Slice(first[s] + j + 1);
                }
                let lo = if j == 0 { 0.0 } else { ks[j - 1].0 };
                let hi = ks.get(j).map_or(1.0, |&(kt, _)| kt);
                Loc::Between(first[s] + j, (t - lo) / (hi - lo))
            }
        })
        .collect();
    let all = SliceStack {
        grid: stack.grid,
        z: &z,
        slices,
        z_cells: 1,
    };
    match blend {
        Blend::Linear => planes_at(&all, &locs, |s, t, out| {
            for ((o, &a), &b) in out.iter_mut().zip(all.slices[s]).zip(all.slices[s + 1]) {
                *o = lerp(a, b, t);
            }
        }),
        Blend::Cubic => cubic_planes_at(&all, &locs),
        Blend::Warp => warped_planes_at(&all, Some(&lengths), &locs, params, aux, false),
        Blend::WarpC1 => warped_planes_at(&all, Some(&lengths), &locs, params, aux, true),
    }
}

/// Meshes φ = 0 of the stack visiting every cube (the reference for [`extract`] and its
/// benchmark baseline).
pub fn extract_dense(stack: &SliceStack, close: bool) -> Mesh {
    triangulate(&StackField::new(stack), close, None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::marching_cubes::marching_cubes;

    /// A plunging-wave-like 2D distance field (positive in water): still water of depth `d`
    /// with a crest at `xc` of height `a`, and a lip (disk) thrown ahead of the crest.
    fn wave_slice(grid: &Grid2, d: f64, a: f64, xc: f64) -> Vec<f32> {
        let mut out = vec![0.0; grid.len()];
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let (x, y) = (grid.x(i), grid.y(j));
                let w = 0.15;
                let g = (-((x - xc) / w).powi(2)).exp();
                let eta = d + a * g;
                let slope = -2.0 * a * (x - xc) / (w * w) * g;
                let body = (eta - y) / (1.0 + slope * slope).sqrt();
                let (lx, ly, r) = (xc + 0.8 * w, d + 0.8 * a, 0.35 * a);
                let lip = r - ((x - lx).powi(2) + (y - ly).powi(2)).sqrt();
                out[grid.index(i, j)] = body.max(lip) as f32;
            }
        }
        out
    }

    fn wave_slices(grid: &Grid2, l: usize) -> Vec<Vec<f32>> {
        (0..l)
            .map(|s| {
                let u = s as f64 / (l.max(2) - 1) as f64;
                wave_slice(grid, 0.1, 0.12 + 0.08 * u, 0.5 + 0.2 * u * u)
            })
            .collect()
    }

    fn grid(nx: usize, ny: usize, cell: f64) -> Grid2 {
        Grid2 {
            origin: [0.0, 0.0],
            cell,
            nx,
            ny,
        }
    }

    #[test]
    fn field_is_exact_at_slices_and_linear_between() {
        let g = grid(7, 5, 0.25);
        let fields: Vec<Vec<f32>> = (0..3)
            .map(|s| {
                (0..g.len())
                    .map(|n| ((n * 7 + s * 13) % 11) as f32 * 0.3 - 1.4)
                    .collect()
            })
            .collect();
        let z = [0.0, 0.3, 1.0];
        let st = SliceStack::new(g, &z, fields.iter().map(|f| f.as_slice()).collect(), 4).unwrap();
        assert_eq!(st.nz(), 9);
        for s in 0..3 {
            assert_eq!(st.z_at(4 * s), z[s]);
        }
        assert!((st.z_at(2) - 0.15).abs() < 1e-15 && (st.z_at(6) - 0.65).abs() < 1e-15);
        for j in 0..g.ny {
            for i in 0..g.nx {
                let idx = g.index(i, j);
                for s in 0..3 {
                    assert_eq!(st.value(i, j, 4 * s).to_bits(), fields[s][idx].to_bits());
                }
                // Beyond the last slice: the last slice's field.
                assert_eq!(st.value(i, j, 11), fields[2][idx]);
                for s in 0..2 {
                    let (a, b) = (fields[s][idx] as f64, fields[s + 1][idx] as f64);
                    for r in 1..4 {
                        let t = r as f64 / 4.0;
                        let want = a + (b - a) * t;
                        let got = st.value(i, j, 4 * s + r) as f64;
                        assert!((got - want).abs() <= 1e-6 * (1.0 + want.abs()));
                    }
                }
            }
        }
        // The plane fill used by the triangulator agrees bit for bit.
        let mut plane = vec![0.0; g.len()];
        let field = StackField::new(&st);
        let idx: Vec<u32> = (0..g.len() as u32).rev().collect();
        let mut picked = vec![0.0; g.len()];
        for k in 0..st.nz() {
            field.fill_plane(k, &mut plane);
            field.fill_indices(k, &idx, &mut picked);
            for (n, &p) in idx.iter().enumerate() {
                assert_eq!(picked[n].to_bits(), plane[p as usize].to_bits());
            }
            assert_eq!(field.value(3, 2, k).to_bits(), st.value(3, 2, k).to_bits());
            for j in 0..g.ny {
                for i in 0..g.nx {
                    assert_eq!(plane[g.index(i, j)].to_bits(), st.value(i, j, k).to_bits());
                }
            }
        }
    }

    #[test]
    fn narrow_band_equals_dense() {
        let g = grid(81, 31, 0.02);
        let fields = wave_slices(&g, 5);
        // Uneven slice spacing.
        let z = [0.0, 0.1, 0.25, 0.3, 0.5];
        let st = SliceStack::new(g, &z, fields.iter().map(|f| f.as_slice()).collect(), 3).unwrap();
        for close in [true, false] {
            let narrow = extract(&st, close);
            let dense = extract_dense(&st, close);
            assert!(narrow.triangle_count() > 2000);
            assert_eq!(narrow, dense, "close = {close}");
            if close {
                assert!(narrow.is_watertight());
                assert!(narrow.signed_volume() > 0.0);
            }
        }
    }

    #[test]
    fn identical_for_one_and_two_threads() {
        let g = grid(81, 31, 0.02);
        let fields = wave_slices(&g, 4);
        let z = [0.0, 0.1, 0.2, 0.3];
        let st = SliceStack::new(g, &z, fields.iter().map(|f| f.as_slice()).collect(), 4).unwrap();
        let run = |threads: usize| crate::testing::on_threads(threads, || extract(&st, true));
        assert_eq!(run(1), run(2));
    }

    /// With dyadic coordinates the stack's sample positions equal the uniform grid's exactly,
    /// so the narrow band reproduces the generic dense marching cubes bit for bit.
    #[test]
    fn stack_equals_generic_marching_cubes() {
        let g = Grid2 {
            origin: [-0.5, 0.0],
            cell: 0.015625,
            nx: 65,
            ny: 25,
        };
        let fields = wave_slices(&g, 3);
        let z = [0.0, 0.125, 0.25];
        let st = SliceStack::new(g, &z, fields.iter().map(|f| f.as_slice()).collect(), 8).unwrap();
        let value = |i: usize, j: usize, k: usize| st.value(i, j, k);
        for close in [true, false] {
            let generic = marching_cubes(
                [g.nx, g.ny, st.nz()],
                [g.origin[0], g.origin[1], 0.0],
                [g.cell, g.cell, 0.015625],
                &value,
                close,
            );
            assert!(generic.triangle_count() > 1000);
            assert_eq!(extract(&st, close), generic);
        }
    }

    #[test]
    fn warped_stack_is_closed_the_same_on_one_thread_and_two_and_linear_for_equal_slices() {
        let g = grid(81, 31, 0.02);
        let fields = wave_slices(&g, 4);
        let z = [0.0, 0.1, 0.2, 0.3];
        let p = crate::mesh::warp::WarpParams::default();
        let st = SliceStack::new(g, &z, fields.iter().map(|f| f.as_slice()).collect(), 4).unwrap();
        let run = |threads: usize| {
            crate::testing::on_threads(threads, || {
                (
                    extract_warped(&st, true, &p, &crate::node::NoAux, false),
                    extract_warped(&st, true, &p, &crate::node::NoAux, true),
                )
            })
        };
        let (m, c1) = run(1);
        assert_eq!((m.clone(), c1.clone()), run(2));
        for m in [&m, &c1] {
            assert!(m.is_watertight() && m.signed_volume() > 0.0);
            assert_ne!(m, &extract(&st, true));
        }
        assert_ne!(m, c1);
        // Equal slices: no displacement, and the field between them is theirs.
        let same = vec![fields[1].as_slice(); 4];
        let st = SliceStack::new(g, &z, same, 4).unwrap();
        for c1 in [false, true] {
            assert_eq!(
                extract_warped(&st, true, &p, &crate::node::NoAux, c1),
                extract(&st, true)
            );
        }
    }

    /// Water below y = h(z) = 0.1 + a z² on each slice: the linear blend's slope in z jumps
    /// by exactly 2 a Δz at every interior slice (the secants of a parabola), the crease the
    /// cubic blend removes.
    #[test]
    fn the_cubic_blend_removes_the_crease_at_the_slices() {
        let g = grid(21, 41, 0.01);
        let (a, dz) = (0.5, 0.1);
        let z: Vec<f64> = (0..5).map(|s| s as f64 * dz).collect();
        let fields: Vec<Vec<f32>> = z
            .iter()
            .map(|&zs| {
                (0..g.len())
                    .map(|k| (0.1 + a * zs * zs - g.y(k / g.nx)) as f32)
                    .collect()
            })
            .collect();
        let st = SliceStack::new(g, &z, fields.iter().map(|f| f.as_slice()).collect(), 8).unwrap();
        let linear = crease(&st, &linear_planes(&st)).unwrap();
        assert!(
            (linear - 2.0 * a * dz).abs() < 1e-4,
            "linear crease {linear}"
        );
        let cubic_planes = cubic_planes(&st);
        let cubic = crease(&st, &cubic_planes).unwrap();
        // What is left is the curvature over one z sample (2 a · Δz / 8), not a kink: it
        // shrinks with z_cells, the linear crease does not.
        assert!(
            cubic < 1.5 * 2.0 * a * dz / 8.0,
            "cubic {cubic}, linear {linear}"
        );
        // Each interval stays between its slice values, and the slices are the slices'.
        for k in 0..st.nz() {
            match st.locate(k) {
                Loc::Slice(s) => assert_eq!(cubic_planes[k], fields[s]),
                Loc::Between(s, _) => {
                    for i in 0..g.len() {
                        let (lo, hi) = (
                            fields[s][i].min(fields[s + 1][i]),
                            fields[s][i].max(fields[s + 1][i]),
                        );
                        assert!(cubic_planes[k][i] >= lo && cubic_planes[k][i] <= hi);
                    }
                }
            }
        }
        // Two slices: the linear blend.
        let two = SliceStack::new(g, &z[..2], vec![&fields[0], &fields[1]], 8).unwrap();
        assert_eq!(extract_cubic(&two, true), extract(&two, true));
    }

    #[test]
    fn cubic_stack_is_closed_and_the_same_on_one_thread_and_two() {
        let g = grid(81, 31, 0.02);
        let fields = wave_slices(&g, 5);
        let z = [0.0, 0.1, 0.25, 0.3, 0.5];
        let st = SliceStack::new(g, &z, fields.iter().map(|f| f.as_slice()).collect(), 4).unwrap();
        let run = |threads: usize| crate::testing::on_threads(threads, || extract_cubic(&st, true));
        let m = run(1);
        assert_eq!(m, run(2));
        assert!(m.is_watertight() && m.signed_volume() > 0.0);
        assert_ne!(m, extract(&st, true));
        let (lin, cub) = (
            crease(&st, &linear_planes(&st)).unwrap(),
            crease(&st, &cubic_planes(&st)).unwrap(),
        );
        assert!(cub < lin, "cubic {cub}, linear {lin}");
    }

    /// A plane front, water for x < `front` (positive inside), exact.
    fn front(g: &Grid2, front: f64) -> Vec<f32> {
        (0..g.len())
            .map(|k| (front - g.x(k % g.nx)) as f32)
            .collect()
    }

    /// The knots of a stack's one interval: `members`' fractions and fields.
    fn one_interval(members: &[(f64, Vec<f32>)]) -> Vec<Vec<(f64, &[f32])>> {
        vec![members.iter().map(|(t, f)| (*t, f.as_slice())).collect()]
    }

    /// Two slices at z = 0 and 1, `z_cells` cells apart.
    fn unit_stack<'a>(g: Grid2, slices: &'a [Vec<f32>], z_cells: usize) -> SliceStack<'a> {
        const UNIT: [f64; 2] = [0.0, 1.0];
        SliceStack::new(
            g,
            &UNIT,
            slices.iter().map(|f| f.as_slice()).collect(),
            z_cells,
        )
        .unwrap()
    }

    /// Where the zero crossing of `phi` lies along the grid's middle row (linear between the
    /// two samples around it).
    fn crossing(g: &Grid2, phi: &[f32]) -> f64 {
        let j = g.ny / 2;
        for i in 0..g.nx - 1 {
            let (a, b) = (phi[g.index(i, j)] as f64, phi[g.index(i + 1, j)] as f64);
            if a > 0.0 && b <= 0.0 {
                return g.x(i) + g.cell * a / (a - b);
            }
        }
        panic!("no crossing");
    }

    /// Members in between, on an analytic family: a front at x(p) = 0.2 + 0.3 p², p from 0
    /// (first slice) to 1 (second), with members at p = 1/4, 1/2, 3/4. The field passes
    /// through each member exactly at its plane, and between two members it is their blend:
    /// the warped one puts the front half way between theirs, within a tenth of a cell, where
    /// blending the two slices alone would put it at 0.35 for every p.
    #[test]
    fn the_field_passes_through_the_members_in_between() {
        let g = grid(80, 8, 0.01);
        let x = |p: f64| 0.2 + 0.3 * p * p;
        let slices = [front(&g, x(0.0)), front(&g, x(1.0))];
        let members: Vec<(f64, Vec<f32>)> = [0.25, 0.5, 0.75]
            .iter()
            .map(|&p| (p, front(&g, x(p))))
            .collect();
        let knots = one_interval(&members);
        let st = unit_stack(g, &slices, 8);
        let params = super::super::warp::WarpParams::default();
        for blend in [Blend::Linear, Blend::Cubic, Blend::Warp, Blend::WarpC1] {
            let planes = through_planes(&st, &knots, blend, &params, &crate::node::NoAux);
            assert_eq!(planes.len(), 9);
            assert_eq!(planes[0], slices[0], "{blend:?}");
            assert_eq!(planes[8], slices[1], "{blend:?}");
            for (k, (_, f)) in [2, 4, 6].iter().zip(&members) {
                assert_eq!(planes[*k], *f, "{blend:?}: plane {k}");
            }
        }
        let planes = through_planes(&st, &knots, Blend::Warp, &params, &crate::node::NoAux);
        for k in [1, 3, 5, 7] {
            let (lo, hi) = (x((k - 1) as f64 / 8.0), x((k + 1) as f64 / 8.0));
            let got = crossing(&g, &planes[k]);
            assert!(
                (got - 0.5 * (lo + hi)).abs() < 0.1 * g.cell,
                "plane {k}: {got}"
            );
        }
        // The two slices alone: half way, the front half way between theirs (0.35), 7.5
        // cells from the member simulated there (0.275).
        let plain = warped_planes(&st, &params, &crate::node::NoAux, false);
        let half = crossing(&g, &plain[4]);
        assert!((half - 0.35).abs() < 0.1 * g.cell, "{half}");
        assert!((crossing(&g, &planes[4]) - x(0.5)).abs() < 1e-6);
    }

    /// Without members in between, every blend makes the mesh it makes without `through`,
    /// byte for byte; with one, the mesh stays closed and is the same on one thread and two.
    #[test]
    fn through_without_members_is_the_plain_mesh() {
        let g = grid(48, 24, 0.025);
        let fields = wave_slices(&g, 3);
        let z = [0.0, 0.2, 0.4];
        let st = SliceStack::new(g, &z, fields.iter().map(|f| f.as_slice()).collect(), 4).unwrap();
        let params = super::super::warp::WarpParams::default();
        let aux = crate::node::NoAux;
        let none: Vec<Vec<(f64, &[f32])>> = vec![Vec::new(), Vec::new()];
        let cases = [
            (Blend::Linear, extract(&st, true)),
            (Blend::Cubic, extract_cubic(&st, true)),
            (Blend::Warp, extract_warped(&st, true, &params, &aux, false)),
            (
                Blend::WarpC1,
                extract_warped(&st, true, &params, &aux, true),
            ),
        ];
        let extra = wave_slice(&g, 0.1, 0.17, 0.57);
        let one = vec![vec![(0.4, extra.as_slice())], Vec::new()];
        for (blend, plain) in cases {
            assert_eq!(
                extract_through(&st, &none, blend, &params, &aux, true),
                plain
            );
            let on = |threads: usize| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap()
                    .install(|| extract_through(&st, &one, blend, &params, &aux, true))
            };
            let m = on(1);
            assert!(m.is_watertight() && m.signed_volume() > 0.0, "{blend:?}");
            assert_eq!(on(2), m, "{blend:?}");
            assert_ne!(m, plain, "{blend:?}");
        }
    }

    /// Two members passed through a thousandth of the interval apart: the C1 warped path's
    /// tangents stay within the flows, so every plane's front lies between the fronts of
    /// the two fields around it (a tangent scaled by the ratio of the lengths, 500 here,
    /// would throw it off the grid).
    #[test]
    fn members_close_together_keep_the_c1_path_bounded() {
        let g = grid(80, 8, 0.01);
        let slices = [front(&g, 0.2), front(&g, 0.5)];
        let members = [(0.5, front(&g, 0.35)), (0.501, front(&g, 0.37))];
        let knots = one_interval(&members);
        let st = unit_stack(g, &slices, 4);
        let params = super::super::warp::WarpParams::default();
        let planes = through_planes(&st, &knots, Blend::WarpC1, &params, &crate::node::NoAux);
        let (below, above) = (crossing(&g, &planes[1]), crossing(&g, &planes[3]));
        assert!((0.2..=0.35).contains(&below), "{below}");
        assert!((0.37..=0.5).contains(&above), "{above}");
    }

    /// Members that reach no sample plane change no plane: leaving out those
    /// [`super::super::through::used`] leaves out gives the same planes for every blend.
    #[test]
    fn members_off_the_sample_planes_change_nothing() {
        let g = grid(48, 24, 0.025);
        let fields = wave_slices(&g, 3);
        let z = [0.0, 0.2, 0.4];
        let st = SliceStack::new(g, &z, fields.iter().map(|f| f.as_slice()).collect(), 4).unwrap();
        // Twelve members in the first interval, three in the second.
        let ts = [
            vec![
                0.05, 0.1, 0.2, 0.24, 0.3, 0.45, 0.5, 0.52, 0.6, 0.8, 0.9, 0.97,
            ],
            vec![0.1, 0.5, 0.6],
        ];
        let fs: Vec<Vec<Vec<f32>>> = ts
            .iter()
            .enumerate()
            .map(|(s, ts)| {
                ts.iter()
                    .map(|&t| {
                        let u = (s as f64 + t) / 2.0;
                        wave_slice(
                            &g,
                            0.1,
                            0.12 + 0.08 * u,
                            0.5 + 0.2 * u * u + 0.03 * t * (1.0 - t),
                        )
                    })
                    .collect()
            })
            .collect();
        let params = super::super::warp::WarpParams::default();
        for blend in [Blend::Linear, Blend::Cubic, Blend::Warp, Blend::WarpC1] {
            let wide = matches!(blend, Blend::Cubic | Blend::WarpC1);
            let knots = |prune: bool| -> Vec<Vec<(f64, &[f32])>> {
                ts.iter()
                    .zip(&fs)
                    .map(|(ts, fs)| {
                        let keep = super::super::through::used(ts, 4, wide);
                        ts.iter()
                            .zip(fs)
                            .zip(keep)
                            .filter(|(_, k)| !prune || *k)
                            .map(|((t, f), _)| (*t, f.as_slice()))
                            .collect()
                    })
                    .collect()
            };
            let (all, some) = (knots(false), knots(true));
            assert!(some[0].len() < all[0].len(), "{blend:?}");
            let planes = |k: &[Vec<(f64, &[f32])>]| {
                through_planes(&st, k, blend, &params, &crate::node::NoAux)
            };
            assert_eq!(planes(&some), planes(&all), "{blend:?}");
        }
    }

    #[test]
    fn single_slice_is_a_slab() {
        let g = grid(41, 21, 0.025);
        let f = wave_slices(&g, 1).remove(0);
        let z = [0.4];
        let st = SliceStack::new(g, &z, vec![&f], 4).unwrap();
        assert_eq!(st.nz(), 3);
        assert_eq!(st.z_at(1), 0.4);
        assert!((st.z_at(0) - 0.375).abs() < 1e-15 && (st.z_at(2) - 0.425).abs() < 1e-15);
        let m = extract(&st, true);
        assert!(m.is_watertight());
        assert_eq!(m, extract_dense(&st, true));
        let (lo, hi) = m.bounds().unwrap();
        assert!(lo[2] < 0.375 && lo[2] > 0.35 && hi[2] > 0.425 && hi[2] < 0.45);
        // Volume ≈ water area × thickness (caps included): between the slab's 2·cell and
        // 4·cell thickness.
        let area: f64 = f.iter().filter(|&&v| v > 0.0).count() as f64 * g.cell * g.cell;
        let vol = m.signed_volume();
        assert!(
            vol > 0.8 * area * 0.05 && vol < 1.2 * area * 0.1,
            "{vol} vs {area}"
        );
    }

    #[test]
    fn no_water_and_bad_stacks() {
        let g = grid(9, 9, 0.1);
        let air = vec![-1.0f32; g.len()];
        let z = [0.0, 1.0];
        let st = SliceStack::new(g, &z, vec![&air, &air], 4).unwrap();
        assert_eq!(extract(&st, true), Mesh::default());
        assert_eq!(extract(&st, false), Mesh::default());
        let empty = SliceStack::new(g, &[], vec![], 4).unwrap();
        assert_eq!(empty.nz(), 0);
        assert_eq!(extract(&empty, true), Mesh::default());
        assert!(matches!(
            SliceStack::new(g, &z, vec![&air], 4),
            Err(StackError::SliceCount { .. })
        ));
        assert!(matches!(
            SliceStack::new(g, &[1.0, 1.0], vec![&air, &air], 4),
            Err(StackError::Positions { slice: 1 })
        ));
        assert!(matches!(
            SliceStack::new(g, &z, vec![&air, &air[1..]], 4),
            Err(StackError::SliceLength { slice: 1, .. })
        ));
        // Full water, closed: a box, watertight.
        let water = vec![0.5f32; g.len()];
        let st = SliceStack::new(g, &z, vec![&water, &water], 2).unwrap();
        let m = extract(&st, true);
        assert!(m.is_watertight() && m.signed_volume() > 0.8 * 1.0);
    }
}
