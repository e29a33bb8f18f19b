//! `mesh`: interpolation between slices and marching cubes per frame (docs/method.md §5), via
//! [`crate::mesh`].
//!
//! Memory stays bounded by a few frames, not the sequence: frames are meshed in parallel and
//! each frame's files (PLY or OBJ, a POV-Ray include) go to the engine's sink as soon as the
//! frame is done ([`Kind::run_streaming`]), after which its mesh is dropped. What the node
//! outputs (and the cache stores) is a [`MeshIndex`]: frame times, counts and a digest of every
//! frame's mesh, plus the meshes of a few preview frames for `render`. When a stored index's
//! files must be written again (another output directory, deleted files), the frames are
//! meshed again from the node's inputs and checked against the digests.
//!
//! POV-Ray: with `povray = true` the preview frames are also rendered to PNG by the `povray`
//! program when it is installed (skipped with a notice when it is not). The pictures are files
//! only; they never enter the node's output or its digest.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::facts::{Conflict, MeshFacts, PlanCtx};
use super::{
    Artifact, ArtifactSink, Ctx, Facts, Kind, Output, Params, Port, PortMode, StageError, typed,
};
use crate::field::Fields;
use crate::mesh::{self, Mesh, MeshParams, SliceStack};
use crate::params::Invalid;
use crate::selection::{self, Selection};

/// Output of `mesh`: an index of the per-frame meshes (whose files the stage streams into the
/// output directory) and the meshes of the preview frames.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MeshIndex {
    /// Output frame indices.
    pub frames: Vec<usize>,
    /// Their times (s).
    pub times: Vec<f64>,
    /// Vertex count of each frame's mesh.
    pub vertices: Vec<u32>,
    /// Triangle count of each frame's mesh.
    pub triangles: Vec<u32>,
    /// [`Mesh::digest`] of each frame's mesh: the index changes whenever a mesh does, so
    /// dependents rerun exactly then, and a rebuild of the files can check it made the same.
    #[serde(with = "serde_bytes")]
    pub digests: Vec<u8>,
    /// Scene box (min, max): x travel, y up, z lateral.
    pub bounds: ([f64; 3], [f64; 3]),
    /// Positions in `frames` of the preview frames ([`mesh::spread`] of `preview` over the
    /// meshed frames), with their meshes.
    pub previews: Vec<(usize, Mesh)>,
}

impl MeshIndex {
    /// The digest of the mesh at position `k` of `frames`.
    pub fn digest(&self, k: usize) -> &[u8] {
        &self.digests[32 * k..32 * k + 32]
    }
}

/// The `mesh` kind.
pub struct MeshKind;

/// The selection and the distance fields a `mesh` node uses, loaded through `ctx.upstream`
/// ([`used_members`]).
fn load_used(ctx: &Ctx, p: &MeshParams, inputs: &[Vec<Arc<Output>>]) -> Result<Used, StageError> {
    let sel = inputs
        .first()
        .and_then(|v| v.first())
        .ok_or_else(|| StageError("internal: `mesh` got no selection".into()))?
        .selection()?;
    used_members(p, sel, ctx.inputs.get(1).map_or(0, Vec::len), |m| {
        ctx.upstream.load(1, m)
    })
}

/// A member the field passes through between two slices (`through = "members"`): at
/// fraction `t` of the interval from the slice before it, shown at its time `shift`.
#[derive(Clone, Debug)]
struct Knot {
    t: f64,
    member: usize,
    /// Seconds, as [`selection::SliceChoice::shift`]: the member's own shift on the slices'
    /// clock ([`Selection::member_shifts`]; 0 with `align = "none"`).
    shift: f64,
}

/// What a frame is made of: the selection and the members passed through between its slices,
/// with member indices into `fields`.
struct Used {
    sel: Selection,
    knots: Vec<Vec<Knot>>,
    fields: Vec<Arc<Output>>,
}

