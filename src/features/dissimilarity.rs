//! The dissimilarity between members, eq. 5 of docs/method.md §3, computed exactly and fast.
//!
//! `D'_ij = Σ_t Σ_x (V_i(x,t) - V_j(x,t))²` is summed directly, in f64, over the differences:
//! the shortcut `|V_i|² + |V_j|² - 2 V_i·V_j` cancels catastrophically when two members are
//! nearly equal (the case that matters most when choosing similar neighbours), the direct sum
//! has no cancellation at all. It costs the same number of operations as the Gram matrix.
//!
//! # Blocking and determinism
//! The flat sample range (all frames) is cut into chunks whose size depends only on the data
//! size (never on the thread count); chunks run in parallel and each yields its partial
//! `D'` upper triangle; partials are added in chunk order. Inside a chunk, tiles of [`TILE`]
//! samples of every member stay in cache while all pairs are visited, so the data is read from
//! memory once per chunk rather than once per pair. Tiles are converted to f64 once; a tile
//! sum uses 4 f64 lanes reduced in a fixed tree, and one tile of member `i` is compared with
//! four members `j` per pass (each pair keeps its own lanes, so grouping changes no bit).
//! The result is therefore bit-identical for any thread count.
//!
//! # Sparsity
//! Air is exactly 0, and a large part of every tank is air in every frame. A tile that is all
//! zero in member `i` contributes `Σ V_j²` over the tile, which is computed once per member and
//! tile; since `(0 - v)² = v²` exactly and the lane structure is the same, this shortcut gives
//! the bit-identical value of the direct sum (test `zero_tile_shortcut_is_bit_identical`).

use rayon::prelude::*;

/// Samples per tile: one tile of 100 members (200 KB) stays in L2 while all pairs are visited.
pub const TILE: usize = 512;
/// Minimum samples per parallel chunk.
const MIN_CHUNK: usize = 64 * TILE;
/// Upper bound on the number of chunks (so that chunks stay large for big data).
const MAX_CHUNKS: usize = 256;
/// Chunks computed in parallel before their partials are added (bounds their memory).
const BATCH: usize = 16;
/// Row ranges a chunk is cut into, so that a pass has many more tasks than threads.
const ROW_PARTS: usize = 4;
/// f64 lanes of a tile sum.
const LANES: usize = 4;
/// Pairs per micro-kernel call: one tile of member `i` against `GROUP` members `j` at once, so
/// each value of `i` is loaded once for four pairs (4 × 4 accumulators fit the registers).
const GROUP: usize = 4;

