//! Error columns of each metric: the surge front of simulations, the maximum heights `H_n(a)`
//! (eq. 4) of databases, the signed distance field at a cross-section, and the quality of
//! edits.

use serde::{Deserialize, Serialize};

use super::front::surge_front;
use super::metrics::{CompareError, profile_error, same_frames, section_error};
use super::reference::{MARTIN_MOYCE_N2, interpolate, ritter_front_speed};
use super::table::ErrorColumn;
use crate::features::Database;
use crate::field::Fields;
use crate::mps::Simulation;
use crate::selection::Selection;

/// An experiment a simulated front can be compared with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Experiment {
    /// None: only the finest variant is the reference.
    #[default]
    None,
    /// Martin & Moyce (1952), n² = 2 (a column twice as tall as wide on a dry bed), and
    /// Ritter's front speed as an upper bound.
    MartinMoyce,
}

/// Settings of the front comparison.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrontSettings {
    /// Height (m) a column's water must exceed to count as front, see [`surge_front`].
    pub level: f64,
    /// The experiment, if any.
    pub experiment: Experiment,
    /// Last dimensionless time `T = t √(2g/a)` of the experiment compared.
    pub t_max: f64,
    /// Gravity (m/s²) the simulations ran with (for the dimensionless time and Ritter).
    pub gravity: f64,
}

fn column(name: &str, meaning: &str, against_finest: bool) -> ErrorColumn {
    ErrorColumn {
        name: name.into(),
        meaning: meaning.into(),
        against_finest,
    }
}

/// The front position of every output frame of `sim`, in metres.
pub fn front_series(sim: &Simulation, level: f64) -> Vec<f64> {
    sim.frames
        .iter()
        .map(|f| surge_front(&f.x, &f.y, sim.l0, level))
        .collect()
}

/// Front errors of every simulation against `sims[reference]`, and (optionally) against the
/// experiment: columns and one row of values per simulation.
pub fn fronts(
    sims: &[&Simulation],
    reference: usize,
    s: &FrontSettings,
) -> Result<(Vec<ErrorColumn>, Vec<Vec<f64>>), CompareError> {
    let times = |sim: &Simulation| sim.frames.iter().map(|f| f.time).collect::<Vec<f64>>();
    let r = sims[reference];
    let r_front = front_series(r, s.level);
    // Once the reference's front runs back (it hit the far wall, or the bore broke up) "the
    // front" no longer means one thing: compare the frames while it advances, up to the first
    // that falls more than two spacings behind the farthest point so far.
    let mut far = f64::NEG_INFINITY;
    let window = r_front
        .iter()
        .position(|&x| {
            far = far.max(x);
            x < far - 2.0 * r.l0
        })
        .unwrap_or(r_front.len());
    let mut columns = vec![column(
        "front_rms_m",
        "root mean square of the front position minus the finest variant's, over the frames while the finest front advances (m)",
        true,
    )];
    if s.experiment == Experiment::MartinMoyce {
        columns.push(column(
            "mm_max_rel",
            "largest relative front error against Martin & Moyce (1952) for T <= t_max",
            false,
        ));
        columns.push(column(
            "mm_mean_rel",
            "mean relative front error against Martin & Moyce (1952) for T <= t_max",
            false,
        ));
        columns.push(column(
            "ritter_ratio",
            "fastest mean front speed since release over Ritter's 2 sqrt(g h0) (must stay below 1)",
            false,
        ));
    }
    let mut rows = Vec::with_capacity(sims.len());
    for sim in sims {
        same_frames(&times(sim), &times(r))?;
        let front = front_series(sim, s.level);
        let rms = (front[..window]
            .iter()
            .zip(&r_front[..window])
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            / window.max(1) as f64)
            .sqrt();
        let mut row = vec![rms];
        if s.experiment == Experiment::MartinMoyce {
            row.extend(against_experiment(sim, &front, s)?);
        }
        rows.push(row);
    }
    Ok((columns, rows))
}

