//! The warped interpolation between slices (`stages.mesh.interpolation = "warp"`) through the
//! binary: closed, outward meshes for every frame, the same bytes on one thread and two, a
//! warped mesh that differs from the linear one where the slices differ, and a located
//! refusal of an unknown interpolation; and the C1 blend in z (`z_blend = "cubic"`), alone
//! and with the warp.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use common::http::Editor;
use common::{Env, TINY};

/// Every `.ply` under `dir`, by file name.
fn plys(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "ply"))
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

fn run_mesh(env: &Env, interpolation: &str, jobs: &str) -> BTreeMap<String, Vec<u8>> {
    run_mesh_with(env, interpolation, jobs, &[])
}

/// [`run_mesh`] with more arguments.
fn run_mesh_with(
    env: &Env,
    interpolation: &str,
    jobs: &str,
    extra: &[&str],
) -> BTreeMap<String, Vec<u8>> {
    let set = format!("stages.mesh.interpolation=\"{interpolation}\"");
    let mut args = vec![
        "--target",
        "mesh",
        "--set",
        "stages.select.alpha=1.0",
        "--set",
        &set,
        "--jobs",
        jobs,
    ];
    args.extend_from_slice(extra);
    env.run_ok(&args);
    plys(&env.dir.path().join("out/tiny/default/meshes"))
}

/// Checks each mesh is closed and encloses water (positive volume: triangles wind outward).
fn assert_closed_and_outward(meshes: &BTreeMap<String, Vec<u8>>) {
    assert_eq!(meshes.len(), 7, "{:?}", meshes.keys());
    for (name, bytes) in meshes {
        let m = wavedb::mesh::ply::read(bytes).unwrap();
        assert!(m.triangle_count() > 0, "{name}");
        assert!(m.is_watertight(), "{name} is not watertight");
        assert!(m.signed_volume() > 0.0, "{name} winds inward");
        assert!(m.positions.iter().all(|v| v.is_finite()), "{name}");
    }
}

#[test]
fn warped_meshes_are_closed_outward_and_the_same_on_one_thread_and_two() {
    let one = Env::new(TINY);
    let warped = run_mesh(&one, "warp", "1");
    assert_closed_and_outward(&warped);
    let two = Env::new(TINY);
    assert_eq!(run_mesh(&two, "warp", "2"), warped);
    // At α = 1 the tiny pipeline's slices hold both members (0, 1, 1, 1): the warp changes
    // the field between them, so at least one frame's mesh differs from the linear one.
    let linear = run_mesh(&two, "linear", "2");
    assert_closed_and_outward(&linear);
    assert!(linear.iter().any(|(name, bytes)| warped[name] != *bytes));
}

#[test]
fn an_unknown_interpolation_is_refused_at_its_key() {
    let env = Env::new(TINY);
    let err = env.wavedb_refused(&[
        "run",
        "p.toml",
        "--set",
        "stages.mesh.interpolation=\"cubic\"",
    ]);
    assert!(
        err.contains("stages.mesh.interpolation") && err.contains("\"warp\""),
        "{err}"
    );
}

#[test]
fn a_cubic_blend_in_z_makes_closed_meshes_alone_and_with_a_warp() {
    let env = Env::new(TINY);
    let rows = env.run_ok(&[
        "--target",
        "mesh",
        "--set",
        "stages.select.alpha=1.0",
        "--set",
        "stages.mesh.z_blend=\"cubic\"",
    ]);
    assert!(rows.iter().any(|r| r.stage == "mesh" && r.status == "ran"));
    assert_closed_and_outward(&plys(&env.dir.path().join("out/tiny/default/meshes")));
    // With the warp: the C1 warped blend, closed, the same on one thread and two, and not
    // the warp's C0 blend.
    let c1 = |jobs: &str| {
        run_mesh_with(
            &Env::new(TINY),
            "warp",
            jobs,
            &["--set", "stages.mesh.z_blend=\"cubic\""],
        )
    };
    let one = c1("1");
    assert_closed_and_outward(&one);
    assert_eq!(c1("2"), one);
    let warped = run_mesh(&Env::new(TINY), "warp", "2");
    assert!(warped.iter().any(|(name, bytes)| one[name] != *bytes));
}

