//! MPS time stepping (Koshizuka & Oka 1996, Nucl. Sci. Eng. 123, 421–434).
//!
//! Operators, with `w` the weight of [`super::kernel::weight`], d = 2 and `r_ij = r_j − r_i`:
//! - number density `n_i = Σ_j w(|r_ij|, re_d)`;
//! - gradient `⟨∇p⟩_i = d/n0 Σ_j (p_j − p̂_i) r_ij / |r_ij|² w_ij`, `p̂_i` the neighbourhood
//!   minimum (keeps every pair repulsive, the classic tensile-instability fix), optionally
//!   multiplied by the inverse corrective matrix `C_i⁻¹`, `C_i = d/n0 Σ_j w_ij r_ij⊗r_ij/|r_ij|²`
//!   (Khayyer & Gotoh 2011; `solver.gradient_correction`);
//! - Laplacian `⟨∇²φ⟩_i = 2d/(λ n0) Σ_j (φ_j − φ_i) w(|r_ij|, re_l)`;
//! - divergence `⟨∇·u⟩_i = d/n0 Σ_j (u_j − u_i)·r_ij / |r_ij|² w_ij` (mixed source only).
//!
//! One step of length Δt:
//! 1. explicit prediction `u* = uⁿ + Δt (ν ⟨∇²u⟩ + g)`, `r* = rⁿ + Δt u*`;
//! 2. collision: pairs closer than `collision_distance · l0` that approach exchange momentum
//!    inelastically (restitution e; a wall is infinitely heavy);
//! 3. number density `n*` at `r*`; free-surface particles (Dirichlet p = 0) are those with
//!    `n* < β n0` *and* either few neighbours or a lopsided neighbourhood (density alone flags
//!    interior particles whenever the density fluctuates);
//! 4. the PPE `⟨∇²p⟩ − (α ρ/Δt²) p = −γ (ρ/Δt²)(n* − n0)/n0` (standard) or
//!    `= (ρ/Δt)⟨∇·u*⟩ − γ (ρ/Δt²)(nⁿ − n0)/n0` (mixed, Tanaka & Masunaga 2010), or
//!    `= −(ρ/(n0 Δt)) Dn*/Dt − γ (ρ/Δt²)(nⁿ − n0)/n0` (higher order, Khayyer & Gotoh 2009,
//!    `Dn_i/Dt = −Σ_j re (r_ij·u_ij)/|r_ij|³`), for fluid and wall particles, solved by PCG (multigrid or Jacobi preconditioner,
//!    `solver.preconditioner`) warm-started from the last pressure; negative
//!    pressure is clipped to 0;
//! 5. correction `u' = −Δt/ρ ⟨∇p⟩`, `uⁿ⁺¹ = u* + u'`, `rⁿ⁺¹ = r* + Δt u'`; fluid that left the
//!    tank is removed.
//!
//! Fluid particles are re-sorted by cell every step (after the prediction, before the one
//! neighbour search of the step) so neighbours are close in memory; the output restores the
//! initial order.

use std::time::Instant;

use rayon::prelude::*;

use super::amg::Hierarchy;
use super::grid::{Cells, Neighbours, RowChunk, counting_sort, neighbours};
use super::kernel::{LatticeConstants, lattice_constants, weight};
use super::ppe::{self, CgWork, Matrix};
use super::scene::{Preconditioner, Scene, Source};
use super::setup::{self, KIND_DUMMY, KIND_WALL};
use super::{BoundaryParticles, FrameStats, MpsError, ParticleFrame, Simulation};

/// Smallest determinant of the gradient's corrective matrix (1 on a full lattice) at which
/// it is applied; below it the neighbourhood is too thin or one-sided to invert reliably.
const CORRECTION_MIN_DET: f64 = 0.2;

/// Space dimension of the operators.
const DIM: f64 = 2.0;

/// Margin, in l0, of the neighbour lists' inner part over the number density's radius: the
/// passes that need only pairs closer than `re_d` read that part, as long as the moves since
/// the search (collisions, the correction) cannot have closed a pair in by the margin (see
/// `State::drift`). Measured on the whole dam breaks of the benchmark (4.8k to 32k
/// particles): whole lists in 0 or 1 steps of 843 to 2,516.
const INNER_MARGIN: f64 = 0.2;

/// Cells per search radius. With cells half the radius wide, a particle's candidates are the
/// 5 × 5 cells around it, 6.25 radius² of area, against 9 for the 3 × 3 cells of side equal
/// to the radius: 31% fewer distances to take. The multigrid aggregates the 2 × 2 cells of a
/// block, as wide as the radius (see `super::amg`).
const SEARCH_SUB: usize = 2;

/// The collisions' time scale in units of `l0 / sqrt(2 g H)` (the flow's velocity scale):
/// the step of the default Courant number 0.2 at that speed.
const COLLISION_COURANT: f64 = 0.2;

/// Wall-clock seconds per phase and work counters of one run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Timings {
    /// Re-sorting particles, cell lists and neighbour lists.
    pub neighbour_search: f64,
    /// Viscosity, gravity and collisions.
    pub explicit: f64,
    /// Number density, free-surface detection, PPE matrix and source.
    pub ppe_assembly: f64,
    /// Conjugate gradient, including the preconditioner's setup.
    pub solve: f64,
    /// The part of `solve` spent building the multigrid hierarchy.
    pub preconditioner_setup: f64,
    /// Most multigrid levels in a step (fine level included; 0 when every step used Jacobi).
    pub multigrid_levels: usize,
    /// Pressure gradient, correction, checks and removal.
    pub update: f64,
    /// Building output frames.
    pub output: f64,
    /// Whole run.
    pub total: f64,
    /// Time steps.
    pub steps: u64,
    /// Σ over steps of the particles simulated (fluid + wall + dummy).
    pub particle_steps: u64,
    /// Σ over steps of the fluid particles.
    pub fluid_particle_steps: u64,
    /// Σ over steps of the CG iterations.
    pub cg_iterations: u64,
    /// Steps in which particles had moved so far since the search (collisions, the
    /// correction) that a pass over the pairs closer than the number density's radius read
    /// whole neighbour lists (see `INNER_MARGIN`).
    pub whole_list_steps: u64,
    /// Particles at the start (fluid + boundary).
    pub particles: usize,
    /// Bytes of solver working memory at the end of the run (state, lists, matrix, CG),
    /// without the stored output frames.
    pub working_bytes: usize,
}

/// Constants derived from the scene.
struct Consts {
    l0: f64,
    rho: f64,
    nu: f64,
    g: f64,
    re_d: f64,
    re_l: f64,
    /// Radius of the neighbour lists, and of their inner part (see `State::drift`).
    re_list: f64,
    re_inner: f64,
    dens: LatticeConstants,
    lap: LatticeConstants,
    beta_n0: f64,
    surf_count: f64,
    surf_asym: f64,
    source: Source,
    gamma: f64,
    alpha: f64,
    tol: f64,
    max_iter: u32,
    precond: Preconditioner,
    coll_d: f64,
    restitution: f64,
    /// Time over which collisions remove a pair's whole approach velocity (see `collide`).
    coll_time: f64,
    courant: f64,
    corrected: bool,
    u_limit: f64,
    u_ref: f64,
    factor: f64,
    /// Fluid outside `[lo, hi]` has left the tank.
    lo: [f64; 2],
    hi: [f64; 2],
}

