//! The MPS solver's memory, measured by the allocator rather than reported by the solver: the
//! issue's goal of under 1 KiB per particle, and how much of the measured peak the solver's
//! own figure (`Timings::working_bytes`, the bench's "B/particle") accounts for.
//!
//! This binary holds one test, so the allocator's peak is this run's alone.

use peakmem_alloc::{INSTRUMENTED_SYSTEM, PeakMemAlloc, PeakMemAllocTrait};
use std::alloc::System;
use wavedb::mps::{Scene, Simulation, simulate_with_timings};

#[global_allocator]
static GLOBAL: &PeakMemAlloc<System> = &INSTRUMENTED_SYSTEM;

/// Bytes of a run's stored output: the boundary once, the fluid of every frame.
fn output_bytes(sim: &Simulation) -> usize {
    let b = &sim.boundary;
    let frames: usize = sim
        .frames
        .iter()
        .map(|f| {
            4 * (f.x.capacity()
                + f.y.capacity()
                + f.vx.capacity()
                + f.vy.capacity()
                + f.p.capacity())
        })
        .sum();
    4 * (b.x.capacity() + b.y.capacity()) + b.kind.capacity() + frames
}

/// The default breaking-wave scene at l0 = 5 mm (9 672 particles in all), released and run
/// for 40 ms, two frames stored. Measured: 114 steps, 0.46 MB of output, a peak of 6.16 MB
/// (637 bytes per particle), the solver's report 5.59 MB (98% of the peak without the
/// output).
#[test]
fn peak_heap_per_particle_is_under_one_kib_and_the_report_accounts_for_most_of_it() {
    let s = Scene {
        l0: 0.005,
        duration: 0.04,
        frames: 2,
        ..Scene::default()
    };
    GLOBAL.reset_peak_memory();
    let (sim, tm) = simulate_with_timings(&s, &|_| {}).unwrap();
    let peak = GLOBAL.get_peak_memory();
    let output = output_bytes(&sim);
    let per = peak as f64 / tm.particles as f64;
    let covered = tm.working_bytes as f64 / (peak - output) as f64;
    eprintln!(
        "{} particles, {} steps: output {:.2} MB, peak heap {:.2} MB ({per:.0} bytes per \
         particle), solver's report {:.2} MB ({:.0}% of the peak without the output)",
        tm.particles,
        tm.steps,
        output as f64 / 1e6,
        peak as f64 / 1e6,
        tm.working_bytes as f64 / 1e6,
        100.0 * covered
    );
    assert!(tm.steps > 5, "{} steps", tm.steps);
    assert!(per < 1024.0, "{per:.0} bytes per particle at the peak");
    // The report counts what the solver holds between steps; the peak adds what a phase
    // allocates for itself and drops.
    assert!(
        covered <= 1.0,
        "the report exceeds the measured peak: {covered}"
    );
    assert!(
        covered > 0.8,
        "the report misses a fifth of the peak: {covered}"
    );
}
