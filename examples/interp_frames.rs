//! Per-frame errors of the linear and warped blends of one triple of members, read from a
//! cache that holds the members' `sdf` outputs.
//!
//!     cargo run --release --example interp_frames -- <cache> <low> <mid> <high>
//!
//! `<low>` etc. are node ids such as `sdf[column_height=0.25]`. Prints one line per frame:
//! the time, the linear and warped blends' mean and 95th-percentile surface distances and
//! water-area errors, and the nearer outer member's mean and 95th-percentile distances (mm,
//! %).
//!
//! Where the cache holds nodes of those ids from several pipelines, `LIKE=<node>` picks the
//! ones on that node's grid; `key:<hex>` names a node by its key instead (from `wavedb plan
//! P --json`), since an entry keeps the id of the node that first stored it.
//!
//! With `SHIFTS=<k>` it tries the outer members shifted in time against each other by up to
//! k frames each way, and prints the shift that comes closest to the middle member in each
//! frame (an oracle: it looks at the answer), and the warped blend at fixed shifts of 1 and
//! 2 frames.
//!
//! With `ALIGN=<k>` it chooses the shift without looking at the middle member: the one that
//! brings the outer members' frames closest to each other, per frame and for the whole run.
//!
//! With `FRONT=1` it takes the outer members at the times their wave fronts stood where the
//! middle of the two fronts stands (until a front reaches the far wall), without looking at
//! the middle member.
//!
//! With `RESIDUAL=1` it prints, per frame, how closely the registration carries the low
//! member's field onto the high one's near the surfaces (cells), against no displacement.
//!
//! With `SVG=<file> FRAME=<k>` it writes instead the cross-section of frame k: the outer
//! members' surfaces, the middle member's, and the linear and warped blends of the outer two
//! at w = 1/2. With `TIME_SVG=<file>` it writes the 95th-percentile distance of both blends
//! and of the nearer member against time; with `INNER=<id>,<id>,…` as well, that of the
//! field warped through those members (between the outer two, not the middle one), as
//! `mesh` makes it with `through = "members"`. It prints each line's largest value.

use wavedb::cache::Store;
use wavedb::field::Fields;
use wavedb::render::{Chart, Series, Style};
use wavedb::stages::Output;

