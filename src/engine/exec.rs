//! Planning and running nodes: keys from input digests, cache hits, per-key locks, parallel
//! demand-driven execution on rayon, artifacts written into the output directory.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use serde::Serialize;

use super::outdir::{FilesState, Manifest, files_state, write_through_pool};
use super::{Graph, key::node_key};
use crate::cache::{ActionEntry, Store, now_secs};
use crate::durable::DirSync;
use crate::stages::{ArtifactSink, Ctx, Output, StageError};

/// How a node ended in a run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Read from the cache.
    Hit,
    /// Computed and stored.
    Ran,
    /// Failed (or an input failed); nothing stored.
    Failed,
}

/// One node's record in a run.
#[derive(Debug, Clone, Serialize)]
pub struct NodeRecord {
    /// Node id.
    pub id: String,
    /// Stage name.
    pub stage: String,
    /// Kind.
    pub kind: String,
    /// The kind's version (part of the key).
    pub version: u32,
    /// Node key (absent when an input failed).
    pub key: Option<String>,
    /// Output digest.
    pub digest: Option<String>,
    /// Outcome.
    pub status: Status,
    /// Compute seconds (0 for hits).
    pub seconds: f64,
    /// Serialized output size.
    pub bytes: u64,
    /// Why it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// What the node's kind wanted the user to know while writing files, not errors (an
    /// external program that is not installed, say); also logged as warnings.
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub notices: Vec<String>,
}

/// The result of a run.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// Records of every node the targets needed, in dependency order.
    pub nodes: Vec<NodeRecord>,
    /// Files written or confirmed in the output directory (as text, lossily for a path that
    /// is not UTF-8).
    #[serde(serialize_with = "lossy_paths")]
    pub outputs: Vec<PathBuf>,
    /// Nodes the pipeline does not have whose files the output directory still holds
    /// ([`super::stale`]); filled in by the caller that knows the whole graph.
    pub stale: Vec<String>,
}

fn lossy_paths<S: serde::Serializer>(paths: &[PathBuf], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(paths.iter().map(|p| p.to_string_lossy()))
}

impl RunReport {
    /// Ids of the nodes that were computed, in dependency order (the executed-node log).
    pub fn ran(&self) -> Vec<String> {
        self.nodes
            .iter()
            .filter(|n| n.status == Status::Ran)
            .map(|n| n.id.clone())
            .collect()
    }

    /// True when some node failed.
    pub fn failed(&self) -> bool {
        self.nodes.iter().any(|n| n.status == Status::Failed)
    }
}

/// Run options.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Output directory.
    pub out_dir: PathBuf,
    /// Draw progress bars (only shown on a terminal).
    pub progress: bool,
    /// Compute only this node; everything it needs must be cached.
    pub only: Option<usize>,
    /// Write the nodes' files into `out_dir` (`false`: outputs only, as `export` wants, which
    /// touches nothing but its own target).
    pub files: bool,
    /// Decoded outputs by digest, used instead of reading and decoding their blobs (the
    /// editor keeps its database in memory across many small runs).
    pub memo: Option<Arc<Memo>>,
    /// Keys this process has already found or stored, with their digests: a node whose key is
    /// here is a hit without reading the store (the editor runs the same thousands of upstream
    /// nodes for every edit). Filled by every run given it.
    pub known: Option<Arc<Known>>,
}

/// Node keys with the digest and raw size of their outputs (see [`Options::known`]). A key
/// names its output for good, so a digest recorded once stays true; only the blob may go,
/// and a missing blob is recomputed when an output is read.
#[derive(Default, Debug)]
pub struct Known(Mutex<HashMap<String, (String, u64)>>);

impl Known {
    fn get(&self, key: &str) -> Option<(String, u64)> {
        self.0.lock().expect("known keys").get(key).cloned()
    }
    fn insert(&self, key: &str, digest: &str, bytes: u64) {
        self.0
            .lock()
            .expect("known keys")
            .insert(key.to_string(), (digest.to_string(), bytes));
    }
}

/// Decoded outputs by their digest (see [`Options::memo`]). A digest names its bytes, so an
/// output found here is the one the store holds under that digest.
#[derive(Default)]
pub struct Memo(pub HashMap<String, Arc<Output>>);

impl std::fmt::Debug for Memo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Memo({} outputs)", self.0.len())
    }
}