/// `tests/data/tiny.toml` with three members (column heights 0.1, 0.12, 0.14 m) and a ramp
/// of a target that the selection meets with members 0, 1, 2 on three slices and 0, 2 on
/// two.
fn three_members() -> String {
    let src = TINY
        .replace(
            "height = { sweep = [0.1, 0.14] }",
            "height = { sweep = [0.1, 0.12, 0.14] }",
        )
        .replace("alpha = { sweep = [1.0, 0.4] }", "alpha = 1.0")
        .replace(
            "target = { points = [[0.0, 0.06], [0.3, 0.1]] }",
            "target = { points = [[0.0, 0.05], [0.3, 0.095]] }",
        );
    assert!(
        src.contains("0.12, 0.14") && src.contains("0.095"),
        "tests/data/tiny.toml changed"
    );
    src
}

/// The members each slice holds, from `selection.csv`.
fn slice_members(env: &Env) -> Vec<String> {
    let csv =
        std::fs::read_to_string(env.dir.path().join("out/tiny/default/selection.csv")).unwrap();
    csv.lines()
        .skip(1)
        .map(|l| l.split(',').nth(3).unwrap().to_string())
        .collect()
}

/// A database swept in a text value as well as a number plans and runs with `through`, by
/// default and asked for: members lie between two others only where their text values agree
/// (unit test `members_lie_between_only_where_their_text_values_agree`).
#[test]
fn a_database_swept_in_text_values_too_runs_through_its_members() {
    let src = three_members().replace(
        "[stages.simulate]",
        "[stages.simulate]\nsolver = { source = { sweep = [\"mixed\", \"standard\"] } }",
    );
    let env = Env::new(&src);
    env.wavedb_ok(&["plan", "p.toml"]);
    let rows = env.run_ok(&[
        "--target",
        "mesh",
        "--set",
        "stages.mesh.through=\"members\"",
    ]);
    assert!(rows.iter().any(|r| r.stage == "mesh" && r.status == "ran"));
    assert_closed_and_outward(&plys(&env.dir.path().join("out/tiny/default/meshes")));
}

/// `through = "members"` meshes the member between two slices as a slice of its own: two
/// slices holding members 0 and 2, with member 1 passed through half way and twice the cells
/// along z, give the meshes of three slices holding 0, 1 and 2 (to rounding of the planes'
/// z), for each blend. On one thread and two alike, and not the meshes without it.
#[test]
fn passing_through_the_member_between_is_meshing_it_as_a_slice() {
    let meshes =
        |env: &Env, slices: &str, z_cells: &str, through: &str, blend: &[&str], jobs: &str| {
            let mut args = vec![
                "--target", "mesh", "--jobs", jobs, "--set", slices, "--set", z_cells, "--set",
                through,
            ];
            for b in blend {
                args.extend(["--set", b]);
            }
            env.run_ok(&args);
            plys(&env.dir.path().join("out/tiny/default/meshes"))
        };
    let src = three_members();
    let (three, two) = (Env::new(&src), Env::new(&src));
    let blends: [&[&str]; 4] = [
        &[],
        &["stages.mesh.z_blend=\"cubic\""],
        &["stages.mesh.interpolation=\"warp\""],
        &[
            "stages.mesh.interpolation=\"warp\"",
            "stages.mesh.z_blend=\"cubic\"",
        ],
    ];
    for blend in blends {
        let want = meshes(
            &three,
            "stages.select.slices=3",
            "stages.mesh.z_cells=2",
            "stages.mesh.through=\"none\"",
            blend,
            "2",
        );
        assert_eq!(slice_members(&three), ["0", "1", "2"]);
        let through = "stages.mesh.through=\"members\"";
        let got = meshes(
            &two,
            "stages.select.slices=2",
            "stages.mesh.z_cells=4",
            through,
            blend,
            "1",
        );
        assert_eq!(slice_members(&two), ["0", "2"]);
        assert_closed_and_outward(&got);
        assert_eq!(
            got.keys().collect::<Vec<_>>(),
            want.keys().collect::<Vec<_>>()
        );
        for (name, bytes) in &got {
            let (a, b) = (
                wavedb::mesh::ply::read(bytes).unwrap(),
                wavedb::mesh::ply::read(&want[name]).unwrap(),
            );
            assert_eq!(a.indices, b.indices, "{blend:?} {name}");
            let off = a
                .positions
                .iter()
                .zip(&b.positions)
                .map(|(x, y)| (x - y).abs())
                .fold(0f32, f32::max);
            assert!(off < 1e-6, "{blend:?} {name}: {off}");
        }
        assert_eq!(
            meshes(
                &two,
                "stages.select.slices=2",
                "stages.mesh.z_cells=4",
                through,
                blend,
                "2"
            ),
            got
        );
        let without = meshes(
            &two,
            "stages.select.slices=2",
            "stages.mesh.z_cells=4",
            "stages.mesh.through=\"none\"",
            blend,
            "2",
        );
        assert!(
            without.iter().any(|(name, bytes)| got[name] != *bytes),
            "{blend:?}"
        );
    }
}

