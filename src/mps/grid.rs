//! Cell-list neighbour search and the chunked row storage shared by neighbour lists and the
//! pressure matrix.
//!
//! Rows are grouped in fixed chunks of [`CHUNK`] rows. Each chunk is built and read by one
//! rayon task, and any reduction over rows sums per-chunk partial results in chunk order, so
//! results never depend on the thread count.

use rayon::prelude::*;

/// Rows per chunk: the unit of parallel work and of fixed-order reductions.
pub const CHUNK: usize = 256;

/// A uniform cell grid over a fixed box, with particles counting-sorted by cell. A cell is
/// `1 / sub` of the search radius wide, so a particle's candidates lie in the `2 sub + 1`
/// cells square around its own; `sub × sub` cells form a block as wide as the radius.
#[derive(Default)]
pub(crate) struct Cells {
    origin: [f64; 2],
    inv: f64,
    sub: usize,
    nx: usize,
    ny: usize,
    /// `start[c]..start[c + 1]` indexes `items` for cell c.
    start: Vec<u32>,
    items: Vec<u32>,
    cell_of: Vec<u32>,
}

impl Cells {
    /// A grid covering `[lo, hi]` for searches of radius `radius`, in cells of side
    /// `radius / sub`.
    pub fn new(lo: [f64; 2], hi: [f64; 2], radius: f64, sub: usize) -> Cells {
        let size = radius / sub as f64;
        let blocks = |len: f64| ((len / radius).ceil() as usize).max(1);
        // Whole blocks: the grid's cells are exactly the blocks' (the block of a cell is its
        // coordinates divided by `sub`).
        let nx = blocks(hi[0] - lo[0]) * sub;
        let ny = blocks(hi[1] - lo[1]) * sub;
        Cells {
            origin: lo,
            inv: 1.0 / size,
            sub,
            nx,
            ny,
            ..Cells::default()
        }
    }

    /// Cell coordinates of a point, clamped to the grid (points outside act as if on its edge;
    /// the solver removes fluid leaving the tank before that matters).
    #[inline]
    pub fn coords(&self, p: [f64; 2]) -> (usize, usize) {
        let cx = ((p[0] - self.origin[0]) * self.inv).floor();
        let cy = ((p[1] - self.origin[1]) * self.inv).floor();
        let cx = if cx.is_nan() {
            0.0
        } else {
            cx.clamp(0.0, (self.nx - 1) as f64)
        };
        let cy = if cy.is_nan() {
            0.0
        } else {
            cy.clamp(0.0, (self.ny - 1) as f64)
        };
        (cx as usize, cy as usize)
    }

    /// Linear cell index.
    #[inline]
    pub fn cell(&self, p: [f64; 2]) -> u32 {
        let (cx, cy) = self.coords(p);
        (cy * self.nx + cx) as u32
    }

    /// Block coordinates of a point: those of the block of `sub × sub` cells, as wide as
    /// the radius, around its cell.
    #[inline]
    pub fn block_coords(&self, p: [f64; 2]) -> (usize, usize) {
        let (cx, cy) = self.coords(p);
        (cx / self.sub, cy / self.sub)
    }

    /// Grid size `[nx, ny]` in blocks.
    pub fn block_dims(&self) -> [usize; 2] {
        [self.nx / self.sub, self.ny / self.sub]
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }

    /// Bytes held by the cell lists.
    pub fn bytes(&self) -> usize {
        (self.start.capacity() + self.items.capacity() + self.cell_of.capacity()) * 4
    }

    /// Counting sort of all particles by cell (stable: ascending index inside a cell).
    pub fn rebuild(&mut self, pos: &[[f64; 2]]) {
        let ncell = self.len();
        let mut cell_of = std::mem::take(&mut self.cell_of);
        cell_of.clear();
        cell_of.par_extend(pos.par_iter().with_min_len(4096).map(|&p| self.cell(p)));
        counting_sort(&cell_of, ncell, &mut self.start, &mut self.items);
        self.cell_of = cell_of;
    }

