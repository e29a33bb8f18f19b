//! Benchmarks of the MPS kernel on the default breaking-wave scene.
//!
//! `cargo bench --bench mps` runs the criterion benchmark (a few dozen steps at two spacings).
//! `cargo bench --bench mps -- --table` instead prints the throughput table: about 2k, 8k, 32k
//! and 128k particles (fluid + wall + dummy; `MPS_TABLE_MAX=512e3` adds a 512k row and
//! `MPS_TABLE_MAX=1024e3` a 1M row too, to tell a cache-capacity step from asymptotic growth,
//! and `MPS_TABLE_MIN=32e3` drops the smaller sizes), both PCG preconditioners
//! (`MPS_TABLE_PC=jacobi` or `multigrid` for one; Jacobi needs 400–480 CG iterations a step
//! at 512k and 1M, and its rows take most of the 35 minutes a round of those two sizes took
//! with both), 1 and 2 threads (`MPS_TABLE_THREADS=1` or
//! `2` for one; a rayon pool per run), CG to the default tolerance (`MPS_TABLE_TOL` for
//! another), the run with the median time per step among `MPS_TABLE_RUNS` rounds (default 3; a
//! round runs every configuration once, sizes in turn, and each growth exponent is the median
//! of those taken within a round, which cancels a slow drift of a shared machine's speed):
//! particle-steps per second, time per step and per phase (the multigrid setup is part of the
//! solve and also shown alone), CG iterations per step, multigrid levels and working memory per
//! particle (as the solver reports it, and in brackets the run's peak heap as the allocator
//! counts it), then the growth of the cost per step with N. Steady-state figures: each
//! configuration runs `WARM` steps and `WARM + MEASURED` steps and the table reports the
//! difference, so the first solves (CG from a zero pressure field) and the setup are not
//! counted.
//!
//! `cargo bench --bench mps -- --dambreak` prints figures to set beside other MPS codes'
//! (measured on a dam break on this machine class, solving to machine precision): the Martin
//! & Moyce dam break of `pipelines/dambreak.toml` (a 0.1 × 0.2 m column in a 0.6 m tank) at
//! about 4.8k and 16k particles (the sizes of those figures) and 32k, each run whole from the
//! release to T = t √(2g/a) = 3 (the first solves and every setup counted, the 30 output
//! frames not), at the default CG tolerance and at 1e-12, the tightest the settings allow
//! (`MPS_TABLE_TOL` for one tolerance only), on
//! 1 and 2 threads (`MPS_TABLE_THREADS` for one; `MPS_TABLE_MIN` and `MPS_TABLE_MAX` pick
//! sizes): the run with the median rate of `MPS_TABLE_RUNS` rounds (default 3), with the
//! share of each phase in it and the steps whose neighbour passes read whole lists
//! (`Timings::whole_list_steps`).

use criterion::{Criterion, criterion_group};
use peakmem_alloc::{INSTRUMENTED_SYSTEM, PeakMemAlloc, PeakMemAllocTrait};
use std::alloc::System;
use wavedb::mps::{Preconditioner, Scene, Timings, simulate_with_timings};

/// Counts the heap, for each run's measured peak.
#[global_allocator]
static GLOBAL: &PeakMemAlloc<System> = &INSTRUMENTED_SYSTEM;

/// Velocity scale of the default scene, `sqrt(2 g H)` with H = 0.4 m.
fn u_ref() -> f64 {
    (2.0 * 9.81 * 0.4f64).sqrt()
}

/// The default scene at spacing `l0`, run for `steps` steps of the Courant limit at rest.
fn scene(l0: f64, steps: f64) -> Scene {
    scene_with(l0, steps, Scene::default().solver.preconditioner)
}

