//! The engine: expands a [`Pipeline`] into a graph of nodes, keys them, and runs what is
//! missing from the [`Store`](crate::cache::Store), in parallel, demand-driven.
//!
//! Node expansion: a stage's own sweeps form a cartesian product of variants. Over an input
//! port that **maps**, a stage gets one node per compatible upstream node (nodes agree on every
//! sweep axis they share: a natural join, so diamonds pair the same member); over a port that
//! **gathers**, one node per group of upstream nodes that differ only on member axes (a database
//! has members); over a port that takes **all**, every upstream node. A node id lists its axis
//! values: `simulate[column_height=0.35]`, `select[alpha=0.7,slices=10]`.
//!
//! Every node's parameters are checked, then its plan-time facts ([`crate::stages::facts`])
//! derived from its inputs' facts, in dependency order: a parameter that contradicts an
//! upstream stage's is refused here, with the same located diagnostics, before anything runs.
//!
//! Architecture invariant: the engine never looks inside an output. Outputs reach kinds as
//! [`Output`](crate::stages::Output) values and the store as bytes; what a kind computes is the kind's business.

pub mod exec;
pub mod key;
pub mod outdir;
pub mod plan;
pub mod stale;

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

use crate::pipeline::{Axis, ConfigError, Pipeline, Role, StageDef, path_string, set_at};
use crate::stages::facts::{MemoryLimit, MemoryNeed, fits_memory};
use crate::stages::{self, Conflict, Facts, Kind, Params, PlanCtx, PortMode};

pub use crate::node::{NodeMeta, SweepSite, sanitize};

/// One node of the graph.
pub struct Node {
    /// Identity.
    pub meta: NodeMeta,
    /// Its kind.
    pub kind: &'static dyn Kind,
    /// Its parameters, checked by its kind: typed, and canonical for the key.
    pub params: Params,
    /// Upstream node indices per port.
    pub inputs: Vec<Vec<usize>>,
    /// Output not stored (the stage's `ephemeral = true` or the kind's choice).
    pub ephemeral: bool,
    /// What plan time knows of its output ([`Kind::facts`]); never part of the key.
    pub facts: Facts,
    /// What the node must hold in memory while it computes, from its kind's facts.
    pub memory: Option<MemoryNeed>,
    coords: BTreeMap<usize, usize>,
}

/// The expanded pipeline. Nodes are in dependency order: inputs have smaller indices.
pub struct Graph {
    /// The pipeline it came from.
    pub pipeline: Pipeline,
    /// All sweep axes, in stage order.
    pub axes: Vec<Axis>,
    /// Nodes in dependency order. Shared, so that a graph built again with some stages
    /// unchanged ([`Graph::build_reusing`]) takes theirs as they are.
    pub nodes: Vec<Arc<Node>>,
}

impl Graph {
    /// Expands and validates every node of `pipeline`. Every parameter of every variant is
    /// checked here, before anything runs (the memory the nodes need is checked by
    /// [`Graph::check_memory`], for the nodes a command will compute).
    pub fn build(pipeline: Pipeline) -> Result<Graph, ConfigError> {
        Self::build_with(pipeline, None)
    }

    /// [`Graph::build`], taking from `base` the nodes of every leading stage whose definition
    /// (kind, inputs, parameters, sweeps) is the same in both pipelines instead of making and
    /// checking them again: stage by stage, build makes a stage's nodes from its definition
    /// and its inputs' nodes alone, so those are the nodes it would make. The first stage
    /// that differs, and every stage after it, is built and checked as by `build`. The editor
    /// builds each edit's graph so, from the graph it started with.
    pub fn build_reusing(pipeline: Pipeline, base: &Graph) -> Result<Graph, ConfigError> {
        Self::build_with(pipeline, Some(base))
    }

    fn build_with(pipeline: Pipeline, mut base: Option<&Graph>) -> Result<Graph, ConfigError> {
        let mut axes: Vec<Axis> = Vec::new();
        let mut nodes: Vec<Arc<Node>> = Vec::new();
        let mut by_stage: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        for (si, stage) in pipeline.stages.iter().enumerate() {
            if let Some(b) = base {
                if b.pipeline.stages.get(si) == Some(stage) {
                    // The same stage after the same stages: its nodes follow theirs in both.
                    let ids: Vec<usize> = (nodes.len()..b.nodes.len())
                        .take_while(|&i| b.nodes[i].meta.stage == stage.name)
                        .collect();
                    nodes.extend(ids.iter().map(|&i| b.nodes[i].clone()));
                    axes.extend(stage.axes.iter().cloned());
                    by_stage.insert(stage.name.clone(), ids);
                    continue;
                }
                base = None;
            }
            let key = format!("stages.{}", stage.name);
            let kind = stage_kind(&pipeline, stage, &key)?;
            let input_kinds: Vec<&str> = stage
                .inputs
                .iter()
                .map(|n| {
                    pipeline
                        .stage(n)
                        .expect("inputs were checked by the parser")
                        .kind
                        .as_str()
                })
                .collect();
            let combos = combine_inputs(kind, stage, &by_stage, &nodes, &axes);
            // The stage's own sweeps.
            let first_axis = axes.len();
            axes.extend(stage.axes.iter().cloned());
            // A database-size sweep makes no nodes of its own: its values pick members where
            // they are gathered, so the members its counts share are one node each.
            let own: Vec<usize> = (first_axis..axes.len())
                .filter(|&a| axes[a].thins.is_none())
                .collect();
            check_node_count(&pipeline, &key, &axes, &own, nodes.len(), combos.len())?;
            let (variants, checked) =
                check_variants(&pipeline, &key, kind, stage, &axes, &own, &input_kinds)?;
            let ids = make_nodes(
                &mut nodes, kind, stage, &axes, &own, &combos, &variants, &checked,
            );
            derive_facts(&pipeline, &key, &mut nodes, &ids)?;
            by_stage.insert(stage.name.clone(), ids);
        }
        ungathered_sizes(&pipeline, &axes, &nodes)?;
        Ok(Graph {
            pipeline,
            axes,
            nodes,
        })
    }

