//! `wavedb edit`: an editing session over one `select` node of a pipeline, served to a web page
//! by [`server`].
//!
//! No second implementation: an edit is the pipeline with the edit's values given as `--set`
//! overrides of the `select` stage, expanded by [`Graph::build_reusing`] (so a bad value gets
//! the command line's own message) and run by the engine ([`exec::run_and_load`]), which keys
//! it, finds it in the store or computes and stores it. The features are held in memory, as an
//! [`exec::Memo`] of decoded outputs by digest, so an edit decodes nothing; a frame is meshed by
//! the `mesh` stage's own per-frame function ([`stages::mesh_one_frame`]), with the few
//! distance fields it needs read from the cache.

pub mod http;
pub mod page;
pub mod save;
pub mod server;

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use serde_json::{Map, Value};

use crate::app::{self, AppError, Common};
use crate::cache::Store;
use crate::engine::exec::{self, Memo, Options, Status};
use crate::engine::{Graph, Node, plan};
use crate::mesh::{Mesh, MeshParams};
use crate::pipeline::Pipeline;
use crate::stages::{self, Output};

/// The `select` parameters a request may set (the page's controls).
pub const EDITABLE: [&str; 7] = [
    "target",
    "alpha",
    "method",
    "align",
    "slices",
    "fixed_slice",
    "section",
];

/// How many recent selections the session keeps by digest for [`Session::mesh`].
const RECENT: usize = 64;

/// A refused or failed request: an HTTP status and the message, which for a bad value is the
/// one the command line prints.
#[derive(Debug, Clone, PartialEq)]
pub struct EditError {
    /// 400 bad value, 404 unknown, 409 superseded or conflicting, 500 failed.
    pub status: u16,
    /// What is wrong and what would be valid.
    pub message: String,
    /// For 405: the method the path takes.
    pub allow: Option<&'static str>,
}

/// The longest error message answered: messages quote the values they refuse, and a
/// request's value may be up to a body long.
const MAX_MESSAGE: usize = 2000;

impl EditError {
    fn new(status: u16, message: impl Into<String>) -> EditError {
        let mut message: String = message.into();
        if message.len() > MAX_MESSAGE {
            let total = message.len();
            let mut cut = MAX_MESSAGE;
            while !message.is_char_boundary(cut) {
                cut -= 1;
            }
            message.truncate(cut);
            message.push_str(&format!("… (the message's first {cut} of {total} bytes)"));
        }
        EditError {
            status,
            message,
            allow: None,
        }
    }
    fn bad(message: impl Into<String>) -> EditError {
        EditError::new(400, message)
    }
    fn allow(self, method: &'static str) -> EditError {
        EditError {
            allow: Some(method),
            ..self
        }
    }
}

/// The largest `seq` an edit may carry: the largest whole number a page's script holds
/// exactly (2^53 − 1), so the page can always send the next one.
pub const MAX_SEQ: u64 = (1 << 53) - 1;

/// One computed edit: the `select` node for one set of values.
pub struct Edit {
    /// The node's canonical parameters (what its key hashes).
    pub params: Map<String, Value>,
    /// The node key, as a batch run of these values computes it.
    pub key: String,
    /// The output digest.
    pub digest: String,
    /// The selection.
    pub output: Arc<Output>,
    /// The document `wavedb export ... select --format json` writes.
    pub json: Vec<u8>,
    /// Whether the store held it (`Hit`) or it was computed now (`Ran`).
    pub status: Status,
    /// Server time, milliseconds.
    pub millis: f64,
}

/// What the session's `mesh` stage needs besides the selection.
struct MeshSetup {
    /// The `mesh` stage's name (its node's id names the variant the session opened with,
    /// which an edit leaves).
    stage: String,
    params: MeshParams,
    /// The distance fields, in the mesh node's gather order.
    sdfs: MemberFields,
    frames: Vec<usize>,
    times: Vec<f64>,
}

/// The database's distance fields as the editor reads them: by digest from the cache when
/// a frame needs them, the most recently used kept decoded ([`MemberFields::HELD`] selections'
/// worth), so a database of a thousand members holds a few dozen fields rather than all.
struct MemberFields {
    digests: Vec<String>,
    /// The graph the session opened with and its `sdf` nodes, to recompute a field whose
    /// blob another process has removed since.
    graph: Arc<Graph>,
    nodes: Vec<usize>,
    store: Store,
    held: Mutex<Recent<Arc<Output>>>,
}

/// The `cap` most recently used values by index, newest first.
struct Recent<T> {
    cap: usize,
    items: VecDeque<(usize, T)>,
}