/// Per slice interval of `sel`, the members `p.through` passes through
/// ([`mesh::through::between`], each fraction within a rounding unit of a sample plane put on
/// it) that reach a sample plane ([`mesh::through::used`]); none when the selection's member
/// names give no numeric values to place them by (a selection made without names, or a
/// sweep of text values alone, whose members have no order).
fn knots_of(p: &MeshParams, sel: &Selection) -> Vec<Vec<Knot>> {
    let intervals = sel.slices.len().saturating_sub(1);
    let positions = match p.through {
        mesh::Through::None => None,
        mesh::Through::Members => mesh::through::positions(&sel.member_ids),
    };
    let Some(positions) = positions else {
        return vec![Vec::new(); intervals];
    };
    sel.slices
        .windows(2)
        .map(|w| {
            let on: Vec<(f64, usize)> =
                mesh::through::between(&positions, w[0].member, w[1].member)
                    .into_iter()
                    .map(|(t, m)| (mesh::through::snap(t, p.z_cells), m))
                    .collect();
            let ts: Vec<f64> = on.iter().map(|k| k.0).collect();
            let used = mesh::through::used(&ts, p.z_cells, p.z_blend == mesh::ZBlend::Cubic);
            on.into_iter()
                .zip(used)
                .filter_map(|(k, u)| u.then_some(k))
                .map(|(t, member)| Knot {
                    t,
                    member,
                    shift: sel.member_shifts.get(member).copied().unwrap_or(0.0),
                })
                .collect()
        })
        .collect()
}

/// Member 0's distance fields (whose frame times and grid the frames follow) and those of
/// the members `sel`'s slices name and `p.through` passes through ([`knots_of`]), among `n`,
/// loaded by `load` in member order, with the member indices renumbered into that list. A
/// database of a thousand members decodes only the members its frames show, plus one.
fn used_members(
    p: &MeshParams,
    sel: &Selection,
    n: usize,
    load: impl Fn(usize) -> Result<Arc<Output>, StageError> + Sync,
) -> Result<Used, StageError> {
    members_named(sel, n)?;
    let mut knots = knots_of(p, sel);
    if let Some(k) = knots.iter().flatten().find(|k| k.member >= n) {
        return Err(StageError(format!(
            "the selection names {} members but {n} distance fields reached `mesh` \
             (member {} is past them): run the pipeline again",
            sel.member_ids.len(),
            k.member
        )));
    }
    let used = members_of(sel, &knots);
    let loaded = used
        .par_iter()
        .map(|&m| load(m))
        .collect::<Result<Vec<_>, _>>()?;
    let mut sel = sel.clone();
    let renumber = |m: usize| used.partition_point(|&u| u < m);
    for s in &mut sel.slices {
        s.member = renumber(s.member);
    }
    for k in knots.iter_mut().flatten() {
        k.member = renumber(k.member);
    }
    Ok(Used {
        sel,
        knots,
        fields: loaded,
    })
}

/// The distance fields of loaded `sdf` outputs.
fn fields(outs: &[Arc<Output>]) -> Result<Vec<&Fields>, StageError> {
    outs.iter().map(|o| o.sdf()).collect()
}