    /// Index of the node with id `id`.
    pub fn find(&self, id: &str) -> Option<usize> {
        self.nodes.iter().position(|n| n.meta.id == id)
    }

    /// The metadata of node `i`'s inputs, per port (what a kind's `Ctx` shows).
    pub fn input_metas(&self, i: usize) -> Vec<Vec<&NodeMeta>> {
        self.nodes[i]
            .inputs
            .iter()
            .map(|ups| ups.iter().map(|&u| &self.nodes[u].meta).collect())
            .collect()
    }

    /// Refuses the first of `nodes` (those a command will compute) whose memory need exceeds
    /// `limit(node)`: this machine's memory, or the node's job request. The diagnostic is
    /// located like a cross-stage conflict's, at the key to change.
    pub fn check_memory(
        &self,
        nodes: &[usize],
        limit: &dyn Fn(&Node) -> Option<MemoryLimit>,
    ) -> Result<(), ConfigError> {
        for &i in nodes {
            let n = &self.nodes[i];
            let Some(need) = &n.memory else { continue };
            fits_memory(need, limit(n).as_ref()).map_err(|c| {
                conflict_error(
                    &self.pipeline,
                    &format!("stages.{}", n.meta.stage),
                    &n.meta.id,
                    c,
                )
            })?;
        }
        Ok(())
    }

    /// Nodes of stage `stage`.
    pub fn stage_nodes(&self, stage: &str) -> Vec<usize> {
        (0..self.nodes.len())
            .filter(|&i| self.nodes[i].meta.stage == stage)
            .collect()
    }

    /// Nodes nothing else consumes.
    pub fn sinks(&self) -> Vec<usize> {
        let mut used = vec![false; self.nodes.len()];
        for n in &self.nodes {
            for &u in n.inputs.iter().flatten() {
                used[u] = true;
            }
        }
        (0..self.nodes.len()).filter(|&i| !used[i]).collect()
    }

    /// The targets plus everything they depend on, in dependency order.
    pub fn closure(&self, targets: &[usize]) -> Vec<usize> {
        let mut need = vec![false; self.nodes.len()];
        let mut stack: Vec<usize> = targets.to_vec();
        while let Some(i) = stack.pop() {
            if !need[i] {
                need[i] = true;
                stack.extend(self.nodes[i].inputs.iter().flatten().copied());
            }
        }
        (0..self.nodes.len()).filter(|&i| need[i]).collect()
    }
}

/// The diagnostic for a [`Conflict`] of node `id` of the stage at `key`: located at the
/// offending key, naming the node and where each upstream value it conflicts with is set.
fn conflict_error(p: &Pipeline, key: &str, id: &str, c: Conflict) -> ConfigError {
    let path = if c.path.is_empty() {
        key.to_string()
    } else {
        format!("{key}.{}", c.path)
    };
    let mut msg = format!("{} (node `{id}`", c.message);
    for s in &c.upstream {
        let (at, exact) = p.locate(&s.key);
        if exact {
            msg.push_str(&format!("; `{}` of `{}` is set at {at}", s.key, s.node));
        } else {
            msg.push_str(&format!(
                "; `{}` of `{}` is not set in the file, so its default applies (see {at})",
                s.key, s.node
            ));
        }
    }
    msg.push(')');
    p.error(&path, msg)
}

/// Axis index → value index: where a node sits in the sweeps.
type Coords = BTreeMap<usize, usize>;