impl<T: Clone> Recent<T> {
    fn new(cap: usize) -> Self {
        Recent {
            cap,
            items: VecDeque::new(),
        }
    }

    /// The value of `k`, now the most recent.
    fn get(&mut self, k: usize) -> Option<T> {
        let at = self.items.iter().position(|(m, _)| *m == k)?;
        let hit = self.items.remove(at).expect("found");
        let v = hit.1.clone();
        self.items.push_front(hit);
        Some(v)
    }

    /// Keeps at most `cap` values from now on, dropping the least recently used.
    fn set_cap(&mut self, cap: usize) {
        self.cap = cap;
        self.items.truncate(cap);
    }

    /// Keeps `v` as `k`'s, dropping the least recently used past `cap`.
    fn put(&mut self, k: usize, v: T) {
        self.items.retain(|(m, _)| *m != k);
        self.items.push_front((k, v));
        self.items.truncate(self.cap);
    }

    fn len(&self) -> usize {
        self.items.len()
    }
}

impl MemberFields {
    /// Selections' worth of members kept decoded.
    const HELD: usize = 4;

    /// `first` is member 0's fields, decoded already for the frame times.
    fn new(
        graph: Arc<Graph>,
        nodes: Vec<usize>,
        digests: Vec<String>,
        store: Store,
        first: Arc<Output>,
    ) -> Self {
        let mut held = Recent::new(Self::HELD);
        held.put(0, first);
        MemberFields {
            digests,
            graph,
            nodes,
            store,
            held: Mutex::new(held),
        }
    }

    /// Holds [`MemberFields::HELD`] selections' worth for selections of `slices` slices whose
    /// frames use `members` members (an edit may change both; the members passed through
    /// between slices can outnumber the slices).
    fn hold_for(&self, slices: usize, members: usize) {
        self.held
            .lock()
            .expect("held")
            .set_cap(Self::HELD * (slices + 1).max(members));
    }

    fn len(&self) -> usize {
        self.digests.len()
    }

    /// The distance fields of member `k`.
    fn load(&self, k: usize) -> Result<Arc<Output>, stages::StageError> {
        if let Some(out) = self.held.lock().expect("held").get(k) {
            return Ok(out);
        }
        let read = self
            .store
            .read_blob(&self.digests[k])
            .and_then(|raw| Output::decode(&raw).ok());
        let out = match read {
            Some(out) => Arc::new(out),
            None => {
                let opts = Options {
                    out_dir: self.graph.pipeline.output.clone(),
                    progress: false,
                    only: None,
                    files: false,
                    memo: None,
                    known: None,
                };
                exec::run_and_load(&self.graph, &self.store, self.nodes[k], &opts)
                    .1
                    .map_err(stages::StageError)?
            }
        };
        out.sdf()?;
        self.held.lock().expect("held").put(k, out.clone());
        Ok(out)
    }

    /// How many members are held decoded.
    fn held(&self) -> usize {
        self.held.lock().expect("held").len()
    }
}

/// What changes as the user edits and saves.
struct Current {
    /// The pipeline text edits start from (the file as loaded, or as last saved in place).
    source: String,
    /// The edited node's parameters as `source` alone gives them (no `--set`): what saving
    /// compares with.
    source_params: Map<String, Value>,
    /// The parameters as last loaded or saved (for `dirty`).
    saved_params: Map<String, Value>,
    /// The edited node's id in `source`.
    node: String,
    seq: u64,
    edit: Arc<Edit>,
}

/// An editing session: one pipeline, one `select` variant, the database in memory.
pub struct Session {
    file: PathBuf,
    sets: Vec<String>,
    store: Store,
    save_to: PathBuf,
    stage: String,
    /// The edited node's coordinates on axes swept upstream of `select`.
    upstream: Vec<(String, String)>,
    variants: Vec<String>,
    memo: Arc<Memo>,
    /// The keys this session has found or stored: later edits take them as hits without
    /// reading the store, since every edit runs the database's thousands of nodes again.
    known: Arc<exec::Known>,
    /// The graph the session started with: each edit's graph takes its stages upstream of
    /// the edited one from it ([`Graph::build_reusing`]) instead of expanding them again.
    base: Arc<Graph>,
    mesh: Result<MeshSetup, String>,
    tank: Option<[f64; 2]>,
    section_range: [f64; 2],
    section_step: f64,
    out_dir: PathBuf,
    current: Mutex<Current>,
    recent: Mutex<VecDeque<Arc<Edit>>>,
}

/// The variant text of a node: its coordinates, `alpha=0.7,strategy=…`.
fn variant_text(coords: &[(String, String)]) -> String {
    coords
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(",")
}

