//! Faults a cache shared for months meets, through the binary: damage that no run reads, a
//! full disk, a read-only share, stale locks, many writers at once. Each ends with the store
//! verifying clean and the digests of a clean run.
//!
//! The full-disk and read-only cases mount a small tmpfs or a read-only bind mount, which
//! needs root (or `CAP_SYS_ADMIN`); elsewhere they say so and skip, and the read-only case
//! falls back to file permissions.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::{Env, NodeRow, TINY};

fn digests(rows: &[NodeRow]) -> BTreeMap<String, Option<String>> {
    rows.iter()
        .map(|n| (n.id.clone(), n.digest.clone()))
        .collect()
}

fn row<'r>(rows: &'r [NodeRow], id: &str) -> &'r NodeRow {
    rows.iter()
        .find(|n| n.id == id)
        .unwrap_or_else(|| panic!("{id} not in {rows:?}"))
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

const MEMBER: &str = "simulate[column_height=0.1]";

/// `cache verify`'s exit code and output.
fn verify(env: &Env) -> (Option<i32>, String) {
    let v = env.wavedb(&["cache", "verify"]);
    (v.status.code(), text(&v.stdout))
}

/// The clean run's digests of TINY, computed once per test binary.
fn clean_digests() -> &'static BTreeMap<String, Option<String>> {
    static CLEAN: std::sync::OnceLock<BTreeMap<String, Option<String>>> =
        std::sync::OnceLock::new();
    CLEAN.get_or_init(|| digests(&Env::new(TINY).run_ok(&[])))
}

/// The files of a run's output directory a clean run also writes, with their bytes, leaving
/// out the run's own record (times and statuses).
fn output_files(out: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    for (p, _) in common::snapshot(out) {
        let rel = p.strip_prefix(out).unwrap().to_path_buf();
        let name = rel.to_string_lossy();
        if name.starts_with(".wavedb") || name == "report.html" || name == "run.json" {
            continue;
        }
        files.insert(rel, std::fs::read(&p).unwrap());
    }
    files
}

// ---------------------------------------------------------------- damage that heals

/// A member's simulation whose grid is cached is never read by a run: damage of the same size
/// stays until `verify` finds it, moves it aside, and the next run recomputes it.
#[test]
fn damage_no_run_reads_heals_after_verify() {
    let env = Env::new(TINY);
    let first = env.run_ok(&[]);
    let blob = env.cache_file("blobs", row(&first, MEMBER).digest.as_ref().unwrap(), "");
    let mut bytes = std::fs::read(&blob).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x55;
    std::fs::write(&blob, &bytes).unwrap();
    // Every node is a hit: nothing reads the blob.
    assert!(env.run_ok(&[]).iter().all(|n| n.status == "hit"));
    let (code, out) = verify(&env);
    assert_eq!(code, Some(1), "{out}");
    assert!(
        out.contains("quarantine") && out.contains("the next run recomputes it"),
        "{out}"
    );
    let q = env.dir.path().join("cache/quarantine");
    assert!(q.is_dir(), "damaged files are kept, not deleted");
    let again = env.run_ok(&[]);
    assert_eq!(row(&again, MEMBER).status, "ran");
    assert_eq!(digests(&again), digests(&first));
    assert_eq!(verify(&env).0, Some(0));
    // `gc` empties the quarantine.
    let gc = env.wavedb_ok(&["cache", "gc"]);
    assert!(
        text(&gc.stdout).contains("bytes of quarantine"),
        "{}",
        text(&gc.stdout)
    );
    assert!(!q.exists());
    assert_eq!(verify(&env).0, Some(0));
}

/// A truncated blob is caught by the hit check itself (its size differs from the entry's
/// record), without a `verify` and without reading it.
#[test]
fn a_truncated_blob_is_recomputed_by_the_next_run() {
    let env = Env::new(TINY);
    let first = env.run_ok(&[]);
    let blob = env.cache_file("blobs", row(&first, MEMBER).digest.as_ref().unwrap(), "");
    let bytes = std::fs::read(&blob).unwrap();
    std::fs::write(&blob, &bytes[..bytes.len() - 1]).unwrap();
    let again = env.run_ok(&[]);
    assert_eq!(row(&again, MEMBER).status, "ran");
    assert_eq!(digests(&again), digests(&first));
    assert_eq!(verify(&env).0, Some(0));
}

