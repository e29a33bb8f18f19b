//! `features` computed in tiles (a `dissimilarity` stage, one node per pair of member blocks)
//! through the binary: the assembled database has the untiled one's digest for every cut, so
//! everything downstream is found in the cache; nested database sizes tile each size; bad
//! forms are refused at their place, writing nothing.

mod common;

use std::collections::BTreeMap;

use common::{Env, TINY, parse_nodes, tiled};

const HEIGHTS: &str = "height = { sweep = [0.1, 0.14] }";
/// Tiny with its member heights `heights`, untiled.
fn with_heights(heights: &str) -> String {
    assert!(TINY.contains(HEIGHTS), "tests/data/tiny.toml changed");
    TINY.replace(HEIGHTS, &format!("height = {heights}"))
}

/// `run --json` of the work directory's `p.toml`: node id → (status, digest).
fn run(env: &Env) -> BTreeMap<String, (String, String)> {
    let out = env.wavedb_ok(&["run", "p.toml", "--json"]);
    parse_nodes(&out.stdout)
        .into_iter()
        .map(|n| (n.id, (n.status, n.digest.unwrap_or_default())))
        .collect()
}

/// Three members cut into one, two and three blocks: each cut's features have the digest of
/// the database built at once, so the selections and everything after them are cache hits.
#[test]
fn tiled_features_are_the_untiled_database_digest_for_digest() {
    let members = with_heights("{ sweep = [0.1, 0.12, 0.14] }");
    let env = Env::new(&members);
    let whole = run(&env);
    let features = whole["features"].1.clone();
    assert_eq!(features.len(), 64);
    for blocks in 1..=3usize {
        std::fs::write(
            env.dir.path().join("p.toml"),
            tiled(&members, &blocks.to_string()),
        )
        .unwrap();
        let nodes = run(&env);
        let tiles: Vec<&String> = nodes.keys().filter(|id| id.starts_with("pairs[")).collect();
        assert_eq!(tiles.len(), blocks * (blocks + 1) / 2, "{tiles:?}");
        assert_eq!(nodes["features"].0, "ran", "{blocks} blocks");
        assert_eq!(nodes["features"].1, features, "{blocks} blocks");
        for (id, (status, digest)) in &nodes {
            if id.starts_with("pairs[") || id == "features" {
                continue;
            }
            assert_eq!(status, "hit", "{blocks} blocks: {id}");
            assert_eq!(digest, &whole[id].1, "{blocks} blocks: {id}");
        }
    }
}

/// Database sizes 2 and 3 over one range, tiled: one cut per size, each size's features
/// equal to its untiled database.
#[test]
fn each_database_size_is_tiled_on_its_own() {
    let sized = with_heights("{ from = 0.1, to = 0.14, count = { sweep = [2, 3] } }");
    let env = Env::new(&sized);
    let whole = run(&env);
    std::fs::write(env.dir.path().join("p.toml"), tiled(&sized, "2")).unwrap();
    let plan = env.wavedb_ok(&["plan", "p.toml", "--json"]);
    let rows: serde_json::Value = serde_json::from_slice(&plan.stdout).unwrap();
    let mut tiles: Vec<&str> = rows
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["stage"] == "pairs")
        .map(|r| r["id"].as_str().unwrap())
        .collect();
    tiles.sort();
    assert_eq!(
        tiles,
        [
            "pairs[members=2,tile=0]",
            "pairs[members=2,tile=1]",
            "pairs[members=2,tile=2]",
            "pairs[members=3,tile=0]",
            "pairs[members=3,tile=1]",
            "pairs[members=3,tile=2]",
        ]
    );
    let nodes = run(&env);
    for size in ["features[members=2]", "features[members=3]"] {
        assert_eq!(nodes[size].1, whole[size].1, "{size}");
    }
}

/// `blocks` swept, missing, zero or past the members, and `tile` set by hand: exit 2 with the
/// place and the key, and nothing written.
#[test]
fn bad_tile_forms_are_refused_at_their_place() {
    let src = tiled(TINY, "2");
    let line = src.lines().position(|l| l == "blocks = 2").unwrap() + 1;
    for (set, at, says) in [
        (
            "stages.pairs.blocks={ sweep = [1, 2] }",
            "--set stages.pairs.blocks",
            "`blocks` cannot be swept",
        ),
        (
            "stages.pairs.tile=1",
            "--set stages.pairs.tile",
            "`tile` is set by wavedb",
        ),
        (
            "stages.pairs.blocks=0",
            "--set stages.pairs.blocks",
            "must be an integer from 1 to 64",
        ),
        (
            "stages.pairs.blocks=\"2\"",
            "--set stages.pairs.blocks",
            "must be an integer from 1 to 64",
        ),
    ] {
        let env = Env::new(&src);
        let err = env.wavedb_refused(&["plan", "p.toml", "--set", set]);
        assert!(err.contains(at) && err.contains(says), "{set}: {err}");
        let err = env.wavedb_refused(&["run", "p.toml", "--set", set]);
        assert!(err.contains(says), "{set}: {err}");
        assert!(!env.dir.path().join("cache").exists(), "{set}");
    }
    let env = Env::new(&src.replace("blocks = 2", "blocks = 3"));
    let err = env.wavedb_refused(&["plan", "p.toml"]);
    assert!(
        err.contains(&format!("p.toml:{line}:"))
            && err.contains("stages.pairs.blocks")
            && err.contains("cut it into at most 2 blocks"),
        "{err}"
    );
    let env = Env::new(&src.replace("blocks = 2\n", ""));
    let err = env.wavedb_refused(&["plan", "p.toml"]);
    assert!(
        err.contains("stages.pairs.blocks") && err.contains("missing"),
        "{err}"
    );
}