impl Kind for MeshKind {
    fn name(&self) -> &'static str {
        "mesh"
    }
    fn version(&self) -> u32 {
        2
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
    /// Only the members the selection uses are decoded ([`load_used`]).
    fn streams_port(&self, port: usize) -> bool {
        port == 1
    }
    fn check(&self, params: &toml::Value) -> Result<Params, Invalid> {
        typed::<MeshParams>(params, |p| p.validate())
    }
    /// Refuses distance fields of members on different grids or frame counts, and a `frames`
    /// selection past the members' frame count; derives how many frames are meshed and how
    /// many preview meshes are kept (what `render` checks its `frames` against).
    fn facts(
        &self,
        ctx: &PlanCtx,
        params: &Params,
        inputs: &[Vec<&Facts>],
    ) -> Result<Facts, Conflict> {
        let Ok(p) = params.get::<MeshParams>() else {
            return Ok(Facts::default());
        };
        super::database::members_agree(&inputs[1])?;
        let Some(scene) = inputs[1].first().and_then(|f| f.scene.as_ref()) else {
            return Ok(Facts::default());
        };
        let frames = p.frames.indices(scene.frames).map_err(|inv| {
            Conflict::new(
                "frames",
                format!(
                    "{}: the members of `{}` store {} (frames 0..{}): select frames in that \
                     range, or simulate more frames",
                    inv.message.split(':').next().unwrap_or_default(),
                    scene.node,
                    scene.frames_text(),
                    scene.frames
                ),
                vec![scene.source("frames")],
            )
        })?;
        Ok(Facts {
            meshes: Some(MeshFacts {
                node: ctx.node.id.clone(),
                stage: ctx.node.stage.clone(),
                meshed: frames.len(),
                preview: p.preview,
                kept: mesh::spread(frames.len(), p.preview).len(),
            }),
            ..Facts::default()
        })
    }
    /// The index alone, writing no file (an output recomputed for a dependent).
    fn run(
        &self,
        ctx: &Ctx,
        params: &Params,
        inputs: &[Vec<Arc<Output>>],
    ) -> Result<Output, StageError> {
        let p: &MeshParams = params.get()?;
        let used = load_used(ctx, p, inputs)?;
        let index = mesh_frames(p, &used, ctx.progress, None, ctx.aux)?;
        Ok(Output::Meshes(Box::new(index)))
    }
    fn streams_files(&self) -> bool {
        true
    }
    /// 1: each frame also as VTK PolyData (`.vtp`, which `meshes.pvd` now lists) and as a clip
    /// of the USD stage `water.usda`.
    fn files_version(&self) -> u32 {
        1
    }
    /// File format and POV-Ray settings come from the parameters, not the output: changing
    /// them reruns this node but yields the same index, so `render` downstream stays cached
    /// (early cutoff; the engine test `file_format_change_stops_at_mesh` relies on it).
    fn run_streaming(
        &self,
        ctx: &Ctx,
        params: &Params,
        inputs: &[Vec<Arc<Output>>],
        sink: &dyn ArtifactSink,
    ) -> Result<Output, StageError> {
        let index = mesh_with_files(ctx, params.get()?, inputs, sink)?;
        Ok(Output::Meshes(Box::new(index)))
    }
    /// Meshes every frame again from the inputs, writing its files, and checks the result is
    /// the stored index.
    fn stream_artifacts(
        &self,
        ctx: &Ctx,
        params: &Params,
        output: &Output,
        inputs: &[Vec<Arc<Output>>],
        sink: &dyn ArtifactSink,
    ) -> Result<(), StageError> {
        let stored = output.meshes()?;
        let again = mesh_with_files(ctx, params.get()?, inputs, sink)?;
        if again != *stored {
            return Err(StageError(
                "the meshes made again from the inputs differ from the stored ones; \
                 run `wavedb cache verify` and rerun"
                    .into(),
            ));
        }
        Ok(())
    }
}

/// Meshes every frame of the node `ctx` runs for, writing its files to `sink`.
fn mesh_with_files(
    ctx: &Ctx,
    p: &MeshParams,
    inputs: &[Vec<Arc<Output>>],
    sink: &dyn ArtifactSink,
) -> Result<MeshIndex, StageError> {
    let used = load_used(ctx, p, inputs)?;
    let files = Files {
        sink,
        dir: PathBuf::from(&ctx.node.variant).join("meshes"),
        node: &ctx.node.id,
    };
    mesh_frames(p, &used, ctx.progress, Some(&files), ctx.aux)
}

/// Where [`mesh_frames`] writes: the engine's sink and the variant's `meshes` directory; the
/// node's id names the USD stage.
struct Files<'a> {
    sink: &'a dyn ArtifactSink,
    dir: PathBuf,
    node: &'a str,
}

