//! The commands behind the CLI: each loads a pipeline, opens the cache and calls the engine.
//! Errors are [`AppError`]s whose exit code the binary returns: 2 for bad input, 1 for a run
//! in which something failed.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::cache::{CacheError, Store};
use crate::durable::DirSync;
use crate::engine::Graph;
use crate::engine::exec::{self, Options, RunReport, Status};
use crate::engine::stale::{self, StaleNode};
use crate::pipeline::{ConfigError, Pipeline};
use crate::stages::facts::MemoryLimit;

pub mod panics;
mod report;

/// A command's failure.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// Bad input: exit code 2, nothing computed or written.
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// The cache cannot be used: exit code 2.
    #[error("{0}")]
    Cache(#[from] CacheError),
    /// Bad command-line usage detected after parsing: exit code 2.
    #[error("{0}")]
    Usage(String),
    /// Something ran and failed: exit code 1.
    #[error("{0}")]
    Failed(String),
    /// `run --node` was given a recipe or key this binary does not compute (another wavedb
    /// version, or a changed pipeline): exit code 2, nothing computed.
    #[error("{0}")]
    Mismatch(String),
}

impl AppError {
    /// The process exit code.
    pub fn exit_code(&self) -> i32 {
        match self {
            AppError::Failed(_) => 1,
            _ => 2,
        }
    }
}

/// Options shared by every command that reads a pipeline.
#[derive(Debug, Clone)]
pub struct Common {
    /// The pipeline file.
    pub pipeline: PathBuf,
    /// `--set` overrides.
    pub sets: Vec<String>,
    /// The cache directory.
    pub cache_dir: PathBuf,
}

/// Loads the pipeline and expands its graph, for nodes that run on this machine.
pub fn load(c: &Common) -> Result<Graph, AppError> {
    let p = Pipeline::load(&c.pipeline, &c.sets)?;
    Ok(Graph::build(p)?)
}

/// The plan of `targets` against the cache, read only: without a cache yet, every node of
/// their closure must run.
fn planned(c: &Common, g: &Graph, targets: &[usize]) -> Vec<crate::engine::plan::PlanRow> {
    crate::engine::plan::plan(g, &Store::read_only(&c.cache_dir), targets)
}

/// The nodes that plan `rows` (see [`planned`]) must compute.
fn computed_of(g: &Graph, rows: &[crate::engine::plan::PlanRow]) -> Vec<usize> {
    let index: std::collections::HashMap<&str, usize> = g
        .nodes
        .iter()
        .enumerate()
        .map(|(i, n)| (n.meta.id.as_str(), i))
        .collect();
    rows.iter()
        .filter(|r| r.status != "cached")
        .filter_map(|r| index.get(r.id.as_str()).copied())
        .collect()
}

/// The nodes a run of `targets` would compute: those of their closure that the cache (if there
/// is one yet) does not hold. Creates nothing.
pub fn to_compute(c: &Common, g: &Graph, targets: &[usize]) -> Vec<usize> {
    computed_of(g, &planned(c, g, targets))
}

/// Refuses, before anything is written, to compute `nodes` (see [`to_compute`]) when one could
/// not fit in this machine's memory.
pub fn fits_here(g: &Graph, nodes: &[usize]) -> Result<(), AppError> {
    let here = machine_memory().map(MemoryLimit::machine);
    Ok(g.check_memory(nodes, &|_| here.clone())?)
}

/// Bytes of physical memory of this machine, read once; `None` where that is unknown, and then
/// no node is refused for its size. The command layer reads it so that stages, which check
/// memory needs against it, never touch the file system.
pub fn machine_memory() -> Option<f64> {
    static MEMORY: std::sync::OnceLock<Option<f64>> = std::sync::OnceLock::new();
    *MEMORY.get_or_init(|| {
        std::fs::read_to_string("/proc/meminfo")
            .ok()
            .and_then(|t| mem_total(&t))
    })
}

/// `MemTotal` of a `/proc/meminfo` text, in bytes.
fn mem_total(meminfo: &str) -> Option<f64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024.0)
}

