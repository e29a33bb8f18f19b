//! `simulate`: one 2D MPS member of the database (docs/method.md §1), via [`crate::mps`].

use std::sync::Arc;

use super::facts::{MemoryNeed, SceneFacts};
use super::{
    Artifact, Conflict, Ctx, Exporter, Facts, Kind, Output, Params, PlanCtx, Port, StageError,
    typed,
};
use crate::mps::{self, Scene};
use crate::params::Invalid;

/// A lower bound on the solver's working memory per particle (the smallest figure in
/// docs/performance.md, "MPS throughput", is 413 bytes).
const SOLVER_BYTES_PER_PARTICLE: f64 = 350.0;

/// The `simulate` kind.
pub struct Simulate;

impl Kind for Simulate {
    fn name(&self) -> &'static str {
        "simulate"
    }
    fn version(&self) -> u32 {
        // 2: the time step no longer depends on the run's duration (runs shorter than
        // about 0.15 s changed).
        // 3: the pressure solve's default preconditioner is multigrid (same tolerance, the
        // frames differ within it).
        // 4: PPE couplings stored in f32 (the frames differ within the tolerance).
        // 5: collisions act at a rate, not once per step (runs whose steps are shorter
        // than the default Courant step collide less).
        // 6: sums over neighbours and matrix rows taken in another order (neighbour lists
        // split at the number density's radius, half-radius cells, four partial sums in the
        // matrix product); the frames differ at rounding level. Also: with `re_density`
        // above `re_laplacian − 1`, the lists now reach the number density's radius.
        6
    }
    fn ports(&self) -> &'static [Port] {
        &[]
    }
    fn check(&self, params: &toml::Value) -> Result<Params, Invalid> {
        typed::<Scene>(params, |s| s.validate())
    }
    /// The scene downstream kinds check against: tank, spacing, frames, gravity, column.
    fn facts(
        &self,
        ctx: &PlanCtx,
        params: &Params,
        _inputs: &[Vec<&Facts>],
    ) -> Result<Facts, Conflict> {
        let Ok(scene) = params.get::<Scene>() else {
            return Ok(Facts::default());
        };
        // The output holds every stored frame of the fluid: x, y, vx, vy and p in f32; while
        // it runs, the solver holds its own state besides (413–660 bytes a particle from 2k to
        // 1M particles, docs/performance.md "MPS throughput"; wall particles not counted here).
        let (fluid, frames) = (scene.fluid_particles(), scene.frames as usize + 1);
        let (stored, working) = (
            (fluid * frames) as f64 * 20.0,
            fluid as f64 * SOLVER_BYTES_PER_PARTICLE,
        );
        let need = MemoryNeed {
            bytes: stored + working,
            path: if stored >= working { "frames" } else { "l0" }.into(),
            what: format!(
                "the {frames} stored frames of {fluid} fluid particles (20 bytes each a frame) \
                 and the solver's state (at least {SOLVER_BYTES_PER_PARTICLE} bytes a particle)"
            ),
            advice: "store fewer frames, or use a larger l0 or less water".into(),
            upstream: vec![],
        };
        Ok(Facts {
            scene: Some(scene_facts(ctx, scene)),
            memory: Some(need),
            ..Facts::default()
        })
    }
    fn run(
        &self,
        ctx: &Ctx,
        params: &Params,
        _inputs: &[Vec<Arc<Output>>],
    ) -> Result<Output, StageError> {
        let scene: &Scene = params.get()?;
        let total = scene.frames as u64;
        let sim = mps::simulate(scene, &|done| (ctx.progress)(done as u64, total))
            .map_err(|e| StageError(format!("simulation failed: {e}")))?;
        Ok(Output::Simulation(Box::new(sim)))
    }
    fn artifacts(
        &self,
        ctx: &Ctx,
        _params: &Params,
        output: &Output,
    ) -> Result<Vec<Artifact>, StageError> {
        let sim = output.simulation()?;
        let png = crate::render::figures::simulation_preview(sim, &ctx.node.id);
        Ok(vec![Artifact::new(
            member_dir(ctx).join("particles.png"),
            png,
        )])
    }
    fn exporters(&self) -> &'static [Exporter] {
        &[
            Exporter {
                format: "csv",
                write: particles_csv,
            },
            Exporter {
                format: "vtk",
                write: particles_vtk,
            },
        ]
    }
}

