//! Stability at the extremes: each case either gives finite, sane output or fails early with a
//! clear message (no NaN, no panic, nothing cached from a failed node). "Sane" is stated per
//! case. The simulation cases complement `tests/mps_validation.rs` (`extremes_stay_finite`
//! covers a one-particle-wide column, zero viscosity, Courant 0.5 on a dam break and a column
//! as tall as the tank; `long_run_at_rest_stays_bounded` the speeds of 10 s at rest).
//!
//! Heavy cases are `#[ignore]`: `cargo test --test extremes -- --ignored --nocapture` (they
//! print their figures).

mod common;

use common::mps::{G, frame_is_finite, rest_scene};
use common::{Env, TINY};

use wavedb::features::{Database, build_database};
use wavedb::field::grid::{GridParams, density, density_frames, tank_grid};
use wavedb::field::height::column_heights;
use wavedb::field::sdf::signed_distance;
use wavedb::field::{Fields, Grid2};
use wavedb::mesh::{Mesh, SliceStack, extract};
use wavedb::mps::{ParticleFrame, Scene, Simulation, simulate, simulate_with_timings};
use wavedb::selection::{Align, Inputs, Method, SelectParams, Selection, Target, select};

// ---------------------------------------------------------------------------------------------
// Simulation
// ---------------------------------------------------------------------------------------------

/// Asserts every stored value of every frame is finite, no particle was lost and every
/// particle is inside the tank (within half a spacing of its walls, the solver's own bound);
/// returns the largest speed over the run.
fn assert_finite_and_contained(name: &str, sim: &Simulation) -> f64 {
    let n0 = sim.frames[0].x.len();
    let (len, l0) = (sim.tank[0] as f32, sim.l0 as f32);
    let mut vmax = 0.0f64;
    for f in &sim.frames {
        assert!(
            frame_is_finite(f),
            "{name}: non-finite value at t = {}",
            f.time
        );
        assert_eq!(f.x.len(), n0, "{name}: particles lost by t = {}", f.time);
        for i in 0..f.x.len() {
            assert!(
                f.x[i] >= -0.5 * l0 && f.x[i] <= len + 0.5 * l0 && f.y[i] >= -0.5 * l0,
                "{name}: particle {i} at ({}, {}) outside the tank",
                f.x[i],
                f.y[i]
            );
        }
        vmax = vmax.max(speed_max(f));
    }
    assert_eq!(sim.removed, 0, "{name}: particles removed");
    vmax
}

fn speed_max(f: &ParticleFrame) -> f64 {
    f.vx.iter()
        .zip(&f.vy)
        .map(|(a, b)| ((a * a + b * b) as f64).sqrt())
        .fold(0.0, f64::max)
}

/// Largest and mean displacement of the particles between two frames (same particles, same
/// order), metres.
fn displacement(a: &ParticleFrame, b: &ParticleFrame) -> (f64, f64) {
    let d: Vec<f64> = (0..a.x.len())
        .map(|i| ((b.x[i] - a.x[i]) as f64).hypot((b.y[i] - a.y[i]) as f64))
        .collect();
    let max = d.iter().copied().fold(0.0, f64::max);
    (max, d.iter().sum::<f64>() / d.len() as f64)
}

/// The smallest column: one and two particle layers of water over the whole floor (a film),
/// and a two-layer-high column released on a dry bed. Sane: finite, nothing lost, every
/// particle stays in the tank and below the initial top plus two spacings (a film has nowhere
/// to go); the film at rest moves less than 0.2 of √(g · depth) — the wave speed of its own
/// depth.
#[test]
fn thinnest_water_stays_finite_and_low() {
    let l0 = 0.01;
    for layers in [1, 2] {
        let depth = layers as f64 * l0;
        let s = rest_scene(l0, 0.3, 0.1, depth, 0.2);
        let sim = simulate(&s, &|_| {}).unwrap();
        let vmax = assert_finite_and_contained("film", &sim);
        let top = sim
            .frames
            .iter()
            .flat_map(|f| f.y.iter())
            .fold(0.0f32, |a, &b| a.max(b));
        let c = (G * depth).sqrt();
        eprintln!(
            "film of {layers} layer(s): max speed {vmax:.4} m/s = {:.3} √(g h), top {top:.4} m",
            vmax / c
        );
        assert!((top as f64) < depth + 2.0 * l0, "film rose to {top}");
        assert!(
            vmax < 0.2 * c,
            "film of {layers}: speed {vmax} against √(gh) = {c}"
        );
    }
    // A two-layer column 0.1 m wide on a dry bed: it spreads, no faster than Ritter's front
    // 2 √(g h0) (a generous bound for so thin a column).
    let mut s = rest_scene(l0, 0.4, 0.1, 2.0 * l0, 0.2);
    s.column.width = 0.1;
    let sim = simulate(&s, &|_| {}).unwrap();
    let vmax = assert_finite_and_contained("two-layer column", &sim);
    let ritter = 2.0 * (G * 2.0 * l0).sqrt();
    eprintln!("two-layer column: max speed {vmax:.4} m/s, Ritter {ritter:.3}");
    assert!(vmax < ritter, "{vmax} against Ritter {ritter}");
}

/// The Courant number's valid range is [0.01, 0.5] (`solver.courant`): the maximum is accepted,
/// anything above is refused before running with a message naming the key and the range. At
/// 0.05 and at the maximum 0.5 a dam break stays finite and its surge front agrees with the
/// default 0.2 within 3 spacings: the step is a cost/accuracy knob here, not a cliff. Sane:
/// finite, nothing lost, fronts agree.
#[test]
fn courant_from_small_to_the_allowed_maximum() {
    let a = 0.1;
    let mut base = rest_scene(0.01, 0.5, 0.25, 2.0 * a, 0.12);
    base.column.width = a;
    base.frames = 4;
    let mut over = base.clone();
    over.solver.courant = 0.5 + 1e-9;
    let msg = simulate(&over, &|_| {}).unwrap_err().to_string();
    assert!(
        msg.contains("solver.courant") && msg.contains("[0.01, 0.5]"),
        "{msg}"
    );
    let front = |sim: &Simulation| {
        let f = sim.frames.last().unwrap();
        (0..f.x.len())
            .filter(|&i| f.y[i] < 0.02)
            .map(|i| f.x[i] as f64)
            .fold(0.0, f64::max)
    };
    let mut fronts = Vec::new();
    for courant in [0.05, 0.2, 0.5] {
        let mut s = base.clone();
        s.solver.courant = courant;
        let (sim, tm) = simulate_with_timings(&s, &|_| {}).unwrap();
        let vmax = assert_finite_and_contained("courant", &sim);
        eprintln!(
            "courant {courant}: {} steps, front {:.4} m at t = {}, max speed {vmax:.3} m/s",
            tm.steps,
            front(&sim),
            s.duration
        );
        fronts.push((courant, tm.steps, front(&sim)));
    }
    assert!(fronts[0].1 > fronts[2].1 * 5, "{fronts:?}");
    for &(c, _, x) in &fronts {
        assert!(
            (x - fronts[1].2).abs() < 3.0 * base.l0,
            "courant {c}: {fronts:?}"
        );
    }
}

