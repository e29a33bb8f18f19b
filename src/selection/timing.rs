//! Time alignment of slices (beyond the paper: its future work, docs/method.md §7) and the quality
//! metrics of a selection (what the paper judges by eye in its Fig. 7, docs/method.md §6).
//!
//! Members' waves travel at different speeds, so with every slice playing its member from t = 0
//! the slices reach the cross-section at different instants and the drawn shape never appears
//! at once. Alignment plays slice i's member shifted in time by `shift_i` seconds (output time t
//! shows the member at `t + shift_i`), chosen so that every slice's wave arrives at the
//! cross-section at the same output instant.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::Inputs;

/// The instant the wave arrives at the cross-section in one member's series h(s, t).
///
/// Definition: let `base = h(s, t_0)` (the level before the wave, e.g. still water) and
/// `peak = max_t h(s, t)` (H of eq. 4). The arrival is the first instant h rises to
/// `base + fraction · (peak - base)`, linearly interpolated between the two frames around the
/// crossing, so it is not quantised to frames. `fraction = 1` gives the first time of the peak.
/// A fraction of the peak rather than the peak itself is the default because a breaking crest
/// is ragged: the time of its maximum jumps, the time its front passes does not.
///
/// `None` when the series never rises above its first value (no wave arrives at s during the
/// member, or it is already there at the first frame), or the lengths differ or are 0.
pub fn arrival(times: &[f64], series: &[f64], fraction: f64) -> Option<f64> {
    if times.is_empty() || times.len() != series.len() {
        return None;
    }
    let base = series[0];
    let peak = series.iter().cloned().fold(base, f64::max);
    if base.is_nan() || peak.is_nan() || peak <= base {
        return None;
    }
    // The min keeps rounding from lifting the level above the peak (fraction = 1).
    let level = (base + fraction * (peak - base)).min(peak);
    // level > base = series[0] for fraction > 0, so the crossing frame j is ≥ 1.
    let j = series.iter().position(|&x| x >= level)?;
    if j == 0 {
        return Some(times[0]);
    }
    let (x0, x1) = (series[j - 1], series[j]);
    let u = (level - x0) / (x1 - x0);
    Some(times[j - 1] + u * (times[j] - times[j - 1]))
}

/// The frame index a slice shows at output time `t` when it plays its member shifted by
/// `shift` seconds: the frame whose time is nearest to `t + shift` (halfway → the earlier one).
/// Before the first frame it holds the first frame, after the last frame the last one; NaN
/// gives the first frame; empty `times` gives 0. `times` must increase (unchecked here;
/// [`crate::selection::select`] checks it).
///
/// Nearest rather than floor because shifts come from interpolated arrivals: a shift that should
/// be a whole number of frames may be off by one rounding unit, which floor would turn into a
/// whole frame.
pub fn member_time(times: &[f64], t: f64, shift: f64) -> usize {
    let u = t + shift;
    let Some(&last) = times.last() else {
        return 0;
    };
    if u.is_nan() || u <= times[0] {
        return 0;
    }
    if u >= last {
        return times.len() - 1;
    }
    // times[j - 1] <= u < times[j], 1 <= j <= len - 1.
    let j = times.partition_point(|&x| x <= u).clamp(1, times.len() - 1);
    if u - times[j - 1] <= times[j] - u {
        j - 1
    } else {
        j
    }
}

/// Shifts for `align = "arrival"`: `shift_i = arrival(d(i)) - reference`, where the reference is
/// the arrival of the fixed slice's member, so the fixed slice plays unshifted and every other
/// slice is moved onto its clock. If the fixed slice's member has no arrival (see [`arrival`]),
/// the reference is that of the nearest slice whose member has one (the left one on a tie);
/// slices whose member has no arrival keep shift 0, and with no arrival at all every shift is 0.
pub fn arrival_shifts(
    times: &[f64],
    section_series: &[Vec<f64>],
    assignment: &[usize],
    fixed: usize,
    fraction: f64,
) -> Vec<f64> {
    let all = member_arrival_shifts(times, section_series, assignment, fixed, fraction);
    assignment.iter().map(|&m| all[m]).collect()
}

