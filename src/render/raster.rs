//! Raster primitives on [`Image`]: pixels, rectangles, anti-aliased segments and discs.
//!
//! Everything here is single-threaded and uses only `f32`/`f64` arithmetic in a fixed order,
//! so the same calls give the same bytes on every machine and thread count. Anti-aliasing is
//! by analytic coverage: a pixel's alpha is how far its centre lies inside the shape's edge
//! (clamped to one pixel of ramp), which keeps thin plot lines smooth without supersampling.

use super::Image;

/// An integer pixel rectangle `[x0, x1) × [y0, y1)`; drawing calls clip to it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    /// Left edge (inclusive).
    pub x0: i32,
    /// Top edge (inclusive).
    pub y0: i32,
    /// Right edge (exclusive).
    pub x1: i32,
    /// Bottom edge (exclusive).
    pub y1: i32,
}

impl Rect {
    /// The rectangle at (`x`, `y`) of size `w`×`h`.
    pub fn new(x: i32, y: i32, w: i32, h: i32) -> Rect {
        Rect {
            x0: x,
            y0: y,
            x1: x + w.max(0),
            y1: y + h.max(0),
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> i32 {
        (self.x1 - self.x0).max(0)
    }

    /// Height in pixels.
    pub fn height(&self) -> i32 {
        (self.y1 - self.y0).max(0)
    }

    /// The overlap of two rectangles (possibly empty).
    pub fn intersect(&self, o: &Rect) -> Rect {
        Rect {
            x0: self.x0.max(o.x0),
            y0: self.y0.max(o.y0),
            x1: self.x1.min(o.x1),
            y1: self.y1.min(o.y1),
        }
    }

    /// True when no pixel lies inside.
    pub fn is_empty(&self) -> bool {
        self.x1 <= self.x0 || self.y1 <= self.y0
    }
}

/// Blends `fg` over `bg` with coverage `a` in [0, 1], rounding to the nearest byte.
pub fn mix(bg: [u8; 3], fg: [u8; 3], a: f32) -> [u8; 3] {
    let a = a.clamp(0.0, 1.0);
    let mut out = [0u8; 3];
    for k in 0..3 {
        let v = bg[k] as f32 + (fg[k] as f32 - bg[k] as f32) * a;
        out[k] = (v + 0.5).clamp(0.0, 255.0) as u8;
    }
    out
}

impl Image {
    /// The whole image as a clip rectangle.
    pub fn bounds(&self) -> Rect {
        Rect::new(0, 0, self.width as i32, self.height as i32)
    }

    /// The pixel at (`x`, `y`); black outside the image or past the end of a short buffer.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        if x >= self.width || y >= self.height {
            return [0; 3];
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        match self.rgb.get(i..i + 3) {
            Some(p) => [p[0], p[1], p[2]],
            None => [0; 3],
        }
    }

    /// Sets the pixel at (`x`, `y`) if it lies inside the image.
    pub fn put(&mut self, x: i32, y: i32, c: [u8; 3]) {
        if x < 0 || y < 0 || x as u32 >= self.width || y as u32 >= self.height {
            return;
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        if let Some(p) = self.rgb.get_mut(i..i + 3) {
            p.copy_from_slice(&c);
        }
    }

    /// Blends `c` into the pixel at (`x`, `y`) with coverage `a`.
    pub fn blend(&mut self, x: i32, y: i32, c: [u8; 3], a: f32) {
        if a <= 0.0 || x < 0 || y < 0 || x as u32 >= self.width || y as u32 >= self.height {
            return;
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        if let Some(p) = self.rgb.get_mut(i..i + 3) {
            let m = mix([p[0], p[1], p[2]], c, a);
            p.copy_from_slice(&m);
        }
    }

    /// Fills the `w`×`h` rectangle at (`x`, `y`), clipped to the image.
    pub fn fill_rect(&mut self, x: i32, y: i32, w: i32, h: i32, c: [u8; 3]) {
        let r = Rect::new(x, y, w, h).intersect(&self.bounds());
        for yy in r.y0..r.y1 {
            for xx in r.x0..r.x1 {
                self.put(xx, yy, c);
            }
        }
    }

    /// Draws the one-pixel outline of a rectangle.
    pub fn stroke_rect(&mut self, r: Rect, c: [u8; 3]) {
        if r.is_empty() {
            return;
        }
        self.fill_rect(r.x0, r.y0, r.width(), 1, c);
        self.fill_rect(r.x0, r.y1 - 1, r.width(), 1, c);
        self.fill_rect(r.x0, r.y0, 1, r.height(), c);
        self.fill_rect(r.x1 - 1, r.y0, 1, r.height(), c);
    }

    /// Copies `src` with its top-left corner at (`x`, `y`), clipped to this image.
    pub fn blit(&mut self, src: &Image, x: i32, y: i32) {
        for sy in 0..src.height {
            let ty = y + sy as i32;
            if ty < 0 || ty as u32 >= self.height {
                continue;
            }
            for sx in 0..src.width {
                self.put(x + sx as i32, ty, src.pixel(sx, sy));
            }
        }
    }

    /// Draws an anti-aliased segment of width `width` pixels (round caps) from `a` to `b`
    /// (pixel coordinates, pixel centres at +0.5), clipped to `clip`. Non-finite ends draw
    /// nothing.
    pub fn segment(&mut self, clip: Rect, a: (f64, f64), b: (f64, f64), width: f64, c: [u8; 3]) {
        let clip = clip.intersect(&self.bounds());
        let r = (width * 0.5).max(0.25);
        if clip.is_empty() || !(a.0.is_finite() && a.1.is_finite()) {
            return;
        }
        if !(b.0.is_finite() && b.1.is_finite()) {
            return;
        }
        // Clip the centre line to the clip box grown by the pen radius first, so a segment to
        // a far-away point (a value far outside a fixed axis range) costs only its visible part.
        let pad = r + 2.0;
        let Some((a, b)) = clip_segment(
            a,
            b,
            (clip.x0 as f64 - pad, clip.y0 as f64 - pad),
            (clip.x1 as f64 + pad, clip.y1 as f64 + pad),
        ) else {
            return;
        };
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let len2 = dx * dx + dy * dy;
        let ylo = ((a.1.min(b.1) - r - 1.0).floor() as i32).max(clip.y0);
        let yhi = ((a.1.max(b.1) + r + 1.0).ceil() as i32).min(clip.y1 - 1);
        for y in ylo..=yhi {
            let py = y as f64 + 0.5;
            // The x-span of the capsule in this row is inside the x-range of the centre line
            // within the row's band [py - r - 1, py + r + 1], widened by r + 1.
            let (xs0, xs1) = if dy.abs() < 1e-12 {
                (a.0.min(b.0), a.0.max(b.0))
            } else {
                let t0 = ((py - r - 1.0 - a.1) / dy).clamp(0.0, 1.0);
                let t1 = ((py + r + 1.0 - a.1) / dy).clamp(0.0, 1.0);
                let x0 = a.0 + dx * t0;
                let x1 = a.0 + dx * t1;
                (x0.min(x1), x0.max(x1))
            };
            let xlo = ((xs0 - r - 1.0).floor() as i32).max(clip.x0);
            let xhi = ((xs1 + r + 1.0).ceil() as i32).min(clip.x1 - 1);
            for x in xlo..=xhi {
                let px = x as f64 + 0.5;
                let t = if len2 > 0.0 {
                    (((px - a.0) * dx + (py - a.1) * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (qx, qy) = (a.0 + dx * t - px, a.1 + dy * t - py);
                let d = (qx * qx + qy * qy).sqrt();
                let cov = (r + 0.5 - d).clamp(0.0, 1.0);
                if cov > 0.0 {
                    self.blend(x, y, c, cov as f32);
                }
            }
        }
    }

    /// Draws a polyline through `pts`; a non-finite point breaks the line (a gap).
    pub fn polyline(&mut self, clip: Rect, pts: &[(f64, f64)], width: f64, c: [u8; 3]) {
        let finite = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
        for w in pts.windows(2) {
            if finite(&w[0]) && finite(&w[1]) {
                self.segment(clip, w[0], w[1], width, c);
            }
        }
    }

    /// Fills an anti-aliased disc of radius `radius` pixels centred at `centre`.
    pub fn disc(&mut self, clip: Rect, centre: (f64, f64), radius: f64, c: [u8; 3]) {
        let clip = clip.intersect(&self.bounds());
        let (cx, cy) = centre;
        if clip.is_empty() || !cx.is_finite() || !cy.is_finite() || radius.is_nan() || radius <= 0.0
        {
            return;
        }
        let x0 = ((cx - radius - 1.0).floor()).max(clip.x0 as f64) as i32;
        let x1 = ((cx + radius + 1.0).ceil()).min(clip.x1 as f64 - 1.0) as i32;
        let y0 = ((cy - radius - 1.0).floor()).max(clip.y0 as f64) as i32;
        let y1 = ((cy + radius + 1.0).ceil()).min(clip.y1 as f64 - 1.0) as i32;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
                let d = (dx * dx + dy * dy).sqrt();
                let cov = (radius + 0.5 - d).clamp(0.0, 1.0);
                if cov > 0.0 {
                    self.blend(x, y, c, cov as f32);
                }
            }
        }
    }
}

/// Clips the segment `a`–`b` to the box `lo`–`hi` (Liang–Barsky); `None` when it misses.
pub fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    lo: (f64, f64),
    hi: (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let mut t0 = 0.0f64;
    let mut t1 = 1.0f64;
    for (p, q) in [
        (-dx, a.0 - lo.0),
        (dx, hi.0 - a.0),
        (-dy, a.1 - lo.1),
        (dy, hi.1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    if t0 > t1 || !t0.is_finite() || !t1.is_finite() {
        return None;
    }
    Some((
        (a.0 + dx * t0, a.1 + dy * t0),
        (a.0 + dx * t1, a.1 + dy * t1),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_covers_its_centre_line_and_nothing_far_away() {
        let mut img = Image::new(50, 50, [255; 3]);
        img.segment(img.bounds(), (5.0, 5.0), (45.0, 45.0), 2.0, [0, 0, 0]);
        assert_eq!(img.pixel(25, 25), [0, 0, 0]);
        assert_eq!(img.pixel(10, 10), [0, 0, 0]);
        assert_eq!(img.pixel(40, 10), [255; 3]);
        assert_eq!(img.pixel(25, 30), [255; 3]);
    }

    #[test]
    fn segment_to_a_far_point_is_clipped_and_cheap() {
        let mut img = Image::new(40, 40, [255; 3]);
        let clip = Rect::new(10, 10, 20, 20);
        img.segment(clip, (20.0, 20.0), (1e300, 20.0), 3.0, [0; 3]);
        img.segment(clip, (f64::NAN, 1.0), (3.0, 3.0), 3.0, [0; 3]);
        assert_eq!(img.pixel(25, 20), [0; 3]);
        assert_eq!(img.pixel(35, 20), [255; 3]);
        assert_eq!(img.pixel(5, 20), [255; 3]);
    }

    #[test]
    fn disc_fills_its_centre_and_respects_the_clip() {
        let mut img = Image::new(30, 30, [255; 3]);
        img.disc(Rect::new(0, 0, 15, 30), (15.0, 15.0), 5.0, [10, 20, 30]);
        assert_eq!(img.pixel(13, 15), [10, 20, 30]);
        assert_eq!(img.pixel(16, 15), [255; 3]);
        assert_eq!(img.pixel(3, 15), [255; 3]);
    }

    #[test]
    fn liang_barsky_clips_to_the_box() {
        let (a, b) = clip_segment((-10.0, 5.0), (20.0, 5.0), (0.0, 0.0), (10.0, 10.0)).unwrap();
        assert_eq!((a, b), ((0.0, 5.0), (10.0, 5.0)));
        assert!(clip_segment((-10.0, 20.0), (20.0, 20.0), (0.0, 0.0), (10.0, 10.0)).is_none());
    }
}