/// Every kind of damage to an entry file, found by `verify` or by the run itself, is repaired
/// by the next run.
#[test]
fn damaged_entries_are_reported_and_repaired() {
    let env = Env::new(TINY);
    let first = env.run_ok(&[]);
    let key = row(&first, MEMBER).key.clone().unwrap();
    let entry = env.cache_file("actions", &key, ".json");
    let original = std::fs::read_to_string(&entry).unwrap();
    let digest = row(&first, MEMBER).digest.clone().unwrap();
    let other = blake3::hash(b"no such output").to_hex().to_string();
    let damages: [(&str, String); 4] = [
        ("truncated", original[..original.len() / 3].to_string()),
        ("wrong JSON", "{\"key\": 3}".to_string()),
        ("wrong digest", original.replace(&digest, &other)),
        ("missing blob", original.clone()),
    ];
    for (what, damaged) in damages {
        for verify_first in [true, false] {
            std::fs::write(&entry, &damaged).unwrap();
            let blob = env.cache_file("blobs", &digest, "");
            if what == "missing blob" {
                std::fs::remove_file(&blob).unwrap();
            }
            if verify_first {
                let (code, out) = verify(&env);
                assert_eq!(code, Some(1), "{what}: {out}");
            }
            let again = env.run_ok(&[]);
            assert_eq!(row(&again, MEMBER).status, "ran", "{what}");
            assert_eq!(digests(&again), digests(&first), "{what}");
            let (code, out) = verify(&env);
            assert_eq!(
                code,
                Some(0),
                "{what} (verify first: {verify_first}): {out}"
            );
        }
    }
}

// ---------------------------------------------------------------- mounts

/// A mount made for one test, unmounted when dropped.
struct Mount(PathBuf);

impl Mount {
    /// A tmpfs of `size` (e.g. `200k`) at `dir`, or `None` where mounting is not allowed.
    fn tmpfs(dir: &Path, size: &str) -> Option<Mount> {
        std::fs::create_dir_all(dir).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .output()
            .is_ok_and(|o| o.status.success());
        ok.then(|| Mount(dir.to_path_buf()))
    }

    /// `src` again at `dir`, read-only, or `None` where mounting is not allowed.
    fn read_only_bind(src: &Path, dir: &Path) -> Option<Mount> {
        std::fs::create_dir_all(dir).unwrap();
        let run = |args: &[&str]| {
            Command::new("mount")
                .args(args)
                .output()
                .is_ok_and(|o| o.status.success())
        };
        let (s, d) = (src.to_str().unwrap(), dir.to_str().unwrap());
        if !run(&["--bind", s, d]) {
            return None;
        }
        let m = Mount(dir.to_path_buf());
        run(&["-o", "remount,bind,ro", d]).then_some(m)
    }

    fn resize(&self, size: &str) {
        let out = Command::new("mount")
            .args(["-o", &format!("remount,size={size}")])
            .arg(&self.0)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", text(&out.stderr));
    }
}

impl Drop for Mount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).output();
    }
}

fn skip(what: &str) {
    eprintln!("skipped: {what} needs mount(8) as root (or CAP_SYS_ADMIN), not allowed here");
}

// ---------------------------------------------------------------- full disk

/// Runs the tiny pipeline with `dir` (under the work directory) on a tmpfs of `size`: the run
/// fails with exit 1 naming `names` and the cause, the store verifies, and once the file system
/// is resized the rerun gives the clean run's digests. `None` where mounting is not allowed.
fn fill_then_free(env: &Env, dir: &str, size: &str, names: &str) -> Option<Mount> {
    let m = Mount::tmpfs(&env.dir.path().join(dir), size)?;
    let out = env.wavedb(&["run", "p.toml", "--json"]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("No space left on device") && err.contains(names),
        "the message names the path and the cause: {err}"
    );
    let (code, v) = verify(env);
    assert_eq!(code, Some(0), "{v}");
    m.resize("8m");
    assert_eq!(&digests(&env.run_ok(&[])), clean_digests());
    assert_eq!(verify(env).0, Some(0));
    Some(m)
}

/// The cache's file system fills part way: the run fails naming the path, nothing points at a
/// partial blob, and with space again a rerun gives the clean run's digests.
#[test]
fn a_full_cache_disk_fails_cleanly_and_recovers() {
    // The tiny pipeline stores about 360 kB of blobs.
    if fill_then_free(&Env::new(TINY), "cache", "160k", "cache file cache/blobs/").is_none() {
        skip("the full-disk test");
    }
}

