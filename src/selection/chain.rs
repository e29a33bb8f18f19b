//! Choosing one member per slice: the shape term (eq. 6), the objective of eq. 7, the paper's
//! greedy rule (eq. 8) and the exact optimum of eq. 7 by dynamic programming (docs/method.md §4).
//!
//! Layouts: `shape` is N × L row-major by member (`shape[n * L + i]` = S_h(n, i));
//! `dissimilarity` is N × N row-major (`D[n * N + m]` = D_nm, "m seen from n", not symmetric).
//! An assignment is `d[i]` = member (0-based) shown on slice i.
//!
//! Ties everywhere go to the lowest member index: greedy scans members in increasing order and
//! takes a candidate only when it is strictly better; [`optimal`] returns the lexicographically
//! smallest assignment among those whose value is maximal in its own arithmetic.

use rayon::prelude::*;

/// Shape term of eq. 6 for every member and slice, N × L (`out[n * L + i]`):
/// `S_h(n, i) = 1 - ((H_n - T_i) / max_m |H_m - T_i|)²`, in [0, 1].
///
/// When `max_m |H_m - T_i| = 0` (every member reaches T_i exactly) every member fits equally
/// well and `S_h(·, i) = 1`; the paper leaves this case open.
pub fn shape_terms(h: &[f64], targets: &[f64]) -> Vec<f64> {
    let l = targets.len();
    let mut out = vec![0.0; h.len() * l];
    for (i, &t) in targets.iter().enumerate() {
        let worst = h.iter().fold(0.0f64, |a, &x| a.max((x - t).abs()));
        for (n, &x) in h.iter().enumerate() {
            out[n * l + i] = if worst > 0.0 {
                let r = (x - t) / worst;
                1.0 - r * r
            } else {
                1.0
            };
        }
    }
    out
}

/// Similarity of an adjacent pair as eq. 7 counts it, from both sides, N × N:
/// `P[a * N + b] = (1 - D²_ab) + (1 - D²_ba)`. Symmetric (bit for bit: addition commutes).
pub fn pair_terms(dissimilarity: &[f64], members: usize) -> Vec<f64> {
    let n = members;
    assert_eq!(dissimilarity.len(), n * n, "dissimilarity must be N × N");
    let mut p = vec![0.0; n * n];
    for a in 0..n {
        for b in 0..n {
            let dab = dissimilarity[a * n + b];
            let dba = dissimilarity[b * n + a];
            p[a * n + b] = (1.0 - dab * dab) + (1.0 - dba * dba);
        }
    }
    p
}

/// Neighbour term S_d(d(i), i) of eq. 7 for each slice of an assignment, unweighted:
/// `Σ_{j ∈ {i-1, i+1}, 0 ≤ j < L} (1 - D²_{d(i), d(j)})` (missing neighbours dropped).
pub fn neighbour_terms(dissimilarity: &[f64], members: usize, assignment: &[usize]) -> Vec<f64> {
    let n = members;
    assert_eq!(dissimilarity.len(), n * n, "dissimilarity must be N × N");
    let sim = |a: usize, b: usize| {
        let d = dissimilarity[a * n + b];
        1.0 - d * d
    };
    (0..assignment.len())
        .map(|i| {
            let a = assignment[i];
            let mut s = 0.0;
            if i > 0 {
                s += sim(a, assignment[i - 1]);
            }
            if i + 1 < assignment.len() {
                s += sim(a, assignment[i + 1]);
            }
            s
        })
        .collect()
}

/// S of eq. 7 for any assignment: `Σ_i α S_h(d(i), i) + (1 - α) S_d(d(i), i)`, summed in slice
/// order. Each adjacent pair thus contributes `(1 - α)[(1 - D²_{d(i),d(i+1)}) + (1 - D²_{d(i+1),d(i)})]`.
///
/// # Panics
/// If `shape.len() != members * assignment.len()`, the dissimilarity is not N × N, or a member
/// index is out of range ([`crate::selection::select`] checks all of this first).
pub fn objective(
    shape: &[f64],
    dissimilarity: &[f64],
    members: usize,
    alpha: f64,
    assignment: &[usize],
) -> f64 {
    let l = assignment.len();
    assert_eq!(shape.len(), members * l, "shape must be N × L");
    let nb = neighbour_terms(dissimilarity, members, assignment);
    (0..l)
        .map(|i| alpha * shape[assignment[i] * l + i] + (1.0 - alpha) * nb[i])
        .sum()
}

