//! Target shapes along z: the curve the user draws on the cross-section plane (docs/method.md §4).
//!
//! A target maps a lateral position z (metres, `0..=width` across the scene) to the height the
//! wave should reach there, T(z). It is sampled at the slice positions to give T(i) of eq. 6.
//!
//! TOML forms (one inline table, exactly one of `points` or `preset`):
//!
//! ```toml
//! target = { points = [[0.0, 0.30], [0.5, 0.45], [1.0, 0.30]] }   # polyline, (z, h) in metres
//! target = { preset = "flat", height = 0.4 }
//! target = { preset = "ramp", from = 0.3, to = 0.5 }               # linear over 0..=width
//! target = { preset = "bump", base = 0.3, peak = 0.5, center = 0.5, width = 0.4 }
//! ```
//!
//! The representation is an explicit table parsed by hand rather than an untagged enum, so a
//! mistake yields a message naming the offending key instead of "did not match any variant".

use serde::{Deserialize, Serialize};

use crate::params::{Invalid, check_positive};

/// The most points a `{ points = [...] }` target may have.
pub const MAX_POINTS: usize = 10_000;

/// Target height along z (docs/method.md §4, T of eq. 6). All lengths and heights in metres.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(try_from = "RawTarget", into = "RawTarget")]
pub enum Target {
    /// `{ points = [[z, h], ...] }`: piecewise linear through the points, whose z must increase
    /// strictly. Beyond the first and last point the curve stays constant at that point's height
    /// (a user who draws only part of the width means "keep going like this", not "extrapolate").
    /// One point gives a constant target.
    Points(Vec<[f64; 2]>),
    /// `{ preset = "flat", height = h }`: the same height at every z.
    Flat {
        /// Target height, metres.
        height: f64,
    },
    /// `{ preset = "ramp", from = a, to = b }`: linear from `from` at z = 0 to `to` at
    /// z = scene width.
    Ramp {
        /// Height at z = 0, metres.
        from: f64,
        /// Height at z = width of the scene, metres.
        to: f64,
    },
    /// `{ preset = "bump", base, peak, center, width }`: `base` everywhere except a smooth
    /// raised-cosine bump `base + (peak - base) cos²(π (z - center) / width)` on
    /// `|z - center| < width / 2`; `width` is the bump's full support (its full width at half
    /// height is `width / 2`). `peak < base` gives a dip.
    Bump {
        /// Height away from the bump, metres.
        base: f64,
        /// Height at `center`, metres.
        peak: f64,
        /// z of the bump's top, metres.
        center: f64,
        /// Full support of the bump along z, metres (> 0).
        width: f64,
    },
}

impl Target {
    /// T(z): the target height at lateral position `z`; `scene_width` is the scene's lateral
    /// extent (used by `ramp`). Never panics; a target that fails [`Target::validate`] may give
    /// NaN.
    pub fn height_at(&self, z: f64, scene_width: f64) -> f64 {
        match self {
            Target::Points(points) => polyline(points, z),
            Target::Flat { height } => *height,
            Target::Ramp { from, to } => {
                let u = if scene_width > 0.0 {
                    (z / scene_width).clamp(0.0, 1.0)
                } else {
                    0.5
                };
                from + (to - from) * u
            }
            Target::Bump {
                base,
                peak,
                center,
                width,
            } => {
                let r = (z - center) / width;
                if r.abs() < 0.5 {
                    let c = (std::f64::consts::PI * r).cos();
                    base + (peak - base) * c * c
                } else {
                    *base
                }
            }
        }
    }