/// The output directory's file system fills: the run fails naming the file, the store stays
/// sound, and with space again the rerun writes the clean run's files.
#[test]
fn a_full_output_disk_fails_cleanly_and_recovers() {
    let env = Env::new(TINY);
    let out_dir = env.dir.path().join("out");
    // The tiny pipeline writes about 1.5 MB of files.
    let Some(_mount) = fill_then_free(&env, "out", "500k", "cannot write out/tiny/") else {
        return skip("the full-disk test");
    };
    let clean = Env::new(TINY);
    clean.run_ok(&[]);
    assert_eq!(
        output_files(&out_dir.join("tiny")),
        output_files(&clean.dir.path().join("out/tiny"))
    );
    // No temporary is left in the output directory.
    let temps: Vec<PathBuf> = common::snapshot(&out_dir)
        .into_keys()
        .filter(|p| p.to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(temps.is_empty(), "{temps:?}");
}

// ---------------------------------------------------------------- read-only cache

/// Makes the cache at `dir` read-only for this process: a read-only bind mount as root, file
/// permissions otherwise. Returns the directory to pass as `--cache-dir` and the mount.
fn read_only_cache(env: &Env) -> Option<(PathBuf, Option<Mount>)> {
    let src = env.dir.path().join("cache");
    let is_root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| text(&o.stdout).trim() == "0");
    if is_root {
        let dir = env.dir.path().join("shared");
        let m = Mount::read_only_bind(&src, &dir)?;
        return Some((dir, Some(m)));
    }
    let ok = Command::new("chmod")
        .args(["-R", "a-w"])
        .arg(&src)
        .status()
        .is_ok_and(|s| s.success());
    ok.then_some((src, None))
}

/// A shared cache that cannot be written serves what it holds; a run that must compute says
/// that it cannot store, and a writable `--cache-dir` computes it.
#[test]
fn a_read_only_cache_serves_what_it_holds() {
    let env = Env::new(TINY);
    let first = env.run_ok(&[]);
    let Some((shared, _mount)) = read_only_cache(&env) else {
        return skip("the read-only cache test");
    };
    let shared_s = shared.to_str().unwrap();
    // Everything cached, and the output directory gone: every output is read back.
    std::fs::remove_dir_all(env.dir.path().join("out")).unwrap();
    let out = env.wavedb_ok(&["run", "p.toml", "--json", "--cache-dir", shared_s]);
    let rows = common::parse_nodes(&out.stdout);
    assert!(rows.iter().all(|n| n.status == "hit"), "{rows:?}");
    assert_eq!(digests(&rows), digests(&first));
    assert!(
        text(&out.stderr).contains("read-only"),
        "{}",
        text(&out.stderr)
    );
    // A new α must be computed: refused clearly, the cached part still written.
    let args = [
        "run",
        "p.toml",
        "--json",
        "--cache-dir",
        shared_s,
        "--set",
        "stages.select.alpha=0.7",
    ];
    let out = env.wavedb(&args);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("cache {shared_s} is read-only")) && err.contains("pass --cache-dir"),
        "{err}"
    );
    // Nothing of the share changed.
    let v = env.wavedb(&["cache", "verify", "--cache-dir", shared_s]);
    assert_eq!(v.status.code(), Some(0), "{}", text(&v.stdout));
    // A writable cache of one's own computes it.
    let own = env.wavedb_ok(&[
        "run",
        "p.toml",
        "--json",
        "--cache-dir",
        "own",
        "--set",
        "stages.select.alpha=0.7",
    ]);
    assert!(
        common::parse_nodes(&own.stdout)
            .iter()
            .all(|n| n.status != "failed")
    );
}

// ---------------------------------------------------------------- stale locks

fn cache_stale_after() -> Duration {
    wavedb::cache::STALE_AFTER
}

fn lock_files(env: &Env) -> Vec<PathBuf> {
    std::fs::read_dir(env.dir.path().join("cache/locks"))
        .map(|rd| {
            rd.flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "lock"))
                .collect()
        })
        .unwrap_or_default()
}

