//! The sparse pressure Poisson system and its preconditioned conjugate gradient solvers: Jacobi
//! ([`solve`]) and multigrid ([`solve_multigrid`], the preconditioner in [`super::amg`]).
//!
//! The system is `(D − N) p = b` with `D` diagonal and `N` the off-diagonal couplings, stored
//! row-chunked (see [`super::grid`]). It is symmetric positive definite: Dirichlet (free
//! surface) rows are identity rows whose columns are dropped from the other rows, and the
//! compressibility term makes the diagonal strictly dominant. Dot products are sums of
//! per-chunk partial sums taken in chunk order, so the iterates are bit-identical for any
//! number of threads.
//!
//! Jacobi-PCG needs iterations in proportion to 1/l0 (√N at a fixed scene); the multigrid
//! preconditioner holds about 20 a step at every size, so it is the default. The variants
//! measured against the kept forms (other preconditioners and cycles, f32 storage, 16-bit
//! columns, warm starts) are recorded in docs/performance.md, "Experiments".

use rayon::prelude::*;

use super::amg::Hierarchy;
use super::grid::{CHUNK, Rows};

/// `(D − N)`: `diag[r]` and, per row, the off-diagonal magnitudes `N_rc` (stored positive).
///
/// The solver's systems store `N` in f32 ([`Matrix`]): the fine-level product streams the
/// matrix once per CG iteration and is bound by memory traffic from about 100k rows on, and 8
/// instead of 12 bytes an entry cut that traffic by a third. The assembly rounds each coupling
/// to f32 *before* summing it into the f64 diagonal, so the stored matrix is exactly
/// symmetric, keeps its exact row sums (`A 1` = the compressibility term) and is the system CG
/// solves to its tolerance; the rounding (relative 6e-8 per coupling) moves the pressure far
/// less than the 1e-6 tolerance does (test `f32_couplings_change_the_pressure_far_less_than_
/// the_tolerance` in `super::solver`). Tests build f64 systems as references.
#[derive(Default)]
pub(crate) struct Matrix<V = f32> {
    pub diag: Vec<f64>,
    pub off: Rows<V>,
}

/// An off-diagonal value type of a [`Matrix`]: f32 (the solver's) or f64 (references).
pub(crate) trait Value: Copy + Send + Sync + Default + Into<f64> {}
impl Value for f32 {}
impl Value for f64 {}

/// Scratch vectors of the solver, reused between steps.
#[derive(Default)]
pub(crate) struct CgWork {
    r: Vec<f64>,
    d: Vec<f64>,
    q: Vec<f64>,
    /// Preconditioned residual (multigrid only).
    z: Vec<f64>,
}

impl CgWork {
    /// Bytes held.
    pub fn bytes(&self) -> usize {
        (self.r.capacity() + self.d.capacity() + self.q.capacity() + self.z.capacity()) * 8
    }
}

/// Outcome of one solve.
#[derive(Clone, Copy, Debug)]
pub(crate) struct CgResult {
    pub iterations: u32,
    /// `|b − A x| / |b|` at exit (0 when b = 0).
    pub relative_residual: f64,
    pub converged: bool,
}

/// Fixed-order sum of per-chunk partial sums.
fn ordered_sum(parts: Vec<f64>) -> f64 {
    parts.into_iter().fold(0.0, |a, b| a + b)
}

/// `Σ_k vals[k] x[cols[k]]`: four interleaved partial sums `(s0 + s1) + (s2 + s3)` over
/// k mod 4, so the adds form four short chains instead of one long one (a row of about 26
/// entries would be one chain of 26 dependent adds, whose latency bounds the product; the
/// gain is in docs/performance.md, "Experiments").
#[inline]
fn coupled_sum<V: Value>(cols: &[u32], vals: &[V], x: &[f64]) -> f64 {
    let mut s = [0.0f64; 4];
    let mut cs = cols.chunks_exact(4);
    let mut vs = vals.chunks_exact(4);
    for (c, v) in (&mut cs).zip(&mut vs) {
        for k in 0..4 {
            s[k] += v[k].into() * x[c[k] as usize];
        }
    }
    for (k, (&c, &v)) in cs.remainder().iter().zip(vs.remainder()).enumerate() {
        s[k] += v.into() * x[c as usize];
    }
    (s[0] + s[1]) + (s[2] + s[3])
}

/// `y = A x`, returning `x · y`.
fn apply<V: Value>(a: &Matrix<V>, x: &[f64], y: &mut [f64]) -> f64 {
    let parts: Vec<f64> = y
        .par_chunks_mut(CHUNK)
        .zip(a.off.chunks.par_iter())
        .enumerate()
        .map(|(k, (yc, ch))| {
            let base = k * CHUNK;
            let mut dot = 0.0;
            for (r, yr) in yc.iter_mut().enumerate() {
                let i = base + r;
                let (cols, vals) = ch.row(r);
                let s = a.diag[i] * x[i] - coupled_sum(cols, vals, x);
                *yr = s;
                dot += x[i] * s;
            }
            dot
        })
        .collect();
    ordered_sum(parts)
}