/// The particle system. Indices: dummies `0..nd`, walls `nd..nb`, fluid `nb..`.
struct State {
    c: Consts,
    nd: usize,
    nb: usize,
    pos: Vec<[f64; 2]>,
    vel: Vec<[f64; 2]>,
    p: Vec<f64>,
    /// Initial index of each fluid particle (`id[k]` for particle `nb + k`).
    id: Vec<u32>,
    n_initial: usize,
    cells: Cells,
    nbr: Neighbours,
    /// `nbr` holds the current particle indices (false after removal and at the start).
    list_valid: bool,
    /// How much closer any two particles can have come since the last neighbour search:
    /// twice the sum, over the moves since (collisions, corrections), of the largest move of
    /// a particle. While it is below the margin `re_inner − re_d`, every pair closer than
    /// `re_d` is in its rows' inner parts, and the passes that need only those read only them
    /// (see `inner_valid`).
    drift: f64,
    /// Per active row (walls and fluid, index − nd).
    row_v: Vec<[f64; 2]>,
    row_s: Vec<f64>,
    nk: Vec<f64>,
    surf: Vec<bool>,
    rhs: Vec<f64>,
    x: Vec<f64>,
    mat: Matrix,
    cg: CgWork,
    amg: Hierarchy,
    /// Cell of each active row, for the multigrid aggregates.
    row_cell: Vec<[u32; 2]>,
    // Re-sorting scratch.
    key: Vec<u32>,
    start: Vec<u32>,
    items: Vec<u32>,
    tmp2: Vec<[f64; 2]>,
    tmp1: Vec<f64>,
    tmpu: Vec<u32>,
    removed: u32,
}

/// What one step reports.
struct StepInfo {
    cg_iterations: u32,
}

fn secs(t: Instant) -> f64 {
    t.elapsed().as_secs_f64()
}

impl State {
    fn new(scene: &Scene) -> State {
        let s = &scene.solver;
        let l0 = scene.l0;
        let init = setup::build(scene);
        let dens = lattice_constants(s.re_density, l0);
        let lap = lattice_constants(s.re_laplacian, l0);
        let top = init
            .fluid
            .iter()
            .map(|p| p[1] + 0.5 * l0)
            .fold(0.0, f64::max);
        // Velocity scale of the flow: free fall from the top of the fluid. Without gravity,
        // crossing the fluid height once in the run time. (It once was the larger of the two
        // with gravity too: a run shorter than √(H/2g), 0.14 s for H = 0.4 m, then took
        // shorter steps than a long one, and its frames differed from the first frames of the
        // long run.)
        let u_ref = if scene.gravity > 0.0 {
            (2.0 * scene.gravity * top).sqrt()
        } else {
            top / scene.duration
        };
        let (len, hei) = (init.nx as f64 * l0, init.ny as f64 * l0);
        let nd = init.n_dummy;
        let nb = init.boundary.len();
        let nf = init.fluid.len();
        let mut pos = init.boundary;
        pos.extend(init.fluid);
        let n = pos.len();
        let layers = (s.wall_layers + s.dummy_layers()) as f64;
        let re_l = s.re_laplacian * l0;
        let re_d = s.re_density * l0;
        // The lists cover the Laplacian radius and the number density's with a margin of l0
        // (the prediction reuses the last step's list, see `prepare`).
        let re_list = re_l.max(re_d + l0);
        let re_inner = (re_d + INNER_MARGIN * l0).min(re_list);
        let size = re_list;
        let cells = Cells::new(
            [-layers * l0 - size, -layers * l0 - size],
            [len + layers * l0 + size, hei + 2.0 * size],
            size,
            SEARCH_SUB,
        );
        State {
            c: Consts {
                l0,
                rho: scene.density,
                nu: scene.viscosity,
                g: scene.gravity,
                re_d,
                re_l,
                re_list,
                re_inner,
                dens,
                lap,
                beta_n0: s.beta * dens.n0,
                surf_count: s.surface_neighbours * dens.count as f64,
                surf_asym: s.surface_asymmetry * dens.surface_asymmetry,
                source: s.source,
                gamma: s.relaxation_value(),
                alpha: s.compressibility,
                tol: s.cg_tolerance,
                max_iter: s.cg_max_iterations,
                precond: s.preconditioner,
                coll_d: s.collision_distance * l0,
                restitution: s.collision_restitution,
                coll_time: COLLISION_COURANT * l0 / u_ref,
                courant: s.courant,
                corrected: s.gradient_correction,
                u_limit: s.max_speed_factor * u_ref,
                u_ref,
                factor: s.max_speed_factor,
                lo: [-0.5 * l0, -0.5 * l0],
                hi: [len + 0.5 * l0, hei],
            },
            nd,
            nb,
            pos,
            vel: vec![[0.0; 2]; n],
            p: vec![0.0; n],
            id: (0..nf as u32).collect(),
            n_initial: nf,
            cells,
            nbr: Neighbours::default(),
            list_valid: false,
            drift: f64::INFINITY,
            row_v: Vec::new(),
            row_s: Vec::new(),
            nk: Vec::new(),
            surf: Vec::new(),
            rhs: Vec::new(),
            x: Vec::new(),
            mat: Matrix::default(),
            cg: CgWork::default(),
            amg: Hierarchy::default(),
            row_cell: Vec::new(),
            key: Vec::new(),
            start: Vec::new(),
            items: Vec::new(),
            tmp2: Vec::new(),
            tmp1: Vec::new(),
            tmpu: Vec::new(),
            removed: 0,
        }
    }

    fn n(&self) -> usize {
        self.pos.len()
    }

    fn nf(&self) -> usize {
        self.pos.len() - self.nb
    }

    fn active(&self) -> usize {
        self.pos.len() - self.nd
    }

    fn working_bytes(&self) -> usize {
        let v = |c: usize, s: usize| c * s;
        v(self.pos.capacity(), 16)
            + v(self.vel.capacity(), 16)
            + v(self.p.capacity(), 8)
            + v(self.id.capacity(), 4)
            + v(self.row_v.capacity(), 16)
            + v(self.row_s.capacity(), 8)
            + v(self.nk.capacity(), 8)
            + v(self.surf.capacity(), 1)
            + v(self.rhs.capacity(), 8)
            + v(self.x.capacity(), 8)
            + v(self.mat.diag.capacity(), 8)
            + self.mat.off.bytes()
            + self.nbr.bytes()
            + self.cells.bytes()
            + self.cg.bytes()
            + self.amg.bytes()
            + v(self.row_cell.capacity(), 8)
            + v(self.key.capacity(), 4)
            + v(self.start.capacity(), 4)
            + v(self.items.capacity(), 4)
            + v(self.tmp2.capacity(), 16)
            + v(self.tmp1.capacity(), 8)
            + v(self.tmpu.capacity(), 4)
    }

