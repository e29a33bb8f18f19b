//! Aggregation multigrid preconditioner for the pressure Poisson system of [`super::ppe`].
//!
//! A symmetric V-cycle over a hierarchy of Galerkin coarse systems `A_{k+1} = Pᵀ A_k P` with
//! piecewise-constant prolongation `P` (plain aggregation: Blaheta 1986; Vaněk, Mandel &
//! Brezina 1996 for aggregation multigrid in general). The aggregates come from the cell
//! list, not from a graph search: level 1 lumps the coupled particles of one cell (side
//! `re_l`, about 10 particles, about one Laplacian neighbourhood; the solver passes the
//! blocks of 2 × 2 of its half-radius cells, see `Cells::block_coords`), and every further
//! level lumps 2 × 2 blocks of the previous level's cells. Numbering an aggregate by its cell's
//! row-major index makes the hierarchy independent of the thread count, and the setup is
//! O(N): one pass to label rows, a counting sort, and one pass over the entries to sum the
//! coarse rows. Since every coupling of the PPE is shorter than `re_l`, a coarse row couples
//! only the 3 × 3 blocks around it, so the coarse systems stay as sparse as a 9-point stencil.
//!
//! The preconditioner is `M⁻¹ = ω D⁻¹ + P B₁ Pᵀ`: the fine level's damped Jacobi term and
//! the coarse correction added, not applied one after the other, so an iteration costs one
//! fine-level product (CG's own) instead of three. `B₁` is a W-cycle over the coarse levels
//! (multiplicative there, where the work is small): damped Jacobi from zero, the coarse
//! correction done twice (`B = 2C − C A C`), one more Jacobi sweep; rows without couplings
//! (Dirichlet rows, isolated particles) get the exact weight 1/D and no aggregate. The
//! coarsest system (at most [`COARSE_MAX`] unknowns) is solved by a dense Cholesky
//! factorisation. Each piece is symmetric, the Jacobi term and `B₁` are positive definite
//! (the smoother converges, see [`OMEGA`]), and `P` has full column rank, so `M` is SPD and
//! plain CG applies. Every operation is per row with a fixed summation order, and no
//! reduction depends on how rows are split between threads.
//!
//! When a level fails to set up (no coupled rows, a coarsest system whose Cholesky pivot is not
//! positive), [`Hierarchy::setup`] reports false and the caller uses Jacobi instead.

use rayon::prelude::*;

use super::grid::{CHUNK, RowChunk, counting_sort};
use super::ppe::{Matrix, Value};

/// Largest system solved directly at the coarsest level (a dense Cholesky factor costs n³/6
/// multiply-adds per step: 0.2 M at 200).
pub(crate) const COARSE_MAX: usize = 120;

/// Smallest fine system for which the hierarchy is built; smaller ones use Jacobi (a few
/// hundred unknowns converge in a few dozen Jacobi-PCG iterations).
pub(crate) const FINE_MIN: usize = 2 * COARSE_MAX;

/// Most levels (each divides the cell grid by 2 in each direction).
const MAX_LEVELS: usize = 16;

/// Damping ω of the Jacobi smoother on coupled rows. Every level's matrix is weakly
/// diagonally dominant with a positive diagonal (the PPE by its compressibility term, the
/// coarse ones because aggregation sums rows), so `λ(D⁻¹A) ∈ (0, 2)` and ω < 1 keeps the
/// smoother convergent, which the cycle needs to be positive definite. Measured on the default
/// scene at 32k particles: ω = 0.6, 0.85, 1.0 give 21.2, 20.2, 19.4 CG iterations a step.
const OMEGA: f64 = 0.85;

/// Row index meaning "not aggregated".
const NONE: u32 = u32::MAX;

/// One level's aggregation into the next: `agg[i]` is row i's aggregate (or [`NONE`]) and
/// `members[start[c]..start[c + 1]]` lists aggregate c's rows in ascending order.
#[derive(Default)]
struct Link {
    agg: Vec<u32>,
    start: Vec<u32>,
    members: Vec<u32>,
}

