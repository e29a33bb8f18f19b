//! The study's plots: each error against cost with its Pareto front, and the convergence of
//! the errors along each swept parameter with their observed orders, on log-log axes.

use super::Comparison;
use crate::render::{Chart, Series, Style, line_chart_svg};

/// Line colours, in series order.
const PALETTE: [[u8; 3]; 6] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [148, 103, 189],
    [255, 127, 14],
    [23, 190, 207],
];

/// Error column `k` against cost: one marker series per value of the last parameter (so the
/// other parameter runs along each series), and the Pareto front through the variants nothing
/// beats in both. Cost is wall time when every variant has one, else problem size.
pub fn pareto(c: &Comparison, k: usize, seconds: &[Option<f64>], title: &str) -> Vec<u8> {
    let timed = seconds.iter().all(|s| s.is_some_and(|v| v > 0.0));
    let cost: Vec<f64> = c
        .rows
        .iter()
        .zip(seconds)
        .map(|(r, s)| {
            if timed {
                s.unwrap_or(0.0)
            } else {
                r.size as f64
            }
        })
        .collect();
    let pts: Vec<(f64, f64)> = c
        .rows
        .iter()
        .zip(&cost)
        .map(|(r, &x)| (x, r.errors[k]))
        .collect();
    // On log axes an error of 0 (the reference) cannot show: the front is of the others.
    let shown: Vec<(f64, f64)> = pts
        .iter()
        .map(|&(x, e)| {
            if e > 0.0 {
                (x, e)
            } else {
                (f64::NAN, f64::NAN)
            }
        })
        .collect();
    let mut series = Vec::new();
    let last = c.parameters.len().checked_sub(1);
    let mut groups: Vec<f64> = Vec::new();
    if let Some(l) = last {
        for r in &c.rows {
            if !groups.contains(&r.values[l]) {
                groups.push(r.values[l]);
            }
        }
    }
    if groups.is_empty() {
        groups.push(f64::NAN);
    }
    for (g, &gv) in groups.iter().enumerate() {
        let points: Vec<(f64, f64)> = c
            .rows
            .iter()
            .zip(&shown)
            .filter(|(r, _)| last.is_none_or(|l| r.values[l] == gv))
            .map(|(_, &p)| p)
            .collect();
        series.push(Series {
            name: last.map_or(String::new(), |l| format!("{} = {gv}", c.parameters[l])),
            color: PALETTE[g % PALETTE.len()],
            points,
            style: Style::Markers,
        });
    }
    let front: Vec<(f64, f64)> = super::metrics::pareto(&shown)
        .into_iter()
        .map(|i| shown[i])
        .collect();
    series.push(Series {
        name: "Pareto front".into(),
        color: [40, 40, 40],
        points: front,
        style: Style::Line,
    });
    let x_label = if timed {
        "wall time of the variant and its inputs (s)"
    } else {
        "problem size (particles or samples)"
    };
    log_log_svg(
        format!("{title}: {} against cost", c.columns[k].name),
        x_label,
        &c.columns[k].name,
        series,
    )
}

/// Errors against the finest variant along parameter `k`, one series per error column, with
/// the observed order in the legend.
pub fn convergence(c: &Comparison, k: usize, title: &str) -> Vec<u8> {
    let p = &c.parameters[k];
    let series: Vec<Series> = c
        .orders
        .iter()
        .filter(|o| &o.parameter == p)
        .enumerate()
        .map(|(i, o)| Series {
            name: match o.order {
                Some(q) => format!("{}: order {q:.2}", o.error),
                None => format!("{}: order n/a", o.error),
            },
            color: PALETTE[i % PALETTE.len()],
            points: o.points.clone(),
            style: Style::LineMarkers,
        })
        .collect();
    log_log_svg(
        format!("{title}: convergence in {p}"),
        p,
        "error against the finest variant",
        series,
    )
}