/// (largest, mean) relative error against Martin & Moyce and the Ritter ratio of one run.
fn against_experiment(
    sim: &Simulation,
    front: &[f64],
    s: &FrontSettings,
) -> Result<[f64; 3], CompareError> {
    let first = sim
        .frames
        .first()
        .ok_or_else(|| CompareError::Mismatch("a simulation has no frame".into()))?;
    // The column as released: its width from the front at t = 0, its height from the top
    // particle (plus half a spacing, the particle's extent).
    let a = front[0];
    let h0 = first.y.iter().copied().fold(0f32, f32::max) as f64 + 0.5 * sim.l0;
    if a.is_nan() || a <= 0.0 || ((h0 / a) - 2.0).abs() > 0.1 {
        return Err(CompareError::Mismatch(format!(
            "experiment = \"martin-moyce\" needs a column twice as tall as wide on a dry bed (n^2 = 2); this one is {a:.4} m wide and {h0:.4} m tall"
        )));
    }
    let scale = (2.0 * s.gravity / a).sqrt();
    let series: Vec<(f64, f64)> = sim
        .frames
        .iter()
        .zip(front)
        .map(|(f, x)| (f.time * scale, x / a))
        .collect();
    let mut errs = Vec::new();
    for &(t, z) in MARTIN_MOYCE_N2.iter().filter(|(t, _)| *t <= s.t_max) {
        if let Some(zs) = interpolate(&series, t) {
            errs.push((zs - z).abs() / z);
        }
    }
    if errs.is_empty() {
        return Err(CompareError::Mismatch(format!(
            "the simulation ends before the first measured point (T = {}): run it longer",
            MARTIN_MOYCE_N2[0].0
        )));
    }
    let max = errs.iter().copied().fold(0.0, f64::max);
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    let ritter = ritter_front_speed(s.gravity, h0);
    let ratio = sim
        .frames
        .iter()
        .zip(front)
        .filter(|(f, _)| f.time > 0.0)
        .map(|(f, x)| (x - a) / f.time / ritter)
        .fold(0.0, f64::max);
    Ok([max, mean, ratio])
}

/// `H_n(a)` errors of every database against `dbs[reference]`, members matched by position.
pub fn heights(
    dbs: &[&Database],
    reference: usize,
) -> Result<(Vec<ErrorColumn>, Vec<Vec<f64>>), CompareError> {
    let columns = vec![
        column(
            "h_rms_m",
            "root mean square over members and columns of H_n(a) minus the finest variant's (m)",
            true,
        ),
        column(
            "h_max_m",
            "largest absolute difference of H_n(a) from the finest variant's (m)",
            true,
        ),
    ];
    let r = dbs[reference];
    let xs = |d: &Database| (0..d.grid.nx).map(|i| d.grid.x(i)).collect::<Vec<f64>>();
    let xr = xs(r);
    let mut rows = Vec::with_capacity(dbs.len());
    for d in dbs {
        if d.members.len() != r.members.len() {
            return Err(CompareError::Mismatch(format!(
                "the variants have different member counts ({} and {}): sweep the same members in each",
                d.members.len(),
                r.members.len()
            )));
        }
        let xv = xs(d);
        let (mut sum, mut max) = (0.0, 0.0f64);
        for n in 0..d.members.len() {
            let row = |db: &Database| -> Vec<f64> {
                db.max_heights[n * db.grid.nx..(n + 1) * db.grid.nx]
                    .iter()
                    .map(|&h| h as f64)
                    .collect()
            };
            let (rms, m) = profile_error(&xv, &row(d), &xr, &row(r))?;
            sum += rms * rms;
            max = max.max(m);
        }
        rows.push(vec![(sum / d.members.len().max(1) as f64).sqrt(), max]);
    }
    Ok((columns, rows))
}

/// Errors of the signed distance field at `x = section` against `fields[reference]`.
pub fn sections(
    fields: &[&Fields],
    reference: usize,
    section: f64,
) -> Result<(Vec<ErrorColumn>, Vec<Vec<f64>>), CompareError> {
    let columns = vec![column(
        "sdf_mean_m",
        "mean absolute difference of the signed distance along the section from the finest variant's, within the narrowest band (m)",
        true,
    )];
    // Each field is clamped to its narrow band: compare within the narrowest.
    let band = |f: &Fields| f.data.iter().fold(0f32, |m, v| m.max(v.abs())) as f64;
    let clamp = fields.iter().map(|f| band(f)).fold(f64::INFINITY, f64::min);
    let r = fields[reference];
    let mut rows = Vec::with_capacity(fields.len());
    for f in fields {
        rows.push(vec![section_error(f, r, section, clamp)?]);
    }
    Ok((columns, rows))
}