/// One level: its matrix (none for level 0, which is the caller's), smoother weights, cell
/// coordinates of its rows and the link to the next level, plus work vectors.
#[derive(Default)]
struct Level {
    /// Coarse levels keep f64 couplings: they are small (level 1 has about a tenth of the
    /// fine rows, 9 entries a row: 1.4 MB at 128k particles), so they stay in cache and f32
    /// would save no memory traffic.
    a: Matrix<f64>,
    /// `ω / D_i` (coupled rows) or `1 / D_i` (rows without couplings).
    w: Vec<f64>,
    /// Cell coordinates of each row on this level's grid.
    coords: Vec<[u32; 2]>,
    /// Grid size `[nx, ny]` of this level.
    dims: [usize; 2],
    link: Link,
    /// Right-hand side, iterate and residual (levels ≥ 1; level 0 uses the caller's).
    b: Vec<f64>,
    x: Vec<f64>,
    r: Vec<f64>,
    /// The first iterate of a W-cycle's two.
    acc: Vec<f64>,
}

impl Level {
    fn bytes(&self) -> usize {
        self.a.diag.capacity() * 8
            + self.a.off.bytes()
            + (self.w.capacity() + self.b.capacity() + self.x.capacity() + self.r.capacity()) * 8
            + self.coords.capacity() * 8
            + (self.link.agg.capacity() + self.link.start.capacity() + self.link.members.capacity())
                * 4
    }
}

/// The multigrid hierarchy, rebuilt every step with its allocations reused.
#[derive(Default)]
pub(crate) struct Hierarchy {
    levels: Vec<Level>,
    /// Levels in use (the vector keeps allocations of deeper levels from earlier steps).
    used: usize,
    /// Lower Cholesky factor of the coarsest system, row-major `n × n`.
    chol: Vec<f64>,
    /// Scratch: cell → aggregate id.
    table: Vec<u32>,
    /// Scratch: row → cell key.
    key: Vec<u32>,
}

impl Hierarchy {
    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.levels.iter().map(Level::bytes).sum::<usize>()
            + self.chol.capacity() * 8
            + (self.table.capacity() + self.key.capacity()) * 4
    }

    /// Number of levels of the last successful setup (including the fine level).
    pub fn levels(&self) -> usize {
        self.used
    }

    /// Builds the hierarchy for `a`, whose row i lies in cell `coords[i]` of a grid of `dims`
    /// cells (cells at least as large as the longest coupling). Returns false when no useful
    /// hierarchy exists (the system is small, has no coupled rows, or the coarsest system is
    /// not positive definite in floating point); the caller then falls back to Jacobi.
    pub fn setup<V: Value>(
        &mut self,
        a: &Matrix<V>,
        coords: &[[u32; 2]],
        dims: [usize; 2],
    ) -> bool {
        self.used = 0;
        let m = a.diag.len();
        if m < FINE_MIN {
            return false;
        }
        if self.levels.is_empty() {
            self.levels.push(Level::default());
        }
        {
            let l0 = &mut self.levels[0];
            l0.coords.clear();
            l0.coords.extend_from_slice(coords);
            l0.dims = dims;
            smoother_weights(a, &mut l0.w);
        }
        // Level 0 → 1 lumps a cell (factor 1 on the cell grid); further levels 2 × 2 blocks.
        let mut k = 0;
        loop {
            let n = if k == 0 {
                m
            } else {
                self.levels[k].a.diag.len()
            };
            if n <= COARSE_MAX || k + 1 == MAX_LEVELS {
                break;
            }
            if self.levels.len() == k + 1 {
                self.levels.push(Level::default());
            }
            let (lo, hi) = self.levels.split_at_mut(k + 1);
            let Level {
                a: fine_a,
                coords,
                dims,
                link,
                ..
            } = &mut lo[k];
            let scratch = (&mut self.table, &mut self.key);
            let nc = if k == 0 {
                coarsen(a, (coords, *dims), link, &mut hi[0], 1, scratch)
            } else {
                coarsen(fine_a, (coords, *dims), link, &mut hi[0], 2, scratch)
            };
            if nc == 0 {
                break;
            }
            k += 1;
        }
        if k == 0 {
            return false;
        }
        // The coarsest level has no link: its rows are solved directly.
        let last = &mut self.levels[k];
        last.link.agg.clear();
        if !cholesky(&last.a, &mut self.chol) {
            return false;
        }
        self.used = k + 1;
        true
    }

    /// `z = M⁻¹ r = ω D⁻¹ r + P B₁ Pᵀ r`: the fine level's Jacobi term plus the coarse
    /// correction, added (a fixed symmetric positive definite linear map, see the module
    /// header); returns `r · z` (per-chunk partial sums in chunk order), which CG needs next.
    /// The fine level is read twice: the restriction, then one pass that forms z from the
    /// Jacobi term and the prolonged correction and takes the dot product.
    pub fn apply(&mut self, r: &[f64], z: &mut [f64]) -> f64 {
        let (l0, rest) = self.levels[..self.used].split_first_mut().unwrap();
        coarse_correction(&l0.link, r, rest, &self.chol);
        let (w, agg, xc) = (&l0.w, &l0.link.agg, &rest[0].x);
        let part = |k: usize, zc: &mut [f64]| {
            let o = k * CHUNK;
            let mut rz = 0.0;
            for (t, z) in zc.iter_mut().enumerate() {
                let i = o + t;
                let g = agg[i];
                *z = if g == NONE {
                    w[i] * r[i]
                } else {
                    w[i] * r[i] + xc[g as usize]
                };
                rz += r[i] * *z;
            }
            rz
        };
        let parts: Vec<f64> = if z.len() <= SERIAL_MAX {
            z.chunks_mut(CHUNK)
                .enumerate()
                .map(|(k, c)| part(k, c))
                .collect()
        } else {
            z.par_chunks_mut(CHUNK)
                .enumerate()
                .map(|(k, c)| part(k, c))
                .collect()
        };
        parts.into_iter().fold(0.0, |a, b| a + b)
    }
}

