//! Passing through the database's members between two slices (`mesh.through = "members"`,
//! docs/method.md §5).
//!
//! When adjacent slices hold members far apart in the sweep (a steep target at α = 1), the
//! database holds simulations of what lies between them: the members whose swept values lie
//! on the segment between the two slices' members. Each becomes a slice of its own at the
//! fraction of that segment where its values lie, so the field between the two slices passes
//! through simulated surfaces instead of blending two distant ones. Which members lie between
//! depends only on the members' swept values, never on α or the target.

use serde::{Deserialize, Serialize};

use super::stack::MIN_KNOT_GAP;

/// What the field between two slices passes through ([`super::MeshParams::through`]).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Through {
    /// Nothing: the two slices' fields are blended (TOML `"none"`, the paper's).
    None,
    /// The database members between the two slices' members (TOML `"members"`, the
    /// default).
    #[default]
    Members,
}

impl Through {
    pub(super) fn is_none(&self) -> bool {
        *self == Through::None
    }
}

/// Where a member lies in its database's sweep: its numeric swept values, and the ones in
/// text, which have no order (a member lies between two others only where their text values
/// are all the same).
#[derive(Clone, Debug, PartialEq)]
pub struct Place {
    /// The values that read as finite numbers, in the order the name gives them.
    pub numbers: Vec<f64>,
    /// The others.
    pub texts: Vec<String>,
}

/// Each member's place in the sweep, from its name as the selection gives it
/// (`column_height=0.3`, several parameters separated by `,`, zipped ones by `+`). `None`
/// when the names do not all name the same parameters, each a number in every member or in
/// none, so members cannot be placed against each other.
pub fn positions(names: &[String]) -> Option<Vec<Place>> {
    let mut shape: Option<(Vec<&str>, Vec<bool>)> = None;
    let mut out = Vec::with_capacity(names.len());
    for name in names {
        let (mut labels, mut numeric, mut place) = (
            Vec::new(),
            Vec::new(),
            Place {
                numbers: Vec::new(),
                texts: Vec::new(),
            },
        );
        for part in name.split(',') {
            let (label, text) = part.split_once('=')?;
            labels.push(label);
            for v in text.split('+') {
                match v.parse::<f64>() {
                    Ok(x) if x.is_finite() => {
                        numeric.push(true);
                        place.numbers.push(x);
                    }
                    _ => {
                        numeric.push(false);
                        place.texts.push(v.to_string());
                    }
                }
            }
        }
        match &shape {
            Some((l, n)) if *l != labels || *n != numeric => return None,
            Some(_) => {}
            None => shape = Some((labels, numeric)),
        }
        out.push(place);
    }
    (!out.first()?.numbers.is_empty()).then_some(out)
}

/// The members, other than `a` and `b`, whose numeric values lie on the segment from member
/// `a`'s to member `b`'s in `places`, and whose text values are theirs (none when `a` and `b`
/// differ in one): with each its fraction t in (0, 1) along it, in increasing order. Each
/// number counts in units of its range over the members, and a member counts as on the
/// segment within 10⁻⁹ of that. Fractions closer than [`MIN_KNOT_GAP`] to 0, to 1 or to the
/// previous one are left out (members with the same values).
pub fn between(places: &[Place], a: usize, b: usize) -> Vec<(f64, usize)> {
    let Some(width) = places.first().map(|p| p.numbers.len()) else {
        return Vec::new();
    };
    if a == b || a >= places.len() || b >= places.len() || places[a].texts != places[b].texts {
        return Vec::new();
    }
    let range: Vec<f64> = (0..width)
        .map(|k| {
            let (lo, hi) = places
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |m, p| {
                    (m.0.min(p.numbers[k]), m.1.max(p.numbers[k]))
                });
            if hi > lo { hi - lo } else { 1.0 }
        })
        .collect();
    let norm = |m: usize| -> Vec<f64> {
        (0..width)
            .map(|k| places[m].numbers[k] / range[k])
            .collect()
    };
    let (pa, pb) = (norm(a), norm(b));
    let d: Vec<f64> = pa.iter().zip(&pb).map(|(x, y)| y - x).collect();
    let dd: f64 = d.iter().map(|x| x * x).sum();
    if dd == 0.0 {
        return Vec::new();
    }
    let mut on: Vec<(f64, usize)> = (0..places.len())
        .filter(|&m| m != a && m != b && places[m].texts == places[a].texts)
        .filter_map(|m| {
            let pm = norm(m);
            let t = pm
                .iter()
                .zip(&pa)
                .zip(&d)
                .map(|((x, y), e)| (x - y) * e)
                .sum::<f64>()
                / dd;
            let off = pm
                .iter()
                .zip(&pa)
                .zip(&d)
                .map(|((x, y), e)| (x - y - t * e).abs())
                .fold(0.0, f64::max);
            (off <= 1e-9 && (MIN_KNOT_GAP..=1.0 - MIN_KNOT_GAP).contains(&t)).then_some((t, m))
        })
        .collect();
    on.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
    let mut kept: Vec<(f64, usize)> = Vec::with_capacity(on.len());
    for k in on {
        if kept.last().is_none_or(|l| k.0 - l.0 >= MIN_KNOT_GAP) {
            kept.push(k);
        }
    }
    kept
}

/// `t` moved onto the sample plane of a stack of `z_cells` cells per interval that it lies
/// within 10⁻⁹ of, so a member whose values lie half way shows its own field on the middle
/// plane although its fraction came out of a division a rounding unit off.
pub fn snap(t: f64, z_cells: usize) -> f64 {
    let zc = z_cells.max(1) as f64;
    let r = (t * zc).round();
    if (t - r / zc).abs() < 1e-9 { r / zc } else { t }
}