/// Phase 1 of [`Graph::build`]: the stage's kind, and its inputs against the kind's ports.
fn stage_kind(
    pipeline: &Pipeline,
    stage: &StageDef,
    key: &str,
) -> Result<&'static dyn Kind, ConfigError> {
    let Some(kind) = stages::kind(&stage.kind) else {
        return Err(pipeline.error(
            &format!("{key}.kind"),
            format!(
                "unknown kind `{}`; kinds are: {}",
                stage.kind,
                stages::kind_names().join(", ")
            ),
        ));
    };
    let ports = kind.ports();
    let takes = || {
        let want: Vec<String> = ports
            .iter()
            .map(|p| format!("a `{}` stage", p.kinds.join("` or `")))
            .collect();
        format!(
            "kind `{}` takes {} input(s): [{}]",
            stage.kind,
            ports.len(),
            if want.is_empty() {
                "none".to_string()
            } else {
                want.join(", ")
            }
        )
    };
    // `input = [...]` and the like: a misspelling of `inputs`, which would otherwise
    // read as a missing list.
    if stage.inputs.is_empty()
        && !ports.is_empty()
        && let Some(k) = stage
            .params
            .keys()
            .find(|k| k.to_ascii_lowercase().starts_with("input"))
    {
        return Err(pipeline.error(
            &format!("{key}.{k}"),
            format!(
                "unknown key `{k}`: upstream stages go in `inputs = [...]`; {}",
                takes()
            ),
        ));
    }
    if stage.inputs.len() != ports.len() {
        return Err(pipeline.error(&format!("{key}.inputs"), takes()));
    }
    for (i, (port, input)) in ports.iter().zip(&stage.inputs).enumerate() {
        let up = pipeline
            .stage(input)
            .expect("inputs were checked by the parser");
        if !port.kinds.contains(&up.kind.as_str()) {
            return Err(pipeline.error(
                &format!("{key}.inputs[{i}]"),
                format!(
                    "input `{}` ({}) must be a stage of kind `{}`",
                    port.name,
                    up.kind,
                    port.kinds.join("` or `")
                ),
            ));
        }
    }
    Ok(kind)
}

/// Phase 2 of [`Graph::build`]: the combinations of upstream nodes, port by port, each with
/// the coordinates it fixes.
fn combine_inputs(
    kind: &dyn Kind,
    stage: &StageDef,
    by_stage: &BTreeMap<String, Vec<usize>>,
    nodes: &[Arc<Node>],
    axes: &[Axis],
) -> Vec<(Coords, Vec<Vec<usize>>)> {
    let ports = kind.ports();
    let thin = thinnings(axes);
    let mut combos: Vec<(Coords, Vec<Vec<usize>>)> = vec![(BTreeMap::new(), vec![])];
    for (port, input) in ports.iter().zip(&stage.inputs) {
        let ups = &by_stage[input];
        let mut next = Vec::new();
        if port.mode == PortMode::All {
            for (coords, ins) in &combos {
                let mut i = ins.clone();
                i.push(ups.clone());
                next.push((coords.clone(), i));
            }
            combos = next;
            continue;
        }
        // What a combination may join: each upstream node (map), or each group of members
        // (gather), with the coordinates it fixes. Candidates are looked up by the axes they
        // share instead of trying every pair, which made wide sweeps quadratic.
        let candidates: Vec<(Coords, Vec<usize>)> = match port.mode {
            PortMode::Gather => gather_groups(nodes, axes, ups),
            _ => ups
                .iter()
                .map(|&u| (nodes[u].coords.clone(), vec![u]))
                .collect(),
        };
        let mut index = JoinIndex::new(candidates.iter().map(|c| c.0.clone()));
        for (coords, ins) in &combos {
            for k in index.matching(coords) {
                let (fixed, members) = &candidates[k];
                let mut c = coords.clone();
                c.extend(fixed.iter().map(|(a, v)| (*a, *v)));
                if outside_its_database(&thin, &c) {
                    continue;
                }
                let mut i = ins.clone();
                i.push(members.clone());
                next.push((c, i));
            }
        }
        combos = next;
    }
    combos
}

