//! The crease each blend in z leaves at the slice planes of a run's meshes, and how far it
//! moves the field, over every frame: `mesh::stack::crease` of the linear, cubic (C1),
//! warped and warped-C1 fields of one variant's slices.
//!
//!     cargo run --release -- run pipelines/quick.toml --out /tmp/q
//!     cargo run --release --example creases -- /tmp/q alpha-1 cache
//!
//! Reads the run record (`run.json`) for the `sdf` nodes' digests, the variant's
//! `selection.json`, and the distance fields from the cache. `z_cells` is 4 (quick's).

use std::collections::BTreeMap;
use std::path::Path;

use wavedb::cache::Store;
use wavedb::field::Fields;
use wavedb::mesh::SliceStack;
use wavedb::mesh::stack::{crease, cubic_planes, linear_planes, warped_planes};
use wavedb::mesh::warp::WarpParams;
use wavedb::stages::Output;

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let (out, variant, cache) = (Path::new(&a[0]), &a[1], Path::new(&a[2]));
    let run: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("run.json")).expect("run.json")).unwrap();
    let digests: BTreeMap<String, String> = run["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|n| n["kind"] == "sdf")
        .map(|n| {
            (
                n["id"].as_str().unwrap().to_string(),
                n["digest"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let sel: serde_json::Value = serde_json::from_slice(
        &std::fs::read(out.join(variant).join("selection.json")).expect("selection.json"),
    )
    .unwrap();
    let store = Store::open(cache).expect("cache");
    let ids: Vec<String> = sel["member_ids"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    let fields: Vec<Fields> = ids
        .iter()
        .map(|id| {
            let d = &digests[&format!("sdf[{id}]")];
            match Output::decode(&store.read_blob(d).expect("blob")).unwrap() {
                Output::Sdf(f) => *f,
                _ => panic!("not an sdf"),
            }
        })
        .collect();
    let slices = sel["slices"].as_array().unwrap();
    let z: Vec<f64> = slices.iter().map(|s| s["z"].as_f64().unwrap()).collect();
    let times = &fields[0].times;
    let p = WarpParams::default();
    let mut sums = [0.0f64; 4];
    let mut n = 0usize;
    for (f, &t) in times.iter().enumerate() {
        let frames: Vec<&[f32]> = slices
            .iter()
            .map(|s| {
                let m = s["member"].as_u64().unwrap() as usize;
                let shift = s["shift"].as_f64().unwrap();
                fields[m].frame(wavedb::selection::member_time(times, t, shift))
            })
            .collect();
        let st = SliceStack::new(fields[0].grid, &z, frames, 4).unwrap();
        let c = [
            crease(&st, &linear_planes(&st)),
            crease(&st, &cubic_planes(&st)),
            crease(&st, &warped_planes(&st, &p, &wavedb::node::NoAux, false)),
            crease(&st, &warped_planes(&st, &p, &wavedb::node::NoAux, true)),
        ];
        if let [Some(l), Some(c), Some(w), Some(wc)] = c {
            sums[0] += l;
            sums[1] += c;
            sums[2] += w;
            sums[3] += wc;
            n += 1;
        }
        let _ = f;
    }
    println!(
        "{variant}: mean crease over {n} frames: linear {:.4}, cubic {:.4}, warp {:.4}, warp \
         cubic {:.4}",
        sums[0] / n as f64,
        sums[1] / n as f64,
        sums[2] / n as f64,
        sums[3] / n as f64
    );
}
