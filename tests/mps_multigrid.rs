//! The multigrid preconditioner of the pressure solve (`solver.preconditioner`) against
//! Jacobi on real systems of the default breaking-wave scene.

mod common;

use wavedb::mps::{Preconditioner, Scene, Simulation, Timings, simulate, simulate_with_timings};

/// Velocity scale of the default scene, `sqrt(2 g H)` with H = 0.4 m.
fn u_ref() -> f64 {
    (2.0 * 9.81 * 0.4f64).sqrt()
}

/// The default scene at spacing `l0`, for `steps` steps of the Courant limit at rest.
fn scene(l0: f64, steps: f64, pc: Preconditioner) -> Scene {
    let mut s = Scene {
        l0,
        ..Scene::default()
    };
    s.duration = steps * s.solver.courant * l0 / u_ref();
    s.frames = 1;
    s.solver.preconditioner = pc;
    s
}

/// Spacing for about `n` particles in the default scene (as in `benches/mps.rs`).
fn spacing_for(n: f64) -> f64 {
    (11.2 + (11.2f64 * 11.2 + 4.0 * n * 0.185).sqrt()) / (2.0 * n)
}

fn timed(s: &Scene) -> Timings {
    simulate_with_timings(s, &|_| {}).unwrap().1
}

fn iterations_per_step(t: &Timings) -> f64 {
    t.cg_iterations as f64 / t.steps as f64
}

/// Jacobi-PCG needs iterations growing as √N (53, 109, 206 a step at 2k, 8k, 32k
/// particles); with multigrid the count stays about flat. Measured over the first 15 steps:
/// 17.9, 19.3, 20.3 a step.
#[test]
fn multigrid_iterations_stay_flat_from_2k_to_32k_particles() {
    let its: Vec<f64> = [2e3, 8e3, 32e3]
        .iter()
        .map(|&n| {
            iterations_per_step(&timed(&scene(
                spacing_for(n),
                15.0,
                Preconditioner::Multigrid,
            )))
        })
        .collect();
    eprintln!("multigrid CG iterations per step at 2k, 8k, 32k particles: {its:?}");
    assert!(its.iter().all(|&i| i <= 26.0), "{its:?}");
    assert!(its[2] <= 1.25 * its[0], "{its:?}");
    let jacobi = iterations_per_step(&timed(&scene(
        spacing_for(8e3),
        15.0,
        Preconditioner::Jacobi,
    )));
    assert!(
        jacobi > 4.0 * its[1],
        "jacobi {jacobi} against multigrid {}",
        its[1]
    );
}

fn bits(sim: &Simulation) -> Vec<u32> {
    sim.frames
        .iter()
        .flat_map(|f| f.x.iter().chain(&f.y).chain(&f.vx).chain(&f.vy).chain(&f.p))
        .map(|v| v.to_bits())
        .collect()
}

/// With multigrid, 1 and 2 threads give bit-identical frames (about 6k particles, so the
/// fine level and the PCG vectors are split between threads).
#[test]
fn multigrid_frames_are_identical_for_one_and_two_threads() {
    let mut s = scene(0.006, 30.0, Preconditioner::Multigrid);
    s.frames = 3;
    let run = |n: usize| common::on_threads(n, || simulate_with_timings(&s, &|_| {}).unwrap());
    let ((a, ta), (b, _)) = (run(1), run(2));
    assert!(iterations_per_step(&ta) < 30.0, "multigrid in use: {ta:?}");
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a, b);
}

/// Both preconditioners stop at the same relative residual, so a short run gives the same
/// frames within the tolerance's effect: 60 steps of the default scene at l0 = 0.01, the
/// largest position difference measured 6e-8 m (l0 / 170,000) and pressure 2e-6 of its
/// largest value.
#[test]
fn multigrid_and_jacobi_give_the_same_frames() {
    let run = |pc| simulate(&scene(0.01, 60.0, pc), &|_| {}).unwrap();
    let (j, m) = (run(Preconditioner::Jacobi), run(Preconditioner::Multigrid));
    let (fj, fm) = (j.frames.last().unwrap(), m.frames.last().unwrap());
    assert_eq!(fj.x.len(), fm.x.len());
    let max_diff = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .fold(0.0f64, |s, (p, q)| s.max((*p as f64 - *q as f64).abs()))
    };
    let dx = max_diff(&fj.x, &fm.x).max(max_diff(&fj.y, &fm.y));
    let pmax = fj.p.iter().fold(0.0f64, |s, &p| s.max(p as f64));
    let dp = max_diff(&fj.p, &fm.p) / pmax;
    eprintln!("after 60 steps: max position difference {dx:.2e} m, pressure {dp:.2e} of max");
    assert!(dx < 1e-6, "{dx}");
    assert!(dp < 1e-4, "{dp}");
}