struct State {
    key: Vec<Option<String>>,
    digest: Vec<Option<String>>,
    records: Vec<Option<NodeRecord>>,
    outputs: HashMap<usize, Arc<Output>>,
    users_left: Vec<usize>,
    files: Vec<PathBuf>,
    notices: Vec<Vec<String>>,
    /// Nodes whose files this run has written (while computing them, for a streaming kind).
    files_written: Vec<bool>,
}

struct Runner<'a> {
    graph: &'a Graph,
    store: &'a Store,
    opts: &'a Options,
    need: Vec<bool>,
    dependents: Vec<Vec<usize>>,
    deps_left: Vec<AtomicUsize>,
    state: Mutex<State>,
    load_locks: Vec<Mutex<()>>,
    bars: Option<indicatif::MultiProgress>,
}

/// Runs what `targets` need. Independent nodes run in parallel on the current rayon pool.
pub fn run(graph: &Graph, store: &Store, targets: &[usize], opts: &Options) -> RunReport {
    run_inner(graph, store, targets, opts, &[]).0
}

/// Runs what node `i` needs, then returns its output too (read from the store, or recomputed
/// when it is ephemeral or its blob is damaged). For `wavedb export`.
pub fn run_and_load(
    graph: &Graph,
    store: &Store,
    i: usize,
    opts: &Options,
) -> (RunReport, Result<Arc<Output>, String>) {
    let (report, mut out) = run_inner(graph, store, &[i], opts, &[i]);
    (report, out.pop().expect("requested"))
}

/// Runs what `targets` need, then returns the outputs of `load` (some of the targets or
/// their ancestors), in order (see [`run_and_load`]).
pub fn run_and_load_some(
    graph: &Graph,
    store: &Store,
    targets: &[usize],
    load: &[usize],
    opts: &Options,
) -> (RunReport, Vec<Result<Arc<Output>, String>>) {
    run_inner(graph, store, targets, opts, load)
}

type Loaded = Vec<Result<Arc<Output>, String>>;

fn run_inner(
    graph: &Graph,
    store: &Store,
    targets: &[usize],
    opts: &Options,
    load: &[usize],
) -> (RunReport, Loaded) {
    let order = graph.closure(targets);
    let n = graph.nodes.len();
    let mut need = vec![false; n];
    for &i in &order {
        need[i] = true;
    }
    let mut dependents = vec![Vec::new(); n];
    let mut users_left = vec![0; n];
    let deps_left: Vec<AtomicUsize> = (0..n).map(|_| AtomicUsize::new(0)).collect();
    for &i in &order {
        let mut ins: Vec<usize> = graph.nodes[i].inputs.iter().flatten().copied().collect();
        ins.sort();
        ins.dedup();
        deps_left[i].store(ins.len(), Ordering::Relaxed);
        for u in ins {
            dependents[u].push(i);
        }
        for u in eager_inputs(graph, i) {
            users_left[u] += 1;
        }
    }
    let runner = Runner {
        graph,
        store,
        opts,
        need,
        dependents,
        deps_left,
        state: Mutex::new(State {
            key: vec![None; n],
            digest: vec![None; n],
            records: vec![None; n],
            outputs: HashMap::new(),
            users_left,
            files: Vec::new(),
            notices: vec![Vec::new(); n],
            files_written: vec![false; n],
        }),
        load_locks: (0..n).map(|_| Mutex::new(())).collect(),
        bars: opts.progress.then(|| progress_bars().clone()),
    };
    // The roots are found before any is started: a node whose inputs finish while the roots
    // are being started is started by its last input, so it must not count as a root too
    // (test `fast_cache_hits_never_start_a_node_twice`).
    let roots: Vec<usize> = order
        .iter()
        .copied()
        .filter(|&i| runner.deps_left[i].load(Ordering::Relaxed) == 0)
        .collect();
    rayon::scope(|s| {
        for &i in &roots {
            runner.spawn(s, i);
        }
    });
    let loaded = load
        .iter()
        .map(|&i| {
            let failed = runner.state.lock().expect("state").digest[i].is_none();
            if failed {
                return Err(format!("{} failed", graph.nodes[i].meta.id));
            }
            // Keep the output in memory once loaded.
            runner.state.lock().expect("state").users_left[i] += 1;
            runner.output(i, true)
        })
        .collect();
    let st = runner.state.into_inner().expect("no poisoned state");
    let mut files = st.files;
    files.sort();
    files.dedup();
    let report = RunReport {
        nodes: order
            .iter()
            .map(|&i| {
                let mut r = st.records[i].clone().expect("every needed node ran");
                r.notices = st.notices[i].clone();
                r
            })
            .collect(),
        outputs: files,
        stale: Vec::new(),
    };
    (report, loaded)
}