/// The `sdf` output of `node`; where several pipelines in the cache have a node of that id
/// (on other grids), the one on `like`'s grid.
fn load(store: &Store, node: &str, like: Option<&Fields>) -> Fields {
    store
        .entries()
        .into_iter()
        .filter(|e| match node.strip_prefix("key:") {
            Some(key) => e.key == key,
            None => e.node == node,
        })
        .filter_map(
            |e| match Output::decode(&store.read_blob(&e.digest)?).ok()? {
                Output::Sdf(f) => Some(*f),
                _ => None,
            },
        )
        .find(|f| like.is_none_or(|l| l.grid == f.grid && l.frames() == f.frames()))
        .unwrap_or_else(|| panic!("no sdf entry for {node} (on the first member's grid)"))
}

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let store = Store::open(std::path::Path::new(&a[0])).expect("cache");
    // LIKE=<node>: take the members on that node's grid.
    let like = std::env::var("LIKE").ok().map(|n| load(&store, &n, None));
    let mid = load(&store, &a[2], like.as_ref());
    let (lo, hi) = (
        load(&store, &a[1], Some(&mid)),
        load(&store, &a[3], Some(&mid)),
    );
    let far = 4.0 * mid.grid.cell;
    if let Ok(path) = std::env::var("TIME_SVG") {
        // INNER=<id>,<id>: members between the outer two (not the middle one), placed by the
        // values in their ids as `mesh` places them with `through = "members"`.
        let inner: Vec<(String, Fields)> = std::env::var("INNER")
            .ok()
            .into_iter()
            .flat_map(|v| v.split(',').map(str::to_string).collect::<Vec<_>>())
            .map(|id| {
                let f = load(&store, &id, Some(&mid));
                (id, f)
            })
            .collect();
        let names: Vec<String> = [&a[1], &a[3]]
            .into_iter()
            .chain(inner.iter().map(|(id, _)| id))
            .map(|id| wavedb::features::member_label(id).to_string())
            .collect();
        let placed: Vec<(f64, &Fields)> = match wavedb::mesh::through::positions(&names) {
            Some(p) => wavedb::mesh::through::between(&p, 0, 1)
                .into_iter()
                .map(|(t, i)| (t, &inner[i - 2].1))
                .collect(),
            None => panic!("INNER: the ids give no values to place the members by"),
        };
        assert_eq!(
            placed.len(),
            inner.len(),
            "INNER: a member is not between the outer two"
        );
        std::fs::write(&path, over_time(&lo, &mid, &hi, far, &a[1..4], &placed))
            .expect("writes the SVG");
        return;
    }
    if let (Ok(path), Ok(k)) = (std::env::var("SVG"), std::env::var("FRAME")) {
        let k: usize = k.parse().expect("FRAME is a frame index");
        std::fs::write(&path, section(&lo, &mid, &hi, k, &a[1..4])).expect("writes the SVG");
        return;
    }
    if let Ok(max) = std::env::var("SHIFTS") {
        shifted(
            &lo,
            &mid,
            &hi,
            far,
            max.parse().expect("SHIFTS is a frame count"),
        );
        return;
    }
    if std::env::var("FRONT").is_ok() {
        by_front(&lo, &mid, &hi, far);
        return;
    }
    if let Ok(max) = std::env::var("ALIGN") {
        aligned(
            &lo,
            &mid,
            &hi,
            far,
            max.parse().expect("ALIGN is a frame count"),
        );
        return;
    }
    if std::env::var("RESIDUAL").is_ok() {
        residual(&lo, &hi);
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
            "{:.3} lin {:.2} {:.2} {:+.1}% warp {:.2} {:.2} {:+.1}% near {:.2} {:.2}",
            mid.times[t],
            e.linear.mean * 1e3,
            e.linear.p95 * 1e3,
            e.linear.area_rel * 100.0,
            e.warp.mean * 1e3,
            e.warp.p95 * 1e3,
            e.warp.area_rel * 100.0,
            e.nearest.mean * 1e3,
            e.nearest.p95 * 1e3
        );
    }
}

/// For each frame t of `mid`: the outer members taken at t + δ and t − δ frames, |δ| up to
/// `max`, and the δ whose blends come closest (95th percentile) to `mid` at t: how much of
/// the error a shift in time between the outer members could remove. Prints t, the
/// unshifted linear and warped p95, and the best shift's δ and p95 of each (mm).
fn shifted(lo: &Fields, mid: &Fields, hi: &Fields, far: f64, max: i64) {
    let n = mid.frames() as i64;
    for t in 0..n {
        let at = |d: i64| {
            let (a, b) = (t + d, t - d);
            (a >= 0 && a < n && b >= 0 && b < n).then(|| {
                wavedb::study::interp::frame_errors(
                    &mid.grid,
                    lo.frame(a as usize),
                    mid.frame(t as usize),
                    hi.frame(b as usize),
                    far,
                )
            })
        };
        let all: Vec<(i64, _)> = (-max..=max).filter_map(|d| at(d).map(|e| (d, e))).collect();
        let zero = &all.iter().find(|(d, _)| *d == 0).expect("no shift").1;
        let best_lin = all
            .iter()
            .min_by(|x, y| x.1.linear.p95.total_cmp(&y.1.linear.p95))
            .unwrap();
        let best_warp = all
            .iter()
            .min_by(|x, y| x.1.warp.p95.total_cmp(&y.1.warp.p95))
            .unwrap();
        let fixed = |d: i64| {
            all.iter()
                .find(|(x, _)| *x == d)
                .map_or(f64::NAN, |(_, e)| e.warp.p95 * 1e3)
        };
        println!(
            "{:.3} lin {:.2} warp {:.2} best-lin {} {:.2} best-warp {} {:.2} warp-at-1 {:.2} warp-at-2 {:.2}",
            mid.times[t as usize],
            zero.linear.p95 * 1e3,
            zero.warp.p95 * 1e3,
            best_lin.0,
            best_lin.1.linear.p95 * 1e3,
            best_warp.0,
            best_warp.1.warp.p95 * 1e3,
            fixed(1),
            fixed(2)
        );
    }
}

