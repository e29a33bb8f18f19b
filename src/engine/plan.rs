//! Planning: which of the nodes a command needs are cached, and why the others must run;
//! the same walk as a run, without computing (`wavedb plan`, `explain`, `gc`, `submit`).

use serde::Serialize;

use super::exec::input_digests;
use super::outdir::{FilesState, files_state};
use super::{Graph, key::node_key};
use crate::cache::{ActionEntry, Store};

/// One row of `wavedb plan`.
#[derive(Debug, Clone, Serialize)]
pub struct PlanRow {
    /// Node id.
    pub id: String,
    /// Stage.
    pub stage: String,
    /// Kind.
    pub kind: String,
    /// Key, when every input is cached.
    pub key: Option<String>,
    /// `cached` or `run`.
    pub status: String,
    /// Why it must run.
    pub reason: String,
    /// For a node that writes files, after [`files`]: `current` when the output directory
    /// holds them as a run would write them, `write` when the run writes them, `unknown`
    /// while the node's key waits on inputs that must be computed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub files: Option<String>,
    /// Why its files must be written.
    #[serde(skip_serializing_if = "String::is_empty")]
    pub files_reason: String,
    /// The output's digest, when the store records it.
    #[serde(skip)]
    digest: Option<String>,
    /// The node's index in the graph planned.
    #[serde(skip)]
    node: usize,
}

/// A dry run: which needed nodes are cached and why the others must run.
pub fn plan(graph: &Graph, store: &Store, targets: &[usize]) -> Vec<PlanRow> {
    let order = graph.closure(targets);
    let mut digest: Vec<Option<String>> = vec![None; graph.nodes.len()];
    let mut history: Option<Vec<ActionEntry>> = None;
    let mut rows = Vec::new();
    for &i in &order {
        let node = &graph.nodes[i];
        let found = input_digests(node, &digest);
        let row = |key: Option<String>, status: &str, reason: String| PlanRow {
            id: node.meta.id.clone(),
            stage: node.meta.stage.clone(),
            kind: node.kind.name().into(),
            key,
            status: status.into(),
            reason,
            files: None,
            files_reason: String::new(),
            digest: None,
            node: i,
        };
        let inputs = match found {
            Ok(inputs) => inputs,
            Err(u) => {
                rows.push(row(
                    None,
                    "run",
                    format!(
                        "input {} will be computed (its output's digest is not known yet; \
                         should it be one this node was run with, the run reuses that)",
                        graph.nodes[u].meta.id
                    ),
                ));
                continue;
            }
        };
        let key = node_key(
            node.kind.name(),
            node.kind.version(),
            node.params.canonical(),
            &inputs,
        );
        match store.lookup(&key) {
            Some(e) if store.holds_output(&e) => {
                rows.push(PlanRow {
                    digest: Some(e.digest.clone()),
                    ..row(Some(key), "cached", String::new())
                });
                digest[i] = Some(e.digest);
            }
            Some(e) => {
                // Recomputing gives the recorded output again (outputs are deterministic), so
                // the dependents are looked up with its digest, as the run will.
                rows.push(PlanRow {
                    digest: Some(e.digest.clone()),
                    ..row(
                        Some(key),
                        "run",
                        "corrupt entry: its output blob is missing; recomputed to the digest it \
                         recorded"
                            .into(),
                    )
                });
                digest[i] = Some(e.digest);
            }
            None => {
                let hist = history.get_or_insert_with(|| store.entries());
                let reason = why_changed(hist, node, &inputs);
                rows.push(row(Some(key), "run", reason));
            }
        }
    }
    rows
}

/// Fills in [`PlanRow::files`] for the rows of `plan` against the output directory
/// `out_dir`, as the run decides (see `outdir::files_state`): files stand when they were
/// written for the node's key and from its output. A node that must compute is taken to give the
/// output its key gave before, as it does for a correct build.
pub fn files(graph: &Graph, rows: &mut [PlanRow], out_dir: &std::path::Path) {
    for r in rows {
        let node = &graph.nodes[r.node];
        if !node.kind.writes_files() {
            continue;
        }
        let Some(key) = &r.key else {
            r.files = Some("unknown".into());
            r.files_reason = "known once its inputs are computed".into();
            continue;
        };
        let state = files_state(
            out_dir,
            &node.meta.id,
            key,
            r.digest.as_deref(),
            node.kind.files_version(),
        );
        (r.files, r.files_reason) = match state {
            FilesState::Current { .. } => (Some("current".into()), String::new()),
            FilesState::Stale(why) => (Some("write".into()), why),
        };
    }
}

/// Explains a cache miss against the newest stored entry of the same node id (or stage).
pub fn why_changed(
    hist: &[ActionEntry],
    node: &super::Node,
    inputs: &[(u8, Vec<String>)],
) -> String {
    let Some(prev) = last_run(hist, node) else {
        return "not in cache".into();
    };
    if prev.kind_version != node.kind.version() {
        return format!(
            "kind version changed ({} -> {})",
            prev.kind_version,
            node.kind.version()
        );
    }
    let changed = diff_params(&prev.params, node.params.canonical(), "");
    if !changed.is_empty() {
        return format!("parameter {} changed", changed.join(", "));
    }
    let now: Vec<Vec<String>> = inputs.iter().map(|(_, d)| d.clone()).collect();
    if prev.inputs != now {
        let ports: Vec<&str> = node
            .kind
            .ports()
            .iter()
            .zip(prev.inputs.iter().zip(&now))
            .filter(|(_, (a, b))| a != b)
            .map(|(p, _)| p.name)
            .collect();
        return format!("input {} changed", ports.join(", "));
    }
    "not in cache".into()
}

/// The entry a node is compared with: its own last stored run, else its stage's newest.
pub fn last_run<'h>(hist: &'h [ActionEntry], node: &super::Node) -> Option<&'h ActionEntry> {
    let newest = |same: &dyn Fn(&ActionEntry) -> bool| {
        hist.iter().filter(|e| same(e)).max_by_key(|e| e.created)
    };
    newest(&|e| e.node == node.meta.id).or_else(|| newest(&|e| e.stage == node.meta.stage))
}

/// Dotted paths whose values differ between two canonical parameter objects.
pub fn diff_params(a: &serde_json::Value, b: &serde_json::Value, prefix: &str) -> Vec<String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            let mut out = Vec::new();
            for k in keys {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                match (x.get(k), y.get(k)) {
                    (Some(u), Some(v)) => out.extend(diff_params(u, v, &p)),
                    _ => out.push(p),
                }
            }
            out
        }
        _ if a == b => vec![],
        _ => vec![if prefix.is_empty() {
            "(all)".into()
        } else {
            prefix.to_string()
        }],
    }
}
