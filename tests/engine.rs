//! Engine behaviour through the binary: incremental recompute asserted through the log of
//! executed nodes, early cutoff, corruption, crashes, concurrency, determinism, bad input.

mod common;

use common::{Env, TINY};

#[test]
fn rerun_computes_nothing() {
    let env = Env::new(TINY);
    let first = env.run_ok(&[]);
    assert!(first.iter().all(|n| n.status == "ran"), "{first:?}");
    let ids: Vec<&str> = first.iter().map(|n| n.id.as_str()).collect();
    for want in [
        "simulate[column_height=0.1]",
        "simulate[column_height=0.14]",
        "features",
        "select[alpha=1]",
        "select[alpha=0.4]",
        "report",
    ] {
        assert!(ids.contains(&want), "{want} missing from {ids:?}");
    }
    let report = std::fs::read_to_string(env.dir.path().join("out/tiny/report.html")).unwrap();
    for want in [
        "summary/composite.png",
        "alpha-0.4/selection.svg",
        "max_heights.svg",
        "particles.png",
    ] {
        assert!(report.contains(want), "report.html lacks {want}");
    }
    let second = env.run_ok(&[]);
    assert!(second.iter().all(|n| n.status == "hit"), "{second:?}");
    assert_eq!(digests(&first), digests(&second));
}

#[test]
fn alpha_change_reruns_only_select_and_downstream() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let ran = env.ran(&["--set", "stages.select.alpha={ sweep = [1.0, 0.55] }"]);
    assert_eq!(
        ran,
        [
            "select[alpha=0.55]",
            "mesh[alpha=0.55]",
            "render[alpha=0.55]",
            "report"
        ]
    );
    // A scalar override replaces the sweep: the ids lose their alpha coordinate.
    let ran = env.ran(&["--set", "stages.select.alpha=0.65"]);
    assert_eq!(ran, ["select", "mesh", "render", "report"]);
    // The section, the target and the slice count are edits too.
    for edit in [
        "stages.select.section=0.3",
        "stages.select.slices=3",
        "stages.select.target={ preset = \"flat\", height = 0.08 }",
    ] {
        let ran = env.ran(&["--set", edit]);
        assert_eq!(
            ran.iter().filter(|r| r.starts_with("select")).count(),
            2,
            "{edit}: {ran:?}"
        );
        assert!(
            ran.iter().all(|r| !r.starts_with("simulate")
                && !r.starts_with("grid")
                && !r.starts_with("sdf")
                && r != "features"),
            "{edit}: {ran:?}"
        );
    }
}

#[test]
fn changing_one_member_reruns_only_its_chain_and_the_gathers() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let ran = env.ran(&[
        "--set",
        "stages.simulate.column.height={ sweep = [0.1, 0.18] }",
    ]);
    for want in [
        "simulate[column_height=0.18]",
        "sdf[column_height=0.18]",
        "features",
        "select[alpha=1]",
        "report",
    ] {
        assert!(
            ran.contains(&want.to_string()),
            "{want} did not run: {ran:?}"
        );
    }
    for r in &ran {
        assert!(
            !r.contains("column_height=0.1]"),
            "the unchanged member reran: {ran:?}"
        );
    }
}

#[test]
fn identical_output_stops_recomputation() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    // At l0 = 0.02 a column of 0.15 m holds the same 7 particle rows as one of 0.14 m: the new
    // member's simulation yields identical bytes, so nothing downstream of it runs.
    let ran = env.ran(&[
        "--set",
        "stages.simulate.column.height={ sweep = [0.1, 0.15] }",
    ]);
    assert_eq!(ran, ["simulate[column_height=0.15]"]);
}

#[test]
fn file_format_change_stops_at_mesh() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    // Meshes are identical whatever file format shows them: early cutoff after `mesh`.
    let ran = env.ran(&["--set", "stages.mesh.format=\"obj\""]);
    assert_eq!(ran, ["mesh[alpha=1]", "mesh[alpha=0.4]"]);
    assert!(
        env.dir
            .path()
            .join("out/tiny/alpha-1/meshes/frame_0000.obj")
            .is_file()
    );
}

#[test]
fn z_up_files_are_the_y_up_meshes_turned_exactly() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let dir = env.dir.path().join("out/tiny/alpha-1/meshes");
    let read = |f: &str| std::fs::read(dir.join(f)).unwrap();
    let y: Vec<_> = (0..7)
        .map(|k| wavedb::mesh::ply::read(&read(&format!("frame_{k:04}.ply"))).unwrap())
        .collect();
    let y_vtp = read("frame_0003.vtp");
    // Naming the default changes no key.
    let keys = env.plan_keys("p.toml");
    let set = ["--set", "stages.mesh.up_axis=\"y\""];
    assert!(env.ran(&set).is_empty());
    // Turning to z up reruns `mesh` only (its index is the same) and turns every file.
    let ran = env.ran(&["--set", "stages.mesh.up_axis=\"z\""]);
    assert_eq!(ran, ["mesh[alpha=1]", "mesh[alpha=0.4]"]);
    for (k, y) in y.iter().enumerate() {
        let z = wavedb::mesh::ply::read(&read(&format!("frame_{k:04}.ply"))).unwrap();
        assert_eq!(z.indices, y.indices, "frame {k}");
        for (a, b) in [(&z.positions, &y.positions), (&z.normals, &y.normals)] {
            assert_eq!(a.len(), b.len());
            for (p, q) in a.chunks_exact(3).zip(b.chunks_exact(3)) {
                // (x, y, z) → (x, −z, y), bit for bit.
                assert_eq!([p[0], p[1], p[2]], [q[0], -q[2], q[1]], "frame {k}");
            }
        }
    }
    assert_ne!(read("frame_0003.vtp"), y_vtp, "the VTK files turn too");
    let usd = String::from_utf8(read("water.usda")).unwrap();
    assert!(usd.contains("upAxis = \"Z\""), "{usd}");
    assert_eq!(
        env.plan_keys("p.toml"),
        keys,
        "back to the default: the old keys"
    );
}

#[test]
fn vtk_and_usd_files_can_be_left_out() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let dir = env.dir.path().join("out/tiny/alpha-1/meshes");
    let has = |ext: &str| {
        walk(&dir)
            .iter()
            .filter(|p| p.extension() == Some(ext.as_ref()))
            .count()
    };
    assert_eq!(
        (has("ply"), has("vtp"), has("usda"), has("pvd")),
        (7, 7, 9, 1)
    );
    let off = [
        "--set",
        "stages.mesh.vtk=false",
        "--set",
        "stages.mesh.usd=false",
    ];
    assert_eq!(env.ran(&off), ["mesh[alpha=1]", "mesh[alpha=0.4]"]);
    // The files the defaults wrote are removed with the manifest's record of them.
    assert_eq!(
        (has("ply"), has("vtp"), has("usda"), has("pvd")),
        (7, 0, 0, 0)
    );
}