/// Every frame of `pipelines/quick.toml`, warped, for every α: closed and outward. Heavy (the
/// quick pipeline's simulations, about a minute on 2 cores); run with
/// `cargo test --release --test warp -- --ignored`.
#[test]
#[ignore]
fn every_warped_frame_of_the_quick_pipeline_is_closed_and_outward() {
    let quick =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/pipelines/quick.toml"))
            .unwrap();
    let env = Env::new(&quick);
    // The warped blend, and its C1 form: the second run shares the simulations.
    for z_blend in ["linear", "cubic"] {
        let set = format!("stages.mesh.z_blend=\"{z_blend}\"");
        env.run_ok(&[
            "--target",
            "mesh",
            "--set",
            "stages.mesh.interpolation=\"warp\"",
            "--set",
            &set,
        ]);
        let out = env.dir.path().join("out/quick");
        let mut variants = 0;
        for e in std::fs::read_dir(&out).unwrap().flatten() {
            let meshes = e.path().join("meshes");
            if meshes.is_dir() {
                let m = plys(&meshes);
                assert_eq!(m.len(), 49, "{:?}", e.path());
                for (name, bytes) in &m {
                    let mesh = wavedb::mesh::ply::read(bytes).unwrap();
                    assert!(
                        mesh.is_watertight() && mesh.signed_volume() > 0.0,
                        "{z_blend}: {name}"
                    );
                }
                variants += 1;
            }
        }
        assert_eq!(variants, 3, "{z_blend}");
    }
}

/// Files under `dir`, recursively (none when it does not exist).
fn files_under(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            if e.path().is_dir() {
                stack.push(e.path());
            } else {
                out.push(e.path());
            }
        }
    }
    out
}

fn mesh_digest(env: &Env, extra: &[&str]) -> String {
    let mut args = vec![
        "--target",
        "mesh",
        "--set",
        "stages.select.alpha=1.0",
        "--set",
        "stages.mesh.interpolation=\"warp\"",
    ];
    args.extend_from_slice(extra);
    let rows = env.run_ok(&args);
    let m = rows.iter().find(|r| r.stage == "mesh").unwrap();
    assert_eq!(m.status, "ran");
    m.digest.clone().unwrap()
}

/// Registrations are kept in the cache (`aux/`), and a later run that meets the same pairs
/// uses them instead of registering again: replaced by zero flows, they change the meshes;
/// removed, they are made again and give the first meshes back; a damaged one is set aside
/// and made again.
/// Writes zero flows of the same size in place of the stored registrations `files` (each
/// file: blake3 of the raw flow, then the flow zstd-compressed).
fn zero_flows(files: &[std::path::PathBuf]) {
    for p in files {
        let bytes = std::fs::read(p).unwrap();
        let raw = zstd::decode_all(&bytes[32..]).unwrap();
        let nx = u32::from_le_bytes(raw[0..4].try_into().unwrap()) as usize;
        let ny = u32::from_le_bytes(raw[4..8].try_into().unwrap()) as usize;
        let zero = wavedb::mesh::warp::encode(&wavedb::mesh::warp::Flow::zero(nx, ny));
        let mut file = blake3::hash(&zero).as_bytes().to_vec();
        file.extend(zstd::encode_all(&zero[..], 3).unwrap());
        std::fs::write(p, file).unwrap();
    }
}