/// The TOML text of a JSON value, for a `--set`; `None` for what TOML cannot hold (null).
fn toml_text(v: &Value) -> Option<String> {
    fn conv(v: &Value) -> Option<toml::Value> {
        Some(match v {
            Value::Null => return None,
            Value::Bool(b) => toml::Value::Boolean(*b),
            Value::Number(n) => match n.as_i64() {
                Some(i) => toml::Value::Integer(i),
                None => toml::Value::Float(n.as_f64()?),
            },
            Value::String(s) => toml::Value::String(s.clone()),
            Value::Array(a) => toml::Value::Array(a.iter().map(conv).collect::<Option<_>>()?),
            Value::Object(o) => toml::Value::Table(
                o.iter()
                    .map(|(k, v)| Some((k.clone(), conv(v)?)))
                    .collect::<Option<_>>()?,
            ),
        })
    }
    conv(v).map(|t| t.to_string())
}

/// The `--set` arguments that give the `stage` table these parameters.
fn pins(stage: &str, params: &Map<String, Value>) -> Result<Vec<String>, EditError> {
    params
        .iter()
        .map(|(k, v)| {
            let t = toml_text(v).ok_or_else(|| {
                EditError::bad(format!(
                    "stages.{stage}.{k}: null is not a value: give a number, a string, an \
                     array or an object, or leave the key out"
                ))
            })?;
            Ok(format!("stages.{stage}.{k}={t}"))
        })
        .collect()
}

fn config(e: impl std::fmt::Display) -> EditError {
    EditError::bad(e.to_string())
}