/// The swept member parameter of a database and its values: the coordinate that differs
/// between members' ids (`grid[column_height=0.25,seed=1]`), or the members' positions when
/// no single number does.
fn member_axis(db: &Database) -> (String, Vec<f64>) {
    let coords: Vec<Vec<(String, String)>> = db
        .members
        .iter()
        .map(|m| {
            crate::node::id_values(m)
                .unwrap_or("")
                .split(',')
                .filter_map(|kv| kv.split_once('='))
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect()
        })
        .collect();
    match super::table::parameters(&coords) {
        Ok((labels, values)) if labels.len() == 1 => (labels[0].clone(), values.concat()),
        _ => (
            "member".into(),
            (0..db.members.len()).map(|n| n as f64).collect(),
        ),
    }
}

/// The noise floor of an ensemble (docs/study-noise.md): `dbs` are one database each per
/// perturbation of the same scenes, members matched by position. For members `k` apart
/// (k = 1, 2, 4, …), the mean difference of neighbours' `H_n(s)` (eq. 4) at the section
/// against the mean spread (sample standard deviation over the ensemble) of one member's
/// `H_n(s)`, and the same for the heights `h_n(s, t)` over time. Returns the swept
/// parameter's label, then one row per distance: the parameter's difference, the pairs
/// compared, and the errors.
#[allow(clippy::type_complexity)]
pub fn noise(
    dbs: &[&Database],
    section: f64,
) -> Result<(String, Vec<ErrorColumn>, Vec<(usize, f64, u64, Vec<f64>)>), CompareError> {
    if dbs.len() < 2 {
        return Err(CompareError::Mismatch(format!(
            "an ensemble needs at least two variants to have a spread, got {}: sweep the \
             perturbation's seed with role = \"variant\"",
            dbs.len()
        )));
    }
    let (label, values) = member_axis(dbs[0]);
    let n = values.len();
    let mut sections = Vec::with_capacity(dbs.len());
    for d in dbs {
        let (l, v) = member_axis(d);
        if d.members.len() != n || l != label || v != values {
            return Err(CompareError::Mismatch(format!(
                "the ensemble's databases hold other members ({} and {} members, swept in `{label}` and `{l}`): give every variant the same members",
                n,
                d.members.len()
            )));
        }
        let g = &d.grid;
        let sec = d.section(section).ok_or(CompareError::Section(
            section,
            g.origin[0],
            g.origin[0] + g.cell * g.nx.saturating_sub(1) as f64,
        ))?;
        sections.push(sec);
    }
    let frames = sections[0].series.first().map_or(0, |s| s.len());
    if sections
        .iter()
        .any(|s| s.series.iter().any(|h| h.len() != frames))
    {
        return Err(CompareError::Mismatch(
            "the ensemble's members have different frame counts: give every member the same duration and frames".into(),
        ));
    }
    // Members in order of the swept value, however the sweep listed them.
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let e = dbs.len() as f64;
    // Sample standard deviation over the ensemble of one value per member.
    let spread = |f: &dyn Fn(&crate::features::Section) -> f64| -> f64 {
        let mean = sections.iter().map(f).sum::<f64>() / e;
        (sections.iter().map(|s| (f(s) - mean).powi(2)).sum::<f64>() / (e - 1.0)).sqrt()
    };
    let h_spread = order
        .iter()
        .map(|&m| spread(&|s| s.max_heights[m]))
        .sum::<f64>()
        / n as f64;
    let t_spread = if frames == 0 {
        f64::NAN
    } else {
        order
            .iter()
            .flat_map(|&m| (0..frames).map(move |t| (m, t)))
            .map(|(m, t)| spread(&|s| s.series[m][t]))
            .sum::<f64>()
            / (n * frames) as f64
    };
    let columns = vec![
        column(
            "neighbour_m",
            "mean difference of H_n(s) between members this far apart, over the ensemble (m)",
            false,
        ),
        column(
            "spread_m",
            "mean over members of the ensemble's standard deviation of H_n(s) (m)",
            false,
        ),
        column(
            "signal_ratio",
            "neighbour_m over spread_m: how many times the chaos the members' difference is",
            false,
        ),
        column(
            "h_neighbour_m",
            "mean difference of h_n(s, t) between members this far apart, over frames and the ensemble (m)",
            false,
        ),
        column(
            "h_spread_m",
            "mean over members and frames of the ensemble's standard deviation of h_n(s, t) (m)",
            false,
        ),
        column("h_signal_ratio", "h_neighbour_m over h_spread_m", false),
    ];
    let mut rows = Vec::new();
    let mut k = 1;
    while k < n {
        let pairs = n - k;
        // The members' mean distance in the swept value (k steps of an even sweep).
        let spacing = super::table::tidy(
            (0..pairs)
                .map(|m| (values[order[m + k]] - values[order[m]]).abs())
                .sum::<f64>()
                / pairs as f64,
        );
        let mean_over = |f: &dyn Fn(&crate::features::Section, usize) -> f64| -> f64 {
            sections
                .iter()
                .map(|s| (0..pairs).map(|m| f(s, m)).sum::<f64>())
                .sum::<f64>()
                / (e * pairs as f64)
        };
        let o = &order;
        let h = mean_over(&|s, m| (s.max_heights[o[m + k]] - s.max_heights[o[m]]).abs());
        let ht = if frames == 0 {
            f64::NAN
        } else {
            mean_over(&|s, m| {
                (0..frames)
                    .map(|t| (s.series[o[m + k]][t] - s.series[o[m]][t]).abs())
                    .sum::<f64>()
                    / frames as f64
            })
        };
        rows.push((
            k,
            spacing,
            pairs as u64,
            vec![h, h_spread, h / h_spread, ht, t_spread, ht / t_spread],
        ));
        k *= 2;
    }
    Ok((label, columns, rows))
}