/// The arrival the slices' clock starts from: the fixed slice's, or the nearest slice's that
/// has one (the left one on a tie).
fn arrival_reference(arrivals: &[Option<f64>], fixed: usize) -> Option<f64> {
    let l = arrivals.len();
    (0..l)
        .flat_map(|r| [fixed.checked_sub(r), fixed.checked_add(r)])
        .flatten()
        .filter(|&i| i < l)
        .find_map(|i| arrivals[i])
}

/// Every member's shift on the clock [`arrival_shifts`] sets for the slices (the same
/// reference): what a member passed through between two slices plays at (`mesh.through`).
/// A member with no arrival, or every member when no slice has one, gets 0, as a slice does.
pub fn member_arrival_shifts(
    times: &[f64],
    section_series: &[Vec<f64>],
    assignment: &[usize],
    fixed: usize,
    fraction: f64,
) -> Vec<f64> {
    let of_slices: Vec<Option<f64>> = assignment
        .iter()
        .map(|&m| arrival(times, &section_series[m], fraction))
        .collect();
    let Some(r) = arrival_reference(&of_slices, fixed) else {
        return vec![0.0; section_series.len()];
    };
    section_series
        .iter()
        .map(|s| arrival(times, s, fraction).map_or(0.0, |a| a - r))
        .collect()
}

/// How well a selection realises the target, for comparing α, methods and alignment.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct Metrics {
    /// RMS over slices of `H_{d(i)}(s) - T(i)`, metres: how well the members' maximum heights
    /// (eq. 4) follow the target, whenever each is reached (what the paper's Fig. 7 plots).
    pub peak_error: f64,
    /// Minimum over output instants t (the frame times) of the RMS over slices of
    /// `h_{d(i)}(s, t + shift_i) - T(i)`, metres: how close the wave comes to the drawn shape at
    /// one instant (the paper's "unreached parts").
    pub simultaneous_error: f64,
    /// The output instant t (seconds) of `simultaneous_error`; the earliest on a tie.
    pub simultaneous_time: f64,
    /// Seam measure at the cross-section, metres: the mean over output frames and adjacent
    /// slice pairs of `|h_{d(i)}(s, t + shift_i) - h_{d(i+1)}(s, t + shift_{i+1})|`, how far
    /// apart neighbouring slices' water surfaces are where the edit is judged (for a column of
    /// water the distance between their signed distance fields along the section line).
    /// Interpolation (docs/method.md §5) must bridge this difference. 0 with a single slice.
    pub seam: f64,
    /// The same over the whole tank: the mean over output frames, adjacent slice pairs and
    /// grid columns a of `|h_{d(i)}(a, t + shift_i) - h_{d(i+1)}(a, t + shift_{i+1})|`. Time
    /// alignment matches the slices at the section, not behind it, so this one can grow when
    /// `seam` falls.
    pub seam_field: f64,
}

