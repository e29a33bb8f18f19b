//! `wavedb submit`: hands the nodes a pipeline still misses to a cluster scheduler (Slurm),
//! each as a batch job running `wavedb run PIPELINE --node ID` against one shared cache.
//!
//! **One job per node**, not one job array per dependency level. `afterok` on an array waits
//! for every task of it, so with arrays a node would wait for its whole level and one failing
//! member would cancel every node of the next levels, including those that never needed it.
//! Per-node jobs carry the graph's exact edges: a node starts as soon as its own inputs exist,
//! and a failure cancels exactly its dependents (`--kill-on-invalid-dep=yes`), so the rest of
//! the sweep finishes and a resubmission retries only what is missing. The cost is one `sbatch`
//! call per node (milliseconds each); a sweep of hundreds of members stays far below Slurm's
//! default `MaxJobCount` of 10 000.
//!
//! **What is shared.** Every task reads the pipeline file, runs the wavedb binary and writes the
//! cache, the output directory and its log from the same absolute paths as the submitter, so
//! these must be on a file system every compute node mounts. The `--set` overrides are passed
//! on each task's command line verbatim, so a task expands exactly the graph the submitter
//! planned.
//!
//! **Version guard.** Each task gets the node's *recipe* (below) and, when the submitter could
//! already compute it (every input cached), the node key. `run --node` recomputes both and
//! refuses with exit code 2 when they differ: a node binary of another engine or kind version,
//! or a pipeline file changed since submission, never writes into the shared cache under
//! the submitter's plan.
//!
//! **Idempotence.** Only nodes `plan` does not find in the cache are submitted. A node whose
//! job from an earlier submission is still pending or running (found by the job comment
//! `wavedb:<tag>`, a hash of the recipe and the cache directory) is not submitted again: its
//! job id is reused as a dependency. Duplicate work would still be harmless (the store is
//! content-addressed and written by atomic renames), only wasteful.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;

use serde::Serialize;

use crate::app::{self, AppError, Common};
use crate::cache::Store;
use crate::engine::key::recipes;
use crate::engine::{plan, sanitize};
use crate::pipeline::{ConfigError, Pipeline, StageDef};
use crate::stages::facts::{MemoryLimit, Source};

/// Seconds a task waits for its inputs to appear in the cache. A shared file system may show
/// a file written on another host only after its attribute cache expires (NFS: up to a minute
/// by default); the scheduler has already ordered the jobs, so a missing input is late, not
/// absent.
pub const INPUT_WAIT_SECS: u64 = 120;

/// What a task asks the scheduler for.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Resources {
    /// CPUs of the task; wavedb runs with this many threads (`--jobs`).
    pub cpus: u32,
    /// Memory in Slurm's syntax (`512M`, `2G`).
    pub memory: String,
    /// Time limit in Slurm's syntax (`minutes`, `H:MM:SS`, `D-HH:MM:SS`, …).
    pub time: String,
}

/// The defaults of a kind: simulations want a core of their own and time; gathering and
/// meshing want memory; selection and the report want little.
pub fn default_resources(kind: &str) -> Resources {
    let (cpus, memory, time) = match kind {
        "simulate" => (1, "2G", "4:00:00"),
        "grid" | "sdf" => (1, "1G", "1:00:00"),
        "features" => (1, "2G", "1:00:00"),
        "dissimilarity" => (2, "2G", "1:00:00"),
        "select" => (1, "512M", "0:15:00"),
        "mesh" => (2, "2G", "2:00:00"),
        "render" => (1, "1G", "1:00:00"),
        "report" => (1, "512M", "0:15:00"),
        _ => (1, "1G", "1:00:00"),
    };
    Resources {
        cpus,
        memory: memory.into(),
        time: time.into(),
    }
}