/// Sets `rest[0].x = B Pᵀ r` (`P` given by `link`), `B` the approximate inverse of
/// `rest[0]`'s matrix: the direct solve on the coarsest level, else a W-cycle (two
/// iterations of the level's cycle from zero, `B = 2C − C A C` for the cycle `C`).
fn coarse_correction(link: &Link, r: &[f64], rest: &mut [Level], chol: &[f64]) {
    let (c, deeper) = rest.split_first_mut().unwrap();
    restrict(link, r, &mut c.b);
    if deeper.is_empty() {
        cholesky_solve(chol, &c.b, &mut c.x);
        return;
    }
    cycle(c, deeper, chol);
    // Second iteration on the error equation: x += C (b − A x) (b is not needed after).
    c.acc.clear();
    c.acc.extend_from_slice(&c.x);
    residual(&c.a, &c.acc, &c.b, &mut c.r);
    std::mem::swap(&mut c.b, &mut c.r);
    cycle(c, deeper, chol);
    c.x.iter_mut().zip(&c.acc).for_each(|(x, a)| *x += a);
}

/// One cycle on level `c` (`c.b` → `c.x`, zero initial guess), `deeper` the levels below.
fn cycle(c: &mut Level, deeper: &mut [Level], chol: &[f64]) {
    smooth_from_zero(&c.w, &c.b, &mut c.x);
    residual(&c.a, &c.x, &c.b, &mut c.r);
    coarse_correction(&c.link, &c.r, deeper, chol);
    prolong(&c.link, &deeper[0].x, &mut c.x);
    residual(&c.a, &c.x, &c.b, &mut c.r);
    add_scaled(&c.w, &c.r, &mut c.x);
}

/// `w_i = ω / D_i` on rows with couplings, `1 / D_i` on rows without (solved exactly).
fn smoother_weights<V: Value>(a: &Matrix<V>, w: &mut Vec<f64>) {
    w.resize(a.diag.len(), 0.0);
    w.par_chunks_mut(CHUNK)
        .zip(a.off.chunks.par_iter())
        .enumerate()
        .for_each(|(k, (wc, ch))| {
            for (t, wt) in wc.iter_mut().enumerate() {
                let d = a.diag[k * CHUNK + t];
                let coupled = ch.offs[t + 1] > ch.offs[t];
                let d = if d > 0.0 { d } else { 1.0 };
                *wt = if coupled { OMEGA / d } else { 1.0 / d };
            }
        });
}