    /// Re-sorts the fluid particles by cell (stable), for memory locality.
    fn sort_fluid(&mut self) {
        let nb = self.nb;
        let cells = &self.cells;
        self.key.clear();
        self.key
            .extend(self.pos[nb..].iter().map(|&p| cells.cell(p)));
        counting_sort(&self.key, cells.len(), &mut self.start, &mut self.items);
        let items = &self.items;
        macro_rules! permute {
            ($v:expr, $tmp:expr) => {{
                $tmp.clear();
                $tmp.extend(items.iter().map(|&k| $v[nb + k as usize]));
                $v[nb..].copy_from_slice(&$tmp);
            }};
        }
        permute!(self.pos, self.tmp2);
        permute!(self.vel, self.tmp2);
        permute!(self.p, self.tmp1);
        // `nk` (n at rⁿ, the mixed source's density term) is per active row: fluid rows start
        // at nb − nd. It was computed before this sort and must follow its particles (it
        // once did not: every particle that changed cell got another's density, a spurious
        // source each step).
        let off = nb - self.nd;
        if self.nk.len() == off + items.len() {
            self.tmp1.clear();
            self.tmp1
                .extend(items.iter().map(|&k| self.nk[off + k as usize]));
            self.nk[off..].copy_from_slice(&self.tmp1);
        }
        self.tmpu.clear();
        self.tmpu.extend(items.iter().map(|&k| self.id[k as usize]));
        std::mem::swap(&mut self.id, &mut self.tmpu);
    }

    /// Cell lists and Laplacian-radius neighbour lists of the active particles at the current
    /// positions.
    fn search(&mut self) {
        self.cells.rebuild(&self.pos);
        let c = &self.c;
        neighbours(
            &mut self.nbr,
            &self.cells,
            &self.pos,
            self.nd,
            c.re_list,
            c.re_inner,
        );
        self.drift = 0.0;
    }

    /// Whether the inner parts of the neighbour lists hold every pair closer than `re_d`.
    fn inner_valid(&self) -> bool {
        self.drift < (self.c.re_inner - self.c.re_d) * (1.0 - 1e-9)
    }

    fn resize_rows(&mut self) {
        let m = self.active();
        self.row_v.resize(m, [0.0; 2]);
        self.row_s.resize(m, 0.0);
        self.nk.resize(m, 0.0);
        self.surf.resize(m, false);
        self.rhs.resize(m, 0.0);
        self.x.resize(m, 0.0);
        self.mat.diag.resize(m, 0.0);
    }

    /// Step 1: `u* = u + Δt (ν∇²u + g)` for fluid, and `nⁿ` for every active particle.
    fn predict(&mut self, dt: f64) {
        let c = &self.c;
        let (pos, vel, nb) = (&self.pos, &self.vel, self.nb);
        let coef = c.nu * 2.0 * DIM / (c.lap.lambda * c.lap.n0);
        let split = self.inner_valid();
        let (nk, row_v) = (&mut self.nk, &mut self.row_v);
        let mut pairs: Vec<(f64, [f64; 2])> = vec![(0.0, [0.0; 2]); row_v.len()];
        self.nbr.for_rows(split, &mut pairs, |i, cols, k, o| {
            let pi = pos[i];
            let ui = vel[i];
            let (mut n, mut lx, mut ly) = (0.0, 0.0, 0.0);
            let mut laplacian = |j: usize, r: f64| {
                let w = weight(r, c.re_l);
                lx += (vel[j][0] - ui[0]) * w;
                ly += (vel[j][1] - ui[1]) * w;
            };
            // The number density's pairs are all in `cols[..k]`.
            for &j in &cols[..k] {
                let j = j as usize;
                let dx = pos[j][0] - pi[0];
                let dy = pos[j][1] - pi[1];
                let r = (dx * dx + dy * dy).sqrt();
                n += weight(r, c.re_d);
                laplacian(j, r);
            }
            for &j in &cols[k..] {
                let j = j as usize;
                let dx = pos[j][0] - pi[0];
                let dy = pos[j][1] - pi[1];
                laplacian(j, (dx * dx + dy * dy).sqrt());
            }
            let u = if i >= nb {
                [ui[0] + dt * coef * lx, ui[1] + dt * (coef * ly - c.g)]
            } else {
                [0.0; 2]
            };
            *o = (n, u);
        });
        for (r, (n, u)) in pairs.into_iter().enumerate() {
            nk[r] = n;
            row_v[r] = u;
        }
        let nd = self.nd;
        self.vel[nb..].copy_from_slice(&self.row_v[nb - nd..]);
        let vel = &self.vel;
        self.pos[nb..]
            .par_iter_mut()
            .zip(vel[nb..].par_iter())
            .for_each(|(p, u)| {
                p[0] += dt * u[0];
                p[1] += dt * u[1];
            });
    }

    /// Step 2: inelastic collisions of approaching too-close pairs (fluid rows).
    ///
    /// A step of `dt` removes the fraction `min(1, dt / coll_time)` of what a full collision
    /// would, so the collisions act at a rate and the result does not depend on how many
    /// steps the run takes. A full collision every step, the usual form, is a damping that
    /// grows as the step shrinks: in the Martin & Moyce dam break at l0 = a/20 (64 output
    /// frames over T ≤ 3.2) the front's error at T = 2.95 was −0.9, −4.1, −9.1, −13.1 % at
    /// Courant 0.2, 0.1, 0.05, 0.025, and is +0.9, +0.8, +0.9, +0.5 % with the rate (test
    /// `dam_break_front_does_not_depend_on_the_time_step`, at a/10). Limits: at the default
    /// Courant number and speeds up to the velocity scale the step equals `coll_time`, so
    /// every step collides fully, as in the per-step form; longer steps (Courant above 0.2)
    /// still collide fully once a step, so fewer collisions act per unit time there. Below a
    /// rate of 1 / (1 + e) a collision only slows the approach (no rebound): the restitution
    /// then scales a damping. Without gravity `coll_time` follows the velocity scale, fluid
    /// height over duration, as the Courant step does.
    fn collide(&mut self, dt: f64) {
        let c = &self.c;
        if c.coll_d <= 0.0 {
            return;
        }
        let (pos, vel, nb) = (&self.pos, &self.vel, self.nb);
        let d2 = c.coll_d * c.coll_d;
        let e = c.restitution;
        let rate = (dt / c.coll_time).min(1.0);
        // Collisions are found at the search's positions: pairs closer than `coll_d` are in
        // the inner parts whenever it does not exceed their radius.
        let within_inner = c.coll_d <= c.re_inner;
        let du = &mut self.row_v;
        self.nbr.for_rows(within_inner, du, |i, cols, k, o| {
            *o = [0.0; 2];
            if i < nb {
                return;
            }
            let pi = pos[i];
            let ui = vel[i];
            let cols = &cols[..k];
            for &j in cols {
                let j = j as usize;
                let dx = pos[j][0] - pi[0];
                let dy = pos[j][1] - pi[1];
                let r2 = dx * dx + dy * dy;
                if r2 >= d2 || r2 == 0.0 {
                    continue;
                }
                let r = r2.sqrt();
                let (nx, ny) = (dx / r, dy / r);
                let vr = (ui[0] - vel[j][0]) * nx + (ui[1] - vel[j][1]) * ny;
                if vr > 0.0 {
                    // Equal masses share the impulse; a boundary particle does not move.
                    let k = rate * if j >= nb { 0.5 * (1.0 + e) } else { 1.0 + e };
                    o[0] -= k * vr * nx;
                    o[1] -= k * vr * ny;
                }
            }
        });
        self.drift += 2.0 * self.apply_row_velocities(dt);
    }