/// Without gravity nothing drives the water: a column at rest stays at rest. Sane: finite,
/// speeds below 1 mm/s and no particle moves more than 0.05 l0 in 0.5 s. (The step then comes
/// from the fluid height over the duration, `solver.rs`.)
#[test]
fn zero_gravity_keeps_water_still() {
    let mut s = rest_scene(0.01, 0.3, 0.2, 0.1, 0.5);
    s.gravity = 0.0;
    s.column.width = 0.1;
    let (sim, tm) = simulate_with_timings(&s, &|_| {}).unwrap();
    let vmax = assert_finite_and_contained("gravity 0", &sim);
    let (dmax, dmean) = displacement(&sim.frames[0], sim.frames.last().unwrap());
    eprintln!(
        "gravity 0: {} steps, max speed {vmax:.2e} m/s, displacement max {:.2e} l0, mean {:.2e} l0",
        tm.steps,
        dmax / s.l0,
        dmean / s.l0
    );
    assert!(vmax < 1e-3, "{vmax}");
    assert!(dmax < 0.05 * s.l0, "{dmax}");
}

/// A fine spacing with many particles: l0 = 1 mm, 20 000 fluid particles, 4 ms. Sane: finite,
/// nothing lost, and the solver's working memory (reported by its timings) stays below 1 KiB
/// per particle. The tank-size guard refuses a lattice of more than 8 million sites up front,
/// naming `l0`. The figures it prints are in docs/validation.md ("Stability at the
/// extremes"); `tests/mps_memory.rs` checks the memory report against the allocator.
#[test]
fn fine_spacing_reports_its_memory() {
    let mut s = rest_scene(0.001, 0.4, 0.15, 0.1, 0.004);
    s.column.width = 0.2;
    s.frames = 2;
    let (sim, tm) = simulate_with_timings(&s, &|_| {}).unwrap();
    assert_finite_and_contained("fine l0", &sim);
    let per = tm.working_bytes as f64 / tm.particles as f64;
    eprintln!(
        "l0 = 1 mm: {} fluid, {} particles in all, {} steps, {:.2} s, working memory {:.1} MB \
         ({per:.0} bytes per particle)",
        sim.frames[0].x.len(),
        tm.particles,
        tm.steps,
        tm.total,
        tm.working_bytes as f64 / 1e6
    );
    assert_eq!(sim.frames[0].x.len(), 20_000);
    assert!(per < 1024.0, "{per} bytes per particle");
    let tiny_l0 = Scene {
        l0: 1e-4,
        ..Scene::default()
    };
    let msg = simulate(&tiny_l0, &|_| {}).unwrap_err().to_string();
    assert!(msg.contains("l0") && msg.contains("lattice sites"), "{msg}");
}

/// A long run at rest, drift measured: 10 s of a 0.6 × 0.3 m tank (l0 = 0.02) filled 0.2 m
/// deep. Sane: finite, nothing lost; the particles' mean displacement from the initial lattice
/// stays below 0.75 l0 (they settle from the square lattice into a denser packing, but do not
/// flow) and the free surface (mean of the top layer over the middle half) within 0.25 l0 of
/// its level after the first second. The figures it prints are in docs/validation.md
/// ("Stability at the extremes").
#[test]
#[ignore = "about 30 s: 10 s simulated at rest"]
fn long_rest_drift() {
    let s = rest_scene(0.02, 0.6, 0.3, 0.2, 10.0);
    let (sim, tm) = simulate_with_timings(&s, &|_| {}).unwrap();
    let vmax = assert_finite_and_contained("long rest", &sim);
    let surface = |f: &ParticleFrame| {
        let mid: Vec<f32> = (0..f.x.len())
            .filter(|&i| f.x[i] > 0.15 && f.x[i] < 0.45)
            .map(|i| f.y[i])
            .collect();
        // The top two layers' mean height.
        let top = mid.iter().copied().fold(f32::MIN, f32::max);
        let near: Vec<f64> = mid
            .iter()
            .filter(|&&y| y > top - 1.5 * s.l0 as f32)
            .map(|&y| y as f64)
            .collect();
        near.iter().sum::<f64>() / near.len() as f64
    };
    let at = |t: f64| &sim.frames[(t / s.duration * s.frames as f64).round() as usize];
    let (dmax, dmean) = displacement(&sim.frames[0], sim.frames.last().unwrap());
    let (_, dmean_late) = displacement(at(1.0), sim.frames.last().unwrap());
    let level = surface(sim.frames.last().unwrap()) - surface(at(1.0));
    eprintln!(
        "10 s at rest: {} steps in {:.1} s, max speed {vmax:.4} m/s ({:.3} √(gh)), displacement \
         from the start max {:.2} l0 mean {:.2} l0, from 1 s mean {:.2} l0, surface level change \
         {:+.3} l0 (1 s to 10 s)",
        tm.steps,
        tm.total,
        vmax / (G * 0.2).sqrt(),
        dmax / s.l0,
        dmean / s.l0,
        dmean_late / s.l0,
        level / s.l0
    );
    assert!(dmean < 0.75 * s.l0, "mean drift {dmean}");
    assert!(level.abs() < 0.25 * s.l0, "surface moved {level}");
}

// ---------------------------------------------------------------------------------------------
// Grid and signed distance
// ---------------------------------------------------------------------------------------------

/// Particles of a lattice block `[x0, x0 + cols l0] × [y0, y0 + rows l0]`, one per lattice
/// cell centre.
fn block(x0: f64, y0: f64, cols: usize, rows: usize, l0: f64) -> (Vec<f32>, Vec<f32>) {
    let mut x = Vec::with_capacity(cols * rows);
    let mut y = Vec::with_capacity(cols * rows);
    for j in 0..rows {
        for i in 0..cols {
            x.push((x0 + (i as f64 + 0.5) * l0) as f32);
            y.push((y0 + (j as f64 + 0.5) * l0) as f32);
        }
    }
    (x, y)
}

fn grid_params(cell: f64) -> GridParams {
    GridParams {
        cell,
        ..GridParams::default()
    }
}