/// What one frame leaves behind once its files are written.
struct FrameInfo {
    vertices: u32,
    triangles: u32,
    digest: [u8; 32],
    preview: Option<Mesh>,
}

/// Meshes every selected frame (the slices' distance fields, each member at its time shift,
/// stacked along z and triangulated) and, with `files`, writes each frame's files as soon as
/// it is meshed, then the `.pvd` collection, the POV-Ray scene and the POV-Ray pictures of the
/// preview frames. Only the preview meshes are kept, so memory holds the frames in flight
/// (about one per thread) and the previews, never the sequence. The index does not depend on
/// the thread count nor on the file settings.
fn mesh_frames(
    p: &MeshParams,
    used: &Used,
    progress: &(dyn Fn(u64, u64) + Sync),
    files: Option<&Files>,
    aux: &dyn crate::node::AuxStore,
) -> Result<MeshIndex, StageError> {
    let (sel, knots, sdfs) = (&used.sel, &used.knots, &fields(&used.fields)?);
    check_inputs(sel, sdfs)?;
    let grid = sdfs[0].grid;
    let times = &sdfs[0].times;
    let frames = p
        .frames
        .indices(times.len())
        .map_err(|e| StageError(e.to_string()))?;
    let previews = mesh::spread(frames.len(), p.preview);
    let z: Vec<f64> = sel.slices.iter().map(|s| s.z).collect();
    let done = std::sync::atomic::AtomicU64::new(0);
    let total = frames.len() as u64;
    let infos: Vec<FrameInfo> = frames
        .par_iter()
        .enumerate()
        .map(|(k, &f)| {
            let m = frame_of(p, sel, knots, sdfs, &z, f, aux);
            if let Some(out) = files {
                write_frame(out, p, f, &m)?;
            }
            let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(d, total);
            Ok(FrameInfo {
                vertices: m.vertex_count() as u32,
                triangles: m.triangle_count() as u32,
                digest: m.digest(),
                preview: previews.binary_search(&k).is_ok().then_some(m),
            })
        })
        .collect::<Result<_, StageError>>()?;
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
    let times: Vec<f64> = frames.iter().map(|&f| times[f]).collect();
    let mut index = MeshIndex {
        vertices: infos.iter().map(|i| i.vertices).collect(),
        triangles: infos.iter().map(|i| i.triangles).collect(),
        digests: infos.iter().flat_map(|i| i.digest).collect(),
        previews: Vec::new(),
        frames,
        times,
        bounds,
    };
    index.previews = infos
        .into_iter()
        .enumerate()
        .filter_map(|(k, i)| i.preview.map(|m| (k, m)))
        .collect();
    if let Some(out) = files {
        // The members' frames are evenly spaced in time (`simulate` stores every
        // duration/frames seconds): their rate is the USD stage's.
        let all = &sdfs[0].times;
        let rate = match (all.first(), all.last()) {
            (Some(&a), Some(&b)) if b > a => (all.len() - 1) as f64 / (b - a),
            _ => 1.0,
        };
        // 40, not 39.99999999999999, when the spacing is 1/40 s in floating point.
        let rate = if (rate - rate.round()).abs() < 1e-9 * rate {
            rate.round()
        } else {
            rate
        };
        write_collection(out, p, &index, rate)?;
    }
    Ok(index)
}

