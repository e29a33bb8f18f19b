//! Benchmarks of the `select` kernel (docs/method.md §4): the paper's size (N = 15 members,
//! L = 10 slices) and a large database (N = 1000, L = 200), greedy (eq. 8) and exact (eq. 7),
//! all on one rayon thread. Goals: under 1 ms and under 1 s respectively.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use wavedb::selection::{
    Align, Inputs, Method, SelectParams, Target, greedy, optimal, select, shape_terms,
};

/// A deterministic synthetic database: N members, T frames, nx columns.
struct Db {
    h: Vec<f64>,
    d: Vec<f64>,
    times: Vec<f64>,
    series: Vec<Vec<f64>>,
    heights: Vec<f32>,
    nx: usize,
}

fn database(n: usize, nt: usize, nx: usize) -> Db {
    let mut x = 0x2545_f491_4f6c_dd1du64;
    let mut rnd = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64
    };
    let amps: Vec<f64> = (0..n).map(|_| 0.05 + 0.3 * rnd()).collect();
    let delays: Vec<f64> = (0..n).map(|_| 0.3 * rnd()).collect();
    let times: Vec<f64> = (0..nt).map(|f| f as f64 / 60.0).collect();
    let wave = |m: usize, x: f64, t: f64| {
        let r = (x - 1.5 * (t - delays[m])) / 0.2;
        0.2 + amps[m] * (-r * r).exp()
    };
    let series: Vec<Vec<f64>> = (0..n)
        .map(|m| times.iter().map(|&t| wave(m, 1.5, t)).collect())
        .collect();
    let h = series
        .iter()
        .map(|s| s.iter().cloned().fold(f64::NEG_INFINITY, f64::max))
        .collect();
    let mut heights = Vec::with_capacity(n * nt * nx);
    for m in 0..n {
        for &t in &times {
            for a in 0..nx {
                heights.push(wave(m, 3.0 * a as f64 / nx as f64, t) as f32);
            }
        }
    }
    let mut d = vec![0.0; n * n];
    for a in 0..n {
        for b in 0..n {
            d[a * n + b] = (amps[a] - amps[b]).powi(2) + (delays[a] - delays[b]).powi(2);
        }
        let max = d[a * n..(a + 1) * n].iter().cloned().fold(0.0, f64::max);
        for b in 0..n {
            d[a * n + b] /= max.max(f64::MIN_POSITIVE);
        }
    }
    Db {
        h,
        d,
        times,
        series,
        heights,
        nx,
    }
}

fn params(slices: usize, method: Method, align: Align) -> SelectParams {
    SelectParams {
        slices,
        method,
        align,
        ..SelectParams::new(
            1.5,
            Target::Bump {
                base: 0.3,
                peak: 0.45,
                center: 0.5,
                width: 0.6,
            },
        )
    }
}

fn bench(c: &mut Criterion) {
    // One worker for the whole run: the goals are single-thread figures. (A scoped pool cannot
    // wrap the criterion calls, which are not Send.)
    let single = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build_global();
    assert!(single.is_ok(), "the global rayon pool was already built");
    {
        // The paper's experiment: 15 members, 120 frames, a 256-column grid, 10 slices.
        let small = database(15, 120, 256);
        // A large database: 1000 members; 120 frames on a 32-column grid keeps memory modest.
        let large = database(1000, 120, 32);
        for (name, db, slices) in [("n15_l10", &small, 10), ("n1000_l200", &large, 200)] {
            let inputs = Inputs {
                section_heights: &db.h,
                dissimilarity: &db.d,
                times: &db.times,
                section_series: &db.series,
                heights: &db.heights,
                nx: db.nx,
            };
            let n = db.h.len();
            let mut g = c.benchmark_group(format!("selection/{name}"));
            if n > 100 {
                g.sample_size(10);
            }
            let p = params(slices, Method::Greedy, Align::None);
            let targets = p.targets();
            let shape = shape_terms(&db.h, &targets);
            g.bench_function("greedy", |b| {
                b.iter(|| greedy(black_box(&shape), &db.d, n, 0.7, 1))
            });
            g.bench_function("optimal", |b| {
                b.iter(|| optimal(black_box(&shape), &db.d, n, 0.7))
            });
            for (label, method, align) in [
                ("select_greedy", Method::Greedy, Align::None),
                ("select_optimal", Method::Optimal, Align::None),
                ("select_optimal_arrival", Method::Optimal, Align::Arrival),
            ] {
                let p = params(slices, method, align);
                g.bench_function(label, |b| {
                    b.iter(|| select(black_box(&p), &inputs).unwrap())
                });
            }
            g.finish();
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
