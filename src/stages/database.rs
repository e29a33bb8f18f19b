//! `grid`, `features` and `sdf`: the database stages (docs/method.md §2, §3, §5), via
//! [`crate::field`] and [`crate::features`].

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::facts::{Conflict, GridFacts, MemoryNeed, PlanCtx, agreed};
use super::{
    Artifact, Ctx, Exporter, Facts, Kind, NoParams, Output, Params, Port, PortMode, StageError,
    typed,
};
use crate::features;
use crate::field::{self, Fields, grid::GridParams, sdf::SdfParams};
use crate::params::Invalid;

/// Output of `grid`: normalised density frames (eq. 3) and the iso level that separates water
/// from air, which `features` and `sdf` use.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Density {
    /// Iso level of the normalised density.
    pub iso: f64,
    /// Density per frame.
    pub fields: Fields,
}

/// The memory of `copies` f32 fields on `grid` over `frames` frames, held at once; `of` begins
/// the message's description of them (`the density of` 601 × 301 samples ...).
fn fields_need(
    (copies, of): (usize, &str),
    grid: &field::Grid2,
    frames: usize,
    path: &str,
    advice: &str,
    upstream: Vec<super::facts::Source>,
) -> MemoryNeed {
    MemoryNeed {
        bytes: copies as f64 * grid.len() as f64 * frames as f64 * 4.0,
        path: path.into(),
        what: format!(
            "{of} {} × {} samples (4 bytes each) over {frames} frames",
            grid.nx, grid.ny
        ),
        advice: advice.into(),
        upstream,
    }
}

/// The `grid` kind.
pub struct Grid;

impl Kind for Grid {
    fn name(&self) -> &'static str {
        "grid"
    }
    fn version(&self) -> u32 {
        // 2: a grid with a single sample along an axis fails instead of giving all-bottom
        // heights (so such outputs cached by version 1 are not reused).
        2
    }
    fn ports(&self) -> &'static [Port] {
        &[Port {
            name: "simulation",
            kinds: &["simulate"],
            mode: PortMode::Map,
        }]
    }
    fn artifacts(
        &self,
        ctx: &Ctx,
        _p: &Params,
        output: &Output,
    ) -> Result<Vec<Artifact>, StageError> {
        let d = output.density()?;
        let png = crate::render::figures::density_preview(&d.fields, &ctx.node.id);
        Ok(vec![Artifact::new(
            super::simulate::member_dir(ctx).join("density.png"),
            png,
        )])
    }
    fn check(&self, params: &toml::Value) -> Result<Params, Invalid> {
        typed::<GridParams>(params, |p| p.validate())
    }
    /// The grid over the simulated tank; refuses a cell that leaves it a single sample along
    /// an axis (the same rule as when the node runs).
    fn facts(
        &self,
        ctx: &PlanCtx,
        params: &Params,
        inputs: &[Vec<&Facts>],
    ) -> Result<Facts, Conflict> {
        let (Ok(p), Some(scene)) = (
            params.get::<GridParams>(),
            inputs[0].first().and_then(|f| f.scene.as_ref()),
        ) else {
            return Ok(Facts::default());
        };
        let grid = field::grid::tank_grid(scene.tank, scene.l0, p);
        if let Some(msg) = too_coarse(&grid, scene.tank, scene.l0, p, &ctx.node.stage) {
            return Err(Conflict::new(
                "cell",
                msg,
                vec![scene.source("tank"), scene.source("l0")],
            ));
        }
        let memory = fields_need(
            (1, "the density of"),
            &grid,
            scene.frames,
            "cell",
            "set a larger cell (the samples are cell × l0 apart), or store fewer frames",
            vec![scene.source("l0"), scene.source("frames")],
        );
        Ok(Facts {
            memory: Some(memory),
            scene: Some(scene.clone()),
            grid: Some(GridFacts {
                node: ctx.node.id.clone(),
                stage: ctx.node.stage.clone(),
                grid,
            }),
            ..Facts::default()
        })
    }
    fn run(
        &self,
        ctx: &Ctx,
        params: &Params,
        inputs: &[Vec<Arc<Output>>],
    ) -> Result<Output, StageError> {
        let p: &GridParams = params.get()?;
        let sim = inputs[0][0].simulation()?;
        let grid = field::grid::tank_grid(sim.tank, sim.l0, p);
        if let Some(msg) = too_coarse(&grid, sim.tank, sim.l0, p, &ctx.node.stage) {
            return Err(StageError(msg));
        }
        let frames: Vec<(f64, &[f32], &[f32])> = sim
            .frames
            .iter()
            .map(|f| (f.time, f.x.as_slice(), f.y.as_slice()))
            .collect();
        let fields = field::grid::density_frames(&grid, &frames, sim.l0, p);
        Ok(Output::Density(Box::new(Density { iso: p.iso, fields })))
    }
    fn exporters(&self) -> &'static [Exporter] {
        &[Exporter {
            format: "vtk",
            write: density_vtk,
        }]
    }
}