    /// Step 3: number density `n*` and free-surface flags of the active particles.
    fn classify(&mut self) {
        let c = &self.c;
        let pos = &self.pos;
        let mut out: Vec<(f64, bool)> = vec![(0.0, false); self.active()];
        let split = self.inner_valid();
        self.nbr.for_rows(split, &mut out, |i, cols, k, o| {
            let cols = &cols[..k];
            let pi = pos[i];
            let (mut n, mut count, mut fx, mut fy) = (0.0, 0.0, 0.0, 0.0);
            for &j in cols {
                let j = j as usize;
                let dx = pos[j][0] - pi[0];
                let dy = pos[j][1] - pi[1];
                let r2 = dx * dx + dy * dy;
                if r2 < c.re_d * c.re_d && r2 > 0.0 {
                    let r = r2.sqrt();
                    let w = weight(r, c.re_d);
                    n += w;
                    count += 1.0;
                    fx += w * dx / r;
                    fy += w * dy / r;
                }
            }
            let lopsided = (fx * fx + fy * fy).sqrt() >= c.surf_asym;
            let sparse = count < c.surf_count;
            *o = (n, n < c.beta_n0 && (lopsided || sparse));
        });
        for (r, (n, s)) in out.into_iter().enumerate() {
            self.row_s[r] = n;
            self.surf[r] = s;
        }
    }

    /// Step 4: the PPE matrix, source term and warm start.
    fn assemble(&mut self, dt: f64) {
        let c = &self.c;
        let (pos, vel, nd) = (&self.pos, &self.vel, self.nd);
        let surf = &self.surf;
        let nstar = &self.row_s;
        let nk = &self.nk;
        let p = &self.p;
        let coef = 2.0 * DIM / (c.lap.lambda * c.lap.n0);
        let shift = c.alpha * c.rho / (dt * dt);
        let dens_term = c.gamma * c.rho / (dt * dt) / c.dens.n0;
        let div_coef = DIM / c.dens.n0;
        let m = self.active();
        let mut out: Vec<(f64, f64, f64)> = vec![(0.0, 0.0, 0.0); m];
        let split = self.inner_valid();
        let (nbr, mat) = (&self.nbr, &mut self.mat);
        let re_d2 = c.re_d * c.re_d;
        mat.off
            .build(0, m, &mut out, |r, ch: &mut RowChunk<f32>, o| {
                let i = r + nd;
                if surf[r] {
                    *o = (1.0, 0.0, 0.0);
                    return;
                }
                // Pairs closer than re_d (the divergence's) are all in `cols[..k]`.
                let (cols, k) = nbr.row(i, split);
                let pi = pos[i];
                let ui = vel[i];
                let (mut diag, mut div) = (shift, 0.0);
                let mut couple = |j: usize, rr: f64| {
                    if j < nd {
                        return;
                    }
                    // The coupling is rounded to f32 (the stored precision, see `ppe::Matrix`)
                    // before it enters the diagonal, so the row sums stay exact.
                    let a = (coef * weight(rr, c.re_l)) as f32;
                    if a > 0.0 {
                        diag += a as f64;
                        if !surf[j - nd] {
                            ch.cols.push((j - nd) as u32);
                            ch.vals.push(a);
                        }
                    }
                };
                for &j in &cols[..k] {
                    let j = j as usize;
                    let dx = pos[j][0] - pi[0];
                    let dy = pos[j][1] - pi[1];
                    let r2 = dx * dx + dy * dy;
                    if r2 == 0.0 {
                        continue;
                    }
                    let rr = r2.sqrt();
                    if r2 < re_d2 {
                        let du = (vel[j][0] - ui[0]) * dx + (vel[j][1] - ui[1]) * dy;
                        match c.source {
                            Source::Mixed => div += du / r2 * weight(rr, c.re_d),
                            // Dn/Dt = Σ dw/dr · d|r_ij|/dt = −Σ re (r_ij·u_ij)/|r_ij|³.
                            Source::HigherOrder => div -= c.re_d * du / (r2 * rr),
                            Source::Standard => {}
                        }
                    }
                    couple(j, rr);
                }
                for &j in &cols[k..] {
                    let j = j as usize;
                    let dx = pos[j][0] - pi[0];
                    let dy = pos[j][1] - pi[1];
                    let r2 = dx * dx + dy * dy;
                    if r2 > 0.0 {
                        couple(j, r2.sqrt());
                    }
                }
                let b = match c.source {
                    Source::Standard => dens_term * (nstar[r] - c.dens.n0),
                    Source::Mixed => -c.rho / dt * div_coef * div + dens_term * (nk[r] - c.dens.n0),
                    // b = −(right-hand side) = (ρ/(n0 Δt)) Dn*/Dt + γ (ρ/Δt²)(nⁿ − n0)/n0.
                    Source::HigherOrder => {
                        c.rho / (dt * c.dens.n0) * div + dens_term * (nk[r] - c.dens.n0)
                    }
                };
                *o = (diag, b, p[i]);
            });
        for (r, (d, b, x0)) in out.into_iter().enumerate() {
            self.mat.diag[r] = d;
            self.rhs[r] = b;
            self.x[r] = x0;
        }
    }