impl Session {
    /// Loads the pipeline, picks the `select` variant (`variant`: comma-separated `axis=value`
    /// pairs of its node id; default the first) and computes or reads what it needs: the
    /// database's features and the distance fields of its `mesh` stage.
    pub fn open(
        c: &Common,
        variant: Option<&str>,
        save_to: Option<&Path>,
        progress: bool,
    ) -> Result<Session, AppError> {
        let g = Arc::new(app::load(c)?);
        let stage = match g.pipeline.stages.iter().find(|s| s.kind == "select") {
            Some(s) => s.name.clone(),
            None => {
                return Err(AppError::Usage(format!(
                    "{} has no `select` stage: `wavedb edit` edits a selection",
                    c.pipeline.display()
                )));
            }
        };
        let nodes = g.stage_nodes(&stage);
        let ids: Vec<String> = nodes
            .iter()
            .map(|&i| variant_text(&g.nodes[i].meta.coords))
            .collect();
        let pick = match variant {
            None => 0,
            Some(want) => {
                let pairs: Vec<&str> = want.split(',').map(str::trim).collect();
                nodes
                    .iter()
                    .position(|&i| {
                        let have: Vec<String> = g.nodes[i]
                            .meta
                            .coords
                            .iter()
                            .map(|(k, v)| format!("{k}={v}"))
                            .collect();
                        pairs.iter().all(|p| have.iter().any(|h| h == p))
                    })
                    .ok_or_else(|| {
                        AppError::Usage(format!(
                            "--variant {want}: no `{stage}` node has these sweep values; its variants are: {}",
                            if ids.iter().all(String::is_empty) {
                                "(none: the stage sweeps nothing; leave --variant out)".to_string()
                            } else {
                                ids.join("; ")
                            }
                        ))
                    })?
            }
        };
        let sel = nodes[pick];
        let node = &g.nodes[sel];
        let upstream: Vec<(String, String)> = node
            .meta
            .coords
            .iter()
            .zip(&node.meta.sweeps)
            .filter(|(_, site)| site.stage != stage)
            .map(|(c, _)| c.clone())
            .collect();
        let features = node.inputs[0][0];
        let mesh_node = g.nodes.iter().position(|n| {
            n.kind.name() == "mesh" && n.inputs.first().is_some_and(|i| i.contains(&sel))
        });
        let sdf_nodes: Vec<usize> = mesh_node.map_or(Vec::new(), |m| g.nodes[m].inputs[1].clone());
        let mut wanted = vec![features];
        wanted.extend(&sdf_nodes);
        let computed = app::to_compute(c, &g, &wanted);
        app::fits_here(&g, &computed)?;
        let store = Store::open(&c.cache_dir)?;
        let known = Arc::new(exec::Known::default());
        let opts = Options {
            out_dir: g.pipeline.output.clone(),
            progress,
            only: None,
            files: false,
            memo: None,
            known: Some(known.clone()),
        };
        // The features and the first distance field decoded; the other fields stay in the
        // cache until a frame needs them.
        let load: Vec<usize> = wanted.iter().take(2).copied().collect();
        let (report, outs) = exec::run_and_load_some(&g, &store, &wanted, &load, &opts);
        if let Some(f) = report.nodes.iter().find(|n| n.status == Status::Failed) {
            return Err(AppError::Failed(format!(
                "{}: {}",
                f.id,
                f.error.clone().unwrap_or_default()
            )));
        }
        let outs: Vec<Arc<Output>> = outs
            .into_iter()
            .collect::<Result<_, _>>()
            .map_err(AppError::Failed)?;
        let digest_of = |i: usize| {
            report
                .nodes
                .iter()
                .find(|r| r.id == g.nodes[i].meta.id)
                .and_then(|r| r.digest.clone())
                .expect("a node that did not fail has a digest")
        };
        // The features spare every edit's run a decoding; no edit runs an `sdf` node.
        let memo = Arc::new(Memo(
            load.iter()
                .take(1)
                .zip(&outs)
                .map(|(&i, o)| (digest_of(i), o.clone()))
                .collect::<HashMap<_, _>>(),
        ));
        let db = outs[0]
            .database()
            .map_err(|e| AppError::Failed(e.to_string()))?;
        let grid = db.grid;
        let section_range = [grid.x(0), grid.x(grid.nx.saturating_sub(1))];
        let mesh = match mesh_node {
            None => Err(format!(
                "the pipeline has no `mesh` stage after `{stage}`: add one to see the 3D wave"
            )),
            Some(m) => {
                let params: MeshParams = g.nodes[m]
                    .params
                    .get::<MeshParams>()
                    .cloned()
                    .map_err(|e| AppError::Failed(e.to_string()))?;
                let times = outs[1]
                    .sdf()
                    .map_err(|e| AppError::Failed(e.to_string()))?
                    .times
                    .clone();
                let frames = params
                    .frames
                    .indices(times.len())
                    .map_err(|e| AppError::Failed(e.to_string()))?;
                let times = frames.iter().map(|&f| times[f]).collect();
                let digests = sdf_nodes.iter().map(|&i| digest_of(i)).collect();
                let sdfs = MemberFields::new(
                    g.clone(),
                    sdf_nodes.clone(),
                    digests,
                    store.clone(),
                    outs[1].clone(),
                );
                Ok(MeshSetup {
                    stage: g.nodes[m].meta.stage.clone(),
                    params,
                    sdfs,
                    frames,
                    times,
                })
            }
        };
        let params = node
            .params
            .canonical()
            .as_object()
            .cloned()
            .unwrap_or_default();
        let source = g.pipeline.source().to_string();
        let source_params = Self::params_in_source(c, &source, &stage, node, &upstream)?;
        let mut s = Session {
            file: c.pipeline.clone(),
            sets: c.sets.clone(),
            store,
            save_to: save_to.map_or_else(|| c.pipeline.clone(), Path::to_path_buf),
            stage,
            upstream,
            variants: ids,
            memo,
            known,
            base: g.clone(),
            mesh,
            tank: node.facts.scene.as_ref().map(|s| s.tank),
            section_range,
            section_step: grid.cell,
            out_dir: g.pipeline.output.clone(),
            current: Mutex::new(Current {
                source: source.clone(),
                source_params: source_params.clone(),
                saved_params: source_params,
                node: node.meta.id.clone(),
                seq: 0,
                edit: Arc::new(Edit {
                    params: Map::new(),
                    key: String::new(),
                    digest: String::new(),
                    output: outs[0].clone(),
                    json: Vec::new(),
                    status: Status::Hit,
                    millis: 0.0,
                }),
            }),
            recent: Mutex::new(VecDeque::new()),
        };
        let first = s
            .compute(&source, &params)
            .map_err(|e| AppError::Failed(e.message))?;
        s.remember(&first);
        s.current.get_mut().expect("current").edit = first;
        Ok(s)
    }

    /// The parameters the pipeline text alone (without `--set`) gives the edited node: the
    /// node of the same id, or else the first `stage` node on the same upstream variant.
    fn params_in_source(
        c: &Common,
        source: &str,
        stage: &str,
        node: &Node,
        upstream: &[(String, String)],
    ) -> Result<Map<String, Value>, AppError> {
        let g = Graph::build(Pipeline::parse(&c.pipeline, source, &[])?)?;
        let nodes = g.stage_nodes(stage);
        let same_id = nodes.iter().find(|&&i| g.nodes[i].meta.id == node.meta.id);
        let same_upstream = nodes
            .iter()
            .find(|&&i| upstream.iter().all(|c| g.nodes[i].meta.coords.contains(c)));
        let i = same_id.or(same_upstream).copied().unwrap_or(nodes[0]);
        Ok(g.nodes[i]
            .params
            .canonical()
            .as_object()
            .cloned()
            .unwrap_or_default())
    }