    /// Calls `f(run)` for each row of the square of `2 sub + 1` cells a side around `p`,
    /// bottom to top: `run` lists the particle indices of the row's cells, left to right
    /// (each cell's in ascending order).
    #[inline]
    pub fn for_each_candidate_run(&self, p: [f64; 2], mut f: impl FnMut(&[u32])) {
        let (cx, cy) = self.coords(p);
        let s = self.sub;
        let x0 = cx.saturating_sub(s);
        let x1 = (cx + s).min(self.nx - 1);
        for y in cy.saturating_sub(s)..=(cy + s).min(self.ny - 1) {
            // The cells of a row are contiguous in `items`.
            let a = self.start[y * self.nx + x0] as usize;
            let b = self.start[y * self.nx + x1 + 1] as usize;
            f(&self.items[a..b]);
        }
    }
}

/// Stable counting sort: on return `items[start[c]..start[c+1]]` lists, in ascending order,
/// the indices k with `key[k] == c`.
pub(crate) fn counting_sort(key: &[u32], nkeys: usize, start: &mut Vec<u32>, items: &mut Vec<u32>) {
    start.clear();
    start.resize(nkeys + 1, 0);
    for &c in key {
        start[c as usize + 1] += 1;
    }
    for c in 0..nkeys {
        start[c + 1] += start[c];
    }
    items.clear();
    items.resize(key.len(), 0);
    let mut fill = start[..nkeys].to_vec();
    for (k, &c) in key.iter().enumerate() {
        items[fill[c as usize] as usize] = k as u32;
        fill[c as usize] += 1;
    }
}

/// One chunk of rows in compressed-row form.
#[derive(Default, Clone)]
pub(crate) struct RowChunk<T> {
    /// `offs[r]..offs[r + 1]` indexes `cols`/`vals` for the chunk's row r.
    pub offs: Vec<u32>,
    pub cols: Vec<u32>,
    pub vals: Vec<T>,
}

impl<T> RowChunk<T> {
    fn clear(&mut self) {
        self.offs.clear();
        self.offs.push(0);
        self.cols.clear();
        self.vals.clear();
    }

    /// Closes the current row.
    #[inline]
    pub fn end_row(&mut self) {
        self.offs.push(self.cols.len() as u32);
    }

    /// Column indices and values of row r.
    #[inline]
    pub fn row(&self, r: usize) -> (&[u32], &[T]) {
        let (a, b) = (self.offs[r] as usize, self.offs[r + 1] as usize);
        (&self.cols[a..b], &self.vals[a..b])
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.offs.capacity() * 4 + self.cols.capacity() * 4 + self.vals.capacity() * size_of::<T>()
    }
}

/// Rows `first..first + rows` in chunks of [`CHUNK`] rows, allocations reused between builds.
#[derive(Default)]
pub(crate) struct Rows<T> {
    pub first: usize,
    pub rows: usize,
    pub chunks: Vec<RowChunk<T>>,
}

impl<T: Send + Sync + Default + Clone> Rows<T> {
    /// Rebuilds rows `first..first + rows`; `fill(i, chunk, out_i)` pushes row i's entries into
    /// the chunk (the row is closed after it returns) and may set the row's output value
    /// `out[i - first]`. Chunks are built in parallel.
    pub fn build<O: Send>(
        &mut self,
        first: usize,
        rows: usize,
        out: &mut [O],
        fill: impl Fn(usize, &mut RowChunk<T>, &mut O) + Sync,
    ) {
        assert_eq!(out.len(), rows);
        self.first = first;
        self.rows = rows;
        let nchunks = rows.div_ceil(CHUNK);
        self.chunks.resize_with(nchunks, RowChunk::default);
        self.chunks
            .par_iter_mut()
            .zip(out.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(k, (ch, o))| {
                ch.clear();
                let a = first + k * CHUNK;
                for (r, o) in o.iter_mut().enumerate() {
                    fill(a + r, ch, o);
                    ch.end_row();
                }
            });
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.chunks.iter().map(RowChunk::bytes).sum()
    }
}