#[test]
fn files_follow_the_output_they_were_written_from() {
    let env = Env::new(TINY);
    let first = env.run_ok(&[]);
    let out = env.dir.path().join("out/tiny");
    let manifest = |id: &str| {
        let p = out.join(format!(".wavedb/{id}.json"));
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        (p, v)
    };
    // Every manifest names the digest of the output its files came from, the streamed meshes
    // too (known only once they are done).
    for n in first.iter().filter(|n| n.kind != "simulate") {
        let file = wavedb::node::sanitize(&n.id);
        if let Ok(bytes) = std::fs::read(out.join(format!(".wavedb/{file}.json"))) {
            let v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
            assert_eq!(v["digest"].as_str(), n.digest.as_deref(), "{}", n.id);
        }
    }
    // A manifest that names another output (as after a recompute that came out different)
    // has its files written again; the same one with its own digest keeps them as they are.
    for (id, file) in [
        ("mesh_alpha=1_", "alpha-1/meshes/frame_0003.ply"),
        ("select_alpha=1_", "alpha-1/selection.csv"),
    ] {
        let good = std::fs::read(out.join(file)).unwrap();
        std::fs::write(out.join(file), b"left over").unwrap();
        assert!(env.run_ok(&[]).iter().all(|n| n.status == "hit"));
        assert_eq!(std::fs::read(out.join(file)).unwrap(), b"left over", "{id}");
        let (path, mut v) = manifest(id);
        let own = v["digest"].clone();
        v["digest"] = serde_json::json!("0".repeat(64));
        std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
        assert!(env.run_ok(&[]).iter().all(|n| n.status == "hit"));
        assert_eq!(std::fs::read(out.join(file)).unwrap(), good, "{id}");
        assert_eq!(manifest(id).1["digest"], own, "{id}");
    }
}

#[test]
fn plan_says_which_files_a_run_would_write() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let plan = |extra: &[&str]| {
        let mut args = vec!["plan", "p.toml", "--json"];
        args.extend_from_slice(extra);
        let v: serde_json::Value = serde_json::from_slice(&env.wavedb_ok(&args).stdout).unwrap();
        v.as_array()
            .unwrap()
            .iter()
            .map(|r| {
                let s = |k: &str| r[k].as_str().unwrap_or("").to_string();
                (s("id"), s("status"), s("files"), s("files_reason"))
            })
            .collect::<Vec<_>>()
    };
    let rows = plan(&[]);
    assert!(
        rows.iter().all(|r| r.1 == "cached" && r.2 == "current"),
        "{rows:?}"
    );
    std::fs::remove_file(env.dir.path().join("out/tiny/alpha-1/selection.svg")).unwrap();
    for r in plan(&[]) {
        let want = if r.0 == "select[alpha=1]" {
            ("write", "1 of 3 missing")
        } else {
            ("current", "")
        };
        assert_eq!((r.2.as_str(), r.3.as_str()), want, "{}", r.0);
    }
    // Another output directory: every file to write, and nothing made by planning.
    let rows = plan(&["--out", "elsewhere"]);
    assert!(
        rows.iter()
            .all(|r| (r.2.as_str(), r.3.as_str()) == ("write", "none written yet")),
        "{rows:?}"
    );
    assert!(!env.dir.path().join("elsewhere").exists());
    // A node that must run for a new key writes its files.
    let rows = plan(&["--set", "stages.select.alpha=0.3"]);
    let select = rows.iter().find(|r| r.0 == "select").unwrap();
    assert_eq!(
        (select.1.as_str(), select.2.as_str(), select.3.as_str()),
        ("run", "write", "none written yet")
    );
    env.run_ok(&[]);
    assert!(plan(&[]).iter().all(|r| r.2 == "current"));
    // With an empty cache every node runs, but to the outputs its files were written from:
    // the simulations' keys are known, and they keep their files; the others' keys wait on
    // their inputs.
    for r in plan(&["--cache-dir", "empty"]) {
        let want = if r.0.starts_with("simulate") {
            ("current", "")
        } else {
            ("unknown", "known once its inputs are computed")
        };
        assert_eq!(
            (r.1.as_str(), r.2.as_str(), r.3.as_str()),
            ("run", want.0, want.1),
            "{}",
            r.0
        );
    }
    let out = env.dir.path().join("out/tiny/alpha-1/selection.csv");
    let before = std::fs::metadata(&out).unwrap().modified().unwrap();
    let ran = env.run_ok(&["--cache-dir", "empty"]);
    assert!(ran.iter().all(|n| n.status == "ran"));
    assert_eq!(
        std::fs::metadata(&out).unwrap().modified().unwrap(),
        before,
        "rewritten"
    );
    assert!(plan(&[]).iter().all(|r| r.2 == "current"));
}

/// Every file under `dir`.
fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out
}

#[test]
fn plan_says_why() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let out = env.wavedb_ok(&[
        "plan",
        "p.toml",
        "--json",
        "--set",
        "stages.select.alpha={ sweep = [1.0, 0.5] }",
    ]);
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = rows.as_array().unwrap();
    let sel = rows
        .iter()
        .find(|r| r["id"] == "select[alpha=0.5]")
        .unwrap();
    assert_eq!(sel["status"], "run");
    assert!(sel["reason"].as_str().unwrap().contains("alpha"), "{sel}");
    let mesh = rows.iter().find(|r| r["id"] == "mesh[alpha=0.5]").unwrap();
    assert!(
        mesh["reason"]
            .as_str()
            .unwrap()
            .contains("select[alpha=0.5]"),
        "{mesh}"
    );
    assert!(
        rows.iter()
            .filter(|r| r["stage"] == "simulate")
            .all(|r| r["status"] == "cached")
    );
}

/// A refusal names the sweep variant when the fault is that variant's values, and not when
/// every variant has it.
#[test]
fn a_refusal_names_the_variant_only_when_the_fault_is_its_own() {
    let env = Env::new(TINY);
    let own = env.wavedb_refused(&[
        "plan",
        "p.toml",
        "--set",
        "stages.select.fixed_slice={ sweep = [1, 9] }",
    ]);
    assert!(
        own.contains("got 9") && own.contains("(in the sweep variant alpha=1,fixed_slice=9)"),
        "{own}"
    );
    // The first variant refused, with another sweep's values between it and one that passes.
    let first = env.wavedb_refused(&[
        "plan",
        "p.toml",
        "--set",
        "stages.select.fixed_slice={ sweep = [9, 1] }",
        "--set",
        "stages.select.slices={ sweep = [4, 5, 6, 7] }",
    ]);
    assert!(first.contains("(in the sweep variant"), "{first}");
    for set in ["stages.select.method=fast", "stages.select.alhpa=0.4"] {
        let all = env.wavedb_refused(&["plan", "p.toml", "--set", set]);
        assert!(!all.contains("sweep variant"), "{set}: {all}");
    }
    let typo = env.wavedb_refused(&["plan", "p.toml", "--set", "stages.select.alhpa=0.4"]);
    assert!(typo.contains("did you mean `alpha`?"), "{typo}");
    let word = env.wavedb_refused(&["plan", "p.toml", "--set", "stages.select.alpha=high"]);
    assert!(
        word.contains("stages.select.alpha: must be a number, got string \"high\""),
        "{word}"
    );
}

