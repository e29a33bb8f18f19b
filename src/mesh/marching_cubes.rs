//! Marching cubes on a node-sampled scalar field: the surface φ = 0, water where φ > 0
//! (docs/method.md §5, last step; Lorensen & Cline's method with the consistent face rule of
//! the `table` module).
//!
//! The output is indexed: one vertex per crossed grid edge, shared by the (up to four) cubes
//! around that edge, placed by linear interpolation of φ along the edge. A corner whose value is
//! exactly 0 counts as outside (air), so a vertex may coincide with a corner but no cube ever
//! sees a corner "on" the surface: such vertices give zero-area triangles, never holes.
//!
//! With `close`, the field is padded with one layer of air nodes (one spacing beyond each
//! boundary, value −spacing, as the distance field of water that stops at the boundary would
//! have there), so every piece of water is closed; the cap lies within one cell outside the
//! domain, at h·φ/(φ + h) beyond the boundary node.
//!
//! Determinism: cube layers (along z) are triangulated in parallel, each layer's triangles in
//! cell order and the layers concatenated in order; vertices are then numbered in the order of
//! their edge keys `(k, j, i, axis)` (extra cube-centre vertices after them, see `table`). The
//! output depends neither on the thread count nor on which cubes were visited, so the narrow
//! band in [`super::stack::extract`] produces the same mesh as the dense pass.

use super::Mesh;
use super::table::{CENTRE, FACE_CORNERS, corner_offset, edge_corners, table};
use rayon::prelude::*;

/// A scalar field sampled on the nodes of a rectilinear grid (internal interface of the
/// triangulator).
pub(crate) trait Field: Sync {
    /// Node counts along x, y, z.
    fn dims(&self) -> [usize; 3];
    /// φ at node (i, j, k).
    fn value(&self, i: usize, j: usize, k: usize) -> f32;
    /// φ of the whole plane k, x fastest (`nx * ny` values). Must equal [`Field::value`]
    /// bit for bit.
    fn fill_plane(&self, k: usize, out: &mut [f32]) {
        let [nx, ny, _] = self.dims();
        for j in 0..ny {
            for i in 0..nx {
                out[j * nx + i] = self.value(i, j, k);
            }
        }
    }
    /// φ of plane k at the plane indices `idx` (`j * nx + i`), into `out` (same length). Must
    /// equal [`Field::value`] bit for bit.
    fn fill_indices(&self, k: usize, idx: &[u32], out: &mut [f32]) {
        let nx = self.dims()[0];
        for (o, &n) in out.iter_mut().zip(idx) {
            let n = n as usize;
            *o = self.value(n % nx, n / nx, k);
        }
    }
    /// World coordinate of node `idx` along `axis`.
    fn coord(&self, axis: usize, idx: usize) -> f64;
    /// Distance from the last node to the pad node beyond it, at the low or high end of `axis`.
    fn pad_spacing(&self, axis: usize, high: bool) -> f64;
}

/// Layers triangulated by one task; any value gives the same output.
const LAYERS_PER_TASK: usize = 4;

/// The (optionally padded) lattice the cubes live on. Padded index `p` is node `p - o`.
struct Lattice<'f, F: Field> {
    field: &'f F,
    n: [usize; 3],
    o: usize,
    np: [usize; 3],
    /// World coordinates of the padded nodes along each axis.
    coords: [Vec<f64>; 3],
    /// φ of the pad nodes beyond the low and high end of each axis.
    pads: [[f32; 2]; 3],
}