    /// Step 5: pressure-gradient correction of the fluid.
    fn correct(&mut self, dt: f64) {
        let c = &self.c;
        let (pos, p, nd, nb) = (&self.pos, &self.p, self.nd, self.nb);
        let coef = -dt / c.rho * DIM / c.dens.n0;
        let re2 = c.re_d * c.re_d;
        let split = self.inner_valid();
        self.nbr.for_rows(split, &mut self.row_v, |i, cols, k, o| {
            *o = [0.0; 2];
            if i < nb {
                return;
            }
            let cols = &cols[..k];
            let pi = pos[i];
            // The neighbourhood's minimum pressure p̂_i.
            let mut pmin = p[i];
            for &j in cols {
                let j = j as usize;
                if j < nd {
                    continue;
                }
                let dx = pos[j][0] - pi[0];
                let dy = pos[j][1] - pi[1];
                if dx * dx + dy * dy < re2 {
                    pmin = pmin.min(p[j]);
                }
            }
            let (mut gx, mut gy) = (0.0, 0.0);
            let (mut cxx, mut cxy, mut cyy) = (0.0, 0.0, 0.0);
            for &j in cols {
                let j = j as usize;
                if j < nd {
                    continue;
                }
                let dx = pos[j][0] - pi[0];
                let dy = pos[j][1] - pi[1];
                let r2 = dx * dx + dy * dy;
                if r2 < re2 && r2 > 0.0 {
                    let w = weight(r2.sqrt(), c.re_d);
                    // Subtracting p̂ keeps every pair repulsive (tried: the momentum-
                    // conserving (p_i + p_j − p̂_i − p̂_j) form and plain p_i + p_j were both
                    // noisier in the hydrostatic tank; p̂ = p_i blows up, p̂ = min over
                    // non-surface neighbours was no better).
                    let f = (p[j] - pmin) / r2 * w;
                    gx += f * dx;
                    gy += f * dy;
                    let q = w / r2;
                    cxx += q * dx * dx;
                    cxy += q * dx * dy;
                    cyy += q * dy * dy;
                }
            }
            if c.corrected {
                // Corrective matrix C = (d/n0) Σ w r⊗r/r² (Khayyer & Gotoh 2011): ⟨∇p⟩ =
                // C⁻¹ (d/n0) Σ …, exact for a linear field on any neighbourhood. It restores
                // the full support of surface particles (the plain form gives half of ρg on a
                // flat lattice surface, so the surface row sinks into the next one). On a
                // full lattice C = I; a near-singular C (a particle with few, collinear
                // neighbours) keeps the plain form.
                let k = DIM / c.dens.n0;
                let (a, b, d) = (k * cxx, k * cxy, k * cyy);
                let det = a * d - b * b;
                if det > CORRECTION_MIN_DET {
                    let (ix, iy) = ((d * gx - b * gy) / det, (-b * gx + a * gy) / det);
                    gx = ix;
                    gy = iy;
                }
            }
            *o = [coef * gx, coef * gy];
        });
        self.drift += 2.0 * self.apply_row_velocities(dt);
    }

    /// Adds the per-row velocity changes in `row_v` (collisions or the pressure gradient) to
    /// the fluid particles and moves them by `dt` times the change.
    fn apply_row_velocities(&mut self, dt: f64) -> f64 {
        let nb = self.nb;
        let du = &self.row_v[nb - self.nd..];
        let d2 = self.vel[nb..]
            .par_iter_mut()
            .zip(self.pos[nb..].par_iter_mut())
            .zip(du.par_iter())
            .map(|((u, p), d)| {
                u[0] += d[0];
                u[1] += d[1];
                p[0] += dt * d[0];
                p[1] += dt * d[1];
                d[0] * d[0] + d[1] * d[1]
            })
            .reduce(|| 0.0, f64::max);
        dt * d2.sqrt()
    }

    /// Largest fluid speed, or None when a position or velocity is not finite.
    fn max_speed(&self) -> Option<f64> {
        let nb = self.nb;
        let bad = self.pos[nb..]
            .par_iter()
            .zip(self.vel[nb..].par_iter())
            .any(|(p, u)| {
                !(p[0].is_finite() && p[1].is_finite() && u[0].is_finite() && u[1].is_finite())
            });
        if bad {
            return None;
        }
        Some(
            self.vel[nb..]
                .par_iter()
                .map(|u| (u[0] * u[0] + u[1] * u[1]).sqrt())
                .reduce(|| 0.0, f64::max),
        )
    }

    /// Removes fluid outside the tank (through a wall or above the rim), keeping order.
    fn remove_escaped(&mut self) {
        let (lo, hi, nb) = (self.c.lo, self.c.hi, self.nb);
        let out = |p: &[f64; 2]| p[0] < lo[0] || p[0] > hi[0] || p[1] < lo[1] || p[1] > hi[1];
        if !self.pos[nb..].par_iter().any(out) {
            return;
        }
        self.list_valid = false;
        let mut w = nb;
        for k in nb..self.n() {
            if out(&self.pos[k]) {
                self.removed += 1;
                continue;
            }
            self.pos[w] = self.pos[k];
            self.vel[w] = self.vel[k];
            self.p[w] = self.p[k];
            self.id[w - nb] = self.id[k - nb];
            w += 1;
        }
        self.pos.truncate(w);
        self.vel.truncate(w);
        self.p.truncate(w);
        self.id.truncate(w - nb);
    }

    /// One full step of length `dt` at time `t` (before the step).
    fn step(&mut self, dt: f64, t: f64, step: u64, tm: &mut Timings) -> Result<StepInfo, MpsError> {
        self.prepare(dt, tm);
        let t0 = Instant::now();
        let res = self.solve_pressure(tm);
        tm.solve += secs(t0);
        if !res.converged {
            if !res.relative_residual.is_finite() {
                return Err(MpsError::BlowUp {
                    what: "the pressure solve produced non-finite values".into(),
                    time: t + dt,
                    step,
                });
            }
            return Err(MpsError::NotConverged {
                time: t + dt,
                step,
                iterations: res.iterations,
                residual: res.relative_residual,
            });
        }
        let t0 = Instant::now();
        let nd = self.nd;
        self.p[nd..]
            .par_iter_mut()
            .zip(self.x.par_iter())
            .for_each(|(p, &x)| *p = x.max(0.0));
        self.correct(dt);
        match self.max_speed() {
            None => {
                return Err(MpsError::BlowUp {
                    what: "a fluid particle's position or velocity is not finite".into(),
                    time: t + dt,
                    step,
                });
            }
            Some(u) if u > self.c.u_limit => {
                return Err(MpsError::BlowUp {
                    what: format!(
                        "a fluid particle moves at {u:.3} m/s, above the limit {:.3} m/s \
                         ({} × sqrt(2 g H) = {} × {:.3} m/s, solver.max_speed_factor)",
                        self.c.u_limit, self.c.factor, self.c.factor, self.c.u_ref
                    ),
                    time: t + dt,
                    step,
                });
            }
            Some(_) => {}
        }
        self.remove_escaped();
        tm.update += secs(t0);
        tm.steps += 1;
        tm.particle_steps += self.n() as u64;
        tm.fluid_particle_steps += self.nf() as u64;
        tm.cg_iterations += res.iterations as u64;
        Ok(StepInfo {
            cg_iterations: res.iterations,
        })
    }

