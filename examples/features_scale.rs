//! How `features` (eqs. 4–5) grows with the database: wall time and peak memory of
//! `build_database` for N synthetic members on quick's grid (107 × 40 cells, 49 frames).
//!
//!     cargo run --release --example features_scale -- 100 300 1000
//!
//! Prints one line per N: seconds (the median of 3 runs below 1000 members, one run from
//! 1000), seconds per member pair, and the process's peak resident memory so far. The
//! members are a travelling bump of a height that grows with the member's index, with air
//! above it, as the breaking wave's fields are.

use std::time::Instant;

use wavedb::features::build_database;
use wavedb::field::Fields;
use wavedb::field::grid::{GridParams, tank_grid};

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

fn main() {
    let sizes: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let sizes = if sizes.is_empty() {
        vec![100, 300, 1000]
    } else {
        sizes
    };
    println!("members  seconds  µs per pair  peak MB");
    for n in sizes {
        let members: Vec<Fields> = (0..n).map(|k| member(k, n)).collect();
        let named: Vec<(String, &Fields)> = members
            .iter()
            .enumerate()
            .map(|(k, f)| (format!("m{k}"), f))
            .collect();
        let runs = if n < 1000 { 3 } else { 1 };
        let mut times: Vec<f64> = (0..runs)
            .map(|_| {
                let start = Instant::now();
                let db = build_database(&named, 0.5).expect("a database");
                std::hint::black_box(&db);
                start.elapsed().as_secs_f64()
            })
            .collect();
        times.sort_by(f64::total_cmp);
        let t = times[times.len() / 2];
        let pairs = (n * (n - 1) / 2).max(1) as f64;
        println!(
            "{n:7}  {t:7.2}  {:11.2}  {:7.0}",
            t / pairs * 1e6,
            peak_mb().unwrap_or(f64::NAN)
        );
    }
}