impl<F: Field> Lattice<'_, F> {
    fn pad_value(&self, axis: usize, high: bool) -> f32 {
        self.pads[axis][high as usize]
    }

    /// φ of the pad nodes beyond the low or high end of `axis` (to fill `pads`).
    fn field_pad_value(&self, axis: usize, high: bool) -> f32 {
        let v = -(self.field.pad_spacing(axis, high).abs() as f32);
        // Air must be strictly negative even for a degenerate spacing.
        if v < 0.0 { v } else { -f32::MIN_POSITIVE }
    }

    /// The pad side of padded node `p`, if it lies outside the domain.
    fn outside(&self, p: [usize; 3]) -> Option<(usize, bool)> {
        (0..3).find_map(|a| {
            if p[a] < self.o {
                Some((a, false))
            } else if p[a] - self.o >= self.n[a] {
                Some((a, true))
            } else {
                None
            }
        })
    }

    fn value(&self, p: [usize; 3]) -> f32 {
        match self.outside(p) {
            Some((a, high)) => self.pad_value(a, high),
            None => self
                .field
                .value(p[0] - self.o, p[1] - self.o, p[2] - self.o),
        }
    }

    fn coord(&self, axis: usize, p: usize) -> f64 {
        self.coords[axis][p]
    }

    /// Coordinate of padded node `p` computed from the field (to fill `coords`).
    fn field_coord(&self, axis: usize, p: usize) -> f64 {
        if p < self.o {
            self.field.coord(axis, 0) - self.field.pad_spacing(axis, false).abs()
        } else if p - self.o >= self.n[axis] {
            self.field.coord(axis, self.n[axis] - 1) + self.field.pad_spacing(axis, true).abs()
        } else {
            self.field.coord(axis, p - self.o)
        }
    }

    /// Fills padded plane `pk`; `real` is scratch space of one unpadded plane.
    fn fill_plane(&self, pk: usize, out: &mut [f32], real: &mut [f32]) {
        let [nxp, nyp, _] = self.np;
        let [nx, ny, nz] = self.n;
        let o = self.o;
        if pk < o || pk - o >= nz {
            for pj in 0..nyp {
                for pi in 0..nxp {
                    out[pj * nxp + pi] = self.value([pi, pj, pk]);
                }
            }
            return;
        }
        if o == 0 {
            self.field.fill_plane(pk, out);
            return;
        }
        self.field.fill_plane(pk - o, real);
        let (lo_x, hi_x) = (self.pad_value(0, false), self.pad_value(0, true));
        let (lo_y, hi_y) = (self.pad_value(1, false), self.pad_value(1, true));
        for pj in 0..nyp {
            let row = &mut out[pj * nxp..(pj + 1) * nxp];
            if pj < o || pj - o >= ny {
                row.fill(if pj < o { lo_y } else { hi_y });
                continue;
            }
            row[0] = lo_x;
            row[nxp - 1] = hi_x;
            row[1..nxp - 1].copy_from_slice(&real[(pj - o) * nx..(pj - o + 1) * nx]);
        }
        // Ring corners are out along both x and y; `outside` reports x first, so match it.
        for pj in [0, nyp - 1] {
            out[pj * nxp] = lo_x;
            out[pj * nxp + nxp - 1] = hi_x;
        }
    }

    /// Sets the pad ring (nodes outside along x or y) of a padded plane buffer.
    fn fill_ring(&self, out: &mut [f32]) {
        let [nxp, nyp, _] = self.np;
        for pj in 0..nyp {
            for pi in 0..nxp {
                if let Some((a, high)) = self.outside([pi, pj, self.o]) {
                    out[pj * nxp + pi] = self.pad_value(a, high);
                }
            }
        }
    }

    /// Outward normal at node `r` (unpadded) times −1: the gradient by central differences,
    /// one-sided at the domain boundary.
    fn gradient(&self, r: [usize; 3]) -> [f64; 3] {
        let mut g = [0.0; 3];
        for a in 0..3 {
            if self.n[a] < 2 {
                continue;
            }
            let (mut lo, mut hi) = (r, r);
            lo[a] = r[a].saturating_sub(1);
            hi[a] = (r[a] + 1).min(self.n[a] - 1);
            let dv = self.field.value(hi[0], hi[1], hi[2]) as f64
                - self.field.value(lo[0], lo[1], lo[2]) as f64;
            let dx = self.coord(a, hi[a] + self.o) - self.coord(a, lo[a] + self.o);
            if dx != 0.0 {
                g[a] = dv / dx;
            }
        }
        g
    }

    /// Key of local edge `e` of the cube with lower corner `p`.
    fn edge_key(&self, p: [usize; 3], e: usize) -> u64 {
        let [nxp, nyp, _] = self.np;
        let (lo, _) = edge_corners(e);
        let d = corner_offset(lo);
        ((((p[2] + d[2]) * nyp + p[1] + d[1]) * nxp + p[0] + d[0]) * 3 + e / 4) as u64
    }

    /// The extra vertex of a centre loop: the centroid of the loop's edge vertices, with their
    /// mean normal.
    fn centre_vertex(&self, key: u64) -> ([f32; 3], [f32; 3]) {
        let [nxp, nyp, _] = self.np;
        let node = ((key & !CENTRE_KEY) / 4) as usize;
        let l = ((key & !CENTRE_KEY) % 4) as usize;
        let p = [node % nxp, (node / nxp) % nyp, node / (nxp * nyp)];
        let v: [f32; 8] = std::array::from_fn(|c| {
            let d = corner_offset(c);
            self.value([p[0] + d[0], p[1] + d[1], p[2] + d[2]])
        });
        let edges = table().centre_loop(case_index(&v), l);
        let (mut pos, mut nrm) = ([0.0f64; 3], [0.0f64; 3]);
        for &e in edges {
            let (q, n) = self.vertex(self.edge_key(p, e as usize));
            for a in 0..3 {
                pos[a] += q[a] as f64;
                nrm[a] += n[a] as f64;
            }
        }
        let len = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]).sqrt();
        let nrm = if len > 0.0 && len.is_finite() {
            nrm.map(|x| (x / len) as f32)
        } else {
            [0.0, 1.0, 0.0]
        };
        (pos.map(|x| (x / edges.len() as f64) as f32), nrm)
    }

    /// Position and unit outward normal of the vertex with key `key`.
    fn vertex(&self, key: u64) -> ([f32; 3], [f32; 3]) {
        if key & CENTRE_KEY != 0 {
            return self.centre_vertex(key);
        }
        let [nxp, nyp, _] = self.np;
        let axis = (key % 3) as usize;
        let node = (key / 3) as usize;
        let p0 = [node % nxp, (node / nxp) % nyp, node / (nxp * nyp)];
        let mut p1 = p0;
        p1[axis] += 1;
        let (v0, v1) = (self.value(p0) as f64, self.value(p1) as f64);
        let t = v0 / (v0 - v1);
        let mut pos = [0.0f32; 3];
        for a in 0..3 {
            let x0 = self.coord(a, p0[a]);
            pos[a] = if a == axis {
                (x0 + t * (self.coord(a, p1[a]) - x0)) as f32
            } else {
                x0 as f32
            };
        }
        // Along the edge, from the inside end to the outside end: the fallback normal, and the
        // exact normal of a cap face (an edge into the pad layer).
        let mut along = [0.0f32; 3];
        along[axis] = if v0 > 0.0 { 1.0 } else { -1.0 };
        if self.outside(p0).is_some() || self.outside(p1).is_some() {
            return (pos, along);
        }
        let unpad = |p: [usize; 3]| p.map(|x| x - self.o);
        let (g0, g1) = (self.gradient(unpad(p0)), self.gradient(unpad(p1)));
        let g = [0, 1, 2].map(|a| g0[a] * (1.0 - t) + g1[a] * t);
        let len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
        if !(len > 0.0 && len.is_finite()) {
            return (pos, along);
        }
        (pos, g.map(|x| (-x / len) as f32))
    }
}