    /// Expands the pipeline text with the `select` stage pinned to `params` and finds the
    /// edited node.
    fn graph(
        &self,
        source: &str,
        params: &Map<String, Value>,
    ) -> Result<(Graph, usize), EditError> {
        let mut sets = self.sets.clone();
        sets.extend(pins(&self.stage, params)?);
        let p = Pipeline::parse(&self.file, source, &sets).map_err(config)?;
        // The edit's values are pinned over the file's, so a sweep left in the stage is one
        // the request gave.
        let swept = p
            .stages
            .iter()
            .filter(|s| s.name == self.stage)
            .flat_map(|s| &s.axes)
            .flat_map(|a| &a.paths)
            .find_map(|path| match path.first() {
                Some(crate::pipeline::PathSeg::Key(k)) if params.contains_key(k) => Some(k),
                _ => None,
            });
        if let Some(k) = swept {
            return Err(EditError::bad(format!(
                "stages.{}.{k}: an edit sets one value, not a sweep: sweep it in the pipeline \
                 file or with `wavedb run --set`",
                self.stage
            )));
        }
        let g = Graph::build_reusing(p, &self.base).map_err(config)?;
        let i = g
            .stage_nodes(&self.stage)
            .into_iter()
            .find(|&i| {
                self.upstream
                    .iter()
                    .all(|c| g.nodes[i].meta.coords.contains(c))
            })
            .ok_or_else(|| EditError::new(500, "internal: the edited node is not in the graph"))?;
        Ok((g, i))
    }

    /// Runs the `select` node for `params` through the engine, with the database from memory.
    fn compute(&self, source: &str, params: &Map<String, Value>) -> Result<Arc<Edit>, EditError> {
        let start = Instant::now();
        let (g, i) = self.graph(source, params)?;
        let opts = Options {
            out_dir: self.out_dir.clone(),
            progress: false,
            only: None,
            files: false,
            memo: Some(self.memo.clone()),
            known: Some(self.known.clone()),
        };
        let (report, out) = exec::run_and_load(&g, &self.store, i, &opts);
        let node = &g.nodes[i];
        let rec = report
            .nodes
            .iter()
            .find(|r| r.id == node.meta.id)
            .expect("the target is in its run");
        let output = match out {
            Ok(o) if rec.status != Status::Failed => o,
            _ => {
                let why = report
                    .nodes
                    .iter()
                    .find_map(|r| r.error.clone())
                    .unwrap_or_else(|| "failed".into());
                return Err(EditError::bad(format!("{}: {why}", node.meta.id)));
            }
        };
        // The bytes `wavedb export … select --format json` writes.
        let json = node
            .kind
            .export(&output, "json")
            .map_err(|e| EditError::new(500, e.to_string()))?
            .swap_remove(0)
            .bytes;
        Ok(Arc::new(Edit {
            params: node
                .params
                .canonical()
                .as_object()
                .cloned()
                .unwrap_or_default(),
            key: rec.key.clone().expect("a node that ran has a key"),
            digest: rec.digest.clone().expect("a node that ran has a digest"),
            output,
            json,
            status: rec.status.clone(),
            millis: start.elapsed().as_secs_f64() * 1e3,
        }))
    }

    fn remember(&self, e: &Arc<Edit>) {
        let mut r = self.recent.lock().expect("recent");
        r.retain(|x| x.digest != e.digest);
        r.push_back(e.clone());
        while r.len() > RECENT {
            r.pop_front();
        }
    }

