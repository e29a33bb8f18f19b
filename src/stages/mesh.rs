//! `mesh`: interpolation between slices and marching cubes per frame (METHOD.md §5), via
//! [`crate::mesh`].

use std::sync::Arc;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{
    Artifact, Ctx, Kind, Output, Port, PortMode, StageError, params_of, typed, wrong_input,
};
use crate::field::Fields;
use crate::mesh::{self, Mesh, MeshFormat, MeshParams, SliceStack};
use crate::params::Invalid;
use crate::selection::{self, Selection};

/// Output of `mesh`: one mesh per selected output frame.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MeshSequence {
    /// Output frame indices.
    pub frames: Vec<usize>,
    /// Their times (s).
    pub times: Vec<f64>,
    /// One mesh per frame.
    pub meshes: Vec<Mesh>,
    /// Scene box (min, max): x travel, y up, z lateral.
    pub bounds: ([f64; 3], [f64; 3]),
}

/// The `mesh` kind.
pub struct MeshKind;

impl Kind for MeshKind {
    fn name(&self) -> &'static str {
        "mesh"
    }
    fn version(&self) -> u32 {
        1
    }
    fn ports(&self) -> &'static [Port] {
        &[
            Port {
                name: "selection",
                kinds: &["select"],
                mode: PortMode::Map,
            },
            Port {
                name: "distance fields",
                kinds: &["sdf"],
                mode: PortMode::Gather,
            },
        ]
    }
    fn check(&self, params: &toml::Value) -> Result<serde_json::Value, Invalid> {
        typed::<MeshParams>(params, |p| p.validate())
    }
    fn run(
        &self,
        ctx: &Ctx,
        params: &serde_json::Value,
        inputs: &[Vec<Arc<Output>>],
    ) -> Result<Output, StageError> {
        let p: MeshParams = params_of(params)?;
        let Output::Selection(sel) = &*inputs[0][0] else {
            return Err(wrong_input("mesh"));
        };
        let mut sdfs: Vec<&Fields> = Vec::new();
        for o in &inputs[1] {
            let Output::Sdf(f) = &**o else {
                return Err(wrong_input("mesh"));
            };
            sdfs.push(f);
        }
        let seq = mesh_sequence(&p, sel, &sdfs, ctx.progress)?;
        Ok(Output::Meshes(Box::new(seq)))
    }
    /// File format and POV-Ray files come from the parameters, not the output: changing them
    /// reruns this node but yields the same output bytes, so `render` downstream stays cached
    /// (early cutoff; the engine test `file_format_change_stops_at_mesh` relies on it).
    fn artifacts(
        &self,
        ctx: &Ctx,
        params: &serde_json::Value,
        output: &Output,
    ) -> Result<Vec<Artifact>, StageError> {
        let Output::Meshes(seq) = output else {
            return Err(wrong_input("mesh"));
        };
        let p: MeshParams = params_of(params)?;
        let dir = std::path::PathBuf::from(&ctx.node.variant).join("meshes");
        let mut out = Vec::new();
        let mut entries = Vec::new();
        let mut includes = Vec::new();
        for ((&f, &t), m) in seq.frames.iter().zip(&seq.times).zip(&seq.meshes) {
            let name = match p.format {
                MeshFormat::Ply => {
                    let n = format!("frame_{f:04}.ply");
                    out.push(Artifact::new(dir.join(&n), mesh::ply::write_binary(m)));
                    n
                }
                MeshFormat::Obj => {
                    let n = format!("frame_{f:04}.obj");
                    out.push(Artifact::new(dir.join(&n), mesh::obj::write(m)));
                    n
                }
            };
            entries.push((t, name));
            if p.povray {
                let inc = format!("frame_{f:04}.inc");
                out.push(Artifact::new(
                    dir.join("povray").join(&inc),
                    mesh::pov::mesh2(m, mesh::pov::WATER),
                ));
                includes.push(inc);
            }
        }
        out.push(Artifact::new(
            dir.join("meshes.pvd"),
            crate::mps::export::pvd(&entries),
        ));
        if p.povray {
            out.push(Artifact::new(
                dir.join("povray").join("scene.pov"),
                mesh::pov::scene(
                    &includes,
                    &mesh::pov::PovScene::framing(
                        seq.bounds.0.map(|v| v as f32),
                        seq.bounds.1.map(|v| v as f32),
                    ),
                ),
            ));
        }
        Ok(out)
    }
}

/// Meshes every selected frame: the slices' distance fields (each member at its time shift)
/// stacked along z and triangulated.
pub fn mesh_sequence(
    p: &MeshParams,
    sel: &Selection,
    sdfs: &[&Fields],
    progress: &(dyn Fn(u64, u64) + Sync),
) -> Result<MeshSequence, StageError> {
    let first = sdfs
        .first()
        .ok_or_else(|| StageError("no distance fields reached `mesh`".into()))?;
    let grid = first.grid;
    let times = first.times.clone();
    for (i, s) in sdfs.iter().enumerate() {
        if s.grid != grid || s.times.len() != times.len() {
            return Err(StageError(format!(
                "distance field of member {i} is on another grid or frame count"
            )));
        }
    }
    for s in &sel.slices {
        if s.member >= sdfs.len() {
            return Err(StageError(format!(
                "the selection names member {} but only {} exist",
                s.member,
                sdfs.len()
            )));
        }
    }
    let frames = p
        .frames
        .indices(times.len())
        .map_err(|e| StageError(e.to_string()))?;
    let z: Vec<f64> = sel.slices.iter().map(|s| s.z).collect();
    let done = std::sync::atomic::AtomicU64::new(0);
    let total = frames.len() as u64;
    let meshes: Vec<Mesh> = frames
        .par_iter()
        .map(|&f| {
            let t = times[f];
            let slices: Vec<&[f32]> = sel
                .slices
                .iter()
                .map(|s| sdfs[s.member].frame(selection::member_time(&times, t, s.shift)))
                .collect();
            let stack = SliceStack {
                grid,
                z: &z,
                slices,
                z_cells: p.z_cells,
            };
            let m = mesh::extract(&stack, p.close);
            let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(d, total);
            m
        })
        .collect();
    let zmin = z.first().copied().unwrap_or(0.0);
    let zmax = z.last().copied().unwrap_or(0.0);
    let bounds = (
        [grid.x(0), grid.y(0), zmin],
        [
            grid.x(grid.nx.saturating_sub(1)),
            grid.y(grid.ny.saturating_sub(1)),
            zmax,
        ],
    );
    Ok(MeshSequence {
        times: frames.iter().map(|&f| times[f]).collect(),
        frames,
        meshes,
        bounds,
    })
}