/// Phase 3 of [`Graph::build`]: every combination of the stage's own sweep values, with its
/// parameters checked into canonical form.
fn check_variants(
    pipeline: &Pipeline,
    key: &str,
    kind: &dyn Kind,
    stage: &StageDef,
    axes: &[Axis],
    own: &[usize],
    input_kinds: &[&str],
) -> Result<(Vec<Vec<usize>>, Vec<Params>), ConfigError> {
    let variants = product(
        &own.iter()
            .map(|&a| axes[a].values.len())
            .collect::<Vec<_>>(),
    );
    let check = |v: &[usize]| -> Result<Params, ConfigError> {
        let mut params = stage.params.clone();
        for (&a, &vi) in own.iter().zip(v) {
            for (path, x) in axes[a].paths.iter().zip(&axes[a].values[vi]) {
                set_at(&mut params, path, x.clone());
            }
        }
        let params = toml::Value::Table(params);
        reject_non_finite(pipeline, key, &params, &mut Vec::new())?;
        kind.check(&params)
            .and_then(|c| kind.check_inputs(&c, input_kinds).map(|()| c))
            .map_err(|inv| {
                let path = if inv.path.is_empty() {
                    key.to_string()
                } else {
                    format!("{key}.{}", inv.path)
                };
                pipeline.error(&path, inv.message)
            })
    };
    let mut checked: Vec<Params> = Vec::with_capacity(variants.len());
    for (k, v) in variants.iter().enumerate() {
        match check(v) {
            Ok(c) => checked.push(c),
            Err(mut e) => {
                // The variant is named when the fault is its own: when another variant passes
                // (one before it did, or one that differs from it in one sweep's value).
                let others_pass = k > 0
                    || (0..v.len())
                        .flat_map(|p| {
                            (0..axes[own[p]].values.len())
                                .filter(move |&j| j != v[p])
                                .map(move |j| {
                                    let mut w = v.clone();
                                    w[p] = j;
                                    w
                                })
                        })
                        .take(VARIANTS_TRIED)
                        .any(|w| check(&w).is_ok());
                if others_pass {
                    let label: Vec<String> = own
                        .iter()
                        .zip(v)
                        .map(|(&a, &vi)| {
                            format!("{}={}", axes[a].label, values_text(&axes[a].values[vi]))
                        })
                        .collect();
                    e.message = format!("{} (in the sweep variant {})", e.message, label.join(","));
                }
                return Err(e);
            }
        }
    }
    Ok((variants, checked))
}

/// Phase 4 of [`Graph::build`]: one node per input combination and variant; returns their
/// indices.
#[allow(clippy::too_many_arguments)]
fn make_nodes(
    nodes: &mut Vec<Arc<Node>>,
    kind: &'static dyn Kind,
    stage: &StageDef,
    axes: &[Axis],
    own: &[usize],
    combos: &[(Coords, Vec<Vec<usize>>)],
    variants: &[Vec<usize>],
    checked: &[Params],
) -> Vec<usize> {
    let mut ids = Vec::new();
    for (coords, ins) in combos {
        for (v, canon) in variants.iter().zip(checked) {
            let mut c = coords.clone();
            c.extend(own.iter().zip(v).map(|(a, vi)| (*a, *vi)));
            let meta = meta_for(&stage.name, axes, &c);
            ids.push(nodes.len());
            nodes.push(Arc::new(Node {
                meta,
                kind,
                params: canon.clone(),
                inputs: ins.clone(),
                ephemeral: stage.ephemeral || kind.ephemeral(),
                facts: Facts::default(),
                memory: None,
                coords: c,
            }));
        }
    }
    ids
}

/// Phase 5 of [`Graph::build`]: each new node's facts from its inputs' (already derived,
/// since inputs come first), so every member and variant of every sweep is checked.
fn derive_facts(
    pipeline: &Pipeline,
    key: &str,
    nodes: &mut [Arc<Node>],
    ids: &[usize],
) -> Result<(), ConfigError> {
    // Cross-stage checks: each node's facts from its inputs' (already derived, since
    // inputs come first), so every member and variant of every sweep is checked.
    for &i in ids {
        let n = &nodes[i];
        let inputs: Vec<Vec<&Facts>> = n
            .inputs
            .iter()
            .map(|ups| ups.iter().map(|&u| &nodes[u].facts).collect())
            .collect();
        let ctx = PlanCtx {
            node: &n.meta,
            inputs: n
                .inputs
                .iter()
                .map(|ups| ups.iter().map(|&u| &nodes[u].meta).collect())
                .collect(),
        };
        let mut facts = n
            .kind
            .facts(&ctx, &n.params, &inputs)
            .map_err(|c| conflict_error(pipeline, key, &n.meta.id, c))?;
        let n = Arc::get_mut(&mut nodes[i]).expect("a node just made is not shared");
        n.memory = facts.memory.take();
        n.facts = facts;
    }
    Ok(())
}

/// A database size that no gather splits by would make no variant at all: its members would
/// stand together, silently. Refused at the count sweep.
fn ungathered_sizes(
    pipeline: &Pipeline,
    axes: &[Axis],
    nodes: &[Arc<Node>],
) -> Result<(), ConfigError> {
    for (t, a) in axes.iter().enumerate() {
        if a.thins.is_none() || nodes.iter().any(|n| n.coords.contains_key(&t)) {
            continue;
        }
        let key = a.paths.first().map_or_else(
            || format!("stages.{}", a.stage),
            |p| format!("stages.{}.{}", a.stage, path_string(p)),
        );
        return Err(pipeline.error(
            &key,
            format!(
                "the database size `{}` is swept, but no stage gathers the members of `{}` into \
                 a database: sweep the count of a member range whose stage a gather (`features`, \
                 `mesh`) collects, or give a plain count",
                a.label, a.stage
            ),
        ));
    }
    Ok(())
}

/// Each database-size axis, the member axis it thins and the members each of its values
/// keeps ([`crate::pipeline::Thinning`]), by axis index.
fn thinnings(axes: &[Axis]) -> Vec<Thin<'_>> {
    axes.iter()
        .enumerate()
        .filter_map(|(t, a)| {
            let th = a.thins.as_ref()?;
            let m = axes.iter().position(|m| m.label == th.members)?;
            Some((t, m, th.keep.as_slice()))
        })
        .collect()
}