/// The nodes of the target stages (default: every sink).
pub fn targets(g: &Graph, stages: &[String]) -> Result<Vec<usize>, AppError> {
    if stages.is_empty() {
        return Ok(g.sinks());
    }
    let mut t = Vec::new();
    for s in stages {
        if g.pipeline.stage(s).is_none() {
            let names: Vec<&str> = g.pipeline.stages.iter().map(|s| s.name.as_str()).collect();
            return Err(AppError::Usage(format!(
                "--target {s}: no such stage; stages are: {}",
                names.join(", ")
            )));
        }
        t.extend(g.stage_nodes(s));
    }
    Ok(t)
}

fn find_node(g: &Graph, id: &str) -> Result<usize, AppError> {
    g.find(id).ok_or_else(|| {
        let ids: Vec<&str> = g.nodes.iter().map(|n| n.meta.id.as_str()).collect();
        let near: Vec<&str> = ids
            .iter()
            .copied()
            .filter(|i| i.split('[').next() == id.split('[').next())
            .collect();
        let list = if near.is_empty() { ids } else { near };
        AppError::Usage(format!(
            "no node `{id}` in this pipeline; nodes are: {}",
            list.join(", ")
        ))
    })
}

/// Checks for `run --node` as a scheduler's task runs it (see [`crate::submit`]).
#[derive(Debug, Clone, Default)]
pub struct NodeCheck {
    /// The node's recipe as the submitter computed it.
    pub expect_recipe: Option<String>,
    /// The node key as the submitter computed it.
    pub expect_key: Option<String>,
    /// How long to wait for the node's inputs to appear in the cache.
    pub wait_inputs: Duration,
}

/// `wavedb run`.
pub fn run(
    c: &Common,
    stages: &[String],
    node: Option<&str>,
    check: &NodeCheck,
    out: Option<&Path>,
    progress: bool,
) -> Result<RunReport, AppError> {
    let g = load(c)?;
    let out_dir = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| g.pipeline.output.clone());
    let (tg, only) = match node {
        Some(id) => {
            let i = find_node(&g, id)?;
            (vec![i], Some(i))
        }
        None => (targets(&g, stages)?, None),
    };
    // `--node` computes that node only (its inputs come from the cache).
    let computed = match only {
        Some(i) => to_compute(c, &g, &[i])
            .into_iter()
            .filter(|&n| n == i)
            .collect(),
        None => to_compute(c, &g, &tg),
    };
    fits_here(&g, &computed)?;
    // The output directory, then the cache; a refusal before the run removes the
    // directories this made, so a refused command leaves nothing behind.
    let made_out = crate::cache::create_dirs(&out_dir).map_err(|e| out_dir_error(&out_dir, e))?;
    let (store, made_cache) = Store::open_tracked(&c.cache_dir)
        .inspect_err(|_| crate::cache::remove_created(&made_out))?;
    let undo = |e: AppError| {
        crate::cache::remove_created(&made_cache);
        crate::cache::remove_created(&made_out);
        e
    };
    if let Some(i) = only {
        check_node(&g, &store, i, check).map_err(undo)?;
    }
    // Held while files are written, so a `clean` cannot remove them meanwhile.
    let _lock = crate::engine::outdir::lock(&out_dir, false)
        .map_err(|e| undo(AppError::Usage(e.to_string())))?;
    let opts = Options {
        out_dir: out_dir.clone(),
        progress,
        only,
        files: true,
        memo: None,
        known: None,
    };
    let started = Instant::now();
    let mut report = exec::run(&g, &store, &tg, &opts);
    let wall = started.elapsed();
    if only.is_none() {
        report.stale = stale::find(&g, &out_dir)
            .into_iter()
            .filter(|s| !s.files.is_empty())
            .map(|s| s.node)
            .collect();
        let record = RunRecord::new(c, &g, stages, &report);
        // Before run.json is replaced: the report tells what changed since the last run.
        let _ = report::write(&g, &report, &record, &out_dir, wall);
        if let Ok(bytes) = serde_json::to_vec_pretty(&record) {
            let _ = crate::durable::write(&out_dir.join(RUN_RECORD), &bytes, DirSync::Now);
        }
    }
    Ok(report)
}