    /// Applies an edit: `body` is a JSON object with any of [`EDITABLE`] and `seq`. Returns the
    /// new selection and the request's sequence number. An edit older (by `seq`) than one
    /// already applied is refused with 409 and changes nothing.
    pub fn apply(&self, body: &[u8]) -> Result<(Arc<Edit>, u64), EditError> {
        let v: Value = serde_json::from_slice(body)
            .map_err(|e| EditError::bad(format!("the body is not valid JSON: {e}")))?;
        let Value::Object(obj) = v else {
            return Err(EditError::bad(format!(
                "the body must be a JSON object with any of {}, and seq",
                EDITABLE.join(", ")
            )));
        };
        let mut seq = None;
        let mut changes = Map::new();
        for (k, v) in obj {
            if k == "seq" {
                seq = Some(v.as_u64().filter(|&s| s <= MAX_SEQ).ok_or_else(|| {
                    EditError::bad(format!(
                        "seq must be a whole number from 0 to {MAX_SEQ} (the edit's sequence \
                         number), got {v}"
                    ))
                })?);
            } else if EDITABLE.contains(&k.as_str()) {
                changes.insert(k, v);
            } else {
                return Err(EditError::bad(format!(
                    "unknown key `{k}`: an edit sets any of {}, and seq",
                    EDITABLE.join(", ")
                )));
            }
        }
        // A value TOML cannot read back (nested past its parser's depth) is refused in the
        // editor's words rather than the command line's; the values kept from earlier edits
        // were read back then.
        for (k, v) in &changes {
            if let Some(t) = toml_text(v)
                && let Err(e) = toml::from_str::<toml::Table>(&format!("v = {t}"))
            {
                return Err(EditError::bad(format!(
                    "stages.{}.{k}: the value cannot be read back from a pipeline file ({}): \
                     give it as the pipeline file would hold it",
                    self.stage,
                    e.message().trim()
                )));
            }
        }
        let (source, mut params) = {
            let c = self.current.lock().expect("current");
            (c.source.clone(), c.edit.params.clone())
        };
        params.extend(changes);
        let edit = self.compute(&source, &params)?;
        self.remember(&edit);
        let mut c = self.current.lock().expect("current");
        let seq = seq.unwrap_or(c.seq);
        if seq < c.seq {
            return Err(EditError::new(
                409,
                format!("superseded: edit {seq} arrived after edit {}", c.seq),
            ));
        }
        c.seq = seq;
        c.edit = edit.clone();
        Ok((edit, seq))
    }

    /// The current edit.
    pub fn current(&self) -> Arc<Edit> {
        self.current.lock().expect("current").edit.clone()
    }

    /// The newest applied sequence number.
    pub fn seq(&self) -> u64 {
        self.current.lock().expect("current").seq
    }

    /// A recent selection by its digest.
    pub fn recent(&self, digest: &str) -> Option<Arc<Edit>> {
        let r = self.recent.lock().expect("recent");
        r.iter().rev().find(|e| e.digest == digest).cloned()
    }

    /// The frames the `mesh` stage meshes and their times; the reason when there is none.
    pub fn frames(&self) -> Result<(&[usize], &[f64]), &str> {
        match &self.mesh {
            Ok(m) => Ok((&m.frames, &m.times)),
            Err(why) => Err(why),
        }
    }

    /// The up axis of the `mesh` stage's files (downloads follow it; the page's view does not).
    pub fn up_axis(&self) -> crate::mesh::UpAxis {
        self.mesh
            .as_ref()
            .map_or(Default::default(), |m| m.params.up_axis)
    }

    /// The `mesh` stage's mesh of frame `f` for `edit`.
    pub fn mesh(&self, edit: &Edit, f: usize) -> Result<Mesh, EditError> {
        let m = self
            .mesh
            .as_ref()
            .map_err(|why| EditError::new(404, why.clone()))?;
        if m.frames.binary_search(&f).is_err() {
            return Err(EditError::bad(format!(
                "frame={f}: the `{}` stage meshes {} frames, {}: ask for one of them",
                m.stage,
                m.frames.len(),
                frames_text(&m.frames)
            )));
        }
        let sel = edit
            .output
            .selection()
            .map_err(|e| EditError::new(500, e.to_string()))?;
        m.sdfs
            .hold_for(sel.slices.len(), stages::mesh_members_used(&m.params, sel));
        stages::mesh_one_frame(
            &m.params,
            sel,
            m.sdfs.len(),
            |k| m.sdfs.load(k),
            f,
            &self.store,
        )
        .map_err(|e| EditError::new(500, e.to_string()))
    }

    /// How many of the database's distance fields the session holds decoded (for tests).
    pub fn fields_held(&self) -> usize {
        self.mesh.as_ref().map_or(0, |m| m.sdfs.held())
    }