/// The error columns of [`interpolation_errors`].
pub fn interpolation_columns() -> Vec<ErrorColumn> {
    vec![
        column(
            "blend_mean_m",
            "mean distance between the surface of the outer members' half-way blend and the middle member's, both ways, over frames (m)",
            false,
        ),
        column(
            "blend_p95_m",
            "its 95th percentile, averaged over frames (m)",
            false,
        ),
        column(
            "blend_area_rel",
            "the blend's water area against the middle member's, |ratio - 1|, averaged over frames",
            false,
        ),
        column(
            "blend_pieces",
            "the blend's connected water pieces against the middle member's, |difference|, averaged over frames",
            false,
        ),
        column(
            "warp_mean_m",
            "the same mean distance for the warped blend (the outer members registered, each moved half way) (m)",
            false,
        ),
        column(
            "warp_p95_m",
            "its 95th percentile, averaged over frames (m)",
            false,
        ),
        column(
            "warp_area_rel",
            "the warped blend's water area against the middle member's, |ratio - 1|",
            false,
        ),
        column(
            "warp_pieces",
            "the warped blend's connected water pieces against the middle member's, |difference|",
            false,
        ),
        column(
            "nearest_mean_m",
            "the same mean distance for the nearer outer member itself, without interpolating (m)",
            false,
        ),
        column(
            "nearest_area_rel",
            "its water area against the middle member's, |ratio - 1|",
            false,
        ),
        column(
            "warp_worst_excess_m",
            "the largest excess, in any frame, of the warped blend's mean distance over the linear blend's (m)",
            false,
        ),
        column(
            "through_mean_m",
            "the same mean distance for the field that passes through the members between the outer two (the middle one left out), warped between each two (m)",
            false,
        ),
        column(
            "through_p95_m",
            "its 95th percentile, averaged over frames (m)",
            false,
        ),
        column(
            "through_area_rel",
            "its water area against the middle member's, |ratio - 1|",
            false,
        ),
        column(
            "through_pieces",
            "its connected water pieces against the middle member's, |difference|",
            false,
        ),
        column(
            "through_worst_excess_m",
            "the largest excess, in any frame, of its mean distance over the linear blend's (m)",
            false,
        ),
        column(
            "through_linear_mean_m",
            "the mean distance for the field through the members in between blended linearly between each two (m)",
            false,
        ),
        column(
            "through_linear_p95_m",
            "its 95th percentile, averaged over frames (m)",
            false,
        ),
    ]
}

