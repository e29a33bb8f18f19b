//! `wavedb submit` and the task side of `run --node` through the binary.
//!
//! The cluster test starts a one-node Slurm cluster with `scripts/slurm-local.sh` (needs root
//! and Debian's `slurm-wlm` and `munge`), submits `tests/data/tiny.toml` with one member made
//! to fail at run time, checks the failure and its cancelled dependents, resubmits the corrected
//! pipeline and compares everything with a local run. It is skipped, with a notice, where Slurm
//! is not installed (or not as root) unless `CI` is set; in CI it must run. The tiny pipeline
//! rather than `pipelines/quick.toml`: it has every stage kind, gathers and variants, so it
//! exercises every kind of edge, yet computes in under a second, leaving the test's time to
//! Slurm's scheduling (about a second per dependency level here) instead of a minute of
//! simulation per round on CI's 2 cores.

mod common;

/// Prints past the test harness's output capture, so the notice shows in `cargo test` and
/// CI logs.
macro_rules! notice {
    ($($arg:tt)*) => {{
        use std::io::Write;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::{Env, TINY, parse_nodes, tiled};

/// Make the member at column height 0.14 fail at run time: a pressure solve limited to 10
/// iterations cannot converge. Parameters are validated before anything runs, so an invalid
/// value would stop the submission itself; a valid value that fails while computing is what
/// a task failure is. Zipped with the column height, the limit applies to that member only,
/// and the other member's parameters (5000 is the default) keep their node key.
const FAILING: [&str; 2] = [
    "stages.simulate.column.height={ sweep = [0.1, 0.14], zip = \"m\" }",
    "stages.simulate.solver.cg_max_iterations={ sweep = [5000, 10], zip = \"m\" }",
];

fn ok(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {}\nstderr: {}",
        out.status.code(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

/// `submit --dry-run --json`: node id → (recipe, key).
fn planned(env: &Env, sets: &[&str]) -> HashMap<String, (String, Option<String>)> {
    let mut args = vec![
        "submit",
        "p.toml",
        "--scheduler",
        "slurm",
        "--dry-run",
        "--json",
    ];
    for s in sets {
        args.extend(["--set", s]);
    }
    let v = json(&ok(&env.wavedb(&args)));
    v["tasks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["node"].as_str().unwrap().to_string(),
                (
                    t["recipe"].as_str().unwrap().to_string(),
                    t["key"].as_str().map(String::from),
                ),
            )
        })
        .collect()
}

#[test]
fn node_task_refuses_another_recipe_or_key() {
    let env = Env::new(TINY);
    let plan = planned(&env, &[]);
    let sim = "simulate[column_height=0.1]";
    let (recipe, key) = plan[sim].clone();
    let other = "0".repeat(64);
    // A wrong recipe is refused before anything runs: exit 2, nothing stored.
    let err = env.wavedb_refused(&["run", "p.toml", "--node", sim, "--expect-recipe", &other]);
    assert!(
        err.contains("recipe") && err.contains(sim) && err.contains("engine"),
        "{err}"
    );
    assert!(
        env.dir
            .path()
            .join("cache/blobs")
            .read_dir()
            .map_or(true, |mut d| d.next().is_none()),
        "nothing stored"
    );
    // So is a wrong key.
    assert!(
        env.wavedb_refused(&["run", "p.toml", "--node", sim, "--expect-key", &other])
            .contains("node key")
    );
    // A recipe computed with other overrides is another node: refused too.
    let changed = planned(&env, &["stages.simulate.l0=0.025"]);
    let (changed_recipe, _) = &changed[sim];
    assert_ne!(changed_recipe, &recipe);
    env.wavedb_refused(&[
        "run",
        "p.toml",
        "--node",
        sim,
        "--expect-recipe",
        changed_recipe,
    ]);
    // The submitter's own values pass.
    let out = env.wavedb(&[
        "run",
        "p.toml",
        "--node",
        sim,
        "--expect-recipe",
        &recipe,
        "--expect-key",
        key.as_deref().unwrap(),
        "--json",
    ]);
    let rows = parse_nodes(ok(&out).as_bytes());
    assert_eq!(rows.len(), 1);
    assert_eq!(
        (rows[0].status.as_str(), rows[0].key.as_ref()),
        ("ran", key.as_ref())
    );
}

#[test]
fn node_task_waits_for_inputs_that_appear_late() {
    let env = Env::new(TINY);
    let grid = "grid[column_height=0.1]";
    // Without waiting, a missing input fails the node at once (exit 1).
    let out = env.wavedb(&["run", "p.toml", "--node", grid]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("is not in the cache"));
    // With a wait, the input written meanwhile by another process is picked up.
    let waiting = env
        .command(&[
            "run",
            "p.toml",
            "--node",
            grid,
            "--wait-inputs",
            "60",
            "--json",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    ok(&env.wavedb(&["run", "p.toml", "--node", "simulate[column_height=0.1]"]));
    let out = waiting.wait_with_output().unwrap();
    let rows = parse_nodes(ok(&out).as_bytes());
    let st: BTreeMap<&str, &str> = rows
        .iter()
        .map(|r| (r.id.as_str(), r.status.as_str()))
        .collect();
    assert_eq!(st[grid], "ran");
    assert_eq!(st["simulate[column_height=0.1]"], "hit");
}

/// A one-node Slurm cluster in a temporary directory; stopped (by the daemons' pid files) on
/// drop, so also when an assertion fails.
struct Cluster {
    dir: tempfile::TempDir,
    script: PathBuf,
}

impl Cluster {
    fn start() -> Cluster {
        let dir = tempfile::tempdir().unwrap();
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm-local.sh");
        let port = free_port_pair();
        let c = Cluster { dir, script };
        let out = Command::new("bash")
            .arg(&c.script)
            .arg("start")
            .arg(c.dir.path())
            .env("SLURM_LOCAL_PORT", port.to_string())
            .output()
            .unwrap();
        // `c` is dropped (and whatever did start is stopped) if this fails.
        assert!(
            out.status.success(),
            "slurm-local.sh start failed: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        c
    }

    fn conf(&self) -> PathBuf {
        self.dir.path().join("slurm.conf")
    }

    /// Job id → (state, reason) once none of `jobs` is pending or running any more.
    fn wait(&self, jobs: &[String], timeout: Duration) -> HashMap<String, (String, String)> {
        let t0 = Instant::now();
        loop {
            let out = Command::new("squeue")
                .env("SLURM_CONF", self.conf())
                .args(["-h", "-t", "all", "-o", "%i|%T|%r", "-j", &jobs.join(",")])
                .output()
                .unwrap();
            let text = String::from_utf8_lossy(&out.stdout);
            let states: HashMap<String, (String, String)> = text
                .lines()
                .filter_map(|l| {
                    let mut f = l.split('|');
                    Some((
                        f.next()?.trim().to_string(),
                        (f.next()?.trim().to_string(), f.next()?.trim().to_string()),
                    ))
                })
                .collect();
            let busy = [
                "PENDING",
                "RUNNING",
                "CONFIGURING",
                "COMPLETING",
                "SUSPENDED",
            ];
            let done = jobs.iter().all(|j| {
                states
                    .get(j)
                    .is_some_and(|(s, _)| !busy.contains(&s.as_str()))
            });
            if done {
                return states;
            }
            assert!(
                t0.elapsed() < timeout,
                "jobs still not finished after {timeout:?}: {states:?}\n{}",
                self.logs()
            );
            std::thread::sleep(Duration::from_millis(250));
        }
    }

    fn logs(&self) -> String {
        let mut s = String::new();
        for f in ["slurmctld.log", "slurmd.log"] {
            let text =
                std::fs::read_to_string(self.dir.path().join("log").join(f)).unwrap_or_default();
            let tail: Vec<&str> = text.lines().rev().take(20).collect();
            s.push_str(&format!("--- {f}\n"));
            for l in tail.iter().rev() {
                s.push_str(l);
                s.push('\n');
            }
        }
        s
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(&self.script)
            .arg("stop")
            .arg(self.dir.path())
            .status();
    }
}

/// A port p with p and p + 1 free (controller and node daemon).
fn free_port_pair() -> u16 {
    for _ in 0..100 {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let p = l.local_addr().unwrap().port();
        if p < 65535 && std::net::TcpListener::bind(("127.0.0.1", p + 1)).is_ok() {
            return p;
        }
    }
    panic!("no two adjacent free ports");
}

fn have(cmd: &str) -> bool {
    Command::new("sh")
        .args([
            "-c",
            &format!("PATH=\"$PATH:/usr/sbin:/sbin\"; command -v {cmd}"),
        ])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// One submission's JSON: node → job id, and the `after` edges.
struct Submitted {
    job: BTreeMap<String, String>,
    after: BTreeMap<String, Vec<String>>,
    cached: BTreeSet<String>,
    queued_before: usize,
}

fn submit(env: &Env, cluster: &Cluster, sets: &[&str]) -> Submitted {
    submit_file(env, cluster, "p.toml", sets)
}

fn submit_file(env: &Env, cluster: &Cluster, file: &str, sets: &[&str]) -> Submitted {
    let mut args = vec!["submit", file, "--scheduler", "slurm", "--json"];
    for s in sets {
        args.extend(["--set", s]);
    }
    let mut c = env.command(&args);
    c.env("SLURM_CONF", cluster.conf());
    let v = json(&ok(&c.output().unwrap()));
    let tasks = v["tasks"].as_array().unwrap();
    let strs = |x: &serde_json::Value| -> Vec<String> {
        x.as_array()
            .unwrap()
            .iter()
            .map(|s| s.as_str().unwrap().to_string())
            .collect()
    };
    Submitted {
        job: tasks
            .iter()
            .map(|t| {
                (
                    t["node"].as_str().unwrap().to_string(),
                    t["job"].as_str().unwrap().to_string(),
                )
            })
            .collect(),
        after: tasks
            .iter()
            .map(|t| (t["node"].as_str().unwrap().to_string(), strs(&t["after"])))
            .collect(),
        cached: strs(&v["cached"]).into_iter().collect(),
        queued_before: tasks
            .iter()
            .filter(|t| t["queued_before"].as_bool().unwrap())
            .count(),
    }
}

/// Everything that depends on `node` through the submitted edges.
fn dependents(s: &Submitted, node: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut grew = true;
    while grew {
        grew = false;
        for (n, ups) in &s.after {
            if !out.contains(n) && ups.iter().any(|u| u == node || out.contains(u)) {
                out.insert(n.clone());
                grew = true;
            }
        }
    }
    out
}

fn plan(env: &Env, extra: &[&str]) -> BTreeMap<String, (String, Option<String>)> {
    let mut args = vec!["plan", "p.toml", "--json"];
    args.extend_from_slice(extra);
    json(&ok(&env.wavedb(&args)))
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["id"].as_str().unwrap().to_string(),
                (
                    r["status"].as_str().unwrap().to_string(),
                    r["key"].as_str().map(String::from),
                ),
            )
        })
        .collect()
}

#[test]
fn slurm_runs_a_pipeline_and_a_resubmission_retries_only_what_failed() {
    let in_ci = std::env::var_os("CI").is_some_and(|v| !v.is_empty());
    let root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    let ready = ["sbatch", "squeue", "slurmctld", "slurmd", "munged"]
        .iter()
        .all(|c| have(c))
        && root;
    if !ready {
        assert!(
            !in_ci,
            "CI must run the Slurm test: install slurm-wlm and munge and run as root"
        );
        notice!(
            "notice: skipping the Slurm test (needs root and the slurm-wlm and munge packages; CI runs it)"
        );
        return;
    }
    let cluster = Cluster::start();
    let env = Env::new(TINY);
    let timeout = Duration::from_secs(300);

    // 1. A submission in which one member fails while it computes.
    let t0 = Instant::now();
    let first = submit(&env, &cluster, &FAILING);
    assert!(first.cached.is_empty() && first.queued_before == 0);
    let ids: Vec<String> = first.job.values().cloned().collect();
    let states = cluster.wait(&ids, timeout);
    let state = |s: &HashMap<String, (String, String)>, job: &str| s[job].clone();
    let bad = "simulate[m=0.14+10]";
    assert_eq!(state(&states, &first.job[bad]).0, "FAILED", "{states:?}");
    let cancelled = dependents(&first, bad);
    let want: BTreeSet<String> = [
        "grid[m=0.14+10]",
        "sdf[m=0.14+10]",
        "features",
        "select[alpha=1]",
        "select[alpha=0.4]",
        "mesh[alpha=1]",
        "mesh[alpha=0.4]",
        "render[alpha=1]",
        "render[alpha=0.4]",
        "report",
    ]
    .into_iter()
    .map(String::from)
    .collect();
    assert_eq!(cancelled, want);
    for n in &cancelled {
        let (st, reason) = state(&states, &first.job[n]);
        assert_eq!(
            (st.as_str(), reason.as_str()),
            ("CANCELLED", "DependencyNeverSatisfied"),
            "{n}"
        );
    }
    for n in [
        "simulate[m=0.1+5000]",
        "grid[m=0.1+5000]",
        "sdf[m=0.1+5000]",
    ] {
        assert_eq!(state(&states, &first.job[n]).0, "COMPLETED", "{n}");
    }
    let logs = env.dir.path().join("out/tiny/slurm");
    let err_log = std::fs::read_dir(&logs)
        .unwrap()
        .map(|f| f.unwrap().path())
        .find(|p| {
            p.to_string_lossy()
                .ends_with(&format!("-{}.err", first.job[bad]))
        })
        .expect("the failed task's log");
    let err = std::fs::read_to_string(err_log).unwrap();
    assert!(err.contains("did not converge"), "{err}");

    // 2. The corrected pipeline: the good member's nodes are cached under the same keys, the
    //    rest is submitted, once, and a second submission right away adds nothing.
    let before = plan(&env, &[]);
    let missing: BTreeSet<String> = before
        .iter()
        .filter(|(_, (st, _))| st != "cached")
        .map(|(id, _)| id.clone())
        .collect();
    let good: BTreeSet<String> = [
        "simulate[column_height=0.1]",
        "grid[column_height=0.1]",
        "sdf[column_height=0.1]",
    ]
    .into_iter()
    .map(String::from)
    .collect();
    assert_eq!(before.len() - missing.len(), good.len());
    assert!(good.iter().all(|n| !missing.contains(n)));
    let t1 = Instant::now();
    let second = submit(&env, &cluster, &[]);
    assert_eq!(second.cached, good);
    assert_eq!(second.job.keys().cloned().collect::<BTreeSet<_>>(), missing);
    let again = submit(&env, &cluster, &[]);
    assert!(
        again
            .job
            .values()
            .all(|j| second.job.values().any(|k| k == j)),
        "a second submission reuses queued jobs or finds them cached"
    );
    assert_eq!(again.queued_before, again.job.len());
    let ids: Vec<String> = second.job.values().cloned().collect();
    let states = cluster.wait(&ids, timeout);
    for (n, j) in &second.job {
        assert_eq!(state(&states, j).0, "COMPLETED", "{n}");
    }
    let cluster_seconds = t1.elapsed().as_secs_f64();
    notice!(
        "failing round {:.1} s, corrected round {cluster_seconds:.1} s on the local cluster",
        (t1 - t0).as_secs_f64()
    );

    // 3. Every node is cached; the results equal a local run into another cache.
    let after = plan(&env, &[]);
    assert!(after.values().all(|(st, _)| st == "cached"), "{after:?}");
    let t2 = Instant::now();
    let local = env.wavedb(&[
        "run",
        "p.toml",
        "--json",
        "--cache-dir",
        "local",
        "--out",
        "out-local",
    ]);
    let local_seconds = t2.elapsed().as_secs_f64();
    let local = parse_nodes(ok(&local).as_bytes());
    let shared = parse_nodes(ok(&env.wavedb(&["run", "p.toml", "--json"])).as_bytes());
    assert!(
        shared.iter().all(|n| n.status == "hit"),
        "nothing is left to compute"
    );
    assert_eq!(local.len(), shared.len());
    for (a, b) in local.iter().zip(&shared) {
        assert_eq!((&a.id, &a.key, &a.digest), (&b.id, &b.key, &b.digest));
    }
    notice!("local run {local_seconds:.2} s");
    ok(&env.wavedb(&["cache", "verify"]));

    // 4. No node was computed twice: the tasks' node records (their `--json` reports) show
    //    each key run once over both submissions, and the store holds exactly one entry per
    //    node of the pipeline (nothing computed under another key).
    let mut ran: BTreeMap<String, usize> = BTreeMap::new();
    for f in std::fs::read_dir(&logs).unwrap() {
        let p = f.unwrap().path();
        if p.extension().is_some_and(|e| e == "out") {
            let text = std::fs::read_to_string(&p).unwrap();
            if text.trim().is_empty() {
                continue; // a cancelled job never started
            }
            for n in parse_nodes(text.as_bytes()) {
                if n.status == "ran" {
                    *ran.entry(n.key.unwrap()).or_default() += 1;
                }
            }
        }
    }
    let keys: BTreeSet<String> = after.values().map(|(_, k)| k.clone().unwrap()).collect();
    assert_eq!(ran.keys().cloned().collect::<BTreeSet<_>>(), keys);
    assert!(ran.values().all(|&n| n == 1), "{ran:?}");
    let store = wavedb::cache::Store::open_existing(&env.dir.path().join("cache")).unwrap();
    let entries: BTreeSet<String> = store.entries().into_iter().map(|e| e.key).collect();
    assert_eq!(entries, keys);

    // 5. The database's features in tiles, one job per pair of member blocks: the assembled
    //    features have the untiled digest, so the jobs after them find their outputs cached.
    std::fs::write(env.dir.path().join("tiled.toml"), tiled(TINY, "2")).unwrap();
    let t3 = Instant::now();
    let third = submit_file(&env, &cluster, "tiled.toml", &[]);
    let tiles: BTreeSet<&str> = third
        .job
        .keys()
        .map(String::as_str)
        .filter(|n| n.starts_with("pairs["))
        .collect();
    assert_eq!(
        tiles,
        BTreeSet::from(["pairs[tile=0]", "pairs[tile=1]", "pairs[tile=2]"])
    );
    assert!(
        third
            .cached
            .iter()
            .all(|n| !n.starts_with("pairs") && n != "features")
    );
    let ids: Vec<String> = third.job.values().cloned().collect();
    let states = cluster.wait(&ids, timeout);
    let mut status: BTreeMap<String, (String, Option<String>)> = BTreeMap::new();
    for (n, j) in &third.job {
        assert_eq!(state(&states, j).0, "COMPLETED", "{n}");
        let out = std::fs::read_dir(&logs)
            .unwrap()
            .map(|f| f.unwrap().path())
            .find(|p| p.to_string_lossy().ends_with(&format!("-{j}.out")))
            .expect("the task's log");
        // A task's report lists the nodes it read too; its own node is the one to take.
        let own = parse_nodes(std::fs::read_to_string(out).unwrap().as_bytes())
            .into_iter()
            .find(|r| &r.id == n)
            .expect("the task reports its node");
        status.insert(own.id, (own.status, own.digest));
    }
    notice!(
        "tiled round {:.1} s on the local cluster",
        t3.elapsed().as_secs_f64()
    );
    let untiled = |id: &str| local.iter().find(|n| n.id == id).unwrap().digest.clone();
    assert_eq!(status["features"].0, "ran");
    assert_eq!(status["features"].1, untiled("features"));
    for (n, (st, digest)) in &status {
        if !n.starts_with("pairs[") && n != "features" {
            assert_eq!(st, "hit", "{n} is cached from the untiled run");
            assert_eq!(digest, &untiled(n), "{n}");
        }
    }
}