/// `wavedb plan … | head -1`: a reader that closes the pipe early leaves the command to end
/// with its own exit code (here 0), not as an internal error.
#[test]
fn a_closed_standard_output_ends_a_command_quietly() {
    let env = Env::new(TINY);
    for args in [
        &["plan", "p.toml"][..],
        &["plan", "p.toml", "--json"],
        &["submit", "p.toml", "--scheduler", "slurm", "--dry-run"],
    ] {
        // The read end is closed before the command starts, so its first write fails.
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let out = env
            .command(args)
            .stdout(writer)
            .stderr(std::process::Stdio::piped())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{args:?}: {err}");
        assert!(!err.contains("internal error"), "{args:?}: {err}");
    }
    // Both are dry runs: not even an empty cache was made.
    assert!(
        std::fs::read_dir(env.dir.path())
            .unwrap()
            .all(|e| e.unwrap().file_name() == "p.toml"),
        "a dry run wrote nothing"
    );
}

#[test]
fn reformatted_pipeline_has_the_same_keys() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let a = env.plan_keys("p.toml");
    assert!(
        a.values().all(|k| !k.is_empty()),
        "a cached pipeline has every key: {a:?}"
    );
    // Same content: keys reordered, numbers written differently, comments added.
    let other = TINY
        .replace(
            "alpha = { sweep = [1.0, 0.4] }",
            "alpha = { sweep = [1.00, 4e-1] } # edited",
        )
        .replace("band = 3.0", "band = 3");
    std::fs::write(env.dir.path().join("q.toml"), other).unwrap();
    assert_eq!(a, env.plan_keys("q.toml"));
    let changed = TINY.replace("band = 3.0", "band = 3.5");
    std::fs::write(env.dir.path().join("r.toml"), changed).unwrap();
    let c = env.plan_keys("r.toml");
    assert_ne!(a["sdf[column_height=0.1]"], c["sdf[column_height=0.1]"]);
    assert_eq!(
        a["simulate[column_height=0.1]"],
        c["simulate[column_height=0.1]"]
    );
}

#[test]
fn damaged_blob_is_detected_and_recomputed() {
    let env = Env::new(TINY);
    let first = env.run_ok(&[]);
    // Damage every blob: truncate one half, flip a byte in the other half.
    let blobs = env.blob_files();
    assert!(!blobs.is_empty());
    for (i, b) in blobs.iter().enumerate() {
        let mut bytes = std::fs::read(b).unwrap();
        if i % 2 == 0 {
            bytes.truncate(bytes.len() / 2);
        } else {
            let mid = bytes.len() / 2;
            bytes[mid] ^= 0x55;
        }
        std::fs::write(b, bytes).unwrap();
    }
    // Without the output directory every output has to be read back (to write its files).
    std::fs::remove_dir_all(env.dir.path().join("out")).unwrap();
    // Its report's reader gone (`cache verify | head -1`), verify still fails.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let v = env
        .command(&["cache", "verify"])
        .stdout(writer)
        .output()
        .unwrap();
    assert_eq!(
        v.status.code(),
        Some(1),
        "verify must fail: {}",
        String::from_utf8_lossy(&v.stderr)
    );
    let out = env.wavedb_ok(&["run", "p.toml", "--json"]);
    let again = common::parse_nodes(&out.stdout);
    assert_eq!(
        digests(&first),
        digests(&again),
        "recomputed outputs equal the originals"
    );
    assert!(again.iter().any(|n| n.status == "ran"));
    let v = env.wavedb(&["cache", "verify"]);
    assert_eq!(
        v.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&v.stdout)
    );
}

#[test]
fn killed_run_leaves_a_consistent_cache() {
    let env = Env::new(TINY);
    for delay_ms in [150u64, 400, 900] {
        let mut child = env.command(&["run", "p.toml", "-q"]).spawn().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        let v = env.wavedb(&["cache", "verify"]);
        assert_eq!(
            v.status.code(),
            Some(0),
            "after kill at {delay_ms} ms: {}",
            String::from_utf8_lossy(&v.stdout)
        );
    }
    let nodes = env.run_ok(&[]);
    assert!(nodes.iter().all(|n| n.status != "failed"));
    let fresh = Env::new(TINY);
    assert_eq!(digests(&nodes), digests(&fresh.run_ok(&[])));
}

