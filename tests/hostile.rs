//! Hostile pipelines: the shipped pipelines, mutated at random (keys, types, nesting, huge
//! numbers, NaN, long strings, deep and huge sweeps, unicode and path separators in names),
//! planned. Planning never panics, never hangs, and ends in a plan or a refusal (exit code 2)
//! that names the file, and it writes nothing.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use proptest::prelude::*;
use toml_edit::{DocumentMut, Item, Table, Value};
use wavedb::app::{AppError, Common, plan};

const SHIPPED: [&str; 11] = [
    include_str!("../pipelines/quick.toml"),
    include_str!("../pipelines/paper.toml"),
    include_str!("../pipelines/dambreak.toml"),
    include_str!("../pipelines/hydrostatic.toml"),
    include_str!("../pipelines/study-resolution.toml"),
    include_str!("../pipelines/members.toml"),
    include_str!("../pipelines/two-parameters.toml"),
    include_str!("../pipelines/study-members.toml"),
    include_str!("../pipelines/study-noise.toml"),
    include_str!("../pipelines/study-interpolation.toml"),
    include_str!("../pipelines/scale.toml"),
];

/// Every pipeline in `pipelines/` is among those mutated, and each plans as shipped.
#[test]
fn every_shipped_pipeline_is_mutated_and_plans() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| std::fs::read_to_string(e.unwrap().path()).unwrap())
        .collect();
    files.sort();
    let mut shipped: Vec<String> = SHIPPED.iter().map(|s| s.to_string()).collect();
    shipped.sort();
    assert_eq!(files, shipped, "pipelines/ and SHIPPED differ");
    for text in SHIPPED {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("p.toml");
        std::fs::write(&file, text).unwrap();
        let common = Common {
            pipeline: file,
            sets: vec![],
            cache_dir: dir.path().join("cache"),
        };
        let rows = plan(&common, &[], None).unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert!(!rows.is_empty());
    }
}

/// Every shipped pipeline with a `mesh` stage plans with the warped interpolation, alone and
/// with the C1 blend in z, and passing through the members in between or not, and refuses a
/// misspelt interpolation or `through` there (so the override reaches that stage).
#[test]
fn every_shipped_pipeline_with_a_mesh_plans_warped() {
    let mut meshed = 0;
    for text in SHIPPED.iter().filter(|t| t.contains("kind = \"mesh\"")) {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("p.toml");
        std::fs::write(&file, text).unwrap();
        let with = |sets: &[&str]| Common {
            pipeline: file.clone(),
            sets: sets.iter().map(|s| s.to_string()).collect(),
            cache_dir: dir.path().join("cache"),
        };
        for sets in [
            &["stages.mesh.interpolation=\"warp\""][..],
            &[
                "stages.mesh.interpolation=\"warp\"",
                "stages.mesh.z_blend=\"cubic\"",
            ],
            &["stages.mesh.through=\"members\""],
            &["stages.mesh.through=\"none\""],
        ] {
            let rows =
                plan(&with(sets), &[], None).unwrap_or_else(|e| panic!("{sets:?}: {e}\n{text}"));
            assert!(rows.iter().any(|r| r.kind == "mesh"));
        }
        let err = plan(&with(&["stages.mesh.interpolation=\"warpx\""]), &[], None)
            .expect_err("a misspelt interpolation is refused")
            .to_string();
        assert!(err.contains("interpolation"), "{err}");
        let err = plan(&with(&["stages.mesh.through=\"member\""]), &[], None)
            .expect_err("a misspelt `through` is refused")
            .to_string();
        assert!(err.contains("through"), "{err}");
        meshed += 1;
    }
    assert_eq!(
        meshed, 5,
        "quick, paper, members, two-parameters and scale mesh"
    );
}

/// Planning one pipeline may take this long at most (a shipped one takes milliseconds).
const BOUND: Duration = Duration::from_secs(20);

/// Strings that have broken parsers and path handling elsewhere.
fn hostile_string(pick: u32) -> String {
    match pick % 10 {
        0 => String::new(),
        1 => "x".repeat(100_000),
        2 => "../../etc/passwd".into(),
        3 => "a/b\\c".into(),
        4 => "波の高さ🌊".into(),
        5 => "\u{0}\u{7}\u{1b}[2J".into(),
        6 => "con".into(),
        7 => " ".into(),
        8 => "a.b.c".into(),
        _ => "\"quoted\" = [1".into(),
    }
}