/// Frame `f`'s mesh: the slices' distance fields at the frame's time (each slice's member
/// shifted by its `shift`), stacked along z and meshed. `sdfs` passed [`check_inputs`].
fn frame_of(
    p: &MeshParams,
    sel: &Selection,
    knots: &[Vec<Knot>],
    sdfs: &[&Fields],
    z: &[f64],
    f: usize,
    aux: &dyn crate::node::AuxStore,
) -> Mesh {
    let times = &sdfs[0].times;
    let t = times[f];
    let at =
        |member: usize, shift: f64| sdfs[member].frame(selection::member_time(times, t, shift));
    let slices: Vec<&[f32]> = sel.slices.iter().map(|s| at(s.member, s.shift)).collect();
    let knots: Vec<Vec<(f64, &[f32])>> = knots
        .iter()
        .map(|ks| ks.iter().map(|k| (k.t, at(k.member, k.shift))).collect())
        .collect();
    let stack = SliceStack {
        grid: sdfs[0].grid,
        z,
        slices,
        z_cells: p.z_cells,
    };
    let cubic = p.z_blend == mesh::ZBlend::Cubic;
    let blend = match p.interpolation {
        mesh::Interpolation::Linear if cubic => mesh::Blend::Cubic,
        mesh::Interpolation::Linear => mesh::Blend::Linear,
        mesh::Interpolation::Warp if cubic => mesh::Blend::WarpC1,
        mesh::Interpolation::Warp => mesh::Blend::Warp,
    };
    mesh::extract_through(
        &stack,
        &knots,
        blend,
        &mesh::warp::WarpParams::default(),
        aux,
        p.close,
    )
}

/// How many members' distance fields [`one_frame`] loads for `sel`: member 0, the slices'
/// members and those passed through that reach a sample plane, each once.
pub fn members_used(p: &MeshParams, sel: &Selection) -> usize {
    members_of(sel, &knots_of(p, sel)).len()
}

/// Member 0, the slices' members and the members of `knots`, in increasing order, each once:
/// the members a frame of `sel` loads.
fn members_of(sel: &Selection, knots: &[Vec<Knot>]) -> Vec<usize> {
    let mut used: Vec<usize> = std::iter::once(0)
        .chain(sel.slices.iter().map(|s| s.member))
        .chain(knots.iter().flatten().map(|k| k.member))
        .collect();
    used.sort_unstable();
    used.dedup();
    used
}

/// One frame of what the `mesh` stage makes for the selection `sel` among `n` members: the
/// mesh a run encodes into `frame_NNNN.<ext>`. `load` hands over a member's distance fields
/// by index; only member 0 and the members the slices name are asked for, as in a run. `f`
/// must be one of the frames `p.frames` selects. For the editor, which
/// meshes frames on demand and keeps a few members decoded, not the whole database; `aux`
/// is where warp registrations are kept (the cache, as for a run).
pub fn one_frame(
    p: &MeshParams,
    sel: &Selection,
    n: usize,
    load: impl Fn(usize) -> Result<Arc<Output>, StageError> + Sync,
    f: usize,
    aux: &dyn crate::node::AuxStore,
) -> Result<Mesh, StageError> {
    let used = used_members(p, sel, n, load)?;
    one_frame_of(p, &used, f, aux)
}

fn one_frame_of(
    p: &MeshParams,
    used: &Used,
    f: usize,
    aux: &dyn crate::node::AuxStore,
) -> Result<Mesh, StageError> {
    let (sel, sdfs) = (&used.sel, &fields(&used.fields)?);
    check_inputs(sel, sdfs)?;
    let frames = p
        .frames
        .indices(sdfs[0].times.len())
        .map_err(|e| StageError(e.to_string()))?;
    if frames.binary_search(&f).is_err() {
        return Err(StageError(format!(
            "frame {f} is not one the mesh stage meshes ({} frames, {}..={})",
            frames.len(),
            frames.first().copied().unwrap_or(0),
            frames.last().copied().unwrap_or(0)
        )));
    }
    let z: Vec<f64> = sel.slices.iter().map(|s| s.z).collect();
    Ok(frame_of(p, sel, &used.knots, sdfs, &z, f, aux))
}

/// Refuses distance fields on different grids or frame counts, and a selection naming a
/// member the fields do not have.
fn check_inputs(sel: &Selection, sdfs: &[&Fields]) -> Result<(), StageError> {
    if let Some(first) = sdfs.first() {
        for (i, s) in sdfs.iter().enumerate() {
            if s.grid != first.grid || s.times.len() != first.times.len() {
                return Err(StageError(format!(
                    "distance field of member {i} is on another grid or frame count"
                )));
            }
        }
    }
    members_named(sel, sdfs.len())
}

