//! Marching cubes throughput on a wave-like slice stack: dense (every cube) against the narrow
//! band (only cube columns whose slice-end values change sign), docs/method.md §5; the `mesh`
//! stage's work per frame besides the files' fsync (mesh, PLY bytes, digest); and the re-edit
//! latency of the paper's pipeline.
//!
//! Grid 321 × 121 nodes (cell 5 mm over 1.6 × 0.6 m), 10 slices 0.1 m apart, `z_cells` 4 and 8;
//! each slice a synthetic plunging-wave distance field. Throughput in cubes of the dense grid
//! per second (criterion "elements").
//!
//! `reedit` runs `run pipelines/paper.toml --set stages.select.alpha=A` on a cache that holds
//! a run of that pipeline, each iteration with a new A (a repeated A would be a cache hit):
//! select, mesh (2 variants x 121 frames, files written), render and report recomputed. It
//! needs that cache, so it runs only when `WAVEDB_BENCH_CACHE` names it:
//!
//! ```sh
//! cargo run --release -- run pipelines/paper.toml --cache-dir /tmp/paper-cache   # once
//! WAVEDB_BENCH_CACHE=/tmp/paper-cache cargo bench --bench mesh -- reedit
//! ```
//!
//! Each iteration adds about 2.5 MB to that cache.

use criterion::{Criterion, SamplingMode, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use wavedb::app::{self, Common};
use wavedb::field::Grid2;
use wavedb::mesh::{MeshFormat, SliceStack, UpAxis, extract, extract_dense};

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
    // What the stage does per frame on top of marching cubes (`narrow_band`): the PLY bytes
    // and the digest the index keeps (the files' writing is measured by `reedit`).
    let stack = SliceStack::new(grid, &z, slices.iter().map(|s| s.as_slice()).collect(), 4)
        .expect("a consistent stack");
    let m = extract(&stack, true);
    group.throughput(Throughput::Bytes(
        MeshFormat::Ply.encode(&m, UpAxis::Y).len() as u64,
    ));
    group.bench_function("frame_ply_and_digest/z_cells=4", |b| {
        b.iter(|| black_box((MeshFormat::Ply.encode(black_box(&m), UpAxis::Y), m.digest())))
    });
    // The other two files of a frame: the compressed VTK PolyData and the USD clip's text.
    group.throughput(Throughput::Bytes(wavedb::mesh::vtp::write(&m).len() as u64));
    group.bench_function("frame_vtp/z_cells=4", |b| {
        b.iter(|| black_box(wavedb::mesh::vtp::write(black_box(&m))))
    });
    group.throughput(Throughput::Bytes(
        wavedb::mesh::usd::clip(&m, 1.0).len() as u64
    ));
    group.bench_function("frame_usd_clip/z_cells=4", |b| {
        b.iter(|| black_box(wavedb::mesh::usd::clip(black_box(&m), 1.0)))
    });
    group.finish();
}

/// The paper pipeline's re-edit latency (module header); skipped without a prepared cache.
fn reedit(c: &mut Criterion) {
    let Some(cache) = std::env::var_os("WAVEDB_BENCH_CACHE") else {
        eprintln!(
            "reedit: skipped; set WAVEDB_BENCH_CACHE to a cache holding a run of \
             pipelines/paper.toml (see the bench's header)"
        );
        return;
    };
    let out = tempfile::tempdir().expect("a temporary output directory");
    let run = || {
        // A fresh alpha per run, in [0.55, 0.65): no earlier run has stored it.
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .expect("a clock after 1970")
            .as_nanos();
        let alpha = 0.55 + (nanos % 100_000_000) as f64 * 1e-9;
        let common = Common {
            pipeline: "pipelines/paper.toml".into(),
            sets: vec![format!("stages.select.alpha={alpha}")],
            cache_dir: std::path::PathBuf::from(&cache),
        };
        let report = app::run(
            &common,
            &[],
            None,
            &app::NodeCheck::default(),
            Some(out.path()),
            false,
        )
        .expect("paper runs");
        assert!(!report.failed(), "a node failed");
        let ran = report.ran();
        assert!(
            ran.iter().any(|r| r.starts_with("mesh")),
            "nothing re-meshed: {ran:?}"
        );
        assert!(
            !ran.iter().any(|r| r.starts_with("simulate")),
            "the cache lacks the paper's simulations: run the pipeline once first"
        );
    };
    // The first run writes every other node's files into the new output directory.
    run();
    let mut group = c.benchmark_group("mesh");
    group.sampling_mode(SamplingMode::Flat);
    group.sample_size(10);
    group.warm_up_time(std::time::Duration::from_millis(100));
    group.measurement_time(std::time::Duration::from_secs(10));
    group.bench_function("reedit/paper_alpha", |b| b.iter(run));
    group.finish();
}