impl<'a> Runner<'a> {
    fn spawn<'s>(&'s self, s: &rayon::Scope<'s>, i: usize) {
        s.spawn(move |s| {
            let files = self.process(i);
            if files.is_some() {
                // Dependents need only the digest: start them before this node's files are
                // written, keeping its output in memory until then.
                self.state.lock().expect("state").users_left[i] += 1;
            }
            for &d in &self.dependents[i] {
                if self.need[d] && self.deps_left[d].fetch_sub(1, Ordering::AcqRel) == 1 {
                    self.spawn(s, d);
                }
            }
            if let Some(key) = files {
                if self.opts.files {
                    self.write_node_files(i, &key);
                }
                let mut st = self.state.lock().expect("state");
                st.users_left[i] -= 1;
                if st.users_left[i] == 0 {
                    st.outputs.remove(&i);
                }
                drop(st);
                self.release_inputs(i);
            }
        });
    }

    fn record(
        &self,
        i: usize,
        key: Option<String>,
        digest: Option<String>,
        status: Status,
        seconds: f64,
        bytes: u64,
        error: Option<String>,
    ) {
        let node = &self.graph.nodes[i];
        let rec = NodeRecord {
            id: node.meta.id.clone(),
            stage: node.meta.stage.clone(),
            kind: node.kind.name().to_string(),
            version: node.kind.version(),
            key: key.clone(),
            digest: digest.clone(),
            status,
            seconds,
            bytes,
            error,
            notices: Vec::new(),
        };
        let mut st = self.state.lock().expect("state");
        st.key[i] = key;
        st.digest[i] = digest;
        st.records[i] = Some(rec);
    }

    /// Finds or computes node `i`'s output and records it. Returns the key whose files
    /// [`Runner::write_node_files`] must then write (inputs still held), or `None` when the
    /// node failed (inputs released).
    fn process(&self, i: usize) -> Option<String> {
        let node = &self.graph.nodes[i];
        let span = tracing::info_span!("node", id = %node.meta.id, kind = node.kind.name());
        let _enter = span.enter();
        // Input digests, or the first failed input.
        let found = input_digests(node, &self.state.lock().expect("state").digest);
        let inputs = match found {
            Ok(inputs) => inputs,
            Err(u) => {
                let msg = format!("input {} failed", self.graph.nodes[u].meta.id);
                tracing::error!("{msg}");
                self.record(i, None, None, Status::Failed, 0.0, 0, Some(msg));
                self.release_inputs(i);
                return None;
            }
        };
        let key = node_key(
            node.kind.name(),
            node.kind.version(),
            node.params.canonical(),
            &inputs,
        );
        let known = self.opts.known.as_ref().and_then(|k| k.get(&key));
        let found = known.or_else(|| {
            let e = self.store.lookup_usable(&key)?;
            self.store.touch(&key);
            Some((e.digest, e.raw_bytes))
        });
        let result = match found {
            Some((digest, bytes)) => {
                tracing::info!(status = "hit", "cached");
                Ok((digest, Status::Hit, 0.0, bytes))
            }
            None if self.opts.only.is_some_and(|o| o != i) => Err(format!(
                "{} is not in the cache; `--node` computes one node whose inputs are cached: run its inputs first",
                node.meta.id
            )),
            None => self.compute_locked(i, &key, &inputs),
        };
        match result {
            Ok((digest, status, seconds, bytes)) => {
                if let Some(k) = &self.opts.known {
                    k.insert(&key, &digest, bytes);
                }
                self.record(
                    i,
                    Some(key.clone()),
                    Some(digest),
                    status,
                    seconds,
                    bytes,
                    None,
                );
                Some(key)
            }
            Err(e) => {
                tracing::error!("{e}");
                self.record(i, Some(key), None, Status::Failed, 0.0, 0, Some(e));
                self.release_inputs(i);
                None
            }
        }
    }

    /// Writes node `i`'s files; a failure marks the node failed (its output stays stored).
    fn write_node_files(&self, i: usize, key: &str) {
        let node = &self.graph.nodes[i];
        let span = tracing::info_span!("node", id = %node.meta.id, kind = node.kind.name());
        let _enter = span.enter();
        if let Err(e) = self.materialize(i, key) {
            tracing::error!("{e}");
            let mut st = self.state.lock().expect("state");
            if let Some(r) = st.records[i].as_mut() {
                r.status = Status::Failed;
                r.error = Some(e);
            }
        }
    }

    /// Drops in-memory outputs nobody needs any more.
    fn release_inputs(&self, i: usize) {
        let mut st = self.state.lock().expect("state");
        for u in eager_inputs(self.graph, i) {
            st.users_left[u] -= 1;
            if st.users_left[u] == 0 {
                st.outputs.remove(&u);
            }
        }
        if st.users_left[i] == 0 {
            st.outputs.remove(&i);
        }
    }

    /// Computes under the per-key lock; another process already computing the key is waited
    /// for and its result read instead.
    fn compute_locked(
        &self,
        i: usize,
        key: &str,
        inputs: &[(u8, Vec<String>)],
    ) -> Result<(String, Status, f64, u64), String> {
        let mut wait = Duration::from_millis(20);
        loop {
            match self.store.try_lock(key).map_err(|e| e.to_string())? {
                Some(_guard) => {
                    if let Some(e) = self.store.lookup_usable(key) {
                        return Ok((e.digest, Status::Hit, 0.0, e.raw_bytes));
                    }
                    let (digest, seconds, bytes, out) =
                        self.compute(i, key, inputs, self.opts.files)?;
                    // Kept until its files are written and its dependents are done.
                    self.state.lock().expect("state").outputs.insert(i, out);
                    return Ok((digest, Status::Ran, seconds, bytes));
                }
                None => {
                    std::thread::sleep(wait);
                    wait = (wait * 2).min(Duration::from_millis(500));
                    if let Some(e) = self.store.lookup_usable(key) {
                        tracing::info!("computed by another process");
                        return Ok((e.digest, Status::Hit, 0.0, e.raw_bytes));
                    }
                }
            }
        }
    }

    fn ctx_inputs(&self, i: usize) -> Vec<Vec<&'a super::NodeMeta>> {
        self.graph.input_metas(i)
    }

    /// The decoded outputs of node `i`'s inputs, per port; loaded in parallel (a gather may
    /// read many blobs).
    /// A port the kind streams gets an empty list: its inputs come through [`NodeInputs`].
    fn load_inputs(&self, i: usize) -> Result<Vec<Vec<Arc<Output>>>, String> {
        use rayon::prelude::*;
        let node = &self.graph.nodes[i];
        node.inputs
            .iter()
            .enumerate()
            .map(|(p, ups)| {
                if node.kind.streams_port(p) {
                    return Ok(Vec::new());
                }
                ups.par_iter().map(|&u| self.output(u, true)).collect()
            })
            .collect()
    }

    /// Runs the kind and stores the output. Returns (digest, seconds, raw bytes, output).
    /// With `files`, a kind that streams its files writes them while it computes (unless the
    /// output directory holds them for this key already).
    fn compute(
        &self,
        i: usize,
        key: &str,
        inputs: &[(u8, Vec<String>)],
        files: bool,
    ) -> Result<(String, f64, u64, Arc<Output>), String> {
        let node = &self.graph.nodes[i];
        let ins = self.load_inputs(i)?;
        let bar: OnceLock<indicatif::ProgressBar> = OnceLock::new();
        let progress = |done: u64, total: u64| {
            if let Some(mp) = &self.bars {
                let b = bar.get_or_init(|| {
                    let b = mp.add(indicatif::ProgressBar::new(total));
                    b.set_style(
                        indicatif::ProgressStyle::with_template(
                            "{msg:40} {bar:30} {pos}/{len} {elapsed}",
                        )
                        .expect("template"),
                    );
                    b.set_message(node.meta.id.clone());
                    b
                });
                b.set_position(done);
            }
        };
        let ctx = Ctx {
            node: &node.meta,
            inputs: self.ctx_inputs(i),
            progress: &progress,
            upstream_seconds: &|_| None,
            aux: self.store,
            upstream: &NodeInputs { runner: self, i },
        };
        let t0 = Instant::now();
        let guarded = |f: &dyn Fn() -> Result<Output, StageError>| {
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(f))
                .map_err(|p| format!("{}: internal error: {}", node.meta.id, panic_text(&*p)))?
                .map_err(|e| format!("{}: {e}", node.meta.id))
        };
        let stream = files
            && node.kind.writes_files()
            && node.kind.streams_files()
            && self.current_files(i, key, None).is_none();
        let mut seconds = 0.0;
        let mut encoded = |out: Output| {
            seconds = t0.elapsed().as_secs_f64();
            let bytes = out.encode();
            let digest = blake3::hash(&bytes).to_hex().to_string();
            (out, bytes, digest)
        };
        // A key whose files stand is not streamed again: for a correct build the output
        // comes out the same; should it not, `materialize` writes the files from it.
        let (out, bytes, digest) = if stream {
            self.write_files(
                i,
                key,
                |(_, _, digest): &(Output, Vec<u8>, String)| digest.clone(),
                |sink| {
                    guarded(&|| node.kind.run_streaming(&ctx, &node.params, &ins, sink))
                        .map(&mut encoded)
                },
            )?
        } else {
            encoded(guarded(&|| node.kind.run(&ctx, &node.params, &ins))?)
        };
        if let Some(b) = bar.get() {
            b.finish_and_clear();
        }
        let mut entry = ActionEntry {
            key: key.to_string(),
            digest: digest.clone(),
            stored: !node.ephemeral,
            node: node.meta.id.clone(),
            stage: node.meta.stage.clone(),
            kind: node.kind.name().to_string(),
            kind_version: node.kind.version(),
            engine: env!("CARGO_PKG_VERSION").to_string(),
            params: node.params.canonical().clone(),
            inputs: inputs.iter().map(|(_, d)| d.clone()).collect(),
            seconds,
            raw_bytes: bytes.len() as u64,
            stored_bytes: 0,
            created: now_secs(),
        };
        self.store
            .put(&mut entry, (!node.ephemeral).then_some(&bytes[..]))
            .map_err(|e| format!("{}: {e}", node.meta.id))?;
        tracing::info!(status = "ran", seconds, bytes = bytes.len(), "computed");
        Ok((digest, seconds, bytes.len() as u64, Arc::new(out)))
    }

    /// The output of a finished node: from memory, from the store, or recomputed (ephemeral
    /// outputs, damaged blobs). With `keep`, a decoded output stays in memory while a
    /// dependent that takes it decoded is left; a streamed input is not kept.
    fn output(&self, u: usize, keep: bool) -> Result<Arc<Output>, String> {
        self.output_and_digest(u, keep).map(|(o, _)| o)
    }

    /// [`Self::output`] with the digest of the output returned, which differs from the
    /// recorded one only when a recomputed output came out different.
    fn output_and_digest(&self, u: usize, keep: bool) -> Result<(Arc<Output>, String), String> {
        let _one_loader = self.load_locks[u].lock().expect("load lock");
        let (digest, key) = {
            let st = self.state.lock().expect("state");
            let (digest, key) = (st.digest[u].clone(), st.key[u].clone());
            if let (Some(o), Some(d)) = (st.outputs.get(&u), &digest) {
                return Ok((o.clone(), d.clone()));
            }
            (digest, key)
        };
        let node = &self.graph.nodes[u];
        let (Some(digest), Some(key)) = (digest, key) else {
            return Err(format!("internal: {} has no output", node.meta.id));
        };
        if let Some(o) = self.opts.memo.as_ref().and_then(|m| m.0.get(&digest)) {
            return Ok((o.clone(), digest));
        }
        let decoded = if node.ephemeral {
            None
        } else {
            self.store
                .read_blob(&digest)
                .and_then(|raw| Output::decode(&raw).ok())
        };
        let (out, digest) = match decoded {
            Some(o) => (Arc::new(o), digest),
            None => {
                tracing::info!(node = %node.meta.id, "recomputing an output that is not stored");
                let found = input_digests(node, &self.state.lock().expect("state").digest);
                let inputs = found.map_err(|_| "internal: input digest missing".to_string())?;
                let (d, seconds, _, out) = self.compute(u, &key, &inputs, false)?;
                if let Some(r) = self.state.lock().expect("state").records[u].as_mut() {
                    r.status = Status::Ran;
                    r.seconds += seconds;
                }
                if d != digest {
                    tracing::warn!(node = %node.meta.id, "recomputed output differs from the recorded one (non-deterministic kind?)");
                }
                (out, d)
            }
        };
        let mut st = self.state.lock().expect("state");
        // Memory holds outputs under their recorded digest: one that came out different is
        // not kept, so whoever asks next gets its true digest.
        if keep && st.users_left[u] > 0 && st.digest[u].as_deref() == Some(&digest) {
            st.outputs.insert(u, out.clone());
        }
        Ok((out, digest))
    }

    /// Recorded compute seconds of node `id` and everything upstream of it; `None` when one
    /// of them has no key yet or no entry in the store.
    fn upstream_seconds(&self, id: &str) -> Option<f64> {
        let i = self.graph.find(id)?;
        let keys = self.state.lock().expect("state").key.clone();
        let mut total = 0.0;
        for j in self.graph.closure(&[i]) {
            total += self.store.lookup(keys[j].as_ref()?)?.seconds;
        }
        Some(total)
    }

    /// Writes the node's artifacts unless the output directory already holds them for this
    /// key and output. Artifacts depend on the parameters as well as the output (a file
    /// format, say), so the manifest records the node key, and the output's digest in case a
    /// recomputed output differs from the one the files were written from.
    fn materialize(&self, i: usize, key: &str) -> Result<(), String> {
        let node = &self.graph.nodes[i];
        if !node.kind.writes_files() || self.state.lock().expect("state").files_written[i] {
            return Ok(());
        }
        let digest = self.state.lock().expect("state").digest[i].clone();
        if let Some((files, notices)) = self.current_files(i, key, digest.as_deref()) {
            for n in &notices {
                tracing::warn!(node = %node.meta.id, "{n}");
            }
            let mut st = self.state.lock().expect("state");
            st.files.extend(files);
            st.notices[i].extend(notices);
            return Ok(());
        }
        let (out, made_from) = self.output_and_digest(i, true)?;
        let seconds = |id: &str| self.upstream_seconds(id);
        // A streaming kind rebuilds its files from the node's inputs.
        let ins = if node.kind.streams_files() {
            self.load_inputs(i)?
        } else {
            Vec::new()
        };
        let ctx = Ctx {
            node: &node.meta,
            inputs: self.ctx_inputs(i),
            progress: &|_, _| {},
            upstream_seconds: &seconds,
            aux: self.store,
            upstream: &NodeInputs { runner: self, i },
        };
        self.write_files(
            i,
            key,
            |_| made_from,
            |sink| {
                std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    node.kind
                        .stream_artifacts(&ctx, &node.params, &out, &ins, sink)
                }))
                .map_err(|p| {
                    format!(
                        "{}: internal error writing outputs: {}",
                        node.meta.id,
                        panic_text(&*p)
                    )
                })?
                .map_err(|e| format!("{}: {e}", node.meta.id))
            },
        )
    }

    fn manifest_path(&self, i: usize) -> PathBuf {
        Manifest::path(&self.opts.out_dir, &self.graph.nodes[i].meta.id)
    }

    fn read_manifest(&self, i: usize) -> Option<Manifest> {
        Manifest::read(&self.manifest_path(i))
    }

    /// Writes node `i`'s manifest, naming its node and pipeline (for `stale`).
    fn save_manifest(&self, i: usize, m: Manifest) -> Result<(), String> {
        let path = self.manifest_path(i);
        let m = Manifest {
            node: self.graph.nodes[i].meta.id.clone(),
            pipeline: self.graph.pipeline.name.clone(),
            ..m
        };
        crate::durable::write(&path, &serde_json::to_vec(&m).expect("json"), DirSync::Now)
            .map_err(|e| format!("cannot write {}: {e}", path.display()))
    }

    /// The node's files, and the notices of the programs they were written without, when the
    /// output directory holds all of them for this key (and output, given its `digest`) and
    /// none of those programs has been installed since.
    fn current_files(
        &self,
        i: usize,
        key: &str,
        digest: Option<&str>,
    ) -> Option<(Vec<PathBuf>, Vec<String>)> {
        let node = &self.graph.nodes[i];
        match files_state(
            &self.opts.out_dir,
            &node.meta.id,
            key,
            digest,
            node.kind.files_version(),
        ) {
            FilesState::Current { files, notices } => Some((files, notices)),
            FilesState::Stale(_) => None,
        }
    }

    /// Runs `f` with a sink that writes each artifact atomically as it comes, then records the
    /// files under `key` in the node's manifest and removes files of the previous manifest that
    /// were not written again. While files change the manifest claims no key, so a failure part
    /// way (whose files stay listed, for removal later) is never taken for a finished set.
    fn write_files<T>(
        &self,
        i: usize,
        key: &str,
        digest: impl FnOnce(&T) -> String,
        f: impl FnOnce(&dyn ArtifactSink) -> Result<T, String>,
    ) -> Result<T, String> {
        let old = self.read_manifest(i);
        let save = |m: Manifest| self.save_manifest(i, m);
        if let Some(m) = &old
            && !m.key.is_empty()
        {
            save(Manifest {
                files: m.files.clone(),
                ..Manifest::default()
            })?;
        }
        let (result, rel, notices, missing) =
            write_through_pool(&self.opts.out_dir, &self.graph.nodes[i].meta.id, f);
        let mut rel = rel;
        let mut seen = std::collections::HashSet::new();
        rel.retain(|f| seen.insert(f.clone()));
        let old_files = old.map(|m| m.files).unwrap_or_default();
        self.state.lock().expect("state").notices[i].extend(notices);
        match result {
            Ok(v) => {
                for f in old_files.iter().filter(|f| !seen.contains(*f)) {
                    if crate::pipeline::safe_relative_path(f).is_ok() {
                        let _ = std::fs::remove_file(self.opts.out_dir.join(f));
                    }
                }
                save(Manifest {
                    key: key.to_string(),
                    digest: digest(&v),
                    files_version: self.graph.nodes[i].kind.files_version(),
                    files: rel.clone(),
                    missing,
                    ..Manifest::default()
                })?;
                let mut st = self.state.lock().expect("state");
                st.files
                    .extend(rel.iter().map(|f| self.opts.out_dir.join(f)));
                st.files_written[i] = true;
                Ok(v)
            }
            Err(e) => {
                let mut files = old_files;
                let listed: std::collections::HashSet<String> = files.iter().cloned().collect();
                files.extend(rel.into_iter().filter(|f| !listed.contains(f)));
                let _ = save(Manifest {
                    files,
                    ..Manifest::default()
                });
                Err(e)
            }
        }
    }
}