/// Labels the rows of a level (matrix `a`, row cells `coords` on a grid of `[nx, ny]`) by
/// aggregate for the next level `coarse`, into `link`: the
/// coupled rows of one block of `factor × factor` cells form one aggregate, numbered by the
/// block's row-major index. Fills `link`, `coarse.coords` and `coarse.dims`; returns the
/// number of aggregates.
fn aggregate<V: Value>(
    a: &Matrix<V>,
    (coords, [nx, ny]): (&[[u32; 2]], [usize; 2]),
    link: &mut Link,
    coarse: &mut Level,
    factor: usize,
    (table, key): (&mut Vec<u32>, &mut Vec<u32>),
) -> usize {
    let (cx, cy) = (nx.div_ceil(factor), ny.div_ceil(factor));
    coarse.dims = [cx, cy];
    let f = factor as u32;
    let m = a.diag.len();
    key.clear();
    key.resize(m, NONE);
    key.par_chunks_mut(CHUNK)
        .zip(a.off.chunks.par_iter())
        .enumerate()
        .for_each(|(k, (kc, ch))| {
            for (t, kt) in kc.iter_mut().enumerate() {
                if ch.offs[t + 1] > ch.offs[t] {
                    let [x, y] = coords[k * CHUNK + t];
                    *kt = (y / f) * cx as u32 + x / f;
                }
            }
        });
    table.clear();
    table.resize(cx * cy, NONE);
    for &c in key.iter() {
        if c != NONE {
            table[c as usize] = 0;
        }
    }
    coarse.coords.clear();
    let mut nc = 0u32;
    for (c, t) in table.iter_mut().enumerate() {
        if *t == 0 {
            *t = nc;
            nc += 1;
            coarse.coords.push([(c % cx) as u32, (c / cx) as u32]);
        }
    }
    link.agg.clear();
    link.agg.extend(
        key.iter()
            .map(|&c| if c == NONE { NONE } else { table[c as usize] }),
    );
    // Members of each aggregate in ascending row order; unaggregated rows sort last (key
    // nc) and are never read.
    key.clear();
    key.extend(link.agg.iter().map(|&g| if g == NONE { nc } else { g }));
    counting_sort(key, nc as usize + 1, &mut link.start, &mut link.members);
    nc as usize
}

/// Builds the next level `coarse` from a level's matrix `a` and row cells: aggregation
/// ([`aggregate`]), the Galerkin matrix, smoother weights and work vectors. Returns the number
/// of aggregates (0: no coupled row, no coarser level).
fn coarsen<V: Value>(
    a: &Matrix<V>,
    cells: (&[[u32; 2]], [usize; 2]),
    link: &mut Link,
    coarse: &mut Level,
    factor: usize,
    scratch: (&mut Vec<u32>, &mut Vec<u32>),
) -> usize {
    let nc = aggregate(a, cells, link, coarse, factor, scratch);
    if nc == 0 {
        return 0;
    }
    galerkin(a, link, &coarse.coords, &mut coarse.a);
    smoother_weights(&coarse.a, &mut coarse.w);
    for v in [&mut coarse.b, &mut coarse.x, &mut coarse.r] {
        v.resize(nc, 0.0);
    }
    nc
}

/// Coarse matrix `Pᵀ A P` of plain aggregation: `D_I = Σ_{i∈I} D_i − Σ_{i,j∈I} N_ij` and
/// `N_IJ = Σ_{i∈I, j∈J} N_ij`, rows built in parallel, each sum in member order. `coords`
/// are the aggregates' blocks on the coarse grid. Every coupling joins neighbouring blocks,
/// so the entries of row I are summed into the 3 × 3 blocks around I's own without a search
/// (the middle one is `Σ N_ij` inside I) and written in block order; a coupling to a block
/// further away, which the cell sizes rule out, would still be summed, after them.
fn galerkin<V: Value>(a: &Matrix<V>, link: &Link, coords: &[[u32; 2]], out: &mut Matrix<f64>) {
    let nc = link.start.len() - 2;
    out.diag.resize(nc, 0.0);
    let mut diag = std::mem::take(&mut out.diag);
    out.off
        .build(0, nc, &mut diag, |c, ch: &mut RowChunk<f64>, d| {
            let [cx, cy] = coords[c];
            let mut sum = [0.0f64; 9];
            let mut id = [NONE; 9];
            let far_start = ch.cols.len();
            let mut dd = 0.0;
            let (s, e) = (link.start[c] as usize, link.start[c + 1] as usize);
            for &i in &link.members[s..e] {
                let i = i as usize;
                dd += a.diag[i];
                let (cols, vals) = a.off.chunks[i / CHUNK].row(i % CHUNK);
                for (&j, &v) in cols.iter().zip(vals) {
                    let v: f64 = v.into();
                    let g = link.agg[j as usize];
                    if g == NONE {
                        continue;
                    }
                    let [gx, gy] = coords[g as usize];
                    let (sx, sy) = (
                        gx.wrapping_sub(cx).wrapping_add(1),
                        gy.wrapping_sub(cy).wrapping_add(1),
                    );
                    if sx < 3 && sy < 3 {
                        let k = (sy * 3 + sx) as usize;
                        sum[k] += v;
                        id[k] = g;
                    } else {
                        match ch.cols[far_start..].iter().position(|&q| q == g) {
                            Some(p) => ch.vals[far_start + p] += v,
                            None => {
                                ch.cols.push(g);
                                ch.vals.push(v);
                            }
                        }
                    }
                }
            }
            *d = dd - sum[4];
            for k in [0, 1, 2, 3, 5, 6, 7, 8] {
                if id[k] != NONE {
                    ch.cols.push(id[k]);
                    ch.vals.push(sum[k]);
                }
            }
        });
    out.diag = diag;
}