    /// Steps 1–4 up to the assembled PPE (matrix, source, warm start).
    fn prepare(&mut self, dt: f64, tm: &mut Timings) {
        let t0 = Instant::now();
        self.resize_rows();
        let needs_prediction_list = self.c.nu > 0.0 || self.c.source != Source::Standard;
        // One neighbour search per step: the prediction reuses the list built at the previous
        // step's predicted positions r*ⁿ⁻¹ (radius re_l = 3.1 l0), with distances taken at rⁿ.
        // A pair closer than re_l at rⁿ but not listed must have closed in by more than the
        // margin in one step; the pairs this can miss sit at the radius edge where the
        // Laplacian weight is ~0, and the number density (re_d = 2.1 l0) misses none unless a
        // pair approaches by a full l0 in one Courant-limited step.
        if needs_prediction_list && !self.list_valid {
            self.search();
        }
        let mut whole_lists = needs_prediction_list && !self.inner_valid();
        tm.neighbour_search += secs(t0);
        let t0 = Instant::now();
        if needs_prediction_list {
            self.predict(dt);
        } else {
            let (g, nb) = (self.c.g, self.nb);
            let vel = &mut self.vel[nb..];
            vel.par_iter_mut().for_each(|u| u[1] -= dt * g);
            self.pos[nb..]
                .par_iter_mut()
                .zip(vel.par_iter())
                .for_each(|(p, u)| {
                    p[0] += dt * u[0];
                    p[1] += dt * u[1];
                });
        }
        tm.explicit += secs(t0);
        let t0 = Instant::now();
        self.sort_fluid();
        self.search();
        self.list_valid = true;
        tm.neighbour_search += secs(t0);
        let t0 = Instant::now();
        self.collide(dt);
        tm.explicit += secs(t0);
        whole_lists |= !self.inner_valid();
        tm.whole_list_steps += u64::from(whole_lists);
        let t0 = Instant::now();
        self.classify();
        self.assemble(dt);
        tm.ppe_assembly += secs(t0);
    }

    /// Step 4 (solve): the PPE by preconditioned CG, multigrid when chosen and the system
    /// supports a hierarchy, Jacobi otherwise.
    fn solve_pressure(&mut self, tm: &mut Timings) -> ppe::CgResult {
        let c = &self.c;
        if c.precond == Preconditioner::Multigrid {
            let t0 = Instant::now();
            let cells = &self.cells;
            row_blocks(cells, &self.pos[self.nd..], &mut self.row_cell);
            let ok = self
                .amg
                .setup(&self.mat, &self.row_cell, cells.block_dims());
            tm.preconditioner_setup += secs(t0);
            if ok {
                tm.multigrid_levels = tm.multigrid_levels.max(self.amg.levels());
                return ppe::solve_multigrid(
                    &self.mat,
                    &self.rhs,
                    &mut self.x,
                    c.tol,
                    c.max_iter,
                    &mut self.cg,
                    &mut self.amg,
                );
            }
        }
        ppe::solve(
            &self.mat,
            &self.rhs,
            &mut self.x,
            c.tol,
            c.max_iter,
            &mut self.cg,
        )
    }

    /// Stable time step before clipping to frames: Courant and viscous limits.
    fn stable_dt(&self, u_max: f64) -> f64 {
        let c = &self.c;
        let mut dt = f64::INFINITY;
        // The Courant speed is at least the flow's velocity scale sqrt(2 g H): starting from
        // rest, the measured speed alone would allow steps so long that gravity compresses
        // the fluid by a sizeable fraction of l0 in one step, which the standard source term
        // answers with an oscillation that grows (seen in the hydrostatic test).
        dt = dt.min(c.courant * c.l0 / u_max.max(c.u_ref));
        if c.nu > 0.0 {
            dt = dt.min(0.2 * c.l0 * c.l0 / c.nu);
        }
        dt
    }

    /// The current fluid as an output frame, in initial particle order.
    fn frame(&self, time: f64) -> ParticleFrame {
        let nb = self.nb;
        let mut slot = vec![u32::MAX; self.n_initial];
        for (k, &id) in self.id.iter().enumerate() {
            slot[id as usize] = (nb + k) as u32;
        }
        let order: Vec<usize> = slot
            .into_iter()
            .filter(|&s| s != u32::MAX)
            .map(|s| s as usize)
            .collect();
        let f = |g: &dyn Fn(usize) -> f64| order.iter().map(|&i| g(i) as f32).collect();
        ParticleFrame {
            time,
            x: f(&|i| self.pos[i][0]),
            y: f(&|i| self.pos[i][1]),
            vx: f(&|i| self.vel[i][0]),
            vy: f(&|i| self.vel[i][1]),
            p: f(&|i| self.p[i]),
        }
    }

    fn surface_count(&self) -> u32 {
        let off = self.nb - self.nd;
        self.surf[off..].iter().filter(|&&s| s).count() as u32
    }
}

/// Runs a validated scene (see [`super::simulate_with_timings`]).
/// The multigrid's block coordinates of the rows at `pos` (the active particles, in row
/// order; see `Hierarchy::setup`).
fn row_blocks(cells: &Cells, pos: &[[f64; 2]], out: &mut Vec<[u32; 2]>) {
    out.clear();
    out.par_extend(pos.par_iter().with_min_len(4096).map(|&p| {
        let (x, y) = cells.block_coords(p);
        [x as u32, y as u32]
    }));
}