/// Why a grid is too coarse for its tank, `None` when it resolves it (checked at plan time and
/// when the node runs): with a single sample along an axis there is no cell for the iso
/// crossing, so every height would be the grid bottom and no surface could be found (a
/// silently empty database). The cell range alone cannot catch this, since it is relative to
/// l0 and the sample count depends on the tank too.
fn too_coarse(
    grid: &field::Grid2,
    tank: [f64; 2],
    l0: f64,
    p: &GridParams,
    stage: &str,
) -> Option<String> {
    if grid.nx >= 2 && grid.ny >= 2 {
        return None;
    }
    // The largest cell (in l0) that still gives two samples along the shorter side.
    let max_cell = tank[0].min(tank[1]) / l0;
    Some(format!(
        "grid cell = {} l0 = {:.4} m leaves the {} × {} m tank only {} × {} samples: set \
         stages.{stage}.cell to at most {:.3} so that the grid has at least 2 samples along each \
         axis",
        p.cell, grid.cell, tank[0], tank[1], grid.nx, grid.ny, max_cell
    ))
}

/// Checks that the members gathered by a port (`features`' grids, `mesh`'s distance fields)
/// share one grid and one frame count, and returns the grid. The conflict is the stage's
/// inputs: such members cannot form one database.
pub(super) fn members_agree<'f>(members: &[&'f Facts]) -> Result<Option<&'f GridFacts>, Conflict> {
    let grid = agreed(members, |f| f.grid.as_ref(), |a, b| a.grid == b.grid).map_err(|(i, j)| {
        let (a, b) = (members[i], members[j]);
        let (ga, gb) = (a.grid.as_ref().expect("known"), b.grid.as_ref().expect("known"));
        // The cause is upstream of the grids when their scenes differ, else the grid's cell.
        let upstream = match (&a.scene, &b.scene) {
            (Some(sa), Some(sb)) if (sa.tank, sa.l0) != (sb.tank, sb.l0) => vec![
                sa.source("tank"),
                sa.source("l0"),
                sb.source("tank"),
                sb.source("l0"),
            ],
            _ => vec![ga.source(), gb.source()],
        };
        Conflict::new(
            "inputs",
            format!(
                "the members are gridded differently: `{}` has {} × {} samples {} m apart, `{}` \
                 {} × {} samples {} m apart; one database needs one grid: give every member the \
                 same tank, l0 and grid cell (sweep those with role = \"variant\" to compare \
                 them as separate databases)",
                ga.node, ga.grid.nx, ga.grid.ny, ga.grid.cell, gb.node, gb.grid.nx, gb.grid.ny,
                gb.grid.cell
            ),
            upstream,
        )
    })?;
    agreed(members, |f| f.scene.as_ref(), |a, b| a.frames == b.frames).map_err(|(i, j)| {
        let (a, b) = (
            members[i].scene.as_ref().expect("known"),
            members[j].scene.as_ref().expect("known"),
        );
        Conflict::new(
            "inputs",
            format!(
                "the members have different frame counts: `{}` stores {}, `{}` {}; one database \
                 needs the same output frames in every member: give them the same `frames` \
                 (or sweep it with role = \"variant\")",
                a.node,
                a.frames_text(),
                b.node,
                b.frames_text()
            ),
            vec![a.source("frames"), b.source("frames")],
        )
    })?;
    Ok(grid.and_then(|k| members[k].grid.as_ref()))
}

/// A ParaView series: one `.vti` per frame and a `.pvd` collection of them.
fn fields_vtk(f: &Fields, name: &str) -> Vec<Artifact> {
    let mut out = Vec::new();
    let mut entries = Vec::new();
    for t in 0..f.frames() {
        let file = format!("frame_{t:04}.vti");
        out.push(Artifact::new(
            file.clone(),
            field::vtk::image_data(&f.grid, f.frame(t), name),
        ));
        entries.push((f.times[t], file));
    }
    out.push(Artifact::new(
        format!("{name}.pvd"),
        crate::mps::export::pvd(&entries),
    ));
    out
}