/// The progress bars of this process's runs, drawn on standard error when it is a terminal.
/// One set, shared with [`LogWriter`], so a log line never lands inside a bar.
pub fn progress_bars() -> &'static indicatif::MultiProgress {
    static BARS: OnceLock<indicatif::MultiProgress> = OnceLock::new();
    BARS.get_or_init(indicatif::MultiProgress::new)
}

/// Where log lines go: standard error, with the progress bars hidden while a line is written
/// and drawn again below it.
pub struct LogWriter<'a, W: std::io::Write> {
    bars: &'a indicatif::MultiProgress,
    out: W,
}

impl LogWriter<'static, std::io::Stderr> {
    /// Log lines to standard error, around [`progress_bars`].
    pub fn stderr() -> Self {
        LogWriter {
            bars: progress_bars(),
            out: std::io::stderr(),
        }
    }
}

impl<W: std::io::Write> std::io::Write for LogWriter<'_, W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let out = &mut self.out;
        self.bars.suspend(|| out.write_all(buf))?;
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// Node `i`'s inputs on the ports its kind takes decoded (not streamed), once each: the
/// nodes whose outputs the engine holds for it.
fn eager_inputs(graph: &Graph, i: usize) -> Vec<usize> {
    let node = &graph.nodes[i];
    let mut ins: Vec<usize> = node
        .inputs
        .iter()
        .enumerate()
        .filter(|(p, _)| !node.kind.streams_port(*p))
        .flat_map(|(_, ups)| ups.iter().copied())
        .collect();
    ins.sort();
    ins.dedup();
    ins
}