/// Refuses a database of no member, and a selection naming a member past its `n`.
fn members_named(sel: &Selection, n: usize) -> Result<(), StageError> {
    if n == 0 {
        return Err(StageError("no distance fields reached `mesh`".into()));
    }
    if let Some(s) = sel.slices.iter().find(|s| s.member >= n) {
        return Err(StageError(format!(
            "the selection names member {} but only {n} exist",
            s.member
        )));
    }
    Ok(())
}

fn frame_name(f: usize, ext: &str) -> String {
    format!("frame_{f:04}.{ext}")
}

/// The files of output frame `f`: the mesh in the chosen format, as VTK PolyData (for the
/// ParaView collection) and as the USD stage's clip, all with the chosen up axis; and its
/// POV-Ray include.
fn write_frame(out: &Files, p: &MeshParams, f: usize, m: &Mesh) -> Result<(), StageError> {
    let turned = p.up_axis.apply(m);
    let name = frame_name(f, p.format.extension());
    out.sink.write(Artifact::new(
        out.dir.join(name),
        p.format.encode_turned(&turned, p.up_axis),
    ))?;
    if p.vtk {
        out.sink.write(Artifact::new(
            out.dir.join(frame_name(f, "vtp")),
            mesh::vtp::write(&turned),
        ))?;
    }
    if p.usd {
        out.sink.write(Artifact::new(
            out.dir.join("usd").join(frame_name(f, "usda")),
            mesh::usd::clip(&turned, f as f64),
        ))?;
    }
    if p.povray {
        out.sink.write(Artifact::new(
            out.dir.join("povray").join(frame_name(f, "inc")),
            mesh::pov::mesh2(m, mesh::pov::WATER),
        ))?;
    }
    Ok(())
}

/// With `vtk` the `.pvd` collection of the `.vtp` frames, with `usd` the USD stage, and with
/// `povray` the scene and the preview pictures. `rate`: frames a second.
fn write_collection(
    out: &Files,
    p: &MeshParams,
    index: &MeshIndex,
    rate: f64,
) -> Result<(), StageError> {
    if p.vtk {
        let entries: Vec<(f64, String)> = index
            .frames
            .iter()
            .zip(&index.times)
            .map(|(&f, &t)| (t, frame_name(f, "vtp")))
            .collect();
        out.sink.write(Artifact::new(
            out.dir.join("meshes.pvd"),
            crate::mps::export::pvd(&entries),
        ))?;
    }
    if p.usd {
        write_stage(out, p, index, rate)?;
    }
    if !p.povray {
        return Ok(());
    }
    let includes: Vec<String> = index.frames.iter().map(|&f| frame_name(f, "inc")).collect();
    let view = pov_view(index);
    out.sink.write(Artifact::new(
        out.dir.join("povray").join("scene.pov"),
        mesh::pov::scene(&includes, &view),
    ))?;
    for (k, m) in &index.previews {
        let f = index.frames[*k];
        match povray_png(m, &view, p.povray_width, p.povray_height) {
            Ok(png) => out.sink.write(Artifact::new(
                out.dir.join("povray").join(frame_name(f, "png")),
                png,
            ))?,
            Err(PovrayError::Missing) => {
                out.sink.program_missing(
                    "povray",
                    "POV-Ray pictures skipped: the `povray` program is not installed \
                     (Debian/Ubuntu: apt-get install povray); the scene and includes are written"
                        .into(),
                );
                return Ok(());
            }
            Err(PovrayError::Failed(e)) => {
                return Err(StageError(format!(
                    "povray failed on frame {f}: {e}; set stages.mesh.povray = false to skip the pictures"
                )));
            }
        }
    }
    Ok(())
}