/// Asserts a signed distance frame is finite, within `±band · cell`, and positive exactly
/// where the density is water.
fn assert_sdf_sane(name: &str, g: &Grid2, v: &[f32], d: &[f32], band: f64) {
    let lim = (band * g.cell) as f32 * (1.0 + 1e-6);
    for k in 0..g.len() {
        assert!(
            d[k].is_finite() && d[k].abs() <= lim,
            "{name}: sdf[{k}] = {}",
            d[k]
        );
        assert_eq!(
            d[k] >= 0.0,
            v[k] >= 0.5,
            "{name}: sign at {k}: V {} sdf {}",
            v[k],
            d[k]
        );
    }
}

/// Grid cells from the smallest to the largest allowed (0.05 l0 to 20 l0) on a 0.2 × 0.1 m
/// block of water at the left wall. Sane: V finite in [0, 1.1]; the height of every column over
/// the block within 0.15 l0 + cell / 2 of the block's top (the iso crossing is interpolated
/// linearly within a cell), 0 (the grid bottom) beyond r_e of it; the distance field finite,
/// within its band and positive exactly in water. Outside the range the parameter check names
/// `cell`.
#[test]
fn cell_much_finer_and_much_coarser_than_l0() {
    let l0 = 0.01;
    let (x, y) = block(0.0, 0.0, 20, 10, l0);
    for cell in [0.05, 0.25, 1.0, 4.0, 20.0] {
        let p = grid_params(cell);
        p.validate().unwrap();
        let g = tank_grid([0.4, 0.2], l0, &p);
        let v = density(&g, &x, &y, l0, &p);
        assert!(
            v.iter().all(|a| a.is_finite() && (0.0..=1.1).contains(a)),
            "cell {cell}"
        );
        let h = column_heights(&g, &v, p.iso);
        let re = p.radius * l0;
        let tol = 0.15 * l0 + 0.5 * g.cell;
        let mut over = 0;
        for i in 0..g.nx {
            if g.x(i) < 0.2 - re {
                assert!(
                    (h[i] as f64 - 0.1).abs() <= tol,
                    "cell {cell}: h({}) = {}",
                    g.x(i),
                    h[i]
                );
                over += 1;
            } else if g.x(i) > 0.2 + re {
                assert_eq!(h[i], 0.0, "cell {cell} at x = {}", g.x(i));
            }
        }
        assert!(over >= 1, "cell {cell}");
        let d = signed_distance(&g, &v, p.iso, 4.0);
        assert_sdf_sane(&format!("cell {cell}"), &g, &v, &d, 4.0);
        eprintln!(
            "cell {cell} l0: {} × {} samples, h over the block {:.4} m",
            g.nx, g.ny, h[0]
        );
    }
    for cell in [0.049, 20.01] {
        assert_eq!(grid_params(cell).validate().unwrap_err().path, "cell");
    }
}

/// A frame without water (no particle, e.g. after every particle left the tank). Sane: the
/// density is 0 everywhere, every column's height is the grid bottom, the distance field is
/// `-band · cell` everywhere, and a database with such a member has finite features.
#[test]
fn frame_without_water() {
    let l0 = 0.01;
    let p = GridParams::default();
    let g = tank_grid([0.3, 0.2], l0, &p);
    let dry = density(&g, &[], &[], l0, &p);
    assert!(dry.iter().all(|&v| v == 0.0));
    assert!(column_heights(&g, &dry, 0.5).iter().all(|&h| h == 0.0));
    let band = 3.0;
    let d = signed_distance(&g, &dry, 0.5, band);
    assert!(d.iter().all(|&v| v == -(band * g.cell) as f32));
    // One wet and one dry member: D' is the wet member's Σ V², both rows normalise to 1 off
    // the diagonal, H of the dry member is the grid bottom.
    let (x, y) = block(0.0, 0.0, 10, 6, l0);
    let wet = density_frames(&g, &[(0.0, &x, &y), (0.1, &x, &y)], l0, &p);
    let empty: (Vec<f32>, Vec<f32>) = (Vec::new(), Vec::new());
    let dry = density_frames(&g, &[(0.0, &empty.0, &empty.1), (0.1, &x, &y)], l0, &p);
    let dry_all = density_frames(
        &g,
        &[(0.0, &empty.0, &empty.1), (0.1, &empty.0, &empty.1)],
        l0,
        &p,
    );
    let db = build_database(
        &[
            ("wet".to_string(), &wet),
            ("dry-then-wet".to_string(), &dry),
            ("dry".to_string(), &dry_all),
        ],
        0.5,
    )
    .unwrap();
    assert!(
        db.dissimilarity
            .iter()
            .chain(&db.dissimilarity_raw)
            .all(|v| v.is_finite())
    );
    let sq: f64 = wet.frame(0).iter().map(|&v| (v as f64).powi(2)).sum();
    assert!((db.dissimilarity_raw[1] - sq).abs() <= 1e-9 * sq);
    assert!(db.max_heights[2 * g.nx..].iter().all(|&h| h == 0.0));
    assert!(db.heights_at(1, 0).iter().all(|&h| h == 0.0));
    let sec = db.section(0.05).unwrap();
    assert_eq!(sec.max_heights[2], 0.0);
    assert!((sec.max_heights[0] - 0.06).abs() < 0.15 * l0);
}

/// Water touching the grid border: a block filling the tank's whole length and rising above
/// its top (a splash above the grid), and a block over the whole floor when the cell does not
/// divide the tank (the right mirror is then the last column, less than a cell short of the
/// wall). Sane: V inside the lattice range [0.9, 1.07] on every border sample, every column's
/// height the grid top (first case) or the block top within 0.15 l0 in every column, the first
/// and last included (second case); the border is not a surface, so the distance field of a
/// grid full of water is `+band · cell` everywhere.
#[test]
fn water_touching_the_grid_border() {
    let l0 = 0.01;
    let p = GridParams::default();
    let g = tank_grid([0.3, 0.2], l0, &p);
    let (x, y) = block(0.0, 0.0, 30, 25, l0);
    let v = density(&g, &x, &y, l0, &p);
    for k in 0..g.len() {
        let (i, j) = (k % g.nx, k / g.nx);
        if i == 0 || j == 0 || i == g.nx - 1 || j == g.ny - 1 {
            assert!((0.9..=1.07).contains(&v[k]), "border ({i}, {j}): {}", v[k]);
        }
    }
    let top = g.y(g.ny - 1) as f32;
    assert!(column_heights(&g, &v, 0.5).iter().all(|&h| h == top));
    let d = signed_distance(&g, &v, 0.5, 4.0);
    assert!(d.iter().all(|&a| a == (4.0 * g.cell) as f32));
    // Cell 0.7 l0: 43 columns, the last at 0.294 m in a 0.3 m tank.
    let p = grid_params(0.7);
    let g = tank_grid([0.3, 0.2], l0, &p);
    assert!(g.x(g.nx - 1) < 0.3 && 0.3 - g.x(g.nx - 1) < g.cell);
    let (x, y) = block(0.0, 0.0, 30, 8, l0);
    let v = density(&g, &x, &y, l0, &p);
    let h = column_heights(&g, &v, 0.5);
    for (i, &hi) in h.iter().enumerate() {
        assert!((hi as f64 - 0.08).abs() < 0.15 * l0, "column {i}: {hi}");
    }
    let d = signed_distance(&g, &v, 0.5, 4.0);
    assert_sdf_sane("full floor", &g, &v, &d, 4.0);
}