    /// Writes the current edit into the `select` stage of the save target, keeping the file's
    /// comments and layout (see [`save`]). Returns the path, the node id in the saved file and
    /// the edit's key.
    pub fn save(&self) -> Result<(PathBuf, String, String), EditError> {
        let mut c = self.current.lock().expect("current");
        let in_place = self.save_to == self.file;
        // The stage's sweeps as the text declares them: parsing finds them, no graph needed.
        let source = Pipeline::parse(&self.file, &c.source, &[]).map_err(config)?;
        let axes = source.stage(&self.stage).map_or(&[][..], |st| &st.axes);
        let text = save::edited_text(
            &c.source,
            &self.stage,
            axes,
            &c.source_params,
            &c.edit.params,
        )
        .map_err(|e| EditError::new(409, e))?;
        let saved =
            Graph::build(Pipeline::parse(&self.save_to, &text, &[]).map_err(|e| {
                EditError::new(409, format!("the saved pipeline would not load: {e}"))
            })?)
            .map_err(|e| EditError::new(409, format!("the saved pipeline would not load: {e}")))?;
        let nodes = saved.stage_nodes(&self.stage);
        let rows = plan::plan(&saved, &Store::read_only(self.store.root()), &nodes);
        let Some(row) = rows
            .iter()
            .find(|r| r.key.as_deref() == Some(c.edit.key.as_str()))
        else {
            return Err(EditError::new(
                409,
                format!(
                    "saving would not reproduce the edit: no `{}` node of the saved file has its key; the edit relies on --set overrides of other stages ({}), which saving does not write: put them into the pipeline file first",
                    self.stage,
                    self.sets.join(", ")
                ),
            ));
        };
        let node = row.id.clone();
        crate::durable::write(&self.save_to, text.as_bytes(), crate::durable::DirSync::Now)
            .map_err(|e| {
                EditError::new(500, format!("cannot write {}: {e}", self.save_to.display()))
            })?;
        if in_place {
            c.source = text;
            c.source_params = c.edit.params.clone();
            c.node = node.clone();
        }
        c.saved_params = c.edit.params.clone();
        Ok((self.save_to.clone(), node, c.edit.key.clone()))
    }