/// Sums of a row of 95th percentiles (m) per phase, before and after 0.3 s, for their
/// means in mm.
struct Phases<const N: usize> {
    sums: [[f64; N]; 2],
    counts: [usize; 2],
}

impl<const N: usize> Phases<N> {
    fn new() -> Self {
        Phases {
            sums: [[0.0; N]; 2],
            counts: [0; 2],
        }
    }

    fn add(&mut self, time: f64, row: [f64; N]) {
        let ph = (time >= 0.3) as usize;
        for (s, v) in self.sums[ph].iter_mut().zip(row) {
            *s += v * 1e3;
        }
        self.counts[ph] += 1;
    }

    /// The phases' names and their means (mm), formatted.
    fn means(&self) -> [(&'static str, Vec<String>); 2] {
        let m = |ph: usize| -> Vec<String> {
            self.sums[ph]
                .iter()
                .map(|s| format!("{:.2}", s / self.counts[ph] as f64))
                .collect()
        };
        [("before", m(0)), ("after", m(1))]
    }
}

/// Like [`shifted`], but the shift is chosen without the middle member: per frame, the δ
/// within ±`max` whose outer frames t + δ and t − δ lie closest to each other (mean surface
/// distance), and one δ for the whole run chosen so from the frames after 0.3 s. Prints the
/// mean 95th percentiles before and after 0.3 s: unshifted, per-frame δ, whole-run δ.
fn aligned(lo: &Fields, mid: &Fields, hi: &Fields, far: f64, max: i64) {
    let n = mid.frames() as i64;
    let g = &mid.grid;
    let ok = |t: i64, d: i64| t + d >= 0 && t + d < n && t - d >= 0 && t - d < n;
    let score = |t: i64, d: i64| {
        wavedb::study::interp::compare_frame(
            g,
            lo.frame((t + d) as usize),
            hi.frame((t - d) as usize),
            far,
        )
        .mean
    };
    let mut total = vec![(0.0, 0usize); (2 * max + 1) as usize];
    let mut per = Vec::new();
    for t in 0..n {
        let mut best = (0, f64::INFINITY);
        for d in (-max..=max).filter(|&d| ok(t, d)) {
            let s = score(t, d);
            if s < best.1 || (s == best.1 && d == 0) {
                best = (d, s);
            }
            if mid.times[t as usize] >= 0.3 {
                // Means over the frames where the shift fits, not sums: a large shift fits
                // fewer frames.
                total[(d + max) as usize].0 += s;
                total[(d + max) as usize].1 += 1;
            }
        }
        per.push(best.0);
    }
    let mean = |d: i64| {
        let (s, c) = total[(d + max) as usize];
        if c == 0 { f64::INFINITY } else { s / c as f64 }
    };
    let whole = (-max..=max)
        .min_by(|a, b| mean(*a).total_cmp(&mean(*b)))
        .unwrap();
    let err = |t: i64, d: i64| {
        let d = if ok(t, d) { d } else { 0 };
        wavedb::study::interp::frame_errors(
            g,
            lo.frame((t + d) as usize),
            mid.frame(t as usize),
            hi.frame((t - d) as usize),
            far,
        )
    };
    let mut phases = Phases::<6>::new();
    for t in 0..n {
        let (e0, e1, e2) = (err(t, 0), err(t, per[t as usize]), err(t, whole));
        let row = [
            e0.linear.p95,
            e0.warp.p95,
            e1.linear.p95,
            e1.warp.p95,
            e2.linear.p95,
            e2.warp.p95,
        ];
        phases.add(mid.times[t as usize], row);
        println!(
            "{:.3} d {} {:.2} {:.2} {:.2} {:.2}",
            mid.times[t as usize],
            per[t as usize],
            row[0] * 1e3,
            row[1] * 1e3,
            row[3] * 1e3,
            row[5] * 1e3
        );
    }
    for (name, m) in phases.means() {
        println!(
            "{name}: none lin {} warp {} | per-frame lin {} warp {} | whole-run (d = {whole}) lin {} warp {}",
            m[0], m[1], m[2], m[3], m[4], m[5]
        );
    }
}

/// The front of the wave at each frame: the largest x whose surface stands 30 mm above the
/// still water (the lowest surface height at t = 0), running maximum.
fn fronts(f: &Fields) -> Vec<f64> {
    let g = &f.grid;
    let h0 = wavedb::field::height::column_heights(g, f.frame(0), 0.0);
    let still = h0.iter().fold(f32::INFINITY, |m, &v| m.min(v)) as f64;
    let mut run = f64::NEG_INFINITY;
    (0..f.frames())
        .map(|t| {
            let h = wavedb::field::height::column_heights(g, f.frame(t), 0.0);
            let x = (0..g.nx)
                .filter(|&i| h[i] as f64 > still + 0.03)
                .map(|i| g.x(i))
                .fold(f64::NEG_INFINITY, f64::max);
            run = run.max(x);
            run
        })
        .collect()
}

/// The time (in frames, fractional) at which the running front `x` first reaches `target`,
/// or None past its end.
fn time_at(x: &[f64], target: f64) -> Option<f64> {
    if target <= x[0] {
        return Some(0.0);
    }
    (1..x.len()).find(|&k| x[k] >= target).map(|k| {
        let (a, b) = (x[k - 1], x[k]);
        (k - 1) as f64 + if b > a { (target - a) / (b - a) } else { 1.0 }
    })
}

/// The outer members taken at the times their fronts stood where the middle of their two
/// fronts stands now: a registration in time that does not look at the middle member. Once
/// either front has reached the far wall the middle of the two is no longer the middle
/// member's front, and no shift is made.
/// Prints per frame the frames taken and the warped blend's 95th percentile unshifted and
/// shifted, then the means before and after 0.3 s.
fn by_front(lo: &Fields, mid: &Fields, hi: &Fields, far: f64) {
    let (xl, xh) = (fronts(lo), fronts(hi));
    let n = mid.frames();
    let wall = mid.grid.x(mid.grid.nx - 1) - 2.0 * mid.grid.cell;
    let mut phases = Phases::<4>::new();
    for t in 0..n {
        let xm = 0.5 * (xl[t] + xh[t]);
        let at = |x: &[f64]| time_at(x, xm).map_or(t, |k| (k.round() as usize).min(n - 1));
        let (kl, kh) = if xl[t].max(xh[t]) < wall {
            (at(&xl), at(&xh))
        } else {
            (t, t)
        };
        let e = |a: usize, b: usize| {
            wavedb::study::interp::frame_errors(
                &mid.grid,
                lo.frame(a),
                mid.frame(t),
                hi.frame(b),
                far,
            )
        };
        let (e0, e1) = (e(t, t), e(kl, kh));
        let row = [e0.linear.p95, e0.warp.p95, e1.linear.p95, e1.warp.p95];
        phases.add(mid.times[t], row);
        println!(
            "{:.3} fronts {:.3} {:.3} frames {kl} {kh} warp {:.2} shifted {:.2}",
            mid.times[t],
            xl[t],
            xh[t],
            row[1] * 1e3,
            row[3] * 1e3
        );
    }
    for (name, m) in phases.means() {
        println!(
            "{name}: unshifted lin {} warp {} | shifted lin {} warp {}",
            m[0], m[1], m[2], m[3]
        );
    }
}

/// How well the registration fits the outer members to each other: per frame, the mean of
/// |φ_lo(p − u/2) − φ_hi(p + u/2)| (cells) over the samples within two cells of either
/// surface, against the same with u = 0. Prints t, the fitted and unfitted means.
fn residual(lo: &Fields, hi: &Fields) {
    let g = &lo.grid;
    let p = wavedb::mesh::warp::WarpParams::default();
    let inv = 1.0 / g.cell;
    let at = |phi: &[f32], x: f64, y: f64| wavedb::mesh::warp::sample(g, phi, x, y) * inv;
    for t in 0..lo.frames() {
        let (a, b) = (lo.frame(t), hi.frame(t));
        let f = wavedb::mesh::warp::register(g, a, b, &p);
        let (mut fit, mut raw, mut n) = (0.0, 0.0, 0usize);
        for j in 0..g.ny {
            for i in 0..g.nx {
                let k = j * g.nx + i;
                if (a[k].abs().min(b[k].abs()) as f64) * inv > 2.0 {
                    continue;
                }
                let (hu, hv) = (0.5 * f.u[k] as f64, 0.5 * f.v[k] as f64);
                let (x, y) = (i as f64, j as f64);
                fit += (at(b, x + hu, y + hv) - at(a, x - hu, y - hv)).abs();
                raw += ((b[k] - a[k]) as f64).abs() * inv;
                n += 1;
            }
        }
        println!(
            "{:.3} fitted {:.4} unfitted {:.4}",
            lo.times[t],
            fit / n.max(1) as f64,
            raw / n.max(1) as f64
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

fn over_time(
    lo: &Fields,
    mid: &Fields,
    hi: &Fields,
    far: f64,
    names: &[String],
    inner: &[(f64, &Fields)],
) -> Vec<u8> {
    let e: Vec<_> = (0..mid.frames())
        .map(|t| {
            let f = wavedb::study::interp::frame_errors(
                &mid.grid,
                lo.frame(t),
                mid.frame(t),
                hi.frame(t),
                far,
            );
            let at: Vec<(f64, &[f32])> = inner.iter().map(|(w, f)| (*w, f.frame(t))).collect();
            let through = wavedb::study::interp::through_half(
                &mid.grid,
                lo.frame(t),
                hi.frame(t),
                &at,
                wavedb::mesh::Blend::Warp,
            );
            let th = wavedb::study::interp::compare_frame(&mid.grid, &through, mid.frame(t), far);
            (mid.times[t], f, th.p95)
        })
        .collect();
    let series =
        |name: &str, color, pick: &dyn Fn(&wavedb::study::interp::TripleFrame) -> f64| Series {
            name: name.into(),
            color,
            points: e.iter().map(|(t, f, _)| (*t, 1e3 * pick(f))).collect(),
            style: Style::LineMarkers,
        };
    let mut lines = vec![
        series("the nearer outer member", [150, 150, 150], &|f| {
            f.nearest.p95
        }),
        series("linear blend", [31, 119, 180], &|f| f.linear.p95),
        series("warped blend", [214, 39, 40], &|f| f.warp.p95),
    ];
    if !inner.is_empty() {
        lines.push(Series {
            name: format!("through {} members between, warped", inner.len()),
            color: [44, 160, 44],
            points: e.iter().map(|(t, _, p)| (*t, 1e3 * p)).collect(),
            style: Style::LineMarkers,
        });
    }
    for l in &lines {
        let (t, max) =
            l.points.iter().fold(
                (0.0, f64::NEG_INFINITY),
                |m, p| if p.1 > m.1 { *p } else { m },
            );
        println!("{}: largest {max:.1} mm at t = {t:.3} s", l.name);
    }
    svg(
        format!(
            "{} and {} blended half way, against {}",
            names[0], names[2], names[1]
        ),
        "time (s)",
        "95th-percentile surface distance (mm)",
        lines,
    )
}
