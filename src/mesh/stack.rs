//! The 3D field between slices (METHOD.md §5) and its narrow-band surface extraction.
//!
//! Each slice i at lateral position z_i carries a 2D signed distance field φ_i(x, y) (world
//! units, positive inside water). The 3D field is their linear interpolation along z:
//!
//!     φ(x, y, z) = (1 − t) φ_i(x, y) + t φ_{i+1}(x, y),   t = (z − z_i) / (z_{i+1} − z_i)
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
use super::marching_cubes::{Field, triangulate};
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

    /// φ at sample (i, j, k): the slice value exactly at slice positions, linear in z between.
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

impl Field for SliceStack<'_> {
    fn dims(&self) -> [usize; 3] {
        [self.grid.nx, self.grid.ny, self.nz()]
    }
    fn value(&self, i: usize, j: usize, k: usize) -> f32 {
        SliceStack::value(self, i, j, k)
    }
    fn fill_plane(&self, k: usize, out: &mut [f32]) {
        match self.locate(k) {
            Loc::Slice(s) => out.copy_from_slice(self.slices[s]),
            Loc::Between(s, t) => {
                let (a, b) = (self.slices[s], self.slices[s + 1]);
                for ((o, &a), &b) in out.iter_mut().zip(a).zip(b) {
                    *o = lerp(a, b, t);
                }
            }
        }
    }
    fn coord(&self, axis: usize, idx: usize) -> f64 {
        match axis {
            0 => self.grid.x(idx),
            1 => self.grid.y(idx),
            _ => self.z_at(idx),
        }
    }
    fn pad_spacing(&self, axis: usize, high: bool) -> f64 {
        if axis < 2 {
            return self.grid.cell;
        }
        let nz = self.nz();
        if high {
            self.z_at(nz - 1) - self.z_at(nz - 2)
        } else {
            self.z_at(1) - self.z_at(0)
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
    // Inside flags of every slice on the padded x–y lattice (pad nodes are air).
    let inside: Vec<Vec<bool>> = stack
        .slices
        .par_iter()
        .map(|f| {
            let mut m = vec![false; nxp * nyp];
            for j in 0..ny {
                for i in 0..nx {
                    m[(j + o) * nxp + i + o] = f[stack.grid.index(i, j)] > 0.0;
                }
            }
            m
        })
        .collect();
    let air = vec![false; nxp * nyp];
    let flags = |e: End| match e {
        End::Pad => &air,
        End::Slice(s) => &inside[s],
    };
    let lists: Vec<Vec<u32>> = groups
        .par_iter()
        .map(|&(a, b)| {
            let (fa, fb) = (flags(a), flags(b));
            let mut list = Vec::new();
            for pj in 0..nyp - 1 {
                for pi in 0..nxp - 1 {
                    let (r0, r1) = (pj * nxp + pi, (pj + 1) * nxp + pi);
                    let c = [r0, r0 + 1, r1, r1 + 1];
                    let any = c.iter().any(|&n| fa[n] || fb[n]);
                    let all = c.iter().all(|&n| fa[n] && fb[n]);
                    if any && !all {
                        list.push((pj * (nxp - 1) + pi) as u32);
                    }
                }
            }
            list
        })
        .collect();
    let per_layer: Vec<&[u32]> = ends
        .iter()
        .map(|e| {
            let g = groups
                .iter()
                .position(|x| x == e)
                .expect("every end pair is a group");
            lists[g].as_slice()
        })
        .collect();
    triangulate(stack, close, Some(&per_layer))
}

/// Meshes φ = 0 of the stack visiting every cube (the reference for [`extract`] and its
/// benchmark baseline).
pub fn extract_dense(stack: &SliceStack, close: bool) -> Mesh {
    triangulate(stack, close, None)
}