/// A run killed while it holds a lock leaves the lock; the next run on this host sees its
/// process is gone and breaks it at once, without waiting for the heartbeat to lapse.
#[test]
fn a_lock_of_a_killed_run_is_broken_at_once() {
    // Members slow enough (a longer simulated time) that the kill lands while a lock is held.
    let slow = ["--set", "stages.simulate.duration=3.0"];
    let env = Env::new(TINY);
    let mut child = env
        .command(&["run", "p.toml", "-q", slow[0], slow[1]])
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while lock_files(&env).is_empty() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(2));
    }
    let _ = child.kill();
    let _ = child.wait();
    let left = lock_files(&env);
    if left.is_empty() {
        // The run finished its locked work before the kill: nothing to break.
        eprintln!("skipped: the run ended before it could be killed holding a lock");
        return;
    }
    let t0 = Instant::now();
    let out = env.wavedb_ok(&["run", "p.toml", "--json", "-v", slow[0], slow[1]]);
    let err = text(&out.stderr);
    assert!(err.contains("breaking stale lock"), "{err}");
    assert!(
        t0.elapsed() < cache_stale_after(),
        "broken by the dead pid, not by the lock's age"
    );
    let clean = digests(&Env::new(TINY).run_ok(&slow));
    assert_eq!(digests(&common::parse_nodes(&out.stdout)), clean);
    assert!(lock_files(&env).is_empty());
}

/// A lock of another host is kept while its heartbeat beats (the run waits) and broken once it
/// lapses.
#[test]
fn a_lock_of_another_host_is_broken_when_its_heartbeat_lapses() {
    let env = Env::new(TINY);
    let keys = env.plan_keys("p.toml");
    let key = &keys[MEMBER];
    let lock = env.dir.path().join(format!("cache/locks/{key}.lock"));
    std::fs::create_dir_all(lock.parent().unwrap()).unwrap();
    std::fs::write(&lock, "another-host 1\n").unwrap();
    let mut child = env
        .command(&["run", "p.toml", "--json", "-v"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Everything else finishes in well under a second; the member waits on the lock.
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        child.try_wait().unwrap().is_none(),
        "the run waits for a beating lock"
    );
    // The holder stops beating: the lock's age passes the limit.
    let old = std::time::SystemTime::now() - Duration::from_secs(60);
    std::fs::File::options()
        .append(true)
        .open(&lock)
        .unwrap()
        .set_modified(old)
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while child.try_wait().unwrap().is_none() {
        assert!(
            Instant::now() < deadline,
            "the run did not break the lapsed lock"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("breaking stale lock"));
    assert_eq!(&digests(&common::parse_nodes(&out.stdout)), clean_digests());
}

// ---------------------------------------------------------------- many writers

/// Four runs of overlapping pipelines share one cache and one output directory, with a
/// `cache gc` in the middle: every run succeeds, the store verifies clean, and every node's
/// digest equals a clean run's.
#[test]
fn four_writers_and_a_gc_share_one_cache() {
    let variants: [&[&str]; 4] = [
        &[],
        &["--set", "stages.select.alpha={ sweep = [1.0, 0.7] }"],
        &[
            "--set",
            "stages.simulate.column.height={ sweep = [0.1, 0.12] }",
        ],
        &["--set", "stages.select.slices=3"],
    ];
    let clean: Vec<BTreeMap<String, Option<String>>> = variants
        .iter()
        .map(|v| digests(&Env::new(TINY).run_ok(v)))
        .collect();
    let env = Env::new(TINY);
    for round in 0..2 {
        let children: Vec<_> = variants
            .iter()
            .map(|v| {
                let mut args = vec!["run", "p.toml", "--json"];
                args.extend_from_slice(v);
                env.command(&args)
                    .stdout(std::process::Stdio::piped())
                    .stderr(std::process::Stdio::piped())
                    .spawn()
                    .unwrap()
            })
            .collect();
        std::thread::sleep(Duration::from_millis(100 + 150 * round));
        let gc = env.wavedb(&["cache", "gc", "--max-size", "1G"]);
        assert!(gc.status.success(), "{}", text(&gc.stderr));
        let deadline = Instant::now() + Duration::from_secs(120);
        for (mut c, want) in children.into_iter().zip(&clean) {
            while c.try_wait().unwrap().is_none() {
                if Instant::now() > deadline {
                    let _ = c.kill();
                    panic!("a writer did not finish in 120 s");
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let out = c.wait_with_output().unwrap();
            assert!(out.status.success(), "round {round}: {}", text(&out.stderr));
            assert_eq!(
                &digests(&common::parse_nodes(&out.stdout)),
                want,
                "round {round}"
            );
        }
        let (code, v) = verify(&env);
        assert_eq!(code, Some(0), "round {round}: {v}");
    }
    // Nothing was lost: each pipeline's rerun finds everything.
    for v in variants {
        assert!(env.run_ok(v).iter().all(|n| n.status == "hit"));
    }
}