/// Node `i`'s streamed inputs, decoded one at a time as its kind asks (see
/// [`crate::stages::Upstream`]); an output loaded here is not kept for later.
struct NodeInputs<'r, 'a> {
    runner: &'r Runner<'a>,
    i: usize,
}

impl crate::stages::Upstream for NodeInputs<'_, '_> {
    fn load(&self, port: usize, k: usize) -> Result<Arc<Output>, crate::stages::StageError> {
        let u = self.runner.graph.nodes[self.i]
            .inputs
            .get(port)
            .and_then(|p| p.get(k))
            .copied()
            .ok_or_else(|| {
                crate::stages::StageError(format!("internal: no input {k} on port {port}"))
            })?;
        self.runner
            .output(u, false)
            .map_err(crate::stages::StageError)
    }
}

/// A panic payload as text.
pub fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "panic".into())
}

/// The output digests of a node's inputs, per port with the port's mode tag (what the node
/// key hashes), or the first input that has no digest (failed, or not computed yet).
pub(super) fn input_digests(
    node: &super::Node,
    digest: &[Option<String>],
) -> Result<Vec<(u8, Vec<String>)>, usize> {
    node.inputs
        .iter()
        .zip(node.kind.ports())
        .map(|(ups, port)| {
            let ds = ups
                .iter()
                .map(|&u| digest[u].clone().ok_or(u))
                .collect::<Result<Vec<_>, _>>()?;
            Ok((port.mode.tag(), ds))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write as _;

    /// A terminal that records what is drawn on it, one entry a call.
    #[derive(Debug, Clone, Default)]
    struct Screen(Arc<Mutex<Vec<String>>>);

    impl Screen {
        fn log(&self, s: String) {
            self.0.lock().unwrap().push(s);
        }
    }

    impl indicatif::TermLike for Screen {
        fn width(&self) -> u16 {
            80
        }
        fn move_cursor_up(&self, n: usize) -> std::io::Result<()> {
            self.log(format!("up {n}"));
            Ok(())
        }
        fn move_cursor_down(&self, n: usize) -> std::io::Result<()> {
            self.log(format!("down {n}"));
            Ok(())
        }
        fn move_cursor_right(&self, _: usize) -> std::io::Result<()> {
            Ok(())
        }
        fn move_cursor_left(&self, _: usize) -> std::io::Result<()> {
            Ok(())
        }
        fn write_line(&self, s: &str) -> std::io::Result<()> {
            self.log(format!("line {s}"));
            Ok(())
        }
        fn write_str(&self, s: &str) -> std::io::Result<()> {
            self.log(format!("str {s}"));
            Ok(())
        }
        fn clear_line(&self) -> std::io::Result<()> {
            self.log("clear".into());
            Ok(())
        }
        fn flush(&self) -> std::io::Result<()> {
            Ok(())
        }
    }

    /// The log's own output, into the same record as the bars' drawing.
    struct Out(Screen);

    impl std::io::Write for Out {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.log(format!("log {}", String::from_utf8_lossy(buf)));
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_log_line_is_written_with_the_bars_cleared_and_drawn_again_below() {
        let screen = Screen::default();
        let bars = indicatif::MultiProgress::with_draw_target(
            indicatif::ProgressDrawTarget::term_like(Box::new(screen.clone())),
        );
        let bar = bars.add(indicatif::ProgressBar::new(10));
        bar.set_style(indicatif::ProgressStyle::with_template("{msg} {pos}/{len}").unwrap());
        bar.set_message("simulate[h=0.3]");
        bar.set_position(4);
        bars.println("").unwrap();
        screen.0.lock().unwrap().clear();
        let mut w = LogWriter {
            bars: &bars,
            out: Out(screen.clone()),
        };
        w.write_all(b"WARN something to know\n").unwrap();
        let seen = screen.0.lock().unwrap().clone();
        let at = seen
            .iter()
            .position(|s| s.starts_with("log WARN"))
            .unwrap_or_else(|| panic!("{seen:?}"));
        // The bar's line was cleared before the log line, and drawn again after it.
        assert!(seen[..at].iter().any(|s| s == "clear"), "{seen:?}");
        assert!(
            seen[at + 1..]
                .iter()
                .any(|s| s.contains("simulate[h=0.3] 4/10")),
            "{seen:?}"
        );
    }
}