#[test]
fn two_processes_share_one_cache() {
    let env = Env::new(TINY);
    let a = env
        .command(&["run", "p.toml", "--json", "-q"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let b = env
        .command(&["run", "p.toml", "--json", "-q"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    assert!(a.status.success() && b.status.success());
    let (na, nb) = (
        common::parse_nodes(&a.stdout),
        common::parse_nodes(&b.stdout),
    );
    assert_eq!(digests(&na), digests(&nb));
    // Every stored node was computed by exactly one of the two (ephemeral `grid` nodes may be
    // recomputed by the reader that needs them, which is allowed).
    for (x, y) in na.iter().zip(&nb) {
        if x.kind != "grid" {
            assert!(
                !(x.status == "ran" && y.status == "ran"),
                "{} computed twice",
                x.id
            );
            assert!(
                x.status == "ran" || y.status == "ran" || x.status == "hit",
                "{x:?} {y:?}"
            );
        }
    }
}

#[test]
fn thread_count_does_not_change_any_digest() {
    let one = Env::new(TINY);
    let two = Env::new(TINY);
    let a = one.run_ok(&["--jobs", "1"]);
    let b = two.run_ok(&["--jobs", "2"]);
    assert_eq!(digests(&a), digests(&b));
    let keys = |v: &[common::NodeRow]| v.iter().map(|n| n.key.clone()).collect::<Vec<_>>();
    assert_eq!(keys(&a), keys(&b));
    // The files too, manifests included; the run record and the report carry timings.
    let files = |env: &Env| {
        let root = env.dir.path().join("out/tiny");
        let mut all = std::collections::BTreeMap::new();
        for p in walk(&root) {
            let rel = p.strip_prefix(&root).unwrap().to_path_buf();
            if !matches!(rel.to_str(), Some("run.json" | "report.html")) {
                all.insert(rel, std::fs::read(&p).unwrap());
            }
        }
        all
    };
    let (fa, fb) = (files(&one), files(&two));
    assert!(
        fa.keys().any(|p| p.starts_with(".wavedb")),
        "{:?}",
        fa.keys()
    );
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (p, bytes) in &fa {
        assert!(
            bytes == &fb[p],
            "{} differs between 1 and 2 threads",
            p.display()
        );
    }
}

#[test]
fn single_node_entry_point_needs_cached_inputs() {
    let env = Env::new(TINY);
    let out = env.wavedb(&["run", "p.toml", "--node", "features", "--json"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not in the cache"));
    let ok = env.wavedb_ok(&[
        "run",
        "p.toml",
        "--node",
        "simulate[column_height=0.1]",
        "--json",
    ]);
    let nodes = common::parse_nodes(&ok.stdout);
    assert_eq!(nodes.len(), 1);
    assert_eq!(nodes[0].status, "ran");
    env.wavedb_refused(&["run", "p.toml", "--node", "simulate[column_height=9]"]);
}

#[test]
fn failing_node_stores_nothing_and_others_finish() {
    let env = Env::new(TINY);
    // A pressure solve limited to 10 iterations fails the simulations of one variant at run
    // time (nothing at plan time can know); the other variant's whole chain completes.
    let solver = "stages.simulate.solver={ preconditioner = \"jacobi\", cg_tolerance = 1e-12, \
                  cg_max_iterations = { sweep = [5000, 10], role = \"variant\", name = \"cg\" } }";
    let out = env.wavedb(&["run", "p.toml", "--json", "--set", solver]);
    assert_eq!(out.status.code(), Some(1));
    let nodes = common::parse_nodes(&out.stdout);
    for n in &nodes {
        let want = if n.id.contains("cg=10") || n.id == "report" {
            "failed"
        } else {
            "ran"
        };
        assert_eq!(n.status, want, "{}", n.id);
    }
    assert!(nodes.iter().any(|n| n.id == "select[cg=10,alpha=1]"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("the pressure solve did not converge"), "{err}");
    // Nothing was stored for them: a plan still wants to run them, and nothing else.
    let plan = env.wavedb(&["plan", "p.toml", "--json", "--set", solver]);
    let rows: serde_json::Value = serde_json::from_slice(&plan.stdout).unwrap();
    for r in rows.as_array().unwrap() {
        let id = r["id"].as_str().unwrap();
        let want = if id.contains("cg=10") || id == "report" {
            "run"
        } else {
            "cached"
        };
        assert_eq!(r["status"], want, "{id}");
    }
}

#[test]
fn bad_input_exits_2_and_names_the_place() {
    let env = Env::new(TINY);
    // Each case replaces the `alpha` line of the select stage.
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "alpah = 0.5",
            "bad.toml:36:1",
            &["unknown field `alpah`", "did you mean `alpha`?"],
        ),
        (
            "alpha = \"high\"",
            "stages.select.alpha",
            &["must be a number, got string \"high\""],
        ),
        ("alpha = 1.5", "stages.select.alpha", &["[0, 1]"]),
        (
            "alpha = { sweep = [] }",
            "stages.select.alpha.sweep",
            &["empty sweep"],
        ),
        ("alpha = nan", "stages.select.alpha", &["finite"]),
        ("alpha = 0.5\nkind = \"selct\"", "toml", &["duplicate key"]),
    ];
    for (line, place, words) in cases {
        let src = TINY.replace("alpha = { sweep = [1.0, 0.4] }", line);
        std::fs::write(env.dir.path().join("bad.toml"), &src).unwrap();
        let out = env.wavedb(&["run", "bad.toml"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{line}: {err}");
        assert!(err.contains(place), "{line}: `{place}` not in: {err}");
        for w in *words {
            assert!(err.contains(w), "{line}: `{w}` not in: {err}");
        }
        assert!(
            !err.contains("panicked") && !err.contains("RUST_BACKTRACE"),
            "{err}"
        );
    }
    let src = TINY.replace("kind = \"select\"", "kind = \"selct\"");
    std::fs::write(env.dir.path().join("bad.toml"), &src).unwrap();
    let err = env.wavedb_refused(&["run", "bad.toml"]);
    assert!(
        err.contains("stages.select.kind")
            && err.contains("unknown kind `selct`")
            && err.contains("select"),
        "{err}"
    );
    assert!(env.blob_files().is_empty(), "nothing computed");
    for (args, word) in [
        (vec!["run", "missing.toml"], "cannot read"),
        (
            vec!["run", "p.toml", "--set", "stages.nope.x=1"],
            "no stage named `nope`",
        ),
        (
            vec!["run", "p.toml", "--set", "pipeline.output=\"../escape\""],
            "without `..`",
        ),
        (vec!["run", "p.toml", "--target", "nope"], "no such stage"),
        (
            vec!["run", "p.toml", "--cache-dir", "/proc/forbidden"],
            "cache directory",
        ),
    ] {
        let out = env.wavedb(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(word), "{args:?}: `{word}` not in {err}");
    }
    // `input` for `inputs` is named as the unknown key it is, at its line.
    let src = TINY.replacen("inputs = [\"simulate\"]", "input = [\"simulate\"]", 1);
    std::fs::write(env.dir.path().join("typo.toml"), &src).unwrap();
    let err = env.wavedb_refused(&["plan", "typo.toml"]);
    assert!(
        err.contains("typo.toml:18:1: stages.grid.input: unknown key `input`")
            && err.contains("inputs = [...]"),
        "{err}"
    );
    std::fs::write(env.dir.path().join("cyc.toml"), "[pipeline]\nname = \"c\"\n[stages.a]\nkind = \"grid\"\ninputs = [\"b\"]\n[stages.b]\nkind = \"grid\"\ninputs = [\"a\"]\n").unwrap();
    assert!(env.wavedb_refused(&["run", "cyc.toml"]).contains("cycle"));
}

/// A refused output or cache directory leaves neither directory behind; `plan` and `explain`
/// create no cache; `cache stats` and `verify` read an empty directory as an empty cache and
/// refuse a missing one by name.
#[test]
fn unusable_directories_are_refused_without_leaving_anything_behind() {
    let env = Env::new(TINY);
    let path = |p: &str| env.dir.path().join(p);
    let err = env.wavedb_refused(&["run", "p.toml", "--out", "p.toml/sub"]);
    assert!(
        err.contains("p.toml is a file, not a directory") && err.contains("--out"),
        "{err}"
    );
    assert!(!path("cache").exists(), "the cache was created");
    let err = env.wavedb_refused(&["run", "p.toml", "--cache-dir", "p.toml/cache"]);
    assert!(
        err.contains("cache directory") && err.contains("--cache-dir"),
        "{err}"
    );
    assert!(!path("out").exists(), "the output directory was left");
    for args in [
        vec!["plan", "p.toml", "--cache-dir", "fresh"],
        vec!["explain", "p.toml", "features", "--cache-dir", "fresh"],
    ] {
        env.wavedb_ok(&args);
        assert!(!path("fresh").exists(), "{args:?} created the cache");
    }
    std::fs::create_dir(path("empty")).unwrap();
    let out = env.wavedb_ok(&["cache", "stats", "--cache-dir", "empty"]);
    assert!(String::from_utf8_lossy(&out.stdout).starts_with("entries 0"));
    let out = env.wavedb_ok(&["cache", "verify", "--cache-dir", "empty"]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("checked 0 blobs, 0 entries"));
    assert_eq!(std::fs::read_dir(path("empty")).unwrap().count(), 0);
    let err = env.wavedb_refused(&["cache", "stats", "--cache-dir", "missing"]);
    assert!(err.contains("no cache directory missing"), "{err}");
    assert!(!path("missing").exists());
}

/// A node whose blob is gone is planned to run and its dependents to be cached, since it
/// recomputes to the digest it recorded, and the run does just that; `plan` leaves a damaged
/// entry file in place (the run removes and recomputes it).
#[test]
fn plan_of_a_missing_blob_predicts_the_run() {
    let env = Env::new(TINY);
    let first = env.run_ok(&[]);
    let grid = first
        .iter()
        .find(|n| n.id == "grid[column_height=0.1]")
        .unwrap();
    let blob = env.cache_file("blobs", grid.digest.as_ref().unwrap(), "");
    std::fs::remove_file(&blob).unwrap();
    let out = env.wavedb_ok(&["plan", "p.toml", "--json"]);
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let status = |r: &serde_json::Value| r["status"].as_str().unwrap().to_string();
    for r in rows.as_array().unwrap() {
        let want = if r["id"] == grid.id.as_str() {
            "run"
        } else {
            "cached"
        };
        assert_eq!(status(r), want, "{r}");
    }
    let ran = env.ran(&[]);
    assert_eq!(ran, vec![grid.id.clone()]);
    assert!(blob.is_file(), "the blob is stored again");
    // A damaged entry file: plan reads it as absent and leaves it; the run replaces it.
    let entry = env.cache_file("actions", grid.key.as_ref().unwrap(), ".json");
    std::fs::write(&entry, b"{ not json").unwrap();
    let out = env.wavedb_ok(&["plan", "p.toml", "--json"]);
    let rows: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let row = rows
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["id"] == grid.id.as_str())
        .unwrap();
    assert_eq!(status(row), "run", "{row}");
    assert_eq!(std::fs::read(&entry).unwrap(), b"{ not json");
    assert_eq!(env.ran(&[]), vec![grid.id.clone()]);
    assert!(serde_json::from_slice::<serde_json::Value>(&std::fs::read(&entry).unwrap()).is_ok());
}

#[test]
fn gc_keeps_what_a_pipeline_reaches() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    env.run_ok(&["--set", "stages.select.alpha={ sweep = [1.0, 0.55] }"]);
    env.wavedb_ok(&["cache", "gc", "--pipeline", "p.toml"]);
    let again = env.run_ok(&[]);
    assert!(again.iter().all(|n| n.status == "hit"), "{again:?}");
    let ran = env.ran(&["--set", "stages.select.alpha={ sweep = [1.0, 0.55] }"]);
    assert!(
        ran.contains(&"select[alpha=0.55]".to_string()),
        "the other variant was collected: {ran:?}"
    );
    env.wavedb_ok(&["cache", "verify"]);
}

fn digests(v: &[common::NodeRow]) -> Vec<(String, Option<String>)> {
    v.iter().map(|n| (n.id.clone(), n.digest.clone())).collect()
}

#[test]
fn exports_write_open_formats() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let export = |node: &str, format: &str, out: &str| {
        env.wavedb_ok(&["export", "p.toml", node, "--format", format, "--out", out]);
        env.dir.path().join(out)
    };
    let csv = export("simulate[column_height=0.1]", "csv", "x/csv");
    let index = std::fs::read_to_string(csv.join("index.csv")).unwrap();
    assert_eq!(index.lines().next(), Some("frame,time"));
    assert_eq!(index.lines().count(), 1 + 7, "frames 0..=6: {index}");
    let f0 = std::fs::read_to_string(csv.join("frame_0000.csv")).unwrap();
    assert_eq!(f0.lines().next(), Some("x,y,vx,vy,p,kind"));
    for kind in ["fluid", "wall", "dummy"] {
        assert!(f0.lines().any(|l| l.ends_with(kind)), "no {kind} rows");
    }
    let vtk = export("simulate[column_height=0.1]", "vtk", "x/vtk");
    let pvd = std::fs::read_to_string(vtk.join("particles.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet").count(), 7);
    let vtu = std::fs::read(vtk.join("frame_0003.vtu")).unwrap();
    assert!(String::from_utf8_lossy(&vtu).contains("<UnstructuredGrid"));
    let json = export("features", "json", "x/features.json");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    assert_eq!(v["members"].as_array().unwrap().len(), 2);
    assert_eq!(v["D"].as_array().unwrap().len(), 2);
    assert_eq!(v["frames"], 7);
    let sel = export("select[alpha=0.4]", "json", "x/sel.json");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sel).unwrap()).unwrap();
    assert_eq!(v["slices"].as_array().unwrap().len(), 4);
    assert_eq!(v["alpha"], 0.4);
    for key in ["z", "target", "member", "height"] {
        assert!(v["slices"][0].get(key).is_some(), "slices[0].{key}");
    }
    let grid = export("grid[column_height=0.14]", "vtk", "x/grid");
    let vti = std::fs::read(grid.join("frame_0000.vti")).unwrap();
    assert!(String::from_utf8_lossy(&vti).contains("<ImageData"));
    // The mesh collection lists every frame with the simulation's times.
    let pvd =
        std::fs::read_to_string(env.dir.path().join("out/tiny/alpha-1/meshes/meshes.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet").count(), 7);
    assert!(pvd.contains("timestep=\"0.24\""), "{pvd}");
    assert!(pvd.contains("file=\"frame_0006.vtp\""), "{pvd}");
    let err = env.wavedb_refused(&[
        "export", "p.toml", "features", "--format", "vtk", "--out", "x/y",
    ]);
    assert!(err.contains("exports json, csv"), "{err}");
}

/// `export` writes its target and the cache, nothing else: not the pipeline's output
/// directory, whether it computes the nodes the export needs or finds them cached. A later
/// `run` finds them cached and writes their files.
#[test]
fn export_writes_only_its_target_and_the_cache() {
    let env = Env::new(TINY);
    let out = env.dir.path().join("out");
    let export = |target: &str| {
        env.wavedb_ok(&[
            "export",
            "p.toml",
            "select[alpha=0.4]",
            "--format",
            "json",
            "--out",
            target,
        ]);
        assert!(
            env.dir.path().join(target).is_file(),
            "{target} not written"
        );
    };
    export("first.json");
    assert!(
        !out.exists(),
        "a cold export wrote the pipeline's output directory"
    );
    // What the export computed is cached; the other variant is not.
    let nodes = env.run_ok(&["--target", "select"]);
    for n in &nodes {
        let status = if n.id == "select[alpha=1]" {
            "ran"
        } else {
            "hit"
        };
        assert_eq!(n.status, status, "{}", n.id);
    }
    assert!(out.join("tiny/alpha-0.4/selection.json").is_file());
    std::fs::remove_dir_all(&out).unwrap();
    export("second.json");
    assert!(
        !out.exists(),
        "a cached export wrote the pipeline's output directory"
    );
    assert_eq!(
        std::fs::read(env.dir.path().join("first.json")).unwrap(),
        std::fs::read(env.dir.path().join("second.json")).unwrap()
    );
}

#[test]
fn explain_shows_lineage_and_changes() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let out = env.wavedb_ok(&["explain", "p.toml", "select[alpha=0.4]"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("status   cached") && text.contains("features  digest "),
        "{text}"
    );
    let out = env.wavedb(&[
        "explain",
        "p.toml",
        "select[alpha=0.4]",
        "--set",
        "stages.select.slices=5",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("parameter slices changed"), "{text}");
    assert!(text.contains("parameters differ: slices 4 -> 5"), "{text}");
}

#[test]
fn ephemeral_stage_records_digests_but_stores_no_output() {
    let env = Env::new(&TINY.replace("kind = \"grid\"", "kind = \"grid\"\nephemeral = true"));
    let first = env.run_ok(&[]);
    let stats = env.wavedb(&["cache", "stats", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&stats.stdout).unwrap();
    assert_eq!(v["per_kind"]["grid"][0], 2, "two grid entries: {v}");
    assert_eq!(v["per_kind"]["grid"][2], 0, "no grid bytes stored: {v}");
    let again = env.run_ok(&[]);
    assert!(again.iter().all(|n| n.status == "hit"), "{again:?}");
    // An sdf change needs the grids again: they are recomputed, with the recorded digests.
    let nodes = env.run_ok(&["--set", "stages.sdf.band=2.5"]);
    let grid: Vec<_> = nodes.iter().filter(|n| n.stage == "grid").collect();
    assert!(grid.iter().all(|n| n.status == "ran"), "{grid:?}");
    let before: Vec<_> = first
        .iter()
        .filter(|n| n.stage == "grid")
        .map(|n| n.digest.clone())
        .collect();
    let after: Vec<_> = grid.iter().map(|n| n.digest.clone()).collect();
    assert_eq!(before, after);
    env.wavedb_ok(&[
        "export",
        "p.toml",
        "grid[column_height=0.1]",
        "--format",
        "vtk",
        "--out",
        "g",
    ]);
    assert!(env.dir.path().join("g/density.pvd").is_file());
    env.wavedb_ok(&["cache", "verify"]);
}

/// `run --json` with `extra`, the command adjusted by `edit`; asserts success and returns the
/// whole report.
fn run_report(
    env: &Env,
    extra: &[&str],
    edit: impl FnOnce(&mut std::process::Command),
) -> serde_json::Value {
    let mut args = vec!["run", "p.toml", "--json"];
    args.extend_from_slice(extra);
    let mut c = env.command(&args);
    edit(&mut c);
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "run failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn mesh_files(dir: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".ply"))
        .collect();
    v.sort();
    v
}

#[test]
fn mesh_files_are_rebuilt_from_inputs_and_stale_ones_removed() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let dir = env.dir.path().join("out/tiny/alpha-1/meshes");
    let frame3 = dir.join("frame_0003.ply");
    let before = std::fs::read(&frame3).unwrap();
    assert_eq!(mesh_files(&dir).len(), 7);
    // The stored mesh output is an index, not the meshes: smaller than the files it lists.
    let rows = env.run_ok(&[]);
    let mesh = rows.iter().find(|n| n.id == "mesh[alpha=1]").unwrap();
    let ply_bytes: u64 = mesh_files(&dir)
        .iter()
        .map(|f| std::fs::metadata(dir.join(f)).unwrap().len())
        .sum();
    assert!(
        mesh.bytes < ply_bytes,
        "index {} B, files {ply_bytes} B",
        mesh.bytes
    );
    // A lost file is made again from the node's inputs, identical, computing no node.
    std::fs::remove_file(&frame3).unwrap();
    let ran = env.ran(&[]);
    assert!(ran.is_empty(), "{ran:?}");
    assert_eq!(std::fs::read(&frame3).unwrap(), before);
    // Another output directory gets every file too.
    env.run_ok(&["--out", "elsewhere"]);
    assert_eq!(
        std::fs::read(
            env.dir
                .path()
                .join("elsewhere/alpha-1/meshes/frame_0003.ply")
        )
        .unwrap(),
        before
    );
    // Fewer frames: the files of the dropped frames are removed.
    let ran = env.ran(&["--set", "stages.mesh.frames=\"0..4\""]);
    assert!(ran.contains(&"mesh[alpha=1]".to_string()), "{ran:?}");
    assert_eq!(
        mesh_files(&dir),
        [
            "frame_0000.ply",
            "frame_0001.ply",
            "frame_0002.ply",
            "frame_0003.ply"
        ]
    );
    let pvd = std::fs::read_to_string(dir.join("meshes.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet").count(), 4);
    // `render` can show only frames `mesh` kept: refused before anything runs otherwise
    // (tests/plancheck.rs has the other plan-time checks).
    let err = env.wavedb_refused(&[
        "run",
        "p.toml",
        "--set",
        "stages.mesh.preview=1",
        "--set",
        "stages.render.frames=2",
    ]);
    assert!(
        err.contains("preview = 2") && err.contains("stages.render.frames"),
        "{err}"
    );
}

/// Pixels of an RGB PNG that look like the water material (blue well above red; the floor's
/// greys and the sky stay within 30 levels).
fn water_pixels(png_bytes: &[u8]) -> (usize, usize) {
    let mut dec = png::Decoder::new(std::io::Cursor::new(png_bytes))
        .read_info()
        .unwrap();
    let mut buf = vec![0; dec.output_buffer_size().unwrap()];
    let info = dec.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    let px = &buf[..info.buffer_size()];
    let water = px
        .chunks_exact(3)
        .filter(|p| p[2] as i32 >= p[0] as i32 + 30 && p[1] > p[0])
        .count();
    (water, px.len() / 3)
}

#[test]
fn povray_renders_preview_frames_or_says_it_is_missing() {
    let env = Env::new(TINY);
    let set = [
        "--set",
        "stages.mesh.povray=true",
        "--set",
        "stages.mesh.povray_width=160",
        "--set",
        "stages.mesh.povray_height=120",
    ];
    let notices = |r: &serde_json::Value| -> Vec<String> {
        r["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|n| n["kind"] == "mesh")
            .flat_map(|n| n["notices"].as_array().cloned().unwrap_or_default())
            .map(|v| v.as_str().unwrap().to_string())
            .collect()
    };
    // Without povray on the PATH: the scene and includes, no picture, a notice, success.
    let r = run_report(&env, &set, |c| {
        c.env("PATH", "/nonexistent");
    });
    let dir = env.dir.path().join("out/tiny/alpha-1/meshes/povray");
    assert!(dir.join("scene.pov").is_file() && dir.join("frame_0006.inc").is_file());
    assert!(!dir.join("frame_0000.png").exists());
    let n = notices(&r);
    assert_eq!(n.len(), 2, "{n:?}");
    assert!(n[0].contains("apt-get install povray"), "{n:?}");
    let html = std::fs::read_to_string(env.dir.path().join("out/tiny/report.html")).unwrap();
    assert!(html.contains("<h3>Notices</h3>") && html.contains("apt-get install povray"));
    // Run again, still without povray: the files stand (not written again) and the notice is
    // still reported.
    let stamp = |p: &std::path::Path| std::fs::metadata(p).unwrap().modified().unwrap();
    let inc = dir.join("frame_0006.inc");
    let before = stamp(&inc);
    let r = run_report(&env, &set, |c| {
        c.env("PATH", "/nonexistent");
    });
    assert_eq!(stamp(&inc), before, "the mesh files were written again");
    assert_eq!(notices(&r), n);

    let installed = std::process::Command::new("povray")
        .arg("--version")
        .output()
        .is_ok();
    if !installed {
        eprintln!(
            "povray is not installed: the rendering half of this test is skipped \
             (apt-get install povray to run it)"
        );
        return;
    }
    // With povray installed since: the same output directory (the mesh nodes are cached;
    // their files are made again from the inputs) gets a picture of each preview frame, 0, 2,
    // 4 and 6 of 0..=6.
    let r = run_report(&env, &set, |_| {});
    assert!(notices(&r).is_empty(), "{:?}", notices(&r));
    let mut pngs: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".png"))
        .collect();
    pngs.sort();
    assert_eq!(
        pngs,
        [
            "frame_0000.png",
            "frame_0002.png",
            "frame_0004.png",
            "frame_0006.png"
        ]
    );
    let first = std::fs::read(dir.join("frame_0004.png")).unwrap();
    let (water, all) = water_pixels(&first);
    assert_eq!(all, 160 * 120);
    assert!(
        water * 50 > all,
        "only {water} of {all} pixels look like water"
    );
    // Rendering is deterministic once POV-Ray's date stamps are stripped.
    run_report(&env, &[&set[..], &["--out", "again"]].concat(), |_| {});
    let again = std::fs::read(
        env.dir
            .path()
            .join("again/alpha-1/meshes/povray/frame_0004.png"),
    )
    .unwrap();
    assert_eq!(first, again);
}

#[test]
fn failed_file_writing_leaves_no_finished_claim() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let dir = env.dir.path().join("out/tiny/alpha-1/meshes");
    let manifest = env.dir.path().join("out/tiny/.wavedb/mesh_alpha=1_.json");
    let read = || -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap()
    };
    let good_key = read()["key"].as_str().unwrap().to_string();
    // A directory where an OBJ file must go: writing it fails part way through the frames.
    std::fs::create_dir_all(dir.join("frame_0003.obj/x")).unwrap();
    let out = env.wavedb(&["run", "p.toml", "--set", "stages.mesh.format=\"obj\""]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("frame_0003.obj"));
    // The manifest claims no key now, yet lists every file it may have left behind.
    let m = read();
    assert_eq!(m["key"], "");
    let files: Vec<&str> = m["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect();
    assert!(
        files.contains(&"alpha-1/meshes/frame_0000.ply"),
        "{files:?}"
    );
    // Back to PLY (cached): the files are made again and the OBJ files removed.
    std::fs::remove_dir_all(dir.join("frame_0003.obj")).unwrap();
    let ran = env.ran(&[]);
    assert!(ran.is_empty(), "{ran:?}");
    assert_eq!(read()["key"], good_key.as_str());
    let objs = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".obj"))
        .count();
    assert_eq!(objs, 0);
    assert_eq!(mesh_files(&dir).len(), 7);
}

