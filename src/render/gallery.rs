//! A gallery of example pictures for looking at by eye (an ignored test writing PNGs and SVGs).
//!
//! Run with `WAVEDB_GALLERY=/tmp/wavedb-gallery cargo test --lib render::gallery -- --ignored`;
//! it writes one PNG per kernel into that folder, and each chart also as SVG. Only this test
//! touches the file system.

use super::shade::testmesh::{sphere, torus, wave};
use super::*;
use crate::field::Grid2;

fn save(dir: &std::path::Path, name: &str, img: &Image) {
    std::fs::write(dir.join(name), img.to_png()).unwrap();
}

fn save_svg(dir: &std::path::Path, name: &str, svg: Svg) {
    std::fs::write(dir.join(name), svg.finish()).unwrap();
}

/// The paper's Fig. 7 left: target heights (red line) against the chosen members' heights
/// (blue markers) at the slices, with the cross-section plane (green).
fn fig7_chart(alpha: f64) -> Chart {
    let target: Vec<(f64, f64)> = (0..=100)
        .map(|i| {
            let z = 2.0 * i as f64 / 100.0;
            (z, 0.3 + 0.15 * (std::f64::consts::PI * z).sin())
        })
        .collect();
    let chosen: Vec<(f64, f64)> = (0..10)
        .map(|k| {
            let z = 2.0 * (k as f64 + 0.5) / 10.0;
            let err = (1.0 - alpha) * 0.08 * ((k * 7 % 5) as f64 - 2.0) / 2.0;
            (z, 0.3 + 0.15 * (std::f64::consts::PI * z).sin() + err)
        })
        .collect();
    Chart {
        title: format!("Heights at the plane, α = {alpha:.1}"),
        x_label: "z [m]".into(),
        y_label: "h [m]".into(),
        series: vec![
            Series {
                name: "target".into(),
                color: [220, 40, 40],
                points: target,
                style: Style::Line,
            },
            Series {
                name: "chosen members".into(),
                color: [40, 80, 220],
                points: chosen,
                style: Style::Markers,
            },
        ],
        x_range: Some((0.0, 2.0)),
        y_range: None,
        vlines: vec![(0.3, [30, 170, 60])],
        log_x: false,
        log_y: false,
        width: 640,
        height: 400,
    }
}