/// A value of any shape.
fn hostile_value(pick: u32, depth: u32) -> Value {
    match pick % 16 {
        0 => Value::from(i64::MAX),
        1 => Value::from(i64::MIN),
        2 => Value::from(f64::NAN),
        3 => Value::from(f64::INFINITY),
        4 => Value::from(1e308),
        5 => Value::from(-0.0),
        6 => Value::from(5e-324),
        7 => Value::from(hostile_string(pick / 16)),
        8 => Value::from(true),
        9 => Value::from(toml_edit::Array::new()),
        10 => {
            // Deep nesting.
            let mut v = Value::from(1);
            for _ in 0..(40 + depth) {
                let mut a = toml_edit::Array::new();
                a.push(v);
                v = Value::from(a);
            }
            v
        }
        11 => {
            // A sweep of many values.
            let n = [0usize, 1, 2, 1_000][(pick / 16 % 4) as usize];
            let mut a = toml_edit::Array::new();
            for i in 0..n {
                a.push(i as f64 * 0.001);
            }
            let mut t = toml_edit::InlineTable::new();
            t.insert("sweep", Value::from(a));
            Value::from(t)
        }
        12 => {
            let mut t = toml_edit::InlineTable::new();
            t.insert("from", Value::from(0.0));
            t.insert("to", Value::from(1e300));
            t.insert("count", Value::from(100_000));
            Value::from(t)
        }
        13 => {
            let mut t = toml_edit::InlineTable::new();
            t.insert("sweep", Value::from(toml_edit::Array::from_iter([1, 2])));
            t.insert("zip", Value::from(hostile_string(pick / 16)));
            Value::from(t)
        }
        14 => {
            let mut t = toml_edit::InlineTable::new();
            t.insert(hostile_string(pick / 16), Value::from(1));
            Value::from(t)
        }
        _ => Value::from(-(pick as i64)),
    }
}

/// Every key path of `t` (tables descended, inline tables too), as owned strings.
fn paths(t: &dyn toml_edit::TableLike, prefix: &[String], out: &mut Vec<Vec<String>>) {
    for (k, item) in t.iter() {
        let mut p = prefix.to_vec();
        p.push(k.to_string());
        out.push(p.clone());
        if let Some(sub) = item.as_table_like() {
            paths(sub, &p, out);
        }
    }
}

fn table_at<'d>(
    doc: &'d mut DocumentMut,
    path: &[String],
) -> Option<&'d mut dyn toml_edit::TableLike> {
    let mut t: &mut dyn toml_edit::TableLike = doc.as_table_mut();
    for k in path {
        t = t.get_mut(k)?.as_table_like_mut()?;
    }
    Some(t)
}

/// Applies mutation `(op, at, pick)` to `doc`.
fn mutate(doc: &mut DocumentMut, op: u8, at: u32, pick: u32) {
    let mut all = Vec::new();
    paths(doc.as_table(), &[], &mut all);
    if all.is_empty() {
        return;
    }
    let path = all[at as usize % all.len()].clone();
    let (parent, last) = path.split_at(path.len() - 1);
    let Some(t) = table_at(doc, parent) else {
        return;
    };
    match op % 6 {
        // A value of another type, size or shape.
        0 | 1 => {
            t.insert(&last[0], Item::Value(hostile_value(pick, at % 8)));
        }
        // A key nobody knows.
        2 => {
            t.insert(
                &hostile_string(pick),
                Item::Value(hostile_value(pick / 7, 0)),
            );
        }
        // A key gone.
        3 => {
            t.remove(&last[0]);
        }
        // A whole table where a value was, or the reverse.
        4 => {
            let mut sub = Table::new();
            sub.insert("kind", toml_edit::value(hostile_string(pick)));
            t.insert(&last[0], Item::Table(sub));
        }
        // A sweep where a number was: several of these multiply.
        _ => {
            let n = 2 + (pick % 12) as i64;
            let arr = toml_edit::Array::from_iter((0..n).map(|i| 0.1 + i as f64 * 0.001));
            let mut s = toml_edit::InlineTable::new();
            s.insert("sweep", Value::from(arr));
            t.insert(&last[0], Item::Value(Value::from(s)));
        }
    }
}

/// Plans `text` in a fresh directory, bounded in time; returns the outcome, and the files
/// the directory holds afterwards besides the pipeline.
fn plan_text(text: &str) -> (Result<usize, String>, Vec<PathBuf>) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("p.toml");
    std::fs::write(&file, text).unwrap();
    let common = Common {
        pipeline: file.clone(),
        sets: vec![],
        cache_dir: dir.path().join("cache"),
    };
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let r = std::panic::catch_unwind(|| plan(&common, &[], None));
        let _ = tx.send(r);
    });
    let outcome = match rx.recv_timeout(BOUND) {
        Err(_) => Err(format!("planning took more than {BOUND:?}")),
        Ok(Err(_)) => Err("planning panicked".to_string()),
        Ok(Ok(Ok(rows))) => Ok(rows.len()),
        Ok(Ok(Err(e))) => {
            let msg = e.to_string();
            let located =
                matches!(e, AppError::Config(_)) && msg.starts_with(&*file.to_string_lossy());
            if e.exit_code() == 2 && located {
                Ok(0)
            } else {
                Err(format!(
                    "refused without naming the file, or not with exit 2: {msg}"
                ))
            }
        }
    };
    let left: Vec<PathBuf> = list(dir.path())
        .into_iter()
        .filter(|p| p != &file)
        .collect();
    (outcome, left)
}