/// The warped interpolation on the paper's grid (1.6 × 0.6 m at 10 mm: 161 × 61 samples,
/// distance fields clamped to ± 4 cells as `sdf` stores them): one registration of two
/// adjacent slices, and one frame of 10 slices meshed linearly and warped (z_cells 4; the
/// warped frame registers its 9 pairs afresh, without [`wavedb::mesh::warp::register_memo`]),
/// and linearly through a member between each two slices.
fn warp(c: &mut Criterion) {
    use wavedb::mesh::warp::{WarpParams, register};
    let grid = Grid2 {
        origin: [0.0, 0.0],
        cell: 0.01,
        nx: 161,
        ny: 61,
    };
    let band = 4.0 * grid.cell as f32;
    let slices: Vec<Vec<f32>> = (0..10)
        .map(|s| {
            let u = s as f64 / 9.0;
            wave_slice(&grid, 0.1, 0.12 + 0.1 * (3.0 * u).sin(), 0.7 + 0.25 * u)
                .into_iter()
                .map(|v| v.clamp(-band, band))
                .collect()
        })
        .collect();
    let z: Vec<f64> = (0..10).map(|s| s as f64 * 0.1).collect();
    let p = WarpParams::default();
    let mut group = c.benchmark_group("warp");
    group.sample_size(20);
    group.bench_function("register_161x61", |b| {
        b.iter(|| register(&grid, black_box(&slices[3]), black_box(&slices[4]), &p))
    });
    let stack = SliceStack::new(grid, &z, slices.iter().map(|s| s.as_slice()).collect(), 4)
        .expect("a consistent stack");
    group.bench_function("frame_linear", |b| {
        b.iter(|| extract(black_box(&stack), true))
    });
    group.bench_function("frame_warped", |b| {
        b.iter(|| {
            // Distinct slices each time would defeat nothing: `extract_warped` uses the memo,
            // so the bench calls the parts it is made of.
            let flows: Vec<_> = (0..9)
                .map(|s| register(&grid, &slices[s], &slices[s + 1], &p))
                .collect();
            black_box(flows);
            wavedb::mesh::extract_warped(black_box(&stack), true, &p, &wavedb::node::NoAux, false)
        })
    });
    // One member passed through half way between each two slices (`through = "members"`,
    // a plane of its own at every second sample of the interval): the planes made in full
    // and meshed, linearly; the same with the warp takes twice the registrations.
    let members: Vec<Vec<f32>> = (0..9)
        .map(|s| {
            let u = (s as f64 + 0.5) / 9.0;
            wave_slice(&grid, 0.1, 0.12 + 0.1 * (3.0 * u).sin(), 0.7 + 0.25 * u)
                .into_iter()
                .map(|v| v.clamp(-band, band))
                .collect()
        })
        .collect();
    let knots: Vec<Vec<(f64, &[f32])>> =
        members.iter().map(|m| vec![(0.5, m.as_slice())]).collect();
    group.bench_function("frame_through_linear", |b| {
        b.iter(|| {
            wavedb::mesh::extract_through(
                black_box(&stack),
                &knots,
                wavedb::mesh::Blend::Linear,
                &p,
                &wavedb::node::NoAux,
                true,
            )
        })
    });
    group.finish();
}

criterion_group!(benches, bench, reedit, warp);
criterion_main!(benches);