/// A stage's resources: its kind's defaults overridden by its `[stages.<name>.resources]`
/// table (`cpus`, `memory`, `time`).
pub fn stage_resources(p: &Pipeline, stage: &StageDef) -> Result<Resources, ConfigError> {
    let mut r = default_resources(&stage.kind);
    let key = |k: &str| format!("stages.{}.resources.{k}", stage.name);
    for (k, v) in &stage.resources {
        match k.as_str() {
            "cpus" => match v.as_integer() {
                Some(n) if (1..=4096).contains(&n) => r.cpus = n as u32,
                _ => {
                    return Err(p.error(&key(k), "must be a whole number of CPUs in [1, 4096]"));
                }
            },
            "memory" => {
                r.memory = memory(v).ok_or_else(|| {
                    p.error(
                        &key(k),
                        "must be a size such as \"512M\", \"4G\" (K, M, G, T) or a number of megabytes",
                    )
                })?
            }
            "time" => {
                r.time = time_limit(v).ok_or_else(|| {
                    p.error(
                        &key(k),
                        "must be a time limit such as \"30:00\", \"2:00:00\", \"1-12:00:00\" or a number of minutes",
                    )
                })?
            }
            _ => {
                return Err(p.error(
                    &key(k),
                    "unknown resource: a stage's resources are `cpus`, `memory` and `time`",
                ));
            }
        }
    }
    Ok(r)
}

fn memory(v: &toml::Value) -> Option<String> {
    match v {
        toml::Value::Integer(n) if *n > 0 => Some(format!("{n}M")),
        toml::Value::String(s) => {
            let s = s.trim();
            let (num, unit) = match s.char_indices().last()? {
                (i, c) if c.is_ascii_alphabetic() => (&s[..i], c.to_ascii_uppercase()),
                _ => (s, 'M'),
            };
            let ok = !num.is_empty()
                && num.bytes().all(|b| b.is_ascii_digit())
                && num.parse::<u64>().is_ok_and(|n| n > 0)
                && "KMGT".contains(unit);
            ok.then(|| format!("{num}{unit}"))
        }
        _ => None,
    }
}

/// Bytes of a memory size as [`memory`] writes it (`512M`, `4G`; Slurm's units are powers of
/// 1024).
fn memory_bytes(s: &str) -> f64 {
    let (num, unit) = s.split_at(s.len() - 1);
    let scale = match unit {
        "K" => 1024f64,
        "M" => 1024f64.powi(2),
        "G" => 1024f64.powi(3),
        _ => 1024f64.powi(4),
    };
    num.parse::<f64>().unwrap_or(0.0) * scale
}

/// Accepts Slurm's time formats: `M`, `M:S`, `H:M:S`, `D-H`, `D-H:M`, `D-H:M:S`.
fn time_limit(v: &toml::Value) -> Option<String> {
    let s = match v {
        toml::Value::Integer(n) if *n > 0 => return Some(n.to_string()),
        toml::Value::String(s) => s.trim(),
        _ => return None,
    };
    let number = |t: &str| !t.is_empty() && t.bytes().all(|b| b.is_ascii_digit());
    let (days, rest) = match s.split_once('-') {
        Some((d, r)) => (Some(d), r),
        None => (None, s),
    };
    let parts: Vec<&str> = rest.split(':').collect();
    let ok = days.is_none_or(number)
        && parts.len() <= 3
        && parts.iter().all(|p| number(p))
        && s.bytes().any(|b| b != b'0' && b.is_ascii_digit());
    ok.then(|| s.to_string())
}

/// Options of `wavedb submit`.
#[derive(Debug, Clone, Default)]
pub struct SubmitOptions {
    /// Submit only what these stages need (default: every sink).
    pub targets: Vec<String>,
    /// Slurm partition.
    pub partition: Option<String>,
    /// Extra arguments for every `sbatch` call, verbatim.
    pub sbatch_args: Vec<String>,
    /// Print the scripts; submit nothing and write no script or log.
    pub dry_run: bool,
    /// Where scripts and task logs go (default `<output>/slurm`).
    pub log_dir: Option<PathBuf>,
    /// The wavedb binary the tasks run (default: this one).
    pub wavedb: Option<PathBuf>,
}

/// One node handed to the scheduler.
#[derive(Debug, Clone, Serialize)]
pub struct Task {
    /// Node id.
    pub node: String,
    /// Stage.
    pub stage: String,
    /// Kind.
    pub kind: String,
    /// The node's recipe ([`crate::engine::key::recipes`]).
    pub recipe: String,
    /// The node key, when every input was cached at submission.
    pub key: Option<String>,
    /// What the job asks for.
    pub resources: Resources,
    /// Nodes (also submitted) whose jobs this one waits for.
    pub after: Vec<String>,
    /// The job id (none in a dry run).
    pub job: Option<String>,
    /// True when the job was already queued by an earlier submission and reused.
    pub queued_before: bool,
    /// The batch script.
    pub script: String,
}

