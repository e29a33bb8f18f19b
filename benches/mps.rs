//! Criterion benchmark of the MPS kernel: the default breaking-wave scene, a few dozen steps.

use criterion::{Criterion, criterion_group, criterion_main};
use wavedb::mps::{Scene, simulate};

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("mps");
    g.sample_size(10)
        .measurement_time(std::time::Duration::from_secs(10));
    for l0 in [0.01, 0.005] {
        let mut s = Scene {
            l0,
            ..Scene::default()
        };
        s.duration = 40.0 * 0.2 * l0 / (2.0 * 9.81 * 0.4f64).sqrt();
        s.frames = 1;
        g.bench_function(format!("default_scene_40_steps_l0_{l0}"), |b| {
            b.iter(|| simulate(&s, &|_| {}).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