/// The paper's greedy rule (eq. 8). Slice `fixed` (k) gets `argmax_n S_h(n, k)`; then slices
/// are filled outward from k, each maximising `α S_h(n, i) + (1 - α)(1 - D²_{n, d(j')})` with
/// j' its already-filled neighbour on the k side. O(L · N). Ties → lowest member index.
///
/// # Panics
/// If `members == 0`, the layouts are inconsistent, or `fixed >= L` for L ≥ 1.
pub fn greedy(
    shape: &[f64],
    dissimilarity: &[f64],
    members: usize,
    alpha: f64,
    fixed: usize,
) -> Vec<usize> {
    let n = members;
    assert!(n > 0, "greedy needs at least one member");
    assert_eq!(shape.len() % n, 0, "shape must be N × L");
    assert_eq!(dissimilarity.len(), n * n, "dissimilarity must be N × N");
    let l = shape.len() / n;
    if l == 0 {
        return Vec::new();
    }
    assert!(fixed < l, "fixed slice must be < L");
    let best = |score: &dyn Fn(usize) -> f64| {
        let mut arg = 0;
        let mut val = score(0);
        for m in 1..n {
            let v = score(m);
            if v > val {
                arg = m;
                val = v;
            }
        }
        arg
    };
    let step = |i: usize, j: usize| {
        best(&|m: usize| {
            let d = dissimilarity[m * n + j];
            alpha * shape[m * l + i] + (1.0 - alpha) * (1.0 - d * d)
        })
    };
    let mut d = vec![0; l];
    d[fixed] = best(&|m: usize| shape[m * l + fixed]);
    for i in fixed + 1..l {
        d[i] = step(i, d[i - 1]);
    }
    for i in (0..fixed).rev() {
        d[i] = step(i, d[i + 1]);
    }
    d
}

/// Members above which one DP stage is split over rayon workers (each member's value is
/// computed independently and identically, so the result does not depend on the thread count).
const PARALLEL_MEMBERS: usize = 256;

/// Exact maximum of eq. 7 over all N^L assignments, by dynamic programming over the chain of
/// slices (Viterbi), O(L · N²) time, O(L · N + N²) memory.
///
/// Backward recursion: `V_{L-1}(n) = α S_h(n, L-1)`,
/// `V_i(n) = α S_h(n, i) + max_m [(1 - α) P(n, m) + V_{i+1}(m)]` with P from [`pair_terms`];
/// then forward reconstruction takes at each slice the lowest member attaining the maximum. So
/// the result is the lexicographically smallest assignment among the optima, as the DP's own
/// float arithmetic ranks them (candidates whose exact values tie but round differently may be
/// ranked by rounding).
///
/// # Panics
/// If `members == 0` or the layouts are inconsistent.
pub fn optimal(shape: &[f64], dissimilarity: &[f64], members: usize, alpha: f64) -> Vec<usize> {
    let n = members;
    assert!(n > 0, "optimal needs at least one member");
    assert_eq!(shape.len() % n, 0, "shape must be N × L");
    let l = shape.len() / n;
    if l == 0 {
        return Vec::new();
    }
    let w = 1.0 - alpha;
    let wp: Vec<f64> = pair_terms(dissimilarity, n)
        .into_iter()
        .map(|p| w * p)
        .collect();
    // v[i * n + m] = best value of slices i..L given d(i) = m.
    let mut v = vec![0.0; l * n];
    for m in 0..n {
        v[(l - 1) * n + m] = alpha * shape[m * l + l - 1];
    }
    for i in (0..l - 1).rev() {
        let (head, tail) = v.split_at_mut((i + 1) * n);
        let next = &tail[..n];
        let cur = &mut head[i * n..];
        let stage = |(a, out): (usize, &mut f64)| {
            *out = alpha * shape[a * l + i] + max_plus(&wp[a * n..(a + 1) * n], next);
        };
        if n >= PARALLEL_MEMBERS {
            cur.par_iter_mut().enumerate().for_each(stage);
        } else {
            cur.iter_mut().enumerate().for_each(stage);
        }
    }
    let mut d = Vec::with_capacity(l);
    d.push(argmax_plus(&vec![0.0; n], &v[..n]));
    for i in 1..l {
        let a = d[i - 1];
        d.push(argmax_plus(&wp[a * n..(a + 1) * n], &v[i * n..(i + 1) * n]));
    }
    d
}

