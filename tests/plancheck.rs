//! Plan-time cross-stage checks through the binary, driven by the pipeline files in
//! `tests/data/conflicts/`. Each file holds one parameter that is valid alone but contradicts
//! an upstream stage's, marked `# <- conflict` on its line, and says in its header which key
//! the diagnostic names (`# key: ...`) and a phrase of its message (`# says: ...`).
//!
//! `wavedb plan`, `run` and `submit` must each refuse such a file with exit code 2 before
//! anything runs, naming the file, the line and the key, and write nothing: no cache, no
//! output directory, and an existing cache and output stay byte for byte as they were.

mod common;

use std::path::{Path, PathBuf};

use common::{Env, TINY, snapshot};

/// One conflict file: its name, text, and what its diagnostic must say.
struct Case {
    name: String,
    text: String,
    key: String,
    says: String,
    line: usize,
}

fn cases() -> Vec<Case> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/conflicts");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            let header = |tag: &str| -> String {
                text.lines()
                    .find_map(|l| l.strip_prefix(&format!("# {tag}: ")))
                    .unwrap_or_else(|| panic!("{}: no `# {tag}:` line", p.display()))
                    .to_string()
            };
            let marked: Vec<usize> = text
                .lines()
                .enumerate()
                .filter(|(_, l)| l.contains("# <- conflict"))
                .map(|(i, _)| i + 1)
                .collect();
            assert_eq!(marked.len(), 1, "{}: mark one line", p.display());
            Case {
                name: p.file_name().unwrap().to_string_lossy().into_owned(),
                key: header("key"),
                says: header("says"),
                line: marked[0],
                text,
            }
        })
        .collect()
}

/// The commands that read a pipeline and would compute or submit.
fn commands(file: &str) -> Vec<Vec<String>> {
    let v = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    vec![
        v(&["plan", file]),
        v(&["run", file]),
        v(&["run", file, "--json"]),
        v(&["submit", file, "--scheduler", "slurm", "--dry-run"]),
        v(&["submit", file, "--scheduler", "slurm"]),
    ]
}

/// Every file, every command: exit code 2, a message naming `file:line:`, the key and the
/// phrase; nothing created in the working directory but the file itself.
#[test]
fn every_conflict_is_refused_at_plan_time() {
    let cases = cases();
    assert!(cases.len() >= 14, "{} conflict files", cases.len());
    for c in &cases {
        let env = Env::new("");
        std::fs::write(env.dir.path().join(&c.name), &c.text).unwrap();
        for args in commands(&c.name) {
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            let out = env.wavedb(&args);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{} {args:?}: {err}", c.name);
            let at = format!("{}:{}:", c.name, c.line);
            assert!(
                err.contains(&at) && err.contains(&c.key) && err.contains(&c.says),
                "{} {args:?}: wanted {at}, {} and {:?} in: {err}",
                c.name,
                c.key,
                c.says
            );
            assert!(out.stdout.is_empty(), "{} {args:?} printed a plan", c.name);
            assert!(!err.contains("panicked"), "{err}");
            let mut left: Vec<String> = std::fs::read_dir(env.dir.path())
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            left.sort();
            let mut want = vec!["p.toml".to_string(), c.name.clone()];
            want.sort();
            assert_eq!(left, want, "{} {args:?}", c.name);
        }
    }
}

/// A refused pipeline leaves a cache and output directory that a good run filled exactly as
/// they were, even when it shares the good run's output directory.
#[test]
fn a_refused_pipeline_leaves_an_existing_cache_and_output_untouched() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let state = || {
        let mut s = snapshot(&env.dir.path().join("cache"));
        s.extend(snapshot(&env.dir.path().join("out")));
        s
    };
    let before = state();
    assert!(before.len() > 50, "{} files", before.len());
    for c in cases() {
        // Same output directory as the good run, so its files are in the way too.
        let text = c.text.replace(
            &format!("output = \"out/{}\"", c.name.trim_end_matches(".toml")),
            "output = \"out/tiny\"",
        );
        std::fs::write(env.dir.path().join("p.toml"), &text).unwrap();
        for args in commands("p.toml") {
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            let out = env.wavedb(&args);
            assert_eq!(out.status.code(), Some(2), "{} {args:?}", c.name);
        }
    }
    std::fs::write(env.dir.path().join("p.toml"), TINY).unwrap();
    let after = state();
    let changed: Vec<&PathBuf> = before
        .keys()
        .chain(after.keys())
        .filter(|p| before.get(*p) != after.get(*p))
        .collect();
    assert!(changed.is_empty(), "changed: {changed:?}");
    // And the good pipeline is still entirely cached.
    assert!(env.run_ok(&[]).iter().all(|n| n.status == "hit"));
}