    /// `GET /api/state`: see docs/editor.md.
    pub fn state(&self) -> Value {
        use serde_json::json;
        let c = self.current.lock().expect("current");
        let e = &c.edit;
        let selection: Value = serde_json::from_slice(&e.json).unwrap_or(Value::Null);
        let heights: Vec<f64> = selection["section_heights"]
            .as_array()
            .map(|a| a.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default();
        let ids = selection["member_ids"]
            .as_array()
            .cloned()
            .unwrap_or_default();
        let members: Vec<Value> = heights
            .iter()
            .enumerate()
            .map(|(i, h)| json!({"index": i, "id": ids.get(i).cloned().unwrap_or(Value::Null), "height": h}))
            .collect();
        let low = heights.iter().copied().fold(f64::INFINITY, f64::min);
        let high = heights.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let dirty = !save::same_params(&c.saved_params, &e.params);
        let (frames, times, mesh) = match &self.mesh {
            Ok(m) => (
                m.frames.clone(),
                m.times.clone(),
                json!({"available": true, "stage": m.stage, "format": m.params.format.extension()}),
            ),
            Err(why) => (
                Vec::new(),
                Vec::new(),
                json!({"available": false, "reason": why}),
            ),
        };
        let variant = crate::node::id_values(&c.node).unwrap_or("");
        json!({
            "pipeline": self.file.display().to_string(),
            "save_to": self.save_to.display().to_string(),
            "node": c.node,
            "variant": variant,
            "variants": self.variants,
            "params": e.params,
            "seq": c.seq,
            "dirty": dirty,
            "digest": e.digest,
            "key": e.key,
            "selection": selection,
            "members": members,
            "band": {"low": low, "high": high},
            "section_range": self.section_range,
            "section_step": self.section_step,
            "max_slices": crate::selection::MAX_SLICES,
            "max_points": crate::selection::MAX_POINTS,
            "tank": self.tank.map(|t| json!({"length": t[0], "height": t[1]})),
            "frames": frames,
            "times": times,
            "mesh": mesh,
        })
    }
}

/// `0..=48` for consecutive frames, else the first few.
fn frames_text(f: &[usize]) -> String {
    match (f.first(), f.last()) {
        (Some(a), Some(b)) if b - a + 1 == f.len() => format!("{a}..={b}"),
        _ => {
            let head: Vec<String> = f.iter().take(6).map(usize::to_string).collect();
            format!(
                "{}{}",
                head.join(", "),
                if f.len() > 6 { ", …" } else { "" }
            )
        }
    }
}

/// The page's mesh layout (docs/editor.md): a 24-byte header, then positions, normals and
/// triangle indices, little-endian.
pub fn mesh_bin(frame: usize, m: &Mesh) -> Vec<u8> {
    let (v, t) = (m.vertex_count(), m.triangle_count());
    let mut out = Vec::with_capacity(24 + 24 * v + 12 * t);
    out.extend_from_slice(b"WDBM");
    for x in [1, frame as u32, v as u32, t as u32, 0] {
        out.extend_from_slice(&x.to_le_bytes());
    }
    for x in m.positions.iter().chain(&m.normals) {
        out.extend_from_slice(&x.to_le_bytes());
    }
    for i in &m.indices {
        out.extend_from_slice(&i.to_le_bytes());
    }
    out
}

/// Options of `wavedb edit`.
#[derive(Debug, Clone)]
pub struct EditOptions {
    /// The `select` variant, by its sweep values (`alpha=0.7`); default the first.
    pub variant: Option<String>,
    /// Where to listen (port 0: a free one).
    pub addr: std::net::SocketAddr,
    /// Save into this file instead of the pipeline file.
    pub save_to: Option<PathBuf>,
    /// Draw progress bars while the database is computed.
    pub progress: bool,
}

/// `wavedb edit`: computes or reads the database, serves the editor and calls `ready` with the
/// page's address; returns when `stop` is set and the requests in progress are answered.
pub fn command(
    c: &Common,
    o: &EditOptions,
    stop: &std::sync::atomic::AtomicBool,
    ready: &dyn Fn(&str),
) -> Result<(), AppError> {
    // The address first: one in use is refused before anything is computed or created.
    let listener = server::Server::listen(o.addr).map_err(AppError::Usage)?;
    let session = Session::open(c, o.variant.as_deref(), o.save_to.as_deref(), o.progress)?;
    if !o.addr.ip().is_loopback() {
        tracing::warn!(
            "listening on {}, which is not a loopback address: anyone who can reach it and has the token can edit and save",
            o.addr.ip()
        );
    }
    let server = server::Server::new(std::sync::Arc::new(session), listener);
    ready(&server.url());
    server.serve(stop);
    Ok(())
}

/// Opens `url` in the desktop's browser, or says how to open it by hand.
pub fn open_browser(url: &str) {
    let opener = if cfg!(target_os = "macos") {
        "open"
    } else if cfg!(windows) {
        "explorer"
    } else {
        "xdg-open"
    };
    let spawned = std::process::Command::new(opener)
        .arg(url)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn();
    if let Err(e) = spawned {
        eprintln!("note: cannot start a browser ({opener}: {e}): open the address above");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recent_keeps_the_most_recently_used() {
        let mut r = Recent::new(3);
        for k in 0..5 {
            r.put(k, k * 10);
        }
        assert_eq!((r.len(), r.get(0), r.get(1)), (3, None, None));
        assert_eq!(r.get(2), Some(20));
        r.put(5, 50);
        // 2 was used after 3 and 4, so 3 goes first.
        assert_eq!(
            (r.get(3), r.get(2), r.get(4), r.get(5)),
            (None, Some(20), Some(40), Some(50))
        );
        r.put(4, 41);
        assert_eq!((r.len(), r.get(4)), (3, Some(41)));
        r.set_cap(2);
        assert_eq!((r.len(), r.get(2), r.get(5)), (2, None, Some(50)));
    }

    #[test]
    fn toml_text_round_trips_what_json_can_hold() {
        let v: Value =
            serde_json::json!({"points": [[0.0, 0.1], [0.5, 1e-7]], "n": 3, "s": "a\"b"});
        let text = toml_text(&v).unwrap();
        let back: toml::Table = toml::from_str(&format!("v = {text}")).unwrap();
        let t = &back["v"];
        assert_eq!(t["points"][1][1].as_float(), Some(1e-7));
        assert_eq!(t["n"].as_integer(), Some(3));
        assert_eq!(t["s"].as_str(), Some("a\"b"));
        assert_eq!(toml_text(&Value::Null), None);
        assert_eq!(toml_text(&serde_json::json!([1, null])), None);
    }

    #[test]
    fn mesh_bin_has_the_documented_layout() {
        let m = Mesh {
            positions: vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0],
            normals: vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0],
            indices: vec![0, 1, 2],
        };
        let b = mesh_bin(7, &m);
        assert_eq!(b.len(), 24 + 24 * 3 + 12);
        assert_eq!(&b[..4], b"WDBM");
        let u = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().unwrap());
        assert_eq!((u(4), u(8), u(12), u(16), u(20)), (1, 7, 3, 1, 0));
        let f = |o: usize| f32::from_le_bytes(b[o..o + 4].try_into().unwrap());
        assert_eq!(f(24 + 4 * 8), 8.0);
        assert_eq!(f(24 + 36 + 8), 1.0);
        assert_eq!(u(24 + 72 + 8), 2);
    }

    #[test]
    fn frames_text_is_a_range_or_the_first_few() {
        assert_eq!(frames_text(&[0, 1, 2, 3]), "0..=3");
        assert_eq!(frames_text(&[0, 4, 8]), "0, 4, 8");
        assert_eq!(
            frames_text(&(0..40).step_by(2).collect::<Vec<_>>()),
            "0, 2, 4, 6, 8, 10, …"
        );
    }
}