/// Levels with at most this many rows run their per-row loops on the calling thread (the
/// coarse levels: a few microseconds of work, less than handing chunks to other threads).
const SERIAL_MAX: usize = 4096;

/// Runs `f(k, chunk)` over the [`CHUNK`]-row chunks of `out`, in parallel for long vectors.
/// Each row's value depends only on its own inputs, so the split never changes the result.
fn each_chunk<T: Send>(out: &mut [T], f: impl Fn(usize, &mut [T]) + Sync) {
    if out.len() <= SERIAL_MAX {
        out.chunks_mut(CHUNK).enumerate().for_each(|(k, c)| f(k, c));
    } else {
        out.par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(k, c)| f(k, c));
    }
}

/// `x = w ⊙ b`: one damped Jacobi sweep from a zero guess.
fn smooth_from_zero(w: &[f64], b: &[f64], x: &mut [f64]) {
    each_chunk(x, |k, xc| {
        let o = k * CHUNK;
        for (t, x) in xc.iter_mut().enumerate() {
            *x = w[o + t] * b[o + t];
        }
    });
}

/// `x += w ⊙ r`.
fn add_scaled(w: &[f64], r: &[f64], x: &mut [f64]) {
    each_chunk(x, |k, xc| {
        let o = k * CHUNK;
        for (t, x) in xc.iter_mut().enumerate() {
            *x += w[o + t] * r[o + t];
        }
    });
}

/// `r = b − A x`.
fn residual(a: &Matrix<f64>, x: &[f64], b: &[f64], r: &mut [f64]) {
    each_chunk(r, |k, rc| {
        let ch = &a.off.chunks[k];
        let base = k * CHUNK;
        for (t, rt) in rc.iter_mut().enumerate() {
            let i = base + t;
            let (cols, vals) = ch.row(t);
            let mut s = b[i] - a.diag[i] * x[i];
            for (&c, &v) in cols.iter().zip(vals) {
                s += v * x[c as usize];
            }
            *rt = s;
        }
    });
}

/// `b_c[I] = Σ_{i∈I} r_i` (`Pᵀ r`), in member order.
fn restrict(link: &Link, r: &[f64], bc: &mut [f64]) {
    let (start, members) = (&link.start, &link.members);
    each_chunk(bc, |k, out| {
        for (t, o) in out.iter_mut().enumerate() {
            let c = k * CHUNK + t;
            let (s, e) = (start[c] as usize, start[c + 1] as usize);
            *o = members[s..e].iter().map(|&i| r[i as usize]).sum();
        }
    });
}

/// `x += P x_c`.
fn prolong(link: &Link, xc: &[f64], x: &mut [f64]) {
    let agg = &link.agg;
    each_chunk(x, |k, out| {
        for (t, o) in out.iter_mut().enumerate() {
            let g = agg[k * CHUNK + t];
            if g != NONE {
                *o += xc[g as usize];
            }
        }
    });
}