/// Runs `f(i, cols, vals, out_i)` for every row i of `rows`, in parallel by chunk, where
/// `out` holds one value per row (`out[r]` belongs to row `rows.first + r`).
pub(crate) fn for_rows<T: Sync, O: Send>(
    rows: &Rows<T>,
    out: &mut [O],
    f: impl Fn(usize, &[u32], &[T], &mut O) + Sync,
) {
    debug_assert_eq!(out.len(), rows.rows);
    out.par_chunks_mut(CHUNK)
        .zip(rows.chunks.par_iter())
        .enumerate()
        .for_each(|(k, (o, ch))| {
            let base = rows.first + k * CHUNK;
            for (r, o) in o.iter_mut().enumerate() {
                let (c, v) = ch.row(r);
                f(base + r, c, v, o);
            }
        });
}

/// Neighbour lists: for each row particle i, the indices j ≠ i with `|r_j − r_i| < radius`,
/// split in two parts: first those closer than an inner radius, then the others, each part
/// in the order of the candidates (so a pass over the inner part sums its pairs in the same
/// order as a pass over the whole list would).
#[derive(Default)]
pub(crate) struct Neighbours {
    pub rows: Rows<()>,
    /// Per row, the length of its inner part.
    inner: Vec<u32>,
}

impl Neighbours {
    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.rows.bytes() + self.inner.capacity() * 4
    }

    /// Row i's neighbours and the length `k` of the part a pass reads: the inner part when
    /// `inner` (the caller knows it holds every pair the pass needs), else the whole row.
    #[inline]
    pub fn row(&self, i: usize, inner: bool) -> (&[u32], usize) {
        let r = i - self.rows.first;
        let (cols, _) = self.rows.chunks[r / CHUNK].row(r % CHUNK);
        (cols, self.part(r, cols, inner))
    }

    #[inline]
    fn part(&self, r: usize, cols: &[u32], inner: bool) -> usize {
        if inner {
            self.inner[r] as usize
        } else {
            cols.len()
        }
    }

    /// Runs `f(i, cols, k, out_i)` for every row i, in parallel by chunk: `cols` is the whole
    /// list and `k` as in [`Neighbours::row`]; `out[r]` belongs to row `rows.first + r`.
    pub fn for_rows<O: Send>(
        &self,
        inner: bool,
        out: &mut [O],
        f: impl Fn(usize, &[u32], usize, &mut O) + Sync,
    ) {
        let first = self.rows.first;
        for_rows(&self.rows, out, |i, cols, _, o| {
            f(i, cols, self.part(i - first, cols, inner), o)
        });
    }
}

/// Builds neighbour lists for particles `first..pos.len()` from `cells` (rebuilt for `pos`):
/// neighbours closer than `radius`, those closer than `inner` (at most `radius`) first.
pub(crate) fn neighbours(
    out: &mut Neighbours,
    cells: &Cells,
    pos: &[[f64; 2]],
    first: usize,
    radius: f64,
    inner: f64,
) {
    let (r2, ri2) = (radius * radius, inner * inner);
    let rows = pos.len() - first;
    out.inner.resize(rows, 0);
    out.rows.build(first, rows, &mut out.inner, |i, ch, o| {
        let pi = pos[i];
        let a = ch.cols.len();
        cells.for_each_candidate_run(pi, |run| ch.cols.extend_from_slice(run));
        let total = ch.cols.len() - a;
        OUTER.with_borrow_mut(|outer| {
            if outer.len() < total {
                outer.resize(total, 0);
            }
            // Branch-free compaction into two parts: every candidate is written at the end of
            // both (the inner part in place, the outer one aside), and each end advances past
            // it only if it belongs there. Inside a disordered fluid the tests are a coin toss
            // for a branch predictor.
            let cols = &mut ch.cols;
            let (mut lo, mut ho) = (a, 0);
            for k in a..a + total {
                let j = cols[k];
                let dx = pos[j as usize][0] - pi[0];
                let dy = pos[j as usize][1] - pi[1];
                let d2 = dx * dx + dy * dy;
                let listed = (d2 < r2) & (j as usize != i);
                let close = listed & (d2 < ri2);
                cols[lo] = j;
                outer[ho] = j;
                lo += usize::from(close);
                ho += usize::from(listed & !close);
            }
            cols.truncate(lo);
            cols.extend_from_slice(&outer[..ho]);
            *o = (lo - a) as u32;
        });
        ch.vals.resize(ch.cols.len(), ());
    });
}