/// Files drawn by older code (a manifest of `files_version` 0, as directories written before
/// the simulate kind's pictures changed hold) are drawn again from the cached output: nothing
/// is computed, the picture is the one a fresh directory gets, and other nodes' files stay.
#[test]
fn files_drawn_by_older_code_are_drawn_again_without_recomputing() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let out = env.dir.path().join("out/tiny");
    let manifests: Vec<std::path::PathBuf> = std::fs::read_dir(out.join(".wavedb"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    let sim = manifests
        .iter()
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("simulate")
        })
        .expect("a simulate node's manifest");
    let mut m: serde_json::Value = serde_json::from_slice(&std::fs::read(sim).unwrap()).unwrap();
    assert_eq!(m["files_version"], wavedb::render::DRAWING_VERSION, "{m}");
    let png = out.join(m["files"][0].as_str().unwrap());
    assert!(png.to_string_lossy().ends_with("particles.png"), "{png:?}");
    let drawn = std::fs::read(&png).unwrap();
    let ply = out.join("alpha-1/meshes/frame_0003.ply");
    let ply_time = std::fs::metadata(&ply).unwrap().modified().unwrap();

    // What an older version left: no files version, and its own picture.
    m.as_object_mut().unwrap().remove("files_version");
    std::fs::write(sim, serde_json::to_vec(&m).unwrap()).unwrap();
    std::fs::write(&png, b"an older picture").unwrap();

    let ran = env.ran(&[]);
    assert!(ran.is_empty(), "{ran:?}");
    assert_eq!(std::fs::read(&png).unwrap(), drawn);
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(sim).unwrap()).unwrap();
    assert_eq!(m["files_version"], wavedb::render::DRAWING_VERSION, "{m}");
    assert_eq!(
        std::fs::metadata(&ply).unwrap().modified().unwrap(),
        ply_time
    );
}

