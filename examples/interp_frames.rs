//! Per-frame errors of the linear and warped blends of one triple of members, read from a
//! cache that holds the members' `sdf` outputs.
//!
//!     cargo run --release --example interp_frames -- <cache> <low> <mid> <high>
//!
//! `<low>` etc. are node ids such as `sdf[column_height=0.25]`. Prints one line per frame:
//! the time, the linear and warped blends' mean and 95th-percentile surface distances and
//! water-area errors, and the nearer outer member's mean distance (mm, %).
//!
//! With `SVG=<file> FRAME=<k>` it writes instead the cross-section of frame k: the outer
//! members' surfaces, the middle member's, and the linear and warped blends of the outer two
//! at w = 1/2. With `TIME_SVG=<file>` it writes the 95th-percentile distance of both blends
//! and of the nearer member against time.

use wavedb::cache::Store;
use wavedb::field::Fields;
use wavedb::render::{Chart, Series, Style};
use wavedb::stages::Output;

fn load(store: &Store, node: &str) -> Fields {
    let e = store
        .entries()
        .into_iter()
        .find(|e| e.node == node)
        .unwrap_or_else(|| panic!("no entry for {node}"));
    let raw = store.read_blob(&e.digest).expect("blob");
    match Output::decode(&raw).expect("decodes") {
        Output::Sdf(f) => *f,
        _ => panic!("{node} is not an sdf node"),
    }
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let store = Store::open(std::path::Path::new(&a[0])).expect("cache");
    let (lo, mid, hi) = (
        load(&store, &a[1]),
        load(&store, &a[2]),
        load(&store, &a[3]),
    );
    let far = 4.0 * mid.grid.cell;
    if let Ok(path) = std::env::var("TIME_SVG") {
        std::fs::write(&path, over_time(&lo, &mid, &hi, far, &a[1..4])).expect("writes the SVG");
        return;
    }
    if let (Ok(path), Ok(k)) = (std::env::var("SVG"), std::env::var("FRAME")) {
        let k: usize = k.parse().expect("FRAME is a frame index");
        std::fs::write(&path, section(&lo, &mid, &hi, k, &a[1..4])).expect("writes the SVG");
        return;
    }
    if std::env::var("TIME").is_ok() {
        time_register(&lo, &hi);
        return;
    }
    for t in 0..mid.frames() {
        let e = wavedb::study::interp::frame_errors(
            &mid.grid,
            lo.frame(t),
            mid.frame(t),
            hi.frame(t),
            far,
        );
        println!(
            "{:.3} lin {:.2} {:.2} {:+.1}% warp {:.2} {:.2} {:+.1}% near {:.2}",
            mid.times[t],
            e.linear.mean * 1e3,
            e.linear.p95 * 1e3,
            e.linear.area_rel * 100.0,
            e.warp.mean * 1e3,
            e.warp.p95 * 1e3,
            e.warp.area_rel * 100.0,
            e.nearest.mean * 1e3
        );
    }
}

#[allow(dead_code)]
fn time_register(lo: &Fields, hi: &Fields) {
    let t0 = std::time::Instant::now();
    let p = wavedb::mesh::warp::WarpParams::default();
    for t in 0..lo.frames() {
        std::hint::black_box(wavedb::mesh::warp::register(
            &lo.grid,
            lo.frame(t),
            hi.frame(t),
            &p,
        ));
    }
    eprintln!(
        "register: {:.3} ms per frame",
        t0.elapsed().as_secs_f64() * 1e3 / lo.frames() as f64
    );
}

/// The zero contour of `phi` as a polyline series with a break (NaN) after each segment.
fn contour(grid: &wavedb::field::Grid2, phi: &[f32], name: &str, color: [u8; 3]) -> Series {
    let mut points = Vec::new();
    for s in wavedb::field::sdf::contour_segments(grid, phi, 0.0) {
        points.push((s[0][0], s[0][1]));
        points.push((s[1][0], s[1][1]));
        points.push((f64::NAN, f64::NAN));
    }
    Series {
        name: name.into(),
        color,
        points,
        style: Style::Line,
    }
}

fn section(lo: &Fields, mid: &Fields, hi: &Fields, k: usize, names: &[String]) -> Vec<u8> {
    let g = &mid.grid;
    let linear = wavedb::study::interp::blend(lo.frame(k), hi.frame(k), 0.5);
    let warped = wavedb::study::interp::warped(g, lo.frame(k), hi.frame(k), 0.5);
    svg(
        format!("t = {:.3} s: surfaces across the tank", mid.times[k]),
        "x along the tank (m)",
        "y up (m)",
        vec![
            contour(g, lo.frame(k), &names[0], [170, 170, 170]),
            contour(g, hi.frame(k), &names[2], [120, 120, 120]),
            contour(
                g,
                mid.frame(k),
                &format!("{} (the truth)", names[1]),
                [0, 0, 0],
            ),
            contour(g, &linear, "linear blend, w = 1/2", [31, 119, 180]),
            contour(g, &warped, "warped blend, w = 1/2", [214, 39, 40]),
        ],
    )
}

/// A 960 × 480 line chart as SVG bytes.
fn svg(title: String, x_label: &str, y_label: &str, series: Vec<Series>) -> Vec<u8> {
    let chart = Chart {
        title,
        x_label: x_label.into(),
        y_label: y_label.into(),
        series,
        width: 960,
        height: 480,
        ..Chart::default()
    };
    wavedb::render::plot::line_chart_svg(&chart)
        .finish()
        .into_bytes()
}

fn over_time(lo: &Fields, mid: &Fields, hi: &Fields, far: f64, names: &[String]) -> Vec<u8> {
    let e: Vec<_> = (0..mid.frames())
        .map(|t| {
            let f = wavedb::study::interp::frame_errors(
                &mid.grid,
                lo.frame(t),
                mid.frame(t),
                hi.frame(t),
                far,
            );
            (mid.times[t], f)
        })
        .collect();
    let series =
        |name: &str, color, pick: &dyn Fn(&wavedb::study::interp::TripleFrame) -> f64| Series {
            name: name.into(),
            color,
            points: e.iter().map(|(t, f)| (*t, 1e3 * pick(f))).collect(),
            style: Style::LineMarkers,
        };
    svg(
        format!(
            "{} and {} blended half way, against {}",
            names[0], names[2], names[1]
        ),
        "time (s)",
        "95th-percentile surface distance (mm)",
        vec![
            series("the nearer outer member", [150, 150, 150], &|f| {
                f.nearest.p95
            }),
            series("linear blend", [31, 119, 180], &|f| f.linear.p95),
            series("warped blend", [214, 39, 40], &|f| f.warp.p95),
        ],
    )
}