/// Dense lower Cholesky factor of `a` into `l` (row-major); false when a pivot is not
/// positive and finite.
fn cholesky(a: &Matrix<f64>, l: &mut Vec<f64>) -> bool {
    let n = a.diag.len();
    l.clear();
    l.resize(n * n, 0.0);
    for i in 0..n {
        l[i * n + i] = a.diag[i];
        let (cols, vals) = a.off.chunks[i / CHUNK].row(i % CHUNK);
        for (&j, &v) in cols.iter().zip(vals) {
            l[i * n + j as usize] -= v;
        }
    }
    for j in 0..n {
        let (rowj, below) = l[j * n..].split_at_mut(n);
        let mut d = rowj[j];
        for v in &rowj[..j] {
            d -= v * v;
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        rowj[j] = d;
        // Rows below j: l_ij = (a_ij − Σ_k l_ik l_jk) / l_jj.
        for rowi in below.chunks_mut(n) {
            let mut s = rowi[j];
            for (a, b) in rowi[..j].iter().zip(&rowj[..j]) {
                s -= a * b;
            }
            rowi[j] = s / d;
        }
    }
    true
}

/// Solves `L Lᵀ x = b` with the factor of [`cholesky`].
fn cholesky_solve(l: &[f64], b: &[f64], x: &mut [f64]) {
    let n = b.len();
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = x[i];
        for k in i + 1..n {
            s -= l[k * n + i] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::super::ppe::{CgWork, solve, solve_multigrid};
    use super::*;

    /// A `n × n` grid Laplacian with a 21-point stencil (offsets up to 2 in x and y inside
    /// radius 2.5, weights 1/|d| — wide like the PPE's), a small diagonal shift, Dirichlet
    /// rows (identity, columns dropped) on the top row as at a free surface, plus the cells
    /// (side 3 nodes) of the rows.
    fn grid_system(n: usize) -> (Matrix<f64>, Vec<[u32; 2]>, [usize; 2]) {
        let m = n * n;
        let dirichlet = |i: usize| i / n == n - 1;
        let mut a = Matrix::<f64>::default();
        let mut diag = vec![0.0; m];
        a.off.build(0, m, &mut diag, |i, ch, d| {
            if dirichlet(i) {
                *d = 1.0;
                return;
            }
            let (x, y) = ((i % n) as i64, (i / n) as i64);
            let mut s = 1e-6;
            for dy in -2i64..=2 {
                for dx in -2i64..=2 {
                    let r2 = (dx * dx + dy * dy) as f64;
                    if r2 == 0.0 || r2 > 6.25 {
                        continue;
                    }
                    let w = 1.0 / r2.sqrt();
                    s += w;
                    let (u, v) = (x + dx, y + dy);
                    if u < 0 || v < 0 || u >= n as i64 || v >= n as i64 {
                        continue;
                    }
                    let j = (v as usize) * n + u as usize;
                    if !dirichlet(j) {
                        ch.cols.push(j as u32);
                        ch.vals.push(w);
                    }
                }
            }
            *d = s;
        });
        a.diag = diag;
        let coords = (0..m)
            .map(|i| [(i % n / 3) as u32, (i / n / 3) as u32])
            .collect();
        (a, coords, [n.div_ceil(3), n.div_ceil(3)])
    }

    fn rhs(m: usize) -> Vec<f64> {
        (0..m)
            .map(|i| ((i as f64) * 0.37).sin() + 0.5 * ((i as f64) * 0.011).cos())
            .collect()
    }

    /// Dense `Pᵀ A P` of a level's matrix and link (the definition, entry by entry).
    fn dense_galerkin<V: Value>(a: &Matrix<V>, link: &Link) -> Vec<Vec<f64>> {
        let nc = link.start.len() - 2;
        let mut g = vec![vec![0.0; nc]; nc];
        for (i, &gi) in link.agg.iter().enumerate() {
            if gi == NONE {
                continue;
            }
            g[gi as usize][gi as usize] += a.diag[i];
            let (cols, vals) = a.off.chunks[i / CHUNK].row(i % CHUNK);
            for (&j, &v) in cols.iter().zip(vals) {
                let gj = link.agg[j as usize];
                if gj != NONE {
                    g[gi as usize][gj as usize] -= v.into();
                }
            }
        }
        g
    }

    /// `Matrix` as a dense `D − N`.
    fn dense(a: &Matrix<f64>) -> Vec<Vec<f64>> {
        let n = a.diag.len();
        let mut d = vec![vec![0.0; n]; n];
        for i in 0..n {
            d[i][i] = a.diag[i];
            let (cols, vals) = a.off.chunks[i / CHUNK].row(i % CHUNK);
            for (&j, &v) in cols.iter().zip(vals) {
                d[i][j as usize] -= v;
            }
        }
        d
    }

    fn assert_close(got: &[Vec<f64>], want: &[Vec<f64>]) {
        let scale = want.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        for (r, (g, w)) in got.iter().zip(want).enumerate() {
            for (c, (g, w)) in g.iter().zip(w).enumerate() {
                assert!(
                    (g - w).abs() <= 1e-12 * scale,
                    "entry ({r}, {c}): {g} vs {w}"
                );
            }
        }
    }

    #[test]
    fn coarse_matrices_are_the_galerkin_products() {
        let (a, coords, dims) = grid_system(60);
        let mut h = Hierarchy::default();
        assert!(h.setup(&a, &coords, dims));
        assert!(h.levels() >= 3, "{} levels", h.levels());
        assert_close(
            &dense(&h.levels[1].a),
            &dense_galerkin(&a, &h.levels[0].link),
        );
        for k in 1..h.levels() - 1 {
            let want = dense_galerkin(&h.levels[k].a, &h.levels[k].link);
            assert_close(&dense(&h.levels[k + 1].a), &want);
        }
        // A coupling between blocks that are not neighbours (which the cell sizes rule out in
        // the solver) is still summed: rows 0 and m − 1 of a 30 × 30 grid, 10 cells apart.
        let (mut a, coords, dims) = grid_system(30);
        let m = a.diag.len();
        let far = (m - 31) as u32;
        a.off.chunks[0].cols.insert(0, far);
        a.off.chunks[0].vals.insert(0, 0.5);
        for o in &mut a.off.chunks[0].offs[1..] {
            *o += 1;
        }
        let (k, r) = (far as usize / CHUNK, far as usize % CHUNK);
        let at = a.off.chunks[k].offs[r] as usize;
        a.off.chunks[k].cols.insert(at, 0);
        a.off.chunks[k].vals.insert(at, 0.5);
        for o in &mut a.off.chunks[k].offs[r + 1..] {
            *o += 1;
        }
        a.diag[0] += 0.5;
        a.diag[far as usize] += 0.5;
        let mut h = Hierarchy::default();
        assert!(h.setup(&a, &coords, dims));
        let got = dense(&h.levels[1].a);
        let want = dense_galerkin(&a, &h.levels[0].link);
        let (g0, gf) = (
            h.levels[0].link.agg[0] as usize,
            h.levels[0].link.agg[far as usize] as usize,
        );
        assert_eq!(want[g0][gf], -0.5);
        assert_close(&got, &want);
    }

    #[test]
    fn the_cycle_is_symmetric_and_positive() {
        let (a, coords, dims) = grid_system(60);
        let m = a.diag.len();
        let mut h = Hierarchy::default();
        assert!(h.setup(&a, &coords, dims));
        assert!(h.levels() >= 3, "{} levels", h.levels());
        let u = rhs(m);
        let v: Vec<f64> = (0..m).map(|i| ((i * i) as f64 * 0.013).cos()).collect();
        let (mut mu, mut mv) = (vec![0.0; m], vec![0.0; m]);
        h.apply(&u, &mut mu);
        h.apply(&v, &mut mv);
        let dot = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(a, b)| a * b).sum::<f64>();
        let (vmu, umv) = (dot(&v, &mu), dot(&u, &mv));
        assert!(
            (vmu - umv).abs() <= 1e-10 * vmu.abs().max(umv.abs()),
            "{vmu} vs {umv}"
        );
        assert!(dot(&u, &mu) > 0.0 && dot(&v, &mv) > 0.0);
    }

    #[test]
    fn iterations_do_not_grow_with_the_size() {
        let mut its = Vec::new();
        for n in [40, 80, 160, 320] {
            let (a, coords, dims) = grid_system(n);
            let m = a.diag.len();
            let b = rhs(m);
            let mut h = Hierarchy::default();
            assert!(h.setup(&a, &coords, dims));
            let mut x = vec![0.0; m];
            let res = solve_multigrid(&a, &b, &mut x, 1e-8, 500, &mut CgWork::default(), &mut h);
            assert!(res.converged, "{res:?}");
            let mut xj = vec![0.0; m];
            let rj = solve(&a, &b, &mut xj, 1e-8, 20000, &mut CgWork::default());
            assert!(rj.converged, "{rj:?}");
            let scale = xj.iter().fold(0.0f64, |s, v| s.max(v.abs()));
            let diff = x
                .iter()
                .zip(&xj)
                .fold(0.0f64, |s, (p, q)| s.max((p - q).abs()));
            eprintln!(
                "{n}²: {} levels, multigrid {} it, jacobi {} it, max diff {:.1e} of {scale:.2e}",
                h.levels(),
                res.iterations,
                rj.iterations,
                diff
            );
            assert!(diff < 1e-5 * scale);
            its.push(res.iterations);
        }
        // Measured: 23, 24, 23, 23 iterations (Jacobi: 63, 105, 192, 359).
        assert!(
            its.iter().all(|&i| i <= 30) && its[3] <= its[0] + 4,
            "{its:?}"
        );
    }

    #[test]
    fn the_hierarchy_is_thread_count_independent() {
        let (a, coords, dims) = grid_system(100);
        let m = a.diag.len();
        let b = rhs(m);
        let run = |threads: usize| {
            crate::testing::on_threads(threads, || {
                let mut h = Hierarchy::default();
                assert!(h.setup(&a, &coords, dims));
                let mut x = vec![0.0; m];
                let r = solve_multigrid(&a, &b, &mut x, 1e-9, 500, &mut CgWork::default(), &mut h);
                (x, r.iterations)
            })
        };
        let (x1, i1) = run(1);
        let (x2, i2) = run(2);
        assert_eq!(i1, i2);
        assert!(x1.iter().zip(&x2).all(|(p, q)| p.to_bits() == q.to_bits()));
    }

    #[test]
    fn degenerate_systems_fall_back() {
        // All Dirichlet (identity): no coupled row, no hierarchy.
        let m = 1000;
        let mut a: Matrix = Matrix {
            diag: vec![1.0; m],
            ..Matrix::default()
        };
        a.off.build(0, m, &mut vec![(); m], |_, _, _| {});
        let coords = vec![[0u32, 0u32]; m];
        let mut h = Hierarchy::default();
        assert!(!h.setup(&a, &coords, [1, 1]));
        // Too small a system, a single particle.
        let (a, coords, dims) = grid_system(10);
        assert!(!h.setup(&a, &coords, dims));
        let mut one: Matrix = Matrix {
            diag: vec![2.0],
            ..Matrix::default()
        };
        one.off.build(0, 1, &mut [()], |_, _, _| {});
        assert!(!h.setup(&one, &[[0, 0]], [1, 1]));
        // Every cell in one cell: one aggregate, solved directly after one level.
        let (a, _, _) = grid_system(30);
        let coords = vec![[0u32, 0u32]; a.diag.len()];
        assert!(h.setup(&a, &coords, [1, 1]));
        let b = rhs(a.diag.len());
        let mut x = vec![0.0; b.len()];
        let r = solve_multigrid(&a, &b, &mut x, 1e-8, 2000, &mut CgWork::default(), &mut h);
        assert!(r.converged, "{r:?}");
        // Isolated rows (couplings removed both ways) amid a coupled system.
        let (mut a, coords, dims) = grid_system(40);
        let cut = [5u32, 17, 300];
        for (k, ch) in a.off.chunks.iter_mut().enumerate() {
            for t in 0..ch.offs.len() - 1 {
                let row = (k * CHUNK + t) as u32;
                let (s, e) = (ch.offs[t] as usize, ch.offs[t + 1] as usize);
                for q in s..e {
                    if cut.contains(&row) || cut.contains(&ch.cols[q]) {
                        ch.vals[q] = 0.0;
                    }
                }
            }
        }
        assert!(h.setup(&a, &coords, dims));
        let b = rhs(a.diag.len());
        let mut x = vec![0.0; b.len()];
        let r = solve_multigrid(&a, &b, &mut x, 1e-8, 2000, &mut CgWork::default(), &mut h);
        assert!(r.converged, "{r:?}");
    }
}