/// Narrowing a sweep leaves the dropped variant's files; `run` says so and `clean` removes
/// them, leaving the current variants' files and the user's own.
#[test]
fn clean_removes_the_files_of_nodes_a_pipeline_no_longer_has() {
    let env = Env::new(TINY);
    let wide = "stages.select.alpha={ sweep = [1.0, 0.4, 0.7] }";
    env.run_ok(&["--set", wide]);
    let dir = env.dir.path().join("out/tiny");
    assert!(dir.join("alpha-0.7/meshes/meshes.pvd").is_file());
    std::fs::write(dir.join("alpha-0.7/notes.txt"), "mine").unwrap();

    // The default sweep is [1.0, 0.4]: the 0.7 variant's nodes are stale.
    let out = env.wavedb_ok(&["run", "p.toml", "--json"]);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let stale = ["mesh[alpha=0.7]", "render[alpha=0.7]", "select[alpha=0.7]"];
    assert_eq!(report["stale"], serde_json::json!(stale));
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(
        html.contains("Stale files") && html.contains("<li><code>select[alpha=0.7]</code></li>"),
        "the report names the stale nodes"
    );
    let text = env.wavedb_ok(&["run", "p.toml"]);
    let err = String::from_utf8_lossy(&text.stderr);
    assert!(
        err.contains("holds the files of 3 nodes this pipeline does not have")
            && err.contains("mesh[alpha=0.7]")
            && err.contains("`wavedb clean p.toml`"),
        "{err}"
    );

    let files = |d: &std::path::Path| -> Vec<std::path::PathBuf> {
        common::snapshot(d).into_keys().collect()
    };
    let before = files(&dir);

    // Refused, removing nothing: while another process holds the directory; while a stage of
    // the pipeline has not written its files yet; for a directory no run wrote.
    let lock = std::fs::File::open(dir.join(".wavedb/lock")).unwrap();
    lock.lock_shared().unwrap();
    let err = env.wavedb_refused(&["clean", "p.toml"]);
    assert!(
        err.contains("another wavedb process is using out/tiny"),
        "{err}"
    );
    drop(lock);
    let more =
        format!("{TINY}\n[stages.render2]\nkind = \"render\"\ninputs = [\"mesh\", \"select\"]\n");
    std::fs::write(env.dir.path().join("more.toml"), more).unwrap();
    let err = env.wavedb_refused(&["clean", "more.toml"]);
    assert!(
        err.contains("2 nodes of this pipeline have not written their files to out/tiny yet")
            && err.contains("render2[alpha=1]")
            && err.contains("run the pipeline first"),
        "{err}"
    );
    let err = env.wavedb_refused(&["clean", "p.toml", "--out", "elsewhere"]);
    assert!(err.contains("holds no wavedb outputs"), "{err}");
    assert_eq!(files(&dir), before, "a refused clean removes nothing");

    let dry = env.wavedb_ok(&["clean", "p.toml", "--dry-run"]);
    assert!(String::from_utf8_lossy(&dry.stdout).contains("dry run:"));
    assert_eq!(files(&dir), before, "a dry run removes nothing");

    let out = env.wavedb_ok(&["clean", "p.toml", "--json"]);
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let nodes: Vec<&str> = r["stale"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["node"].as_str().unwrap())
        .collect();
    assert_eq!(nodes, stale);
    let listed: u64 = r["stale"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["files"].as_array().unwrap().len() as u64)
        .sum();
    assert_eq!(r["removed"]["files"], listed);
    let after = files(&dir);
    assert!(
        after.iter().all(|f| {
            let rel = f.strip_prefix(&dir).unwrap().to_string_lossy().into_owned();
            !rel.starts_with("alpha-0.7") || rel == "alpha-0.7/notes.txt"
        }),
        "{after:?}"
    );
    assert!(
        dir.join("alpha-0.7/notes.txt").is_file(),
        "the user's file stays"
    );
    assert!(!dir.join("alpha-0.7/meshes").exists());
    // Only the stale files and their manifests went; the current nodes' files are all still
    // current.
    assert_eq!(before.len() - after.len(), listed as usize + stale.len());
    assert!(env.ran(&[]).is_empty());
    let again = env.wavedb_ok(&["run", "p.toml", "--json"]);
    let report: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(report["stale"], serde_json::json!([]));
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(!html.contains("Stale files"));
    assert_eq!(files(&dir), after, "a run after clean rewrites nothing");
}

