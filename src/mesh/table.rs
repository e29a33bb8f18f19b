//! The marching-cubes case table, generated at first use from the cube's face segments.
//!
//! Instead of a transcribed 256-case table, every case is derived from one rule that makes
//! neighbouring cubes agree by construction (the paper asks only for "marching cubes",
//! docs/method.md §5; the resolution of ambiguous faces is wavedb's decision):
//!
//! 1. On each of the cube's six faces the iso-line is a set of segments joining the crossed
//!    edges of that face. A face with two crossed edges has one segment. A face with four crossed
//!    edges (inside corners on one diagonal, outside corners on the other) is *ambiguous*; the
//!    caller decides it from the face-centre average of the four corner values (the value of the
//!    bilinear interpolant at the centre): average > 0 joins the inside corners across the face
//!    (segments cut off the outside corners), otherwise the segments cut off the inside corners.
//!    The two cubes sharing a face see the same four values, so they make the same decision.
//! 2. Each segment is directed so that, seen from outside the cube, air lies to its left when
//!    walking along it (`n × d` points towards the air corner, `n` the face's outward normal).
//!    The neighbouring cube sees the shared face from the other side, so it walks the same
//!    segment the other way: every surface edge on a cube face is used once in each direction.
//! 3. Every crossed edge belongs to two faces, so the directed segments chain into closed loops.
//!    Each loop is triangulated in its own order, so triangles wind counter-clockwise seen from
//!    the air side (outward orientation, guarded by the test
//!    `sphere_is_watertight_and_accurate`), and without a diagonal in one of the cube's lower
//!    faces (see [`triangulate_polygon`] for why that keeps the mesh watertight). In 12 of the
//!    656 distinct cases (all three lower faces ambiguous, their six segments in one loop) no
//!    such triangulation exists; that loop is fanned around one extra vertex inside the cube,
//!    the centroid of the loop's vertices. Otherwise there is exactly one vertex per crossed
//!    grid edge.
//!
//! A case index is `corner_bits | face_bits << 8`: bit `c` of `corner_bits` is set when corner
//! `c` is inside (φ > 0), bit `f` of `face_bits` is the decision of ambiguous face `f` (1 = the
//! inside corners are joined) and is 0 for faces that are not ambiguous.

use std::sync::OnceLock;

/// Corner `c` of the unit cube sits at `(c & 1, (c >> 1) & 1, (c >> 2) & 1)`.
pub const fn corner_offset(c: usize) -> [usize; 3] {
    [c & 1, (c >> 1) & 1, (c >> 2) & 1]
}

/// Edge `e` runs along axis `e / 4`; `e % 4` holds the bits of the two other axes (lower axis in
/// bit 0). Returns the edge's lower and upper corner.
pub const fn edge_corners(e: usize) -> (usize, usize) {
    let axis = e / 4;
    let (b, c) = match axis {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let lo = ((e & 1) << b) | (((e >> 1) & 1) << c);
    (lo, lo | (1 << axis))
}

/// Face `f` is the cube face where the corner bit of axis `f / 2` equals `f % 2`.
pub const fn face_has_corner(f: usize, c: usize) -> bool {
    (c >> (f / 2)) & 1 == f % 2
}

/// The four corners of face `f` in ascending corner order (the order in which face sums are
/// accumulated, identical for both cubes sharing the face).
pub const fn face_corners(f: usize) -> [usize; 4] {
    let mut out = [0; 4];
    let mut n = 0;
    let mut c = 0;
    while c < 8 {
        if face_has_corner(f, c) {
            out[n] = c;
            n += 1;
        }
        c += 1;
    }
    out
}

/// [`face_corners`] of all six faces.
pub const FACE_CORNERS: [[usize; 4]; 6] = [
    face_corners(0),
    face_corners(1),
    face_corners(2),
    face_corners(3),
    face_corners(4),
    face_corners(5),
];

/// Local vertex ids from `CENTRE` on name the extra vertex inside the cube of the case's
/// centre loop `id - CENTRE` (see [`Table::centre_loop`]); lower ids are cube edges.
pub const CENTRE: usize = 12;

/// Triangles (as local vertex triples) of every case, the loops that need an extra vertex,
/// and per corner configuration the mask of ambiguous faces.
pub struct Table {
    offsets: Vec<u32>,
    triangles: Vec<[u8; 3]>,
    centres: Vec<Vec<Vec<u8>>>,
    ambiguous: [u8; 256],
}

impl Table {
    /// The cube edges of centre loop `l` of case `index`: the extra vertex is their centroid.
    pub fn centre_loop(&self, index: usize, l: usize) -> &[u8] {
        &self.centres[index][l]
    }

    /// Triangles of case `index` (see the module header).
    #[inline]
    pub fn triangles(&self, index: usize) -> &[[u8; 3]] {
        &self.triangles[self.offsets[index] as usize..self.offsets[index + 1] as usize]
    }

    /// Bit `f` set when face `f` is ambiguous for this corner configuration.
    #[inline]
    pub fn ambiguous_faces(&self, corner_bits: usize) -> u8 {
        self.ambiguous[corner_bits]
    }
}

/// The table, built once on first use (a pure function of nothing: a lazily built constant).
pub fn table() -> &'static Table {
    static TABLE: OnceLock<Table> = OnceLock::new();
    TABLE.get_or_init(build)
}