#[test]
#[ignore = "writes PNGs for looking at; set WAVEDB_GALLERY"]
fn gallery() {
    let dir = std::path::PathBuf::from(
        std::env::var("WAVEDB_GALLERY").unwrap_or_else(|_| "/tmp/wavedb-gallery".into()),
    );
    std::fs::create_dir_all(&dir).unwrap();

    save(&dir, "chart_fig7.png", &line_chart(&fig7_chart(0.7)));
    save_svg(&dir, "chart_fig7.svg", line_chart_svg(&fig7_chart(0.7)));

    let conv: Vec<(f64, f64)> = (1..=60)
        .map(|i| {
            (
                i as f64,
                10f64.powf(-0.1 * i as f64) * (1.0 + 0.3 * (i as f64).sin()),
            )
        })
        .collect();
    let log = Chart {
        title: "Residual".into(),
        x_label: "iteration".into(),
        y_label: "relative residual".into(),
        series: vec![Series {
            name: "CG".into(),
            color: [120, 40, 160],
            points: conv,
            style: Style::LineMarkers,
        }],
        log_y: true,
        ..Chart::default()
    };
    save(&dir, "chart_log.png", &line_chart(&log));
    save_svg(&dir, "chart_log.svg", line_chart_svg(&log));
    save(&dir, "chart_empty.png", &line_chart(&Chart::default()));

    let n = 15;
    let m: Vec<f64> = (0..n * n)
        .map(|k| {
            let (i, j) = ((k / n) as f64, (k % n) as f64);
            (-(i - j).powi(2) / 18.0).exp() * (0.8 + 0.2 * ((i * j) * 0.3).cos())
        })
        .collect();
    let labels: Vec<String> = (0..n).map(|i| format!("m{i}")).collect();
    save(
        &dir,
        "heatmap.png",
        &heatmap(&m, n, n, "Similarity S_h(n, m)", &labels, &labels),
    );
    save_svg(
        &dir,
        "heatmap.svg",
        heatmap_svg(&m, n, n, "Similarity S_h(n, m)", &labels, &labels),
    );
    let long: Vec<String> = (0..6).map(|i| format!("member {i}")).collect();
    let m6: Vec<f64> = (0..36).map(|k| ((k * 7) % 11) as f64 * 120.0).collect();
    save(
        &dir,
        "heatmap_long_labels.png",
        &heatmap(&m6, 6, 6, "Cost", &long, &long),
    );
    save_svg(
        &dir,
        "heatmap_long_labels.svg",
        heatmap_svg(&m6, 6, 6, "Cost", &long, &long),
    );

    // Dam break at rest: a 1 m × 2 m block in a 4 m × 2.5 m tank, 2 cm spacing, coloured by
    // hydrostatic pressure.
    let d = 0.02f32;
    let mut pts = Vec::new();
    for j in 0..100 {
        for i in 0..50 {
            let (x, y) = ((i as f32 + 0.5) * d, (j as f32 + 0.5) * d);
            pts.push((x, y, 1000.0 * 9.81 * (2.0 - y)));
        }
    }
    let mut walls = Vec::new();
    for layer in 0..3 {
        let o = -(layer as f32 + 0.5) * d;
        for i in -3..203 {
            walls.push(((i as f32 + 0.5) * d, o));
        }
        for j in 0..125 {
            walls.push((o, (j as f32 + 0.5) * d));
            walls.push((4.0 - o, (j as f32 + 0.5) * d));
        }
    }
    let img = particles(
        &pts,
        (0.0, 2e4),
        ([-0.1, -0.1], [4.1, 2.5]),
        &walls,
        "Dam break, t = 0 s, pressure [Pa]",
        900,
    );
    save(&dir, "particles.png", &img);

    // A wave field: density-like (0..1) and its signed distance.
    let grid = Grid2 {
        origin: [0.0, 0.0],
        cell: 0.02,
        nx: 200,
        ny: 75,
    };
    let surface = |x: f64| 0.5 + 0.3 * (-((x - 2.5) / 0.4).powi(2)).exp();
    let sdf: Vec<f32> = (0..grid.len())
        .map(|k| (surface(grid.x(k % grid.nx)) - grid.y(k / grid.nx)) as f32)
        .collect();
    let dens: Vec<f32> = sdf
        .iter()
        .map(|&s| (s * 20.0).clamp(-1.0, 1.0) * 0.5 + 0.5)
        .collect();
    save(
        &dir,
        "field_density.png",
        &field(&grid, &dens, (0.0, 1.0), "Density, frame 40", false),
    );
    save(
        &dir,
        "field_sdf.png",
        &field(
            &grid,
            &sdf,
            (-0.5, 0.5),
            "Signed distance [m], frame 40",
            true,
        ),
    );

    let cam = Camera {
        eye: [0.0, 1.2, 4.0],
        target: [0.0; 3],
        up: [0.0, 1.0, 0.0],
        fov_deg: 40.0,
        width: 480,
        height: 360,
    };
    save(
        &dir,
        "sphere.png",
        &shade_mesh(&sphere([0.0; 3], 1.0, 48, 96), &cam, None, "sphere"),
    );

    let t = torus(1.0, 0.35, 96, 48);
    let c = Camera::looking_at_box([-1.35, -0.35, -1.35], [1.35, 0.35, 1.35], 480, 320);
    save(&dir, "torus.png", &shade_mesh(&t, &c, None, "torus"));

    let tank = ([0.0, 0.0, 0.0], [4.0, 1.5, 2.0]);
    let mesh = wave(4.0, 2.0, 0.5, 316, 158);
    let cam = Camera::looking_at_box(tank.0, tank.1, 960, 540);
    let t = std::time::Instant::now();
    let img = shade_mesh(&mesh, &cam, Some(tank), "frame 40");
    eprintln!("{} triangles in {:?}", mesh.triangle_count(), t.elapsed());
    save(&dir, "wave.png", &img);

    let small = Camera::looking_at_box(tank.0, tank.1, 240, 135);
    let mut cells = Vec::new();
    for a in 0..3 {
        for f in 0..4 {
            let h = 0.4 + 0.05 * f as f32 + 0.03 * a as f32;
            cells.push(shade_mesh(
                &wave(4.0, 2.0, h, 80, 40),
                &small,
                Some(tank),
                "",
            ));
        }
    }
    let rows: Vec<String> = ["α = 1.0", "α = 0.7", "α = 0.4"].map(String::from).to_vec();
    let cols: Vec<String> = (0..4).map(|f| format!("frame {}", 30 + 10 * f)).collect();
    save(
        &dir,
        "sheet.png",
        &compose_grid(&cells, 4, &rows, &cols, "Edited animation"),
    );
    let plots: Vec<Image> = [1.0, 0.7, 0.4]
        .iter()
        .map(|&a| line_chart(&fig7_chart(a)))
        .collect();
    save(
        &dir,
        "sheet_plots.png",
        &compose_grid(&plots, 3, &[], &[], "Fig. 7 left"),
    );
}