/// The refusal of an output directory that cannot be made: which path is in the way, and what
/// to pass instead.
fn out_dir_error(dir: &Path, e: std::io::Error) -> AppError {
    let what = match dir.ancestors().find(|a| a.exists() && !a.is_dir()) {
        Some(file) => format!("{} is a file, not a directory", file.display()),
        None => e.to_string(),
    };
    AppError::Usage(format!(
        "cannot create the output directory {}: {what}; pass a writable directory with --out, \
         or change `output` in the pipeline's [pipeline] table",
        dir.display()
    ))
}

/// The file in the output directory that records the last run ([`RunRecord`]).
pub const RUN_RECORD: &str = "run.json";

/// What produced an output directory, as of its last run: the wavedb version, the pipeline
/// file (by content hash) and its overrides, the targets a partial run was limited to, and
/// every node that run needed with its kind version, key and output digest, so a result can
/// be traced to its exact computation (`wavedb explain`) and a rerun checked against it. Its
/// thread count and seconds vary between runs; keys and digests do not.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunRecord<'a> {
    /// wavedb's version.
    pub wavedb: String,
    /// The pipeline file as given.
    pub pipeline: String,
    /// blake3 of the pipeline file's bytes.
    pub pipeline_blake3: String,
    /// The `--set` overrides, in order.
    pub sets: Vec<String>,
    /// The `--target` stages; empty when the run computed every sink.
    pub targets: Vec<String>,
    /// Threads of the run (results do not depend on it).
    pub threads: usize,
    /// The run's nodes, in dependency order.
    pub nodes: &'a [exec::NodeRecord],
    /// Nodes the pipeline does not have whose files the output directory held after the run.
    pub stale: &'a [String],
}

impl<'a> RunRecord<'a> {
    fn new(c: &Common, g: &Graph, targets: &[String], r: &'a RunReport) -> RunRecord<'a> {
        RunRecord {
            wavedb: env!("CARGO_PKG_VERSION").to_string(),
            pipeline: c.pipeline.to_string_lossy().into_owned(),
            pipeline_blake3: blake3::hash(g.pipeline.source().as_bytes())
                .to_hex()
                .to_string(),
            sets: c.sets.clone(),
            targets: targets.to_vec(),
            threads: rayon::current_num_threads(),
            nodes: &r.nodes,
            stale: &r.stale,
        }
    }
}

/// What `wavedb clean` found, and removed unless it was a dry run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CleanReport {
    /// The output directory.
    pub out_dir: String,
    /// The nodes the pipeline does not have, with their files.
    pub stale: Vec<StaleNode>,
    /// What was removed; `None` for a dry run.
    pub removed: Option<stale::Removed>,
}

/// `wavedb clean`: removes from the output directory the files of nodes the pipeline (with
/// its `--set` overrides) does not have. Refused (nothing removed) when the directory holds
/// no wavedb outputs, when another process is writing there, or when some of the pipeline's
/// nodes have not written their files there yet (their files are unknown, so a stale node
/// listing the same paths could take them: run the pipeline first).
pub fn clean(c: &Common, out: Option<&Path>, dry_run: bool) -> Result<CleanReport, AppError> {
    let g = load(c)?;
    let out_dir = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| g.pipeline.output.clone());
    let shown = out_dir.display().to_string();
    if !crate::engine::outdir::holds_outputs(&out_dir) {
        return Err(AppError::Usage(format!(
            "{shown} holds no wavedb outputs (it has no .wavedb folder): give the output directory a run of {} wrote (its `output`, or the run's --out)",
            c.pipeline.display()
        )));
    }
    let _lock = crate::engine::outdir::lock(&out_dir, true)
        .map_err(|e| AppError::Usage(format!("{e}: clean it after the other process ends")))?;
    let unwritten = stale::unwritten(&g, &out_dir);
    if !dry_run && !unwritten.is_empty() {
        let n = unwritten.len();
        let (s, has, its) = if n == 1 {
            ("", "has", "its")
        } else {
            ("s", "have", "their")
        };
        return Err(AppError::Usage(format!(
            "{n} node{s} of this pipeline {has} not written {its} files to {shown} yet ({}), so {its} files are not known there and could be taken for stale ones: run the pipeline first (`wavedb run {}` with the same --set and --out; a node that fails writes no files), then clean",
            first_few(&unwritten),
            c.pipeline.display()
        )));
    }
    let found = stale::find(&g, &out_dir);
    let removed = (!dry_run).then(|| stale::remove(&out_dir, &found));
    Ok(CleanReport {
        out_dir: shown,
        stale: found,
        removed,
    })
}