/// |b|² for both CG variants' stopping test; for b = 0 the exact solution x = 0 as the
/// finished result instead.
fn rhs_norm2(b: &[f64], x: &mut [f64]) -> Result<f64, CgResult> {
    let bnorm2 = dot(b, b);
    if bnorm2 == 0.0 {
        x.fill(0.0);
        return Err(CgResult {
            iterations: 0,
            relative_residual: 0.0,
            converged: true,
        });
    }
    Ok(bnorm2)
}

/// Solves `A x = b` by Jacobi-preconditioned CG from the initial guess in `x` (warm start),
/// until `|r| ≤ tol · |b|` or `max_iter` iterations.
pub(crate) fn solve<V: Value>(
    a: &Matrix<V>,
    b: &[f64],
    x: &mut [f64],
    tol: f64,
    max_iter: u32,
    w: &mut CgWork,
) -> CgResult {
    let m = b.len();
    let bnorm2 = match rhs_norm2(b, x) {
        Ok(n) => n,
        Err(solved) => return solved,
    };
    let goal2 = tol * tol * bnorm2;
    w.r.resize(m, 0.0);
    w.d.resize(m, 0.0);
    w.q.resize(m, 0.0);
    let (r, d, q) = (&mut w.r, &mut w.d, &mut w.q);
    // r = b − A x, d = M⁻¹ r.
    apply(a, x, q);
    let parts: Vec<(f64, f64)> = r
        .par_chunks_mut(CHUNK)
        .zip(d.par_chunks_mut(CHUNK))
        .enumerate()
        .map(|(k, (rc, dc))| {
            let (mut rz, mut rr) = (0.0, 0.0);
            for t in 0..rc.len() {
                let i = k * CHUNK + t;
                let ri = b[i] - q[i];
                rc[t] = ri;
                dc[t] = ri / a.diag[i];
                rz += ri * dc[t];
                rr += ri * ri;
            }
            (rz, rr)
        })
        .collect();
    let mut rz = ordered_sum(parts.iter().map(|p| p.0).collect());
    let mut rr = ordered_sum(parts.iter().map(|p| p.1).collect());
    let mut it = 0;
    while rr > goal2 && it < max_iter {
        let dq = apply(a, d, q);
        if dq.is_nan() || dq <= 0.0 || dq.is_infinite() {
            break;
        }
        let alpha = rz / dq;
        let parts: Vec<(f64, f64)> = x
            .par_chunks_mut(CHUNK)
            .zip(r.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(k, (xc, rc))| {
                let (mut rz, mut rr) = (0.0, 0.0);
                for t in 0..xc.len() {
                    let i = k * CHUNK + t;
                    xc[t] += alpha * d[i];
                    rc[t] -= alpha * q[i];
                    rz += rc[t] * rc[t] / a.diag[i];
                    rr += rc[t] * rc[t];
                }
                (rz, rr)
            })
            .collect();
        let rz_new = ordered_sum(parts.iter().map(|p| p.0).collect());
        rr = ordered_sum(parts.iter().map(|p| p.1).collect());
        let beta = rz_new / rz;
        rz = rz_new;
        let r: &[f64] = r;
        d.par_chunks_mut(CHUNK).enumerate().for_each(|(k, dc)| {
            for t in 0..dc.len() {
                let i = k * CHUNK + t;
                dc[t] = r[i] / a.diag[i] + beta * dc[t];
            }
        });
        it += 1;
    }
    let rel = (rr / bnorm2).sqrt();
    CgResult {
        iterations: it,
        relative_residual: rel,
        converged: rr <= goal2,
    }
}

/// Fixed-order dot product of two vectors (per-chunk partial sums in chunk order).
fn dot(x: &[f64], y: &[f64]) -> f64 {
    ordered_sum(
        x.par_chunks(CHUNK)
            .zip(y.par_chunks(CHUNK))
            .map(|(a, b)| a.iter().zip(b).map(|(u, v)| u * v).sum())
            .collect(),
    )
}

/// `x += α d`.
fn axpy(alpha: f64, d: &[f64], x: &mut [f64]) {
    x.par_chunks_mut(CHUNK)
        .zip(d.par_chunks(CHUNK))
        .for_each(|(xc, dc)| {
            for (x, d) in xc.iter_mut().zip(dc) {
                *x += alpha * d;
            }
        });
}