/// A database-size axis, the member axis it thins, and the members each value keeps.
type Thin<'a> = (usize, usize, &'a [Vec<usize>]);

/// Whether coordinates `c` put a member into a database-size variant that does not keep it:
/// a node that maps both a member and a gathered database joins only its own members.
fn outside_its_database(thin: &[Thin<'_>], c: &Coords) -> bool {
    thin.iter()
        .any(|&(t, m, keep)| match (c.get(&t), c.get(&m)) {
            (Some(&s), Some(v)) => keep[s].binary_search(v).is_err(),
            _ => false,
        })
}

/// The members of a gathering port's upstream nodes grouped by their variant coordinates, in
/// order of first appearance; a database-size sweep over their member axis splits each group
/// into the members each of its values keeps.
fn gather_groups(nodes: &[Arc<Node>], axes: &[Axis], ups: &[usize]) -> Vec<(Coords, Vec<usize>)> {
    let mut groups: Vec<(Coords, Vec<usize>)> = Vec::new();
    let mut at: HashMap<Coords, usize> = HashMap::new();
    for &u in ups {
        let proj: Coords = nodes[u]
            .coords
            .iter()
            .filter(|(a, _)| axes[**a].role == Role::Variant)
            .map(|(a, v)| (*a, *v))
            .collect();
        match at.get(&proj) {
            Some(&g) => groups[g].1.push(u),
            None => {
                at.insert(proj.clone(), groups.len());
                groups.push((proj, vec![u]));
            }
        }
    }
    for (t, m, keep) in thinnings(axes) {
        let has_member = |g: &[usize]| g.iter().any(|&u| nodes[u].coords.contains_key(&m));
        groups = groups
            .into_iter()
            .flat_map(|(fixed, members)| {
                if fixed.contains_key(&t) || !has_member(&members) {
                    return vec![(fixed, members)];
                }
                keep.iter()
                    .enumerate()
                    .map(|(s, kept)| {
                        let mut f = fixed.clone();
                        f.insert(t, s);
                        let picked = members
                            .iter()
                            .copied()
                            .filter(|&u| {
                                nodes[u]
                                    .coords
                                    .get(&m)
                                    .is_none_or(|v| kept.binary_search(v).is_ok())
                            })
                            .collect();
                        (f, picked)
                    })
                    .collect()
            })
            .collect();
    }
    groups
}

/// Coordinates `a` and `b` agree on every axis both have.
#[cfg(test)]
fn compatible(a: &Coords, b: &Coords) -> bool {
    b.iter().all(|(k, v)| a.get(k).is_none_or(|x| x == v))
}

/// The items (coordinates) compatible with a query, found through hash indexes on the axes
/// they share with it, in item order: the same answer as testing every item, in time
/// proportional to the answer.
struct JoinIndex {
    items: Vec<Coords>,
    /// Items grouped by the axes they have.
    by_axes: Vec<(Vec<usize>, Vec<usize>)>,
    /// For (group, axes shared with a query): item positions by their values on those axes.
    built: HashMap<(usize, Vec<usize>), ByValues>,
}

/// Item positions by their values on some axes.
type ByValues = HashMap<Vec<usize>, Vec<usize>>;

impl JoinIndex {
    fn new(items: impl Iterator<Item = Coords>) -> JoinIndex {
        let items: Vec<Coords> = items.collect();
        let mut by_axes: Vec<(Vec<usize>, Vec<usize>)> = Vec::new();
        for (k, c) in items.iter().enumerate() {
            let axes: Vec<usize> = c.keys().copied().collect();
            match by_axes.iter_mut().find(|g| g.0 == axes) {
                Some(g) => g.1.push(k),
                None => by_axes.push((axes, vec![k])),
            }
        }
        JoinIndex {
            items,
            by_axes,
            built: HashMap::new(),
        }
    }

    /// Positions of the items compatible with `q`, ascending.
    fn matching(&mut self, q: &Coords) -> Vec<usize> {
        let mut out = Vec::new();
        for (g, (axes, members)) in self.by_axes.iter().enumerate() {
            let shared: Vec<usize> = axes.iter().copied().filter(|a| q.contains_key(a)).collect();
            let items = &self.items;
            let index = self.built.entry((g, shared.clone())).or_insert_with(|| {
                let mut m = ByValues::new();
                for &k in members {
                    m.entry(shared.iter().map(|a| items[k][a]).collect())
                        .or_default()
                        .push(k);
                }
                m
            });
            let want: Vec<usize> = shared.iter().map(|a| q[a]).collect();
            if let Some(found) = index.get(&want) {
                out.extend_from_slice(found);
            }
        }
        out.sort_unstable();
        out
    }
}

/// The most nodes a pipeline may expand to. Far above any useful sweep (a thousand-member
/// database with a hundred variants downstream of it stays well below), it bounds the time and
/// memory a mistyped sweep can cost before anything runs.
pub const MAX_NODES: usize = 100_000;

/// How many other variants (each differing from it in one sweep's value) a refused first
/// variant is compared with to tell whether the fault lies in its sweep values.
const VARIANTS_TRIED: usize = 64;

/// Refuses a stage whose sweeps would take the graph past [`MAX_NODES`], before any is made:
/// `so_far` nodes exist, and each of the stage's `combos` of inputs gets one node per
/// combination of its own axes `own`.
fn check_node_count(
    pipeline: &Pipeline,
    key: &str,
    axes: &[Axis],
    own: &[usize],
    so_far: usize,
    combos: usize,
) -> Result<(), ConfigError> {
    let sizes: Vec<usize> = own.iter().map(|&a| axes[a].values.len()).collect();
    let total = sizes
        .iter()
        .try_fold(combos, |n, &k| n.checked_mul(k))
        .and_then(|n| n.checked_add(so_far));
    if total.is_some_and(|t| t <= MAX_NODES) {
        return Ok(());
    }
    let count = total.map_or_else(|| "more than 2^64".to_string(), |t| t.to_string());
    let mut factors: Vec<String> = Vec::new();
    if combos > 1 {
        factors.push(format!("{combos} combinations of its inputs"));
    }
    factors.extend(
        own.iter()
            .map(|&a| format!("{} values of {}", axes[a].values.len(), axes[a].label)),
    );
    let at = own
        .iter()
        .max_by_key(|&&a| axes[a].values.len())
        .map_or(key.to_string(), |&a| {
            format!("{key}.{}", crate::pipeline::path_string(&axes[a].paths[0]))
        });
    Err(pipeline.error(
        &at,
        format!(
            "the pipeline would expand to {count} nodes ({so_far} before this stage, then {}), \
             more than the limit of {MAX_NODES}: sweep fewer values",
            factors.join(" × ")
        ),
    ))
}

fn product(sizes: &[usize]) -> Vec<Vec<usize>> {
    let mut out = vec![vec![]];
    for &n in sizes {
        let mut next = Vec::with_capacity(out.len() * n);
        for p in &out {
            for i in 0..n {
                let mut q = p.clone();
                q.push(i);
                next.push(q);
            }
        }
        out = next;
    }
    out
}

/// The text of a sweep value (several joined by `+` for zipped sweeps) in node ids.
pub fn values_text(v: &[toml::Value]) -> String {
    v.iter().map(value_text).collect::<Vec<_>>().join("+")
}

/// The text of one sweep value.
pub fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Float(f) => format!("{f}"),
        other => other.to_string(),
    }
}