/// What `wavedb submit` did.
#[derive(Debug, Clone, Serialize)]
pub struct SubmitReport {
    /// Pipeline name.
    pub pipeline: String,
    /// Nodes already in the cache (not submitted).
    pub cached: Vec<String>,
    /// Nodes handed to the scheduler, in dependency order.
    pub tasks: Vec<Task>,
    /// Scripts and logs directory.
    pub log_dir: PathBuf,
    /// Nothing was submitted.
    pub dry_run: bool,
}

/// The scheduler's side: what is queued, and submitting one script.
pub trait Scheduler {
    /// Comment → job id of this user's jobs that are pending or running.
    fn queued(&mut self) -> Result<HashMap<String, String>, String>;
    /// Submits a batch script with extra arguments; returns the job id.
    fn submit(&mut self, script: &Path, extra: &[String]) -> Result<String, String>;
}

/// Slurm through its `sbatch` and `squeue` commands (found on `PATH`; `SLURM_CONF` and the
/// rest of the environment are theirs).
pub struct Slurm;

impl Scheduler for Slurm {
    fn queued(&mut self) -> Result<HashMap<String, String>, String> {
        let out = Command::new("squeue")
            .args([
                "--noheader",
                "--me",
                "--states=PENDING,RUNNING,CONFIGURING,SUSPENDED,REQUEUED",
                "--format=%i|%k",
            ])
            .output()
            .map_err(|e| format!("cannot run squeue: {e}"))?;
        if !out.status.success() {
            return Err(format!(
                "squeue failed: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            ));
        }
        Ok(String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| l.split_once('|'))
            .map(|(job, comment)| (comment.trim().to_string(), job.trim().to_string()))
            .collect())
    }

    fn submit(&mut self, script: &Path, extra: &[String]) -> Result<String, String> {
        let out = Command::new("sbatch")
            .arg("--parsable")
            .args(extra)
            .arg(script)
            .output()
            .map_err(|e| {
                if e.kind() == std::io::ErrorKind::NotFound {
                    "sbatch not found: install Slurm's client commands (or use --dry-run)"
                        .to_string()
                } else {
                    format!("cannot run sbatch: {e}")
                }
            })?;
        let text = String::from_utf8_lossy(&out.stdout);
        // `--parsable` prints `jobid` or `jobid;cluster`.
        let id = text.trim().split(';').next().unwrap_or("").to_string();
        if !out.status.success() || id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
            return Err(format!(
                "sbatch {} failed: {}{}",
                script.display(),
                String::from_utf8_lossy(&out.stderr).trim(),
                text.trim()
            ));
        }
        Ok(id)
    }
}