/// The `features` kind: gathers all members into one database.
pub struct Features;

impl Kind for Features {
    fn name(&self) -> &'static str {
        "features"
    }
    fn version(&self) -> u32 {
        1
    }
    fn ports(&self) -> &'static [Port] {
        // Its members' grids, or the tiles a `dissimilarity` stage computed from them.
        &[Port {
            name: "grids",
            kinds: &["grid", "dissimilarity"],
            mode: PortMode::Gather,
        }]
    }
    fn check(&self, params: &toml::Value) -> Result<Params, Invalid> {
        typed::<NoParams>(params, |_| Ok(()))
    }
    /// The members' shared grid and frames; refuses members gridded differently or with
    /// another frame count (a member sweep of the tank, l0 or frames), as the database's
    /// builder would when the node runs.
    fn facts(
        &self,
        _ctx: &PlanCtx,
        _params: &Params,
        inputs: &[Vec<&Facts>],
    ) -> Result<Facts, Conflict> {
        let members = &inputs[0];
        if members.iter().any(|f| f.tile.is_some()) {
            return tiles_facts(members);
        }
        let grid = members_agree(members)?;
        // The database holds two blocks of members' densities at once (all of a small one).
        let scene = members.first().and_then(|f| f.scene.as_ref());
        let memory = grid.zip(scene).map(|(g, scene)| {
            let all = members.len();
            let per_member = (g.grid.len() * scene.frames * 4).max(1);
            let block = (features::BLOCK_BYTES / per_member).max(1);
            let n = all.min(2 * block);
            let mut need = fields_need(
                (
                    n,
                    &format!("the densities of {n} members (two blocks of {block}), each"),
                ),
                &g.grid,
                scene.frames,
                "inputs",
                "set a larger grid cell, store fewer frames, or sweep fewer members",
                vec![g.source(), scene.source("frames")],
            );
            // D' and D (eq. 5), N × N f64 each.
            need.bytes += 16.0 * (all as f64).powi(2);
            need.what += &format!(", and the {all} × {all} dissimilarities");
            need
        });
        Ok(Facts {
            memory,
            scene: members.first().and_then(|f| f.scene.clone()),
            grid: grid.cloned(),
            members: Some(members.len()),
            ..Facts::default()
        })
    }
    /// The members are read a block at a time ([`features::build_database_streamed`]), so a
    /// database of any size holds about two blocks of fields.
    fn streams_port(&self, port: usize) -> bool {
        port == 0
    }
    fn run(
        &self,
        ctx: &Ctx,
        _params: &Params,
        _inputs: &[Vec<Arc<Output>>],
    ) -> Result<Output, StageError> {
        let first = first_input(ctx)?;
        if let Some(Output::Tile(_)) = first.as_deref() {
            return assemble_tiles(ctx, ctx.inputs[0].len(), first);
        }
        let members = MemberLoader::new(ctx, first)?;
        let db = features::build_database_streamed(
            &members.ids,
            members.iso,
            features::BLOCK_BYTES,
            |k| members.load(k),
        );
        Ok(Output::Database(Box::new(
            db.map_err(|e| StageError(e.to_string()))?,
        )))
    }
    /// The pictures follow the shared drawing's version; the thousands count the files' own.
    /// 1: members named by their sweep values (`column_height=0.3`) in `max_heights.csv` and
    /// the legend of `max_heights.svg`, as in `selection.csv`.
    fn files_version(&self) -> u32 {
        crate::render::DRAWING_VERSION + 1000
    }
    fn artifacts(
        &self,
        ctx: &Ctx,
        _p: &Params,
        output: &Output,
    ) -> Result<Vec<Artifact>, StageError> {
        let db = output.database()?;
        let dir = std::path::PathBuf::from("database").join(&ctx.node.variant);
        let (h, d) = crate::render::figures::database_plots(db);
        Ok(vec![
            Artifact::new(dir.join("max_heights.svg"), h),
            Artifact::new(dir.join("dissimilarity.svg"), d),
            Artifact::new(dir.join("max_heights.csv"), features::heights_csv(db)),
        ])
    }
    fn exporters(&self) -> &'static [Exporter] {
        &[
            Exporter {
                format: "json",
                write: features_json,
            },
            Exporter {
                format: "csv",
                write: features_csv,
            },
        ]
    }
}

