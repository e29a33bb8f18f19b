//! The pictures the pipeline's outputs show as, apart from the water meshes: a member's
//! particles, its density and distance fields, the database's features, a selection against
//! its target. The stage kinds name the files; the drawing lives here.

use super::{
    Chart, Image, Series, Style, compose_grid, field, heatmap_svg, line_chart_svg, particles,
};
use crate::features::Database;
use crate::field::Fields;
use crate::mps::Simulation;
use crate::selection::Selection;

const RED: [u8; 3] = [220, 40, 40];
const BLUE: [u8; 3] = [40, 80, 220];

/// The paper's Fig. 7 left: the target (red) and the chosen members' heights (blue) against z,
/// as SVG.
pub fn selection_plot(sel: &Selection, title: &str) -> Vec<u8> {
    let target: Vec<(f64, f64)> = sel.slices.iter().map(|s| (s.z, s.target)).collect();
    let chosen: Vec<(f64, f64)> = sel.slices.iter().map(|s| (s.z, s.height)).collect();
    let chart = Chart {
        title: format!("{title}: target (red), chosen heights (blue)"),
        x_label: "z (m)".into(),
        y_label: "height at the section (m)".into(),
        series: vec![
            Series {
                name: "target".into(),
                color: RED,
                points: target,
                style: Style::Line,
            },
            Series {
                name: "chosen".into(),
                color: BLUE,
                points: chosen,
                style: Style::LineMarkers,
            },
        ],
        x_range: None,
        y_range: None,
        vlines: sel.slices.iter().map(|s| (s.z, [200, 200, 200])).collect(),
        log_x: false,
        log_y: false,
        width: 640,
        height: 400,
    };
    line_chart_svg(&chart).finish().into_bytes()
}

/// H_n(a) of every member and the dissimilarity matrix as a heat map, both as SVG.
pub fn database_plots(db: &Database) -> (Vec<u8>, Vec<u8>) {
    let nx = db.grid.nx;
    let n = db.members.len();
    let series = (0..n)
        .map(|m| {
            let t = if n > 1 {
                m as f64 / (n - 1) as f64
            } else {
                0.0
            };
            let color = [(40.0 + 180.0 * t) as u8, 80, (220.0 - 180.0 * t) as u8];
            Series {
                name: crate::features::member_label(&db.members[m]).to_string(),
                color,
                points: (0..nx)
                    .map(|a| (db.grid.x(a), db.max_heights[m * nx + a] as f64))
                    .collect(),
                style: Style::Line,
            }
        })
        .collect();
    let chart = Chart {
        title: "maximum wave height H_n(x), eq. 4".into(),
        x_label: "x (m)".into(),
        y_label: "H (m)".into(),
        series,
        x_range: None,
        y_range: None,
        vlines: vec![],
        log_x: false,
        log_y: false,
        width: 720,
        height: 420,
    };
    let labels: Vec<String> = (0..n).map(|i| i.to_string()).collect();
    let heat = heatmap_svg(
        &db.dissimilarity,
        n,
        n,
        "dissimilarity D (eq. 5), row = from",
        &labels,
        &labels,
    );
    (
        line_chart_svg(&chart).finish().into_bytes(),
        heat.finish().into_bytes(),
    )
}

/// Particles of a few frames coloured by speed, walls grey.
pub fn simulation_preview(sim: &Simulation, title: &str) -> Vec<u8> {
    let n = sim.frames.len();
    let picks: Vec<usize> = if n <= 4 {
        (0..n).collect()
    } else {
        (0..4).map(|i| i * (n - 1) / 3).collect()
    };
    let walls: Vec<(f32, f32)> = sim
        .boundary
        .x
        .iter()
        .zip(&sim.boundary.y)
        .map(|(&x, &y)| (x, y))
        .collect();
    let vmax = (2.0 * 9.81 * sim.tank[1]).sqrt() as f32;
    let mut cells = Vec::new();
    let mut labels = Vec::new();
    for &f in &picks {
        let fr = &sim.frames[f];
        let pts: Vec<(f32, f32, f32)> = (0..fr.x.len())
            .map(|i| {
                (
                    fr.x[i],
                    fr.y[i],
                    (fr.vx[i] * fr.vx[i] + fr.vy[i] * fr.vy[i]).sqrt(),
                )
            })
            .collect();
        let label = format!("t = {:.2} s", fr.time);
        let lo = -3.0 * sim.l0;
        let hi = [sim.tank[0] + 3.0 * sim.l0, sim.tank[1] + 3.0 * sim.l0];
        cells.push(particles(
            &pts,
            (0.0, vmax),
            ([lo, lo], hi),
            &walls,
            &label,
            420,
        ));
        labels.push(label);
    }
    compose_grid(
        &cells,
        2,
        &[],
        &[],
        &format!("{title}: speed [m/s] (0 to sqrt(2 g H))"),
    )
    .to_png()
}

/// The normalised density (eq. 3) of the middle frame.
pub fn density_preview(f: &Fields, title: &str) -> Vec<u8> {
    if f.frames() == 0 {
        return Image::new(64, 64, [255, 255, 255]).to_png();
    }
    let t = f.frames() / 2;
    field(
        &f.grid,
        f.frame(t),
        (0.0, 1.2),
        &format!(
            "{title}: density (eq. 3, 1 = water) at t = {:.2} s",
            f.times[t]
        ),
        false,
    )
    .to_png()
}

/// The signed distance field of the middle frame.
pub fn sdf_preview(f: &Fields, title: &str) -> Vec<u8> {
    if f.frames() == 0 {
        return Image::new(64, 64, [255, 255, 255]).to_png();
    }
    let t = f.frames() / 2;
    let band = f
        .frame(t)
        .iter()
        .fold(0.0f32, |m, v| m.max(v.abs()))
        .max(1e-6);
    field(
        &f.grid,
        f.frame(t),
        (-band, band),
        &format!(
            "{title}: signed distance [m], + in water, at t = {:.2} s",
            f.times[t]
        ),
        true,
    )
    .to_png()
}