/// `wavedb export … --format csv`: a CSV per frame and an index.
fn particles_csv(output: &Output) -> Result<Vec<Artifact>, StageError> {
    let sim = output.simulation()?;
    let mut out = Vec::new();
    for f in 0..sim.frames.len() {
        out.push(Artifact::new(
            format!("frame_{f:04}.csv"),
            mps::export::frame_csv(sim, f),
        ));
    }
    out.push(Artifact::new("index.csv", mps::export::index_csv(sim)));
    Ok(out)
}

/// `wavedb export … --format vtk`: a `.vtu` per frame and the `.pvd` collection.
fn particles_vtk(output: &Output) -> Result<Vec<Artifact>, StageError> {
    let sim = output.simulation()?;
    let mut out = Vec::new();
    let mut entries = Vec::new();
    for (f, fr) in sim.frames.iter().enumerate() {
        let name = format!("frame_{f:04}.vtu");
        out.push(Artifact::new(name.clone(), mps::export::frame_vtu(sim, f)));
        entries.push((fr.time, name));
    }
    out.push(Artifact::new("particles.pvd", mps::export::pvd(&entries)));
    Ok(out)
}

/// The plan-time facts of a scene. The tank and the column are the lattice's, as the solver
/// builds them, so grids derived from them are the ones the `grid` stage will build and the
/// column is the one a run measures (test `scene_facts_match_the_simulation`).
fn scene_facts(ctx: &PlanCtx, s: &Scene) -> SceneFacts {
    SceneFacts {
        node: ctx.node.id.clone(),
        stage: ctx.node.stage.clone(),
        l0: s.l0,
        tank: s.lattice_tank(),
        duration: s.duration,
        frames: s.frames as usize + 1,
        gravity: s.gravity,
        column: s.released_column(),
        still_depth: s.still_water.depth,
    }
}

/// `members/<member axes>` (or `members/<stage>` for an unswept member).
pub(super) fn member_dir(ctx: &Ctx) -> std::path::PathBuf {
    let m = if ctx.node.member.is_empty() {
        crate::node::sanitize(&ctx.node.stage)
    } else {
        ctx.node.member.clone()
    };
    let mut p = std::path::PathBuf::from("members").join(m);
    if ctx.node.variant != "default" {
        p = p.join(&ctx.node.variant);
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::NodeMeta;

    /// The facts' tank and frame count are what a run yields, for tanks that are and are not
    /// whole multiples of l0.
    #[test]
    fn scene_facts_match_the_simulation() {
        let meta = NodeMeta {
            id: "simulate".into(),
            stage: "simulate".into(),
            coords: vec![],
            sweeps: vec![],
            variant: "default".into(),
            member: String::new(),
        };
        let ctx = PlanCtx {
            node: &meta,
            inputs: vec![],
        };
        for (len, hei, l0, w, h) in [
            (0.3, 0.12, 0.02, 0.06, 0.06_f64),
            (0.307, 0.113, 0.02, 0.07, 0.05),
            (0.13, 0.125, 0.03, 0.059, 0.2),
        ] {
            let mut s = Scene {
                l0,
                duration: 0.004,
                frames: 2,
                ..Scene::default()
            };
            s.tank.length = len;
            s.tank.height = hei;
            s.column.width = w;
            s.column.height = h.min(hei);
            s.still_water.depth = 0.0;
            s.validate().unwrap();
            let sim = mps::simulate(&s, &|_| {}).unwrap();
            let f = scene_facts(&ctx, &s);
            assert_eq!(f.tank, sim.tank, "tank {len} × {hei} at l0 {l0}");
            // The released column: the first frame's extent, half a spacing past the
            // outermost particles.
            let f0 = &sim.frames[0];
            let extent = |v: &[f32]| v.iter().copied().fold(f32::MIN, f32::max) as f64 + l0 / 2.0;
            let measured = [extent(&f0.x), extent(&f0.y)];
            for k in 0..2 {
                assert!(
                    (f.column[k] - measured[k]).abs() < 1e-6,
                    "column {w} × {h} at l0 {l0}: facts {:?}, particles {measured:?}",
                    f.column
                );
            }
            assert_eq!(f.frames, sim.frames.len());
            assert_eq!(f.source("tank").key, "stages.simulate.tank");
        }
    }
}
