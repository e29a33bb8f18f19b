//! The editor's latencies at the paper's scale (`pipelines/paper.toml`: 15 members, 10 slices,
//! 121 frames), as a user feels them:
//!
//! - the server's time for one edit: `POST /api/select` of a target never drawn before (the
//!   engine computes and stores the node) plus `GET /api/mesh` of one frame, and the same for
//!   a target drawn before (a cache hit);
//! - in headless Chromium (when `chromedriver` is installed): from the end of a drag to the new
//!   3D frame drawn (`gl.finish()` included), and switching to a frame already fetched.
//!
//! ```text
//! cargo bench --bench editor                # uses ./cache; computes the database once if missing
//! WAVEDB_BENCH_CACHE=/tmp/c cargo bench --bench editor
//! WAVEDB_BENCH_SET='stages.mesh.interpolation="warp"' cargo bench --bench editor
//! WAVEDB_BENCH_PIPELINE=pipelines/scale.toml cargo bench --bench editor
//! ```
//!
//! `WAVEDB_BENCH_SET` passes one `--set` to the editor; `WAVEDB_BENCH_PIPELINE` edits another
//! pipeline (`pipelines/scale.toml`: 1000 members); `WAVEDB_BENCH_BIN` runs another build of
//! the `wavedb` binary, for comparing two builds in turn.
//!
//! Each new edit adds one small selection (about 2 KB) to the cache.

#[path = "../tests/common/mod.rs"]
mod common;

use std::process::Command;
use std::time::{Duration, Instant};

use common::http::Editor;
use common::webdriver::Browser;
use serde_json::json;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// `dur=` of a `Server-Timing` header.
fn server_ms(v: Option<&str>) -> f64 {
    v.and_then(|v| v.split("dur=").nth(1))
        .and_then(|d| d.parse().ok())
        .unwrap_or(f64::NAN)
}

/// Times of a series of edits, milliseconds, and the mesh answers' sizes.
#[derive(Default)]
struct Samples {
    select: Vec<f64>,
    mesh: Vec<f64>,
    both: Vec<f64>,
    select_server: Vec<f64>,
    mesh_server: Vec<f64>,
    bytes: Vec<f64>,
}