/// One line-and-marker series per named error column that the table has, in palette order,
/// with the legend's words and the points `points(column index)`.
fn column_series(
    c: &Comparison,
    named: &[(&str, &str)],
    points: impl Fn(usize) -> Vec<(f64, f64)>,
) -> Vec<Series> {
    named
        .iter()
        .enumerate()
        .filter_map(|(i, (name, words))| {
            let k = c.columns.iter().position(|col| col.name == *name)?;
            Some(Series {
                name: (*words).into(),
                color: PALETTE[i % PALETTE.len()],
                points: points(k),
                style: Style::LineMarkers,
            })
        })
        .collect()
}

/// A noise table's two signal ratios against the members' distance, with the line where a
/// difference equals the chaos (ratio 1).
pub fn signal_ratio(c: &Comparison, title: &str) -> Vec<u8> {
    let mut series = column_series(
        c,
        &[
            ("signal_ratio", "maximum height H_n(s)"),
            ("h_signal_ratio", "height h_n(s, t)"),
        ],
        |k| c.rows.iter().map(|r| (r.values[0], r.errors[k])).collect(),
    );
    let xs: Vec<f64> = c.rows.iter().map(|r| r.values[0]).collect();
    let (lo, hi) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    if lo.is_finite() {
        series.push(Series {
            name: "difference = spread".into(),
            color: [120, 120, 120],
            points: vec![(lo, 1.0), (hi, 1.0)],
            style: Style::Line,
        });
    }
    let p = c.parameters.first().map_or("spacing", |s| s.as_str());
    log_log_svg(
        format!("{title}: members' difference over the ensemble's spread"),
        p,
        "difference / spread",
        series,
    )
}

/// An interpolation table's mean surface distance against the members' spacing (the mean
/// over triples at each spacing), for the half-way blend and for the nearer member alone.
pub fn interpolation(c: &Comparison, title: &str) -> Vec<u8> {
    let mut spacings: Vec<f64> = Vec::new();
    for r in &c.rows {
        if !spacings.contains(&r.values[1]) {
            spacings.push(r.values[1]);
        }
    }
    spacings.sort_by(f64::total_cmp);
    let mean_at = |k: usize, s: f64| {
        let v: Vec<f64> = c
            .rows
            .iter()
            .filter(|r| r.values[1] == s && r.errors[k].is_finite())
            .map(|r| r.errors[k])
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    let series = column_series(
        c,
        &[
            ("blend_mean_m", "linear blend of the outer two, w = 1/2"),
            ("warp_mean_m", "warped blend of the outer two, w = 1/2"),
            (
                "through_mean_m",
                "warped through the members between them, w = 1/2",
            ),
            ("nearest_mean_m", "the nearer outer member"),
        ],
        |k| spacings.iter().map(|&s| (s, mean_at(k, s))).collect(),
    );
    let p = c.parameters.get(1).map_or("spacing", |s| s.as_str());
    log_log_svg(
        format!("{title}: surface distance to the member in between"),
        p,
        "mean surface distance (m)",
        series,
    )
}

/// A 720 × 480 chart with both axes logarithmic, as SVG bytes.
fn log_log_svg(title: String, x_label: &str, y_label: &str, series: Vec<Series>) -> Vec<u8> {
    line_chart_svg(&Chart {
        title,
        x_label: x_label.into(),
        y_label: y_label.into(),
        series,
        log_x: true,
        log_y: true,
        width: 720,
        height: 480,
        ..Chart::default()
    })
    .finish()
    .into_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_are_pictures_whatever_the_data() {
        let c = crate::study::table::tests::two_rows();
        for svg in [
            pareto(&c, 0, &[Some(1.0), Some(4.0)], "t"),
            pareto(&c, 0, &[None, None], "t"),
            convergence(&c, 0, "t"),
        ] {
            let svg = String::from_utf8(svg).unwrap();
            assert!(
                svg.starts_with("<svg xmlns") && svg.ends_with("</svg>\n"),
                "{svg}"
            );
            assert!(svg.contains("<text"), "{svg}");
        }
    }
}