/// The output directory records what produced it: the version, the pipeline file by content,
/// the overrides, and every node's kind version, key and digest, the same as `run --json`.
#[test]
fn run_records_its_provenance_beside_its_outputs() {
    let env = Env::new(TINY);
    let set = "stages.select.alpha={ sweep = [1.0, 0.55] }";
    let nodes = env.run_ok(&["--set", set]);
    let path = env.dir.path().join("out/tiny/run.json");
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(rec["wavedb"], env!("CARGO_PKG_VERSION"));
    assert_eq!(rec["pipeline"], "p.toml");
    let bytes = std::fs::read(env.dir.path().join("p.toml")).unwrap();
    assert_eq!(
        rec["pipeline_blake3"],
        blake3::hash(&bytes).to_hex().as_str()
    );
    assert_eq!(rec["sets"], serde_json::json!([set]));
    let recorded: Vec<(String, String, String)> = rec["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| {
            assert!(n["version"].as_u64().unwrap() >= 1, "{n}");
            let s = |k: &str| n[k].as_str().unwrap().to_string();
            (s("id"), s("key"), s("digest"))
        })
        .collect();
    let reported: Vec<(String, String, String)> = nodes
        .iter()
        .map(|n| {
            (
                n.id.clone(),
                n.key.clone().unwrap(),
                n.digest.clone().unwrap(),
            )
        })
        .collect();
    assert_eq!(recorded, reported);
    assert_eq!(
        recorded.len(),
        14,
        "every node of the tiny pipeline with two alphas"
    );
    assert!(recorded.iter().any(|(id, _, _)| id == "select[alpha=0.55]"));
    let html = std::fs::read_to_string(env.dir.path().join("out/tiny/report.html")).unwrap();
    assert!(html.contains("run.json") && html.contains(&reported[0].2[..16]));

    // A run from the cache records the same keys and digests.
    env.run_ok(&["--set", set]);
    let again: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let (first, second) = (
        rec["nodes"].as_array().unwrap(),
        again["nodes"].as_array().unwrap(),
    );
    assert_eq!(first.len(), second.len());
    assert!(second.iter().all(|n| n["status"] == "hit"));
    assert_eq!(rec["targets"], serde_json::json!([]));
    for (a, b) in first.iter().zip(second) {
        assert_eq!((&a["key"], &a["digest"]), (&b["key"], &b["digest"]));
    }
}

