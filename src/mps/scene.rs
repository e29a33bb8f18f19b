//! The `simulate` stage's parameter table: the scene (tank, fluid, obstacles) and the solver
//! constants, with documented defaults and range validation.
//!
//! The TOML schema is a public contract. Every length is in metres, times in seconds. Only what
//! the scene declares is modelled: a rectangular open-top tank whose walls sit on the particle
//! lattice, fluid rectangles (the column at the left end, an optional still-water layer, extra
//! blocks) and optional solid polygons inside the tank (a slope, a step).

use serde::{Deserialize, Serialize};

use crate::params::{Invalid, check_range};

/// Upper bound on lattice sites inside the tank (`length * height / l0²`); keeps memory bounded.
pub const MAX_TANK_SITES: f64 = 8.0e6;

/// One 2D MPS simulation: tank, initial water and solver constants.
///
/// The default is a breaking wave: a 0.3 m wide, 0.4 m high column released at the left end of
/// a 1.6 m × 0.6 m tank onto a 0.05 m still-water layer, l0 = 0.01 m (about 1,800 fluid and
/// 1,150 wall/dummy particles). The depth ratio 0.05 / 0.4 = 0.125 lies in the range where a
/// dam break over a thin wet bed forms a steep bore that throws a forward jet onto the layer
/// ahead of it (Stansby, Chegini & Barnes 1998; Jánosi et al. 2004). In the run the jet
/// forms at about 0.2–0.3 s, 0.5–0.7 m from the left wall, and falls onto the layer; at this
/// resolution it reads as a plunging-to-spilling breaker rather than a clean barrel.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Scene {
    /// Particle spacing of the initial square lattice, m. Default 0.01, range [1e-4, 1].
    pub l0: f64,
    /// Gravitational acceleration, m/s², pointing down (−y). Default 9.81, range [0, 1000].
    pub gravity: f64,
    /// Fluid density, kg/m³. Default 1000, range [1, 1e5].
    pub density: f64,
    /// Kinematic viscosity, m²/s. Default 1e-6 (water), range [0, 0.1]; 0 switches it off.
    pub viscosity: f64,
    /// Simulated time, s. Default 2.0, range (0, 1000].
    pub duration: f64,
    /// Number of output intervals: the run stores `frames + 1` frames at the exact times
    /// `k * duration / frames`, k = 0..=frames (frame 0 is the initial state). Default 120,
    /// range [1, 100000].
    pub frames: u32,
    /// The tank.
    pub tank: Tank,
    /// The water column at the left end of the tank (x from 0).
    pub column: Column,
    /// A still-water layer over the whole tank floor (0 deep = dry bed).
    pub still_water: StillWater,
    /// Extra fluid rectangles (default none).
    pub blocks: Vec<Block>,
    /// Solid polygons inside the tank (default none), e.g. a slope or a step.
    pub walls: Vec<Wall>,
    /// Solver constants.
    pub solver: Solver,
    /// A seeded perturbation of the initial fluid positions (default none), for ensembles
    /// that measure how far the chaotic breaking carries a tiny difference. Left out of the
    /// parameters' canonical form when absent, so scenes without it keep their keys.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub perturb: Option<Perturb>,
}

/// Moves every fluid particle of the initial lattice by an offset drawn uniformly from
/// `[-amplitude, amplitude] × l0` in x and in y, from a generator seeded by `seed` and the
/// particle's index: the same scene and seed give the same particles on every machine.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Perturb {
    /// Largest offset, in l0 (required); range (0, 0.1].
    pub amplitude: f64,
    /// Seed of the offsets (required), any whole number from 0 to 2^63.
    pub seed: u64,
}

impl Default for Scene {
    fn default() -> Self {
        Scene {
            l0: 0.01,
            gravity: 9.81,
            density: 1000.0,
            viscosity: 1e-6,
            duration: 2.0,
            frames: 120,
            tank: Tank::default(),
            column: Column::default(),
            still_water: StillWater::default(),
            blocks: Vec::new(),
            walls: Vec::new(),
            solver: Solver::default(),
            perturb: None,
        }
    }
}