fn meta_for(stage: &str, axes: &[Axis], coords: &BTreeMap<usize, usize>) -> NodeMeta {
    let c: Vec<(String, String)> = coords
        .iter()
        .map(|(&a, &v)| (axes[a].label.clone(), values_text(&axes[a].values[v])))
        .collect();
    let sweeps = coords
        .keys()
        .map(|&a| SweepSite {
            stage: axes[a].stage.clone(),
            keys: axes[a]
                .paths
                .iter()
                .map(|path| format!("stages.{}.{}", axes[a].stage, path_string(path)))
                .collect(),
        })
        .collect();
    let id = if c.is_empty() {
        stage.to_string()
    } else {
        let inner: Vec<String> = c.iter().map(|(l, v)| format!("{l}={v}")).collect();
        format!("{stage}[{}]", inner.join(","))
    };
    let dir = |role: Role| -> String {
        let parts: Vec<String> = coords
            .iter()
            .filter(|(a, _)| axes[**a].role == role)
            .map(|(&a, &v)| format!("{}-{}", axes[a].label, values_text(&axes[a].values[v])))
            .collect();
        sanitize(&parts.join("_"))
    };
    let variant = if coords.keys().any(|a| axes[*a].role == Role::Variant) {
        dir(Role::Variant)
    } else {
        "default".into()
    };
    let member = if coords.keys().any(|a| axes[*a].role == Role::Member) {
        dir(Role::Member)
    } else {
        String::new()
    };
    NodeMeta {
        id,
        stage: stage.to_string(),
        coords: c,
        sweeps,
        variant,
        member,
    }
}

fn reject_non_finite(
    p: &Pipeline,
    key: &str,
    v: &toml::Value,
    path: &mut Vec<crate::pipeline::PathSeg>,
) -> Result<(), ConfigError> {
    use crate::pipeline::PathSeg;
    match v {
        toml::Value::Float(f) if !f.is_finite() => Err(p.error(
            &format!("{key}.{}", path_string(path)),
            format!("{f} is not allowed: parameters must be finite numbers"),
        )),
        toml::Value::Table(t) => {
            for (k, x) in t {
                path.push(PathSeg::Key(k.clone()));
                reject_non_finite(p, key, x, path)?;
                path.pop();
            }
            Ok(())
        }
        toml::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                path.push(PathSeg::Index(i));
                reject_non_finite(p, key, x, path)?;
                path.pop();
            }
            Ok(())
        }
        _ => Ok(()),
    }
}