/// Reduces the lanes in a fixed tree.
#[inline(always)]
fn reduce(acc: [f64; LANES]) -> f64 {
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// `Σ (a - b)²` over one tile with the fixed lane structure: lane `k` sums the samples
/// `k, k + LANES, ...`, the remainder goes to the first lanes, then [`reduce`].
#[inline(always)]
fn sum_sq_diff(a: &[f64], b: &[f64]) -> f64 {
    sum_sq_diff_group(a, [b])[0]
}

/// [`sum_sq_diff`] of `a` against several tiles at once; each result is bit-identical to the
/// single-pair call because every pair keeps its own lanes and order.
#[inline(always)]
fn sum_sq_diff_group<const G: usize>(a: &[f64], b: [&[f64]; G]) -> [f64; G] {
    use wide::f64x4;
    let len = b.iter().map(|t| t.len()).fold(a.len(), usize::min);
    let full = len / LANES * LANES;
    // The lanes as one vector value per pair, so that a step is a vector subtract, multiply
    // and add (left as arrays, the compiler split them into scalars and shuffles).
    let (xs, _) = a[..full].as_chunks::<LANES>();
    let ys: [&[[f64; LANES]]; G] = b.map(|t| t[..full].as_chunks::<LANES>().0);
    let mut acc = [f64x4::ZERO; G];
    for (c, x) in xs.iter().enumerate() {
        let x = f64x4::from(*x);
        for g in 0..G {
            let d = x - f64x4::from(ys[g][c]);
            acc[g] += d * d;
        }
    }
    std::array::from_fn(|g| {
        let mut lanes = acc[g].to_array();
        for k in 0..len - full {
            let d = a[full + k] - b[g][full + k];
            lanes[k] += d * d;
        }
        reduce(lanes)
    })
}

/// `Σ (0 - b)²`, bit-identical to `sum_sq_diff(zeros, b)` since `(0 - v)² = v²` exactly.
#[inline(always)]
fn sum_sq(b: &[f64]) -> f64 {
    let mut acc = [0.0f64; LANES];
    let full = b.len() / LANES * LANES;
    for y in b[..full].chunks_exact(LANES) {
        for k in 0..LANES {
            let d = 0.0 - y[k];
            acc[k] += d * d;
        }
    }
    for k in 0..b.len() - full {
        let d = 0.0 - b[full + k];
        acc[k] += d * d;
    }
    reduce(acc)
}

/// Index of pair `i < j` in the packed upper triangle of an `n × n` matrix.
fn pair_index(n: usize, i: usize, j: usize) -> usize {
    i * n - i * (i + 1) / 2 + (j - i - 1)
}

/// Which pairs of a member list a pass sums: every pair `i < j` (a block with itself), or
/// the pairs `i < split <= j` (two blocks side by side, the first `split` members against the
/// rest). A pair's sum depends only on its two members and the sample count, never on the
/// other members present, so any blocking gives the same bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pairs {
    /// All pairs `i < j`, packed as the upper triangle (row `i`, then `j`).
    Within,
    /// The pairs `i < split <= j`, row-major `split × (n - split)`.
    Across(usize),
}

impl Pairs {
    fn count(self, n: usize) -> usize {
        match self {
            Pairs::Within => n * n.saturating_sub(1) / 2,
            Pairs::Across(s) => s * (n - s),
        }
    }
    /// The first partner of row `i` and the pairs' index base of that row.
    fn row(self, n: usize, i: usize) -> (usize, usize) {
        match self {
            Pairs::Within => (i + 1, pair_index(n, i, i + 1)),
            Pairs::Across(s) => (s, i * (n - s)),
        }
    }
    fn rows(self, n: usize) -> usize {
        match self {
            Pairs::Within => n,
            Pairs::Across(s) => s,
        }
    }
}

/// Partial sums of one chunk `[lo, hi)` of samples, for the pairs of rows `rows` among those
/// `pairs` selects, in their order (the rows' pairs are contiguous in it).
///
/// The same code is compiled twice, for the baseline x86-64 (SSE2) and for AVX2, and the
/// AVX2 copy runs where the processor has it (its three-operand instructions save register
/// copies: 7% faster on `pipelines/scale.toml`). Both copies do the same IEEE operations in
/// the same order (no fused multiply-add: it is not enabled, and Rust never contracts
/// `d * d + acc` on its own), so they give the same bits (test
/// `avx2_and_baseline_kernels_give_the_same_bits`).
fn chunk_partial(
    members: &[&[f32]],
    bounds: (usize, usize),
    zero: bool,
    pairs: Pairs,
    rows: std::ops::Range<usize>,
    kernel: Kernel,
) -> Vec<f64> {
    match kernel {
        Kernel::Detect => chunk_partial_fast(members, bounds, zero, pairs, rows),
        Kernel::Baseline => chunk_partial_body(members, bounds, zero, pairs, rows),
    }
}

/// Which copy of the kernel runs: the fastest the processor has, or the baseline (tests
/// compare the two).
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Kernel {
    Detect,
    #[cfg_attr(not(test), allow(dead_code))]
    Baseline,
}