/// `max_m (row[m] + next[m])`. Eight independent lanes let the compiler vectorise; the maximum
/// of a set of numbers is exact, so the lane split does not change the result.
fn max_plus(row: &[f64], next: &[f64]) -> f64 {
    const LANES: usize = 8;
    let mut acc = [f64::NEG_INFINITY; LANES];
    let rows = row.chunks_exact(LANES);
    let nexts = next.chunks_exact(LANES);
    let (rr, nr) = (rows.remainder(), nexts.remainder());
    for (r, x) in rows.zip(nexts) {
        for k in 0..LANES {
            let s = r[k] + x[k];
            acc[k] = if s > acc[k] { s } else { acc[k] };
        }
    }
    let mut best = f64::NEG_INFINITY;
    for (r, x) in rr.iter().zip(nr) {
        let s = r + x;
        best = if s > best { s } else { best };
    }
    acc.into_iter().fold(best, |b, a| if a > b { a } else { b })
}

/// Lowest m maximising `row[m] + next[m]` (strict comparison in increasing m). The sums are the
/// same expressions as in [`max_plus`], so the maximum found here is the one the DP used.
fn argmax_plus(row: &[f64], next: &[f64]) -> usize {
    let mut arg = 0;
    let mut val = f64::NEG_INFINITY;
    for (m, (r, x)) in row.iter().zip(next).enumerate() {
        let s = r + x;
        if s > val {
            arg = m;
            val = s;
        }
    }
    arg
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Every assignment of `members` to `slices`, in lexicographic order.
    fn all_assignments(members: usize, slices: usize) -> Vec<Vec<usize>> {
        let mut out = vec![vec![]];
        for _ in 0..slices {
            out = out
                .into_iter()
                .flat_map(|p| {
                    (0..members).map(move |m| {
                        let mut q = p.clone();
                        q.push(m);
                        q
                    })
                })
                .collect();
        }
        out
    }

    /// Best objective by enumeration, and the values of all assignments.
    fn exhaustive(
        shape: &[f64],
        d: &[f64],
        n: usize,
        alpha: f64,
        l: usize,
    ) -> Vec<(f64, Vec<usize>)> {
        all_assignments(n, l)
            .into_iter()
            .map(|a| (objective(shape, d, n, alpha, &a), a))
            .collect()
    }

    /// A random instance: heights, targets, a row-normalised dissimilarity with zero diagonal.
    fn instance() -> impl Strategy<Value = (usize, usize, Vec<f64>, Vec<f64>, Vec<f64>, f64)> {
        (1usize..=5, 1usize..=6).prop_flat_map(|(n, l)| {
            (
                Just(n),
                Just(l),
                prop::collection::vec(0.0f64..1.0, n),
                prop::collection::vec(0.0f64..1.0, l),
                prop::collection::vec(0.0f64..1.0, n * n),
                prop_oneof![Just(0.0), Just(1.0), 0.0f64..=1.0],
            )
        })
    }

    fn normalise(mut d: Vec<f64>, n: usize) -> Vec<f64> {
        for a in 0..n {
            d[a * n + a] = 0.0;
            let max = d[a * n..(a + 1) * n].iter().cloned().fold(0.0, f64::max);
            if max > 0.0 {
                for b in 0..n {
                    d[a * n + b] /= max;
                }
            }
        }
        d
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

        /// The DP reaches the enumerated optimum (to rounding), and is the enumerated optimum
        /// whenever that optimum is unique by a margin well above rounding; greedy never beats it.
        #[test]
        fn optimal_matches_exhaustive_and_bounds_greedy((n, l, h, t, d, alpha) in instance(), k in 0usize..6) {
            let d = normalise(d, n);
            let shape = shape_terms(&h, &t);
            let opt = optimal(&shape, &d, n, alpha);
            let s_opt = objective(&shape, &d, n, alpha, &opt);
            let all = exhaustive(&shape, &d, n, alpha, l);
            let best = all.iter().map(|x| x.0).fold(f64::NEG_INFINITY, f64::max);
            let tol = 1e-9;
            prop_assert!(s_opt >= best - tol, "dp {s_opt} < enumerated {best}");
            let near: Vec<&Vec<usize>> = all.iter().filter(|x| x.0 >= best - tol).map(|x| &x.1).collect();
            if near.len() == 1 {
                prop_assert_eq!(&opt, near[0]);
            } else {
                // Float ties: the DP's answer is one of the (near) optima.
                prop_assert!(near.contains(&&opt));
            }
            let g = greedy(&shape, &d, n, alpha, k % l);
            let s_g = objective(&shape, &d, n, alpha, &g);
            prop_assert!(s_g <= s_opt + tol, "greedy {s_g} > optimal {s_opt}");
        }

        /// α = 1: both methods put argmax_n S_h on every slice.
        #[test]
        fn alpha_one_is_per_slice_argmax((n, l, h, t, d, _a) in instance(), k in 0usize..6) {
            let d = normalise(d, n);
            let shape = shape_terms(&h, &t);
            let want: Vec<usize> = (0..l).map(|i| {
                let mut arg = 0;
                for m in 1..n { if shape[m * l + i] > shape[arg * l + i] { arg = m; } }
                arg
            }).collect();
            prop_assert_eq!(greedy(&shape, &d, n, 1.0, k % l), want.clone());
            prop_assert_eq!(optimal(&shape, &d, n, 1.0), want);
        }
    }

    #[test]
    fn shape_term_follows_eq6() {
        let h = [0.1, 0.3, 0.6];
        let t = [0.3, 0.6];
        let s = shape_terms(&h, &t);
        // Slice 0: worst |H - T| = 0.3 (member 2).
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(s[0], 1.0 - (0.2f64 / 0.3).powi(2)));
        assert!(close(s[2], 1.0));
        assert!(close(s[4], 0.0));
        // Slice 1: worst = 0.5 (member 0).
        assert!(close(s[1], 0.0));
        assert!(close(s[3], 1.0 - (0.3f64 / 0.5).powi(2)));
        assert!(close(s[5], 1.0));
    }

    #[test]
    fn shape_term_is_one_when_every_member_hits_the_target() {
        assert_eq!(shape_terms(&[0.4, 0.4, 0.4], &[0.4]), vec![1.0; 3]);
        // A single member: max |H - T| is its own error, so it scores 0 unless it hits T.
        assert_eq!(shape_terms(&[0.4], &[0.5]), vec![0.0]);
    }

    #[test]
    fn objective_counts_each_pair_from_both_sides() {
        // Asymmetric D: member 1 seen from 0 is 0.5, member 0 seen from 1 is 1.0.
        let d = [0.0, 0.5, 1.0, 0.0];
        let shape = [0.2, 0.4, 0.6, 0.8]; // S_h(0,·) = [0.2, 0.4], S_h(1,·) = [0.6, 0.8]
        let alpha = 0.25;
        let s = objective(&shape, &d, 2, alpha, &[0, 1]);
        let want = alpha * (0.2 + 0.8) + (1.0 - alpha) * ((1.0 - 0.25) + (1.0 - 1.0));
        assert!((s - want).abs() < 1e-15, "{s} vs {want}");
        assert_eq!(neighbour_terms(&d, 2, &[0, 1]), vec![0.75, 0.0]);
        assert_eq!(neighbour_terms(&d, 2, &[1]), vec![0.0]);
    }

    #[test]
    fn greedy_fills_outward_using_the_neighbour_on_the_fixed_side() {
        // 3 members, 3 slices, k = 1. S_h favours member 2 at slice 1, member 0 at slices 0, 2.
        // Member 2 seen from member 1 is similar (D_12 = 0.1), but not the other way round
        // (D_21 = 0.9): eq. 8 looks from the candidate, D_{n, d(j')}, so member 1 can follow 2.
        let shape = [
            0.9, 0.0, 0.9, // member 0
            0.5, 0.5, 0.5, // member 1
            0.0, 1.0, 0.0, // member 2
        ];
        let d = [
            0.0, 1.0, 1.0, //
            1.0, 0.0, 0.1, //
            1.0, 0.9, 0.0, //
        ];
        // α = 0.5: slice 0 candidates: m0 0.45 + 0.5·0 = 0.45, m1 0.25 + 0.5·0.99 = 0.745,
        // m2 0 + 0.5 = 0.5 → member 1 on both sides.
        assert_eq!(greedy(&shape, &d, 3, 0.5, 1), vec![1, 2, 1]);
        // α = 0.9 trades similarity for shape: m0 0.81 beats m1 0.549 and m2 0.1.
        assert_eq!(greedy(&shape, &d, 3, 0.9, 1), vec![0, 2, 0]);
        // Fixing slice 0 instead starts from member 0 there.
        assert_eq!(greedy(&shape, &d, 3, 0.9, 0)[0], 0);
    }

    #[test]
    fn ties_go_to_the_lowest_member() {
        // Identical members: D rows of zeros, all S_h = 1.
        let n = 4;
        let l = 5;
        let shape = shape_terms(&[0.3; 4], &[0.5; 5]);
        // Every member misses by the same amount, the worst one: S_h = 0 everywhere.
        assert_eq!(shape, vec![0.0; n * l]);
        let shape = shape_terms(&[0.3; 4], &[0.3; 5]);
        let d = vec![0.0; n * n];
        for alpha in [0.0, 0.5, 1.0] {
            assert_eq!(greedy(&shape, &d, n, alpha, 2), vec![0; l]);
            assert_eq!(optimal(&shape, &d, n, alpha), vec![0; l]);
        }
    }

    #[test]
    fn alpha_zero_answer_is_an_optimum() {
        // Only similarity counts; with D_nn = 0 any constant assignment is optimal and the
        // lexicographically smallest one is all zeros.
        let n = 4;
        let l = 5;
        let h = [0.1, 0.2, 0.5, 0.9];
        let t = [0.5, 0.9, 0.1, 0.3, 0.2];
        let d = normalise((0..n * n).map(|x| ((x * 7) % 5) as f64 / 4.0).collect(), n);
        let shape = shape_terms(&h, &t);
        let opt = optimal(&shape, &d, n, 0.0);
        let best = exhaustive(&shape, &d, n, 0.0, l)
            .into_iter()
            .map(|x| x.0)
            .fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(objective(&shape, &d, n, 0.0, &opt), best);
        assert_eq!(best, 2.0 * (l - 1) as f64);
        assert_eq!(opt, vec![0; l]);
        // Greedy at α = 0 keeps the fixed slice's shape choice and copies it outward.
        let g = greedy(&shape, &d, n, 0.0, 1);
        assert_eq!(g, vec![g[1]; l]);
        assert_eq!(objective(&shape, &d, n, 0.0, &g), best);
    }

    #[test]
    fn single_member_and_single_slice() {
        let shape = shape_terms(&[0.4], &[0.1, 0.2, 0.3]);
        assert_eq!(greedy(&shape, &[0.0], 1, 0.7, 2), vec![0, 0, 0]);
        assert_eq!(optimal(&shape, &[0.0], 1, 0.7), vec![0, 0, 0]);
        let shape = shape_terms(&[0.1, 0.5, 0.3], &[0.45]);
        let d = [0.0, 1.0, 0.5, 1.0, 0.0, 0.2, 0.5, 0.2, 0.0];
        assert_eq!(greedy(&shape, &d, 3, 0.2, 0), vec![1]);
        assert_eq!(optimal(&shape, &d, 3, 0.2), vec![1]);
        assert!(optimal(&[], &[0.0], 1, 0.5).is_empty());
    }

    #[test]
    fn dp_is_parallel_invariant_and_exact_for_many_slices_and_members() {
        // N ≥ PARALLEL_MEMBERS takes the rayon path; the result must not depend on threads.
        let n = PARALLEL_MEMBERS + 3;
        let l = 40;
        let mut x = 12345u64;
        let mut rnd = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        let h: Vec<f64> = (0..n).map(|_| rnd()).collect();
        let t: Vec<f64> = (0..l).map(|_| rnd()).collect();
        let d = normalise((0..n * n).map(|_| rnd()).collect(), n);
        let shape = shape_terms(&h, &t);
        let run = |threads| crate::testing::on_threads(threads, || optimal(&shape, &d, n, 0.7));
        let one = run(1);
        assert_eq!(one, run(2));
        let s_opt = objective(&shape, &d, n, 0.7, &one);
        let s_g = objective(&shape, &d, n, 0.7, &greedy(&shape, &d, n, 0.7, 1));
        assert!(s_g <= s_opt + 1e-9);
        // Local optimality: changing any one slice never helps.
        for i in 0..l {
            for m in 0..n {
                let mut a = one.clone();
                a[i] = m;
                assert!(objective(&shape, &d, n, 0.7, &a) <= s_opt + 1e-9);
            }
        }
    }

    #[test]
    fn max_plus_matches_a_plain_scan() {
        for len in [1, 7, 8, 9, 31] {
            let row: Vec<f64> = (0..len).map(|i| ((i * 37) % 11) as f64 * 0.1).collect();
            let next: Vec<f64> = (0..len).map(|i| ((i * 13) % 7) as f64 * 0.3).collect();
            let plain = row
                .iter()
                .zip(&next)
                .map(|(a, b)| a + b)
                .fold(f64::NEG_INFINITY, f64::max);
            assert_eq!(max_plus(&row, &next), plain);
            let a = argmax_plus(&row, &next);
            assert_eq!(row[a] + next[a], plain);
            assert!((0..a).all(|m| row[m] + next[m] < plain));
        }
    }
}