#[cfg(test)]
mod join_tests {
    use super::*;
    use proptest::prelude::*;

    fn coords(pairs: &[(usize, usize)]) -> Coords {
        pairs.iter().copied().collect()
    }

    proptest! {
        /// The index answers what testing every item with [`compatible`] answers, in order,
        /// for items and queries over overlapping, partly missing axes.
        #[test]
        fn the_join_index_finds_exactly_the_compatible_items(
            items in proptest::collection::vec(
                proptest::collection::btree_map(0usize..4, 0usize..3, 0..4), 0..40),
            queries in proptest::collection::vec(
                proptest::collection::btree_map(0usize..4, 0usize..3, 0..4), 1..10),
        ) {
            let mut index = JoinIndex::new(items.iter().cloned());
            for q in &queries {
                let brute: Vec<usize> = (0..items.len()).filter(|&k| compatible(q, &items[k])).collect();
                prop_assert_eq!(index.matching(q), brute);
            }
        }
    }

    #[test]
    fn an_item_without_shared_axes_matches_every_query() {
        let mut index =
            JoinIndex::new([coords(&[]), coords(&[(1, 0)]), coords(&[(1, 1)])].into_iter());
        assert_eq!(index.matching(&coords(&[(1, 1)])), [0, 2]);
        assert_eq!(index.matching(&coords(&[(2, 5)])), [0, 1, 2]);
    }
}

#[cfg(test)]
mod facts_tests {
    use super::*;
    use std::path::Path;

    const TINY: &str = include_str!("../tests/data/tiny.toml");

    fn build(text: &str, sets: &[&str]) -> Result<Graph, crate::pipeline::ConfigError> {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Graph::build(Pipeline::parse(Path::new("tiny.toml"), text, &sets).unwrap())
    }

    fn assert_same_graph(a: &Graph, b: &Graph) {
        assert_eq!(a.nodes.len(), b.nodes.len());
        assert_eq!(a.axes, b.axes);
        for (x, y) in a.nodes.iter().zip(&b.nodes) {
            assert_eq!(x.meta, y.meta);
            assert_eq!(x.kind.name(), y.kind.name());
            assert_eq!(x.params.canonical(), y.params.canonical(), "{}", x.meta.id);
            assert_eq!(x.inputs, y.inputs, "{}", x.meta.id);
            assert_eq!(x.ephemeral, y.ephemeral);
            assert_eq!(x.facts, y.facts, "{}", x.meta.id);
            assert_eq!(x.memory, y.memory);
            assert_eq!(x.coords, y.coords);
        }
    }

    /// A graph built reusing another is the one built afresh: the stages before the changed
    /// one are taken as they are (the same nodes, shared), the changed stage and those after
    /// it are made again, and a bad value there is refused with the same diagnostic.
    #[test]
    fn a_graph_built_reusing_another_is_the_one_built_afresh() {
        let parse = |sets: &[&str]| {
            let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
            Pipeline::parse(Path::new("tiny.toml"), TINY, &sets).unwrap()
        };
        let base = build(TINY, &[]).unwrap();
        let shared = |g: &Graph, stage: &str| {
            g.stage_nodes(stage)
                .iter()
                .all(|&i| Arc::ptr_eq(&g.nodes[i], &base.nodes[i]))
        };
        // An edit of `select`: everything upstream of it is shared.
        let sets = [
            "stages.select.alpha={ sweep = [0.3, 0.6] }",
            "stages.select.slices=3",
        ];
        let fresh = build(TINY, &sets).unwrap();
        let reused = Graph::build_reusing(parse(&sets), &base).unwrap();
        assert_same_graph(&reused, &fresh);
        for stage in ["simulate", "grid", "features", "sdf"] {
            assert!(shared(&reused, stage), "{stage} is shared");
        }
        assert!(!reused.stage_nodes("select").is_empty());
        assert!(!shared(&reused, "select") && !shared(&reused, "mesh"));
        // A change at the first stage: nothing is shared, and the graph is still the fresh one.
        let sets = ["stages.simulate.l0=0.025"];
        let reused = Graph::build_reusing(parse(&sets), &base).unwrap();
        assert_same_graph(&reused, &build(TINY, &sets).unwrap());
        assert!(!shared(&reused, "simulate") && !shared(&reused, "grid"));
        // The same pipeline: every node shared.
        let reused = Graph::build_reusing(parse(&[]), &base).unwrap();
        assert!((0..base.nodes.len()).all(|i| Arc::ptr_eq(&reused.nodes[i], &base.nodes[i])));
        // A section outside the tank, checked against the reused stages' facts.
        let sets = ["stages.select.section=0.7"];
        let e = Graph::build_reusing(parse(&sets), &base).err().unwrap();
        let f = build(TINY, &sets).err().unwrap();
        assert_eq!(
            (e.key, e.location, e.message),
            (f.key, f.location, f.message)
        );
    }