    /// Checks values: finite numbers, polyline z strictly increasing, bump width > 0. `path` is
    /// the key of the target table (e.g. `target`).
    pub fn validate(&self, path: &str) -> Result<(), Invalid> {
        let finite = |key: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(Invalid::new(
                    format!("{path}.{key}"),
                    format!("must be a finite number, got {v}"),
                ))
            }
        };
        match self {
            Target::Points(points) => {
                if points.is_empty() {
                    return Err(Invalid::new(
                        format!("{path}.points"),
                        "needs at least one [z, h] point",
                    ));
                }
                if points.len() > MAX_POINTS {
                    return Err(Invalid::new(
                        format!("{path}.points"),
                        format!(
                            "has {} points, more than the {MAX_POINTS} accepted: draw the shape \
                             with fewer points (the target is sampled only at the slices)",
                            points.len()
                        ),
                    ));
                }
                for (j, p) in points.iter().enumerate() {
                    if !p[0].is_finite() || !p[1].is_finite() {
                        return Err(Invalid::new(
                            format!("{path}.points[{j}]"),
                            format!(
                                "must be two finite numbers [z, h], got [{}, {}]",
                                p[0], p[1]
                            ),
                        ));
                    }
                    if j > 0 && p[0] <= points[j - 1][0] {
                        return Err(Invalid::new(
                            format!("{path}.points[{j}]"),
                            format!(
                                "z must increase strictly along the polyline, got {} after {}",
                                p[0],
                                points[j - 1][0]
                            ),
                        ));
                    }
                }
                Ok(())
            }
            Target::Flat { height } => finite("height", *height),
            Target::Ramp { from, to } => {
                finite("from", *from)?;
                finite("to", *to)
            }
            Target::Bump {
                base,
                peak,
                center,
                width,
            } => {
                finite("base", *base)?;
                finite("peak", *peak)?;
                finite("center", *center)?;
                check_positive(&format!("{path}.width"), *width)
            }
        }
    }
}

/// Piecewise-linear interpolation with constant extension beyond the ends.
fn polyline(points: &[[f64; 2]], z: f64) -> f64 {
    let (Some(first), Some(last)) = (points.first(), points.last()) else {
        return f64::NAN;
    };
    if z.is_nan() || z <= first[0] {
        return first[1];
    }
    if z >= last[0] {
        return last[1];
    }
    // First point strictly right of z; with increasing z it lies in 1..len. The clamp keeps an
    // unvalidated (non-monotone) polyline from indexing out of range.
    let j = points
        .partition_point(|p| p[0] <= z)
        .clamp(1, points.len() - 1);
    let (a, b) = (points[j - 1], points[j]);
    let dz = b[0] - a[0];
    if dz.is_nan() || dz <= 0.0 {
        return b[1];
    }
    a[1] + (b[1] - a[1]) * ((z - a[0]) / dz)
}

/// The TOML table as written; converted to [`Target`] with key-specific messages.
#[derive(Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawTarget {
    // Vec rather than [f64; 2]: the TOML deserializer silently drops extra array elements
    // when filling a fixed-size array, so the pair length is checked by hand.
    #[serde(skip_serializing_if = "Option::is_none")]
    points: Option<Vec<Vec<f64>>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    preset: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    height: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    from: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    to: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    base: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    peak: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    center: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    width: Option<f64>,
}

/// Why a target table does not describe a target (shown by serde as a custom error).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct TargetSyntaxError(String);

const FORMS: &str = "give `points = [[z, h], ...]` or `preset = \"flat\" | \"ramp\" | \"bump\"`";

impl RawTarget {
    /// Keys present in the table, in declaration order, excluding `points` and `preset`.
    fn numeric_keys(&self) -> Vec<&'static str> {
        [
            ("height", self.height),
            ("from", self.from),
            ("to", self.to),
            ("base", self.base),
            ("peak", self.peak),
            ("center", self.center),
            ("width", self.width),
        ]
        .into_iter()
        .filter_map(|(k, v)| v.map(|_| k))
        .collect()
    }
}

impl TryFrom<RawTarget> for Target {
    type Error = TargetSyntaxError;