/// The open-top rectangular tank `[0, length] × [0, height]`.
///
/// Both sizes are rounded to whole multiples of `l0` (the walls sit on the particle lattice);
/// [`crate::mps::Simulation::tank`] holds the rounded values. Fluid particles that leave the
/// tank (through a wall or above its rim) are removed and counted.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Tank {
    /// Inner length along x, m. Default 1.6, range [4 l0, 1000].
    pub length: f64,
    /// Wall height, m. Default 0.6, range [4 l0, 1000].
    pub height: f64,
}

impl Default for Tank {
    fn default() -> Self {
        Tank {
            length: 1.6,
            height: 0.6,
        }
    }
}

/// The water column `[0, width) × [0, height)` at the left wall. A particle is fluid when its
/// lattice site's centre lies inside.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Column {
    /// Width, m. Default 0.3, range [0, tank.length].
    pub width: f64,
    /// Height, m. Default 0.4, range [0, tank.height]. This is the database axis of
    /// docs/method.md §1.
    pub height: f64,
}

impl Default for Column {
    fn default() -> Self {
        Column {
            width: 0.3,
            height: 0.4,
        }
    }
}

/// Still water `[0, tank.length) × [0, depth)` in front of (and under) the column.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct StillWater {
    /// Depth, m. Default 0.05, range [0, tank.height]; 0 gives a dry bed.
    pub depth: f64,
}

impl Default for StillWater {
    fn default() -> Self {
        StillWater { depth: 0.05 }
    }
}

/// An extra fluid rectangle `[x0, x1) × [y0, y1)` (no default: all four are required).
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Block {
    /// Left edge, m, in [0, tank.length).
    pub x0: f64,
    /// Right edge, m, in (x0, tank.length].
    pub x1: f64,
    /// Bottom edge, m, in [0, tank.height).
    pub y0: f64,
    /// Top edge, m, in (y0, tank.height].
    pub y1: f64,
}

/// A solid obstacle: the closed polygon through `points` (the last point joins the first),
/// filled with wall and dummy particles on the lattice (a site is solid when its centre is
/// inside, even-odd rule). Make it at least 2 l0 thick. Example, a 1:4 slope ending at the
/// right wall of the default tank: `points = [[0.8, 0.0], [1.6, 0.0], [1.6, 0.2]]`.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    /// Polygon vertices `[x, y]`, m, inside the tank; at least 3.
    pub points: Vec<[f64; 2]>,
}

/// Source term of the pressure Poisson equation.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// Koshizuka & Oka (1996): `∇²p = −γ (ρ/Δt²)(n* − n0)/n0` at the predicted positions.
    Standard,
    /// Tanaka & Masunaga (2010): `∇²p = (ρ/Δt) ∇·u* − γ (ρ/Δt²)(nᵏ − n0)/n0`, velocity
    /// divergence plus a weak density correction; much smoother pressure.
    Mixed,
    /// Khayyer & Gotoh (2009) higher-order source: `∇²p = −(ρ/(n0 Δt)) Dn*/Dt`, the
    /// number density's time derivative taken analytically from the kernel,
    /// `Dn_i/Dt = −Σ_j re (r_ij · u_ij)/|r_ij|³` (r_ij = r_j − r_i, u_ij = u_j − u_i, from
    /// dw/dr = −re/r²), plus the same weak density term `− γ (ρ/Δt²)(nᵏ − n0)/n0` as `mixed`
    /// (γ = 0 gives Khayyer & Gotoh's source alone, whose volume error then accumulates).
    HigherOrder,
}

/// Preconditioner of the pressure solve's conjugate gradient.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Preconditioner {
    /// Diagonal (Jacobi): cheapest per iteration, iterations grow as 1/l0 (√N).
    Jacobi,
    /// One aggregation-multigrid V-cycle per iteration (cell-list aggregates, Galerkin
    /// coarse systems, damped Jacobi smoothing, a direct coarsest solve): iterations about
    /// independent of N. Systems under a few hundred unknowns use Jacobi.
    Multigrid,
}

