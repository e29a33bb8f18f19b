//! Engine costs: node key computation, cache write and read throughput for a large grid
//! output (encode + blake3 + zstd + atomic write; read + zstd + verify + decode), and graph
//! expansion of the paper pipeline.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use wavedb::cache::{ActionEntry, Store};
use wavedb::field::{Fields, Grid2};
use wavedb::stages::{Density, Output};

/// A paper-sized density output: 120 frames of 256 × 96 samples, a smooth wave-like water
/// body (mostly empty air, as real grids are).
fn grid_output() -> Output {
    let grid = Grid2 {
        origin: [0.0, 0.0],
        cell: 0.00625,
        nx: 256,
        ny: 96,
    };
    let frames = 120;
    let mut data = vec![0f32; frames * grid.len()];
    for t in 0..frames {
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let x = grid.x(i);
                let y = grid.y(j);
                let h = 0.1 + 0.15 * (-(x - 0.005 * t as f64 * 1.6).powi(2) * 20.0).exp();
                let v = ((h - y) / 0.01).clamp(-1.0, 1.0) * 0.5 + 0.5;
                data[t * grid.len() + grid.index(i, j)] = v as f32;
            }
        }
    }
    let times = (0..frames).map(|t| t as f64 / 60.0).collect();
    Output::Density(Box::new(Density {
        iso: 0.5,
        fields: Fields { grid, times, data },
    }))
}

fn entry(key: &str, digest: &str, raw: usize) -> ActionEntry {
    ActionEntry {
        key: key.into(),
        digest: digest.into(),
        stored: true,
        node: "grid[bench]".into(),
        stage: "grid".into(),
        kind: "grid".into(),
        kind_version: 1,
        engine: "bench".into(),
        params: serde_json::json!({}),
        inputs: vec![],
        seconds: 0.0,
        raw_bytes: raw as u64,
        stored_bytes: 0,
        created: 0,
    }
}

fn bench(c: &mut Criterion) {
    let out = grid_output();
    let raw = out.encode();
    let mut g = c.benchmark_group("cache");
    g.measurement_time(Duration::from_secs(8)).sample_size(10);
    g.throughput(Throughput::Bytes(raw.len() as u64));
    g.bench_function("write_11.8MB_grid", |b| {
        b.iter_with_setup(
            || tempfile::tempdir().unwrap(),
            |dir| {
                let store = Store::open(dir.path()).unwrap();
                let bytes = out.encode();
                let digest = blake3::hash(&bytes).to_hex().to_string();
                let mut e = entry(&"ab".repeat(32), &digest, bytes.len());
                store.put(&mut e, Some(&bytes)).unwrap();
                dir
            },
        )
    });
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let digest = blake3::hash(&raw).to_hex().to_string();
    let mut e = entry(&"cd".repeat(32), &digest, raw.len());
    store.put(&mut e, Some(&raw)).unwrap();
    eprintln!(
        "grid output: {} bytes raw, {} bytes stored",
        raw.len(),
        e.stored_bytes
    );
    g.bench_function("read_verify_decode_11.8MB_grid", |b| {
        b.iter(|| {
            let bytes = store.read_blob(&digest).unwrap();
            black_box(Output::decode(&bytes).unwrap())
        })
    });
    g.finish();

    let mut g = c.benchmark_group("engine");
    let params = serde_json::json!({"section": 1.0, "width": 1.0, "slices": 10, "alpha": 0.7,
        "target": {"points": [[0.0, 0.3], [1.0, 0.4]]}, "method": "greedy", "align": "none", "fixed_slice": 1});
    let digests: Vec<String> = (0..15)
        .map(|i| blake3::hash(&[i]).to_hex().to_string())
        .collect();
    g.bench_function("node_key_15_inputs", |b| {
        b.iter(|| {
            black_box(wavedb::engine::key::node_key(
                "select",
                1,
                &params,
                &[(1, digests.clone())],
            ))
        })
    });
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/paper.toml");
    g.bench_function("expand_paper_pipeline", |b| {
        b.iter(|| {
            let p = wavedb::pipeline::Pipeline::load(&path, &[]).unwrap();
            black_box(wavedb::engine::Graph::build(p).unwrap().nodes.len())
        })
    });
    // The editor expands its pipeline again on every edit: at 1000 members this is its share.
    let scale = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/scale.toml");
    g.bench_function("expand_scale_pipeline", |b| {
        b.iter(|| {
            let p = wavedb::pipeline::Pipeline::load(&scale, &[]).unwrap();
            black_box(wavedb::engine::Graph::build(p).unwrap().nodes.len())
        })
    });
    // An edit's graph, its stages upstream of `select` taken from the graph built at start.
    let base = wavedb::engine::Graph::build(wavedb::pipeline::Pipeline::load(&scale, &[]).unwrap())
        .unwrap();
    let edit = vec!["stages.select.alpha=0.5".to_string()];
    g.bench_function("expand_scale_pipeline_reusing", |b| {
        b.iter(|| {
            let p = wavedb::pipeline::Pipeline::load(&scale, &edit).unwrap();
            black_box(
                wavedb::engine::Graph::build_reusing(p, &base)
                    .unwrap()
                    .nodes
                    .len(),
            )
        })
    });
    // A no-op run: every node of a small complete pipeline cached, files in place. This is the
    // engine's fixed cost per run (parse, expand, key, look up, check manifests).
    let dir = tempfile::tempdir().unwrap();
    let pipeline = dir.path().join("p.toml");
    std::fs::write(&pipeline, TINY).unwrap();
    let store = Store::open(&dir.path().join("cache")).unwrap();
    let opts = wavedb::engine::exec::Options {
        out_dir: dir.path().join("out"),
        progress: false,
        only: None,
        files: true,
        memo: None,
        known: None,
    };
    let graph = || {
        wavedb::engine::Graph::build(wavedb::pipeline::Pipeline::load(&pipeline, &[]).unwrap())
            .unwrap()
    };
    let g0 = graph();
    let cold = wavedb::engine::exec::run(&g0, &store, &g0.sinks(), &opts);
    assert!(!cold.failed());
    g.bench_function("noop_run_cached_pipeline", |b| {
        b.iter(|| {
            let gr = graph();
            let r = wavedb::engine::exec::run(&gr, &store, &gr.sinks(), &opts);
            assert!(r.ran().is_empty());
            black_box(r.nodes.len())
        })
    });
    g.finish();
}

/// The tests' small complete pipeline.
const TINY: &str = include_str!("../tests/data/tiny.toml");

criterion_group!(benches, bench);
criterion_main!(benches);