/// `features`' facts when it gathers a `dissimilarity` stage's tiles: the database's grid,
/// scene and members as the tiles know them, once every tile of the cut is there. The
/// database itself is held: its heights and the two N × N matrices.
fn tiles_facts(tiles: &[&Facts]) -> Result<Facts, Conflict> {
    let Some(first) = tiles.first() else {
        return Ok(Facts::default());
    };
    let (blocks, _) = first.tile.expect("a tile");
    let mut seen = vec![false; features::tiles::tile_count(blocks)];
    for f in tiles {
        match f.tile {
            Some((b, t)) if b == blocks && t < seen.len() => seen[t] = true,
            _ => {
                return Err(Conflict::new(
                    "inputs",
                    format!(
                        "the tiles come from cuts into different numbers of blocks: gather one \
                         `dissimilarity` stage of {blocks} blocks"
                    ),
                    vec![],
                ));
            }
        }
    }
    if let Some(t) = seen.iter().position(|s| !s) {
        return Err(Conflict::new(
            "inputs",
            format!(
                "tile {t} of the {} tiles of {blocks} blocks is not among the inputs: gather \
                 the whole `dissimilarity` stage",
                seen.len()
            ),
            vec![],
        ));
    }
    let n = first.members.unwrap_or(0);
    let memory = first.grid.as_ref().zip(first.scene.as_ref()).map(|(g, s)| {
        // One height per column, member and frame: a field one sample high.
        let mut need = fields_need(
            (n, &format!("the heights of {n} members, each")),
            &field::Grid2 { ny: 1, ..g.grid },
            s.frames,
            "inputs",
            "cut fewer members into the database, or store fewer frames",
            vec![g.source(), s.source("frames")],
        );
        need.bytes += 16.0 * (n as f64).powi(2);
        need.what += &format!(", and the {n} × {n} dissimilarities");
        need
    });
    Ok(Facts {
        memory,
        scene: first.scene.clone(),
        grid: first.grid.clone(),
        members: first.members,
        ..Facts::default()
    })
}

/// `features` from the tiles of a `dissimilarity` stage, read one at a time
/// ([`features::tiles::assemble`]).
fn assemble_tiles(ctx: &Ctx, n: usize, first: Option<Arc<Output>>) -> Result<Output, StageError> {
    let mut failed = None;
    let tiles = (0..n).map_while(|k| {
        let out = match (k, &first) {
            (0, Some(f)) => Ok(f.clone()),
            _ => ctx.upstream.load(0, k),
        };
        match out.and_then(Tile::new) {
            Ok(t) => Some(t),
            Err(e) => {
                failed = Some(StageError(format!("`{}`: {}", ctx.inputs[0][k].id, e.0)));
                None
            }
        }
    });
    let db = features::tiles::assemble(tiles);
    if let Some(e) = failed {
        return Err(e);
    }
    Ok(Output::Database(Box::new(
        db.map_err(|e| StageError(e.to_string()))?,
    )))
}

/// The first input of the streamed port 0, which tells `features` members from tiles and is
/// the members' reference; `None` for a gather of nothing.
fn first_input(ctx: &Ctx) -> Result<Option<Arc<Output>>, StageError> {
    match ctx.inputs[0].is_empty() {
        true => Ok(None),
        false => Ok(Some(ctx.upstream.load(0, 0)?)),
    }
}

/// A stored tile, as the assembly reads it.
struct Tile(Arc<Output>);

impl Tile {
    fn new(out: Arc<Output>) -> Result<Tile, StageError> {
        out.tile()?;
        Ok(Tile(out))
    }
}

impl std::ops::Deref for Tile {
    type Target = features::tiles::PairTile;
    fn deref(&self) -> &features::tiles::PairTile {
        self.0.tile().expect("Tile::new takes only tiles")
    }
}

/// The members a gather of `grid` nodes hands a kind: their ids, and each one's fields,
/// loaded when asked, checked to share the first member's iso level (which is the
/// database's). The first member, once loaded, is kept and handed out again rather than
/// decoded twice.
struct MemberLoader<'c> {
    ctx: &'c Ctx<'c>,
    ids: Vec<String>,
    first: Option<Member>,
    iso: f64,
}