/// The errors of the interpolations (`super::interp`) between `low` and `high`, against
/// `mid`, which was simulated half way between them; `inner` are the other members between
/// the two with their fractions from `low`, for the field that passes through them.
pub fn interpolation_errors(
    low: &Fields,
    mid: &Fields,
    high: &Fields,
    inner: &[(f64, &Fields)],
) -> Result<[f64; super::interp::TRIPLE_VALUES], CompareError> {
    super::interp::triple(low, mid, high, inner).ok_or_else(|| {
        CompareError::Mismatch(
            "the members' distance fields lie on different grids or hold no frame: grid every member alike".into(),
        )
    })
}

/// The edit quality of each selection: its own metrics (`selection::timing`) against its own
/// target, with no reference variant, and how far its target lies outside what its database
/// reaches at the section, the part of the error no choice of members can remove.
pub fn edits(sels: &[&Selection]) -> (Vec<ErrorColumn>, Vec<Vec<f64>>) {
    let columns = vec![
        column(
            "peak_error_m",
            "RMS over slices of the chosen member's maximum height at the section minus the target (m)",
            false,
        ),
        column(
            "simultaneous_error_m",
            "the smallest RMS over slices, at one instant, of the height at the section minus the target (m)",
            false,
        ),
        column(
            "seam_m",
            "mean difference between neighbouring slices' heights at the section (m)",
            false,
        ),
        column(
            "seam_field_m",
            "mean difference between neighbouring slices' heights over the tank (m)",
            false,
        ),
        column(
            "band_gap_m",
            "RMS over slices of the target's distance outside the band of the members' maximum heights at the section, 0 when every slice's target is reachable (m)",
            false,
        ),
    ];
    let rows = sels
        .iter()
        .map(|s| {
            let m = &s.metrics;
            vec![
                m.peak_error,
                m.simultaneous_error,
                m.seam,
                m.seam_field,
                band_gap(s),
            ]
        })
        .collect();
    (columns, rows)
}

