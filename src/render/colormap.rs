//! Colour maps for scalar values: a perceptual sequential map and a water/air diverging map.
//!
//! The sequential map runs dark violet → blue → teal → green → yellow with lightness rising
//! monotonically, so a value's order reads correctly in greyscale and for common colour-vision
//! deficiencies (the design goals of matplotlib's viridis; the stops below sample that map).
//! The diverging map is for signed distance fields (docs/method.md §5: positive inside water): blue
//! for water, white at the surface, brown for air.

/// Stops of the sequential map at t = 0, 0.1, …, 1 (sRGB).
const SEQUENTIAL: [[u8; 3]; 11] = [
    [68, 1, 84],
    [72, 36, 117],
    [65, 68, 135],
    [53, 95, 141],
    [42, 120, 142],
    [33, 145, 140],
    [34, 168, 132],
    [68, 191, 112],
    [122, 209, 81],
    [189, 223, 38],
    [253, 231, 37],
];

/// Stops of the diverging map at t = 0 (deepest air) … 0.5 (surface) … 1 (deepest water).
const DIVERGING: [[u8; 3]; 7] = [
    [110, 62, 18],
    [176, 122, 62],
    [226, 196, 150],
    [248, 248, 246],
    [160, 200, 230],
    [62, 128, 196],
    [18, 52, 120],
];

/// Colour drawn for a missing (non-finite) value.
pub const MISSING: [u8; 3] = [200, 200, 200];

/// Piecewise-linear lookup of `t` in [0, 1] through evenly spaced stops.
fn lookup(stops: &[[u8; 3]], t: f64) -> [u8; 3] {
    if !t.is_finite() {
        return MISSING;
    }
    let n = stops.len() - 1;
    let x = t.clamp(0.0, 1.0) * n as f64;
    let i = (x.floor() as usize).min(n - 1);
    let f = x - i as f64;
    let (a, b) = (stops[i], stops[i + 1]);
    let mut out = [0u8; 3];
    for k in 0..3 {
        out[k] = (a[k] as f64 + (b[k] as f64 - a[k] as f64) * f).round() as u8;
    }
    out
}

/// The sequential map at `t` in [0, 1] (clamped); grey for a non-finite `t`.
pub fn sequential(t: f64) -> [u8; 3] {
    lookup(&SEQUENTIAL, t)
}

/// The diverging map at `t` in [0, 1] (clamped): 0 air (brown), 0.5 surface (white),
/// 1 water (blue); grey for a non-finite `t`.
pub fn diverging(t: f64) -> [u8; 3] {
    lookup(&DIVERGING, t)
}

/// A validated value range for colour mapping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValueRange {
    /// Value drawn at the low end of the map.
    pub lo: f64,
    /// Value drawn at the high end of the map.
    pub hi: f64,
}

impl ValueRange {
    /// `requested` when it is finite and increasing; otherwise the range of the finite
    /// `values`, widened around a constant value so the map stays defined; `[0, 1]` when
    /// there is no finite value.
    pub fn resolve(requested: (f64, f64), values: impl Iterator<Item = f64>) -> ValueRange {
        let (lo, hi) = requested;
        if lo.is_finite() && hi.is_finite() && hi > lo {
            return ValueRange { lo, hi };
        }
        let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in values.filter(|v| v.is_finite()) {
            min = min.min(v);
            max = max.max(v);
        }
        if min > max {
            return ValueRange { lo: 0.0, hi: 1.0 };
        }
        if max > min {
            return ValueRange { lo: min, hi: max };
        }
        let pad = if min == 0.0 { 1.0 } else { min.abs() * 0.1 };
        ValueRange {
            lo: min - pad,
            hi: max + pad,
        }
    }

    /// Position of `v` in the sequential map, 0 at `lo`, 1 at `hi` (unclamped, NaN stays NaN).
    pub fn unit(&self, v: f64) -> f64 {
        (v - self.lo) / (self.hi - self.lo)
    }

    /// Position of `v` in the diverging map: 0.5 at zero (the surface of a signed distance
    /// field) when the range straddles zero, each side scaled by its own extent; otherwise
    /// 0.5 at the middle of the range.
    pub fn diverging_unit(&self, v: f64) -> f64 {
        let centre = if self.lo < 0.0 && self.hi > 0.0 {
            0.0
        } else {
            0.5 * (self.lo + self.hi)
        };
        if v >= centre {
            0.5 + 0.5 * (v - centre) / (self.hi - centre)
        } else {
            0.5 - 0.5 * (centre - v) / (centre - self.lo)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative luminance proxy (Rec. 709 weights on sRGB bytes).
    fn luma(c: [u8; 3]) -> f64 {
        0.2126 * c[0] as f64 + 0.7152 * c[1] as f64 + 0.0722 * c[2] as f64
    }

    #[test]
    fn sequential_lightness_rises_monotonically() {
        let mut prev = -1.0;
        for i in 0..=100 {
            let l = luma(sequential(i as f64 / 100.0));
            assert!(l > prev, "lightness falls at t = {}", i as f64 / 100.0);
            prev = l;
        }
        assert_eq!(sequential(-5.0), SEQUENTIAL[0]);
        assert_eq!(sequential(5.0), SEQUENTIAL[10]);
        assert_eq!(sequential(f64::NAN), MISSING);
    }

    #[test]
    fn diverging_is_white_at_the_surface_blue_in_water_brown_in_air() {
        let r = ValueRange { lo: -1.0, hi: 3.0 };
        assert_eq!(r.diverging_unit(0.0), 0.5);
        assert_eq!(r.diverging_unit(3.0), 1.0);
        assert_eq!(r.diverging_unit(-1.0), 0.0);
        let w = diverging(r.diverging_unit(2.0));
        assert!(w[2] > w[0], "water should be blue, got {w:?}");
        let a = diverging(r.diverging_unit(-0.7));
        assert!(a[0] > a[2], "air should be brown, got {a:?}");
        let s = diverging(0.5);
        assert!(s.iter().all(|&c| c > 240));
    }

    #[test]
    fn ranges_resolve_sensibly() {
        let r = ValueRange::resolve((0.0, 2.0), [5.0].into_iter());
        assert_eq!((r.lo, r.hi), (0.0, 2.0));
        let r = ValueRange::resolve((1.0, 1.0), [3.0, f64::NAN, -1.0].into_iter());
        assert_eq!((r.lo, r.hi), (-1.0, 3.0));
        let r = ValueRange::resolve((f64::NAN, 0.0), [2.0, 2.0].into_iter());
        assert!(r.lo < 2.0 && r.hi > 2.0);
        let r = ValueRange::resolve((0.0, 0.0), [0.0].into_iter());
        assert_eq!((r.lo, r.hi), (-1.0, 1.0));
        let r = ValueRange::resolve((0.0, 0.0), std::iter::empty());
        assert_eq!((r.lo, r.hi), (0.0, 1.0));
    }
}