/// The USD stage of the sequence and its clips' manifest (the clips are the frames' files).
fn write_stage(
    out: &Files,
    p: &MeshParams,
    index: &MeshIndex,
    rate: f64,
) -> Result<(), StageError> {
    let clips: Vec<(f64, String)> = index
        .frames
        .iter()
        .map(|&f| (f as f64, format!("./usd/{}", frame_name(f, "usda"))))
        .collect();
    let (lo, hi) = index.bounds;
    let stage = mesh::usd::Stage {
        clips: &clips,
        manifest: "./usd/manifest.usda",
        codes_per_second: rate,
        up: p.up_axis,
        tank: (lo.map(|v| v as f32), hi.map(|v| v as f32)),
        doc: &format!(
            "wavedb {}: the water surface of {}",
            env!("CARGO_PKG_VERSION"),
            out.node
        ),
    };
    out.sink.write(Artifact::new(
        out.dir.join("water.usda"),
        mesh::usd::stage(&stage),
    ))?;
    out.sink.write(Artifact::new(
        out.dir.join("usd").join("manifest.usda"),
        mesh::usd::manifest(),
    ))?;
    Ok(())
}

/// The POV-Ray camera and light framing the index's scene box.
fn pov_view(index: &MeshIndex) -> mesh::pov::PovScene {
    mesh::pov::PovScene::framing(
        index.bounds.0.map(|v| v as f32),
        index.bounds.1.map(|v| v as f32),
    )
}

/// Why a POV-Ray picture was not made.
#[derive(Debug)]
pub enum PovrayError {
    /// The `povray` program is not on the `PATH`.
    Missing,
    /// It ran and failed: its last lines of output.
    Failed(String),
}