    fn try_from(raw: RawTarget) -> Result<Self, Self::Error> {
        let err = |m: String| Err(TargetSyntaxError(m));
        let keys = raw.numeric_keys();
        match (&raw.points, raw.preset.as_deref()) {
            (Some(_), Some(_)) => err(format!(
                "a target takes either `points` or `preset`, not both: {FORMS}"
            )),
            (None, None) => err(format!("the target has no shape: {FORMS}")),
            (Some(points), None) => {
                if let Some(k) = keys.first() {
                    return err(format!(
                        "a polyline target takes only `points`: remove `{k}` (or use a preset)"
                    ));
                }
                points
                    .iter()
                    .enumerate()
                    .map(|(j, p)| match p[..] {
                        [z, h] => Ok([z, h]),
                        _ => Err(TargetSyntaxError(format!(
                            "points[{j}] must be two numbers [z, h], got {}",
                            p.len()
                        ))),
                    })
                    .collect::<Result<Vec<_>, _>>()
                    .map(Target::Points)
            }
            (None, Some(preset)) => {
                let expected: &[&str] = match preset {
                    "flat" => &["height"],
                    "ramp" => &["from", "to"],
                    "bump" => &["base", "peak", "center", "width"],
                    other => {
                        return err(format!(
                            "unknown target preset `{other}`: use `flat`, `ramp` or `bump`, \
                             or give `points = [[z, h], ...]`"
                        ));
                    }
                };
                if let Some(k) = keys.iter().find(|k| !expected.contains(k)) {
                    return err(format!(
                        "preset `{preset}` does not take `{k}`: it takes {}",
                        list(expected)
                    ));
                }
                if let Some(k) = expected.iter().find(|k| !keys.contains(k)) {
                    return err(format!(
                        "preset `{preset}` needs `{k}`: it takes {}",
                        list(expected)
                    ));
                }
                // Every expected key is present (checked just above).
                let g = |v: Option<f64>| v.unwrap_or(f64::NAN);
                Ok(match preset {
                    "flat" => Target::Flat {
                        height: g(raw.height),
                    },
                    "ramp" => Target::Ramp {
                        from: g(raw.from),
                        to: g(raw.to),
                    },
                    _ => Target::Bump {
                        base: g(raw.base),
                        peak: g(raw.peak),
                        center: g(raw.center),
                        width: g(raw.width),
                    },
                })
            }
        }
    }
}

fn list(keys: &[&str]) -> String {
    keys.iter()
        .map(|k| format!("`{k}`"))
        .collect::<Vec<_>>()
        .join(", ")
}