pub(crate) fn run(
    scene: &Scene,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(Simulation, Timings), MpsError> {
    let start = Instant::now();
    let mut tm = Timings::default();
    let mut st = State::new(scene);
    tm.particles = st.n();
    let l0 = scene.l0;
    let boundary = BoundaryParticles {
        x: st.pos[..st.nb].iter().map(|p| p[0] as f32).collect(),
        y: st.pos[..st.nb].iter().map(|p| p[1] as f32).collect(),
        kind: (0..st.nb)
            .map(|i| if i < st.nd { KIND_DUMMY } else { KIND_WALL })
            .collect(),
    };
    // Frame 0: the lattice at rest, with its surface flags for the statistics.
    st.resize_rows();
    st.search();
    st.classify();
    let mut frames = vec![st.frame(0.0)];
    let mut stats = vec![FrameStats {
        surface_particles: st.surface_count(),
        fluid_particles: st.nf() as u32,
        ..FrameStats::default()
    }];
    progress(1);
    let mut t = 0.0;
    let mut step: u64 = 0;
    let mut u_max = 0.0;
    for k in 1..=scene.frames {
        let t_frame = k as f64 * scene.duration / scene.frames as f64;
        let mut fs = FrameStats {
            dt_min: f64::INFINITY,
            ..FrameStats::default()
        };
        let mut cg_sum = 0u64;
        while t < t_frame {
            let remaining = t_frame - t;
            // Land exactly on the frame with equal steps: the remaining interval is split in
            // the fewest equal steps no longer than the stable step. An uneven step (a sliver
            // or a half step before each frame) is harmful in MPS: the standard source turns
            // the compression left by the previous step into pressure through ρ/Δt², so a
            // sudden shorter step gives a pressure spike (measured +25 % bottom pressure at
            // every frame of a tank at rest, and motion growing from the disturbance).
            let dt_stable = st.stable_dt(u_max);
            let pieces = (remaining / dt_stable * (1.0 - 1e-12)).ceil().max(1.0);
            let last = pieces <= 1.0;
            let dt = if last { remaining } else { remaining / pieces };
            step += 1;
            let info = st.step(dt, t, step, &mut tm)?;
            t = if last { t_frame } else { t + dt };
            u_max = st.max_speed().unwrap_or(0.0);
            fs.steps += 1;
            fs.dt_min = fs.dt_min.min(dt);
            fs.dt_max = fs.dt_max.max(dt);
            cg_sum += info.cg_iterations as u64;
            fs.cg_iterations_max = fs.cg_iterations_max.max(info.cg_iterations);
        }
        let t0 = Instant::now();
        if fs.steps == 0 {
            fs.dt_min = 0.0;
        }
        fs.cg_iterations_mean = cg_sum as f64 / fs.steps.max(1) as f64;
        fs.surface_particles = st.surface_count();
        fs.fluid_particles = st.nf() as u32;
        fs.max_speed = u_max;
        frames.push(st.frame(t_frame));
        stats.push(fs);
        tm.output += secs(t0);
        progress(frames.len());
    }
    tm.working_bytes = st.working_bytes();
    tm.total = secs(start);
    let dens = st.c.dens;
    let lap = st.c.lap;
    Ok((
        Simulation {
            l0,
            tank: scene.lattice_tank(),
            n0_density: dens.n0,
            n0_laplacian: lap.n0,
            lambda: lap.lambda,
            boundary,
            frames,
            stats,
            removed: st.removed,
        },
        tm,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mps::grid::for_rows;

    /// A 0.2 × 0.1 m tank full of water at l0 = 0.01, at rest.
    fn still_tank() -> Scene {
        let mut s = Scene {
            duration: 0.1,
            frames: 1,
            ..Scene::default()
        };
        s.tank.length = 0.2;
        s.tank.height = 0.15;
        s.column.width = 0.2;
        s.column.height = 0.1;
        s.still_water.depth = 0.0;
        // The mixed source reads n at rⁿ, stored per row before the re-sort.
        s.solver.source = Source::Mixed;
        s
    }

    /// Whether fluid particle `k` (`pos[nb + k]`) is at least `d` away
    /// from the walls, the floor and the free surface.
    fn interior(st: &State, k: usize, d: f64, top: f64) -> bool {
        let p = st.pos[st.nb + k];
        let len = 0.2;
        p[0] > d && p[0] < len - d && p[1] > d && p[1] < top - d
    }

    #[test]
    fn a_wide_number_density_radius_sees_its_whole_neighbourhood() {
        // The lists reach the number density's radius even when it exceeds the
        // Laplacian's (they once had the Laplacian's radius only, so every particle missed
        // part of its density neighbourhood and read as free surface).
        let mut scene = still_tank();
        scene.solver.re_density = 3.5;
        scene.solver.re_laplacian = 2.5;
        let mut st = State::new(&scene);
        st.resize_rows();
        st.search();
        st.classify();
        let (nd, nb, n0) = (st.nd, st.nb, st.c.dens.n0);
        let margin = st.c.re_d + 1e-9;
        let mut checked = 0;
        for k in 0..st.nf() {
            if interior(&st, k, margin, 0.1) {
                let n = st.row_s[nb - nd + k];
                assert!((n / n0 - 1.0).abs() < 1e-12, "n/n0 = {}", n / n0);
                assert!(!st.surf[nb - nd + k]);
                checked += 1;
            }
        }
        assert!(checked > 4, "{checked} interior particles");
    }

    #[test]
    fn first_step_starts_from_rest_with_the_lattice_density() {
        let scene = still_tank();
        let mut st = State::new(&scene);
        st.resize_rows();
        st.search();
        st.classify();
        let n0 = st.c.dens.n0;
        let top = 0.1;
        let margin = st.c.re_d + 1e-9;
        // At rest: interior particles have n = n0 exactly (a full lattice neighbourhood).
        let (nd, nb) = (st.nd, st.nb);
        let mut checked = 0;
        for k in 0..st.nf() {
            if interior(&st, k, margin, top) {
                let n = st.row_s[nb - nd + k];
                assert!((n / n0 - 1.0).abs() < 1e-12, "n/n0 = {}", n / n0);
                assert!(!st.surf[nb - nd + k]);
                checked += 1;
            }
        }
        assert!(checked > 20, "{checked} interior particles");
        // The prediction moves every fluid particle by the same −g Δt², so the interior
        // n* at the predicted positions is still n0 (only rows near the fixed floor change).
        let dt = st.stable_dt(0.0);
        st.predict(dt);
        st.sort_fluid();
        st.search();
        st.collide(dt);
        st.classify();
        for k in 0..st.nf() {
            if interior(&st, k, margin + 0.01, top) {
                let n = st.row_s[nb - nd + k];
                assert!((n / n0 - 1.0).abs() < 1e-9, "n*/n0 = {}", n / n0);
            }
        }
        // One full step from rest: the pressure cancels gravity's Δt g but for a fraction at
        // the floor corners (measured: max |u| 0.40 g Δt, 0.004 √(g h), at the bottom
        // corner particles; it was 1.0 g Δt while the mixed source read the number density
        // of other particles after the re-sort).
        let mut st = State::new(&scene);
        let mut tm = Timings::default();
        st.step(dt, 0.0, 1, &mut tm).unwrap();
        let u = st.max_speed().unwrap();
        eprintln!("first step: max |u| = {:.4} g dt", u / (st.c.g * dt));
        assert!(u < 0.5 * st.c.g * dt, "max |u| after one step {u}");
    }

    /// The PPE with every coupling in f64 (the assembly of [`State::assemble`] without the f32
    /// rounding), as a reference.
    fn f64_system(st: &State, dt: f64) -> Matrix<f64> {
        let c = &st.c;
        let (pos, nd, surf) = (&st.pos, st.nd, &st.surf);
        let coef = 2.0 * DIM / (c.lap.lambda * c.lap.n0);
        let shift = c.alpha * c.rho / (dt * dt);
        let m = st.active();
        let mut diag = vec![0.0; m];
        let mut a = Matrix::<f64>::default();
        a.off.build(0, m, &mut diag, |r, ch, d| {
            if surf[r] {
                *d = 1.0;
                return;
            }
            let i = r + nd;
            let (cols, _) = st.nbr.row(i, false);
            *d = shift;
            for &j in cols {
                let j = j as usize;
                let (dx, dy) = (pos[j][0] - pos[i][0], pos[j][1] - pos[i][1]);
                let r2 = dx * dx + dy * dy;
                if r2 == 0.0 || j < nd {
                    continue;
                }
                let v = coef * weight(r2.sqrt(), c.re_l);
                if v > 0.0 {
                    *d += v;
                    if !surf[j - nd] {
                        ch.cols.push((j - nd) as u32);
                        ch.vals.push(v);
                    }
                }
            }
        });
        a.diag = diag;
        a
    }

    /// `|b − A x| / |b|`.
    fn relative_residual<V: ppe::Value>(a: &Matrix<V>, b: &[f64], x: &[f64]) -> f64 {
        let mut q = vec![0.0; x.len()];
        for_rows(&a.off, &mut q, |i, cols, vals, o| {
            *o = a.diag[i] * x[i]
                - cols
                    .iter()
                    .zip(vals)
                    .map(|(&c, &v)| v.into() * x[c as usize])
                    .sum::<f64>();
        });
        let (mut r2, mut b2) = (0.0, 0.0);
        for (qi, bi) in q.iter().zip(b) {
            r2 += (bi - qi) * (bi - qi);
            b2 += bi * bi;
        }
        (r2 / b2).sqrt()
    }

    /// The default scene at spacing `l0` with preconditioner `pc`, 15 steps after the release,
    /// its next pressure system assembled (`st.mat`, `st.rhs`, warm start `st.x`); and the
    /// step's `dt`.
    fn prepared_after_release(l0: f64, pc: Preconditioner) -> (State, f64) {
        let mut scene = Scene {
            l0,
            ..Scene::default()
        };
        scene.solver.preconditioner = pc;
        let mut st = State::new(&scene);
        let mut tm = Timings::default();
        let dt = st.stable_dt(0.0);
        for k in 0..15 {
            st.step(dt, k as f64 * dt, k + 1, &mut tm).unwrap();
        }
        st.prepare(dt, &mut tm);
        (st, dt)
    }

    /// The stored f32 couplings (see `ppe::Matrix`) against the same system in f64, on real
    /// systems of the default scene (about 2k and 8k particles, 15 steps after the release):
    /// the multigrid-PCG solution at the solver's tolerance (1e-6) of the f32 system also
    /// meets it for the f64 system, and the exact solutions of the two differ by much less
    /// than the tolerance moves the pressure.
    #[test]
    fn f32_couplings_change_the_pressure_far_less_than_the_tolerance() {
        for l0 in [0.01, 0.005] {
            let (st, dt) = prepared_after_release(l0, Preconditioner::Multigrid);
            let a64 = f64_system(&st, dt);
            let (a32, b, x0) = (&st.mat, &st.rhs, st.x.clone());
            let exact = |a: &dyn Fn(&mut [f64]) -> ppe::CgResult| {
                let mut x = x0.clone();
                assert!(a(&mut x).converged);
                x
            };
            let x64 = exact(&|x| ppe::solve(&a64, b, x, 1e-13, 100_000, &mut CgWork::default()));
            let x32 = exact(&|x| ppe::solve(a32, b, x, 1e-13, 100_000, &mut CgWork::default()));
            let mut coords = Vec::new();
            row_blocks(&st.cells, &st.pos[st.nd..], &mut coords);
            let mut h = Hierarchy::default();
            assert!(h.setup(a32, &coords, st.cells.block_dims()));
            let mut xt = x0.clone();
            let r =
                ppe::solve_multigrid(a32, b, &mut xt, 1e-6, 500, &mut CgWork::default(), &mut h);
            assert!(r.converged, "{r:?}");
            let scale = x64.iter().fold(0.0f64, |s, v| s.max(v.abs()));
            let diff = |x: &[f64], y: &[f64]| {
                x.iter()
                    .zip(y)
                    .fold(0.0f64, |s, (p, q)| s.max((p - q).abs()))
                    / scale
            };
            let (rounding, tolerance) = (diff(&x32, &x64), diff(&xt, &x64));
            let (res32, res64) = (
                relative_residual(a32, b, &xt),
                relative_residual(&a64, b, &xt),
            );
            eprintln!(
                "l0 {l0}: {} rows; exact f32 vs f64 {rounding:.2e}, 1e-6 solve vs f64 \
                 {tolerance:.2e}; its residual {res32:.3e} (f32 system), {res64:.3e} (f64)",
                b.len()
            );
            assert!(res32 <= 1e-6 && res64 <= 1.05e-6);
            assert!(rounding < 0.05 * tolerance, "{rounding} vs {tolerance}");
        }
    }

    /// On real systems of the default scene (about 2k and 8k particles, after 15 steps from
    /// rest), multigrid-PCG and Jacobi-PCG from the same warm start both reach the relative
    /// residual 1e-6 (recomputed here) and agree with a 1e-12 solution to the same degree.
    #[test]
    fn multigrid_and_jacobi_reach_the_same_pressure() {
        for l0 in [0.01, 0.005] {
            let (st, _) = prepared_after_release(l0, Preconditioner::Jacobi);
            let (a, b, x0) = (&st.mat, &st.rhs, st.x.clone());
            let resid = |x: &[f64]| {
                let mut q = vec![0.0; x.len()];
                let mut r2 = 0.0;
                let mut b2 = 0.0;
                for_rows(&a.off, &mut q, |i, cols, vals, o| {
                    *o = a.diag[i] * x[i]
                        - cols
                            .iter()
                            .zip(vals)
                            .map(|(&c, &v)| v as f64 * x[c as usize])
                            .sum::<f64>();
                });
                for (qi, bi) in q.iter().zip(b) {
                    r2 += (bi - qi) * (bi - qi);
                    b2 += bi * bi;
                }
                (r2 / b2).sqrt()
            };
            let mut xr = x0.clone();
            let rr = ppe::solve(a, b, &mut xr, 1e-12, 100_000, &mut CgWork::default());
            assert!(rr.converged);
            let mut xj = x0.clone();
            let rj = ppe::solve(a, b, &mut xj, 1e-6, 5000, &mut CgWork::default());
            let mut coords = Vec::new();
            row_blocks(&st.cells, &st.pos[st.nd..], &mut coords);
            let mut h = Hierarchy::default();
            assert!(h.setup(a, &coords, st.cells.block_dims()));
            let mut xm = x0.clone();
            let rm =
                ppe::solve_multigrid(a, b, &mut xm, 1e-6, 5000, &mut CgWork::default(), &mut h);
            assert!(rj.converged && rm.converged, "{rj:?} {rm:?}");
            let scale = xr.iter().fold(0.0f64, |s, v| s.max(v.abs()));
            let err = |x: &[f64]| {
                x.iter()
                    .zip(&xr)
                    .fold(0.0f64, |s, (p, q)| s.max((p - q).abs()))
            };
            let (ej, em) = (err(&xj) / scale, err(&xm) / scale);
            let (resj, resm) = (resid(&xj), resid(&xm));
            eprintln!(
                "l0 {l0}: {} rows; jacobi {} it, residual {resj:.2e}, error {ej:.2e}; multigrid \
                 {} it ({} levels), residual {resm:.2e}, error {em:.2e}",
                b.len(),
                rj.iterations,
                rm.iterations,
                h.levels()
            );
            assert!(resj <= 1.0e-6 && resm <= 1.0e-6);
            assert!(ej < 5e-6 && em < 5e-6);
            assert!(rm.iterations * 3 < rj.iterations);
        }
    }
}