/// Quotes a word for `sh` when it needs it.
pub fn sh_quote(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "_./=:,+@%-".contains(c));
    if plain {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// Paths and names that go into `#SBATCH` directives must not need quoting there.
fn directive_safe(what: &str, s: &str) -> Result<(), AppError> {
    if s.is_empty()
        || s.chars()
            .any(|c| c.is_whitespace() || "'\"\\%$`#".contains(c) || c.is_control())
    {
        return Err(AppError::Usage(format!(
            "{what} `{s}` cannot go into a batch script directive: use a path or name without spaces, quotes, `%`, `$`, `#` or `\\`"
        )));
    }
    Ok(())
}

/// Where `submit` writes a node's batch script.
pub fn script_path(log_dir: &Path, node: &str) -> PathBuf {
    log_dir.join(format!("{}.sbatch", stem(node)))
}

/// Plans the pipeline and submits every node missing from the cache, in dependency order.
pub fn submit(
    c: &Common,
    opts: &SubmitOptions,
    sched: &mut dyn Scheduler,
) -> Result<SubmitReport, AppError> {
    let g = app::load(c)?;
    let tg = app::targets(&g, &opts.targets)?;
    // Every stage's resources are checked before anything is submitted.
    let mut resources: BTreeMap<&str, Resources> = BTreeMap::new();
    for s in &g.pipeline.stages {
        resources.insert(&s.name, stage_resources(&g.pipeline, s)?);
    }
    // Each job to submit may use the memory it asks for, not this machine's.
    g.check_memory(&app::to_compute(c, &g, &tg), &|n| {
        let asked = &resources[n.meta.stage.as_str()].memory;
        Some(MemoryLimit {
            bytes: memory_bytes(asked),
            request: Some((
                Source {
                    node: n.meta.id.clone(),
                    key: format!("stages.{}.resources.memory", n.meta.stage),
                },
                asked.clone(),
            )),
        })
    })?;
    // A dry run writes nothing, not even an empty cache.
    let store = if opts.dry_run {
        Store::read_only(&c.cache_dir)
    } else {
        Store::open(&c.cache_dir)?
    };
    // The queue before the cache: a job that finishes in between is then seen as cached, not
    // missed by both and submitted twice.
    let queued = if opts.dry_run {
        HashMap::new()
    } else {
        sched.queued().unwrap_or_else(|e| {
            tracing::warn!("{e}; jobs queued earlier are not detected");
            HashMap::new()
        })
    };
    let rows = plan::plan(&g, &store, &tg);
    let recipe = recipes(&g);
    let index: HashMap<&str, usize> = g
        .nodes
        .iter()
        .enumerate()
        .map(|(i, n)| (n.meta.id.as_str(), i))
        .collect();

    let abs = |p: &Path, what: &str| {
        std::path::absolute(p).map_err(|e| AppError::Usage(format!("{what} {}: {e}", p.display())))
    };
    let cwd = std::env::current_dir()
        .map_err(|e| AppError::Usage(format!("no working directory: {e}")))?;
    let cache = abs(&c.cache_dir, "cache directory")?;
    let pipeline = abs(&c.pipeline, "pipeline file")?;
    let wavedb = match &opts.wavedb {
        Some(p) => abs(p, "wavedb binary")?,
        None => std::env::current_exe()
            .map_err(|e| AppError::Usage(format!("cannot find this wavedb binary: {e}")))?,
    };
    let log_dir = match &opts.log_dir {
        Some(d) => abs(d, "log directory")?,
        None => cwd.join(&g.pipeline.output).join("slurm"),
    };
    directive_safe("the log directory", &log_dir.to_string_lossy())?;
    if let Some(p) = &opts.partition {
        directive_safe("the partition", p)?;
    }

    if !opts.dry_run {
        std::fs::create_dir_all(&log_dir).map_err(|e| {
            AppError::Usage(format!(
                "cannot create the log directory {}: {e}",
                log_dir.display()
            ))
        })?;
    }

    let mut report = SubmitReport {
        pipeline: g.pipeline.name.clone(),
        cached: Vec::new(),
        tasks: Vec::new(),
        log_dir: log_dir.clone(),
        dry_run: opts.dry_run,
    };
    // Node index → its job (or, in a dry run, a placeholder naming it).
    let mut job_of: HashMap<usize, String> = HashMap::new();
    for row in &rows {
        if row.status == "cached" {
            report.cached.push(row.id.clone());
            continue;
        }
        let i = index[row.id.as_str()];
        let node = &g.nodes[i];
        let res = resources[node.meta.stage.as_str()].clone();
        let mut ups: Vec<usize> = node
            .inputs
            .iter()
            .flatten()
            .copied()
            .filter(|u| job_of.contains_key(u))
            .collect();
        ups.sort();
        ups.dedup();
        let deps: Vec<&str> = ups.iter().map(|u| job_of[u].as_str()).collect();
        let tag = job_tag(&recipe[i], &cache);
        let key = row.key.clone();
        let script = script(&ScriptParts {
            pipeline_name: &g.pipeline.name,
            node: &node.meta.id,
            tag: &tag,
            res: &res,
            log_dir: &log_dir,
            partition: opts.partition.as_deref(),
            deps: &deps,
            cwd: &cwd,
            wavedb: &wavedb,
            pipeline: &pipeline,
            cache: &cache,
            recipe: &recipe[i],
            key: key.as_deref(),
            sets: &c.sets,
        });
        let (job, queued_before) = if opts.dry_run {
            (None, false)
        } else if let Some(j) = queued.get(&tag) {
            (Some(j.clone()), true)
        } else {
            let path = script_path(&log_dir, &node.meta.id);
            crate::cache::write_atomic(&path, script.as_bytes())?;
            let id = sched.submit(&path, &opts.sbatch_args).map_err(|e| {
                let done: Vec<String> = report
                    .tasks
                    .iter()
                    .map(|t| format!("{} -> {}", t.node, t.job.as_deref().unwrap_or("?")))
                    .collect();
                AppError::Failed(format!(
                    "{e}\nsubmitted before the failure: {}; submitting again reuses those jobs",
                    if done.is_empty() {
                        "nothing".to_string()
                    } else {
                        done.join(", ")
                    }
                ))
            })?;
            (Some(id), false)
        };
        job_of.insert(
            i,
            job.clone()
                .unwrap_or_else(|| format!("<job of {}>", node.meta.id)),
        );
        report.tasks.push(Task {
            node: node.meta.id.clone(),
            stage: node.meta.stage.clone(),
            kind: node.kind.name().to_string(),
            recipe: recipe[i].clone(),
            key,
            resources: res,
            after: ups.iter().map(|&u| g.nodes[u].meta.id.clone()).collect(),
            job,
            queued_before,
            script,
        });
    }
    Ok(report)
}

/// A node id as a file stem and job name: `mesh[alpha=0.7]` → `mesh.alpha=0.7`.
fn stem(id: &str) -> String {
    sanitize(&id.replacen('[', ".", 1).replace(']', ""))
}

/// The job comment that identifies a node's job on one cache.
fn job_tag(recipe: &str, cache: &Path) -> String {
    let mut h = blake3::Hasher::new();
    h.update(recipe.as_bytes());
    h.update(b"\0");
    h.update(cache.as_os_str().as_encoded_bytes());
    format!("wavedb:{}", &h.finalize().to_hex()[..32])
}

struct ScriptParts<'a> {
    pipeline_name: &'a str,
    node: &'a str,
    tag: &'a str,
    res: &'a Resources,
    log_dir: &'a Path,
    partition: Option<&'a str>,
    deps: &'a [&'a str],
    cwd: &'a Path,
    wavedb: &'a Path,
    pipeline: &'a Path,
    cache: &'a Path,
    recipe: &'a str,
    key: Option<&'a str>,
    sets: &'a [String],
}