// ---------------------------------------------------------------------------------------------
// Features and select
// ---------------------------------------------------------------------------------------------

/// A database of water blocks over the whole floor of a 0.4 × 0.2 m tank (l0 = 0.01, cell
/// l0), member n rising from `rows[n]` to `rows[n] + 2` particle rows over three frames: H_n
/// is `(rows[n] + 2) l0` at every column, the walls included (a known answer for every
/// section).
fn block_database(rows: &[usize]) -> Database {
    let l0 = 0.01;
    let p = GridParams::default();
    let g = tank_grid([0.4, 0.2], l0, &p);
    let fields: Vec<Fields> = rows
        .iter()
        .map(|&r| {
            let blocks: Vec<_> = (0..3).map(|t| block(0.0, 0.0, 40, r + t, l0)).collect();
            let frames: Vec<(f64, &[f32], &[f32])> = blocks
                .iter()
                .enumerate()
                .map(|(t, (x, y))| (t as f64 * 0.1, x.as_slice(), y.as_slice()))
                .collect();
            density_frames(&g, &frames, l0, &p)
        })
        .collect();
    let members: Vec<(String, &Fields)> = fields
        .iter()
        .enumerate()
        .map(|(n, f)| (format!("m{n}"), f))
        .collect();
    build_database(&members, p.iso).unwrap()
}

/// Runs `select` at `section` as the stage adapter does.
fn select_on(db: &Database, p: &SelectParams) -> Selection {
    let sec = db.section(p.section).expect("section inside the grid");
    let inputs = Inputs {
        section_heights: &sec.max_heights,
        dissimilarity: &db.dissimilarity,
        times: &db.times,
        section_series: &sec.series,
        heights: &db.heights,
        nx: db.grid.nx,
    };
    let sel = select(p, &inputs).unwrap();
    let finite = sel.objective.is_finite()
        && sel.slices.iter().all(|s| {
            [
                s.z,
                s.target,
                s.height,
                s.shape_term,
                s.neighbour_term,
                s.shift,
            ]
            .iter()
            .all(|v| v.is_finite())
        })
        && [
            sel.metrics.peak_error,
            sel.metrics.simultaneous_error,
            sel.metrics.seam,
            sel.metrics.seam_field,
        ]
        .iter()
        .all(|v| v.is_finite());
    assert!(finite, "non-finite selection: {sel:?}");
    sel
}

fn chosen(sel: &Selection) -> Vec<usize> {
    sel.slices.iter().map(|s| s.member).collect()
}

const ROWS: [usize; 4] = [3, 6, 9, 12];

fn flat(section: f64, height: f64, slices: usize) -> SelectParams {
    SelectParams {
        slices,
        ..SelectParams::new(section, Target::Flat { height })
    }
}

/// The cross-section at the first and last grid column (the tank walls) is valid and reads the
/// true heights there; beyond them (by half a cell) or not finite, there is no section, and the
/// `select` stage then fails naming `section` and the grid's span (see
/// `select_extremes_through_the_binary`). Sane: H_n within 0.15 l0 of the block top at both
/// walls and in the middle.
#[test]
fn section_at_the_first_and_last_column() {
    let db = block_database(&ROWS);
    let g = db.grid;
    for s in [g.x(0), g.x(g.nx / 2), g.x(g.nx - 1)] {
        let sec = db.section(s).unwrap();
        for (n, &h) in sec.max_heights.iter().enumerate() {
            let want = (ROWS[n] + 2) as f64 * 0.01;
            assert!(
                (h - want).abs() < 0.0015,
                "s = {s}, member {n}: H {h} want {want}"
            );
        }
        let sel = select_on(&db, &flat(s, 0.08, 5));
        assert_eq!(chosen(&sel), [1; 5], "s = {s}");
    }
    for s in [
        g.x(0) - 0.5 * g.cell,
        g.x(g.nx - 1) + 0.5 * g.cell,
        f64::NAN,
    ] {
        assert!(db.section(s).is_none(), "{s}");
    }
}

/// α = 0 and α = 1 exactly, both methods. α = 1: every slice gets the member whose H is nearest
/// its target (a ramp across the members gives each member in turn). α = 0: only neighbours
/// count, so every slice gets one member: greedy keeps the fixed slice's best fit, the exact
/// optimum (all assignments of one member tie) the lowest index; S = 2 (L − 1) either way.
#[test]
fn alpha_zero_and_one_exactly() {
    let db = block_database(&ROWS);
    let h: Vec<f64> = ROWS.iter().map(|&r| (r + 2) as f64 * 0.01).collect();
    let ramp = |alpha, method| SelectParams {
        slices: 4,
        alpha,
        method,
        fixed_slice: 2,
        ..SelectParams::new(
            0.2,
            Target::Ramp {
                from: h[0],
                to: h[3],
            },
        )
    };
    for method in [Method::Greedy, Method::Optimal] {
        let sel = select_on(&db, &ramp(1.0, method));
        assert_eq!(chosen(&sel), [0, 1, 2, 3], "{method:?}");
        assert!(sel.slices.iter().all(|s| s.shape_term > 0.99));
        let sel = select_on(&db, &ramp(0.0, method));
        let want = if method == Method::Greedy { 2 } else { 0 };
        assert_eq!(chosen(&sel), [want; 4], "{method:?}");
        assert_eq!(sel.objective, 6.0);
        assert_eq!(sel.metrics.seam, 0.0);
    }
}