/// Solver constants (Koshizuka & Oka 1996 and the stabilisations named per field).
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Solver {
    /// Courant number `Δt · max(max|u|, sqrt(2 g H)) / l0`, H the top of the initial fluid.
    /// Default 0.2, range [0.01, 0.5]. The step is also limited by `0.2 l0² / ν` (viscous)
    /// and each output interval is split into equal steps no longer than that limit (an
    /// uneven step before a frame would put a pressure spike into the stored frame). Shorter
    /// steps change the flow little, because collisions act at a rate (see
    /// `collision_distance`; docs/validation.md, "The time step and the collisions").
    pub courant: f64,
    /// Radius for number density and pressure gradient, in l0. Default 2.1, range [1.5, 4].
    /// The neighbour lists reach the larger of `re_laplacian` and `re_density + 1`.
    pub re_density: f64,
    /// Radius for the Laplacian (pressure and viscosity), in l0. Default 3.1, range [1.5, 5].
    pub re_laplacian: f64,
    /// Free-surface threshold: a particle can be on the surface when `n* < beta · n0`.
    /// Default 0.97, range [0.5, 0.999].
    pub beta: f64,
    /// Second surface test (both must agree with the density test, either suffices): the
    /// particle has fewer than `surface_neighbours` × the lattice neighbour count inside
    /// `re_density`. Default 0.85, range [0, 1].
    pub surface_neighbours: f64,
    /// Second surface test, other half: `|Σ_j w_ij (r_j − r_i)/|r_ij||` is at least this
    /// fraction of its value for a particle on a flat lattice surface (the neighbourhood is
    /// lopsided). Default 0.2, range [0, 1]. A particle is on the free surface (Dirichlet
    /// p = 0) when the density test holds and one of these two holds.
    pub surface_asymmetry: f64,
    /// PPE source term. Default `"mixed"`: a tank at rest keeps its figures when the step is
    /// halved, while under `"standard"`, whose density term γ (ρ/Δt²)(n* − n0)/n0 pushes
    /// harder the shorter the step, it moves more. `"higher_order"` (Khayyer & Gotoh 2009)
    /// holds the tank about as well as `"mixed"` (docs/validation.md, "The solver's
    /// defaults").
    pub source: Source,
    /// Relaxation γ of the density term. Default depends on `source`: 0.2 for `standard`
    /// (the raw number-density source over-corrects: for w = re/r − 1 at re = 2.1 a uniform
    /// strain changes n by 1.4× the volume change, and γ = 1 overshoots the projection by
    /// about 2× in the hydrostatic test), 0.05 for `mixed` and `higher_order`. Range (0, 1]
    /// for `standard` (its only term), [0, 1] for the others.
    pub relaxation: Option<f64>,
    /// Artificial compressibility α, Pa⁻¹, added as `α ρ/Δt²` on the PPE diagonal (Ikari et
    /// al.; keeps the matrix positive definite). Default 1e-9, range [0, 1e-6].
    pub compressibility: f64,
    /// Relative residual `|b − Ap| / |b|` at which preconditioned CG stops. Default 1e-6,
    /// range [1e-12, 1e-2].
    pub cg_tolerance: f64,
    /// CG iteration limit per step; exceeding it is an error. Default 5000, range [10, 1e7].
    pub cg_max_iterations: u32,
    /// CG preconditioner: `"jacobi"` or `"multigrid"`. Default `"multigrid"`. Both stop at
    /// the same relative residual `cg_tolerance`, so they give the same pressure within it.
    /// With Jacobi the CG iterations a step grow as √N; with multigrid they stay about 20 at
    /// every size (docs/performance.md, "MPS throughput").
    pub preconditioner: Preconditioner,
    /// Particles closer than this (in l0) and approaching collide (Koshizuka et al. 1998
    /// style inelastic collision: the approaching normal relative velocity is removed,
    /// shared equally by two fluid particles, all of it taken by the fluid particle against a
    /// wall or dummy). Default 1.0, range [0, 1]; 0 switches collisions off. At 1.0 no pair
    /// keeps closing in below the lattice spacing, which stops the slow collapse of the
    /// square lattice towards a denser packing that otherwise sets a tank at rest moving
    /// (docs/validation.md, "The solver's defaults"). Collisions act at a rate: a step of Δt
    /// removes `min(1, Δt / τ)` of a full collision, τ = 0.2 l0 / √(2 g H), so steps shorter
    /// than the default one do not collide more (see `solver.courant`); longer ones collide
    /// fully once a step.
    pub collision_distance: f64,
    /// Restitution coefficient of that collision. Default 0.2, range [0, 1].
    pub collision_restitution: f64,
    /// Wall particle layers that solve the PPE. Default 1, range [1, 4]. Dummy layers behind
    /// them (number density only) are added automatically: `ceil(max radius) − 1` of them.
    pub wall_layers: u32,
    /// Blow-up threshold: the run fails when a particle is faster than this multiple of
    /// `sqrt(2 g H)`, H the top of the initial fluid. Default 8, range [1.5, 1000].
    pub max_speed_factor: f64,
    /// Multiply the pressure gradient by the inverse corrective matrix of each particle's
    /// neighbourhood (Khayyer & Gotoh 2011), so a linear pressure field has the exact
    /// gradient even at the free surface and along walls. Default true; false gives the
    /// plain Koshizuka & Oka gradient, which holds a flat surface row with only about half
    /// of ρ g, so a tank at rest drifts more (docs/validation.md, "The solver's defaults").
    pub gradient_correction: bool,
}