fn is_ambiguous(corner_bits: usize, f: usize) -> bool {
    let c = face_corners(f);
    let inside = |k: usize| (corner_bits >> c[k]) & 1 == 1;
    // In ascending order the face corners are (0,0), (1,0), (0,1), (1,1) of the face's own
    // axes, so the diagonals are {0, 3} and {1, 2}.
    inside(0) == inside(3) && inside(1) == inside(2) && inside(0) != inside(1)
}

fn midpoint(e: usize) -> [f64; 3] {
    let (a, b) = edge_corners(e);
    let (pa, pb) = (corner_offset(a), corner_offset(b));
    [0, 1, 2].map(|i| 0.5 * (pa[i] + pb[i]) as f64)
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Directed segments (from edge, to edge) of face `f`.
fn face_segments(corner_bits: usize, f: usize, join_inside: bool) -> Vec<(usize, usize)> {
    let inside = |c: usize| (corner_bits >> c) & 1 == 1;
    let edges: Vec<usize> = (0..12)
        .filter(|&e| {
            let (a, b) = edge_corners(e);
            face_has_corner(f, a) && face_has_corner(f, b)
        })
        .collect();
    let crossed: Vec<usize> = edges
        .iter()
        .copied()
        .filter(|&e| {
            let (a, b) = edge_corners(e);
            inside(a) != inside(b)
        })
        .collect();
    let pairs: Vec<(usize, usize)> = match crossed.len() {
        0 => Vec::new(),
        2 => vec![(crossed[0], crossed[1])],
        4 => {
            // Cut off the corners that are not joined across the face: the outside corners when
            // the inside ones are joined, the inside corners otherwise.
            face_corners(f)
                .into_iter()
                .filter(|&c| inside(c) != join_inside)
                .map(|c| {
                    let at: Vec<usize> = crossed
                        .iter()
                        .copied()
                        .filter(|&e| {
                            let (a, b) = edge_corners(e);
                            a == c || b == c
                        })
                        .collect();
                    (at[0], at[1])
                })
                .collect()
        }
        n => unreachable!("a square face has an even number of crossed edges, not {n}"),
    };
    let axis = f / 2;
    let mut normal = [0.0; 3];
    normal[axis] = if f % 2 == 1 { 1.0 } else { -1.0 };
    pairs
        .into_iter()
        .map(|(e1, e2)| {
            let p = midpoint(e1);
            let d = sub(midpoint(e2), p);
            let (a, b) = edge_corners(e1);
            let air = if inside(a) { b } else { a };
            let to_air = sub(corner_offset(air).map(|x| x as f64), p);
            if dot(to_air, cross(normal, d)) > 0.0 {
                (e1, e2)
            } else {
                (e2, e1)
            }
        })
        .collect()
}

/// Triangles of one case, and the loops that got an extra vertex inside the cube.
fn case_triangles(corner_bits: usize, face_bits: usize) -> (Vec<[u8; 3]>, Vec<Vec<u8>>) {
    let mut centres: Vec<Vec<u8>> = Vec::new();
    let mut next = [usize::MAX; 12];
    for f in 0..6 {
        let join = (face_bits >> f) & 1 == 1;
        for (from, to) in face_segments(corner_bits, f, join) {
            assert_eq!(next[from], usize::MAX, "two segments leave edge {from}");
            next[from] = to;
        }
    }
    let mut seen = [false; 12];
    let mut triangles = Vec::new();
    for start in 0..12 {
        if next[start] == usize::MAX || seen[start] {
            continue;
        }
        let mut lp = vec![start];
        seen[start] = true;
        let mut e = next[start];
        while e != start {
            assert!(!seen[e] && next[e] != usize::MAX, "segments do not close");
            seen[e] = true;
            lp.push(e);
            e = next[e];
        }
        let mark = triangles.len();
        if !triangulate_polygon(&lp, &mut triangles) {
            // Every triangulation would need a diagonal in a lower face (see
            // `triangulate_polygon`), so fan around an extra vertex inside the cube instead.
            triangles.truncate(mark);
            let centre = (CENTRE + centres.len()) as u8;
            for w in 0..lp.len() {
                triangles.push([lp[w] as u8, lp[(w + 1) % lp.len()] as u8, centre]);
            }
            centres.push(lp.iter().map(|&e| e as u8).collect());
        }
    }
    (triangles, centres)
}

/// True when grid edges `a` and `b` of the cube lie on a common lower face (x = 0, y = 0 or
/// z = 0 side of the cube).
fn share_lower_face(a: usize, b: usize) -> bool {
    let on = |e: usize, f: usize| {
        let (x, y) = edge_corners(e);
        face_has_corner(f, x) && face_has_corner(f, y)
    };
    [0, 2, 4].into_iter().any(|f| on(a, f) && on(b, f))
}

/// Triangulates the loop `poly` (kept in order, so triangles keep its orientation) without a
/// diagonal in one of the cube's lower faces.
///
/// Two loop vertices that lie on a common face but are not loop neighbours sit on an ambiguous
/// face whose two segments both belong to this loop; a diagonal between them lies in that
/// face, where the neighbouring cube might draw the same one (four triangles on one edge). So
/// a cube may draw diagonals only in its upper faces, which the neighbours see as lower faces
/// and never draw in. Every surface edge is then a face segment (shared by exactly the two
/// cubes of that face, traversed once each way) or belongs to one cube only: watertight.
fn triangulate_polygon(poly: &[usize], out: &mut Vec<[u8; 3]>) -> bool {
    let n = poly.len();
    if n == 3 {
        out.push([poly[0] as u8, poly[1] as u8, poly[2] as u8]);
        return true;
    }
    // The triangle on edge (p0, p1) has a third corner pk; try a fan from p0 first.
    for k in (2..n).rev() {
        let left_ok = k == 2 || !share_lower_face(poly[1], poly[k]);
        let right_ok = k == n - 1 || !share_lower_face(poly[k], poly[0]);
        if !(left_ok && right_ok) {
            continue;
        }
        let mark = out.len();
        out.push([poly[0] as u8, poly[1] as u8, poly[k] as u8]);
        let left: Vec<usize> = poly[1..=k].to_vec();
        let right: Vec<usize> = poly[k..].iter().chain(&poly[..1]).copied().collect();
        if (left.len() < 3 || triangulate_polygon(&left, out))
            && (right.len() < 3 || triangulate_polygon(&right, out))
        {
            return true;
        }
        out.truncate(mark);
    }
    false
}

fn build() -> Table {
    let mut ambiguous = [0u8; 256];
    for (bits, mask) in ambiguous.iter_mut().enumerate() {
        for f in 0..6 {
            if is_ambiguous(bits, f) {
                *mask |= 1 << f;
            }
        }
    }
    let mut offsets = Vec::with_capacity(1 << 14 | 1);
    let mut triangles = Vec::new();
    let mut centres = Vec::with_capacity(1 << 14);
    offsets.push(0);
    for index in 0..1usize << 14 {
        let (bits, faces) = (index & 0xff, index >> 8);
        // Decisions of faces that are not ambiguous are meaningless; such indices are never
        // looked up and get no triangles.
        if faces & !(ambiguous[bits] as usize) == 0 {
            let (t, c) = case_triangles(bits, faces);
            triangles.extend(t);
            centres.push(c);
        } else {
            centres.push(Vec::new());
        }
        offsets.push(triangles.len() as u32);
    }
    Table {
        offsets,
        triangles,
        centres,
        ambiguous,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Within every case, each crossed edge is used by the triangles as a loop vertex, and the
    /// boundary of the case's triangle fan (edges used once) consists of exactly the face
    /// segments; interior fan diagonals are used once in each direction.
    #[test]
    fn every_case_closes_into_loops() {
        let t = table();
        let mut cases = 0;
        let mut tunnels = 0;
        for index in 0..1usize << 14 {
            let (bits, faces) = (index & 0xff, index >> 8);
            if faces & !(t.ambiguous_faces(bits) as usize) != 0 {
                assert!(t.triangles(index).is_empty());
                continue;
            }
            cases += 1;
            let crossed = (0..12)
                .filter(|&e| {
                    let (a, b) = edge_corners(e);
                    (bits >> a) & 1 != (bits >> b) & 1
                })
                .count();
            let tris = t.triangles(index);
            let mut used = [false; 16];
            let mut directed = Vec::new();
            for tri in tris {
                for k in 0..3 {
                    used[tri[k] as usize] = true;
                    directed.push((tri[k], tri[(k + 1) % 3]));
                }
            }
            assert_eq!(
                used[..12].iter().filter(|&&u| u).count(),
                crossed,
                "case {index}"
            );
            let n_centres = t.centres[index].len();
            assert_eq!(used[12..].iter().filter(|&&u| u).count(), n_centres);
            tunnels += (n_centres > 0) as usize;
            let mut boundary: Vec<(u8, u8)> = directed
                .iter()
                .copied()
                .filter(|&(a, b)| !directed.contains(&(b, a)))
                .collect();
            boundary.sort();
            let mut segments: Vec<(u8, u8)> = (0..6)
                .flat_map(|f| face_segments(bits, f, (faces >> f) & 1 == 1))
                .map(|(a, b)| (a as u8, b as u8))
                .collect();
            segments.sort();
            assert_eq!(boundary, segments, "case {index}");
            // Crossed edges minus 2 per loop, plus 2 per loop fanned around a centre.
            assert!(
                tris.len() <= crossed.saturating_sub(2) + 2 * n_centres,
                "case {index}"
            );
        }
        // 256 configurations, plus one extra case per decision of each ambiguous face set.
        assert!(cases > 256);
        // Extra vertices are needed only when all three lower faces are ambiguous and their
        // six segments form one loop: 12 of the 656 cases.
        assert_eq!((cases, tunnels), (656, 12));
    }

    #[test]
    fn single_corner_has_one_triangle_and_complement_is_reversed() {
        let t = table();
        assert_eq!(t.triangles(0b0000_0001), &[[0, 4, 8]]);
        let tri = t.triangles(0b1111_1110);
        assert_eq!(tri.len(), 1);
        let set = |x: [u8; 3]| {
            let mut s = x;
            s.sort();
            s
        };
        assert_eq!(set(tri[0]), [0, 4, 8]);
        assert_eq!(tri[0], [0, 8, 4]);
        assert_eq!(t.ambiguous_faces(0b0000_1001), 0b01_0000);
    }
}