fn row(what: &str, v: &mut [f64]) {
    println!(
        "{what:<58} {:>8.2} {:>8.2} {:>8.2}   (n = {})",
        median(v),
        quantile(v, 0.1),
        quantile(v, 0.9),
        v.len()
    );
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        println!("editor: benchmark");
        return;
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let cache = std::env::var("WAVEDB_BENCH_CACHE").unwrap_or_else(|_| "cache".into());
    let pipeline =
        std::env::var("WAVEDB_BENCH_PIPELINE").unwrap_or_else(|_| "pipelines/paper.toml".into());
    // WAVEDB_BENCH_BIN: another build of wavedb, to compare two builds run in turn.
    let bin =
        std::env::var("WAVEDB_BENCH_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_wavedb").into());
    let mut cmd = Command::new(bin);
    cmd.args(["edit", &pipeline, "--no-open", "--cache-dir", &cache])
        .current_dir(root)
        .env_remove("WAVEDB_LOG");
    if let Ok(set) = std::env::var("WAVEDB_BENCH_SET") {
        cmd.args(["--set", &set]);
    }
    eprintln!("starting the editor on {pipeline} (computes the database once if {cache} lacks it)");
    let start = Instant::now();
    let ed = Editor::spawn(cmd);
    eprintln!("ready in {:.1} s", start.elapsed().as_secs_f64());
    let state = ed.get("/api/state").json();
    let frames = state["frames"].as_array().unwrap().len();
    let mid = state["frames"][frames / 2].as_u64().unwrap();
    println!(
        "{} members, {} slices, {frames} frames; times in ms: median, 10th and 90th percentile",
        state["members"].as_array().unwrap().len(),
        state["params"]["slices"]
    );

    // A target no run has drawn: a bump whose peak differs by a few nanometres each time.
    let salt = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as f64
        % 1e6;
    let target = |k: usize| {
        json!({"preset": "bump", "base": 0.12, "peak": 0.24 + (salt + k as f64) * 1e-12,
               "center": 0.3 + 0.02 * (k % 20) as f64, "width": 1.0})
    };
    let n = 40;
    let mut seq = state["seq"].as_u64().unwrap();
    // One edit: a new selection, then one frame of it meshed; its cache status and mesh size.
    let mut edit = |k: usize, t: &mut Samples| {
        seq += 1;
        let t0 = Instant::now();
        let r = ed.post(
            "/api/select",
            &json!({"seq": seq, "target": target(k)}).to_string(),
        );
        assert_eq!(r.status, 200, "{}", r.error());
        t.select.push(ms(t0));
        let d = r.header("X-Wavedb-Digest").unwrap().to_string();
        let t1 = Instant::now();
        let m = ed.get(&format!("/api/mesh?frame={mid}&digest={d}&seq={seq}"));
        assert_eq!(m.status, 200);
        t.mesh.push(ms(t1));
        t.both.push(ms(t0));
        t.select_server.push(server_ms(r.header("Server-Timing")));
        t.mesh_server.push(server_ms(m.header("Server-Timing")));
        t.bytes.push(m.body.len() as f64);
        r.header("X-Wavedb-Cache").unwrap().to_string()
    };
    let mut new = Samples::default();
    for k in 0..n {
        assert_eq!(edit(k, &mut new), "ran", "a new target is computed");
    }
    println!("\nserver, a new target (select computed and stored):");
    row("  select, as the server times it", &mut new.select_server);
    row(
        "  one frame meshed, as the server times it",
        &mut new.mesh_server,
    );
    row("  select, request to answer", &mut new.select);
    row("  one frame meshed, request to answer", &mut new.mesh);
    row("  one edit: select plus one meshed frame", &mut new.both);
    println!(
        "  mesh answer: {:.0} KB (page layout), median",
        median(&mut new.bytes) / 1e3
    );
    let mut again = Samples::default();
    for k in 0..n {
        assert_eq!(
            edit(k, &mut again),
            "hit",
            "a target drawn before is read from the cache"
        );
    }
    println!("server, a target drawn before (select read from the cache):");
    row("  select, as the server times it", &mut again.select_server);
    row("  one edit: select plus one meshed frame", &mut again.both);

    if !std::path::Path::new(&common::webdriver::driver_path()).exists() {
        println!(
            "\nbrowser: skipped ({} is not installed)",
            common::webdriver::driver_path()
        );
        return;
    }
    let b = Browser::start(1400, 900);
    b.open(&format!("http://{}/?token={}", ed.addr, ed.token));
    b.wait_for(
        "return window.wavedbTest && window.wavedbTest.ready",
        "the page",
        Duration::from_secs(120),
    );
    // Mesh the middle frame first, so each drag shows that frame.
    b.set_range("#time", frames / 2);
    b.wait_for(
        &format!("return window.wavedbTest.drawn.meshFrame === {mid}"),
        "the middle frame",
        Duration::from_secs(60),
    );
    let drags = 15;
    for k in 0..drags {
        let handles = b.eval("return window.wavedbTest.handles()", json!([]));
        let h = &handles.as_array().unwrap()[4 + k % 3];
        let (x, y) = (h["x"].as_f64().unwrap(), h["y"].as_f64().unwrap());
        let dy = if k % 2 == 0 {
            -25.0 - k as f64
        } else {
            25.0 + k as f64
        };
        b.drag((x, y), (x, y + dy), 6);
        b.wait_for(
            &format!("return window.wavedbTest.latencies.length > {k}"),
            "the drag's frame",
            Duration::from_secs(60),
        );
    }
    let lat = b.eval("return window.wavedbTest.latencies", json!([]));
    let lat = lat.as_array().unwrap();
    let pick = |f: &dyn Fn(&serde_json::Value) -> f64| -> Vec<f64> { lat.iter().map(f).collect() };
    let mut to_sel =
        pick(&|l| l["selectionDrawn"].as_f64().unwrap() - l["dragEnd"].as_f64().unwrap());
    let mut to_mesh = pick(&|l| l["meshDrawn"].as_f64().unwrap() - l["dragEnd"].as_f64().unwrap());
    println!("\nbrowser (headless Chromium, software WebGL), from the end of a drag:");
    row("  selection plot drawn", &mut to_sel);
    row("  new 3D frame drawn (gl.finish)", &mut to_mesh);
    // Fetch 12 frames, then switch among them: each switch is to a frame already fetched.
    let shown: Vec<usize> = (0..12).map(|i| i * (frames - 1) / 11).collect();
    for &k in &shown {
        b.set_range("#time", k);
        b.wait_for(
            &format!(
                "return window.wavedbTest.drawn.meshFrame === {}",
                state["frames"][k]
            ),
            "a frame",
            Duration::from_secs(60),
        );
    }
    let before = b
        .eval("return window.wavedbTest.frameSwitches.length", json!([]))
        .as_u64()
        .unwrap() as usize;
    for round in 0..3 {
        for &k in shown.iter().rev().skip(round) {
            b.set_range("#time", k);
        }
    }
    let sw = b.eval("return window.wavedbTest.frameSwitches", json!([]));
    let mut sw: Vec<f64> = sw.as_array().unwrap()[before..]
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    row(
        "  switch to a frame already fetched (input to gl.finish)",
        &mut sw,
    );
    let stem = std::path::Path::new(&pipeline)
        .file_stem()
        .map_or_else(|| "pipeline".into(), |s| s.to_string_lossy().into_owned());
    let shot = format!("target/editor-{stem}.png");
    std::fs::write(root.join(&shot), b.screenshot()).unwrap();
    println!("(a screenshot of the page is in {shot})");
}