impl Default for Solver {
    fn default() -> Self {
        Solver {
            courant: 0.2,
            re_density: 2.1,
            re_laplacian: 3.1,
            beta: 0.97,
            surface_neighbours: 0.85,
            surface_asymmetry: 0.2,
            source: Source::Mixed,
            relaxation: None,
            compressibility: 1e-9,
            cg_tolerance: 1e-6,
            cg_max_iterations: 5000,
            preconditioner: Preconditioner::Multigrid,
            collision_distance: 1.0,
            collision_restitution: 0.2,
            wall_layers: 1,
            max_speed_factor: 8.0,
            gradient_correction: true,
        }
    }
}

impl Solver {
    /// The relaxation γ in effect (the explicit value or the source's default).
    pub fn relaxation_value(&self) -> f64 {
        self.relaxation.unwrap_or(match self.source {
            Source::Standard => 0.2,
            Source::Mixed | Source::HigherOrder => 0.05,
        })
    }

    /// Dummy layers needed behind the walls: every particle inside the largest radius of a
    /// wall or near-wall fluid particle must exist, that is `ceil(re_max) − 1` lattice rows.
    pub fn dummy_layers(&self) -> u32 {
        let re = self.re_density.max(self.re_laplacian);
        (re.ceil() as u32).saturating_sub(1).max(1)
    }
}

impl Scene {
    /// Number of fluid particles the scene starts with: the fluid sites of its lattice.
    pub fn fluid_particles(&self) -> usize {
        super::setup::fluid_count(self)
    }

    /// The tank as simulated (length, height), m: each side a whole number of l0, at least 4
    /// ([`crate::mps::Simulation::tank`]).
    pub fn lattice_tank(&self) -> [f64; 2] {
        let (nx, ny) = super::setup::tank_cells(self);
        [nx as f64 * self.l0, ny as f64 * self.l0]
    }

    /// The water column as released on the lattice (width, height), m: what a run measures
    /// from its first frame's particles.
    pub fn released_column(&self) -> [f64; 2] {
        super::setup::released_column(self)
    }

