//! A shaded preview of a water mesh (docs/method.md §5: the marching-cubes surface), standing in
//! for the paper's POV-Ray renders: a perspective camera, a z-buffered triangle rasteriser
//! with per-vertex normals interpolated perspective-correctly, Lambert plus a little ambient,
//! specular and Fresnel sky reflection, 2×2 supersampling, and the tank box drawn as lines
//! (hidden parts faint).
//!
//! Parallelism and determinism: the picture is cut into bands of rows; every triangle is
//! binned into the bands its bounding box touches, in triangle order, and each band is
//! rasterised, shaded and downsampled on its own. A pixel belongs to exactly one band, and
//! within a band triangles are drawn in index order with a strict depth test, so the bytes
//! do not depend on how rayon schedules the bands (see the test `same_bytes_for_1_and_2_threads`).
//!
//! Rasterising is deferred: the first pass keeps only depth, triangle and barycentrics per
//! sample, the second shades each sample once, so overdraw costs no lighting.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::Image;
use super::font::draw_text;
use crate::mesh::Mesh;
use crate::params::Invalid;

/// Azimuth of [`Camera::looking_at_box`]'s view, degrees from the front (+z) towards +x.
pub const VIEW_AZIMUTH_DEG: f64 = 35.0;
/// Elevation of [`Camera::looking_at_box`]'s view above the horizontal, in degrees.
pub const VIEW_ELEVATION_DEG: f64 = 25.0;
/// Vertical field of view of [`Camera::looking_at_box`], in degrees.
pub const DEFAULT_FOV_DEG: f64 = 40.0;
/// Flat background of a mesh preview.
pub const BACKGROUND: [u8; 3] = [236, 240, 244];
/// Smallest and largest picture side; camera sizes are clamped into this range.
pub const MIN_SIDE: u32 = 16;
/// See [`MIN_SIDE`].
pub const MAX_SIDE: u32 = 4096;

/// Rows of the output picture per parallel band.
const BAND_ROWS: usize = 8;
/// Supersampling factor per axis (2 → 4 samples per pixel).
const SS: usize = 2;
/// Albedo (linear RGB) of the water seen from outside.
const WATER: [f32; 3] = [0.03, 0.20, 0.48];
/// Albedo of back faces (the inside of the surface, seen through an open edge).
const WATER_BACK: [f32; 3] = [0.015, 0.06, 0.13];
/// Sky colour reflected at grazing angles (linear RGB).
const SKY: [f32; 3] = [0.62, 0.74, 0.88];
/// Outline colour of the tank box (sRGB).
const OUTLINE: [u8; 3] = [45, 45, 50];

/// A perspective pinhole camera. In TOML every field is optional; missing ones take the
/// value of [`Camera::default`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Camera {
    /// Position of the eye in world coordinates (m; x travel, y up, z lateral).
    pub eye: [f64; 3],
    /// The point looked at, drawn at the picture's centre (m).
    pub target: [f64; 3],
    /// Which way is up on the picture (need not be unit or orthogonal to the view).
    pub up: [f64; 3],
    /// Vertical field of view in degrees, in (1, 170).
    pub fov_deg: f64,
    /// Picture width in pixels, 16..=4096.
    pub width: u32,
    /// Picture height in pixels, 16..=4096.
    pub height: u32,
}

impl Default for Camera {
    /// The view of [`Camera::looking_at_box`] on the unit cube `[0, 1]³`, 960×540 pixels,
    /// 40° vertical field of view, y up.
    fn default() -> Camera {
        Camera::looking_at_box([0.0; 3], [1.0; 3], 960, 540)
    }
}

/// Difference, dot, cross and normalisation of 3-vectors.
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn normalize(a: [f64; 3]) -> Option<[f64; 3]> {
    let l = dot(a, a).sqrt();
    (l > 1e-300 && l.is_finite()).then(|| [a[0] / l, a[1] / l, a[2] / l])
}

/// Camera frame: right, up and forward unit vectors.
#[derive(Clone, Copy, Debug)]
struct Basis {
    r: [f64; 3],
    u: [f64; 3],
    f: [f64; 3],
}