/// [`scene`] with the given preconditioner.
fn scene_with(l0: f64, steps: f64, pc: Preconditioner) -> Scene {
    let mut s = Scene {
        l0,
        ..Scene::default()
    };
    s.solver.preconditioner = pc;
    s.solver.cg_tolerance = table_tolerance();
    s.duration = steps * s.solver.courant * l0 / u_ref();
    s.frames = 1;
    s
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("mps");
    g.sample_size(10)
        .measurement_time(std::time::Duration::from_secs(10));
    for l0 in [0.01, 0.005] {
        let s = scene(l0, 40.0);
        g.bench_function(format!("default_scene_40_steps_l0_{l0}"), |b| {
            b.iter(|| simulate_with_timings(&s, &|_| {}).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, bench);

/// Steps before the measured window.
const WARM: f64 = 10.0;
/// Steps measured (fewer at the largest size, whose steps are long).
fn measured(n: f64) -> f64 {
    if n > 64e3 { 16.0 } else { 40.0 }
}

/// Spacing for about `n` particles in the default scene: fluid ≈ 0.185 m² / l0², boundary
/// (1 wall + 3 dummy layers along 2.8 m of walls) ≈ 11.2 m / l0.
fn spacing_for(n: f64) -> f64 {
    (11.2 + (11.2f64 * 11.2 + 4.0 * n * 0.185).sqrt()) / (2.0 * n)
}

/// Figures of one configuration over the measured window.
struct Row {
    pc: Preconditioner,
    particles: usize,
    threads: usize,
    steps: f64,
    step_s: f64,
    search: f64,
    explicit: f64,
    assembly: f64,
    solve: f64,
    setup: f64,
    update: f64,
    cg: f64,
    levels: usize,
    /// Working memory per particle as the solver reports it.
    bytes: f64,
    /// Peak heap per particle over the run, as the allocator counts it (output included).
    peak_bytes: f64,
    rate: f64,
}

/// A run's timings and its peak heap in bytes (what it allocated beyond what was live when it
/// started).
fn run(s: &Scene, threads: usize) -> (Timings, usize) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    GLOBAL.reset_peak_memory();
    let t = pool.install(|| simulate_with_timings(s, &|_| {}).unwrap().1);
    (t, GLOBAL.get_peak_memory())
}

/// One run of a configuration: the difference of a `WARM`-step run and a `WARM + measured` one.
fn measure(pc: Preconditioner, l0: f64, measured: f64, threads: usize) -> Row {
    let (short, long) = (
        scene_with(l0, WARM, pc),
        scene_with(l0, WARM + measured, pc),
    );
    let (a, _) = run(&short, threads);
    let (b, peak) = run(&long, threads);
    let steps = (b.steps - a.steps) as f64;
    let d = |x: f64, y: f64| (y - x) / steps;
    let search = d(a.neighbour_search, b.neighbour_search);
    let explicit = d(a.explicit, b.explicit);
    let assembly = d(a.ppe_assembly, b.ppe_assembly);
    let solve = d(a.solve, b.solve);
    let setup = d(a.preconditioner_setup, b.preconditioner_setup);
    let update = d(a.update, b.update);
    let step_s = search + explicit + assembly + solve + update + d(a.output, b.output);
    let ps = (b.particle_steps - a.particle_steps) as f64;
    Row {
        pc,
        particles: b.particles,
        threads,
        steps,
        step_s,
        search,
        explicit,
        assembly,
        solve,
        setup,
        update,
        cg: (b.cg_iterations - a.cg_iterations) as f64 / steps,
        levels: b.multigrid_levels,
        bytes: b.working_bytes as f64 / b.particles as f64,
        peak_bytes: peak as f64 / b.particles as f64,
        rate: ps / (step_s * steps),
    }
}

/// The middle sample of `xs` (the upper middle one of an even count): a row is one run, so
/// that its phases add up to its total.
fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

/// Median of `xs`, the mean of the two middle values of an even count.
fn median_value(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    if n % 2 == 1 {
        xs[n / 2]
    } else {
        0.5 * (xs[n / 2 - 1] + xs[n / 2])
    }
}

fn load() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

/// The value of the environment variable `k`, or `default` when it is unset or unparsable.
fn env_or<T: std::str::FromStr>(k: &str, default: T) -> T {
    std::env::var(k)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Rounds to run: `MPS_TABLE_RUNS`, default 3.
fn table_runs() -> usize {
    env_or("MPS_TABLE_RUNS", 3usize).max(1)
}

/// The table's CG tolerance: `MPS_TABLE_TOL`, else the default.
fn table_tolerance() -> f64 {
    env_or("MPS_TABLE_TOL", Scene::default().solver.cg_tolerance)
}

/// The thread counts to measure: `MPS_TABLE_THREADS` (1 or 2), else both.
fn table_threads() -> Vec<usize> {
    match env_or("MPS_TABLE_THREADS", 0usize) {
        0 => vec![1, 2],
        t => vec![t],
    }
}

fn table() {
    let runs = table_runs();
    println!(
        "MPS throughput, default scene, steps {WARM}..{} ({} from 128k on; median of {runs} rounds), \
         CG tolerance {:e}; load average before: {}",
        WARM + measured(0.0),
        WARM + measured(1e6),
        table_tolerance(),
        load()
    );
    let pcs: Vec<Preconditioner> = match std::env::var("MPS_TABLE_PC").as_deref() {
        Ok("jacobi") => vec![Preconditioner::Jacobi],
        Ok("multigrid") => vec![Preconditioner::Multigrid],
        _ => vec![Preconditioner::Jacobi, Preconditioner::Multigrid],
    };
    println!(
        "| preconditioner | particles | threads | particle-steps/s | ms/step | search | \
         explicit | assembly | solve (setup) | update | CG it/step | levels | B/particle \
         (peak) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let (min, max) = (env_or("MPS_TABLE_MIN", 0.0), env_or("MPS_TABLE_MAX", 128e3));
    let threads = table_threads();
    let configs: Vec<(Preconditioner, usize)> = pcs
        .iter()
        .flat_map(|&p| threads.iter().map(move |&t| (p, t)))
        .collect();
    // Every round measures every configuration once, sizes in turn, so that a drift of the
    // shared host's speed over the minutes a table takes touches all sizes alike; the growth
    // exponents below are taken within each round and their median reported.
    let cells: Vec<(f64, Preconditioner, usize)> = [2e3, 8e3, 32e3, 128e3, 512e3, 1024e3]
        .into_iter()
        .filter(|&n| n >= min && n <= max)
        .flat_map(|n| configs.iter().map(move |&(p, t)| (n, p, t)))
        .collect();
    let mut samples: Vec<Vec<Row>> = cells.iter().map(|_| Vec::new()).collect();
    for round in 0..runs {
        eprintln!("round {} of {runs}", round + 1);
        for (k, &(n, pc, threads)) in cells.iter().enumerate() {
            let r = measure(pc, spacing_for(n), measured(n), threads);
            assert!(r.steps >= measured(n) - 1.0, "{} steps measured", r.steps);
            samples[k].push(r);
        }
    }
    for runs in &samples {
        // The run with the median time per step (the upper middle one of an even count), so
        // that its phases add up to its total.
        let mut by_time: Vec<&Row> = runs.iter().collect();
        by_time.sort_by(|a, b| a.step_s.total_cmp(&b.step_s));
        let r = by_time[by_time.len() / 2];
        let pct = |x: f64| format!("{:.0}%", 100.0 * x / r.step_s);
        let name = match r.pc {
            Preconditioner::Jacobi => "jacobi",
            Preconditioner::Multigrid => "multigrid",
        };
        println!(
            "| {name} | {} | {} | {:.2} M | {:.2} | {} | {} | {} | {} ({}) | {} | {:.1} | {} | \
             {:.0} ({:.0}) |",
            r.particles,
            r.threads,
            r.rate / 1e6,
            r.step_s * 1e3,
            pct(r.search),
            pct(r.explicit),
            pct(r.assembly),
            pct(r.solve),
            pct(r.setup),
            pct(r.update),
            r.cg,
            r.levels,
            r.bytes,
            r.peak_bytes
        );
    }
    println!("load average after: {}", load());
    println!(
        "growth of the time per step with N (exponent p of N^p between sizes, median over the \
         rounds (range); N log N ≈ 1.1):"
    );
    for &(pc, threads) in &configs {
        let t: Vec<&Vec<Row>> = cells
            .iter()
            .zip(&samples)
            .filter(|((_, p, th), _)| *th == threads && *p == pc)
            .map(|(_, s)| s)
            .collect();
        if t.len() < 2 {
            continue;
        }
        let exponent = |a: &Row, b: &Row| {
            (b.step_s / a.step_s).ln() / (b.particles as f64 / a.particles as f64).ln()
        };
        let exps: Vec<String> = t
            .windows(2)
            .map(|w| {
                let e: Vec<f64> = w[0].iter().zip(w[1]).map(|(a, b)| exponent(a, b)).collect();
                let (lo, hi) = (
                    e.iter().copied().fold(f64::INFINITY, f64::min),
                    e.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                );
                format!("{:.2} ({lo:.2}–{hi:.2})", median_value(e.clone()))
            })
            .collect();
        let (first, last) = (&t[0][0], &t[t.len() - 1][0]);
        let per_ps =
            |s: &Vec<Row>| median(s.iter().map(|r| r.step_s).collect()) / s[0].particles as f64;
        let (p0, p1) = (per_ps(t[0]), per_ps(t[t.len() - 1]));
        let cg = |s: &Vec<Row>| median(s.iter().map(|r| r.cg).collect());
        let nlogn = (last.particles as f64).ln() / (first.particles as f64).ln();
        println!(
            "  {pc:?}, {threads} thread(s): {}; cost per particle-step {:.0} → {:.0} ns ({:.2}×; \
             log N grows {:.2}×); CG it/step {:.1} → {:.1}",
            exps.join(", "),
            p0 * 1e9,
            p1 * 1e9,
            p1 / p0,
            nlogn,
            cg(t[0]),
            cg(t[t.len() - 1])
        );
    }
}

/// The scene of `pipelines/dambreak.toml`'s `simulate` stage, read from that file so that the
/// bench runs the pipeline's dam break (the tests' Martin & Moyce runs use their own, shorter
/// tank).
fn dambreak_pipeline_scene() -> Scene {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/pipelines/dambreak.toml");
    let p = wavedb::pipeline::Pipeline::load(path.as_ref(), &[])
        .unwrap_or_else(|e| panic!("{path}: {e}"));
    let stage = p
        .stage("simulate")
        .unwrap_or_else(|| panic!("{path}: no simulate stage"));
    toml::Value::Table(stage.params.clone())
        .try_into()
        .unwrap_or_else(|e| panic!("{path}: [stages.simulate]: {e}"))
}

/// Spacing for about `n` particles in `s`: the column's fluid, area / l0², and the boundary,
/// 1 wall and 3 dummy layers along the floor and both side walls, 4 × length / l0.
fn dambreak_spacing_for(s: &Scene, n: f64) -> f64 {
    let fluid = s.column.width * s.column.height;
    let walls = 4.0 * (s.tank.length + 2.0 * s.tank.height);
    (walls + (walls * walls + 4.0 * n * fluid).sqrt()) / (2.0 * n)
}

/// The pipeline's dam break at about `n` particles and CG tolerance `tol`, released and run to
/// T = t √(2g/a) = 3 (a the column's width) with 30 output frames.
fn dambreak_scene(n: f64, tol: f64) -> Scene {
    let mut s = dambreak_pipeline_scene();
    s.l0 = dambreak_spacing_for(&s, n);
    s.frames = 30;
    s.duration = 3.0 / (2.0 * s.gravity / s.column.width).sqrt();
    s.solver.cg_tolerance = tol;
    s
}

fn dambreak() {
    let runs = table_runs();
    let default_tol = Scene::default().solver.cg_tolerance;
    println!(
        "MPS throughput, Martin & Moyce dam break (pipelines/dambreak.toml) released and run to \
         T = 3, output not counted; median of {runs} rounds; load average before: {}",
        load()
    );
    println!(
        "| particles | CG tolerance | threads | particle-steps/s | steps | search | explicit | \
         assembly | solve (setup) | update | other | CG it/step | whole-list steps |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let threads = table_threads();
    let tolerances: Vec<f64> = match std::env::var("MPS_TABLE_TOL") {
        Ok(_) => vec![table_tolerance()],
        Err(_) => vec![default_tol, 1e-12],
    };
    let tolerances = &tolerances;
    let (min, max) = (env_or("MPS_TABLE_MIN", 0.0), env_or("MPS_TABLE_MAX", 32e3));
    let cells: Vec<(f64, f64, usize)> = [4.8e3, 16e3, 32e3]
        .into_iter()
        .filter(|&n| n >= min && n <= max)
        .flat_map(|n| {
            let threads = &threads;
            tolerances
                .iter()
                .copied()
                .flat_map(move |tol| threads.iter().map(move |&t| (n, tol, t)))
        })
        .collect();
    let mut samples: Vec<Vec<Timings>> = cells.iter().map(|_| Vec::new()).collect();
    for round in 0..runs {
        eprintln!("round {} of {runs}", round + 1);
        for (k, &(n, tol, threads)) in cells.iter().enumerate() {
            samples[k].push(run(&dambreak_scene(n, tol), threads).0);
        }
    }
    let rate = |t: &Timings| t.particle_steps as f64 / (t.total - t.output);
    for (&(_, tol, threads), runs) in cells.iter().zip(&samples) {
        let mut by_rate: Vec<&Timings> = runs.iter().collect();
        by_rate.sort_by(|a, b| rate(a).total_cmp(&rate(b)));
        let t = by_rate[by_rate.len() / 2];
        let run_s = t.total - t.output;
        let pct = |x: f64| format!("{:.0}%", 100.0 * x / run_s);
        let other = run_s - t.neighbour_search - t.explicit - t.ppe_assembly - t.solve - t.update;
        println!(
            "| {} | {tol:e} | {threads} | {:.3} M | {} | {} | {} | {} | {} ({}) | {} | {} | {:.1} | \
             {} |",
            t.particles,
            rate(t) / 1e6,
            t.steps,
            pct(t.neighbour_search),
            pct(t.explicit),
            pct(t.ppe_assembly),
            pct(t.solve),
            pct(t.preconditioner_setup),
            pct(t.update),
            pct(other),
            t.cg_iterations as f64 / t.steps as f64,
            t.whole_list_steps
        );
    }
    println!("load average after: {}", load());
}

fn main() {
    if std::env::args().any(|a| a == "--table") {
        table();
        return;
    }
    if std::env::args().any(|a| a == "--dambreak") {
        dambreak();
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