/// Which of one interval's members (at fractions `ts`, increasing) a stack of `z_cells`
/// cells per interval uses: the two around each sample plane between the slices, found as
/// [`super::stack::through_planes`] finds them, and with `wide` (a blend whose slopes at a
/// member involve its neighbours: `z_blend = "cubic"`) their neighbours too, and the first and
/// last member (the slices' neighbours). The others never reach a sample plane, so they need
/// not be loaded: the planes are the same without them.
pub fn used(ts: &[f64], z_cells: usize, wide: bool) -> Vec<bool> {
    let zc = z_cells.max(1);
    let reach = wide as usize;
    let mut keep = vec![false; ts.len()];
    for r in 1..zc {
        let t = r as f64 / zc as f64;
        let j = ts.partition_point(|&k| k < t);
        let (lo, hi) = (j.saturating_sub(1 + reach), (j + 1 + reach).min(ts.len()));
        keep[lo..hi].iter_mut().for_each(|k| *k = true);
    }
    if wide && !ts.is_empty() {
        keep[0] = true;
        keep[ts.len() - 1] = true;
    }
    keep
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    fn place(numbers: &[f64], texts: &[&str]) -> Place {
        Place {
            numbers: numbers.to_vec(),
            texts: texts.iter().map(|s| s.to_string()).collect(),
        }
    }

    #[test]
    fn names_give_the_members_values() {
        assert_eq!(
            positions(&names(&["h=0.3", "h=0.25"])),
            Some(vec![place(&[0.3], &[]), place(&[0.25], &[])])
        );
        assert_eq!(
            positions(&names(&["h=0.3,w=2", "h=0.35,w=1"])),
            Some(vec![place(&[0.3, 2.0], &[]), place(&[0.35, 1.0], &[])])
        );
        assert_eq!(
            positions(&names(&["a+b=0.3+4"])),
            Some(vec![place(&[0.3, 4.0], &[])])
        );
        assert_eq!(
            positions(&names(&["h=0.3,s=mixed", "h=0.35,s=standard"])),
            Some(vec![
                place(&[0.3], &["mixed"]),
                place(&[0.35], &["standard"])
            ])
        );
        for bad in [
            &["h=0.3", "h=tall"][..],
            &["h=0.3", "w=0.3"],
            &["h=0.3", "h=0.3,w=1"],
            &["s=mixed", "s=standard"],
            &["grid"],
            &["h=inf"],
            &[],
        ] {
            assert_eq!(positions(&names(bad)), None, "{bad:?}");
        }
    }

    /// Swept in a number and a text: members lie between two others only with their text.
    #[test]
    fn members_lie_between_only_where_their_text_values_agree() {
        let mut p = Vec::new();
        for s in ["mixed", "standard"] {
            for h in [0.1, 0.12, 0.14] {
                p.push(place(&[h], &[s]));
            }
        }
        assert_eq!(
            between(&p, 0, 2).iter().map(|k| k.1).collect::<Vec<_>>(),
            [1]
        );
        assert_eq!(
            between(&p, 3, 5).iter().map(|k| k.1).collect::<Vec<_>>(),
            [4]
        );
        assert!(between(&p, 0, 5).is_empty(), "another text value");
    }

    #[test]
    fn a_fraction_a_rounding_unit_off_a_plane_is_on_it() {
        assert_eq!(snap(0.5000000000000012, 4), 0.5);
        assert_eq!(snap(0.2499999999999999, 4), 0.25);
        assert_eq!(snap(0.3, 4), 0.3);
        assert_eq!(snap(1.0 / 3.0, 3), 1.0 / 3.0);
    }

    #[test]
    fn the_members_between_two_lie_in_order_at_their_fractions() {
        let p: Vec<Place> = [0.25, 0.3, 0.35, 0.4, 0.45, 0.5]
            .iter()
            .map(|&h| place(&[h], &[]))
            .collect();
        let close = |got: Vec<(f64, usize)>, want: &[(f64, usize)]| {
            assert_eq!(got.len(), want.len(), "{got:?}");
            for (g, w) in got.iter().zip(want) {
                assert_eq!(g.1, w.1);
                assert!((g.0 - w.0).abs() < 1e-12, "{got:?}");
            }
        };
        close(between(&p, 1, 4), &[(1.0 / 3.0, 2), (2.0 / 3.0, 3)]);
        // From the taller to the smaller member: the same members, the other way.
        close(between(&p, 4, 1), &[(1.0 / 3.0, 3), (2.0 / 3.0, 2)]);
        close(between(&p, 0, 5), &[(0.2, 1), (0.4, 2), (0.6, 3), (0.8, 4)]);
        assert!(between(&p, 2, 3).is_empty(), "neighbours");
        assert!(between(&p, 2, 2).is_empty(), "one member");
        assert!(between(&p, 2, 9).is_empty(), "no such member");
    }

    /// Two parameters on a 3 × 3 grid: only the members on the segment count, whatever the
    /// parameters' units.
    #[test]
    fn only_members_on_the_segment_lie_between() {
        let mut p = Vec::new();
        for h in [0.2, 0.3, 0.4] {
            for w in [100.0, 200.0, 300.0] {
                p.push(place(&[h, w], &[]));
            }
        }
        // (0.2, 100) to (0.4, 300): the diagonal passes (0.3, 200) only.
        assert_eq!(
            between(&p, 0, 8).iter().map(|k| k.1).collect::<Vec<_>>(),
            [4]
        );
        // (0.2, 100) to (0.2, 300): (0.2, 200).
        assert_eq!(
            between(&p, 0, 2).iter().map(|k| k.1).collect::<Vec<_>>(),
            [1]
        );
        // (0.2, 100) to (0.3, 300): no member on it.
        assert!(between(&p, 0, 5).is_empty());
    }
}