impl From<Target> for RawTarget {
    fn from(t: Target) -> Self {
        let preset = |p: &str| Some(p.to_string());
        match t {
            Target::Points(points) => RawTarget {
                points: Some(points.iter().map(|p| p.to_vec()).collect()),
                ..Default::default()
            },
            Target::Flat { height } => RawTarget {
                preset: preset("flat"),
                height: Some(height),
                ..Default::default()
            },
            Target::Ramp { from, to } => RawTarget {
                preset: preset("ramp"),
                from: Some(from),
                to: Some(to),
                ..Default::default()
            },
            Target::Bump {
                base,
                peak,
                center,
                width,
            } => RawTarget {
                preset: preset("bump"),
                base: Some(base),
                peak: Some(peak),
                center: Some(center),
                width: Some(width),
                ..Default::default()
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Deserialize, Serialize, Debug, PartialEq)]
    struct Wrap {
        target: Target,
    }

    fn parse(s: &str) -> Result<Target, String> {
        toml::from_str::<Wrap>(s)
            .map(|w| w.target)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn polyline_interpolates_linearly_and_extends_constant() {
        let t = parse("target = { points = [[0.2, 1.0], [0.6, 3.0], [1.0, 2.0]] }").unwrap();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(t.height_at(0.4, 1.0), 2.0));
        assert!(close(t.height_at(0.6, 1.0), 3.0));
        assert!(close(t.height_at(0.9, 1.0), 2.25));
        // Constant beyond the ends.
        assert_eq!(t.height_at(0.0, 1.0), 1.0);
        assert_eq!(t.height_at(-5.0, 1.0), 1.0);
        assert_eq!(t.height_at(1.7, 1.0), 2.0);
        let one = Target::Points(vec![[0.5, 0.7]]);
        assert_eq!(one.height_at(0.0, 1.0), 0.7);
        assert_eq!(one.height_at(1.0, 1.0), 0.7);
    }

    #[test]
    fn presets_evaluate_as_documented() {
        let flat = parse("target = { preset = \"flat\", height = 1 }").unwrap();
        assert_eq!(flat, Target::Flat { height: 1.0 });
        assert_eq!(flat.height_at(0.3, 2.0), 1.0);

        let ramp = parse("target = { preset = \"ramp\", from = 0.2, to = 0.6 }").unwrap();
        assert!((ramp.height_at(0.0, 2.0) - 0.2).abs() < 1e-15);
        assert!((ramp.height_at(1.0, 2.0) - 0.4).abs() < 1e-15);
        assert!((ramp.height_at(2.0, 2.0) - 0.6).abs() < 1e-15);

        let bump = parse(
            "target = { preset = \"bump\", base = 0.3, peak = 0.5, center = 0.5, width = 0.4 }",
        )
        .unwrap();
        assert!((bump.height_at(0.5, 1.0) - 0.5).abs() < 1e-15);
        // Half height at a quarter of the support from the centre.
        assert!((bump.height_at(0.6, 1.0) - 0.4).abs() < 1e-12);
        assert!((bump.height_at(0.4, 1.0) - 0.4).abs() < 1e-12);
        assert_eq!(bump.height_at(0.7, 1.0), 0.3);
        assert_eq!(bump.height_at(0.0, 1.0), 0.3);
    }

    #[test]
    fn toml_roundtrip_keeps_every_form() {
        for t in [
            Target::Points(vec![[0.0, 0.1], [1.0, 0.2]]),
            Target::Flat { height: 0.4 },
            Target::Ramp { from: 0.1, to: 0.3 },
            Target::Bump {
                base: 0.3,
                peak: 0.5,
                center: 0.5,
                width: 0.4,
            },
        ] {
            let w = Wrap { target: t };
            let s = toml::to_string(&w).unwrap();
            let back: Wrap = toml::from_str(&s).unwrap();
            assert_eq!(back, w, "{s}");
        }
    }

    #[test]
    fn syntax_errors_name_the_key() {
        let cases = [
            (
                "target = { preset = \"bunp\", height = 1 }",
                "unknown target preset `bunp`",
            ),
            (
                "target = { preset = \"flat\" }",
                "preset `flat` needs `height`",
            ),
            (
                "target = { preset = \"flat\", height = 1, to = 2 }",
                "preset `flat` does not take `to`",
            ),
            (
                "target = { points = [[0, 1]], height = 1 }",
                "a polyline target takes only `points`: remove `height`",
            ),
            (
                "target = { points = [[0, 1]], preset = \"flat\" }",
                "either `points` or `preset`",
            ),
            ("target = { }", "the target has no shape"),
            (
                "target = { preset = \"flat\", hieght = 1 }",
                "unknown field `hieght`",
            ),
            (
                "target = { points = [[0, 1], [0.5, 1, 2]] }",
                "points[1] must be two numbers [z, h], got 3",
            ),
            (
                "target = { points = [[0]] }",
                "points[0] must be two numbers [z, h], got 1",
            ),
        ];
        for (src, want) in cases {
            let e = parse(src).unwrap_err();
            assert!(e.contains(want), "{src}: got {e}");
        }
    }

    #[test]
    fn validation_rejects_bad_values() {
        let bad = [
            (Target::Points(vec![]), "target.points"),
            (
                Target::Points(vec![[0.0, 1.0], [0.0, 2.0]]),
                "target.points[1]",
            ),
            (
                Target::Points(vec![[0.0, 1.0], [f64::NAN, 2.0]]),
                "target.points[1]",
            ),
            (
                Target::Flat {
                    height: f64::INFINITY,
                },
                "target.height",
            ),
            (
                Target::Ramp {
                    from: 0.0,
                    to: f64::NAN,
                },
                "target.to",
            ),
            (
                Target::Bump {
                    base: 0.0,
                    peak: 1.0,
                    center: 0.5,
                    width: 0.0,
                },
                "target.width",
            ),
        ];
        for (t, path) in bad {
            assert_eq!(t.validate("target").unwrap_err().path, path, "{t:?}");
        }
        assert!(
            Target::Points(vec![[0.0, 1.0], [0.5, 2.0]])
                .validate("target")
                .is_ok()
        );
    }

    #[test]
    fn unvalidated_polyline_never_panics() {
        let t = Target::Points(vec![[1.0, 1.0], [0.0, 2.0], [0.5, 3.0]]);
        for z in [-1.0, 0.0, 0.25, 0.5, 0.75, 1.0, 2.0, f64::NAN] {
            let _ = t.height_at(z, 1.0);
        }
        assert!(Target::Points(vec![]).height_at(0.5, 1.0).is_nan());
    }
}