    /// Facts flow through the graph in dependency order: `select`, two stages below `simulate`,
    /// checks against the tank; every variant of a sweep upstream is checked.
    #[test]
    fn the_graph_checks_each_node_against_the_scene_upstream() {
        let g = build(TINY, &[]).unwrap();
        let sel = g.find("select[alpha=1]").unwrap();
        let grid = g.nodes[sel].facts.grid.as_ref().unwrap();
        assert_eq!((grid.grid.nx, grid.grid.ny), (31, 16));
        let mesh = g.find("mesh[alpha=1]").unwrap();
        assert_eq!(g.nodes[mesh].facts.meshes.as_ref().unwrap().kept, 4);
        // The section is 0.25 m: a variant with a 0.2 m tank cannot hold it.
        let e = build(
            TINY,
            &["stages.simulate.tank={ length = { sweep = [0.6, 0.2], role = \"variant\" }, height = 0.3 }"],
        )
        .err()
        .unwrap();
        assert_eq!(e.key, "stages.select.section");
        let line = TINY
            .lines()
            .position(|l| l.starts_with("section ="))
            .unwrap()
            + 1;
        assert_eq!(e.location, format!("tiny.toml:{line}:1"));
        assert!(
            e.message.contains("node `select[tank_length=0.2,alpha=1]`")
                && e.message.contains("`stages.simulate.tank` of `simulate[column_height=0.1,tank_length=0.2]` is set at --set stages.simulate.tank"),
            "{}",
            e.message
        );
        // A default upstream value is named as such, with the stage's place in the file.
        let e = build(TINY, &["stages.select.section=0.7"]).err().unwrap();
        assert!(
            e.message.contains("`stages.grid.cell` of `grid[column_height=0.1]` is not set in the file, so its default applies (see tiny.toml:"),
            "{}",
            e.message
        );
    }

    /// Tiny's heights as a range from 0.08 to 0.16 m at `count` (a number or a count sweep).
    fn heights(count: &str) -> Graph {
        let set = format!(
            "stages.simulate.column={{ width = 0.12, height = {{ from = 0.08, to = 0.16, count = {count} }} }}"
        );
        build(TINY, &[&set]).unwrap()
    }

    /// A nested family of database sizes (5, 9 and 17 members over one range) simulates the
    /// 17 runs of the largest, and each size is the computation a plain `count = n` makes.
    #[test]
    fn nested_database_sizes_share_their_members() {
        let g = heights("{ sweep = [5, 9, 17] }");
        let recipes = super::key::recipes(&g);
        let sims = g.stage_nodes("simulate");
        assert_eq!(sims.len(), 17, "17 simulations, not 5 + 9 + 17");
        let distinct: std::collections::BTreeSet<&String> =
            sims.iter().map(|&i| &recipes[i]).collect();
        assert_eq!(distinct.len(), 17);
        let ids = |stage: &str| -> Vec<String> {
            g.stage_nodes(stage)
                .into_iter()
                .map(|i| g.nodes[i].meta.id.clone())
                .collect()
        };
        assert_eq!(
            ids("features"),
            [
                "features[members=5]",
                "features[members=9]",
                "features[members=17]"
            ]
        );
        assert_eq!(ids("report"), ["report"]);
        for n in [5, 9, 17] {
            let plain = heights(&n.to_string());
            let plain_recipes = super::key::recipes(&plain);
            let same = |id: &str, plain_id: &str| {
                assert_eq!(
                    recipes[g.find(id).unwrap()],
                    plain_recipes[plain.find(plain_id).unwrap()],
                    "{id}"
                );
            };
            same(&format!("features[members={n}]"), "features");
            same(&format!("mesh[members={n},alpha=0.4]"), "mesh[alpha=0.4]");
            let mesh = &g.nodes[g.find(&format!("mesh[members={n},alpha=1]")).unwrap()];
            assert_eq!(
                mesh.inputs[1].len(),
                n,
                "mesh gathers the size's members only"
            );
        }
        // The size names the variant like any sweep: in ids, directories and sweep sites.
        let sel = &g.nodes[g.find("select[members=9,alpha=1]").unwrap()].meta;
        assert_eq!(sel.variant, "members-9_alpha-1");
        assert_eq!(sel.coords[0], ("members".to_string(), "9".to_string()));
        assert_eq!(sel.sweeps[0].keys, ["stages.simulate.column.height.count"]);
        // A node that met a member outside its size's database would not join it.
        let thin = thinnings(&g.axes);
        let (t, m, _) = thin[0];
        assert!(outside_its_database(
            &thin,
            &[(m, 1), (t, 0)].into_iter().collect()
        ));
        assert!(!outside_its_database(
            &thin,
            &[(m, 4), (t, 0)].into_iter().collect()
        ));
    }
}