#[test]
fn stored_registrations_are_reused_and_remade_when_missing_or_damaged() {
    let env = Env::new(TINY);
    let cold = mesh_digest(&env, &[]);
    let aux = env.dir.path().join("cache/aux");
    let stored = files_under(&aux);
    assert!(!stored.is_empty(), "no registration was stored");
    zero_flows(&stored);
    // Another file format reruns `mesh`: it reads the zero flows, so the meshes change.
    let zeroed = mesh_digest(&env, &["--set", "stages.mesh.format=\"obj\""]);
    assert_ne!(zeroed, cold, "the stored registrations were not used");
    // Removed, they are made again: the first meshes.
    std::fs::remove_dir_all(&aux).unwrap();
    let remade = mesh_digest(&env, &["--set", "stages.mesh.vtk=false"]);
    assert_eq!(remade, cold);
    // Damaged: set aside, made again, and `verify` passes after.
    let stored = files_under(&aux);
    std::fs::write(&stored[0], b"not a flow").unwrap();
    let repaired = mesh_digest(&env, &["--set", "stages.mesh.usd=false"]);
    assert_eq!(repaired, cold);
    let out = env.wavedb_ok(&["cache", "verify"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("auxiliary files"), "{text}");
    assert!(!text.contains("damaged"), "{text}");
}

/// The editor meshes a warped frame with the registrations kept in the cache, as a run does
/// (the variant α = 1, whose slices differ): its first frame stores them, a later editor reads them (zeroed flows change its frame),
/// and with them made again its frame is the batch run's file byte for byte.
#[test]
fn the_editor_keeps_and_reads_registrations_in_the_cache() {
    let env = Env::new(TINY);
    let args = [
        "--variant",
        "alpha=1",
        "--set",
        "stages.mesh.interpolation=\"warp\"",
    ];
    let frame = |ed: &Editor| {
        let m = ed.get("/api/mesh?frame=3&format=ply");
        assert_eq!(m.status, 200, "{}", m.error());
        m.body
    };
    let ed = Editor::start(&env, &args);
    let first = frame(&ed);
    assert_eq!(ed.terminate(), Some(0));
    let aux = env.dir.path().join("cache/aux");
    let stored = files_under(&aux);
    assert!(!stored.is_empty(), "the editor stored no registration");
    let stats = env.wavedb_ok(&["cache", "stats", "--json"]);
    let stats: serde_json::Value = serde_json::from_slice(&stats.stdout).unwrap();
    assert_eq!(stats["aux_files"], stored.len(), "{stats}");
    zero_flows(&stored);
    let ed = Editor::start(&env, &args);
    let zeroed = frame(&ed);
    assert_eq!(ed.terminate(), Some(0));
    assert!(
        zeroed != first,
        "the second editor did not read the stored registrations"
    );
    std::fs::remove_dir_all(&aux).unwrap();
    env.wavedb_ok(&[
        "run",
        "p.toml",
        "--set",
        "stages.mesh.interpolation=\"warp\"",
    ]);
    let batch = std::fs::read(
        env.dir
            .path()
            .join("out/tiny/alpha-1/meshes/frame_0003.ply"),
    )
    .unwrap();
    assert!(
        batch == first,
        "the editor's warped frame differs from the run's file"
    );
}

/// The editor passes through the member between two slices as a run does: its frame is the
/// run's file byte for byte, and not the file made without `through`.
#[test]
fn the_editor_passes_through_the_members_as_a_run_does() {
    let env = Env::new(&three_members());
    let set = |through: &str| {
        [
            "--set".to_string(),
            "stages.select.slices=2".to_string(),
            "--set".to_string(),
            format!("stages.mesh.through=\"{through}\""),
        ]
    };
    let args = set("members");
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let ed = Editor::start(&env, &args);
    let m = ed.get("/api/mesh?frame=3&format=ply");
    assert_eq!(m.status, 200, "{}", m.error());
    assert_eq!(ed.terminate(), Some(0));
    let file = |through: &str| {
        let mut run = vec!["run".to_string(), "p.toml".to_string()];
        run.extend(set(through));
        env.wavedb_ok(&run.iter().map(String::as_str).collect::<Vec<_>>());
        std::fs::read(
            env.dir
                .path()
                .join("out/tiny/default/meshes/frame_0003.ply"),
        )
        .unwrap()
    };
    assert!(
        file("members") == m.body,
        "the editor's frame differs from the run's file"
    );
    assert!(
        file("none") != m.body,
        "the editor's frame did not pass through the member"
    );
}