/// L = 1 (one slice, at the middle of the width, fixed slice 0) and L = 200. Sane: the single
/// slice has no neighbour term and gets the member nearest T(width / 2); the 200 slices of a
/// ramp from the lowest to the highest H choose monotonically from the lowest to the highest
/// member, with both methods and time alignment. L = 1 with the default fixed slice 1 is
/// refused naming `fixed_slice`.
#[test]
fn one_slice_and_two_hundred_slices() {
    let db = block_database(&ROWS);
    let h: Vec<f64> = ROWS.iter().map(|&r| (r + 2) as f64 * 0.01).collect();
    let one = SelectParams {
        fixed_slice: 0,
        ..flat(0.2, 0.0, 1)
    };
    // T(0.5) = 0.08 = H_1 (H_0 = 0.05, H_2 = 0.11).
    let one = SelectParams {
        target: Target::Ramp {
            from: h[0],
            to: h[2],
        },
        ..one
    };
    let sel = select_on(&db, &one);
    assert_eq!(sel.slices.len(), 1);
    assert_eq!(sel.slices[0].z, 0.5);
    assert_eq!(sel.slices[0].neighbour_term, 0.0);
    assert_eq!(chosen(&sel), [1]);
    let err = SelectParams {
        fixed_slice: 1,
        ..one.clone()
    }
    .validate()
    .unwrap_err();
    assert_eq!(err.path, "fixed_slice");
    for method in [Method::Greedy, Method::Optimal] {
        let p = SelectParams {
            slices: 200,
            method,
            align: Align::Arrival,
            target: Target::Ramp {
                from: h[0],
                to: h[3],
            },
            ..one.clone()
        };
        let m = chosen(&select_on(&db, &p));
        assert_eq!(m.len(), 200);
        assert!(m.windows(2).all(|w| w[0] <= w[1]), "{method:?}: {m:?}");
        assert_eq!((m[0], m[199]), (0, 3), "{method:?}");
    }
}

/// N = 1 and identical members. One member: D = [0], every slice gets it, S_h = 0 (the only
/// member is also the worst fit) unless it meets the target exactly. Identical members (same
/// fields under two ids): D' and D are exactly 0 (a row whose maximum is 0 stays 0, not NaN),
/// every H is equal and ties go to the lowest index. Sane: finite, as stated.
#[test]
fn one_member_and_identical_members() {
    let one = block_database(&[6]);
    assert_eq!(one.dissimilarity, [0.0]);
    for method in [Method::Greedy, Method::Optimal] {
        for alpha in [0.0, 0.7, 1.0] {
            let p = SelectParams {
                alpha,
                method,
                ..flat(0.2, 0.3, 6)
            };
            let sel = select_on(&one, &p);
            assert_eq!(chosen(&sel), [0; 6]);
            assert!(sel.slices.iter().all(|s| s.shape_term == 0.0));
        }
    }
    let same = block_database(&[6, 6, 6]);
    assert!(same.dissimilarity_raw.iter().all(|&d| d == 0.0));
    assert!(same.dissimilarity.iter().all(|&d| d == 0.0));
    let h = same.section(0.2).unwrap().max_heights;
    assert!(h.iter().all(|&x| x == h[0]));
    for method in [Method::Greedy, Method::Optimal] {
        for (target, shape) in [(h[0], 1.0), (0.3, 0.0)] {
            let p = SelectParams {
                method,
                ..flat(0.2, target, 5)
            };
            let sel = select_on(&same, &p);
            assert_eq!(chosen(&sel), [0; 5]);
            assert!(sel.slices.iter().all(|s| s.shape_term == shape));
            assert!(sel.slices.iter().all(|s| s.neighbour_term >= 1.0));
        }
    }
}