/// RMS over slices of the distance from each slice's target to the interval of the members'
/// maximum heights at the section; NaN without slices or members.
pub fn band_gap(s: &Selection) -> f64 {
    let lo = s
        .section_heights
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let hi = s
        .section_heights
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    if s.slices.is_empty() || lo > hi {
        return f64::NAN;
    }
    let sum: f64 = s
        .slices
        .iter()
        .map(|c| {
            let d = (lo - c.target).max(c.target - hi).max(0.0);
            d * d
        })
        .sum();
    (sum / s.slices.len() as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mps::{BoundaryParticles, ParticleFrame};

    const L0: f64 = 0.0005;

    /// A frame of one particle row along the floor from 0 to `x`, or (`tall`) a column `x`
    /// wide and `2x` tall.
    fn frame(time: f64, x: f64, tall: bool) -> ParticleFrame {
        let cols = (x / L0).round() as usize;
        let rows = if tall { 2 * cols } else { 1 };
        let (px, py) = crate::field::grid::testing::block(0.0, 0.0, cols, rows, L0);
        let n = px.len();
        ParticleFrame {
            time,
            x: px,
            y: py,
            vx: vec![0.0; n],
            vy: vec![0.0; n],
            p: vec![0.0; n],
        }
    }

    fn sim(frames: Vec<ParticleFrame>) -> Simulation {
        Simulation {
            l0: L0,
            tank: [1.0, 0.2],
            n0_density: 0.0,
            n0_laplacian: 0.0,
            lambda: 0.0,
            boundary: BoundaryParticles::default(),
            stats: vec![Default::default(); frames.len()],
            frames,
            removed: 0,
        }
    }

    /// A dam break of width `a` whose front runs `gain` times the measured distance ahead of
    /// the wall, at exactly the measured times.
    fn dam_break(a: f64, gain: f64) -> Simulation {
        let scale = (2.0 * 9.81 / a).sqrt();
        let mut frames = vec![frame(0.0, a, true)];
        for &(t, z) in &MARTIN_MOYCE_N2 {
            frames.push(frame(t / scale, z * a * gain, false));
        }
        sim(frames)
    }

    #[test]
    fn the_experiment_itself_scores_zero_and_a_lead_scores_its_size() {
        let s = FrontSettings {
            level: 0.0,
            experiment: Experiment::MartinMoyce,
            t_max: 3.0,
            gravity: 9.81,
        };
        let exact = dam_break(0.05, 1.0);
        let ahead = dam_break(0.05, 1.1);
        let (cols, rows) = fronts(&[&ahead, &exact], 1, &s).unwrap();
        let names: Vec<&str> = cols.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(
            names,
            ["front_rms_m", "mm_max_rel", "mm_mean_rel", "ritter_ratio"]
        );
        // Fronts are whole spacings: 0.5 mm against at least 62 mm, under 0.5% relative.
        assert!(rows[1][1] < 0.005 && rows[1][2] < 0.005, "{:?}", rows[1]);
        assert!((rows[0][1] - 0.1).abs() < 0.005, "{:?}", rows[0]);
        assert_eq!(rows[1][0], 0.0);
        assert!(rows[0][0] > 0.0);
        // The measured front is slower than Ritter's.
        assert!(rows[1][3] > 0.2 && rows[1][3] < 1.0, "{:?}", rows[1]);
        // A column not twice as tall as wide is no Martin & Moyce case.
        let mut squat = exact.clone();
        squat.frames[0] = frame(0.0, 0.05, false);
        assert!(matches!(
            fronts(&[&squat], 0, &s),
            Err(CompareError::Mismatch(m)) if m.contains("n^2 = 2")
        ));
    }

    #[test]
    fn fronts_are_compared_while_the_reference_advances() {
        let s = FrontSettings {
            level: 0.0,
            experiment: Experiment::None,
            t_max: 3.0,
            gravity: 9.81,
        };
        // The reference advances 0.1 m a frame to 0.4 m, then runs back; the variant is 5 mm
        // ahead while it advances and anywhere afterwards.
        let xs = [0.1, 0.2, 0.3, 0.4, 0.2, 0.1];
        let r = sim(xs
            .iter()
            .enumerate()
            .map(|(k, &x)| frame(k as f64, x, false))
            .collect());
        let v = sim(xs
            .iter()
            .enumerate()
            .map(|(k, &x)| frame(k as f64, if k < 4 { x + 0.005 } else { 0.9 }, false))
            .collect());
        let (_, rows) = fronts(&[&v, &r], 1, &s).unwrap();
        assert!((rows[0][0] - 0.005).abs() < 1e-6, "{:?}", rows[0]);
        // Frame times must agree.
        let short = sim(vec![frame(0.0, 0.1, false)]);
        assert!(matches!(
            fronts(&[&short, &r], 1, &s),
            Err(CompareError::Frames(1, 6))
        ));
    }

    fn edited(targets: &[f64], heights: &[f64]) -> Selection {
        use crate::selection::{Align, Method, Metrics, SliceChoice};
        Selection {
            slices: targets
                .iter()
                .enumerate()
                .map(|(i, &t)| SliceChoice {
                    z: i as f64,
                    target: t,
                    member: 0,
                    height: heights[0],
                    shape_term: 0.0,
                    neighbour_term: 0.0,
                    shift: 0.0,
                })
                .collect(),
            section_heights: heights.to_vec(),
            member_ids: vec![],
            objective: 1.0,
            alpha: 0.7,
            method: Method::Greedy,
            align: Align::None,
            fixed_slice: 0,
            member_shifts: vec![],
            metrics: Metrics {
                peak_error: 0.01,
                simultaneous_error: 0.02,
                simultaneous_time: 0.5,
                seam: 0.003,
                seam_field: 0.004,
            },
        }
    }

    #[test]
    fn an_edit_is_scored_by_its_own_metrics_and_its_target_outside_the_band() {
        // Members reach 0.1 to 0.2 m: targets of 0.05 and 0.26 m lie 0.05 and 0.06 m outside,
        // 0.15 m inside.
        let s = edited(&[0.05, 0.15, 0.26], &[0.2, 0.1, 0.15]);
        let want = ((0.05f64.powi(2) + 0.06f64.powi(2)) / 3.0).sqrt();
        assert!((band_gap(&s) - want).abs() < 1e-12, "{}", band_gap(&s));
        let inside = edited(&[0.1, 0.2, 0.12], &[0.2, 0.1]);
        assert_eq!(band_gap(&inside), 0.0);
        let (columns, rows) = edits(&[&s, &inside]);
        assert_eq!(columns.len(), rows[0].len());
        assert!(
            columns
                .iter()
                .all(|c| !c.against_finest && c.name.ends_with("_m"))
        );
        assert_eq!(rows[0][..4], [0.01, 0.02, 0.003, 0.004]);
        assert_eq!(rows[1][4], 0.0);
        assert!(band_gap(&edited(&[], &[0.1])).is_nan());
    }

    /// An ensemble of databases whose member `n` stands `0.01 n` m above the first, each
    /// perturbation `e` shifting every member by `e`: over two frames, the second higher.
    fn ensemble(offsets: &[f64], members: usize) -> Vec<Database> {
        offsets
            .iter()
            .enumerate()
            .map(|(s, &e)| {
                let (nx, frames) = (2, 2);
                let mut heights = Vec::new();
                for n in 0..members {
                    for t in 0..frames {
                        let h = 0.1 + 0.01 * n as f64 + e + 0.005 * t as f64;
                        heights.extend([h as f32; 2]);
                    }
                }
                Database {
                    members: (0..members)
                        .map(|n| {
                            format!(
                                "grid[column_height={},perturb_seed={s}]",
                                0.2 + 0.01 * n as f64
                            )
                        })
                        .collect(),
                    grid: crate::field::Grid2 {
                        origin: [0.0, 0.0],
                        cell: 0.1,
                        nx,
                        ny: 4,
                    },
                    times: vec![0.0, 0.1],
                    heights,
                    max_heights: vec![],
                    dissimilarity_raw: vec![],
                    dissimilarity: vec![],
                }
            })
            .collect()
    }

    #[test]
    fn the_noise_floor_is_the_ensembles_spread_and_neighbours_differ_by_their_distance() {
        // Offsets 0, +2 and -2 mm: a sample standard deviation of exactly 2 mm.
        let dbs = ensemble(&[0.0, 0.002, -0.002], 5);
        let refs: Vec<&Database> = dbs.iter().collect();
        let (label, columns, rows) = noise(&refs, 0.05).unwrap();
        assert_eq!(label, "column_height");
        assert_eq!(columns.len(), 6);
        let ks: Vec<usize> = rows.iter().map(|r| r.0).collect();
        assert_eq!(ks, [1, 2, 4]);
        for (k, spacing, pairs, e) in &rows {
            let k = *k as f64;
            assert!((spacing - 0.01 * k).abs() < 1e-12, "{spacing}");
            assert_eq!(*pairs, 5 - k as u64);
            let close = |a: f64, b: f64| (a - b).abs() < 1e-6 * b.abs().max(1.0);
            assert!(close(e[0], 0.01 * k), "neighbours {e:?}");
            assert!(close(e[1], 0.002), "spread {e:?}");
            assert!((e[2] - 5.0 * k).abs() < 1e-3, "ratio {e:?}");
            assert!(close(e[3], 0.01 * k) && close(e[4], 0.002), "{e:?}");
        }
        // The same members listed in another order give the same table.
        let mut shuffled = ensemble(&[0.0, 0.002, -0.002], 5);
        for d in &mut shuffled {
            let (nx, frames) = (2, 2);
            let per = nx * frames;
            let order = [3usize, 0, 4, 1, 2];
            d.members = order.iter().map(|&m| d.members[m].clone()).collect();
            d.heights = order
                .iter()
                .flat_map(|&m| d.heights[m * per..(m + 1) * per].to_vec())
                .collect();
        }
        let srefs: Vec<&Database> = shuffled.iter().collect();
        assert_eq!(noise(&srefs, 0.05).unwrap().2, rows);
        // One database has no spread; another set of members is not an ensemble.
        assert!(noise(&refs[..1], 0.05).is_err());
        let other = ensemble(&[0.0], 4);
        assert!(noise(&[refs[0], &other[0]], 0.05).is_err());
        assert!(noise(&refs, 5.0).is_err(), "a section off the grid");
    }
}