/// [`chunk_partial_body`] compiled for AVX2 too, the copy chosen when the program starts.
#[multiversion::multiversion(targets("x86_64+avx2"))]
fn chunk_partial_fast(
    members: &[&[f32]],
    bounds: (usize, usize),
    zero: bool,
    pairs: Pairs,
    rows: std::ops::Range<usize>,
) -> Vec<f64> {
    chunk_partial_body(members, bounds, zero, pairs, rows)
}

#[inline(always)]
fn chunk_partial_body(
    members: &[&[f32]],
    (lo, hi): (usize, usize),
    zero: bool,
    pairs: Pairs,
    rows: std::ops::Range<usize>,
) -> Vec<f64> {
    let n = members.len();
    let base0 = pairs.row(n, rows.start).1;
    let end = if rows.end < pairs.rows(n) {
        pairs.row(n, rows.end).1
    } else {
        pairs.count(n)
    };
    let mut out = vec![0.0f64; end - base0];
    let mut tile_sq = vec![0.0f64; n];
    let mut is_zero = vec![false; n];
    // The members these rows touch: the rows and every partner of theirs.
    let first_partner = pairs.row(n, rows.start).0;
    let needed = |m: usize| rows.contains(&m) || m >= first_partner;
    // Every needed member's current tile converted to f64 once, reused by all its pairs.
    let mut tiles = vec![0.0f64; n * TILE];
    let mut dense: Vec<usize> = Vec::with_capacity(n);
    let mut start = lo;
    while start < hi {
        let end = (start + TILE).min(hi);
        let w = end - start;
        for (m, v) in members.iter().enumerate().filter(|(m, _)| needed(*m)) {
            let src = &v[start..end];
            let t = &mut tiles[m * TILE..m * TILE + w];
            for (d, &a) in t.iter_mut().zip(src) {
                *d = a as f64;
            }
            is_zero[m] = zero && src.iter().all(|&a| a == 0.0);
            tile_sq[m] = if is_zero[m] { 0.0 } else { sum_sq(t) };
        }
        let tile = |m: usize| &tiles[m * TILE..m * TILE + w];
        for i in rows.clone() {
            let (first, base) = pairs.row(n, i);
            // Pair (i, j) lives at base + (j - first), less where these rows begin.
            let at = |j: usize| base - base0 + (j - first);
            if is_zero[i] {
                for j in first..n {
                    out[at(j)] += tile_sq[j];
                }
                continue;
            }
            dense.clear();
            for j in first..n {
                if is_zero[j] {
                    out[at(j)] += tile_sq[i];
                } else {
                    dense.push(j);
                }
            }
            let a = tile(i);
            let mut groups = dense.chunks_exact(GROUP);
            for g in groups.by_ref() {
                let sums = sum_sq_diff_group(a, [tile(g[0]), tile(g[1]), tile(g[2]), tile(g[3])]);
                for (&j, s) in g.iter().zip(sums) {
                    out[at(j)] += s;
                }
            }
            for &j in groups.remainder() {
                out[at(j)] += sum_sq_diff(a, tile(j));
            }
        }
        start = end;
    }
    out
}

/// Row ranges of `pairs` holding about equal numbers of pairs, `parts` of them at most (a
/// row is never split). How a chunk's rows are shared out changes no sum.
fn row_parts(n: usize, pairs: Pairs, parts: usize) -> Vec<std::ops::Range<usize>> {
    let rows = pairs.rows(n);
    let total = pairs.count(n).max(1);
    let mut out = Vec::with_capacity(parts);
    let mut start = 0;
    for k in 1..=parts {
        let goal = total * k / parts;
        let mut end = start;
        while end < rows && (end == start || pairs.row(n, end).1 < goal) {
            end += 1;
        }
        if k == parts {
            end = rows;
        }
        if end > start {
            out.push(start..end);
            start = end;
        }
    }
    out
}