/// Computes [`Metrics`] for an assignment with its per-slice targets and shifts. Frames for
/// `t + shift` come from [`member_time`]. Inputs must be consistent (as `select` checks).
pub fn metrics(inputs: &Inputs, assignment: &[usize], targets: &[f64], shifts: &[f64]) -> Metrics {
    let l = assignment.len();
    let times = inputs.times;
    let nt = times.len();
    let nx = inputs.nx;
    let rms = |sq: f64| (sq / l as f64).sqrt();

    let peak_error = rms(assignment
        .iter()
        .zip(targets)
        .map(|(&m, &t)| (inputs.section_heights[m] - t).powi(2))
        .sum());

    let frames_at = |f: usize| -> Vec<usize> {
        shifts
            .iter()
            .map(|&sh| member_time(times, times[f], sh))
            .collect()
    };

    let mut simultaneous_error = f64::INFINITY;
    let mut simultaneous_time = times.first().copied().unwrap_or(0.0);
    for f in 0..nt {
        let frames = frames_at(f);
        let e = rms((0..l)
            .map(|i| (inputs.section_series[assignment[i]][frames[i]] - targets[i]).powi(2))
            .sum());
        if e < simultaneous_error {
            simultaneous_error = e;
            simultaneous_time = times[f];
        }
    }

    // Per-frame sums in parallel, added in frame order: the same bits for any thread count.
    let pairs = l.saturating_sub(1);
    let seam = if pairs == 0 || nt == 0 {
        0.0
    } else {
        let mut sum = 0.0f64;
        for f in 0..nt {
            let frames = frames_at(f);
            for i in 0..pairs {
                let a = inputs.section_series[assignment[i]][frames[i]];
                let b = inputs.section_series[assignment[i + 1]][frames[i + 1]];
                sum += (a - b).abs();
            }
        }
        sum / (nt * pairs) as f64
    };
    let seam_field = if pairs == 0 || nt == 0 || nx == 0 {
        0.0
    } else {
        let per_frame: Vec<f64> = (0..nt)
            .into_par_iter()
            .map(|f| {
                let frames = frames_at(f);
                let row = |i: usize| {
                    let start = (assignment[i] * nt + frames[i]) * nx;
                    &inputs.heights[start..start + nx]
                };
                let mut sum = 0.0f64;
                for i in 0..pairs {
                    // Same member at the same frame: the pair contributes exactly 0.
                    if assignment[i] == assignment[i + 1] && frames[i] == frames[i + 1] {
                        continue;
                    }
                    sum += abs_diff_sum(row(i), row(i + 1));
                }
                sum
            })
            .collect();
        per_frame.iter().sum::<f64>() / (nt * pairs * nx) as f64
    };

    Metrics {
        peak_error,
        simultaneous_error,
        simultaneous_time,
        seam,
        seam_field,
    }
}