static POV_DIRS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Renders `mesh` with the `povray` program ([`mesh::pov::render_args`]) to PNG bytes, without
/// POV-Ray's date stamps ([`mesh::pov::strip_png_metadata`]).
///
/// POV-Ray reads its scene only from files, so the scene and the include go to a private
/// temporary directory, removed afterwards; the picture comes back on standard output and
/// is written by the engine like any other file. With antialiasing and jitter off the pixels
/// depend only on the scene: two renders are bit-identical (checked with POV-Ray 3.7.0.10).
pub fn povray_png(
    mesh: &Mesh,
    view: &mesh::pov::PovScene,
    width: u32,
    height: u32,
) -> Result<Vec<u8>, PovrayError> {
    let n = POV_DIRS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("wavedb-povray-{}-{n}", std::process::id()));
    let result = (|| {
        std::fs::create_dir_all(&dir).map_err(|e| PovrayError::Failed(e.to_string()))?;
        let write = |name: &str, text: &str| {
            std::fs::write(dir.join(name), text).map_err(|e| PovrayError::Failed(e.to_string()))
        };
        write("frame.inc", &mesh::pov::mesh2(mesh, &view.object))?;
        write("scene.pov", &mesh::pov::scene(&["frame.inc".into()], view))?;
        run_povray(&dir, "scene.pov", width, height)
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn run_povray(dir: &Path, scene: &str, width: u32, height: u32) -> Result<Vec<u8>, PovrayError> {
    let out = std::process::Command::new("povray")
        .args(mesh::pov::render_args(scene, width, height))
        .current_dir(dir)
        .stdin(std::process::Stdio::null())
        .output()
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => PovrayError::Missing,
            _ => PovrayError::Failed(e.to_string()),
        })?;
    if !out.status.success() || !out.stdout.starts_with(b"\x89PNG") {
        let err = String::from_utf8_lossy(&out.stderr);
        let tail: Vec<&str> = err.lines().rev().take(4).collect();
        let tail: Vec<&str> = tail.into_iter().rev().collect();
        return Err(PovrayError::Failed(format!(
            "exit {}: {}",
            out.status,
            tail.join(" / ")
        )));
    }
    Ok(mesh::pov::strip_png_metadata(&out.stdout))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::selection::{Inputs, SelectParams, select};

    /// A selection of two slices over seven members named by column height (0.25 to 0.4 m),
    /// the slices holding `members`, every member on the shifts `shifts` (as `align =
    /// "arrival"` gives them).
    fn two_slices(members: [usize; 2], shifts: &[f64]) -> Selection {
        let params: SelectParams = toml::from_str(
            "section = 0.0\nslices = 2\nfixed_slice = 0\ntarget = { preset = \"flat\", height = 0.3 }",
        )
        .unwrap();
        let h: Vec<f64> = (0..7).map(|m| 0.1 + 0.05 * m as f64).collect();
        let series: Vec<Vec<f64>> = h.iter().map(|&x| vec![x]).collect();
        let inputs = Inputs {
            section_heights: &h,
            dissimilarity: &[0.0; 49],
            times: &[0.0],
            section_series: &series,
            heights: &[0.0; 7],
            nx: 1,
        };
        let mut sel = select(&params, &inputs).unwrap();
        sel.member_ids = (0..7)
            .map(|m| format!("column_height={}", 0.25 + 0.025 * m as f64))
            .collect();
        sel.member_shifts = shifts.to_vec();
        for (s, m) in sel.slices.iter_mut().zip(members) {
            s.member = m;
            s.shift = shifts.get(m).copied().unwrap_or(0.0);
        }
        sel
    }

    /// The members between two slices are passed through at their fractions, each at its
    /// own shift; `through = "none"`, or names without values, pass through none. The members
    /// loaded are member 0, the slices' and those passed through, renumbered in that order.
    #[test]
    fn the_members_between_two_slices_play_at_their_own_shifts() {
        let p = MeshParams {
            z_cells: 3,
            ..MeshParams::default()
        };
        let shifts = [0.0, 0.1, 0.2, 0.3, 0.5, 0.4, 0.6];
        let sel = two_slices([3, 6], &shifts);
        let knots = knots_of(&p, &sel);
        assert_eq!(knots.len(), 1);
        let got: Vec<(usize, f64, f64)> =
            knots[0].iter().map(|k| (k.member, k.t, k.shift)).collect();
        assert_eq!(got.len(), 2, "{got:?}");
        for ((m, t, shift), (wm, wt)) in got.iter().zip([(4, 1.0 / 3.0), (5, 2.0 / 3.0)]) {
            assert_eq!(*m, wm);
            assert!((t - wt).abs() < 1e-12 && *shift == shifts[wm], "{got:?}");
        }
        // From the taller member down: the same members, the other way round.
        let down = knots_of(&p, &two_slices([6, 3], &[]));
        assert_eq!(down[0].iter().map(|k| k.member).collect::<Vec<_>>(), [5, 4]);
        assert!(down[0].iter().all(|k| k.shift == 0.0));
        let none = MeshParams {
            through: mesh::Through::None,
            ..p.clone()
        };
        assert!(knots_of(&none, &sel)[0].is_empty());
        let mut unnamed = sel.clone();
        unnamed.member_ids.clear();
        assert!(knots_of(&p, &unnamed)[0].is_empty());
        let used = used_members(&p, &sel, 7, |m| {
            Ok(Arc::new(Output::Sdf(Box::new(Fields {
                grid: crate::field::Grid2 {
                    origin: [m as f64, 0.0],
                    cell: 1.0,
                    nx: 1,
                    ny: 1,
                },
                times: vec![0.0],
                data: vec![0.0],
            }))))
        })
        .unwrap();
        let origins: Vec<f64> = used
            .fields
            .iter()
            .map(|f| f.sdf().unwrap().grid.origin[0])
            .collect();
        assert_eq!(origins, [0.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(
            used.sel.slices.iter().map(|s| s.member).collect::<Vec<_>>(),
            [1, 4]
        );
        assert_eq!(
            used.knots[0].iter().map(|k| k.member).collect::<Vec<_>>(),
            [2, 3]
        );
    }
}