fn script(p: &ScriptParts) -> String {
    let file = stem(p.node);
    let logs = p.log_dir.to_string_lossy();
    let mut s = String::new();
    s.push_str("#!/bin/sh\n");
    s.push_str(&format!(
        "# node {} of pipeline {}, written by `wavedb submit`\n",
        p.node, p.pipeline_name
    ));
    let mut d = |line: String| s.push_str(&format!("#SBATCH {line}\n"));
    d(format!("--job-name={}:{file}", p.pipeline_name));
    d(format!("--comment={}", p.tag));
    d("--nodes=1".into());
    d("--ntasks=1".into());
    d(format!("--cpus-per-task={}", p.res.cpus));
    d(format!("--mem={}", p.res.memory));
    d(format!("--time={}", p.res.time));
    d(format!("--output={logs}/{file}-%j.out"));
    d(format!("--error={logs}/{file}-%j.err"));
    if let Some(part) = p.partition {
        d(format!("--partition={part}"));
    }
    if !p.deps.is_empty() {
        d(format!("--dependency=afterok:{}", p.deps.join(":")));
        d("--kill-on-invalid-dep=yes".into());
    }
    let q = |x: &Path| sh_quote(&x.to_string_lossy());
    s.push_str(&format!("cd {} || exit 1\n", q(p.cwd)));
    let mut cmd = format!(
        "exec {} -v run {} --node {} --cache-dir {} --jobs {} --expect-recipe {}",
        q(p.wavedb),
        q(p.pipeline),
        sh_quote(p.node),
        q(p.cache),
        p.res.cpus,
        p.recipe
    );
    if let Some(k) = p.key {
        cmd.push_str(&format!(" --expect-key {k}"));
    }
    cmd.push_str(&format!(" --wait-inputs {INPUT_WAIT_SECS} --json"));
    for set in p.sets {
        cmd.push_str(&format!(" --set {}", sh_quote(set)));
    }
    s.push_str(&cmd);
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::Graph;

    const TINY: &str = include_str!("../tests/data/tiny.toml");

    /// A scheduler that records submissions and answers with increasing job ids.
    #[derive(Default)]
    struct Fake {
        queued: HashMap<String, String>,
        scripts: Vec<String>,
        extra: Vec<Vec<String>>,
    }

    impl Scheduler for Fake {
        fn queued(&mut self) -> Result<HashMap<String, String>, String> {
            Ok(self.queued.clone())
        }
        fn submit(&mut self, script: &Path, extra: &[String]) -> Result<String, String> {
            self.scripts.push(std::fs::read_to_string(script).unwrap());
            self.extra.push(extra.to_vec());
            Ok((100 + self.scripts.len()).to_string())
        }
    }

    fn setup(pipeline: &str) -> (tempfile::TempDir, Common) {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("p.toml"), pipeline).unwrap();
        let c = Common {
            pipeline: dir.path().join("p.toml"),
            sets: vec![],
            cache_dir: dir.path().join("cache"),
        };
        (dir, c)
    }

    fn opts(dir: &Path) -> SubmitOptions {
        SubmitOptions {
            log_dir: Some(dir.join("logs")),
            wavedb: Some("/shared/bin/wavedb".into()),
            ..SubmitOptions::default()
        }
    }

    fn dependency(script: &str) -> Vec<String> {
        script
            .lines()
            .find_map(|l| l.strip_prefix("#SBATCH --dependency=afterok:"))
            .map(|d| d.split(':').map(String::from).collect())
            .unwrap_or_default()
    }

    #[test]
    fn every_missing_node_gets_one_job_with_exact_edges() {
        let (dir, c) = setup(TINY);
        let mut fake = Fake::default();
        let r = submit(&c, &opts(dir.path()), &mut fake).unwrap();
        let g = app::load(&c).unwrap();
        assert_eq!(r.tasks.len(), g.nodes.len(), "nothing is cached yet");
        assert!(r.cached.is_empty());
        let job: HashMap<&str, &str> = r
            .tasks
            .iter()
            .map(|t| (t.node.as_str(), t.job.as_deref().unwrap()))
            .collect();
        for (t, script) in r.tasks.iter().zip(&fake.scripts) {
            assert_eq!(&t.script, script);
            let i = g.find(&t.node).unwrap();
            let mut want: Vec<&str> = g.nodes[i]
                .inputs
                .iter()
                .flatten()
                .map(|&u| job[g.nodes[u].meta.id.as_str()])
                .collect();
            want.sort();
            want.dedup();
            let mut got = dependency(script);
            got.sort();
            assert_eq!(got, want, "{}", t.node);
            // A task without inputs has no dependency; one with inputs dies with them.
            assert_eq!(
                script.contains("--kill-on-invalid-dep=yes"),
                !want.is_empty()
            );
            // Only the first level's keys are known at submission.
            assert_eq!(t.key.is_some(), t.stage == "simulate", "{}", t.node);
        }
        // The features node gathers both members' grids.
        let f = r.tasks.iter().find(|t| t.node == "features").unwrap();
        assert_eq!(
            f.after,
            ["grid[column_height=0.1]", "grid[column_height=0.14]"]
        );
    }

    #[test]
    fn the_task_command_carries_overrides_resources_and_guards() {
        let pipeline = TINY.replace(
            "[stages.grid]\nkind = \"grid\"\ninputs = [\"simulate\"]\n",
            "[stages.grid]\nkind = \"grid\"\ninputs = [\"simulate\"]\nresources = { cpus = 2, memory = 3000, time = 45 }\n",
        );
        let (dir, mut c) = setup(&pipeline);
        c.sets = vec!["stages.select.alpha={ sweep = [0.9, 0.5] }".into()];
        let mut o = opts(dir.path());
        o.partition = Some("batch".into());
        o.sbatch_args = vec!["--account=waves".into()];
        let mut fake = Fake::default();
        let r = submit(&c, &o, &mut fake).unwrap();
        let grid = r.tasks.iter().find(|t| t.stage == "grid").unwrap();
        assert_eq!(
            grid.resources,
            Resources {
                cpus: 2,
                memory: "3000M".into(),
                time: "45".into()
            }
        );
        assert!(grid.script.contains("#SBATCH --cpus-per-task=2\n"));
        assert!(grid.script.contains(" --jobs 2 "));
        assert!(grid.script.contains("#SBATCH --partition=batch\n"));
        assert!(
            grid.script
                .contains(" --set 'stages.select.alpha={ sweep = [0.9, 0.5] }'\n")
        );
        assert!(
            grid.script
                .contains(&format!("--expect-recipe {}", grid.recipe))
        );
        assert!(grid.script.contains("exec /shared/bin/wavedb -v run "));
        let sim = r.tasks.iter().find(|t| t.stage == "simulate").unwrap();
        assert!(
            sim.script
                .contains(&format!("--expect-key {}", sim.key.as_deref().unwrap()))
        );
        assert_eq!(sim.resources, default_resources("simulate"));
        assert!(fake.extra.iter().all(|e| e == &["--account=waves"]));
        // The overridden sweep reached the graph: select variants are 0.9 and 0.5.
        assert!(r.tasks.iter().any(|t| t.node == "select[alpha=0.9]"));
    }

    #[test]
    fn cached_nodes_and_queued_jobs_are_not_submitted_again() {
        let (dir, c) = setup(TINY);
        let mut first = Fake::default();
        let r1 = submit(&c, &opts(dir.path()), &mut first).unwrap();
        // Everything from the first submission is still queued: nothing new is submitted and
        // the same job ids come back.
        let mut second = Fake::default();
        for (t, s) in r1.tasks.iter().zip(&first.scripts) {
            let tag = s
                .lines()
                .find_map(|l| l.strip_prefix("#SBATCH --comment="))
                .unwrap();
            second.queued.insert(tag.into(), t.job.clone().unwrap());
        }
        let r2 = submit(&c, &opts(dir.path()), &mut second).unwrap();
        assert!(second.scripts.is_empty());
        assert!(r2.tasks.iter().all(|t| t.queued_before));
        let jobs = |r: &SubmitReport| r.tasks.iter().map(|t| t.job.clone()).collect::<Vec<_>>();
        assert_eq!(jobs(&r1), jobs(&r2));
        // Once the simulations are cached, only the rest is submitted, without edges to them.
        let g = app::load(&c).unwrap();
        let store = Store::open(&c.cache_dir).unwrap();
        let sims = g.stage_nodes("simulate");
        let opts_run = crate::engine::exec::Options {
            out_dir: dir.path().join("out"),
            progress: false,
            only: None,
            files: true,
            memo: None,
            known: None,
        };
        let ran = crate::engine::exec::run(&g, &store, &sims, &opts_run);
        assert!(!ran.failed());
        let mut third = Fake::default();
        let r3 = submit(&c, &opts(dir.path()), &mut third).unwrap();
        assert_eq!(r3.cached.len(), sims.len());
        assert_eq!(r3.tasks.len(), g.nodes.len() - sims.len());
        let grid = r3.tasks.iter().find(|t| t.stage == "grid").unwrap();
        assert!(grid.after.is_empty() && dependency(&grid.script).is_empty());
        assert!(grid.key.is_some(), "its inputs are cached now");
    }

    #[test]
    fn dry_run_submits_and_writes_nothing() {
        let (dir, c) = setup(TINY);
        let mut fake = Fake::default();
        let mut o = opts(dir.path());
        o.dry_run = true;
        let r = submit(&c, &o, &mut fake).unwrap();
        assert!(fake.scripts.is_empty() && r.tasks.iter().all(|t| t.job.is_none()));
        assert!(!dir.path().join("logs").exists());
        let f = r.tasks.iter().find(|t| t.node == "features").unwrap();
        assert!(f.script.contains(
            "#SBATCH --dependency=afterok:<job of grid[column_height=0.1]>:<job of grid[column_height=0.14]>\n"
        ));
    }

    #[test]
    fn memory_requests_are_read_in_slurms_units() {
        let v = |t: &str| memory(&t.parse::<toml::Table>().unwrap()["m"]).unwrap();
        assert_eq!(memory_bytes(&v("m = 512")), 512.0 * 1048576.0);
        assert_eq!(memory_bytes(&v("m = \"64k\"")), 65536.0);
        assert_eq!(memory_bytes(&v("m = \"2G\"")), 2147483648.0);
        assert_eq!(memory_bytes(&v("m = \"1T\"")), 1099511627776.0);
        for kind in ["simulate", "grid", "features", "mesh", "other"] {
            assert!(memory_bytes(&default_resources(kind).memory) >= 512.0 * 1048576.0);
        }
    }

    #[test]
    fn resources_never_enter_keys_and_bad_ones_are_located() {
        let with = TINY.replace(
            "band = 3.0\n",
            "band = 3.0\n\n[stages.sdf.resources]\ncpus = 4\nmemory = \"8G\"\ntime = \"1-00:00:00\"\n",
        );
        let g0 = Graph::build(Pipeline::parse(Path::new("p.toml"), TINY, &[]).unwrap()).unwrap();
        let g1 = Graph::build(Pipeline::parse(Path::new("p.toml"), &with, &[]).unwrap()).unwrap();
        assert_eq!(recipes(&g0), recipes(&g1));
        for (a, b) in g0.nodes.iter().zip(&g1.nodes) {
            assert_eq!(a.params, b.params);
        }
        let sdf = g1.pipeline.stage("sdf").unwrap();
        assert_eq!(
            stage_resources(&g1.pipeline, sdf).unwrap(),
            Resources {
                cpus: 4,
                memory: "8G".into(),
                time: "1-00:00:00".into()
            }
        );
        for (bad, key) in [
            ("cpus = 0", "cpus"),
            ("cpus = 1.5", "cpus"),
            ("memory = \"lots\"", "memory"),
            ("memory = \"2X\"", "memory"),
            ("time = \"1:xx\"", "time"),
            ("time = \"0\"", "time"),
            ("gpus = 1", "gpus"),
        ] {
            let text = TINY.replace(
                "band = 3.0\n",
                &format!("band = 3.0\nresources = {{ {bad} }}\n"),
            );
            let p = Pipeline::parse(Path::new("p.toml"), &text, &[]).unwrap();
            let e = stage_resources(&p, p.stage("sdf").unwrap()).unwrap_err();
            assert_eq!(e.key, format!("stages.sdf.resources.{key}"), "{bad}");
            assert!(e.location.starts_with("p.toml:"), "{e}");
        }
        let text = TINY.replace("band = 3.0\n", "band = 3.0\nresources = 2\n");
        let e = Pipeline::parse(Path::new("p.toml"), &text, &[]).unwrap_err();
        assert_eq!(e.key, "stages.sdf.resources");
    }

    #[test]
    fn recipes_follow_parameters_and_inputs() {
        let g0 = Graph::build(Pipeline::parse(Path::new("p.toml"), TINY, &[]).unwrap()).unwrap();
        let sets = ["stages.grid.iso=0.45".to_string()];
        let g1 = Graph::build(Pipeline::parse(Path::new("p.toml"), TINY, &sets).unwrap()).unwrap();
        let (r0, r1) = (recipes(&g0), recipes(&g1));
        for (i, n) in g0.nodes.iter().enumerate() {
            // The simulations do not depend on the grid; everything downstream of it does.
            assert_eq!(r0[i] == r1[i], n.meta.stage == "simulate", "{}", n.meta.id);
        }
    }

    #[test]
    fn words_are_quoted_for_sh() {
        assert_eq!(sh_quote("/a/b-c_d.toml"), "/a/b-c_d.toml");
        assert_eq!(sh_quote("select[alpha=1]"), "'select[alpha=1]'");
        assert_eq!(sh_quote("it's"), r"'it'\''s'");
        assert_eq!(sh_quote(""), "''");
        assert!(directive_safe("x", "/tmp/a b").is_err());
        assert!(directive_safe("x", "/tmp/a%j").is_err());
        assert!(directive_safe("x", "/tmp/ab").is_ok());
    }
}