/// `Σ_a |x_a - y_a|` in f64. Eight accumulators in a fixed order break the add chain so the
/// loop vectorises; the order does not depend on anything but the length, so results are
/// reproducible.
fn abs_diff_sum(x: &[f32], y: &[f32]) -> f64 {
    const LANES: usize = 8;
    let mut acc = [0.0f64; LANES];
    let xs = x.chunks_exact(LANES);
    let ys = y.chunks_exact(LANES);
    let tail: f64 = xs
        .remainder()
        .iter()
        .zip(ys.remainder())
        .map(|(&a, &b)| (a as f64 - b as f64).abs())
        .sum();
    for (a, b) in xs.zip(ys) {
        for k in 0..LANES {
            acc[k] += (a[k] as f64 - b[k] as f64).abs();
        }
    }
    acc.iter().sum::<f64>() + tail
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn abs_diff_sum_matches_a_plain_sum() {
        for len in [0, 3, 8, 13, 64] {
            let x: Vec<f32> = (0..len).map(|i| (i as f32 * 0.37).sin()).collect();
            let y: Vec<f32> = (0..len).map(|i| (i as f32 * 0.11).cos()).collect();
            let plain: f64 = x
                .iter()
                .zip(&y)
                .map(|(&a, &b)| (a as f64 - b as f64).abs())
                .sum();
            assert!((abs_diff_sum(&x, &y) - plain).abs() < 1e-12, "{len}");
        }
    }

    #[test]
    fn member_time_picks_the_nearest_frame_and_clamps() {
        let times = [0.0, 0.1, 0.2, 0.3];
        assert_eq!(member_time(&times, 0.0, 0.0), 0);
        assert_eq!(member_time(&times, 0.1, 0.0), 1);
        assert_eq!(member_time(&times, 0.1, 0.04), 1);
        assert_eq!(member_time(&times, 0.1, 0.06), 2);
        // Halfway goes to the earlier frame.
        assert_eq!(member_time(&[0.0, 1.0], 0.5, 0.0), 0);
        // A whole-frame shift off by rounding still lands on that frame.
        assert_eq!(member_time(&times, 0.1, 0.2 - 1e-15), 3);
        assert_eq!(member_time(&times, 0.1, 0.1 + 1e-15), 2);
        assert_eq!(member_time(&times, 0.1, 0.1 - 1e-15), 2);
        // Clamping.
        assert_eq!(member_time(&times, 0.0, -5.0), 0);
        assert_eq!(member_time(&times, 0.3, 5.0), 3);
        assert_eq!(member_time(&times, f64::NAN, 0.0), 0);
        assert_eq!(member_time(&[], 1.0, 0.0), 0);
        assert_eq!(member_time(&[2.0], 1.0, 0.0), 0);
        assert_eq!(member_time(&[2.0], 3.0, 0.0), 0);
    }

    #[test]
    fn arrival_is_the_interpolated_fraction_crossing() {
        let times = [0.0, 1.0, 2.0, 3.0, 4.0];
        let series = [0.2, 0.2, 0.6, 1.0, 0.4];
        // base 0.2, peak 1.0: half level 0.6 is reached exactly at frame 2.
        assert!((arrival(&times, &series, 0.5).unwrap() - 2.0).abs() < 1e-12);
        // 0.25 → level 0.4, halfway between frames 1 and 2.
        assert!((arrival(&times, &series, 0.25).unwrap() - 1.5).abs() < 1e-12);
        // 1 → the peak frame.
        assert!((arrival(&times, &series, 1.0).unwrap() - 3.0).abs() < 1e-12);
        // No rise: no arrival.
        assert_eq!(arrival(&times, &[0.3; 5], 0.5), None);
        assert_eq!(arrival(&times, &[1.0, 0.8, 0.5, 0.2, 0.1], 0.5), None);
        assert_eq!(arrival(&times, &[0.0; 3], 0.5), None);
        assert_eq!(arrival(&[], &[], 0.5), None);
    }

    #[test]
    fn arrival_of_shifted_copies_differs_by_the_shift() {
        let dt = 1.0 / 60.0;
        let times: Vec<f64> = (0..120).map(|f| f as f64 * dt).collect();
        let wave = |f: usize, delay: usize| {
            let x = (f as f64 - 30.0 - delay as f64) / 6.0;
            0.1 + 0.3 * (-x * x).exp()
        };
        let a0 = arrival(
            &times,
            &(0..120).map(|f| wave(f, 0)).collect::<Vec<_>>(),
            0.5,
        )
        .unwrap();
        let a7 = arrival(
            &times,
            &(0..120).map(|f| wave(f, 7)).collect::<Vec<_>>(),
            0.5,
        )
        .unwrap();
        assert!((a7 - a0 - 7.0 * dt).abs() < 1e-12, "{}", (a7 - a0) / dt);
    }

    #[test]
    fn shifts_fall_back_when_the_reference_has_no_arrival() {
        let times = [0.0, 1.0, 2.0, 3.0];
        let series = vec![
            vec![0.0, 0.0, 0.0, 0.0], // never rises
            vec![0.0, 1.0, 0.0, 0.0], // arrives at 1 (fraction 1)
            vec![0.0, 0.0, 1.0, 0.0], // arrives at 2
        ];
        assert_eq!(
            arrival_shifts(&times, &series, &[1, 2, 0], 0, 1.0),
            vec![0.0, 1.0, 0.0]
        );
        // Fixed slice 2 has member 0 (no arrival): nearest with one is slice 1 (member 2).
        assert_eq!(
            arrival_shifts(&times, &series, &[1, 2, 0], 2, 1.0),
            vec![-1.0, 0.0, 0.0]
        );
        // Equal distance: the left slice is the reference.
        assert_eq!(
            arrival_shifts(&times, &series, &[1, 0, 2], 1, 1.0),
            vec![0.0, 0.0, 1.0]
        );
        assert_eq!(
            arrival_shifts(&times, &series, &[0, 0], 1, 1.0),
            vec![0.0, 0.0]
        );
    }
}