/// The first three of `ids`, comma-separated, with `…` when there are more: for messages
/// that name nodes.
pub fn first_few(ids: &[String]) -> String {
    let mut text = ids
        .iter()
        .take(3)
        .map(String::as_str)
        .collect::<Vec<_>>()
        .join(", ");
    if ids.len() > 3 {
        text.push_str(", …");
    }
    text
}

/// The version guard and input wait of `run --node`: the recipe first (it needs no input),
/// then, once the inputs are cached or the wait is over, the key.
fn check_node(g: &Graph, store: &Store, i: usize, check: &NodeCheck) -> Result<(), AppError> {
    let node = &g.nodes[i];
    let versions = format!(
        "this wavedb is engine {}, kind `{}` version {}",
        env!("CARGO_PKG_VERSION"),
        node.kind.name(),
        node.kind.version()
    );
    if let Some(want) = &check.expect_recipe {
        let have = &crate::engine::key::recipes(g)[i];
        if have != want {
            return Err(AppError::Mismatch(format!(
                "{}: this binary computes recipe {have}, the submitter computed {want}: the node's engine or kind version, parameters or inputs differ ({versions}); run every task with the submitting wavedb and an unchanged pipeline file, then submit again",
                node.meta.id
            )));
        }
    }
    let start = Instant::now();
    let mut pause = Duration::from_millis(200);
    let rows = loop {
        let rows = crate::engine::plan::plan(g, store, &[i]);
        let inputs_cached = rows
            .iter()
            .all(|r| r.id == node.meta.id || r.status == "cached");
        if inputs_cached || start.elapsed() >= check.wait_inputs {
            break rows;
        }
        std::thread::sleep(pause.min(check.wait_inputs.saturating_sub(start.elapsed())));
        pause = (pause * 2).min(Duration::from_secs(5));
    };
    if let Some(want) = &check.expect_key {
        let have = rows
            .iter()
            .find(|r| r.id == node.meta.id)
            .and_then(|r| r.key.clone());
        if let Some(have) = have
            && &have != want
        {
            return Err(AppError::Mismatch(format!(
                "{}: this binary computes node key {have}, the submitter computed {want}: the node's engine or kind version, parameters or input data differ ({versions}); run every task with the submitting wavedb, then submit again",
                node.meta.id
            )));
        }
    }
    Ok(())
}

/// `wavedb plan`: with each node that writes files, whether a run would write them in the
/// output directory `out` (default: the pipeline's).
pub fn plan(
    c: &Common,
    stages: &[String],
    out: Option<&Path>,
) -> Result<Vec<crate::engine::plan::PlanRow>, AppError> {
    let g = load(c)?;
    let tg = targets(&g, stages)?;
    let mut rows = planned(c, &g, &tg);
    fits_here(&g, &computed_of(&g, &rows))?;
    let out_dir = out.map_or_else(|| g.pipeline.output.clone(), Path::to_path_buf);
    crate::engine::plan::files(&g, &mut rows, &out_dir);
    Ok(rows)
}