/// `--set` can make the conflict too; the message then points at the `--set` argument.
#[test]
fn a_conflicting_override_is_located_at_its_set_argument() {
    let env = Env::new(TINY);
    for (set, says) in [
        (
            "stages.select.section=0.9",
            "lies outside the database's grid",
        ),
        ("stages.grid.cell=16.0", "at most 15"),
        ("stages.mesh.preview=1", "preview = 2"),
        ("stages.mesh.frames=[0, 7]", "frame 7 does not exist"),
    ] {
        let out = env.wavedb(&["plan", "p.toml", "--set", set]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{set}: {err}");
        assert!(err.contains(says), "{set}: {err}");
        // The override is named: where it is the offending key, or the upstream value.
        let key = set.split('=').next().unwrap();
        assert!(err.contains(&format!("--set {key}")), "{set}: {err}");
    }
    assert!(!env.dir.path().join("cache").exists());
}

/// A node that fits this machine but not the memory its cluster job asks for: `plan` accepts
/// it, `submit` refuses it (exit 2, nothing written) at the key to change and at the job's
/// request; asking for enough memory makes `submit` accept it.
#[test]
fn submit_refuses_a_job_that_asks_for_too_little_memory() {
    // 601 × 301 samples over 2001 frames, 4 bytes each: 1.45 GB, more than the grid job's
    // default request (1G, 1.07 GB).
    let text = |resources: &str| {
        format!(
            "[pipeline]\nname = \"jobs\"\noutput = \"out/jobs\"\n\n[stages.wave]\nkind = \
             \"simulate\"\nl0 = 0.02\nduration = 1.0\nframes = 2000\ntank = {{ length = 0.6, \
             height = 0.3 }}\ncolumn = {{ width = 0.12, height = 0.14 }}\n\n[stages.grid]\nkind \
             = \"grid\"\ninputs = [\"wave\"]\ncell = 0.05\n{resources}"
        )
    };
    let env = Env::new(&text(""));
    env.wavedb_ok(&["plan", "p.toml"]);
    let submit = ["submit", "p.toml", "--scheduler", "slurm", "--dry-run"];
    let out = env.wavedb(&submit);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        out.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    for want in [
        "p.toml:16:1: stages.grid.cell",
        "at least 1.35G in memory at once (GiB, as Slurm counts; 1.4 GB)",
        "more than its job asks for (1G)",
        "`stages.grid.resources.memory` of `grid` is not set in the file, so its default applies",
    ] {
        assert!(err.contains(want), "wanted {want:?} in: {err}");
    }
    // (`plan` above opened the cache; `submit` wrote no job script or output directory.)
    assert!(!env.dir.path().join("out").exists());
    std::fs::write(
        env.dir.path().join("p.toml"),
        text("resources = { memory = \"2G\" }\n"),
    )
    .unwrap();
    env.wavedb_ok(&submit);
}

/// Only the nodes a command would compute are checked for memory: a target upstream of the
/// node that cannot fit is planned, and commands that compute nothing read the pipeline, so a
/// cache filled on a larger machine can be explained and collected on a smaller one.
#[test]
fn reading_commands_accept_a_pipeline_too_large_for_this_machine() {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/conflicts/grid-past-memory.toml"),
    )
    .unwrap();
    let env = Env::new(&text);
    env.wavedb_refused(&["plan", "p.toml"]);
    // Only the nodes a command would compute are checked: the simulation alone fits.
    env.wavedb_ok(&["plan", "p.toml", "--target", "wave"]);
    let out = env.wavedb_ok(&["explain", "p.toml", "grid"]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("grid"));
    // A cache to collect: the tiny pipeline's, none of which the large pipeline keeps.
    std::fs::write(env.dir.path().join("tiny.toml"), TINY).unwrap();
    env.wavedb_ok(&["run", "tiny.toml"]);
    env.wavedb_ok(&["cache", "gc", "--pipeline", "p.toml"]);
}
