//! Diagnostic (not a validation): prints hydrostatic tank figures over time. Run with
//! `cargo test --test mps_diag -- --ignored --nocapture`; settings by environment variables
//! (L0, DEPTH, LEN, DUR, FPS, HF, SOURCE=mixed, GAMMA, COURANT, COLL, BETA, VISC, ASYM, SNB,
//! CORR set = corrected gradient, DUMP=frame).
use wavedb::mps::{Scene, simulate_with_timings};
const G: f64 = 9.81;

fn env(k: &str, d: f64) -> f64 {
    std::env::var(k)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(d)
}

#[test]
#[ignore]
fn diag_hydro() {
    let l0 = env("L0", 0.01);
    let depth = env("DEPTH", 0.2);
    let len = env("LEN", 0.2);
    let dur = env("DUR", 2.0);
    let mut s = Scene {
        l0,
        duration: dur,
        frames: (dur * env("FPS", 20.0)) as u32,
        ..Scene::default()
    };
    s.tank.length = len;
    s.tank.height = depth * env("HF", 1.5);
    s.column.width = len;
    s.column.height = depth;
    s.still_water.depth = 0.0;
    if let Ok(v) = std::env::var("SOURCE") {
        s.solver.source = if v == "mixed" {
            wavedb::mps::Source::Mixed
        } else {
            wavedb::mps::Source::Standard
        };
    }
    s.solver.relaxation = std::env::var("GAMMA").ok().and_then(|v| v.parse().ok());
    s.solver.courant = env("COURANT", s.solver.courant);
    s.solver.collision_distance = env("COLL", s.solver.collision_distance);
    s.solver.beta = env("BETA", s.solver.beta);
    s.viscosity = env("VISC", s.viscosity);
    s.solver.surface_asymmetry = env("ASYM", s.solver.surface_asymmetry);
    s.solver.surface_neighbours = env("SNB", s.solver.surface_neighbours);
    s.solver.gradient_correction = std::env::var("CORR").is_ok();
    let (sim, tm) = simulate_with_timings(&s, &|_| {}).unwrap();
    let c = (G * depth).sqrt();
    for (k, f) in sim.frames.iter().enumerate() {
        let n = f.x.len();
        let mut vmax = 0.0f64;
        let mut v2 = 0.0;
        for i in 0..n {
            let v = ((f.vx[i] * f.vx[i] + f.vy[i] * f.vy[i]) as f64).sqrt();
            vmax = vmax.max(v);
            v2 += v * v;
        }
        let (mut ps, mut rs) = (0.0, 0.0);
        let mut ytop = 0.0f64;
        for i in 0..n {
            ytop = ytop.max(f.y[i] as f64);
        }
        for i in 0..n {
            if (f.y[i] as f64) < 3.0 * l0
                && (f.x[i] as f64) > 5.0 * l0
                && (f.x[i] as f64) < len - 5.0 * l0
            {
                ps += f.p[i] as f64;
                rs += s.density * G * (depth - f.y[i] as f64);
            }
        }
        let st = &sim.stats[k];
        let im = (0..n)
            .max_by(|&a, &b| {
                (f.vx[a].hypot(f.vy[a]))
                    .partial_cmp(&f.vx[b].hypot(f.vy[b]))
                    .unwrap()
            })
            .unwrap_or(0);
        if n > 0 {
            eprint!(
                "  argmax ({:.4},{:.4}) v ({:.3},{:.3})  ",
                f.x[im], f.y[im], f.vx[im], f.vy[im]
            );
        }
        eprintln!(
            "t {:.2} max {:.4} rms {:.4} p_err {:+.4} ytop {:.4} surf {} cg {:.1}",
            f.time,
            vmax / c,
            (v2 / n as f64).sqrt() / c,
            (ps - rs) / rs,
            ytop,
            st.surface_particles,
            st.cg_iterations_mean
        );
    }
    if let Ok(k) = std::env::var("DUMP") {
        let f = &sim.frames[k.parse::<usize>().unwrap()];
        for i in 0..f.x.len() {
            if (f.x[i] > 0.18 || f.x[i] < 0.02) && f.y[i] > 0.15 {
                eprintln!(
                    "P {:.4} {:.4} {:.3} {:.3} {:.1}",
                    f.x[i], f.y[i], f.vx[i], f.vy[i], f.p[i]
                );
            }
        }
    }
    eprintln!("steps {} total {:.2}s", tm.steps, tm.total);
}
