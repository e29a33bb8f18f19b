//! Diagnostics of the MPS solver (not validations): each prints figures for a scene. Run with
//! `cargo run --release --example mps_diag -- NAME`, NAME one of `hydro`, `dam`, `default`, `front`, `profile`, `wet`.
//! `hydro` prints hydrostatic tank figures over time, `dam` the dam-break front against Martin &
//! Moyce. Settings by environment variables
//! (L0, DEPTH, LEN, DUR, FPS, HF, SOURCE=standard/mixed/higher_order, GAMMA, COURANT, COLL,
//! COLLE, BETA, VISC, ASYM, SNB, CORR=0/1 plain/corrected gradient, DUMP=frame and DX = x
//! centre of the dumped band).
#[path = "../tests/common/mps.rs"]
#[allow(dead_code)]
mod mps;

use mps::{G, bulk_front, dam_break_scene, martin_moyce, neighbours_within};
use wavedb::mps::{Scene, simulate_with_timings};

fn env(k: &str, d: f64) -> f64 {
    std::env::var(k)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(d)
}

/// Applies the solver settings named by environment variables.
fn solver_from_env(s: &mut Scene) {
    if let Ok(v) = std::env::var("SOURCE") {
        s.solver.source = match v.as_str() {
            "mixed" => wavedb::mps::Source::Mixed,
            "higher_order" => wavedb::mps::Source::HigherOrder,
            _ => wavedb::mps::Source::Standard,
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
fn diag_dam() {
    let a = 0.1;
    let scale = (2.0 * G / a).sqrt();
    let t_max = 3.15 / scale;
    let mut s = dam_break_scene(a, a / 20.0, t_max);
    solver_from_env(&mut s);
    let (sim, tm) = simulate_with_timings(&s, &|_| {}).unwrap();
    let l0 = s.l0 as f32;
    let front = |k: usize| bulk_front(&sim.frames[k], l0) / a;
    let mut worst = 0.0f64;
    for (t, z) in martin_moyce() {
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
/// particle beyond x = 0.4 m, and the CG iterations per step (L0 sets the spacing).
fn diag_default() {
    let dur = env("DUR", 0.6);
    let mut s = Scene {
        l0: env("L0", 0.01),
        duration: dur,
        frames: (dur * env("FPS", 20.0)) as u32,
        ..Scene::default()
    };
    solver_from_env(&mut s);
    let (sim, tm) = simulate_with_timings(&s, &|_| {}).unwrap();
    for (f, st) in sim.frames.iter().zip(&sim.stats) {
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
            "t {:.2} front {xmax:.3} jet tip {jet:.3} highest beyond 0.4 m {ahead:.3} \
             cg {:.1} (max {}) steps {}",
            f.time, st.cg_iterations_mean, st.cg_iterations_max, st.steps
        );
    }
    eprintln!("removed {} steps {}", sim.removed, tm.steps);
}

/// Dam break with A (column width, m; default 0.1) and N (l0 = a/N; default 20): per frame the
/// front by several definitions (Z = x/a): the furthest particle, the furthest with ≥ 3
/// neighbours within 2.1 l0 (the validation's), the furthest with a neighbour within 1.5 l0,
/// and where the layer (particle volume per l0 column) first thins below half a spacing.
fn diag_front() {
    let a = env("A", 0.1);
    let n = env("N", 20.0);
    let scale = (2.0 * G / a).sqrt();
    let t_max = env("TMAX", 3.15) / scale;
    let mut s = Scene {
        frames: env("FR", 30.0) as u32,
        ..dam_break_scene(a, a / n, t_max)
    };
    solver_from_env(&mut s);
    let (sim, tm) = simulate_with_timings(&s, &|_| {}).unwrap();
    let l0 = s.l0 as f32;
    let dump = env("DUMPT", -1.0);
    for fr in &sim.frames {
        let f = fr;
        let m = f.x.len();
        let near = |i: usize, r: f32| neighbours_within(f, i, r);
        let mut order: Vec<usize> = (0..m).collect();
        order.sort_by(|&p, &q| f.x[q].total_cmp(&f.x[p]));
        let tip = f.x[order[0]] + 0.5 * l0;
        let bulk = bulk_front(f, l0) as f32;
        let pair = order
            .iter()
            .copied()
            .find(|&i| near(i, 1.5 * l0) >= 1)
            .map_or(0.0, |i| f.x[i] + 0.5 * l0);
        let nbin = (s.tank.length / s.l0).round() as usize + 2;
        let mut cnt = vec![0usize; nbin];
        for i in 0..m {
            let b = ((f.x[i] / l0).max(0.0) as usize).min(nbin - 1);
            cnt[b] += 1;
        }
        // Layer depth per bin = count · l0; first bin with depth < 0.5 l0 means count 0, so
        // use a 3-bin mean: depth < 0.5 l0 ⇔ fewer than 1.5 particles per 3 bins.
        let mut thick = 0.0;
        for b in 0..nbin - 2 {
            let d = (cnt[b] + cnt[b + 1] + cnt[b + 2]) as f32 / 3.0;
            if d < env("THF", 0.5) as f32 {
                thick = b as f32 * l0;
                break;
            }
        }
        let t = f.time * scale;
        eprintln!(
            "T {:.3}  tip {:.3} bulk {:.3} pair {:.3} layer {:.3}",
            t,
            tip as f64 / a,
            bulk as f64 / a,
            pair as f64 / a,
            thick as f64 / a
        );
        if dump > 0.0 && (t - dump).abs() < 0.05 {
            for &i in order.iter().take(env("DUMPN", 40.0) as usize) {
                eprintln!(
                    "  P {:.2} {:.2} v {:.3} {:.3} p {:.1}",
                    f.x[i] / l0,
                    f.y[i] / l0,
                    f.vx[i],
                    f.vy[i],
                    f.p[i]
                );
            }
        }
    }
    eprintln!("steps {}", tm.steps);
}

/// Dam break as in `diag_front`; at the frame nearest T = PROFT prints the water height
/// (top particle + l0/2, in units of a) in 1 l0 wide columns over the last 0.6 a of the surge.
fn diag_profile() {
    let a = env("A", 0.1);
    let n = env("N", 20.0);
    let scale = (2.0 * G / a).sqrt();
    let mut s = Scene {
        frames: 1,
        ..dam_break_scene(a, a / n, env("PROFT", 1.21) / scale)
    };
    solver_from_env(&mut s);
    let (sim, _) = simulate_with_timings(&s, &|_| {}).unwrap();
    let f = sim.frames.last().unwrap();
    let l0 = s.l0;
    let nbin = (5.0 * n) as usize + 1;
    let mut top = vec![f64::NEG_INFINITY; nbin];
    let mut cnt = vec![0; nbin];
    for i in 0..f.x.len() {
        let b = ((f.x[i] as f64 / l0).max(0.0) as usize).min(nbin - 1);
        top[b] = top[b].max(f.y[i] as f64 + 0.5 * l0);
        cnt[b] += 1;
    }
    let last = (0..nbin).rev().find(|&b| cnt[b] > 0).unwrap();
    let first = last.saturating_sub((0.8 * n) as usize);
    for b in first..=last {
        eprintln!(
            "x/a {:.3}  h/a {:.3}  h/l0 {:.1}  n {}",
            (b as f64 + 1.0) * l0 / a,
            top[b] / a,
            top[b] / l0,
            cnt[b]
        );
    }
}

/// Wet-bed dam break (h0 = H0 [0.3] over h1 = H1 [0.03], column 0.4 m, tank 2 m, l0 = L0
/// [0.005]): per frame, the depth profile (particle volume per 2 l0 bin) in 0.05 m steps and
/// the bore by two definitions: the first bin from the dam below the mid level, and the last
/// bin (scanning back from the far end) at or above it.
fn diag_wet() {
    let (h0, h1, l0) = (env("H0", 0.3), env("H1", 0.03), env("L0", 0.005));
    let mut s = Scene {
        l0,
        duration: env("DUR", 0.6),
        frames: env("FR", 12.0) as u32,
        ..Scene::default()
    };
    s.tank.length = env("LEN", 2.0);
    s.tank.height = 0.4;
    s.column.width = env("CW", 0.4);
    s.column.height = h0;
    s.still_water.depth = h1;
    solver_from_env(&mut s);
    let (sim, tm) = simulate_with_timings(&s, &|_| {}).unwrap();
    let level = env("LEVEL", 0.075);
    let w = 2.0 * l0;
    let nbin = (s.tank.length / w).ceil() as usize;
    for f in &sim.frames {
        let mut d = vec![0.0; nbin];
        for i in 0..f.x.len() {
            let b = ((f.x[i] as f64 / w).max(0.0) as usize).min(nbin - 1);
            d[b] += l0 * l0 / w;
        }
        let first = (s.column.width / w) as usize;
        let fwd = (first..nbin)
            .find(|&b| d[b] < level)
            .map_or(0.0, |b| b as f64 * w);
        let back = (first..nbin)
            .rev()
            .find(|&b| d[b] >= level)
            .map_or(0.0, |b| (b + 1) as f64 * w);
        let prof: Vec<String> = (0..nbin)
            .step_by((0.05 / w).round() as usize)
            .map(|b| format!("{:.0}", d[b] * 1000.0))
            .collect();
        eprintln!(
            "t {:.2} fwd {fwd:.3} back {back:.3} | {}",
            f.time,
            prof.join(" ")
        );
    }
    eprintln!("steps {}", tm.steps);
}

fn main() {
    let name = std::env::args().nth(1).unwrap_or_default();
    match name.as_str() {
        "hydro" => diag_hydro(),
        "dam" => diag_dam(),
        "default" => diag_default(),
        "front" => diag_front(),
        "profile" => diag_profile(),
        "wet" => diag_wet(),
        _ => {
            eprintln!(
                "usage: mps_diag NAME, NAME one of: hydro, dam, default, front, profile, wet"
            );
            std::process::exit(2);
        }
    }
}