/// Vertex keys with this bit set name the extra vertex of a centre loop (see `table`):
/// `CENTRE_KEY | node * 4 + loop`, `node` the cube's lower corner. They sort after all edge
/// keys.
const CENTRE_KEY: u64 = 1 << 63;

/// Bit c set when corner c is inside (φ > 0; exactly 0 is air).
#[inline(always)]
fn corner_bits(v: &[f32; 8]) -> usize {
    let mut bits = 0usize;
    for (c, &x) in v.iter().enumerate() {
        bits |= ((x > 0.0) as usize) << c;
    }
    bits
}

/// The case index (`table` module header) of a cube with corner values `v`.
#[inline]
fn case_index(v: &[f32; 8]) -> usize {
    case_with_bits(v, corner_bits(v))
}

/// [`case_index`] given the corner bits.
#[inline]
fn case_with_bits(v: &[f32; 8], bits: usize) -> usize {
    let amb = table().ambiguous_faces(bits);
    let mut faces = 0usize;
    if amb != 0 {
        for (f, fc) in FACE_CORNERS.iter().enumerate() {
            // The same four values summed in the same global order by both cubes sharing the
            // face: both take the same decision (module header of `table`).
            if (amb >> f) & 1 == 1 && v[fc[0]] + v[fc[1]] + v[fc[2]] + v[fc[3]] > 0.0 {
                faces |= 1 << f;
            }
        }
    }
    bits | faces << 8
}

/// Appends the triangle corners (vertex keys) of the cube whose lower corner has edge key
/// `base` (its node index times 3).
#[inline]
fn emit(v: &[f32; 8], base: u64, offsets: &[u64; 12], out: &mut Vec<u64>) {
    let bits = corner_bits(v);
    if bits == 0 || bits == 255 {
        return;
    }
    let index = case_with_bits(v, bits);
    for tri in table().triangles(index) {
        for &e in tri {
            let e = e as usize;
            out.push(if e < CENTRE {
                base + offsets[e]
            } else {
                CENTRE_KEY | ((base / 3) * 4 + (e - CENTRE) as u64)
            });
        }
    }
}

