//! Benchmarks of the field and features kernels at the paper's scale (docs/method.md §1, §6):
//! gridding (eq. 3), `build_database` (eqs. 4–5) for 15 and 100 members, the signed distance
//! field per frame (§5), and the stored size of one member's fields.
//!
//! Run with `cargo bench --bench field`; figures are medians of short measurements.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use wavedb::features::build_database;
use wavedb::field::Fields;
use wavedb::field::grid::{GridParams, density_frames, tank_grid};
use wavedb::field::sdf::signed_distance;

const TANK: [f64; 2] = [1.6, 0.6];
const L0: f64 = 0.005;
const FRAMES: usize = 120;

/// A cheap deterministic jitter in [-0.5, 0.5).
fn jitter(k: u64) -> f64 {
    let h = k
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .rotate_left(29)
        .wrapping_mul(0xBF58_476D_1CE4_E5B9);
    (h >> 11) as f64 / (1u64 << 53) as f64 - 0.5
}

/// A collapsing water column, 100 × 80 particles (8000) at l0 = 5 mm, over 120 frames:
/// the column spreads and flattens with time, with jitter like a disordered particle cloud.
fn dam_break_frames() -> Vec<(f64, Vec<f32>, Vec<f32>)> {
    (0..FRAMES)
        .map(|t| {
            let s = t as f64 / FRAMES as f64;
            let (stretch, squash) = (1.0 + 2.0 * s, 1.0 / (1.0 + 2.0 * s));
            let mut x = Vec::with_capacity(8000);
            let mut y = Vec::with_capacity(8000);
            for j in 0..80 {
                for i in 0..100 {
                    let k = (t * 8000 + j * 100 + i) as u64;
                    let px = (i as f64 + 0.5 + 0.3 * jitter(2 * k)) * L0 * stretch;
                    let py = (j as f64 + 0.5 + 0.3 * jitter(2 * k + 1)) * L0 * squash;
                    x.push(px.min(TANK[0]) as f32);
                    y.push(py as f32);
                }
            }
            (t as f64 / 60.0, x, y)
        })
        .collect()
}

/// Synthetic density fields of realistic size and sparsity (121 frames × 161 × 61): a
/// travelling, steepening wave whose amplitude depends on the member, with a smooth step two
/// cells wide across the surface and exact zeros in the air above it.
fn synthetic_member(n: usize, members: usize) -> Fields {
    let grid = tank_grid(TANK, 0.01, &GridParams::default());
    let frames = 121;
    let amp = 0.1 + 0.2 * n as f64 / members as f64;
    let mut data = Vec::with_capacity(frames * grid.len());
    for t in 0..frames {
        let s = t as f64 / frames as f64;
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let x = grid.x(i);
                let front = 0.2 + 1.2 * s * (0.8 + 0.4 * amp);
                let h = 0.1 + amp * (-((x - front) / 0.15).powi(2)).exp() * (1.0 - 0.5 * s);
                let d = (h - grid.y(j)) / 0.02;
                let v = if d < -2.0 { 0.0 } else { 0.5 + 0.5 * d.tanh() };
                data.push(v as f32);
            }
        }
    }
    Fields {
        grid,
        times: (0..frames).map(|t| t as f64 / 60.0).collect(),
        data,
    }
}

fn stored_size(label: &str, f: &Fields) {
    let raw = rmp_serde::to_vec(f).expect("encode");
    let packed = zstd::encode_all(raw.as_slice(), 3).expect("zstd");
    println!(
        "stored size per member ({label}): rmp-serde {:.2} MB, zstd(3) {:.3} MB, ratio {:.1}",
        raw.len() as f64 / 1e6,
        packed.len() as f64 / 1e6,
        raw.len() as f64 / packed.len() as f64
    );
}

fn gridding(c: &mut Criterion) {
    let frames = dam_break_frames();
    let refs: Vec<(f64, &[f32], &[f32])> = frames
        .iter()
        .map(|(t, x, y)| (*t, x.as_slice(), y.as_slice()))
        .collect();
    let p = GridParams::default();
    let grid = tank_grid(TANK, L0, &p);
    let particles = frames.iter().map(|f| f.1.len()).sum::<usize>();
    let mut g = c.benchmark_group("grid");
    g.sample_size(10).measurement_time(Duration::from_secs(6));
    g.throughput(Throughput::Elements(particles as u64));
    g.bench_function("density_frames_8k_particles_120_frames_cell_1", |b| {
        b.iter(|| density_frames(black_box(&grid), black_box(&refs), L0, &p))
    });
    g.finish();
    let fields = density_frames(&grid, &refs, L0, &p);
    stored_size(
        &format!("gridded {}×{}×{}", FRAMES, grid.nx, grid.ny),
        &fields,
    );

    let mut g = c.benchmark_group("sdf");
    g.sample_size(20).measurement_time(Duration::from_secs(3));
    let frame = fields.frame(FRAMES / 2);
    g.bench_function("one_frame_321x121_band_4", |b| {
        b.iter(|| signed_distance(black_box(&grid), black_box(frame), 0.5, 4.0))
    });
    let syn = synthetic_member(7, 15);
    let frame = syn.frame(60);
    g.bench_function("one_frame_161x61_band_4", |b| {
        b.iter(|| signed_distance(black_box(&syn.grid), black_box(frame), 0.5, 4.0))
    });
    g.finish();
}

fn database(c: &mut Criterion) {
    let mut g = c.benchmark_group("features");
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    for n in [15usize, 100] {
        let members: Vec<Fields> = (0..n).map(|k| synthetic_member(k, n)).collect();
        if n == 15 {
            stored_size("synthetic 121×161×61", &members[0]);
        }
        let named: Vec<(String, &Fields)> = members
            .iter()
            .enumerate()
            .map(|(k, f)| (format!("m{k}"), f))
            .collect();
        g.bench_function(format!("build_database_{n}_members_121x161x61"), |b| {
            b.iter(|| build_database(black_box(&named), 0.5).expect("database"))
        });
    }
    g.finish();
}

criterion_group!(benches, gridding, database);
criterion_main!(benches);