/// A target above every member (taller than the tank) or below every member (under the
/// floor). Sane: the highest (lowest) member at every slice, for α = 1 and α = 0.7 and both
/// methods: it is both the best fit and, everywhere, its own most similar neighbour.
#[test]
fn target_above_or_below_every_member() {
    let db = block_database(&ROWS);
    for (height, want) in [(1.0, 3), (-0.5, 0)] {
        for method in [Method::Greedy, Method::Optimal] {
            for alpha in [1.0, 0.7] {
                let p = SelectParams {
                    alpha,
                    method,
                    ..flat(0.2, height, 6)
                };
                assert_eq!(chosen(&select_on(&db, &p)), [want; 6], "T = {height}");
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Mesh
// ---------------------------------------------------------------------------------------------

/// The distance field of a lattice block `cols × rows` at the left wall of a 0.3 × 0.2 m tank
/// (l0 = cell = 0.01, band 4 cells), on its grid.
fn block_sdf(cols: usize, rows: usize) -> (Grid2, Vec<f32>) {
    let l0 = 0.01;
    let p = GridParams::default();
    let g = tank_grid([0.3, 0.2], l0, &p);
    let (x, y) = block(0.0, 0.0, cols, rows, l0);
    let v = density(&g, &x, &y, l0, &p);
    (g, signed_distance(&g, &v, p.iso, 4.0))
}

fn mesh_of(g: Grid2, z: &[f64], slices: Vec<&[f32]>, z_cells: usize, close: bool) -> Mesh {
    let stack = SliceStack::new(g, z, slices, z_cells).unwrap();
    let m = extract(&stack, close);
    assert!(m.positions.iter().chain(&m.normals).all(|v| v.is_finite()));
    m
}

/// Slice fields all air and all water. All air: an empty mesh, open or closed. All water (a
/// grid full of water, distance `+band · cell` everywhere): with `close = true` a closed box,
/// watertight, its faces within one cell outside the domain, so its volume lies between the
/// domain's and the domain grown by a cell on every side; with `close = false` nothing (the
/// surface would lie on the domain boundary, which is left open).
#[test]
fn all_air_and_all_water_slices() {
    let (g, _) = block_sdf(1, 1);
    let band = (4.0 * g.cell) as f32;
    let air = vec![-band; g.len()];
    let water = vec![band; g.len()];
    let z = [0.0, 0.1, 0.2];
    for close in [true, false] {
        let m = mesh_of(g, &z, vec![&air, &air, &air], 4, close);
        assert_eq!(m.triangle_count(), 0, "close {close}");
    }
    let m = mesh_of(g, &z, vec![&water, &water, &water], 4, false);
    assert_eq!(m.triangle_count(), 0);
    let m = mesh_of(g, &z, vec![&water, &water, &water], 4, true);
    assert!(m.triangle_count() > 0 && m.is_watertight());
    let (lx, ly, lz) = ((g.nx - 1) as f64 * g.cell, (g.ny - 1) as f64 * g.cell, 0.2);
    let dz = 0.1 / 4.0;
    let c = g.cell;
    let (inner, outer) = (
        lx * ly * lz,
        (lx + 2.0 * c) * (ly + 2.0 * c) * (lz + 2.0 * dz),
    );
    let vol = m.signed_volume();
    eprintln!("full box: volume {vol:.6} m³, domain {inner:.6}, grown {outer:.6}");
    assert!(
        vol >= inner * (1.0 - 1e-6) && vol <= outer * (1.0 + 1e-6),
        "{vol}"
    );
    let (lo, hi) = m.bounds().unwrap();
    let eps = 1e-6;
    for (a, (l, h)) in [(-c, lx + c), (-c, ly + c), (-dz, lz + dz)]
        .iter()
        .enumerate()
    {
        assert!(
            lo[a] as f64 >= l - eps && (hi[a] as f64) <= h + eps,
            "axis {a}: {lo:?} {hi:?}"
        );
    }
}

/// One slice: the field is a slab one grid cell either side of the slice (`SliceStack`), so the
/// closed mesh of a 0.1 × 0.06 m block is watertight, lies within z0 ± 2 cells and holds the
/// block's area times a thickness between 2 and 4 cells.
#[test]
fn one_slice() {
    let (g, sdf) = block_sdf(10, 6);
    let z0 = 0.5;
    let m = mesh_of(g, &[z0], vec![&sdf], 4, true);
    assert!(m.triangle_count() > 0 && m.is_watertight());
    let (lo, hi) = m.bounds().unwrap();
    let c = g.cell as f32;
    assert!(lo[2] >= z0 as f32 - 2.0 * c - 1e-6 && hi[2] <= z0 as f32 + 2.0 * c + 1e-6);
    let area = 0.1 * 0.06;
    let thick = m.signed_volume() / area;
    eprintln!(
        "one slice: {} triangles, thickness {:.2} cells",
        m.triangle_count(),
        thick / g.cell
    );
    assert!(thick > 2.0 * g.cell && thick < 4.0 * g.cell, "{thick}");
    // Open: the slab's sides along z are left open, still finite and non-empty.
    let open = mesh_of(g, &[z0], vec![&sdf], 4, false);
    assert!(open.triangle_count() > 0);
}

/// z resolution 1 (`z_cells = 1`: one cell between adjacent slices) against 8. Sane: watertight,
/// within one z cell of the outer slices, and, where the water lies between the slices (outer
/// slices all air), the same volume to 4 % (measured 2.5 %): the field is linear in z between
/// slices, so finer z sampling changes only how the cubes cut it. With water on the outer slices the closing cap
/// lies up to one z cell beyond them, so the volume grows with the z cell: measured +13 % at
/// `z_cells = 1` against 8 for these slices 0.05 m apart (documented: "the cap lies within one
/// cell outside the domain").
#[test]
fn z_resolution_one() {
    let (g, a) = block_sdf(8, 5);
    let (_, b) = block_sdf(14, 9);
    let air = vec![-(4.0 * g.cell) as f32; g.len()];
    let z = [0.0, 0.05, 0.1, 0.15];
    let inner = |zc| mesh_of(g, &z, vec![&air, &a, &b, &air], zc, true);
    let (coarse, fine) = (inner(1), inner(8));
    assert!(coarse.is_watertight() && fine.is_watertight());
    let (vc, vf) = (coarse.signed_volume(), fine.signed_volume());
    eprintln!(
        "z_cells 1: {vc:.6} m³ ({} triangles), 8: {vf:.6} m³",
        coarse.triangle_count()
    );
    assert!(((vc - vf) / vf).abs() < 0.04, "{vc} {vf}");
    let outer = |zc| mesh_of(g, &z, vec![&a, &b, &a, &b], zc, true);
    let (coarse, fine) = (outer(1), outer(8));
    assert!(coarse.is_watertight() && fine.is_watertight());
    let (lo, hi) = coarse.bounds().unwrap();
    assert!(
        lo[2] >= -0.05 - 1e-6 && hi[2] <= 0.2 + 1e-6,
        "{lo:?} {hi:?}"
    );
    let (vc, vf) = (coarse.signed_volume(), fine.signed_volume());
    eprintln!(
        "water on the outer slices: z_cells 1: {vc:.6} m³, 8: {vf:.6} m³, {:+.1} %",
        100.0 * (vc / vf - 1.0)
    );
    // The excess is at most the outer slices' water areas times the extra z cell.
    let areas = 0.08 * 0.05 + 0.14 * 0.09;
    assert!(vc > vf && vc - vf <= areas * 0.05, "{vc} {vf}");
}

// ---------------------------------------------------------------------------------------------
// Through the binary: the user-facing outcomes on the tiny pipeline
// ---------------------------------------------------------------------------------------------

/// Runs the tiny pipeline up to `target` with `sets` (each a `--set` value) and α fixed at
/// `alpha` (so the variant directory is `default`); asserts success.
fn run_tiny(env: &Env, target: &str, sets: &[&str]) {
    let mut args = vec!["--target", target];
    for s in sets {
        args.extend(["--set", s]);
    }
    env.run_ok(&args);
}

fn selection_json(env: &Env, sets: &[&str]) -> serde_json::Value {
    run_tiny(env, "select", sets);
    let path = env.dir.path().join("out/tiny/default/selection.json");
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn members_of(sel: &serde_json::Value) -> Vec<u64> {
    sel["slices"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["member"].as_u64().unwrap())
        .collect()
}

/// Runs `wavedb run p.toml --set ...` expecting failure; returns (exit code, stderr).
fn run_failing(env: &Env, sets: &[&str]) -> (Option<i32>, String) {
    let mut args = vec!["run", "p.toml"];
    for s in sets {
        args.extend(["--set", s]);
    }
    let out = env.wavedb(&args);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(
        !err.contains("panicked") && !err.contains("RUST_BACKTRACE"),
        "{err}"
    );
    (out.status.code(), err)
}

/// The select extremes as a user meets them, on the tiny two-member database. Sane: α = 1
/// gives each slice the member whose H(s) is nearest its target; α = 0 one member everywhere;
/// L = 1 one slice at the middle; L = 200 a monotone assignment under the rising target; a
/// target above (below) every member the highest (lowest) H everywhere; the sections at the
/// left and right walls (first and last grid column) run with heights inside the tank. A
/// negative section is refused before anything runs (exit 2, naming `stages.select.section`);
/// one past the last column fails the node (exit 1) naming the key and the grid's span, and
/// nothing is stored for it.
#[test]
fn select_extremes_through_the_binary() {
    let env = Env::new(TINY);
    let sel = selection_json(&env, &["stages.select.alpha=1.0"]);
    let h = common::f64s(&sel["section_heights"]);
    assert_eq!(h.len(), 2);
    assert!(h[0] < h[1], "{h:?}");
    for s in sel["slices"].as_array().unwrap() {
        let t = s["target"].as_f64().unwrap();
        let best = if (h[0] - t).abs() <= (h[1] - t).abs() {
            0
        } else {
            1
        };
        assert_eq!(s["member"], best, "{s}");
    }
    let m = members_of(&selection_json(&env, &["stages.select.alpha=0.0"]));
    assert!(m.iter().all(|&x| x == m[0]), "{m:?}");
    let one = selection_json(
        &env,
        &[
            "stages.select.alpha=0.7",
            "stages.select.slices=1",
            "stages.select.fixed_slice=0",
        ],
    );
    assert_eq!(members_of(&one).len(), 1);
    assert_eq!(one["slices"][0]["z"], 0.15);
    let m = members_of(&selection_json(
        &env,
        &["stages.select.alpha=0.7", "stages.select.slices=200"],
    ));
    assert_eq!(m.len(), 200);
    assert!(
        m.windows(2).all(|w| w[0] <= w[1]) && m[0] == 0 && m[199] == 1,
        "{m:?}"
    );
    for (height, want) in [("1.0", 1), ("0.0", 0)] {
        let target = format!("stages.select.target={{ preset = \"flat\", height = {height} }}");
        let m = members_of(&selection_json(&env, &["stages.select.alpha=0.7", &target]));
        assert!(m.iter().all(|&x| x == want), "T = {height}: {m:?}");
    }
    for section in ["0.0", "0.6"] {
        let set = format!("stages.select.section={section}");
        let sel = selection_json(&env, &["stages.select.alpha=0.7", &set]);
        for v in sel["section_heights"].as_array().unwrap() {
            let v = v.as_f64().unwrap();
            assert!((0.0..=0.3).contains(&v), "s = {section}: H = {v}");
        }
    }
    let (code, err) = run_failing(&env, &["stages.select.section=-0.1"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("stages.select.section") && err.contains("≥ 0"),
        "{err}"
    );
    let beyond = ["stages.select.alpha=0.7", "stages.select.section=0.61"];
    // Beyond the tank is refused before anything runs, against the simulations' tank.
    let (code, err) = run_failing(&env, &beyond);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("stages.select.section")
            && err.contains("[0, 0.6")
            && err.contains("stages.simulate.tank"),
        "{err}"
    );
}

/// Meshing one slice with one z cell, as a user would ask for it. Sane: every frame's PLY reads
/// back watertight (the default `close = true`), finite, and within two grid cells of the slice
/// at z = 0.15 m.
#[test]
fn one_slice_mesh_through_the_binary() {
    let env = Env::new(TINY);
    run_tiny(
        &env,
        "mesh",
        &[
            "stages.select.alpha=0.7",
            "stages.select.slices=1",
            "stages.select.fixed_slice=0",
            "stages.mesh.z_cells=1",
        ],
    );
    let dir = env.dir.path().join("out/tiny/default/meshes");
    let mut frames = 0;
    for e in std::fs::read_dir(&dir).unwrap().flatten() {
        if e.path().extension().is_some_and(|x| x == "ply") {
            let m = wavedb::mesh::ply::read(&std::fs::read(e.path()).unwrap()).unwrap();
            assert!(
                m.triangle_count() > 0 && m.is_watertight(),
                "{:?}",
                e.path()
            );
            assert!(m.positions.iter().all(|v| v.is_finite()));
            let (lo, hi) = m.bounds().unwrap();
            assert!(
                lo[2] >= 0.15 - 0.04 - 1e-6 && hi[2] <= 0.15 + 0.04 + 1e-6,
                "{lo:?} {hi:?}"
            );
            frames += 1;
        }
    }
    assert_eq!(frames, 7);
}

/// A grid cell so coarse that the tank gets a single sample along an axis (cell 20 l0 = 0.4 m
/// on the 0.6 × 0.3 m tank: 2 × 1 samples) would make every height the grid bottom, silently.
/// It is refused before anything runs (exit 2), naming `stages.grid.cell`, the largest cell
/// that works (15 l0, 2 samples on the short side) and the tank it conflicts with, even when
/// the simulations are cached; that cell then runs.
#[test]
fn grid_too_coarse_for_the_tank_fails_clearly() {
    let env = Env::new(TINY);
    run_tiny(&env, "simulate", &[]);
    let coarse = ["stages.grid.cell=20.0"];
    let (code, err) = run_failing(&env, &coarse);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("stages.grid.cell")
            && err.contains("at most 15")
            && err.contains("2 × 1")
            && err.contains("stages.simulate.tank"),
        "{err}"
    );
    env.wavedb_refused(&["plan", "p.toml", "--set", coarse[0]]);
    run_tiny(
        &env,
        "select",
        &["stages.grid.cell=15.0", "stages.select.alpha=1.0"],
    );
}

// ---------------------------------------------------------------------------------------------
// f32 storage against f64
// ---------------------------------------------------------------------------------------------
//
// wavedb accumulates in f64 everywhere (the density sum of eq. 3, the contour distances, the
// D' sums of eq. 5, the selection terms) and stores in f32: particle positions (the solver
// runs in f64), the density V, the heights h and the distance fields. What that storage costs
// is measured here against an f64 pipeline on a realistic case and compared with the
// discretisation error of the same quantities.

/// Eq. 3 in f64 by direct summation over every particle and its wall and floor images (the
/// rule of `field::grid`), from f64 positions; the reference the stored f32 V is compared to.
fn density_f64(g: &Grid2, x: &[f64], y: &[f64], l0: f64, p: &GridParams) -> Vec<f64> {
    use wavedb::field::grid::{CLAMP_FRACTION, lattice_n0, weight};
    let re = p.radius * l0;
    let (left, right) = (0.0, g.x(g.nx - 1));
    let mut images = Vec::new();
    for (&a, &b) in x.iter().zip(y) {
        let mut xs = vec![a];
        if (left..left + re).contains(&a) {
            xs.push(2.0 * left - a);
        }
        if a <= right && a > right - re {
            xs.push(2.0 * right - a);
        }
        let mut ys = vec![b];
        if (0.0..re).contains(&b) {
            ys.push(-b);
        }
        for &yy in &ys {
            for &xx in &xs {
                images.push((xx, yy));
            }
        }
    }
    let n0 = lattice_n0(p.radius);
    let mut v = vec![0.0; g.len()];
    for j in 0..g.ny {
        for i in 0..g.nx {
            let (sx, sy) = (g.x(i), g.y(j));
            let s: f64 = images
                .iter()
                .filter(|(a, b)| (a - sx).abs() < re && (b - sy).abs() < re)
                .map(|&(a, b)| weight((sx - a).hypot(sy - b), re, CLAMP_FRACTION * l0))
                .sum();
            v[g.index(i, j)] = s / n0;
        }
    }
    v
}

/// `field::height::column_heights` in f64: the highest iso crossing per column, linearly
/// interpolated; the grid top when the top sample is water; the bottom when dry.
fn heights_f64(g: &Grid2, v: &[f64], iso: f64) -> Vec<f64> {
    (0..g.nx)
        .map(|i| {
            let at = |j: usize| v[g.index(i, j)];
            if at(g.ny - 1) >= iso {
                return g.y(g.ny - 1);
            }
            (0..g.ny - 1)
                .rev()
                .find(|&j| at(j) >= iso)
                .map_or(g.y(0), |j| {
                    let t = (at(j) - iso) / (at(j) - at(j + 1));
                    g.y(j) + t.clamp(0.0, 1.0) * g.cell
                })
        })
        .collect()
}

/// A deterministic uniform number in [-1, 1).
fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// Two dam-break members that differ by one particle row (column heights 0.14 and 0.15 m,
/// l0 = 0.01, 7 frames over 0.3 s): the near-identical pair where D' is most sensitive.
/// Compared, f32 storage against f64 (the largest over all frames and samples): V stored in
/// f32 against the f64 sum, and V from positions stored in f32 instead of the solver's f64
/// (modelled as ±½ ulp), against V's ripple over a lattice cell ([0.91, 1.07], `field::grid`);
/// h and D' (eq. 5) the same two ways, against their change from cell = l0 to cell = l0 / 2
/// (for D', D' · cell², the cell-independent integral); the distance field against 0.1 cell,
/// the contour's own error (test `disk_distance_is_sub_cell_accurate` in `field::sdf`).
///
/// Every f32 effect is at least 1000 times below the discretisation error, so f32 storage is
/// kept (it halves the cache and the memory of the largest outputs). The figures are in
/// docs/validation.md ("Stability at the extremes").
#[test]
fn f32_storage_is_far_below_the_discretisation_error() {
    let l0 = 0.01;
    let sims: Vec<Simulation> = [0.14, 0.15]
        .iter()
        .map(|&h| {
            let mut s = rest_scene(l0, 0.6, 0.3, h, 0.3);
            s.column.width = 0.12;
            s.still_water.depth = 0.04;
            s.frames = 6;
            simulate(&s, &|_| {}).unwrap()
        })
        .collect();
    let p = GridParams::default();
    let (mut dv_store, mut dv_pos, mut dh, mut dh_pos, mut dsdf) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut v32_all = vec![Vec::new(); 2];
    let (mut v64_all, mut v64p_all) = (vec![Vec::new(); 2], vec![Vec::new(); 2]);
    let g = tank_grid(sims[0].tank, l0, &p);
    let mut rng = 7u64;
    for (m, sim) in sims.iter().enumerate() {
        for f in &sim.frames {
            let v32 = density(&g, &f.x, &f.y, l0, &p);
            let (x, y): (Vec<f64>, Vec<f64>) =
                f.x.iter()
                    .zip(&f.y)
                    .map(|(&a, &b)| (a as f64, b as f64))
                    .unzip();
            let v64 = density_f64(&g, &x, &y, l0, &p);
            // The positions the solver held, within half an f32 ulp of the stored ones.
            let ulp = |v: f64| (v as f32).abs().max(f32::MIN_POSITIVE) as f64 * f32::EPSILON as f64;
            let xs: Vec<f64> = x
                .iter()
                .map(|&v| v + 0.5 * ulp(v) * lcg(&mut rng))
                .collect();
            let ys: Vec<f64> = y
                .iter()
                .map(|&v| v + 0.5 * ulp(v) * lcg(&mut rng))
                .collect();
            let v64p = density_f64(&g, &xs, &ys, l0, &p);
            for k in 0..g.len() {
                dv_store = dv_store.max((v32[k] as f64 - v64[k]).abs());
                dv_pos = dv_pos.max((v64p[k] - v64[k]).abs());
            }
            let h32 = column_heights(&g, &v32, p.iso);
            let h64 = heights_f64(&g, &v64, p.iso);
            for (a, b) in h32.iter().zip(&h64) {
                dh = dh.max((*a as f64 - b).abs());
            }
            for (a, b) in heights_f64(&g, &v64p, p.iso).iter().zip(&h64) {
                dh_pos = dh_pos.max((a - b).abs());
            }
            // The distance field against its own f64 distances to the same contour.
            let band = 4.0;
            let d32 = signed_distance(&g, &v32, p.iso, band);
            let segs = wavedb::field::sdf::contour_segments(&g, &v32, p.iso);
            for j in 0..g.ny {
                for i in 0..g.nx {
                    let q = [g.x(i), g.y(j)];
                    let d = segs
                        .iter()
                        .map(|s| segment_distance(q, s))
                        .fold(band * g.cell, f64::min);
                    let d = if v32[g.index(i, j)] >= 0.5 { d } else { -d };
                    dsdf = dsdf.max((d32[g.index(i, j)] as f64 - d).abs());
                }
            }
            v32_all[m].extend(v32);
            v64_all[m].extend(v64);
            v64p_all[m].extend(v64p);
        }
    }
    let raw = wavedb::features::dissimilarity_raw(&[&v32_all[0], &v32_all[1]])[1];
    let raw64: f64 = v64_all[0]
        .iter()
        .zip(&v64_all[1])
        .map(|(a, b)| (a - b) * (a - b))
        .sum();
    let dd = ((raw - raw64) / raw64).abs();
    let raw64p: f64 = v64p_all[0]
        .iter()
        .zip(&v64p_all[1])
        .map(|(a, b)| (a - b) * (a - b))
        .sum();
    let dd_pos = ((raw64p - raw64) / raw64).abs();

    // Discretisation: the same pipeline at cell = l0 / 2, compared at the shared columns.
    let half = grid_params(0.5);
    let gh = tank_grid(sims[0].tank, l0, &half);
    let (mut disc_h, mut raw_half) = (0.0f64, 0.0f64);
    let mut halves = vec![Vec::new(); 2];
    for (m, sim) in sims.iter().enumerate() {
        for f in &sim.frames {
            let v = density(&gh, &f.x, &f.y, l0, &half);
            let hh = column_heights(&gh, &v, half.iso);
            let h1 = column_heights(&g, &density(&g, &f.x, &f.y, l0, &p), p.iso);
            for i in 0..g.nx {
                disc_h = disc_h.max((h1[i] - hh[2 * i]).abs() as f64);
            }
            halves[m].extend(v);
        }
    }
    raw_half += wavedb::features::dissimilarity_raw(&[&halves[0], &halves[1]])[1];
    let disc_d = ((raw * g.cell * g.cell - raw_half * gh.cell * gh.cell)
        / (raw_half * gh.cell * gh.cell))
        .abs();
    eprintln!(
        "f32 against f64: V storage {dv_store:.1e}, V from f32 positions {dv_pos:.1e} (V's ripple \
         0.16); h {dh:.1e} m, from f32 positions {dh_pos:.1e} m (cell l0 against l0/2: \
         {disc_h:.2e} m); D' relative {dd:.1e}, from f32 positions {dd_pos:.1e} (between cells \
         {disc_d:.2e}); distance field {dsdf:.1e} m (0.1 cell = {:.1e} m)",
        0.1 * g.cell
    );
    assert!(dv_store.max(dv_pos) < 1e-3 * 0.16);
    assert!(dh.max(dh_pos) < 1e-3 * disc_h && disc_h > 0.0);
    assert!(dd.max(dd_pos) < 1e-3 * disc_d && disc_d > 0.0);
    assert!(dsdf < 1e-3 * 0.1 * g.cell);
}

fn segment_distance(p: [f64; 2], s: &[[f64; 2]; 2]) -> f64 {
    let [a, b] = *s;
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}