/// The cubes of one cube layer that can hold surface (narrow band), and the nodes their
/// corners need.
#[derive(Clone, Copy)]
pub(crate) struct Band<'a> {
    /// Cubes to visit, `pj * (nxp - 1) + pi` on the padded lattice, ascending.
    pub cells: &'a [u32],
    /// Padded plane indices `pj * nxp + pi` of the in-domain corner nodes of `cells`.
    pub nodes: &'a [u32],
    /// The same nodes as unpadded plane indices `j * nx + i`.
    pub real: &'a [u32],
    /// Bands with equal `group` have equal `nodes` (a plane filled for one serves the other).
    pub group: usize,
}

/// What a plane buffer currently holds.
#[derive(Clone, Copy, PartialEq)]
enum Held {
    Nothing,
    /// All of padded plane k.
    Full(usize),
    /// Padded plane k at the nodes of band group g, and the ring.
    Band(usize, usize),
}

/// Triangulates `field`; `active`, when given, holds per padded cube layer the [`Band`] of
/// cubes to visit; cubes left out must hold no surface.
pub(crate) fn triangulate<F: Field>(field: &F, close: bool, active: Option<&[Band]>) -> Mesh {
    let n = field.dims();
    if n.contains(&0) {
        return Mesh::default();
    }
    let o = close as usize;
    let np = n.map(|d| d + 2 * o);
    if np.iter().any(|&d| d < 2) {
        return Mesh::default();
    }
    let mut lat = Lattice {
        field,
        n,
        o,
        np,
        coords: [Vec::new(), Vec::new(), Vec::new()],
        pads: [[0.0; 2]; 3],
    };
    lat.coords = [0, 1, 2].map(|a| (0..np[a]).map(|p| lat.field_coord(a, p)).collect());
    lat.pads = [0, 1, 2].map(|a| [false, true].map(|high| lat.field_pad_value(a, high)));
    let [nxp, nyp, nzp] = np;
    let layers = nzp - 1;
    debug_assert!(active.is_none_or(|a| a.len() == layers));
    let mut offsets = [0u64; 12];
    for (e, off) in offsets.iter_mut().enumerate() {
        let (lo, _) = edge_corners(e);
        let d = corner_offset(lo);
        *off = (((d[2] * nyp + d[1]) * nxp + d[0]) * 3 + e / 4) as u64;
    }
    let cells_x = nxp - 1;
    let per_task: Vec<Vec<u64>> = (0..layers.div_ceil(LAYERS_PER_TASK))
        .into_par_iter()
        .map(|task| {
            let mut out = Vec::new();
            let plane = nxp * nyp;
            let (mut p0, mut p1) = (vec![0f32; plane], vec![0f32; plane]);
            let (mut h0, mut h1) = (Held::Nothing, Held::Nothing);
            let mut real = vec![0f32; if o == 1 { n[0] * n[1] } else { 0 }];
            let mut compact = Vec::new();
            if active.is_some() && o == 1 {
                // The ring of a real plane is air whatever the plane: set it once, a band fill
                // only writes in-domain nodes.
                lat.fill_ring(&mut p0);
                lat.fill_ring(&mut p1);
            }
            // Fills `buf` with padded plane k as far as `band` needs it.
            let mut fill = |k: usize, band: Option<&Band>, buf: &mut [f32]| -> Held {
                match band {
                    Some(b) if k >= o && k - o < n[2] => {
                        compact.resize(b.real.len(), 0.0);
                        lat.field.fill_indices(k - o, b.real, &mut compact);
                        for (&p, &v) in b.nodes.iter().zip(&compact) {
                            buf[p as usize] = v;
                        }
                        Held::Band(k, b.group)
                    }
                    _ => {
                        lat.fill_plane(k, buf, &mut real);
                        Held::Full(k)
                    }
                }
            };
            let holds = |h: Held, k: usize, band: Option<&Band>| match h {
                Held::Full(x) => x == k,
                Held::Band(x, g) => x == k && band.is_some_and(|b| b.group == g),
                Held::Nothing => false,
            };
            let end = ((task + 1) * LAYERS_PER_TASK).min(layers);
            for pk in task * LAYERS_PER_TASK..end {
                let band = active.map(|a| &a[pk]);
                if band.is_some_and(|b| b.cells.is_empty()) {
                    continue;
                }
                if !holds(h0, pk, band) {
                    if holds(h1, pk, band) {
                        std::mem::swap(&mut p0, &mut p1);
                        std::mem::swap(&mut h0, &mut h1);
                    } else {
                        h0 = fill(pk, band, &mut p0);
                    }
                }
                if !holds(h1, pk + 1, band) {
                    h1 = fill(pk + 1, band, &mut p1);
                }
                let layer_base = (pk * nyp * nxp * 3) as u64;
                let corners = |pi: usize, pj: usize| -> [f32; 8] {
                    let (r0, r1) = (pj * nxp + pi, (pj + 1) * nxp + pi);
                    [
                        p0[r0],
                        p0[r0 + 1],
                        p0[r1],
                        p0[r1 + 1],
                        p1[r0],
                        p1[r0 + 1],
                        p1[r1],
                        p1[r1 + 1],
                    ]
                };
                let base = |pi: usize, pj: usize| layer_base + ((pj * nxp + pi) * 3) as u64;
                match band {
                    None => {
                        for pj in 0..nyp - 1 {
                            for pi in 0..cells_x {
                                emit(&corners(pi, pj), base(pi, pj), &offsets, &mut out);
                            }
                        }
                    }
                    Some(b) => {
                        for &c in b.cells {
                            let (pi, pj) = (c as usize % cells_x, c as usize / cells_x);
                            emit(&corners(pi, pj), base(pi, pj), &offsets, &mut out);
                        }
                    }
                }
            }
            out
        })
        .collect();
    // Weld: vertices are numbered in edge-key order, found with a bitset over all edge keys
    // and per-word prefix counts (O(1) per corner, memory about 4.5 bits per lattice node,
    // comparable to one frame's slices), then centre vertices in key order.
    let words = (nxp * nyp * nzp * 3).div_ceil(64);
    let mut used = vec![0u64; words];
    let mut centres: Vec<u64> = Vec::new();
    for list in &per_task {
        for &k in list {
            if k & CENTRE_KEY != 0 {
                centres.push(k);
            } else {
                used[(k / 64) as usize] |= 1 << (k % 64);
            }
        }
    }
    centres.sort_unstable();
    centres.dedup();
    let mut before = Vec::with_capacity(words);
    let mut edge_vertices = 0u32;
    for w in &used {
        before.push(edge_vertices);
        edge_vertices += w.count_ones();
    }
    let rank = |k: u64| -> u32 {
        if k & CENTRE_KEY != 0 {
            edge_vertices + centres.binary_search(&k).expect("a collected centre key") as u32
        } else {
            let w = (k / 64) as usize;
            before[w] + (used[w] & ((1u64 << (k % 64)) - 1)).count_ones()
        }
    };
    let indices: Vec<u32> = per_task
        .par_iter()
        .map(|list| list.iter().map(|&k| rank(k)).collect::<Vec<u32>>())
        .collect::<Vec<_>>()
        .concat();
    drop(per_task);
    let mut keys: Vec<u64> = Vec::with_capacity(edge_vertices as usize + centres.len());
    for (w, &bits) in used.iter().enumerate() {
        let mut b = bits;
        while b != 0 {
            keys.push(w as u64 * 64 + b.trailing_zeros() as u64);
            b &= b - 1;
        }
    }
    keys.extend_from_slice(&centres);
    let vertices: Vec<([f32; 3], [f32; 3])> = keys.par_iter().map(|&k| lat.vertex(k)).collect();
    let mut mesh = Mesh {
        positions: Vec::with_capacity(vertices.len() * 3),
        normals: Vec::with_capacity(vertices.len() * 3),
        indices,
    };
    for (p, nrm) in vertices {
        mesh.positions.extend_from_slice(&p);
        mesh.normals.extend_from_slice(&nrm);
    }
    mesh
}

