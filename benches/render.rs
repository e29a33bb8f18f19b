//! Benchmarks of the picture kernels: the mesh shader on a ~100k-triangle wave, a chart,
//! a particle preview and PNG encoding.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use wavedb::render::shade::testmesh::wave;
use wavedb::render::{Camera, Chart, Series, Style, line_chart, particles, shade_mesh};

fn bench(c: &mut Criterion) {
    let tank = ([0.0, 0.0, 0.0], [4.0, 1.5, 2.0]);
    let mesh = wave(4.0, 2.0, 0.5, 316, 158);
    let cam = Camera::looking_at_box(tank.0, tank.1, 960, 540);
    c.bench_function("shade_mesh_100k_960x540", |b| {
        b.iter(|| shade_mesh(black_box(&mesh), &cam, Some(tank), "frame"))
    });
    let img = shade_mesh(&mesh, &cam, Some(tank), "frame");
    c.bench_function("to_png_960x540_render", |b| {
        b.iter(|| black_box(&img).to_png())
    });

    let pts: Vec<(f64, f64)> = (0..2000)
        .map(|i| (i as f64, (i as f64 * 0.01).sin()))
        .collect();
    let chart = Chart {
        title: "chart".into(),
        series: vec![Series {
            name: "s".into(),
            color: [200, 30, 30],
            points: pts,
            style: Style::LineMarkers,
        }],
        ..Chart::default()
    };
    c.bench_function("line_chart_2000_points", |b| {
        b.iter(|| line_chart(black_box(&chart)))
    });

    let parts: Vec<(f32, f32, f32)> = (0..100)
        .flat_map(|j| (0..50).map(move |i| (i as f32 * 0.02, j as f32 * 0.02, j as f32)))
        .collect();
    c.bench_function("particles_5000_900px", |b| {
        b.iter(|| {
            particles(
                black_box(&parts),
                (0.0, 100.0),
                ([0.0, 0.0], [4.0, 2.5]),
                &[],
                "p",
                900,
            )
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