/// `D'` of eq. 5 as a full, symmetric `N × N` row-major matrix with a zero diagonal, from one
/// flat sample vector per member (all frames). Members of different lengths are compared over
/// the common prefix (the caller checks lengths). Non-finite samples propagate into the sums.
pub fn dissimilarity_raw(members: &[&[f32]]) -> Vec<f64> {
    dissimilarity_raw_with(members, true)
}

/// [`dissimilarity_raw`], optionally without the zero-tile shortcut (for tests).
fn dissimilarity_raw_with(members: &[&[f32]], zero_shortcut: bool) -> Vec<f64> {
    let n = members.len();
    let mut d = vec![0.0f64; n * n];
    let packed = pair_sums_with(members, Pairs::Within, zero_shortcut, Kernel::Detect);
    for i in 0..n {
        for j in i + 1..n {
            let v = packed[pair_index(n, i, j)];
            d[i * n + j] = v;
            d[j * n + i] = v;
        }
    }
    d
}

/// `D'_ij` of eq. 5 for the pairs `pairs` selects among `members` (all of one length), in
/// that selection's order (see [`Pairs`]). A pair's value is the one [`dissimilarity_raw`]
/// gives it among any other members.
pub fn pair_sums(members: &[&[f32]], pairs: Pairs) -> Vec<f64> {
    pair_sums_with(members, pairs, true, Kernel::Detect)
}

fn pair_sums_with(
    members: &[&[f32]],
    pairs: Pairs,
    zero_shortcut: bool,
    kernel: Kernel,
) -> Vec<f64> {
    let n = members.len();
    let mut packed = vec![0.0f64; pairs.count(n)];
    if packed.is_empty() {
        return packed;
    }
    let len = members.iter().map(|m| m.len()).min().unwrap_or(0);
    // The chunk size depends on the data only, which fixes the reduction order.
    let chunk = MIN_CHUNK.max(len.div_ceil(MAX_CHUNKS).div_ceil(TILE) * TILE);
    let bounds: Vec<(usize, usize)> = (0..len.div_ceil(chunk))
        .map(|c| (c * chunk, ((c + 1) * chunk).min(len)))
        .collect();
    // Chunks run in parallel batches, each cut into row ranges so that the tasks outnumber
    // the threads; a chunk's partial is its ranges' parts side by side, and partials are
    // added in chunk order whatever the batch size or the ranges, so the bits depend on the
    // data alone. Batching bounds the memory of the partials to BATCH packed sets.
    let parts = row_parts(n, pairs, ROW_PARTS);
    let tasks: Vec<((usize, usize), std::ops::Range<usize>)> = bounds
        .iter()
        .flat_map(|&b| parts.iter().map(move |r| (b, r.clone())))
        .collect();
    for batch in tasks.chunks(BATCH * parts.len()) {
        let partials: Vec<Vec<f64>> = batch
            .par_iter()
            .map(|(b, rows)| chunk_partial(members, *b, zero_shortcut, pairs, rows.clone(), kernel))
            .collect();
        for chunk in partials.chunks(parts.len()) {
            let mut acc = packed.iter_mut();
            for (a, v) in acc.by_ref().zip(chunk.iter().flatten()) {
                *a += v;
            }
        }
    }
    packed
}

