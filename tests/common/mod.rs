//! Shared helpers of the integration tests: a temporary work directory with a pipeline file,
//! and the binary run inside it.
#![allow(dead_code)]

pub mod http;
pub mod mps;
pub mod webdriver;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A small but complete pipeline: two members of a dam break onto still water, a few frames.
pub const TINY: &str = include_str!("../data/tiny.toml");

/// `src` (tiny or a variation of it) with `features` fed by a `dissimilarity` stage `pairs`
/// of `blocks` blocks.
pub fn tiled(src: &str, blocks: &str) -> String {
    let features = "[stages.features]\nkind = \"features\"\ninputs = [\"grid\"]";
    assert!(src.contains(features), "tests/data/tiny.toml changed");
    src.replace(
        features,
        &format!(
            "[stages.pairs]\nkind = \"dissimilarity\"\ninputs = [\"grid\"]\nblocks = {blocks}\n\n\
             [stages.features]\nkind = \"features\"\ninputs = [\"pairs\"]"
        ),
    )
}

/// Runs `f` on a pool of `threads` threads (results are checked equal on one and two).
pub fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool")
        .install(f)
}

/// The numbers of a JSON array (panics on anything else).
pub fn f64s(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Size and modification time of every file under `dir`, by path.
pub fn snapshot(dir: &Path) -> BTreeMap<PathBuf, (u64, std::time::SystemTime)> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let e = e.unwrap();
            let m = e.metadata().unwrap();
            if m.is_dir() {
                stack.push(e.path());
            } else {
                out.insert(e.path(), (m.len(), m.modified().unwrap()));
            }
        }
    }
    out
}

/// One row of `run --json`.
#[derive(Debug, Clone, serde::Deserialize)]
pub struct NodeRow {
    pub id: String,
    pub stage: String,
    pub kind: String,
    pub key: Option<String>,
    pub digest: Option<String>,
    pub status: String,
    pub seconds: f64,
    pub bytes: u64,
}

/// Parses the `nodes` of `run --json`.
pub fn parse_nodes(stdout: &[u8]) -> Vec<NodeRow> {
    let v: serde_json::Value = serde_json::from_slice(stdout)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(stdout)));
    serde_json::from_value(v["nodes"].clone()).unwrap()
}

/// A temporary directory holding `p.toml`; the binary runs with it as working directory and
/// `./cache` as its cache.
pub struct Env {
    pub dir: tempfile::TempDir,
}

impl Env {
    pub fn new(pipeline: &str) -> Env {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("p.toml"), pipeline).unwrap();
        Env { dir }
    }

    pub fn command(&self, args: &[&str]) -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_wavedb"));
        c.args(args)
            .current_dir(self.dir.path())
            .env_remove("WAVEDB_CACHE")
            .env_remove("WAVEDB_LOG");
        c
    }

    pub fn wavedb(&self, args: &[&str]) -> std::process::Output {
        self.command(args).output().unwrap()
    }

    /// The binary with `args`; asserts exit code 0 (showing stderr otherwise).
    pub fn wavedb_ok(&self, args: &[&str]) -> std::process::Output {
        let out = self.wavedb(args);
        assert_eq!(
            out.status.code(),
            Some(0),
            "wavedb {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr)
        );
        out
    }

    /// The binary with `args`; asserts exit code 2 (a refusal) and returns its stderr.
    pub fn wavedb_refused(&self, args: &[&str]) -> String {
        let out = self.wavedb(args);
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(
            out.status.code(),
            Some(2),
            "wavedb {}: {err}",
            args.join(" ")
        );
        err
    }

    /// `run p.toml --json` plus `extra`; asserts success.
    pub fn run_ok(&self, extra: &[&str]) -> Vec<NodeRow> {
        let mut args = vec!["run", "p.toml", "--json"];
        args.extend_from_slice(extra);
        let out = self.wavedb(&args);
        assert!(
            out.status.success(),
            "run failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        parse_nodes(&out.stdout)
    }

    /// Ids of the nodes a run computed.
    pub fn ran(&self, extra: &[&str]) -> Vec<String> {
        self.run_ok(extra)
            .into_iter()
            .filter(|n| n.status == "ran")
            .map(|n| n.id)
            .collect()
    }

    /// Node id → key from `plan --json` of `file`.
    pub fn plan_keys(&self, file: &str) -> std::collections::BTreeMap<String, String> {
        let out = self.wavedb(&["plan", file, "--json"]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        v.as_array()
            .unwrap()
            .iter()
            .map(|r| {
                (
                    r["id"].as_str().unwrap().to_string(),
                    r["key"].as_str().unwrap_or("").to_string(),
                )
            })
            .collect()
    }

    /// The file of a cache entry: `cache/<dir>/<first two of name>/<name><ext>`, e.g. a blob
    /// (`"blobs"`, digest, `""`) or an action entry (`"actions"`, key, `".json"`).
    pub fn cache_file(&self, dir: &str, name: &str, ext: &str) -> PathBuf {
        self.dir
            .path()
            .join("cache")
            .join(dir)
            .join(&name[..2])
            .join(format!("{name}{ext}"))
    }

    pub fn blob_files(&self) -> Vec<PathBuf> {
        let mut out = Vec::new();
        let root = self.dir.path().join("cache/blobs");
        if let Ok(rd) = std::fs::read_dir(&root) {
            for d in rd.flatten() {
                for f in std::fs::read_dir(d.path()).unwrap().flatten() {
                    out.push(f.path());
                }
            }
        }
        out.sort();
        out
    }
}

/// Runs `script` (a file under `tests/`) in the work directory with `args`, by the program the
/// environment variable `var` names (`default` when unset; a path is taken relative to the
/// crate root), and parses each line of its output that is a JSON object. Panics saying which
/// variable to set when the program is missing or fails.
pub fn program_json(
    env: &Env,
    var: &str,
    default: &str,
    script: &str,
    args: &[&str],
) -> Vec<serde_json::Value> {
    let program = match std::env::var(var) {
        Ok(p) if p.contains('/') => std::path::absolute(&p).unwrap().display().to_string(),
        Ok(p) => p,
        Err(_) => default.into(),
    };
    let script = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join(script);
    let out = Command::new(&program)
        .arg(&script)
        .args(args)
        .current_dir(env.dir.path())
        .output()
        .unwrap_or_else(|e| panic!("cannot start `{program}` ({e}): set {var}"));
    assert!(
        out.status.success(),
        "{program} {} failed (set {var}): {}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}
