//! Throughput of the MPS kernel (ignored: run with
//! `cargo test --release --test mps_perf -- --ignored --nocapture`; prints figures). The
//! table of docs/performance.md, "MPS throughput" (2k–128k particles, per phase, steady
//! state) is `cargo bench --bench mps -- --table`. (Figures from before the time step stopped
//! depending on the run's duration were taken at steps about 13× too short for these 30-step
//! runs, with correspondingly few CG iterations.)

use wavedb::mps::{Scene, simulate_with_timings};

/// The default breaking-wave scene at spacing `l0`, run for about `steps` steps.
fn scene(l0: f64, steps: f64) -> Scene {
    let mut s = Scene {
        l0,
        ..Scene::default()
    };
    let dt = 0.2 * l0 / (2.0 * 9.81 * 0.4f64).sqrt();
    s.duration = dt * steps;
    s.frames = 4;
    s
}

#[test]
#[ignore]
fn throughput_by_size_and_threads() {
    for l0 in [0.005, 0.0025] {
        for threads in [1, 2] {
            let s = scene(l0, 30.0);
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let (_, t) = pool.install(|| simulate_with_timings(&s, &|_| {}).unwrap());
            let ps = t.particle_steps as f64 / t.total;
            eprintln!(
                "l0 {l0}: {} particles, {threads} thread(s): {:.0} particle-steps/s ({:.0} fluid), \
                 {} steps, CG {:.1} it/step, {:.0} B/particle; s: search {:.2} explicit {:.2} \
                 assembly {:.2} solve {:.2} update {:.2} total {:.2}",
                t.particles,
                ps,
                t.fluid_particle_steps as f64 / t.total,
                t.steps,
                t.cg_iterations as f64 / t.steps as f64,
                t.working_bytes as f64 / t.particles as f64,
                t.neighbour_search,
                t.explicit,
                t.ppe_assembly,
                t.solve,
                t.update,
                t.total
            );
        }
    }
}
