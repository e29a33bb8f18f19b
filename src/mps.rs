//! The `simulate` stage kernel: 2D MPS (Moving Particle Semi-implicit, Koshizuka & Oka 1996)
//! simulation of incompressible free-surface flow in a tank (docs/method.md §1).
//!
//! [`simulate`] turns a validated [`Scene`] into a [`Simulation`]: the static wall and dummy
//! particles once, then the fluid particles of every output frame. Each time step is the
//! standard semi-implicit MPS split (see [`solver`] for the equations and their sources):
//! explicit viscosity and gravity, collision of too-close particles, a pressure Poisson
//! equation solved by preconditioned CG with free-surface Dirichlet conditions, then the
//! pressure-gradient correction. The kernel is pure (no I/O, no globals) and deterministic:
//! the result is bit-identical for any rayon thread count.
//!
//! Submodules: [`scene`] (parameters), `setup` (initial lattice), `grid` (cell lists),
//! `kernel` (weight function, n0, λ), `ppe` (sparse system and CG), `amg` (its multigrid
//! preconditioner), [`solver`] (time stepping), [`export`] (CSV / VTK text for viewers).

mod amg;
pub mod export;
mod grid;
pub mod kernel;
mod ppe;
pub mod scene;
mod setup;
pub mod solver;

use serde::{Deserialize, Serialize};

pub use scene::{
    Block, Column, Perturb, Preconditioner, Scene, Solver, Source, StillWater, Tank, Wall,
};
pub use setup::{KIND_DUMMY, KIND_WALL};
pub use solver::Timings;

/// Result of one run: constants, the static boundary, and the fluid frames.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct Simulation {
    /// Particle spacing, m.
    pub l0: f64,
    /// Tank `[length, height]`, m, as simulated (rounded to whole multiples of l0).
    pub tank: [f64; 2],
    /// Lattice number density n0 at the density radius.
    pub n0_density: f64,
    /// Lattice number density n0 at the Laplacian radius.
    pub n0_laplacian: f64,
    /// The Laplacian's λ at its radius, m².
    pub lambda: f64,
    /// Wall and dummy particles (static), stored once.
    pub boundary: BoundaryParticles,
    /// Fluid particles of each output frame; frame k is at `k * duration / frames` s.
    pub frames: Vec<ParticleFrame>,
    /// Statistics of each output frame (of the steps since the previous frame).
    pub stats: Vec<FrameStats>,
    /// Fluid particles that left the tank during the run (removed from later frames).
    pub removed: u32,
}

/// Static boundary particles.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct BoundaryParticles {
    /// x, m.
    #[serde(with = "crate::codec::f32s")]
    pub x: Vec<f32>,
    /// y, m.
    #[serde(with = "crate::codec::f32s")]
    pub y: Vec<f32>,
    /// [`KIND_WALL`] (1, solves the PPE) or [`KIND_DUMMY`] (2, number density only).
    #[serde(with = "serde_bytes")]
    pub kind: Vec<u8>,
}

/// The fluid particles at one output time. Particles keep their relative order across frames
/// (their initial lattice order); removed particles are simply absent.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct ParticleFrame {
    /// Simulation time, s.
    pub time: f64,
    /// x, m.
    #[serde(with = "crate::codec::f32s")]
    pub x: Vec<f32>,
    /// y, m.
    #[serde(with = "crate::codec::f32s")]
    pub y: Vec<f32>,
    /// Velocity x, m/s.
    #[serde(with = "crate::codec::f32s")]
    pub vx: Vec<f32>,
    /// Velocity y, m/s.
    #[serde(with = "crate::codec::f32s")]
    pub vy: Vec<f32>,
    /// Pressure, Pa (gauge; 0 on the free surface).
    #[serde(with = "crate::codec::f32s")]
    pub p: Vec<f32>,
}

/// Solver statistics of one output frame, over the steps since the previous frame (frame 0:
/// no steps, zeros except the particle counts and speed).
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Default)]
pub struct FrameStats {
    /// Time steps taken.
    pub steps: u32,
    /// Smallest step, s.
    pub dt_min: f64,
    /// Largest step, s.
    pub dt_max: f64,
    /// Mean CG iterations per step.
    pub cg_iterations_mean: f64,
    /// Most CG iterations in one step.
    pub cg_iterations_max: u32,
    /// Fluid particles on the free surface (Dirichlet p = 0) at the frame.
    pub surface_particles: u32,
    /// Fluid particles at the frame.
    pub fluid_particles: u32,
    /// Largest fluid particle speed at the frame, m/s.
    pub max_speed: f64,
}

/// Why a run failed.
#[derive(thiserror::Error, Debug)]
pub enum MpsError {
    /// The scene did not validate.
    #[error("invalid scene parameter {0}")]
    Invalid(crate::params::Invalid),
    /// The particles blew up (non-finite values or unphysical speeds).
    #[error(
        "the simulation blew up at t = {time:.6} s (step {step}): {what}; lower solver.courant, \
         refine l0, or use solver.source = \"mixed\" and solver.collision_distance = 1 \
         (the defaults)"
    )]
    BlowUp {
        /// What was seen.
        what: String,
        /// Simulation time, s.
        time: f64,
        /// Step number (from 1).
        step: u64,
    },
    /// Preconditioned CG did not reach the tolerance.
    #[error(
        "the pressure solve did not converge at t = {time:.6} s (step {step}): relative residual \
         {residual:.3e} after {iterations} iterations; raise solver.cg_max_iterations, loosen \
         solver.cg_tolerance or lower solver.courant"
    )]
    NotConverged {
        /// Simulation time, s.
        time: f64,
        /// Step number (from 1).
        step: u64,
        /// Iterations done.
        iterations: u32,
        /// `|b − Ap| / |b|` reached.
        residual: f64,
    },
}

impl From<crate::params::Invalid> for MpsError {
    fn from(e: crate::params::Invalid) -> Self {
        MpsError::Invalid(e)
    }
}

/// Runs the scene; `progress(frames_done)` is called after each stored frame (with 1 after
/// frame 0, up to `frames + 1`).
pub fn simulate(scene: &Scene, progress: &(dyn Fn(usize) + Sync)) -> Result<Simulation, MpsError> {
    simulate_with_timings(scene, progress).map(|(s, _)| s)
}

/// [`simulate`], also returning wall-clock time per phase and work counters.
pub fn simulate_with_timings(
    scene: &Scene,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<(Simulation, Timings), MpsError> {
    scene.validate()?;
    solver::run(scene, progress)
}