fn list(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        out.push(e.path());
        if e.path().is_dir() {
            out.extend(list(&e.path()));
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn mutated_pipelines_plan_or_are_refused_with_a_location(
        which in 0usize..SHIPPED.len(),
        ops in proptest::collection::vec((any::<u8>(), any::<u32>(), any::<u32>()), 1..5),
    ) {
        let mut doc: DocumentMut = SHIPPED[which].parse().unwrap();
        for (op, at, pick) in ops {
            mutate(&mut doc, op, at, pick);
        }
        let (outcome, left) = plan_text(&doc.to_string());
        prop_assert!(outcome.is_ok(), "{}\n--- pipeline ---\n{}", outcome.unwrap_err(), doc);
        prop_assert!(left.is_empty(), "plan wrote {left:?}");
    }
}

/// Three sweeps of a hundred values each would be a million nodes: refused at once, with the
/// count, before any node is made.
#[test]
fn sweeps_past_the_node_limit_are_refused_with_the_count() {
    let hundred = |from: f64| format!("{{ from = {from}, to = {}, count = 100 }}", from + 0.1);
    let quick = include_str!("../pipelines/quick.toml");
    let members = "column = { width = 0.3, height = { from = 0.25, to = 0.5, count = 6 } }";
    let depth = "still_water = { depth = 0.045 }";
    assert!(
        quick.contains(members) && quick.contains(depth),
        "the shipped pipeline changed"
    );
    let text = quick
        .replace(
            members,
            &format!(
                "column = {{ width = {}, height = {} }}",
                hundred(0.2),
                hundred(0.25)
            ),
        )
        .replace(
            depth,
            &format!("still_water = {{ depth = {} }}", hundred(0.01)),
        );
    let refusal = |text: &str| {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("p.toml");
        std::fs::write(&file, text).unwrap();
        let c = Common {
            pipeline: file,
            sets: vec![],
            cache_dir: dir.path().join("cache"),
        };
        match plan(&c, &[], None) {
            Ok(rows) => panic!("planned {} nodes", rows.len()),
            Err(e) => {
                assert_eq!(e.exit_code(), 2);
                assert!(
                    std::fs::read_dir(dir.path()).unwrap().count() == 1,
                    "wrote nothing"
                );
                e.to_string()
            }
        }
    };
    let msg = refusal(&text);
    assert!(
        msg.contains("stages.simulate.")
            && msg.contains("expand to 1000000 nodes")
            && msg.contains("limit of 100000"),
        "{msg}"
    );
    // A sweep of a million values in one list: refused just as fast, never expanded.
    let million: String = (0..1_000_000).map(|i| format!("{i}e-7,")).collect();
    let text = quick.replace(
        "alpha = { sweep = [1.0, 0.7, 0.4] }",
        &format!("alpha = {{ sweep = [{million}] }}"),
    );
    let msg = refusal(&text);
    assert!(msg.contains("1000000 values of alpha"), "{msg}");
}

/// The same mutations through the binary: exit code 0 or 2, never a panic's message or a
/// backtrace, within the bound, and nothing written.
#[test]
fn the_binary_plans_or_refuses_mutated_pipelines() {
    let mut state = 0x9e37_79b9_u32;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        state
    };
    for case in 0..30 {
        let mut doc: DocumentMut = SHIPPED[case % SHIPPED.len()].parse().unwrap();
        for _ in 0..1 + next() % 3 {
            mutate(&mut doc, next() as u8, next(), next());
        }
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("p.toml"), doc.to_string()).unwrap();
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_wavedb"))
            .args(["plan", "p.toml"])
            .current_dir(dir.path())
            .env_remove("WAVEDB_CACHE")
            .env("RUST_BACKTRACE", "1")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let t0 = std::time::Instant::now();
        while child.try_wait().unwrap().is_none() {
            if t0.elapsed() > BOUND {
                let _ = child.kill();
                panic!("case {case}: plan ran past {BOUND:?}\n{doc}");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        let code = out.status.code();
        assert!(
            matches!(code, Some(0 | 2)),
            "case {case}: exit {code:?}: {err}\n{doc}"
        );
        assert!(
            !err.contains("panicked") && !err.contains("stack backtrace"),
            "case {case}: {err}"
        );
        if code == Some(2) {
            assert!(
                err.contains("p.toml"),
                "case {case}: the refusal names the file: {err}"
            );
        }
        let left: Vec<_> = list(dir.path())
            .into_iter()
            .filter(|p| !p.ends_with("p.toml"))
            .collect();
        assert!(left.is_empty(), "case {case}: plan wrote {left:?}");
    }
}