/// A right-handed camera frame looking along `forward` with `up` roughly up; falls back to
/// another up vector when `up` is parallel to the view, and to looking along −z when
/// `forward` is zero.
fn basis(forward: [f64; 3], up: [f64; 3]) -> Basis {
    let f = normalize(forward).unwrap_or([0.0, 0.0, -1.0]);
    let r = [up, [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]
        .iter()
        .find_map(|&u| normalize(cross(f, u)).filter(|r| dot(*r, *r) > 0.5))
        .unwrap_or([1.0, 0.0, 0.0]);
    let u = cross(r, f);
    Basis { r, u, f }
}

impl Camera {
    /// A fixed three-quarter view from the front-right-above (azimuth
    /// [`VIEW_AZIMUTH_DEG`] from +z towards +x, elevation [`VIEW_ELEVATION_DEG`]), looking at
    /// the box centre with y up and a [`DEFAULT_FOV_DEG`] field of view, from the nearest
    /// distance at which all eight corners fit inside 90% of the picture. An inverted axis
    /// is swapped; a non-finite box becomes the unit cube; a flat box is framed as if it
    /// were at least a thousandth of its largest side thick.
    pub fn looking_at_box(min: [f64; 3], max: [f64; 3], width: u32, height: u32) -> Camera {
        let (mut lo, mut hi) = (min, max);
        if !lo.iter().chain(hi.iter()).all(|v| v.is_finite()) {
            (lo, hi) = ([0.0; 3], [1.0; 3]);
        }
        for k in 0..3 {
            if lo[k] > hi[k] {
                std::mem::swap(&mut lo[k], &mut hi[k]);
            }
        }
        let span = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
        let span = if span > 0.0 { span } else { 1.0 };
        let target = [
            0.5 * (lo[0] + hi[0]),
            0.5 * (lo[1] + hi[1]),
            0.5 * (lo[2] + hi[2]),
        ];
        let half: Vec<f64> = (0..3)
            .map(|k| (0.5 * (hi[k] - lo[k])).max(5e-4 * span))
            .collect();
        let (az, el) = (
            VIEW_AZIMUTH_DEG.to_radians(),
            VIEW_ELEVATION_DEG.to_radians(),
        );
        let back = [az.sin() * el.cos(), el.sin(), az.cos() * el.cos()];
        let up = [0.0, 1.0, 0.0];
        let b = basis([-back[0], -back[1], -back[2]], up);
        let (w, h) = (
            width.clamp(MIN_SIDE, MAX_SIDE),
            height.clamp(MIN_SIDE, MAX_SIDE),
        );
        let tan_v = (0.5 * DEFAULT_FOV_DEG.to_radians()).tan() * 0.9;
        let tan_h = tan_v * w as f64 / h as f64;
        let corners: Vec<[f64; 3]> = (0..8usize)
            .map(|i| {
                [0, 1, 2].map(|k| {
                    if i & (1 << k) == 0 {
                        target[k] - half[k]
                    } else {
                        target[k] + half[k]
                    }
                })
            })
            .collect();
        // The nearest eye distance along `back` from look-at point `t` at which every corner
        // fits: a corner's depth is dist − q·back, and its offsets across the view divided
        // by that depth must stay within the half-angles' tangents.
        let fit = |t: [f64; 3]| {
            corners.iter().fold(0.0f64, |dist, &c| {
                let q = sub(c, t);
                let along = dot(q, back);
                let need = along + (dot(q, b.r).abs() / tan_h).max(dot(q, b.u).abs() / tan_v);
                dist.max(need).max(along + 1e-3 * span)
            })
        };
        // Perspective draws the near half of the box larger, so a camera aimed at the box
        // centre frames it off-centre. Slide the look-at point across the view until the
        // projected box is centred (a few rounds of a contracting fixed point suffice).
        let mut look = target;
        for _ in 0..6 {
            let dist = fit(look);
            let eye = [0, 1, 2].map(|k| look[k] + dist * back[k]);
            let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for &c in &corners {
                let q = sub(c, eye);
                let z = dot(q, b.f);
                let (x, y) = (dot(q, b.r) / z, dot(q, b.u) / z);
                (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
            }
            let depth = dot(sub(target, eye), b.f);
            let (mx, my) = (0.5 * (x0 + x1) * depth, 0.5 * (y0 + y1) * depth);
            look = [0, 1, 2].map(|k| look[k] + mx * b.r[k] + my * b.u[k]);
        }
        let target = look;
        let dist = fit(target);
        let eye = [
            target[0] + dist * back[0],
            target[1] + dist * back[1],
            target[2] + dist * back[2],
        ];
        Camera {
            eye,
            target,
            up,
            fov_deg: DEFAULT_FOV_DEG,
            width,
            height,
        }
    }

    /// Checks the camera as a stage parameter (key paths relative to the camera table).
    pub fn validate(&self) -> Result<(), Invalid> {
        for (name, v) in [("eye", self.eye), ("target", self.target), ("up", self.up)] {
            if !v.iter().all(|c| c.is_finite()) {
                return Err(Invalid::new(name, "must hold three finite numbers"));
            }
        }
        if normalize(sub(self.target, self.eye)).is_none() {
            return Err(Invalid::new("target", "must differ from eye"));
        }
        let f = normalize(sub(self.target, self.eye)).unwrap_or([0.0, 0.0, -1.0]);
        if normalize(cross(f, self.up)).is_none_or(|r| dot(r, r) < 0.5) {
            return Err(Invalid::new(
                "up",
                "must not be zero or parallel to the view direction",
            ));
        }
        if !(self.fov_deg > 1.0 && self.fov_deg < 170.0) {
            return Err(Invalid::new(
                "fov_deg",
                format!(
                    "must be a number of degrees in (1, 170), got {}",
                    self.fov_deg
                ),
            ));
        }
        for (name, v) in [("width", self.width), ("height", self.height)] {
            if !(MIN_SIDE..=MAX_SIDE).contains(&v) {
                return Err(Invalid::new(
                    name,
                    format!("must be a pixel count in {MIN_SIDE}..={MAX_SIDE}, got {v}"),
                ));
            }
        }
        Ok(())
    }
}

/// The camera made usable: a sane frame, field of view and size, plus projection constants.
#[derive(Clone, Copy, Debug)]
struct View {
    eye: [f64; 3],
    b: Basis,
    /// Focal length in supersampled pixels.
    focal: f64,
    /// Picture centre in supersampled pixels.
    cx: f64,
    cy: f64,
    /// Near clipping depth.
    near: f64,
    /// Output size.
    w: usize,
    h: usize,
}

impl View {
    fn new(c: &Camera) -> View {
        let ok = |v: &[f64; 3]| v.iter().all(|x| x.is_finite());
        let eye = if ok(&c.eye) { c.eye } else { [0.0; 3] };
        let target = if ok(&c.target) {
            c.target
        } else {
            [0.0, 0.0, -1.0]
        };
        let up = if ok(&c.up) { c.up } else { [0.0, 1.0, 0.0] };
        let fov = if c.fov_deg.is_finite() {
            c.fov_deg.clamp(1.0, 170.0)
        } else {
            DEFAULT_FOV_DEG
        };
        let w = c.width.clamp(MIN_SIDE, MAX_SIDE) as usize;
        let h = c.height.clamp(MIN_SIDE, MAX_SIDE) as usize;
        let hs = (h * SS) as f64;
        let dist = dot(sub(target, eye), sub(target, eye)).sqrt();
        View {
            eye,
            b: basis(sub(target, eye), up),
            focal: 0.5 * hs / (0.5 * fov.to_radians()).tan(),
            cx: 0.5 * (w * SS) as f64,
            cy: 0.5 * hs,
            near: (1e-3 * dist).max(1e-6),
            w,
            h,
        }
    }

    /// World point → view space (x right, y up, z depth in front of the eye).
    fn view_of(&self, p: [f64; 3]) -> [f64; 3] {
        let q = sub(p, self.eye);
        [dot(q, self.b.r), dot(q, self.b.u), dot(q, self.b.f)]
    }

    /// View-space point in front of the near plane → supersampled screen (x, y) and 1/z.
    fn project(&self, v: [f64; 3]) -> [f64; 3] {
        let iz = 1.0 / v[2];
        [
            self.cx + self.focal * v[0] * iz,
            self.cy - self.focal * v[1] * iz,
            iz,
        ]
    }
}

/// A vertex after the view transform.
#[derive(Clone, Copy, Debug)]
struct Vert {
    /// View-space position.
    p: [f64; 3],
    /// Screen x, y (supersampled pixels) and 1/z; meaningful only in front of the near plane.
    s: [f64; 3],
    /// View-space normal (not necessarily unit; zero when unknown).
    n: [f32; 3],
}

impl Vert {
    fn new(view: &View, p: [f64; 3], n: [f32; 3]) -> Vert {
        let s = if p[2] >= view.near {
            view.project(p)
        } else {
            [f64::NAN; 3]
        };
        Vert { p, s, n }
    }
}

/// A triangle ready for rasterising: corners by index into the vertex list, plus setup.
#[derive(Clone, Copy, Debug)]
struct Tri {
    /// Corner vertices.
    v: [u32; 3],
    /// Twice the signed screen area.
    area: f64,
    /// Seen from outside (counter-clockwise in the world, clockwise on the y-down screen).
    front: bool,
    /// Inclusive bounding box in supersampled pixels.
    x0: i32,
    x1: i32,
    y0: i32,
    y1: i32,
}

/// What the parallel triangle pass decides for one input triangle.
#[derive(Clone, Copy, Debug)]
enum Class {
    /// Off screen, degenerate, broken or entirely behind the eye.
    Skip,
    /// In front of the near plane and on screen.
    Ready(Tri),
    /// Crosses the near plane: clipped later, serially.
    Clip,
}

/// Screen setup of the triangle with corners `v` (all in front of the near plane): `None`
/// when it is degenerate or covers no pixel centre.
fn setup(view: &View, verts: &[Vert], v: [u32; 3]) -> Option<Tri> {
    let s = v.map(|i| verts[i as usize].s);
    let area =
        (s[1][0] - s[0][0]) * (s[2][1] - s[0][1]) - (s[1][1] - s[0][1]) * (s[2][0] - s[0][0]);
    if !area.is_finite() || area.abs() <= 1e-12 {
        return None;
    }
    let (w, h) = ((view.w * SS) as f64, (view.h * SS) as f64);
    let xmin = s[0][0].min(s[1][0]).min(s[2][0]);
    let xmax = s[0][0].max(s[1][0]).max(s[2][0]);
    let ymin = s[0][1].min(s[1][1]).min(s[2][1]);
    let ymax = s[0][1].max(s[1][1]).max(s[2][1]);
    // Pixel centres at +0.5: the covered samples are those with centre inside the box.
    let x0 = (xmin - 0.5).ceil().max(0.0);
    let x1 = (xmax - 0.5).floor().min(w - 1.0);
    let y0 = (ymin - 0.5).ceil().max(0.0);
    let y1 = (ymax - 0.5).floor().min(h - 1.0);
    if !(x0 <= x1 && y0 <= y1) {
        return None;
    }
    Some(Tri {
        v,
        area,
        front: area < 0.0,
        x0: x0 as i32,
        x1: x1 as i32,
        y0: y0 as i32,
        y1: y1 as i32,
    })
}

/// Clips the triangle `v` against the near plane (Sutherland–Hodgman), appending the new
/// corner vertices to `verts` and the pieces (0, 1 or 2 triangles) to `tris`.
fn clip(view: &View, verts: &mut Vec<Vert>, v: [u32; 3], tris: &mut Vec<Tri>) {
    let near = view.near;
    let mut poly = [0u32; 4];
    let mut n = 0;
    for i in 0..3 {
        let (ia, ib) = (v[i], v[(i + 1) % 3]);
        let (a, b) = (verts[ia as usize], verts[ib as usize]);
        let (ina, inb) = (a.p[2] >= near, b.p[2] >= near);
        if ina {
            poly[n] = ia;
            n += 1;
        }
        if ina != inb {
            let t = (near - a.p[2]) / (b.p[2] - a.p[2]);
            let p = [0, 1, 2].map(|k| a.p[k] + (b.p[k] - a.p[k]) * t);
            let nn = [0, 1, 2].map(|k| a.n[k] + (b.n[k] - a.n[k]) * t as f32);
            poly[n] = verts.len() as u32;
            verts.push(Vert::new(view, [p[0], p[1], near], nn));
            n += 1;
        }
    }
    for k in 1..n.saturating_sub(1) {
        if let Some(t) = setup(view, verts, [poly[0], poly[k], poly[k + 1]]) {
            tris.push(t);
        }
    }
}

/// Per-vertex normals where the mesh gives none (or a zero or non-finite one): the sum of
/// the adjacent faces' area-weighted normals, accumulated in triangle order (so the result
/// is deterministic); `has` marks the vertices whose own normal is usable.
fn fill_normals(mesh: &Mesh, has: &[bool]) -> Vec<[f64; 3]> {
    let nv = has.len();
    let mut acc = vec![[0.0f64; 3]; nv];
    if has.iter().all(|&h| h) {
        return acc;
    }
    let pos = |i: usize| [0, 1, 2].map(|k| mesh.positions[3 * i + k] as f64);
    for idx in mesh.indices.chunks_exact(3) {
        let i = [idx[0] as usize, idx[1] as usize, idx[2] as usize];
        if i.iter().any(|&i| i >= nv) {
            continue;
        }
        let face = cross(sub(pos(i[1]), pos(i[0])), sub(pos(i[2]), pos(i[0])));
        if !face.iter().all(|c| c.is_finite()) {
            continue;
        }
        for &v in &i {
            if !has[v] {
                for k in 0..3 {
                    acc[v][k] += face[k];
                }
            }
        }
    }
    acc
}

/// sRGB byte → linear intensity.
fn to_linear(c: u8) -> f32 {
    let c = c as f32 / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear intensity → sRGB byte, through a table of 4096 entries.
struct Encode(Vec<u8>);

impl Encode {
    fn new() -> Encode {
        Encode(
            (0..4096)
                .map(|i| {
                    let l = i as f32 / 4095.0;
                    let c = if l <= 0.0031308 {
                        12.92 * l
                    } else {
                        1.055 * l.powf(1.0 / 2.4) - 0.055
                    };
                    (c * 255.0 + 0.5).clamp(0.0, 255.0) as u8
                })
                .collect(),
        )
    }

    fn byte(&self, l: f32) -> u8 {
        self.0[((l.clamp(0.0, 1.0) * 4095.0 + 0.5) as usize).min(4095)]
    }
}

/// A box edge after clipping and projection: screen ends with 1/z each.
#[derive(Clone, Copy, Debug)]
struct Edge {
    a: [f64; 3],
    b: [f64; 3],
}

/// The twelve edges of the box `lo`–`hi`, clipped to the near plane and projected.
fn box_edges(view: &View, lo: [f64; 3], hi: [f64; 3]) -> Vec<Edge> {
    let corner = |i: usize| {
        [
            if i & 1 == 0 { lo[0] } else { hi[0] },
            if i & 2 == 0 { lo[1] } else { hi[1] },
            if i & 4 == 0 { lo[2] } else { hi[2] },
        ]
    };
    let mut out = Vec::new();
    for i in 0..8usize {
        for bit in [1usize, 2, 4] {
            if i & bit != 0 {
                continue;
            }
            let (mut a, mut b) = (view.view_of(corner(i)), view.view_of(corner(i | bit)));
            if a[2] < view.near && b[2] < view.near {
                continue;
            }
            if a[2] < view.near || b[2] < view.near {
                let t = (view.near - a[2]) / (b[2] - a[2]);
                let m = [
                    a[0] + (b[0] - a[0]) * t,
                    a[1] + (b[1] - a[1]) * t,
                    view.near,
                ];
                if a[2] < view.near {
                    a = m;
                } else {
                    b = m;
                }
            }
            out.push(Edge {
                a: view.project(a),
                b: view.project(b),
            });
        }
    }
    out
}

/// Per-band light setup in view space (x right, y up, z forward).
struct Lights {
    key: [f32; 3],
    fill: [f32; 3],
}

fn unit3(v: [f32; 3]) -> [f32; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / l, v[1] / l, v[2] / l]
}

impl Lights {
    fn new() -> Lights {
        // A key light above-left of the camera and a weak fill from the right, fixed to the
        // camera so that any view of the water is lit from the viewer's side.
        Lights {
            key: unit3([-0.65, 0.55, -0.5]),
            fill: unit3([0.75, 0.15, -0.45]),
        }
    }

    /// Linear colour of a surface point with view-space normal `n` seen along `v` (unit,
    /// from the point to the eye).
    fn shade(&self, n: [f32; 3], v: [f32; 3], front: bool) -> [f32; 3] {
        let d3 = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let mut n = if front { n } else { [-n[0], -n[1], -n[2]] };
        // An interpolated normal can tip away from the viewer near a silhouette: fold it
        // back into the visible half-space so shading stays continuous there.
        let nv = d3(n, v);
        if nv < 0.0 {
            n = [n[0] - nv * v[0], n[1] - nv * v[1], n[2] - nv * v[2]];
        }
        let l = d3(n, n).sqrt();
        if l > 1e-20 {
            n = [n[0] / l, n[1] / l, n[2] / l];
        }
        let albedo = if front { WATER } else { WATER_BACK };
        let ambient = 0.10 + 0.12 * (0.5 + 0.5 * n[1]);
        let diffuse = ambient + 0.80 * d3(n, self.key).max(0.0) + 0.25 * d3(n, self.fill).max(0.0);
        let hk = unit3([self.key[0] + v[0], self.key[1] + v[1], self.key[2] + v[2]]);
        let spec = 0.45 * d3(n, hk).max(0.0).powi(64);
        // Schlick's Fresnel term with water's normal reflectance of about 2%.
        let fres = 0.02 + 0.98 * (1.0 - d3(n, v).clamp(0.0, 1.0)).powi(5);
        let sky = if front { 0.6 * fres } else { 0.0 };
        [0, 1, 2].map(|k| albedo[k] * diffuse * (1.0 - sky) + SKY[k] * sky + spec)
    }
}

/// Everything a band needs, shared read-only across threads.
struct Scene<'a> {
    view: View,
    verts: &'a [Vert],
    tris: &'a [Tri],
    bins: &'a [Vec<u32>],
    edges: &'a [Edge],
    lights: Lights,
    enc: Encode,
    bg_linear: [f32; 3],
    line_linear: [f32; 3],
}

/// Sample buffers of one band, reused from band to band by a worker (a band's buffers are
/// large enough that allocating them afresh each time costs page faults).
#[derive(Default)]
struct BandBuffers {
    depth: Vec<f32>,
    tri_of: Vec<u32>,
    bary: Vec<[f32; 2]>,
    color: Vec<[f32; 3]>,
    touched: Vec<bool>,
}

impl BandBuffers {
    /// Resets the first `n` samples to the empty state (every band starts from scratch, so
    /// reuse cannot leak one band into another).
    fn reset(&mut self, n: usize, bg: [f32; 3]) {
        let fill = |v: &mut Vec<_>, x| {
            v.clear();
            v.resize(n, x);
        };
        fill(&mut self.depth, 0.0);
        self.tri_of.clear();
        self.tri_of.resize(n, u32::MAX);
        self.bary.clear();
        self.bary.resize(n, [0.0; 2]);
        self.color.clear();
        self.color.resize(n, bg);
        self.touched.clear();
        self.touched.resize(n, false);
    }
}

/// Renders output rows `band * BAND_ROWS ..` into `out` (`rows × w × 3` bytes).
fn render_band(scene: &Scene, buf: &mut BandBuffers, band: usize, out: &mut [u8]) {
    let view = &scene.view;
    let (w, ws) = (view.w, view.w * SS);
    let rows = out.len() / (w * 3);
    let hs = rows * SS;
    let ys0 = (band * BAND_ROWS * SS) as i32;
    let n = ws * hs;
    buf.reset(n, scene.bg_linear);
    let BandBuffers {
        depth,
        tri_of,
        bary,
        color,
        touched,
    } = buf;

    for &t in &scene.bins[band] {
        let tri = &scene.tris[t as usize];
        let y0 = tri.y0.max(ys0);
        let y1 = tri.y1.min(ys0 + hs as i32 - 1);
        let [a, b, c] = tri.v.map(|i| scene.verts[i as usize].s);
        let inv = 1.0 / tri.area;
        // Barycentric weights from edge functions, normalised by the signed area so that
        // inside means all three are non-negative for either winding; both are affine in
        // the pixel position, so each row steps them by a constant.
        let (d0x, d1x) = (-(c[1] - b[1]) * inv, -(a[1] - c[1]) * inv);
        for y in y0..=y1 {
            let py = y as f64 + 0.5;
            let row = (y - ys0) as usize * ws;
            let px = tri.x0 as f64 + 0.5;
            let mut w0 = ((c[0] - b[0]) * (py - b[1]) - (c[1] - b[1]) * (px - b[0])) * inv;
            let mut w1 = ((a[0] - c[0]) * (py - c[1]) - (a[1] - c[1]) * (px - c[0])) * inv;
            for x in tri.x0..=tri.x1 {
                let w2 = 1.0 - w0 - w1;
                if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                    let iz = (w0 * a[2] + w1 * b[2] + w2 * c[2]) as f32;
                    let k = row + x as usize;
                    if iz > depth[k] {
                        depth[k] = iz;
                        tri_of[k] = t;
                        bary[k] = [w0 as f32, w1 as f32];
                    }
                }
                w0 += d0x;
                w1 += d1x;
            }
        }
    }

    // Shade. Barycentrics and 1/z are affine in screen space, so when all samples of a
    // pixel hit one triangle their mean is the exact value at the pixel centre: shade once
    // there (as multisampling does) and shade samples one by one only along edges.
    let shade_at = |t: u32, b: [f32; 2], iz: f32, sx: f32, sy: f32| {
        let tri = &scene.tris[t as usize];
        let corner = tri.v.map(|i| &scene.verts[i as usize]);
        let [b0, b1] = b;
        let b2 = 1.0 - b0 - b1;
        // Perspective-correct weights: screen weights times 1/z, renormalised.
        let pw = [
            b0 * corner[0].s[2] as f32,
            b1 * corner[1].s[2] as f32,
            b2 * corner[2].s[2] as f32,
        ];
        let sum = pw[0] + pw[1] + pw[2];
        let nrm = [0, 1, 2].map(|c| {
            (pw[0] * corner[0].n[c] + pw[1] * corner[1].n[c] + pw[2] * corner[2].n[c]) / sum
        });
        let z = 1.0 / iz;
        let p = [
            (sx - view.cx as f32) / view.focal as f32 * z,
            -(sy - view.cy as f32) / view.focal as f32 * z,
            z,
        ];
        scene
            .lights
            .shade(nrm, unit3([-p[0], -p[1], -p[2]]), tri.front)
    };
    let inv_n = 1.0 / (SS * SS) as f32;
    for r in 0..rows {
        for x in 0..w {
            let k0 = r * SS * ws + x * SS;
            let first = tri_of[k0];
            let uniform = (0..SS * SS).all(|q| tri_of[k0 + (q / SS) * ws + q % SS] == first);
            if uniform && first != u32::MAX {
                let (mut b, mut iz) = ([0f32; 2], 0f32);
                for q in 0..SS * SS {
                    let k = k0 + (q / SS) * ws + q % SS;
                    b = [b[0] + bary[k][0], b[1] + bary[k][1]];
                    iz += depth[k];
                }
                let sx = (x * SS) as f32 + 0.5 * SS as f32;
                let sy = ys0 as f32 + (r * SS) as f32 + 0.5 * SS as f32;
                let c = shade_at(first, [b[0] * inv_n, b[1] * inv_n], iz * inv_n, sx, sy);
                for q in 0..SS * SS {
                    let k = k0 + (q / SS) * ws + q % SS;
                    color[k] = c;
                    touched[k] = true;
                }
                continue;
            }
            for q in 0..SS * SS {
                let k = k0 + (q / SS) * ws + q % SS;
                let t = tri_of[k];
                if t == u32::MAX {
                    continue;
                }
                let sx = (x * SS + q % SS) as f32 + 0.5;
                let sy = ys0 as f32 + (r * SS + q / SS) as f32 + 0.5;
                color[k] = shade_at(t, bary[k], depth[k], sx, sy);
                touched[k] = true;
            }
        }
    }

    // Tank outline: anti-aliased lines, faint where the water is in front of them.
    let radius = 0.6 * SS as f64;
    for e in scene.edges {
        let (a, b) = (e.a, e.b);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let ylo = ((a[1].min(b[1]) - radius - 1.0).floor() as i64).max(ys0 as i64);
        let yhi = ((a[1].max(b[1]) + radius + 1.0).ceil() as i64).min(ys0 as i64 + hs as i64 - 1);
        for y in ylo..=yhi {
            let py = y as f64 + 0.5;
            let (xs0, xs1) = if dy.abs() < 1e-12 {
                (a[0].min(b[0]), a[0].max(b[0]))
            } else {
                let t0 = ((py - radius - 1.0 - a[1]) / dy).clamp(0.0, 1.0);
                let t1 = ((py + radius + 1.0 - a[1]) / dy).clamp(0.0, 1.0);
                let (x0, x1) = (a[0] + dx * t0, a[0] + dx * t1);
                (x0.min(x1), x0.max(x1))
            };
            let xlo = ((xs0 - radius - 1.0).floor() as i64).max(0);
            let xhi = ((xs1 + radius + 1.0).ceil() as i64).min(ws as i64 - 1);
            for x in xlo..=xhi {
                let px = x as f64 + 0.5;
                let t = if len2 > 0.0 {
                    (((px - a[0]) * dx + (py - a[1]) * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (qx, qy) = (a[0] + dx * t - px, a[1] + dy * t - py);
                let cov = (radius + 0.5 - (qx * qx + qy * qy).sqrt()).clamp(0.0, 1.0) as f32;
                if cov <= 0.0 {
                    continue;
                }
                let k = (y - ys0 as i64) as usize * ws + x as usize;
                let iz = (a[2] + (b[2] - a[2]) * t) as f32;
                // 1/z along a projected line is linear in screen space, so `iz` is exact.
                let hidden = depth[k] > iz * (1.0 + 1e-4);
                let alpha = if hidden { 0.3 * cov } else { cov };
                for c in 0..3 {
                    color[k][c] += (scene.line_linear[c] - color[k][c]) * alpha;
                }
                touched[k] = true;
            }
        }
    }

    // Box-filter the samples down; untouched pixels keep the exact background bytes.
    let inv = 1.0 / (SS * SS) as f32;
    for r in 0..rows {
        for x in 0..w {
            let mut acc = [0f32; 3];
            let mut any = false;
            for sy in 0..SS {
                for sx in 0..SS {
                    let k = (r * SS + sy) * ws + x * SS + sx;
                    any |= touched[k];
                    for c in 0..3 {
                        acc[c] += color[k][c];
                    }
                }
            }
            let o = (r * w + x) * 3;
            if any {
                for c in 0..3 {
                    out[o + c] = scene.enc.byte(acc[c] * inv);
                }
            } else {
                out[o..o + 3].copy_from_slice(&BACKGROUND);
            }
        }
    }
}

/// A shaded preview of `mesh` seen by `camera`: a z-buffered perspective rasteriser with
/// per-vertex normals (face normals when the mesh has none), Lambert, ambient, specular and
/// a Fresnel sky tint in a water colour, back faces darker, 2×2 supersampled, on a flat
/// [`BACKGROUND`]; `outline` (min, max) draws that box (the tank) as lines, faint where
/// hidden by water; `title` goes at the top left. Triangles with an index out of range or
/// a non-finite corner are skipped; an unusable camera is made usable (see
/// [`Camera::validate`] for the checks a stage should make first). Rows are rendered in
/// parallel bands; the bytes do not depend on the thread count.
pub fn shade_mesh(
    mesh: &Mesh,
    camera: &Camera,
    outline: Option<([f64; 3], [f64; 3])>,
    title: &str,
) -> Image {
    let view = View::new(camera);
    let nv = mesh.positions.len() / 3;
    let normal = |i: usize| {
        let n = mesh.normals.get(3 * i..3 * i + 3)?;
        let n = [n[0] as f64, n[1] as f64, n[2] as f64];
        normalize(n).map(|_| n)
    };
    let has: Vec<bool> = (0..nv).map(|i| normal(i).is_some()).collect();
    let filled = fill_normals(mesh, &has);
    let mut verts: Vec<Vert> = (0..nv)
        .into_par_iter()
        .map(|i| {
            let p = [0, 1, 2].map(|k| mesh.positions[3 * i + k] as f64);
            let n = normal(i).unwrap_or(filled[i]);
            let nv = [dot(n, view.b.r), dot(n, view.b.u), dot(n, view.b.f)];
            let p = view.view_of(p);
            if p.iter().all(|c| c.is_finite()) {
                Vert::new(&view, p, nv.map(|c| c as f32))
            } else {
                Vert {
                    p: [f64::NAN; 3],
                    s: [f64::NAN; 3],
                    n: [0.0; 3],
                }
            }
        })
        .collect();

    // Classify in parallel (an indexed collect keeps triangle order), then clip the few
    // triangles that cross the near plane serially, appending their pieces.
    let classes: Vec<Class> = mesh
        .indices
        .par_chunks_exact(3)
        .map(|idx| {
            let v = [idx[0], idx[1], idx[2]];
            if v.iter().any(|&i| i as usize >= nv) {
                return Class::Skip;
            }
            let c = v.map(|i| &verts[i as usize]);
            if !c.iter().all(|c| c.p[2].is_finite()) {
                return Class::Skip;
            }
            let ahead = c.iter().filter(|c| c.p[2] >= view.near).count();
            match ahead {
                0 => Class::Skip,
                3 => setup(&view, &verts, v).map_or(Class::Skip, Class::Ready),
                _ => Class::Clip,
            }
        })
        .collect();
    let mut tris: Vec<Tri> = classes
        .iter()
        .filter_map(|c| match c {
            Class::Ready(t) => Some(*t),
            _ => None,
        })
        .collect();
    for (c, idx) in classes.iter().zip(mesh.indices.chunks_exact(3)) {
        if matches!(c, Class::Clip) {
            clip(&view, &mut verts, [idx[0], idx[1], idx[2]], &mut tris);
        }
    }
    drop(classes);

    let bands = view.h.div_ceil(BAND_ROWS);
    let band_ss = (BAND_ROWS * SS) as i32;
    let mut bins: Vec<Vec<u32>> = vec![Vec::new(); bands];
    for (t, tri) in tris.iter().enumerate() {
        for b in (tri.y0 / band_ss)..=(tri.y1 / band_ss).min(bands as i32 - 1) {
            bins[b as usize].push(t as u32);
        }
    }
    let edges = match outline {
        Some((lo, hi)) if lo.iter().chain(hi.iter()).all(|v| v.is_finite()) => {
            box_edges(&view, lo, hi)
        }
        _ => Vec::new(),
    };
    let scene = Scene {
        view,
        verts: &verts,
        tris: &tris,
        bins: &bins,
        edges: &edges,
        lights: Lights::new(),
        enc: Encode::new(),
        bg_linear: BACKGROUND.map(to_linear),
        line_linear: OUTLINE.map(to_linear),
    };
    let mut img = Image::new(view.w as u32, view.h as u32, BACKGROUND);
    img.rgb
        .par_chunks_mut(view.w * 3 * BAND_ROWS)
        .enumerate()
        .for_each_init(BandBuffers::default, |buf, (band, out)| {
            render_band(&scene, buf, band, out)
        });
    if !title.is_empty() {
        let scale = if view.w >= 1400 { 2 } else { 1 };
        draw_text(
            &mut img,
            8 * scale as i32,
            8 * scale as i32,
            title,
            [25, 25, 30],
            scale,
        );
    }
    img
}

/// Builders of test meshes, shared with the benchmark.
#[doc(hidden)]
pub mod testmesh {
    use crate::mesh::Mesh;

    /// A UV sphere of `radius` at `centre` with `rings`×`segments` quads (two triangles each),
    /// counter-clockwise seen from outside, with exact unit normals.
    pub fn sphere(centre: [f32; 3], radius: f32, rings: usize, segments: usize) -> Mesh {
        let mut m = Mesh::default();
        for i in 0..=rings {
            let th = std::f32::consts::PI * i as f32 / rings as f32;
            for j in 0..=segments {
                let ph = 2.0 * std::f32::consts::PI * j as f32 / segments as f32;
                let n = [th.sin() * ph.cos(), th.cos(), th.sin() * ph.sin()];
                m.normals.extend_from_slice(&n);
                m.positions
                    .extend((0..3).map(|k| centre[k] + radius * n[k]));
            }
        }
        let row = segments as u32 + 1;
        for i in 0..rings as u32 {
            for j in 0..segments as u32 {
                let (a, b) = (i * row + j, i * row + j + 1);
                let (c, d) = ((i + 1) * row + j, (i + 1) * row + j + 1);
                m.indices.extend_from_slice(&[a, b, c, b, d, c]);
            }
        }
        m
    }

    /// A torus around the y axis (ring radius `big`, tube radius `small`), `rings`×`segments`
    /// quads, counter-clockwise seen from outside, with exact unit normals.
    pub fn torus(big: f32, small: f32, rings: usize, segments: usize) -> Mesh {
        let mut m = Mesh::default();
        let tau = 2.0 * std::f32::consts::PI;
        for i in 0..=rings {
            let u = tau * i as f32 / rings as f32;
            for j in 0..=segments {
                let v = tau * j as f32 / segments as f32;
                let n = [v.cos() * u.cos(), v.sin(), v.cos() * u.sin()];
                m.normals.extend_from_slice(&n);
                m.positions.extend_from_slice(&[
                    big * u.cos() + small * n[0],
                    small * n[1],
                    big * u.sin() + small * n[2],
                ]);
            }
        }
        let row = segments as u32 + 1;
        for i in 0..rings as u32 {
            for j in 0..segments as u32 {
                let (a, b) = (i * row + j, i * row + j + 1);
                let (c, d) = ((i + 1) * row + j, (i + 1) * row + j + 1);
                m.indices.extend_from_slice(&[a, b, c, b, d, c]);
            }
        }
        m
    }

    /// A wave-like water surface over `[0, lx] × [0, lz]` at mean height `h`: a travelling
    /// crest along x with a lateral modulation, `nx`×`nz` quads, normals from the analytic
    /// gradient, facing up.
    pub fn wave(lx: f32, lz: f32, h: f32, nx: usize, nz: usize) -> Mesh {
        let mut m = Mesh::default();
        let height = |x: f32, z: f32| {
            let crest = (-((x - 0.6 * lx) / (0.12 * lx)).powi(2)).exp();
            h + 0.35 * h * crest * (1.0 + 0.3 * (6.0 * z / lz).sin())
                + 0.04 * h * (25.0 * x / lx).sin()
        };
        for j in 0..=nz {
            let z = lz * j as f32 / nz as f32;
            for i in 0..=nx {
                let x = lx * i as f32 / nx as f32;
                let e = 1e-3 * lx;
                let dx = (height(x + e, z) - height(x - e, z)) / (2.0 * e);
                let dz = (height(x, z + e) - height(x, z - e)) / (2.0 * e);
                let l = (dx * dx + 1.0 + dz * dz).sqrt();
                m.positions.extend_from_slice(&[x, height(x, z), z]);
                m.normals.extend_from_slice(&[-dx / l, 1.0 / l, -dz / l]);
            }
        }
        let row = nx as u32 + 1;
        for j in 0..nz as u32 {
            for i in 0..nx as u32 {
                let (a, b) = (j * row + i, j * row + i + 1);
                let (c, d) = ((j + 1) * row + i, (j + 1) * row + i + 1);
                // Counter-clockwise seen from above (+y): a → c → b, b → c → d.
                m.indices.extend_from_slice(&[a, c, b, b, c, d]);
            }
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::testmesh::{sphere, wave};
    use super::*;

    fn cam(w: u32, h: u32) -> Camera {
        Camera {
            eye: [0.0, 0.0, 5.0],
            target: [0.0; 3],
            up: [0.0, 1.0, 0.0],
            fov_deg: 40.0,
            width: w,
            height: h,
        }
    }

    fn tri_mesh(tris: &[[[f32; 3]; 3]]) -> Mesh {
        let mut m = Mesh::default();
        for t in tris {
            let base = m.positions.len() as u32 / 3;
            for p in t {
                m.positions.extend_from_slice(p);
                m.normals.extend_from_slice(&[0.0, 0.0, 1.0]);
            }
            m.indices.extend_from_slice(&[base, base + 1, base + 2]);
        }
        m
    }

    #[test]
    fn sphere_covers_the_centre_and_leaves_the_corners() {
        let img = shade_mesh(&sphere([0.0; 3], 1.0, 24, 48), &cam(120, 90), None, "");
        assert_eq!((img.width, img.height), (120, 90));
        assert_ne!(img.pixel(60, 45), BACKGROUND);
        let c = img.pixel(60, 45);
        assert!(c[2] > c[0], "water should be blue, got {c:?}");
        for (x, y) in [(0, 0), (119, 0), (0, 89), (119, 89)] {
            assert_eq!(img.pixel(x, y), BACKGROUND);
        }
        // The sphere's projected radius: tan⁻¹ of 1/√(25−1) against a 20° half-angle.
        let r_px = (1.0f64 / 24f64.sqrt()) / 20f64.to_radians().tan() * 45.0;
        assert_ne!(img.pixel(60 + (r_px * 0.9) as u32, 45), BACKGROUND);
        assert_eq!(img.pixel(60 + (r_px * 1.1) as u32 + 1, 45), BACKGROUND);
    }

    #[test]
    fn a_near_triangle_occludes_a_far_one_whatever_the_order() {
        let far = [[-2.0, -2.0, -1.0], [2.0, -2.0, -1.0], [0.0, 2.0, -1.0]];
        let near = [[-0.3, -0.3, 1.0], [0.3, -0.3, 1.0], [0.0, 0.3, 1.0]];
        let a = shade_mesh(&tri_mesh(&[far, near]), &cam(64, 64), None, "");
        let b = shade_mesh(&tri_mesh(&[near, far]), &cam(64, 64), None, "");
        assert_eq!(a, b);
        // Both face the camera with the same normal, so the near one shows through only by
        // its outline: the far triangle alone looks the same at the centre. Give the near one
        // a different normal to tell them apart.
        let mut m = tri_mesh(&[far, near]);
        for k in 3..6 {
            m.normals[3 * k..3 * k + 3].copy_from_slice(&[0.6, 0.0, 0.8]);
        }
        let with_near = shade_mesh(&m, &cam(64, 64), None, "");
        let far_only = shade_mesh(&tri_mesh(&[far]), &cam(64, 64), None, "");
        assert_ne!(with_near.pixel(32, 32), far_only.pixel(32, 32));
        let mut swapped = tri_mesh(&[near, far]);
        for k in 0..3 {
            swapped.normals[3 * k..3 * k + 3].copy_from_slice(&[0.6, 0.0, 0.8]);
        }
        assert_eq!(shade_mesh(&swapped, &cam(64, 64), None, ""), with_near);
        // Away from the near triangle the far one shows.
        assert_eq!(with_near.pixel(32, 52), far_only.pixel(32, 52));
    }

    #[test]
    fn back_faces_are_shaded_darker() {
        let ccw = [[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]];
        let cw = [ccw[0], ccw[2], ccw[1]];
        let front = shade_mesh(&tri_mesh(&[ccw]), &cam(32, 32), None, "").pixel(16, 18);
        let mut back_mesh = tri_mesh(&[cw]);
        // The back face's stored normals point away from the camera, as for a closed
        // surface seen from inside.
        for v in back_mesh.normals.chunks_exact_mut(3) {
            v.copy_from_slice(&[0.0, 0.0, -1.0]);
        }
        let back = shade_mesh(&back_mesh, &cam(32, 32), None, "").pixel(16, 18);
        let sum = |c: [u8; 3]| c.iter().map(|&v| v as u32).sum::<u32>();
        assert!(sum(front) > sum(back) + 40, "front {front:?} back {back:?}");
        assert_ne!(back, BACKGROUND);
    }

    #[test]
    fn triangles_crossing_the_near_plane_are_clipped_not_dropped() {
        // A floor under the camera reaching behind it.
        let floor = [[-50.0, -1.0, 10.0], [50.0, -1.0, 10.0], [0.0, -1.0, -100.0]];
        let img = shade_mesh(&tri_mesh(&[floor]), &cam(64, 64), None, "");
        assert_ne!(img.pixel(32, 60), BACKGROUND);
        assert_eq!(img.pixel(32, 2), BACKGROUND);
    }

    #[test]
    fn empty_and_broken_meshes_render_the_background() {
        let empty = shade_mesh(&Mesh::default(), &Camera::default(), None, "");
        assert!(empty.rgb.chunks_exact(3).all(|p| p == BACKGROUND));
        let broken = Mesh {
            positions: vec![0.0, 0.0, 0.0, f32::NAN, 1.0, 0.0, 1.0, 1.0],
            normals: vec![],
            indices: vec![0, 1, 2, 0, 0, 7, 1],
        };
        let mut bad_cam = cam(0, 100_000);
        bad_cam.fov_deg = f64::NAN;
        bad_cam.up = [0.0, 0.0, 1.0];
        let img = shade_mesh(&broken, &bad_cam, Some(([0.0; 3], [f64::NAN; 3])), "x");
        assert_eq!((img.width, img.height), (MIN_SIDE, MAX_SIDE));
        assert!(bad_cam.validate().is_err());
    }

    #[test]
    fn looking_at_box_frames_the_whole_box() {
        let (lo, hi) = ([0.0, 0.0, 0.0], [4.0, 1.5, 2.0]);
        let c = Camera::looking_at_box(lo, hi, 320, 180);
        c.validate().unwrap();
        assert!(
            c.eye[0] > 2.0 && c.eye[1] > 0.75 && c.eye[2] > 1.0,
            "front-right-above: {:?}",
            c.eye
        );
        let view = View::new(&c);
        let mut max_dev: f64 = 0.0;
        for i in 0..8usize {
            let p = [0, 1, 2].map(|k| if i & (1 << k) == 0 { lo[k] } else { hi[k] });
            let s = view.project(view.view_of(p));
            let dx = (s[0] / (320.0 * SS as f64) - 0.5).abs() * 2.0;
            let dy = (s[1] / (180.0 * SS as f64) - 0.5).abs() * 2.0;
            assert!(
                dx <= 0.9 + 1e-9 && dy <= 0.9 + 1e-9,
                "corner {i} outside: {dx} {dy}"
            );
            max_dev = max_dev.max(dx).max(dy);
        }
        assert!(
            max_dev > 0.89,
            "the box should fill the frame, reaches {max_dev}"
        );
        // Centred: the projected box reaches about equally far to both sides.
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for i in 0..8usize {
            let p = [0, 1, 2].map(|k| if i & (1 << k) == 0 { lo[k] } else { hi[k] });
            let s = view.project(view.view_of(p));
            (x0, x1) = (x0.min(s[0]), x1.max(s[0]));
            (y0, y1) = (y0.min(s[1]), y1.max(s[1]));
        }
        let (cx, cy) = (
            0.5 * (x0 + x1) / (320.0 * SS as f64),
            0.5 * (y0 + y1) / (180.0 * SS as f64),
        );
        assert!(
            (cx - 0.5).abs() < 0.01 && (cy - 0.5).abs() < 0.01,
            "off centre: {cx} {cy}"
        );
        assert_eq!(
            Camera::default(),
            Camera::looking_at_box([0.0; 3], [1.0; 3], 960, 540)
        );
    }

    #[test]
    fn camera_parses_with_defaults_and_rejects_unknown_keys() {
        let c: Camera = toml::from_str("width = 320\nfov_deg = 30.0").unwrap();
        assert_eq!(c.width, 320);
        assert_eq!(c.fov_deg, 30.0);
        assert_eq!(c.eye, Camera::default().eye);
        assert!(toml::from_str::<Camera>("zoom = 2").is_err());
    }

    #[test]
    fn outline_draws_hidden_edges_faint() {
        let m = wave(4.0, 2.0, 0.5, 16, 8);
        let c = Camera::looking_at_box([0.0; 3], [4.0, 1.5, 2.0], 160, 90);
        let with = shade_mesh(&m, &c, Some(([0.0; 3], [4.0, 1.5, 2.0])), "");
        let without = shade_mesh(&m, &c, None, "");
        assert_ne!(with, without);
        let dark = |img: &Image| {
            img.rgb
                .chunks_exact(3)
                .filter(|p| p.iter().all(|&v| v < 90))
                .count()
        };
        assert!(dark(&with) > dark(&without) + 50);
    }

    #[test]
    fn same_bytes_for_1_and_2_threads() {
        let m = wave(4.0, 2.0, 0.5, 60, 30);
        let c = Camera::looking_at_box([0.0; 3], [4.0, 1.5, 2.0], 200, 120);
        let run = |threads| {
            crate::testing::on_threads(threads, || {
                shade_mesh(&m, &c, Some(([0.0; 3], [4.0, 1.5, 2.0])), "t").to_png()
            })
        };
        assert_eq!(run(1), run(2));
    }
}