thread_local! {
    /// Scratch of [`neighbours`]: the outer part of the row being built.
    static OUTER: std::cell::RefCell<Vec<u32>> = const { std::cell::RefCell::new(Vec::new()) };
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Checks the two-part lists of every particle against a brute-force search: the same
    /// members in each part, in (cell row, cell column, index) order.
    fn check_against_brute_force(
        pos: &[[f64; 2]],
        r: f64,
        split: f64,
        sub: usize,
    ) -> Result<(), TestCaseError> {
        let mut cells = Cells::new([0.0, 0.0], [1.0, 0.5], r, sub);
        cells.rebuild(pos);
        let mut nb = Neighbours::default();
        let ri = r * split;
        neighbours(&mut nb, &cells, pos, 0, r, ri);
        let d2 =
            |i: usize, j: usize| (pos[j][0] - pos[i][0]).powi(2) + (pos[j][1] - pos[i][1]).powi(2);
        for i in 0..pos.len() {
            let (got, inner) = nb.row(i, true);
            // Each part lists its neighbours in ascending order within a cell, cells bottom to
            // top and left to right: sorted by (cell row, cell column, index).
            let key = |&j: &u32| {
                let (cx, cy) = cells.coords(pos[j as usize]);
                (cy, cx, j)
            };
            let within = |j: usize, lo: f64, hi: f64| j != i && d2(i, j) >= lo && d2(i, j) < hi;
            let want_in: Vec<u32> = (0..pos.len())
                .filter(|&j| within(j, 0.0, ri * ri))
                .map(|j| j as u32)
                .collect();
            let want_out: Vec<u32> = (0..pos.len())
                .filter(|&j| within(j, ri * ri, r * r))
                .map(|j| j as u32)
                .collect();
            let (got_in, got_out) = got.split_at(inner);
            prop_assert!(got_in.windows(2).all(|w| key(&w[0]) < key(&w[1])));
            prop_assert!(got_out.windows(2).all(|w| key(&w[0]) < key(&w[1])));
            let mut got_in = got_in.to_vec();
            let mut got_out = got_out.to_vec();
            got_in.sort();
            got_out.sort();
            prop_assert_eq!(got_in, want_in);
            prop_assert_eq!(got_out, want_out);
        }
        Ok(())
    }

    proptest! {
        #[test]
        fn cell_search_matches_brute_force(pts in prop::collection::vec((0.0f64..1.0, 0.0f64..0.5), 1..300), r in 0.02f64..0.2, split in 0.3f64..=1.0, sub in 1usize..=3) {
            let pos: Vec<[f64; 2]> = pts.iter().map(|&(x, y)| [x, y]).collect();
            check_against_brute_force(&pos, r, split, sub)?;
        }

        /// Points on cell edges, at exactly the radius from each other, and outside the grid's
        /// box (listed in its edge cells, `Cells::coords` clamps): where the cell of a point
        /// and its distances disagree most easily.
        #[test]
        fn cell_search_matches_brute_force_on_cell_edges_and_outside_the_box(pts in prop::collection::vec((-0.1f64..1.1, -0.1f64..0.6), 1..250), r in prop::sample::select(vec![0.05, 0.1, 0.125, 0.2]), split in 0.3f64..=1.0, sub in 1usize..=3) {
            // Snapped to a lattice of quarter cells, over the box and 0.1 around it.
            let q = r / sub as f64 / 4.0;
            let pos: Vec<[f64; 2]> = pts.iter().map(|&(x, y)| [(x / q).round() * q, (y / q).round() * q]).collect();
            check_against_brute_force(&pos, r, split, sub)?;
        }
    }

    #[test]
    fn counting_sort_is_stable() {
        let key = [2u32, 0, 2, 1, 0];
        let (mut s, mut it) = (Vec::new(), Vec::new());
        counting_sort(&key, 3, &mut s, &mut it);
        assert_eq!(s, vec![0, 2, 3, 5]);
        assert_eq!(it, vec![1, 4, 3, 0, 2]);
    }
}