impl<'c> MemberLoader<'c> {
    fn new(ctx: &'c Ctx<'c>, first: Option<Arc<Output>>) -> Result<MemberLoader<'c>, StageError> {
        let ids: Vec<String> = ctx.inputs[0].iter().map(|m| m.id.clone()).collect();
        let first = match first {
            None => None,
            Some(out) => Some(
                Member::new(out).map_err(|e| StageError(format!("member `{}`: {e}", ids[0])))?,
            ),
        };
        let iso = first.as_ref().map_or(0.5, |m| m.iso);
        Ok(MemberLoader {
            ctx,
            ids,
            first,
            iso,
        })
    }

    fn load(&self, k: usize) -> Result<Member, String> {
        let m = match (k, &self.first) {
            (0, Some(m)) => m.clone(),
            _ => Member::new(self.ctx.upstream.load(0, k).map_err(|e| e.0)?)?,
        };
        if m.iso != self.iso {
            return Err(format!(
                "gridded at iso level {}, the first member at {}: grid all members with the same iso level",
                m.iso, self.iso
            ));
        }
        Ok(m)
    }
}

/// Parameters of `dissimilarity`: the cut, and which of its tiles the node computes.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TileParams {
    /// The members are cut into this many blocks (as even as can be, in gather order).
    pub blocks: usize,
    /// The tile, `0..blocks (blocks + 1) / 2`: set by the pipeline, one node per tile.
    #[serde(default)]
    pub tile: Option<usize>,
}

/// The `dissimilarity` kind: one tile of `features`' work, for a database too large for one
/// machine's time (docs/cluster.md). The pipeline makes one node per tile of `blocks`, a
/// member axis `tile` that `features` gathers.
pub struct Dissimilarity;

impl Kind for Dissimilarity {
    fn name(&self) -> &'static str {
        "dissimilarity"
    }
    fn version(&self) -> u32 {
        1
    }
    fn ports(&self) -> &'static [Port] {
        &[Port {
            name: "grids",
            kinds: &["grid"],
            mode: PortMode::Gather,
        }]
    }
    fn check(&self, params: &toml::Value) -> Result<Params, Invalid> {
        typed::<TileParams>(params, |p| {
            let max = features::tiles::MAX_BLOCKS;
            if !(1..=max).contains(&p.blocks) {
                return Err(Invalid::new(
                    "blocks",
                    format!("must be from 1 to {max}, the blocks the members are cut into"),
                ));
            }
            let count = features::tiles::tile_count(p.blocks);
            match p.tile {
                Some(t) if t < count => Ok(()),
                Some(t) => Err(Invalid::new(
                    "tile",
                    format!("tile {t} is past the {count} tiles of {} blocks", p.blocks),
                )),
                None => Err(Invalid::new(
                    "tile",
                    "missing: the pipeline sets it, one node per tile of `blocks`",
                )),
            }
        })
    }
    /// The members' grid and scene, and the tile; refuses more blocks than members, and
    /// members that could not form one database (as `features` does).
    fn facts(
        &self,
        _ctx: &PlanCtx,
        params: &Params,
        inputs: &[Vec<&Facts>],
    ) -> Result<Facts, Conflict> {
        let Ok(p) = params.get::<TileParams>() else {
            return Ok(Facts::default());
        };
        let members = &inputs[0];
        let n = members.len();
        if p.blocks > n {
            return Err(Conflict::new(
                "blocks",
                format!(
                    "blocks = {} but the database has {n} members: cut it into at most {n} blocks",
                    p.blocks
                ),
                vec![],
            ));
        }
        let grid = members_agree(members)?;
        let scene = members.first().and_then(|f| f.scene.as_ref());
        let tile = p.tile.unwrap_or(0);
        let (a, b) = features::tiles::tile_blocks(p.blocks, tile).unwrap_or((0, 0));
        let size = |b| {
            let (lo, hi) = features::tiles::block_range(n, p.blocks, b);
            hi - lo
        };
        let held = 1 + size(a) + if a == b { 0 } else { size(b) };
        let memory = grid.zip(scene).map(|(g, scene)| {
            fields_need(
                (held, &format!("the densities of {held} members, each")),
                &g.grid,
                scene.frames,
                "blocks",
                "cut the members into more blocks",
                vec![g.source(), scene.source("frames")],
            )
        });
        Ok(Facts {
            memory,
            scene: scene.cloned(),
            grid: grid.cloned(),
            members: Some(n),
            tile: Some((p.blocks, tile)),
            ..Facts::default()
        })
    }
    fn streams_port(&self, port: usize) -> bool {
        port == 0
    }
    fn run(
        &self,
        ctx: &Ctx,
        params: &Params,
        _inputs: &[Vec<Arc<Output>>],
    ) -> Result<Output, StageError> {
        let p: &TileParams = params.get()?;
        let tile = p
            .tile
            .ok_or_else(|| StageError("internal: no tile".into()))?;
        let members = MemberLoader::new(ctx, first_input(ctx)?)?;
        let t = features::tiles::compute_tile(&members.ids, members.iso, p.blocks, tile, |k| {
            members.load(k)
        });
        Ok(Output::Tile(Box::new(
            t.map_err(|e| StageError(e.to_string()))?,
        )))
    }
}