/// `wavedb explain`: a node's parameters, inputs and what differs from the last stored run.
pub fn explain(c: &Common, id: &str) -> Result<String, AppError> {
    let g = load(c)?;
    let i = find_node(&g, id)?;
    let store = Store::read_only(&c.cache_dir);
    let rows = crate::engine::plan::plan(&g, &store, &[i]);
    let node = &g.nodes[i];
    let mut s = String::new();
    s.push_str(&format!(
        "node     {}\nstage    {}\nkind     {} (version {})\n",
        node.meta.id,
        node.meta.stage,
        node.kind.name(),
        node.kind.version()
    ));
    let me = rows.last().expect("the node itself is planned");
    s.push_str(&format!(
        "key      {}\nstatus   {}{}\n",
        me.key.as_deref().unwrap_or("(inputs not cached yet)"),
        me.status,
        if me.reason.is_empty() {
            String::new()
        } else {
            format!(" ({})", me.reason)
        }
    ));
    s.push_str("params   ");
    s.push_str(
        &serde_json::to_string_pretty(node.params.canonical())
            .expect("json")
            .replace('\n', "\n         "),
    );
    s.push('\n');
    for (p, ups) in node.inputs.iter().enumerate() {
        s.push_str(&format!("input    {}:\n", node.kind.ports()[p].name));
        for &u in ups {
            let r = rows
                .iter()
                .find(|r| r.id == g.nodes[u].meta.id)
                .expect("inputs are planned");
            let d = r
                .key
                .as_deref()
                .and_then(|k| store.lookup(k))
                .map(|e| e.digest)
                .unwrap_or_else(|| "(not cached)".into());
            s.push_str(&format!("         {}  digest {}\n", g.nodes[u].meta.id, d));
        }
    }
    let hist = store.entries();
    match crate::engine::plan::last_run(&hist, node) {
        Some(e) if me.key.as_deref() == Some(e.key.as_str()) => {
            s.push_str("last run this very node (cached)\n")
        }
        Some(e) => {
            let d = crate::engine::plan::diff_params(&e.params, node.params.canonical(), "");
            s.push_str(&format!(
                "last run {} (key {}): {}\n",
                e.node,
                &e.key[..16],
                if d.is_empty() {
                    "same parameters; inputs differ".to_string()
                } else {
                    let shown = |v: &serde_json::Value, p: &str| {
                        let at = if p == "(all)" {
                            Some(v)
                        } else {
                            p.split('.').try_fold(v, |v, k| v.get(k))
                        };
                        let t = at.map_or("(unset)".to_string(), |x| x.to_string());
                        if t.chars().count() > 60 {
                            format!("{}…", t.chars().take(59).collect::<String>())
                        } else {
                            t
                        }
                    };
                    let each: Vec<String> = d
                        .iter()
                        .map(|p| {
                            format!(
                                "{p} {} -> {}",
                                shown(&e.params, p),
                                shown(node.params.canonical(), p)
                            )
                        })
                        .collect();
                    format!("parameters differ: {}", each.join(", "))
                }
            ));
        }
        None => s.push_str("last run none stored for this stage\n"),
    }
    Ok(s)
}