/// Solves `A x = b` by CG preconditioned with one multigrid V-cycle of `h` (set up for `a`),
/// from the initial guess in `x`, until `|r| ≤ tol · |b|` or `max_iter` iterations. The
/// stopping test is the same as [`solve`]'s.
pub(crate) fn solve_multigrid<V: Value>(
    a: &Matrix<V>,
    b: &[f64],
    x: &mut [f64],
    tol: f64,
    max_iter: u32,
    w: &mut CgWork,
    h: &mut Hierarchy,
) -> CgResult {
    let m = b.len();
    let bnorm2 = match rhs_norm2(b, x) {
        Ok(n) => n,
        Err(solved) => return solved,
    };
    let goal2 = tol * tol * bnorm2;
    for v in [&mut w.r, &mut w.d, &mut w.q, &mut w.z] {
        v.resize(m, 0.0);
    }
    let (r, d, q, z) = (&mut w.r, &mut w.d, &mut w.q, &mut w.z);
    apply(a, x, q);
    r.par_chunks_mut(CHUNK).enumerate().for_each(|(k, rc)| {
        for (t, rt) in rc.iter_mut().enumerate() {
            let i = k * CHUNK + t;
            *rt = b[i] - q[i];
        }
    });
    let mut rr = dot(r, r);
    let mut it = 0;
    let mut rz = 0.0;
    if rr > goal2 {
        rz = h.apply(r, z);
        d.copy_from_slice(z);
    }
    // Each iteration makes five passes over the fine vectors besides the product: r and
    // |r|² (the stopping test), the restriction, z = M⁻¹ r with r·z (the preconditioner's last
    // pass, see `Hierarchy::apply`), and x += α d together with d = z + β d (x is not read
    // inside the loop, so its update waits for the pass that rewrites d). The arithmetic is
    // that of the textbook order, value for value.
    while rr > goal2 && it < max_iter {
        let dq = apply(a, d, q);
        if dq.is_nan() || dq <= 0.0 || dq.is_infinite() {
            break;
        }
        let alpha = rz / dq;
        let parts: Vec<f64> = r
            .par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(k, rc)| {
                let mut rr = 0.0;
                let qc = &q[k * CHUNK..];
                for (rt, qt) in rc.iter_mut().zip(qc) {
                    *rt -= alpha * qt;
                    rr += *rt * *rt;
                }
                rr
            })
            .collect();
        rr = ordered_sum(parts);
        it += 1;
        if rr <= goal2 {
            axpy(alpha, d, x);
            break;
        }
        let rz_new = h.apply(r, z);
        let beta = rz_new / rz;
        rz = rz_new;
        x.par_chunks_mut(CHUNK)
            .zip(d.par_chunks_mut(CHUNK))
            .zip(z.par_chunks(CHUNK))
            .for_each(|((xc, dc), zc)| {
                for ((x, d), z) in xc.iter_mut().zip(dc.iter_mut()).zip(zc) {
                    *x += alpha * *d;
                    *d = z + beta * *d;
                }
            });
    }
    let rel = (rr / bnorm2).sqrt();
    CgResult {
        iterations: it,
        relative_residual: rel,
        converged: rr <= goal2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 1D Dirichlet Laplacian plus a small shift, rows chunked like the solver's.
    fn laplacian_1d(m: usize, shift: f64) -> Matrix {
        let mut a = Matrix {
            diag: vec![2.0 + shift; m],
            ..Matrix::default()
        };
        a.off.build(0, m, &mut vec![(); m], |i, ch, _| {
            if i > 0 {
                ch.cols.push(i as u32 - 1);
                ch.vals.push(1.0);
            }
            if i + 1 < m {
                ch.cols.push(i as u32 + 1);
                ch.vals.push(1.0);
            }
        });
        a
    }

    #[test]
    fn cg_solves_a_laplacian_and_is_thread_count_independent() {
        let m = 1000;
        let a = laplacian_1d(m, 1e-3);
        let want: Vec<f64> = (0..m).map(|i| ((i as f64) * 0.01).sin()).collect();
        let mut b = vec![0.0; m];
        apply(&a, &want, &mut b);
        let run = |threads: usize| {
            crate::testing::on_threads(threads, || {
                let mut x = vec![0.0; m];
                let res = solve(&a, &b, &mut x, 1e-10, 5000, &mut CgWork::default());
                (x, res)
            })
        };
        let (x1, r1) = run(1);
        let (x2, r2) = run(2);
        assert!(r1.converged, "{r1:?}");
        assert_eq!(r1.iterations, r2.iterations);
        assert!(x1.iter().zip(&x2).all(|(a, b)| a.to_bits() == b.to_bits()));
        let err = x1
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-5, "max error {err}");
        // Warm start from the solution: no iteration needed.
        let mut x = want.clone();
        let res = solve(&a, &b, &mut x, 1e-8, 10, &mut CgWork::default());
        assert_eq!(res.iterations, 0);
        // b = 0 gives x = 0 at once.
        let mut x = want;
        let res = solve(&a, &vec![0.0; m], &mut x, 1e-8, 10, &mut CgWork::default());
        assert!(res.converged && x.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn cg_reports_non_convergence() {
        let a = laplacian_1d(2000, 0.0);
        let b = vec![1.0; 2000];
        let mut x = vec![0.0; 2000];
        let res = solve(&a, &b, &mut x, 1e-12, 10, &mut CgWork::default());
        assert!(!res.converged);
        assert_eq!(res.iterations, 10);
    }
}