/// A field given by a closure on a uniform grid.
struct FnField<'a> {
    dims: [usize; 3],
    origin: [f64; 3],
    spacing: [f64; 3],
    value: &'a (dyn Fn(usize, usize, usize) -> f32 + Sync),
}

impl Field for FnField<'_> {
    fn dims(&self) -> [usize; 3] {
        self.dims
    }
    fn value(&self, i: usize, j: usize, k: usize) -> f32 {
        (self.value)(i, j, k)
    }
    fn coord(&self, axis: usize, idx: usize) -> f64 {
        self.origin[axis] + idx as f64 * self.spacing[axis]
    }
    fn pad_spacing(&self, axis: usize, _high: bool) -> f64 {
        self.spacing[axis]
    }
}

/// Dense marching cubes of φ = 0 on a uniform grid of `dims` nodes (x, y, z) at
/// `origin + (i, j, k) * spacing` (world units), with water where `value(i, j, k) > 0`.
///
/// Returns a welded mesh with outward (towards φ < 0) counter-clockwise triangles and unit
/// normals −∇φ/|∇φ| (central differences, one-sided at the boundary, interpolated along the
/// edge). With `close`, everything outside the grid counts as air, so the mesh is closed and
/// watertight; without it, the surface stops at the grid's boundary. No water gives an empty
/// mesh. The result is identical for any rayon thread count. Vertex indices are `u32`, so the
/// surface must cross fewer than 2³² grid edges.
pub fn marching_cubes(
    dims: [usize; 3],
    origin: [f64; 3],
    spacing: [f64; 3],
    value: &(dyn Fn(usize, usize, usize) -> f32 + Sync),
    close: bool,
) -> Mesh {
    let field = FnField {
        dims,
        origin,
        spacing,
        value,
    };
    triangulate(&field, close, None)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Undirected edges used by exactly one triangle (open boundary), after checking that no
    /// directed edge repeats (consistent orientation) and no edge is in more than two triangles.
    pub(crate) fn open_edges(mesh: &Mesh) -> Vec<(u32, u32)> {
        let mut directed: Vec<(u32, u32)> = mesh
            .indices
            .chunks_exact(3)
            .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
            .collect();
        directed.sort_unstable();
        assert!(
            directed.windows(2).all(|w| w[0] != w[1]),
            "a directed edge repeats"
        );
        directed
            .iter()
            .copied()
            .filter(|&(a, b)| directed.binary_search(&(b, a)).is_err())
            .collect()
    }

    fn sphere(n: usize, r: f64, centre: [f64; 3]) -> (Mesh, f64) {
        let h = 2.0 / n as f64;
        let f = move |i: usize, j: usize, k: usize| {
            let p = [i, j, k].map(|x| x as f64 * h - 1.0);
            let d = [0, 1, 2].map(|a| p[a] - centre[a]);
            (r - (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()) as f32
        };
        (marching_cubes([n + 1; 3], [-1.0; 3], [h; 3], &f, true), h)
    }

    /// The test the module header of `table` refers to: the sphere at 64³ cells.
    #[test]
    fn sphere_is_watertight_and_accurate() {
        let (r, c) = (0.7, [0.013, -0.021, 0.007]);
        let (m, h) = sphere(64, r, c);
        assert!(m.is_watertight());
        let exact = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        let vol = m.signed_volume();
        assert!((vol - exact).abs() < 0.01 * exact, "{vol} vs {exact}");
        // Vertices on the surface to O(h²): linear interpolation of a field whose second
        // derivative along an edge is at most 1/(r - h).
        let mut worst: f64 = 0.0;
        for (v, nrm) in m.positions.chunks_exact(3).zip(m.normals.chunks_exact(3)) {
            let d = [0, 1, 2].map(|a| v[a] as f64 - c[a]);
            let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            worst = worst.max((len - r).abs());
            // Normals outward, radial within about a degree.
            let cos = (0..3).map(|a| d[a] / len * nrm[a] as f64).sum::<f64>();
            assert!(cos > 0.999, "normal {nrm:?} at {v:?}");
        }
        assert!(worst < h * h / (4.0 * (r - h)), "max |φ| {worst}, h {h}");
        // Every triangle winds outward.
        for t in m.indices.chunks_exact(3) {
            let p = |i: u32| [0, 1, 2].map(|a| m.positions[3 * i as usize + a] as f64);
            let (a, b, cc) = (p(t[0]), p(t[1]), p(t[2]));
            let (u, w) = (
                [0, 1, 2].map(|x| b[x] - a[x]),
                [0, 1, 2].map(|x| cc[x] - a[x]),
            );
            let nrm = [
                u[1] * w[2] - u[2] * w[1],
                u[2] * w[0] - u[0] * w[2],
                u[0] * w[1] - u[1] * w[0],
            ];
            let out = (0..3).map(|x| nrm[x] * (a[x] - c[x])).sum::<f64>();
            assert!(out >= 0.0, "inward triangle {t:?}");
        }
    }

    #[test]
    fn sphere_volume_error_falls_fourfold_per_halving() {
        let r = 0.6;
        let exact = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        let errors: Vec<f64> = [16, 32, 64]
            .iter()
            .map(|&n| (sphere(n, r, [0.0; 3]).0.signed_volume() - exact).abs())
            .collect();
        for w in errors.windows(2) {
            let ratio = w[0] / w[1];
            assert!((3.0..5.5).contains(&ratio), "errors {errors:?}");
        }
    }

    /// Convergence figures for the report: relative volume error and max |φ| at the vertices
    /// (in cells) for the sphere of radius 0.6 at 16³ … 128³ cells. Run with `--ignored`.
    #[test]
    #[ignore]
    fn sphere_convergence_figures() {
        let (r, c) = (0.6, [0.013, -0.021, 0.007]);
        let exact = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        for n in [16, 32, 64, 128] {
            let (m, h) = sphere(n, r, c);
            let worst = m
                .positions
                .chunks_exact(3)
                .map(|v| {
                    let d = [0, 1, 2].map(|a| v[a] as f64 - c[a]);
                    ((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() - r).abs()
                })
                .fold(0.0, f64::max);
            eprintln!(
                "n {n}: volume error {:.3e}, max |phi| {:.3e} cells, {} triangles, watertight {}",
                (m.signed_volume() - exact) / exact,
                worst / h,
                m.triangle_count(),
                m.is_watertight()
            );
        }
    }

    #[test]
    fn box_volume_and_faces() {
        let (b, c) = ([0.5, 0.3, 0.4], [0.01, 0.02, -0.03]);
        let n = 64;
        let h = 2.0 / n as f64;
        let f = move |i: usize, j: usize, k: usize| {
            let q = [i, j, k].map(|x| x as f64 * h - 1.0);
            let q = [0, 1, 2].map(|a| (q[a] - c[a]).abs() - b[a]);
            let outside = q.map(|x| x.max(0.0));
            let sdf = (outside[0].powi(2) + outside[1].powi(2) + outside[2].powi(2)).sqrt()
                + q[0].max(q[1]).max(q[2]).min(0.0);
            -sdf as f32
        };
        let m = marching_cubes([n + 1; 3], [-1.0; 3], [h; 3], &f, true);
        assert!(m.is_watertight());
        let exact = 8.0 * b[0] * b[1] * b[2];
        let vol = m.signed_volume();
        assert!(
            vol > 0.0 && (vol - exact).abs() < 0.01 * exact,
            "{vol} vs {exact}"
        );
        let (lo, hi) = m.bounds().unwrap();
        for a in 0..3 {
            // Faces are planes of a field linear across them: exact up to f32 rounding.
            assert!((lo[a] as f64 - (c[a] - b[a])).abs() < 1e-5, "{lo:?}");
            assert!((hi[a] as f64 - (c[a] + b[a])).abs() < 1e-5, "{hi:?}");
        }
    }

    #[test]
    fn no_water_is_empty_and_all_water_is_a_closed_box() {
        for close in [false, true] {
            let m = marching_cubes([5, 4, 3], [0.0; 3], [0.1; 3], &|_, _, _| -1.0, close);
            assert_eq!(m, Mesh::default());
            let m = marching_cubes([5, 4, 3], [0.0; 3], [0.1; 3], &|_, _, _| 0.0, close);
            assert_eq!(m, Mesh::default(), "exactly zero counts as air");
        }
        assert_eq!(
            marching_cubes([5, 4, 3], [0.0; 3], [0.1; 3], &|_, _, _| 1.0, false),
            Mesh::default()
        );
        let m = marching_cubes([5, 4, 3], [0.0; 3], [0.1; 3], &|_, _, _| 1.0, true);
        assert!(m.is_watertight());
        // Caps sit h·φ/(φ + h) beyond the boundary nodes.
        let cap = 0.1 * 1.0 / 1.1;
        let (lo, hi) = m.bounds().unwrap();
        let extent = [0.4, 0.3, 0.2];
        for a in 0..3 {
            assert!((lo[a] as f64 + cap).abs() < 1e-6);
            assert!((hi[a] as f64 - extent[a] - cap).abs() < 1e-6);
        }
        let inner = extent[0] * extent[1] * extent[2];
        let outer: f64 = extent.iter().map(|e| e + 2.0 * cap).product();
        let vol = m.signed_volume();
        assert!(inner < vol && vol < outer, "{inner} < {vol} < {outer}");
        // Flat caps have exact axis normals.
        let axis_normals = m
            .normals
            .chunks_exact(3)
            .filter(|n| n.iter().filter(|&&x| x.abs() == 1.0).count() == 1)
            .count();
        assert_eq!(axis_normals, m.vertex_count());
    }

    #[test]
    fn degenerate_dims_do_not_panic() {
        for dims in [[0, 3, 3], [1, 1, 1], [1, 3, 3], [2, 1, 2]] {
            for close in [false, true] {
                let m = marching_cubes(dims, [0.0; 3], [1.0; 3], &|_, _, _| 1.0, close);
                assert!(m.is_watertight());
                assert_eq!(m.triangle_count() > 0, close && !dims.contains(&0));
            }
        }
    }

    #[test]
    fn identical_for_one_and_two_threads() {
        let run = |threads: usize| {
            crate::testing::on_threads(threads, || sphere(40, 0.55, [0.1, 0.0, -0.05]).0)
        };
        let (a, b) = (run(1), run(2));
        assert!(a.triangle_count() > 1000);
        assert_eq!(a, b);
    }

    /// A cube whose three lower faces are ambiguous with one loop through all six segments
    /// (case 0b1110_1001, only face x = 0 joined) gets one extra vertex and stays watertight,
    /// alone and next to other cubes.
    #[test]
    fn centre_vertex_case_is_watertight() {
        let v = [1.0f32, -2.0, -0.5, 1.0, -0.5, 1.0, 1.0, 1.0];
        let alone = marching_cubes(
            [2; 3],
            [0.0; 3],
            [1.0; 3],
            &|i, j, k| v[i + 2 * j + 4 * k],
            false,
        );
        // 9 crossed edges plus the centre; 9 triangles fanned around it.
        assert_eq!((alone.vertex_count(), alone.triangle_count()), (10, 9));
        assert_eq!(open_edges(&alone).len(), 9);
        let centre = &alone.positions[27..30];
        assert!(centre.iter().all(|&x| x > 0.0 && x < 1.0), "{centre:?}");
        for close in [false, true] {
            // Repeat the cube mirrored so that neighbours share its ambiguous faces.
            let f = |i: usize, j: usize, k: usize| v[i % 2 + 2 * (j % 2) + 4 * (k % 2)];
            let m = marching_cubes([4; 3], [0.0; 3], [1.0; 3], &f, close);
            if close {
                assert!(m.is_watertight());
            } else {
                open_edges(&m);
            }
        }
    }

    fn random_field(dims: [usize; 3], values: Vec<i8>) -> impl Fn(usize, usize, usize) -> f32 {
        move |i, j, k| values[(k * dims[1] + j) * dims[0] + i] as f32 * 0.25
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// Random small fields, many with ambiguous faces and exact zeros: closed meshes are
        /// always watertight; open ones only have boundary edges on the domain's faces.
        #[test]
        fn random_fields_are_watertight(
            nx in 2usize..6, ny in 2usize..6, nz in 2usize..6,
            seed in proptest::collection::vec(-4i8..=4, 125),
        ) {
            let dims = [nx, ny, nz];
            let values: Vec<i8> = seed[..nx * ny * nz].to_vec();
            let f = random_field(dims, values);
            let closed = marching_cubes(dims, [0.0; 3], [1.0, 0.5, 2.0], &f, true);
            prop_assert!(closed.is_watertight());
            prop_assert!(closed.signed_volume() >= -1e-9);
            let open = marching_cubes(dims, [0.0; 3], [1.0, 0.5, 2.0], &f, false);
            let hi = [(nx - 1) as f32, (ny - 1) as f32 * 0.5, (nz - 1) as f32 * 2.0];
            let on_boundary = |v: u32| {
                let p = &open.positions[3 * v as usize..3 * v as usize + 3];
                (0..3).any(|a| p[a] == 0.0 || p[a] == hi[a])
            };
            for (a, b) in open_edges(&open) {
                prop_assert!(on_boundary(a) && on_boundary(b));
            }
        }

        /// Continuous random values (face decisions either way, no exact zeros).
        #[test]
        fn random_smooth_fields_are_watertight(
            nx in 2usize..5, ny in 2usize..5, nz in 2usize..5,
            values in proptest::collection::vec(-1.0f32..1.0, 64),
        ) {
            let f = |i: usize, j: usize, k: usize| values[(k * ny + j) * nx + i];
            let m = marching_cubes([nx, ny, nz], [0.5, -1.0, 2.0], [0.1; 3], &f, true);
            prop_assert!(m.is_watertight());
            prop_assert!(m.normals.iter().all(|x| x.is_finite()));
        }
    }
}