/// `wavedb export`: computes the node if needed, then writes it in `format` under `out`.
pub fn export(c: &Common, id: &str, format: &str, out: &Path) -> Result<Vec<PathBuf>, AppError> {
    let g = load(c)?;
    let i = find_node(&g, id)?;
    let node = &g.nodes[i];
    if !node.kind.export_formats().contains(&format) {
        let formats = node.kind.export_formats();
        return Err(AppError::Usage(if formats.is_empty() {
            format!(
                "kind `{}` exports nothing, so not `{format}`: its files are written into the \
                 output directory by `wavedb run`",
                node.kind.name()
            )
        } else {
            format!(
                "kind `{}` exports {}; not `{format}`",
                node.kind.name(),
                formats.join(", ")
            )
        }));
    }
    fits_here(&g, &to_compute(c, &g, &[i]))?;
    let store = Store::open(&c.cache_dir)?;
    // Computes what the export needs and stores it, but writes no node's files: the export's
    // target is the one path this command writes.
    let opts = Options {
        out_dir: g.pipeline.output.clone(),
        progress: false,
        only: None,
        files: false,
        memo: None,
        known: None,
    };
    let (report, output) = exec::run_and_load(&g, &store, i, &opts);
    if let Some(f) = report.nodes.iter().find(|n| n.status == Status::Failed) {
        return Err(AppError::Failed(format!(
            "{}: {}",
            f.id,
            f.error.clone().unwrap_or_default()
        )));
    }
    let output = output.map_err(AppError::Failed)?;
    let arts = node
        .kind
        .export(&output, format)
        .map_err(|e| AppError::Failed(e.to_string()))?;
    // A single-file export to a path with an extension writes that file; otherwise `out` is a
    // directory.
    if arts.len() == 1 && out.extension().is_some() {
        crate::durable::write(out, &arts[0].bytes, DirSync::Now)
            .map_err(|e| AppError::Failed(format!("cannot write {}: {e}", out.display())))?;
        return Ok(vec![out.to_path_buf()]);
    }
    crate::engine::outdir::write_artifacts(out, &arts).map_err(AppError::Failed)
}

/// `wavedb cache gc`: keeps what `pipelines` reach (when given), then trims to `max_bytes`.
pub fn gc(
    cache_dir: &Path,
    pipelines: &[PathBuf],
    sets: &[String],
    max_bytes: Option<u64>,
) -> Result<crate::cache::GcReport, AppError> {
    let store = Store::open_existing(cache_dir)?;
    let keep = if pipelines.is_empty() {
        None
    } else {
        let mut keep = BTreeSet::new();
        for p in pipelines {
            let g = load(&Common {
                pipeline: p.clone(),
                sets: sets.to_vec(),
                cache_dir: cache_dir.to_path_buf(),
            })?;
            for r in crate::engine::plan::plan(&g, &store, &(0..g.nodes.len()).collect::<Vec<_>>())
            {
                if let Some(k) = r.key {
                    keep.insert(k);
                }
            }
        }
        Some(keep)
    };
    Ok(store.gc(keep.as_ref(), max_bytes))
}

/// Parses sizes like `500M`, `2G`, `1024`.
pub fn parse_size(s: &str) -> Result<u64, String> {
    let s = s.trim();
    let (num, mult) = match s.char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => {
            let m = match c.to_ascii_uppercase() {
                'K' => 1u64 << 10,
                'M' => 1 << 20,
                'G' => 1 << 30,
                'T' => 1 << 40,
                _ => {
                    return Err(format!(
                        "`{s}`: use a number with an optional K, M, G or T suffix"
                    ));
                }
            };
            (&s[..i], m)
        }
        _ => (s, 1),
    };
    num.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| *v >= 0.0 && v.is_finite())
        .map(|v| (v * mult as f64) as u64)
        .ok_or_else(|| format!("`{s}`: use a number with an optional K, M, G or T suffix"))
}

#[cfg(test)]
mod tests {
    #[test]
    fn first_few_names_three_and_says_when_there_are_more() {
        let ids = |n: usize| (1..=n).map(|k| format!("n{k}")).collect::<Vec<_>>();
        assert_eq!(super::first_few(&ids(1)), "n1");
        assert_eq!(super::first_few(&ids(3)), "n1, n2, n3");
        assert_eq!(super::first_few(&ids(4)), "n1, n2, n3, …");
    }

    #[test]
    fn meminfo_gives_bytes() {
        let text = "MemTotal:       24596472 kB\nMemFree:         1000 kB\n";
        assert_eq!(super::mem_total(text), Some(24596472.0 * 1024.0));
        assert_eq!(super::mem_total("MemFree: 1 kB\n"), None);
        assert_eq!(super::mem_total("MemTotal: lots kB\n"), None);
        #[cfg(target_os = "linux")]
        {
            let m = super::machine_memory().expect("/proc/meminfo gives MemTotal");
            assert!(m > 256e6 && m < 64e12, "{m}");
        }
    }
}