    /// Checks every value's range and the scene's consistency (fluid inside the tank, at least
    /// one fluid particle, bounded particle count). Key paths are relative to the stage table.
    pub fn validate(&self) -> Result<(), Invalid> {
        check_range("l0", self.l0, 1e-4, 1.0)?;
        check_range("gravity", self.gravity, 0.0, 1000.0)?;
        check_range("density", self.density, 1.0, 1e5)?;
        check_range("viscosity", self.viscosity, 0.0, 0.1)?;
        check_range("duration", self.duration, 0.0, 1000.0)?;
        if self.duration <= 0.0 {
            return Err(Invalid::new("duration", "must be > 0"));
        }
        if !(1..=100_000).contains(&self.frames) {
            return Err(Invalid::new(
                "frames",
                format!("must be an integer in [1, 100000], got {}", self.frames),
            ));
        }
        let l0 = self.l0;
        check_range("tank.length", self.tank.length, 4.0 * l0, 1000.0)?;
        check_range("tank.height", self.tank.height, 4.0 * l0, 1000.0)?;
        let (len, hei) = (self.tank.length, self.tank.height);
        if (len / l0) * (hei / l0) > MAX_TANK_SITES {
            return Err(Invalid::new(
                "l0",
                format!(
                    "the tank holds {:.0} lattice sites, more than {MAX_TANK_SITES:.0}: \
                     increase l0 or shrink the tank",
                    (len / l0) * (hei / l0)
                ),
            ));
        }
        check_range("column.width", self.column.width, 0.0, len)?;
        check_range("column.height", self.column.height, 0.0, hei)?;
        check_range("still_water.depth", self.still_water.depth, 0.0, hei)?;
        for (k, b) in self.blocks.iter().enumerate() {
            let p = |f: &str| format!("blocks[{k}].{f}");
            check_range(&p("x0"), b.x0, 0.0, len)?;
            check_range(&p("x1"), b.x1, 0.0, len)?;
            check_range(&p("y0"), b.y0, 0.0, hei)?;
            check_range(&p("y1"), b.y1, 0.0, hei)?;
            if b.x1 <= b.x0 {
                return Err(Invalid::new(p("x1"), "must be greater than x0"));
            }
            if b.y1 <= b.y0 {
                return Err(Invalid::new(p("y1"), "must be greater than y0"));
            }
        }
        for (k, w) in self.walls.iter().enumerate() {
            if w.points.len() < 3 {
                return Err(Invalid::new(
                    format!("walls[{k}].points"),
                    "needs at least 3 points [x, y] forming a closed polygon",
                ));
            }
            for (q, pt) in w.points.iter().enumerate() {
                check_range(&format!("walls[{k}].points[{q}][0]"), pt[0], 0.0, len)?;
                check_range(&format!("walls[{k}].points[{q}][1]"), pt[1], 0.0, hei)?;
            }
        }
        let s = &self.solver;
        check_range("solver.courant", s.courant, 0.01, 0.5)?;
        check_range("solver.re_density", s.re_density, 1.5, 4.0)?;
        check_range("solver.re_laplacian", s.re_laplacian, 1.5, 5.0)?;
        check_range("solver.beta", s.beta, 0.5, 0.999)?;
        check_range("solver.surface_neighbours", s.surface_neighbours, 0.0, 1.0)?;
        check_range("solver.surface_asymmetry", s.surface_asymmetry, 0.0, 1.0)?;
        if let Some(g) = s.relaxation {
            check_range("solver.relaxation", g, 0.0, 1.0)?;
            if g <= 0.0 && s.source == Source::Standard {
                return Err(Invalid::new(
                    "solver.relaxation",
                    "must be in (0, 1] with source = \"standard\" (its only term)",
                ));
            }
        }
        check_range("solver.compressibility", s.compressibility, 0.0, 1e-6)?;
        check_range("solver.cg_tolerance", s.cg_tolerance, 1e-12, 1e-2)?;
        if !(10..=10_000_000).contains(&s.cg_max_iterations) {
            return Err(Invalid::new(
                "solver.cg_max_iterations",
                format!(
                    "must be an integer in [10, 10000000], got {}",
                    s.cg_max_iterations
                ),
            ));
        }
        check_range("solver.collision_distance", s.collision_distance, 0.0, 1.0)?;
        check_range(
            "solver.collision_restitution",
            s.collision_restitution,
            0.0,
            1.0,
        )?;
        if !(1..=4).contains(&s.wall_layers) {
            return Err(Invalid::new(
                "solver.wall_layers",
                format!("must be an integer in [1, 4], got {}", s.wall_layers),
            ));
        }
        check_range("solver.max_speed_factor", s.max_speed_factor, 1.5, 1000.0)?;
        if let Some(p) = &self.perturb {
            check_range("perturb.amplitude", p.amplitude, 0.0, 0.1)?;
            if p.amplitude <= 0.0 {
                return Err(Invalid::new(
                    "perturb.amplitude",
                    "must be > 0 (leave `perturb` out for the unperturbed lattice)",
                ));
            }
            if p.seed > i64::MAX as u64 {
                return Err(Invalid::new("perturb.seed", "must be at most 2^63 - 1"));
            }
        }
        // The fluid count needs the lattice (obstacles may cover fluid), so it is checked
        // where the particles are generated; a cheap necessary condition here.
        let any_fluid = (self.column.width > 0.0 && self.column.height > 0.0)
            || self.still_water.depth > 0.0
            || !self.blocks.is_empty();
        if !any_fluid {
            return Err(Invalid::new(
                "column",
                "the scene holds no fluid: give column, still_water or blocks a positive size",
            ));
        }
        if super::setup::fluid_count(self) == 0 {
            return Err(Invalid::new(
                "column",
                "no fluid particle fits: the fluid regions are thinner than l0 or inside walls; \
                 make them at least l0 wide and high",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn invalid_path(s: &Scene) -> String {
        s.validate().expect_err("scene should be invalid").path
    }

    #[test]
    fn default_is_valid_and_toml_roundtrips() {
        let s = Scene::default();
        s.validate().unwrap();
        let text = toml::to_string(&s).unwrap();
        let back: Scene = toml::from_str(&text).unwrap();
        assert_eq!(back, s);
        let partial: Scene = toml::from_str("l0 = 0.02\n[column]\nheight = 0.3\n").unwrap();
        assert_eq!(partial.column.width, 0.3);
        assert_eq!(partial.column.height, 0.3);
        assert!(toml::from_str::<Scene>("l00 = 1").is_err());
        let src: Scene = toml::from_str("[solver]\nsource = \"standard\"\n").unwrap();
        assert_eq!(src.solver.source, Source::Standard);
        assert_eq!(src.solver.relaxation_value(), 0.2);
        let src: Scene = toml::from_str("[solver]\nsource = \"higher_order\"\n").unwrap();
        assert_eq!(src.solver.source, Source::HigherOrder);
        assert_eq!(src.solver.relaxation_value(), 0.05);
        let pc: Scene = toml::from_str("[solver]\npreconditioner = \"jacobi\"\n").unwrap();
        assert_eq!(pc.solver.preconditioner, Preconditioner::Jacobi);
        let err = toml::from_str::<Scene>("[solver]\npreconditioner = \"ilu\"\n").unwrap_err();
        assert!(err.to_string().contains("multigrid"), "{err}");
    }

    #[test]
    fn validation_names_the_key() {
        let mut s = Scene::default();
        s.column.height = 0.7;
        assert_eq!(invalid_path(&s), "column.height");
        let s = Scene {
            frames: 0,
            ..Scene::default()
        };
        assert_eq!(invalid_path(&s), "frames");
        let mut s = Scene::default();
        s.solver.courant = 0.9;
        assert_eq!(invalid_path(&s), "solver.courant");
        let mut s = Scene::default();
        s.blocks.push(Block {
            x0: 0.5,
            x1: 0.4,
            y0: 0.0,
            y1: 0.1,
        });
        assert_eq!(invalid_path(&s), "blocks[0].x1");
        let mut s = Scene::default();
        s.walls.push(Wall {
            points: vec![[0.0, 0.0], [1.0, 0.0]],
        });
        assert_eq!(invalid_path(&s), "walls[0].points");
        let s = Scene {
            l0: 1e-4,
            ..Scene::default()
        };
        assert_eq!(invalid_path(&s), "l0");
        let mut s = Scene::default();
        s.column.width = 0.0;
        s.still_water.depth = 0.0;
        assert_eq!(invalid_path(&s), "column");
        let mut s = Scene::default();
        s.column.width = 0.004;
        s.still_water.depth = 0.0;
        assert_eq!(invalid_path(&s), "column");
        let s = Scene {
            viscosity: f64::NAN,
            ..Scene::default()
        };
        assert_eq!(invalid_path(&s), "viscosity");
        let mut s = Scene::default();
        s.solver.relaxation = Some(0.0);
        s.validate().unwrap();
        s.solver.source = Source::Standard;
        assert_eq!(invalid_path(&s), "solver.relaxation");
    }

    #[test]
    fn dummy_layers_follow_the_radius() {
        let mut s = Solver::default();
        assert_eq!(s.dummy_layers(), 3);
        s.re_laplacian = 3.0;
        assert_eq!(s.dummy_layers(), 2);
        s.re_laplacian = 2.1;
        s.re_density = 2.1;
        assert_eq!(s.dummy_layers(), 2);
    }
}