/// The `sdf` kind: signed distance frames of one member.
pub struct Sdf;

impl Kind for Sdf {
    fn name(&self) -> &'static str {
        "sdf"
    }
    fn version(&self) -> u32 {
        1
    }
    fn ports(&self) -> &'static [Port] {
        &[Port {
            name: "grid",
            kinds: &["grid"],
            mode: PortMode::Map,
        }]
    }
    fn check(&self, params: &toml::Value) -> Result<Params, Invalid> {
        typed::<SdfParams>(params, |p| p.validate())
    }
    /// The grid's facts: the distance fields keep its grid and frames.
    fn facts(
        &self,
        _ctx: &PlanCtx,
        _params: &Params,
        inputs: &[Vec<&Facts>],
    ) -> Result<Facts, Conflict> {
        let mut f = inputs[0].first().map(|f| (*f).clone()).unwrap_or_default();
        // The member's density is read and its distance field written, both held at once.
        f.memory = f.grid.as_ref().zip(f.scene.as_ref()).map(|(g, s)| {
            fields_need(
                (2, "the density and the distance field of"),
                &g.grid,
                s.frames,
                "inputs",
                "set a larger grid cell, or store fewer frames",
                vec![g.source(), s.source("frames")],
            )
        });
        Ok(f)
    }
    fn run(
        &self,
        _ctx: &Ctx,
        params: &Params,
        inputs: &[Vec<Arc<Output>>],
    ) -> Result<Output, StageError> {
        let p: &SdfParams = params.get()?;
        let d = inputs[0][0].density()?;
        Ok(Output::Sdf(Box::new(field::sdf::sdf_frames(
            &d.fields, d.iso, p,
        ))))
    }
    fn artifacts(
        &self,
        ctx: &Ctx,
        _p: &Params,
        output: &Output,
    ) -> Result<Vec<Artifact>, StageError> {
        let f = output.sdf()?;
        let png = crate::render::figures::sdf_preview(f, &ctx.node.id);
        Ok(vec![Artifact::new(
            super::simulate::member_dir(ctx).join("sdf.png"),
            png,
        )])
    }
    fn exporters(&self) -> &'static [Exporter] {
        &[Exporter {
            format: "vtk",
            write: sdf_vtk,
        }]
    }
}

/// `wavedb export … --format vtk` of a `grid` node: a `.vti` per frame and the `.pvd`.
fn density_vtk(output: &Output) -> Result<Vec<Artifact>, StageError> {
    Ok(fields_vtk(&output.density()?.fields, "density"))
}

/// `wavedb export … --format json` of the database's features.
fn features_json(output: &Output) -> Result<Vec<Artifact>, StageError> {
    let db = output.database()?;
    Ok(vec![Artifact::new(
        "features.json",
        serde_json::to_vec_pretty(&features::to_json(db)).expect("json"),
    )])
}

/// `wavedb export … --format csv` of the database's maximum heights.
fn features_csv(output: &Output) -> Result<Vec<Artifact>, StageError> {
    Ok(vec![Artifact::new(
        "max_heights.csv",
        features::heights_csv(output.database()?),
    )])
}

/// `wavedb export … --format vtk` of an `sdf` node.
fn sdf_vtk(output: &Output) -> Result<Vec<Artifact>, StageError> {
    Ok(fields_vtk(output.sdf()?, "sdf"))
}

/// A `grid` output as the fields `features` reads, checked to be one when made.
#[derive(Clone)]
struct Member {
    out: Arc<Output>,
    iso: f64,
}

impl Member {
    fn new(out: Arc<Output>) -> Result<Member, String> {
        let iso = out.density().map_err(|e| e.0)?.iso;
        Ok(Member { out, iso })
    }
}

impl std::ops::Deref for Member {
    type Target = field::Fields;
    fn deref(&self) -> &field::Fields {
        match &*self.out {
            Output::Density(d) => &d.fields,
            _ => unreachable!("Member::new takes only densities"),
        }
    }
}