/// `D_ij = D'_ij / max_j D'_ij` (eq. 5): each row of the `n × n` matrix `raw` divided by its
/// own maximum, so every row's maximum is 1. A row whose maximum is 0 (a member identical to
/// all others, or a single member) is all 0 rather than NaN: such a member is as similar as
/// can be to every other. NaN entries are ignored when finding the maximum.
pub fn row_normalise(raw: &[f64], n: usize) -> Vec<f64> {
    let mut d = vec![0.0f64; raw.len()];
    for (row_out, row) in d.chunks_mut(n.max(1)).zip(raw.chunks(n.max(1))) {
        let max = row.iter().copied().fold(0.0f64, f64::max);
        if max > 0.0 {
            for (o, v) in row_out.iter_mut().zip(row) {
                *o = v / max;
            }
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The copy of the kernel the processor runs and the baseline copy give the same bits, on
    /// members with all-air tiles, nearly equal members and a ragged last tile, for a block
    /// with itself and two blocks side by side.
    #[test]
    fn avx2_and_baseline_kernels_give_the_same_bits() {
        let len = 3 * MIN_CHUNK + 517;
        let members: Vec<Vec<f32>> = (0..11u32)
            .map(|m| {
                (0..len)
                    .map(|s| {
                        let x = (s as u32).wrapping_mul(2654435761).wrapping_add(m * 40503);
                        match (s / TILE) % 5 {
                            0 => 0.0,
                            1 if m % 2 == 0 => 0.5,
                            _ => (x % 1000) as f32 / 997.0 + m as f32 * 1e-7,
                        }
                    })
                    .collect()
            })
            .collect();
        let refs: Vec<&[f32]> = members.iter().map(|m| m.as_slice()).collect();
        let bits = |v: Vec<f64>| v.into_iter().map(f64::to_bits).collect::<Vec<_>>();
        for pairs in [Pairs::Within, Pairs::Across(4)] {
            for zero in [true, false] {
                assert_eq!(
                    bits(pair_sums_with(&refs, pairs, zero, Kernel::Detect)),
                    bits(pair_sums_with(&refs, pairs, zero, Kernel::Baseline)),
                    "{pairs:?}, zero tiles {zero}"
                );
            }
        }
    }

    fn naive(members: &[Vec<f32>]) -> Vec<f64> {
        let n = members.len();
        let mut d = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                d[i * n + j] = members[i]
                    .iter()
                    .zip(&members[j])
                    .map(|(&a, &b)| (a as f64 - b as f64).powi(2))
                    .sum();
            }
        }
        d
    }

    fn check_invariants(raw: &[f64], d: &[f64], n: usize) {
        for i in 0..n {
            assert_eq!(raw[i * n + i], 0.0);
            assert_eq!(d[i * n + i], 0.0);
            let mut max = 0.0f64;
            for j in 0..n {
                assert_eq!(raw[i * n + j].to_bits(), raw[j * n + i].to_bits());
                assert!((0.0..=1.0).contains(&d[i * n + j]));
                max = max.max(d[i * n + j]);
            }
            let row_zero = raw[i * n..(i + 1) * n].iter().all(|&v| v == 0.0);
            assert_eq!(max, if row_zero { 0.0 } else { 1.0 });
        }
    }

    /// Deterministic pseudo-random field with a lot of exact zeros (air).
    fn field(seed: u64, len: usize) -> Vec<f32> {
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (0..len)
            .map(|k| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let u = (s >> 40) as f32 / (1u64 << 24) as f32;
                if (k / 700) % 3 == 0 { 0.0 } else { u }
            })
            .collect()
    }

    proptest! {
        /// Exact against the naive double loop (to f64 rounding of a reordered sum), and the
        /// invariants hold, on small random data including exact zeros and equal members.
        #[test]
        fn efficient_equals_naive(
            base in proptest::collection::vec(prop_oneof![Just(0.0f32), 0.0f32..1.2], 1..3000),
            n in 1usize..7,
            noise in proptest::collection::vec(-0.01f32..0.01, 7),
        ) {
            let members: Vec<Vec<f32>> = (0..n)
                .map(|m| base.iter().enumerate().map(|(k, &v)| {
                    // Members 0 and 1 are identical; the others differ a little.
                    if m < 2 || v == 0.0 { v } else { v + noise[m] * ((k % 5) as f32) }
                }).collect())
                .collect();
            let refs: Vec<&[f32]> = members.iter().map(|m| m.as_slice()).collect();
            let raw = dissimilarity_raw(&refs);
            let expect = naive(&members);
            for (a, b) in raw.iter().zip(&expect) {
                prop_assert!((a - b).abs() <= 1e-12 * b.abs(), "{a} vs {b}");
            }
            check_invariants(&raw, &row_normalise(&raw, n), n);
        }
    }

    #[test]
    fn zero_tile_shortcut_is_bit_identical() {
        let members: Vec<Vec<f32>> = (0..5).map(|m| field(m, 70_001)).collect();
        let refs: Vec<&[f32]> = members.iter().map(|m| m.as_slice()).collect();
        let a = dissimilarity_raw_with(&refs, true);
        let b = dissimilarity_raw_with(&refs, false);
        assert_eq!(
            a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }

    /// More than one batch of chunks: 1 and 2 threads agree bit for bit.
    #[test]
    fn bit_identical_across_thread_counts() {
        let len = (BATCH + 1) * MIN_CHUNK + 17;
        let members: Vec<Vec<f32>> = (0..4).map(|m| field(m + 10, len)).collect();
        let refs: Vec<&[f32]> = members.iter().map(|m| m.as_slice()).collect();
        let run = |threads| crate::testing::on_threads(threads, || dissimilarity_raw(&refs));
        let (a, b) = (run(1), run(2));
        assert_eq!(
            a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        check_invariants(&a, &row_normalise(&a, 4), 4);
    }

    /// A pair's sum is the same bits whichever members share its pass: blocks side by side
    /// and blocks with themselves give exactly the full matrix's entries.
    #[test]
    fn pairs_in_blocks_are_the_full_matrix_bit_for_bit() {
        let len = 3 * MIN_CHUNK + 1234;
        let members: Vec<Vec<f32>> = (0..7).map(|m| field(m + 20, len)).collect();
        let refs: Vec<&[f32]> = members.iter().map(|m| m.as_slice()).collect();
        let full = dissimilarity_raw(&refs);
        let n = refs.len();
        let (a, b) = (&refs[1..4], &refs[4..7]);
        let within = pair_sums(a, Pairs::Within);
        let both: Vec<&[f32]> = a.iter().chain(b).copied().collect();
        let across = pair_sums(&both, Pairs::Across(a.len()));
        assert_eq!(within.len(), 3);
        assert_eq!(across.len(), 9);
        for (k, (i, j)) in [(1, 2), (1, 3), (2, 3)].into_iter().enumerate() {
            assert_eq!(within[k].to_bits(), full[i * n + j].to_bits());
        }
        for i in 0..3 {
            for j in 0..3 {
                let v = across[i * 3 + j];
                assert_eq!(
                    v.to_bits(),
                    full[(1 + i) * n + 4 + j].to_bits(),
                    "pair {i} {j}"
                );
                assert!(v > 0.0);
            }
        }
        assert!(pair_sums(&both, Pairs::Across(0)).is_empty());
    }

    /// Nearly equal members: the direct sum keeps the tiny difference that the Gram form
    /// |a|² + |b|² - 2 a·b loses to cancellation.
    #[test]
    fn nearly_equal_members_keep_their_difference() {
        let a = vec![0.75f32; 100_000];
        let mut b = a.clone();
        b[12_345] += 1e-4;
        let raw = dissimilarity_raw(&[&a, &b]);
        let diff = (b[12_345] as f64 - a[12_345] as f64).powi(2);
        assert_eq!(raw[1], diff);
        assert_eq!(row_normalise(&raw, 2), vec![0.0, 1.0, 1.0, 0.0]);
    }

    #[test]
    fn single_and_identical_members_give_zero_rows() {
        let a = vec![0.5f32; 10];
        assert_eq!(dissimilarity_raw(&[&a]), vec![0.0]);
        assert_eq!(row_normalise(&dissimilarity_raw(&[&a]), 1), vec![0.0]);
        let raw = dissimilarity_raw(&[&a, &a, &a]);
        assert_eq!(row_normalise(&raw, 3), vec![0.0; 9]);
        assert!(dissimilarity_raw(&[]).is_empty());
    }
}
