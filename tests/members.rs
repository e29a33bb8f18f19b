//! Database sizes as variants (`count = { sweep = [..] }` in a member range) through the
//! binary: nested sizes plan one simulation per distinct member, a run of them leaves the
//! cache a plain count reads back whole, and bad forms are refused at their place.

mod common;

use common::{Env, TINY};

const HEIGHTS: &str = "height = { sweep = [0.1, 0.14] }";

/// Tiny with its heights a range from `from` to `to` at `count` (a number or a count sweep).
fn sized(from: f64, to: f64, count: &str) -> String {
    assert!(TINY.contains(HEIGHTS), "tests/data/tiny.toml changed");
    TINY.replace(
        HEIGHTS,
        &format!("height = {{ from = {from}, to = {to}, count = {count} }}"),
    )
}

/// The files the work directory holds besides the pipeline.
fn written(env: &Env) -> Vec<std::path::PathBuf> {
    std::fs::read_dir(env.dir.path())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| !p.ends_with("p.toml"))
        .collect()
}

/// Sizes 5, 9 and 17 over one range: `plan` lists 17 simulations (not 31), each once with its
/// own key, and one database per size.
#[test]
fn plan_lists_one_simulation_per_member_of_nested_sizes() {
    let env = Env::new(&sized(0.08, 0.16, "{ sweep = [5, 9, 17] }"));
    let out = env.wavedb_ok(&["plan", "p.toml", "--json"]);
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = rows.as_array().unwrap();
    let of = |stage: &str| -> Vec<&serde_json::Value> {
        rows.iter().filter(|r| r["stage"] == stage).collect()
    };
    let sims = of("simulate");
    assert_eq!(sims.len(), 17, "17 simulations, not 5 + 9 + 17");
    let keys: std::collections::BTreeSet<&str> =
        sims.iter().map(|r| r["key"].as_str().unwrap()).collect();
    assert_eq!(keys.len(), 17, "one key per member");
    let features: Vec<&str> = of("features")
        .iter()
        .map(|r| r["id"].as_str().unwrap())
        .collect();
    assert_eq!(
        features,
        [
            "features[members=5]",
            "features[members=9]",
            "features[members=17]"
        ]
    );
    let text = env.wavedb_ok(&["plan", "p.toml"]);
    let text = String::from_utf8_lossy(&text.stdout);
    let lines = |prefix: &str| text.lines().filter(|l| l.starts_with(prefix)).count();
    assert_eq!(lines("simulate["), 17, "{text}");
    assert_eq!(lines("select[members=9,"), 2, "{text}");
    assert!(written(&env).is_empty(), "plan wrote {:?}", written(&env));
}

/// Sizes 2 and 3 over one range run three simulations, name their directories after the
/// size, and are the very nodes a plain `count = 2` or `count = 3` asks for: those runs
/// compute only the report, which shows another set of variants.
#[test]
fn a_run_of_nested_sizes_is_the_cache_of_each_plain_count() {
    let env = Env::new(&sized(0.1, 0.14, "{ sweep = [2, 3] }"));
    let rows = env.run_ok(&[]);
    let ran = |stage: &str| {
        rows.iter()
            .filter(|r| r.stage == stage && r.status == "ran")
            .count()
    };
    assert_eq!((ran("simulate"), ran("features"), ran("select")), (3, 2, 4));
    let out = env.dir.path().join("out/tiny");
    for file in [
        "members-2_alpha-1/selection.json",
        "members-3_alpha-0.4/selection.json",
        "database/members-3/max_heights.csv",
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    for n in [2, 3] {
        let set = format!("stages.simulate.column.height.count={n}");
        assert_eq!(env.ran(&["--set", &set]), ["report"], "count = {n}");
    }
}

/// Bad forms of a swept count: exit code 2 from `plan` and `run`, naming the file, line and
/// key and what to give instead, with nothing written.
#[test]
fn bad_swept_counts_are_refused_at_their_place() {
    let line = TINY.lines().position(|l| l.contains(HEIGHTS)).unwrap() + 1;
    let at = "stages.simulate.column.height.count";
    for (count, key, says) in [
        (
            "{ sweep = [5, 2.5] }",
            "sweep[1]",
            "2.5 is not a member count",
        ),
        (
            "{ sweep = [0, 5] }",
            "sweep[0]",
            "a whole number from 1 to 100000",
        ),
        ("{ sweep = [] }", "sweep", "an empty sweep"),
        (
            "{ sweep = [3, 3] }",
            "sweep[1]",
            "the count 3 appears twice",
        ),
        ("{ size = [3] }", "size", "unknown key in a swept count"),
    ] {
        let env = Env::new(&sized(0.08, 0.16, count));
        for command in ["plan", "run"] {
            let err = env.wavedb_refused(&[command, "p.toml"]);
            let want = [
                format!("p.toml:{line}:"),
                format!("{at}.{key}"),
                says.into(),
            ];
            for w in &want {
                assert!(
                    err.contains(w.as_str()),
                    "{command} {count}: `{w}` not in: {err}"
                );
            }
        }
        assert!(
            written(&env).is_empty(),
            "{count}: wrote {:?}",
            written(&env)
        );
    }
    let env = Env::new(TINY);
    let set = "stages.select.alpha={ from = 0.2, to = 1, count = { sweep = [3, 5] } }";
    let err = env.wavedb_refused(&["plan", "p.toml", "--set", set]);
    assert!(
        err.contains("--set stages.select.alpha") && err.contains("needs a member sweep"),
        "{err}"
    );
    // A member range whose members nothing gathers into a database has no sizes to split.
    let set = "stages.select.alpha={ from = 0.2, to = 1, count = { sweep = [2, 3], name = \"an\" }, role = \"member\" }";
    let err = env.wavedb_refused(&["plan", "p.toml", "--set", set]);
    assert!(
        err.contains("stages.select.alpha.count") && err.contains("no stage gathers"),
        "{err}"
    );
    assert!(written(&env).is_empty(), "wrote {:?}", written(&env));
}
