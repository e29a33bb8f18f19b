//! How `features` (eqs. 4–5) grows with the database: wall time and peak memory for N
//! synthetic members on quick's grid (107 × 40 cells, 49 frames).
//!
//!     cargo run --release --example features_scale -- 100 300 1000
//!     cargo run --release --example features_scale -- --held 100 300 1000
//!
//! The members are stored as `grid` outputs in a temporary cache, and the database is built
//! as the `features` stage builds it: streamed from the store a block at a time
//! (`build_database_streamed` with `BLOCK_BYTES`), each load reading, verifying and decoding
//! one blob (`--block-mb N` for blocks of N MB). `--held` decodes every member first and builds from them all at once, as the
//! stage did before it streamed. One line per N: seconds (the median of 3 runs below 1000
//! members, one run from 1000), seconds per member pair, member loads, and the process's
//! peak resident memory so far. The members are a travelling bump of a height that grows
//! with the member's index, with air above it, as the breaking wave's fields are.

use std::time::Instant;

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use wavedb::cache::{ActionEntry, Store};
use wavedb::features::{BLOCK_BYTES, build_database, build_database_streamed};
use wavedb::field::Fields;
use wavedb::field::grid::{GridParams, tank_grid};
use wavedb::stages::{Density, Output};

const FRAMES: usize = 49;

fn member(n: usize, members: usize) -> Fields {
    let grid = tank_grid([1.6, 0.6], 0.015, &GridParams::default());
    let amp = 0.1 + 0.2 * n as f64 / members as f64;
    let mut data = Vec::with_capacity(FRAMES * grid.len());
    for t in 0..FRAMES {
        let s = t as f64 / FRAMES as f64;
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let front = 0.2 + 1.2 * s * (0.8 + 0.4 * amp);
                let h =
                    0.05 + amp * (-((grid.x(i) - front) / 0.15).powi(2)).exp() * (1.0 - 0.5 * s);
                let d = (h - grid.y(j)) / 0.02;
                let v = if d < -2.0 { 0.0 } else { 0.5 + 0.5 * d.tanh() };
                data.push(v as f32);
            }
        }
    }
    Fields {
        grid,
        times: (0..FRAMES).map(|t| t as f64 * 0.025).collect(),
        data,
    }
}

/// Peak resident memory of this process in MB (Linux), if known.
fn peak_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Stores `n` members in `store` as `grid` outputs; returns their digests.
fn store_members(store: &Store, n: usize) -> Vec<String> {
    (0..n)
        .map(|k| {
            let out = Output::Density(Box::new(Density {
                iso: 0.5,
                fields: member(k, n),
            }));
            let raw = out.encode();
            let digest = blake3::hash(&raw).to_hex().to_string();
            let mut entry = ActionEntry {
                key: format!("{:064x}", k as u128 * 1_000_003 + n as u128),
                digest: digest.clone(),
                stored: true,
                node: format!("grid[m={k}]"),
                stage: "grid".into(),
                kind: "grid".into(),
                kind_version: 1,
                engine: "example".into(),
                params: serde_json::Value::Null,
                inputs: Vec::new(),
                seconds: 0.0,
                raw_bytes: raw.len() as u64,
                stored_bytes: 0,
                created: 0,
            };
            store.put(&mut entry, Some(&raw)).expect("stored");
            digest
        })
        .collect()
}

/// The member's fields, read, verified and decoded from the store.
struct Member(Arc<Output>);

impl std::ops::Deref for Member {
    type Target = Fields;
    fn deref(&self) -> &Fields {
        match &*self.0 {
            Output::Density(d) => &d.fields,
            _ => unreachable!("only densities are stored"),
        }
    }
}

fn load(store: &Store, digest: &str) -> Result<Member, String> {
    let raw = store.read_blob(digest).ok_or("blob unreadable")?;
    Ok(Member(Arc::new(Output::decode(&raw)?)))
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let held = args.iter().any(|a| a == "--held");
    // `--block-mb N` replaces BLOCK_BYTES, to see what the block size costs.
    let block = args
        .iter()
        .position(|a| a == "--block-mb")
        .and_then(|i| args.get(i + 1)?.parse::<usize>().ok())
        .map_or(BLOCK_BYTES, |mb| mb << 20);
    let sizes: Vec<usize> = args
        .iter()
        .enumerate()
        .filter(|(i, _)| *i == 0 || args[i - 1] != "--block-mb")
        .filter_map(|(_, a)| a.parse().ok())
        .collect();
    let sizes = if sizes.is_empty() {
        vec![100, 300, 1000]
    } else {
        sizes
    };
    let dir = std::env::temp_dir().join(format!("wavedb-features-scale-{}", std::process::id()));
    let store = Store::open(&dir).expect("a temporary store");
    println!(
        "{} (blocks of {} MB)",
        if held { "held" } else { "streamed" },
        block >> 20
    );
    println!("members  seconds  µs per pair  loads  peak MB");
    for n in sizes {
        let digests = store_members(&store, n);
        let ids: Vec<String> = (0..n).map(|k| format!("m{k}")).collect();
        let runs = if n < 1000 { 3 } else { 1 };
        let loads = AtomicUsize::new(0);
        let mut times: Vec<f64> = (0..runs)
            .map(|_| {
                loads.store(0, Ordering::Relaxed);
                let start = Instant::now();
                let db = if held {
                    use rayon::prelude::*;
                    let members: Vec<Member> = digests
                        .par_iter()
                        .map(|d| load(&store, d).expect("a member"))
                        .collect();
                    loads.store(n, Ordering::Relaxed);
                    let named: Vec<(String, &Fields)> = ids
                        .iter()
                        .cloned()
                        .zip(members.iter().map(|m| &**m))
                        .collect();
                    build_database(&named, 0.5).expect("a database")
                } else {
                    build_database_streamed(&ids, 0.5, block, |k| {
                        loads.fetch_add(1, Ordering::Relaxed);
                        load(&store, &digests[k])
                    })
                    .expect("a database")
                };
                std::hint::black_box(&db);
                start.elapsed().as_secs_f64()
            })
            .collect();
        times.sort_by(f64::total_cmp);
        let t = times[times.len() / 2];
        let pairs = (n * (n - 1) / 2).max(1) as f64;
        println!(
            "{n:7}  {t:7.2}  {:11.2}  {:5}  {:7.0}",
            t / pairs * 1e6,
            loads.load(Ordering::Relaxed),
            peak_mb().unwrap_or(f64::NAN)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
