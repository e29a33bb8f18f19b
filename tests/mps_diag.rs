//! Diagnostics (not validations): `diag_hydro` prints hydrostatic tank figures over time,
//! `diag_dam` the dam-break front against Martin & Moyce. Run with
//! `cargo test --test mps_diag -- --ignored --nocapture`; settings by environment variables
//! (L0, DEPTH, LEN, DUR, FPS, HF, SOURCE=standard/mixed, GAMMA, COURANT, COLL, COLLE, BETA, VISC,
//! ASYM, SNB,
//! CORR=0/1 plain/corrected gradient, DUMP=frame and DX = x centre of the dumped band).
use wavedb::mps::{Scene, simulate_with_timings};
const G: f64 = 9.81;

fn env(k: &str, d: f64) -> f64 {
    std::env::var(k)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(d)
}

/// Applies the solver settings named by environment variables.
fn solver_from_env(s: &mut Scene) {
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
    s.solver.collision_restitution = env("COLLE", s.solver.collision_restitution);
    s.solver.beta = env("BETA", s.solver.beta);
    s.viscosity = env("VISC", s.viscosity);
    s.solver.surface_asymmetry = env("ASYM", s.solver.surface_asymmetry);
    s.solver.surface_neighbours = env("SNB", s.solver.surface_neighbours);
    if let Ok(v) = std::env::var("CORR") {
        s.solver.gradient_correction = v != "0";
    }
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
    solver_from_env(&mut s);
    let (sim, tm) = simulate_with_timings(&s, &|_| {}).unwrap();
    let c = (G * depth).sqrt();
    // Worst max and mean rms over the second half of the run.
    let (mut late_max, mut late_rms, mut late_n) = (0.0f64, 0.0, 0);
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
        if f.time >= 0.5 * dur {
            late_max = late_max.max(vmax / c);
            late_rms += (v2 / n as f64).sqrt() / c;
            late_n += 1;
        }
        // Zero-pressure particles deeper than 3 l0: interior particles taken for surface.
        let deep0 = (0..n)
            .filter(|&i| f.p[i] == 0.0 && (f.y[i] as f64) < depth - 3.0 * l0)
            .count();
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
            "t {:.2} max {:.4} rms {:.4} p_err {:+.4} ytop {:.4} surf {} deep0 {} cg {:.1}",
            f.time,
            vmax / c,
            (v2 / n as f64).sqrt() / c,
            (ps - rs) / rs,
            ytop,
            st.surface_particles,
            deep0,
            st.cg_iterations_mean
        );
    }
    if let Ok(k) = std::env::var("DUMP") {
        let f = &sim.frames[k.parse::<usize>().unwrap()];
        for i in 0..f.x.len() {
            let xc = env("DX", 0.1);
            if (f.x[i] as f64 - xc).abs() < 0.03 && f.y[i] > 0.16 {
                eprintln!(
                    "P {:.4} {:.4} {:.3} {:.3} {:.1}",
                    f.x[i], f.y[i], f.vx[i], f.vy[i], f.p[i]
                );
            }
        }
    }
    eprintln!(
        "second half: worst max {:.4} mean rms {:.4}",
        late_max,
        late_rms / late_n.max(1) as f64
    );
    eprintln!("steps {} total {:.2}s", tm.steps, tm.total);
}

/// Dam break (Martin & Moyce n² = 2, a = 0.1 m, l0 = a/20) with the environment's solver
/// settings: prints the bulk surge front Z = x/a against T = t √(2g/a) and the worst relative
/// error against the repository's Martin & Moyce points for T ≤ 3.
#[test]
#[ignore]
fn diag_dam() {
    let a = 0.1;
    let scale = (2.0 * G / a).sqrt();
    let t_max = 3.15 / scale;
    let mut s = Scene {
        l0: a / 20.0,
        duration: t_max,
        frames: 30,
        ..Scene::default()
    };
    s.tank.length = 5.0 * a;
    s.tank.height = 2.5 * a;
    s.column.width = a;
    s.column.height = 2.0 * a;
    s.still_water.depth = 0.0;
    solver_from_env(&mut s);
    let (sim, tm) = simulate_with_timings(&s, &|_| {}).unwrap();
    let l0 = s.l0 as f32;
    let front = |k: usize| {
        let f = &sim.frames[k];
        let r2 = (2.1 * l0) * (2.1 * l0);
        let mut low: Vec<usize> = (0..f.x.len()).filter(|&i| f.y[i] < 2.0 * l0).collect();
        low.sort_by(|&p, &q| f.x[q].total_cmp(&f.x[p]));
        low.into_iter()
            .find(|&i| {
                (0..f.x.len())
                    .filter(|&j| {
                        j != i && (f.x[j] - f.x[i]).powi(2) + (f.y[j] - f.y[i]).powi(2) < r2
                    })
                    .count()
                    >= 3
            })
            .map_or(0.0, |i| (f.x[i] + 0.5 * l0) as f64 / a)
    };
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/martin_moyce_1952_n2_a1125.csv"
    ))
    .unwrap();
    let mut worst = 0.0f64;
    for l in text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with('T'))
    {
        let mut it = l.split(',').map(|v| v.trim().parse::<f64>().unwrap());
        let (t, z) = (it.next().unwrap(), it.next().unwrap());
        if t > 3.0 {
            continue;
        }
        let ts: Vec<f64> = sim.frames.iter().map(|f| f.time * scale).collect();
        let k = ts.iter().position(|&x| x >= t).unwrap().max(1);
        let f = (t - ts[k - 1]) / (ts[k] - ts[k - 1]);
        let zs = front(k - 1) + f * (front(k) - front(k - 1));
        eprintln!("T {t:.3} Z ref {z:.3} sim {zs:.3}");
        worst = worst.max(((zs - z) / z).abs());
    }
    eprintln!("worst front error T <= 3: {worst:.4}; steps {}", tm.steps);
}

/// The default breaking-wave scene with the environment's solver settings: prints per frame
/// the furthest particle, the furthest particle above 0.1 m (the jet tip), and the highest
/// particle beyond x = 0.4 m.
#[test]
#[ignore]
fn diag_default() {
    let dur = env("DUR", 0.6);
    let mut s = Scene {
        duration: dur,
        frames: (dur * env("FPS", 20.0)) as u32,
        ..Scene::default()
    };
    solver_from_env(&mut s);
    let (sim, tm) = simulate_with_timings(&s, &|_| {}).unwrap();
    for f in &sim.frames {
        let xmax = f.x.iter().cloned().fold(0.0f32, f32::max);
        let jet = (0..f.x.len())
            .filter(|&i| f.y[i] > 0.1)
            .map(|i| f.x[i])
            .fold(0.0f32, f32::max);
        let ahead = (0..f.x.len())
            .filter(|&i| f.x[i] > 0.4)
            .map(|i| f.y[i])
            .fold(0.0f32, f32::max);
        eprintln!(
            "t {:.2} front {xmax:.3} jet tip {jet:.3} highest beyond 0.4 m {ahead:.3}",
            f.time
        );
    }
    eprintln!("removed {} steps {}", sim.removed, tm.steps);
}