/// Every node is processed once, whatever the order in which cache hits finish: a node whose
/// inputs all finish while the first nodes are still being started must not start twice
/// (twice would count its dependents' inputs twice and start them before their inputs are
/// done, failing them for "input failed").
#[test]
fn fast_cache_hits_never_start_a_node_twice() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let c = wavedb::app::Common {
        pipeline: env.dir.path().join("p.toml"),
        sets: Vec::new(),
        cache_dir: env.dir.path().join("cache"),
    };
    let g = wavedb::app::load(&c).unwrap();
    let store = wavedb::cache::Store::open(&c.cache_dir).unwrap();
    let opts = wavedb::engine::exec::Options {
        out_dir: env.dir.path().join("out"),
        files: false,
        ..Default::default()
    };
    let targets: Vec<usize> = (0..g.nodes.len()).collect();
    for k in 0..300 {
        let r = wavedb::engine::exec::run(&g, &store, &targets, &opts);
        let failed: Vec<_> = r.nodes.iter().filter(|n| n.error.is_some()).collect();
        assert!(failed.is_empty(), "run {k}: {failed:?}");
        assert!(
            r.nodes
                .iter()
                .all(|n| n.status == wavedb::engine::exec::Status::Hit)
        );
    }
}

/// Two sweeps in the `simulate` stage make one database of every pair of values: `features`
/// gathers all four members, each named by both values, and the edit chooses among them.
#[test]
fn a_database_over_two_parameters_gathers_every_pair() {
    let env = Env::new(TINY);
    let rows = env.run_ok(&[
        "--set",
        "stages.simulate.column.width={ sweep = [0.1, 0.14] }",
    ]);
    let sims: Vec<&str> = rows
        .iter()
        .filter(|n| n.stage == "simulate")
        .map(|n| n.id.as_str())
        .collect();
    assert_eq!(
        sims,
        [
            "simulate[column_height=0.1,column_width=0.1]",
            "simulate[column_height=0.1,column_width=0.14]",
            "simulate[column_height=0.14,column_width=0.1]",
            "simulate[column_height=0.14,column_width=0.14]",
        ]
    );
    assert_eq!(rows.iter().filter(|n| n.stage == "features").count(), 1);
    let out = env.dir.path().join("out/tiny");
    let sel: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("alpha-1/selection.json")).unwrap())
            .unwrap();
    let ids: Vec<&str> = sel["member_ids"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(
        ids,
        [
            "column_height=0.1,column_width=0.1",
            "column_height=0.1,column_width=0.14",
            "column_height=0.14,column_width=0.1",
            "column_height=0.14,column_width=0.14",
        ]
    );
    let heights = sel["section_heights"].as_array().unwrap();
    assert_eq!(heights.len(), 4);
    for s in sel["slices"].as_array().unwrap() {
        assert!(s["member"].as_u64().unwrap() < 4, "{s}");
    }
    let csv = std::fs::read_to_string(out.join("database/default/max_heights.csv")).unwrap();
    // Its columns name the members as the selection does, so the two files join.
    let quoted: Vec<String> = ids.iter().map(|id| format!("\"{id}\"")).collect();
    assert_eq!(
        csv.lines().next().unwrap(),
        format!("x,{}", quoted.join(","))
    );
}
