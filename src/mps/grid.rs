//! Cell-list neighbour search and the chunked row storage shared by neighbour lists and the
//! pressure matrix.
//!
//! Rows are grouped in fixed chunks of [`CHUNK`] rows. Each chunk is built and read by one
//! rayon task, and any reduction over rows sums per-chunk partial results in chunk order, so
//! results never depend on the thread count.

use rayon::prelude::*;

/// Rows per chunk: the unit of parallel work and of fixed-order reductions.
pub const CHUNK: usize = 256;

/// A uniform cell grid over a fixed box, with particles counting-sorted by cell.
#[derive(Default)]
pub(crate) struct Cells {
    origin: [f64; 2],
    inv: f64,
    nx: usize,
    ny: usize,
    /// `start[c]..start[c + 1]` indexes `items` for cell c.
    start: Vec<u32>,
    items: Vec<u32>,
    cell_of: Vec<u32>,
}

impl Cells {
    /// A grid of cells of side `size` covering `[lo, hi]`.
    pub fn new(lo: [f64; 2], hi: [f64; 2], size: f64) -> Cells {
        let nx = (((hi[0] - lo[0]) / size).ceil() as usize).max(1);
        let ny = (((hi[1] - lo[1]) / size).ceil() as usize).max(1);
        Cells {
            origin: lo,
            inv: 1.0 / size,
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

    /// Grid size `[nx, ny]` in cells.
    pub fn dims(&self) -> [usize; 2] {
        [self.nx, self.ny]
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.nx * self.ny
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

    /// Calls `f(run)` for each row of the 3 × 3 cells around `p`, bottom to top: `run` lists
    /// the particle indices of the row's (up to) three cells, left to right (each cell's in
    /// ascending order).
    #[inline]
    pub fn for_each_candidate_run(&self, p: [f64; 2], mut f: impl FnMut(&[u32])) {
        let (cx, cy) = self.coords(p);
        let x0 = cx.saturating_sub(1);
        let x1 = (cx + 1).min(self.nx - 1);
        for y in cy.saturating_sub(1)..=(cy + 1).min(self.ny - 1) {
            // The three cells of a row are contiguous in `items`.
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

/// Neighbour lists: for each row particle i, the indices j ≠ i with `|r_j − r_i| < radius`.
pub(crate) type Neighbours = Rows<()>;

/// Builds neighbour lists for particles `first..pos.len()` from `cells` (rebuilt for `pos`).
pub(crate) fn neighbours(
    out: &mut Neighbours,
    cells: &Cells,
    pos: &[[f64; 2]],
    first: usize,
    radius: f64,
) {
    let r2 = radius * radius;
    let rows = pos.len() - first;
    out.build(first, rows, &mut vec![(); rows], |i, ch, _| {
        let pi = pos[i];
        cells.for_each_candidate_run(pi, |run| {
            // Branch-free compaction: every candidate is written, and the end advances past
            // it only if it is a neighbour. Inside a disordered fluid the test is a coin toss
            // for a branch predictor; the kept order is that of the candidates.
            let mut end = ch.cols.len();
            ch.cols.resize(end + run.len(), 0);
            for &j in run {
                let dx = pos[j as usize][0] - pi[0];
                let dy = pos[j as usize][1] - pi[1];
                ch.cols[end] = j;
                end += usize::from((dx * dx + dy * dy < r2) & (j as usize != i));
            }
            ch.cols.truncate(end);
        });
        ch.vals.resize(ch.cols.len(), ());
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn cell_search_matches_brute_force(pts in prop::collection::vec((0.0f64..1.0, 0.0f64..0.5), 1..300), r in 0.02f64..0.2) {
            let pos: Vec<[f64; 2]> = pts.iter().map(|&(x, y)| [x, y]).collect();
            let mut cells = Cells::new([0.0, 0.0], [1.0, 0.5], r);
            cells.rebuild(&pos);
            let mut nb = Neighbours::default();
            neighbours(&mut nb, &cells, &pos, 0, r);
            for i in 0..pos.len() {
                let ch = &nb.chunks[i / CHUNK];
                let (got, _) = ch.row(i % CHUNK);
                let mut got = got.to_vec();
                got.sort();
                let want: Vec<u32> = (0..pos.len()).filter(|&j| {
                    let d2 = (pos[j][0]-pos[i][0]).powi(2) + (pos[j][1]-pos[i][1]).powi(2);
                    j != i && d2 < r * r
                }).map(|j| j as u32).collect();
                prop_assert_eq!(got, want);
            }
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
