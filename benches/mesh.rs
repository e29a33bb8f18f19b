//! Marching cubes throughput on a wave-like slice stack: dense (every cube) against the narrow
//! band (only cube columns whose slice-end values change sign), METHOD.md §5.
//!
//! Grid 321 × 121 nodes (cell 5 mm over 1.6 × 0.6 m), 10 slices 0.1 m apart, `z_cells` 4 and 8;
//! each slice a synthetic plunging-wave distance field. Throughput in cubes of the dense grid
//! per second (criterion "elements").

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use wavedb::field::Grid2;
use wavedb::mesh::{SliceStack, extract, extract_dense};

/// Still water of depth `d`, a crest of height `a` at `xc` and a lip thrown ahead of it
/// (positive in water, approximate distance in metres).
fn wave_slice(grid: &Grid2, d: f64, a: f64, xc: f64) -> Vec<f32> {
    let mut out = vec![0.0; grid.len()];
    for j in 0..grid.ny {
        for i in 0..grid.nx {
            let (x, y) = (grid.x(i), grid.y(j));
            let w = 0.18;
            let g = (-((x - xc) / w).powi(2)).exp();
            let eta = d + a * g;
            let slope = -2.0 * a * (x - xc) / (w * w) * g;
            let body = (eta - y) / (1.0 + slope * slope).sqrt();
            let (lx, ly, r) = (xc + 0.9 * w, d + 0.75 * a, 0.3 * a);
            let lip = r - ((x - lx).powi(2) + (y - ly).powi(2)).sqrt();
            out[grid.index(i, j)] = body.max(lip) as f32;
        }
    }
    out
}

fn bench(c: &mut Criterion) {
    let grid = Grid2 {
        origin: [0.0, 0.0],
        cell: 0.005,
        nx: 321,
        ny: 121,
    };
    let slices: Vec<Vec<f32>> = (0..10)
        .map(|s| {
            let u = s as f64 / 9.0;
            wave_slice(&grid, 0.2, 0.22 + 0.1 * (3.0 * u).sin(), 0.7 + 0.25 * u)
        })
        .collect();
    let z: Vec<f64> = (0..10).map(|s| s as f64 * 0.1).collect();
    let mut group = c.benchmark_group("mesh");
    group.sample_size(20);
    group.measurement_time(std::time::Duration::from_secs(4));
    for z_cells in [4, 8] {
        let stack = SliceStack::new(
            grid,
            &z,
            slices.iter().map(|s| s.as_slice()).collect(),
            z_cells,
        )
        .expect("a consistent stack");
        let cubes = (grid.nx - 1) * (grid.ny - 1) * (stack.nz() - 1);
        group.throughput(Throughput::Elements(cubes as u64));
        let m = extract(&stack, true);
        eprintln!(
            "z_cells {z_cells}: {cubes} cubes, {} triangles, {} vertices",
            m.triangle_count(),
            m.vertex_count()
        );
        group.bench_function(format!("dense/z_cells={z_cells}"), |b| {
            b.iter(|| black_box(extract_dense(black_box(&stack), true)))
        });
        group.bench_function(format!("narrow_band/z_cells={z_cells}"), |b| {
            b.iter(|| black_box(extract(black_box(&stack), true)))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
